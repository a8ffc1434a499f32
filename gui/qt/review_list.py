"""The Review pane's error list as Qt model/view: thousands of rows, sorted by any column, filtered.

:class:`ErrorModel` holds the :class:`annotations.explanations.ErrorItem` of
every scored pair and their review marks; it sorts itself (a Python key sort
of the item list, so sorting 8,000 rows costs milliseconds instead of a
million ``lessThan`` calls through Qt). :class:`ErrorFilter` is the
QSortFilterProxyModel the view shows: by pair, stage, kind, size, score and
mark; its ``sort`` hands over to the model.
"""

from __future__ import annotations

import math

from PySide6 import QtCore, QtGui

from annotations.explanations import ErrorItem

Role = QtCore.Qt.ItemDataRole
KIND_COLOURS = {"FP": "#e05050", "FN": "#4a90e2", "TP": "#40b040"}
MARK_FILTERS = ("Any mark", "Not reviewed", "Reviewed", "Ignored")


def plain(text: str) -> str:
    import html
    import re

    return html.unescape(re.sub(r"<[^>]+>", " ", text)).replace("  ", " ").strip()


class ErrorModel(QtCore.QAbstractTableModel):
    """Rows: errors (and TPs); columns: Pair, Stage, Kind, Id, Size, [Score], Mark, What
    happened."""

    def __init__(self, parent: QtCore.QObject | None = None):
        super().__init__(parent)
        self.items: list[ErrorItem] = []
        self.marks: dict[tuple, str] = {}
        self.columns: tuple[str, ...] = ()
        self._plain: list[str] = []
        self._set_columns(False)

    def _set_columns(self, scores: bool) -> None:
        self.columns = (
            ("Pair", "Stage", "Kind", "Id", "Size (px)")
            + (("Score",) if scores else ())
            + ("Mark", "What happened")
        )

    def set_items(self, items: list[ErrorItem], marks: dict[tuple, str]) -> None:
        self.beginResetModel()
        self.items = list(items)
        self.marks = marks
        self._plain = [plain(i.text) for i in self.items]
        self._set_columns(any(i.score is not None for i in self.items))
        self.endResetModel()

    def set_mark(self, row: int, mark: str | None) -> None:
        key = self.items[row].key
        if mark is None:
            self.marks.pop(key, None)
        else:
            self.marks[key] = mark
        column = self.columns.index("Mark")
        self.dataChanged.emit(self.index(row, column), self.index(row, column))

    def rowCount(self, parent=QtCore.QModelIndex()) -> int:
        return 0 if parent.isValid() else len(self.items)

    def columnCount(self, parent=QtCore.QModelIndex()) -> int:
        return 0 if parent.isValid() else len(self.columns)

    def headerData(self, section, orientation, role=Role.DisplayRole):
        if orientation == QtCore.Qt.Orientation.Horizontal and role == Role.DisplayRole:
            return self.columns[section]
        return None

    def value(self, row: int, column: str):
        item = self.items[row]
        if column == "Pair":
            return item.pair_id
        if column == "Stage":
            return item.stage
        if column == "Kind":
            return item.kind
        if column == "Id":
            return item.ident
        if column == "Size (px)":
            return item.size
        if column == "Score":
            return item.score
        if column == "Mark":
            return self.marks.get(item.key, "")
        return self._plain[row]

    def data(self, index: QtCore.QModelIndex, role=Role.DisplayRole):
        if not index.isValid():
            return None
        column = self.columns[index.column()]
        if role == Role.DisplayRole:
            value = self.value(index.row(), column)
            if column == "Score":
                return "" if value is None else f"{value:.3f}"
            return str(value) if not isinstance(value, str) else value
        if role == Role.ForegroundRole and column == "Kind":
            return QtGui.QBrush(QtGui.QColor(KIND_COLOURS[self.items[index.row()].kind]))
        if role == Role.ToolTipRole and column == "What happened":
            return self.items[index.row()].text
        if role == Role.TextAlignmentRole and column in ("Id", "Size (px)", "Score"):
            return int(QtCore.Qt.AlignmentFlag.AlignRight | QtCore.Qt.AlignmentFlag.AlignVCenter)
        return None

    def sort(self, column: int, order=QtCore.Qt.SortOrder.AscendingOrder) -> None:
        if not 0 <= column < len(self.columns):
            return
        name = self.columns[column]
        self.layoutAboutToBeChanged.emit()
        old = {id(i): k for k, i in enumerate(self.items)}
        persistent = self.persistentIndexList()
        keyed = [(self.value(k, name), k) for k in range(len(self.items))]
        missing = -math.inf if order == QtCore.Qt.SortOrder.AscendingOrder else math.inf
        keyed.sort(
            key=lambda t: (missing if t[0] is None else t[0], t[1]),
            reverse=order == QtCore.Qt.SortOrder.DescendingOrder,
        )
        order_rows = [k for _, k in keyed]
        self.items = [self.items[k] for k in order_rows]
        self._plain = [self._plain[k] for k in order_rows]
        new_row = {id(i): k for k, i in enumerate(self.items)}
        moved = {old[i]: r for i, r in new_row.items()}
        self.changePersistentIndexList(
            persistent, [self.index(moved[p.row()], p.column()) for p in persistent]
        )
        self.layoutChanged.emit()


class ErrorFilter(QtCore.QSortFilterProxyModel):
    """Which rows show: a pair (None: all), stages, kinds, least size, a score range and a mark
    filter."""

    def __init__(self, parent: QtCore.QObject | None = None):
        super().__init__(parent)
        self.pair: str | None = None
        self.stage: str | None = None
        self.kinds: tuple[str, ...] = ("FN", "FP")
        self.min_size = 0
        self.min_score: float | None = None
        self.max_score: float | None = None
        self.mark = MARK_FILTERS[0]
        self.setDynamicSortFilter(False)

    def configure(self, **settings) -> None:
        self.beginFilterChange()
        for key, value in settings.items():
            setattr(self, key, value)
        self.endFilterChange(QtCore.QSortFilterProxyModel.Direction.Rows)

    def filterAcceptsRow(self, row: int, parent: QtCore.QModelIndex) -> bool:
        item = self.sourceModel().items[row]
        if item.kind not in self.kinds or (self.stage is not None and item.stage != self.stage):
            return False
        if (self.pair is not None and item.pair_id != self.pair) or item.size < self.min_size:
            return False
        if self.min_score is not None and (item.score is None or item.score < self.min_score):
            return False
        if self.max_score is not None and (item.score is None or item.score > self.max_score):
            return False
        if self.mark != MARK_FILTERS[0]:
            mark = self.sourceModel().marks.get(item.key, "")
            wanted = {"Not reviewed": "", "Reviewed": "reviewed", "Ignored": "ignored"}[self.mark]
            return mark == wanted
        return True

    def sort(self, column: int, order=QtCore.Qt.SortOrder.AscendingOrder) -> None:
        """Sort the model (fast, in Python); the proxy keeps its order and only filters."""
        self.sourceModel().sort(
            column, order
        )  # its layoutChanged makes the proxy filter the new order

    def item(self, row: int) -> ErrorItem:
        return self.sourceModel().items[self.mapToSource(self.index(row, 0)).row()]

    def items(self) -> list[ErrorItem]:
        model = self.sourceModel()
        return [
            model.items[self.mapToSource(self.index(r, 0)).row()] for r in range(self.rowCount())
        ]
