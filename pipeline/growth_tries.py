"""One growth step's tries, batched (3.2.7.1-3.2.7.2): the catheter predictions and their edge
and disparity tests (eq. 67-68), the border extension scored by eq. 69-72, and the KNN that ranks
two valid catheter predictions (Figure 95, TABLE 2)."""

from __future__ import annotations

from dataclasses import dataclass
from typing import TYPE_CHECKING

import numpy as np

from .growth_geometry import (
    bilinear,
    edge_crossings,
    fan_predictions,
    median_of_three,
    straight_fits,
    width_weight,
)
from .merging import sample_map
from .parameters import Parameters

if TYPE_CHECKING:
    from .depth import LazyMap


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


def catheter_preference(offsets: np.ndarray, order: str) -> np.ndarray:
    """Indices of ``offsets`` in the order a step prefers them (3.2.7.1, ``catheter_order``).

    ``"widest"``: as tried, ``+k, -k`` first; ``"straightest"``: ``0`` first,
    then ``+1, -1`` and so on, so the line bends only as far as a wall makes it.
    """
    if order == "widest":
        return np.arange(len(offsets))
    return np.argsort(np.abs(offsets), kind="stable")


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


def _plane_ranges(planes: list, references: np.ndarray, params: Parameters) -> list:
    """``(d_n, lower, upper)`` of eq. 67-68 with ``d_n-1``, ``d_n`` read off each line's own
    disparity plane at the two halves of its last ``M`` pairs ``(G, M, 4)``, or why none.

    eq. 68's ``tol`` is 3 sigma of the line's own disparities about its
    plane (how closely this matcher follows this line), within
    ``growth_min_disparity_tol`` (half a pixel: a whole-pixel match's
    rounding) .. ``growth_disparity_tol``: a fixed 1 px lets a far line (a
    disparity of 1-2 px) run onto anything near its depth, such as the pole
    it hangs from.
    """
    size, half = references.shape[1], references.shape[1] // 2
    centres = 0.5 * (references[..., 0:2] + references[..., 2:4])
    halves = np.stack([centres[:, :half].mean(axis=1), centres[:, half : 2 * half].mean(axis=1)], 1)
    d_prev, d_n = np.array(
        [np.zeros(2) if p is None else p.at(h) for p, h in zip(planes, halves, strict=True)]
    ).T
    delta = np.abs(d_n - d_prev)  # eq. 67
    sigma = np.array([np.inf if p is None else p.sigma for p in planes])
    tol = np.minimum(
        params.growth_disparity_tol, np.maximum(3.0 * sigma, params.growth_min_disparity_tol)
    )
    return [
        _Blocked("centre disparity", 0, 3, references[g, :, 0:2], size)
        if plane is None
        else (
            float(d_n[g]),
            float(d_n[g] - delta[g] - tol[g]),
            float(d_n[g] + delta[g] + tol[g]),
        )
        for g, plane in enumerate(planes)
    ]
