"""Annotating cannot lose or misplace work (issue 16): unreadable pairs, undo scope, focus, empty
lines."""

from __future__ import annotations

import pytest

pytest.importorskip("pytestqt")
from PySide6 import QtCore, QtWidgets  # noqa: E402

from tests.gui_support import shown_main_window, small_project  # noqa: E402

pytestmark = pytest.mark.gui


@pytest.fixture
def recorded(monkeypatch):
    """Error boxes recorded instead of shown: (title, text)."""
    calls = []

    def box(parent, title, text, *args, **kwargs):
        calls.append((title, text))
        return QtWidgets.QMessageBox.StandardButton.Ok

    monkeypatch.setattr(QtWidgets.QMessageBox, "critical", box)
    monkeypatch.setattr(QtWidgets.QMessageBox, "warning", box)
    return calls


@pytest.fixture
def window(qtbot, tmp_path, recorded):
    window = shown_main_window(qtbot, tmp_path, (1280, 720))
    yield window
    window.document.close()


def drag(qtbot, pane, points):
    viewport = pane.view.viewport()
    button = QtCore.Qt.MouseButton.LeftButton
    qtbot.mousePress(viewport, button, pos=pane.view.pixel_to_widget(*points[0]))
    for p in points[1:]:
        qtbot.mouseMove(viewport, pos=pane.view.pixel_to_widget(*p))
    qtbot.mouseRelease(viewport, button, pos=pane.view.pixel_to_widget(*points[-1]))


def open_annotating(qtbot, window, folder):
    assert window.open_project(folder)
    pane = window.annotate_pane
    window.tabs.setCurrentWidget(pane)
    qtbot.wait(30)
    pane.view.fit()
    qtbot.wait(10)
    return pane


def test_an_unreadable_pair_shows_a_placeholder_one_message_and_takes_no_strokes(
    qtbot, window, tmp_path, recorded
):
    folder = tmp_path / "project"
    small_project(folder, pairs=3)
    (folder / "pairs" / "pair_001_left.png").unlink()
    document = window.document
    pane = open_annotating(qtbot, window, folder)
    drag(qtbot, pane, [(20, 30), (120, 32)])
    first = document.truth("pair_000")
    assert len(first.lines) == 1
    document.step_pair(1)
    qtbot.wait(30)
    assert document.current_pair == "pair_001"
    assert (
        len(recorded) == 1
        and "pair_001" in recorded[0][0]
        and "pair_001_left.png" in recorded[0][1]
    )
    assert pane.view.showing_placeholder and "pair_001_left.png" in pane.view.placeholder.text()
    assert pane.view.panel("left").shape is None  # pair_000's image is not left on show
    assert window.pipeline_pane.view.showing_placeholder
    drag(qtbot, pane, [(20, 60), (120, 62)])
    pane.new_line()
    window.undo()
    assert document.save_all() == {}
    assert not document.project.truth_path("pair_001").exists()
    assert "pair_001" not in document.histories
    assert document.truth("pair_000") == first
    assert len(recorded) == 1  # still the one message
    document.step_pair(1)
    qtbot.wait(30)
    assert not pane.view.showing_placeholder and pane.view.panel("left").shape == (120, 160)
    drag(qtbot, pane, [(20, 60), (120, 62)])
    assert len(document.truth("pair_002").lines) == 1


def test_undo_acts_on_the_pane_on_show_and_says_what_it_undid(qtbot, window, tmp_path):
    folder = tmp_path / "project"
    small_project(folder, pairs=2)
    document = window.document
    pane = open_annotating(qtbot, window, folder)
    drag(qtbot, pane, [(20, 30), (120, 32)])
    truth = document.truth("pair_000")
    window.tabs.setCurrentWidget(window.pipeline_pane)
    qtbot.wait(20)
    window.pipeline_pane.stage_list.setFocus()
    ctrl = QtCore.Qt.KeyboardModifier.ControlModifier
    qtbot.keyClick(window.pipeline_pane.stage_list, QtCore.Qt.Key.Key_Z, ctrl)
    assert document.truth("pair_000") == truth  # not undone from the Pipeline pane
    assert "Nothing to undo in the Pipeline pane" in window.statusBar().currentMessage()
    window.tabs.setCurrentWidget(pane)
    qtbot.wait(20)
    qtbot.keyClick(
        pane.view.viewport(), QtCore.Qt.Key.Key_Z, QtCore.Qt.KeyboardModifier.ControlModifier
    )
    assert not document.truth("pair_000").lines
    assert (
        window.statusBar().currentMessage().startswith("Undid brush stroke on line 1 on pair_000")
    )
    qtbot.keyClick(
        pane.view.viewport(),
        QtCore.Qt.Key.Key_Z,
        QtCore.Qt.KeyboardModifier.ControlModifier | QtCore.Qt.KeyboardModifier.ShiftModifier,
    )
    assert document.truth("pair_000") == truth
    assert window.statusBar().currentMessage() == "Redid brush stroke on line 1 on pair_000"


def test_undoing_the_stroke_of_a_new_line_saves_no_empty_line(qtbot, window, tmp_path):
    from annotations.truth import load_truth

    folder = tmp_path / "project"
    small_project(folder, pairs=2)
    document = window.document
    pane = open_annotating(qtbot, window, folder)
    drag(qtbot, pane, [(20, 30), (120, 32)])
    drag(qtbot, pane, [(20, 40), (120, 42)])
    qtbot.keyClick(pane.view.viewport(), QtCore.Qt.Key.Key_N)
    drag(qtbot, pane, [(20, 80), (120, 82)])
    assert document.truth("pair_000").line_ids == (1, 2)
    pane.undo()
    assert document.save_all() == {}
    saved = load_truth(document.project.truth_path("pair_000"))
    assert [len(line.strokes) for line in saved.lines] == [2]
    rows = [pane.line_list.item(r).text() for r in range(pane.line_list.count())]
    assert not any("0 stroke" in row for row in rows)


def test_keys_work_after_opening_and_a_focusing_click_does_not_paint(qtbot, window, tmp_path):
    folder = tmp_path / "project"
    small_project(folder, pairs=2)
    document = window.document
    assert window.open_project(folder)
    pane = window.annotate_pane
    qtbot.wait(30)
    focus = QtWidgets.QApplication.focusWidget()
    assert focus is not None and pane.isAncestorOf(focus)
    qtbot.keyClick(focus, QtCore.Qt.Key.Key_P)
    assert pane.tool == "polyline"
    qtbot.keyClick(focus, QtCore.Qt.Key.Key_B)
    assert pane.tool == "brush"
    pane.view.fit()
    window.browser.setFocus()  # the pair list, outside the pane, has the keys
    qtbot.wait(10)
    drag(qtbot, pane, [(20, 30), (120, 32)])
    assert not document.truth("pair_000").lines  # that click only moved the focus to the image
    assert pane.isAncestorOf(QtWidgets.QApplication.focusWidget())
    drag(qtbot, pane, [(20, 30), (120, 32)])
    assert len(document.truth("pair_000").lines) == 1


def test_a_broken_truth_file_gives_one_message_and_keeps_the_file(
    qtbot, window, tmp_path, recorded
):
    folder = tmp_path / "project"
    project = small_project(folder, pairs=2)
    from annotations.project import ProjectStore
    from annotations.truth import Stroke, Truth

    truth = (
        Truth("pair_001", (160, 120))
        .with_new_line()
        .with_stroke(1, Stroke("brush", ((5, 5), (50, 5)), 3.0))
    )
    ProjectStore(project).set_truth("pair_001", truth)
    path = project.truth_path("pair_001")
    path.write_text(path.read_text()[:-20])  # cut short, as by a crash of another program
    broken = path.read_bytes()
    pane = open_annotating(qtbot, window, folder)
    window.document.step_pair(1)
    qtbot.wait(30)
    assert len(recorded) == 1 and "pair_001.json" in recorded[0][1]
    assert pane.view.showing_placeholder
    assert not window.pipeline_pane.view.showing_placeholder  # its images are fine
    drag(qtbot, pane, [(20, 60), (120, 62)])
    assert window.document.save_all() == {}
    assert path.read_bytes() == broken  # never overwritten
