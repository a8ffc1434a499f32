"""The Compare pane: two runs of the project side by side (FiftyOne-style evaluation comparison).

Pick run A and run B; :func:`annotations.run_compare.compare_runs` scores
both on the pairs both have done (worker thread). The table gives each
stage's TP, FP, FN, TPR (eq. 73), FPPI (eq. 76) and FPR (eq. 79) for A and
B; the list gives every true line whose fate changed (found by A's last
stage and lost by B's, with the stage and reason, or the other way round)
and each pair's last-stage counts. Picking a row shows that pair with run A's
last-stage lines on the left and run B's on the right (zoom linked), the
line centred.
"""

from __future__ import annotations

import html
import math

import numpy as np
from PySide6 import QtCore, QtGui, QtWidgets

from annotations.run_compare import RunComparison, compare_runs
from annotations.run_records import open_project_run
from pipeline.errors import CatenaryError

from .dialogs import show_error
from .document import ProjectDocument
from .image_view import StereoImageView
from .run_selector import RunLoader
from .workers import Worker, WorkerSlot

FIGURES = (
    ("TP", "TP", "{:d}"),
    ("FP", "FP", "{:d}"),
    ("FN", "FN", "{:d}"),
    ("TPR", "TPR", "{:.1%}"),
    ("FPPI", "FPPI", "{:.2f}"),
    ("FPR", "FPR", "{:.1%}"),
)
BETTER_HIGH = {"TP", "TPR"}
RIGHT = QtCore.Qt.AlignmentFlag.AlignRight | QtCore.Qt.AlignmentFlag.AlignVCenter
A_RGB, B_RGB, TRUTH_RGB = (255, 170, 40), (60, 200, 255), (255, 255, 255)


def _fmt(fmt: str, value) -> str:
    if value is None or (isinstance(value, float) and math.isnan(value)):
        return "—"
    return fmt.format(value)


class ComparePane(QtWidgets.QWidget):
    """Run A against run B: per-stage figures, changed lines and both overlays of a pair."""

    message = QtCore.Signal(str)

    def __init__(self, document: ProjectDocument, parent: QtWidgets.QWidget | None = None):
        super().__init__(parent)
        self.document = document
        self.loader = RunLoader.of(document)
        self.slot = WorkerSlot(self)
        self.comparison: RunComparison | None = None
        self._records: dict[tuple[str, str], object] = {}

        self.run_a = QtWidgets.QComboBox(toolTip="Run A (the reference)")
        self.run_b = QtWidgets.QComboBox(toolTip="Run B (compared with A)")
        adjust = QtWidgets.QComboBox.SizeAdjustPolicy.AdjustToMinimumContentsLengthWithIcon
        for combo in (self.run_a, self.run_b):
            combo.setSizeAdjustPolicy(adjust)
            combo.setMinimumContentsLength(14)
        self.compare_button = QtWidgets.QPushButton(
            "Compare", toolTip="Score both runs on the pairs both have done and compare them"
        )
        self.compare_button.clicked.connect(self.compare)
        self.status = QtWidgets.QLabel("Pick two runs and press Compare.")
        ignored, preferred = (
            QtWidgets.QSizePolicy.Policy.Ignored,
            QtWidgets.QSizePolicy.Policy.Preferred,
        )
        self.status.setSizePolicy(ignored, preferred)
        top = QtWidgets.QHBoxLayout()
        top.addWidget(QtWidgets.QLabel("Run A"))
        top.addWidget(self.run_a, 1)
        top.addWidget(QtWidgets.QLabel("Run B"))
        top.addWidget(self.run_b, 1)
        top.addWidget(self.compare_button)
        top.addWidget(self.status, 2)

        self.table = QtWidgets.QTableWidget(0, 1 + 2 * len(FIGURES))
        self.table.setHorizontalHeaderLabels(
            ["Stage"] + [f"{n} {r}" for n, _, _ in FIGURES for r in "AB"]
        )
        self.table.verticalHeader().setVisible(False)
        self.table.setEditTriggers(QtWidgets.QAbstractItemView.EditTrigger.NoEditTriggers)
        self.table.setToolTip(
            "Each stage over the pairs both runs have done: green where B is better than A"
        )
        self.changes = QtWidgets.QTableWidget(0, 5)
        self.changes.setHorizontalHeaderLabels(["Pair", "Line", "Change", "Lost at", "Why"])
        self.changes.verticalHeader().setVisible(False)
        self.changes.setEditTriggers(QtWidgets.QAbstractItemView.EditTrigger.NoEditTriggers)
        self.changes.setSelectionBehavior(QtWidgets.QAbstractItemView.SelectionBehavior.SelectRows)
        self.changes.horizontalHeader().setStretchLastSection(True)
        self.changes.currentCellChanged.connect(lambda row, *_: self._change_picked(row))
        self.deltas = QtWidgets.QTableWidget(0, 7)
        self.deltas.setHorizontalHeaderLabels(
            ["Pair", "TP A", "TP B", "FP A", "FP B", "FN A", "FN B"]
        )
        self.deltas.verticalHeader().setVisible(False)
        self.deltas.setEditTriggers(QtWidgets.QAbstractItemView.EditTrigger.NoEditTriggers)
        self.deltas.setSelectionBehavior(QtWidgets.QAbstractItemView.SelectionBehavior.SelectRows)
        self.deltas.currentCellChanged.connect(lambda row, *_: self._pair_picked(row))

        self.view = StereoImageView(modes=("both", "left", "right"))
        self.legend = QtWidgets.QLabel()
        self.legend.setWordWrap(True)
        self.legend.setTextFormat(QtCore.Qt.TextFormat.RichText)

        left = QtWidgets.QSplitter(QtCore.Qt.Orientation.Vertical)
        for title, widget in (
            ("<b>Per stage</b>, A against B", self.table),
            ("<b>True lines whose fate changed</b> (last stage)", self.changes),
            ("<b>Per pair</b>, last stage", self.deltas),
        ):
            box = QtWidgets.QWidget()
            box_layout = QtWidgets.QVBoxLayout(box)
            box_layout.setContentsMargins(0, 0, 0, 0)
            box_layout.addWidget(QtWidgets.QLabel(title))
            box_layout.addWidget(widget, 1)
            left.addWidget(box)
        right = QtWidgets.QWidget()
        right_layout = QtWidgets.QVBoxLayout(right)
        right_layout.setContentsMargins(0, 0, 0, 0)
        right_layout.addWidget(self.view, 1)
        right_layout.addWidget(self.legend)
        splitter = QtWidgets.QSplitter()
        splitter.addWidget(left)
        splitter.addWidget(right)
        splitter.setSizes([520, 900])
        layout = QtWidgets.QVBoxLayout(self)
        layout.setContentsMargins(4, 4, 4, 4)
        layout.addLayout(top)
        layout.addWidget(splitter, 1)

        self.loader.runsChanged.connect(self._fill_runs)
        document.projectOpened.connect(self._opened)
        self._fill_runs()

    def shutdown(self) -> None:
        self.slot.cancel()
        self.slot.wait()

    def shortcuts(self) -> list[tuple[str, str]]:
        return [("Up / Down", "next / previous changed line or pair (both runs' lines shown)")]

    # ------------------------------------------------------------------ runs
    def _opened(self) -> None:
        self.comparison = None
        self._records.clear()
        self._show(None)
        self._fill_runs()

    def _fill_runs(self) -> None:
        runs = [r for r in self.loader.runs() if r.error is None and r.done]
        n = len(self.document.pair_ids)
        for combo, default in ((self.run_a, 0), (self.run_b, 1)):
            current = combo.currentData()
            combo.blockSignals(True)
            combo.clear()
            for info in runs:
                combo.addItem(info.label(n), info.name)
            names = [r.name for r in runs]
            if current in names:
                combo.setCurrentIndex(names.index(current))
            elif runs:
                combo.setCurrentIndex(
                    min(default, len(runs) - 1) if default == 0 else len(runs) - 1
                )
            combo.blockSignals(False)
        self.compare_button.setEnabled(len(runs) >= 2 and not self.slot.busy)
        if len(runs) < 2:
            self.status.setText(
                "The project needs two runs with results to compare (change a parameter and "
                "run: it makes a new run)."
            )

    def compare(self) -> bool:
        """Score and compare the two runs picked, in a worker."""
        a, b = self.run_a.currentData(), self.run_b.currentData()
        project = self.document.newest_project
        if project is None or not a or not b or self.slot.busy:
            return False
        if a == b:
            show_error(self, "Cannot compare", "Pick two different runs.")
            return False
        worker = Worker(compare_runs, project, a, b)
        worker.progressed.connect(lambda _f, text: self.status.setText(text))
        worker.succeeded.connect(self._show)
        worker.failed.connect(
            lambda message: (
                self.status.setText("Not compared."),
                show_error(self, "Cannot compare the runs", message),
            )
        )
        self.compare_button.setEnabled(False)
        worker.finished.connect(lambda: self.compare_button.setEnabled(True))
        self.slot.start(worker)
        return True

    # ------------------------------------------------------------------ showing
    def _show(self, comparison: RunComparison | None) -> None:
        self.comparison = comparison
        self._records.clear()
        for table in (self.table, self.changes, self.deltas):
            table.setRowCount(0)
        if comparison is None:
            return
        stages = comparison.stages
        self.table.setRowCount(len(stages))
        green, red = QtGui.QColor("#40b040"), QtGui.QColor("#e05050")
        for r, stage in enumerate(stages):
            sa, sb = comparison.summary("A", stage), comparison.summary("B", stage)
            self.table.setItem(r, 0, QtWidgets.QTableWidgetItem(stage))
            for k, (name, attr, fmt) in enumerate(FIGURES):
                va, vb = getattr(sa, attr), getattr(sb, attr)
                for j, value in enumerate((va, vb)):
                    item = QtWidgets.QTableWidgetItem(_fmt(fmt, value))
                    item.setTextAlignment(RIGHT)
                    if (
                        j == 1
                        and va is not None
                        and vb is not None
                        and not (isinstance(va, float) and math.isnan(va))
                        and va != vb
                    ):
                        better = (vb > va) == (name in BETTER_HIGH)
                        item.setForeground(QtGui.QBrush(green if better else red))
                    self.table.setItem(r, 1 + 2 * k + j, item)
        self.table.resizeColumnsToContents()
        self.changes.setRowCount(len(comparison.changes))
        for r, c in enumerate(comparison.changes):
            values = (c.pair_id, str(c.line_id), c.change, c.lost_at or "—", c.reason)
            for col, value in enumerate(values):
                item = QtWidgets.QTableWidgetItem(value)
                if col == 2:
                    item.setForeground(QtGui.QBrush(red if c.found_in_a else green))
                if col == 4:
                    item.setToolTip(value)
                self.changes.setItem(r, col, item)
        self.changes.resizeColumnsToContents()
        self.deltas.setRowCount(len(comparison.deltas))
        for r, d in enumerate(comparison.deltas):
            for col, value in enumerate(
                (d.pair_id, d.tp_a, d.tp_b, d.fp_a, d.fp_b, d.fn_a, d.fn_b)
            ):
                self.deltas.setItem(r, col, QtWidgets.QTableWidgetItem(str(value)))
        self.deltas.resizeColumnsToContents()
        lost, gained = len(comparison.lost), len(comparison.gained)
        skipped = f"; {len(comparison.skipped)} pair(s) left out" if comparison.skipped else ""
        self.status.setText(
            f"{comparison.name_a} vs {comparison.name_b} on {len(comparison.pairs)} pair(s): "
            f"{lost} true line(s) lost in B, {gained} found only by B{skipped}."
        )
        if comparison.changes:
            self.changes.setCurrentCell(0, 0)
        elif comparison.deltas:
            self.deltas.setCurrentCell(0, 0)

    def _change_picked(self, row: int) -> None:
        if self.comparison is not None and 0 <= row < len(self.comparison.changes):
            change = self.comparison.changes[row]
            self.show_pair(change.pair_id, change.line_id)

    def _pair_picked(self, row: int) -> None:
        if self.comparison is not None and 0 <= row < len(self.comparison.deltas):
            self.show_pair(self.comparison.deltas[row].pair_id)

    def _record(self, name: str, pair_id: str):
        key = (name, pair_id)
        if key not in self._records:
            project = self.document.newest_project
            self._records[key] = open_project_run(project, name).load_pair(pair_id)
        return self._records[key]

    def show_pair(self, pair_id: str, line_id: int | None = None) -> None:
        """The pair's left image twice: run A's last-stage lines on the left, run B's on the
        right."""
        comparison = self.comparison
        if comparison is None:
            return
        try:
            left, _ = self.document.images(pair_id)
            records = [
                self._record(name, pair_id) for name in (comparison.name_a, comparison.name_b)
            ]
        except CatenaryError as exc:
            show_error(self, "Cannot show the pair", exc)
            return
        self.view.set_images(left, left)
        try:
            masks = self.document.truth(pair_id).line_masks()
        except CatenaryError:  # an unreadable truth file: said once by the document
            masks = {}
        shape = left.shape[:2]
        for view, record, rgb in (("left", records[0], A_RGB), ("right", records[1], B_RGB)):
            panel = self.view.panel(view)
            panel.clear_layers()
            rgba = np.zeros(shape + (4,), np.uint8)
            if line_id in masks:
                rgba[masks[line_id]] = (*TRUTH_RGB, 110)
            flat = rgba.reshape(-1, 4)
            for d in record.stages[-1].detections if record.stages else ():
                flat[d.pixels] = (*rgb, 220)
            panel.set_raster("compare", rgba, z=10, tiled=False)
        stage = records[0].stages[-1].stage if records[0].stages else "—"
        what = f"; true line {line_id} white" if line_id is not None else ""
        self.legend.setText(
            f"<b>{html.escape(pair_id)}</b>, {html.escape(stage)}: "
            f"<span style='color:#ffaa28'>■</span> run {html.escape(comparison.name_a)} "
            "(left), "
            f"<span style='color:#3cc8ff'>■</span> run {html.escape(comparison.name_b)} "
            f"(right){what}."
        )
        if line_id in masks:
            ys, xs = np.nonzero(masks[line_id])
            if len(xs):
                span = float(max(xs.max() - xs.min(), ys.max() - ys.min()))
                self.view.centre_on(
                    float(xs.mean()), float(ys.mean()), "left", span=max(span * 1.3, 80)
                )
                self.view.set_mode("both")
