"""The Review pane: chapter-4 scores of the last run, per image and in total, and every error.

All numbers come from :mod:`annotations.metrics` (the same functions as
``catenary evaluate``): the per-image table (P, N, TP, FP, FN, TN per
stage), the totals, a confusion matrix per stage as a coloured grid and
TABLE 6 (FPPI and FPPEL of 2D against later stages, with the dissertation's
figures). The error list holds every FP and FN; picking one (or clicking it
on the image) centres the view on it, draws it over the image and says at
which stage it was introduced or lost and why. Filters by stage and kind.
"""

from __future__ import annotations

import html
import math
from dataclasses import dataclass
from pathlib import Path

import numpy as np
from PySide6 import QtCore, QtGui, QtWidgets

from annotations.depth_errors import depth_error_note
from annotations.metrics import compare_stages, evaluate_pair, summarise
from annotations.report import report_run
from annotations.runs import DEFAULT_RUN, evaluate_run, pair_run_from_result, run_folder
from annotations.truth import tolerance_band
from pipeline.lines import lines_to_instance_mask
from pipeline.errors import Cancelled, CatenaryError
from pipeline.progress import sub_progress

from .dialogs import run_with_progress, show_error
from .document import ProjectDocument
from .image_view import StereoImageView
from .workers import Worker, WorkerSlot

COUNT_COLUMNS = ("P", "N", "TP", "FP", "FN", "TN")
PAPER_TABLE6 = {"FPPI": (152.6, 22.3, 6.8), "FPPEL": (56.9, 8.7, 6.5)}
"""TABLE 6 of the dissertation: 2D, 3D and the 2D/3D ratio."""
KINDS = ("FP and FN", "FP", "FN", "TP")
FP_RGB = (255, 70, 70)
FN_RGB = (70, 150, 255)
TP_RGB = (70, 220, 90)


def _num(value) -> str:
    if value is None:
        return "—"
    if isinstance(value, float):
        return "—" if math.isnan(value) else f"{value:.4g}"
    return str(value)


@dataclass(frozen=True)
class ErrorItem:
    """One FP, FN or TP of one stage on one pair, with what explains it."""

    pair_id: str
    stage: str
    kind: str
    ident: int  # detection id (FP, TP) or true line id (FN)
    text: str
    centre: tuple[float, float]
    span: float


class ConfusionGrid(QtWidgets.QWidget):
    """One 2x2 confusion matrix per stage (truth rows, detection columns), cells coloured by count,
    with the stage's TPR, FPR and accuracy (eq. 73, 79, 80) under it."""

    def __init__(self, parent: QtWidgets.QWidget | None = None):
        super().__init__(parent)
        self.summaries = ()
        self.setMinimumHeight(200)
        self.setSizePolicy(QtWidgets.QSizePolicy.Policy.Expanding, QtWidgets.QSizePolicy.Policy.Fixed)

    def set_summaries(self, summaries) -> None:
        self.summaries = tuple(summaries)
        self.update()

    def sizeHint(self) -> QtCore.QSize:
        return QtCore.QSize(170 * max(len(self.summaries), 1), 210)

    def paintEvent(self, event: QtGui.QPaintEvent) -> None:
        painter = QtGui.QPainter(self)
        text_colour = self.palette().color(QtGui.QPalette.ColorRole.WindowText)
        painter.setPen(text_colour)
        if not self.summaries:
            painter.drawText(self.rect(), QtCore.Qt.AlignmentFlag.AlignCenter,
                             "Run on all pairs (with truth) to see the confusion matrices")
            return
        fm = painter.fontMetrics()
        line = fm.height()
        n = len(self.summaries)
        width = self.width() / n
        label_w = fm.horizontalAdvance("true line") + 8
        cell = max(min((width - label_w - 10) / 2, (self.height() - 5 * line - 8) / 2), 24)
        top_count = max(max(s.TP, s.FP, s.FN, s.TN or 0) for s in self.summaries) or 1
        centre = QtCore.Qt.AlignmentFlag.AlignCenter
        right = QtCore.Qt.AlignmentFlag.AlignRight | QtCore.Qt.AlignmentFlag.AlignVCenter
        for k, s in enumerate(self.summaries):
            left = k * width
            x0 = left + label_w
            bold = painter.font()
            bold.setBold(True)
            painter.setFont(bold)
            painter.drawText(QtCore.QRectF(left, 0, width, line), centre, s.stage)
            bold.setBold(False)
            painter.setFont(bold)
            y0 = 2 * line + 2
            painter.drawText(QtCore.QRectF(x0, line, cell, line), centre, "line")
            painter.drawText(QtCore.QRectF(x0 + cell, line, cell, line), centre, "none")
            painter.drawText(QtCore.QRectF(left, y0, label_w - 4, cell), right, "true line")
            painter.drawText(QtCore.QRectF(left, y0 + cell, label_w - 4, cell), right, "no line")
            cells = (("TP", s.TP, True), ("FN", s.FN, False), ("FP", s.FP, False), ("TN", s.TN, True))
            for j, (name, value, good) in enumerate(cells):
                rect = QtCore.QRectF(x0 + (j % 2) * cell, y0 + (j // 2) * cell, cell - 3, cell - 3)
                colour = QtGui.QColor(60, 170, 80) if good else QtGui.QColor(210, 60, 60)
                colour.setAlphaF(0.05 if value is None else (0.25 + 0.75 * value / top_count) if value else 0.08)
                painter.fillRect(rect, colour)
                painter.drawRect(rect)
                painter.drawText(rect, centre, f"{name}\n{_num(value)}")
            rates = f"TPR {_pct(s.TPR)} · FPR {_pct(s.FPR)}\naccuracy {_pct(s.accuracy)}"
            painter.drawText(QtCore.QRectF(left, y0 + 2 * cell + 2, width, 2 * line), centre, rates)
        painter.end()


class ReviewPane(QtWidgets.QWidget):
    """Scores and errors of the last run over the project's pairs."""

    message = QtCore.Signal(str)

    def __init__(self, document: ProjectDocument, parent: QtWidgets.QWidget | None = None):
        super().__init__(parent)
        self.document = document
        self.items: list[ErrorItem] = []
        self.selected: ErrorItem | None = None
        self.slot = WorkerSlot(self)

        self.stage_filter = QtWidgets.QComboBox()
        self.stage_filter.addItem("All stages")
        self.stage_filter.setToolTip("Show the rows and errors of one stage only")
        self.kind_filter = QtWidgets.QComboBox()
        self.kind_filter.addItems(list(KINDS))
        self.kind_filter.setToolTip("Which kind of result to list")
        self.stage_filter.currentIndexChanged.connect(self.refresh)
        self.kind_filter.currentIndexChanged.connect(self._fill_errors)
        self.rescore_button = QtWidgets.QPushButton("Score again", toolTip="Score the results against the current "
                                                    "truth (after annotating)")
        self.rescore_button.clicked.connect(self.rescore)
        self.export_button = QtWidgets.QPushButton("Export report…",
                                                   toolTip="Write the evaluation report (as catenary evaluate does)")
        self.export_button.clicked.connect(self.export_report_dialog)
        self.status = QtWidgets.QLabel()
        self.status.setSizePolicy(QtWidgets.QSizePolicy.Policy.Ignored, QtWidgets.QSizePolicy.Policy.Preferred)
        top = QtWidgets.QHBoxLayout()
        top.addWidget(QtWidgets.QLabel("Stage"))
        top.addWidget(self.stage_filter)
        top.addWidget(QtWidgets.QLabel("Show"))
        top.addWidget(self.kind_filter)
        top.addWidget(self.rescore_button)
        top.addWidget(self.export_button)
        top.addWidget(self.status, 1)

        self.table = QtWidgets.QTableWidget(0, 2 + len(COUNT_COLUMNS))
        self.table.setHorizontalHeaderLabels(["Pair", "Stage", *COUNT_COLUMNS])
        self.table.verticalHeader().setVisible(False)
        self.table.setEditTriggers(QtWidgets.QAbstractItemView.EditTrigger.NoEditTriggers)
        self.table.setSelectionBehavior(QtWidgets.QAbstractItemView.SelectionBehavior.SelectRows)
        self.table.horizontalHeader().setSectionResizeMode(QtWidgets.QHeaderView.ResizeMode.ResizeToContents)
        self.table.itemSelectionChanged.connect(self._table_picked)
        self.table.setToolTip("Per image and stage, as chapter 4 counts them (TABLES 3 and 5); totals at the bottom")
        for table in (self.table,):
            table.verticalHeader().setDefaultSectionSize(self.fontMetrics().height() + 6)
        self.table.horizontalHeader().setSectionResizeMode(1, QtWidgets.QHeaderView.ResizeMode.Stretch)

        self.grid = ConfusionGrid()
        self.table6 = QtWidgets.QTableWidget(0, 0)
        self.table6.verticalHeader().setVisible(True)
        self.table6.setEditTriggers(QtWidgets.QAbstractItemView.EditTrigger.NoEditTriggers)
        self.table6.verticalHeader().setDefaultSectionSize(self.fontMetrics().height() + 6)
        self.table6.setSizePolicy(QtWidgets.QSizePolicy.Policy.Expanding, QtWidgets.QSizePolicy.Policy.Fixed)
        self.table6.setToolTip("TABLE 6: false positives per image (FPPI, eq. 76) and per detected energy line "
                               "(FPPEL, eq. 77); the ratio is 2D / later stage")

        self.errors = QtWidgets.QTreeWidget()
        self.errors.setHeaderLabels(["Pair", "Stage", "Kind", "Id", "What happened"])
        self.errors.setRootIsDecorated(False)
        self.errors.setAlternatingRowColors(True)
        self.errors.header().setSectionResizeMode(QtWidgets.QHeaderView.ResizeMode.ResizeToContents)
        self.errors.header().setStretchLastSection(True)
        self.errors.currentItemChanged.connect(self._error_picked)

        self.view = StereoImageView(modes=("left",))
        self.view.clicked.connect(self._image_clicked)
        self.detail = QtWidgets.QLabel("Pick an error in the list, or click one on the image.")
        self.detail.setWordWrap(True)
        self.detail.setTextFormat(QtCore.Qt.TextFormat.RichText)
        self.detail.setMinimumHeight(60)
        self.detail.setAlignment(QtCore.Qt.AlignmentFlag.AlignTop | QtCore.Qt.AlignmentFlag.AlignLeft)

        left = QtWidgets.QWidget()
        left_layout = QtWidgets.QVBoxLayout(left)
        left_layout.setContentsMargins(0, 0, 0, 0)
        left_layout.addWidget(QtWidgets.QLabel("<b>Per image</b>"))
        left_layout.addWidget(self.table, 3)
        left_layout.addWidget(QtWidgets.QLabel("<b>Confusion matrix per stage</b> (all scored images)"))
        left_layout.addWidget(self.grid)
        table6_label = QtWidgets.QLabel("<b>TABLE 6 comparison</b>: false positives per image and per detected "
                                        "energy line, and how many times fewer than 2D")
        table6_label.setWordWrap(True)
        left_layout.addWidget(table6_label)
        left_layout.addWidget(self.table6)

        right = QtWidgets.QSplitter(QtCore.Qt.Orientation.Vertical)
        right.addWidget(self.errors)
        image = QtWidgets.QWidget()
        image_layout = QtWidgets.QVBoxLayout(image)
        image_layout.setContentsMargins(0, 0, 0, 0)
        image_layout.addWidget(self.view, 1)
        image_layout.addWidget(self.detail)
        right.addWidget(image)
        right.setSizes([260, 600])

        splitter = QtWidgets.QSplitter()
        splitter.addWidget(left)
        splitter.addWidget(right)
        splitter.setSizes([620, 800])
        layout = QtWidgets.QVBoxLayout(self)
        layout.setContentsMargins(4, 4, 4, 4)
        layout.addLayout(top)
        layout.addWidget(splitter, 1)

        document.scoresChanged.connect(self._scores_changed)
        document.projectOpened.connect(self.refresh)
        document.currentPairChanged.connect(self._pair_changed)
        self._dirty = True
        self._pick: tuple[str | None, np.ndarray, list] = (None, np.zeros((0, 0), np.int32), [])

    # ------------------------------------------------------------------ data
    def evaluations(self) -> list:
        return [self.document.scores[p] for p in self.document.pair_ids if p in self.document.scores]

    def stages(self) -> tuple[str, ...]:
        evaluations = self.evaluations()
        return evaluations[0].stages if evaluations else ()

    def stage_choice(self) -> str | None:
        return None if self.stage_filter.currentIndex() <= 0 else self.stage_filter.currentText()

    def _scores_changed(self, pair_id: str) -> None:
        self._dirty = True
        if self.isVisible():
            QtCore.QTimer.singleShot(0, self.refresh)

    def activated(self) -> None:
        if self._dirty:
            self.refresh()

    def refresh(self) -> None:
        """Rebuild the tables, the grid and the error list from the document's evaluations."""
        self._dirty = False
        stages = self.stages()
        choice = self.stage_choice()
        self.stage_filter.blockSignals(True)
        if tuple(self.stage_filter.itemText(i) for i in range(1, self.stage_filter.count())) != stages:
            self.stage_filter.clear()
            self.stage_filter.addItems(["All stages", *stages])
            if choice in stages:
                self.stage_filter.setCurrentText(choice)
        self.stage_filter.blockSignals(False)
        evaluations = self.evaluations()
        summaries = summarise(evaluations) if evaluations else ()
        self._fill_table(evaluations, summaries)
        self.grid.set_summaries([s for s in summaries if self.stage_choice() in (None, s.stage)])
        self._fill_table6(summaries)
        self._build_items(evaluations)
        self._fill_errors()
        stale = [p for p in self.document.results if p not in self.document.scores]
        scored = len(evaluations)
        text = f"{scored} pair(s) scored"
        if stale:
            text += f"; {len(stale)} with results not scored (no truth, or the truth changed: Score again)"
        if not self.document.results:
            text = "No run yet: use Pipeline > Run on all pairs (Shift+F5)."
        self.status.setText(text)
        self.rescore_button.setEnabled(bool(stale))
        if self.isVisible() and self.document.current_pair:
            self._draw_pair(self.document.current_pair)

    def _fill_table(self, evaluations, summaries) -> None:
        choice = self.stage_choice()
        rows = [(e.pair_id, c) for e in evaluations for c in e.counts if choice in (None, c.stage)]
        totals = [s for s in summaries if choice in (None, s.stage)]
        self.table.setRowCount(len(rows) + len(totals))
        bold = self.font()
        bold.setBold(True)
        for r, (pair_id, c) in enumerate(rows):
            values = [pair_id, c.stage, c.P, c.N, c.TP, c.FP, c.FN, c.TN]
            for col, value in enumerate(values):
                item = QtWidgets.QTableWidgetItem(_num(value))
                item.setData(QtCore.Qt.ItemDataRole.UserRole, (pair_id, c.stage))
                if col >= 2:
                    item.setTextAlignment(QtCore.Qt.AlignmentFlag.AlignRight | QtCore.Qt.AlignmentFlag.AlignVCenter)
                if col in (5, 6) and value:
                    item.setForeground(QtGui.QBrush(QtGui.QColor("#e05050")))
                self.table.setItem(r, col, item)
        for k, s in enumerate(totals):
            r = len(rows) + k
            values = ["Total", s.stage, s.P, s.N, s.TP, s.FP, s.FN, s.TN]
            for col, value in enumerate(values):
                item = QtWidgets.QTableWidgetItem(_num(value))
                item.setFont(bold)
                item.setData(QtCore.Qt.ItemDataRole.UserRole, None)
                if col >= 2:
                    item.setTextAlignment(QtCore.Qt.AlignmentFlag.AlignRight | QtCore.Qt.AlignmentFlag.AlignVCenter)
                self.table.setItem(r, col, item)

    def _fill_table6(self, summaries) -> None:
        """TABLE 6 as rows: each stage's FPPI and FPPEL and the 2D / stage ratios, then the dissertation's."""
        comparisons = {c.stage: c for c in (compare_stages(summaries) if summaries else ())}
        rows = [(s.stage, s.FPPI, s.FPPEL, comparisons[s.stage].fppi_ratio if s.stage in comparisons else None,
                 comparisons[s.stage].fppel_ratio if s.stage in comparisons else None) for s in summaries]
        paper = PAPER_TABLE6
        rows += [("dissertation 2D", paper["FPPI"][0], paper["FPPEL"][0], None, None),
                 ("dissertation 3D", paper["FPPI"][1], paper["FPPEL"][1], paper["FPPI"][2], paper["FPPEL"][2])]
        self.table6.setColumnCount(4)
        self.table6.setHorizontalHeaderLabels(["FPPI", "FPPEL", "FPPI 2D/stage", "FPPEL 2D/stage"])
        self.table6.setRowCount(len(rows))
        self.table6.setVerticalHeaderLabels([r[0] for r in rows])
        for r, row in enumerate(rows):
            for c, value in enumerate(row[1:]):
                item = QtWidgets.QTableWidgetItem(_num(value))
                item.setTextAlignment(QtCore.Qt.AlignmentFlag.AlignRight | QtCore.Qt.AlignmentFlag.AlignVCenter)
                if row[0].startswith("dissertation"):
                    item.setForeground(QtGui.QBrush(QtGui.QColor("gray")))
                self.table6.setItem(r, c, item)
        self.table6.resizeColumnsToContents()
        self.table6.setFixedHeight(self.table6.horizontalHeader().height() + 4
                                   + sum(self.table6.rowHeight(r) for r in range(len(rows))))

    # ------------------------------------------------------------------ errors
    def _build_items(self, evaluations) -> None:
        """Every FP, FN and TP of every scored pair and stage, with its explanation from annotations."""
        items: list[ErrorItem] = []
        for evaluation in evaluations:
            pair_id = evaluation.pair_id
            result = self.document.results.get(pair_id)
            if result is None:
                continue
            lines_by_stage = result.stage_lines()
            truth_masks = self.document.truth(pair_id).line_masks()
            fates = {f.line_id: f for f in evaluation.line_fates}
            traces = {t.candidate_id: t for t in evaluation.false_positives}
            for score in evaluation.scores:
                lines = {line.id: line for line in lines_by_stage.get(score.stage, ())}
                for m in score.matches:
                    line = lines.get(m.id)
                    centre, span = _extent(line.centre if line is not None else np.zeros((0, 2)))
                    if m.correct:
                        items.append(ErrorItem(pair_id, score.stage, "TP", m.id,
                                               f"lies {m.on_truth:.0%} on true line {m.line_id}", centre, span))
                        continue
                    items.append(ErrorItem(pair_id, score.stage, "FP", m.id,
                                           _fp_text(m, score.stage, traces), centre, span))
                for line_id in score.missed_line_ids:
                    mask = truth_masks.get(line_id)
                    ys, xs = np.nonzero(mask) if mask is not None else (np.zeros(0), np.zeros(0))
                    centre, span = _extent(np.stack([xs, ys], axis=1) if len(xs) else np.zeros((0, 2)))
                    fate = fates.get(line_id)
                    items.append(ErrorItem(pair_id, score.stage, "FN", line_id, _fn_text(fate, score.stage),
                                           centre, span))
        self.items = items

    def visible_items(self) -> list[ErrorItem]:
        stage = self.stage_choice()
        kind = self.kind_filter.currentText()
        kinds = ("FN", "FP") if kind == "FP and FN" else (kind,)
        return sorted((i for i in self.items if i.kind in kinds and stage in (None, i.stage)),
                      key=lambda i: kinds.index(i.kind))

    def _fill_errors(self) -> None:
        self.errors.blockSignals(True)
        self.errors.clear()
        colours = {"FP": QtGui.QColor("#e05050"), "FN": QtGui.QColor("#4a90e2"), "TP": QtGui.QColor("#40b040")}
        for k, item in enumerate(self.visible_items()):
            row = QtWidgets.QTreeWidgetItem([item.pair_id, item.stage, item.kind, str(item.ident),
                                             _plain(item.text)])
            row.setData(0, QtCore.Qt.ItemDataRole.UserRole, k)
            row.setForeground(2, QtGui.QBrush(colours[item.kind]))
            row.setToolTip(4, item.text)
            self.errors.addTopLevelItem(row)
        self.errors.blockSignals(False)
        shown = self.errors.topLevelItemCount()
        self.errors.headerItem().setText(4, f"What happened ({shown} shown)")

    def _error_picked(self, row: QtWidgets.QTreeWidgetItem | None, _previous=None) -> None:
        if row is None:
            return
        item = self.visible_items()[int(row.data(0, QtCore.Qt.ItemDataRole.UserRole))]
        self.show_item(item)

    def _table_picked(self) -> None:
        rows = self.table.selectedItems()
        if not rows:
            return
        key = rows[0].data(QtCore.Qt.ItemDataRole.UserRole)
        if key:
            pair_id, stage = key
            self.document.set_current_pair(pair_id)

    def show_item(self, item: ErrorItem) -> None:
        """Switch to the item's pair, centre on it, draw it and explain it."""
        self.selected = item
        self.document.set_current_pair(item.pair_id)
        self._draw_pair(item.pair_id)
        if item.span > 0:
            self.view.centre_on(item.centre[0], item.centre[1], span=max(item.span * 1.4, 80))
        colour = {"FP": "#ff4646", "FN": "#4696ff", "TP": "#46dc5a"}[item.kind]
        what = {"FP": "false positive (detection off the truth)", "FN": "false negative (missed true line)",
                "TP": "true positive"}[item.kind]
        self.detail.setText(f"<b style='color:{colour}'>{item.kind} {item.ident}</b> on {html.escape(item.pair_id)}, "
                            f"{html.escape(item.stage)}: {what}.<br>{item.text}")

    def _pair_changed(self, pair_id: str) -> None:
        if self.selected is not None and self.selected.pair_id != pair_id:
            self.selected = None
        if self.isVisible():
            self._draw_pair(pair_id)

    def showEvent(self, event: QtGui.QShowEvent) -> None:
        super().showEvent(event)
        if self.document.current_pair:
            self._draw_pair(self.document.current_pair)

    def _draw_pair(self, pair_id: str) -> None:
        """The image with the truth band (faint), the shown stage's FPs, FNs (and TPs), and the selected item.

        Also builds the index image that a click on the image looks up.
        """
        try:
            left, _ = self.document.images(pair_id)
        except CatenaryError as exc:  # the document's pairUnreadable signal gives the one dialog
            return self.view.set_placeholder(f"Pair {pair_id} cannot be shown: {exc}")
        self.view.set_images(left)
        panel = self.view.panel("left")
        panel.clear_layers()
        truth = self.document.truth(pair_id)
        shape = left.shape[:2]
        rgba = np.zeros(shape + (4,), np.uint8)
        if truth.lines:
            mask_rgba(tolerance_band(truth.instance_mask()), (255, 255, 255), 60, out=rgba)
        result = self.document.results.get(pair_id)
        stage = self.stage_choice() or (self.selected.stage if self.selected else None)
        items = [i for i in self.visible_items() if i.pair_id == pair_id]
        if stage is None and items:
            stage = self.stages()[-1]  # the last stage when none is chosen
        items = [i for i in items if i.stage == stage]
        self._pick = (pair_id, np.zeros(shape, np.int32), items)
        if result is not None and stage is not None:
            lines = {line.id: line for line in result.stage_lines().get(stage, ())}
            masks = truth.line_masks()
            pick = self._pick[1]
            for kind, rgb in (("TP", TP_RGB), ("FP", FP_RGB)):
                chosen = [(k, i) for k, i in enumerate(items) if i.kind == kind and i.ident in lines]
                instance = lines_to_instance_mask([lines[i.ident] for _, i in chosen], shape)
                mask_rgba(instance > 0, rgb, 200, out=rgba)
                for n, (k, _) in enumerate(chosen, start=1):
                    pick[instance == n] = k + 1
            for k, item in enumerate(items):
                if item.kind == "FN" and item.ident in masks:
                    mask_rgba(masks[item.ident], FN_RGB, 200, out=rgba)
                    pick[tolerance_band(masks[item.ident], 3)] = k + 1
        panel.set_raster("review", rgba, z=10, tiled=False)
        sel = self.selected
        if sel is not None and sel.pair_id == pair_id and result is not None:
            line = next((l for l in result.stage_lines().get(sel.stage, ()) if l.id == sel.ident), None)
            if sel.kind in ("FP", "TP") and line is not None:
                mask = line.mask(shape)
            else:
                mask = truth.line_masks().get(sel.ident, np.zeros(shape, bool))
            outline = tolerance_band(mask, 3) & ~mask
            panel.set_raster("selected", mask_rgba(outline, (255, 255, 0), 255), z=20, highlight=True, tiled=False)
        self.view.info.setText(f"{pair_id}, {stage or 'not scored'}: red FP, blue FN, white = truth ±5 px. "
                               "Click one to explain it."
                               + depth_error_note(self.document.folder, pair_id, result))

    def _image_clicked(self, view: str, x: float, y: float) -> None:
        """Pick the listed FP / FN (or TP) of the shown stage under the click (within 6 px)."""
        pair_id, pick, items = self._pick
        if pair_id != self.document.current_pair or not items:
            return
        xi, yi = int(round(x)), int(round(y))
        crop = pick[max(yi - 6, 0):yi + 7, max(xi - 6, 0):xi + 7]
        ys, xs = np.nonzero(crop)
        if not len(ys):
            self.message.emit("No listed error here")
            return
        cy, cx = yi - max(yi - 6, 0), xi - max(xi - 6, 0)
        k = int(np.argmin((ys - cy) ** 2 + (xs - cx) ** 2))
        item = items[int(crop[ys[k], xs[k]]) - 1]
        rows = self.visible_items()
        if item in rows:
            self.errors.setCurrentItem(self.errors.topLevelItem(rows.index(item)))

    # ------------------------------------------------------------------ actions
    def rescore(self) -> None:
        """Score the results whose truth changed since the run, in a worker."""
        doc = self.document
        todo = {p: (doc.results[p], doc.truth(p)) for p in doc.results if p not in doc.scores and doc.has_truth(p)}
        if not todo or self.slot.busy:
            return

        def score_all(progress=None, cancel=None):
            out = {}
            for k, (pair_id, (result, truth)) in enumerate(todo.items()):
                if progress:
                    progress(k / len(todo), f"scoring {pair_id}")
                if cancel is not None:
                    cancel.raise_if_cancelled()
                out[pair_id] = evaluate_pair(pair_run_from_result(pair_id, result), truth)
            return out

        worker = Worker(score_all)
        worker.succeeded.connect(lambda out: [doc.set_scores(p, e) for p, e in out.items()])
        worker.failed.connect(lambda message: show_error(self, "Cannot score", message))
        self.slot.start(worker)

    def export_report(self, folder: Path | None = None) -> Path:
        """Score the project's run and write its report exactly as ``catenary evaluate`` does (blocking)."""
        project = self.document.saver.project if self.document.saver else self.document.project
        evaluation = evaluate_run(project, DEFAULT_RUN, skip_missing=True)
        return report_run(project, evaluation, DEFAULT_RUN, folder)

    def export_report_dialog(self) -> None:
        """Pick a folder (default ``runs/default/report``) and write the report in a worker."""
        doc = self.document
        if doc.project is None or not doc.results:
            show_error(self, "No report yet", "Run the pipeline first (Pipeline > Run on all pairs).")
            return
        if doc.save_all():
            show_error(self, "Cannot write the report", "Save the annotations first (File > Save annotations).")
            return
        start = run_folder(doc.project, DEFAULT_RUN) / "report"
        folder = QtWidgets.QFileDialog.getExistingDirectory(self, "Report folder", str(start.parent))
        if not folder:
            return
        target = Path(folder) / "report" if Path(folder) == start.parent else Path(folder)
        project = doc.saver.project

        def write(progress=None, cancel=None):
            evaluation = evaluate_run(project, DEFAULT_RUN, skip_missing=True, cancel=cancel,
                                      progress=sub_progress(progress, 0.0, 0.3))
            return report_run(project, evaluation, DEFAULT_RUN, target, cancel=cancel,
                              progress=sub_progress(progress, 0.3, 1.0))

        try:
            page = run_with_progress(self, "Writing the report…", write)
        except Cancelled:
            return
        except CatenaryError as exc:
            show_error(self, "Cannot write the report", exc)
            return
        self.message.emit(f"Report written: {page}")
        QtGui.QDesktopServices.openUrl(QtCore.QUrl.fromLocalFile(str(page)))


def mask_rgba(mask: np.ndarray, rgb: tuple[int, int, int], alpha: int = 255,
              out: np.ndarray | None = None) -> np.ndarray:
    """Paint ``mask`` with ``rgb`` into the RGBA image ``out`` (a new transparent one when None)."""
    if out is None:
        out = np.zeros(mask.shape + (4,), np.uint8)
    out[mask] = (*rgb, alpha)
    return out


def _pct(value) -> str:
    return "—" if value is None or (isinstance(value, float) and math.isnan(value)) else f"{value:.0%}"


def _extent(points: np.ndarray) -> tuple[tuple[float, float], float]:
    points = np.asarray(points, np.float64).reshape(-1, 2)
    if not len(points):
        return (0.0, 0.0), 0.0
    lo, hi = points.min(axis=0), points.max(axis=0)
    return (float((lo[0] + hi[0]) / 2), float((lo[1] + hi[1]) / 2)), float(max(hi - lo))


def _plain(text: str) -> str:
    import re

    return html.unescape(re.sub(r"<[^>]+>", " ", text)).replace("  ", " ").strip()


def _fp_text(match, stage: str, traces) -> str:
    """Where a false positive came from, what it survived and what removed it (FalsePositiveTrace)."""
    on = f"{match.on_truth:.0%} of its {match.n_pixels} px on the truth band (a TP needs 90 %)"
    sources = [traces[s] for s in match.source_ids if s in traces]
    if not sources:
        made = ", ".join(map(str, match.source_ids))
        return f"made by {stage} from candidates {made}, which were correct before it; {on}"
    parts = []
    for t in sources:
        survived = ", ".join(t.survived) or "no stage"
        if t.removed_at:
            tests = f" ({', '.join(t.removed_by)})" if t.removed_by else ""
            parts.append(f"candidate {t.candidate_id}: introduced by 2D detection, removed by {t.removed_at}{tests}")
        else:
            parts.append(f"candidate {t.candidate_id}: introduced by 2D detection, survived {survived}")
    return "; ".join(parts) + f"; {on}"


def _fn_text(fate, stage: str) -> str:
    if fate is None:
        return f"not found by {stage}"
    found = f"detected in {', '.join(fate.detected_in)}; " if fate.detected_in else ""
    where = f"lost at {fate.lost_at}" if fate.lost_at else "detected at the end"
    return f"{found}{where}: {html.escape(fate.reason)}"
