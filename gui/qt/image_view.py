"""Image views of a pair: pyqtgraph ImageItems with overlays as child items.

A :class:`StereoImageView` shows the left view, the right view or both side
by side (linked zoom and pan). Each view is an :class:`ImagePanel`: a base
``ImageItem`` (row-major, explicit levels) whose child items are the
overlays, ordered by z value and faded together by the opacity slider.
Raster overlays are split into tiles (:class:`TiledRaster`) so a brush
stroke re-renders only the tiles it touched, which keeps 1080p and 4K
images smooth. Wheel zooms, dragging pans, ``F`` fits the image.
"""

from __future__ import annotations

from collections.abc import Iterable
from typing import Protocol

import numpy as np
import pyqtgraph as pg
from PySide6 import QtCore, QtGui, QtWidgets

VIEWS = ("left", "right")
MODES = ("left", "right", "both")


def pixel_to_item(x: float, y: float) -> QtCore.QPointF:
    """Pixel centre ``(x, y)`` (cv2 / numpy convention) to the image item's coordinates."""
    return QtCore.QPointF(x + 0.5, y + 0.5)


def item_to_pixel(point: QtCore.QPointF) -> tuple[float, float]:
    """Image item coordinates to pixel-centre coordinates ``(x, y)``."""
    return point.x() - 0.5, point.y() - 0.5


class TiledRaster:
    """An RGBA uint8 overlay drawn as tiles, children of ``parent``; change a region, re-render its
    tiles."""

    TILE = 256

    def __init__(self, parent: QtWidgets.QGraphicsItem, z: float, tile: int = TILE):
        self.tile = tile
        self.root = QtWidgets.QGraphicsRectItem(parent)
        self.root.setPen(QtGui.QPen(QtCore.Qt.PenStyle.NoPen))
        self.root.setZValue(z)
        self.rgba: np.ndarray | None = None
        self._tiles: dict[tuple[int, int], pg.ImageItem] = {}

    def set(self, rgba: np.ndarray) -> None:
        """Show ``rgba`` (H, W, 4) uint8; the array is kept and may be changed then
        :meth:`update_region`."""
        rgba = np.ascontiguousarray(rgba, dtype=np.uint8)
        if self.rgba is None or self.rgba.shape != rgba.shape:
            for tile in self._tiles.values():
                tile.setParentItem(None)
                if tile.scene() is not None:
                    tile.scene().removeItem(tile)
            self._tiles.clear()
        self.rgba = rgba
        self.update_region(0, 0, rgba.shape[1], rgba.shape[0])

    def update_region(self, x0: int, y0: int, x1: int, y1: int) -> int:
        """Re-render the tiles meeting columns [x0, x1) and rows [y0, y1); returns how many.

        Each tile holds one extra column and row of its neighbours' pixels, so no seam of the
        image below shows between tiles at fractional zoom.
        """
        if self.rgba is None:
            return 0
        h, w = self.rgba.shape[:2]
        t = self.tile
        x0, y0 = max(int(x0), 0), max(int(y0), 0)
        x1, y1 = min(int(np.ceil(x1)), w), min(int(np.ceil(y1)), h)
        if x1 <= x0 or y1 <= y0:
            return 0
        count = 0
        for ty in range(max(y0 - 1, 0) // t, (y1 - 1) // t + 1):
            for tx in range(max(x0 - 1, 0) // t, (x1 - 1) // t + 1):
                block = self.rgba[ty * t : (ty + 1) * t + 1, tx * t : (tx + 1) * t + 1]
                tile = self._tiles.get((ty, tx))
                if tile is None:
                    tile = pg.ImageItem(axisOrder="row-major")
                    tile.setParentItem(self.root)
                    tile.setPos(tx * t, ty * t)
                    self._tiles[(ty, tx)] = tile
                tile.setImage(block, levels=None, autoLevels=False)
                count += 1
        return count

    def set_visible(self, visible: bool) -> None:
        self.root.setVisible(visible)

    def remove(self) -> None:
        scene = self.root.scene()
        self.root.setParentItem(None)
        if scene is not None:
            scene.removeItem(self.root)
        self._tiles.clear()


class ImagePanel:
    """One view (left or right): the base image and its named overlay layers."""

    def __init__(self, name: str, viewbox: pg.ViewBox):
        self.name = name
        self.viewbox = viewbox
        self.image_item = pg.ImageItem(axisOrder="row-major")
        self.image_item.setZValue(0)
        viewbox.addItem(self.image_item)
        # Overlays hang under one root so the opacity slider fades them together.
        self.overlay_root = QtWidgets.QGraphicsRectItem(self.image_item)
        self.overlay_root.setPen(QtGui.QPen(QtCore.Qt.PenStyle.NoPen))
        self.overlay_root.setZValue(1)
        # Highlights (selection, live stroke) stay fully opaque, above every overlay.
        self.highlight_root = QtWidgets.QGraphicsRectItem(self.image_item)
        self.highlight_root.setPen(QtGui.QPen(QtCore.Qt.PenStyle.NoPen))
        self.highlight_root.setZValue(2)
        self.rasters: dict[str, TiledRaster] = {}
        self.groups: dict[str, QtWidgets.QGraphicsRectItem] = {}
        self.hidden: set[str] = (
            set()
        )  # layers the user hid (a layer list); they stay hidden when redrawn
        self.shape: tuple[int, int] | None = None

    # ------------------------------------------------------------------ base image
    def set_image(self, image: np.ndarray | None, levels: tuple[float, float] = (0, 255)) -> None:
        """Show ``image`` (RGB uint8, or one channel with the given levels); None clears it."""
        if image is None:
            self.image_item.clear()
            self.shape = None
            return
        self.shape = image.shape[:2]
        self.image_item.setImage(image, levels=levels, autoLevels=False)

    # ------------------------------------------------------------------ overlays
    def set_raster(
        self,
        name: str,
        rgba: np.ndarray,
        z: float = 0.0,
        highlight: bool = False,
        tiled: bool = True,
    ) -> TiledRaster:
        """Show an RGBA overlay called ``name`` (replacing one of that name).

        ``tiled=False`` for a picture that is only ever replaced whole: one image item, so its
        pixels are drawn once (tiles overlap by a pixel, which shows when the overlays are faded).
        """
        raster = self.rasters.get(name)
        parent = self.highlight_root if highlight else self.overlay_root
        tile = TiledRaster.TILE if tiled else max(rgba.shape[:2])
        if raster is None or raster.root.parentItem() is not parent or raster.tile != tile:
            if raster is not None:
                raster.remove()
            raster = TiledRaster(parent, z, tile)
            self.rasters[name] = raster
        raster.root.setZValue(z)
        raster.set_visible(name not in self.hidden)
        raster.set(rgba)
        return raster

    def set_items(
        self,
        name: str,
        items: Iterable[QtWidgets.QGraphicsItem],
        z: float = 0.0,
        highlight: bool = False,
    ) -> QtWidgets.QGraphicsRectItem:
        """Show vector items (curves, scatter, text) as the layer ``name`` (replacing it)."""
        self.remove(name)
        group = QtWidgets.QGraphicsRectItem(self.highlight_root if highlight else self.overlay_root)
        group.setPen(QtGui.QPen(QtCore.Qt.PenStyle.NoPen))
        group.setZValue(z)
        for item in items:
            item.setParentItem(group)
        group.setVisible(name not in self.hidden)
        self.groups[name] = group
        return group

    def set_layer_visible(self, name: str, visible: bool) -> None:
        """Show or hide the layer ``name`` (now and whenever it is drawn again)."""
        (self.hidden.discard if visible else self.hidden.add)(name)
        if name in self.rasters:
            self.rasters[name].set_visible(visible)
        if name in self.groups:
            self.groups[name].setVisible(visible)

    def remove(self, name: str) -> None:
        raster = self.rasters.pop(name, None)
        if raster is not None:
            raster.remove()
        group = self.groups.pop(name, None)
        if group is not None:
            scene = group.scene()
            group.setParentItem(None)
            if scene is not None:
                scene.removeItem(group)

    def clear_layers(self, keep: Iterable[str] = ()) -> None:
        keep = set(keep)
        for name in list(self.rasters) + list(self.groups):
            if name not in keep:
                self.remove(name)

    def set_opacity(self, opacity: float) -> None:
        self.overlay_root.setOpacity(opacity)

    # ------------------------------------------------------------------ geometry
    def fit(self) -> None:
        if self.shape is not None:
            h, w = self.shape
            self.viewbox.setRange(QtCore.QRectF(0, 0, w, h), padding=0.02)

    def centre_on(self, x: float, y: float, span: float | None = None) -> None:
        """Centre the view on pixel ``(x, y)``; ``span`` (px) sets the visible size when given."""
        centre = pixel_to_item(x, y)
        if span is None:
            rect = self.viewbox.viewRect()
            span_w, span_h = rect.width(), rect.height()
        else:
            span_w = span_h = float(span)
        self.viewbox.setRange(
            QtCore.QRectF(centre.x() - span_w / 2, centre.y() - span_h / 2, span_w, span_h),
            padding=0,
        )

    def scene_to_pixel(self, scene_pos: QtCore.QPointF) -> tuple[float, float]:
        return item_to_pixel(self.image_item.mapFromScene(scene_pos))

    def pixel_to_scene(self, x: float, y: float) -> QtCore.QPointF:
        return self.image_item.mapToScene(pixel_to_item(x, y))


class MouseHandler(Protocol):
    """What a pane plugs into the view to draw with the mouse (return True when the event is
    used)."""

    def press(self, panel: ImagePanel, x: float, y: float, event: QtGui.QMouseEvent) -> bool: ...
    def move(self, panel: ImagePanel, x: float, y: float, event: QtGui.QMouseEvent) -> bool: ...
    def release(self, panel: ImagePanel, x: float, y: float, event: QtGui.QMouseEvent) -> bool: ...


class StereoImageView(QtWidgets.QWidget):
    """Left, right or both views of a pair with shared zoom, a fit button and an overlay opacity
    slider."""

    hovered = QtCore.Signal(str, float, float)  # view name, pixel x, y (NaN when leaving the image)
    clicked = QtCore.Signal(str, float, float)  # a left click that no mouse handler used
    modeChanged = QtCore.Signal(str)

    def __init__(self, parent: QtWidgets.QWidget | None = None, modes: Iterable[str] = MODES):
        super().__init__(parent)
        self.graphics = pg.GraphicsLayoutWidget()
        self.graphics.setBackground("#202124")
        self.graphics.ci.setSpacing(4)
        self.graphics.ci.setContentsMargins(0, 0, 0, 0)
        self.panels: dict[str, ImagePanel] = {}
        for name in VIEWS:
            vb = pg.ViewBox(lockAspect=True, invertY=True, enableMenu=False)
            vb.setDefaultPadding(0.02)
            self.panels[name] = ImagePanel(name, vb)
        self.panels["right"].viewbox.setXLink(self.panels["left"].viewbox)
        self.panels["right"].viewbox.setYLink(self.panels["left"].viewbox)
        self.mouse_handler: MouseHandler | None = None
        # image -> image as shown (contrast limits, gamma: gui.qt.display_controls);
        # None shows it as it is
        self.display_transform = None
        self.images: tuple = (None, None, (0, 255))  # the raw images last given to set_images
        self._press_panel: ImagePanel | None = None
        self._press_pos: QtCore.QPointF | None = None

        self.toolbar = QtWidgets.QHBoxLayout()
        self.toolbar.setContentsMargins(4, 2, 4, 2)
        self.mode_buttons: dict[str, QtWidgets.QToolButton] = {}
        group = QtWidgets.QButtonGroup(self)
        group.setExclusive(True)
        labels = {"left": "Left", "right": "Right", "both": "Both"}
        tips = {
            "left": "Show the left view (the reference view) (1)",
            "right": "Show the right view (2)",
            "both": "Show both views side by side, zoom linked (3)",
        }
        self._modes = tuple(modes)
        for mode in self._modes:
            button = QtWidgets.QToolButton(text=labels[mode], checkable=True, toolTip=tips[mode])
            button.clicked.connect(lambda _=False, m=mode: self.set_mode(m))
            group.addButton(button)
            self.toolbar.addWidget(button)
            self.mode_buttons[mode] = button
        fit = QtWidgets.QToolButton(text="Fit", toolTip="Fit the image to the window (F)")
        fit.clicked.connect(self.fit)
        self.toolbar.addWidget(fit)
        self.toolbar.addSpacing(12)
        self.opacity_label = QtWidgets.QLabel("Overlay")
        self.opacity = QtWidgets.QSlider(
            QtCore.Qt.Orientation.Horizontal, minimum=0, maximum=100, value=70
        )
        self.opacity.setFixedWidth(110)
        self.opacity.setToolTip("Opacity of the overlays drawn over the image")
        self.opacity.valueChanged.connect(self._apply_opacity)
        self.toolbar.addWidget(self.opacity_label)
        self.toolbar.addWidget(self.opacity)
        self.info = QtWidgets.QLabel()
        self.info.setTextInteractionFlags(QtCore.Qt.TextInteractionFlag.TextSelectableByMouse)
        # long texts are clipped rather than widening the window
        self.info.setSizePolicy(
            QtWidgets.QSizePolicy.Policy.Ignored, QtWidgets.QSizePolicy.Policy.Preferred
        )
        self.info.setAlignment(
            QtCore.Qt.AlignmentFlag.AlignRight | QtCore.Qt.AlignmentFlag.AlignVCenter
        )
        self.toolbar.addWidget(self.info, 1)

        # shown instead of the images when a pair cannot be read (set_placeholder)
        self.placeholder = QtWidgets.QLabel()
        self.placeholder.setAlignment(QtCore.Qt.AlignmentFlag.AlignCenter)
        self.placeholder.setWordWrap(True)
        self.placeholder.setStyleSheet(
            "background: #202124; color: #f0b0a0; font-size: 15px; padding: 40px"
        )
        self.stack = QtWidgets.QStackedWidget()
        self.stack.addWidget(self.graphics)
        self.stack.addWidget(self.placeholder)
        self.stack.setFocusProxy(self.graphics)
        self.setFocusProxy(self.graphics)

        layout = QtWidgets.QVBoxLayout(self)
        layout.setContentsMargins(0, 0, 0, 0)
        layout.setSpacing(0)
        layout.addLayout(self.toolbar)
        layout.addWidget(self.stack, 1)

        self.graphics.viewport().installEventFilter(self)
        self.graphics.viewport().setMouseTracking(True)
        # a pane that draws sets focus_scope to itself: see focus_click()
        self.focus_scope: QtWidgets.QWidget | None = None
        self._focus_moved = False  # the focus came from outside focus_scope with the button down
        self._press_focused = False
        QtWidgets.QApplication.instance().focusChanged.connect(self._focus_changed)
        self.mode = ""
        self.set_mode(self._modes[0])
        self._apply_opacity(self.opacity.value())

    # ------------------------------------------------------------------ public API
    def viewport(self) -> QtWidgets.QWidget:
        return self.graphics.viewport()

    def panel(self, name: str = "left") -> ImagePanel:
        return self.panels[name]

    def visible_panels(self) -> list[ImagePanel]:
        return [self.panels[n] for n in VIEWS if self.mode in (n, "both")]

    def set_images(
        self,
        left: np.ndarray | None,
        right: np.ndarray | None = None,
        levels: tuple[float, float] = (0, 255),
        fit: bool = False,
    ) -> None:
        """Show the pair's images, through :attr:`display_transform` when one is set."""
        old = self.panels["left"].shape
        if left is not None:
            self.stack.setCurrentWidget(self.graphics)
        self.images = (left, right, levels)
        shown = self.display_transform or (lambda image: image)
        self.panels["left"].set_image(None if left is None else shown(left), levels)
        self.panels["right"].set_image(None if right is None else shown(right), levels)
        if fit or old != self.panels["left"].shape:
            self.fit()

    def redisplay(self) -> None:
        """Show the images again (the display transform changed)."""
        self.set_images(*self.images)

    def set_placeholder(self, text: str) -> None:
        """Show ``text`` instead of the images (a pair that cannot be read); clicks then do
        nothing."""
        for panel in self.panels.values():
            panel.clear_layers()
            panel.set_image(None)
        self.placeholder.setText(text)
        self.stack.setCurrentWidget(self.placeholder)

    @property
    def showing_placeholder(self) -> bool:
        return self.stack.currentWidget() is self.placeholder

    def set_mode(self, mode: str) -> None:
        if mode not in self._modes or mode == self.mode:
            if mode in self.mode_buttons:
                self.mode_buttons[mode].setChecked(True)
            return
        self.mode = mode
        self.mode_buttons[mode].setChecked(True)
        self.graphics.ci.clear()
        for col, panel in enumerate(self.visible_panels()):
            self.graphics.ci.addItem(panel.viewbox, row=0, col=col)
        self.modeChanged.emit(mode)
        QtCore.QTimer.singleShot(0, self.fit)

    def fit(self) -> None:
        self.panels["left"].fit() if self.mode != "right" else self.panels["right"].fit()

    def centre_on(self, x: float, y: float, view: str = "left", span: float | None = None) -> None:
        if self.mode not in (view, "both"):
            self.set_mode(view)
        self.panels[view].centre_on(x, y, span)

    def set_opacity(self, opacity: float) -> None:
        self.opacity.setValue(int(round(opacity * 100)))

    def pixel_to_widget(self, x: float, y: float, view: str = "left") -> QtCore.QPoint:
        """Where pixel ``(x, y)`` of ``view`` is on :meth:`viewport` (for tests and tools)."""
        scene = self.panels[view].pixel_to_scene(x, y)
        return self.graphics.mapFromScene(scene)

    def focus_click(self) -> bool:
        """Whether the mouse press being handled is the one that just gave the view the keyboard
        focus from outside :attr:`focus_scope` (another pane, the pair list, another window): such a
        click only focuses, it does not draw."""
        return self._press_focused

    # ------------------------------------------------------------------ internals
    def _focus_changed(self, old: QtWidgets.QWidget | None, new: QtWidgets.QWidget | None) -> None:
        scope = self.focus_scope
        if scope is None or new not in (self.graphics, self.graphics.viewport()):
            return
        if not QtWidgets.QApplication.mouseButtons() & QtCore.Qt.MouseButton.LeftButton:
            return  # focus given by the keyboard or the program, not by this click
        if old is None or not (old is scope or scope.isAncestorOf(old)):
            self._focus_moved = True  # Qt moves the focus before it delivers the press

    def _apply_opacity(self, value: int) -> None:
        for panel in self.panels.values():
            panel.set_opacity(value / 100.0)

    def _panel_at(self, scene_pos: QtCore.QPointF) -> ImagePanel | None:
        for panel in self.visible_panels():
            if panel.viewbox.sceneBoundingRect().contains(scene_pos):
                return panel
        return None

    def eventFilter(self, obj: QtCore.QObject, event: QtCore.QEvent) -> bool:
        kind = event.type()
        if kind not in (
            QtCore.QEvent.Type.MouseButtonPress,
            QtCore.QEvent.Type.MouseMove,
            QtCore.QEvent.Type.MouseButtonRelease,
            QtCore.QEvent.Type.Leave,
            QtCore.QEvent.Type.MouseButtonDblClick,
        ):
            return False
        if kind == QtCore.QEvent.Type.Leave:
            self.hovered.emit("", float("nan"), float("nan"))
            return False
        scene_pos = self.graphics.mapToScene(event.position().toPoint())
        handler = self.mouse_handler
        if kind in (QtCore.QEvent.Type.MouseButtonPress, QtCore.QEvent.Type.MouseButtonDblClick):
            self._press_focused, self._focus_moved = self._focus_moved, False
            panel = self._panel_at(scene_pos)
            if panel is None or panel.shape is None:
                return False
            x, y = panel.scene_to_pixel(scene_pos)
            self._press_pos = event.position()
            if handler is not None and handler.press(panel, x, y, event):
                self._press_panel = panel
                return True
            self._press_panel = None
            return False
        if kind == QtCore.QEvent.Type.MouseMove:
            if self._press_panel is not None and handler is not None:
                x, y = self._press_panel.scene_to_pixel(scene_pos)
                return bool(handler.move(self._press_panel, x, y, event))
            panel = self._panel_at(scene_pos)
            if panel is not None and panel.shape is not None:
                x, y = panel.scene_to_pixel(scene_pos)
                h, w = panel.shape
                if -0.5 <= x < w - 0.5 and -0.5 <= y < h - 0.5:
                    self.hovered.emit(panel.name, x, y)
                    if handler is not None and hasattr(handler, "hover"):
                        handler.hover(panel, x, y, event)
                    return False
            self.hovered.emit("", float("nan"), float("nan"))
            return False
        # release
        if self._press_panel is not None and handler is not None:
            panel, self._press_panel = self._press_panel, None
            x, y = panel.scene_to_pixel(scene_pos)
            return bool(handler.release(panel, x, y, event))
        if (
            event.button() == QtCore.Qt.MouseButton.LeftButton
            and self._press_pos is not None
            and (event.position() - self._press_pos).manhattanLength() < 4
        ):
            panel = self._panel_at(scene_pos)
            if panel is not None and panel.shape is not None:
                x, y = panel.scene_to_pixel(scene_pos)
                self.clicked.emit(panel.name, x, y)
        self._press_pos = None
        return False


class ColourBar(pg.GraphicsLayoutWidget):
    """A horizontal colour bar with ticks and a title (depth, disparity and score maps).

    pyqtgraph's :class:`~pyqtgraph.ColorBarItem` draws it (read only: no level
    handles, no colour-map menu), with the window's text colour.
    """

    BAR_HEIGHT = 14
    TICKS = 5  # labelled values, ends included
    LABEL_ROOM = 32

    def __init__(self, parent: QtWidgets.QWidget | None = None):
        super().__init__(parent)
        self.setBackground(None)
        self.setFixedHeight(62)
        self.bar = pg.ColorBarItem(
            values=(0.0, 1.0),
            width=self.BAR_HEIGHT,
            orientation="horizontal",
            interactive=False,
            colorMapMenu=False,
        )
        ink = self.palette().color(QtGui.QPalette.ColorRole.WindowText)
        for side in ("left", "right", "top", "bottom"):
            axis = self.bar.getAxis(side)
            axis.setPen(ink)
            axis.setTextPen(ink)
        # values as they are (no "(x0.001)" SI rescaling), the ends labelled too: their text may
        # reach LABEL_ROOM px beyond the bar, and the layout leaves that room
        self.bar.getAxis("bottom").enableAutoSIPrefix(False)
        self.bar.getAxis("bottom").setStyle(hideOverlappingLabels=self.LABEL_ROOM)
        self.ci.setContentsMargins(self.LABEL_ROOM, 2, self.LABEL_ROOM, 2)
        self.addItem(self.bar)
        self.setVisible(False)

    def set_scale(
        self, colours: np.ndarray | None, lo: float = 0.0, hi: float = 1.0, title: str = ""
    ) -> None:
        """``colours``: (N, 3) uint8 RGB from low to high values; None hides the bar."""
        self.setVisible(colours is not None)
        if colours is None:
            return
        colours = np.asarray(colours, np.uint8)
        self.bar.setColorMap(pg.ColorMap(np.linspace(0.0, 1.0, len(colours)), colours))
        self.bar.setLevels((float(lo), float(hi)))
        axis = self.bar.getAxis("bottom")
        values = np.linspace(float(lo), float(hi), self.TICKS)
        axis.setTicks([[(float(v), f"{v:.3g}") for v in values], []])
        axis.setLabel(title)
