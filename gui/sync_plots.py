"""The Sync pane's plots: the sync model (anchors, residuals, drops) and the offset suggestion (3.1)."""

from __future__ import annotations

from typing import Optional

import numpy as np
import pyqtgraph as pg
from PySide6 import QtCore, QtWidgets

from annotations.sync import Anchor, OffsetSuggestion, SyncModel

from .sync_views import LEFT_COLOUR, RIGHT_COLOUR


class ModelPanel(QtWidgets.QWidget):
    """Anchors table, model summary, and the residuals / dropped frames plot."""

    goTo = QtCore.Signal(int, int)
    deleteAnchor = QtCore.Signal(object)

    def __init__(self, parent: QtWidgets.QWidget | None = None):
        super().__init__(parent)
        self.table = QtWidgets.QTableWidget(0, 3)
        self.table.setHorizontalHeaderLabels(["Left", "Right", "Residual"])
        self.table.verticalHeader().setVisible(False)
        self.table.setSelectionBehavior(QtWidgets.QAbstractItemView.SelectionBehavior.SelectRows)
        self.table.setEditTriggers(QtWidgets.QAbstractItemView.EditTrigger.NoEditTriggers)
        self.table.horizontalHeader().setSectionResizeMode(QtWidgets.QHeaderView.ResizeMode.Stretch)
        self.table.setToolTip("Anchors: frames a person confirmed show the same moment. "
                              "Double-click to go there; Delete removes the selected one.")
        self.table.cellDoubleClicked.connect(self._double_clicked)
        self.delete_button = QtWidgets.QPushButton("Delete anchor")
        self.delete_button.clicked.connect(self._delete_clicked)
        self.summary = QtWidgets.QLabel("No anchors yet: step both streams to the same moment and press M.")
        self.summary.setWordWrap(True)
        self.summary.setTextInteractionFlags(QtCore.Qt.TextInteractionFlag.TextSelectableByMouse)
        self.plot = pg.PlotWidget()
        self.plot.setBackground((250, 250, 250))
        self.plot.setLabel("bottom", "left frame")
        self.plot.setLabel("left", "residual (frames)")
        self.plot.showGrid(x=True, y=True, alpha=0.2)
        self.plot.setYRange(-1.2, 1.2)
        self.plot.getPlotItem().setMenuEnabled(False)
        self.plot.setToolTip("Grey: each left frame's proposed right frame minus where the model puts it "
                             "(beyond ±0.5: its right frame was dropped). Blue dots: anchors, red crosses: "
                             "outlier anchors. Vertical lines: dropped frames (orange right, purple left; "
                             "hover for why).")
        self.curve = self.plot.plot([], [], pen=pg.mkPen((90, 90, 90), width=1))
        self.anchor_dots = pg.ScatterPlotItem(size=9, brush=pg.mkBrush(30, 120, 220), pen=None)
        self.outlier_dots = pg.ScatterPlotItem(size=11, symbol="x", brush=pg.mkBrush(220, 40, 40), pen=None)
        self.plot.addItem(self.anchor_dots)
        self.plot.addItem(self.outlier_dots)
        self.current = pg.InfiniteLine(angle=90, pen=pg.mkPen((0, 0, 0, 120), style=QtCore.Qt.PenStyle.DashLine))
        self.plot.addItem(self.current)
        self._drop_lines: list[pg.InfiniteLine] = []
        left = QtWidgets.QVBoxLayout()
        left.setContentsMargins(0, 0, 0, 0)
        left.addWidget(self.table, 1)
        left.addWidget(self.delete_button)
        layout = QtWidgets.QHBoxLayout(self)
        layout.setContentsMargins(4, 4, 4, 4)
        layout.addLayout(left, 0)
        right = QtWidgets.QVBoxLayout()
        right.addWidget(self.summary)
        right.addWidget(self.plot, 1)
        layout.addLayout(right, 1)
        self.table.setMinimumWidth(230)
        self.table.setMaximumWidth(300)
        self._anchors: tuple[Anchor, ...] = ()

    def show_model(self, anchors: tuple[Anchor, ...], model: Optional[SyncModel], error: str = "") -> None:
        self._anchors = anchors
        self.table.setRowCount(len(anchors))
        for row, a in enumerate(anchors):
            residual = ""
            if model is not None:
                k = model.anchors.index(a) if a in model.anchors else -1
                if k >= 0:
                    residual = f"{round(float(model.residuals[k]), 2) + 0.0:+.2f}" + (
                        "  outlier" if k in model.outliers else "")
            for col, text in enumerate((str(a.left), str(a.right), residual)):
                item = QtWidgets.QTableWidgetItem(text)
                item.setTextAlignment(QtCore.Qt.AlignmentFlag.AlignCenter)
                self.table.setItem(row, col, item)
        for line in self._drop_lines:
            self.plot.removeItem(line)
        self._drop_lines = []
        if model is None:
            self.curve.setData([], [])
            self.anchor_dots.clear()
            self.outlier_dots.clear()
            self.summary.setText(error or "No anchors yet: step both streams to the same moment and press M.")
            return
        matches = model.propose_all()
        self.curve.setData([m.left for m in matches],
                           [m.residual if m.status != "outside" else np.nan for m in matches], connect="finite")
        used = [k for k in range(len(model.anchors)) if k not in model.outliers]
        self.anchor_dots.setData([model.anchors[k].left for k in used], [model.residuals[k] for k in used])
        self.outlier_dots.setData([model.anchors[k].left for k in model.outliers],
                                  [float(np.clip(model.residuals[k], -1.1, 1.1)) for k in model.outliers])
        for d in model.drops:
            at = d.after + 0.5 if d.stream == "left" else model.left_for_right(d.after + 1) - 0.5
            colour = (230, 120, 0) if d.stream == "right" else (150, 60, 200)
            line = pg.InfiniteLine(pos=at, angle=90, pen=pg.mkPen(colour, width=2),
                                   label=f"{d.stream[0].upper()}−{d.size}",
                                   labelOpts={"position": 0.92, "color": colour, "fill": (255, 255, 255, 200)})
            line.setToolTip(f"{d.size} {d.stream} frame(s) dropped after {d.stream} frame {d.after} "
                            f"({d.source}): {d.detail}")
            self.plot.addItem(line)
            self._drop_lines.append(line)
        lines = [model.summary() + "  (grey: proposal residual · dots: anchors · lines: drops)"]
        dropped = model.dropped_left_frames()
        if dropped:
            shown = ", ".join(str(i) for i in dropped[:8]) + (" …" if len(dropped) > 8 else "")
            lines.append(f"Left frames without a right frame (dropped): {shown}")
        lines.extend(f"⚠ {w}" for w in model.warnings)
        if error:
            lines.append(f"⚠ {error}")
        self.summary.setText("\n".join(lines))

    def set_current(self, left: int) -> None:
        self.current.setPos(left)

    def selected_anchor(self) -> Optional[Anchor]:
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


class OffsetPanel(QtWidgets.QWidget):
    """The suggested offset: both motion-energy signals aligned at it, and the correlation per lag."""

    apply = QtCore.Signal(int)
    compute = QtCore.Signal()

    def __init__(self, parent: QtWidgets.QWidget | None = None):
        super().__init__(parent)
        self.label = QtWidgets.QLabel("The offset is suggested when the footage opens (O recomputes it).")
        self.label.setWordWrap(True)
        self.apply_button = QtWidgets.QPushButton("Apply: right = left + offset")
        self.apply_button.setEnabled(False)
        self.apply_button.clicked.connect(lambda: self.apply.emit(self.suggestion.offset))
        self.compute_button = QtWidgets.QPushButton("Suggest offset (O)")
        self.compute_button.clicked.connect(self.compute.emit)
        self.signals = pg.PlotWidget()
        self.correlation = pg.PlotWidget()
        for plot, bottom, left in ((self.signals, "left frame (drop-corrected clock)", "motion energy (z)"),
                                   (self.correlation, "lag: right frame − left frame", "correlation")):
            plot.setBackground((250, 250, 250))
            plot.setLabel("bottom", bottom)
            plot.setLabel("left", left)
            plot.showGrid(x=True, y=True, alpha=0.2)
            plot.getPlotItem().setMenuEnabled(False)
            plot.getAxis("left").enableAutoSIPrefix(False)
        self.signals.addLegend(offset=(-6, 4), labelTextSize="8pt", brush=(255, 255, 255, 210))
        self.left_curve = self.signals.plot([], [], pen=pg.mkPen(LEFT_COLOUR, width=1.5), name="left")
        self.right_curve = self.signals.plot([], [], pen=pg.mkPen(RIGHT_COLOUR, width=1.5),
                                             name="right, shifted by the offset")
        self.corr_curve = self.correlation.plot([], [], pen=pg.mkPen((60, 60, 60), width=1.5))
        self.peak_line = pg.InfiniteLine(angle=90, pen=pg.mkPen((220, 40, 40), width=1.5))
        self.correlation.addItem(self.peak_line)
        self.suggestion: Optional[OffsetSuggestion] = None
        buttons = QtWidgets.QVBoxLayout()
        buttons.addWidget(self.label)
        buttons.addWidget(self.compute_button)
        buttons.addWidget(self.apply_button)
        buttons.addStretch(1)
        holder = QtWidgets.QWidget()
        holder.setLayout(buttons)
        holder.setMaximumWidth(300)
        layout = QtWidgets.QHBoxLayout(self)
        layout.setContentsMargins(4, 4, 4, 4)
        layout.addWidget(holder)
        layout.addWidget(self.signals, 3)
        layout.addWidget(self.correlation, 2)

    def show_suggestion(self, s: Optional[OffsetSuggestion], message: str = "") -> None:
        self.suggestion = s
        self.apply_button.setEnabled(s is not None)
        if s is None:
            self.label.setText(message or "No offset suggestion.")
            for curve in (self.left_curve, self.right_curve, self.corr_curve):
                curve.setData([], [])
            return
        x_l = np.arange(s.left_signal.size)
        x_r = np.arange(s.right_signal.size) - s.offset
        self.left_curve.setData(x_l, s.left_signal, connect="finite")
        self.right_curve.setData(x_r, s.right_signal, connect="finite")
        finite = np.isfinite(s.correlation)
        self.corr_curve.setData(s.lags[finite], s.correlation[finite])
        self.peak_line.setPos(s.offset)
        verdict = "" if s.confident else "\n⚠ the peak does not stand out: check it by eye"
        drops = f"; {len(s.drops)} drop(s) corrected for" if s.drops else ""
        self.label.setText(f"Suggested offset: right = left {s.offset:+d} frames\n"
                           f"(correlation {s.peak:.2f}, next best {s.runner_up:.2f}{drops}){verdict}")
