"""The main window: pipeline runs through the worker, review numbers, failing saves, closing."""

from __future__ import annotations

import os

import numpy as np
import pytest

pytest.importorskip("pytestqt")
from PySide6 import QtCore, QtWidgets  # noqa: E402

from annotations.metrics import evaluate_pair, summarise  # noqa: E402
from annotations.run_records import pair_run_from_result, run_folder  # noqa: E402
from annotations.run_scoring import evaluate_run  # noqa: E402
from annotations.truth import load_truth  # noqa: E402
from gui.qt.app import MainWindow  # noqa: E402
from gui.qt.stage_views import STAGE_LAYER  # noqa: E402
from pipeline.outputs import read_lines_json  # noqa: E402
from tests.gui_support import shown_main_window, small_project, synthetic_project  # noqa: E402

pytestmark = pytest.mark.gui


@pytest.fixture
def window(qtbot, tmp_path):
    window = shown_main_window(qtbot, tmp_path, (1400, 900))
    yield window
    window.document.close()


@pytest.fixture(scope="module")
def stereo_folder(tmp_path_factory):
    folder = tmp_path_factory.mktemp("stereo") / "project"
    synthetic_project(folder)
    return folder


@pytest.fixture
def recorded(monkeypatch):
    """QMessageBox calls recorded instead of shown: (kind, title, text)."""
    calls = []

    def record(kind, answer=QtWidgets.QMessageBox.StandardButton.Ok):
        def box(parent, title, text, *args, **kwargs):
            calls.append((kind, title, text))
            return answer

        return box

    monkeypatch.setattr(QtWidgets.QMessageBox, "critical", record("critical"))
    monkeypatch.setattr(
        QtWidgets.QMessageBox,
        "warning",
        record("warning", QtWidgets.QMessageBox.StandardButton.Cancel),
    )
    monkeypatch.setattr(QtWidgets.QMessageBox, "information", record("information"))
    return calls


def stroke(qtbot, window, points):
    pane = window.annotate_pane
    window.tabs.setCurrentWidget(pane)
    pane.view.fit()
    qtbot.wait(10)
    viewport = pane.view.viewport()
    qtbot.mousePress(
        viewport, QtCore.Qt.MouseButton.LeftButton, pos=pane.view.pixel_to_widget(*points[0])
    )
    for p in points[1:]:
        qtbot.mouseMove(viewport, pos=pane.view.pixel_to_widget(*p))
    qtbot.mouseRelease(
        viewport, QtCore.Qt.MouseButton.LeftButton, pos=pane.view.pixel_to_widget(*points[-1])
    )


def run_all(qtbot, window):
    pane = window.pipeline_pane
    assert pane.run_all()
    assert pane.slot.busy
    qtbot.waitUntil(lambda: not pane.slot.busy, timeout=120_000)
    qtbot.wait(50)  # queued pairDone signals


def test_a_failing_save_shows_the_dialog_and_keeps_the_old_file(
    qtbot, window, tmp_path, recorded, monkeypatch
):
    small_project(tmp_path / "project")
    assert window.open_project(tmp_path / "project")
    document = window.document
    pair = document.current_pair
    stroke(qtbot, window, [(20, 30), (90, 35)])
    assert document.saver.flush(10)
    qtbot.waitUntil(lambda: not document.history(pair).dirty, timeout=5000)
    path = document.project.truth_path(pair)
    before = path.read_bytes()

    def no_space(src, dst):
        raise OSError(28, "No space left on device")

    real_replace = os.replace
    monkeypatch.setattr(os, "replace", no_space)
    stroke(qtbot, window, [(20, 80), (120, 85)])
    qtbot.waitUntil(lambda: any(kind == "critical" for kind, _, _ in recorded), timeout=5000)
    kind, title, text = next(r for r in recorded if r[0] == "critical")
    assert (
        title == "Annotations not saved"
        and "No space left on device" in text
        and "Traceback" not in text
    )
    assert path.read_bytes() == before  # the old file is intact
    assert len(load_truth(path).lines[0].strokes) == 1
    assert len(document.truth(pair).lines[0].strokes) == 2  # the stroke is kept in memory
    assert not [
        p for p in path.parent.iterdir() if p.name.endswith(".tmp")
    ]  # no temporary left behind
    # closing now asks before losing the unsaved stroke; Cancel keeps the window open
    window.close()
    assert any(kind == "warning" for kind, _, _ in recorded)
    assert window.isVisible()
    monkeypatch.setattr(os, "replace", real_replace)
    window.close()
    assert not window.isVisible()
    assert len(load_truth(path).lines[0].strokes) == 2  # saved on close once the disk works again


def test_bad_project_shows_a_plain_message(window, tmp_path, recorded):
    folder = tmp_path / "broken"
    folder.mkdir()
    (folder / "catenary-project.json").write_text(
        '{"format": "catenary.project", "version": 1, "pairs": 3}'
    )
    assert not window.open_project(folder)
    kind, title, text = recorded[-1]
    assert kind == "critical" and "catenary-project.json" in text and "Traceback" not in text


def test_run_through_the_worker_fills_every_stage_overlay(qtbot, window, stereo_folder, recorded):
    assert window.open_project(stereo_folder)
    pane = window.pipeline_pane
    window.tabs.setCurrentWidget(pane)
    seen = []
    pane.progress.valueChanged.connect(seen.append)
    run_all(qtbot, window)
    document = window.document
    assert set(document.results) == set(document.pair_ids)
    assert seen and max(seen) == 1000
    # each pair's lines JSON is written like `detect --project`'s, so depth errors can be scored
    folder = run_folder(document.project, document.run_name)
    assert all(
        read_lines_json(folder / p / "lines.json")["lines"] is not None for p in document.pair_ids
    )
    assert not [r for r in recorded if r[0] == "critical"], recorded
    left, _ = document.images(document.current_pair)
    for row in range(pane.stage_list.topLevelItemCount()):
        pane.stage_list.setCurrentItem(pane.stage_list.topLevelItem(row))
        view = pane.current_view()
        raster = pane.view.panel("left").rasters.get(STAGE_LAYER)
        assert raster is not None, view.title
        assert raster.rgba.shape[:2] == left.shape[:2]
        assert np.any(raster.rgba[..., :3] != left), view.title  # it drew something over the image
        assert pane.shown is not None and pane.shown.legend, view.title
        assert "Cannot draw" not in pane.legend.text(), pane.legend.text()
        assert pane.stage_list.topLevelItem(row).toolTip(1).endswith(" s"), (
            view.title
        )  # its stage's time
    # hovering a 2D rejection or candidate explains it
    pane.stage_list.setCurrentItem(pane.stage_list.topLevelItem(4))
    result = document.results[document.current_pair]
    target = (
        result.detection_2d.rejections[0].pixels[0]
        if result.detection_2d.rejections
        else result.detection_2d.candidates[0].centre[0]
    )
    assert pane.shown.hover("left", float(target[0]), float(target[1]))


def test_review_numbers_equal_annotations_results(qtbot, window, stereo_folder, recorded, tmp_path):
    assert window.open_project(stereo_folder)
    run_all(qtbot, window)
    document = window.document
    review = window.review_pane
    window.tabs.setCurrentWidget(review)
    review.refresh()
    expected = {
        p: evaluate_pair(pair_run_from_result(p, document.results[p]), document.truth(p))
        for p in document.pair_ids
    }
    shown = {}
    table = review.scores.table
    for row in range(table.rowCount()):
        cells = [table.item(row, c).text() for c in range(table.columnCount())]
        shown[(cells[0], cells[1])] = cells[2:]

    def text(v):
        return "—" if v is None else str(v)

    for pair_id, evaluation in expected.items():
        for c in evaluation.counts:
            assert shown[(pair_id, c.stage)] == [
                text(v) for v in (c.P, c.N, c.TP, c.FP, c.FN, c.TN)
            ]
    # totals are annotations' summaries, and the same as `catenary evaluate` on the run the GUI
    # saved
    on_disk = evaluate_run(document.project)
    for s, disk in zip(summarise(list(expected.values())), on_disk.summaries, strict=True):
        assert (s.P, s.TP, s.FP, s.FN, s.N, s.TN) == (
            disk.P,
            disk.TP,
            disk.FP,
            disk.FN,
            disk.N,
            disk.TN,
        )
        assert shown[("Total", s.stage)] == [text(v) for v in (s.P, s.N, s.TP, s.FP, s.FN, s.TN)]
    # the exported report is catenary evaluate's: same totals
    import json

    page = review.export_report(tmp_path / "report")
    summary = json.loads((page.parent / "summary.json").read_text())
    assert page.name == "index.html" and summary
    assert str(sum(s.FP for s in on_disk.summaries[:1])) in (page.read_text())
    # every FP / FN of the error list is one of annotations' and picking one centres the view on it
    fps = sum(c.FP for e in expected.values() for c in e.counts)
    fns = sum(c.FN for e in expected.values() for c in e.counts)
    items = review.visible_items()
    assert (
        len([i for i in items if i.kind == "FP"]) == fps
        and len([i for i in items if i.kind == "FN"]) == fns
    )
    if items:
        review.errors.setCurrentIndex(review.proxy.index(0, 0))
        item = review.selected
        assert item is not None and document.current_pair == item.pair_id
        centre = review.view.panel("left").viewbox.viewRect().center()
        assert (
            abs(centre.x() - 0.5 - item.centre[0]) < 2
            and abs(centre.y() - 0.5 - item.centre[1]) < 2
        )
        assert item.stage in review.detail.text()
    # clicking an error on the image selects it in the list and explains it
    fn = next((i for i in items if i.kind == "FN"), None) or items[0]
    review.stage_filter.setCurrentText(fn.stage)
    document.set_current_pair(fn.pair_id)
    review._draw_pair(fn.pair_id)
    if fn.kind == "FN":
        ys, xs = np.nonzero(document.truth(fn.pair_id).line_masks()[fn.ident])
    else:
        line = next(
            d for d in document.records[fn.pair_id].stage(fn.stage).detections if d.id == fn.ident
        )
        ys, xs = np.nonzero(line.mask(document.images(fn.pair_id)[0].shape[:2]))
    review.selected = None
    review._image_clicked("left", float(xs[len(xs) // 2]), float(ys[len(ys) // 2]))
    assert review.selected is not None and review.selected.pair_id == fn.pair_id
    assert review.selected.kind == fn.kind and review.selected.stage == fn.stage


def test_new_project_from_a_calibration_file(window, tmp_path, stereo_folder, recorded):
    assert window.new_project(tmp_path / "mine", stereo_folder / "calibration.yml")
    assert window.document.project.name == "mine" and window.document.calibration().unit == "mm"
    assert not window.new_project(
        tmp_path / "mine", stereo_folder / "calibration.yml"
    )  # already a project
    assert (
        recorded[-1][1] == "Cannot make the project"
        and "already holds a project" in recorded[-1][2]
    )


def test_recent_projects_and_window_state_are_remembered(qtbot, tmp_path):
    settings = QtCore.QSettings(str(tmp_path / "settings.ini"), QtCore.QSettings.Format.IniFormat)
    small_project(tmp_path / "project")
    first = MainWindow(settings)
    qtbot.addWidget(first)
    first.show()
    assert first.open_project(tmp_path / "project")
    first.tabs.setCurrentIndex(3)
    first.close()
    second = MainWindow(settings)
    qtbot.addWidget(second)
    assert second.tabs.currentIndex() == 3
    assert second._recent()[0] == str((tmp_path / "project").resolve())
    assert any(str(tmp_path / "project") in a.text() for a in second.recent_menu.actions())


def test_cancel_stops_the_run_and_the_ui_stays_usable(qtbot, window, stereo_folder, recorded):
    assert window.open_project(stereo_folder)
    pane = window.pipeline_pane
    window.tabs.setCurrentWidget(pane)
    assert pane.run_all()
    pane.cancel()
    qtbot.waitUntil(lambda: not pane.slot.busy, timeout=60_000)
    qtbot.wait(50)
    assert pane.progress_label.text() == "Run cancelled."
    assert len(window.document.results) < len(window.document.pair_ids)
    assert pane.run_button.isEnabled() and not pane.cancel_button.isEnabled()
    assert not [r for r in recorded if r[0] == "critical"]


def test_a_new_window_opens_no_larger_than_the_screen(qtbot, tmp_path):
    """The first window (no remembered geometry) fits the screen's free area, e.g. 1280x720."""
    from PySide6 import QtGui

    settings = QtCore.QSettings(str(tmp_path / "settings.ini"), QtCore.QSettings.Format.IniFormat)
    window = MainWindow(settings)
    qtbot.addWidget(window)
    room = QtGui.QGuiApplication.primaryScreen().availableGeometry().size()
    assert window.width() <= room.width() and window.height() <= room.height()
    window.document.close()
