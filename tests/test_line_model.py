"""The 3D model per line (pipeline.line_model): a cable's sag and nearest distance, ill-posed flags,
labels.

Cables are exact catenaries in a tilted vertical plane seen by TABLE 7's
rig (f = 491.25 px, B = 30 mm); their disparities get the matcher's
measured noise, so the fit is tested against exact truth.
"""

from __future__ import annotations

import math

import numpy as np
import pytest
from scipy.optimize import brentq

from pipeline.calibration import StereoCalibration
from pipeline.line_model import MATCHER_SIGMA_PX, epipolar_share, fit_line_model
from pipeline.parameters import Parameters

F, B = 491.25, 30.0  # px, mm
RIG = StereoCalibration.ideal((1920, 1080), F, B, unit="mm")


def catenary(start_mm, end_mm, sag_mm, count=600):
    """Points of a catenary hanging between two points (mm) with ``sag_mm`` below the chord's
    midpoint."""
    start, end = np.asarray(start_mm, float), np.asarray(end_mm, float)
    t = np.linspace(-1.0, 1.0, count)
    # the chord, then y (down in the camera frame, gravity here) by a catenary with the sag at t = 0
    x_half = np.linalg.norm((end - start)[[0, 2]]) / 2.0
    c = brentq(
        lambda c: c * (math.cosh(x_half / c) - 1.0) - sag_mm, x_half / 50.0, 1e9
    )  # c (cosh - 1) = sag
    drop = c * (np.cosh(t * x_half / c) - 1.0) - c * (
        math.cosh(x_half / c) - 1.0
    )  # 0 at the ends, -sag mid
    points = start[None] + (t[:, None] + 1.0) / 2.0 * (end - start)[None]
    points[:, 1] -= drop  # y is down: the middle hangs lower (larger y)
    chord = start[None] + (t[:, None] + 1.0) / 2.0 * (end - start)[None]
    true_sag = float(np.max(np.linalg.norm(points - chord, axis=1)))
    return points, true_sag


def observe(points_mm, noise_px=0.0, seed=0, trusted_share=1.0):
    """Centre pixels, noisy disparities and the trusted mask of 3D points seen by the ideal rig."""
    rng = np.random.default_rng(seed)
    cx, cy = -RIG.Q[0, 3], -RIG.Q[1, 3]
    x, y, z = points_mm.T
    centre = np.column_stack([F * x / z + cx, F * y / z + cy])
    d = F * B / z + rng.normal(0.0, noise_px, len(z))
    trusted = rng.uniform(size=len(z)) < trusted_share
    return centre, d, trusted


def test_a_synthetic_cable_gives_its_sag_and_nearest_distance():
    params = Parameters()
    points, true_sag = catenary((-1500.0, -900.0, 3500.0), (1800.0, -1300.0, 5200.0), 300.0)
    true_nearest = float(np.linalg.norm(points, axis=1).min()) / 1000.0
    centre, d, trusted = observe(points, MATCHER_SIGMA_PX["variable_window_sad"], seed=3)
    model = fit_line_model(centre, d, trusted, RIG.Q, 0.001, params)
    assert model is not None and not model.flags
    assert model.sag_m == pytest.approx(true_sag / 1000.0, rel=0.1)
    assert model.nearest_m == pytest.approx(true_nearest, rel=0.02)
    lo, hi = model.nearest_interval_m
    assert (
        lo < true_nearest < hi and hi - lo < 0.25 * true_nearest
    )  # calibrated for correlated errors
    # the fitted curve lies on the cable: model points within 1.5 % of their depth of the true
    # catenary
    curve = model.points(200) * 1000.0
    gaps = np.min(np.linalg.norm(curve[:, None, :] - points[None, ::3, :], axis=2), axis=1)
    assert np.percentile(gaps / curve[:, 2], 95) < 0.015
    # per-point sigma follows Z = f B / d: farther points are less certain
    assert model.point_sigma_m[-1] > model.point_sigma_m[0] > 0
    assert model.label().startswith(f"{model.nearest_m:.2f} m +- ")


def test_noise_free_disparities_give_the_exact_plane():
    points, _ = catenary((-1000.0, -500.0, 2000.0), (1200.0, -700.0, 2600.0), 150.0)
    centre, d, trusted = observe(points)
    model = fit_line_model(centre, d, trusted, RIG.Q, 0.001, Parameters())
    np.testing.assert_allclose(model.fitted_disparity, d, atol=1e-6)
    assert model.disparity_residual_px < 1e-6
    assert model.nearest_m == pytest.approx(
        float(np.linalg.norm(points, axis=1).min()) / 1000.0, rel=1e-3
    )


def test_a_horizontal_line_is_flagged_and_shown_as_a_range():
    params = Parameters()
    points, _ = catenary(
        (-1500.0, -800.0, 4000.0), (1500.0, -800.0, 4000.0), 20.0
    )  # level, little sag
    centre, d, trusted = observe(points, 0.25, seed=1)
    assert epipolar_share(centre, params.epipolar_angle_limit) > 0.9
    model = fit_line_model(centre, d, trusted, RIG.Q, 0.001, params)
    assert model.ill_posed and "epipolar direction" in model.flags[0]
    assert model.label().endswith("m ?") and "-" in model.label()
    # its range is never narrower than the one its width in pixels allows (eq. 54-57)
    wide = fit_line_model(centre, d, trusted, RIG.Q, 0.001, params, expected_range_m=(2.0, 9.0))
    ray = math.hypot(800.0, 4000.0) / 4000.0  # depth to distance at its nearest point (x = 0)
    assert wide.nearest_interval_m == pytest.approx((2.0 * ray, 9.0 * ray), rel=1e-3)
    assert wide.label() == f"{2.0 * ray:.2g}-{9.0 * ray:.2g} m ?"
    # a steep line of the same cable is trusted
    steep = points[:, [1, 0, 2]]
    centre, d, trusted = observe(steep, 0.25, seed=1)
    assert not fit_line_model(centre, d, trusted, RIG.Q, 0.001, params).flags


def test_a_spur_at_another_distance_is_flagged_and_its_range_reaches_the_cable():
    """Generated 640x360 seed 629: a cable at 3.2 m whose final line began with a short spur off
    the wire, matched at 0.9 m; the plane's tilt across the bend fitted both (residual 0.14 px), so
    the line was trusted at 0.99 m (interval 0.84-1.20 m)."""
    from pipeline.line_model import MAX_RESIDUAL_PX

    params = Parameters()
    points, _ = catenary((-1500.0, 400.0, 3200.0), (-300.0, 600.0, 3500.0), 20.0, count=85)
    true_nearest = float(np.linalg.norm(points, axis=1).min()) / 1000.0
    centre, d, trusted = observe(points, 0.1, seed=4)
    cable = fit_line_model(centre, d, trusted, RIG.Q, 0.001, params)
    assert not cable.flags and cable.nearest_m == pytest.approx(true_nearest, rel=0.03)
    # 10 points of a spur 50 px before the cable's first point and 25 px across, at 1 m
    along = (centre[-1] - centre[0]) / np.linalg.norm(centre[-1] - centre[0])
    spur = centre[0] - (50 + np.arange(10, 0, -1))[:, None] * along + 25 * along[::-1] * [-1, 1]
    joined = np.vstack([spur, centre])
    d_joined = np.concatenate([np.full(10, F * B / 1000.0), d])
    model = fit_line_model(joined, d_joined, np.ones(len(joined), bool), RIG.Q, 0.001, params)
    assert model.disparity_residual_px < MAX_RESIDUAL_PX  # the tilted plane fits both
    assert model.nearest_m < 0.5 * true_nearest  # the spur sets the nearest point
    assert len(model.flags) == 1 and "two distances" in model.flags[0]
    lo, hi = model.nearest_interval_m
    assert lo <= model.nearest_m and hi >= true_nearest  # the range reaches the cable


def test_weak_disparity_support_is_flagged_and_too_little_gives_no_model():
    params = Parameters()
    points, _ = catenary((-800.0, -900.0, 3000.0), (-200.0, 900.0, 3300.0), 40.0)
    centre, d, trusted = observe(points, 0.25, seed=2, trusted_share=0.3)
    model = fit_line_model(centre, d, trusted, RIG.Q, 0.001, params)
    assert any("left-right check" in flag for flag in model.flags)
    assert model.support == pytest.approx(trusted.mean())
    assert fit_line_model(centre[:5], d[:5], trusted[:5], RIG.Q, 0.001, params) is None


def _true_centre_curves(pair, step_px=1.0):
    """Each visible run of each generated line: centre pixels every ``step_px``, their true 3D
    points (mm)."""
    for line in pair.lines:
        for run in line.visible_runs():
            xy, xyz = line.points_left[run], line.polyline[run]
            arc = np.concatenate([[0.0], np.cumsum(np.linalg.norm(np.diff(xy, axis=0), axis=1))])
            t = np.arange(0.0, arc[-1], step_px)
            yield (
                np.column_stack([np.interp(t, arc, xy[:, k]) for k in range(2)]),
                np.column_stack([np.interp(t, arc, xyz[:, k]) for k in range(3)]),
            )


@pytest.mark.slow
def test_the_95_percent_interval_covers_93_to_97_percent_of_generated_lines():
    """Generated 640x360 scenes (seeds 601-640, not the calibration's 501-530), the matcher's own
    disparities along each true centre curve (only the tiles they touch are matched): the model's
    interval must hold the true nearest distance of 93-97 % of the trusted lines (about 100; with
    half as many one line moves the coverage by 2 %)."""
    from pipeline.depth import estimate_depth
    from pipeline.preprocessing import preprocess_pair
    from pipeline.synthetic import SceneConfig, generate_pair

    params = Parameters()
    inside, widths = [], []
    for seed in range(601, 641):
        pair = generate_pair(seed, SceneConfig(image_size=(640, 360)))
        pre = preprocess_pair(pair.left_rgb, pair.right_rgb, pair.calibration, params, None, True)
        depth = estimate_depth(pre, params)
        h, w = depth.shape
        for centre, xyz in _true_centre_curves(pair):
            px = np.rint(centre).astype(int)
            seen = (px[:, 0] >= 0) & (px[:, 0] < w) & (px[:, 1] >= 0) & (px[:, 1] < h)
            centre, xyz, px = centre[seen], xyz[seen], px[seen]
            if len(centre) < 10:
                continue
            rows, cols = px[:, 1], px[:, 0]
            d, valid = depth.disparity_map[rows, cols], depth.valid_map[rows, cols]
            model = fit_line_model(centre, d, valid, pre.Q, 0.001, params)
            if model is None or model.flags:
                continue
            truth = float(np.linalg.norm(xyz, axis=1).min()) / 1000.0
            lo, hi = model.nearest_interval_m
            inside.append(lo <= truth <= hi)
            widths.append((hi - lo) / truth)
    coverage = float(np.mean(inside))
    print(
        f"\n{len(inside)} trusted lines: coverage "
        f"{coverage:.1%}, median width {np.median(widths):.1%}"
    )
    assert len(inside) >= 80
    assert 0.93 <= coverage <= 0.97


def _wires(xs, shift, width=3, size=(200, 160), seed=0):
    """A textured-free sky with dark vertical wires at ``xs`` (left view); the right view is the
    left
    moved ``shift`` px to the left (every wire at the same true disparity)."""
    h, w = size[1], size[0]
    rng = np.random.default_rng(seed)
    left = np.full((h, w), 180.0) + rng.normal(0.0, 1.0, (h, w))
    for x in xs:
        left[:, x : x + width] = 90.0
    right = np.roll(left, -shift, axis=1)
    centre = np.column_stack(
        [np.full(h - 20, xs[0] + (width - 1) / 2.0), np.arange(10, h - 10, dtype=float)]
    )
    return left, right, centre


def test_a_match_on_a_parallel_wire_is_flagged_and_its_range_reaches_the_far_distance():
    """Two wires 10 px apart, both at 1 px of disparity: matching the right view's other wire gives
    11 px;
    the left view matches itself 10 px along the rows as well, so the line is flagged and its
    interval
    reaches the distance of the 1 px left over. The true match, and a lone wire at 11 px, are
    trusted."""
    from pipeline.line_model import TWIN_RATIO, twin_ratio

    params = Parameters()
    left, right, centre = _wires((120, 110), 1)
    ratio, remaining = twin_ratio(left, right, centre, np.full(len(centre), 11.0), 3.0)
    assert ratio < TWIN_RATIO and remaining == pytest.approx(1.0)
    z_mm = F * B / 11.0
    pts = np.column_stack(
        [np.zeros(len(centre)), (centre[:, 1] - 80) * z_mm / F, np.full(len(centre), z_mm)]
    )
    c, d, trusted = observe(pts)
    model = fit_line_model(c, d, trusted, RIG.Q, 0.001, params, twin=(ratio, remaining))
    assert model.flags and "parallel wire" in model.flags[-1]
    lo, hi = model.nearest_interval_m
    assert hi >= 0.99 * F * B / 1.0 / 1000.0 and lo <= z_mm / 1000.0  # up to the distance of 1 px
    # the true match (1 px: the shift would overlap the wire) and a lone wire at 11 px are not twins
    assert math.isnan(twin_ratio(left, right, centre, np.ones(len(centre)), 3.0)[0])
    lone_left, lone_right, lone_centre = _wires((120,), 11)
    ratio, _ = twin_ratio(lone_left, lone_right, lone_centre, np.full(len(lone_centre), 11.0), 3.0)
    assert ratio > 5 * TWIN_RATIO
    assert not fit_line_model(c, d, trusted, RIG.Q, 0.001, params, twin=(ratio, 0.0)).flags


def test_the_far_line_matched_on_its_neighbour_is_flagged_on_a_generated_pair():
    """Generated 640x360 pair, seed 4: a line at 6.7 m (0.7 px of disparity) whose right-view match
    is the
    parallel wire 8 px away (measured at 0.6 m) was reported as trusted; it is flagged now, with the
    reason, and its interval holds the true distance."""
    import dataclasses

    from annotations.depth_errors import line_depth_errors
    from pipeline.run import run_pipeline
    from pipeline.synthetic import SceneConfig, generate_pair

    pair = generate_pair(4, SceneConfig(image_size=(640, 360)))
    params = dataclasses.replace(Parameters(), verification="off")
    result = run_pipeline(pair.left_rgb, pair.right_rgb, pair.calibration, params, rectified=True)
    errors = line_depth_errors(
        result.lines, pair.instance_mask_left, pair.depth_left, result.preprocessing.Q
    )
    far = [e for e in errors if e.true_nearest_m > 5.0]
    assert far, "the pair's far line is detected"
    for e in far:
        assert e.nearest_m < 0.5 * e.true_nearest_m  # the wrong match: far off
        assert e.flagged and any("parallel wire" in f for f in e.flags)
        assert e.inside, (e.interval_m, e.true_nearest_m)
