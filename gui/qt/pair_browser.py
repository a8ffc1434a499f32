"""The pair browser: every pair of the project with its status (annotated, detected, errors)."""

from __future__ import annotations

from PySide6 import QtCore, QtGui, QtWidgets

from pipeline.errors import CatenaryError

from .document import ProjectDocument

COLUMNS = ("Pair", "Truth", "Detected", "Errors")


class PairBrowser(QtWidgets.QWidget):
    """A table of pairs; selecting one makes it the document's current pair."""

    def __init__(self, document: ProjectDocument, parent: QtWidgets.QWidget | None = None):
        super().__init__(parent)
        self.document = document
        self.tree = QtWidgets.QTreeWidget()
        self.tree.setColumnCount(len(COLUMNS))
        self.tree.setHeaderLabels(list(COLUMNS))
        self.tree.setRootIsDecorated(False)
        self.tree.setUniformRowHeights(True)
        self.tree.setAlternatingRowColors(True)
        self.tree.header().setStretchLastSection(True)
        self.tree.header().setSectionResizeMode(QtWidgets.QHeaderView.ResizeMode.ResizeToContents)
        self.tree.currentItemChanged.connect(self._picked)
        self.tree.headerItem().setToolTip(1, "Annotated energy lines (saved, or unsaved changes)")
        self.tree.headerItem().setToolTip(
            2, "Energy lines the run shown (Run selector) found on this pair"
        )
        self.tree.headerItem().setToolTip(
            3, "False positives and false negatives of the last stage"
        )
        self.summary = QtWidgets.QLabel()
        self.summary.setWordWrap(True)
        self.setMinimumWidth(250)
        layout = QtWidgets.QVBoxLayout(self)
        layout.setContentsMargins(2, 2, 2, 2)
        layout.addWidget(self.tree, 1)
        layout.addWidget(self.summary)
        self._items: dict[str, QtWidgets.QTreeWidgetItem] = {}
        self._file_counts: dict[str, int | str | None] = {}
        document.projectOpened.connect(self.rebuild)
        document.pairsAdded.connect(
            lambda _ids: (self.rebuild(), self._select(document.current_pair or ""))
        )
        document.currentPairChanged.connect(self._select)
        document.statusChanged.connect(self.update_pair)
        document.saveStateChanged.connect(self.update_pair)
        document.runChanged.connect(lambda _name: self._summary())

    def rebuild(self) -> None:
        self._file_counts.clear()
        self.tree.blockSignals(True)
        self.tree.clear()
        self._items.clear()
        for pair_id in self.document.pair_ids:
            item = QtWidgets.QTreeWidgetItem([pair_id, "", "", ""])
            item.setData(0, QtCore.Qt.ItemDataRole.UserRole, pair_id)
            self.tree.addTopLevelItem(item)
            self._items[pair_id] = item
            self.update_pair(pair_id)
        self.tree.blockSignals(False)
        self._summary()

    def _picked(self, item: QtWidgets.QTreeWidgetItem | None, _previous=None) -> None:
        if item is not None:
            self.document.set_current_pair(item.data(0, QtCore.Qt.ItemDataRole.UserRole))

    def _select(self, pair_id: str) -> None:
        item = self._items.get(pair_id)
        if item is not None and self.tree.currentItem() is not item:
            self.tree.blockSignals(True)
            self.tree.setCurrentItem(item)
            self.tree.blockSignals(False)

    def update_pair(self, pair_id: str) -> None:
        item = self._items.get(pair_id)
        if item is None or self.document.project is None:
            return
        document = self.document
        history = document.histories.get(pair_id)
        if history is not None:
            n = len([line for line in history.current.lines if line.strokes])
            text = f"{n} line{'s' if n != 1 else ''}" if n else "none"
            error = document.saver.errors.get(pair_id) if document.saver else None
            if error:
                text += " ⚠ not saved"
                item.setToolTip(1, error)
            elif history.dirty:
                text += " (saving)"
                item.setToolTip(1, "")
            else:
                item.setToolTip(1, "")
        else:
            text = self._truth_text(pair_id)
        item.setText(1, text)
        if pair_id in document.run_errors:
            item.setText(2, "failed")
            item.setToolTip(2, document.run_errors[pair_id])
            item.setForeground(2, QtGui.QBrush(QtGui.QColor("#e05050")))
        elif pair_id in document.records:
            stages = document.records[pair_id].stages
            lines = len(stages[-1].detections) if stages else 0
            item.setText(2, f"{lines} line{'s' if lines != 1 else ''}")
            item.setToolTip(2, "")
            item.setForeground(2, self.palette().text())
        else:
            item.setText(2, "—")
        evaluation = document.scores.get(pair_id)
        if evaluation is not None:
            last = evaluation.counts[-1]
            item.setText(3, f"FP {last.FP} · FN {last.FN}")
            item.setToolTip(
                3, f"{last.stage}: TP {last.TP} of P {last.P}, FP {last.FP}, FN {last.FN}"
            )
            bad = last.FP or last.FN
            item.setForeground(3, QtGui.QBrush(QtGui.QColor("#e0a030" if bad else "#40b040")))
        else:
            item.setText(3, "—")
        self._summary()

    def _truth_text(self, pair_id: str) -> str:
        """Lines in the pair's truth file (read once; the document's history takes over when
        edited)."""
        if pair_id not in self._file_counts:
            try:
                truth = self.document.project.load_truth(pair_id)
            except CatenaryError as exc:
                self._file_counts[pair_id] = f"⚠ {exc}"
            else:
                self._file_counts[pair_id] = None if truth is None else len(truth.lines)
        n = self._file_counts[pair_id]
        if isinstance(n, str):
            return "⚠ unreadable"
        return "none" if not n else f"{n} line{'s' if n != 1 else ''}"

    def _summary(self) -> None:
        doc = self.document
        n = len(doc.pair_ids)
        detected = sum(1 for p in doc.pair_ids if p in doc.records)
        self.summary.setText(
            f"{n} pair(s), {detected} detected in run {doc.run_name}. "
            "PgUp/PgDn: previous/next pair."
        )
