"""Stages: one StrEnum of the names records hold; every line stage has .lines and .rejections."""

from __future__ import annotations

import dataclasses
import json

import pytest

from annotations.run_records import line_stage_results
from pipeline import detection_2d, filtering_3d, growing, merging, verification
from pipeline.parameters import Parameters
from pipeline.run import LINE_STAGES, MONO_STAGES, STAGES, run_mono, run_pipeline
from pipeline.stages import LineStageResult, Stage
from pipeline.synthetic import SceneConfig, generate_pair


def test_the_enum_lists_the_stages_in_the_order_they_run_under_the_names_records_hold():
    assert tuple(Stage) == STAGES
    assert set(LINE_STAGES) <= set(Stage) and set(MONO_STAGES) <= set(Stage)
    modules = {
        detection_2d.STAGE: "2D detection",
        verification.STAGE_2D: "2D verification",
        filtering_3d.STAGE: "3D filtering",
        verification.STAGE_3D: "3D verification",
        merging.STAGE: "merging",
        growing.STAGE: "growing",
    }
    for member, name in modules.items():
        assert isinstance(member, Stage) and member == name and f"{member}" == name
        assert json.dumps({"stage": member}) == json.dumps({"stage": name})  # files do not change
    groups = {f.metadata["stage"] for f in dataclasses.fields(Parameters)}
    assert groups - {"verification"} <= set(Stage)
    with pytest.raises(ValueError):
        Stage("2d detection")


@pytest.fixture(scope="module")
def result():
    pair = generate_pair(4, SceneConfig(image_size=(480, 270)))
    return run_pipeline(
        pair.left_rgb, pair.right_rgb, pair.calibration, Parameters(), rectified=True
    )


def test_every_line_stage_result_gives_its_lines_and_rejections_the_same_way(result):
    lines = result.stage_lines()
    results = line_stage_results(result)
    assert list(lines) == list(LINE_STAGES) == list(results)
    assert results[Stage.MERGING] is result.merging and results[Stage.GROWING] is result.growing
    total = 0
    for stage, stage_result in results.items():
        assert isinstance(stage_result, LineStageResult)
        assert stage_result.lines == lines[stage]
        total += len(stage_result.rejections)
        assert {Stage(r.stage) for r in stage_result.rejections} <= {stage}  # named by their stage
    assert result.detection_2d.lines == result.detection_2d.candidates
    assert result.filtering_3d.lines == result.filtering_3d.kept and total > 0


def test_the_monocular_result_has_the_same_interface():
    pair = generate_pair(4, SceneConfig(image_size=(480, 270)))
    mono = run_mono(pair.left_rgb, Parameters())
    assert mono.verification_2d.lines == mono.lines == mono.stage_lines()[Stage.VERIFICATION_2D]
    assert isinstance(mono.detection_2d, LineStageResult)
