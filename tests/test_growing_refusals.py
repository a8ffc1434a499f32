"""Growing (3.2.7) refuses steps that leave the line: hand-built scenes with exact truth.

Two wires meet; the line must stop at its own wire's end instead of running on along the other
one. The dissertation preset (the literal method) runs on, as measured below.
"""

from __future__ import annotations

import json

import cv2
import numpy as np
import pytest
from line_scene import Curve, candidate, render

from pipeline.errors import FileFormatError, ParameterError
from pipeline.growing import grow_lines
from pipeline.locations import resource
from pipeline.parameters import Parameters

PARAMS = Parameters()
LITERAL = Parameters.load(resource("presets", "dissertation.json"))


def on_band(line, truth: np.ndarray) -> float:
    """Share of the line's pixels on the truth's 5 px band (chapter 4: >= 0.9 is correct)."""
    band = cv2.dilate(
        truth.astype(np.uint8), cv2.getStructuringElement(cv2.MORPH_ELLIPSE, (11, 11))
    )
    return float(band[line.mask(truth.shape)].astype(bool).mean())


def pair_widths(pairs: np.ndarray) -> np.ndarray:
    return np.linalg.norm(pairs[:, 0:2] - pairs[:, 2:4], axis=1)


def grow(scene, line, params):
    return grow_lines([line], scene.depth, scene.features, scene.preprocessed, params)


@pytest.fixture(scope="module")
def wires_lying_together():
    """A 4 px wire ending at x = 300; a second one crosses it at x = 220 at a shallow angle and
    touches it below its end. Disparity 0 everywhere (far wires): no step has a predicted width
    (eq. 70), so only the line's own width can tell the union of the two from the line."""
    a = Curve(y=lambda x: 100 + 0 * x, x0=-10, x1=300, width=4, disparity=0.0)
    b = Curve(y=lambda x: 104 + 0.05 * (x - 300), x0=200, x1=490, width=4, disparity=0.0)
    scene = render([a, b])
    scene.disparity[:] = 0.0
    return scene, candidate(a, 60, 160, 1)


def test_a_step_whose_borders_widen_onto_a_second_wire_is_refused(wires_lying_together):
    scene, line = wires_lying_together
    result = grow(scene, line, PARAMS)
    (grown,) = result.lines
    assert np.isnan(result.records[0].real_world_thickness)  # no disparity: no eq. 70 width
    assert on_band(grown, scene.masks[0]) >= 0.99
    assert 200 <= grown.centre[:, 0].max() <= 305  # grew towards the end, not past it
    stop = next(r for r in result.rejections if r.test == "border width")
    assert stop.measured > stop.limit == pytest.approx(PARAMS.growth_max_widening * 4, abs=0.5)
    assert pair_widths(result.records[0].added_pairs).max() <= stop.limit + 1.0


def test_the_literal_method_runs_onto_the_second_wire(wires_lying_together):
    scene, line = wires_lying_together
    result = grow(scene, line, LITERAL)
    # measured: 0.86 of the line on the first wire's band, added border pairs up to 9.5 px wide,
    # grown to x = 337, past the wire's end
    assert on_band(result.lines[0], scene.masks[0]) < 0.9
    assert pair_widths(result.records[0].added_pairs).max() > 2 * 4


@pytest.fixture(scope="module")
def nearer_wire_at_a_junction():
    """A 6 px wire at disparity 5 ending at x = 300 where a second wire crosses it, its disparity
    rising 0.06 px per px beyond the junction (nearer and nearer); no disparity on the sky.
    Each step along the second wire changes the disparity by about 1.2 px, within the eq. 68
    range re-centred on the steps before it."""
    a = Curve(y=lambda x: 100 + 0 * x, x0=-10, x1=300, width=6, disparity=5.0)
    b = Curve(y=lambda x: 100 + 0.15 * (x - 300), x0=200, x1=490, width=6, disparity=5.0)
    scene = render([a, b])
    cols = np.broadcast_to(np.arange(scene.disparity.shape[1]), scene.disparity.shape)
    on_b = scene.masks[1]
    scene.disparity[on_b] = np.maximum(5 + 0.06 * (cols[on_b] - 300), 1)
    scene.disparity[~(scene.masks[0] | on_b)] = np.nan
    return scene, candidate(a, 60, 160, 1)


def test_the_disparity_range_comes_from_the_line_itself(nearer_wire_at_a_junction):
    scene, line = nearer_wire_at_a_junction
    result = grow(scene, line, PARAMS)
    (grown,) = result.lines
    assert on_band(grown, scene.masks[0]) >= 0.9
    assert grown.centre[:, 0].max() <= 330
    steps = result.records[0].steps
    # the line's own disparity 5 at every step, +- its exact disparities' tol (the smallest, 0.5):
    # the range does not follow the steps
    tol = PARAMS.growth_min_disparity_tol
    assert all(s.disparity_range == pytest.approx((5 - tol, 5 + tol), abs=0.05) for s in steps)
    assert all(5 - tol <= s.disparity <= 5 + tol for s in steps)
    assert "catheter disparity" in [r.test for r in result.rejections]


def test_the_literal_range_drifts_along_the_nearer_wire(nearer_wire_at_a_junction):
    scene, line = nearer_wire_at_a_junction
    result = grow(scene, line, LITERAL)
    (grown,) = result.lines
    # measured: the range follows the steps from 5 to 11.6 px; 0.64 of the line on the first wire
    assert on_band(grown, scene.masks[0]) < 0.9
    assert max(s.disparity for s in result.records[0].steps) > 10


@pytest.mark.parametrize("value", [0.5, -1.0, float("nan")])
def test_growth_max_widening_is_off_or_a_ratio_of_at_least_one(value):
    with pytest.raises(ParameterError, match="growth_max_widening"):
        Parameters(growth_max_widening=value)


def test_growth_disparity_reference_is_a_choice():
    with pytest.raises(ParameterError, match="growth_disparity_reference"):
        Parameters(growth_disparity_reference="steps")


def test_a_parameters_file_with_the_retired_guard_width_still_loads(tmp_path):
    """verification_max_widening (the guard's cut, replaced by growth_max_widening) is skipped."""
    path = Parameters(growth_max_widening=3.0).save(tmp_path / "old.json")
    doc = json.loads(path.read_text())
    doc["parameters"]["verification_max_widening"] = 2.0
    path.write_text(json.dumps(doc))
    assert Parameters.load(path) == Parameters(growth_max_widening=3.0)
    doc["parameters"]["no_such_parameter"] = 1
    path.write_text(json.dumps(doc))
    with pytest.raises(FileFormatError, match="no_such_parameter"):
        Parameters.load(path)
