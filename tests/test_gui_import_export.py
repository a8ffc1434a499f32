"""File > Annotations: import into a pair, export every pair as COCO and per-pair files, from the
menu."""

from __future__ import annotations

import numpy as np
import pytest

pytest.importorskip("pytestqt")
from PySide6 import QtWidgets  # noqa: E402

from annotations.formats import export_labelme, import_coco, import_mask_png  # noqa: E402
from annotations.truth import Stroke, Truth  # noqa: E402
from tests.gui_support import shown_main_window, small_project  # noqa: E402

pytestmark = pytest.mark.gui


@pytest.fixture
def window(qtbot, tmp_path, monkeypatch):
    errors = []
    monkeypatch.setattr(QtWidgets.QMessageBox, "critical", lambda *a, **k: errors.append(a[1:3]))
    window = shown_main_window(qtbot, tmp_path)
    window.errors = errors
    small_project(tmp_path / "project", pairs=3)
    assert window.open_project(tmp_path / "project")
    yield window
    window.document.close()


def menu_action(window, text: str) -> QtWidgets.QWidget:
    file_menu = next(a.menu() for a in window.menuBar().actions() if a.text() == "&File")
    sub = next(a.menu() for a in file_menu.actions() if a.text() == "&Annotations")
    return next(a for a in sub.actions() if a.text().replace("&", "").startswith(text))


def drawn(pair_id: str, y: float) -> Truth:
    t = Truth(pair_id, (160, 120)).with_new_line().with_new_line()
    t = t.with_stroke(1, Stroke("polyline", ((10, y), (150, y + 8)), 3.0))
    return t.with_stroke(2, Stroke("brush", ((30, 100), (90, 95)), 7.0))


def test_import_into_the_pair_then_export_all_as_coco_and_masks(
    qtbot, window, tmp_path, monkeypatch
):
    document = window.document
    labelme = export_labelme(drawn("elsewhere", 20), tmp_path / "drawn.json")
    monkeypatch.setattr(
        QtWidgets.QFileDialog, "getOpenFileName", lambda *a, **k: (str(labelme), "")
    )
    menu_action(window, "Import truth into this pair").trigger()
    assert document.truth("pair_000").line_ids == (1, 2)
    np.testing.assert_array_equal(
        document.truth("pair_000").instance_mask(), drawn("x", 20).instance_mask()
    )
    # a second import into an annotated pair asks; Add keeps the lines there
    second = export_labelme(drawn("x", 50), tmp_path / "second.json")
    window.annotate_pane.files.import_pair(second, mode="add")
    assert document.truth("pair_000").line_ids == (1, 2, 3, 4)
    document.set_current_pair("pair_002")
    window.annotate_pane.files.import_pair(labelme)
    window.annotate_pane.undo()
    window.annotate_pane.redo()
    assert document.history("pair_002").labels[-1] == "importing drawn.json"
    # export through the menu: pair_001 has no truth and is left out
    coco = tmp_path / "out" / "coco.json"
    monkeypatch.setattr(QtWidgets.QFileDialog, "getSaveFileName", lambda *a, **k: (str(coco), ""))
    (tmp_path / "out").mkdir()
    menu_action(window, "Export all truth as COCO").trigger()
    back = import_coco(coco)
    assert sorted(back) == ["pair_000", "pair_002"]
    for pair_id in back:
        np.testing.assert_array_equal(
            back[pair_id].instance_mask(), document.truth(pair_id).instance_mask()
        )
    written = window.annotate_pane.files.export_folder(tmp_path / "masks", "mask")
    assert sorted(p.name for p in written) == ["pair_000.png", "pair_002.png"]
    np.testing.assert_array_equal(
        import_mask_png(written[0]).instance_mask() != 0,
        document.truth("pair_000").instance_mask() != 0,
    )
    assert window.errors == []


def test_a_truth_of_another_size_is_refused_with_one_message(qtbot, window, tmp_path):
    other = export_labelme(
        Truth("big", (320, 240))
        .with_new_line()
        .with_stroke(1, Stroke("brush", ((5, 5), (50, 5)), 3.0)),
        tmp_path / "big.json",
    )
    assert not window.annotate_pane.files.import_pair(other)
    assert len(window.errors) == 1 and "320x240" in window.errors[0][1]
    assert not window.document.truth("pair_000").lines


def test_save_view_as_image_writes_what_the_view_shows(qtbot, window, tmp_path, monkeypatch):
    from PySide6 import QtGui

    path = tmp_path / "view.png"
    monkeypatch.setattr(QtWidgets.QFileDialog, "getSaveFileName", lambda *a, **k: (str(path), ""))
    window.tabs.setCurrentWidget(window.annotate_pane)
    view_menu = next(a.menu() for a in window.menuBar().actions() if a.text() == "&View")
    next(a for a in view_menu.actions() if a.text().startswith("Save view as")).trigger()
    image = QtGui.QImage(str(path))
    graphics = window.annotate_pane.view.graphics
    assert (image.width(), image.height()) == (graphics.width(), graphics.height())
    assert (
        len({image.pixel(x, image.height() // 2) for x in range(0, image.width(), 7)}) > 3
    )  # not blank
