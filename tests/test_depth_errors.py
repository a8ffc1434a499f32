"""Depth error per line (annotations/depth_errors.py): the truth is the true line the detection lies
on, also where another true line crosses it."""

from __future__ import annotations

import numpy as np
import pytest

from annotations.depth_errors import line_depth_errors
from pipeline.calibration import StereoCalibration


def test_a_crossing_line_does_not_set_the_true_nearest_distance():
    """Generated 640x360 seed 616 had a correct line at 4.9 m scored against 2.55 m: the nearest
    true pixel of one centre point was a nearer line's, where it crosses."""
    h, w = 100, 200
    rig = StereoCalibration.ideal((w, h), 500.0, 30.0, unit="mm")
    instance = np.zeros((h, w), np.int32)
    depth = np.full((h, w), np.inf)
    instance[50, :], depth[50, :] = 1, 5000.0  # the detected line, 5 m away
    instance[:, 100], depth[:, 100] = 2, 2000.0  # a nearer line crossing it
    centre = np.column_stack([np.arange(10.0, 191.0), np.full(181, 51.0)])  # 1 px off its row
    detection = {
        "id": 7,
        "centre": centre.tolist(),
        "depth_m": [5.0] * len(centre),
        "nearest_distance_m": 5.0,
        "nearest_interval_m": [4.8, 5.2],
        "flags": [],
    }
    (error,) = line_depth_errors([detection], instance, depth, rig.Q)
    assert error.truth_line == 1
    assert error.true_nearest_m == pytest.approx(5.0, rel=0.01)
    assert error.inside and error.point_error == pytest.approx(0.0, abs=1e-9)
    assert np.all(error.true_depth_m == 5.0)
