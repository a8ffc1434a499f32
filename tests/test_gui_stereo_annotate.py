"""Annotate pane, stereo truth: "Propose right view" for the selected line, undo, right-view
brushing."""

from __future__ import annotations

import os

import numpy as np
import pytest

pytest.importorskip("pytestqt")
from PySide6 import QtCore  # noqa: E402

from annotations.sample import write_synthetic_project  # noqa: E402
from annotations.stereo_truth import centre_polylines, crosses_rows, distance_to_polylines, resample  # noqa: E402
from gui.qt.stereo_annotate import chains  # noqa: E402
from pipeline.synthetic import SceneConfig  # noqa: E402
from tests.gui_support import shown_annotate_pane  # noqa: E402

pytestmark = pytest.mark.gui


@pytest.fixture
def pane(qtbot, tmp_path):
    write_synthetic_project(tmp_path / "project", [1], SceneConfig(image_size=(960, 540)))
    pane = shown_annotate_pane(qtbot, tmp_path / "project", (1400, 700))
    pane.view.fit()
    qtbot.wait(20)
    yield pane
    pane.document.close()


def right_panel_position(pane):
    """``at(x, y)``: the viewport position of right-image pixel ``(x, y)`` (view "Both")."""
    right = pane.view.panel("right")

    def at(x, y):
        return pane.view.graphics.mapFromScene(right.image_item.mapToScene(QtCore.QPointF(x, y)))

    return at


def test_propose_right_view_lands_on_the_true_line_and_undo_rejects_it(qtbot, pane):
    document, pair = pane.document, pane.document.current_pair
    exact = document.truth(pair)
    line_id = exact.lines[0].id
    true_right = centre_polylines(exact.line(line_id).right_strokes)
    document.edit(
        pair, exact.with_right_strokes(line_id, ()), None, label="clear"
    )  # as a user starts
    pane.select_line(line_id)
    assert pane.right_view.status.text() == "Right view: not marked"
    assert pane.right_view.propose_button.isEnabled()
    qtbot.mouseClick(pane.right_view.propose_button, QtCore.Qt.MouseButton.LeftButton)
    qtbot.waitUntil(lambda: document.truth(pair).line(line_id).right_strokes != (), timeout=60000)
    proposed = document.truth(pair).line(line_id)
    points = np.concatenate([s.points_array() for s in proposed.right_strokes])
    left = np.concatenate([resample(points) for points, _ in chains(proposed.strokes)])
    steep = crosses_rows(left, 10.0)
    assert len(points) == len(left) and len(proposed.right_strokes) == len(chains(proposed.strokes))
    assert np.mean(distance_to_polylines(points[steep], true_right) <= 0.5) >= 0.95
    assert pane.view.mode == "both" and "stroke(s)" in pane.right_view.status.text()
    assert not pane.right_view.item.path().isEmpty()  # shown in the right panel
    if os.environ.get("CATENARY_SCREENSHOTS"):
        pane.grab().save(os.path.join(os.environ["CATENARY_SCREENSHOTS"], "stereo_propose.png"))
    document.undo(pair)
    assert document.truth(pair).line(line_id).right_strokes == ()
    assert pane.right_view.item.path().isEmpty()


def test_right_view_brush_adds_a_right_stroke_of_the_selected_line(qtbot, pane):
    document, pair = pane.document, pane.document.current_pair
    truth = document.truth(pair)
    line_id = truth.lines[0].id
    before = len(truth.line(line_id).right_strokes)
    pane.select_line(line_id)
    pane.view.set_mode("both")
    qtbot.wait(20)
    viewport = pane.view.viewport()
    at = right_panel_position(pane)

    qtbot.mousePress(viewport, QtCore.Qt.MouseButton.LeftButton, pos=at(100, 100))
    qtbot.mouseMove(viewport, pos=at(120, 140))
    qtbot.mouseRelease(viewport, QtCore.Qt.MouseButton.LeftButton, pos=at(140, 180))
    after = document.truth(pair).line(line_id)
    assert len(after.right_strokes) == before + 1 and after.right_strokes[-1].kind == "brush"
    assert after.strokes == truth.line(line_id).strokes  # the left view is untouched
    document.undo(pair)
    assert len(document.truth(pair).line(line_id).right_strokes) == before


def test_right_view_polyline_and_eraser(qtbot, pane):
    """Polyline vertices clicked in the right panel become one right stroke (Enter ends it, Escape
    drops
    it); the eraser cuts a right stroke where it passes; each is one undo step."""
    from annotations.truth import Stroke

    document, pair = pane.document, pane.document.current_pair
    truth = document.truth(pair)
    line_id = truth.lines[0].id
    document.edit(pair, truth.with_right_strokes(line_id, ()), None, label="clear")
    pane.select_line(line_id)
    pane.view.set_mode("both")
    qtbot.wait(20)
    viewport = pane.view.viewport()
    at = right_panel_position(pane)

    def click(x, y):
        qtbot.mousePress(viewport, QtCore.Qt.MouseButton.LeftButton, pos=at(x, y))
        qtbot.mouseRelease(viewport, QtCore.Qt.MouseButton.LeftButton, pos=at(x, y))

    pane._set_tool("polyline")
    for x, y in ((200, 100), (220, 200), (240, 300)):
        click(x, y)
    assert document.truth(pair).line(line_id).right_strokes == ()  # not until it is ended
    pane.finish_polyline()
    strokes = document.truth(pair).line(line_id).right_strokes
    assert len(strokes) == 1 and strokes[0].kind == "polyline"
    assert np.allclose(strokes[0].points_array(), [(200, 100), (220, 200), (240, 300)], atol=1.5)
    assert (
        document.truth(pair).line(line_id).strokes == truth.line(line_id).strokes
    )  # left untouched
    click(400, 100)
    click(420, 150)
    pane.cancel_polyline()  # Escape
    assert len(document.truth(pair).line(line_id).right_strokes) == 1
    # the eraser across the polyline's middle leaves two pieces, none within its reach
    pane._set_tool("eraser")
    pane.widths["eraser"] = 10.0
    qtbot.mousePress(viewport, QtCore.Qt.MouseButton.LeftButton, pos=at(190, 200))
    qtbot.mouseMove(viewport, pos=at(220, 200))
    qtbot.mouseRelease(viewport, QtCore.Qt.MouseButton.LeftButton, pos=at(250, 200))
    pieces = document.truth(pair).line(line_id).right_strokes
    assert len(pieces) == 2 and all(p.kind == "polyline" for p in pieces)
    cut = np.concatenate([p.points_array() for p in pieces])
    assert (
        np.all(np.abs(cut[:, 1] - 200) > 5.0 - 1.5)
        and cut[:, 1].min() < 110
        and cut[:, 1].max() > 290
    )
    document.undo(pair)
    assert document.truth(pair).line(line_id).right_strokes == strokes
    # the helper alone: a stroke the eraser does not reach is kept as it is
    far = Stroke("brush", ((0.0, 0.0), (5.0, 0.0)), 2.0)
    from gui.qt.stereo_annotate import erase_strokes

    assert erase_strokes((far,), np.array([[100.0, 100.0]]), 3.0) == (far,)


def test_right_view_edit_drags_a_proposal_along_its_rows(qtbot, pane):
    """Edit (V) in the right panel drags the selected line's right strokes sideways (their
    disparity), fully where grabbed and fading with distance, rows unchanged; one undo step."""
    from annotations.truth import Stroke

    document, pair = pane.document, pane.document.current_pair
    truth = document.truth(pair)
    line_id = truth.lines[0].id
    wire = Stroke("polyline", tuple((300.0, float(y)) for y in range(100, 401, 10)), 2.0)
    document.edit(pair, truth.with_right_strokes(line_id, (wire,)), None, label="set")
    pane.select_line(line_id)
    pane.view.set_mode("both")
    qtbot.wait(20)
    viewport = pane.view.viewport()
    at = right_panel_position(pane)

    pane._set_tool("edit")
    qtbot.mousePress(viewport, QtCore.Qt.MouseButton.LeftButton, pos=at(300, 250))
    qtbot.mouseMove(viewport, pos=at(304, 250))
    qtbot.mouseRelease(viewport, QtCore.Qt.MouseButton.LeftButton, pos=at(308, 250))
    (dragged,) = document.truth(pair).line(line_id).right_strokes
    p, q = wire.points_array(), dragged.points_array()
    shift = q[:, 0] - p[:, 0]
    assert np.array_equal(q[:, 1], p[:, 1])  # rows kept: only the disparity moves
    grabbed = np.argmin(np.abs(p[:, 1] - 250))
    assert shift[grabbed] == pytest.approx(8.0, abs=1.0)  # the grabbed point follows the pointer
    assert np.all(np.abs(shift[np.abs(p[:, 1] - 250) >= 100]) < 0.1)  # far points stay
    assert np.all(np.diff(shift[: grabbed + 1]) >= -1e-9)  # and the pull fades with distance
    document.undo(pair)
    assert document.truth(pair).line(line_id).right_strokes == (wire,)
