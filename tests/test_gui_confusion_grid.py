"""The Review pane's confusion matrices wrap onto rows when the pane is narrow (seen at 1280x720:
six stages side by side overlapped their titles and rates)."""

from __future__ import annotations

from types import SimpleNamespace

import pytest

pytest.importorskip("pytestqt")
from gui.qt.confusion_grid import ConfusionGrid  # noqa: E402

pytestmark = pytest.mark.gui

STAGES = (
    "2D detection",
    "2D verification",
    "3D filtering",
    "3D verification",
    "merging",
    "growing",
)


def summaries():
    return [
        SimpleNamespace(stage=s, TP=30, FP=100, FN=5, TN=5000, TPR=0.86, FPR=0.02, accuracy=0.98)
        for s in STAGES
    ]


def test_stages_wrap_onto_rows_that_fit_their_words(qtbot):
    grid = ConfusionGrid()
    qtbot.addWidget(grid)
    grid.set_summaries(summaries())
    fm = grid.fontMetrics()
    wide = grid._layout(1600)
    narrow = grid._layout(380)
    assert wide[0] == 6  # one row when there is room
    columns, column_w, cell, row_h = narrow
    assert 1 <= columns < 6 and cell >= ConfusionGrid.MIN_CELL
    assert column_w >= fm.horizontalAdvance("TPR 100% · FPR 100%")  # the rates are not cut
    grid.show()
    qtbot.waitExposed(grid)
    grid.resize(380, 100)
    qtbot.waitUntil(lambda: grid.width() == 380)
    rows = -(-6 // columns)
    assert grid.minimumHeight() >= rows * row_h  # every row has its room (the pane scrolls)
    assert not grid.grab().isNull()
