"""The stereo stage's disparity-fit feature on values with known answers."""

from __future__ import annotations

import numpy as np
import pytest

from pipeline.verification_features import _quadratic_fit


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
