"""The truth overlay of the Annotate pane, updated locally so a stroke shows within a frame.

:meth:`annotations.truth.Truth.instance_mask` re-rasterises every stroke of
every line (tens of ms on 1080p with many strokes). Here each line's mask is
kept (computed once by :meth:`LineInstance.mask`) and a new stroke is drawn
into it with :meth:`Stroke.draw`, the same rasteriser, so only the stroke's
bounding box is recomposed and re-rendered. The composition follows
``instance_mask`` (lines in order, a later line wins where they overlap);
``tests/test_gui_annotate.py`` checks the two agree pixel for pixel.
"""

from __future__ import annotations

from collections import OrderedDict

import cv2
import numpy as np
from PySide6 import QtGui

from annotations.truth import LineInstance, Stroke, Truth, tolerance_band

from .image_view import ImagePanel

Box = tuple[int, int, int, int]  # x0, y0, x1, y1 (exclusive)

TRUTH_LAYER = "truth"
BAND_LAYER = "tolerance band"
BAND_COLOUR = "#ff1fc8"
BAND_FILL_RGBA = (255, 31, 200, 80)
BAND_EDGE_RGBA = (255, 31, 200, 235)
"""Magenta, filled faintly with a strong 1 px edge: it stands out on pale sky, foliage and dark
lines alike (white at alpha 90 differed from a pale sky by ~5 levels)."""


def stroke_box(stroke: Stroke, shape: tuple[int, int]) -> Box:
    """The pixels a stroke can touch, clipped to the image."""
    pts = stroke.points_array()
    r = int(np.ceil(stroke.width / 2)) + 2
    h, w = shape
    x0, y0 = np.floor(pts.min(axis=0)).astype(int) - r
    x1, y1 = np.ceil(pts.max(axis=0)).astype(int) + r + 1
    return max(x0, 0), max(y0, 0), min(x1, w), min(y1, h)


def _rgb(colour: str) -> tuple[int, int, int]:
    c = QtGui.QColor(colour)
    return c.red(), c.green(), c.blue()


class TruthLayer:
    """Per-line masks of the shown truth and its RGBA overlay on one panel."""

    CACHED_PAIRS = 5
    """Other pairs whose line masks are kept, so going back to one does not re-rasterise its
    strokes."""

    def __init__(self, panel: ImagePanel):
        self.panel = panel
        self.truth: Truth | None = None
        self.instance: np.ndarray | None = None  # uint16, equals truth.instance_mask()
        self.masks: dict[int, tuple[LineInstance, np.ndarray]] = {}  # line id -> (line, uint8 mask)
        self._cache: OrderedDict[str, dict] = (
            OrderedDict()
        )  # pair id -> its masks, least recent first
        self.rgba: np.ndarray | None = None
        self.selected: int | None = None
        self.band_visible = False
        self._lut = np.zeros((1, 4), np.uint8)
        self._lut_changed = False

    # ------------------------------------------------------------------ whole updates
    def show(self, truth: Truth, selected: int | None = None) -> None:
        """Show ``truth``, reusing the masks of lines that did not change (kept for the last few
        pairs)."""
        if self.truth is not None and self.truth.pair_id != truth.pair_id:
            masks = self._cache.pop(truth.pair_id, {})
            self._keep(self.truth.pair_id, self.masks)
            self.masks = masks
        self.truth = truth
        self.selected = selected
        masks = {}
        for line in truth.lines:
            known = self.masks.get(line.id)
            if known is not None and known[0] == line and known[1].shape == truth.shape:
                masks[line.id] = known
            else:
                masks[line.id] = (line, line.mask(truth.shape).astype(np.uint8))
        self.masks = masks
        self.instance = np.zeros(truth.shape, np.uint16)
        self._compose((0, 0, truth.shape[1], truth.shape[0]))
        self._build_lut()
        self.rgba = np.take(self._lut, self.instance, axis=0)
        self.panel.set_raster(TRUTH_LAYER, self.rgba, z=10)
        self.update_band()

    def _keep(self, pair_id: str, masks: dict) -> None:
        self._cache[pair_id] = masks
        self._cache.move_to_end(pair_id)
        while len(self._cache) > self.CACHED_PAIRS:
            self._cache.popitem(last=False)

    def clear(self) -> None:
        """Show no truth (the pair could not be read)."""
        if self.truth is not None:
            self._keep(self.truth.pair_id, self.masks)
        self.truth, self.instance, self.rgba, self.masks, self.selected = None, None, None, {}, None
        self.panel.remove(TRUTH_LAYER)
        self.panel.remove(BAND_LAYER)

    def set_selected(self, line_id: int | None) -> None:
        if line_id != self.selected and self.truth is not None:
            self.selected = line_id
            self._build_lut()
            np.take(self._lut, self.instance, axis=0, out=self.rgba)
            self.panel.rasters[TRUTH_LAYER].update_region(
                0, 0, self.rgba.shape[1], self.rgba.shape[0]
            )

    def set_band_visible(self, visible: bool) -> None:
        self.band_visible = visible
        self.update_band()

    def update_band(self) -> None:
        """The 5 px tolerance band (chapter 4) of the whole truth, as annotations computes it."""
        if not self.band_visible or self.instance is None:
            self.panel.remove(BAND_LAYER)
            return
        band = tolerance_band(self.instance)
        rgba = np.zeros(band.shape + (4,), np.uint8)
        rgba[band] = BAND_FILL_RGBA
        rgba[band & (cv2.erode(band.view(np.uint8), np.ones((3, 3), np.uint8)) == 0)] = (
            BAND_EDGE_RGBA
        )
        self.panel.set_raster(BAND_LAYER, rgba, z=5, tiled=False)

    # ------------------------------------------------------------------ local updates
    def begin(self, truth: Truth, line_ids: list[int]) -> dict[int, np.ndarray]:
        """Prepare a live stroke on ``line_ids`` of ``truth`` (the shown truth, maybe plus a new
        empty line); returns each line's mask before the stroke, for :meth:`commit`."""
        self.truth = truth
        for line_id in line_ids:
            if line_id not in self.masks:
                self.masks[line_id] = (truth.line(line_id), np.zeros(truth.shape, np.uint8))
        self._build_lut()
        return {line_id: self.masks[line_id][1].copy() for line_id in line_ids}

    def draw_stroke(self, line_ids: list[int], stroke: Stroke) -> Box:
        """Draw ``stroke`` into the lines' masks and refresh its box (live feedback while
        dragging)."""
        for line_id in line_ids:
            stroke.draw(self.masks[line_id][1], 0 if stroke.kind == "erase" else 1)
        box = stroke_box(stroke, self.instance.shape)
        self.refresh(box)
        return box

    def commit(self, truth: Truth, stroke: Stroke, bases: dict[int, np.ndarray]) -> Box:
        """``truth`` is the shown truth with ``stroke`` added to the lines of ``bases``: draw it
        exactly (``Stroke.draw`` of the whole stroke on each base mask) and refresh its box."""
        self.truth = truth
        for line_id, base in bases.items():
            if line_id in truth.line_ids:
                if stroke in truth.line(line_id).strokes[-1:]:
                    stroke.draw(base, 0 if stroke.kind == "erase" else 1)
                self.masks[line_id] = (truth.line(line_id), base)
            else:
                self.masks.pop(line_id, None)
        self._build_lut()
        box = stroke_box(stroke, self.instance.shape)
        self.refresh(box)
        return box

    def lines_under(self, stroke: Stroke, bases: dict[int, np.ndarray]) -> list[int]:
        """The lines (ids, in truth order) with pixels under ``stroke`` in their ``bases`` masks."""
        x0, y0, x1, y1 = stroke_box(stroke, self.instance.shape)
        shape = np.zeros((y1 - y0, x1 - x0), np.uint8)
        Stroke(stroke.kind, tuple((x - x0, y - y0) for x, y in stroke.points), stroke.width).draw(
            shape, 1
        )
        return [
            line_id for line_id, base in bases.items() if np.any(base[y0:y1, x0:x1][shape != 0])
        ]

    def refresh(self, box: Box) -> None:
        """Recompose ``box`` and re-render its overlay tiles, unless its pixels did not change."""
        x0, y0, x1, y1 = box
        if x1 <= x0 or y1 <= y0:
            return
        before = self.instance[y0:y1, x0:x1].copy()
        self._compose(box)
        crop = self.instance[y0:y1, x0:x1]
        if np.array_equal(before, crop) and not self._lut_changed:
            return  # e.g. a committed stroke the live preview already showed exactly
        self.rgba[y0:y1, x0:x1] = np.take(self._lut, crop, axis=0)
        self.panel.rasters[TRUTH_LAYER].update_region(x0, y0, x1, y1)
        self._lut_changed = False
        if self.band_visible:
            self.update_band()

    def _compose(self, box: Box) -> None:
        x0, y0, x1, y1 = box
        crop = self.instance[y0:y1, x0:x1]
        crop[...] = 0
        for line in self.truth.lines:
            entry = self.masks.get(line.id)
            if entry is not None:
                crop[entry[1][y0:y1, x0:x1] != 0] = line.id

    def _build_lut(self) -> None:
        size = max(max(self.truth.line_ids, default=0), max(self.masks, default=0)) + 1
        lut = np.zeros((size, 4), np.uint8)
        for line in self.truth.lines:
            alpha = 255 if self.selected in (None, line.id) else 150
            lut[line.id] = (*_rgb(line.color), alpha)
        self._lut_changed = self._lut.shape != lut.shape or not np.array_equal(self._lut, lut)
        self._lut = lut

    def line_at(self, x: float, y: float, radius: int = 5) -> int | None:
        """The line under pixel ``(x, y)``, or the nearest one within ``radius`` px."""
        if self.instance is None:
            return None
        h, w = self.instance.shape
        xi, yi = int(round(x)), int(round(y))
        y0, y1, x0, x1 = (
            max(yi - radius, 0),
            min(yi + radius + 1, h),
            max(xi - radius, 0),
            min(xi + radius + 1, w),
        )
        crop = self.instance[y0:y1, x0:x1]
        ys, xs = np.nonzero(crop)
        if len(ys) == 0:
            return None
        d = (ys + y0 - yi) ** 2 + (xs + x0 - xi) ** 2
        return int(crop[ys[np.argmin(d)], xs[np.argmin(d)]])
