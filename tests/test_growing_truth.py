"""Growing (3.2.7) keeps a correct line correct and keeps growing it where it should: hand-built
scenes with exact truth, each the shape of a case measured on the generated validation scenes.

A far wire (disparity 1.5 px) ends where a second dark bar near its depth continues it at a
slight angle (the pole it hangs from, seed 2507 at 1920x1080: 415 px grown down the pole, the line
false). eq. 68's fixed tol of 1 px lets every step onto the bar; the tol from the line's own
disparities does not. The fit merging and growing share (:mod:`pipeline.line_disparity`) is
checked on exact polynomials.
"""

from __future__ import annotations

import numpy as np
import pytest
from line_scene import Curve, candidate, render
from test_growing_refusals import on_band

from pipeline.growing import grow_lines
from pipeline.line_disparity import line_disparity, robust_polyfit
from pipeline.parameters import Parameters

PARAMS = Parameters()
FIXED_TOL = PARAMS.replace(growth_min_disparity_tol=PARAMS.growth_disparity_tol)


def grow(scene, line, params):
    return grow_lines([line], scene.depth, scene.features, scene.preprocessed, params)


@pytest.fixture(scope="module")
def wire_ending_at_a_bar():
    """A 3 px wire at disparity 1.5 ending at x = 300; a 2 px bar at disparity 2.3 (0.8 px
    nearer, within eq. 68's 1 px) continues it from there, 4 degrees steeper. No disparity on
    the sky."""
    wire = Curve(y=lambda x: 100 + 0 * x, x0=-10, x1=300, width=3, disparity=1.5)
    bar = Curve(y=lambda x: 100 + 0.07 * (x - 300), x0=300, x1=490, width=2, disparity=2.3)
    scene = render([wire, bar])
    scene.disparity[~(scene.masks[0] | scene.masks[1])] = np.nan
    return scene, candidate(wire, 60, 200, 1)


def test_a_far_wire_stops_where_a_bar_near_its_depth_continues_it(wire_ending_at_a_bar):
    scene, line = wire_ending_at_a_bar
    result = grow(scene, line, PARAMS)
    (grown,) = result.lines
    assert on_band(grown, scene.masks[0]) >= 0.95
    assert 280 <= grown.centre[:, 0].max() <= 310  # grew to the wire's end, not onto the bar
    steps = result.records[0].steps
    # exact disparities: tol is the smallest, so the range is 1.5 +- 0.5 at every step
    low, high = 1.5 - PARAMS.growth_min_disparity_tol, 1.5 + PARAMS.growth_min_disparity_tol
    assert all(s.disparity_range == pytest.approx((low, high), abs=0.05) for s in steps)
    stop = next(r for r in result.rejections if "end" in r.detail and r.test != "line length")
    assert stop.test == "catheter disparity"
    assert stop.measured == pytest.approx(2.3, abs=0.05)


def test_a_fixed_tol_of_one_pixel_runs_onto_the_bar(wire_ending_at_a_bar):
    scene, line = wire_ending_at_a_bar
    result = grow(scene, line, FIXED_TOL)
    (grown,) = result.lines
    # measured: grown along the bar to the image border (x = 479), 0.65 of the line on the
    # wire's band
    assert on_band(grown, scene.masks[0]) < 0.9
    assert grown.centre[:, 0].max() > 400


def test_robust_polyfit_recovers_the_line_through_wrong_matches():
    """The fit merging (degree 2) and growing (degree 1) share: exact polynomial, 20 % outliers."""
    rng = np.random.default_rng(3)
    u = np.arange(200.0)
    truth = 4.0 + 0.01 * u - 2e-5 * u**2
    d = truth.copy()
    wrong = rng.choice(len(u), 40, replace=False)
    d[wrong] += rng.uniform(3, 8, len(wrong))  # an occluder's nearer disparities
    d[::17] = np.nan
    fit = robust_polyfit(u, d, 2, 1.0)
    assert fit is not None
    assert np.max(np.abs(fit(u) - truth)) < 1e-9
    assert fit.sigma == pytest.approx(0.0, abs=1e-9)
    assert robust_polyfit(u[:2], d[:2], 1, 1.0) is None


def test_line_disparity_is_the_plane_along_the_line():
    x = np.arange(0.0, 300.0)
    centres = np.stack([x, 50 + 0.3 * x], axis=1)
    d = 2.0 + 0.02 * x
    d[100:130] = 9.0  # an occluder on the line
    plane = line_disparity(centres, d)
    assert plane is not None
    assert np.allclose(plane.at(np.array([[400.0, 170.0], [-50.0, 35.0]])), [10.0, 1.0])
