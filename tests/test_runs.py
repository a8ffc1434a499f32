"""Runs of a project: saving what scoring needs, reading it strictly, scoring it, the report."""

import csv
import json

import numpy as np
import pytest
from scoring_scene import SHAPE, FakeDetector, fake_result, two_line_truth

from annotations.metrics import evaluate_pair
from annotations.project import ProjectStore, create_project, open_project
from annotations.report import report_run, write_report
from annotations.run_records import (
    load_pair_run,
    open_project_run,
    pair_run_from_result,
    save_pair_run,
)
from annotations.run_scoring import evaluate_run, project_pair_source
from annotations.runs import run_project
from pipeline.calibration import StereoCalibration
from pipeline.errors import Cancelled, FileFormatError, InputError
from pipeline.parameters import Parameters
from pipeline.progress import CancelToken


def _project(tmp_path, n=3, truth=True):
    project = create_project(
        tmp_path / "proj", "scoring", StereoCalibration.ideal((SHAPE[1], SHAPE[0]), 100.0, 30.0)
    )
    store = ProjectStore(project)
    for i in range(n):
        left = np.full(SHAPE + (3,), i, np.uint8)
        project = store.add_pair(
            f"pair_{i:03d}",
            left,
            left.copy(),
            truth=two_line_truth(f"pair_{i:03d}") if truth else None,
        )
    return project


def test_pair_record_round_trip_is_exact(tmp_path):
    run = pair_run_from_result("pair_000", fake_result())
    back = load_pair_run(save_pair_run(run, tmp_path))
    assert back.shape == run.shape and [s.stage for s in back.stages] == [
        s.stage for s in run.stages
    ]
    for a, b in zip(run.stages, back.stages, strict=True):
        assert [d.id for d in a.detections] == [d.id for d in b.detections]
        assert all(
            np.array_equal(x.pixels, y.pixels) and x.source_ids == y.source_ids
            for x, y in zip(a.detections, b.detections, strict=True)
        )
        assert [(r.test, r.subject_id, r.measured) for r in a.rejections] == [
            (r.test, r.subject_id, r.measured) for r in b.rejections
        ]
        assert all(
            np.array_equal(x.pixels, y.pixels)
            for x, y in zip(a.rejections, b.rejections, strict=True)
        )
    assert np.array_equal(back.evidence.labels_initial, run.evidence.labels_initial)
    truth = two_line_truth()
    assert evaluate_pair(back, truth) == evaluate_pair(run, truth)
    assert (tmp_path / "pair_000_lines.png").is_file() and (
        tmp_path / "pair_000_3d_filtering.png"
    ).is_file()


@pytest.mark.parametrize(
    "change, where, problem",
    [
        (
            lambda d: d["stages"][0]["lines"][0].update(pixels=10**6),
            r"stages\[0\]\.lines\[0\]\.pixels",
            "do not fit",
        ),
        (lambda d: d["stages"][1]["lines"].pop(), r"stages\[1\]\.lines", "the lines hold"),
        (
            lambda d: d["stages"][0]["rejections"][0].update(test=3),
            r"stages\[0\]\.rejections\[0\]\.test",
            "string",
        ),
        (lambda d: d.update(version=9), "version", "newer"),
        (lambda d: d.update(arrays="gone.npz"), "arrays", "missing"),
    ],
)
def test_pair_record_strict_reading(tmp_path, change, where, problem):
    path = save_pair_run(pair_run_from_result("pair_000", fake_result()), tmp_path)
    doc = json.loads(path.read_text())
    change(doc)
    path.write_text(json.dumps(doc))
    with pytest.raises(FileFormatError, match=rf"pair_000\.json: {where}: .*{problem}"):
        load_pair_run(path)


def test_run_project_scores_and_reports(tmp_path):
    project = _project(tmp_path)
    detector = FakeDetector()
    record = run_project(project, "r1", detector=detector)
    assert record.done() == ("pair_000", "pair_001", "pair_002") and len(detector.calls) == 3
    project = open_project(project.folder)
    assert project.run("r1").folder == "runs/r1"
    run_project(project, "r1", detector=detector)
    assert len(detector.calls) == 3, "pairs already done must not run again"
    evaluation = evaluate_run(project, "r1")
    expected = [
        evaluate_pair(
            pair_run_from_result(f"pair_{i:03d}", fake_result(i)), two_line_truth()
        ).counts
        for i in range(3)
    ]
    assert [e.counts for e in evaluation.evaluations] == expected
    s2, s3 = evaluation.summaries[:2]
    assert (s2.P, s2.TP, s2.FP, s2.images) == (6, 3, 9, 3)
    assert (s3.TP, s3.FP, s3.TN, s3.N) == (3, 3, 6, 9)
    assert pytest.approx(3 / 9) == s3.FPR and s2.FPPI == 3 and s2.FPPEL == 3
    fate = {f.line_id: f for f in evaluation.evaluations[0].line_fates}
    assert fate[1].lost_at is None and "cut apart" in fate[2].reason
    page = report_run(project, evaluation, "r1")
    folder = page.parent
    assert folder == project.folder / "runs" / "r1" / "report"
    rows = list(csv.reader((folder / "table3_2d_detection.csv").open()))
    assert rows[0] == ["Image pair", "P", "TP", "FP"] and rows[1] == ["pair_000", "2", "1", "3"]
    rows = list(csv.reader((folder / "table5_3d_filtering.csv").open()))
    assert rows[0] == ["Image pair", "P", "N", "TP", "FP", "TN"] and rows[1] == [
        "pair_000",
        "2",
        "3",
        "1",
        "1",
        "2",
    ]
    summary = json.loads((folder / "summary.json").read_text())
    assert summary["format"] == "catenary.evaluation"
    assert (
        summary["stages"][1]["FPR"] == pytest.approx(1 / 3) and summary["stages"][0]["TPR"] == 0.5
    )
    assert summary["pairs"][0]["false_positives"][1] == {
        "candidate": 3,
        "on_truth": 0.0,
        "survived": ["2D detection"],
        "removed_at": "3D filtering",
        "removed_by": ["depth agreement"],
    }
    page_text = page.read_text()
    assert (
        "TABLE 6" in page_text
        and "cut apart" in page_text
        and "thumbnails/pair_002_growing.png" in page_text
    )
    thumb = _read_rgb(folder / "thumbnails" / "pair_000_2d_detection.png")
    assert thumb[10, 30, 1] > 100 and thumb[10, 30, 0] < 60  # TP green on line 1
    assert thumb[45, 20, 0] > 100 and thumb[45, 20, 1] < 60  # FP red
    assert thumb[30, 100, 2] > 100 and thumb[30, 100, 0] < 60  # missed line 2 blue
    assert (folder / "confusion.png").is_file() and (folder / "attribution.csv").is_file()
    assert list(csv.reader((folder / "made_false.csv").open())) == [
        ["Image pair", "stage", "line", "source candidates", "on truth"]
    ]


def _read_rgb(path):
    from pipeline.fileio import read_image

    return read_image(path)


def test_failed_pairs_and_missing_truth_are_listed(tmp_path):
    project = _project(tmp_path, n=3)
    run_project(project, detector=FakeDetector(fail={1}))
    record = open_project_run(open_project(project.folder))
    assert (
        record.status("pair_001").status == "failed"
        and "too dark" in record.status("pair_001").error
    )
    with pytest.raises(
        InputError, match=r"pairs the run failed on: pair_001 \(the left image is too dark\)"
    ):
        evaluate_run(open_project(project.folder))
    evaluation = evaluate_run(open_project(project.folder), skip_missing=True)
    assert [e.pair_id for e in evaluation.evaluations] == ["pair_000", "pair_002"]
    assert evaluation.skipped == (("pair_001", "no result in the run"),)
    bare = _project(tmp_path / "b", n=2, truth=False)
    run_project(bare, detector=FakeDetector())
    with pytest.raises(InputError, match="pairs without ground truth: pair_000, pair_001"):
        evaluate_run(open_project(bare.folder))


def test_cancel_keeps_the_pairs_done(tmp_path):
    project = _project(tmp_path, n=3)
    token = CancelToken()
    with pytest.raises(Cancelled):
        run_project(project, detector=FakeDetector(cancel_after=1, token=token), cancel=token)
    assert open_project_run(open_project(project.folder)).done() == ("pair_000",)


def test_other_parameters_need_a_rerun(tmp_path):
    project = _project(tmp_path, n=1)
    run_project(project, detector=FakeDetector())
    with pytest.raises(InputError, match="made with other parameters"):
        run_project(
            open_project(project.folder), params=Parameters(min_cc_size=5), detector=FakeDetector()
        )
    record = run_project(
        open_project(project.folder),
        params=Parameters(min_cc_size=5),
        rerun=True,
        detector=FakeDetector(),
    )
    assert record.load_parameters().min_cc_size == 5


def test_report_without_thumbnails(tmp_path):
    project = _project(tmp_path, n=1)
    run_project(project, detector=FakeDetector())
    evaluation = evaluate_run(open_project(project.folder))
    page = write_report(evaluation, tmp_path / "rep")
    assert page.is_file() and not (tmp_path / "rep" / "thumbnails").exists()
    rgb, truth, run = project_pair_source(open_project(project.folder))("pair_000")
    assert rgb.shape == SHAPE + (3,) and sorted(truth) == [1, 2] and run.pair_id == "pair_000"


def test_run_file_is_read_strictly_and_keeps_unknown_fields(tmp_path):
    project = _project(tmp_path, n=2)
    run_project(project, pair_ids=["pair_000"], detector=FakeDetector())
    path = project.folder / "runs" / "default" / "run.json"
    doc = json.loads(path.read_text())
    doc["host"] = "rig-pc"
    doc["pairs"][0]["gpu"] = False
    path.write_text(json.dumps(doc))
    run_project(open_project(project.folder), detector=FakeDetector())
    again = json.loads(path.read_text())
    assert (
        again["host"] == "rig-pc" and again["pairs"][0]["gpu"] is False and len(again["pairs"]) == 2
    )
    again["pairs"][1]["status"] = "maybe"
    path.write_text(json.dumps(again))
    with pytest.raises(
        FileFormatError, match=r"run\.json: pairs\[1\]\.status: must be \"done\" or \"failed\""
    ):
        open_project_run(open_project(project.folder))
