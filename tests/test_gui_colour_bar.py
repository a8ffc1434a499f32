"""The colour bar under depth, disparity and score maps: pyqtgraph's ColorBarItem, read only."""

from __future__ import annotations

import numpy as np
import pytest
from PySide6 import QtGui

from gui.qt.image_view import ColourBar

pytestmark = pytest.mark.gui


def _drawn_labels(bar: ColourBar) -> list[str]:
    """The tick texts the bar's axis draws at its current size (AxisItem.generateDrawSpecs)."""
    image = QtGui.QImage(8, 8, QtGui.QImage.Format.Format_RGB888)
    painter = QtGui.QPainter(image)
    try:
        _, _, texts = bar.bar.getAxis("bottom").generateDrawSpecs(painter)
    finally:
        painter.end()
    return [text for _, _, text in texts]


def _grab_rgb(widget) -> np.ndarray:
    image = widget.grab().toImage()
    image = image.convertToFormat(image.Format.Format_RGB888)
    width, height = image.width(), image.height()
    data = np.frombuffer(image.constBits(), np.uint8, count=image.bytesPerLine() * height)
    return data.reshape(height, image.bytesPerLine())[:, : width * 3].reshape(height, width, 3)


def test_the_bar_shows_the_colours_low_to_high_with_labelled_ends(qtbot):
    bar = ColourBar()
    qtbot.addWidget(bar)
    bar.resize(600, bar.height())
    bar.set_scale(None)
    assert not bar.isVisibleTo(None)
    red_to_blue = np.stack([np.linspace(255, 0, 64), np.zeros(64), np.linspace(0, 255, 64)], 1)
    bar.set_scale(red_to_blue.astype(np.uint8), 0.5, 2.5, "depth (m)")
    bar.show()
    qtbot.waitExposed(bar)
    assert bar.isVisible() and bar.bar.levels() == (0.5, 2.5)
    axis = bar.bar.getAxis("bottom")
    assert axis.labelText == "depth (m)"
    rgb = _grab_rgb(bar).astype(int)  # lays the bar out at the widget's size first
    rect = bar.mapFromScene(bar.bar.bar.sceneBoundingRect()).boundingRect()
    assert rect.width() > 500
    assert _drawn_labels(bar) == ["0.5", "1", "1.5", "2", "2.5"]
    row = rect.center().y()
    low, high = rgb[row, rect.left() + 3], rgb[row, rect.right() - 3]
    assert low[0] > 200 and low[2] < 60, low  # the low end is the first colour (red)
    assert high[2] > 200 and high[0] < 60, high  # the high end the last (blue)


def test_a_narrow_range_keeps_its_values_and_title(qtbot):
    """0.51-0.70 m (a line's depths): no SI rescaling of the axis ("x0.001"), the ends labelled."""
    bar = ColourBar()
    qtbot.addWidget(bar)
    bar.resize(700, bar.height())
    bar.set_scale(np.zeros((8, 3), np.uint8), 0.508, 0.696, "depth (m)")
    bar.show()
    qtbot.waitExposed(bar)
    bar.grab()  # laid out at its size
    axis = bar.bar.getAxis("bottom")
    assert "depth (m)" in axis.labelString() and "(x" not in axis.labelString()
    assert _drawn_labels(bar) == ["0.508", "0.555", "0.602", "0.649", "0.696"]
