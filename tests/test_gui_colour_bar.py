"""The colour bar under depth, disparity and score maps: pyqtgraph's ColorBarItem, read only."""

from __future__ import annotations

import numpy as np
import pytest

from gui.image_view import ColourBar

pytestmark = pytest.mark.gui


def _grab_rgb(widget) -> np.ndarray:
    image = widget.grab().toImage()
    image = image.convertToFormat(image.Format.Format_RGB888)
    width, height = image.width(), image.height()
    data = np.frombuffer(image.constBits(), np.uint8, count=image.bytesPerLine() * height)
    return data.reshape(height, image.bytesPerLine())[:, :width * 3].reshape(height, width, 3)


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
    assert [text for _, text in axis._tickLevels[0]] == ["0.5", "1", "1.5", "2", "2.5"]
    rgb = _grab_rgb(bar).astype(int)  # lays the bar out at the widget's size first
    rect = bar.mapFromScene(bar.bar.bar.sceneBoundingRect()).boundingRect()
    assert rect.width() > 500
    row = rect.center().y()
    low, high = rgb[row, rect.left() + 3], rgb[row, rect.right() - 3]
    assert low[0] > 200 and low[2] < 60, low  # the low end is the first colour (red)
    assert high[2] > 200 and high[0] < 60, high  # the high end the last (blue)
