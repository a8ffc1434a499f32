"""Runs side by side (annotations.run_catalog), their comparison (run_compare), the error words
(explanations) and review marks: headless."""

from __future__ import annotations

import dataclasses
import json

import numpy as np
import pytest

from annotations.explanations import pair_items
from annotations.matching import Detection
from annotations.metrics import EdgeEvidence, PairRun, StageRecord, evaluate_pair, summarise
from annotations.review_marks import load_marks, save_marks
from annotations.run_catalog import (
    check_new_run,
    latest_run,
    load_run_results,
    parameters_summary,
    project_runs,
    run_for,
)
from annotations.run_compare import compare_evaluations, compare_runs
from annotations.run_records import open_project_run
from annotations.runs import run_project
from pipeline.errors import FileFormatError, InputError
from pipeline.parameters import Parameters
from tests.gui_support import synthetic_project

OTHER = Parameters().replace(canny_nonedge_fraction=0.97)


@pytest.fixture(scope="module")
def two_runs(tmp_path_factory):
    """A two-pair synthetic project with runs 'default' (TABLE 7) and 'sparse' (x = 0.97: few
    edges)."""
    folder = tmp_path_factory.mktemp("catalog") / "project"
    project = synthetic_project(folder)
    run_project(project, "default")
    run_project(project, "sparse", OTHER)
    from annotations.project import open_project

    return open_project(folder)


def test_runs_are_listed_side_by_side_and_new_parameters_get_a_new_run(two_runs):
    runs = project_runs(two_runs)
    assert [r.name for r in runs] == ["default", "sparse"]
    assert [(r.done, r.failed) for r in runs] == [(2, 0), (2, 0)]
    assert runs[0].summary == "TABLE 7 defaults" and runs[1].summary == "x=0.97"
    assert "2/2 pairs" in runs[1].label(2) and "x=0.97" in runs[1].label(2)
    assert latest_run(two_runs).name == "sparse"
    assert run_for(two_runs, "default", Parameters()).name == "default"
    choice = run_for(two_runs, "default", OTHER)  # a run with these parameters exists
    assert (choice.name, choice.new) == ("sparse", False)
    third = Parameters().replace(canny_low_ratio=0.3)
    choice = run_for(two_runs, "default", third)
    assert choice.new and choice.name == "run-2" and "other parameters" in choice.reason
    with pytest.raises(InputError, match="other parameters"):
        check_new_run(two_runs, "default", third)
    check_new_run(two_runs, "run-2", third)
    with pytest.raises(InputError, match="run name"):
        check_new_run(two_runs, "bad name!", third)


def test_loaded_run_equals_its_records_and_scores(two_runs):
    heard = []
    loaded = load_run_results(
        two_runs, "default", first=["pair_001"], on_pair=lambda p, r, e, err: heard.append((p, err))
    )
    assert heard == [("pair_001", None), ("pair_000", None)]
    record = open_project_run(two_runs, "default")
    for pid in two_runs.pair_ids:
        truth = two_runs.load_truth(pid)
        expected = evaluate_pair(record.load_pair(pid), truth)
        assert loaded.evaluations[pid].counts == expected.counts
        assert loaded.evaluations[pid].line_fates == expected.line_fates


def test_compare_runs_reports_counts_and_lines_whose_fate_changed(two_runs):
    comparison = compare_runs(two_runs, "default", "sparse")
    a, b = load_run_results(two_runs, "default"), load_run_results(two_runs, "sparse")
    for mine, theirs in ((comparison.summaries_a, a), (comparison.summaries_b, b)):
        expected = summarise([theirs.evaluations[p] for p in two_runs.pair_ids])
        assert [(s.stage, s.TP, s.FP, s.FN) for s in mine] == [
            (s.stage, s.TP, s.FP, s.FN) for s in expected
        ]
    for pid in two_runs.pair_ids:
        found_a = set(a.evaluations[pid].scores[-1].detected_line_ids)
        found_b = set(b.evaluations[pid].scores[-1].detected_line_ids)
        assert {c.line_id for c in comparison.lost if c.pair_id == pid} == found_a - found_b
        assert {c.line_id for c in comparison.gained if c.pair_id == pid} == found_b - found_a
    with pytest.raises(InputError, match="two different runs"):
        compare_runs(two_runs, "default", "default")
    with pytest.raises(InputError, match="no run"):
        compare_runs(two_runs, "default", "missing")


def _scene():
    """A 40x60 image with two horizontal true lines (rows 10 and 30), as masks."""
    shape = (40, 60)
    masks = {}
    for line_id, row in ((1, 10), (2, 30)):
        m = np.zeros(shape, bool)
        m[row - 1 : row + 2, 5:55] = True
        masks[line_id] = m
    return shape, masks


def _run(name: str, shape, detections) -> PairRun:
    evidence = EdgeEvidence(
        np.zeros(shape, bool), np.zeros(shape, np.int32), np.zeros(shape, np.int32)
    )
    return PairRun(name, shape, (StageRecord("2D detection", tuple(detections)),), evidence)


def test_a_line_lost_in_run_b_is_reported_with_its_stage():
    shape, masks = _scene()
    both = [Detection(1, np.flatnonzero(masks[1])), Detection(2, np.flatnonzero(masks[2]))]
    stray = np.zeros(shape, bool)
    stray[20, 5:40] = True
    only_first = [Detection(1, np.flatnonzero(masks[1])), Detection(3, np.flatnonzero(stray))]
    a = {"p": evaluate_pair(_run("p", shape, both), masks)}
    b = {"p": evaluate_pair(_run("p", shape, only_first), masks)}
    comparison = compare_evaluations("A", a, "B", b)
    assert [(c.line_id, c.found_in_a, c.found_in_b, c.lost_at) for c in comparison.changes] == [
        (2, True, False, "feature extraction")
    ]  # the evidence has no edge
    assert comparison.lost[0].change == "lost in B" and comparison.lost[0].reason
    delta = comparison.deltas[0]
    assert (delta.tp_a, delta.tp_b, delta.fp_a, delta.fp_b, delta.fn_a, delta.fn_b) == (
        2,
        1,
        0,
        1,
        0,
        1,
    )
    # the error words: one FP (the stray line, 35 px, centred on it) and one FN (line 2)
    items = pair_items(b["p"], _run("p", shape, only_first), masks)
    fp = [i for i in items if i.kind == "FP"]
    fn = [i for i in items if i.kind == "FN"]
    assert (
        [(i.ident, i.size) for i in fp] == [(3, 35)]
        and fp[0].centre == (22.0, 20.0)
        and fp[0].span == 34
    )
    assert [(i.ident, i.size) for i in fn] == [(2, int(masks[2].sum()))] and fn[0].centre == (
        29.5,
        30.0,
    )
    assert "lost at feature extraction" in fn[0].text and "on the truth band" in fp[0].text


def test_review_marks_round_trip_and_strict_reading(tmp_path):
    marks = {
        ("pair_000", "growing", "FP", 12): "reviewed",
        ("pair_001", "2D detection", "FN", 3): "ignored",
    }
    path = save_marks(tmp_path, marks)
    assert (
        load_marks(tmp_path) == marks
        and json.loads(path.read_text())["format"] == "catenary.review-marks"
    )
    assert load_marks(tmp_path / "none") == {}
    doc = json.loads(path.read_text())
    doc["marks"][1]["mark"] = "maybe"
    path.write_text(json.dumps(doc))
    with pytest.raises(FileFormatError, match=r"marks\[1\]\.mark.*reviewed, ignored"):
        load_marks(tmp_path)
    doc["version"] = 2
    path.write_text(json.dumps(doc))
    with pytest.raises(FileFormatError, match="newer"):
        load_marks(tmp_path)
    with pytest.raises(InputError, match="reviewed, ignored"):
        save_marks(tmp_path, {("p", "s", "FP", 1): "seen"})
    assert parameters_summary(Parameters()) == "TABLE 7 defaults"


def test_a_score_column_appears_when_the_records_carry_scores():
    """Verification scores (helper V's stage) reach the review items through StageRecord.scores."""
    shape, masks = _scene()
    run = _run(
        "p", shape, [Detection(1, np.flatnonzero(masks[1])), Detection(7, np.flatnonzero(masks[2]))]
    )
    evaluation = evaluate_pair(run, masks)
    assert all(i.score is None for i in pair_items(evaluation, run, masks))
    stages = tuple(
        StageRecord(r.stage, r.detections, r.rejections, {1: 0.25, 7: 0.9}) for r in run.stages
    )
    scored = dataclasses.replace(run, stages=stages)
    items = {i.ident: i.score for i in pair_items(evaluation, scored, masks) if i.kind == "TP"}
    assert items == {1: 0.25, 7: 0.9}
