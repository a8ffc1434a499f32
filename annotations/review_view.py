"""What the Review pane draws and picks, without Qt: truth extents, error overlays, TABLE 6 rows.

The pane (gui/qt/review_pane.py) shows these arrays and rows; the words of each
error are :mod:`annotations.explanations`. Chapter 4: the truth is widened by
the 5 px tolerance band (:func:`annotations.truth.tolerance_band`), FPPI and
FPPEL are eq. 76 and 77, TABLE 6 the dissertation's comparison.
"""

from __future__ import annotations

from collections.abc import Mapping, Sequence
from dataclasses import dataclass

import numpy as np

from pipeline.progress import report

from .explanations import ErrorItem
from .matching import Detection
from .metrics import PairEvaluation, PairRun, StageSummary, compare_stages, evaluate_pair
from .truth import Truth, tolerance_band

PAPER_TABLE6 = {"FPPI": (152.6, 22.3, 6.8), "FPPEL": (56.9, 8.7, 6.5)}
"""TABLE 6 of the dissertation: 2D, 3D and the 2D/3D ratio."""
FP_RGB = (255, 70, 70)
FN_RGB = (70, 150, 255)
TP_RGB = (70, 220, 90)
PICK_RADIUS_PX = 6
"""How far from a listed error a click on the image still picks it."""

Box = tuple[int, int, int, int]
"""``(y0, y1, x0, x1)``: rows y0..y1-1 and columns x0..x1-1."""
Table6Row = tuple[str, float | None, float | None, float | None, float | None]
"""``(label, FPPI, FPPEL, FPPI 2D/stage, FPPEL 2D/stage)``."""


@dataclass(frozen=True)
class TruthView:
    """A pair's true line masks, their tolerance band and each line's bounding box."""

    masks: dict[int, np.ndarray]
    band: np.ndarray
    boxes: dict[int, Box]


def truth_view(truth: Truth) -> TruthView:
    """Rasterise ``truth`` once, so picking and drawing an error need no rasterising."""
    masks = truth.line_masks()
    band = np.zeros(truth.shape, bool)
    for mask in masks.values():
        band |= mask
    band = tolerance_band(band) if masks else band
    boxes = {}
    for line_id, mask in masks.items():
        rows, cols = np.flatnonzero(mask.any(axis=1)), np.flatnonzero(mask.any(axis=0))
        if len(rows):
            boxes[line_id] = (int(rows[0]), int(rows[-1]) + 1, int(cols[0]), int(cols[-1]) + 1)
    return TruthView(masks, band, boxes)


def grown(box: Box, by: int, shape: tuple[int, int]) -> Box:
    """``box`` widened by ``by`` px on every side, clipped to an image of ``shape``."""
    y0, y1, x0, x1 = box
    return max(y0 - by, 0), min(y1 + by, shape[0]), max(x0 - by, 0), min(x1 + by, shape[1])


def flat_box(pixels: np.ndarray, width: int) -> Box | None:
    """Bounding box of flat pixel indices of an image ``width`` px wide (None when empty)."""
    if not len(pixels):
        return None
    ys, xs = pixels // width, pixels % width
    return int(ys.min()), int(ys.max()) + 1, int(xs.min()), int(xs.max()) + 1


def error_overlay(
    shape: tuple[int, int],
    items: Sequence[ErrorItem],
    detections: Mapping[int, Detection],
    view: TruthView,
) -> tuple[np.ndarray, np.ndarray]:
    """RGBA overlay of ``items`` (FP red, TP green on their pixels, FN blue on the true line,
    the truth band faint white) and the pick image: k + 1 where item k lies (an FN's line
    widened by 3 px so a click near it counts)."""
    rgba = np.zeros((*shape, 4), np.uint8)
    rgba[view.band] = (255, 255, 255, 60)
    pick = np.zeros(shape, np.int32)
    flat_rgba, flat_pick = rgba.reshape(-1, 4), pick.reshape(-1)
    colours = {"TP": TP_RGB, "FP": FP_RGB}
    for k, item in enumerate(items):
        if item.kind in colours and item.ident in detections:
            pixels = detections[item.ident].pixels
            flat_rgba[pixels] = (*colours[item.kind], 200)
            flat_pick[pixels] = k + 1
        elif item.kind == "FN" and item.ident in view.boxes:
            y0, y1, x0, x1 = grown(view.boxes[item.ident], 3, shape)
            crop = view.masks[item.ident][y0:y1, x0:x1]
            rgba[y0:y1, x0:x1][crop] = (*FN_RGB, 200)
            pick[y0:y1, x0:x1][tolerance_band(crop, 3)] = k + 1
    return rgba, pick


def selection_outline(
    shape: tuple[int, int], item: ErrorItem, record: PairRun | None, view: TruthView
) -> np.ndarray:
    """RGBA: a yellow 3 px outline around the selected item's detection (FP, TP) or true line."""
    outline = np.zeros((*shape, 4), np.uint8)
    if item.kind in ("FP", "TP"):
        d = next(
            (
                d
                for r in (record.stages if record is not None else ())
                if r.stage == item.stage
                for d in r.detections
                if d.id == item.ident
            ),
            None,
        )
        mask, box = (d.mask(shape), flat_box(d.pixels, shape[1])) if d is not None else (None, None)
    else:
        mask, box = view.masks.get(item.ident), view.boxes.get(item.ident)
    if mask is not None and box is not None:
        y0, y1, x0, x1 = grown(box, 4, shape)
        crop = mask[y0:y1, x0:x1]
        outline[y0:y1, x0:x1][tolerance_band(crop, 3) & ~crop] = (255, 255, 0, 255)
    return outline


def pick_at(pick: np.ndarray, x: float, y: float, radius: int = PICK_RADIUS_PX) -> int | None:
    """Index of the item of :func:`error_overlay`'s pick image nearest (x, y) within ``radius``."""
    xi, yi = int(round(x)), int(round(y))
    top, left = max(yi - radius, 0), max(xi - radius, 0)
    crop = pick[top : yi + radius + 1, left : xi + radius + 1]
    ys, xs = np.nonzero(crop)
    if not len(ys):
        return None
    k = int(np.argmin((ys - (yi - top)) ** 2 + (xs - (xi - left)) ** 2))
    return int(crop[ys[k], xs[k]]) - 1


def table6_rows(summaries: Sequence[StageSummary]) -> list[Table6Row]:
    """TABLE 6 as rows: each stage's FPPI and FPPEL and the 2D / stage ratios, then the
    dissertation's 2D and 3D rows."""
    comparisons = {c.stage: c for c in (compare_stages(summaries) if summaries else ())}
    rows: list[Table6Row] = []
    for s in summaries:
        c = comparisons.get(s.stage)
        rows.append(
            (s.stage, s.FPPI, s.FPPEL, c.fppi_ratio if c else None, c.fppel_ratio if c else None)
        )
    paper = PAPER_TABLE6
    rows += [
        ("dissertation 2D", paper["FPPI"][0], paper["FPPEL"][0], None, None),
        (
            "dissertation 3D",
            paper["FPPI"][1],
            paper["FPPEL"][1],
            paper["FPPI"][2],
            paper["FPPEL"][2],
        ),
    ]
    return rows


def score_pairs(
    todo: Mapping[str, tuple[PairRun, Truth]], progress=None, cancel=None
) -> dict[str, PairEvaluation]:
    """Score each pair's record against its truth (chapter 4), with progress and cancel."""
    out = {}
    for k, (pair_id, (record, truth)) in enumerate(todo.items()):
        report(progress, k / max(len(todo), 1), f"scoring {pair_id}", cancel)
        out[pair_id] = evaluate_pair(record, truth)
    return out
