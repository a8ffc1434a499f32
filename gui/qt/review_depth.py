"""The Review pane's depth errors (issues 14 and 21): a per-line table and error against distance.

Where a pair's true depth is known, each correct final line is compared
point by point with it (:func:`annotations.depth_scoring.pair_depth_errors`):
a generated pair's exact depth map, else stereo truth (the line marked in
both views, :mod:`annotations.stereo_truth`). The lines come from the
pipeline result of this session or the run's ``<pair>/lines.json``. The
table lists per line its median true depth, the median and 90th percentile
of the absolute and relative error and whether the detector flagged its
depth unreliable (and why); the plot shows every compared point's relative
error against its true depth, trusted and flagged lines in two colours,
each line's median as a larger mark. The comparison runs in a worker and
is cached per pair until its lines or its truth change.
"""

from __future__ import annotations

import math
from pathlib import Path

import numpy as np
import pyqtgraph as pg
from PySide6 import QtCore, QtGui, QtWidgets

from annotations.depth_scoring import LINES_FILE, LineDepthError, pair_depth_errors
from pipeline.errors import CatenaryError

from .document import ProjectDocument
from .workers import Worker, WorkerSlot

TRUSTED_RGB = (70, 200, 90)
FLAGGED_RGB = (230, 60, 230)
COLUMNS = (
    "Pair",
    "Line",
    "Truth line",
    "Truth",
    "Points",
    "Distance (m)",
    "Median |err| (m)",
    "p90 |err| (m)",
    "Median rel.",
    "p90 rel.",
    "Depth",
)


def _stamp(path: Path) -> int | None:
    try:
        return path.stat().st_mtime_ns
    except OSError:
        return None


def _pair_job(document: ProjectDocument, pair_id: str) -> tuple[tuple, dict] | None:
    """What comparing one pair needs, gathered on the UI thread: ``(cache key, inputs)``; None when
    the pair has no lines with depth or no true depth."""
    from pipeline.calibration import length_in_cm
    from pipeline.depth import max_disparity_for

    evaluation = document.scores.get(pair_id)
    folder = document.folder
    if evaluation is None or folder is None or document.project is None:
        return None
    result = document.results.get(pair_id)
    if result is not None and getattr(result, "lines", None) and hasattr(result, "preprocessing"):
        lines, lines_key = list(result.lines), id(result)
        Q, unit = result.preprocessing.Q, result.preprocessing.unit
    else:
        from annotations.run_records import run_folder

        path = run_folder(document.project, document.run_name) / pair_id / LINES_FILE
        stamp = _stamp(path)
        if stamp is None or not document.project.pair(pair_id).rectified:
            return None
        calibration = document.calibration()
        lines, lines_key, Q, unit = (
            path,
            (str(path), stamp),
            calibration.cropped_Q(),
            calibration.unit,
        )
    exact_path = folder / "synthetic" / f"{pair_id}_truth.npz"
    exact_stamp = _stamp(exact_path)
    truth = None
    if exact_stamp is None:
        try:
            truth = document.truth(pair_id)
        except CatenaryError:
            return None
        if not truth.has_stereo:
            return None
    try:
        to_m = length_in_cm(1.0, unit) / 100.0
        width = truth.image_size[0] if truth is not None else 0
        dmax = max_disparity_for(Q, unit, 1.0, width) if truth is not None else 0.0
    except CatenaryError:
        return None
    key = (lines_key, exact_stamp, id(truth), id(evaluation))
    return key, {
        "lines": lines,
        "Q": Q,
        "exact": exact_path if exact_stamp is not None else None,
        "truth": truth,
        "matches": evaluation.scores[-1].matches,
        "dmax": dmax,
        "to_m": to_m,
        "folder": folder,
    }


def compare_pairs(jobs: dict, progress=None, cancel=None) -> dict:
    """Worker body: each pair's :class:`LineDepthError` list, or the message why it could not be
    compared."""
    from annotations.depth_errors import truth_depth
    from pipeline.outputs import read_lines_json

    out = {}
    for k, (pair_id, job) in enumerate(jobs.items()):
        if progress is not None:
            progress(k / max(len(jobs), 1), f"depth errors of {pair_id}")
        if cancel is not None:
            cancel.raise_if_cancelled()
        try:
            lines = job["lines"]
            if isinstance(lines, Path):
                lines = read_lines_json(lines)["lines"]
            exact = truth_depth(job["folder"], pair_id) if job["exact"] is not None else None
            out[pair_id] = pair_depth_errors(
                pair_id,
                lines,
                job["Q"],
                exact,
                job["truth"],
                job["matches"],
                job["dmax"],
                job["to_m"],
            )
        except CatenaryError as exc:
            out[pair_id] = str(exc)
    return out


class _Cell(QtWidgets.QTableWidgetItem):
    """A table cell that sorts by its number (UserRole) when it has one."""

    def __lt__(self, other: QtWidgets.QTableWidgetItem) -> bool:
        mine, theirs = (
            self.data(QtCore.Qt.ItemDataRole.UserRole),
            other.data(QtCore.Qt.ItemDataRole.UserRole),
        )
        if isinstance(mine, (int, float)) and isinstance(theirs, (int, float)):
            return mine < theirs
        return self.text() < other.text()


def _f(value, digits: int = 3) -> str:
    return "—" if value is None or not math.isfinite(value) else f"{value:.{digits}f}"


def _pct(value) -> str:
    return "—" if value is None or not math.isfinite(value) else f"{value:.1%}"


class DepthErrorsView(QtWidgets.QWidget):
    """The per-line depth table and the plot of depth error against distance."""

    pairPicked = QtCore.Signal(str)
    computed = QtCore.Signal()

    def __init__(self, document: ProjectDocument, parent: QtWidgets.QWidget | None = None):
        super().__init__(parent)
        self.document = document
        self.slot = WorkerSlot(self)
        self.cache: dict[str, tuple[tuple, list[LineDepthError] | str]] = {}
        self.pair_filter: str | None = None
        self._pending: dict[str, tuple] = {}
        self.status = QtWidgets.QLabel()
        self.status.setWordWrap(True)
        self.table = QtWidgets.QTableWidget(0, len(COLUMNS))
        self.table.setHorizontalHeaderLabels(list(COLUMNS))
        self.table.verticalHeader().setVisible(False)
        self.table.setEditTriggers(QtWidgets.QAbstractItemView.EditTrigger.NoEditTriggers)
        self.table.setSelectionBehavior(QtWidgets.QAbstractItemView.SelectionBehavior.SelectRows)
        self.table.setSortingEnabled(True)
        self.table.verticalHeader().setDefaultSectionSize(self.fontMetrics().height() + 6)
        self.table.horizontalHeader().setStretchLastSection(True)
        self.table.itemSelectionChanged.connect(self._picked)
        self.table.setToolTip(
            "Per correct final line: its points' true depth (median) and their depth "
            "error, absolute and relative to the true depth"
        )
        self.plot = pg.PlotWidget()
        self.plot.setBackground("#202124")
        self.plot.showGrid(x=True, y=True, alpha=0.25)
        self.plot.setLabel("bottom", "true depth Z (m)")
        self.plot.setLabel("left", "depth error (detected - true) / true (%)")
        self.plot.setMinimumHeight(180)
        self.legend = self.plot.addLegend(offset=(10, 10))
        self.points = {
            kind: pg.ScatterPlotItem(size=4, pen=None, brush=pg.mkBrush(*rgb, 150), name=name)
            for kind, rgb, name in (
                ("trusted", TRUSTED_RGB, "points of trusted lines"),
                ("flagged", FLAGGED_RGB, "points of flagged lines"),
            )
        }
        self.medians = pg.ScatterPlotItem(
            size=11, symbol="d", pen=pg.mkPen("w", width=1), name="line median"
        )
        for item in (*self.points.values(), self.medians):
            self.plot.addItem(item)
        self.plot.addItem(pg.InfiniteLine(pos=0.0, angle=0, pen=pg.mkPen((180, 180, 180), width=1)))
        layout = QtWidgets.QVBoxLayout(self)
        layout.setContentsMargins(0, 0, 0, 0)
        layout.addWidget(self.status)
        layout.addWidget(self.table, 1)
        layout.addWidget(self.plot, 1)

    # ------------------------------------------------------------------ computing
    def refresh(self, pair_filter: str | None = None) -> None:
        """Compare the scored pairs whose lines or truth changed (worker), then show the cached
        rows."""
        self.pair_filter = pair_filter
        jobs, keys = {}, {}
        for pair_id in self.document.pair_ids:
            job = _pair_job(self.document, pair_id)
            if job is None:
                self.cache.pop(pair_id, None)
                continue
            key, inputs = job
            keys[pair_id] = key
            cached = self.cache.get(pair_id)
            if cached is None or cached[0] != key:
                jobs[pair_id] = inputs
        for pair_id in set(self.cache) - set(keys):
            self.cache.pop(pair_id)
        if jobs:
            if self.slot.busy:
                self._pending = keys  # run again when this one ends
            else:
                self._start(jobs, keys)
        self.show_rows()

    def _start(self, jobs: dict, keys: dict) -> None:
        worker = Worker(compare_pairs, jobs)
        worker.succeeded.connect(lambda out: self._done(out, keys))
        worker.progressed.connect(
            lambda f, text: self.status.setText(f"Comparing depth… {text} ({f:.0%})")
        )
        worker.failed.connect(
            lambda message: self.status.setText(f"Depth errors not computed: {message}")
        )
        self.slot.start(worker)

    def _done(self, out: dict, keys: dict) -> None:
        for pair_id, errors in out.items():
            self.cache[pair_id] = (keys[pair_id], errors)
        if self._pending:
            self._pending = {}
            QtCore.QTimer.singleShot(0, lambda: self.refresh(self.pair_filter))
        self.show_rows()
        self.computed.emit()

    def shutdown(self) -> None:
        self.slot.cancel()
        self.slot.wait()

    # ------------------------------------------------------------------ showing
    def errors(self, pair_id: str | None = None) -> list[LineDepthError]:
        """The cached line errors of one pair (None: every pair)."""
        return [
            e
            for pid, (_, value) in self.cache.items()
            if pair_id in (None, pid) and isinstance(value, list)
            for e in value
        ]

    def note(self, pair_id: str) -> str:
        """One sentence for the image's info line, from the cache (never recomputed on a redraw)."""
        cached = self.cache.get(pair_id)
        if cached is None:
            return ""
        if isinstance(cached[1], str):
            return f" Depth errors unavailable: {cached[1]}."
        if not cached[1]:
            return " No final line lies on a true line with known depth."
        parts = [
            f"line {e.detection_id} {e.stats()['relative']:.1%}" + (" (flagged)" * e.flagged)
            for e in cached[1]
            if e.points
        ]
        return " Median depth error: " + ", ".join(parts) + "." if parts else ""

    def show_rows(self) -> None:
        errors = [e for e in self.errors(self.pair_filter) if e.points]
        failed = [
            (p, v)
            for p, (_, v) in self.cache.items()
            if isinstance(v, str) and self.pair_filter in (None, p)
        ]
        kinds = sorted({e.truth for e in errors})
        words = {
            "exact": "the generator's exact depth",
            "stereo": "stereo truth (lines marked in both views)",
        }
        if errors:
            text = (
                f"{len(errors)} correct line(s) on "
                f"{len({e.pair_id for e in errors})} pair(s) against "
                + " and ".join(words[k] for k in kinds)
                + "."
            )
        elif self.slot.busy:
            text = "Comparing depth…"
        elif self.cache:
            text = (
                f"{len(self.cache)} pair(s) with depth truth, but no "
                "correct final line on them has depth to compare."
            )
        else:
            text = (
                "No depth truth for the scored pairs: generated projects have it, "
                "and lines marked in both views give it (Annotate > Propose right "
                "view). Runs need their lines with depth (catenary evaluate or "
                "detect --project, or a pipeline run in this session)."
            )
        text += "".join(f" {p}: {why}." for p, why in failed)
        self.status.setText(text)
        self._fill_table(errors)
        self._fill_plot(errors)

    def _fill_table(self, errors: list[LineDepthError]) -> None:
        self.table.setSortingEnabled(False)
        self.table.setRowCount(len(errors))
        right = QtCore.Qt.AlignmentFlag.AlignRight | QtCore.Qt.AlignmentFlag.AlignVCenter
        for r, e in enumerate(errors):
            s = e.stats()
            depth = "flagged: " + "; ".join(e.flags) if e.flagged else "trusted"
            values = (
                e.pair_id,
                e.detection_id,
                e.line_id,
                e.truth,
                s["points"],
                s["distance_m"],
                s["median_m"],
                s["p90_m"],
                s["relative"],
                s["p90_relative"],
                depth,
            )
            for c, value in enumerate(values):
                item = _Cell()
                if isinstance(value, float):
                    item.setText(_pct(value) if c in (8, 9) else _f(value, 2 if c == 5 else 3))
                else:
                    item.setText(str(value))
                if isinstance(value, (int, float)):
                    item.setData(QtCore.Qt.ItemDataRole.UserRole, value)
                if 1 <= c <= 9 and c != 3:
                    item.setTextAlignment(right)
                if c == 10:
                    item.setForeground(
                        QtGui.QBrush(QtGui.QColor(*(FLAGGED_RGB if e.flagged else TRUSTED_RGB)))
                    )
                    item.setToolTip(depth)
                self.table.setItem(r, c, item)
        self.table.resizeColumnsToContents()
        self.table.setSortingEnabled(True)

    def _fill_plot(self, errors: list[LineDepthError]) -> None:
        for kind, item in self.points.items():
            mine = [e for e in errors if e.flagged == (kind == "flagged")]
            z = np.concatenate([e.true_depth_m for e in mine]) if mine else np.zeros(0)
            rel = (
                np.concatenate([e.error_m / e.true_depth_m for e in mine]) * 100
                if mine
                else np.zeros(0)
            )
            item.setData(z, rel)
        medians = [
            (
                float(np.median(e.true_depth_m)),
                float(np.median(e.error_m / e.true_depth_m)) * 100,
                FLAGGED_RGB if e.flagged else TRUSTED_RGB,
            )
            for e in errors
        ]
        self.medians.setData(
            [m[0] for m in medians],
            [m[1] for m in medians],
            brush=[pg.mkBrush(*m[2]) for m in medians],
        )
        self.plot.autoRange()

    def _picked(self) -> None:
        items = self.table.selectedItems()
        if items:
            pair_id = self.table.item(items[0].row(), 0).text()
            if pair_id != self.document.current_pair:
                self.pairPicked.emit(pair_id)
