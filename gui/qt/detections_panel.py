"""The Annotate pane's Detections tab: the current pair's run result, shown and accepted as truth.

The lines of one stage of the pair's result (a run from the Pipeline pane) are drawn under the
truth in cyan, checked ones yellow (the Display tab's layer list hides them). Check them in the
list, or click them with the Select tool, and *Accept as truth* turns them into polyline strokes
(:mod:`annotations.preannotate`) in one undo step.
"""

from __future__ import annotations

import numpy as np
from PySide6 import QtCore, QtWidgets

from annotations.matching import Detection
from annotations.preannotate import on_truth, result_detections, result_stages
from annotations.truth import tolerance_band

from .image_view import ImagePanel

DETECTION_LAYER = "detections"
UNCHECKED_RGBA = (0, 220, 255, 150)
CHECKED_RGBA = (255, 230, 0, 230)


class DetectionsPanel(QtWidgets.QWidget):
    """Lists the detected lines of the shown pair's result; emits :attr:`accepted` with the checked
    ones."""

    accepted = QtCore.Signal(object)  # tuple of Detection
    message = QtCore.Signal(str)

    def __init__(self, document, panel: ImagePanel, parent: QtWidgets.QWidget | None = None):
        super().__init__(parent)
        self.document = document
        self.panel = panel
        self.pair_id: str | None = None
        self.detections: tuple[Detection, ...] = ()
        self.shape: tuple[int, int] | None = None
        self._index: np.ndarray | None = None  # int32: k + 1 where detection k lies
        self._stale = True

        layout = QtWidgets.QVBoxLayout(self)
        layout.setContentsMargins(4, 4, 4, 4)
        row = QtWidgets.QHBoxLayout()
        row.addWidget(QtWidgets.QLabel("Stage"))
        self.stage_box = QtWidgets.QComboBox(
            toolTip="Which stage's lines of the run result to show"
        )
        self.stage_box.currentTextChanged.connect(lambda _: self.refresh())
        row.addWidget(self.stage_box, 1)
        layout.addLayout(row)
        self.list = QtWidgets.QListWidget()
        self.list.setToolTip(
            "Check the lines to accept; with the Select tool a click on one checks it"
        )
        self.list.itemChanged.connect(lambda _: self._draw())
        layout.addWidget(self.list, 1)
        buttons = QtWidgets.QHBoxLayout()
        self.new_button = QtWidgets.QPushButton(
            "Check new", toolTip="Check every line not already on the truth"
        )
        self.none_button = QtWidgets.QPushButton("None", toolTip="Uncheck all")
        self.new_button.clicked.connect(self.check_new)
        self.none_button.clicked.connect(lambda: self._check_all(False))
        buttons.addWidget(self.new_button)
        buttons.addWidget(self.none_button)
        layout.addLayout(buttons)
        self.accept_button = QtWidgets.QPushButton("Accept as truth (A)")
        self.accept_button.setToolTip(
            "Turn the checked lines into truth lines (polyline strokes): one undo step"
        )
        self.accept_button.clicked.connect(self.accept)
        layout.addWidget(self.accept_button)
        self.status = QtWidgets.QLabel(wordWrap=True)
        self.status.setStyleSheet("color: gray")
        layout.addWidget(self.status)

    # ------------------------------------------------------------------ contents
    def set_pair(self, pair_id: str | None) -> None:
        self.pair_id = pair_id
        self._stale = True
        if self.isVisible():
            self.refresh()
        else:
            self.panel.remove(DETECTION_LAYER)

    def result_changed(self, pair_id: str) -> None:
        if pair_id == self.pair_id:
            self.set_pair(pair_id)

    def showEvent(self, event) -> None:
        super().showEvent(event)
        if self._stale:
            self.refresh()

    def refresh(self) -> None:
        """Read the shown stage's detections of the pair's result and list them."""
        self._stale = False
        result = self.document.results.get(self.pair_id) if self.pair_id else None
        self.detections, self.shape, self._index = (), None, None
        stages = result_stages(result) if result is not None else ()
        self.stage_box.blockSignals(True)
        wanted = self.stage_box.currentText()
        self.stage_box.clear()
        self.stage_box.addItems(list(stages))
        if stages:
            self.stage_box.setCurrentText(wanted if wanted in stages else stages[-1])
        self.stage_box.blockSignals(False)
        if result is not None and stages:
            self.detections, self.shape = result_detections(result, self.stage_box.currentText())
            index = np.zeros(self.shape[0] * self.shape[1], np.int32)
            for k, det in enumerate(self.detections):
                index[det.pixels] = k + 1
            self._index = index.reshape(self.shape)
        self._fill()
        self._draw()

    def _fill(self) -> None:
        self.list.blockSignals(True)
        self.list.clear()
        truth = self._truth()
        band = (
            tolerance_band(truth.instance_mask() != 0)
            if truth is not None and truth.lines
            else None
        )
        for det in self.detections:
            known = band is not None and band.shape == self.shape and on_truth(det, band)
            item = QtWidgets.QListWidgetItem(
                f"Line {det.id}  ·  {det.pixels.size} px" + ("  ·  on truth" if known else "")
            )
            item.setFlags(item.flags() | QtCore.Qt.ItemFlag.ItemIsUserCheckable)
            item.setCheckState(QtCore.Qt.CheckState.Unchecked)
            item.setData(QtCore.Qt.ItemDataRole.UserRole, known)
            self.list.addItem(item)
        self.list.blockSignals(False)
        result = self.document.results.get(self.pair_id) if self.pair_id else None
        if result is None:
            self.status.setText(
                "No run result for this pair: run the pipeline on it (Pipeline pane, F5)."
            )
        else:
            self.status.setText(
                f"{len(self.detections)} line(s) at {self.stage_box.currentText()}."
            )
        for b in (self.new_button, self.none_button, self.accept_button):
            b.setEnabled(bool(self.detections))

    def _truth(self):
        if self.pair_id is None or self.pair_id in self.document.read_errors:
            return None
        return self.document.truth(self.pair_id)

    def truth_changed(self, pair_id: str) -> None:
        """The "on truth" marks follow the truth."""
        if pair_id == self.pair_id and self.detections and self.isVisible():
            checked = self.checked_rows()
            self._fill()
            for row in checked:
                self.list.item(row).setCheckState(QtCore.Qt.CheckState.Checked)
            self._draw()

    # ------------------------------------------------------------------ checking
    def checked_rows(self) -> list[int]:
        return [
            r
            for r in range(self.list.count())
            if self.list.item(r).checkState() == QtCore.Qt.CheckState.Checked
        ]

    def _check_all(self, checked: bool, only_new: bool = False) -> None:
        self.list.blockSignals(True)
        for r in range(self.list.count()):
            item = self.list.item(r)
            state = checked and not (only_new and item.data(QtCore.Qt.ItemDataRole.UserRole))
            item.setCheckState(
                QtCore.Qt.CheckState.Checked if state else QtCore.Qt.CheckState.Unchecked
            )
        self.list.blockSignals(False)
        self._draw()

    def check_new(self) -> None:
        self._check_all(True, only_new=True)

    def toggle_at(self, x: float, y: float, radius: int = 4) -> bool:
        """Check or uncheck the shown detection nearest pixel ``(x, y)`` within ``radius``; False if
        none."""
        if self._index is None or DETECTION_LAYER in self.panel.hidden or not self.isVisible():
            return False
        h, w = self._index.shape
        xi, yi = int(round(x)), int(round(y))
        crop = self._index[
            max(yi - radius, 0) : yi + radius + 1, max(xi - radius, 0) : xi + radius + 1
        ]
        ys, xs = np.nonzero(crop)
        if len(ys) == 0:
            return False
        y0, x0 = max(yi - radius, 0), max(xi - radius, 0)
        k = int(np.argmin((ys + y0 - yi) ** 2 + (xs + x0 - xi) ** 2))
        item = self.list.item(int(crop[ys[k], xs[k]]) - 1)
        checked = item.checkState() == QtCore.Qt.CheckState.Checked
        item.setCheckState(
            QtCore.Qt.CheckState.Unchecked if checked else QtCore.Qt.CheckState.Checked
        )
        self.list.scrollToItem(item)
        self.message.emit(
            f"{'Unchecked' if checked else 'Checked'} detected line "
            f"{self.detections[int(crop[ys[k], xs[k]]) - 1].id}"
        )
        return True

    def accept(self) -> None:
        rows = self.checked_rows()
        if not rows:
            self.message.emit("Check the detected lines to accept first (or Check new)")
            return
        self.accepted.emit(tuple(self.detections[r] for r in rows))

    # ------------------------------------------------------------------ overlay
    def _draw(self) -> None:
        if self._index is None or self.panel.shape != self.shape:
            self.panel.remove(DETECTION_LAYER)
            return
        lut = np.zeros((len(self.detections) + 1, 4), np.uint8)
        lut[1:] = UNCHECKED_RGBA
        for r in self.checked_rows():
            lut[r + 1] = CHECKED_RGBA
        self.panel.set_raster(DETECTION_LAYER, np.take(lut, self._index, axis=0), z=8)

    def hide_overlay(self) -> None:
        self.panel.remove(DETECTION_LAYER)
