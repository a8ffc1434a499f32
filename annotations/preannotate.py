"""Detections as truth (CVAT's auto-annotation): a run's lines become editable polyline strokes.

A detected line (:class:`annotations.matching.Detection`, the pixels chapter 4 scores) becomes one
``polyline`` stroke along its centre: the pixels are projected on their principal axis, cut into
short pieces along it, and each piece's mid-point across the line is a vertex (simplified to
0.5 px); the width is the pixel count over the centre's length. A detection already on the truth (at
least 90 % of its pixels in the 5 px tolerance band, chapter 4's rule for a correct detection) is
not added again (nor one on a line just added from another detection), so accepting twice,
overlapping candidates or pre-annotating an annotated pair add no duplicates.
"""

from __future__ import annotations

from collections.abc import Callable, Sequence
from dataclasses import dataclass, field

import cv2
import numpy as np

from pipeline.errors import InputError
from pipeline.progress import report

from .matching import DEFAULT_MIN_ON_TRUTH, Detection, detections_from_lines
from .truth import DEFAULT_TOLERANCE_PX, LineInstance, Stroke, Truth, tolerance_band

PIECE_PX = 6.0
"""Length along the line of the pieces whose mid-points become the stroke's vertices."""


def centre_stroke(pixels: np.ndarray, shape: tuple[int, int]) -> Stroke:
    """One polyline stroke covering a detected line's ``pixels`` (flat indices into ``shape``)."""
    pixels = np.asarray(pixels, np.int64).ravel()
    if pixels.size == 0:
        raise InputError("a detection without pixels cannot become a stroke")
    ys, xs = np.divmod(pixels, shape[1])
    pts = np.stack([xs, ys], axis=1).astype(np.float64)
    mean = pts.mean(axis=0)
    if len(pts) < 3:
        return Stroke("polyline", (tuple(mean),), float(max(1.0, np.sqrt(len(pts)))))
    _, vectors = np.linalg.eigh(np.cov((pts - mean).T))
    d = vectors[:, 1]  # the principal axis
    n = np.array([-d[1], d[0]])
    u, v = (pts - mean) @ d, (pts - mean) @ n
    lo, hi = float(u.min()), float(u.max())
    pieces = max(1, int(np.ceil((hi - lo + 1) / PIECE_PX)))
    index = np.minimum(((u - lo) / (hi - lo + 1) * pieces).astype(int), pieces - 1)
    piece_centres = []
    for k in np.unique(index):
        vk = v[index == k]
        piece_centres.append((float(u[index == k].mean()), (float(vk.min()) + float(vk.max())) / 2))
    centres = np.array(piece_centres)
    centres[0, 0], centres[-1, 0] = lo, hi
    length = float(np.hypot(*np.diff(centres, axis=0).T).sum()) if len(centres) > 1 else 1.0
    width = float(max(1.0, len(pts) / max(length, 1.0)))  # pixels per pixel of length
    # the ends pulled in by half the width: the stroke's round caps reach the line's ends
    half = min(width / 2, length / 2)
    centres[0, 0], centres[-1, 0] = lo + half, hi - half
    simple = cv2.approxPolyDP(centres.astype(np.float32).reshape(-1, 1, 2), 0.5, False).reshape(
        -1, 2
    )
    xy = mean + simple[:, :1] * d + simple[:, 1:] * n
    return Stroke("polyline", tuple((float(x), float(y)) for x, y in xy), width)


def on_truth(
    detection: Detection, band: np.ndarray, min_on_truth: float = DEFAULT_MIN_ON_TRUTH
) -> bool:
    """Chapter 4's correct detection: at least ``min_on_truth`` of its pixels on the tolerance
    ``band``."""
    n = detection.pixels.size
    return n > 0 and float(band.ravel()[detection.pixels].sum()) / n >= min_on_truth - 1e-12


def with_detections(
    truth: Truth, detections: Sequence[Detection], tolerance_px: int = DEFAULT_TOLERANCE_PX
) -> tuple[Truth, tuple[int, ...]]:
    """``truth`` plus one new line per detection not already on it (nor on a line added before it);
    returns it and the ids of the detections added."""
    band = tolerance_band(truth.instance_mask() != 0, tolerance_px)
    added = []
    for det in detections:
        if det.pixels.size == 0 or on_truth(det, band):
            continue
        if det.pixels[-1] >= truth.shape[0] * truth.shape[1]:
            w, h = truth.image_size
            raise InputError(f"detection {det.id} lies outside the {w}x{h} image")
        stroke = centre_stroke(det.pixels, truth.shape)
        truth = truth.with_line(LineInstance(truth.next_line_id(), (stroke,)))
        _add_band(band, stroke, tolerance_px)
        added.append(det.id)
    return truth, tuple(added)


def _add_band(band: np.ndarray, stroke: Stroke, radius: int) -> None:
    """OR the tolerance band of ``stroke`` into ``band``, working in the stroke's box only."""
    h, w = band.shape
    pts = stroke.points_array()
    pad = stroke.width / 2 + radius + 2
    x0, y0 = (max(int(np.floor(v)), 0) for v in pts.min(axis=0) - pad)
    x1, y1 = (
        min(int(np.ceil(pts[:, 0].max() + pad)) + 1, w),
        min(int(np.ceil(pts[:, 1].max() + pad)) + 1, h),
    )
    if x1 <= x0 or y1 <= y0:
        return
    canvas = np.zeros((y1 - y0, x1 - x0), np.uint8)
    Stroke(stroke.kind, tuple((x - x0, y - y0) for x, y in stroke.points), stroke.width).draw(
        canvas, 1
    )
    band[y0:y1, x0:x1] |= tolerance_band(canvas, radius)


def result_stages(result) -> tuple[str, ...]:
    """The line stages of a pipeline result (``stage_lines``) or of a run record (``PairRun``)."""
    if hasattr(result, "stage_lines"):
        return tuple(result.stage_lines())
    return tuple(record.stage for record in result.stages)


def result_detections(result, stage: str) -> tuple[tuple[Detection, ...], tuple[int, int]]:
    """A stage's detections and their image shape, from a ``PipelineResult`` or a ``PairRun``."""
    if hasattr(result, "stage_lines"):
        lines = result.stage_lines()
        if stage not in lines:
            raise InputError(f"the result has no stage {stage!r} (stages: {', '.join(lines)})")
        shape = tuple(result.features.labels.shape[:2])
        return detections_from_lines(lines[stage], shape), shape
    for record in result.stages:
        if record.stage == stage:
            return tuple(record.detections), tuple(result.shape)
    raise InputError(f"the run has no stage {stage!r} (stages: {', '.join(result_stages(result))})")


@dataclass(frozen=True)
class PreAnnotation:
    """What :func:`preannotate` made: the new truth of each changed pair and why others were
    skipped."""

    truths: dict[str, Truth] = field(default_factory=dict)
    added: dict[str, int] = field(default_factory=dict)  # pair id -> lines added
    skipped: dict[str, str] = field(default_factory=dict)  # pair id -> reason


def preannotate(
    run,
    stage: str,
    pair_ids: Sequence[str],
    truth_of: Callable[[str], Truth | None],
    image_size: Callable[[str], tuple[int, int]],
    include_annotated: bool = False,
    progress=None,
    cancel=None,
) -> PreAnnotation:
    """Truth from a run (:class:`annotations.run_records.RunRecord`) for ``pair_ids``.

    ``truth_of(pair_id)`` is the pair's current truth (None: none yet); a pair with lines is skipped
    unless
    ``include_annotated`` (then only detections not on its truth are added). ``image_size(pair_id)``
    (width, height) must equal the run's, else the pair is skipped (its detections would land
    elsewhere). Reports progress per pair; a cancelled ``cancel`` token stops it with Cancelled.
    """
    out = PreAnnotation()
    for k, pair_id in enumerate(pair_ids):
        report(progress, k / max(len(pair_ids), 1), f"pair {pair_id}", cancel)
        truth = truth_of(pair_id)
        if truth is not None and truth.lines and not include_annotated:
            out.skipped[pair_id] = "already annotated"
            continue
        status = run.status(pair_id)
        if status is None or status.status != "done":
            out.skipped[pair_id] = (
                "no result in this run" if status is None else "the run failed on it"
            )
            continue
        detections, shape = result_detections(run.load_pair(pair_id), stage)
        size = (shape[1], shape[0])
        w, h = truth.image_size if truth is not None else image_size(pair_id)
        if (w, h) != size:
            out.skipped[pair_id] = (
                f"the run's images are {size[0]}x{size[1]} px, the pair's {w}x{h}"
            )
            continue
        new, added = with_detections(
            truth if truth is not None else Truth(pair_id, size), detections
        )
        if not added:
            out.skipped[pair_id] = "no detection to add"
            continue
        out.truths[pair_id] = new
        out.added[pair_id] = len(added)
    report(progress, 1.0, "done")
    return out
