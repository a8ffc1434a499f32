"""The verification stage view: candidates coloured by score; the slider re-partitions without
re-running."""

from __future__ import annotations

import types

import numpy as np
import pytest

from pipeline.lines import BorderFit, LineCandidate
from pipeline.verification import Verification

pytestmark = pytest.mark.gui


def _line(k, y):
    xs = np.arange(20, 180)
    pairs = np.stack([xs, np.full_like(xs, y), xs, np.full_like(xs, y + 4)], 1).astype(float)
    fit = BorderFit(0.0, (float(y), 0.0, 0.0), 0.0, (20.0, 179.0))
    return LineCandidate(
        k,
        pairs[:, :2],
        pairs[:, 2:],
        fit,
        fit,
        pairs,
        (pairs[:, :2] + pairs[:, 2:]) / 2,
        np.full(len(xs), 4.0),
    )


def test_the_slider_previews_another_threshold_on_the_scores_the_run_holds(qtbot):
    from gui.qt.image_view import StereoImageView
    from gui.qt.stage_views import STAGE_LAYER
    from gui.qt.verification_panel import ThresholdSlider, VerificationView

    lines = [_line(1, 30), _line(2, 60), _line(3, 90)]
    verification = Verification(
        "2D verification",
        tuple(lines[:2]),
        (lines[2],),
        (),
        [1, 2, 3],
        [0.9, 0.6, 0.2],
        np.zeros((3, 0)),
        0.5,
    )
    rgb = np.full((120, 200, 3), 200, np.uint8)
    result = types.SimpleNamespace(
        verification_2d=verification, preprocessing=types.SimpleNamespace(left_rgb=rgb)
    )
    view_widget = StereoImageView()
    qtbot.addWidget(view_widget)
    view_widget.set_images(rgb, rgb)
    slider = ThresholdSlider()
    qtbot.addWidget(slider)
    view = VerificationView("2D", slider)
    shown = view.show(view_widget.panel("left"), view_widget.panel("right"), result)
    assert "2 of 3 candidates score at least 0.50" in shown.legend
    assert "score 0.20, removed" in shown.hover("left", 100, 92)
    thick = view_widget.panel("left").rasters[STAGE_LAYER].rgba.copy()
    moved = []
    slider.thresholdChanged.connect(moved.append)
    slider.slider.setValue(10)
    assert moved == [0.1]
    shown = view.show(view_widget.panel("left"), view_widget.panel("right"), result)
    assert "3 of 3 candidates score at least 0.10" in shown.legend
    assert "score 0.20, kept" in shown.hover("left", 100, 92)
    assert np.any(
        view_widget.panel("left").rasters[STAGE_LAYER].rgba != thick
    )  # the removed one is drawn thick
    slider.reset()
    assert slider.override is None
