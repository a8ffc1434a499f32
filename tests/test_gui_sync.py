"""The Sync pane (gui/qt/sync_pane.py), offscreen: shortcuts step the streams, anchors fit the
model, the export runs in its worker, clicks measure, errors become dialogs."""

from __future__ import annotations

import json

import numpy as np
import pytest
from PySide6 import QtCore, QtWidgets
from sync_footage import write_test_footage

import gui.qt.sync_anchors as sync_anchors
import gui.qt.sync_display as sync_display
import gui.qt.sync_export as sync_export
import gui.qt.sync_pane as sync_pane
from annotations.project import ProjectStore, create_project, open_project
from gui.qt.sync_pane import SyncPane
from gui.qt.sync_views import LAYOUTS
from pipeline.calibration import StereoCalibration

pytestmark = pytest.mark.gui
Key = QtCore.Qt.Key
Shift = QtCore.Qt.KeyboardModifier.ShiftModifier


@pytest.fixture(scope="module")
def footage(tmp_path_factory):
    return write_test_footage(
        tmp_path_factory.mktemp("gui_footage"),
        left_count=120,
        offset=5,
        right_drops=((40, 1), (80, 2)),
    )


@pytest.fixture
def errors(monkeypatch):
    shown = []
    for module in (sync_pane, sync_anchors, sync_display, sync_export):
        monkeypatch.setattr(
            module, "show_error", lambda parent, title, message: shown.append((title, str(message)))
        )
    return shown


def _open(qtbot, pane: SyncPane, footage=None) -> SyncPane:
    qtbot.addWidget(pane)
    pane.resize(1200, 800)
    if footage is not None:
        with qtbot.waitSignal(pane.footageOpened, timeout=30000):
            pane.show()
            pane.open_footage(footage.left, footage.right)
    else:
        pane.show()
    qtbot.waitExposed(pane)
    pane.activateWindow()
    pane.view.setFocus()
    qtbot.wait(10)
    return pane


@pytest.fixture
def pane(qtbot, footage, errors, tmp_path, monkeypatch):
    monkeypatch.setenv("CATENARY_CACHE", str(tmp_path / "cache"))
    pane = _open(qtbot, SyncPane(), footage)
    yield pane
    pane.shutdown()


def _shown(pane, view="left") -> np.ndarray:
    return np.array(pane.view.images[view].image, copy=True)


def _key(qtbot, pane, key, modifier=QtCore.Qt.KeyboardModifier.NoModifier):
    qtbot.keyClick(pane.view, key, modifier)
    _settle(qtbot, pane)


def _settle(qtbot, pane) -> None:
    """Wait for the worker that aligns through changed anchors to deliver its model."""
    qtbot.waitUntil(lambda: not pane.refitting, timeout=30000)


def test_shortcuts_step_each_stream_and_change_the_image(qtbot, pane):
    assert (pane.i, pane.j) == (0, 0)
    first = _shown(pane)
    _key(qtbot, pane, Key.Key_D)
    assert pane.i == 1 and pane.spins["left"].value() == 1
    assert not np.array_equal(_shown(pane), first)
    _key(qtbot, pane, Key.Key_D, Shift)
    assert pane.i == 11
    _key(qtbot, pane, Key.Key_A, Shift)
    _key(qtbot, pane, Key.Key_A)
    assert pane.i == 0 and np.array_equal(_shown(pane), first)  # back where we started, same pixels
    right_first = _shown(pane, "right")
    _key(qtbot, pane, Key.Key_L)
    _key(qtbot, pane, Key.Key_L, Shift)
    assert (pane.i, pane.j) == (0, 11)
    assert not np.array_equal(_shown(pane, "right"), right_first)
    _key(qtbot, pane, Key.Key_J, Shift)
    _key(qtbot, pane, Key.Key_J)
    assert pane.j == 0 and np.array_equal(_shown(pane, "right"), right_first)
    _key(qtbot, pane, Key.Key_Right)
    _key(qtbot, pane, Key.Key_Right)
    assert (pane.i, pane.j) == (2, 2)
    _key(qtbot, pane, Key.Key_Left)
    assert (pane.i, pane.j) == (1, 1)
    assert "frame 1 /" in pane.view.titles["left"].text


def test_lock_keeps_the_offset_and_jump_goes_to_a_frame(qtbot, pane):
    pane.set_frames(3, 8, follow=False)
    _key(qtbot, pane, Key.Key_K)
    assert pane.lock_check.isChecked()
    _key(qtbot, pane, Key.Key_D, Shift)
    assert (pane.i, pane.j) == (13, 18)
    _key(qtbot, pane, Key.Key_J)
    assert (pane.i, pane.j) == (12, 17)
    _key(qtbot, pane, Key.Key_K)
    pane.spins["left"].setValue(50)  # what typing a number and Enter does
    assert (pane.i, pane.j) == (50, 17)
    _key(qtbot, pane, Key.Key_G)
    assert pane.spins["left"].hasFocus()


def test_stepping_back_and_forth_in_the_pane_shows_identical_frames(qtbot, pane):
    seen = {}
    for _ in range(12):
        seen[pane.i] = _shown(pane)
        pane.step("left", 1)
    for _ in range(12):
        pane.step("left", -1)
        assert np.array_equal(_shown(pane), seen[pane.i])


def test_marking_anchors_fits_the_model(qtbot, pane, footage):
    l2r = footage.left_to_right()
    pane.set_frames(0, l2r[0], follow=False)
    _key(qtbot, pane, Key.Key_M)
    assert pane.model is not None and len(pane.model.anchors) == 1
    assert pane.model_panel.table.rowCount() == 1
    last = max(l2r)
    pane.set_frames(last, l2r[last], follow=False)
    _key(qtbot, pane, Key.Key_M)
    model = pane.model
    assert len(model.anchors) == 2 and pane.model_panel.table.rowCount() == 2
    assert {(d.stream, d.after, d.size) for d in model.drops} >= {
        ("right", a, n) for a, n in footage.right_drops
    }
    assert "drops" in pane.model_panel.summary.text()
    assert len(pane.model_panel._drop_lines) == len(model.drops)
    pane.set_frames(60, 0, follow=False)
    _key(qtbot, pane, Key.Key_P)  # go to the model's match
    assert pane.j == l2r[60]
    assert "these frames match" in pane.info.text()
    pane.follow_check.setChecked(True)
    pane.step("left", 10)
    assert pane.j == l2r[70]
    pane.model_panel.table.selectRow(0)
    pane.model_panel.delete_button.click()
    _settle(qtbot, pane)
    assert len(pane.model.anchors) == 1


def test_a_crossing_anchor_is_refused_with_a_dialog(qtbot, pane, errors):
    pane.set_frames(50, 60, follow=False)
    pane.mark_anchor()
    _settle(qtbot, pane)
    pane.set_frames(80, 20, follow=False)
    pane.mark_anchor()
    _settle(qtbot, pane)
    assert errors and "cross" in errors[-1][1]
    assert len(pane.state.anchors) == 1 and pane.model is not None


def test_the_images_propose_matches_on_opening_and_the_check_mark_is_never_wrong(
    qtbot, pane, footage
):
    """No anchor yet: the proposal is there; "these frames match" shows only on a clear, true
    match."""
    l2r = footage.left_to_right()
    model = pane.model
    assert model is not None and not model.anchors
    right = sum(
        model.propose(i).proposed and model.propose(i).right == l2r.get(i)
        for i in range(model.left_count)
    )
    assert right / model.left_count >= 0.9
    for i in range(0, model.left_count, 3):
        m = model.propose(i)
        pane.set_frames(i, m.right, follow=False)
        if "these frames match" in pane.info.text():
            assert l2r.get(i) == pane.j, (i, pane.j, pane.info.text())
    panel = pane.model_panel
    assert panel.unsure_list.count() == len(model.unsure_stretches()) == len(panel._regions)
    assert len(panel.sure_dots.data) == sum(m.matched for m in model.propose_all())
    if model.unsure_stretches():
        pane.set_frames(0, 0, follow=False)
        _key(qtbot, pane, Key.Key_O)
        first = [s for s in model.unsure_stretches() if s[0] > 0] or model.unsure_stretches()
        assert pane.i == first[0][0]


def test_anchor_changes_undo_and_redo_and_say_what(qtbot, pane, footage):
    messages = []
    pane.message.connect(messages.append)
    l2r = footage.left_to_right()
    pane.set_frames(10, l2r[10], follow=False)
    _key(qtbot, pane, Key.Key_M)
    pane.set_frames(100, l2r[100] + 1, follow=False)
    _key(qtbot, pane, Key.Key_M)
    pane.set_frames(100, l2r[100], follow=False)
    _key(qtbot, pane, Key.Key_M)  # moves the anchor at left 100
    assert pane.state.anchors == (sync_pane.Anchor(10, l2r[10]), sync_pane.Anchor(100, l2r[100]))
    assert "moved anchor at left 100" in messages[-1]
    _key(qtbot, pane, Key.Key_Z, QtCore.Qt.KeyboardModifier.ControlModifier)
    assert pane.state.anchors[-1] == sync_pane.Anchor(100, l2r[100] + 1)
    assert messages[-1].startswith("Sync: undone: moved anchor at left 100")
    _key(qtbot, pane, Key.Key_Z, QtCore.Qt.KeyboardModifier.ControlModifier)
    _key(qtbot, pane, Key.Key_Z, QtCore.Qt.KeyboardModifier.ControlModifier)
    assert pane.state.anchors == () and "undone: added anchor left 10" in messages[-1]
    assert pane.model is not None and not pane.model.anchors  # back to the images' proposal
    _key(qtbot, pane, Key.Key_Z, QtCore.Qt.KeyboardModifier.ControlModifier | Shift)
    assert pane.state.anchors == (sync_pane.Anchor(10, l2r[10]),) and "redone" in messages[-1]
    table = pane.model_panel.table
    table.selectionModel().select(
        table.model().index(0, 0),
        QtCore.QItemSelectionModel.SelectionFlag.ClearAndSelect
        | QtCore.QItemSelectionModel.SelectionFlag.Rows,
    )
    pane.model_panel.delete_button.click()
    _settle(qtbot, pane)
    assert pane.state.anchors == (), (
        messages,
        pane.model_panel.table.selectionModel().selectedRows(),
    )
    _key(qtbot, pane, Key.Key_Z, QtCore.Qt.KeyboardModifier.ControlModifier)
    assert (
        pane.state.anchors == (sync_pane.Anchor(10, l2r[10]),) and "removed anchor" in messages[-1]
    )
    saved = json.loads(pane.sync_path.read_text()) if pane.sync_path else None
    assert saved is None or isinstance(saved["anchors"], list)


def test_after_g_the_frame_box_gives_the_keys_back(qtbot, pane):
    _key(qtbot, pane, Key.Key_G)
    spin = pane.spins["left"]
    assert spin.hasFocus()
    qtbot.keyClicks(spin.lineEdit(), "42")
    qtbot.keyClick(spin.lineEdit(), Key.Key_Return)
    assert pane.i == 42 and not spin.hasFocus()
    _key(qtbot, pane, Key.Key_D)
    assert pane.i == 43


def test_the_pane_lists_its_shortcuts(pane):
    rows = pane.shortcuts()
    keys = {k for k, _ in rows}
    assert {"A / D", "M", "Ctrl+Z / Ctrl+Shift+Z", "O"} <= keys
    assert all(isinstance(k, str) and isinstance(what, str) and what for k, what in rows)
    for name in ("undo", "redo", "next unsure", "mark anchor"):
        assert pane.actions[name].shortcuts(), name


def test_overlays_and_layout_cycle(qtbot, pane):
    for layout in ("blend", "difference", "anaglyph"):
        _key(qtbot, pane, Key.Key_B)
        assert LAYOUTS[pane.layout_combo.currentIndex()] == layout
        assert not pane.view.boxes["right"].isVisible()
        assert pane.view.images["left"].image.shape[2] == 3
    _key(qtbot, pane, Key.Key_B)
    assert pane.view.boxes["right"].isVisible()
    _key(qtbot, pane, Key.Key_R)
    assert not pane.guides_check.isChecked()


def _click(qtbot, pane, view, x, y):
    box = pane.view.boxes[view]
    scene = box.mapViewToScene(QtCore.QPointF(x + 0.5, y + 0.5))
    pos = pane.view.mapFromScene(scene)
    qtbot.mouseClick(pane.view.viewport(), QtCore.Qt.MouseButton.LeftButton, pos=pos)


def test_clicks_measure_row_difference_disparity_and_depth(
    qtbot, tmp_path, footage, errors, monkeypatch
):
    monkeypatch.setenv("CATENARY_CACHE", str(tmp_path / "cache"))
    calibration = StereoCalibration.ideal((320, 180), focal_px=300.0, baseline=30.0)  # mm
    pane = _open(qtbot, SyncPane(calibration=calibration), footage)
    _key(qtbot, pane, Key.Key_V)
    assert pane.rectified()
    _click(qtbot, pane, "left", 100, 60)
    assert pane.points["left"] is not None and "right view" in pane.measure.text()
    _click(qtbot, pane, "right", 90, 61)
    m = pane.measurement()
    assert m["row_difference"] == pytest.approx(-1, abs=0.3)
    assert m["disparity"] == pytest.approx(10, abs=0.3)
    assert m["depth"] == pytest.approx(300.0 * 30.0 / m["disparity"], rel=1e-6)
    assert f"depth {m['depth'] / 1000:.2f} m" in pane.measure.text()  # mm -> m
    _key(qtbot, pane, Key.Key_Escape)
    assert pane.points == {"left": None, "right": None}
    pane.shutdown()


def test_export_through_the_worker_writes_pairs_and_the_sync_file(qtbot, tmp_path, footage, errors):
    calibration = StereoCalibration.ideal((320, 180), focal_px=300.0, baseline=30.0)
    project = create_project(tmp_path / "project", "gui sync", calibration)
    pane = _open(qtbot, SyncPane(project), footage)
    l2r = footage.left_to_right()
    for i in (0, max(l2r)):
        pane.set_frames(i, l2r[i], follow=False)
        pane.mark_anchor()
        _settle(qtbot, pane)
    # Ctrl+Z in the window (its Edit menu) undoes the Sync pane's last anchor, the redo restores it
    pane.view.setFocus()
    qtbot.keyClick(pane.view, Key.Key_Z, QtCore.Qt.KeyboardModifier.ControlModifier)
    _settle(qtbot, pane)
    assert len(pane.state.anchors) == 1
    qtbot.keyClick(pane.view, Key.Key_Z, QtCore.Qt.KeyboardModifier.ControlModifier | Shift)
    _settle(qtbot, pane)
    assert len(pane.state.anchors) == 2
    dialog = pane.export_dialog()
    assert dialog.every.isChecked()
    dialog.step.setValue(20)
    dialog.start_export()
    qtbot.waitUntil(lambda: dialog.result is not None, timeout=30000)
    result = dialog.result
    assert not result.cancelled and len(result.added) == len(pane.model.synchronised(20))
    reopened = open_project(tmp_path / "project")
    assert reopened.pair_ids == result.added
    for pair_id in result.added:
        source = reopened.pair(pair_id).source
        assert source["right_frame"] == l2r[source["left_frame"]]
    dialog.close()
    pane.shutdown()
    doc = json.loads((tmp_path / "project" / "footage" / "sync.json").read_text())
    assert [(a["left"], a["right"]) for a in doc["anchors"]] == [
        (0, l2r[0]),
        (max(l2r), l2r[max(l2r)]),
    ]
    assert not errors


def test_reopening_the_project_restores_anchors_and_position(qtbot, tmp_path, footage, errors):
    project = create_project(tmp_path / "project", "gui sync", None)
    pane = _open(qtbot, SyncPane(project), footage)
    pane.set_frames(0, 5, follow=False)
    pane.mark_anchor()
    _settle(qtbot, pane)
    pane.set_frames(30, 34, follow=False)
    pane.shutdown()
    again = SyncPane(open_project(tmp_path / "project"))
    qtbot.addWidget(again)
    with qtbot.waitSignal(again.footageOpened, timeout=30000):
        again.show()
    assert (again.i, again.j) == (30, 34) and [(a.left, a.right) for a in again.state.anchors] == [
        (0, 5)
    ]
    assert again.mode_combo.model().item(1).isEnabled() is False  # no calibration: raw only
    again.shutdown()


def test_unreadable_footage_shows_a_dialog(qtbot, tmp_path, errors):
    bad = tmp_path / "bad.avi"
    bad.write_bytes(b"this is not a video" * 100)
    pane = _open(qtbot, SyncPane())
    pane.open_footage(bad, bad)
    qtbot.waitUntil(lambda: not pane.open_slot.busy and bool(errors), timeout=20000)
    assert "bad.avi" in errors[-1][1] and "Traceback" not in errors[-1][1]
    assert pane.left is None and "could not be opened" in pane.info.text()


def test_truncated_footage_asks_before_opening_what_decodes(
    qtbot, tmp_path, footage, errors, monkeypatch
):
    cut = tmp_path / "cut.avi"
    data = footage.right.read_bytes()
    cut.write_bytes(data[: len(data) // 2])
    asked = []
    monkeypatch.setattr(
        QtWidgets.QMessageBox,
        "question",
        lambda *args, **kwargs: asked.append(args[2]) or QtWidgets.QMessageBox.StandardButton.Yes,
    )
    pane = _open(qtbot, SyncPane())
    with qtbot.waitSignal(pane.footageOpened, timeout=30000):
        pane.open_footage(footage.left, cut)
    assert asked and "truncated" in asked[0]
    assert 0 < pane.right.frame_count < 125
    pane.shutdown()


def test_in_the_main_window_footage_opens_on_first_show_and_exports_reach_the_pair_browser(
    qtbot, tmp_path, footage, errors, monkeypatch
):
    import dataclasses
    import shutil

    from gui.qt.app import MainWindow

    monkeypatch.setenv("CATENARY_SETTINGS", str(tmp_path / "settings.ini"))
    calibration = StereoCalibration.ideal((320, 180), focal_px=300.0, baseline=30.0)
    project = create_project(tmp_path / "project", "app sync", calibration)
    (tmp_path / "project" / "footage").mkdir()
    for view, path in (("left", footage.left), ("right", footage.right)):
        shutil.copy(path, tmp_path / "project" / "footage" / f"{view}.avi")
    ProjectStore(project).update(
        lambda p: dataclasses.replace(
            p, footage={"left": "footage/left.avi", "right": "footage/right.avi"}
        )
    )
    window = MainWindow()
    qtbot.addWidget(window)
    window.show()
    assert window.open_project(tmp_path / "project")
    pane = window.sync_pane
    assert isinstance(pane, SyncPane) and pane.left is None  # not indexed until the pane is shown
    with qtbot.waitSignal(pane.footageOpened, timeout=30000):
        window.tabs.setCurrentWidget(pane)
    assert pane.rectified() is False and pane.mode_combo.model().item(1).isEnabled()
    l2r = footage.left_to_right()
    for i in (0, max(l2r)):
        pane.set_frames(i, l2r[i], follow=False)
        pane.mark_anchor()
        _settle(qtbot, pane)
    # Ctrl+Z in the window (its Edit menu) undoes the Sync pane's last anchor, the redo restores it
    pane.view.setFocus()
    qtbot.keyClick(pane.view, Key.Key_Z, QtCore.Qt.KeyboardModifier.ControlModifier)
    _settle(qtbot, pane)
    assert len(pane.state.anchors) == 1
    qtbot.keyClick(pane.view, Key.Key_Z, QtCore.Qt.KeyboardModifier.ControlModifier | Shift)
    _settle(qtbot, pane)
    assert len(pane.state.anchors) == 2
    dialog = pane.export_dialog()
    dialog.step.setValue(30)
    dialog.start_export()
    qtbot.waitUntil(lambda: dialog.result is not None, timeout=30000)
    added = dialog.result.added
    assert added and set(added) <= set(window.document.pair_ids)
    assert window.browser.tree.topLevelItemCount() == len(window.document.pair_ids)
    assert set(open_project(tmp_path / "project").pair_ids) == set(added)
    dialog.close()
    window.document.saver.flush()
    assert not errors
    window.close()


def test_the_refit_after_an_anchor_runs_in_a_worker_and_the_pane_stays_live(qtbot, pane, footage):
    """Marking an anchor returns at once; stepping works while the worker aligns; then the model
    has it."""
    l2r = footage.left_to_right()
    before = pane.model
    pane.set_frames(20, l2r[20], follow=False)
    pane.mark_anchor()
    assert pane.refitting and pane.model is before  # not aligned on the UI thread
    pane.step("left", 1)
    assert pane.i == 21
    _settle(qtbot, pane)
    assert pane.model is not before and pane.model.anchors == (sync_pane.Anchor(20, l2r[20]),)
