"""The Review pane: chapter-4 scores of the run shown, per image and in total, and every error.

All numbers come from :mod:`annotations.metrics` (the same functions as
``catenary evaluate``); the Scores tab (:mod:`gui.qt.score_tables`) shows the
per-image table (P, N, TP, FP, FN, TN per stage), the totals, a confusion matrix
per stage as a coloured grid and TABLE 6 (FPPI and FPPEL of 2D against later
stages, with the dissertation's figures). The error list (:mod:`gui.qt.review_list`,
model/view) holds every FP and FN of the run's stored records with the words of
:mod:`annotations.explanations`; it sorts by any column and filters by pair,
stage, kind, size, score and review mark. Picking one (or clicking it on the
image) centres the view on it, draws it and says at which stage it was
introduced or lost and why; R / I mark it reviewed / ignored
(``runs/NAME/review.json``), J / K go to the next / previous error.
"""

from __future__ import annotations

import html
from collections import OrderedDict
from pathlib import Path

import numpy as np
from PySide6 import QtCore, QtGui, QtWidgets

from annotations.explanations import KIND_WORDS, ErrorItem, pair_items
from annotations.metrics import summarise
from annotations.report import score_and_report
from annotations.review_marks import load_marks, save_marks
from annotations.review_view import (
    TruthView,
    error_overlay,
    pick_at,
    score_pairs,
    selection_outline,
    truth_view,
)
from annotations.run_records import run_folder
from pipeline.errors import Cancelled, CatenaryError

from .dialogs import run_with_progress, show_error
from .document import ProjectDocument
from .image_view import StereoImageView
from .review_depth import DepthErrorsView
from .review_list import MARK_FILTERS, ErrorFilter, ErrorModel
from .run_selector import RunLoader, RunSelector
from .score_tables import ScoresView
from .workers import Worker, WorkerSlot

KINDS = ("FP and FN", "FP", "FN", "TP")


class ReviewPane(QtWidgets.QWidget):
    """Scores and errors of the run shown over the project's pairs."""

    message = QtCore.Signal(str)
    TRUTH_CACHE = 16
    """Pairs whose truth masks, band and boxes are kept for picking (full-size masks: bounded
    memory)."""

    def __init__(self, document: ProjectDocument, parent: QtWidgets.QWidget | None = None):
        super().__init__(parent)
        self.document = document
        self.items: list[ErrorItem] = []
        self.selected: ErrorItem | None = None
        self.slot = WorkerSlot(self)
        self.marks: dict[tuple, str] = {}
        self._marks_run: tuple | None = None  # (project folder, run name) the marks belong to

        self.run_selector = RunSelector(document)
        self.stage_filter = QtWidgets.QComboBox()
        self.stage_filter.addItem("All stages")
        self.stage_filter.setToolTip("Show the rows and errors of one stage only")
        self.kind_filter = QtWidgets.QComboBox()
        self.kind_filter.addItems(list(KINDS))
        self.kind_filter.setToolTip("Which kind of result to list and draw")
        self.pair_filter = QtWidgets.QComboBox()
        self.pair_filter.addItem("All pairs")
        self.pair_filter.setToolTip("List the errors of one pair only")
        self.size_filter = QtWidgets.QSpinBox(suffix=" px", maximum=10_000_000, singleStep=50)
        self.size_filter.setPrefix("≥ ")
        self.size_filter.setToolTip(
            "List only errors at least this many pixels large (detection or line)"
        )
        self.score_filter = QtWidgets.QDoubleSpinBox(
            decimals=2, maximum=1.0, singleStep=0.05, minimum=-0.01
        )
        self.score_filter.setSpecialValueText("any score")
        self.score_filter.setValue(-0.01)
        self.score_filter.setToolTip("List only rows whose verification score is at least this")
        self.score_max_filter = QtWidgets.QDoubleSpinBox(
            decimals=2, maximum=1.0, singleStep=0.05, minimum=0.0
        )
        self.score_max_filter.setPrefix("≤ ")
        self.score_max_filter.setValue(1.0)
        self.score_max_filter.setToolTip(
            "List only rows whose verification score is at most this "
            "(an FN's score: its best candidate's, when verification removed it)"
        )
        self.mark_filter = QtWidgets.QComboBox()
        self.mark_filter.addItems(list(MARK_FILTERS))
        self.mark_filter.setToolTip("Filter by review mark (R: reviewed, I: ignored)")
        self.stage_filter.currentIndexChanged.connect(self.refresh)
        for combo in (self.kind_filter, self.pair_filter, self.mark_filter):
            combo.currentIndexChanged.connect(self._filter_changed)
        self.size_filter.valueChanged.connect(self._filter_changed)
        self.score_filter.valueChanged.connect(self._filter_changed)
        self.score_max_filter.valueChanged.connect(self._filter_changed)
        self.rescore_button = QtWidgets.QPushButton(
            "Score again", toolTip="Score the results against the current truth (after annotating)"
        )
        self.rescore_button.clicked.connect(self.rescore)
        self.export_button = QtWidgets.QPushButton(
            "Export report…", toolTip="Write the evaluation report (as catenary evaluate does)"
        )
        self.export_button.clicked.connect(self.export_report_dialog)
        self.status = QtWidgets.QLabel()
        self.status.setSizePolicy(
            QtWidgets.QSizePolicy.Policy.Ignored, QtWidgets.QSizePolicy.Policy.Preferred
        )
        top = QtWidgets.QHBoxLayout()
        top.addWidget(self.run_selector, 2)
        top.addWidget(self.rescore_button)
        top.addWidget(self.export_button)
        top.addWidget(self.status, 1)

        self.model = ErrorModel(self)
        self.proxy = ErrorFilter(self)
        self.proxy.setSourceModel(self.model)
        self.errors = QtWidgets.QTableView()
        self.errors.setModel(self.proxy)
        self.errors.setSortingEnabled(True)
        self.errors.sortByColumn(-1, QtCore.Qt.SortOrder.AscendingOrder)
        self.errors.setSelectionBehavior(QtWidgets.QAbstractItemView.SelectionBehavior.SelectRows)
        self.errors.setSelectionMode(QtWidgets.QAbstractItemView.SelectionMode.ExtendedSelection)
        self.errors.setAlternatingRowColors(True)
        self.errors.setWordWrap(False)
        self.errors.verticalHeader().setVisible(False)
        self.errors.verticalHeader().setDefaultSectionSize(self.fontMetrics().height() + 4)
        self.errors.horizontalHeader().setStretchLastSection(True)
        self.errors.selectionModel().currentRowChanged.connect(self._error_picked)
        self.errors.setToolTip(
            "Every FP and FN: click a header to sort; R reviewed, I ignored, "
            "J / K next / previous error"
        )
        self.shown_label = QtWidgets.QLabel()
        score_range = QtWidgets.QWidget()
        score_row = QtWidgets.QHBoxLayout(score_range)
        score_row.setContentsMargins(0, 0, 0, 0)
        score_row.addWidget(self.score_filter)
        score_row.addWidget(self.score_max_filter)
        filters = QtWidgets.QGridLayout()
        filters.setContentsMargins(0, 0, 0, 0)
        for k, (label, widget) in enumerate(
            (
                ("Stage", self.stage_filter),
                ("Show", self.kind_filter),
                ("Pair", self.pair_filter),
                ("Size", self.size_filter),
                ("Score", score_range),
                ("Mark", self.mark_filter),
            )
        ):
            filters.addWidget(QtWidgets.QLabel(label), k // 3, 2 * (k % 3))
            filters.addWidget(widget, k // 3, 2 * (k % 3) + 1)
        mark_row = QtWidgets.QHBoxLayout()
        for text, tip, slot in (
            ("Reviewed (R)", "Mark the selected rows reviewed", lambda: self.mark("reviewed")),
            ("Ignore (I)", "Mark the selected rows ignored", lambda: self.mark("ignored")),
            ("Unmark", "Clear the selected rows' marks", lambda: self.mark(None)),
            ("◀ Previous (K)", "The previous error of the list", lambda: self.step(-1)),
            ("Next (J) ▶", "The next error of the list", lambda: self.step(1)),
        ):
            button = QtWidgets.QPushButton(text, toolTip=tip)
            button.clicked.connect(slot)
            mark_row.addWidget(button)
        mark_row.addWidget(self.shown_label, 1)
        for key, slot in (
            ("R", lambda: self.mark("reviewed")),
            ("I", lambda: self.mark("ignored")),
            ("J", lambda: self.step(1)),
            ("K", lambda: self.step(-1)),
        ):
            shortcut = QtGui.QShortcut(QtGui.QKeySequence(key), self)
            shortcut.setContext(QtCore.Qt.ShortcutContext.WidgetWithChildrenShortcut)
            shortcut.activated.connect(slot)

        self.view = StereoImageView(modes=("left",))
        self.view.clicked.connect(self._image_clicked)
        self.detail = QtWidgets.QLabel("Pick an error in the list, or click one on the image.")
        self.detail.setWordWrap(True)
        self.detail.setTextFormat(QtCore.Qt.TextFormat.RichText)
        self.detail.setMinimumHeight(48)
        self.detail.setAlignment(
            QtCore.Qt.AlignmentFlag.AlignTop | QtCore.Qt.AlignmentFlag.AlignLeft
        )

        self.scores = ScoresView()
        self.scores.pairPicked.connect(document.set_current_pair)
        self.depth = DepthErrorsView(document)
        self.depth.pairPicked.connect(document.set_current_pair)
        self.depth.computed.connect(self._depth_computed)
        self.left_tabs = QtWidgets.QTabWidget()
        self.left_tabs.addTab(self.scores, "Scores")
        self.left_tabs.addTab(self.depth, "Depth error")
        self.left_tabs.setTabToolTip(
            1,
            "Depth error of each correct line where the true depth is known "
            "(generated projects, lines marked in both views)",
        )

        errors_box = QtWidgets.QWidget()
        errors_layout = QtWidgets.QVBoxLayout(errors_box)
        errors_layout.setContentsMargins(0, 0, 0, 0)
        errors_layout.addLayout(filters)
        errors_layout.addLayout(mark_row)
        errors_layout.addWidget(self.errors, 1)
        right = QtWidgets.QSplitter(QtCore.Qt.Orientation.Vertical)
        right.addWidget(errors_box)
        image = QtWidgets.QWidget()
        image_layout = QtWidgets.QVBoxLayout(image)
        image_layout.setContentsMargins(0, 0, 0, 0)
        image_layout.addWidget(self.view, 1)
        image_layout.addWidget(self.detail)
        right.addWidget(image)
        right.setSizes([300, 560])

        splitter = QtWidgets.QSplitter()
        splitter.addWidget(self.left_tabs)
        splitter.addWidget(right)
        splitter.setSizes([560, 860])
        splitter.setChildrenCollapsible(True)
        layout = QtWidgets.QVBoxLayout(self)
        layout.setContentsMargins(4, 4, 4, 4)
        layout.addLayout(top)
        layout.addWidget(splitter, 1)

        document.scoresChanged.connect(self._scores_changed)
        document.projectOpened.connect(self.refresh)
        document.runChanged.connect(lambda _name: self._scores_changed(""))
        document.currentPairChanged.connect(self._pair_changed)
        self._dirty = True
        self._pick: tuple[str | None, np.ndarray, list] = (None, np.zeros((0, 0), np.int32), [])
        self._truth_cache: OrderedDict[str, tuple] = OrderedDict()  # the last TRUTH_CACHE pairs
        self._columns: tuple[str, ...] = ()
        self._drawing_pick = False
        self._refresh_timer = QtCore.QTimer(self, singleShot=True, interval=250)
        self._refresh_timer.timeout.connect(self._refresh_if_dirty)
        self._drawn_selection: tuple | None = None
        self._info_stage: str | None = None

    def shutdown(self) -> None:
        """Closing: stop scoring and the run being read."""
        for slot in (self.slot, self.depth.slot, RunLoader.of(self.document).slot):
            slot.cancel()
            slot.wait()

    def shortcuts(self) -> list[tuple[str, str]]:
        """This pane's keys, for Help > Keyboard shortcuts."""
        return [
            ("J / K", "next / previous error of the list"),
            ("R / I", "mark the selected errors reviewed / ignored"),
            ("Up / Down", "move in the error list"),
            ("Click a header", "sort the error list"),
        ]

    # ------------------------------------------------------------------ data
    def evaluations(self) -> list:
        return [
            self.document.scores[p] for p in self.document.pair_ids if p in self.document.scores
        ]

    def stages(self) -> tuple[str, ...]:
        evaluations = self.evaluations()
        return evaluations[0].stages if evaluations else ()

    def stage_choice(self) -> str | None:
        return None if self.stage_filter.currentIndex() <= 0 else self.stage_filter.currentText()

    def _scores_changed(self, pair_id: str) -> None:
        """Scores arrive pair by pair while a run loads: refresh once they pause (250 ms)."""
        self._dirty = True
        if self.isVisible():
            self._refresh_timer.start()

    def _refresh_if_dirty(self) -> None:
        if self._dirty:
            self.refresh()

    def activated(self) -> None:
        if self._dirty:
            self.refresh()

    def refresh(self) -> None:
        """Rebuild the tables, the grid and the error list from the document's evaluations."""
        self._dirty = False
        doc = self.document
        stages = self.stages()
        choice = self.stage_choice()
        self.stage_filter.blockSignals(True)
        if (
            tuple(self.stage_filter.itemText(i) for i in range(1, self.stage_filter.count()))
            != stages
        ):
            self.stage_filter.clear()
            self.stage_filter.addItems(["All stages", *stages])
            if choice in stages:
                self.stage_filter.setCurrentText(choice)
        self.stage_filter.blockSignals(False)
        pair = self.pair_filter.currentText()
        self.pair_filter.blockSignals(True)
        if (
            tuple(self.pair_filter.itemText(i) for i in range(1, self.pair_filter.count()))
            != doc.pair_ids
        ):
            self.pair_filter.clear()
            self.pair_filter.addItems(["All pairs", *doc.pair_ids])
            if pair in doc.pair_ids:
                self.pair_filter.setCurrentText(pair)
        self.pair_filter.blockSignals(False)
        evaluations = self.evaluations()
        summaries = summarise(evaluations) if evaluations else ()
        self.scores.show_scores(evaluations, summaries, self.stage_choice())
        self._load_marks()
        self._build_items(evaluations)
        self._fill_errors()
        self.depth.refresh(self.pair_choice())
        stale = [p for p in doc.records if p not in doc.scores]
        text = f"Run {doc.run_name}: {len(evaluations)} pair(s) scored"
        if stale:
            text += (
                f"; {len(stale)} with results not scored (no "
                "truth, or the truth changed: Score again)"
            )
        if not doc.records:
            text = (
                f"Run {doc.run_name} has no results yet: use Pipeline > "
                "Run on all pairs (Shift+F5), or pick another run."
            )
        self.status.setText(text)
        self.rescore_button.setEnabled(
            any(doc.has_truth(p) for p in stale) if doc.project else False
        )
        if self.isVisible() and doc.current_pair:
            self._draw_pair(doc.current_pair)

    # ------------------------------------------------------------------ marks
    def _marks_folder(self) -> Path | None:
        doc = self.document
        return run_folder(doc.project, doc.run_name) if doc.project is not None else None

    def _load_marks(self) -> None:
        folder = self._marks_folder()
        key = (str(folder), self.document.run_name)
        if key == self._marks_run:
            return
        self._marks_run = key
        try:
            self.marks = load_marks(folder) if folder is not None else {}
        except CatenaryError as exc:
            self.marks = {}
            show_error(
                self,
                "Review marks not read",
                f"{exc}\n\nThe marks start empty; the file is kept until a mark is saved.",
            )

    def mark(self, mark: str | None) -> None:
        """Mark the selected rows ``reviewed`` or ``ignored`` (None: unmark) and save the run's
        marks."""
        rows = sorted(
            {self.proxy.mapToSource(i).row() for i in self.errors.selectionModel().selectedRows()}
        )
        folder = self._marks_folder()
        if not rows or folder is None:
            return
        for row in rows:
            self.model.set_mark(row, mark)
        try:
            save_marks(folder, self.marks)
        except CatenaryError as exc:
            show_error(self, "Review marks not saved", exc)
            return
        self.message.emit(f"{len(rows)} row(s) {mark or 'unmarked'}")
        if self.proxy.mark != MARK_FILTERS[0]:
            self._filter_changed()

    def step(self, direction: int) -> None:
        """Select the next (1) or previous (-1) row of the list."""
        n = self.proxy.rowCount()
        if not n:
            return
        current = self.errors.currentIndex()
        row = (
            (current.row() + direction) % n
            if current.isValid()
            else (0 if direction > 0 else n - 1)
        )
        self.errors.setCurrentIndex(self.proxy.index(row, 0))
        self.errors.selectRow(row)

    # ------------------------------------------------------------------ errors
    def _build_items(self, evaluations) -> None:
        """Every FP, FN and TP of every scored pair and stage, with its explanation from
        annotations."""
        items: list[ErrorItem] = []
        for evaluation in evaluations:
            record = self.document.records.get(evaluation.pair_id)
            if record is not None:
                items += pair_items(evaluation, record, self._truth(evaluation.pair_id).masks)
        self.items = items
        self.model.set_items(items, self.marks)

    def _truth(self, pair_id: str) -> TruthView:
        """The pair's :class:`TruthView`, cached per truth state (a pick then draws without
        rasterising)."""
        truth = self.document.truth(pair_id)
        cached = self._truth_cache.get(pair_id)
        if cached is None or cached[0] is not truth:
            cached = (truth, truth_view(truth))
            self._truth_cache[pair_id] = cached
            while len(self._truth_cache) > self.TRUTH_CACHE:
                self._truth_cache.popitem(last=False)
        self._truth_cache.move_to_end(pair_id)
        return cached[1]

    def kinds(self) -> tuple[str, ...]:
        kind = self.kind_filter.currentText()
        return ("FN", "FP") if kind == "FP and FN" else (kind,)

    def pair_choice(self) -> str | None:
        return self.pair_filter.currentText() if self.pair_filter.currentIndex() > 0 else None

    def _depth_computed(self) -> None:
        if self.isVisible() and self.document.current_pair:
            self.view.info.setText(self._info_text(self.document.current_pair))

    def _filter_changed(self) -> None:
        self._fill_errors()
        if self.depth.pair_filter != self.pair_choice():
            self.depth.pair_filter = self.pair_choice()
            self.depth.show_rows()
        if self.isVisible() and self.document.current_pair:
            self._draw_pair(self.document.current_pair)

    def visible_items(self) -> list[ErrorItem]:
        return self.proxy.items()

    def _fill_errors(self) -> None:
        pair = self.pair_choice()
        score, most = self.score_filter.value(), self.score_max_filter.value()
        self.proxy.configure(
            stage=self.stage_choice(),
            kinds=self.kinds(),
            pair=pair,
            min_size=self.size_filter.value(),
            min_score=None if score < 0 else score,
            max_score=None if most >= 1.0 else most,
            mark=self.mark_filter.currentText(),
        )
        self.score_filter.setEnabled("Score" in self.model.columns)
        self.score_max_filter.setEnabled("Score" in self.model.columns)
        self.shown_label.setText(f"{self.proxy.rowCount()} of {len(self.items)} shown")
        if (
            self._columns != self.model.columns
        ):  # widths from the font (measuring 8,000 rows takes seconds)
            self._columns = self.model.columns
            fm = self.errors.fontMetrics()
            samples = {
                "Pair": "pair_000000",
                "Stage": "3D filtering",
                "Kind": "Kind",
                "Id": "00000",
                "Size (px)": "Size (px)",
                "Score": "0.000",
                "Mark": "reviewed",
            }
            for c, name in enumerate(self.model.columns[:-1]):
                self.errors.setColumnWidth(c, fm.horizontalAdvance(samples.get(name, name)) + 18)

    def _error_picked(self, current: QtCore.QModelIndex, _previous=None) -> None:
        if current.isValid():
            self.show_item(self.proxy.item(current.row()))

    def show_item(self, item: ErrorItem) -> None:
        """Switch to the item's pair, centre on it, draw it (once) and explain it."""
        self.selected = item
        if item.pair_id != self.document.current_pair:
            self._drawing_pick = True  # the pair change draws it
            try:
                self.document.set_current_pair(item.pair_id)
            finally:
                self._drawing_pick = False
        if self._pick[0] != item.pair_id or self._drawn_selection != item.key:
            self._draw_pair(item.pair_id)
        if item.span > 0:
            self.view.centre_on(item.centre[0], item.centre[1], span=max(item.span * 1.4, 80))
        colour = {"FP": "#ff4646", "FN": "#4696ff", "TP": "#46dc5a"}[item.kind]
        mark = self.marks.get(item.key)
        self.detail.setText(
            f"<b style='color:{colour}'>{item.kind} {item.ident}</b> on "
            f"{html.escape(item.pair_id)}, "
            f"{html.escape(item.stage)}: {KIND_WORDS[item.kind]}, {item.size} px"
            f"{f' ({mark})' if mark else ''}.<br>{item.text}"
        )

    def _pair_changed(self, pair_id: str) -> None:
        if (
            self.selected is not None
            and self.selected.pair_id != pair_id
            and not self._drawing_pick
        ):
            self.selected = None
        if self.isVisible():
            self._draw_pair(pair_id)

    def showEvent(self, event: QtGui.QShowEvent) -> None:
        super().showEvent(event)
        if self._dirty:
            self.refresh()
        elif self.document.current_pair:
            self._draw_pair(self.document.current_pair)

    def _draw_pair(self, pair_id: str) -> None:
        """The image with the truth band (faint), the listed kinds of the shown stage, and the
        selected item.

        Only the kinds the list shows are drawn (Show: FN draws no false positive).
        Also builds the index image that a click on the image looks up.
        """
        try:
            left, _ = self.document.images(pair_id)
        except CatenaryError as exc:  # the document's pairUnreadable signal gives the one dialog
            self._pick = (None, np.zeros((0, 0), np.int32), [])
            return self.view.set_placeholder(f"Pair {pair_id} cannot be shown: {exc}")
        self.view.set_images(left)
        panel = self.view.panel("left")
        panel.clear_layers()
        shape = left.shape[:2]
        try:
            truth = self._truth(pair_id)
        except (
            CatenaryError
        ):  # an unreadable truth file: said once by the document; draw the detections
            truth = TruthView({}, np.zeros(shape, bool), {})
        record = self.document.records.get(pair_id)
        stage = self.stage_choice() or (self.selected.stage if self.selected else None)
        stages = self.stages()
        if stage is None and stages:
            stage = stages[-1]  # the last stage when none is chosen
        kinds = self.kinds()
        items = [
            i for i in self.items if i.pair_id == pair_id and i.stage == stage and i.kind in kinds
        ]
        detections = {
            d.id: d
            for r in (record.stages if record is not None else ())
            if r.stage == stage
            for d in r.detections
        }
        rgba, pick = error_overlay(shape, items, detections, truth)
        self._pick = (pair_id, pick, items)
        panel.set_raster("review", rgba, z=10, tiled=False)
        sel = self.selected
        self._drawn_selection = None
        if sel is not None and sel.pair_id == pair_id:
            panel.set_raster(
                "selected",
                selection_outline(shape, sel, record, truth),
                z=20,
                highlight=True,
                tiled=False,
            )
            self._drawn_selection = sel.key
        self._info_stage = stage
        self.view.info.setText(self._info_text(pair_id))

    def _info_text(self, pair_id: str) -> str:
        """The image's legend and the pair's depth errors (cached by the depth view)."""
        shown = " and ".join(
            {"FP": "red FP", "FN": "blue FN", "TP": "green TP"}[k] for k in self.kinds()
        )
        return (
            f"{pair_id}, {self._info_stage or 'not scored'}: {shown}, white = truth ±5 px. "
            "Click one to explain it." + self.depth.note(pair_id)
        )

    def _image_clicked(self, view: str, x: float, y: float) -> None:
        """Pick the listed FP / FN (or TP) of the shown stage under the click (within 6 px)."""
        pair_id, pick, items = self._pick
        if pair_id != self.document.current_pair or not items:
            return
        k = pick_at(pick, x, y)
        if k is None:
            self.message.emit("No listed error here")
            return
        item = items[k]
        rows = self.visible_items()
        if item in rows:
            row = rows.index(item)
            self.errors.setCurrentIndex(self.proxy.index(row, 0))
            self.errors.selectRow(row)
        else:
            self.show_item(item)

    # ------------------------------------------------------------------ actions
    def rescore(self) -> None:
        """Score the results whose truth changed since the run, in a worker."""
        doc = self.document
        todo = {
            p: (doc.records[p], doc.truth(p))
            for p in doc.records
            if p not in doc.scores and doc.has_truth(p)
        }
        if not todo or self.slot.busy:
            return

        worker = Worker(lambda progress=None, cancel=None: score_pairs(todo, progress, cancel))
        worker.succeeded.connect(lambda out: [doc.set_scores(p, e) for p, e in out.items()])
        worker.failed.connect(lambda message: show_error(self, "Cannot score", message))
        self.slot.start(worker)

    def export_report(self, folder: Path | None = None) -> Path:
        """Score the run shown and write its report exactly as ``catenary evaluate`` does
        (blocking)."""
        project = self.document.newest_project
        return score_and_report(project, self.document.run_name, folder)

    def export_report_dialog(self) -> None:
        """Pick a folder (default ``runs/NAME/report``) and write the run's report in a worker."""
        doc = self.document
        if doc.project is None or not doc.records:
            show_error(
                self,
                "No report yet",
                f"Run {doc.run_name} has no results: run the pipeline first "
                "(Pipeline > Run on all pairs) or pick a run that has.",
            )
            return
        if doc.save_all():
            show_error(
                self,
                "Cannot write the report",
                "Save the annotations first (File > Save annotations).",
            )
            return
        name = doc.run_name
        start = run_folder(doc.project, name) / "report"
        folder = QtWidgets.QFileDialog.getExistingDirectory(
            self, "Report folder", str(start.parent)
        )
        if not folder:
            return
        target = Path(folder) / "report" if Path(folder) == start.parent else Path(folder)
        project = doc.newest_project

        def write(progress=None, cancel=None):
            return score_and_report(project, name, target, progress, cancel)

        try:
            page = run_with_progress(self, "Writing the report…", write)
        except Cancelled:
            self.status.setText("Report not written (cancelled).")
            return
        except CatenaryError as exc:
            show_error(self, "Cannot write the report", exc)
            return
        text = f"Report of run {name} written: {page}"
        self.status.setText(text)
        self.message.emit(text)
        QtGui.QDesktopServices.openUrl(QtCore.QUrl.fromLocalFile(str(page)))
