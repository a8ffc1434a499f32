"""The Review pane's confusion matrices: one 2x2 grid per stage with its rates (chapter 4)."""

from __future__ import annotations

import math

from PySide6 import QtCore, QtGui, QtWidgets


def number_text(value) -> str:
    """A count or rate for a table cell: an em dash when there is none."""
    if value is None:
        return "—"
    if isinstance(value, float):
        return "—" if math.isnan(value) else f"{value:.4g}"
    return str(value)


class ConfusionGrid(QtWidgets.QWidget):
    """One 2x2 confusion matrix per stage (truth rows, detection columns), cells coloured by count,
    with the stage's TPR, FPR and accuracy (eq. 73, 79, 80) under it."""

    def __init__(self, parent: QtWidgets.QWidget | None = None):
        super().__init__(parent)
        self.summaries = ()
        self.setMinimumHeight(200)
        policy = QtWidgets.QSizePolicy.Policy
        self.setSizePolicy(policy.Expanding, policy.Fixed)

    MIN_CELL = 34  # px: a cell holds its name and a count of up to four digits

    def set_summaries(self, summaries) -> None:
        self.summaries = tuple(summaries)
        self._fit_height()
        self.update()

    def _layout(self, width: float) -> tuple[int, float, float, float]:
        """``(columns, column width, cell, row height)``: as many stages a row as fit with
        readable titles, cells and rates; the rest wrap onto further rows."""
        fm = self.fontMetrics()
        line = fm.height()
        label_w = fm.horizontalAdvance("true line") + 8
        bold = QtGui.QFont(self.font())
        bold.setBold(True)
        titles = [QtGui.QFontMetrics(bold).horizontalAdvance(s.stage) + 12 for s in self.summaries]
        rates = fm.horizontalAdvance("TPR 100% · FPR 100%") + 12
        need = max([label_w + 2 * self.MIN_CELL + 12, rates, *titles])
        n = max(len(self.summaries), 1)
        columns = max(1, min(n, int(width // need)))
        column_w = width / columns
        cell = max(min((column_w - label_w - 10) / 2, 60.0), self.MIN_CELL)
        return columns, column_w, cell, 2 * cell + 5 * line

    def _fit_height(self) -> None:
        columns, _, _, row_h = self._layout(max(self.width(), 1))
        rows = -(-max(len(self.summaries), 1) // columns)
        self.setMinimumHeight(int(rows * row_h) + 4)

    def resizeEvent(self, event: QtGui.QResizeEvent) -> None:
        super().resizeEvent(event)
        self._fit_height()

    def sizeHint(self) -> QtCore.QSize:
        return QtCore.QSize(170 * max(len(self.summaries), 1), 210)

    def paintEvent(self, event: QtGui.QPaintEvent) -> None:
        painter = QtGui.QPainter(self)
        text_colour = self.palette().color(QtGui.QPalette.ColorRole.WindowText)
        painter.setPen(text_colour)
        if not self.summaries:
            painter.drawText(
                self.rect(),
                QtCore.Qt.AlignmentFlag.AlignCenter,
                "Run on all pairs (with truth) to see the confusion matrices",
            )
            return
        fm = painter.fontMetrics()
        line = fm.height()
        columns, width, cell, row_h = self._layout(self.width())
        label_w = fm.horizontalAdvance("true line") + 8
        top_count = max(max(s.TP, s.FP, s.FN, s.TN or 0) for s in self.summaries) or 1
        centre = QtCore.Qt.AlignmentFlag.AlignCenter
        right = QtCore.Qt.AlignmentFlag.AlignRight | QtCore.Qt.AlignmentFlag.AlignVCenter
        for k, s in enumerate(self.summaries):
            left = (k % columns) * width
            top = (k // columns) * row_h
            x0 = left + max((width - label_w - 2 * cell) / 2, 0) + label_w
            label_left = x0 - label_w
            bold = painter.font()
            bold.setBold(True)
            painter.setFont(bold)
            painter.drawText(QtCore.QRectF(left, top, width, line), centre, s.stage)
            bold.setBold(False)
            painter.setFont(bold)
            y0 = top + 2 * line + 2
            painter.drawText(QtCore.QRectF(x0, top + line, cell, line), centre, "line")
            painter.drawText(QtCore.QRectF(x0 + cell, top + line, cell, line), centre, "none")
            painter.drawText(QtCore.QRectF(label_left, y0, label_w - 4, cell), right, "true line")
            painter.drawText(
                QtCore.QRectF(label_left, y0 + cell, label_w - 4, cell), right, "no line"
            )
            cells = (
                ("TP", s.TP, True),
                ("FN", s.FN, False),
                ("FP", s.FP, False),
                ("TN", s.TN, True),
            )
            for j, (name, value, good) in enumerate(cells):
                rect = QtCore.QRectF(x0 + (j % 2) * cell, y0 + (j // 2) * cell, cell - 3, cell - 3)
                colour = QtGui.QColor(60, 170, 80) if good else QtGui.QColor(210, 60, 60)
                strength = (0.25 + 0.75 * value / top_count) if value else 0.08
                colour.setAlphaF(0.05 if value is None else strength)
                painter.fillRect(rect, colour)
                painter.drawRect(rect)
                painter.drawText(rect, centre, f"{name}\n{number_text(value)}")
            rates = f"TPR {_pct(s.TPR)} · FPR {_pct(s.FPR)}\naccuracy {_pct(s.accuracy)}"
            painter.drawText(QtCore.QRectF(left, y0 + 2 * cell + 2, width, 2 * line), centre, rates)
        painter.end()


def _pct(value) -> str:
    if value is None or (isinstance(value, float) and math.isnan(value)):
        return "—"
    return f"{value:.0%}"
