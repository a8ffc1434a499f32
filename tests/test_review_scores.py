"""Verification scores in run records and in the review (issue 13): stored, read strictly,
worded."""

from __future__ import annotations

import html
import json
import shutil
from types import SimpleNamespace

import numpy as np
import pytest
from scoring_scene import SHAPE, candidate, two_line_truth

from annotations.explanations import pair_items
from annotations.metrics import evaluate_pair
from annotations.run_records import (
    PAIR_VERSION,
    load_pair_run,
    open_project_run,
    pair_run_from_result,
    save_pair_run,
    stage_scores,
)
from annotations.runs import run_project
from pipeline.errors import FileFormatError
from pipeline.lines import Rejection
from pipeline.verification import Verification


def _verification(stage, candidates, scores, threshold):
    ids = np.array([c.id for c in candidates])
    scores = np.asarray(scores, float)
    kept = tuple(c for c, s in zip(candidates, scores, strict=True) if s >= threshold)
    rejections = tuple(
        Rejection(
            stage,
            "candidate",
            c.id,
            "verification",
            float(s),
            threshold,
            np.zeros((0, 2), np.int32),
            f"removed by verification, score {s:.2f} < {threshold:.2f}",
        )
        for c, s in zip(candidates, scores, strict=True)
        if s < threshold
    )
    removed = tuple(c for c in candidates if c not in kept)
    return Verification(
        stage, kept, removed, rejections, ids, scores, np.zeros((len(ids), 0)), threshold
    )


def verified_result():
    """2D: candidate 1 on true line 1 (2D score 0.12 < 0.40: removed), 5 on line 2 (0.90), 2 and 3
    false (0.55; 0.20: removed); 3D verification keeps 5 (0.8) and removes 2 (0.3 < 0.5); merging
    joins nothing, growing keeps 5."""
    c1, c5, c2 = candidate(1, 10, 10, 100), candidate(5, 30, 10, 100), candidate(2, 45, 10, 40)
    c3 = candidate(3, 45, 60, 90)  # false, 2D score 0.20: removed by 2D verification
    v2 = _verification("2D verification", (c1, c5, c2, c3), (0.12, 0.90, 0.55, 0.20), 0.40)
    v3 = _verification("3D verification", (c5, c2), (0.80, 0.30), 0.50)
    empty = np.zeros(SHAPE, np.int32)
    stages = {
        "2D detection": (c1, c5, c2, c3),
        "2D verification": v2.kept,
        "3D filtering": v2.kept,
        "3D verification": v3.kept,
        "merging": v3.kept,
        "growing": v3.kept,
    }
    return SimpleNamespace(
        features=SimpleNamespace(
            edge_map_initial=empty.astype(bool), labels_initial=empty, labels=empty
        ),
        detection_2d=SimpleNamespace(lines=(c1, c5, c2, c3), rejections=()),
        verification_2d=v2,
        filtering_3d=SimpleNamespace(lines=v2.kept, rejections=()),
        verification_3d=v3,
        merging=SimpleNamespace(lines=v3.kept, rejections=()),
        growing=SimpleNamespace(lines=v3.kept, rejections=()),
        stage_lines=lambda: dict(stages),
    )


def test_each_stage_keeps_its_lines_scores_through_the_record(tmp_path):
    run = pair_run_from_result("pair_000", verified_result())
    scores = {r.stage: (dict(r.scores), r.threshold) for r in run.stages}
    assert scores["2D detection"] == ({1: 0.12, 5: 0.90, 2: 0.55, 3: 0.20}, 0.40)
    assert scores["2D verification"] == ({5: 0.90, 2: 0.55}, 0.40)
    assert scores["3D filtering"] == (
        {5: 0.80, 2: 0.30},
        0.50,
    )  # 3D verification's score from here on
    assert scores["growing"] == ({5: 0.80}, 0.50)
    path = save_pair_run(run, tmp_path)
    doc = json.loads(path.read_text())
    assert doc["version"] == PAIR_VERSION == 2 and doc["stages"][0]["threshold"] == 0.40
    back = load_pair_run(path)
    assert [(dict(r.scores), r.threshold) for r in back.stages] == [
        (dict(r.scores), r.threshold) for r in run.stages
    ]


def test_version_1_records_still_read_and_bad_scores_are_refused(tmp_path):
    path = save_pair_run(pair_run_from_result("pair_000", verified_result()), tmp_path)
    doc = json.loads(path.read_text())
    old = json.loads(json.dumps(doc))
    old["version"] = 1
    for stage in old["stages"]:
        stage.pop("threshold")
        for line in stage["lines"]:
            line.pop("score")
    path.write_text(json.dumps(old))
    back = load_pair_run(path)
    assert all(not r.scores and r.threshold is None for r in back.stages)
    assert [len(r.detections) for r in back.stages] == [4, 2, 2, 1, 1, 1]
    cases = (
        (
            lambda d: d["stages"][1]["lines"][0].update(score=1.5),
            r"stages\[1\]\.lines\[0\]\.score: must lie in \[0, 1\]",
        ),
        (
            lambda d: d["stages"][0].update(threshold="high"),
            r"stages\[0\]\.threshold: must be a finite number",
        ),
    )
    for change, where in cases:
        bad = json.loads(json.dumps(doc))
        change(bad)
        path.write_text(json.dumps(bad))
        with pytest.raises(FileFormatError, match=rf"pair_000\.json: {where}"):
            load_pair_run(path)


def test_review_items_carry_the_score_and_say_verification_removed_them():
    run = pair_run_from_result("p", verified_result())
    truth = two_line_truth("p")
    items = pair_items(evaluate_pair(run, truth), run, truth.line_masks())
    by = {(i.stage, i.kind, i.ident): i for i in items}
    lost = by[("growing", "FN", 1)]  # line 1: its only candidate scored 0.12 at 2D verification
    assert "lost at 2D verification: removed by verification, score 0.12 < 0.40" in html.unescape(
        lost.text
    )
    assert lost.score == pytest.approx(0.12)
    fp = by[("2D detection", "FP", 2)]
    assert fp.score == pytest.approx(0.55)
    assert "removed by verification, score 0.30 < 0.50 at 3D verification" in html.unescape(fp.text)
    assert "verification score 0.55 (threshold 0.40)" in fp.text
    # where the removal already gives the line's score, it is not said twice
    removed = html.unescape(by[("2D detection", "FP", 3)].text)
    assert "removed by verification, score 0.20 < 0.40 at 2D verification" in removed
    assert removed.count("0.20") == 1 and by[("2D detection", "FP", 3)].score == pytest.approx(0.20)
    assert by[("growing", "TP", 5)].score == pytest.approx(0.80)
    assert not [k for k in by if k[0] == "2D detection" and k[1] == "FN"]  # both lines found in 2D


def test_merged_lines_take_their_weakest_candidates_score():
    result = verified_result()
    c5, c2 = candidate(5, 30, 10, 100), candidate(2, 45, 10, 40)
    merged = candidate(40, 30, 10, 100, sources=(5, 2))
    result.merging = SimpleNamespace(lines=(merged,), rejections=())
    assert stage_scores(result)["merging"] == ({40: 0.30}, 0.50)
    assert c5.id in stage_scores(result)["3D verification"][0]
    assert c2.id not in result.stage_lines()["3D verification"]


def test_a_real_run_stores_the_pipelines_verification_scores(tmp_path):
    """A run of the default pipeline (verification on) on a generated pair: the record holds the
    very
    scores and thresholds of the result's Verification stages."""
    from pipeline.run import run_pipeline
    from tests.gui_support import synthetic_project

    project = synthetic_project(tmp_path / "p", seeds=(2,))
    results = {}

    def detector(left, right, calibration, params, **kw):
        results["r"] = run_pipeline(left, right, calibration, params, **kw)
        return results["r"]

    record = run_project(project, "default", detector=detector)
    stored = {r.stage: r for r in record.load_pair("pair_000").stages}
    v2, v3 = results["r"].verification_2d, results["r"].verification_3d
    assert v2.enabled and len(v2.ids) > 3
    expected = dict(zip(v2.ids.tolist(), v2.scores.tolist(), strict=True))
    assert dict(stored["2D detection"].scores) == pytest.approx(expected)
    assert stored["2D detection"].threshold == pytest.approx(v2.threshold)
    kept3 = {c.id for c in v3.kept}
    assert set(stored["3D verification"].scores) == kept3
    assert stored["3D verification"].threshold == pytest.approx(v3.threshold)
    assert open_project_run(project, "default").load_pair("pair_000").stages[0].scores


@pytest.fixture(scope="module")
def scored_project(tmp_path_factory):
    from tests.gui_support import synthetic_project

    folder = tmp_path_factory.mktemp("scored") / "project"
    run_project(synthetic_project(folder), "default")
    return folder


@pytest.mark.gui
def test_review_pane_shows_sorts_and_filters_scores(qtbot, scored_project, tmp_path):
    pytest.importorskip("pytestqt")
    from PySide6 import QtCore

    from gui.qt.run_selector import RunLoader
    from tests.gui_support import shown_main_window

    folder = tmp_path / "project"
    shutil.copytree(scored_project, folder)
    window = shown_main_window(qtbot, tmp_path, (1400, 900))
    try:
        assert window.open_project(folder)
        loader = RunLoader.of(window.document)
        qtbot.waitUntil(lambda: not loader.busy and loader.pending is None, timeout=60_000)
        review = window.review_pane
        window.tabs.setCurrentWidget(review)
        review.refresh()
        review.kind_filter.setCurrentText("FP")
        columns = review.model.columns
        assert "Score" in columns and review.score_filter.isEnabled()
        rows = review.visible_items()
        assert len(rows) > 5 and all(i.score is not None for i in rows)
        stored = {}
        for pid in window.document.pair_ids:
            for r in open_project_run(window.document.project, "default").load_pair(pid).stages:
                stored.update({(pid, r.stage, k): v for k, v in r.scores.items()})
        assert all(i.score == stored[(i.pair_id, i.stage, i.ident)] for i in rows)
        review.errors.sortByColumn(columns.index("Score"), QtCore.Qt.SortOrder.DescendingOrder)
        shown = [i.score for i in review.visible_items()]
        assert shown == sorted(shown, reverse=True)
        assert review.proxy.index(0, columns.index("Score")).data() == f"{shown[0]:.3f}"
        review.score_filter.setValue(0.05)
        review.score_max_filter.setValue(0.5)
        assert [i.score for i in review.visible_items()] == [s for s in shown if 0.05 <= s <= 0.5]
        assert 0 < len(review.visible_items()) < len(shown)
        review.step(1)
        assert "score" in review.detail.text()
        window.grab().save(str(tmp_path / "review_scores.png"))
    finally:
        RunLoader.of(window.document).wait()
        window.document.close()
