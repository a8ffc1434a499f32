"""The growth guard (verification after 3.2.7) on a generated scene with exact truth."""

from __future__ import annotations

import numpy as np
import pytest

from annotations.matching import score_stage
from pipeline.merging import ordered_pairs
from pipeline.parameters import Parameters
from pipeline.run import run_pipeline
from pipeline.synthetic import SceneConfig, generate_pair
from pipeline.verification import WIDENING_TEST


@pytest.fixture(scope="module")
def scene():
    # validation seed where growing ran past the end of a wire onto a second one: its border
    # pairs widened from 3 to 16 px and the grown line fell under chapter 4's 90 % rule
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


def test_grown_ends_are_cut_where_their_border_pairs_widen(scene):
    _, result = scene
    params = result.params
    cuts = [r for r in result.growing.rejections if r.test == WIDENING_TEST]
    assert cuts and all(r.measured > r.limit for r in cuts)
    before = {line.id: line for line in result.merging.lines}
    lines = {line.id: line for line in result.growing.lines}
    for record in result.growing.records:
        if record.new_id not in lines or record.line_id not in before:
            continue
        own = ordered_pairs(before[record.line_id])
        width = np.linalg.norm(own[:, 0:2] - own[:, 2:4], axis=1)
        pairs = lines[record.new_id].pairs
        grown = np.linalg.norm(pairs[:, 0:2] - pairs[:, 2:4], axis=1)
        limit = params.verification_max_widening * max(
            np.median(width[:10]), np.median(width[-10:])
        )
        assert grown.max() <= max(limit, width.max()) + 1e-9
