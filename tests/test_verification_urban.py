"""The shipped model on urban scenes (trees through the lines, branches beside them, close and
twisted conductors) it never saw, scored by chapter 4 against the generator's exact truth."""

from __future__ import annotations

import pytest

from annotations.run_records import pair_run_from_result
from annotations.run_scoring import score
from pipeline.parameters import Parameters
from pipeline.run import run_pipeline
from pipeline.synthetic import SceneConfig, generate_pair

SEEDS = (4200, 4201, 4202, 4203, 4204, 4205)  # urban, 960x540: no training or tuning used them
pytestmark = pytest.mark.slow  # six 960x540 pairs through the pipeline twice


@pytest.fixture(scope="module")
def summaries():
    config = SceneConfig(image_size=(960, 540), clutter="urban")
    items = {"off": [], "on": []}
    for seed in SEEDS:
        pair = generate_pair(seed, config)
        for name, params in (("off", Parameters(verification="off")), ("on", Parameters())):
            result = run_pipeline(
                pair.left_rgb, pair.right_rgb, pair.calibration, params, rectified=True
            )
            items[name].append(
                (pair_run_from_result(f"seed_{seed}", result), pair.instance_mask_left)
            )
    return {
        name: score(name, runs, truth_source="synthetic").summaries[-1]
        for name, runs in items.items()
    }


def test_the_shipped_model_removes_most_false_lines_of_urban_scenes_and_keeps_half_the_lines(
    summaries,
):
    off, on = summaries["off"], summaries["on"]
    assert off.P == on.P and on.P >= 10
    # measured with the rebuilt model: 8 of 12 lines at 0.50 false per image (off: 5 of 12 at
    # 50.2, growing corrupts lines in clutter); the old model 10 of 12 at 0.83
    assert on.FPPI <= 2.0 and on.FPPI <= 0.05 * off.FPPI
    assert on.TPR >= 0.5 and on.TP >= off.TP
