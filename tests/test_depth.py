"""Depth estimation (3.2.4): the variable-window SAD matcher, the left-right check, Q, and
StereoSGBM.

Accuracy is measured on Middlebury teddy and cones (tests/data/middlebury,
see its README): bad-n is the fraction of non-occluded pixels with known
truth whose disparity is off by more than n px (no disparity counts as bad).
"""

from __future__ import annotations

import cv2
import numpy as np
import pytest

from pipeline.calibration import StereoCalibration
from pipeline.depth import estimate_depth, max_disparity_for, world_points
from pipeline.errors import Cancelled, InputError
from pipeline.fileio import read_image
from pipeline.parameters import Parameters
from pipeline.preprocessing import PreprocessedPair
from pipeline.progress import CancelToken
from pipeline.sad_matcher import (
    combine_windows,
    left_right_consistent,
    match_strip,
    subpixel_offset,
)


def pair_for(left, right, calibration):
    """A PreprocessedPair of already rectified views (enhancement is not used by depth)."""
    zeros = np.zeros(left.shape[:2], np.float32)
    return PreprocessedPair(
        left_rgb=left,
        right_rgb=right,
        left_enhanced=zeros,
        Q=calibration.Q,
        focal_px=calibration.focal_px,
        baseline=calibration.baseline,
        unit=calibration.unit,
        crop_offset=(0, 0),
    )


def middlebury(test_data, name):
    folder = test_data / "middlebury" / name
    scale, max_disp = (float(v) for v in (folder / "info.txt").read_text().split()[:2])
    left, right = read_image(folder / "imL.png"), read_image(folder / "imR.png")
    truth = read_image(folder / "groundtruth.png", "grey").astype(np.float32) / scale
    nonocc = read_image(folder / "nonocc.png", "grey") == 255
    h, w = left.shape[:2]
    # a rig whose nearest working distance (50 cm) gives exactly the benchmark's maximum disparity
    calibration = StereoCalibration.ideal((w, h), 1000.0, max_disp * 500.0 / 1000.0, unit="mm")
    return pair_for(left, right, calibration), truth, nonocc & (truth > 0), int(max_disp)


def bad_rates(disparity, truth, mask):
    error = np.abs(disparity - truth)
    error = np.where(np.isnan(error), np.inf, error)[mask]
    return float((error > 1).mean()), float((error > 2).mean())


@pytest.fixture(scope="module")
def estimates(test_data):
    out = {}
    for name in ("teddy", "cones"):
        pair, truth, mask, max_disp = middlebury(test_data, name)
        for matcher in ("variable_window_sad", "sgbm"):
            out[name, matcher] = (
                estimate_depth(pair, Parameters(matcher=matcher)),
                truth,
                mask,
                max_disp,
            )
    return out


def test_middlebury_bad_rates_of_both_matchers(estimates):
    rows = []
    for (name, matcher), (est, truth, mask, max_disp) in estimates.items():
        assert est.max_disparity == max_disp
        bad1, bad2 = bad_rates(est.disparity, truth, mask)
        rows.append(f"{name:6s} {matcher:20s} bad-1 {bad1:6.1%}  bad-2 {bad2:6.1%}")
        assert 0.0 < bad2 <= bad1 < 1.0
    print("\n" + "\n".join(rows))
    est, truth, mask, _ = estimates["cones", "variable_window_sad"]
    assert bad_rates(est.disparity, truth, mask)[1] < 0.35


@pytest.mark.parametrize("name", ["teddy", "cones"])
def test_left_right_check_removes_wrong_pixels(estimates, name):
    est, truth, mask, _ = estimates[name, "variable_window_sad"]
    kept = mask & est.valid
    assert 0.3 < kept.sum() / mask.sum() < 1.0
    bad_all = bad_rates(est.disparity, truth, mask)[1]
    bad_kept = bad_rates(est.disparity, truth, kept)[1]
    bad_removed = bad_rates(est.disparity, truth, mask & ~est.valid)[1]
    assert bad_kept < bad_all < bad_removed
    assert bad_removed > 2 * bad_kept


def test_windows_grow_for_pixels_that_fail(estimates):
    est = estimates["cones", "variable_window_sad"][0]
    assert est.window_sizes == (3, 5, 7, 9)
    assert set(np.unique(est.window)) <= {3, 5, 7, 9}
    assert est.valid_fraction[0] > est.valid_fraction[1] > 0  # most pass with 3x3, some need 5x5
    assert np.isclose(sum(est.valid_fraction), est.valid.mean())
    assert (est.window[est.valid] == 3).mean() == pytest.approx(
        est.valid_fraction[0] / est.valid.mean()
    )


def test_sad_maps_equal_an_argmin_over_a_cost_volume(test_data):
    left = read_image(test_data / "middlebury" / "cones" / "imL.png")[100:180, 40:260]
    right = read_image(test_data / "middlebury" / "cones" / "imR.png")[100:180, 40:260]
    h, w = left.shape[:2]
    dmax, windows = 40, (3, 5, 9)
    planes = [
        [np.ascontiguousarray(img[..., c], dtype=np.uint16) for c in range(3)]
        for img in (left, right)
    ]
    top = match_strip(planes[0], planes[1], 0, 37, dmax, windows, 64, subpixel="parabola")
    bottom = match_strip(planes[0], planes[1], 37, h, dmax, windows, 64, subpixel="parabola")
    lf, rf = left.astype(np.int64), right.astype(np.int64)
    for i, size in enumerate(windows):
        vol_l = np.full((dmax + 1, h, w), np.inf)
        vol_r = np.full((dmax + 1, h, w), np.inf)
        for d in range(dmax + 1):
            cost = np.abs(lf[:, d:] - rf[:, : w - d]).sum(axis=2).astype(np.float64)  # eq. 49
            total = cv2.boxFilter(
                cost, -1, (size, size), normalize=False, borderType=cv2.BORDER_REFLECT_101
            )
            vol_l[d][:, d:] = total  # eq. 50
            vol_r[d][:, : w - d] = total  # eq. 51
        assert np.array_equal(np.vstack([top[i][0], bottom[i][0]]), vol_l.argmin(axis=0))
        assert np.array_equal(np.vstack([top[i][1], bottom[i][1]]), vol_r.argmin(axis=0))
        # the sub-pixel offset comes from the volume's costs around the left winner
        best = vol_l.argmin(axis=0)
        rows, cols = np.indices(best.shape)
        inner = (
            (best > 0) & (best < dmax) & np.isfinite(vol_l[np.minimum(best + 1, dmax), rows, cols])
        )
        lo = np.where(inner, vol_l[np.maximum(best - 1, 0), rows, cols], 65535)
        hi = np.where(inner, vol_l[np.minimum(best + 1, dmax), rows, cols], 65535)
        expected = subpixel_offset(lo, vol_l[best, rows, cols], hi, "parabola")
        offset = np.vstack([top[i][2], bottom[i][2]])
        assert np.abs(offset).max() <= 0.5 and np.count_nonzero(offset) > offset.size // 2
        np.testing.assert_allclose(offset, expected, atol=1e-6)


def test_left_right_check_and_window_choice():
    dl = np.array([[0, 1, 2, 2, 5]], np.uint8)
    dr = np.array([[0, 2, 0, 1, 2]], np.uint8)
    # x=0: dr[0]=0 ok; x=1: dr[0]=0 != 1; x=2: dr[0]=0 != 2; x=3: dr[1]=2 ok; x=4: 4-5 < 0
    assert left_right_consistent(dl, dr).tolist() == [[True, False, False, True, False]]
    second_l = np.array([[3, 1, 2, 4, 4]], np.uint8)
    second_r = np.array([[2, 1, 1, 0, 0]], np.uint8)
    offsets = np.zeros(dl.shape, np.float32), np.full(dl.shape, 0.25, np.float32)
    d, ok, size, new = combine_windows(
        [(dl, dr, offsets[0]), (second_l, second_r, offsets[1])], (3, 5)
    )
    # the second window retries x=1, 2, 4: only x=2 passes (second_r[0] = 2); x=1 and x=4 keep its
    # disparity
    assert d.tolist() == [[0, 1.25, 2.25, 2, 4.25]]
    assert ok.tolist() == [[True, False, True, True, False]]
    assert size.tolist() == [[3, 5, 5, 3, 5]]
    assert new.tolist() == [2, 1]


def test_max_disparity_from_rig_nearest_distance_and_units():
    for unit, baseline in (("mm", 30.0), ("cm", 3.0), ("m", 0.03)):
        cal = StereoCalibration.ideal((640, 480), 1000.0, baseline, unit=unit)
        assert max_disparity_for(cal.Q, unit, 50.0, 640) == 60  # 1000 px * 3 cm / 50 cm
        assert max_disparity_for(cal.Q, unit, 49.0, 640) == 62
    cal = StereoCalibration.ideal((100, 80), 1000.0, 30.0, unit="mm")
    assert max_disparity_for(cal.Q, "mm", 10.0, 100) == 99  # capped by the width
    with pytest.raises(InputError, match="unit"):
        max_disparity_for(
            StereoCalibration.ideal((64, 48), 500.0, 1.0, unit="unit").Q, "unit", 50.0, 64
        )


def test_world_points_follow_eq_53():
    cal = StereoCalibration.ideal((64, 48), 500.0, 30.0, unit="mm")
    disparity = np.full((48, 64), 10.0, np.float32)
    disparity[0, 0] = 0.0
    disparity[0, 1] = np.nan
    xyz = world_points(disparity, cal.Q)
    assert xyz.shape == (48, 64, 3) and xyz.dtype == np.float32
    assert np.allclose(xyz[5:, :, 2], 500.0 * 30.0 / 10.0)
    u, v = 40, 30
    assert np.allclose(
        xyz[v, u],
        [(u + cal.Q[0, 3]) * 1500.0 / 500.0, (v + cal.Q[1, 3]) * 1500.0 / 500.0, 1500.0],
        rtol=1e-5,
    )
    assert np.isnan(xyz[0, 0]).all() and np.isnan(xyz[0, 1]).all()


def test_shifted_texture_gives_its_disparity_and_depth():
    rng = np.random.default_rng(3)
    texture = cv2.resize(
        rng.integers(0, 256, (40, 60, 3), dtype=np.uint8),
        (240, 160),
        interpolation=cv2.INTER_NEAREST,
    )
    left, right = texture[:, 0:200].copy(), texture[:, 12:212].copy()  # left x sees right x - 12
    cal = StereoCalibration.ideal((200, 160), 400.0, 30.0, unit="mm")
    est = estimate_depth(pair_for(left, right, cal), Parameters(min_working_distance=50.0))
    assert est.max_disparity == 24
    inner = (slice(10, -10), slice(40, -10))
    # sub-pixel refinement moves whole-pixel winners by at most 0.5 px; block edges make the costs
    # at 11 and 13 unequal, so the V-fit leans towards the cheaper side by up to ~0.36 px here
    assert (np.abs(est.disparity[inner] - 12) < 0.5).mean() > 0.99
    assert np.median(np.abs(est.disparity[inner] - 12)) < 0.1
    assert est.valid[inner].mean() > 0.99
    assert np.nanmedian(est.depth[inner]) == pytest.approx(400.0 * 30.0 / 12.0, rel=0.01)
    assert est.unit == "mm"


def test_sgbm_marks_missing_disparities_as_nan(test_data):
    pair, truth, mask, _ = middlebury(test_data, "teddy")
    est = estimate_depth(pair, Parameters(matcher="sgbm"))
    assert est.matcher == "sgbm" and est.window_sizes == (5,)
    assert np.array_equal(np.isnan(est.disparity), ~est.valid)
    assert 0.5 < est.valid.mean() < 1.0
    assert np.isnan(est.world_points[~est.valid]).all()


def test_progress_and_cancel(test_data):
    pair = middlebury(test_data, "teddy")[0]
    seen = []
    estimate_depth(pair, Parameters(), progress=lambda f, m: seen.append(f))
    assert seen[0] == 0.0 and seen[-1] == 1.0 and seen == sorted(seen)
    token = CancelToken()
    token.cancel()
    with pytest.raises(Cancelled):
        estimate_depth(pair, Parameters(), cancel=token)


def test_bad_input_is_an_input_error():
    cal = StereoCalibration.ideal((64, 48), 500.0, 30.0, unit="mm")
    left = np.zeros((48, 64, 3), np.uint8)
    with pytest.raises(InputError, match="differ in size"):
        estimate_depth(pair_for(left, np.zeros((48, 60, 3), np.uint8), cal), Parameters())


def test_exposure_compensation_recovers_a_smooth_sky():
    """A sky brightening to the right, seen 12 % brighter by the right camera: SAD alone finds a
    wrong disparity."""
    h, w = 120, 240
    sky = np.tile(np.linspace(80, 200, w)[None, :, None], (h, 1, 3))
    left = np.round(sky).astype(np.uint8)  # at infinity: disparity 0
    right = np.round(sky * 1.12).astype(np.uint8)
    cal = StereoCalibration.ideal((w, h), 400.0, 30.0, unit="mm")
    pair = pair_for(left, right, cal)
    raw = estimate_depth(pair, Parameters(exposure_compensation="none"))
    fixed = estimate_depth(pair, Parameters())
    assert raw.right_gains == (1.0, 1.0, 1.0)
    assert fixed.right_gains == pytest.approx((1 / 1.12,) * 3, rel=0.01)
    inner = (slice(10, -10), slice(40, -40))
    assert (raw.disparity[inner] <= 1).mean() < 0.2
    assert (fixed.disparity[inner] <= 1).mean() > 0.95


def textured_pair(shift: float, size=(200, 260), seed=5):
    """A smooth random texture and the same texture ``shift`` px to the left in the right view
    (cubic)."""
    rng = np.random.default_rng(seed)
    h, w = size
    texture = cv2.GaussianBlur(rng.uniform(0, 255, (h, w + 40, 3)).astype(np.float32), (0, 0), 1.5)
    left = texture[:, 20 : 20 + w]
    shifted = np.float32([[1, 0, -shift], [0, 1, 0]])
    moved = cv2.warpAffine(texture, shifted, (w + 40, h), flags=cv2.INTER_CUBIC)
    as_u8 = lambda a: np.clip(a, 0, 255).round().astype(np.uint8)  # noqa: E731
    return as_u8(left), as_u8(moved[:, 20 : 20 + w])


@pytest.mark.parametrize("shift", [3.25, 5.5, 7.8, 10.4])
def test_subpixel_recovers_a_fractional_shift(shift):
    left, right = textured_pair(shift)
    h, w = left.shape[:2]
    pair = pair_for(left, right, StereoCalibration.ideal((w, h), 1000.0, 8.0, unit="mm"))  # dmax 16
    inner = (slice(10, -10), slice(30, -10))
    whole = estimate_depth(pair, Parameters(subpixel="none")).disparity[inner]
    assert (
        np.median(np.abs(whole - shift)) >= min(shift % 1, 1 - shift % 1) - 1e-6
    )  # whole pixels only
    errors = {}
    for fit in ("equiangular", "parabola"):
        errors[fit] = np.abs(
            estimate_depth(pair, Parameters(subpixel=fit)).disparity[inner] - shift
        )
        assert np.median(errors[fit]) < 0.1, fit
        assert np.percentile(errors[fit], 90) < 0.15, fit
    # OpenCV StereoSGBM refines to 1/16 px on its own, but its estimates lock towards whole pixels
    sgbm = estimate_depth(pair, Parameters(matcher="sgbm")).disparity[inner]
    assert np.median(errors["equiangular"]) < np.nanmedian(np.abs(sgbm - shift))
