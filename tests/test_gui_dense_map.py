"""The Pipeline pane's disparity view shows the dense map (Parameters.dense_matcher) and says which
matcher made it and which one the lines' depth comes from."""

from __future__ import annotations

import numpy as np
import pytest

pytest.importorskip("pytestqt")

from gui.qt.stage_views import STAGE_LAYER, DisparityView  # noqa: E402
from pipeline import overlays  # noqa: E402
from tests.gui_support import shown_main_window, synthetic_project  # noqa: E402

pytestmark = pytest.mark.gui


@pytest.fixture
def window(qtbot, tmp_path):
    window = shown_main_window(qtbot, tmp_path, (1400, 900))
    yield window
    window.document.close()


def test_the_disparity_view_shows_and_names_the_dense_map(qtbot, window, tmp_path):
    folder = tmp_path / "project"
    synthetic_project(folder, seeds=(2,), size=(480, 270))
    assert window.open_project(folder)
    pane = window.pipeline_pane
    window.tabs.setCurrentWidget(pane)
    assert pane.run_all()
    qtbot.waitUntil(lambda: not pane.slot.busy, timeout=120_000)
    qtbot.wait(50)
    result = window.document.results[window.document.current_pair]
    assert result.depth.dense.computed  # matched in the worker thread, not on the UI thread
    row = next(k for k, view in enumerate(pane.views) if isinstance(view, DisparityView))
    pane.stage_list.setCurrentItem(pane.stage_list.topLevelItem(row))
    dense = result.depth.dense
    legend = pane.legend.text()
    assert f"({dense.matcher}," in legend and "census_sgm" in legend
    assert f"from {result.depth.matcher} along the lines" in legend
    raster = pane.view.panel("left").rasters[STAGE_LAYER]
    drawn = overlays.disparity_overlay(result.depth)
    h, w = dense.disparity.shape
    assert np.array_equal(raster.rgba[40:, :, :3], drawn[40:h, :w])  # below the title
    x, y = 300, 200
    text = pane.shown.hover("left", float(x), float(y))
    assert text.startswith(f"census_sgm: disparity {float(dense.disparity[y, x]):.4g} px")
    final = next(k for k, view in enumerate(pane.views) if view.stage == "outputs")
    pane.stage_list.setCurrentItem(pane.stage_list.topLevelItem(final))
    assert f"come from {result.depth.matcher} along the lines" in pane.legend.text()
