"""Energy line growing (3.2.7, Figure 92).

Each line grows at its two extremes in turn. One step at an extreme:

1. Catheter (3.2.7.1): a straight line fitted to the last ``M`` centre
   points (``M = min(growth_window, n/2)``) predicts ``M/2`` points; the
   prediction is fanned out by lateral offsets growing linearly to ``+-k``
   (Figure 93), ``k`` from ``catheter_max_offset`` down to 0. A prediction is
   valid when it stays in the image, crosses no edge pixel and its median
   disparity lies in the range of eq. 67-68. Two readings of the text:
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

When no prediction passes, ``M`` is reduced by ``growth_window_step`` and
the step is retried; at ``M < 2`` the extreme stops growing. A line stops
when both extremes have stopped. Lines shorter than ``growth_min_length``
do not grow (too few centre points to predict from). Each stop is kept as a
:class:`~pipeline.lines.Rejection` with subject ``"line end"`` naming the
test that blocked it (growing removes no line).
"""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np
from sklearn.neighbors import KDTree

from .lines import LineCandidate, Rejection, frozen_array
from .merging import fit_borders, line_from_pairs, ordered_pairs, sample_map, unique_points
from .parameters import Parameters
from .progress import report

STAGE = "growing"
END_NAMES = ("start", "end")
KNN_LEAF_SIZE = 30
"""Leaf size of the KNN's k-d tree (scikit-learn's KNeighborsClassifier default)."""


@dataclass(frozen=True)
class GrowthStep:
    """One accepted growth step at one extreme and what decided it."""

    end: str
    window: int                      # M used by the catheter and the border fits
    length_px: float                 # length added to the centre curve
    catheter_offset: int             # signed offset of the accepted catheter prediction
    knn_line_fraction: float         # share of its pixels the KNN called energy line (NaN: not scored)
    disparity: float                 # median disparity of the prediction, d_{n+1}
    disparity_range: tuple[float, float]  # eq. 68 bounds
    border_offsets: tuple[int, int]
    width_predicted: float           # eq. 70, px
    width_measured: float            # mean width of the chosen border pair, px
    score: float                     # eq. 72
    catheter_path: np.ndarray = field(default_factory=lambda: np.zeros((0, 2)))  # accepted prediction (x, y)

    def __post_init__(self) -> None:
        object.__setattr__(self, "catheter_path", frozen_array(self.catheter_path, np.float64).reshape(-1, 2))


@dataclass(frozen=True)
class GrowthRecord:
    """What growing did to one line: new id, length grown per extreme, steps and added pairs."""

    line_id: int
    new_id: int
    grown_px: tuple[float, float]    # at the start and at the end of the line
    real_world_thickness: float      # RWT of eq. 69, in the calibration's unit (NaN: no disparity)
    steps: tuple[GrowthStep, ...] = ()
    added_pairs: np.ndarray = field(default_factory=lambda: np.zeros((0, 4)))

    def __post_init__(self) -> None:
        object.__setattr__(self, "added_pairs", frozen_array(self.added_pairs, np.float64).reshape(-1, 4))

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


# ---------------------------------------------------------------- geometry
def straight_fit(points: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Total least-squares line through ordered points (extreme last).

    Returns the extreme projected on the line, the unit direction pointing
    out of the extreme, and the unit normal (direction rotated by +90 deg).
    """
    mean = points.mean(axis=0)
    _, _, vt = np.linalg.svd(points - mean, full_matrices=False)
    direction = vt[0]
    if np.dot(points[-1] - points[0], direction) < 0:
        direction = -direction
    normal = np.array([-direction[1], direction[0]])
    start = mean + np.dot(points[-1] - mean, direction) * direction
    return start, direction, normal


def fan_predictions(start, direction, normal, length: int, offsets: np.ndarray, fan_length: int | None = None) -> np.ndarray:
    """``length`` points predicted 1 px apart, each prediction's lateral offset growing linearly (Figure 93 / 96).

    Prediction ``c`` is ``start + t d + (offsets[c] t / fan_length) n``,
    ``t = 1..length``: the offset is reached ``fan_length`` px out (default
    ``length``), so a shortened prediction keeps the directions of the full
    one; shape ``(len(offsets), length, 2)``.
    """
    fan_length = length if fan_length is None else fan_length
    t = np.arange(1, length + 1, dtype=np.float64)
    lateral = np.asarray(offsets, dtype=np.float64)[:, None] * (t / fan_length)[None, :]
    return start + t[None, :, None] * direction + lateral[..., None] * normal


def edge_directions(edge_map: np.ndarray, col: np.ndarray, row: np.ndarray, radius: int = 2):
    """Local direction of the edge through each given edge pixel: principal axis of the edge pixels around it.

    Returns the angle (rad, undirected) and whether the edge pixels there
    have a clear direction (an isolated pixel or a blob has none).
    """
    h, w = edge_map.shape
    d = np.arange(-radius, radius + 1)
    dy, dx = np.meshgrid(d, d, indexing="ij")
    dx, dy = dx.ravel(), dy.ravel()
    cc, rr = col[:, None] + dx[None], row[:, None] + dy[None]
    ok = (cc >= 0) & (cc < w) & (rr >= 0) & (rr < h)
    weight = np.zeros(cc.shape)
    weight[ok] = edge_map[rr[ok], cc[ok]]
    # the weighted moment sums in one product (sums of small integers: exact in any order)
    sums = weight @ np.stack([np.ones(len(dx)), dx, dy, dx * dx, dy * dy, dx * dy], axis=1).astype(np.float64)
    n = sums[:, 0]
    mx, my = sums[:, 1] / n, sums[:, 2] / n
    cxx = sums[:, 3] / n - mx * mx
    cyy = sums[:, 4] / n - my * my
    cxy = sums[:, 5] / n - mx * my
    angle = 0.5 * np.arctan2(2 * cxy, cxx - cyy)
    spread = np.sqrt((cxx - cyy) ** 2 + 4 * cxy ** 2)                  # eigenvalue difference
    clear = (n >= 3) & (spread > 0.5 * (cxx + cyy))
    return angle, clear


def edge_crossings(edge_map: np.ndarray, start: np.ndarray, ends: np.ndarray,
                   parallel_angle: float = 0.0) -> tuple[np.ndarray, np.ndarray]:
    """Edge pixels that block the segments from ``start`` to each of ``ends``, and whether each stays inside.

    The segments are sampled every half pixel; a diagonal step between two
    samples counts as a crossing when both pixels beside it are edges (an
    8-connected edge passed through its corner). An edge pixel whose edge
    runs within ``parallel_angle`` of the segment does not block it: the
    centre of a line may hold an edge along it (the shading of a round
    conductor) as long as it "does not block the path" (3.2.7.1).
    """
    h, w = edge_map.shape
    lengths = np.linalg.norm(ends - start, axis=1)
    n = max(int(np.ceil(2 * lengths.max())), 1)
    f = np.arange(1, n + 1, dtype=np.float64) / n
    pts = start + f[None, :, None] * (ends - start)[:, None, :]          # (C, n, 2)
    col = np.rint(pts[..., 0]).astype(np.int64)
    row = np.rint(pts[..., 1]).astype(np.int64)
    inside = np.all((col >= 0) & (col < w) & (row >= 0) & (row < h), axis=1)
    col, row = np.minimum(np.maximum(col, 0), w - 1), np.minimum(np.maximum(row, 0), h - 1)
    hits = edge_map[row, col]
    c0 = np.concatenate([np.full((len(ends), 1), int(np.rint(start[0]))), col[:, :-1]], axis=1)
    r0 = np.concatenate([np.full((len(ends), 1), int(np.rint(start[1]))), row[:, :-1]], axis=1)
    c0, r0 = np.minimum(np.maximum(c0, 0), w - 1), np.minimum(np.maximum(r0, 0), h - 1)
    diagonal = (np.abs(col - c0) == 1) & (np.abs(row - r0) == 1)
    corner = diagonal & edge_map[r0, col] & edge_map[row, c0]
    if parallel_angle > 0 and np.any(hits):
        c, r = np.nonzero(hits)
        angle, clear = edge_directions(edge_map, col[c, r], row[c, r])
        seg = np.arctan2(ends[c, 1] - start[1], ends[c, 0] - start[0])
        diff = np.abs(np.mod(angle - seg + np.pi / 2, np.pi) - np.pi / 2)
        hits[c[clear & (diff <= parallel_angle)], r[clear & (diff <= parallel_angle)]] = False
    # a pixel visited by several consecutive samples counts once
    first = np.concatenate([np.ones((len(ends), 1), bool), (col[:, 1:] != col[:, :-1]) | (row[:, 1:] != row[:, :-1])], axis=1)
    return (hits & first).sum(axis=1) + corner.sum(axis=1), inside


def bilinear(image: np.ndarray, xy: np.ndarray) -> np.ndarray:
    """Bilinear samples of ``image`` at ``(x, y)`` (NaN outside), so sub-pixel border offsets are told apart."""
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
    """Row-wise 3-sample median filter, edges repeated (the median filter along a predicted border, 3.2.7.2).

    What ``scipy.ndimage.median_filter(values, size=(1, 3), mode="nearest")``
    returns, as three min/max operations: the filter's per-call setup cost
    more than the filtering of these short rows.
    """
    before = np.concatenate([values[:, :1], values[:, :-1]], axis=1)
    after = np.concatenate([values[:, 1:], values[:, -1:]], axis=1)
    return np.maximum(np.minimum(before, values), np.minimum(np.maximum(before, values), after))


def width_weight(predicted: float, measured: np.ndarray) -> np.ndarray:
    """K of eq. 71: 1 while the squared width error is at most 1 px^2, else its inverse."""
    sq = (predicted - np.asarray(measured, dtype=np.float64)) ** 2
    if not np.isfinite(predicted):
        return np.ones_like(sq)
    return np.where(sq <= 1.0, 1.0, 1.0 / np.maximum(sq, 1e-12))


def real_world_thickness(line_pairs: np.ndarray, disparity: np.ndarray, focal_px: float, baseline: float) -> float:
    """RWT of eq. 69: median of ``z w / f`` over the line's pairs, z from the centre disparity (z = f B / d)."""
    centre = 0.5 * (line_pairs[:, 0:2] + line_pairs[:, 2:4])
    width = np.linalg.norm(line_pairs[:, 0:2] - line_pairs[:, 2:4], axis=1)
    d = sample_map(disparity, centre)
    ok = np.isfinite(d) & (d > 0)
    if not np.any(ok):
        return float("nan")
    z = focal_px * baseline / d[ok]
    return float(np.median(z * width[ok] / focal_px))


# ---------------------------------------------------------------- one step
@dataclass
class _Scene:
    disparity: np.ndarray
    edge_map: np.ndarray
    magnitude: np.ndarray
    rgb: np.ndarray
    focal_px: float
    baseline: float
    max_disparity: float

    def features(self, xy: np.ndarray, fill_disparity: float) -> np.ndarray:
        """KNN features of 3.2.7.1 (column, row, R, G, B, disparity), each scaled to 0..1."""
        h, w = self.disparity.shape
        col = np.minimum(np.maximum(np.rint(xy[:, 0]).astype(np.int64), 0), w - 1)
        row = np.minimum(np.maximum(np.rint(xy[:, 1]).astype(np.int64), 0), h - 1)
        d = self.disparity[row, col].astype(np.float64)
        d = np.where(np.isfinite(d), d, fill_disparity)
        rgb = self.rgb[row, col].astype(np.float64) / 255.0
        return np.column_stack([col / max(w - 1, 1), row / max(h - 1, 1), rgb, d / self.max_disparity])


@dataclass(frozen=True)
class _Blocked:
    test: str
    measured: float
    limit: float
    pixels: np.ndarray
    window: int


def _knn_order(scene: _Scene, window: np.ndarray, centre: np.ndarray, normal: np.ndarray,
               paths: list[np.ndarray], d_n: float, params: Parameters) -> tuple[list[int], list[float]]:
    """Rank two valid catheter predictions by the pixels a KNN calls energy line (Figure 95, TABLE 2).

    Training: the last ``M`` centre points and their +-1 px lateral shifts
    (energy line), and points ``knn_outside_offset`` px beyond each border
    (other).
    """
    side1, side2 = window[:, 0:2], window[:, 2:4]
    outward = []
    for side in (side1, side2):
        vec = side - centre
        norm = np.linalg.norm(vec, axis=1, keepdims=True)
        outward.append(side + params.knn_outside_offset * vec / np.maximum(norm, 1e-9))
    line_pts = np.concatenate([centre, centre + normal, centre - normal])
    other_pts = np.concatenate(outward)
    train = scene.features(np.concatenate([line_pts, other_pts]), np.nan)
    labels = np.concatenate([np.ones(len(line_pts), int), np.zeros(len(other_pts), int)])
    keep = np.all(np.isfinite(train), axis=1)
    train, labels = train[keep], labels[keep]
    if labels.all() or not labels.any():
        return [0, 1], [float("nan"), float("nan")]
    test = scene.features(np.concatenate(paths), d_n)
    # the tree and query KNeighborsClassifier(algorithm="kd_tree", metric="euclidean") runs, without its
    # per-call input checks and thread pool (which cost more than the classification): predict_proba with
    # uniform weights is the share of the k nearest labelled energy line
    k = min(params.knn_neighbours, len(train))
    nearest = KDTree(train, leaf_size=KNN_LEAF_SIZE, metric="euclidean").query(test, k=k, return_distance=False)
    proba = np.count_nonzero(labels[nearest] == 1, axis=1) / k
    split = np.cumsum([0] + [len(p) for p in paths])
    parts = [proba[split[c]:split[c + 1]] for c in range(len(paths))]
    counts = [float(np.mean(part > 0.5)) for part in parts]
    probs = [float(np.sum(part)) for part in parts]
    order = sorted(range(len(paths)), key=lambda c: (-counts[c], -probs[c]))
    return order, counts


@dataclass(frozen=True)
class _BorderPredictions:
    """Both borders' fanned predictions at one window (3.2.7.2), shared by every catheter prediction tried."""

    offsets: np.ndarray
    preds: tuple[np.ndarray, np.ndarray]       # (O, L, 2) per border
    mags: tuple[np.ndarray, np.ndarray]        # mean median-filtered magnitude per offset, -inf if outside
    inside: tuple[np.ndarray, np.ndarray]
    extremes: tuple[np.ndarray, np.ndarray]    # each border's last window point
    centre_ext: np.ndarray                     # centre of the window's last pair
    widths: np.ndarray                         # (O1, O2) mean width of each pair of predictions


def _border_predictions(scene: _Scene, window: np.ndarray, length: int, fan_length: int,
                        params: Parameters) -> _BorderPredictions:
    """Each border predicted with offsets ``-k..k`` (Figure 96) and its gradient magnitudes along them."""
    offsets = np.arange(-params.border_max_offset, params.border_max_offset + 1)
    preds, mags, insides, extremes = [], [], [], []
    for side in (window[:, 0:2], window[:, 2:4]):
        start, direction, normal = straight_fit(side)
        pred = fan_predictions(start, direction, normal, length, offsets, fan_length)     # (O, L, 2)
        g = bilinear(scene.magnitude, pred.reshape(-1, 2)).reshape(pred.shape[:2])
        inside = np.all(np.isfinite(g), axis=1)
        g = median_of_three(np.where(np.isnan(g), 0.0, g))
        preds.append(pred)
        mags.append(np.where(inside, g.mean(axis=1), -np.inf))
        insides.append(inside)
        extremes.append(side[-1])
    widths = np.linalg.norm(preds[0][:, None] - preds[1][None, :], axis=3).mean(axis=2)   # (O1, O2)
    return _BorderPredictions(offsets, tuple(preds), tuple(mags), tuple(insides), tuple(extremes),
                              0.5 * (window[-1, 0:2] + window[-1, 2:4]), widths)


def _extend_borders(borders: _BorderPredictions, catheter: np.ndarray, cdir: np.ndarray, w_pred: float,
                    min_magnitude: float):
    """Best pair of border predictions (3.2.7.2, eq. 71-72) that keeps each border on its side of ``catheter``.

    Returns ``(pairs, offsets, width, score)``, or the reason no pair qualifies.
    """
    offsets, preds, mags, widths = borders.offsets, borders.preds, borders.mags, borders.widths
    sides_ok = []
    for pred, inside, extreme in zip(preds, borders.inside, borders.extremes):
        ref = np.sign(_cross(cdir, extreme - borders.centre_ext))
        lateral = _cross(cdir, pred - catheter[None])                        # (O, L)
        sides_ok.append(inside & np.all(lateral * ref > 0, axis=1) & (ref != 0))
    score = width_weight(w_pred, widths) * (mags[0][:, None] + mags[1][None, :])
    allowed = sides_ok[0][:, None] & sides_ok[1][None, :]
    if not np.any(allowed):
        inside_both = np.isfinite(mags[0])[:, None] & np.isfinite(mags[1])[None, :]
        return "borders cross the centre curve" if np.any(inside_both) else "borders leave the image"
    allowed &= 0.5 * (mags[0][:, None] + mags[1][None, :]) >= min_magnitude
    if not np.any(allowed):
        return "border magnitude"
    score = np.where(allowed, score, -np.inf)
    i, j = np.unravel_index(int(np.argmax(score)), score.shape)
    new_pairs = np.concatenate([preds[0][i], preds[1][j]], axis=1)
    return new_pairs, (int(offsets[i]), int(offsets[j])), float(widths[i, j]), float(score[i, j])


def _cross(a: np.ndarray, b: np.ndarray) -> np.ndarray:
    return a[0] * b[..., 1] - a[1] * b[..., 0]


def _disparity_range(scene: _Scene, pairs: np.ndarray, end: int, reference_size: int, params: Parameters):
    """``(d_n, lower, upper)`` of eq. 67-68 from the last ``M`` centre points, or why there is none."""
    reference = pairs[-reference_size:] if end == 1 else pairs[:reference_size][::-1]   # extreme last
    d_centre = sample_map(scene.disparity, 0.5 * (reference[:, 0:2] + reference[:, 2:4]))
    half = reference_size // 2
    (d_prev, d_n), has = _medians(np.stack([d_centre[:half], d_centre[half:2 * half]]))
    if not np.all(has):
        return _Blocked("centre disparity", float(np.sum(np.isfinite(d_centre))), 1, reference[:, 0:2], reference_size)
    delta = abs(d_n - d_prev)                                                   # eq. 67
    return float(d_n), float(d_n - delta - params.growth_disparity_tol), float(d_n + delta + params.growth_disparity_tol)


def _try_step(scene: _Scene, pairs: np.ndarray, end: int, window_size: int, reference_size: int,
              disparity_range: tuple[float, float, float], rwt: float, min_magnitude: float, params: Parameters):
    """One catheter + border extension at ``end`` with window ``M``: a GrowthStep and new pairs, or _Blocked.

    The previous disparities of eq. 67 come from the iteration's original
    window (``reference_size`` centre points) and the offsets keep the
    angles of its full-length prediction; a reduced ``M`` shortens the fits
    and the prediction only, so creeping up to an occluder cannot turn the
    occluder's own disparity into the reference, nor can short predictions
    turn the line sharply.
    """
    window = pairs[-window_size:] if end == 1 else pairs[:window_size][::-1]     # extreme last
    centre = 0.5 * (window[:, 0:2] + window[:, 2:4])
    length = window_size // 2
    start, direction, normal = straight_fit(centre)
    ks = np.arange(params.catheter_max_offset, 0, -1)
    offsets = np.concatenate([np.stack([ks, -ks], axis=1).reshape(-1), [0]])   # +k, -k, ..., 0
    fan_length = max(reference_size // 2, length)              # offsets keep the full prediction's angles
    paths = fan_predictions(start, direction, normal, length, offsets, fan_length)
    straight = paths[-1]

    d_n, lo, hi = disparity_range
    crossings, inside = edge_crossings(scene.edge_map, start, paths[:, -1], params.catheter_parallel_angle)
    d_path = sample_map(scene.disparity, paths.reshape(-1, 2)).reshape(paths.shape[:2])
    d_ext, has_d = _medians(d_path)
    d_far, has_far = _medians(d_path[:, length // 2:])
    in_range = has_d & has_far & (d_ext >= lo) & (d_ext <= hi) & (d_far >= lo) & (d_far <= hi)
    valid = inside & (crossings == 0) & in_range

    border_failure = ""
    borders = None
    for k in range(params.catheter_max_offset, -1, -1):
        idx = [c for c in range(len(offsets)) if abs(offsets[c]) == k and valid[c]]
        if not idx:
            continue
        fractions = {c: float("nan") for c in idx}
        if len(idx) == 2:
            order, counts = _knn_order(scene, window, centre, normal, [paths[c] for c in idx], d_n, params)
            fractions = {idx[o]: counts[o] for o in range(2)}
            idx = [idx[o] for o in order]
        for c in idx:
            z_ext = scene.focal_px * scene.baseline / d_ext[c] if d_ext[c] > 0 else np.nan
            w_pred = rwt * scene.focal_px / z_ext                                   # eq. 70
            if borders is None:
                borders = _border_predictions(scene, window, length, fan_length, params)
            ext = _extend_borders(borders, paths[c], direction, w_pred, min_magnitude)
            if isinstance(ext, str):
                border_failure = border_failure or ext
                continue
            new_pairs, border_offsets, width, score = ext
            new_centre = 0.5 * (new_pairs[:, 0:2] + new_pairs[:, 2:4])
            grown = float(np.sum(np.linalg.norm(np.diff(np.concatenate([centre[-1:], new_centre]), axis=0), axis=1)))
            step = GrowthStep(end=END_NAMES[end], window=window_size, length_px=grown,
                              catheter_offset=int(offsets[c]), knn_line_fraction=fractions[c],
                              disparity=float(d_ext[c]), disparity_range=(float(lo), float(hi)),
                              border_offsets=border_offsets, width_predicted=float(w_pred),
                              width_measured=width, score=score, catheter_path=paths[c])
            return step, new_pairs
    if border_failure:
        return _Blocked(border_failure, 1, 0, straight, window_size)
    if not inside[-1]:
        return _Blocked("catheter leaves the image", 1, 0, straight, window_size)
    if crossings[-1] > 0:
        return _Blocked("catheter edge crossings", float(crossings[-1]), 0, straight, window_size)
    if not has_far[-1]:
        return _Blocked("catheter disparity", float("nan"), lo, straight, window_size)
    worst = d_ext[-1] if not lo <= d_ext[-1] <= hi else d_far[-1]
    return _Blocked("catheter disparity", float(worst), float(lo if worst < lo else hi), straight, window_size)


def _medians(values: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Row medians over finite values, and which rows had any (NaN sorts last)."""
    values = np.sort(np.where(np.isfinite(values), values, np.nan), axis=1)
    n = np.sum(np.isfinite(values), axis=1)
    rows = np.arange(len(values))
    lo, hi = values[rows, np.maximum(n - 1, 0) // 2], values[rows, np.maximum(n, 1) // 2 - (n == 0)]
    med = np.where(n > 0, 0.5 * (lo + hi), np.nan)
    return med, n > 0


def _grow_one(scene: _Scene, line: LineCandidate, params: Parameters, cancel):
    """Alternate the extremes of one line until both stop; returns pairs, RWT, steps, added pairs, stops."""
    pairs = ordered_pairs(line)
    rwt = real_world_thickness(pairs, scene.disparity, scene.focal_px, scene.baseline)
    # the line's own borders set how strong an extended border must be
    own = bilinear(scene.magnitude, np.concatenate([pairs[:, 0:2], pairs[:, 2:4]]))
    min_magnitude = params.growth_min_border_magnitude * float(np.nanmedian(own)) if np.any(np.isfinite(own)) else 0.0
    steps: list[GrowthStep] = []
    added: list[np.ndarray] = []
    stops: list[_Blocked | None] = [None, None]
    iterations = [0, 0]
    active = [True, True]
    if line.length_px < params.growth_min_length:
        stop = _Blocked("line length", line.length_px, params.growth_min_length, pairs[:, 0:2], 0)
        return pairs, rwt, steps, added, [stop, stop]
    while any(active):
        for end in (0, 1):
            if not active[end]:
                continue
            if cancel is not None:
                cancel.raise_if_cancelled()
            reference_size = window_size = min(params.growth_window, len(pairs) // 2)
            outcome: _Blocked | tuple | None = None
            disparity_range = _disparity_range(scene, pairs, end, reference_size, params) if window_size >= 2 else None
            if isinstance(disparity_range, _Blocked):
                outcome, window_size = disparity_range, 0
            while window_size >= 2:
                outcome = _try_step(scene, pairs, end, window_size, reference_size, disparity_range, rwt,
                                    min_magnitude, params)
                if not isinstance(outcome, _Blocked):
                    break
                window_size -= params.growth_window_step
            if outcome is None:
                stops[end] = _Blocked("centre points", len(pairs), 4, pairs[:, 0:2], 0)
                active[end] = False
                continue
            if isinstance(outcome, _Blocked):
                stops[end] = outcome
                active[end] = False
                continue
            step, new_pairs = outcome
            pairs = np.concatenate([pairs, new_pairs]) if end == 1 else np.concatenate([new_pairs[::-1], pairs])
            steps.append(step)
            added.append(new_pairs)
            iterations[end] += 1
            if iterations[end] >= params.max_growth_iterations:
                stops[end] = _Blocked("growth iterations", iterations[end], params.max_growth_iterations,
                                      new_pairs[:, 0:2], step.window)
                active[end] = False
    return pairs, rwt, steps, added, stops


def grow_lines(lines, depth, features, preprocessed, params: Parameters, progress=None, cancel=None) -> Growing:
    """Grow every line at both extremes as far as the catheter allows (3.2.7).

    Needs ``depth.disparity`` (NaN invalid) and ``depth.max_disparity``,
    ``features.edge_map`` and ``features.gradient_magnitude``, and
    ``preprocessed.left_rgb``, ``focal_px`` and ``baseline``.
    """
    lines = tuple(lines)
    disparity = np.asarray(depth.disparity, dtype=np.float32)
    max_d = float(depth.max_disparity) if depth.max_disparity else float(np.nanmax(disparity, initial=1.0))
    scene = _Scene(disparity=disparity, edge_map=np.asarray(features.edge_map, dtype=bool),
                   magnitude=np.asarray(features.gradient_magnitude, dtype=np.float32),
                   rgb=np.asarray(preprocessed.left_rgb), focal_px=float(preprocessed.focal_px),
                   baseline=float(preprocessed.baseline), max_disparity=max(max_d, 1e-6))
    used = [line.id for line in lines] + [s for line in lines for s in line.source_ids]
    next_id = max(used, default=0) + 1
    out: list[LineCandidate] = []
    grown_px: list[tuple[int, float]] = []
    rejections: list[Rejection] = []
    records: list[GrowthRecord] = []
    for n, line in enumerate(lines):
        report(progress, n / max(len(lines), 1), f"growing line {n + 1} of {len(lines)}", cancel)
        pairs, rwt, steps, added, stops = _grow_one(scene, line, params, cancel)
        per_end = tuple(float(sum(s.length_px for s in steps if s.end == END_NAMES[e])) for e in (0, 1))
        if steps:
            new_pts = np.concatenate(added)
            border1 = unique_points(np.concatenate([line.border1, np.rint(new_pts[:, 0:2])]).astype(np.int32))
            border2 = unique_points(np.concatenate([line.border2, np.rint(new_pts[:, 2:4])]).astype(np.int32))
            fit1, fit2 = fit_borders(border1, border2, params.parabola_angle_step)
            result = line_from_pairs(next_id, pairs, border1, border2, fit1, fit2, tuple(line.source_ids))
            next_id += 1
        else:
            result = line
        out.append(result)
        grown_px.append((result.id, per_end[0] + per_end[1]))
        for e, stop in enumerate(stops):
            if stop is not None:
                tried = f" (smallest M tried {stop.window})" if stop.window else ""
                rejections.append(Rejection(STAGE, "line end", result.id, stop.test, float(stop.measured),
                                            float(stop.limit), np.rint(stop.pixels).astype(np.int32),
                                            f"{END_NAMES[e]} of the line stopped{tried}"))
        records.append(GrowthRecord(
            line_id=line.id, new_id=result.id, grown_px=per_end, real_world_thickness=rwt, steps=tuple(steps),
            added_pairs=np.concatenate(added) if added else np.zeros((0, 4))))
    report(progress, 1.0, "growing done", cancel)
    return Growing(lines=tuple(out), grown_px=tuple(grown_px), rejections=tuple(rejections), records=tuple(records))
