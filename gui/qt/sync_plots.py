"""The Sync pane's sync model plot: offset per left frame, unsure stretches, anchors, drops
(3.1)."""

from __future__ import annotations

import numpy as np
import pyqtgraph as pg
from PySide6 import QtCore, QtWidgets

from annotations.sync_model import Anchor, SyncModel


class ModelPanel(QtWidgets.QWidget):
    """Anchors table, unsure stretches, model summary, and the offset / margins / drops plot."""

    goTo = QtCore.Signal(int, int)
    deleteAnchor = QtCore.Signal(object)
    unsureClicked = QtCore.Signal(int)

    def __init__(self, parent: QtWidgets.QWidget | None = None):
        super().__init__(parent)
        self.table = QtWidgets.QTableWidget(0, 3)
        self.table.setHorizontalHeaderLabels(["Left", "Right", "Offset"])
        self.table.verticalHeader().setVisible(False)
        self.table.setSelectionBehavior(QtWidgets.QAbstractItemView.SelectionBehavior.SelectRows)
        self.table.setEditTriggers(QtWidgets.QAbstractItemView.EditTrigger.NoEditTriggers)
        self.table.horizontalHeader().setSectionResizeMode(QtWidgets.QHeaderView.ResizeMode.Stretch)
        self.table.setToolTip(
            "Anchors: frames a person confirmed show the same moment. "
            "Double-click to go there; Delete removes the selected one."
        )
        self.table.cellDoubleClicked.connect(self._double_clicked)
        self.delete_button = QtWidgets.QPushButton("Delete anchor")
        self.delete_button.clicked.connect(self._delete_clicked)
        self.summary = QtWidgets.QLabel(
            "No anchors yet: step both streams to the same moment and press M."
        )
        self.summary.setWordWrap(True)
        self.summary.setTextInteractionFlags(QtCore.Qt.TextInteractionFlag.TextSelectableByMouse)
        self.plot = pg.PlotWidget()
        self.plot.setBackground((250, 250, 250))
        self.plot.setLabel("bottom", "left frame")
        self.plot.setLabel("left", "right − left (frames)")
        self.plot.showGrid(x=True, y=True, alpha=0.2)
        self.plot.getPlotItem().setMenuEnabled(False)
        self.plot.setToolTip(
            "Black: each left frame's proposed offset (right − left), green dots where "
            "the match is clear. Red bands: unsure stretches (add an anchor there). "
            "Blue dots: anchors. "
            "Vertical lines: dropped frames (orange right, purple left; hover for why)."
        )
        self.curve = self.plot.plot([], [], pen=pg.mkPen((60, 60, 60), width=1))
        self.sure_dots = pg.ScatterPlotItem(size=4, brush=pg.mkBrush(40, 160, 60), pen=None)
        self.anchor_dots = pg.ScatterPlotItem(size=10, brush=pg.mkBrush(30, 120, 220), pen=None)
        self.plot.addItem(self.sure_dots)
        self.plot.addItem(self.anchor_dots)
        self._regions: list[pg.LinearRegionItem] = []
        self.unsure_list = QtWidgets.QListWidget()
        self.unsure_list.setToolTip(
            "Unsure stretches: the images do not say clearly which right frame "
            "matches. "
            "Click one to go there, check the frames and mark an anchor (M)."
        )
        self.unsure_list.itemClicked.connect(
            lambda item: self.unsureClicked.emit(int(item.data(QtCore.Qt.ItemDataRole.UserRole)))
        )
        self.current = pg.InfiniteLine(
            angle=90, pen=pg.mkPen((0, 0, 0, 120), style=QtCore.Qt.PenStyle.DashLine)
        )
        self.plot.addItem(self.current)
        self._drop_lines: list[pg.InfiniteLine] = []
        left = QtWidgets.QVBoxLayout()
        left.setContentsMargins(0, 0, 0, 0)
        left.addWidget(self.table, 2)
        left.addWidget(self.delete_button)
        left.addWidget(QtWidgets.QLabel("Unsure stretches"))
        left.addWidget(self.unsure_list, 1)
        layout = QtWidgets.QHBoxLayout(self)
        layout.setContentsMargins(4, 4, 4, 4)
        layout.addLayout(left, 0)
        right = QtWidgets.QVBoxLayout()
        right.addWidget(self.summary)
        right.addWidget(self.plot, 1)
        layout.addLayout(right, 1)
        self.table.setMinimumWidth(180)
        self.table.setMaximumWidth(260)
        self.unsure_list.setMaximumWidth(260)
        self._anchors: tuple[Anchor, ...] = ()

    def show_model(
        self, anchors: tuple[Anchor, ...], model: SyncModel | None, error: str = ""
    ) -> None:
        self._anchors = anchors
        self.table.setRowCount(len(anchors))
        for row, a in enumerate(anchors):
            for col, text in enumerate((str(a.left), str(a.right), f"{a.right - a.left:+d}")):
                item = QtWidgets.QTableWidgetItem(text)
                item.setTextAlignment(QtCore.Qt.AlignmentFlag.AlignCenter)
                self.table.setItem(row, col, item)
        for item in self._drop_lines + self._regions:
            self.plot.removeItem(item)
        self._drop_lines, self._regions = [], []
        self.unsure_list.clear()
        if model is None:
            self.curve.setData([], [])
            self.sure_dots.clear()
            self.anchor_dots.clear()
            self.summary.setText(error or "No proposal yet: open two streams.")
            return
        matches = model.propose_all()
        x = np.array([m.left for m in matches], dtype=float)
        y = np.array([m.right - m.left if m.proposed else np.nan for m in matches], dtype=float)
        self.curve.setData(x, y, connect="finite")
        sure = np.array([m.matched for m in matches])
        self.sure_dots.setData(x[sure], y[sure])
        self.anchor_dots.setData(
            [a.left for a in model.anchors], [a.right - a.left for a in model.anchors]
        )
        for first, last in model.unsure_stretches():
            region = pg.LinearRegionItem(
                (first - 0.5, last + 0.5),
                movable=False,
                brush=pg.mkBrush(230, 60, 60, 50),
                pen=pg.mkPen(None),
            )
            self.plot.addItem(region)
            self._regions.append(region)
            text = f"left {first}" if first == last else f"left {first}–{last}"
            count = last - first + 1
            item = QtWidgets.QListWidgetItem(f"{text} ({count} frame{'s' if count > 1 else ''})")
            item.setData(QtCore.Qt.ItemDataRole.UserRole, first)
            self.unsure_list.addItem(item)
        for d in model.drops:
            at = d.after + 0.5 if d.stream == "left" else model.left_for_right(d.after + 1) - 0.5
            colour = (230, 120, 0) if d.stream == "right" else (150, 60, 200)
            line = pg.InfiniteLine(
                pos=at,
                angle=90,
                pen=pg.mkPen(colour, width=2),
                label=f"{d.stream[0].upper()}−{d.size}",
                labelOpts={"position": 0.92, "color": colour, "fill": (255, 255, 255, 200)},
            )
            line.setToolTip(
                f"{d.size} {d.stream} frame(s) dropped after {d.stream} frame {d.after}: {d.detail}"
            )
            self.plot.addItem(line)
            self._drop_lines.append(line)
        lines = [model.summary()]
        lines.extend(f"⚠ {w}" for w in model.warnings)
        if error:
            lines.append(f"⚠ {error}")
        self.summary.setText("\n".join(lines))

    def set_current(self, left: int) -> None:
        self.current.setPos(left)

    def selected_anchor(self) -> Anchor | None:
        rows = self.table.selectionModel().selectedRows()
        if not rows:
            return None
        row = rows[0].row()
        return self._anchors[row] if row < len(self._anchors) else None

    def _double_clicked(self, row: int, _col: int) -> None:
        if row < len(self._anchors):
            self.goTo.emit(self._anchors[row].left, self._anchors[row].right)

    def _delete_clicked(self) -> None:
        anchor = self.selected_anchor()
        if anchor is not None:
            self.deleteAnchor.emit(anchor)
