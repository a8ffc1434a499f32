"""The Sync pane: step two raw streams independently, mark anchors, fit the sync model, export pairs.

The dissertation's tool (3.1) stepped each recording frame by frame, undistorted
and rectified, until a person saw the two frames match. This pane does that over
:mod:`annotations.footage` (frame-exact indexed streams) and
:mod:`annotations.sync` (anchors, sync model, dropped frames, offset
suggestion, export): every number it shows comes from them.

- Views: left and right side by side with row guides (raw, or undistorted and
  rectified with the calibration), or overlaid (blend, difference, anaglyph).
  Click a feature in both views: the row difference (rectification or sync
  error), the disparity and the depth are shown.
- Stepping: left A/D, right J/L (Shift: 10 frames), both arrows, jump to a frame,
  lock the streams at their offset, or follow the sync model.
- Anchors (M) fit the model; its residuals and dropped frames are plotted;
  the suggested offset (O) plots both motion signals and their correlation.
- Export (Ctrl+E) writes rectified, cropped pairs into the project in a worker.

``python -m gui.sync_pane LEFT RIGHT [--calib FILE] [--project DIR]`` runs it alone.
"""

from __future__ import annotations

import argparse
import dataclasses
import math
import os
import sys
import threading
from collections import OrderedDict
from pathlib import Path
from typing import Any, Optional

import cv2
import numpy as np
import pyqtgraph as pg
from PySide6 import QtCore, QtGui, QtWidgets

from annotations.footage import FootageStream, TruncatedVideoError, open_stream
from annotations.sync import (SYNC_FILE, Anchor, Match, OffsetSuggestion, SyncModel, SyncState, export_pairs,
                              fit_sync, footage_reference, load_sync, resolve_footage, save_sync,
                              suggest_offset)
from pipeline.calibration import LENGTH_UNITS_IN_CM, StereoCalibration
from pipeline.errors import CatenaryError, InputError
from pipeline.progress import CancelToken

from .dialogs import plain_message, show_error
from .workers import Worker, WorkerSlot

LAYOUTS = ("side by side", "blend", "difference", "anaglyph")
GUIDE_SPACING = 32  # px of the image between row guides (as catenary rectify's check image)
LEFT_COLOUR = (255, 90, 60)
RIGHT_COLOUR = (40, 200, 255)
KEYS = (
    ("A / D", "left stream -1 / +1 frame (Shift: 10)"),
    ("J / L", "right stream -1 / +1 frame (Shift: 10)"),
    ("← / →", "both streams -1 / +1 frame (Shift: 10)"),
    ("G / Shift+G", "jump: type the left / right frame"),
    ("K", "lock the streams at their current offset"),
    ("Shift+P", "follow the sync model (right = proposed match)"),
    ("P", "right stream to the model's match of the left frame"),
    ("M", "mark the current frames as an anchor"),
    ("O", "suggest the offset from motion energy"),
    ("V", "raw / rectified"),
    ("B", "next layout: side by side, blend, difference, anaglyph"),
    ("R", "row guides on / off"),
    ("Esc", "clear the clicked points"),
    ("Ctrl+E", "export pairs into the project"),
)


def index_cache_dir(project_folder: Optional[Path]) -> Path:
    """Where stream indexes are cached: in the project's footage folder, else the user cache."""
    if project_folder is not None:
        return Path(project_folder) / "footage" / "index"
    base = os.environ.get("CATENARY_CACHE")
    return (Path(base) if base else Path.home() / ".cache" / "catenary") / "footage-index"


@dataclasses.dataclass(frozen=True)
class OpenedFootage:
    """What :func:`open_pair` returns: both streams and the offset suggestion, or why a file is truncated."""

    left: Optional[FootageStream] = None
    right: Optional[FootageStream] = None
    suggestion: Optional[OffsetSuggestion] = None
    truncated: str = ""  # the truncation message: ask before opening what decodes


def open_pair(left: Path, right: Path, cache_dir: Optional[Path], allow_truncated: bool = False,
              progress=None, cancel=None) -> OpenedFootage:
    """Index both streams (worker side) and suggest an offset."""
    from pipeline.progress import sub_progress

    streams = []
    for k, path in enumerate((left, right)):
        try:
            streams.append(open_stream(path, sub_progress(progress, 0.47 * k, 0.47 * (k + 1)), cancel,
                                       allow_truncated=allow_truncated, index_cache_dir=cache_dir))
        except TruncatedVideoError as exc:
            for stream in streams:
                stream.close()
            return OpenedFootage(truncated=str(exc))
    if progress is not None:
        progress(0.95, "suggesting the offset")
    try:
        suggestion = suggest_offset(streams[0].index, streams[1].index)
    except InputError:
        suggestion = None
    return OpenedFootage(streams[0], streams[1], suggestion)


# ----------------------------------------------------------------------------------- display
class DisplayRectifier:
    """Undistortion + rectification for display, one view at a time and at a reduced scale.

    The maps are those of :class:`pipeline.preprocessing.Rectifier` (cv2's
    initUndistortRectifyMap with R1/P1, R2/P2, cropped to the common ROI) with
    the crop and a 1/``factor`` scale folded into P, so one remap per view gives
    the cropped image at display size. Exported pairs use the Rectifier itself.
    """

    def __init__(self, calibration: StereoCalibration):
        self.calibration = calibration
        self.crop_offset = calibration.crop_offset
        self.size = calibration.rectified_size  # cropped, full scale
        self.Q = calibration.cropped_Q()
        self._maps: dict[tuple[str, int], tuple[np.ndarray, np.ndarray]] = {}

    def _map(self, view: str, factor: int):
        key = (view, factor)
        if key not in self._maps:
            c = self.calibration
            K, D, R, P = (c.K1, c.D1, c.R1, c.P1) if view == "left" else (c.K2, c.D2, c.R2, c.P2)
            P = np.array(P, dtype=np.float64)
            P[0, 2] -= self.crop_offset[0]
            P[1, 2] -= self.crop_offset[1]
            P[:2] /= factor
            w, h = self.size
            size = (max(1, math.ceil(w / factor)), max(1, math.ceil(h / factor)))
            self._maps[key] = cv2.initUndistortRectifyMap(K, D, R, P, size, cv2.CV_16SC2)
        return self._maps[key]

    def rectify(self, view: str, raw: np.ndarray, factor: int) -> np.ndarray:
        map1, map2 = self._map(view, factor)
        return cv2.remap(raw, map1, map2, cv2.INTER_LINEAR, borderMode=cv2.BORDER_CONSTANT)

    def to_rectified(self, view: str, x: float, y: float) -> tuple[float, float]:
        """A raw pixel to the cropped rectified image's pixel (for measuring clicks on raw frames)."""
        c = self.calibration
        K, D, R, P = (c.K1, c.D1, c.R1, c.P1) if view == "left" else (c.K2, c.D2, c.R2, c.P2)
        p = cv2.undistortPoints(np.array([[[x, y]]], dtype=np.float64), K, D, R=R, P=P).reshape(2)
        return float(p[0] - self.crop_offset[0]), float(p[1] - self.crop_offset[1])


def compose(layout: str, left: np.ndarray, right: np.ndarray, blend: float = 0.5) -> np.ndarray:
    """One image of both views: blend, absolute difference, or red-cyan anaglyph (left red)."""
    if left.shape != right.shape:
        h, w = min(left.shape[0], right.shape[0]), min(left.shape[1], right.shape[1])
        left, right = left[:h, :w], right[:h, :w]
    if layout == "blend":
        return cv2.addWeighted(left, 1.0 - blend, right, blend, 0.0)
    if layout == "difference":
        return cv2.absdiff(left, right)
    grey_l = cv2.cvtColor(left, cv2.COLOR_RGB2GRAY)
    grey_r = cv2.cvtColor(right, cv2.COLOR_RGB2GRAY)
    return np.dstack([grey_l, grey_r, grey_r])


class StreamViews(pg.GraphicsLayoutWidget):
    """Two linked image views (or one overlaid view) with row guides and clicked points.

    Images are given at a reduced resolution but placed in full-resolution
    pixel coordinates, so clicks and guides are in the image's own pixels.
    """

    clicked = QtCore.Signal(str, float, float)  # view ("left"/"right"), pixel x, pixel y
    scaleChanged = QtCore.Signal()

    def __init__(self, parent: QtWidgets.QWidget | None = None):
        super().__init__(parent)
        self.setBackground((30, 30, 30))
        self.ci.setSpacing(4)
        self.boxes: dict[str, pg.ViewBox] = {}
        self.images: dict[str, pg.ImageItem] = {}
        self.titles: dict[str, pg.LabelItem] = {}
        for col, view in enumerate(("left", "right")):
            title = self.addLabel("", row=0, col=col)
            box = self.addViewBox(row=1, col=col)
            box.setAspectLocked(True)
            box.invertY(True)
            box.setMenuEnabled(False)
            image = pg.ImageItem(axisOrder="row-major")
            box.addItem(image)
            self.boxes[view], self.images[view], self.titles[view] = box, image, title
        self.boxes["right"].setXLink(self.boxes["left"])
        self.boxes["right"].setYLink(self.boxes["left"])
        self.guides: dict[str, list[pg.InfiniteLine]] = {"left": [], "right": []}
        self.markers: dict[str, pg.ScatterPlotItem] = {}
        self.echoes: dict[str, pg.InfiniteLine] = {}
        for view in ("left", "right"):
            marker = pg.ScatterPlotItem(size=18, symbol="+", pxMode=True)
            marker.setZValue(10)
            self.boxes[view].addItem(marker)
            self.markers[view] = marker
            echo = pg.InfiniteLine(angle=0, pen=pg.mkPen((255, 255, 255, 150), width=1, style=QtCore.Qt.PenStyle.DashLine))
            echo.setZValue(9)
            echo.hide()
            self.boxes[view].addItem(echo)
            self.echoes[view] = echo
        self.layout_name = "side by side"
        self.single: Optional[str] = None  # "left"/"right": show one stream only
        self.guides_visible = True
        self.image_size: dict[str, tuple[int, int]] = {}
        self._factor = 1
        self.scene().sigMouseClicked.connect(self._mouse_clicked)
        for box in self.boxes.values():
            box.sigRangeChanged.connect(self._range_changed)

    # -- content ---------------------------------------------------------------------------------
    def set_images(self, images: dict[str, np.ndarray], sizes: dict[str, tuple[int, int]]) -> None:
        """``images[view]`` at reduced scale; ``sizes[view]`` its full (width, height)."""
        first = not self.image_size
        resized = sizes != self.image_size
        self.image_size = dict(sizes)
        for view, image in images.items():
            item = self.images[view]
            item.setImage(image, autoLevels=False, levels=(0, 255))
            w, h = sizes[view]
            item.setRect(QtCore.QRectF(0, 0, w, h))
        if resized:
            self._rebuild_guides()
        if first or resized:
            self.fit()

    def clear_images(self) -> None:
        for item in self.images.values():
            item.clear()
        self.image_size = {}
        self._rebuild_guides()

    def set_titles(self, left: str, right: str) -> None:
        self.titles["left"].setText(left)
        self.titles["right"].setText(right)

    def set_layout(self, layout: str) -> None:
        self.layout_name = layout
        overlay = layout != "side by side"
        right_shown = not overlay and self.single != "left"
        left_shown = overlay or self.single != "right"
        self.boxes["right"].setVisible(right_shown)
        self.titles["right"].setVisible(right_shown)
        self.boxes["left"].setVisible(left_shown)
        self.titles["left"].setVisible(left_shown)
        self.ci.layout.setColumnStretchFactor(0, 1 if left_shown else 0)
        self.ci.layout.setColumnStretchFactor(1, 1 if right_shown else 0)
        # a hidden view must not drive the shown one's range through the link
        linked = left_shown and right_shown
        self.boxes["right"].setXLink(self.boxes["left"] if linked else None)
        self.boxes["right"].setYLink(self.boxes["left"] if linked else None)
        self._rebuild_guides()
        QtCore.QTimer.singleShot(0, self.fit)

    def set_mode(self, mode: str) -> None:
        """The main window's 1/2/3 keys: left only, right only, both."""
        self.single = None if mode == "both" else mode
        self.set_layout(self.layout_name)

    def fit(self) -> None:
        for view, box in self.boxes.items():
            if view in self.image_size and box.isVisible():
                w, h = self.image_size[view]
                box.setRange(QtCore.QRectF(0, 0, w, h), padding=0.01)

    def set_guides_visible(self, visible: bool) -> None:
        self.guides_visible = visible
        for lines in self.guides.values():
            for line in lines:
                line.setVisible(visible)

    def _rebuild_guides(self) -> None:
        pen = pg.mkPen((255, 220, 0, 120), width=1)
        for view, box in self.boxes.items():
            for line in self.guides[view]:
                box.removeItem(line)
            self.guides[view] = []
            if view not in self.image_size:
                continue
            h = self.image_size[view][1]
            for y in range(GUIDE_SPACING, h, GUIDE_SPACING):
                line = pg.InfiniteLine(pos=y, angle=0, pen=pen, movable=False)
                line.setZValue(5)
                line.setVisible(self.guides_visible)
                box.addItem(line)
                self.guides[view].append(line)

    def set_points(self, points: dict[str, Optional[tuple[float, float]]]) -> None:
        """Show the clicked points; in side by side each view also gets the other's row as a dashed line."""
        overlay = self.layout_name != "side by side"
        for view in ("left", "right"):
            self.markers[view].clear()
            self.echoes[view].hide()
        for view, point in points.items():
            if point is None:
                continue
            colour = LEFT_COLOUR if view == "left" else RIGHT_COLOUR
            box = "left" if overlay else view
            self.markers[box].addPoints([{"pos": (point[0] + 0.5, point[1] + 0.5),
                                          "pen": pg.mkPen(colour, width=2), "brush": None}])
            if not overlay:
                other = "right" if view == "left" else "left"
                self.echoes[other].setPos(point[1] + 0.5)
                self.echoes[other].setPen(pg.mkPen((*colour, 170), width=1, style=QtCore.Qt.PenStyle.DashLine))
                self.echoes[other].show()

    # -- scale -----------------------------------------------------------------------------------
    def display_factor(self) -> int:
        """Power-of-two decimation so that the shown image has about one pixel per screen pixel."""
        box = self.boxes["left"] if self.boxes["left"].isVisible() else self.boxes["right"]
        if not self.image_size or box.width() <= 0:
            return 1
        (x0, x1), _ = box.viewRange()
        image_px_per_screen_px = (x1 - x0) / max(1.0, box.width() * self.devicePixelRatioF())
        factor = 1
        while factor * 2 <= image_px_per_screen_px and factor < 8:
            factor *= 2
        return factor

    def _range_changed(self, *args) -> None:
        factor = self.display_factor()
        if factor != self._factor:
            self._factor = factor
            self.scaleChanged.emit()

    def resizeEvent(self, event) -> None:
        super().resizeEvent(event)
        if hasattr(self, "boxes"):  # pyqtgraph resizes during its own __init__
            self._range_changed()

    # -- clicks ----------------------------------------------------------------------------------
    def _mouse_clicked(self, event) -> None:
        if event.button() != QtCore.Qt.MouseButton.LeftButton or event.double():
            return
        pos = event.scenePos()
        for view, box in self.boxes.items():
            if box.isVisible() and box.sceneBoundingRect().contains(pos) and view in self.image_size:
                p = box.mapSceneToView(pos)
                target = view
                if self.layout_name != "side by side":
                    shift = event.modifiers() & QtCore.Qt.KeyboardModifier.ShiftModifier
                    target = "right" if shift else "left"
                self.clicked.emit(target, p.x() - 0.5, p.y() - 0.5)
                event.accept()
                return


# ----------------------------------------------------------------------------------- panels
class ModelPanel(QtWidgets.QWidget):
    """Anchors table, model summary, and the residuals / dropped frames plot."""

    goTo = QtCore.Signal(int, int)
    deleteAnchor = QtCore.Signal(object)

    def __init__(self, parent: QtWidgets.QWidget | None = None):
        super().__init__(parent)
        self.table = QtWidgets.QTableWidget(0, 3)
        self.table.setHorizontalHeaderLabels(["Left", "Right", "Residual"])
        self.table.verticalHeader().setVisible(False)
        self.table.setSelectionBehavior(QtWidgets.QAbstractItemView.SelectionBehavior.SelectRows)
        self.table.setEditTriggers(QtWidgets.QAbstractItemView.EditTrigger.NoEditTriggers)
        self.table.horizontalHeader().setSectionResizeMode(QtWidgets.QHeaderView.ResizeMode.Stretch)
        self.table.setToolTip("Anchors: frames a person confirmed show the same moment. "
                              "Double-click to go there; Delete removes the selected one.")
        self.table.cellDoubleClicked.connect(self._double_clicked)
        self.delete_button = QtWidgets.QPushButton("Delete anchor")
        self.delete_button.clicked.connect(self._delete_clicked)
        self.summary = QtWidgets.QLabel("No anchors yet: step both streams to the same moment and press M.")
        self.summary.setWordWrap(True)
        self.summary.setTextInteractionFlags(QtCore.Qt.TextInteractionFlag.TextSelectableByMouse)
        self.plot = pg.PlotWidget()
        self.plot.setBackground((250, 250, 250))
        self.plot.setLabel("bottom", "left frame")
        self.plot.setLabel("left", "residual (frames)")
        self.plot.showGrid(x=True, y=True, alpha=0.2)
        self.plot.setYRange(-1.2, 1.2)
        self.plot.getPlotItem().setMenuEnabled(False)
        self.plot.setToolTip("Grey: each left frame's proposed right frame minus where the model puts it "
                             "(beyond ±0.5: its right frame was dropped). Blue dots: anchors, red crosses: "
                             "outlier anchors. Vertical lines: dropped frames (orange right, purple left; "
                             "hover for why).")
        self.curve = self.plot.plot([], [], pen=pg.mkPen((90, 90, 90), width=1))
        self.anchor_dots = pg.ScatterPlotItem(size=9, brush=pg.mkBrush(30, 120, 220), pen=None)
        self.outlier_dots = pg.ScatterPlotItem(size=11, symbol="x", brush=pg.mkBrush(220, 40, 40), pen=None)
        self.plot.addItem(self.anchor_dots)
        self.plot.addItem(self.outlier_dots)
        self.current = pg.InfiniteLine(angle=90, pen=pg.mkPen((0, 0, 0, 120), style=QtCore.Qt.PenStyle.DashLine))
        self.plot.addItem(self.current)
        self._drop_lines: list[pg.InfiniteLine] = []
        left = QtWidgets.QVBoxLayout()
        left.setContentsMargins(0, 0, 0, 0)
        left.addWidget(self.table, 1)
        left.addWidget(self.delete_button)
        layout = QtWidgets.QHBoxLayout(self)
        layout.setContentsMargins(4, 4, 4, 4)
        layout.addLayout(left, 0)
        right = QtWidgets.QVBoxLayout()
        right.addWidget(self.summary)
        right.addWidget(self.plot, 1)
        layout.addLayout(right, 1)
        self.table.setMinimumWidth(230)
        self.table.setMaximumWidth(300)
        self._anchors: tuple[Anchor, ...] = ()

    def show_model(self, anchors: tuple[Anchor, ...], model: Optional[SyncModel], error: str = "") -> None:
        self._anchors = anchors
        self.table.setRowCount(len(anchors))
        for row, a in enumerate(anchors):
            residual = ""
            if model is not None:
                k = model.anchors.index(a) if a in model.anchors else -1
                if k >= 0:
                    residual = f"{round(float(model.residuals[k]), 2) + 0.0:+.2f}" + (
                        "  outlier" if k in model.outliers else "")
            for col, text in enumerate((str(a.left), str(a.right), residual)):
                item = QtWidgets.QTableWidgetItem(text)
                item.setTextAlignment(QtCore.Qt.AlignmentFlag.AlignCenter)
                self.table.setItem(row, col, item)
        for line in self._drop_lines:
            self.plot.removeItem(line)
        self._drop_lines = []
        if model is None:
            self.curve.setData([], [])
            self.anchor_dots.clear()
            self.outlier_dots.clear()
            self.summary.setText(error or "No anchors yet: step both streams to the same moment and press M.")
            return
        matches = model.propose_all()
        self.curve.setData([m.left for m in matches],
                           [m.residual if m.status != "outside" else np.nan for m in matches], connect="finite")
        used = [k for k in range(len(model.anchors)) if k not in model.outliers]
        self.anchor_dots.setData([model.anchors[k].left for k in used], [model.residuals[k] for k in used])
        self.outlier_dots.setData([model.anchors[k].left for k in model.outliers],
                                  [float(np.clip(model.residuals[k], -1.1, 1.1)) for k in model.outliers])
        for d in model.drops:
            at = d.after + 0.5 if d.stream == "left" else model.left_for_right(d.after + 1) - 0.5
            colour = (230, 120, 0) if d.stream == "right" else (150, 60, 200)
            line = pg.InfiniteLine(pos=at, angle=90, pen=pg.mkPen(colour, width=2),
                                   label=f"{d.stream[0].upper()}−{d.size}",
                                   labelOpts={"position": 0.92, "color": colour, "fill": (255, 255, 255, 200)})
            line.setToolTip(f"{d.size} {d.stream} frame(s) dropped after {d.stream} frame {d.after} "
                            f"({d.source}): {d.detail}")
            self.plot.addItem(line)
            self._drop_lines.append(line)
        lines = [model.summary() + "  (grey: proposal residual · dots: anchors · lines: drops)"]
        dropped = model.dropped_left_frames()
        if dropped:
            shown = ", ".join(str(i) for i in dropped[:8]) + (" …" if len(dropped) > 8 else "")
            lines.append(f"Left frames without a right frame (dropped): {shown}")
        lines.extend(f"⚠ {w}" for w in model.warnings)
        if error:
            lines.append(f"⚠ {error}")
        self.summary.setText("\n".join(lines))

    def set_current(self, left: int) -> None:
        self.current.setPos(left)

    def selected_anchor(self) -> Optional[Anchor]:
        rows = self.table.selectionModel().selectedRows()
        if not rows:
            return None
        row = rows[0].row()
        return self._anchors[row] if row < len(self._anchors) else None

    def _double_clicked(self, row: int, _col: int) -> None:
        if row < len(self._anchors):
            self.goTo.emit(self._anchors[row].left, self._anchors[row].right)

    def _delete_clicked(self) -> None:
        anchor = self.selected_anchor()
        if anchor is not None:
            self.deleteAnchor.emit(anchor)


class OffsetPanel(QtWidgets.QWidget):
    """The suggested offset: both motion-energy signals aligned at it, and the correlation per lag."""

    apply = QtCore.Signal(int)
    compute = QtCore.Signal()

    def __init__(self, parent: QtWidgets.QWidget | None = None):
        super().__init__(parent)
        self.label = QtWidgets.QLabel("The offset is suggested when the footage opens (O recomputes it).")
        self.label.setWordWrap(True)
        self.apply_button = QtWidgets.QPushButton("Apply: right = left + offset")
        self.apply_button.setEnabled(False)
        self.apply_button.clicked.connect(lambda: self.apply.emit(self.suggestion.offset))
        self.compute_button = QtWidgets.QPushButton("Suggest offset (O)")
        self.compute_button.clicked.connect(self.compute.emit)
        self.signals = pg.PlotWidget()
        self.correlation = pg.PlotWidget()
        for plot, bottom, left in ((self.signals, "left frame (drop-corrected clock)", "motion energy (z)"),
                                   (self.correlation, "lag: right frame − left frame", "correlation")):
            plot.setBackground((250, 250, 250))
            plot.setLabel("bottom", bottom)
            plot.setLabel("left", left)
            plot.showGrid(x=True, y=True, alpha=0.2)
            plot.getPlotItem().setMenuEnabled(False)
            plot.getAxis("left").enableAutoSIPrefix(False)
        self.signals.addLegend(offset=(-6, 4), labelTextSize="8pt", brush=(255, 255, 255, 210))
        self.left_curve = self.signals.plot([], [], pen=pg.mkPen(LEFT_COLOUR, width=1.5), name="left")
        self.right_curve = self.signals.plot([], [], pen=pg.mkPen(RIGHT_COLOUR, width=1.5),
                                             name="right, shifted by the offset")
        self.corr_curve = self.correlation.plot([], [], pen=pg.mkPen((60, 60, 60), width=1.5))
        self.peak_line = pg.InfiniteLine(angle=90, pen=pg.mkPen((220, 40, 40), width=1.5))
        self.correlation.addItem(self.peak_line)
        self.suggestion: Optional[OffsetSuggestion] = None
        buttons = QtWidgets.QVBoxLayout()
        buttons.addWidget(self.label)
        buttons.addWidget(self.compute_button)
        buttons.addWidget(self.apply_button)
        buttons.addStretch(1)
        holder = QtWidgets.QWidget()
        holder.setLayout(buttons)
        holder.setMaximumWidth(300)
        layout = QtWidgets.QHBoxLayout(self)
        layout.setContentsMargins(4, 4, 4, 4)
        layout.addWidget(holder)
        layout.addWidget(self.signals, 3)
        layout.addWidget(self.correlation, 2)

    def show_suggestion(self, s: Optional[OffsetSuggestion], message: str = "") -> None:
        self.suggestion = s
        self.apply_button.setEnabled(s is not None)
        if s is None:
            self.label.setText(message or "No offset suggestion.")
            for curve in (self.left_curve, self.right_curve, self.corr_curve):
                curve.setData([], [])
            return
        x_l = np.arange(s.left_signal.size)
        x_r = np.arange(s.right_signal.size) - s.offset
        self.left_curve.setData(x_l, s.left_signal, connect="finite")
        self.right_curve.setData(x_r, s.right_signal, connect="finite")
        finite = np.isfinite(s.correlation)
        self.corr_curve.setData(s.lags[finite], s.correlation[finite])
        self.peak_line.setPos(s.offset)
        verdict = "" if s.confident else "\n⚠ the peak does not stand out: check it by eye"
        drops = f"; {len(s.drops)} drop(s) corrected for" if s.drops else ""
        self.label.setText(f"Suggested offset: right = left {s.offset:+d} frames\n"
                           f"(correlation {s.peak:.2f}, next best {s.runner_up:.2f}{drops}){verdict}")


class ExportDialog(QtWidgets.QDialog):
    """Which frames to export, then the export in a worker with progress and cancel."""

    def __init__(self, pane: "SyncPane"):
        super().__init__(pane)
        self.pane = pane
        self.setWindowTitle("Export synchronised pairs")
        self.setMinimumWidth(480)
        model = pane.model
        n = pane.left.frame_count if pane.left else 1
        self.current = QtWidgets.QRadioButton(f"The current frames (left {pane.i}, right {pane.j})")
        self.every = QtWidgets.QRadioButton("Every n-th synchronised frame (needs the sync model)")
        self.listed = QtWidgets.QRadioButton("These left frames (the model picks the right ones):")
        self.current.setChecked(model is None)
        self.every.setChecked(model is not None)
        self.every.setEnabled(model is not None)
        self.listed.setEnabled(model is not None)
        self.step = QtWidgets.QSpinBox(minimum=1, maximum=max(1, n), value=min(25, max(1, n)))
        self.step.setSuffix(" frames")
        self.start = QtWidgets.QSpinBox(minimum=0, maximum=n - 1, value=0)
        self.stop = QtWidgets.QSpinBox(minimum=0, maximum=n - 1, value=n - 1)
        self.frames = QtWidgets.QLineEdit()
        self.frames.setPlaceholderText("e.g. 12, 40, 97")
        self.prefix = QtWidgets.QLineEdit("frame_")
        self.prefix.setToolTip("Pair ids are this prefix and the left frame number, e.g. frame_000012")
        form = QtWidgets.QGridLayout()
        form.addWidget(self.current, 0, 0, 1, 4)
        form.addWidget(self.every, 1, 0, 1, 4)
        form.addWidget(QtWidgets.QLabel("    every"), 2, 0)
        form.addWidget(self.step, 2, 1)
        form.addWidget(QtWidgets.QLabel("from left frame"), 3, 0)
        form.addWidget(self.start, 3, 1)
        form.addWidget(QtWidgets.QLabel("to"), 3, 2)
        form.addWidget(self.stop, 3, 3)
        form.addWidget(self.listed, 4, 0, 1, 4)
        form.addWidget(self.frames, 5, 0, 1, 4)
        form.addWidget(QtWidgets.QLabel("Pair id prefix"), 6, 0)
        form.addWidget(self.prefix, 6, 1, 1, 3)
        self.target = QtWidgets.QLabel()
        self.target.setWordWrap(True)
        self.progress = QtWidgets.QProgressBar()
        self.progress.setRange(0, 1000)
        self.status = QtWidgets.QLabel("")
        self.status.setWordWrap(True)
        self.buttons = QtWidgets.QDialogButtonBox()
        self.export_button = self.buttons.addButton("Export", QtWidgets.QDialogButtonBox.ButtonRole.AcceptRole)
        self.cancel_button = self.buttons.addButton("Cancel", QtWidgets.QDialogButtonBox.ButtonRole.RejectRole)
        self.export_button.clicked.connect(self.start_export)
        self.cancel_button.clicked.connect(self._cancel)
        layout = QtWidgets.QVBoxLayout(self)
        layout.addLayout(form)
        layout.addWidget(self.target)
        layout.addWidget(self.progress)
        layout.addWidget(self.status)
        layout.addWidget(self.buttons)
        self.slot = WorkerSlot(self)
        self.slot.busyChanged.connect(self._busy)
        self.result = None
        self._update_target()

    def _update_target(self) -> None:
        project = self.pane.project
        self.target.setText(f"Into project {project.name!r} ({project.folder}); pairs are rectified and "
                            "cropped with its calibration." if project is not None else
                            "No project is open: you will be asked for a project folder.")

    def matches(self) -> list[Match]:
        pane = self.pane
        if self.current.isChecked():  # the person's choice; the model's residual when it agrees
            m = pane.model.propose(pane.i) if pane.model is not None else None
            residual = m.residual if m is not None and m.right == pane.j else float("nan")
            return [Match(pane.i, pane.j, residual, "matched")]
        model = pane.model
        if self.every.isChecked():
            if self.stop.value() < self.start.value():
                raise InputError("the last frame to export comes before the first")
            return model.synchronised(self.step.value(), self.start.value(), self.stop.value())
        text = self.frames.text().replace(";", ",").replace(" ", ",")
        try:
            frames = sorted({int(t) for t in text.split(",") if t.strip()})
        except ValueError:
            raise InputError(f"the frames list {self.frames.text()!r} must be whole numbers separated by commas")
        if not frames:
            raise InputError("list the left frames to export, e.g. 12, 40, 97")
        for f in frames:
            if not 0 <= f < model.left_count:
                raise InputError(f"left frame {f} is outside 0..{model.left_count - 1}")
        return [model.propose(f) for f in frames]

    def start_export(self) -> None:
        if self.slot.busy:
            return
        try:
            matches = self.matches()
            project = self.pane.export_project(self)
        except CatenaryError as exc:
            show_error(self, "Cannot export", exc)
            return
        if project is None:
            return
        if not matches:
            show_error(self, "Nothing to export", "No synchronised frame in that range.")
            return
        worker = Worker(export_pairs, project, self.pane.left, self.pane.right, matches,
                        prefix=self.prefix.text() or "frame_", label="export")
        worker.progressed.connect(self._progress)
        worker.failed.connect(lambda message: (show_error(self, "The export failed", message),
                                               self.status.setText("The export failed.")))
        worker.succeeded.connect(self._done)
        self.status.setText(f"Exporting {len(matches)} pair(s)…")
        self.slot.start(worker)

    def _busy(self, busy: bool) -> None:
        self.export_button.setEnabled(not busy)
        self.cancel_button.setText("Cancel export" if busy else "Close")

    def _progress(self, fraction: float, message: str) -> None:
        self.progress.setValue(int(fraction * 1000))
        self.status.setText(message)

    def _done(self, result) -> None:
        self.result = result
        self.pane.exported(result)
        skipped = f"; skipped {len(result.skipped)}" if result.skipped else ""
        reasons = sorted({why for _, why in result.skipped})[:3]
        why = (": " + "; ".join(reasons)) if reasons else ""
        state = "Cancelled after" if result.cancelled else "Added"
        self.status.setText(f"{state} {len(result.added)} pair(s) to {result.project.name!r}{skipped}{why}.")
        if not result.cancelled:
            self.progress.setValue(1000)

    def _cancel(self) -> None:
        if self.slot.busy:
            self.slot.cancel()
            self.status.setText("Cancelling… (the pairs written so far are kept)")
        else:
            self.reject()

    def closeEvent(self, event) -> None:
        if self.slot.busy:
            self.slot.cancel()
            self.slot.wait()
        super().closeEvent(event)


class OpenFootageDialog(QtWidgets.QDialog):
    """Pick the left and right streams: video files or image-sequence folders."""

    def __init__(self, parent: QtWidgets.QWidget | None, start: Optional[Path] = None):
        super().__init__(parent)
        self.setWindowTitle("Open footage")
        self.setMinimumWidth(560)
        self.fields: dict[str, QtWidgets.QLineEdit] = {}
        grid = QtWidgets.QGridLayout(self)
        grid.addWidget(QtWidgets.QLabel("A video file (any container OpenCV reads) or a folder of images per stream."),
                       0, 0, 1, 4)
        for row, view in enumerate(("left", "right"), start=1):
            field = QtWidgets.QLineEdit()
            grid.addWidget(QtWidgets.QLabel(view.capitalize()), row, 0)
            grid.addWidget(field, row, 1)
            file_button = QtWidgets.QPushButton("File…")
            folder_button = QtWidgets.QPushButton("Folder…")
            file_button.clicked.connect(lambda _=False, v=view: self._pick(v, folder=False))
            folder_button.clicked.connect(lambda _=False, v=view: self._pick(v, folder=True))
            grid.addWidget(file_button, row, 2)
            grid.addWidget(folder_button, row, 3)
            self.fields[view] = field
        self.start = start
        buttons = QtWidgets.QDialogButtonBox(QtWidgets.QDialogButtonBox.StandardButton.Open
                                             | QtWidgets.QDialogButtonBox.StandardButton.Cancel)
        buttons.accepted.connect(self.accept)
        buttons.rejected.connect(self.reject)
        grid.addWidget(buttons, 3, 0, 1, 4)

    def _pick(self, view: str, folder: bool) -> None:
        start = str(self.start or Path.home())
        if folder:
            path = QtWidgets.QFileDialog.getExistingDirectory(self, f"{view} image folder", start)
        else:
            path, _ = QtWidgets.QFileDialog.getOpenFileName(
                self, f"{view} video", start, "Videos (*.avi *.mp4 *.mov *.mkv *.webm *.m4v *.mpg *.mts);;All files (*)")
        if path:
            self.fields[view].setText(path)
            self.start = Path(path).parent

    def paths(self) -> tuple[Path, Path]:
        return Path(self.fields["left"].text().strip()), Path(self.fields["right"].text().strip())


# ----------------------------------------------------------------------------------- the pane
class SyncPane(QtWidgets.QWidget):
    """Footage synchronisation: views, stepping, anchors, model, offset suggestion, export.

    ``source`` is the main window's project document (its ``project`` is used and
    followed), an :class:`annotations.project.Project`, a project folder, or None;
    ``left``/``right`` open footage directly and ``calibration`` (a
    :class:`StereoCalibration` or a calibration file) is used when there is no project.
    """

    message = QtCore.Signal(str)
    framesChanged = QtCore.Signal(int, int)
    modelChanged = QtCore.Signal()
    footageOpened = QtCore.Signal()
    pairsExported = QtCore.Signal(object)

    SAVE_DELAY_MS = 600
    DISPLAY_CACHE_BYTES = 128 * 1024 * 1024
    PREFETCH_DELAY_MS = 200
    PREFETCH_FRAMES = 12  # decoded behind the current frames while idle, so stepping back is a cache hit
    PREFETCH_AHEAD = 4  # and ahead, so stepping on at a person's pace is one too

    def __init__(self, source: Any = None, left: str | Path | None = None, right: str | Path | None = None,
                 calibration: StereoCalibration | str | Path | None = None,
                 parent: QtWidgets.QWidget | None = None):
        super().__init__(parent)
        self.document = source if hasattr(source, "projectOpened") else None
        self.project = None
        self._own_calibration = calibration
        self.calibration: Optional[StereoCalibration] = None
        self.display: Optional[DisplayRectifier] = None
        self.left: Optional[FootageStream] = None
        self.right: Optional[FootageStream] = None
        self.state: Optional[SyncState] = None
        self.model: Optional[SyncModel] = None
        self.model_error = ""
        self.suggestion: Optional[OffsetSuggestion] = None
        self.i = self.j = 0
        self.points: dict[str, Optional[tuple[float, float]]] = {"left": None, "right": None}
        self.sync_path: Optional[Path] = None
        self._pending_open: Optional[tuple[Path, Path]] = None
        self._display_cache: OrderedDict[tuple, np.ndarray] = OrderedDict()
        self._display_bytes = 0
        self.open_slot = WorkerSlot(self)
        self.open_slot.busyChanged.connect(self._opening)
        self.offset_slot = WorkerSlot(self)
        self._save_timer = QtCore.QTimer(self)
        self._save_timer.setSingleShot(True)
        self._save_timer.setInterval(self.SAVE_DELAY_MS)
        self._save_timer.timeout.connect(self.save_state)
        self._plot_timer = QtCore.QTimer(self)
        self._plot_timer.setSingleShot(True)
        self._plot_timer.setInterval(150)
        self._plot_timer.timeout.connect(lambda: self.model_panel.set_current(self.i))
        self._prefetch_timer = QtCore.QTimer(self)
        self._prefetch_timer.setSingleShot(True)
        self._prefetch_timer.setInterval(self.PREFETCH_DELAY_MS)
        self._prefetch_timer.timeout.connect(self._prefetch)
        self._prefetch_cancel: Optional[CancelToken] = None
        self._prefetch_thread: Optional[threading.Thread] = None
        self._build()
        self._build_actions()
        self._set_enabled(False)
        if self.document is not None:
            self.document.projectOpened.connect(self._document_project_opened)
            if getattr(self.document, "project", None) is not None:
                self._document_project_opened()
        elif source is not None:
            from annotations.project import Project, open_project

            self.set_project(source if isinstance(source, Project) else open_project(source))
        if self.project is None:
            self._load_own_calibration()
        if left is not None and right is not None:
            self.open_footage(Path(left), Path(right))

    # ------------------------------------------------------------------ building
    def _build(self) -> None:
        self.view = StreamViews()
        self.view.clicked.connect(self._clicked)
        self.view.scaleChanged.connect(self.refresh)

        bar = QtWidgets.QHBoxLayout()
        self.open_button = QtWidgets.QPushButton("Open footage…")
        self.open_button.setToolTip("Two video files or two image folders (left and right)")
        self.open_button.clicked.connect(self.open_footage_dialog)
        self.mode_combo = QtWidgets.QComboBox()
        self.mode_combo.addItems(["Raw", "Rectified"])
        self.mode_combo.setToolTip("Raw frames, or undistorted and rectified with the calibration (V)")
        self.mode_combo.currentIndexChanged.connect(self._mode_changed)
        self.layout_combo = QtWidgets.QComboBox()
        self.layout_combo.addItems([name.capitalize() for name in LAYOUTS])
        self.layout_combo.setToolTip("Side by side, or both views overlaid (B). In an overlay, click sets the "
                                     "left point and Shift+click the right one.")
        self.layout_combo.currentIndexChanged.connect(self._layout_changed)
        self.blend_slider = QtWidgets.QSlider(QtCore.Qt.Orientation.Horizontal)
        self.blend_slider.setRange(0, 100)
        self.blend_slider.setValue(50)
        self.blend_slider.setMaximumWidth(120)
        self.blend_slider.setToolTip("Blend: share of the right view")
        self.blend_slider.valueChanged.connect(self.refresh)
        self.guides_check = QtWidgets.QCheckBox("Row guides")
        self.guides_check.setChecked(True)
        self.guides_check.setToolTip(f"Horizontal lines every {GUIDE_SPACING} px: matching features of a "
                                     "rectified, synchronised pair lie on the same row (R)")
        self.guides_check.toggled.connect(self.view.set_guides_visible)
        self.lock_check = QtWidgets.QCheckBox("Lock offset")
        self.lock_check.setToolTip("Step both streams together, keeping right − left (K)")
        self.lock_check.toggled.connect(self._lock_toggled)
        self.follow_check = QtWidgets.QCheckBox("Follow model")
        self.follow_check.setToolTip("Stepping the left stream moves the right one to the model's match (Shift+P)")
        self.follow_check.toggled.connect(self._follow_toggled)
        self.keys_button = QtWidgets.QToolButton(text="Keys")
        self.keys_button.setToolTip("\n".join(f"{k}: {what}" for k, what in KEYS))
        self.keys_button.clicked.connect(self.show_keys)
        for w in (self.open_button, QtWidgets.QLabel("Display"), self.mode_combo, self.layout_combo,
                  self.blend_slider, self.guides_check, self.lock_check, self.follow_check):
            bar.addWidget(w)
        bar.addStretch(1)
        self.export_button = QtWidgets.QPushButton("Export pairs… (Ctrl+E)")
        self.export_button.clicked.connect(self.export_dialog)
        bar.addWidget(self.export_button)
        bar.addWidget(self.keys_button)

        steps = QtWidgets.QHBoxLayout()
        self._step_buttons: list[QtWidgets.QToolButton] = []
        self.spins: dict[str, QtWidgets.QSpinBox] = {}
        self.time_labels: dict[str, QtWidgets.QLabel] = {}
        for view, keys in (("left", ("A", "D")), ("right", ("J", "L"))):
            box = QtWidgets.QGroupBox(f"{view.capitalize()} stream")
            row = QtWidgets.QHBoxLayout(box)
            row.setContentsMargins(6, 2, 6, 2)
            for n in (-10, -1):
                row.addWidget(self._step_button(view, n, f"Shift+{keys[0]}" if n == -10 else keys[0]))
            spin = QtWidgets.QSpinBox(minimum=0, maximum=0)
            spin.setKeyboardTracking(False)
            spin.setToolTip(f"{view} frame: type a number and Enter to jump (G{'' if view == 'left' else ' with Shift'})")
            spin.valueChanged.connect(lambda value, v=view: self.jump(v, value))
            spin.setMinimumWidth(70)
            spin.setMaximumWidth(90)
            row.addWidget(spin)
            for n in (1, 10):
                row.addWidget(self._step_button(view, n, f"Shift+{keys[1]}" if n == 10 else keys[1]))
            label = QtWidgets.QLabel("")
            label.setMinimumWidth(150)
            row.addWidget(label)
            self.spins[view], self.time_labels[view] = spin, label
            steps.addWidget(box, 1)
            if view == "left":
                both = QtWidgets.QGroupBox("Both")
                brow = QtWidgets.QHBoxLayout(both)
                brow.setContentsMargins(6, 2, 6, 2)
                brow.addWidget(self._step_button("both", -1, "←"))
                brow.addWidget(self._step_button("both", 1, "→"))
                steps.addWidget(both)
        anchor_box = QtWidgets.QGroupBox("Sync")
        arow = QtWidgets.QHBoxLayout(anchor_box)
        arow.setContentsMargins(6, 2, 6, 2)
        self.mark_button = QtWidgets.QPushButton("Mark anchor (M)")
        self.mark_button.setToolTip("The current left and right frames show the same moment")
        self.mark_button.clicked.connect(self.mark_anchor)
        self.match_button = QtWidgets.QPushButton("Go to match (P)")
        self.match_button.setToolTip("Move the right stream to the model's match of the left frame")
        self.match_button.clicked.connect(self.go_to_match)
        arow.addWidget(self.mark_button)
        arow.addWidget(self.match_button)
        steps.addWidget(anchor_box)

        self.info = QtWidgets.QLabel("Open two streams to start (video files or image folders).")
        self.info.setWordWrap(True)
        self.measure = QtWidgets.QLabel("Click a feature in the left view and the same feature in the right "
                                        "view to measure the row difference, disparity and depth.")
        self.measure.setWordWrap(True)
        self.measure.setStyleSheet("color: #555")
        self.open_progress = QtWidgets.QProgressBar()
        self.open_progress.setRange(0, 1000)
        self.open_progress.setMaximumWidth(260)
        self.open_cancel = QtWidgets.QPushButton("Cancel")
        self.open_cancel.clicked.connect(self.open_slot.cancel)
        self.open_progress.hide()
        self.open_cancel.hide()
        status = QtWidgets.QHBoxLayout()
        texts = QtWidgets.QVBoxLayout()
        texts.addWidget(self.info)
        texts.addWidget(self.measure)
        status.addLayout(texts, 1)
        status.addWidget(self.open_progress)
        status.addWidget(self.open_cancel)

        self.model_panel = ModelPanel()
        self.model_panel.goTo.connect(lambda i, j: self.set_frames(i, j, follow=False))
        self.model_panel.deleteAnchor.connect(self.delete_anchor)
        self.offset_panel = OffsetPanel()
        self.offset_panel.apply.connect(self.apply_offset)
        self.offset_panel.compute.connect(self.suggest)
        self.tabs = QtWidgets.QTabWidget()
        self.tabs.addTab(self.model_panel, "Sync model")
        self.tabs.addTab(self.offset_panel, "Suggested offset")

        top = QtWidgets.QWidget()
        top_layout = QtWidgets.QVBoxLayout(top)
        top_layout.setContentsMargins(0, 0, 0, 0)
        top_layout.addWidget(self.view, 1)
        top_layout.addLayout(steps)
        top_layout.addLayout(status)
        self.splitter = QtWidgets.QSplitter(QtCore.Qt.Orientation.Vertical)
        self.splitter.addWidget(top)
        self.splitter.addWidget(self.tabs)
        self.splitter.setStretchFactor(0, 3)
        self.splitter.setStretchFactor(1, 1)
        self.splitter.setSizes([640, 230])
        layout = QtWidgets.QVBoxLayout(self)
        layout.setContentsMargins(4, 4, 4, 4)
        layout.addLayout(bar)
        layout.addWidget(self.splitter, 1)
        self._layout_changed()

    def _step_button(self, view: str, n: int, key: str) -> QtWidgets.QToolButton:
        button = QtWidgets.QToolButton(text=f"{n:+d}")
        self._step_buttons.append(button)
        button.setToolTip(f"{view} {n:+d} frame{'s' if abs(n) > 1 else ''} ({key})")
        button.setAutoRepeat(True)
        button.clicked.connect(lambda _=False: self.step(view, n))
        return button

    def _build_actions(self) -> None:
        self.actions: dict[str, QtGui.QAction] = {}

        def action(name: str, keys, slot) -> None:
            act = QtGui.QAction(name, self)
            act.setShortcuts([QtGui.QKeySequence(k) for k in (keys if isinstance(keys, (list, tuple)) else [keys])])
            act.setShortcutContext(QtCore.Qt.ShortcutContext.WidgetWithChildrenShortcut)
            act.setAutoRepeat(True)
            act.triggered.connect(slot)
            self.addAction(act)
            self.actions[name] = act

        for view, (back, forward) in (("left", ("A", "D")), ("right", ("J", "L"))):
            action(f"{view} -1", back, lambda _=False, v=view: self.step(v, -1))
            action(f"{view} +1", forward, lambda _=False, v=view: self.step(v, 1))
            action(f"{view} -10", f"Shift+{back}", lambda _=False, v=view: self.step(v, -10))
            action(f"{view} +10", f"Shift+{forward}", lambda _=False, v=view: self.step(v, 10))
        action("both -1", "Left", lambda: self.step("both", -1))
        action("both +1", "Right", lambda: self.step("both", 1))
        action("both -10", "Shift+Left", lambda: self.step("both", -10))
        action("both +10", "Shift+Right", lambda: self.step("both", 10))
        action("jump left", "G", lambda: self._focus_spin("left"))
        action("jump right", "Shift+G", lambda: self._focus_spin("right"))
        action("lock", "K", self.lock_check.toggle)
        action("follow", "Shift+P", self.follow_check.toggle)
        action("match", "P", self.go_to_match)
        action("mark anchor", "M", self.mark_anchor)
        action("delete anchor", [QtGui.QKeySequence.StandardKey.Delete, "Backspace"], self._delete_selected)
        action("suggest offset", "O", self.suggest)
        action("raw/rectified", "V", self.toggle_rectified)
        action("layout", "B", lambda: self.layout_combo.setCurrentIndex(
            (self.layout_combo.currentIndex() + 1) % len(LAYOUTS)))
        action("guides", "R", self.guides_check.toggle)
        action("clear points", "Escape", self.clear_points)
        action("export", "Ctrl+E", self.export_dialog)
        for act in self.actions.values():
            if act.text().startswith(("left", "right", "both")):
                continue
            act.setAutoRepeat(False)

    def _set_enabled(self, enabled: bool) -> None:
        for w in (self.mode_combo, self.layout_combo, self.blend_slider, self.lock_check, self.follow_check,
                  self.mark_button, self.match_button, self.export_button, *self.spins.values()):
            w.setEnabled(enabled)
        for button in self._step_buttons:
            button.setEnabled(enabled)
        if enabled:
            self._update_mode_choice()
            self.match_button.setEnabled(self.model is not None)
            self.follow_check.setEnabled(self.model is not None)

    def _update_mode_choice(self) -> None:
        usable = self._rectification_usable()
        item = self.mode_combo.model().item(1)
        item.setEnabled(usable is None)
        self.mode_combo.setItemData(1, usable or "Undistort and rectify with the calibration",
                                    QtCore.Qt.ItemDataRole.ToolTipRole)
        if usable is not None and self.mode_combo.currentIndex() == 1:
            self.mode_combo.setCurrentIndex(0)

    def _rectification_usable(self) -> Optional[str]:
        """None when rectified display is possible, else why not."""
        if self.calibration is None:
            return "No calibration: open a project with one, or start with --calib"
        if self.left is not None:
            size = self.calibration.image_size
            for stream in (self.left, self.right):
                if tuple(stream.index.frame_size) != tuple(size):
                    w, h = stream.index.frame_size
                    return f"The footage is {w}x{h} but the calibration is for {size[0]}x{size[1]} images"
        return None

    # ------------------------------------------------------------------ project and footage
    def _document_project_opened(self) -> None:
        project = getattr(self.document, "project", None)
        if project is not None and self.project is not None and project.folder == self.project.folder \
                and self.left is not None:
            self.project = project
            return
        self.set_project(project)

    def set_project(self, project) -> None:
        """Use ``project``: its calibration, its footage (from the project file or footage/sync.json)."""
        self.close_footage()
        self.project = project
        self.calibration, self.display = None, None
        if project is None:
            self._load_own_calibration()
            return
        self.sync_path = project.folder / SYNC_FILE
        if project.calibration_path is not None:
            try:
                self._set_calibration(project.calibration())
            except CatenaryError as exc:
                self.message.emit(f"Sync: the project's calibration cannot be read ({exc}); raw display only")
        state = self._read_state()
        footage = project.footage or {}
        left = footage.get("left") or (state.left if state else None)
        right = footage.get("right") or (state.right if state else None)
        if left and right:
            paths = (resolve_footage(left, project.folder), resolve_footage(right, project.folder))
            if self.document is not None and not self.isVisible():
                self._pending_open = paths  # index when the pane is first shown
            else:
                self.open_footage(*paths)
        else:
            self.info.setText(f"Project {project.name!r} has no footage yet: open two streams to sync "
                              "(video files or image folders).")

    def _read_state(self) -> Optional[SyncState]:
        if self.sync_path is None or not self.sync_path.is_file():
            return None
        try:
            return load_sync(self.sync_path)
        except CatenaryError as exc:
            show_error(self, "The sync file cannot be read", exc)
            return None

    def _load_own_calibration(self) -> None:
        calibration = self._own_calibration
        if calibration is None:
            return
        if not isinstance(calibration, StereoCalibration):
            from pipeline.calibration import load_calibration

            try:
                calibration = load_calibration(calibration)
            except CatenaryError as exc:
                show_error(self, "The calibration cannot be read", exc)
                return
        self._set_calibration(calibration)

    def _set_calibration(self, calibration: StereoCalibration) -> None:
        self.calibration = calibration
        self.display = DisplayRectifier(calibration)
        self._clear_display_cache()

    def showEvent(self, event) -> None:
        super().showEvent(event)
        if self._pending_open is not None:
            paths, self._pending_open = self._pending_open, None
            QtCore.QTimer.singleShot(0, lambda: self.open_footage(*paths))

    def open_footage_dialog(self) -> None:
        start = self.project.folder if self.project is not None else None
        dialog = OpenFootageDialog(self, start)
        if dialog.exec() == QtWidgets.QDialog.DialogCode.Accepted:
            left, right = dialog.paths()
            if not str(left) or not str(right) or str(left) == "." or str(right) == ".":
                show_error(self, "Open footage", "Choose both a left and a right stream.")
                return
            self.open_footage(left, right)

    def open_footage(self, left: Path, right: Path, allow_truncated: bool = False) -> Optional[Worker]:
        """Index both streams in a worker (progress bar, cancel); the views fill when done."""
        running = self.open_slot.worker
        if self.open_slot.busy and (running.result is not None or running.error is not None):
            self.open_slot.wait(5000)  # it has delivered its result and is finishing
        if self.open_slot.busy:
            return None
        cache = index_cache_dir(self.project.folder if self.project is not None else None)
        worker = Worker(open_pair, Path(left), Path(right), cache, allow_truncated, label="index")
        worker.progressed.connect(lambda f, msg: (self.open_progress.setValue(int(f * 1000)),
                                                  self.info.setText(msg)))
        worker.succeeded.connect(lambda result: self._opened(result, left, right))
        worker.failed.connect(self._open_failed)
        worker.cancelled.connect(lambda: self.info.setText("Opening the footage was cancelled."))
        self.close_footage()
        self.info.setText(f"Indexing {Path(left).name} and {Path(right).name}…")
        return self.open_slot.start(worker)

    def _opening(self, busy: bool) -> None:
        self.open_progress.setVisible(busy)
        self.open_cancel.setVisible(busy)
        self.open_button.setEnabled(not busy)

    def _open_failed(self, message: str) -> None:
        self.info.setText("The footage could not be opened.")
        show_error(self, "The footage cannot be opened", message)

    def _opened(self, result: OpenedFootage, left: Path, right: Path) -> None:
        if result.truncated:
            self.info.setText("The footage is truncated.")
            answer = QtWidgets.QMessageBox.question(
                self, "Truncated footage", f"{result.truncated}\n\nOpen the frames that decode anyway?")
            if answer == QtWidgets.QMessageBox.StandardButton.Yes:
                QtCore.QTimer.singleShot(0, lambda: self.open_footage(left, right, allow_truncated=True))
            return
        self._footage_opened(result.left, result.right, result.suggestion)

    def _footage_opened(self, left: FootageStream, right: FootageStream,
                        suggestion: Optional[OffsetSuggestion]) -> None:
        self.left, self.right = left, right
        self._clear_display_cache()
        folder = self.project.folder if self.project is not None else None
        state = self._read_state() if self.sync_path is not None else None
        refs = (footage_reference(left.path, folder), footage_reference(right.path, folder))
        if state is not None and (resolve_footage(state.left, folder).resolve(), resolve_footage(state.right, folder).resolve()) \
                == (left.path.resolve(), right.path.resolve()):
            self.state = dataclasses.replace(state, left=refs[0], right=refs[1])
        else:
            self.state = SyncState(refs[0], refs[1])
        for view, stream in (("left", left), ("right", right)):
            spin = self.spins[view]
            spin.blockSignals(True)
            spin.setMaximum(stream.frame_count - 1)
            spin.blockSignals(False)
        self.suggestion = suggestion
        self.offset_panel.show_suggestion(suggestion, "The streams share too little motion to suggest an offset.")
        self.model_panel.plot.setXRange(0, max(1, left.frame_count - 1), padding=0.01)
        self._set_enabled(True)
        self._refit()
        i = min(self.state.left_frame, left.frame_count - 1)
        j = min(self.state.right_frame, right.frame_count - 1)
        self.set_frames(i, j, follow=False, save=False)
        self.view.fit()
        self.footageOpened.emit()
        self.message.emit(f"Sync: {left.path.name} ({left.frame_count} frames) and "
                          f"{right.path.name} ({right.frame_count} frames) indexed")

    def close_footage(self) -> None:
        self._stop_prefetch(wait=True)
        if self._save_timer.isActive():
            self._save_timer.stop()
            self.save_state()
        for stream in (self.left, self.right):
            if stream is not None:
                stream.close()
        self.left = self.right = None
        self.state = self.model = self.suggestion = None
        self._clear_display_cache()
        self.view.clear_images()
        self.points = {"left": None, "right": None}
        self.view.set_points(self.points)
        self.model_panel.show_model((), None)
        self.offset_panel.show_suggestion(None)
        self._set_enabled(False)

    # ------------------------------------------------------------------ stepping
    def step(self, view: str, n: int) -> None:
        if self.left is None:
            return
        if view == "both" or self.lock_check.isChecked():
            self.set_frames(self.i + n, self.j + n, follow=False)
        elif view == "left":
            self.set_frames(self.i + n, None)
        else:
            self.set_frames(None, self.j + n, follow=False)

    def jump(self, view: str, value: int) -> None:
        if self.left is None:
            return
        if view == "left" and value != self.i:
            if self.lock_check.isChecked():
                self.set_frames(value, self.j + value - self.i, follow=False)
            else:
                self.set_frames(value, None)
        elif view == "right" and value != self.j:
            if self.lock_check.isChecked():
                self.set_frames(self.i + value - self.j, value, follow=False)
            else:
                self.set_frames(None, value, follow=False)

    def set_frames(self, i: Optional[int], j: Optional[int], follow: bool = True, save: bool = True) -> None:
        """Show left frame ``i`` and right frame ``j`` (None keeps one; clamped to the streams)."""
        if self.left is None:
            return
        i = self.i if i is None else int(np.clip(i, 0, self.left.frame_count - 1))
        if follow and self.follow_check.isChecked() and self.model is not None:
            j = self.model.propose(i).right
        j = self.j if j is None else int(np.clip(j, 0, self.right.frame_count - 1))
        self.i, self.j = i, j
        for view, value in (("left", i), ("right", j)):
            spin = self.spins[view]
            if spin.value() != value:
                spin.blockSignals(True)
                spin.setValue(value)
                spin.blockSignals(False)
        self.refresh()
        self._plot_timer.start()  # the plots follow the current frame, coalesced while stepping fast
        self._stop_prefetch()
        self._prefetch_timer.start()
        self.framesChanged.emit(i, j)
        if save:
            self._save_timer.start()

    def _prefetch(self) -> None:
        """Decode the frames just before the current ones in a background thread (streams are thread-safe)."""
        if self.left is None:
            return
        token = CancelToken()
        jobs = [(self.left, self.i), (self.right, self.j)]

        def work() -> None:
            for stream, centre in jobs:
                try:
                    stream.prefetch(centre, self.PREFETCH_FRAMES, self.PREFETCH_AHEAD, cancel=token)
                except CatenaryError:
                    return  # shown when the person gets there

        self._prefetch_cancel = token
        self._prefetch_thread = threading.Thread(target=work, name="sync-prefetch", daemon=True)
        self._prefetch_thread.start()

    def _stop_prefetch(self, wait: bool = False) -> None:
        self._prefetch_timer.stop()
        if self._prefetch_cancel is not None:
            self._prefetch_cancel.cancel()
        if wait and self._prefetch_thread is not None:
            self._prefetch_thread.join(5.0)

    def toggle_rectified(self) -> None:
        """V: raw <-> rectified; says why when the calibration cannot rectify this footage."""
        if self.left is None:
            return
        why = self._rectification_usable()
        if why is not None:
            self.measure.setText(f"Rectified display unavailable: {why}.")
            self.message.emit(f"Sync: rectified display unavailable: {why}")
            return
        self.mode_combo.setCurrentIndex(1 - self.mode_combo.currentIndex())

    def _focus_spin(self, view: str) -> None:
        self.spins[view].setFocus()
        self.spins[view].selectAll()

    def _lock_toggled(self, on: bool) -> None:
        if on and self.follow_check.isChecked():
            self.follow_check.setChecked(False)

    def _follow_toggled(self, on: bool) -> None:
        if on:
            if self.lock_check.isChecked():
                self.lock_check.setChecked(False)
            self.go_to_match()

    def go_to_match(self) -> None:
        if self.model is None or self.left is None:
            return
        self.set_frames(self.i, self.model.propose(self.i).right, follow=False)

    def apply_offset(self, offset: int) -> None:
        if self.left is not None:
            self.set_frames(self.i, self.i + offset, follow=False)

    # ------------------------------------------------------------------ display
    def rectified(self) -> bool:
        return self.mode_combo.currentIndex() == 1 and self.display is not None \
            and self._rectification_usable() is None

    def _display_frame(self, view: str, index: int, factor: int) -> np.ndarray:
        key = (view, index, factor, self.rectified())
        cached = self._display_cache.get(key)
        if cached is not None:
            self._display_cache.move_to_end(key)
            return cached
        stream = self.left if view == "left" else self.right
        raw = np.asarray(stream.frame(index))
        if self.rectified():
            image = self.display.rectify(view, raw, factor)
        elif factor > 1:
            h, w = raw.shape[:2]
            image = cv2.resize(raw, (max(1, math.ceil(w / factor)), max(1, math.ceil(h / factor))),
                               interpolation=cv2.INTER_AREA)
        else:
            image = raw
        self._display_cache[key] = image
        self._display_bytes += image.nbytes
        while self._display_bytes > self.DISPLAY_CACHE_BYTES and len(self._display_cache) > 2:
            _, old = self._display_cache.popitem(last=False)
            self._display_bytes -= old.nbytes
        return image

    def _clear_display_cache(self) -> None:
        self._display_cache.clear()
        self._display_bytes = 0

    def _full_size(self, view: str) -> tuple[int, int]:
        if self.rectified():
            return tuple(self.display.size)
        stream = self.left if view == "left" else self.right
        return tuple(stream.index.frame_size)

    def refresh(self) -> None:
        """Redraw the views for the current frames, mode and layout."""
        if self.left is None:
            return
        factor = self.view.display_factor()
        try:
            left = self._display_frame("left", self.i, factor)
            right = self._display_frame("right", self.j, factor)
        except CatenaryError as exc:
            show_error(self, "A frame cannot be read", exc)
            return
        layout = LAYOUTS[self.layout_combo.currentIndex()]
        sizes = {"left": self._full_size("left"), "right": self._full_size("right")}
        if layout == "side by side":
            self.view.set_images({"left": left, "right": right}, sizes)
        else:
            image = compose(layout, left, right, self.blend_slider.value() / 100.0)
            self.view.set_images({"left": image}, {"left": sizes["left"], "right": sizes["right"]})
        self._update_texts()
        self.view.set_points(self.points)

    def _mode_changed(self) -> None:
        self.points = {"left": None, "right": None}  # raw and rectified pixels differ: measure again
        self.refresh()
        self._update_measure()

    def _layout_changed(self) -> None:
        layout = LAYOUTS[self.layout_combo.currentIndex()]
        self.blend_slider.setVisible(layout == "blend")
        self.view.set_layout(layout)
        self.refresh()

    def _stream_title(self, view: str) -> str:
        stream = self.left if view == "left" else self.right
        index = self.i if view == "left" else self.j
        t = stream.index.time_of(index)
        when = f" · {t:.3f} s" if t is not None else ""
        return f"{view} · {stream.path.name} · frame {index} / {stream.frame_count - 1}{when}"

    def _update_texts(self) -> None:
        mode = "rectified" if self.rectified() else "raw"
        layout = LAYOUTS[self.layout_combo.currentIndex()]
        if layout == "side by side":
            self.view.set_titles(self._stream_title("left"), self._stream_title("right"))
        else:
            self.view.set_titles(f"{layout} of left frame {self.i} and right frame {self.j} ({mode})"
                                 + (" · left red, right cyan" if layout == "anaglyph" else ""), "")
        for view in ("left", "right"):
            stream = self.left if view == "left" else self.right
            index = self.i if view == "left" else self.j
            t = stream.index.time_of(index)
            self.time_labels[view].setText(f"of {stream.frame_count - 1}" + (f" · {t:.3f} s" if t is not None else ""))
        parts = [f"Left {self.i}, right {self.j}: offset {self.j - self.i:+d} frames"]
        if self.model is not None:
            m = self.model.propose(self.i)
            if m.status == "matched":
                agree = "✓ these frames match" if m.right == self.j else f"model says right {m.right}"
                parts.append(f"{agree} (residual {round(m.residual, 2) + 0.0:+.2f} frames)")
            elif m.status == "dropped":
                parts.append(f"the right frame of this moment was dropped (nearest right {m.right}, "
                             f"{round(m.residual, 2) + 0.0:+.2f} frames away)")
            else:
                parts.append("the right stream does not cover this moment")
        else:
            parts.append("no sync model yet (mark an anchor with M)")
        if any(a.left == self.i and a.right == self.j for a in (self.state.anchors if self.state else ())):
            parts.append("anchor")
        self.info.setText(" · ".join(parts))
        self._update_measure()

    # ------------------------------------------------------------------ clicked features
    def _clicked(self, view: str, x: float, y: float) -> None:
        self.points[view] = (x, y)
        self.view.set_points(self.points)
        self._update_measure()

    def clear_points(self) -> None:
        self.points = {"left": None, "right": None}
        self.view.set_points(self.points)
        self._update_measure()

    def measurement(self) -> Optional[dict]:
        """Row difference, disparity and depth of the clicked pair of points (rectified coordinates)."""
        pl, pr = self.points["left"], self.points["right"]
        if pl is None or pr is None:
            return None
        out: dict[str, Any] = {"rectified": False}
        if self.rectified():
            (xl, yl), (xr, yr) = pl, pr
            out["rectified"] = True
        elif self.display is not None and self._rectification_usable() is None:
            (xl, yl), (xr, yr) = self.display.to_rectified("left", *pl), self.display.to_rectified("right", *pr)
            out["rectified"] = True
        else:
            (xl, yl), (xr, yr) = pl, pr
        out["row_difference"] = yl - yr
        out["disparity"] = xl - xr
        if out["rectified"]:
            Q = self.display.Q
            X = Q @ np.array([xl, yl, xl - xr, 1.0])
            if abs(X[3]) > 1e-12:
                out["depth"] = float(X[2] / X[3])
                out["unit"] = self.calibration.unit
        return out

    def _update_measure(self) -> None:
        m = self.measurement()
        if m is None:
            which = [v for v in ("left", "right") if self.points[v] is None]
            if len(which) == 2:
                text = ("Click a feature in the left view and the same feature in the right view to measure "
                        "the row difference, disparity and depth." if self.view.layout_name == "side by side"
                        else "Click a feature for the left point and Shift+click it for the right point.")
            else:
                text = f"Now click the same feature in the {which[0]} view."
            self.measure.setText(text)
            return
        where = "rectified" if m["rectified"] else "raw (no usable calibration)"
        text = (f"Row difference {m['row_difference']:+.1f} px (rectification or sync error) · "
                f"disparity {m['disparity']:.1f} px · {where}")
        if "depth" in m:
            depth, unit = m["depth"], m["unit"]
            if unit in LENGTH_UNITS_IN_CM:
                text += f" · depth {depth * LENGTH_UNITS_IN_CM[unit] / 100.0:.2f} m"
            else:
                text += f" · depth {depth:.1f} (calibration units)"
            if m["disparity"] <= 0:
                text += " (disparity ≤ 0: the points are not a match, or the views are swapped)"
        self.measure.setText(text)

    # ------------------------------------------------------------------ anchors and model
    def mark_anchor(self) -> None:
        if self.state is None:
            return
        anchor = Anchor(self.i, self.j)
        previous = self.state
        self.state = self.state.with_anchor(anchor)
        if not self._refit(show=True):
            self.state = previous
            self._refit()
            return
        self.message.emit(f"Sync: anchor left {self.i} = right {self.j}")
        self._save_timer.start()
        self._update_texts()

    def delete_anchor(self, anchor: Anchor) -> None:
        if self.state is None:
            return
        self.state = self.state.without_anchor(anchor)
        self._refit()
        self._save_timer.start()
        self._update_texts()

    def _delete_selected(self) -> None:
        anchor = self.model_panel.selected_anchor()
        if anchor is not None:
            self.delete_anchor(anchor)

    def _refit(self, show: bool = False) -> bool:
        """Fit the model to the anchors; False (and a dialog when ``show``) if they cannot be fitted."""
        self.model, self.model_error = None, ""
        anchors = self.state.anchors if self.state else ()
        ok = True
        if anchors and self.left is not None:
            try:
                self.model = fit_sync(anchors, self.left.index, self.right.index)
            except CatenaryError as exc:
                self.model_error = str(exc)
                ok = False
                if show:
                    show_error(self, "This anchor cannot be used", exc)
        self.model_panel.show_model(anchors, self.model, self.model_error)
        self.model_panel.set_current(self.i)
        has_model = self.model is not None
        self.match_button.setEnabled(has_model)
        self.follow_check.setEnabled(has_model)
        if not has_model:
            self.follow_check.setChecked(False)
        self.modelChanged.emit()
        return ok

    def suggest(self) -> None:
        """Recompute the offset suggestion (worker) and show its plot."""
        if self.left is None or self.offset_slot.busy:
            return
        self.tabs.setCurrentWidget(self.offset_panel)

        def work(left, right, progress=None, cancel=None):
            return suggest_offset(left, right)

        worker = Worker(work, self.left.index, self.right.index, label="offset")
        worker.succeeded.connect(self._suggested)
        worker.failed.connect(lambda message: self.offset_panel.show_suggestion(None, message))
        self.offset_slot.start(worker)

    def _suggested(self, suggestion: OffsetSuggestion) -> None:
        self.suggestion = suggestion
        self.offset_panel.show_suggestion(suggestion)

    # ------------------------------------------------------------------ saving
    def save_state(self) -> None:
        if self.state is None or self.sync_path is None:
            return
        self.state = dataclasses.replace(self.state, left_frame=self.i, right_frame=self.j)
        try:
            save_sync(self.state, self.sync_path, self.model)
        except CatenaryError as exc:
            show_error(self, "The sync state was not saved", exc)

    # ------------------------------------------------------------------ export
    def export_dialog(self) -> Optional[ExportDialog]:
        if self.left is None:
            return None
        dialog = ExportDialog(self)
        dialog.setModal(True)
        dialog.show()
        return dialog

    def export_project(self, parent: QtWidgets.QWidget):
        """The project to export into: the open one, else one the person picks or creates."""
        if self.project is not None:
            if self.document is not None and getattr(self.document, "saver", None) is not None:
                return self.document.saver.project
            return self.project
        folder = QtWidgets.QFileDialog.getExistingDirectory(parent, "Project folder to export into (existing "
                                                                    "or new, empty)")
        if not folder:
            return None
        from annotations.project import PROJECT_FILE, create_project, open_project

        folder = Path(folder)
        if (folder / PROJECT_FILE).is_file():
            project = open_project(folder)
        else:
            if self.calibration is None:
                raise InputError("a new project needs a calibration: start with --calib FILE, "
                                 "or export into a project that has one")
            project = create_project(folder, folder.name, self.calibration)
        self.project = project
        self.sync_path = project.folder / SYNC_FILE
        if self.state is not None:
            refs = (footage_reference(self.left.path, project.folder), footage_reference(self.right.path, project.folder))
            self.state = dataclasses.replace(self.state, left=refs[0], right=refs[1])
            self.save_state()
        if self.calibration is None and project.calibration_path is not None:
            self._set_calibration(project.calibration())
            self._update_mode_choice()
        return project

    def exported(self, result) -> None:
        """An export finished: keep the project it produced (through the document's saver in the app)."""
        document = self.document
        if document is not None and getattr(document, "saver", None) is not None:
            added = {p.id: p for p in result.project.pairs if p.id in result.added}

            def merge(project):
                new = tuple(added[k] for k in result.added if k not in project.pair_ids)
                if not new:
                    return project
                project = dataclasses.replace(project, pairs=project.pairs + new)
                project.save()
                return project

            document.saver.update_project(merge)
            document.saver.flush()
            self.project = document.saver.project
            document.pairs_added(self.project, result.added)
        else:
            self.project = result.project
        self.pairsExported.emit(result)
        self.message.emit(f"Sync: {len(result.added)} pair(s) exported")

    # ------------------------------------------------------------------ misc
    def show_keys(self) -> None:
        text = "<table>" + "".join(f"<tr><td><b>{k}</b>&nbsp;&nbsp;</td><td>{what}</td></tr>" for k, what in KEYS)
        QtWidgets.QMessageBox.information(self, "Sync pane keys", text + "</table>")

    def shutdown(self) -> None:
        """Stop workers and save the sync state (the main window calls this on close)."""
        self._stop_prefetch(wait=True)
        for slot in (self.open_slot, self.offset_slot):
            slot.cancel()
            slot.wait()
        if self._save_timer.isActive():
            self._save_timer.stop()
        self.save_state()

    def closeEvent(self, event) -> None:
        self.shutdown()
        super().closeEvent(event)


# ----------------------------------------------------------------------------------- standalone
def main(argv: Optional[list[str]] = None) -> int:
    parser = argparse.ArgumentParser(prog="python -m gui.sync_pane",
                                     description="The Catenary sync pane on its own: step two streams, mark "
                                                 "anchors, export synchronised pairs.")
    parser.add_argument("left", nargs="?", help="left video file or image folder")
    parser.add_argument("right", nargs="?", help="right video file or image folder")
    parser.add_argument("--calib", help="calibration file (catenary calibrate's) for rectified display")
    parser.add_argument("--project", help="project folder: its calibration, footage and footage/sync.json")
    parser.add_argument("--frames", nargs=2, type=int, metavar=("LEFT", "RIGHT"), help="start at these frames")
    parser.add_argument("--rectified", action="store_true", help="start with the rectified display")
    parser.add_argument("--layout", choices=LAYOUTS, default="side by side")
    parser.add_argument("--tab", choices=("model", "offset"), default="model")
    parser.add_argument("--click", nargs=4, type=float, metavar=("XL", "YL", "XR", "YR"),
                        help="clicked points (for screenshots)")
    parser.add_argument("--anchors", nargs="*", default=[], metavar="LEFT:RIGHT", help="anchors to mark")
    parser.add_argument("--screenshot", help="save a PNG of the window once the footage is shown, then quit")
    parser.add_argument("--size", nargs=2, type=int, default=(1500, 950), metavar=("W", "H"))
    args = parser.parse_args(argv)
    if (args.left is None) != (args.right is None):
        parser.error("give both LEFT and RIGHT, or neither")
    app = QtWidgets.QApplication.instance() or QtWidgets.QApplication(sys.argv[:1])
    window = QtWidgets.QMainWindow()
    window.setWindowTitle("Catenary · sync")
    try:
        pane = SyncPane(args.project, args.left, args.right, calibration=args.calib)
    except CatenaryError as exc:
        print(f"sync: error: {plain_message(exc)}", file=sys.stderr)
        return 2
    window.setCentralWidget(pane)
    status = window.statusBar()
    pane.message.connect(lambda text: status.showMessage(text, 6000))
    fit = QtGui.QAction("Fit", window)
    fit.setShortcut(QtGui.QKeySequence("F"))
    fit.triggered.connect(pane.view.fit)
    window.addAction(fit)
    window.resize(*args.size)
    window.show()

    def ready() -> None:
        if args.rectified:
            pane.mode_combo.setCurrentIndex(1)
        pane.layout_combo.setCurrentIndex(LAYOUTS.index(args.layout))
        for text in args.anchors:
            left, right = (int(v) for v in text.split(":"))
            pane.set_frames(left, right, follow=False)
            pane.mark_anchor()
        if args.frames:
            pane.set_frames(*args.frames, follow=False)
        if args.click:
            pane.points = {"left": (args.click[0], args.click[1]), "right": (args.click[2], args.click[3])}
            pane.refresh()
        pane.tabs.setCurrentIndex(0 if args.tab == "model" else 1)
        if args.screenshot:
            QtCore.QTimer.singleShot(600, lambda: (window.grab().save(args.screenshot), app.quit()))

    if pane.open_slot.busy:
        pane.footageOpened.connect(ready)
    else:
        ready()
    code = app.exec()
    pane.shutdown()
    return code


if __name__ == "__main__":
    sys.exit(main())
