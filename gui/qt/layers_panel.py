"""A layer list (napari's): one checkbox row per overlay of an image view, to show or hide it."""

from __future__ import annotations

from collections.abc import Callable

from PySide6 import QtCore, QtGui, QtWidgets


class LayersPanel(QtWidgets.QListWidget):
    """Checkable rows; checking or unchecking a row calls its ``on_toggle(visible)``."""

    def __init__(self, parent: QtWidgets.QWidget | None = None):
        super().__init__(parent)
        self._toggles: dict[str, Callable[[bool], None]] = {}
        self.setToolTip("Tick to show a layer, untick to hide it")
        self.itemChanged.connect(self._changed)

    def add_layer(
        self,
        key: str,
        text: str,
        visible: bool,
        on_toggle: Callable[[bool], None],
        colour: str | None = None,
        tip: str = "",
    ) -> None:
        item = QtWidgets.QListWidgetItem(text)
        item.setFlags(item.flags() | QtCore.Qt.ItemFlag.ItemIsUserCheckable)
        item.setCheckState(
            QtCore.Qt.CheckState.Checked if visible else QtCore.Qt.CheckState.Unchecked
        )
        item.setData(QtCore.Qt.ItemDataRole.UserRole, key)
        item.setToolTip(tip)
        if colour:
            pixmap = QtGui.QPixmap(14, 14)
            pixmap.fill(QtGui.QColor(colour))
            item.setIcon(QtGui.QIcon(pixmap))
        self._toggles[key] = on_toggle
        self.blockSignals(True)
        self.addItem(item)
        self.blockSignals(False)

    def item_for(self, key: str) -> QtWidgets.QListWidgetItem:
        for row in range(self.count()):
            if self.item(row).data(QtCore.Qt.ItemDataRole.UserRole) == key:
                return self.item(row)
        raise KeyError(key)

    def is_visible(self, key: str) -> bool:
        return self.item_for(key).checkState() == QtCore.Qt.CheckState.Checked

    def set_visible(self, key: str, visible: bool) -> None:
        """Tick or untick a row (calls its toggle when that changes it)."""
        state = QtCore.Qt.CheckState.Checked if visible else QtCore.Qt.CheckState.Unchecked
        self.item_for(key).setCheckState(state)

    def _changed(self, item: QtWidgets.QListWidgetItem) -> None:
        visible = item.checkState() == QtCore.Qt.CheckState.Checked
        self._toggles[item.data(QtCore.Qt.ItemDataRole.UserRole)](visible)
