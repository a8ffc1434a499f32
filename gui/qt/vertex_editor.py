"""The Annotate pane's Edit tool (V): move, insert and delete the vertices of a stroke, change its
width.

Click a line to pick its stroke nearest the click (brush or polyline; handles show its vertices).
Drag a handle to move that vertex; press on the stroke between two vertices to insert one there (and
drag it); Delete removes the vertex picked last; the width box (and ``[`` ``]``) sets the stroke's
width. Each change replaces that one stroke of the line: one undo step, saved like a stroke.
"""

from __future__ import annotations

import dataclasses
import math

import numpy as np
import pyqtgraph as pg
from PySide6 import QtCore, QtGui, QtWidgets

from annotations.truth import Stroke, Truth

from .image_view import ImagePanel, pixel_to_item

HANDLE_PX = 9  # handle size on screen
PICK_PX = 7  # how near (screen px) a press must be to a handle or the stroke


def segment_distance(points: np.ndarray, x: float, y: float) -> tuple[np.ndarray, np.ndarray]:
    """Distance from ``(x, y)`` to each segment of ``points`` and the place (0..1) of the nearest
    point."""
    p = np.asarray(points, np.float64).reshape(-1, 2)
    if len(p) == 1:
        return np.array([math.hypot(x - p[0, 0], y - p[0, 1])]), np.zeros(1)
    a, b = p[:-1], p[1:]
    ab = b - a
    length2 = np.maximum((ab**2).sum(axis=1), 1e-12)
    t = np.clip(((x - a[:, 0]) * ab[:, 0] + (y - a[:, 1]) * ab[:, 1]) / length2, 0.0, 1.0)
    near = a + ab * t[:, None]
    return np.hypot(near[:, 0] - x, near[:, 1] - y), t


class VertexEditor:
    """Vertex handles of one picked stroke on the left panel, and the edits made through them."""

    def __init__(self, pane, panel: ImagePanel):
        self.pane = pane
        self.panel = panel
        self.line_id: int | None = None
        self.index: int | None = None  # which stroke of the line
        self.points: list[tuple[float, float]] = []
        self.width = 1.0
        self.kind = "polyline"
        self.vertex: int | None = None  # the vertex picked last (Delete removes it)
        self._drag: int | None = None
        self._changed = ""  # label of the pending drag's change
        pen = QtGui.QPen(QtGui.QColor(255, 255, 255, 230), 1.5, QtCore.Qt.PenStyle.DashLine)
        pen.setCosmetic(True)
        self.path_item = QtWidgets.QGraphicsPathItem(panel.highlight_root)
        self.path_item.setPen(pen)
        self.path_item.setZValue(22)
        self.handles = pg.ScatterPlotItem(
            size=HANDLE_PX,
            symbol="s",
            pxMode=True,
            pen=pg.mkPen("#202124", width=1),
            brush=pg.mkBrush(255, 255, 255, 230),
        )
        self.handles.setParentItem(panel.highlight_root)
        self.handles.setZValue(23)

    # ------------------------------------------------------------------ picking
    @property
    def active(self) -> bool:
        return self.line_id is not None

    def _screen_px(self) -> float:
        """Image pixels per screen pixel at the current zoom."""
        size = self.panel.viewbox.viewPixelSize()
        return float(size[0]) if size and size[0] > 0 else 1.0

    def pick(self, truth: Truth, x: float, y: float) -> bool:
        """Pick the stroke (not an erase stroke) nearest ``(x, y)`` of the line there; False when
        none."""
        reach = PICK_PX * self._screen_px()
        best = None
        for line in truth.lines:
            for k, stroke in enumerate(line.strokes):
                if stroke.kind == "erase":
                    continue
                d = float(segment_distance(stroke.points_array(), x, y)[0].min()) - stroke.width / 2
                if d <= reach and (best is None or d < best[0]):
                    best = (d, line.id, k)
        if best is None:
            self.clear()
            return False
        self.select(truth, best[1], best[2])
        return True

    def select(self, truth: Truth, line_id: int, index: int) -> None:
        stroke = truth.line(line_id).strokes[index]
        self.line_id, self.index = line_id, index
        self.points, self.width, self.kind = list(stroke.points), stroke.width, stroke.kind
        self.vertex = None
        self._draw()

    def sync(self, truth: Truth | None) -> None:
        """Follow the truth after undo/redo or other edits: keep the pick if that stroke still
        exists."""
        if not self.active:
            return None
        if truth is None:
            return self.clear()
        if self.line_id not in truth.line_ids or self.index >= len(
            truth.line(self.line_id).strokes
        ):
            return self.clear()
        vertex = self.vertex
        self.select(truth, self.line_id, self.index)
        self.vertex = vertex if vertex is not None and vertex < len(self.points) else None
        self._draw()

    def clear(self) -> None:
        shown = bool(self.points)
        self.line_id = self.index = self.vertex = self._drag = None
        self.points = []
        if shown:
            self._draw()

    # ------------------------------------------------------------------ mouse
    def press(self, truth: Truth, x: float, y: float) -> None:
        if self.active:
            reach = PICK_PX * self._screen_px()
            pts = np.array(self.points)
            d = np.hypot(pts[:, 0] - x, pts[:, 1] - y)
            if d.min() <= reach:
                self._drag = self.vertex = int(np.argmin(d))
                self._changed = ""
                return
            dist, t = segment_distance(pts, x, y)
            k = int(np.argmin(dist))
            if len(pts) > 1 and dist[k] <= max(reach, self.width / 2):
                a, b = pts[k], pts[k + 1]
                self.points.insert(k + 1, tuple(a + (b - a) * t[k]))
                self._drag = self.vertex = k + 1
                self._changed = f"inserting a vertex in line {self.line_id}"
                self._draw()
                return
        self.pick(truth, x, y)

    def move(self, x: float, y: float) -> None:
        if self._drag is None:
            return
        self.points[self._drag] = (x, y)
        if not self._changed.startswith("inserting"):
            self._changed = f"moving a vertex of line {self.line_id}"
        self._draw()

    def release(self) -> None:
        if self._drag is None:
            return
        self._drag = None
        if self._changed:
            self._commit(self._changed)

    @property
    def dragging(self) -> bool:
        return self._drag is not None

    # ------------------------------------------------------------------ edits
    def delete_vertex(self) -> bool:
        """Delete the vertex picked last (a stroke keeps at least one); False when there is none."""
        if not self.active or self.vertex is None or len(self.points) < 2:
            return False
        del self.points[self.vertex]
        self.vertex = min(self.vertex, len(self.points) - 1)
        self._commit(f"deleting a vertex of line {self.line_id}")
        return True

    def set_width(self, width: float) -> None:
        if self.active and abs(width - self.width) > 1e-9:
            self.width = float(width)
            self._commit(f"width of a stroke of line {self.line_id}")

    def _commit(self, label: str) -> None:
        pane = self.pane
        truth = pane.document.truth(pane.pair_id)
        line = truth.line(self.line_id)
        strokes = list(line.strokes)
        strokes[self.index] = Stroke(self.kind, tuple(self.points), self.width)
        new = truth.with_line(dataclasses.replace(line, strokes=tuple(strokes)))
        if new != truth:
            pane.document.edit(pane.pair_id, new, label=label)
        self._draw()

    # ------------------------------------------------------------------ drawing
    def _draw(self) -> None:
        path = QtGui.QPainterPath()
        if self.points:
            path.moveTo(pixel_to_item(*self.points[0]))
            for p in self.points[1:]:
                path.lineTo(pixel_to_item(*p))
        self.path_item.setPath(path)
        spots = [
            {
                "pos": pixel_to_item(*p),
                "brush": pg.mkBrush("#ffd400" if k == self.vertex else "#ffffff"),
            }
            for k, p in enumerate(self.points)
        ]
        self.handles.setData(spots)
