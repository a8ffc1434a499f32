"""The Annotate pane's strokes on the left view: brush, eraser and polyline, drawn live on the
truth layer as the mouse moves and recorded as one edit of the pair's truth when finished.

The brush paints the selected line (a new one when none is), the eraser clears every line under
it, a polyline collects clicked vertices (a rubber band shows it) until a double-click or Enter.
"""

from __future__ import annotations

import math

import numpy as np
from PySide6 import QtCore, QtGui, QtWidgets

from annotations.truth import Stroke, Truth, line_color

from .image_view import pixel_to_item


class StrokePainter:
    """The stroke being drawn on ``pane``'s left view (its tool, widths, truth layer, document)."""

    def __init__(self, pane):
        self.pane = pane
        self.kind: str | None = None  # "brush" or "erase" while a drag goes on
        self.points: list[tuple[float, float]] = []
        self._bases: dict[int, np.ndarray] = {}
        self._pending_truth: Truth | None = None
        self._line_ids: list[int] = []
        root = pane.view.panel("left").highlight_root
        self._band_item = QtWidgets.QGraphicsPathItem(root)  # the polyline's rubber band
        self._band_item.setZValue(20)
        self._cursor = QtWidgets.QGraphicsEllipseItem(root)  # the brush / eraser outline
        cursor_pen = QtGui.QPen(QtGui.QColor(255, 255, 255, 220), 0)
        cursor_pen.setCosmetic(True)
        self._cursor.setPen(cursor_pen)
        self._cursor.setZValue(21)
        self._cursor.hide()

    @property
    def polyline_open(self) -> bool:
        """A polyline has vertices and is not finished yet."""
        return bool(self.points) and self.pane.tool == "polyline"

    def reset(self) -> None:
        """Forget the stroke in progress (another pair is shown)."""
        self.cancel_polyline()
        self.kind, self._pending_truth, self._bases = None, None, {}

    def _stroke_lines(self, kind: str) -> tuple[Truth, list[int]]:
        pane = self.pane
        truth = pane.document.truth(pane.pair_id)
        if kind == "erase":
            return truth, list(truth.line_ids)
        if pane.active_line is None or pane.active_line not in truth.line_ids:
            truth = truth.with_new_line()
            pane.active_line = truth.line_ids[-1]
        return truth, [pane.active_line]

    # ------------------------------------------------------------------ mouse
    def press(self, x: float, y: float, double_click: bool) -> bool:
        """A left press with the brush, eraser or polyline tool."""
        pane = self.pane
        if pane.tool == "polyline":
            if not self.points:
                self._pending_truth, self._line_ids = self._stroke_lines("polyline")
            if double_click:
                self.finish_polyline()
            else:
                self.points.append((x, y))
                self.update_band(x, y)
            return True
        kind = "erase" if pane.tool == "eraser" else "brush"
        self.kind = kind
        self._pending_truth, self._line_ids = self._stroke_lines(kind)
        self._bases = pane.layer.begin(self._pending_truth, self._line_ids)
        self.points = [(x, y)]
        pane.layer.draw_stroke(self._line_ids, Stroke(kind, ((x, y),), pane.widths[pane.tool]))
        return True

    def move(self, x: float, y: float) -> bool:
        pane = self.pane
        if self.kind is None:
            return pane.tool == "polyline"
        last = self.points[-1]
        if math.hypot(x - last[0], y - last[1]) < 0.75:
            return True
        self.points.append((x, y))
        pane.layer.draw_stroke(
            self._line_ids, Stroke(self.kind, (last, (x, y)), pane.widths[pane.tool])
        )
        self.move_cursor(x, y)
        return True

    def release(self) -> bool:
        pane = self.pane
        if self.kind is None:
            return pane.tool == "polyline"
        kind, self.kind = self.kind, None
        stroke = Stroke(kind, tuple(self.points), pane.widths[pane.tool])
        self.points = []
        self._commit(stroke)
        return True

    def hover(self, x: float, y: float) -> None:
        self.move_cursor(x, y)
        if self.pane.tool == "polyline" and self.points:
            self.update_band(x, y)

    def _commit(self, stroke: Stroke) -> None:
        pane = self.pane
        truth = self._pending_truth
        lines = self._line_ids
        if stroke.kind == "erase":
            lines = pane.layer.lines_under(stroke, self._bases)
        for line_id in lines:
            truth = truth.with_stroke(line_id, stroke)
        bases, self._bases = self._bases, {}
        self._pending_truth = None
        if stroke.kind == "erase" and not lines:
            pane.layer.commit(pane.document.truth(pane.pair_id), stroke, bases)
            return
        box = pane.layer.commit(truth, stroke, bases)
        names = {"brush": "brush stroke", "polyline": "polyline", "erase": "eraser stroke"}
        where = f"line {lines[0]}" if len(lines) == 1 else "lines " + ", ".join(map(str, lines))
        pane.document.edit(pane.pair_id, truth, box, label=f"{names[stroke.kind]} on {where}")

    # ------------------------------------------------------------------ polyline
    def finish_polyline(self) -> None:
        pane = self.pane
        if pane.tool != "polyline" or not self.points:
            return
        points = self.points
        self.points = []
        self.update_band()
        stroke = Stroke("polyline", tuple(points), pane.widths["polyline"])
        self._bases = pane.layer.begin(self._pending_truth, self._line_ids)
        self._commit(stroke)

    def cancel_polyline(self) -> None:
        if self.polyline_open:
            self.points = []
            self._pending_truth = None
            self.update_band()

    def drop_vertex(self) -> None:
        """Take back the polyline's last vertex."""
        if self.polyline_open:
            self.points.pop()
            self.update_band()

    def update_band(self, x: float | None = None, y: float | None = None) -> None:
        """The rubber band through the polyline's vertices (and the cursor at ``x, y``)."""
        pane = self.pane
        path = QtGui.QPainterPath()
        points = list(self.points) if pane.tool == "polyline" else []
        if points and x is not None:
            points.append((x, y))
        if points:
            path.moveTo(pixel_to_item(*points[0]))
            for p in points[1:]:
                path.lineTo(pixel_to_item(*p))
        colour = QtGui.QColor(self._active_colour())
        colour.setAlpha(170)
        pen = QtGui.QPen(
            colour,
            pane.widths["polyline"],
            QtCore.Qt.PenStyle.SolidLine,
            QtCore.Qt.PenCapStyle.RoundCap,
            QtCore.Qt.PenJoinStyle.RoundJoin,
        )
        self._band_item.setPen(pen)
        self._band_item.setPath(path)

    def _active_colour(self) -> str:
        pane = self.pane
        truth = self._pending_truth or pane.layer.truth
        if truth is not None and pane.active_line in truth.line_ids:
            return truth.line(pane.active_line).color
        return line_color(truth.next_line_id() if truth is not None else 1)

    # ------------------------------------------------------------------ brush outline
    def move_cursor(self, x: float, y: float) -> None:
        pane = self.pane
        if pane.tool not in ("brush", "eraser"):
            self._cursor.hide()
            return
        r = pane.widths[pane.tool] / 2
        c = pixel_to_item(x, y)
        self._cursor.setRect(c.x() - r, c.y() - r, 2 * r, 2 * r)
        self._cursor.show()

    def hide_cursor(self) -> None:
        self._cursor.hide()
