"""The Annotate pane's right view: the selected line's right-view strokes (stereo truth, issue 21).

"Propose right view" matches the selected line's left strokes along their rows
in the right view (:func:`annotations.stereo_truth.propose_right`) in a worker
thread and makes the result the line's right strokes: one undo step, so Undo
rejects it. "Clear right view" removes them (one undo step). In the right panel
(view "Both") the brush and the polyline (click vertices, double click or Enter
ends, Escape drops it) add strokes, the eraser cuts them where it passes and the
Edit tool (V) drags them along their rows (the disparity; nearby points follow), each
one undo step, so a bad proposal is accepted, dragged, mended or redrawn.
"""

from __future__ import annotations

import dataclasses

import numpy as np
from PySide6 import QtCore, QtGui, QtWidgets

from annotations.stereo_truth import propose_right
from annotations.truth import LineInstance, Stroke
from pipeline.errors import CatenaryError
from pipeline.progress import sub_progress

from .workers import Worker, WorkerSlot


def chains(strokes) -> list[tuple[np.ndarray, float]]:
    """Non-erase strokes joined where one ends within 1 px of where the next begins: ``(points,
    width)``.

    One long curve per wire gives the proposal's plane fit the whole span to work with.
    """
    out: list[tuple[np.ndarray, float]] = []
    for stroke in (s for s in strokes if s.kind != "erase"):
        pts = stroke.points_array()
        if out and np.hypot(*(out[-1][0][-1] - pts[0])) <= 1.0:
            out[-1] = (np.vstack([out[-1][0], pts[1:]]), max(out[-1][1], stroke.width))
        else:
            out.append((pts, stroke.width))
    return out


def propose_line(line: LineInstance, left, right, max_disparity: int, progress=None, cancel=None):
    """Right-view strokes proposed for ``line``: one per chain of its left strokes (a tuple)."""
    parts = chains(line.strokes)
    out = []
    for k, (points, width) in enumerate(parts):
        proposal = propose_right(
            points,
            left,
            right,
            max_disparity,
            width,
            progress=sub_progress(progress, k / len(parts), (k + 1) / len(parts)),
            cancel=cancel,
        )
        out.append(proposal.stroke(width))
    return tuple(out)


class RightView(QtCore.QObject):
    """Draws the selected line's right strokes in the right panel and runs the proposal."""

    def __init__(self, pane):
        super().__init__(pane)
        self.pane = pane
        self.panel = pane.view.panel("right")
        self.item = QtWidgets.QGraphicsPathItem(self.panel.highlight_root)
        self.item.setZValue(15)
        self.slot = WorkerSlot(self)
        self.slot.busyChanged.connect(self._busy)
        self._points: list[tuple[float, float]] = []
        self._tool: str | None = None  # the right-view tool of the stroke in progress
        self.propose_button = QtWidgets.QPushButton(
            "Propose right view",
            toolTip="Find the selected line in the right view along the same rows "
            "(stereo truth: gives its true depth); Undo rejects it",
        )
        self.clear_button = QtWidgets.QPushButton(
            "Clear right", toolTip="Remove the selected line's right-view strokes"
        )
        self.cancel_button = QtWidgets.QPushButton("Cancel", toolTip="Stop the proposal")
        self.cancel_button.hide()
        self.propose_button.clicked.connect(self.propose)
        self.clear_button.clicked.connect(self.clear)
        self.cancel_button.clicked.connect(self.slot.cancel)
        self.status = QtWidgets.QLabel(wordWrap=True)

    def widgets(self) -> list[QtWidgets.QWidget]:
        return [self.propose_button, self.clear_button, self.cancel_button]

    # ------------------------------------------------------------------ drawing
    def refresh(self) -> None:
        """Show the selected line's right strokes (in its colour) and say how many points they
        have."""
        truth, line_id = self.pane.layer.truth, self.pane.active_line
        path = QtGui.QPainterPath()
        line = truth.line(line_id) if truth is not None and line_id in truth.line_ids else None
        width = 1.0
        for stroke in line.right_strokes if line is not None else ():
            pts = stroke.points
            path.moveTo(*pts[0])
            for x, y in pts[1:]:
                path.lineTo(x, y)
            width = stroke.width
        pen = QtGui.QPen(
            QtGui.QColor(line.color if line is not None else "#ffffff"), max(width, 1.0)
        )
        pen.setCapStyle(QtCore.Qt.PenCapStyle.RoundCap)
        self.item.setPen(pen)
        self.item.setPath(path)
        has_left = line is not None and any(s.kind != "erase" for s in line.strokes)
        self.propose_button.setEnabled(has_left and not self.slot.busy)
        self.clear_button.setEnabled(
            line is not None and bool(line.right_strokes) and not self.slot.busy
        )
        if line is None:
            self.status.setText("")
        else:
            n = sum(len(s.points) for s in line.right_strokes)
            self.status.setText(
                f"Right view: {len(line.right_strokes)} stroke(s), {n} points"
                if n
                else "Right view: not marked"
            )

    # ------------------------------------------------------------------ actions
    def propose(self) -> None:
        pane = self.pane
        if pane.pair_id is None or pane.active_line is None or self.slot.busy:
            return
        try:
            from pipeline.depth import max_disparity_for
            from pipeline.parameters import Parameters

            left, right = pane.document.images(pane.pair_id)
            calibration = pane.document.project.calibration()
            dmax = max_disparity_for(
                calibration.cropped_Q(),
                calibration.unit,
                Parameters().min_working_distance,
                left.shape[1],
            )
        except CatenaryError as exc:
            QtWidgets.QMessageBox.warning(pane, "Propose right view", str(exc))
            return
        pair_id, line = pane.pair_id, pane.document.truth(pane.pair_id).line(pane.active_line)
        worker = Worker(propose_line, line, left, right, dmax, label="propose right view")
        worker.progressed.connect(lambda f, m: pane.message.emit(f"{m} ({f:.0%})"))
        worker.succeeded.connect(lambda strokes: self._proposed(pair_id, line.id, strokes))
        worker.failed.connect(
            lambda text: QtWidgets.QMessageBox.warning(pane, "Propose right view", text)
        )
        worker.cancelled.connect(lambda: pane.message.emit("Right-view proposal cancelled"))
        self.slot.start(worker)

    def _proposed(self, pair_id: str, line_id: int, strokes) -> None:
        pane = self.pane
        truth = pane.document.truth(pair_id)
        if line_id not in truth.line_ids:
            return  # the line was deleted meanwhile
        pane.document.edit(
            pair_id,
            truth.with_right_strokes(line_id, strokes),
            None,
            label=f"proposed right view of line {line_id}",
        )
        if pane.view.mode != "both":
            pane.view.set_mode("both")
        pane.message.emit(
            f"Line {line_id} proposed in the right view: Ctrl+Z rejects it, "
            "or clear it and brush it in the right view"
        )

    def clear(self) -> None:
        pane = self.pane
        if pane.pair_id is None or pane.active_line is None:
            return
        truth = pane.document.truth(pane.pair_id)
        pane.document.edit(
            pane.pair_id,
            truth.with_right_strokes(pane.active_line, ()),
            None,
            label=f"cleared right view of line {pane.active_line}",
        )

    def _busy(self, busy: bool) -> None:
        self.cancel_button.setVisible(busy)
        self.refresh()

    # ------------------------------------------------------------------ drawing in the right view
    def press(self, x: float, y: float, double: bool = False) -> bool:
        """Brush and eraser start a drag; the polyline adds a vertex (a double click ends it)."""
        tool = self.pane.tool
        if self.pane.active_line is None or tool not in ("brush", "polyline", "eraser", "edit"):
            self.pane.message.emit(
                "Select a line and the brush, polyline, eraser or edit tool to mark "
                "it in the right view"
            )
            return True
        if tool == "edit":
            self._tool, self._points = tool, [(x, y)]
            return True
        if tool == "polyline":
            if double:
                self.finish()
            else:
                self._points.append((x, y))
                self._tool = tool
                self._draw_live()
            return True
        self._tool = tool
        self._points = [(x, y)]
        return True

    def move(self, x: float, y: float) -> bool:
        """Draw the live stroke; False when no stroke is being dragged (the view pans as usual)."""
        if not self._points or self._tool == "polyline":
            return self._tool == "polyline" and bool(self._points)
        if self._tool == "edit":
            self._points[1:] = [(x, y)]
            self._draw_dragged()
            return True
        self._points.append((x, y))
        self._draw_live()
        return True

    def hover(self, x: float, y: float) -> None:
        """The polyline's rubber band to the pointer."""
        if self._tool == "polyline" and self._points:
            self._draw_live((x, y))

    def release(self, x: float | None = None, y: float | None = None) -> bool:
        if not self._points or self._tool == "polyline":
            return self._tool == "polyline" and bool(self._points)
        if self._tool == "edit" and x is not None and y is not None:
            self._points[1:] = [(x, y)]  # the drag ends where the button is let go
        points, self._points = self._points, []
        tool, self._tool = self._tool, None
        if tool == "edit":
            self._drag(points)
        elif tool == "eraser":
            self._erase(np.asarray(points, np.float64), self.pane.widths["eraser"] / 2.0)
        else:
            self._add(Stroke("brush", tuple(points), self.pane.widths["brush"]), "brush stroke")
        return True

    def finish(self) -> bool:
        """End the right view's polyline (Enter, double click); False when none is being drawn."""
        if self._tool != "polyline" or not self._points:
            return False
        points, self._points, self._tool = self._points, [], None
        if len(points) >= 2:
            self._add(Stroke("polyline", tuple(points), self.pane.widths["polyline"]), "polyline")
        else:
            self.refresh()
        return True

    def cancel(self) -> bool:
        """Drop the polyline being drawn (Escape); False when none is."""
        if self._tool != "polyline" or not self._points:
            return False
        self._points, self._tool = [], None
        self.refresh()
        return True

    def _draw_live(self, pointer: tuple[float, float] | None = None) -> None:
        self.refresh()
        path = self.item.path()
        points = self._points + ([pointer] if pointer is not None else [])
        path.moveTo(*points[0])
        for x, y in points[1:]:
            path.lineTo(x, y)
        self.item.setPath(path)

    def _dragged_strokes(self, points) -> tuple[Stroke, ...] | None:
        """The selected line's right strokes after an Edit drag from ``points[0]`` to ``points[-1]``
        (None: the drag did not move them)."""
        pane = self.pane
        truth = pane.document.truth(pane.pair_id)
        if pane.active_line not in truth.line_ids or len(points) < 2:
            return None
        strokes = truth.line(pane.active_line).right_strokes
        (x0, y0), (x1, _) = points[0], points[-1]
        moved = drag_along_rows(strokes, (x0, y0), x1 - x0)
        return None if moved == strokes else moved

    def _draw_dragged(self) -> None:
        """Show the right strokes as the drag under way would leave them."""
        moved = self._dragged_strokes(self._points)
        if moved is None:
            return
        path = QtGui.QPainterPath()
        for stroke in moved:
            path.moveTo(*stroke.points[0])
            for x, y in stroke.points[1:]:
                path.lineTo(x, y)
        self.item.setPath(path)

    def _drag(self, points) -> None:
        """Commit an Edit drag of the right strokes (one undo step)."""
        pane = self.pane
        moved = self._dragged_strokes(points)
        if moved is None:
            self.refresh()
            return
        truth = pane.document.truth(pane.pair_id)
        pane.document.edit(
            pane.pair_id,
            truth.with_right_strokes(pane.active_line, moved),
            None,
            label=f"right-view drag on line {pane.active_line}",
        )

    def _add(self, stroke: Stroke, what: str) -> None:
        pane = self.pane
        truth = pane.document.truth(pane.pair_id)
        if pane.active_line in truth.line_ids:
            pane.document.edit(
                pane.pair_id,
                truth.with_right_stroke(pane.active_line, stroke),
                None,
                label=f"right-view {what} on line {pane.active_line}",
            )

    def _erase(self, path: np.ndarray, radius: float) -> None:
        """Cut the selected line's right strokes where the eraser passed (one undo step)."""
        pane = self.pane
        truth = pane.document.truth(pane.pair_id)
        if pane.active_line not in truth.line_ids:
            return
        line = truth.line(pane.active_line)
        kept = erase_strokes(line.right_strokes, path, radius)
        if kept == line.right_strokes:
            self.refresh()
            return
        pane.document.edit(
            pane.pair_id,
            truth.with_right_strokes(line.id, kept),
            None,
            label=f"right-view eraser stroke on line {line.id}",
        )


DRAG_SIGMA_PX = 25.0
"""How far along the wire an Edit drag in the right view reaches (Gaussian falloff, image px)."""


def drag_along_rows(
    strokes, grab: tuple[float, float], dx: float, sigma: float = DRAG_SIGMA_PX
) -> tuple[Stroke, ...]:
    """``strokes`` with their points moved ``dx`` along their rows, fully at ``grab`` and less with
    distance (Gaussian, ``sigma`` px): a rectified right-view wire stays on the rows of the left
    one, so only its disparity is dragged (section 3.2.4). Unmoved strokes stay as they are."""
    out: list[Stroke] = []
    gx, gy = grab
    for stroke in strokes:
        p = np.asarray(stroke.points, np.float64).reshape(-1, 2)
        weight = np.exp(-((p[:, 0] - gx) ** 2 + (p[:, 1] - gy) ** 2) / (2.0 * sigma**2))
        shift = dx * weight
        if not np.any(np.abs(shift) >= 0.01):
            out.append(stroke)
            continue
        moved = p.copy()
        moved[:, 0] += shift
        out.append(dataclasses.replace(stroke, points=tuple(map(tuple, moved.tolist()))))
    return tuple(out)


def erase_strokes(strokes, path: np.ndarray, radius: float) -> tuple[Stroke, ...]:
    """``strokes`` with the parts within ``radius`` (plus their half width) of the eraser ``path``
    removed:
    each stroke is resampled every pixel and split where the eraser cut it; unchanged strokes stay
    as they are."""
    from scipy.spatial import cKDTree

    from annotations.stereo_truth import resample

    eraser = cKDTree(resample(path) if len(path) > 1 else path)
    out: list[Stroke] = []
    for stroke in strokes:
        pts = resample(stroke.points_array())
        hit = eraser.query(pts)[0] <= radius + stroke.width / 2.0
        if not hit.any():
            out.append(stroke)
            continue
        edges = np.flatnonzero(np.diff(np.r_[0, ~hit, 0]))
        for a, b in zip(edges[::2], edges[1::2], strict=True):
            if b - a >= 2:
                out.append(Stroke(stroke.kind, tuple(map(tuple, pts[a:b].tolist())), stroke.width))
    return tuple(out)
