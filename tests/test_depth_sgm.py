"""The semi-global matcher on AD-census costs (pipeline/sgm.py, a 3.2.4 matcher choice).

Accuracy on Middlebury teddy and cones (tests/data/middlebury) against
OpenCV StereoSGBM with the tuned reference settings (block 5, P1 = 8*3*25,
P2 = 32*3*25; no disparity counts as bad), bands read one at a time against
the dense map, the bands' margins against paths over the whole image, and
the sub-pixel fit on a known fractional shift.
"""

from __future__ import annotations

import cv2
import numpy as np
import pytest
from test_depth import bad_rates, middlebury, pair_for, textured_pair

from pipeline.calibration import StereoCalibration
from pipeline.depth import DepthMaps, estimate_depth
from pipeline.parameters import Parameters
from pipeline.sgm import (
    BAND_ROWS,
    SgmSolver,
    ad_census_costs,
    aggregate,
    census,
    left_right_check,
    winners,
)
from pipeline.synthetic import SceneConfig, generate_pair

SGM = Parameters(matcher="census_sgm")


@pytest.mark.parametrize("name", ["teddy", "cones"])
def test_middlebury_bad_rates_below_tuned_sgbm(test_data, name):
    pair, truth, mask, _ = middlebury(test_data, name)
    ours = bad_rates(estimate_depth(pair, SGM).disparity, truth, mask)
    sgbm = bad_rates(estimate_depth(pair, Parameters(matcher="sgbm")).disparity, truth, mask)
    sad = bad_rates(estimate_depth(pair, Parameters()).disparity, truth, mask)
    print(f"\n{name}: census_sgm {ours}, sgbm {sgbm}, variable-window SAD {sad}")
    assert ours[0] < sgbm[0] and ours[1] < sgbm[1]
    assert ours[0] < sad[0] and ours[1] < sad[1]


@pytest.fixture(scope="module")
def generated():
    pair = generate_pair(7, SceneConfig(image_size=(480, 270)))
    return pair.left_rgb, pair.right_rgb


def test_every_band_read_alone_equals_the_dense_map(generated):
    left, right = generated
    solver = SgmSolver(left, right, 23, 8, 24, 5, "equiangular")
    dense_d, dense_ok, dense_size = solver.dense()
    maps = DepthMaps(left.shape[:2], solver, solver.tile)
    assert maps.done.shape == (-(-270 // BAND_ROWS), 1)
    for band in np.random.default_rng(1).permutation(maps.done.shape[0]):
        maps.ensure(np.array([[band, 0]]))
    np.testing.assert_array_equal(maps.disparity, dense_d)
    np.testing.assert_array_equal(maps.valid, dense_ok)
    np.testing.assert_array_equal(maps.window, dense_size)
    assert 0.5 < dense_ok.mean() < 1.0
    assert np.count_nonzero(dense_d % 1) > 1000


def test_band_margins_change_few_winners_against_whole_image_paths(generated):
    """Paths cut at a band's margins, against paths over the whole image (no fill, no median)."""
    left, right = generated
    grey = [cv2.cvtColor(v, cv2.COLOR_RGB2GRAY) for v in (left, right)]
    costs = ad_census_costs(census(grey[0]), census(grey[1]), left, right, 23)
    whole = winners(aggregate(costs, 8, 24))[0]
    bands = [
        SgmSolver(left, right, 23, 8, 24, 0, "none").block(y, min(y + BAND_ROWS, 270))
        for y in range(0, 270, BAND_ROWS)
    ]
    banded, passed = (np.vstack([band[k] for band in bands]) for k in (0, 1))
    other = (banded != whole) & passed  # pixels failing the check are filled, not winners
    print(f"\nwinners differing from whole-image paths: {other.mean():.3%}")
    assert passed.mean() > 0.5 and other.mean() < 0.01


def test_left_right_check_and_fill():
    """A pixel whose right view picks another disparity fails; failed pixels take the farther
    neighbour's value."""
    from pipeline.sgm import fill_from_background

    left = np.array([[2, 2, 2, 5, 5, 2]], np.int32)
    right = np.array([[2, 2, 2, 2, 2, 2]], np.int32)
    ok = left_right_check(left, right)
    assert ok.tolist() == [[False, False, True, False, False, True]]  # x - d < 0 fails too
    filled = fill_from_background(left.astype(np.float32), ok)
    assert filled.tolist() == [[2, 2, 2, 2, 2, 2]]


@pytest.mark.parametrize("shift", [3.25, 5.5, 7.8])
def test_subpixel_recovers_a_fractional_shift(shift):
    left, right = textured_pair(shift)
    h, w = left.shape[:2]
    pair = pair_for(left, right, StereoCalibration.ideal((w, h), 1000.0, 8.0, unit="mm"))
    inner = (slice(10, -10), slice(30, -10))
    est = estimate_depth(pair, SGM)
    assert est.matcher == "census_sgm" and est.window_sizes == (7,)
    error = np.abs(est.disparity[inner] - shift)
    assert np.median(error) < 0.1
    whole = estimate_depth(pair, SGM.replace(subpixel="none")).disparity[inner]
    assert np.median(np.abs(whole - shift)) >= min(shift % 1, 1 - shift % 1) - 1e-6


def test_penalties_and_median_passes_are_checked(generated):
    from pipeline.errors import InputError, ParameterError

    with pytest.raises(ParameterError, match="sgm_small_penalty .* sgm_large_penalty"):
        Parameters(matcher="census_sgm", sgm_small_penalty=30, sgm_large_penalty=10)
    left, right = generated
    with pytest.raises(InputError, match="median_passes 17"):
        SgmSolver(left, right, 23, 8, 24, 17, "none")


def test_disparities_stay_within_the_search_range(generated):
    """A winner at 0 or at the largest disparity has one neighbour: no sub-pixel offset (the
    int16 sums once wrapped the missing neighbour's mark to -1, giving -0.5 px in the far sky)."""
    left, right = generated
    disparity, _, _ = SgmSolver(left, right, 8, 8, 24, 0, "equiangular").dense()
    assert np.count_nonzero(disparity == 0) > 1000  # the far sky: the winners at 0 are many
    assert disparity.min() >= 0 and disparity.max() <= 8
