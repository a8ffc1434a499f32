"""Merging (3.2.6): what the segments' disparities can predict across a gap. Hand-built scenes
with exact truth (tests/line_scene.py)."""

from __future__ import annotations

import dataclasses

import numpy as np
import pytest
from line_scene import Curve, candidate, render

from pipeline.errors import ParameterError
from pipeline.locations import resource
from pipeline.merging import merge_lines
from pipeline.parameters import Parameters

PARAMS = Parameters()
LITERAL = Parameters.load(resource("presets", "dissertation.json"))
SLOPE = 0.1  # px of disparity per px along the wires


def straight(x):
    return 100 + 0.1 * x


@pytest.fixture(scope="module")
def two_wires_in_line():
    """Two wires on one straight image line, 220 px apart: the left one recedes to disparity 2 at
    its right end, the right one comes nearer from 2 on (different wires at different depths).
    A second-degree fit of both bows to about -0.7 px between them, so the sky seen through the
    gap (4 px) reads as an occluder nearer than expected."""
    left = Curve(y=straight, x0=-10, x1=130, width=6)
    right = Curve(y=straight, x0=350, x1=490, width=6)
    scene = render([left, right])
    cols = np.broadcast_to(np.arange(scene.disparity.shape[1]), scene.disparity.shape)
    on_left, on_right = scene.masks
    scene.disparity[on_left] = 2 - SLOPE * (cols[on_left] - 130)
    scene.disparity[on_right] = 2 + SLOPE * (cols[on_right] - 350)
    return scene, candidate(left, 20, 120, 1), candidate(right, 360, 460, 2)


def run(scene, lines, params):
    return merge_lines(lines, scene.depth, scene.features, scene.preprocessed, params)


def test_wires_whose_disparities_predict_nothing_in_front_do_not_merge(two_wires_in_line):
    scene, a, b = two_wires_in_line
    result = run(scene, [a, b], PARAMS)
    assert [line.id for line in result.lines] == [1, 2] and result.merges == ()
    (rejection,) = result.rejections
    assert rejection.test == "expected gap disparity"
    assert rejection.limit == 0.0
    # the fit's lowest point in the gap: -0.7 px (a least-squares quadratic through both)
    assert -2.0 < rejection.measured < 0.0


def test_the_published_merging_joins_them_through_the_sky(two_wires_in_line):
    scene, a, b = two_wires_in_line
    result = run(scene, [a, b], LITERAL)
    assert LITERAL.merge_gap_expectation == "any"
    # measured: one line, the gap's 4 px (the sky) read as nearer than expected (median 0.36 px,
    # below both wires' 2 px ends)
    assert result.merges == ((1, 2),)
    record = result.records[0]
    assert record.gap_disparity == pytest.approx(4.0)
    assert record.expected_disparity < 1.0


def test_one_receding_wire_still_merges_across_a_gap():
    """One wire whose disparity falls linearly from 7.5 to 2.5 px, split by a nearer branch: the
    fit predicts the line across the gap, positive everywhere."""
    wire = Curve(y=straight, x0=-10, x1=490, width=6)
    branch = np.array([[222, -1], [246, -1], [262, 241], [238, 241]], dtype=np.float64)
    scene = render([wire], [(branch, 40.0)])
    cols = np.broadcast_to(np.arange(scene.disparity.shape[1]), scene.disparity.shape)
    on_wire = scene.masks[0]
    scene.disparity[on_wire] = 7.5 - 0.0111 * (cols[on_wire] - 20)
    a, b = candidate(wire, 20, 220, 1), candidate(wire, 265, 460, 2)
    result = run(scene, [a, b], PARAMS)
    assert result.merges == ((1, 2),)
    assert result.records[0].expected_disparity == pytest.approx(7.5 - 0.0111 * 222, abs=0.3)


def test_merge_gap_expectation_is_a_choice():
    with pytest.raises(ParameterError, match="merge_gap_expectation"):
        Parameters(merge_gap_expectation="behind")
    assert dataclasses.replace(PARAMS, merge_gap_expectation="any").merge_gap_expectation == "any"
