"""Image display controls: contrast limits and gamma, as napari's (the pixels are never changed).

The image is shown as ``255 * clip((v - low) / (high - low), 0, 1) ** (1 / gamma)`` through a
256-entry lookup table (``cv2.LUT``, about a millisecond at 1080p); at the defaults (0, 255, 1) the
image is shown as it is, at no cost. *Auto* sets the limits to the 0.5th and 99.5th percentiles of
the shown image, which brings out lines against a washed-out sky.
"""

from __future__ import annotations

import math

import cv2
import numpy as np
from PySide6 import QtCore, QtWidgets


def display_lut(low: float, high: float, gamma: float) -> np.ndarray:
    """The uint8 lookup table of contrast limits ``low``..``high`` and ``gamma``."""
    v = np.arange(256, dtype=np.float64)
    t = np.clip((v - low) / max(high - low, 1e-6), 0.0, 1.0) ** (1.0 / gamma)
    return np.round(t * 255).astype(np.uint8)


class DisplayControls(QtWidgets.QWidget):
    """Sliders for the contrast limits and gamma of an image view; :meth:`transform` applies
    them."""

    changed = QtCore.Signal()

    def __init__(self, parent: QtWidgets.QWidget | None = None):
        super().__init__(parent)
        self.low, self.high, self.gamma = 0, 255, 1.0
        self._lut: np.ndarray | None = None
        self.source = None  # callable giving the image Auto measures
        form = QtWidgets.QFormLayout(self)
        form.setContentsMargins(4, 4, 4, 4)
        self.low_slider = self._slider(0, 254, 0, "Pixel value shown black (contrast limit)")
        self.high_slider = self._slider(1, 255, 255, "Pixel value shown white (contrast limit)")
        self.gamma_slider = self._slider(
            -100, 100, 0, "Gamma: right brightens the mid-tones, left darkens"
        )
        self.low_label, self.high_label, self.gamma_label = (QtWidgets.QLabel() for _ in range(3))
        for text, slider, label in (
            ("Black", self.low_slider, self.low_label),
            ("White", self.high_slider, self.high_label),
            ("Gamma", self.gamma_slider, self.gamma_label),
        ):
            row = QtWidgets.QHBoxLayout()
            row.addWidget(slider, 1)
            label.setMinimumWidth(34)
            row.addWidget(label)
            form.addRow(text, row)
        buttons = QtWidgets.QHBoxLayout()
        self.auto_button = QtWidgets.QPushButton(
            "Auto", toolTip="Limits at the 0.5 and 99.5 percentiles"
        )
        self.reset_button = QtWidgets.QPushButton("Reset", toolTip="Show the image as it is")
        self.auto_button.clicked.connect(self.auto)
        self.reset_button.clicked.connect(lambda: self.set_values(0, 255, 1.0))
        buttons.addWidget(self.auto_button)
        buttons.addWidget(self.reset_button)
        form.addRow(buttons)
        self._update_labels()

    def _slider(self, lo: int, hi: int, value: int, tip: str) -> QtWidgets.QSlider:
        slider = QtWidgets.QSlider(
            QtCore.Qt.Orientation.Horizontal, minimum=lo, maximum=hi, value=value
        )
        slider.setToolTip(tip)
        slider.valueChanged.connect(self._slid)
        return slider

    # ------------------------------------------------------------------ values
    @property
    def identity(self) -> bool:
        return self.low == 0 and self.high == 255 and self.gamma == 1.0

    def set_values(self, low: int, high: int, gamma: float) -> None:
        """Set the limits (0 <= low < high <= 255) and gamma (0.25..4)."""
        low, high = int(min(max(low, 0), 254)), int(min(max(high, 1), 255))
        high = max(high, low + 1)
        for slider, value in (
            (self.low_slider, low),
            (self.high_slider, high),
            (self.gamma_slider, int(round(50 * math.log2(min(max(gamma, 0.25), 4.0))))),
        ):
            slider.blockSignals(True)
            slider.setValue(value)
            slider.blockSignals(False)
        self._slid()

    def _slid(self) -> None:
        low, high = self.low_slider.value(), self.high_slider.value()
        if high <= low:  # the slider moved last pushes the other
            if self.sender() is self.low_slider:
                high = low + 1
            else:
                low = high - 1
            for slider, value in ((self.low_slider, low), (self.high_slider, high)):
                slider.blockSignals(True)
                slider.setValue(value)
                slider.blockSignals(False)
        gamma = round(2.0 ** (self.gamma_slider.value() / 50.0), 3)
        if (low, high, gamma) == (self.low, self.high, self.gamma):
            return
        self.low, self.high, self.gamma = low, high, gamma
        self._lut = None if self.identity else display_lut(low, high, gamma)
        self._update_labels()
        self.changed.emit()

    def _update_labels(self) -> None:
        self.low_label.setText(str(self.low))
        self.high_label.setText(str(self.high))
        self.gamma_label.setText(f"{self.gamma:.2f}")

    def auto(self) -> None:
        image = self.source() if self.source is not None else None
        if image is None:
            return
        sample = np.asarray(image)[::4, ::4]
        grey = sample.mean(axis=2) if sample.ndim == 3 else sample
        low, high = np.percentile(grey, (0.5, 99.5))
        self.set_values(int(np.floor(low)), int(np.ceil(high)), self.gamma)

    # ------------------------------------------------------------------ applying
    def transform(self, image: np.ndarray) -> np.ndarray:
        """``image`` as shown: uint8 images through the lookup table, anything else unchanged."""
        if self._lut is None or image is None or image.dtype != np.uint8:
            return image
        return cv2.LUT(image, self._lut)
