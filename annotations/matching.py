"""Matching detected energy lines to the truth, as chapter 4 does (4.1, 4.2).

The truth is dilated by 5 px (``tolerance_px``), the tolerance band. A
detected line is a *correct detection* when at least 90 % (``min_on_truth``)
of its pixels lie on the band; it is then a detection of the true line whose
own band holds most of its pixels. Several correct detections of one true
line count as one TP; a true line without a correct detection is an FN;
every other detection is an FP.

Also here: BSDS-style pixel precision / recall / F-measure with a distance
tolerance (``max_dist`` = 0.0075 of the image diagonal), for comparison with
the PLD-UAV benchmark. The ``"bsds"`` method compares boundary maps as the
BSDS boundary benchmark does: each map is reduced to the outline of its
regions (a detected line's region becomes its two borders and end caps, the
form of PLD-UAV's truth, which outlines each wire) and thinned to 1 px
(:func:`thin_mask`, MATLAB's ``bwmorph(map, 'thin', Inf)`` that the benchmark
applies to the detection map) before the one-to-one matching.
"""

from __future__ import annotations

import dataclasses
from collections.abc import Iterable, Mapping, Sequence
from dataclasses import dataclass

import cv2
import numpy as np

from pipeline.errors import InputError
from pipeline.lines import LineCandidate, frozen_array

from .truth import DEFAULT_TOLERANCE_PX, Truth, lines_from_instance_mask, tolerance_band

DEFAULT_MIN_ON_TRUTH = 0.9
BSDS_MAX_DIST = 0.0075
PIXEL_METHODS = ("bipartite", "distance", "bsds")
BIPARTITE_NEIGHBOURS = 32


@dataclass(frozen=True)
class Detection:
    """One detected line as scoring sees it: its pixels (flat indices into the image) and origin.

    ``source_ids`` are the 2D candidates it was made from (pipeline.lines.LineCandidate.source_ids).
    """

    id: int
    pixels: np.ndarray
    source_ids: tuple[int, ...] = ()

    def __post_init__(self) -> None:
        object.__setattr__(
            self, "pixels", frozen_array(np.unique(np.asarray(self.pixels, np.int64).ravel()))
        )
        object.__setattr__(
            self, "source_ids", tuple(int(s) for s in (self.source_ids or (self.id,)))
        )

    def mask(self, shape: tuple[int, int]) -> np.ndarray:
        out = np.zeros(shape[0] * shape[1], dtype=bool)
        out[self.pixels] = True
        return out.reshape(shape[:2])


def detections_from_lines(
    lines: Iterable[LineCandidate], shape: tuple[int, int]
) -> tuple[Detection, ...]:
    """Detections from line candidates: their pixels are ``LineCandidate.mask(shape)``."""
    return tuple(
        Detection(line.id, line.pixel_indices(shape[:2]), tuple(line.source_ids)) for line in lines
    )


def detections_from_masks(masks: Iterable[tuple[int, np.ndarray]]) -> tuple[Detection, ...]:
    return tuple(Detection(int(k), np.flatnonzero(m)) for k, m in masks)


def detections_from_instance_mask(mask: np.ndarray) -> tuple[Detection, ...]:
    """One detection per non-zero id of an instance image (for example ``<name>_lines.png``)."""
    return detections_from_masks(lines_from_instance_mask(mask))


def truth_line_masks(truth: Truth | np.ndarray | Mapping[int, np.ndarray]) -> dict[int, np.ndarray]:
    """The true lines as ``{id: bool mask}`` from a Truth, an instance mask or such a mapping."""
    if isinstance(truth, Truth):
        return truth.line_masks()
    if isinstance(truth, np.ndarray):
        return dict(lines_from_instance_mask(truth))
    return {int(k): np.asarray(v, dtype=bool) for k, v in truth.items()}


@dataclass(frozen=True)
class DetectionMatch:
    """How one detection lies on the truth."""

    id: int
    source_ids: tuple[int, ...]
    n_pixels: int
    on_truth: float  # fraction of its pixels on the tolerance band (all lines)
    line_id: int | None  # the true line it is a correct detection of; None for an FP

    @property
    def correct(self) -> bool:
        return self.line_id is not None


@dataclass(frozen=True)
class StageScore:
    """Chapter 4's classification of one stage's detections on one image."""

    stage: str
    true_line_ids: tuple[int, ...]
    matches: tuple[DetectionMatch, ...]
    tolerance_px: int
    min_on_truth: float

    @property
    def detected_line_ids(self) -> tuple[int, ...]:
        return tuple(sorted({m.line_id for m in self.matches if m.line_id is not None}))

    @property
    def missed_line_ids(self) -> tuple[int, ...]:
        found = set(self.detected_line_ids)
        return tuple(k for k in self.true_line_ids if k not in found)

    @property
    def P(self) -> int:
        return len(self.true_line_ids)

    @property
    def TP(self) -> int:
        return len(self.detected_line_ids)

    @property
    def FN(self) -> int:
        return self.P - self.TP

    @property
    def FP(self) -> int:
        return sum(1 for m in self.matches if not m.correct)

    @property
    def false_positive_ids(self) -> tuple[int, ...]:
        return tuple(m.id for m in self.matches if not m.correct)

    def correct_ids(self, line_id: int | None = None) -> tuple[int, ...]:
        """Ids of the correct detections (of ``line_id`` only, when given)."""
        return tuple(
            m.id for m in self.matches if m.correct and (line_id is None or m.line_id == line_id)
        )


def score_stage(
    lines: Sequence[LineCandidate] | Sequence[Detection] | np.ndarray,
    truth: Truth | np.ndarray | Mapping[int, np.ndarray],
    tolerance_px: int = DEFAULT_TOLERANCE_PX,
    min_on_truth: float = DEFAULT_MIN_ON_TRUTH,
    stage: str = "",
) -> StageScore:
    """Classify ``lines`` (candidates, detections or an instance image) against ``truth`` (4.1).

    ``truth`` is a :class:`Truth`, a 16-bit instance mask or ``{id: bool mask}``;
    true lines without pixels are not counted.
    """
    if not 0.0 < min_on_truth <= 1.0:
        raise InputError(f"min_on_truth must lie in (0, 1], got {min_on_truth!r}")
    masks = truth_line_masks(truth)
    if isinstance(truth, (Truth, np.ndarray)):
        shape = tuple(truth.shape[:2])
    elif masks:
        shape = next(iter(masks.values())).shape[:2]
    else:
        raise InputError(
            "score_stage needs the truth's image size: pass a Truth or an instance mask"
        )
    masks = {k: m for k, m in masks.items() if m.any()}
    if isinstance(lines, np.ndarray):
        if lines.shape[:2] != tuple(shape[:2]):
            raise InputError(
                f"detections are {lines.shape[1]}x{lines.shape[0]} px, the truth "
                f"{shape[1]}x{shape[0]} px"
            )
        detections = detections_from_instance_mask(lines)
    else:
        detections = tuple(
            d if isinstance(d, Detection) else detections_from_lines([d], shape)[0] for d in lines
        )
    ids = tuple(sorted(masks))
    bands = (
        np.stack([tolerance_band(masks[k], tolerance_px).ravel() for k in ids])
        if ids
        else np.zeros((0, 0), bool)
    )
    union = np.any(bands, axis=0)  # (empty without truth lines: never read then)
    matches = []
    for det in detections:
        n = int(det.pixels.size)
        if n == 0 or not ids:
            matches.append(DetectionMatch(det.id, det.source_ids, n, 0.0, None))
            continue
        if det.pixels[-1] >= bands.shape[1]:
            raise InputError(
                f"detection {det.id} has pixels outside the {shape[1]}x{shape[0]} image"
            )
        on = float(union[det.pixels].sum()) / n
        line_id = None
        if on >= min_on_truth - 1e-12:
            per_line = bands[:, det.pixels].sum(axis=1)
            line_id = ids[int(np.argmax(per_line))]
        matches.append(DetectionMatch(det.id, det.source_ids, n, on, line_id))
    return StageScore(stage, ids, tuple(matches), int(tolerance_px), float(min_on_truth))


# ---------------------------------------------------------------------- pixel level (BSDS-style)
@dataclass(frozen=True)
class PixelScore:
    """Pixel counts of a BSDS-style comparison: matched detected and true pixels within
    ``max_dist_px``."""

    detected: int
    matched_detected: int
    truth: int
    matched_truth: int
    max_dist_px: float
    method: str

    @property
    def precision(self) -> float:
        return self.matched_detected / self.detected if self.detected else float("nan")

    @property
    def recall(self) -> float:
        return self.matched_truth / self.truth if self.truth else float("nan")

    @property
    def f_measure(self) -> float:
        return f_measure(self.precision, self.recall)


def f_measure(precision: float, recall: float) -> float:
    """Harmonic mean; 0 when either is 0 (also when the other is undefined), NaN when neither is
    known."""
    if precision == 0 or recall == 0:
        return 0.0
    if not (np.isfinite(precision) and np.isfinite(recall)):
        return float("nan")
    return 2 * precision * recall / (precision + recall)


def _distance_to(mask: np.ndarray) -> np.ndarray:
    """Euclidean distance of every pixel to the nearest pixel of ``mask``."""
    return cv2.distanceTransform((~mask).astype(np.uint8), cv2.DIST_L2, cv2.DIST_MASK_PRECISE)


def pixel_score(
    detected: np.ndarray,
    truth: np.ndarray,
    max_dist: float = BSDS_MAX_DIST,
    method: str = "bipartite",
) -> PixelScore:
    """Pixel precision and recall of a detection map against a truth map (bool or ids, same size).

    ``max_dist`` is a fraction of the image diagonal (BSDS: 0.0075). ``method``:

    - ``"bipartite"`` (BSDS correspondPixels-like): detected and true pixels are
      matched one to one, only pairs closer than the tolerance may match, and the
      matching has maximum size (:func:`maximum_matching_size`) over each true
      pixel's 32 nearest detected pixels within the tolerance (a k-d tree query;
      exact unless a true pixel has more than 32 candidates and they all end up taken);
    - ``"distance"``: a detected pixel is matched when a true pixel lies within the
      tolerance and vice versa (distance transforms; thick detections are not penalised);
    - ``"bsds"``: the BSDS boundary benchmark's comparison: both maps reduced to
      their boundaries (:func:`boundary_map`: pixels with a 4-neighbour outside the
      map) and thinned to 1 px (:func:`thin_mask`), then ``"bipartite"``; counts are
      pixels of those boundary maps. The benchmark thins the detection map so every
      method is scored at "standard thickness"; its (and PLD-UAV's) truth is a 1-px
      boundary already, which both steps leave as it is. A filled line region
      becomes its two borders, what PLD-UAV's truth draws of a wire; a region at most
      2 px wide becomes its centre line.
    """
    detected = np.asarray(detected) != 0
    truth = np.asarray(truth) != 0
    if detected.shape != truth.shape:
        raise InputError(
            f"detection map {detected.shape[::-1]} and truth {truth.shape[::-1]} differ in size"
        )
    if method not in PIXEL_METHODS:
        raise InputError(
            f"pixel matching method must be one of {', '.join(PIXEL_METHODS)}, got {method!r}"
        )
    if method == "bsds":
        score = pixel_score(
            thin_mask(boundary_map(detected)), thin_mask(boundary_map(truth)), max_dist, "bipartite"
        )
        return dataclasses.replace(score, method=method)
    radius = float(max_dist) * float(np.hypot(*truth.shape))
    nd, nt = int(detected.sum()), int(truth.sum())
    if nd == 0 or nt == 0:
        return PixelScore(nd, 0, nt, 0, radius, method)
    if method == "distance":
        return PixelScore(
            nd,
            int((_distance_to(truth)[detected] <= radius).sum()),
            nt,
            int((_distance_to(detected)[truth] <= radius).sum()),
            radius,
            method,
        )
    # only pixels within the tolerance of the other map can match; each true pixel may match
    # one of its BIPARTITE_NEIGHBOURS nearest detected pixels within the tolerance
    near_truth = _distance_to(truth) <= radius
    dy, dx = np.nonzero(detected & near_truth)
    ty, tx = np.nonzero(truth & (_distance_to(detected) <= radius))
    if dy.size == 0 or ty.size == 0:
        return PixelScore(nd, 0, nt, 0, radius, method)
    k = min(BIPARTITE_NEIGHBOURS, dy.size)
    from scipy.spatial import cKDTree  # here: a batch's parent process never scores

    dist, index = cKDTree(np.stack([dx, dy], axis=1)).query(
        np.stack([tx, ty], axis=1), k=k, distance_upper_bound=radius + 1e-9
    )
    dist, index = np.reshape(dist, (len(tx), k)), np.reshape(index, (len(tx), k))
    ok = np.isfinite(dist)
    cols = np.broadcast_to(np.arange(len(tx))[:, None], ok.shape)[ok]
    matched = maximum_matching_size(index[ok], cols, dy.size, ty.size)
    return PixelScore(nd, matched, nt, matched, radius, method)


def maximum_matching_size(rows: np.ndarray, cols: np.ndarray, n_rows: int, n_cols: int) -> int:
    """Size of a maximum one-to-one matching over the allowed pairs ``(rows[i], cols[i])``.

    The maximum flow of the unit-capacity network source -> rows -> cols -> sink
    (``scipy.sparse.csgraph.maximum_flow``, Dinic): hundredths of a second on
    the boundary maps of real photographs, where ``maximum_bipartite_matching``
    (Hopcroft-Karp) took minutes on some of them.
    """
    rows, cols = np.asarray(rows, np.int64), np.asarray(cols, np.int64)
    if rows.size == 0:
        return 0
    n = n_rows + n_cols + 2
    source, sink = n - 2, n - 1
    tail = np.concatenate([np.full(n_rows, source), rows, n_rows + np.arange(n_cols)])
    head = np.concatenate([np.arange(n_rows), n_rows + cols, np.full(n_cols, sink)])
    from scipy.sparse import csr_array
    from scipy.sparse.csgraph import maximum_flow

    network = csr_array((np.ones(len(tail), np.int32), (tail, head)), shape=(n, n))
    return int(maximum_flow(network, source, sink, method="dinic").flow_value)


# ---------------------------------------------------------------------- boundary maps (BSDS)
_CROSS = cv2.getStructuringElement(cv2.MORPH_CROSS, (3, 3))


def boundary_map(mask: np.ndarray) -> np.ndarray:
    """The pixels of ``mask`` with a 4-neighbour outside it (outside the image counts as outside),
    as bool."""
    m = (np.asarray(mask) != 0).astype(np.uint8)
    inner = cv2.erode(m, _CROSS, borderType=cv2.BORDER_CONSTANT, borderValue=0)
    return m > inner


def _thinning_tables() -> tuple[np.ndarray, np.ndarray]:
    """Deletion look-up tables of the two sub-iterations of Lam, Lee and Suen's thinning (1992, p.
    879).

    The index is the 8-neighbourhood code ``sum 2^(i-1) x_i`` with ``x1`` the east
    neighbour and ``x2..x8`` counter-clockwise from it. A pixel goes when G1
    (crossing number X_H = 1), G2 (2 <= min(n1, n2) <= 3) and G3 (first
    sub-iteration) or G3' (second) hold, as in MATLAB's ``bwmorph(..., 'thin')``.
    """
    code = np.arange(256)
    x = {i: ((code >> (i - 1)) & 1).astype(bool) for i in range(1, 9)}
    x[9] = x[1]  # x9 = x1
    crossing = sum((~x[2 * i - 1] & (x[2 * i] | x[2 * i + 1])).astype(int) for i in range(1, 5))
    n1 = sum((x[2 * k - 1] | x[2 * k]).astype(int) for k in range(1, 5))
    n2 = sum((x[2 * k] | x[2 * k + 1]).astype(int) for k in range(1, 5))
    g12 = (crossing == 1) & (np.minimum(n1, n2) >= 2) & (np.minimum(n1, n2) <= 3)
    g3 = ~((x[2] | x[3] | ~x[8]) & x[1])
    g3p = ~((x[6] | x[7] | ~x[4]) & x[5])
    return g12 & g3, g12 & g3p


_THIN_TABLES = _thinning_tables()
_NEIGHBOUR_CODE = np.array([[8, 4, 2], [16, 0, 1], [32, 64, 128]], np.float32)


def thin_mask(mask: np.ndarray) -> np.ndarray:
    """Thin a binary map to 1-px wide, 8-connected curves (``bwmorph(mask, 'thin', Inf)``), as
    bool."""
    out = (np.asarray(mask) != 0).astype(np.uint8)
    if out.ndim != 2:
        raise InputError(f"thinning needs a 2D map, got shape {out.shape}")
    changed = True
    while changed:
        changed = False
        for table in _THIN_TABLES:
            code = cv2.filter2D(out, cv2.CV_16S, _NEIGHBOUR_CODE, borderType=cv2.BORDER_CONSTANT)
            delete = (out == 1) & table[code]
            if delete.any():
                out[delete] = 0
                changed = True
    return out.astype(bool)
