"""3D energy line filtering (3.2.5) on hand-made candidates over a known disparity map."""

from __future__ import annotations

import types

import numpy as np
import pytest

from pipeline.calibration import StereoCalibration
from pipeline.depth import DepthEstimate
from pipeline.filtering_3d import (
    DEPTH_TEST,
    THICKNESS_TEST,
    depth_resolution,
    filter_3d,
    grid_steps,
    measure_line,
    pair_thickness_cm,
    pixel_distance_cm,
    running_nanmedian,
)
from pipeline.lines import BorderFit, LineCandidate
from pipeline.parameters import Parameters

W, H = 400, 300
F = 1000.0  # px
BACKGROUND_D, LINE_D = 5.0, 30.0  # px: 6 m and 1 m with a 30 mm baseline


def horizontal_line(cid, y, thickness, x0=50, x1=350):
    xs = np.arange(x0, x1 + 1)
    b1 = np.column_stack([xs, np.full_like(xs, y)])
    b2 = np.column_stack([xs, np.full_like(xs, y + thickness)])
    fit1 = BorderFit(0.0, (float(y), 0.0, 0.0), 0.0, (float(x0), float(x1)))
    fit2 = BorderFit(0.0, (float(y + thickness), 0.0, 0.0), 0.0, (float(x0), float(x1)))
    pairs = np.column_stack([b1, b2]).astype(float)
    return LineCandidate(
        id=cid,
        border1=b1,
        border2=b2,
        fit1=fit1,
        fit2=fit2,
        pairs=pairs,
        centre=(pairs[:, :2] + pairs[:, 2:]) / 2,
        thickness_px=np.full(len(xs), float(thickness)),
    )


def scene(unit="mm"):
    baseline = {"mm": 30.0, "cm": 3.0, "m": 0.03}[unit]
    cal = StereoCalibration.ideal((W, H), F, baseline, unit=unit)
    disparity = np.full((H, W), BACKGROUND_D, np.float32)
    disparity[95:116, :] = LINE_D  # a real 1 cm line 10 px thick at 1 m, rows 100..110
    disparity[195:216, 50:170] = LINE_D  # 40 % of a candidate at 1 m, the rest over the background
    depth = DepthEstimate.from_arrays(
        disparity,
        np.ones((H, W), bool),
        np.full((H, W), 3, np.uint8),
        cal.Q,
        max_disparity=60,
        matcher="test",
        unit=unit,
        window_sizes=(3,),
    )
    pre = types.SimpleNamespace(Q=cal.Q, focal_px=cal.focal_px, baseline=cal.baseline, unit=unit)
    candidates = (
        horizontal_line(1, 100, 10),  # real line
        horizontal_line(2, 150, 10),  # 10 px edge at 6 m: 6 cm thick, expected at <= 2.1 m
        horizontal_line(3, 250, 3),  # 3 px at 6 m: 1.8 cm, plausible and kept
        horizontal_line(4, 200, 10),
    )  # only 40 % of its pairs at the right depth
    return types.SimpleNamespace(candidates=candidates, rejections=()), depth, pre


def test_keeps_the_line_and_removes_what_is_not_one():
    detection, depth, pre = scene()
    result = filter_3d(detection, depth, pre, Parameters())
    assert [c.id for c in result.kept] == [1, 3]
    assert [c.id for c in result.removed] == [2, 4]
    tests = {(r.subject_id, r.test) for r in result.rejections}
    assert tests == {(2, DEPTH_TEST), (2, THICKNESS_TEST), (4, DEPTH_TEST), (4, THICKNESS_TEST)}
    for r in result.rejections:
        assert r.stage == "3D filtering" and r.limit == 0.75 and len(r.pixels) == 301
    by_id = {r.subject_id: r for r in result.rejections if r.test == DEPTH_TEST}
    assert by_id[2].measured == 0.0
    assert by_id[4].measured == pytest.approx(120 / 301, abs=0.01)
    assert "6 m" in by_id[2].detail


def test_measurements_in_centimetres():
    detection, depth, pre = scene()
    params = Parameters(border_offset=0.0)  # the literal eq. 57 and 64
    m = measure_line(detection.candidates[0], depth, pre, params)
    assert np.allclose(m.z_stereo_cm, 100.0)  # 1000 px * 3 cm / 30 px
    assert np.allclose(m.z_lower_cm, 75.0 - depth_resolution(100.0, 3000.0))  # eq. 56, 61
    assert np.allclose(m.z_upper_cm, 200.0 + depth_resolution(200.0, 3000.0))  # eq. 57, 60
    assert np.allclose(m.thickness_cm, 1.0)  # 10 px at 1 m with f = 1000 px
    assert np.allclose(m.pixel_distance_cm, 0.1)  # b / d
    assert np.allclose(m.upper_threshold_cm, 2.0)  # K = ceil(2 / 0.1) = 20
    assert m.depth_agreement == 1.0 and m.thickness_agreement == 1.0 and m.kept
    assert m.median_thickness_cm == pytest.approx(1.0)
    far = measure_line(detection.candidates[1], depth, pre, params)
    assert np.allclose(far.thickness_cm, 6.0) and np.allclose(far.pixel_distance_cm, 0.6)
    assert np.allclose(far.upper_threshold_cm, 2.4)  # K = ceil(2 / 0.6) = 4
    assert not far.kept and not far.depth_passed.any() and not far.thickness_passed.any()
    offset = measure_line(detection.candidates[0], depth, pre, Parameters(border_offset=1.25))
    assert np.allclose(
        offset.z_upper_cm, 1000 * 2.0 / 8.75 + depth_resolution(1000 * 2.0 / 8.75, 3000.0)
    )
    assert np.allclose(offset.z_lower_cm, m.z_lower_cm)  # lower bounds as published
    assert np.allclose(offset.upper_threshold_cm, 2.0 + 1.25 * 0.1)  # above K delta_dist = 2.0


def test_a_far_thin_line_is_kept_despite_its_edge_pixel_offset():
    """A real 2 cm line at 10 m (f = 1000 px): 2 px wide, its Canny borders 3 px apart.

    Literally, 3 px expect it nearer than 6.7 m + R = 8.6 m (eq. 57, 60) and
    the 3 cm between its borders exceed Thd_upper = 2 x 1 cm (eq. 64-65): both
    tests reject it. With the border offset (1.25 px) it is expected up to
    11.4 m and allowed 2 + 1.25 x 1 cm, and kept; the 10 px wide false edge at
    6 m (6 cm) is still removed.
    """
    detection, depth, pre = scene()
    d_far = F * 3.0 / 1000.0  # 10 m with b = 3 cm
    disparity = depth.disparity.copy()
    disparity[40:80, :] = d_far
    far = DepthEstimate.from_arrays(
        disparity,
        depth.valid,
        depth.window,
        pre.Q,
        max_disparity=60,
        matcher="test",
        unit="mm",
        window_sizes=(3,),
    )
    thin = types.SimpleNamespace(
        candidates=(horizontal_line(7, 58, 3), detection.candidates[1]), rejections=()
    )
    literal = filter_3d(thin, far, pre, Parameters(border_offset=0.0))
    assert [c.id for c in literal.kept] == [] and {
        r.test for r in literal.rejections if r.subject_id == 7
    } == {DEPTH_TEST, THICKNESS_TEST}
    result = filter_3d(thin, far, pre, Parameters())
    assert [c.id for c in result.kept] == [7] and [c.id for c in result.removed] == [2]
    m = result.measurement(7)
    assert np.allclose(m.z_stereo_cm, 1000.0) and np.allclose(m.thickness_cm, 3.0)
    assert np.allclose(m.upper_threshold_cm, 3.25) and np.allclose(
        m.z_upper_cm[0], 1000 * 2.0 / 1.75 + depth_resolution(1000 * 2.0 / 1.75, 3000.0)
    )


@pytest.mark.parametrize("unit", ["cm", "m"])
def test_units_are_converted_not_assumed(unit):
    reference = filter_3d(*scene("mm"), Parameters())
    other = filter_3d(*scene(unit), Parameters())
    assert [c.id for c in other.kept] == [c.id for c in reference.kept]
    for a, b in zip(reference.measurements, other.measurements, strict=True):
        assert np.allclose(a.z_stereo_cm, b.z_stereo_cm) and np.allclose(
            a.thickness_cm, b.thickness_cm
        )
        assert np.allclose(a.upper_threshold_cm, b.upper_threshold_cm)


def test_thresholds_follow_the_parameters():
    detection, depth, pre = scene()
    assert [
        c.id for c in filter_3d(detection, depth, pre, Parameters(w_min=1.2, w_max=3.0)).kept
    ] == [3]
    lenient = Parameters(min_depth_agreement=0.3, min_thickness_agreement=0.3)
    assert [c.id for c in filter_3d(detection, depth, pre, lenient).kept] == [1, 3, 4]


def test_missing_disparities_fail_and_the_centre_median_bridges_gaps():
    detection, depth, pre = scene()
    disparity = depth.disparity.copy()
    disparity[100:111, 60:64] = (
        np.nan
    )  # a 4-point hole in the line's centre: 1D median of 5 fills it
    disparity[100:111, 200:300] = np.nan  # a long one it cannot fill
    holed = DepthEstimate.from_arrays(
        disparity,
        depth.valid,
        depth.window,
        pre.Q,
        max_disparity=60,
        matcher="test",
        unit="mm",
        window_sizes=(3,),
    )
    m = measure_line(detection.candidates[0], holed, pre, Parameters())
    assert m.depth_agreement == pytest.approx((301 - 104) / 301, abs=1e-9)
    assert np.isfinite(m.centre_disparity[10:14]).all()
    assert np.isnan(m.centre_disparity[160:240]).all()
    assert m.thickness_agreement < 0.75 and not m.kept


def test_depth_resolution_is_one_disparity_step():
    fb = 3000.0
    for z in (50.0, 200.0, 1000.0):
        assert z + depth_resolution(z, fb) == pytest.approx(fb / (fb / z - 1.0))  # eq. 19
    assert depth_resolution(3000.0, fb) == np.inf
    assert np.isnan(depth_resolution(np.nan, fb))


def test_pair_thickness_is_eq_62():
    cal = StereoCalibration.ideal((100, 100), 500.0, 30.0, unit="mm")
    pairs = np.array([[10.0, 20.0, 10.0, 30.0], [50.0, 50.0, 56.0, 58.0]])
    assert np.allclose(
        pair_thickness_cm(pairs, np.array([15.0, 30.0]), cal.Q, 0.1),
        [10 * 30.0 / 15.0 * 0.1, 10 * 30.0 / 30.0 * 0.1],
    )


def test_running_median_matches_a_loop_per_curve():
    rng = np.random.default_rng(5)
    counts = [1, 2, 7, 30]
    values = rng.normal(size=sum(counts))
    values[rng.random(values.size) < 0.3] = np.nan
    values[3:6] = np.nan  # a window of the 7-point curve with nothing in it
    got = running_nanmedian(values, counts, 5)
    start = 0
    for n in counts:
        curve = values[start : start + n]
        padded = np.pad(curve, 2, mode="edge")
        for i in range(n):
            window = padded[i : i + 5]
            expected = np.nanmedian(window) if np.isfinite(window).any() else np.nan
            assert np.isclose(got[start + i], expected, equal_nan=True), (n, i)
        start += n
    assert np.array_equal(running_nanmedian(values, counts, 1), values, equal_nan=True)


def test_the_perceivable_distance_follows_the_pair_direction():
    pairs = np.array(
        [
            [10.0, 10.0, 20.0, 10.0],
            [10.0, 10.0, 10.0, 16.0],
            [10.0, 10.0, 13.0, 13.0],
            [10.0, 10.0, 12.0, 16.0],
            [5.0, 5.0, 5.0, 5.0],
        ]
    )
    assert np.allclose(grid_steps(pairs), [[1, 0], [0, 1], [1, 1], [1 / 3, 1], [1, 0]])
    cal = StereoCalibration.ideal((100, 100), 500.0, 30.0, unit="mm")
    d = np.full(len(pairs), 10.0)
    horizontal = pixel_distance_cm(pairs[:, :2], d, cal.Q, 0.1)
    along = pixel_distance_cm(pairs[:, :2], d, cal.Q, 0.1, grid_steps(pairs))
    assert np.allclose(horizontal, 0.3)  # b / d = 3 cm / 10
    assert np.allclose(along, 0.3 * np.array([1, 1, np.sqrt(2), np.hypot(1 / 3, 1), 1]))


def test_a_diagonal_pair_is_measured_in_its_own_pixel_steps():
    """A pair at 45 degrees, 6 px apart in x and y: its length moves in diagonal steps (Fig. 87
    rounds offsets).

    At 2.59 m six diagonal steps are 2.2 cm, the first length the grid can
    give at or above Wmax = 2 cm; eq. 63's horizontal neighbour would put
    the threshold at 8 horizontal steps (2.07 cm) and reject every pair.
    """
    detection, depth, pre = scene()
    xs = np.arange(60, 240)
    b1 = np.column_stack([xs, xs - 40])
    b2 = b1 + [6, -6]
    pairs = np.column_stack([b1, b2]).astype(float)
    fit = BorderFit(np.pi / 4, (0.0, 0.0, 0.0), 0.0, (0.0, 1.0))
    line = LineCandidate(
        id=9,
        border1=b1,
        border2=b2,
        fit1=fit,
        fit2=fit,
        pairs=pairs,
        centre=(pairs[:, :2] + pairs[:, 2:]) / 2,
        thickness_px=np.full(len(xs), np.hypot(6, 6)),
    )
    z_cm = (2.2 / 6) * F / np.sqrt(2)
    disparity = np.full((H, W), F * 3.0 / z_cm, np.float32)
    flat = DepthEstimate.from_arrays(
        disparity,
        depth.valid,
        depth.window,
        pre.Q,
        max_disparity=60,
        matcher="test",
        unit="mm",
        window_sizes=(3,),
    )
    along = measure_line(line, flat, pre, Parameters(border_offset=0.0))
    literal = measure_line(
        line, flat, pre, Parameters(thickness_step="horizontal", border_offset=0.0)
    )
    assert np.allclose(along.thickness_cm, 2.2, rtol=1e-5) and np.allclose(
        literal.thickness_cm, 2.2, rtol=1e-5
    )
    assert np.allclose(along.upper_threshold_cm, 2.2, rtol=1e-5)
    assert np.allclose(literal.upper_threshold_cm, 8 * z_cm / F, rtol=1e-5)
    assert along.thickness_agreement == 1.0 and literal.thickness_agreement == 0.0
