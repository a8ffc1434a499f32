"""Annotate pane: strokes from mouse events, undo, autosave, and the incremental overlay."""

from __future__ import annotations

import numpy as np
import pytest

pytest.importorskip("pytestqt")
from PySide6 import QtCore  # noqa: E402

from annotations.truth import load_truth, mask_path, read_mask  # noqa: E402
from tests.gui_support import shown_annotate_pane, small_project  # noqa: E402

pytestmark = pytest.mark.gui


@pytest.fixture
def pane(qtbot, tmp_path):
    small_project(tmp_path / "project")
    pane = shown_annotate_pane(qtbot, tmp_path / "project", (900, 600))
    pane.view.fit()
    qtbot.wait(20)
    yield pane
    pane.document.close()


def drag(qtbot, pane, points, button=QtCore.Qt.MouseButton.LeftButton):
    viewport = pane.view.viewport()
    qtbot.mousePress(viewport, button, pos=pane.view.pixel_to_widget(*points[0]))
    for p in points[1:]:
        qtbot.mouseMove(viewport, pos=pane.view.pixel_to_widget(*p))
    qtbot.mouseRelease(viewport, button, pos=pane.view.pixel_to_widget(*points[-1]))


def test_brush_stroke_from_mouse_events_changes_the_mask_and_undo_restores_it(qtbot, pane):
    document = pane.document
    pair = document.current_pair
    before = document.truth(pair).instance_mask()
    assert not before.any()
    drag(qtbot, pane, [(20, 50), (60, 52), (100, 55)])
    truth = document.truth(pair)
    mask = truth.instance_mask()
    assert len(truth.lines) == 1 and truth.lines[0].strokes[0].kind == "brush"
    assert mask[52, 60] == truth.lines[0].id
    assert mask[5, 5] == 0
    np.testing.assert_array_equal(pane.layer.instance, mask)  # what is shown is the truth
    document.undo(pair)
    np.testing.assert_array_equal(document.truth(pair).instance_mask(), before)
    np.testing.assert_array_equal(pane.layer.instance, before)
    document.redo(pair)
    np.testing.assert_array_equal(pane.layer.instance, mask)


def test_autosave_file_appears_and_reloads_identically(qtbot, pane):
    document = pane.document
    pair = document.current_pair
    path = document.project.truth_path(pair)
    assert not path.exists()
    drag(qtbot, pane, [(10, 10), (80, 30)])
    assert document.saver.flush(10)
    qtbot.waitUntil(lambda: not document.history(pair).dirty, timeout=5000)
    assert path.is_file() and mask_path(path).is_file()
    reloaded = load_truth(path)
    assert reloaded == document.truth(pair)
    np.testing.assert_array_equal(read_mask(mask_path(path)), document.truth(pair).instance_mask())
    # the project file records it, so reopening the project finds it
    from annotations.project import open_project

    assert open_project(document.folder).load_truth(pair) == document.truth(pair)


def test_undo_history_is_kept_per_pair_when_switching(qtbot, pane):
    document = pane.document
    first, second = document.pair_ids
    drag(qtbot, pane, [(20, 20), (40, 20)])
    document.set_current_pair(second)
    drag(qtbot, pane, [(30, 80), (90, 80)])
    drag(qtbot, pane, [(30, 90), (90, 90)])
    document.set_current_pair(first)
    assert document.history(first).can_undo and len(document.history(second).states) == 3
    document.undo(first)
    assert not document.truth(first).lines  # the first stroke made the line: undo removes both
    assert len(document.truth(second).lines[0].strokes) == 2


def test_incremental_overlay_equals_instance_mask(qtbot, pane):
    """Brush, a second line over the first, polyline and eraser: shown pixels ==
    Truth.instance_mask()."""
    document = pane.document
    pair = document.current_pair
    drag(qtbot, pane, [(10, 40), (150, 44)])
    pane.new_line()
    drag(qtbot, pane, [(80, 5), (82, 110)])
    pane._set_tool("polyline")
    pane.widths["polyline"] = 3.0
    viewport = pane.view.viewport()
    for p in [(5, 100), (60, 95), (150, 100)]:
        qtbot.mouseClick(
            viewport, QtCore.Qt.MouseButton.LeftButton, pos=pane.view.pixel_to_widget(*p)
        )
    pane.finish_polyline()
    pane._set_tool("eraser")
    drag(qtbot, pane, [(70, 30), (95, 50)])
    truth = document.truth(pair)
    kinds = sorted({s.kind for line in truth.lines for s in line.strokes})
    assert kinds == ["brush", "erase", "polyline"]
    erased = [line.id for line in truth.lines if line.strokes[-1].kind == "erase"]
    assert len(erased) == 2  # the eraser crossed both lines
    np.testing.assert_array_equal(pane.layer.instance, truth.instance_mask())


def test_select_tool_picks_the_line_and_delete_removes_it(qtbot, pane):
    document = pane.document
    pair = document.current_pair
    drag(qtbot, pane, [(10, 20), (150, 20)])
    pane.new_line()
    drag(qtbot, pane, [(10, 90), (150, 90)])
    first = document.truth(pair).line_ids[0]
    pane._set_tool("select")
    qtbot.mouseClick(
        pane.view.viewport(),
        QtCore.Qt.MouseButton.LeftButton,
        pos=pane.view.pixel_to_widget(60, 22),
    )
    assert pane.active_line == first
    pane.delete_line()
    assert document.truth(pair).line_ids == (first + 1,)
    assert not (pane.layer.instance == first).any()


def test_brush_size_keys(qtbot, pane):
    pane._set_tool("brush")
    start = pane.widths["brush"]
    pane.setFocus()
    pane.actions["larger"].trigger()
    assert pane.widths["brush"] > start
    pane.actions["smaller"].trigger()
    pane.actions["smaller"].trigger()
    assert pane.widths["brush"] < start
    assert pane.width_spin.value() == pane.widths["brush"]


def test_edit_tool_moves_inserts_and_deletes_vertices_and_sets_the_width(qtbot, pane):
    document = pane.document
    pair = document.current_pair
    pane._set_tool("polyline")
    pane.widths["polyline"] = 3.0
    viewport = pane.view.viewport()
    for p in [(20, 60), (80, 60), (140, 60)]:
        qtbot.mouseClick(
            viewport, QtCore.Qt.MouseButton.LeftButton, pos=pane.view.pixel_to_widget(*p)
        )
    pane.finish_polyline()
    drawn = document.truth(pair).lines[0].strokes[0]
    assert len(drawn.points) == 3
    steps = len(document.history(pair).states)
    qtbot.keyClick(viewport, QtCore.Qt.Key.Key_V)
    assert pane.tool == "edit"
    # pick the stroke, then drag its middle vertex 30 px down
    middle = drawn.points[1]
    qtbot.mouseClick(
        viewport, QtCore.Qt.MouseButton.LeftButton, pos=pane.view.pixel_to_widget(50, 60)
    )
    assert pane.editor.line_id == 1 and pane.editor.index == 0
    drag(qtbot, pane, [middle, (middle[0], middle[1] + 15), (middle[0], middle[1] + 30)])
    moved = document.truth(pair).lines[0].strokes[0]
    assert len(moved.points) == 3 and abs(moved.points[1][1] - (middle[1] + 30)) < 1.0
    assert (
        pane.layer.instance[int(round(middle[1] + 30)), int(round(middle[0]))] == 1
    )  # the mask follows
    assert pane.layer.instance[int(round(middle[1])), int(round(middle[0]))] == 0
    # press on the first segment between vertices: a vertex is inserted there and dragged up
    a, b = moved.points[0], moved.points[1]
    on = ((a[0] + b[0]) / 2, (a[1] + b[1]) / 2)
    drag(qtbot, pane, [on, (on[0], on[1] - 10)])
    inserted = document.truth(pair).lines[0].strokes[0]
    assert len(inserted.points) == 4 and abs(inserted.points[1][1] - (on[1] - 10)) < 1.0
    # Delete removes the vertex picked last; the width box sets the stroke's width
    qtbot.keyClick(viewport, QtCore.Qt.Key.Key_Delete)
    assert document.truth(pair).lines[0].strokes[0].points == moved.points
    pane.width_spin.setValue(7.0)
    assert document.truth(pair).lines[0].strokes[0].width == 7.0
    np.testing.assert_array_equal(pane.layer.instance, document.truth(pair).instance_mask())
    # four edits, four undo steps, back to the stroke as drawn
    assert len(document.history(pair).states) == steps + 4
    for _ in range(4):
        pane.undo()
    assert document.truth(pair).lines[0].strokes[0] == drawn
    labels = document.history(pair).labels[steps:]
    assert [label.split(" ")[0] for label in labels] == ["moving", "inserting", "deleting", "width"]


def test_tolerance_band_stands_out_on_pale_sky(qtbot, pane):
    """Composited at the pane's overlay opacity over a pale sky, the band differs by >= 40
    levels."""
    from gui.qt.truth_layer import BAND_LAYER

    drag(qtbot, pane, [(20, 60), (140, 60)])
    qtbot.keyClick(pane.view.viewport(), QtCore.Qt.Key.Key_T)
    assert pane.layers.is_visible(BAND_LAYER)
    rgba = pane.view.panel("left").rasters[BAND_LAYER].rgba.astype(np.float64)
    sky = np.array([232.0, 238.0, 247.0])
    alpha = rgba[..., 3:] / 255 * pane.view.opacity.value() / 100
    shown = rgba[..., :3] * alpha + sky * (1 - alpha)
    band = rgba[..., 3] > 0
    fill = band & (rgba[..., 3] < 200)
    assert fill.any() and (band & ~fill).any()
    assert np.abs(shown[fill] - sky).max(axis=1).min() >= 40
    assert np.abs(shown[band & ~fill] - sky).max(axis=1).min() >= 120  # the 1 px edge


def test_layer_list_hides_truth_and_band_and_keeps_them_hidden_when_redrawn(qtbot, pane):
    from gui.qt.truth_layer import BAND_LAYER, TRUTH_LAYER

    left = pane.view.panel("left")
    drag(qtbot, pane, [(20, 60), (140, 60)])
    pane.layers.set_visible(TRUTH_LAYER, False)
    assert not left.rasters[TRUTH_LAYER].root.isVisible()
    drag(qtbot, pane, [(20, 90), (140, 90)])  # a new stroke redraws the truth: it stays hidden
    pane.document.undo(pane.document.current_pair)
    assert not left.rasters[TRUTH_LAYER].root.isVisible()
    pane.layers.set_visible(BAND_LAYER, True)
    assert left.rasters[BAND_LAYER].root.isVisible() and pane.layer.band_visible
    pane.actions["band"].trigger()
    assert BAND_LAYER not in left.rasters and not pane.layers.is_visible(BAND_LAYER)
    pane.layers.set_visible(TRUTH_LAYER, True)
    assert left.rasters[TRUTH_LAYER].root.isVisible()


def test_contrast_limits_and_gamma_change_only_the_shown_image(qtbot, pane):
    document = pane.document
    pair = document.current_pair
    raw = document.images(pair)[0].copy()
    item = pane.view.panel("left").image_item
    np.testing.assert_array_equal(item.image, raw)
    pane.display.set_values(100, 200, 2.0)
    expected = np.round(255 * np.clip((raw.astype(np.float64) - 100) / 100, 0, 1) ** 0.5)
    assert np.abs(item.image.astype(np.float64) - expected).max() <= 1
    np.testing.assert_array_equal(document.images(pair)[0], raw)  # the pixels themselves are kept
    document.step_pair(1)  # the next pair is shown the same way
    other = document.images(document.current_pair)[0]
    assert (
        np.abs(
            item.image.astype(np.float64)
            - np.round(255 * np.clip((other - 100.0) / 100, 0, 1) ** 0.5)
        ).max()
        <= 1
    )
    pane.display.auto()
    low, high = np.percentile(other[::4, ::4].mean(axis=2), (0.5, 99.5))
    assert (pane.display.low, pane.display.high) == (int(np.floor(low)), int(np.ceil(high)))
    pane.display.reset_button.click()
    np.testing.assert_array_equal(item.image, other)
