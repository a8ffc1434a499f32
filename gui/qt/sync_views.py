"""The Sync pane's stream views: display rectification, layouts and the two linked image views
(3.1)."""

from __future__ import annotations

import math

import cv2
import numpy as np
import pyqtgraph as pg
from PySide6 import QtCore, QtWidgets

from pipeline.calibration import StereoCalibration

LAYOUTS = ("side by side", "blend", "difference", "anaglyph")
GUIDE_SPACING = 32  # px of the image between row guides (as catenary rectify's check image)
LEFT_COLOUR = (255, 90, 60)
RIGHT_COLOUR = (40, 200, 255)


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
        """A raw pixel to the cropped rectified image's pixel (for measuring clicks on raw
        frames)."""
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
            echo = pg.InfiniteLine(
                angle=0,
                pen=pg.mkPen((255, 255, 255, 150), width=1, style=QtCore.Qt.PenStyle.DashLine),
            )
            echo.setZValue(9)
            echo.hide()
            self.boxes[view].addItem(echo)
            self.echoes[view] = echo
        self.layout_name = "side by side"
        self.single: str | None = None  # "left"/"right": show one stream only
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

    def set_points(self, points: dict[str, tuple[float, float] | None]) -> None:
        """Show the clicked points; in side by side each view also gets the other's row as a dashed
        line."""
        overlay = self.layout_name != "side by side"
        for view in ("left", "right"):
            self.markers[view].clear()
            self.echoes[view].hide()
        for view, point in points.items():
            if point is None:
                continue
            colour = LEFT_COLOUR if view == "left" else RIGHT_COLOUR
            box = "left" if overlay else view
            self.markers[box].addPoints(
                [
                    {
                        "pos": (point[0] + 0.5, point[1] + 0.5),
                        "pen": pg.mkPen(colour, width=2),
                        "brush": None,
                    }
                ]
            )
            if not overlay:
                other = "right" if view == "left" else "left"
                self.echoes[other].setPos(point[1] + 0.5)
                self.echoes[other].setPen(
                    pg.mkPen((*colour, 170), width=1, style=QtCore.Qt.PenStyle.DashLine)
                )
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
            if (
                box.isVisible()
                and box.sceneBoundingRect().contains(pos)
                and view in self.image_size
            ):
                p = box.mapSceneToView(pos)
                target = view
                if self.layout_name != "side by side":
                    shift = event.modifiers() & QtCore.Qt.KeyboardModifier.ShiftModifier
                    target = "right" if shift else "left"
                self.clicked.emit(target, p.x() - 0.5, p.y() - 0.5)
                event.accept()
                return


# ----------------------------------------------------------------------------------- panels
