"""The Review pane's Scores tab: chapter 4's counts of the run shown per image and stage with
totals (TABLES 3 and 5), a confusion matrix per stage (TABLE 4) and TABLE 6 (FPPI, FPPEL)."""

from __future__ import annotations

from PySide6 import QtCore, QtGui, QtWidgets

from annotations.review_view import table6_rows

from .confusion_grid import ConfusionGrid, number_text

COUNT_COLUMNS = ("P", "N", "TP", "FP", "FN", "TN")


class ScoresView(QtWidgets.QScrollArea):
    """The three score tables of the evaluations shown; picking a pair's row emits its id."""

    pairPicked = QtCore.Signal(str)

    def __init__(self, parent: QtWidgets.QWidget | None = None):
        super().__init__(parent)
        self.table = QtWidgets.QTableWidget(0, 2 + len(COUNT_COLUMNS))
        self.table.setHorizontalHeaderLabels(["Pair", "Stage", *COUNT_COLUMNS])
        self.table.verticalHeader().setVisible(False)
        self.table.setEditTriggers(QtWidgets.QAbstractItemView.EditTrigger.NoEditTriggers)
        self.table.setSelectionBehavior(QtWidgets.QAbstractItemView.SelectionBehavior.SelectRows)
        self.table.itemSelectionChanged.connect(self._table_picked)
        self.table.setToolTip(
            "Per image and stage, as chapter 4 counts them (TABLES 3 and 5); totals at the bottom"
        )
        self.table.verticalHeader().setDefaultSectionSize(self.fontMetrics().height() + 6)
        self.table.horizontalHeader().setSectionResizeMode(
            1, QtWidgets.QHeaderView.ResizeMode.Stretch
        )

        self.grid = ConfusionGrid()
        self.table6 = QtWidgets.QTableWidget(0, 0)
        self.table6.verticalHeader().setVisible(True)
        self.table6.setEditTriggers(QtWidgets.QAbstractItemView.EditTrigger.NoEditTriggers)
        self.table6.verticalHeader().setDefaultSectionSize(self.fontMetrics().height() + 6)
        self.table6.setSizePolicy(
            QtWidgets.QSizePolicy.Policy.Expanding, QtWidgets.QSizePolicy.Policy.Fixed
        )
        self.table6.setToolTip(
            "TABLE 6: false positives per image (FPPI, eq. 76) and per detected energy line "
            "(FPPEL, eq. 77); the ratio is 2D / later stage"
        )

        inner = QtWidgets.QWidget()
        layout = QtWidgets.QVBoxLayout(inner)
        layout.setContentsMargins(0, 0, 0, 0)
        layout.addWidget(QtWidgets.QLabel("<b>Per image</b>"))
        layout.addWidget(self.table, 3)
        layout.addWidget(QtWidgets.QLabel("<b>Confusion matrix per stage</b> (all scored images)"))
        layout.addWidget(self.grid)
        table6_label = QtWidgets.QLabel(
            "<b>TABLE 6 comparison</b>: false positives per image and per detected "
            "energy line, and how many times fewer than 2D"
        )
        table6_label.setWordWrap(True)
        layout.addWidget(table6_label)
        layout.addWidget(self.table6)
        self.setWidget(inner)
        self.setWidgetResizable(True)
        self.setFrameShape(QtWidgets.QFrame.Shape.NoFrame)
        self.setMinimumWidth(200)

    def show_scores(self, evaluations, summaries, stage: str | None) -> None:
        """Fill the tables from the pairs' evaluations and their summaries (one ``stage`` or all
        when None)."""
        self.table.setUpdatesEnabled(False)
        header = self.table.horizontalHeader()
        header.setSectionResizeMode(QtWidgets.QHeaderView.ResizeMode.Interactive)
        try:
            self._fill_table_rows(evaluations, summaries, stage)
        finally:
            self.table.resizeColumnsToContents()
            header.setSectionResizeMode(1, QtWidgets.QHeaderView.ResizeMode.Stretch)
            self.table.setUpdatesEnabled(True)
        self.grid.set_summaries([s for s in summaries if stage in (None, s.stage)])
        self._fill_table6(summaries)

    def _fill_table_rows(self, evaluations, summaries, choice: str | None) -> None:
        rows = [(e.pair_id, c) for e in evaluations for c in e.counts if choice in (None, c.stage)]
        totals = [s for s in summaries if choice in (None, s.stage)]
        self.table.setRowCount(len(rows) + len(totals))
        bold = self.font()
        bold.setBold(True)
        for r, (pair_id, c) in enumerate(rows):
            values = [pair_id, c.stage, c.P, c.N, c.TP, c.FP, c.FN, c.TN]
            for col, value in enumerate(values):
                item = QtWidgets.QTableWidgetItem(number_text(value))
                item.setData(QtCore.Qt.ItemDataRole.UserRole, (pair_id, c.stage))
                if col >= 2:
                    item.setTextAlignment(
                        QtCore.Qt.AlignmentFlag.AlignRight | QtCore.Qt.AlignmentFlag.AlignVCenter
                    )
                if col in (5, 6) and value:
                    item.setForeground(QtGui.QBrush(QtGui.QColor("#e05050")))
                self.table.setItem(r, col, item)
        for k, s in enumerate(totals):
            r = len(rows) + k
            values = ["Total", s.stage, s.P, s.N, s.TP, s.FP, s.FN, s.TN]
            for col, value in enumerate(values):
                item = QtWidgets.QTableWidgetItem(number_text(value))
                item.setFont(bold)
                item.setData(QtCore.Qt.ItemDataRole.UserRole, None)
                if col >= 2:
                    item.setTextAlignment(
                        QtCore.Qt.AlignmentFlag.AlignRight | QtCore.Qt.AlignmentFlag.AlignVCenter
                    )
                self.table.setItem(r, col, item)

    def _fill_table6(self, summaries) -> None:
        """TABLE 6 as rows: each stage's FPPI and FPPEL and the 2D / stage ratios, then the
        dissertation's."""
        rows = table6_rows(summaries)
        self.table6.setColumnCount(4)
        self.table6.setHorizontalHeaderLabels(["FPPI", "FPPEL", "FPPI 2D/stage", "FPPEL 2D/stage"])
        self.table6.setRowCount(len(rows))
        self.table6.setVerticalHeaderLabels([r[0] for r in rows])
        for r, row in enumerate(rows):
            for c, value in enumerate(row[1:]):
                item = QtWidgets.QTableWidgetItem(number_text(value))
                item.setTextAlignment(
                    QtCore.Qt.AlignmentFlag.AlignRight | QtCore.Qt.AlignmentFlag.AlignVCenter
                )
                if row[0].startswith("dissertation"):
                    item.setForeground(QtGui.QBrush(QtGui.QColor("gray")))
                self.table6.setItem(r, c, item)
        self.table6.resizeColumnsToContents()
        self.table6.setFixedHeight(
            self.table6.horizontalHeader().height()
            + 4
            + sum(self.table6.rowHeight(r) for r in range(len(rows)))
        )

    def _table_picked(self) -> None:
        rows = self.table.selectedItems()
        if not rows:
            return
        key = rows[0].data(QtCore.Qt.ItemDataRole.UserRole)
        if key:
            self.pairPicked.emit(key[0])
