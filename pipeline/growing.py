"""Energy line growing (3.2.7, Figure 92).

Each line grows at its two extremes in turn. One step at an extreme:

1. Catheter (3.2.7.1): a straight line fitted to the last ``M`` centre
   points (``M = min(growth_window, n/2)``) predicts ``M/2`` points; the
   prediction is fanned out by lateral offsets growing linearly to ``+-k``
   (Figure 93), ``k`` from ``catheter_max_offset`` down to 0. A prediction is
   valid when it stays in the image, crosses no edge pixel and its median
   disparity lies in the range of eq. 67-68. The previous disparities of
   eq. 67 are read off the line's own disparity plane, fitted to its pixels
   before growing (:func:`disparity_plane`; ``growth_disparity_reference =
   "window"`` reads them from the last ``M`` pairs, accepted steps
   included, as published, and the range then follows whatever the steps
   ran onto). Two readings of the text:
   edges running along the path (within ``catheter_parallel_angle``, e.g.
   the shading of a round conductor) do not block it ("or if it does, it
   does not block the path"); and the median of the prediction's far half
   must lie in the range too, so a step reaching into an occluder cannot
   widen the next range through eq. 67. When both ``+k`` and ``-k`` are
   valid, a KNN classifier trained on the line's own pixels near the
   extreme (Figure 95, TABLE 2) picks the one with more energy line pixels.
2. Border extension (3.2.7.2): each border is predicted the same way with
   offsets ``-1/0/+1`` and ``-2/0/+2`` (Figure 96); every pair of border
   predictions that keeps to its side of the catheter path is scored by its
   median-filtered gradient magnitude weighted by how well its width matches
   the width predicted from the line's real world thickness (eq. 69-72).
   Pairs whose mean magnitude is under ``growth_min_border_magnitude`` times
   the median on the line's own borders are not borders (the line ended).
   When the winning pair is wider than ``growth_max_widening`` times the
   line's own width at that extreme before growing, it spans the line and
   another edge (a second wire, the wire's end) and the step is refused:
   eq. 71 only weights the score, and has no width to compare with where
   the disparity is 0.

When no prediction passes, ``M`` is reduced by ``growth_window_step`` and
the step is retried; at ``M < 2`` the extreme stops growing. A line stops
when both extremes have stopped. Lines shorter than ``growth_min_length``
do not grow (too few centre points to predict from). Each stop is kept as a
:class:`~pipeline.lines.Rejection` with subject ``"line end"`` naming the
test that blocked it (growing removes no line).
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass, field
from typing import TYPE_CHECKING

import numpy as np

from .lines import LineCandidate, Rejection, frozen_array
from .merging import fit_borders, line_from_pairs, ordered_pairs, sample_map, unique_points
from .parameters import Parameters
from .progress import report
from .stages import Stage

if TYPE_CHECKING:
    from .depth import DepthEstimate, LazyMap
    from .feature_extraction import FeatureExtraction
    from .preprocessing import PreprocessedPair

STAGE = Stage.GROWING
END_NAMES = ("start", "end")


@dataclass(frozen=True)
class GrowthStep:
    """One accepted growth step at one extreme and what decided it."""

    end: str
    window: int  # M used by the catheter and the border fits
    length_px: float  # length added to the centre curve
    catheter_offset: int  # signed offset of the accepted catheter prediction
    knn_line_fraction: float  # share of its pixels the KNN called energy line (NaN: not scored)
    disparity: float  # median disparity of the prediction, d_{n+1}
    disparity_range: tuple[float, float]  # eq. 68 bounds
    border_offsets: tuple[int, int]
    width_predicted: float  # eq. 70, px
    width_measured: float  # mean width of the chosen border pair, px
    score: float  # eq. 72
    catheter_path: np.ndarray = field(
        default_factory=lambda: np.zeros((0, 2))
    )  # accepted prediction (x, y)

    def __post_init__(self) -> None:
        object.__setattr__(
            self, "catheter_path", frozen_array(self.catheter_path, np.float64).reshape(-1, 2)
        )


@dataclass(frozen=True)
class GrowthRecord:
    """What growing did to one line: new id, length grown per extreme, steps and added pairs."""

    line_id: int
    new_id: int
    grown_px: tuple[float, float]  # at the start and at the end of the line
    real_world_thickness: float  # RWT of eq. 69, in the calibration's unit (NaN: no disparity)
    steps: tuple[GrowthStep, ...] = ()
    added_pairs: np.ndarray = field(default_factory=lambda: np.zeros((0, 4)))

    def __post_init__(self) -> None:
        object.__setattr__(
            self, "added_pairs", frozen_array(self.added_pairs, np.float64).reshape(-1, 4)
        )

    @property
    def catheter_points(self) -> np.ndarray:
        """Every accepted catheter prediction's points, for drawing (N, 2)."""
        if not self.steps:
            return np.zeros((0, 2))
        return np.concatenate([step.catheter_path for step in self.steps])


@dataclass(frozen=True)
class Growing:
    """Lines after growing (3.2.7).

    A line that grew is a new :class:`LineCandidate` (new id, same
    ``source_ids``); ``grown_px`` is ``(output line id, px grown)`` for every
    line; ``records`` tell which input line each came from and how it grew;
    ``rejections`` why each extreme stopped.
    """

    lines: tuple[LineCandidate, ...]
    grown_px: tuple[tuple[int, float], ...] = ()
    rejections: tuple[Rejection, ...] = ()
    records: tuple[GrowthRecord, ...] = ()


# ---------------------------------------------------------------- geometry, batched over tries
def straight_fits(points: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Total least-squares lines through ordered point sets ``(B, M, 2)``, extreme last.

    Returns per set the extreme projected on the line, the unit direction
    pointing out of the extreme and the unit normal (direction rotated by
    +90 deg), each ``(B, 2)``. One batched SVD: each set gives the same bits
    as a fit of its own.
    """
    mean = points.mean(axis=1)
    _, _, vt = np.linalg.svd(points - mean[:, None], full_matrices=False)
    direction = vt[:, 0]
    outward = np.sum((points[:, -1] - points[:, 0]) * direction, axis=1)
    direction = np.where(outward[:, None] < 0, -direction, direction)
    normal = np.stack([-direction[:, 1], direction[:, 0]], axis=1)
    start = mean + np.sum((points[:, -1] - mean) * direction, axis=1)[:, None] * direction
    return start, direction, normal


def fan_predictions(
    start, direction, normal, length: int, offsets: np.ndarray, fan_length
) -> np.ndarray:
    """``length`` points predicted 1 px apart per set, lateral offsets growing linearly (Figure 93 /
    96).

    Prediction ``c`` of set ``b`` is ``start + t d + (offsets[c] t / fan_length[b]) n``,
    ``t = 1..length``: the offset is reached ``fan_length`` px out, so a
    shortened prediction keeps the directions of the full one; shape
    ``(B, len(offsets), length, 2)`` for ``start``, ``direction``, ``normal`` of shape ``(B, 2)``.
    """
    t = np.arange(1, length + 1, dtype=np.float64)
    fan = np.asarray(fan_length, dtype=np.float64).reshape(-1, 1)
    lateral = np.asarray(offsets, dtype=np.float64)[None, :, None] * (t[None, :] / fan)[:, None, :]
    return (
        start[:, None, None]
        + t[None, None, :, None] * direction[:, None, None]
        + lateral[..., None] * normal[:, None, None]
    )


def edge_directions(edge_map: np.ndarray, col: np.ndarray, row: np.ndarray, radius: int = 2):
    """Local direction of the edge through each given edge pixel: principal axis of the edge pixels
    around it.

    Returns the angle (rad, undirected) and whether the edge pixels there
    have a clear direction (an isolated pixel or a blob has none).
    """
    h, w = edge_map.shape
    d = np.arange(-radius, radius + 1)
    dy, dx = (g.ravel() for g in np.meshgrid(d, d, indexing="ij"))
    cc, rr = col[:, None] + dx[None], row[:, None] + dy[None]
    ok = (cc >= 0) & (cc < w) & (rr >= 0) & (rr < h)
    weight = np.zeros(cc.shape)
    weight[ok] = edge_map[rr[ok], cc[ok]]
    # the weighted moment sums in one product (sums of small integers: exact in any order)
    sums = weight @ np.stack([np.ones(len(dx)), dx, dy, dx * dx, dy * dy, dx * dy], axis=1).astype(
        np.float64
    )
    n = sums[:, 0]
    mx, my = sums[:, 1] / n, sums[:, 2] / n
    cxx = sums[:, 3] / n - mx * mx
    cyy = sums[:, 4] / n - my * my
    cxy = sums[:, 5] / n - mx * my
    angle = 0.5 * np.arctan2(2 * cxy, cxx - cyy)
    spread = np.sqrt((cxx - cyy) ** 2 + 4 * cxy**2)  # eigenvalue difference
    clear = (n >= 3) & (spread > 0.5 * (cxx + cyy))
    return angle, clear


def edge_crossings(
    edge_map: np.ndarray, start: np.ndarray, ends: np.ndarray, parallel_angle: float = 0.0
) -> tuple[np.ndarray, np.ndarray]:
    """Edge pixels blocking the segments from ``start[b]`` to each ``ends[b, c]``; whether each
    stays inside.

    ``start`` is ``(B, 2)``, ``ends`` ``(B, C, 2)``; returns two ``(B, C)``
    arrays. The segments of set ``b`` are sampled every half pixel of its
    longest one; a diagonal step between two samples counts as a crossing
    when both pixels beside it are edges (an 8-connected edge passed through
    its corner). An edge pixel whose edge runs within ``parallel_angle`` of
    the segment does not block it: the centre of a line may hold an edge
    along it (the shading of a round conductor) as long as it "does not
    block the path" (3.2.7.1).
    """
    h, w = edge_map.shape
    delta = ends - start[:, None]
    lengths = np.linalg.norm(delta, axis=2)
    n = np.maximum(np.ceil(2 * lengths.max(axis=1)).astype(np.int64), 1)  # samples per set
    f = np.arange(1, int(n.max()) + 1, dtype=np.float64)[None, :] / n[:, None]  # (B, N)
    sampled = (np.arange(f.shape[1])[None, :] < n[:, None])[:, None, :]  # (B, 1, N)
    pts = start[:, None, None] + f[:, None, :, None] * delta[:, :, None, :]  # (B, C, N, 2)
    col = np.rint(pts[..., 0]).astype(np.int64)
    row = np.rint(pts[..., 1]).astype(np.int64)
    inside = np.all((col >= 0) & (col < w) & (row >= 0) & (row < h) | ~sampled, axis=2)
    col, row = np.minimum(np.maximum(col, 0), w - 1), np.minimum(np.maximum(row, 0), h - 1)
    hits = edge_map[row, col] & sampled
    first_col = np.broadcast_to(
        np.rint(start[:, 0]).astype(np.int64)[:, None, None], col.shape[:2] + (1,)
    )
    first_row = np.broadcast_to(
        np.rint(start[:, 1]).astype(np.int64)[:, None, None], col.shape[:2] + (1,)
    )
    c0 = np.minimum(np.maximum(np.concatenate([first_col, col[..., :-1]], axis=2), 0), w - 1)
    r0 = np.minimum(np.maximum(np.concatenate([first_row, row[..., :-1]], axis=2), 0), h - 1)
    diagonal = (np.abs(col - c0) == 1) & (np.abs(row - r0) == 1) & sampled
    corner = diagonal & edge_map[r0, col] & edge_map[row, c0]
    if parallel_angle > 0 and np.any(hits):
        b, c, s = np.nonzero(hits)
        angle, clear = edge_directions(edge_map, col[b, c, s], row[b, c, s])
        seg = np.arctan2(ends[b, c, 1] - start[b, 1], ends[b, c, 0] - start[b, 0])
        diff = np.abs(np.mod(angle - seg + np.pi / 2, np.pi) - np.pi / 2)
        along = clear & (diff <= parallel_angle)
        hits[b[along], c[along], s[along]] = False
    # a pixel visited by several consecutive samples counts once
    first = np.concatenate(
        [
            np.ones(col.shape[:2] + (1,), bool),
            (col[..., 1:] != col[..., :-1]) | (row[..., 1:] != row[..., :-1]),
        ],
        axis=2,
    )
    return (hits & first).sum(axis=2) + corner.sum(axis=2), inside


def bilinear(image: np.ndarray, xy: np.ndarray) -> np.ndarray:
    """Bilinear samples of ``image`` at ``(x, y)`` (NaN outside), so sub-pixel border offsets are
    told apart."""
    xy = np.asarray(xy, dtype=np.float64).reshape(-1, 2)
    h, w = image.shape
    x, y = xy[:, 0], xy[:, 1]
    inside = (x >= 0) & (x <= w - 1) & (y >= 0) & (y <= h - 1)
    x0 = np.minimum(np.maximum(np.floor(x), 0), w - 2).astype(np.int64)
    y0 = np.minimum(np.maximum(np.floor(y), 0), h - 2).astype(np.int64)
    fx, fy = np.minimum(np.maximum(x - x0, 0), 1), np.minimum(np.maximum(y - y0, 0), 1)
    top = image[y0, x0] * (1 - fx) + image[y0, x0 + 1] * fx
    bottom = image[y0 + 1, x0] * (1 - fx) + image[y0 + 1, x0 + 1] * fx
    out = top * (1 - fy) + bottom * fy
    return np.where(inside, out, np.nan)


def median_of_three(values: np.ndarray) -> np.ndarray:
    """3-sample median filter along the last axis, edges repeated (along a predicted border,
    3.2.7.2).

    What ``scipy.ndimage.median_filter`` with size 3 along that axis and
    ``mode="nearest"`` returns, as three min/max operations: the filter's
    per-call setup cost more than the filtering of these short rows.
    """
    before = np.concatenate([values[..., :1], values[..., :-1]], axis=-1)
    after = np.concatenate([values[..., 1:], values[..., -1:]], axis=-1)
    return np.maximum(np.minimum(before, values), np.minimum(np.maximum(before, values), after))


def width_weight(predicted, measured) -> np.ndarray:
    """K of eq. 71: 1 while the squared width error is at most 1 px^2, else its inverse (1 where no
    width is predicted); ``predicted`` and ``measured`` broadcast."""
    predicted = np.asarray(predicted, dtype=np.float64)
    with np.errstate(invalid="ignore"):
        sq = (predicted - np.asarray(measured, dtype=np.float64)) ** 2
        return np.where(
            np.isfinite(predicted), np.where(sq <= 1.0, 1.0, 1.0 / np.maximum(sq, 1e-12)), 1.0
        )


def real_world_thickness(
    line_pairs: np.ndarray, disparity: np.ndarray | LazyMap, focal_px: float, baseline: float
) -> float:
    """RWT of eq. 69: median of ``z w / f`` over the line's pairs, z from the centre disparity (z =
    f B / d)."""
    centre = 0.5 * (line_pairs[:, 0:2] + line_pairs[:, 2:4])
    width = np.linalg.norm(line_pairs[:, 0:2] - line_pairs[:, 2:4], axis=1)
    d = sample_map(disparity, centre)
    ok = np.isfinite(d) & (d > 0)
    if not np.any(ok):
        return float("nan")
    z = focal_px * baseline / d[ok]
    return float(np.median(z * width[ok] / focal_px))


# ---------------------------------------------------------------- one step, batched
@dataclass
class _Scene:
    disparity: LazyMap  # computed where read
    edge_map: np.ndarray
    magnitude: np.ndarray
    rgb: np.ndarray
    focal_px: float
    baseline: float
    max_disparity: float

    def features(self, xy: np.ndarray, fill_disparity: float | np.ndarray) -> np.ndarray:
        """KNN features of 3.2.7.1 (column, row, R, G, B, disparity), each scaled to 0..1."""
        h, w = self.disparity.shape
        col = np.minimum(np.maximum(np.rint(xy[:, 0]).astype(np.int64), 0), w - 1)
        row = np.minimum(np.maximum(np.rint(xy[:, 1]).astype(np.int64), 0), h - 1)
        d = self.disparity[row, col].astype(np.float64)
        d = np.where(np.isfinite(d), d, fill_disparity)
        rgb = self.rgb[row, col].astype(np.float64) / 255.0
        return np.column_stack(
            [col / max(w - 1, 1), row / max(h - 1, 1), rgb, d / self.max_disparity]
        )


@dataclass(frozen=True)
class _Blocked:
    test: str
    measured: float
    limit: float
    pixels: np.ndarray
    window: int


def _disparity_ranges(scene: _Scene, references: np.ndarray, params: Parameters) -> list:
    """``(d_n, lower, upper)`` of eq. 67-68 from each set's last ``M`` pairs ``(G, M, 4)``, or why
    none."""
    size = references.shape[1]
    centres = 0.5 * (references[..., 0:2] + references[..., 2:4])
    d_centre = sample_map(scene.disparity, centres).reshape(-1, size)
    half = size // 2
    medians, has = _medians(np.stack([d_centre[:, :half], d_centre[:, half : 2 * half]], axis=1))
    d_prev, d_n = medians[:, 0], medians[:, 1]
    delta = np.abs(d_n - d_prev)  # eq. 67
    lower, upper = (
        d_n - delta - params.growth_disparity_tol,
        d_n + delta + params.growth_disparity_tol,
    )
    found = np.all(has, axis=1)
    return [
        (float(d_n[g]), float(lower[g]), float(upper[g]))
        if found[g]
        else _Blocked(
            "centre disparity",
            float(np.sum(np.isfinite(d_centre[g]))),
            1,
            references[g, :, 0:2],
            size,
        )
        for g in range(len(references))
    ]


BORDER_FAILURES = (
    "",
    "borders cross the centre curve",
    "borders leave the image",
    "border magnitude",
    "border width",
)
"""Why a border extension failed, by code (0: it did not)."""


def catheter_offsets(max_offset: int) -> np.ndarray:
    """Lateral offsets of the catheter predictions in the order they are tried: ``+k, -k, ..., +1,
    -1, 0``."""
    ks = np.arange(max_offset, 0, -1)
    return np.concatenate([np.stack([ks, -ks], axis=1).reshape(-1), [0]]).astype(np.int64)


@dataclass(frozen=True)
class _Tries:
    """Every try of one growth round (3.2.7.1-3.2.7.2); arrays indexed by try ``b``.

    Try ``b`` fits the last ``sizes[b]`` pairs (``windows[b]``, extreme
    last) and predicts ``lengths[b]`` points; per-point arrays are padded
    to the longest prediction (``paths`` with far-away points). Catheter
    prediction ``c`` is valid when ``valid[b, c]``; its border extension
    failed with ``code[b, c]`` (0: it did not; see :data:`BORDER_FAILURES`),
    and when it did not, borders ``pick[b, c]`` (offset indices) won with
    ``score[b, c]``.
    """

    windows: list[np.ndarray]  # (M, 4) per try
    sizes: np.ndarray  # (B,) M
    lengths: np.ndarray  # (B,) M // 2
    normal: np.ndarray  # (B, 2) of the centre fit
    paths: np.ndarray  # (B, C, L, 2)
    inside: np.ndarray  # (B, C)
    crossings: np.ndarray  # (B, C)
    d_ext: np.ndarray  # (B, C) median disparity of each prediction
    d_far: np.ndarray  # (B, C) of its far half
    has_far: np.ndarray  # (B, C)
    ranges: np.ndarray  # (B, 3) d_n, lower, upper of eq. 67-68
    valid: np.ndarray  # (B, C)
    border_preds: tuple[np.ndarray, np.ndarray]  # (B, O, L, 2) per border
    widths: np.ndarray  # (B, O, O)
    w_pred: np.ndarray  # (B, C) eq. 70
    code: np.ndarray  # (B, C)
    pick: np.ndarray  # (B, C, 2)
    score: np.ndarray  # (B, C)
    picked_width: np.ndarray  # (B, C) mean width of the winning border pair, px
    width_limit: np.ndarray  # (B, C) widest pair accepted, px (inf: no limit)

    @property
    def ok(self) -> np.ndarray:
        return self.valid & (self.code == 0)

    def centre(self, b: int) -> np.ndarray:
        window = self.windows[b]
        return 0.5 * (window[:, 0:2] + window[:, 2:4])


_FAR = -1e6
"""Where padded prediction points lie: outside any image, so every map reads NaN there."""


def _fits_by_size(
    stacks: list[np.ndarray], column: slice | None
) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """:func:`straight_fits` of one column pair of each window stack (one batched SVD per window
    size)."""
    fits = [
        straight_fits(0.5 * (s[..., 0:2] + s[..., 2:4]) if column is None else s[..., column])
        for s in stacks
    ]
    start, direction, normal = (np.concatenate([f[k] for f in fits]) for k in range(3))
    return start, direction, normal


def _mean_by_size(
    values: np.ndarray, lengths: np.ndarray, bounds: list[tuple[int, int]]
) -> np.ndarray:
    """Means over the first ``lengths[b]`` entries of the last axis, one reduction per window size
    (exact)."""
    out = np.empty(values.shape[:-1])
    for lo, hi in bounds:
        out[lo:hi] = values[lo:hi, ..., : lengths[lo]].mean(axis=-1)
    return out


def _evaluate_tries(
    scene: _Scene,
    stacks: list[np.ndarray],
    reference_sizes: np.ndarray,
    ranges: np.ndarray,
    rwt: np.ndarray,
    min_magnitude: np.ndarray,
    own_width: np.ndarray,
    params: Parameters,
) -> _Tries:
    """The catheter (3.2.7.1) and the border extension (3.2.7.2, eq. 69-72) of every prediction of
    every try.

    ``stacks`` hold the tries' windows, one ``(G, M, 4)`` array per window
    size (descending); per-try arrays follow that order. The previous
    disparities of eq. 67 (``ranges``) come from each iteration's original
    window (``reference_sizes``) and the offsets keep the angles of its
    full-length prediction: a reduced ``M`` shortens the fits and the
    prediction only, so creeping up to an occluder cannot turn the
    occluder's own disparity into the reference, nor can short predictions
    turn the line sharply. Fits and means run per window size, everything
    else once on arrays padded to the longest prediction: each try gets
    the bits it would get alone.
    """
    sizes = np.concatenate([np.full(len(s), s.shape[1]) for s in stacks])
    cuts = np.cumsum([0] + [len(s) for s in stacks])
    bounds = list(zip(cuts[:-1].tolist(), cuts[1:].tolist(), strict=True))
    lengths = sizes // 2
    n_tries, longest = len(sizes), int(lengths.max())
    padded = np.arange(longest)[None, :] >= lengths[:, None]  # (B, L)
    last = (lengths - 1)[:, None, None, None]
    start, direction, normal = _fits_by_size(stacks, None)
    offsets = catheter_offsets(params.catheter_max_offset)
    fan_length = np.maximum(
        reference_sizes // 2, lengths
    )  # offsets keep the full prediction's angles
    paths = fan_predictions(start, direction, normal, longest, offsets, fan_length)  # (B, C, L, 2)
    paths[np.broadcast_to(padded[:, None], paths.shape[:3])] = _FAR
    ends = np.take_along_axis(paths, np.broadcast_to(last, (n_tries, len(offsets), 1, 2)), axis=2)[
        :, :, 0
    ]
    crossings, inside = edge_crossings(scene.edge_map, start, ends, params.catheter_parallel_angle)
    d_path = sample_map(scene.disparity, paths.reshape(-1, 2)).reshape(paths.shape[:3])
    d_ext, has_d = _medians(d_path)
    near_half = np.arange(longest)[None, None, :] < (lengths // 2)[:, None, None]
    d_far, has_far = _medians(np.where(near_half, np.nan, d_path))
    lo, hi = ranges[:, 1:2], ranges[:, 2:3]
    in_range = has_d & has_far & (d_ext >= lo) & (d_ext <= hi) & (d_far >= lo) & (d_far <= hi)
    valid = inside & (crossings == 0) & in_range

    # each border predicted with offsets -k..k (Figure 96) and its gradient magnitudes along them
    b_offsets = np.arange(-params.border_max_offset, params.border_max_offset + 1)
    extreme = np.concatenate([s[:, -1] for s in stacks])  # (B, 4)
    centre_ext = 0.5 * (extreme[:, 0:2] + extreme[:, 2:4])
    preds, mags, sides_ok = [], [], []
    for column in (slice(0, 2), slice(2, 4)):
        pred = fan_predictions(
            *_fits_by_size(stacks, column), longest, b_offsets, fan_length
        )  # (B, O, L, 2)
        pred[np.broadcast_to(padded[:, None], pred.shape[:3])] = _FAR
        g = bilinear(scene.magnitude, pred.reshape(-1, 2)).reshape(pred.shape[:3])
        inside_b = np.all(np.isfinite(g) | padded[:, None], axis=2)
        g = np.where(np.isnan(g), 0.0, g)
        g = np.where(
            padded[:, None], np.take_along_axis(g, last[..., 0], axis=2), g
        )  # the end repeats
        preds.append(pred)
        mags.append(np.where(inside_b, _mean_by_size(median_of_three(g), lengths, bounds), -np.inf))
        # a border prediction must keep to its side of the catheter path
        ref = np.sign(_cross(direction, extreme[:, column] - centre_ext))  # (B,)
        lateral = _cross(
            direction[:, None, None, None], pred[:, None] - paths[:, :, None]
        )  # (B, C, O, L)
        own_side = (lateral * ref[:, None, None, None] > 0) | padded[:, None, None]
        sides_ok.append(inside_b[:, None] & np.all(own_side, axis=3) & (ref != 0)[:, None, None])
    widths = _mean_by_size(
        np.linalg.norm(preds[0][:, :, None] - preds[1][:, None], axis=4), lengths, bounds
    )

    # eq. 70-72 for every catheter prediction
    fb = scene.focal_px * scene.baseline
    positive = d_ext > 0
    with np.errstate(divide="ignore", invalid="ignore"):
        z_ext = np.where(positive, fb / np.where(positive, d_ext, 1.0), np.nan)
        w_pred = rwt[:, None] * scene.focal_px / z_ext  # (B, C)
    weight = width_weight(w_pred[..., None, None], widths[:, None])  # eq. 71
    total = mags[0][:, :, None] + mags[1][:, None, :]  # (B, O, O)
    score = weight * total[:, None]
    allowed = sides_ok[0][..., :, None] & sides_ok[1][..., None, :]  # (B, C, O, O)
    inside_both = np.any(
        np.isfinite(mags[0])[:, :, None] & np.isfinite(mags[1])[:, None, :], axis=(1, 2)
    )
    strong = allowed & (0.5 * total[:, None] >= min_magnitude[:, None, None, None])
    best = np.argmax(np.where(strong, score, -np.inf).reshape(score.shape[:2] + (-1,)), axis=2)
    pick = np.stack(np.divmod(best, len(b_offsets)), axis=2)
    # the winning pair much wider than the line spans it and another edge (a second wire, the
    # wire's end): the step is refused (choosing a narrower pair instead slides onto that edge)
    picked_width = widths[np.arange(n_tries)[:, None], pick[..., 0], pick[..., 1]]  # (B, C)
    width_limit = np.full(w_pred.shape, np.inf)
    if params.growth_max_widening > 0:
        width_limit[:] = params.growth_max_widening * own_width[:, None]
    code = np.where(
        np.any(allowed, axis=(2, 3)),
        np.where(np.any(strong, axis=(2, 3)), np.where(picked_width <= width_limit, 0, 4), 3),
        np.where(inside_both[:, None], 1, 2),
    )
    best_score = np.take_along_axis(
        score.reshape(score.shape[:2] + (-1,)), best[..., None], axis=2
    )[..., 0]
    windows = [w for s in stacks for w in s]
    return _Tries(
        windows,
        sizes,
        lengths,
        normal,
        paths,
        inside,
        crossings,
        d_ext,
        d_far,
        has_far,
        ranges,
        valid,
        (preds[0], preds[1]),
        widths,
        w_pred,
        code,
        pick,
        best_score,
        picked_width,
        width_limit,
    )


def _cross(a: np.ndarray, b: np.ndarray) -> np.ndarray:
    return a[..., 0] * b[..., 1] - a[..., 1] * b[..., 0]


def _knn_orders(scene: _Scene, jobs: list[tuple[_Tries, int, list[int]]], params: Parameters):
    """Rank two valid catheter predictions of each job by their pixels a KNN calls line (Fig. 95,
    TABLE 2).

    A job is a try and its two predictions at one offset level. Training:
    the last ``M`` centre points and their +-1 px lateral shifts (energy
    line), and points ``knn_outside_offset`` px beyond each border (other).
    ``KNeighborsClassifier(metric="euclidean")`` with uniform weights, by
    brute force over all jobs at once: ``predict_proba`` is the share of the
    ``k`` nearest labelled energy line (squared distances summed feature by
    feature, as scikit-learn's trees do; equally distant neighbours go by
    training order). Returns per job ``(order, line fractions)``.
    """
    if not jobs:
        return []
    windows = [tries.windows[b] for tries, b, _ in jobs]
    sizes = np.array([len(w) for w in windows])
    every = np.concatenate(windows)  # (S, 4), the jobs' windows in turn
    centre = 0.5 * (every[:, 0:2] + every[:, 2:4])
    normal = np.repeat(np.stack([tries.normal[b] for tries, b, _ in jobs]), sizes, axis=0)
    kinds = [centre, centre + normal, centre - normal]  # energy line
    for side in (every[:, 0:2], every[:, 2:4]):  # other
        vec = side - centre
        norm = np.linalg.norm(vec, axis=1, keepdims=True)
        kinds.append(side + params.knn_outside_offset * vec / np.maximum(norm, 1e-9))
    # each job's training points: its centre points, shifted ones, then both outer sides (5 M rows)
    n_jobs, total = len(jobs), len(every)
    job = np.repeat(np.arange(n_jobs), 5 * sizes)
    within = np.arange(len(job)) - np.repeat(np.cumsum(5 * sizes) - 5 * sizes, 5 * sizes)
    kind, row = within // sizes[job], within % sizes[job]
    source = kind * total + (np.cumsum(sizes) - sizes)[job] + row
    train = scene.features(np.concatenate(kinds)[source], np.nan)
    keep = np.all(np.isfinite(train), axis=1)
    line = kind < 3
    n_line = np.bincount(job[keep & line], minlength=n_jobs)
    n_train = np.bincount(job[keep], minlength=n_jobs)
    slot = (
        np.cumsum(keep) - 1 - np.repeat(np.cumsum(n_train) - n_train, 5 * sizes)
    )  # position among kept
    x = np.full((n_jobs, int(n_train.max()), 6), np.nan)
    y = np.zeros(x.shape[:2], bool)
    x[job[keep], slot[keep]] = train[keep]
    y[job[keep], slot[keep]] = line[keep]
    paths = [[tries.paths[b, c, : tries.lengths[b]] for c in idx] for tries, b, idx in jobs]
    lengths = np.array([[len(p) for p in pair] for pair in paths])  # (J, 2)
    n_test = lengths.sum(axis=1)
    fill = np.repeat([tries.ranges[b, 0] for tries, b, _ in jobs], n_test)
    test = scene.features(np.concatenate([p for pair in paths for p in pair]), fill)
    test_job = np.repeat(np.arange(n_jobs), n_test)
    q = np.full((n_jobs, int(n_test.max()), 6), np.nan)
    q[test_job, np.arange(len(test_job)) - np.repeat(np.cumsum(n_test) - n_test, n_test)] = test
    squared = np.zeros((n_jobs, q.shape[1], x.shape[1]))
    for f in range(6):
        delta = q[:, :, None, f] - x[:, None, :, f]
        squared += delta * delta
    squared = np.where(np.isnan(squared), np.inf, squared)
    nearest = np.argsort(squared, axis=2, kind="stable")
    k = np.minimum(params.knn_neighbours, np.maximum(n_train, 1))
    among = np.arange(x.shape[1])[None, None, :] < k[:, None, None]
    line_votes = np.count_nonzero(
        np.take_along_axis(np.broadcast_to(y[:, None], squared.shape), nearest, 2) & among, axis=2
    )
    proba = line_votes / k[:, None]
    out = []
    for j in range(n_jobs):
        if n_line[j] in (0, n_train[j]):  # one class only: no ranking
            out.append(([0, 1], [float("nan"), float("nan")]))
            continue
        split = np.cumsum([0, *lengths[j]])
        parts = [proba[j, split[c] : split[c + 1]] for c in range(len(lengths[j]))]
        counts = [float(np.mean(part > 0.5)) for part in parts]
        probs = [float(np.sum(part)) for part in parts]
        out.append((sorted(range(len(parts)), key=lambda c: (-counts[c], -probs[c])), counts))
    return out


def _medians(values: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Medians along the last axis over finite values, and which rows had any (NaN sorts last)."""
    values = np.sort(np.where(np.isfinite(values), values, np.nan), axis=-1)
    n = np.sum(np.isfinite(values), axis=-1)
    lo = np.take_along_axis(values, (np.maximum(n - 1, 0) // 2)[..., None], axis=-1)[..., 0]
    hi = np.take_along_axis(values, (np.maximum(n, 1) // 2 - (n == 0))[..., None], axis=-1)[..., 0]
    med = np.where(n > 0, 0.5 * (lo + hi), np.nan)
    return med, n > 0


@dataclass
class _LineGrowth:
    """One line while it grows: its ordered pairs, what each extreme did and whether it still
    grows."""

    line: LineCandidate
    pairs: np.ndarray
    rwt: float
    min_magnitude: float
    # from the line's own pairs before growing: its disparity plane (None: too little
    # disparity) and, per extreme, the median width of its last M pairs
    plane: np.ndarray | None = None
    own_width: list[float] = field(default_factory=lambda: [np.inf, np.inf])
    steps: list[GrowthStep] = field(default_factory=list)
    added: list[np.ndarray] = field(default_factory=list)
    stops: list[_Blocked | None] = field(default_factory=lambda: [None, None])
    iterations: list[int] = field(default_factory=lambda: [0, 0])
    active: list[bool] = field(default_factory=lambda: [True, True])

    def apply(self, end: int, outcome, params: Parameters) -> None:
        """Take one step's outcome at ``end``: a stop (``_Blocked``; None: too few centre points) or
        pairs."""
        if outcome is None:
            outcome = _Blocked("centre points", len(self.pairs), 4, self.pairs[:, 0:2], 0)
        if isinstance(outcome, _Blocked):
            self.stops[end], self.active[end] = outcome, False
            return
        step, new_pairs = outcome
        self.pairs = (
            np.concatenate([self.pairs, new_pairs])
            if end == 1
            else np.concatenate([new_pairs[::-1], self.pairs])
        )
        self.steps.append(step)
        self.added.append(new_pairs)
        self.iterations[end] += 1
        if self.iterations[end] >= params.max_growth_iterations:
            self.stops[end] = _Blocked(
                "growth iterations",
                self.iterations[end],
                params.max_growth_iterations,
                new_pairs[:, 0:2],
                step.window,
            )
            self.active[end] = False


def _ends_apart(state: _LineGrowth, params: Parameters) -> bool:
    """Whether a step at the line's start leaves the window of its end as it is: a line of at
    least ``2 growth_window`` pairs has ``M = growth_window`` at both extremes, disjoint, and a
    step only adds pairs."""
    return len(state.pairs) // 2 >= params.growth_window


def _start_growth(scene: _Scene, line: LineCandidate, params: Parameters) -> _LineGrowth:
    """A line's growth state: RWT (eq. 69), the border strength extensions need; short lines stop at
    once."""
    pairs = ordered_pairs(line)
    rwt = real_world_thickness(pairs, scene.disparity, scene.focal_px, scene.baseline)
    # the line's own borders set how strong an extended border must be
    own = bilinear(scene.magnitude, np.concatenate([pairs[:, 0:2], pairs[:, 2:4]]))
    min_magnitude = (
        params.growth_min_border_magnitude * float(np.nanmedian(own))
        if np.any(np.isfinite(own))
        else 0.0
    )
    state = _LineGrowth(line, pairs, rwt, min_magnitude)
    if line.length_px < params.growth_min_length:
        stop = _Blocked("line length", line.length_px, params.growth_min_length, pairs[:, 0:2], 0)
        state.stops, state.active = [stop, stop], [False, False]
    return state


def _start_growths(
    scene: _Scene, lines: Sequence[LineCandidate], params: Parameters
) -> list[_LineGrowth]:
    """Every line's growth state with the references its steps are compared with, read once from
    the lines before growing (:func:`_start_growth`, :func:`_own_ends`)."""
    states = [_start_growth(scene, line, params) for line in lines]
    _own_ends(scene, states, params)
    return states


def disparity_plane(centres: np.ndarray, disparity: np.ndarray) -> np.ndarray | None:
    """``(a, b, c)`` of ``d = a x + b y + c`` along a line's centre points, or None (too few).

    A wire hangs in a vertical plane and ``1/z`` is affine in the image over
    a plane, so its disparity ``f B / z`` is affine along it (exact for a
    catenary). Fitted as ``d = c + g u`` over ``u``, the position along the
    points' principal axis (a plane in ``x, y`` would fit the noise across a
    nearly straight line), by least squares on the pixels within
    ``max(3 MAD, 1 px)`` of a fit started from the median: an occluder's or
    the background's disparities on the line do not tilt it.
    """
    ok = np.isfinite(disparity)
    if np.count_nonzero(ok) < 3:
        return None
    mean = centres[ok].mean(axis=0)
    _, _, vt = np.linalg.svd(centres[ok] - mean, full_matrices=False)
    u = (centres - mean) @ vt[0]
    coef = np.array([0.0, float(np.median(disparity[ok]))])  # (g, c)
    for _ in range(3):
        residual = np.abs(coef[0] * u + coef[1] - disparity)
        spread = max(3.0 * 1.4826 * float(np.median(residual[ok])), 1.0)
        keep = ok & (residual <= spread)
        if np.count_nonzero(keep) < 3:
            return None
        coef = np.polyfit(u[keep], disparity[keep], 1)
    g, c = coef
    return np.array([g * vt[0, 0], g * vt[0, 1], c - g * float(mean @ vt[0])])


def _own_ends(scene: _Scene, states: list[_LineGrowth], params: Parameters) -> None:
    """What steps are compared with, from the line's own pairs before growing (read once).

    Its disparity plane (:func:`disparity_plane`, for eq. 67) and each
    extreme's median width over its last ``M`` pairs: a range re-centred on
    accepted steps follows whatever they ran onto (a nearer wire at a
    junction drifts it step by step), and a width from them widens with them.
    """
    growing = [state for state in states if any(state.active)]
    if not growing:
        return
    centres = [0.5 * (state.pairs[:, 0:2] + state.pairs[:, 2:4]) for state in growing]
    every = sample_map(scene.disparity, np.concatenate(centres))
    cuts = np.cumsum([0] + [len(c) for c in centres])
    for k, state in enumerate(growing):
        if params.growth_disparity_reference == "line":
            state.plane = disparity_plane(centres[k], every[cuts[k] : cuts[k + 1]])
        size = min(params.growth_window, len(state.pairs) // 2)
        widths = np.linalg.norm(state.pairs[:, 0:2] - state.pairs[:, 2:4], axis=1)
        if size >= 2:
            state.own_width = [float(np.median(widths[:size])), float(np.median(widths[-size:]))]


def _plane_ranges(planes: list, references: np.ndarray, params: Parameters) -> list:
    """``(d_n, lower, upper)`` of eq. 67-68 with ``d_n-1``, ``d_n`` read off each line's own
    disparity plane at the two halves of its last ``M`` pairs ``(G, M, 4)``, or why none."""
    size, half = references.shape[1], references.shape[1] // 2
    centres = 0.5 * (references[..., 0:2] + references[..., 2:4])
    halves = np.stack([centres[:, :half].mean(axis=1), centres[:, half : 2 * half].mean(axis=1)], 1)
    coef = np.stack([np.zeros(3) if p is None else p for p in planes])  # (G, 3)
    d_prev, d_n = np.einsum("gkc,gc->gk", halves, coef[:, :2]).T + coef[:, 2]
    delta = np.abs(d_n - d_prev)  # eq. 67
    tol = params.growth_disparity_tol
    return [
        _Blocked("centre disparity", 0, 3, references[g, :, 0:2], size)
        if plane is None
        else (float(d_n[g]), float(d_n[g] - delta[g] - tol), float(d_n[g] + delta[g] + tol))
        for g, plane in enumerate(planes)
    ]


def _grow_step(scene: _Scene, jobs: list[tuple[_LineGrowth, int]], params: Parameters) -> list:
    """One growth step at each job's extreme (3.2.7.1-3.2.7.2), every ``(line, end)`` job at once.

    A line tries ``M = min(growth_window, n/2)`` and, while blocked,
    ``M - growth_window_step`` and so on down to 2; the step is the first
    try that passes. Every line's first try is evaluated in one batch, then
    every remaining try of the lines it blocked in a second one (each try
    gives what it would alone); the KNN runs only where it decides the
    result. Returns per job the step and new pairs, a ``_Blocked`` (the
    last try's reason) or None (too few centre points).
    """
    lines = [state for state, _ in jobs]
    outcomes: list = [None] * len(jobs)
    first_tries: dict[int, list[tuple[int, int]]] = {}  # M -> [(line, reference size)]
    retries: dict[int, list[tuple[int, int]]] = {}
    by_size: dict[int, list[int]] = {}
    for n, state in enumerate(lines):
        reference_size = min(params.growth_window, len(state.pairs) // 2)
        if reference_size >= 2:
            by_size.setdefault(reference_size, []).append(n)

    def window(n: int, size: int) -> np.ndarray:
        """The last ``size`` pairs at job ``n``'s extreme, extreme last."""
        pairs = lines[n].pairs
        return pairs[-size:] if jobs[n][1] == 1 else pairs[:size][::-1]

    for size, members in by_size.items():
        if params.growth_disparity_reference == "line":
            ranges = _plane_ranges(
                [lines[n].plane for n in members],
                np.stack([window(n, size) for n in members]),
                params,
            )
        else:
            ranges = _disparity_ranges(scene, np.stack([window(n, size) for n in members]), params)
        for n, outcome in zip(members, ranges, strict=True):
            outcomes[n] = outcome
            if not isinstance(outcome, _Blocked):
                first_tries.setdefault(size, []).append((n, size))
    per_line: dict[
        int, list[tuple[_Tries, int, bool]]
    ] = {}  # line -> (tries, row, passed), M descending

    def evaluate(tries):
        order = sorted(tries, reverse=True)
        members = [m for size in order for m in tries[size]]
        stacks = [np.stack([window(n, size) for n, _ in tries[size]]) for size in order]
        batch = _evaluate_tries(
            scene,
            stacks,
            np.array([r for _, r in members]),
            np.array([outcomes[n] for n, _ in members], dtype=np.float64),
            np.array([lines[n].rwt for n, _ in members], dtype=np.float64),
            np.array([lines[n].min_magnitude for n, _ in members], dtype=np.float64),
            np.array([lines[n].own_width[jobs[n][1]] for n, _ in members], dtype=np.float64),
            params,
        )
        for b, (n, passed) in enumerate(
            zip([n for n, _ in members], np.any(batch.ok, axis=1).tolist(), strict=True)
        ):
            per_line.setdefault(n, []).append((batch, b, passed))

    if first_tries:
        evaluate(first_tries)
    for n, [(batch, b, passed)] in per_line.items():
        reference_size = int(batch.sizes[b])
        for size in range(
            reference_size - params.growth_window_step, 1, -params.growth_window_step
        ):
            if not passed:
                retries.setdefault(size, []).append((n, reference_size))
    if retries:
        evaluate(retries)
    offsets = catheter_offsets(params.catheter_max_offset)
    level = np.abs(offsets)
    decided = []  # (line, try, passed, predictions at its level)
    knn_jobs: list[tuple[_Tries, int, list[int]]] = []
    job_of: dict[int, int] = {}
    for n, candidates in per_line.items():
        batch, b, success = next((c for c in candidates if c[2]), candidates[-1])
        first = int(np.argmax(batch.ok[b] if success else batch.valid[b]))
        at_level = [c for c in np.nonzero(level == level[first])[0].tolist() if batch.valid[b, c]]
        needed = len(at_level) == 2 and (
            success or batch.code[b, at_level[0]] != batch.code[b, at_level[1]]
        )
        if needed:
            job_of[n] = len(knn_jobs)
            knn_jobs.append((batch, b, at_level))
        decided.append((n, batch, b, success, at_level))
    ranked = _knn_orders(scene, knn_jobs, params)
    for n, batch, b, success, at_level in decided:
        order, fractions = ([0, 1], [float("nan")] * 2) if n not in job_of else ranked[job_of[n]]
        visit = [at_level[o] for o in order] if len(at_level) == 2 else at_level
        if success:
            c = next(c for c in visit if batch.ok[b, c])
            fraction = fractions[at_level.index(c)] if n in job_of else float("nan")
            outcomes[n] = _accepted_step(batch, b, c, jobs[n][1], fraction, params)
        else:
            outcomes[n] = _blocked_try(batch, b, visit)
    return outcomes


def _accepted_step(batch: _Tries, b: int, c: int, end: int, fraction: float, params: Parameters):
    """The GrowthStep of catheter prediction ``c`` of try ``b`` and the pairs its border extension
    adds."""
    i, j = batch.pick[b, c]
    length = batch.lengths[b]
    new_pairs = np.concatenate(
        [batch.border_preds[0][b, i, :length], batch.border_preds[1][b, j, :length]], axis=1
    )
    new_centre = 0.5 * (new_pairs[:, 0:2] + new_pairs[:, 2:4])
    steps = np.diff(np.concatenate([batch.centre(b)[-1:], new_centre]), axis=0)
    grown = float(np.sum(np.linalg.norm(steps, axis=1)))
    b_offsets = np.arange(-params.border_max_offset, params.border_max_offset + 1)
    _, lo, hi = batch.ranges[b]
    step = GrowthStep(
        end=END_NAMES[end],
        window=int(batch.sizes[b]),
        length_px=grown,
        catheter_offset=int(catheter_offsets(params.catheter_max_offset)[c]),
        knn_line_fraction=fraction,
        disparity=float(batch.d_ext[b, c]),
        disparity_range=(float(lo), float(hi)),
        border_offsets=(int(b_offsets[i]), int(b_offsets[j])),
        width_predicted=float(batch.w_pred[b, c]),
        width_measured=float(batch.widths[b, i, j]),
        score=float(batch.score[b, c]),
        catheter_path=batch.paths[b, c, :length],
    )
    return step, new_pairs


def _blocked_try(batch: _Tries, b: int, visit: list[int]) -> _Blocked:
    """Why try ``b`` failed: the first border extension failure in the order tried, else the
    catheter's."""
    straight, size = batch.paths[b, -1, : batch.lengths[b]], int(batch.sizes[b])
    if visit:
        c = visit[0]
        if batch.code[b, c] == 4:
            measured, limit = float(batch.picked_width[b, c]), float(batch.width_limit[b, c])
            return _Blocked("border width", measured, limit, straight, size)
        return _Blocked(BORDER_FAILURES[int(batch.code[b, c])], 1, 0, straight, size)
    _, lo, hi = batch.ranges[b]
    if not batch.inside[b, -1]:
        return _Blocked("catheter leaves the image", 1, 0, straight, size)
    if batch.crossings[b, -1] > 0:
        return _Blocked("catheter edge crossings", float(batch.crossings[b, -1]), 0, straight, size)
    if not batch.has_far[b, -1]:
        return _Blocked("catheter disparity", float("nan"), lo, straight, size)
    d_ext, d_far = batch.d_ext[b, -1], batch.d_far[b, -1]
    worst = d_ext if not lo <= d_ext <= hi else d_far
    return _Blocked(
        "catheter disparity", float(worst), float(lo if worst < lo else hi), straight, size
    )


def grow_lines(
    lines: Sequence[LineCandidate],
    depth: DepthEstimate,
    features: FeatureExtraction,
    preprocessed: PreprocessedPair,
    params: Parameters,
    progress=None,
    cancel=None,
) -> Growing:
    """Grow every line at both extremes as far as the catheter allows (3.2.7).

    Needs ``depth.disparity`` (NaN invalid) and ``depth.max_disparity``,
    ``features.edge_map`` and ``features.gradient_magnitude``, and
    ``preprocessed.left_rgb``, ``focal_px`` and ``baseline``. Lines grow
    independently; each round takes one step at the start of every growing
    line, then one at the end (:func:`_grow_step`), as growing one line at a
    time would.
    """
    lines = tuple(lines)
    disparity = depth.disparity_map  # computed where read (pipeline.depth.LazyMap)
    max_d = (
        float(depth.max_disparity)
        if depth.max_disparity
        else float(np.nanmax(depth.disparity, initial=1.0))
    )
    scene = _Scene(
        disparity=disparity,
        edge_map=np.asarray(features.edge_map, dtype=bool),
        magnitude=np.asarray(features.gradient_magnitude, dtype=np.float32),
        rgb=np.asarray(preprocessed.left_rgb),
        focal_px=float(preprocessed.focal_px),
        baseline=float(preprocessed.baseline),
        max_disparity=max(max_d, 1e-6),
    )
    states = _start_growths(scene, lines, params)
    ends = max(2 * len(states), 1)
    while any(a for s in states for a in s.active):
        stopped = sum(not a for s in states for a in s.active)
        report(
            progress, stopped / ends, f"growing: {ends - stopped} line ends still growing", cancel
        )
        # a round: a step at every growing start, then at every growing end. An end whose window
        # the start's step cannot change (the line holds 2 M pairs already) steps in the same
        # batch; the others after the starts' steps, as in turn.
        early = [s for s in states if s.active[1] and (not s.active[0] or _ends_apart(s, params))]
        jobs = [(s, 0) for s in states if s.active[0]] + [(s, 1) for s in early]
        late = [(s, 1) for s in states if s.active[1] and not any(s is e for e in early)]
        for (state, end), outcome in zip(jobs, _grow_step(scene, jobs, params), strict=True):
            state.apply(end, outcome, params)
        if late:
            for (state, end), outcome in zip(late, _grow_step(scene, late, params), strict=True):
                state.apply(end, outcome, params)
    used = [line.id for line in lines] + [s for line in lines for s in line.source_ids]
    next_id = max(used, default=0) + 1
    out: list[LineCandidate] = []
    grown_px: list[tuple[int, float]] = []
    rejections: list[Rejection] = []
    records: list[GrowthRecord] = []
    for line, state in zip(lines, states, strict=True):
        steps, added = state.steps, state.added
        first, second = (
            float(sum(s.length_px for s in steps if s.end == END_NAMES[e])) for e in (0, 1)
        )
        per_end = (first, second)
        if steps:
            new_pts = np.concatenate(added)
            border1 = unique_points(
                np.concatenate([line.border1, np.rint(new_pts[:, 0:2])]).astype(np.int32)
            )
            border2 = unique_points(
                np.concatenate([line.border2, np.rint(new_pts[:, 2:4])]).astype(np.int32)
            )
            fit1, fit2 = fit_borders(border1, border2, params.parabola_angle_step)
            result = line_from_pairs(
                next_id, state.pairs, border1, border2, fit1, fit2, tuple(line.source_ids)
            )
            next_id += 1
        else:
            result = line
        out.append(result)
        grown_px.append((result.id, per_end[0] + per_end[1]))
        for e, stop in enumerate(state.stops):
            if stop is not None:
                tried = f" (smallest M tried {stop.window})" if stop.window else ""
                rejections.append(
                    Rejection(
                        STAGE,
                        "line end",
                        result.id,
                        stop.test,
                        float(stop.measured),
                        float(stop.limit),
                        np.rint(stop.pixels).astype(np.int32),
                        f"{END_NAMES[e]} of the line stopped{tried}",
                    )
                )
        records.append(
            GrowthRecord(
                line_id=line.id,
                new_id=result.id,
                grown_px=per_end,
                real_world_thickness=state.rwt,
                steps=tuple(steps),
                added_pairs=np.concatenate(added) if added else np.zeros((0, 4)),
            )
        )
    report(progress, 1.0, "growing done", cancel)
    return Growing(
        lines=tuple(out),
        grown_px=tuple(grown_px),
        rejections=tuple(rejections),
        records=tuple(records),
    )
