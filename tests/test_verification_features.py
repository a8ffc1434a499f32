"""Verification features on values with known answers: the stereo stage's disparity fit, the
collinear support of a cut wire's pieces (a stereo feature)."""

from __future__ import annotations

from types import SimpleNamespace

import numpy as np
import pytest

from pipeline.verification_features import ImageCues, _collinear, _quadratic_fit


def test_the_quadratic_fit_of_a_smooth_disparity_leaves_no_residual_and_flags_a_jump():
    x = np.arange(100, 401.0)
    xy = np.stack([x, 200.0 + 30.0 * ((x - 480.0) / 480.0) ** 2], 1)  # a sagging wire's centre
    smooth = 3.0 + 0.004 * (x - 100) + 1e-5 * (x - 250) ** 2
    jumpy = smooth + np.where(np.arange(len(xy)) % 2 == 0, 2.0, 0.0)
    owner = np.repeat([0, 1], len(xy))
    values = np.r_[smooth, jumpy]
    values[5] = np.nan  # a pixel without disparity is ignored
    fit = _quadratic_fit(np.r_[xy, xy], values, owner, 2)
    residual = np.abs(values - fit)
    assert np.nanmax(residual[owner == 0]) < 0.01  # px; the matcher resolves ~0.1
    assert np.median(residual[owner == 1]) == pytest.approx(1.0, abs=0.05)
    assert np.isnan(_quadratic_fit(xy[:2], np.array([1.0, 2.0]), np.zeros(2, np.int64), 1)).all()


def _piece(line_id, x0, x1, y=100.0, angle=0.0):
    """A straight centre curve from x0 to x1 (1 px steps) through y, turned by ``angle``."""
    t = np.arange(x0, x1 + 1, 1.0)
    c, s = np.cos(angle), np.sin(angle)
    mid = (x0 + x1) / 2
    xy = np.stack([mid + (t - mid) * c, y + (t - mid) * s], axis=1)
    return SimpleNamespace(id=line_id, centre=xy, length_px=float(x1 - x0))


def test_collinear_counts_the_other_pieces_of_a_cut_wire_only():
    """A wire cut into pieces by gaps of 20 px: the middle piece is supported at both ends, the
    end pieces at one; a lone piece, one whose neighbour crosses at right angles, and a piece
    alone (its own curve never counts) get nothing."""
    grey = np.full((200, 400, 3), 128, np.uint8)
    maps = SimpleNamespace(
        gradient_magnitude=np.zeros((200, 400), np.float32),
        threshold_high=1.0,
        edge_map_initial=np.zeros((200, 400), np.uint8),
    )
    wire = [_piece(1, 10, 90), _piece(2, 110, 190), _piece(3, 210, 290)]
    crossing = [_piece(4, 10, 90, y=40), _piece(5, 110, 190, y=40, angle=np.pi / 2)]
    lone = [_piece(6, 300, 380, y=170)]
    lines = wire + crossing + lone
    share = _collinear(lines, ImageCues(grey, maps, lines))
    # 12 points 5-60 px beyond each end; a 20 px gap covers the points at 20-60 px: 9 of 12
    assert share[1] == pytest.approx(9 / 12)
    assert share[0] == pytest.approx(9 / 24) and share[2] == pytest.approx(9 / 24)
    assert share[3] == 0 and share[4] == 0 and share[5] == 0
    alone = [_piece(7, 10, 90)]
    assert _collinear(alone, ImageCues(grey, maps, alone))[0] == 0
