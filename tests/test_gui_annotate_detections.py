"""Accepting detected lines as truth in the Annotate pane, and pre-annotating a project from a
run."""

from __future__ import annotations

import shutil

import cv2
import numpy as np
import pytest

pytest.importorskip("pytestqt")
from PySide6 import QtCore  # noqa: E402

from annotations.matching import detections_from_lines, score_stage  # noqa: E402
from annotations.project import open_project  # noqa: E402
from annotations.run_records import open_project_run  # noqa: E402
from annotations.runs import run_project  # noqa: E402
from tests.gui_support import shown_annotate_pane, synthetic_project  # noqa: E402

pytestmark = pytest.mark.gui


@pytest.fixture(scope="module")
def ran(tmp_path_factory):
    """A synthetic stereo project with exact truth, run once; the pipeline results of its pairs."""
    folder = tmp_path_factory.mktemp("detections") / "project"
    project = synthetic_project(folder)
    results = {}
    run_project(project, on_pair=lambda pair_id, result, _: results.setdefault(pair_id, result))
    return folder, results


@pytest.fixture
def pane(qtbot, tmp_path, ran):
    folder = tmp_path / "project"
    shutil.copytree(ran[0], folder)
    truth = open_project(folder).truth_path("pair_001")
    for path in (truth, truth.with_name("pair_001_mask.png")):
        path.unlink(missing_ok=True)  # pair_001 is not annotated yet
    pane = shown_annotate_pane(qtbot, folder, (1000, 700))
    yield pane
    pane.document.close()


def test_checked_detections_become_truth_lines_in_one_undo_step(qtbot, pane, ran):
    document = pane.document
    result = ran[1]["pair_001"]
    document.set_current_pair("pair_001")
    assert not document.truth("pair_001").lines
    document.set_result("pair_001", result)
    pane.side_tabs.setCurrentWidget(pane.detections)
    pane.view.fit()
    qtbot.wait(30)
    detections = detections_from_lines(result.growing.lines, document.truth("pair_001").shape)
    assert len(detections) >= 2 and pane.detections.list.count() == len(detections)
    # a click with the Select tool on a detected line checks it
    pane._set_tool("select")
    first = detections[0]
    ys, xs = np.divmod(first.pixels, document.truth("pair_001").shape[1])
    k = len(xs) // 2
    qtbot.mouseClick(
        pane.view.viewport(),
        QtCore.Qt.MouseButton.LeftButton,
        pos=pane.view.pixel_to_widget(float(xs[k]), float(ys[k])),
    )
    assert pane.detections.checked_rows() == [0]
    pane.detections.check_new()
    assert pane.detections.checked_rows() == list(range(len(detections)))
    steps = len(document.history("pair_001").states)
    qtbot.keyClick(pane.view.viewport(), QtCore.Qt.Key.Key_A)
    truth = document.truth("pair_001")
    assert len(truth.lines) == len(detections)
    assert len(document.history("pair_001").states) == steps + 1
    # scored against the accepted truth the run's lines are all correct, and they cover it
    score = score_stage(detections, truth)
    assert len(detections) == score.TP and score.FP == 0
    union = np.zeros(truth.shape, bool).ravel()
    for d in detections:
        union[d.pixels] = True
    accepted = truth.instance_mask().ravel() != 0

    # the same pixels up to drawing: each side lies within one pixel of the other
    def within_a_pixel_of(mask):
        grown = cv2.dilate(mask.reshape(truth.shape).astype(np.uint8), np.ones((3, 3), np.uint8))
        return grown.ravel() != 0

    assert (accepted & ~within_a_pixel_of(union)).sum() <= 0.01 * accepted.sum()
    assert (union & ~within_a_pixel_of(accepted)).sum() <= 0.01 * union.sum()
    np.testing.assert_array_equal(pane.layer.instance, truth.instance_mask())
    rows = [pane.detections.list.item(r).text() for r in range(pane.detections.list.count())]
    assert all(row.endswith("on truth") for row in rows)
    # accepting them again adds nothing; one Ctrl+Z takes them all back
    pane.detections.check_new()
    pane.detections._check_all(True)
    pane.detections.accept()
    assert document.truth("pair_001") == truth
    pane.undo()
    assert not document.truth("pair_001").lines


def test_preannotate_fills_pairs_without_truth_and_adds_only_new_lines_on_request(qtbot, pane, ran):
    document = pane.document
    files = pane.files
    before = document.truth("pair_000")
    assert files.run_names() == ["default"]
    made = files.preannotate("default")
    assert sorted(made.truths) == ["pair_001"] and made.skipped["pair_000"] == "already annotated"
    expected = len(ran[1]["pair_001"].growing.lines)
    assert len(document.truth("pair_001").lines) == made.added["pair_001"] == expected
    assert document.truth("pair_000") == before
    assert document.save_all() == {}
    assert open_project(document.folder).load_truth("pair_001") == document.truth("pair_001")
    # with annotated pairs included, pair_000 gains lines for the 2D detections that miss its truth
    # only
    result = ran[1]["pair_000"]
    detections = detections_from_lines(result.detection_2d.candidates, before.shape)
    false_positives = score_stage(detections, before).FP
    assert false_positives >= 2
    made = files.preannotate("default", "2D detection", include_annotated=True)
    after = document.truth("pair_000")
    assert 1 <= made.added["pair_000"] <= false_positives  # overlapping candidates give one line
    assert len(after.lines) == len(before.lines) + made.added["pair_000"]
    assert after.lines[: len(before.lines)] == before.lines
    assert score_stage(detections, after).FP == 0  # every candidate is now on the truth
    record = open_project_run(open_project(document.folder), "default")
    assert record is not None and set(record.done()) == {"pair_000", "pair_001"}
