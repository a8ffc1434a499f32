"""The growth guard (verification after 3.2.7) on a generated scene with exact truth."""

from __future__ import annotations

import numpy as np
import pytest

from annotations.matching import score_stage
from pipeline.merging import ordered_pairs
from pipeline.parameters import Parameters
from pipeline.run import run_pipeline
from pipeline.synthetic import SceneConfig, generate_pair


@pytest.fixture(scope="module")
def scene():
    # validation seed where growing ran past the end of a wire onto a second one: its border
    # pairs widened from 3 to 16 px (steps at disparity 0: no eq. 70 width) and the grown line
    # fell under chapter 4's 90 % rule
    pair = generate_pair(2019, SceneConfig(image_size=(960, 540)))
    result = run_pipeline(
        pair.left_rgb, pair.right_rgb, pair.calibration, Parameters(), rectified=True
    )
    return pair, result


def test_growing_keeps_every_true_line_that_merging_found(scene):
    pair, result = scene
    merged = score_stage(result.merging.lines, pair.instance_mask_left)
    grown = score_stage(result.growing.lines, pair.instance_mask_left)
    assert merged.TP >= 2
    assert set(merged.detected_line_ids) <= set(grown.detected_line_ids)
    assert grown.FP <= merged.FP


def test_growing_refuses_the_step_that_widened_onto_the_second_wire(scene):
    """Growing (not the guard after it) stops the end: its border pairs stay within
    growth_max_widening times the line's own width at that end (before: 3 -> 16 px)."""
    _, result = scene
    params = result.params
    stops = [r for r in result.growing.rejections if r.test == "border width"]
    assert all(r.measured > r.limit for r in stops)
    before = {line.id: line for line in result.merging.lines}
    for record in result.growing.records:
        if record.line_id not in before or not len(record.added_pairs):
            continue
        own = ordered_pairs(before[record.line_id])
        width = np.linalg.norm(own[:, 0:2] - own[:, 2:4], axis=1)
        m = min(params.growth_window, len(own) // 2)
        limit = params.growth_max_widening * max(np.median(width[:m]), np.median(width[-m:]))
        for step, added in zip(record.steps, _step_pairs(record), strict=True):
            # a step's mean border pair width is what the test reads
            assert step.width_measured <= limit + 1e-9
            assert np.mean(np.linalg.norm(added[:, 0:2] - added[:, 2:4], axis=1)) <= limit + 1.0


def _step_pairs(record):
    """The pairs each step added, in the order of ``record.steps``."""
    out, k = [], 0
    for step in record.steps:
        n = len(step.catheter_path)
        out.append(record.added_pairs[k : k + n])
        k += n
    return out


def test_the_guard_no_longer_cuts_line_ends(scene):
    _, result = scene
    assert not [r for r in result.growing.rejections if r.test == "width of the grown line"]
