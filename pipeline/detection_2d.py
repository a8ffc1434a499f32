"""2D energy line detection (3.2.3): pairs of smooth parallel borders in E_filtered.

For every component B1 of the filtered edge map, largest first (FIGURE 82):

1. fit a rotated parabola (3.2.3.1, :mod:`pipeline.curve_fit`) and validate
   it as a border (3.2.3.3): MSE <= ``max_fit_mse`` and
   ``|dv/du| < max_border_slope`` over the fitted interval;
2. search the parallel border (3.2.3.2): from each B1 pixel, in order along
   u, step along the normal of the fit (eq. 46-47) from ``min_offset`` to
   ``max_offset`` and stop at the first pixel of E_filtered that does not
   belong to B1 itself, also looking at the two neighbours that stop a
   diagonal edge from slipping through. Both sides of B1 are searched (the
   +-pi/2 of eq. 46); the side that gets further through the tests (then the
   larger B2) is kept. Consecutive matches whose offsets differ by at most 1
   form a cluster; neighbouring clusters are merged while a fit over both is
   a valid border; the biggest cluster is B2 and must have at least
   ``min_parallel_fraction`` of B1's pixels;
3. fit and validate B2 as a border;
4. validate the centre curve (midpoints of matched pixels): at most
   ``max_centre_edge_fraction`` of its pixels are edge pixels of Canny's map
   (other than the two borders' own pixels), and the mean absolute
   difference of the borders' first derivatives (eq. 48, B2's derivative
   taken in B1's rotated frame) is at most ``max_diff_curvature``.

A pair that passes is an energy line candidate. The text does not say what
happens when the B2 of a candidate is later taken as B1 itself; here a pair
whose B2 lies mostly (>= half of the matches) on the B1 of a larger, already
accepted candidate, and whose B1 lies mostly (>= half) within 1 px of that
candidate's B2, is that candidate seen from its other border and is recorded
as a duplicate rather than a second candidate.

Thin-wire ridges (not in the dissertation; ``ridge_sigma`` > 0) become candidates after the
border-pair ones (:mod:`pipeline.ridge_candidates`).

Everything is vectorised over all components: the fits through moments, the
normal search as (pixels, offsets) arrays, the clusters with run-length
logic, and the sequential cluster merging in lock-step over all borders.
:func:`detect_2d` runs the phases in turn: :func:`_fit_first_borders` (step 1),
:func:`_search_parallel_borders` (the normal search) and :func:`_biggest_clusters`
(clustering) of step 2, :func:`_check_second_borders` (B2 checks, step 3),
:func:`_test_centre_curves` (centre tests, step 4) and :func:`_collect_candidates`
(the side kept, duplicates, the candidates and rejections).
"""

from __future__ import annotations

from dataclasses import dataclass, field
from itertools import pairwise
from typing import TYPE_CHECKING, NamedTuple

import numpy as np

from .curve_fit import (
    GroupFits,
    MomentFrame,
    fit_groups,
    fit_moments,
    point_moments,
    rotation_table,
)
from .errors import InputError
from .lines import BorderFit, LineCandidate, Rejection, frozen_array
from .parameters import Parameters
from .progress import report
from .ridge_candidates import ridge_candidates
from .stages import Stage

if TYPE_CHECKING:
    from .feature_extraction import FeatureExtraction

STAGE = Stage.DETECTION_2D
TEST_B1_MSE = "B1 fit mean squared error (px^2)"
TEST_B1_SLOPE = "B1 largest |dv/du|"
TEST_PARALLEL = "parallel border size |B2|/|B1|"
TEST_B2_MSE = "B2 fit mean squared error (px^2)"
TEST_B2_SLOPE = "B2 largest |dv/du|"
TEST_CENTRE_EDGES = "edge pixels on the centre curve (fraction)"
TEST_DIFF = "mean |dB1 - dB2| (eq. 48)"
TEST_DUPLICATE = "pixels within 1 px of B2 of the larger candidate it pairs with (fraction)"

# how far a (component, side) got: failed the parallel size, the B2 fit, the centre edges, eq. 48,
# or passed
_FAIL_PARALLEL, _FAIL_B2, _FAIL_CENTRE, _FAIL_DIFF, _PASSED = range(5)
_OFFSET_BLOCK = 5


@dataclass(frozen=True)
class Detection2D:
    """Result of 3.2.3.

    ``candidates`` are the accepted border pairs (ids 1..n in the order
    found, largest B1 first), then the ridge candidates, and
    ``candidate_components`` the label of each one's B1 in
    ``features.labels`` (a ridge candidate: minus the smallest label in
    ``features.ridge_labels`` of the pieces it joins); ``rejections``
    one record per component that did not become a candidate, with the test
    that stopped it (``subject_id`` = its label in ``features.labels``;
    ``pixels`` = B1's pixels, followed by B2's when a pair was tested;
    subject ``"ridge"``: joined ridge pieces, named as a ridge candidate is).
    Every component's B1 fit is kept (``fit_*[label - 1]``, for drawing;
    :meth:`border_fit` gives it as a :class:`~pipeline.lines.BorderFit`).
    """

    candidates: tuple[LineCandidate, ...]
    rejections: tuple[Rejection, ...]
    image_shape: tuple[int, int]
    candidate_components: tuple[int, ...] = ()
    fit_angle: np.ndarray = field(default_factory=lambda: np.zeros(0))
    fit_coefficients: np.ndarray = field(default_factory=lambda: np.zeros((0, 3)))
    fit_mse: np.ndarray = field(default_factory=lambda: np.zeros(0))
    fit_u_range: np.ndarray = field(default_factory=lambda: np.zeros((0, 2)))
    fit_max_abs_slope: np.ndarray = field(default_factory=lambda: np.zeros(0))

    @property
    def lines(self) -> tuple[LineCandidate, ...]:
        """The candidates (pipeline.stages.LineStageResult)."""
        return self.candidates

    def border_fit(self, label: int) -> BorderFit:
        """The rotated parabola fitted to component ``label`` as B1 (3.2.3.1)."""
        k = label - 1
        c0, c1, c2 = (float(a) for a in self.fit_coefficients[k])
        return BorderFit(
            float(self.fit_angle[k]),
            (c0, c1, c2),
            float(self.fit_mse[k]),
            (float(self.fit_u_range[k, 0]), float(self.fit_u_range[k, 1])),
        )

    def rejection_of(self, label: int) -> Rejection | None:
        for r in self.rejections:
            if r.subject_id == label:
                return r
        return None


def edge_neighbourhood(edge_flat: np.ndarray, row_length: int) -> np.ndarray:
    """Each pixel's edge flag and its four neighbours' as bits (uint8; see :data:`_BIT_OF_STEP`)
    of a padded, flattened edge map, so one read gives the normal search all three pixels it looks
    at (the outermost row and column on each side read as 0)."""
    edge = edge_flat.view(np.uint8)
    code = edge.copy()
    inner = code[row_length : len(edge) - row_length]
    shifted = np.empty_like(inner)
    for step, bit in _BIT_OF_STEP.items():
        if step:
            shift = (step // 2) * row_length if abs(step) == 2 else step
            neighbour = edge[row_length + shift : len(edge) - row_length + shift]
            inner |= np.left_shift(neighbour, bit, out=shifted)
    return code


# the bit of the neighbour at +1 / -1 pixel (dx) or row (2 / -2) in edge_neighbourhood's codes
_BIT_OF_STEP = {0: 0, 1: 1, -1: 2, 2: 3, -2: 4}


def _normal_search(x, y, own, theta, side, code, label_flat, row_length, pad, offsets):
    """First edge pixel along the normal (eq. 47), with the two diagonal guards (3.2.3.2).

    ``code`` is :func:`edge_neighbourhood` of E_filtered and ``label_flat`` the
    labels, both padded by ``pad`` and flattened (rows of ``row_length``). At
    each offset the pixel on the normal, then ``(X - sign(cos), Y)`` and
    ``(X, Y - sign(sin))`` are looked at; edge pixels of B1 itself (label
    ``own``) do not count. Offsets are tried in blocks; only pixels without a
    match go on to the next block. Returns the offset index of the match (-1:
    none) and its pixel.
    """
    m = len(x)
    found = np.full(m, -1, np.int64)
    mx = np.zeros(m, np.int64)
    my = np.zeros(m, np.int64)
    dx_all = side * np.cos(theta)
    dy_all = side * np.sin(theta)
    sx_all = np.sign(dx_all).astype(np.int32)
    sy_all = np.sign(dy_all).astype(np.int32)
    base_all = ((y + pad) * row_length + x + pad).astype(np.int32)
    # the bits of the two guards, (X - sx, Y) and (X, Y - sy), in each pixel's code
    bit1_all = np.array([1 << _BIT_OF_STEP[k] for k in (-1, 0, 1)], np.uint8)[1 - sx_all]
    bit2_all = np.array([1 << _BIT_OF_STEP[2 * k] for k in (-1, 0, 1)], np.uint8)[1 - sy_all]
    row_length = np.int32(row_length)
    remaining = np.arange(m)
    block_buffer = np.empty(m * _OFFSET_BLOCK)
    for lo in range(0, offsets.shape[1], _OFFSET_BLOCK):
        if not len(remaining):
            break
        block = offsets[:, lo : lo + _OFFSET_BLOCK]
        r = remaining
        step = block_buffer[: len(r) * block.shape[1]].reshape(len(r), block.shape[1])
        ox, oy = (_rounded_product(d[r], block, step) for d in (dx_all, dy_all))
        main = np.multiply(oy, row_length)
        main += base_all[r, None]
        main += ox
        # the three pixels' bits (main, guard 1, guard 2) of each pixel and offset; a bit is
        # cleared where the edge met is B1's own
        bit1, bit2 = bit1_all[r], bit2_all[r]
        looked = code[main]
        looked &= (bit1 | bit2 | 1)[:, None]
        sx, sy_row = sx_all[r], sy_all[r] * row_length

        def first_hit(rows, looked=looked, main=main, bit1=bit1, sx=sx, sy_row=sy_row):
            h = looked[rows] != 0
            f = np.argmax(h, 1)
            bits = looked[rows, f]
            w = np.where(bits & 1, 0, np.where(bits & bit1[rows], 1, 2))
            at = main[rows, f] - np.where(w == 1, sx[rows], 0) - np.where(w == 2, sy_row[rows], 0)
            return h.any(1), f, w, at

        rows = np.nonzero(looked.any(1))[0]
        _, first, which, where = first_hit(rows)
        valid = np.ones(len(rows), bool)
        mine = np.nonzero(label_flat[where] == own[r[rows]])[0]
        while len(mine):  # the first edge met is B1 itself: drop it and look on in these rows
            rm = rows[mine]
            met = np.where(which[mine] == 0, 1, np.where(which[mine] == 1, bit1[rm], bit2[rm]))
            looked[rm, first[mine]] &= ~met.astype(np.uint8)
            has, first[mine], which[mine], where[mine] = first_hit(rm)
            valid[mine[~has]] = False
            mine = mine[has & (label_flat[where[mine]] == own[r[rows[mine]]])]
        rows, first, which = rows[valid], first[valid], which[valid]
        rg = r[rows]
        found[rg] = lo + first
        mx[rg] = x[rg] + ox[rows, first] - np.where(which == 1, sx_all[rg], 0)
        my[rg] = y[rg] + oy[rows, first] - np.where(which == 2, sy_all[rg], 0)
        keep = np.ones(len(r), bool)
        keep[rows] = False
        remaining = r[keep]
    return found, mx, my


def _rounded_product(d: np.ndarray, block: np.ndarray, out: np.ndarray) -> np.ndarray:
    """``floor(d[:, None] * block + 0.5)`` as int32, computed in ``out`` (float64, reused)."""
    np.multiply(d[:, None], block, out=out)
    out += 0.5
    return np.floor(out, out=out).astype(np.int32)


def _merge_clusters(
    cluster_group, cluster_moments, first_xy, last_xy, frame, group_label, params, table, cancel
):
    """Merge neighbouring clusters while a fit over both is a valid border (3.2.3.2); returns run
    ids."""
    n_clusters = len(cluster_group)
    run = np.arange(n_clusters)
    if n_clusters == 0:
        return run
    starts = np.nonzero(np.r_[True, cluster_group[1:] != cluster_group[:-1]])[0]
    counts = np.diff(np.r_[starts, n_clusters])
    current = cluster_moments[starts].copy()
    run_first = first_xy[starts].copy()
    centre = frame.centre[group_label[cluster_group[starts]]]
    scale = frame.scale[group_label[cluster_group[starts]]]
    for t in range(1, int(counts.max())):
        if cancel is not None:
            cancel.raise_if_cancelled()
        active = np.nonzero(counts > t)[0]
        c = starts[active] + t
        union = current[active] + cluster_moments[c]
        best, coef, residual = fit_moments(union, table)
        sc = scale[active]
        mse = residual * sc**2 / np.maximum(union[:, 0], 1.0)
        a = table.angles[best]
        cos, sin = np.cos(a), np.sin(a)
        slope = []
        for p in (run_first[active], last_xy[c]):
            u = ((p[:, 0] - centre[active, 0]) * cos + (p[:, 1] - centre[active, 1]) * sin) / sc
            slope.append(np.abs(coef[:, 1] + 2 * coef[:, 2] * u))
        ok = (mse <= params.max_fit_mse) & (
            np.maximum(slope[0], slope[1]) < params.max_border_slope
        )
        run[c[ok]] = run[c[ok] - 1]
        current[active[ok]] = union[ok]
        fresh = active[~ok]
        current[fresh] = cluster_moments[c[~ok]]
        run_first[fresh] = first_xy[c[~ok]]
    return run


class _Matches(NamedTuple):
    """Parallel-border matches (3.2.3.2), one per B1 pixel and side, sorted by group then B1 pixel.

    ``group`` = 2 * component + side index (0: +pi/2, 1: -pi/2 of eq. 46);
    ``b1`` indexes :attr:`_FirstBorders.x` / ``y`` (the B1 pixel searched
    from); ``x``, ``y`` the matched edge pixel.
    """

    group: np.ndarray
    b1: np.ndarray
    x: np.ndarray
    y: np.ndarray

    def take(self, index: np.ndarray) -> _Matches:
        """The matches at ``index`` (a mask or indices)."""
        return _Matches(*(column[index] for column in self))


@dataclass(frozen=True)
class _FirstBorders:
    """Every component fitted as B1 (3.2.3.1) and validated (3.2.3.3); valid pixels along u."""

    fits: GroupFits
    mse_ok: np.ndarray  # per component
    valid: np.ndarray  # per component: MSE and slope within the limits
    frame: MomentFrame  # each component's moment frame (for the cluster fits)
    pixels: list[np.ndarray]  # per component: its (x, y) pixels in order along u (int32)
    x: np.ndarray  # the valid components' pixels in order along u
    y: np.ndarray
    component: np.ndarray
    u: np.ndarray

    @property
    def n_groups(self) -> int:
        return 2 * len(self.fits.count)

    @property
    def group_size(self) -> np.ndarray:
        """|B1| of each group's component."""
        return self.fits.count[np.arange(self.n_groups) // 2]


@dataclass(frozen=True)
class _SecondBorders:
    """Each group's B2 (its biggest cluster, 3.2.3.2), its size and its border checks (3.2.3.3)."""

    count: np.ndarray  # per group: matches in the chosen cluster (|B2|)
    ratio: np.ndarray  # |B2| / |B1|
    keys: np.ndarray  # the distinct B2 pixels as sorted (group, y, x) keys ...
    first_match: np.ndarray  # ... and the first match that reached each
    parallel_ok: np.ndarray  # per group: enough of B1 found B2, and B2 has >= 3 pixels
    compact: np.ndarray  # per group: its index in ``fits`` (-1: not fitted)
    fits: GroupFits
    mse_ok: np.ndarray  # per fitted B2
    valid: np.ndarray  # per group: parallel_ok and B2 a valid border


@dataclass(frozen=True)
class _CentreTests:
    """The centred curve of each group's pairs: its edge pixels and eq. 48 (3.2.3.3)."""

    count: np.ndarray  # per group: distinct centre pixels
    edges: np.ndarray  # of which edge pixels other than the borders'
    fraction: np.ndarray
    edges_ok: np.ndarray
    diff: np.ndarray  # mean |dB1 - dB2|
    diff_ok: np.ndarray


class _Verdict(NamedTuple):
    """What the tests measured on one component (and the side kept), as Python scalars."""

    valid: bool
    mse_ok: bool
    mse: float
    slope: float
    size: int
    group: int
    reached: int  # _FAIL_PARALLEL .. _PASSED
    qualifies: bool
    ratio: float
    matched: int
    b2_mse: float
    b2_slope: float
    b2_mse_ok: bool
    centre_fraction: float
    centre_edges: float
    centre_count: int
    diff: float
    b2_label: int
    b2_share: float


def detect_2d(
    features: FeatureExtraction, params: Parameters, progress=None, cancel=None
) -> Detection2D:
    """2D energy line detection of 3.2.3 on a
    :class:`~pipeline.feature_extraction.FeatureExtraction`."""
    labels = np.asarray(features.labels)
    if labels.ndim != 2:
        raise InputError(f"2D detection needs a 2D label image, got shape {labels.shape}")
    height, width = labels.shape
    n_labels = int(labels.max(initial=0))
    report(progress, 0.0, "fitting borders", cancel)
    if n_labels == 0:
        return Detection2D((), (), (height, width))
    first = _fit_first_borders(labels, n_labels, params)
    report(progress, 0.2, "searching parallel borders", cancel)
    matches, matched, qualifies = _search_parallel_borders(first, labels, params)
    report(progress, 0.45, "clustering parallel matches", cancel)
    matches = _biggest_clusters(matches, first, params, cancel)
    report(progress, 0.6, "validating parallel borders", cancel)
    second = _check_second_borders(matches, first, qualifies, labels.shape, params)
    centre = _test_centre_curves(matches, first, second, features.edge_map_initial, labels, params)
    # how far each group got (_FAIL_PARALLEL .. _PASSED): a test is passed only after those before
    reached = (
        _FAIL_PARALLEL
        + second.parallel_ok.astype(np.int8)
        + second.valid
        + centre.edges_ok
        + centre.diff_ok
    )
    report(progress, 0.8, "collecting candidates", cancel)
    candidates, rejections, components = _collect_candidates(
        first, matches, second, centre, reached, matched, qualifies, labels, params
    )
    if features.ridge_labels is not None and features.ridge_labels.any():
        report(progress, 0.9, "ridge candidates", cancel)
        ridge, ridge_rejections, ridge_labels = ridge_candidates(features, candidates, params)
        candidates += ridge
        rejections += ridge_rejections
        components += tuple(-label for label in ridge_labels)
    report(progress, 1.0, f"{len(candidates)} candidates", cancel)
    fits1 = first.fits
    return Detection2D(
        candidates,
        rejections,
        (height, width),
        components,
        frozen_array(fits1.angle),
        frozen_array(fits1.coefficients),
        frozen_array(fits1.mse),
        frozen_array(fits1.u_range),
        frozen_array(fits1.max_abs_slope),
    )


def _fit_first_borders(labels: np.ndarray, n_labels: int, params: Parameters) -> _FirstBorders:
    """Fit every component as B1 (3.2.3.1), validate it (3.2.3.3) and order its pixels along u."""
    ys, xs = np.nonzero(labels)
    comp = labels[ys, xs].astype(np.int64) - 1
    xy = np.stack([xs, ys], 1).astype(np.float64)
    fits = fit_groups(xy, comp, n_labels, params.parabola_angle_step)
    mse_ok = fits.mse <= params.max_fit_mse
    valid = mse_ok & (fits.max_abs_slope < params.max_border_slope)
    alpha = fits.angle[comp]
    u = xs * np.cos(alpha) + ys * np.sin(alpha)
    order_all = np.lexsort((u, comp))  # by component, then along its curve
    all_start = np.searchsorted(comp[order_all], np.arange(n_labels + 1)).tolist()
    all_xy = np.stack([xs[order_all], ys[order_all]], 1).astype(np.int32)
    pixels = [all_xy[a:e] for a, e in pairwise(all_start)]
    order = order_all[valid[comp[order_all]]]
    return _FirstBorders(
        fits,
        mse_ok,
        valid,
        fits.frame,  # group_frame of these points, as fit_groups took them
        pixels,
        xs[order].astype(np.int64),
        ys[order].astype(np.int64),
        comp[order],
        u[order],
    )


def _search_parallel_borders(
    first: _FirstBorders, labels: np.ndarray, params: Parameters
) -> tuple[_Matches, np.ndarray, np.ndarray]:
    """The normal search (eq. 46-47) on both sides of every valid B1.

    Returns the matches of the groups where at least ``min_parallel_fraction``
    of B1 found an edge, each group's number of matches, and that test.
    """
    fits = first.fits
    a1, a2 = fits.coefficients[first.component, 1], fits.coefficients[first.component, 2]
    theta = np.arctan(a1 + 2 * a2 * first.u) + fits.angle[first.component] + np.pi / 2
    offsets = np.arange(params.min_offset, params.max_offset + 1, dtype=np.float64)[None, :]
    pad = params.max_offset + 2
    labels_padded = np.pad(labels, pad)
    label_flat = labels_padded.ravel()
    own = first.component + 1
    code = edge_neighbourhood(label_flat > 0, labels_padded.shape[1])
    sides = []
    for side_index, side in enumerate((1.0, -1.0)):
        found, mx, my = _normal_search(
            first.x,
            first.y,
            own,
            theta,
            side,
            code,
            label_flat,
            labels_padded.shape[1],
            pad,
            offsets,
        )
        hit = np.nonzero(found >= 0)[0]
        sides.append(_Matches(2 * first.component[hit] + side_index, hit, mx[hit], my[hit]))
    matches = _Matches(*(np.concatenate(columns) for columns in zip(*sides, strict=True)))
    matches = matches.take(np.lexsort((matches.b1, matches.group)))
    matched = np.bincount(matches.group, minlength=first.n_groups)
    qualifies = matched >= params.min_parallel_fraction * first.group_size
    return matches.take(qualifies[matches.group]), matched, qualifies


def _biggest_clusters(
    matches: _Matches, first: _FirstBorders, params: Parameters, cancel
) -> _Matches:
    """The matches of each group's biggest cluster (3.2.3.2).

    Clusters are consecutive matches whose offsets differ by at most 1 px,
    merged while the union fits. The offset is measured as the distance B1 ->
    match: along a diagonal normal the search reaches only diagonal pixels, so
    consecutive offset indices can be sqrt(2) px apart and one pixel step of
    the border changes the index by 2 (a 45 degree line would fall apart into
    one-match clusters). A step of up to one diagonal pixel (sqrt 2) keeps the
    cluster.
    """
    g = matches.group
    distance = np.hypot(matches.x - first.x[matches.b1], matches.y - first.y[matches.b1])
    new_cluster = np.r_[True, (g[1:] != g[:-1]) | (np.abs(np.diff(distance)) > 1.5)][: len(g)]
    cluster = np.cumsum(new_cluster) - 1
    n_clusters = int(cluster[-1]) + 1 if len(cluster) else 0
    cluster_start = np.nonzero(new_cluster)[0]
    cluster_end = np.r_[cluster_start[1:], len(g)][: len(cluster_start)] - 1
    cluster_group = g[cluster_start]
    match_xy = np.stack([matches.x, matches.y], 1).astype(np.float64)
    moments = point_moments(match_xy, cluster, n_clusters, first.frame, frame_index=g // 2)
    table = rotation_table(params.parabola_angle_step)
    run = _merge_clusters(
        cluster_group,
        moments,
        match_xy[cluster_start],
        match_xy[cluster_end],
        first.frame,
        np.arange(first.n_groups) // 2,
        params,
        table,
        cancel,
    )
    run_size = np.bincount(run[cluster], minlength=n_clusters)
    # the biggest run of each group (first on ties); a run's id is the id of its first cluster
    runs = np.nonzero(run == np.arange(n_clusters))[0]
    best_run = np.full(first.n_groups, -1, np.int64)
    if len(runs):
        r = runs[np.lexsort((runs, -run_size[runs], cluster_group[runs]))]
        is_first = np.r_[True, cluster_group[r][1:] != cluster_group[r][:-1]]
        best_run[cluster_group[r][is_first]] = r[is_first]
    return matches.take(run[cluster] == best_run[g])


def _check_second_borders(
    matches: _Matches,
    first: _FirstBorders,
    qualifies: np.ndarray,
    shape: tuple[int, int],
    params: Parameters,
) -> _SecondBorders:
    """|B2| against |B1|, then B2 fitted and validated as a border (3.2.3.3).

    |B2| = the matches in the chosen cluster (one per B1 pixel; a B2 pixel may
    match two B1 pixels where B1 is a 4-connected staircase and B2 a diagonal
    one); B2's pixels are the distinct ones.
    """
    height, width = shape
    n_groups = first.n_groups
    g = matches.group
    count = np.bincount(g, minlength=n_groups)
    ratio = count / np.maximum(first.group_size, 1)
    keys, first_match = np.unique((g * height + matches.y) * width + matches.x, return_index=True)
    key_group = g[first_match]
    parallel_ok = (
        qualifies
        & (ratio >= params.min_parallel_fraction)
        & (np.bincount(key_group, minlength=n_groups) >= 3)
    )
    fitted = parallel_ok[key_group]
    b2_groups = np.nonzero(parallel_ok)[0]
    compact = np.full(n_groups, -1, np.int64)
    compact[b2_groups] = np.arange(len(b2_groups))
    b2_xy = np.stack([matches.x[first_match][fitted], matches.y[first_match][fitted]], 1)
    b2_xy = b2_xy.astype(np.float64)
    fits = fit_groups(b2_xy, compact[key_group[fitted]], len(b2_groups), params.parabola_angle_step)
    mse_ok = fits.mse <= params.max_fit_mse
    valid = np.zeros(n_groups, bool)
    valid[b2_groups] = mse_ok & (fits.max_abs_slope < params.max_border_slope)
    return _SecondBorders(
        count, ratio, keys, first_match, parallel_ok, compact, fits, mse_ok, valid
    )


def _test_centre_curves(
    matches: _Matches,
    first: _FirstBorders,
    second: _SecondBorders,
    edge_map,
    labels: np.ndarray,
    params: Parameters,
) -> _CentreTests:
    """The centre curve's edge pixels and eq. 48, on the groups whose B2 is a valid border."""
    height, width = labels.shape
    n_groups = first.n_groups
    pairs = matches.take(second.valid[matches.group])
    pg = pairs.group
    cx = np.floor((first.x[pairs.b1] + pairs.x) / 2 + 0.5).astype(np.int64)
    cy = np.floor((first.y[pairs.b1] + pairs.y) / 2 + 0.5).astype(np.int64)
    centre_keys, centre_first = np.unique((pg * height + cy) * width + cx, return_index=True)
    cg, ccx, ccy = pg[centre_first], cx[centre_first], cy[centre_first]
    on_edge = np.asarray(edge_map)[ccy, ccx] & (labels[ccy, ccx] != cg // 2 + 1)
    b2_keys = second.keys[second.valid[matches.group[second.first_match]]]  # sorted
    at = np.minimum(np.searchsorted(b2_keys, centre_keys), max(len(b2_keys) - 1, 0))
    if len(b2_keys):
        on_edge &= b2_keys[at] != centre_keys  # B2's own pixels do not count
    count = np.bincount(cg, minlength=n_groups)
    edges = np.bincount(cg, on_edge.astype(np.float64), minlength=n_groups)
    fraction = edges / np.maximum(count, 1)
    edges_ok = second.valid & (fraction <= params.max_centre_edge_fraction)
    # eq. 48: B2's derivative taken in B1's rotated frame
    fits1, fits2 = first.fits, second.fits
    comp_of_pair = pg // 2
    c2 = second.compact[pg]
    a1 = fits1.coefficients[comp_of_pair]
    d1 = a1[:, 1] + 2 * a1[:, 2] * first.u[pairs.b1]
    alpha2 = fits2.angle[c2]
    u2 = pairs.x * np.cos(alpha2) + pairs.y * np.sin(alpha2)
    phi2 = alpha2 + np.arctan(fits2.coefficients[c2, 1] + 2 * fits2.coefficients[c2, 2] * u2)
    d2 = np.tan(phi2 - fits1.angle[comp_of_pair])
    diff = np.bincount(pg, np.abs(d1 - d2), minlength=n_groups) / np.maximum(
        np.bincount(pg, minlength=n_groups), 1
    )
    diff_ok = edges_ok & (diff <= params.max_diff_curvature)
    return _CentreTests(count, edges, fraction, edges_ok, diff, diff_ok)


def _b2_owners(matches: _Matches, count: np.ndarray, n_labels: int, labels: np.ndarray):
    """The component most of each group's B2 lies on, and its share of the group's matches."""
    n_groups = len(count)
    pair_label = labels[matches.y, matches.x].astype(np.int64)
    pl_key, pl_count = np.unique(matches.group * (n_labels + 1) + pair_label, return_counts=True)
    pl_group, pl_label = np.divmod(pl_key, n_labels + 1)
    o = np.lexsort((-pl_count, pl_group))
    top = o[np.r_[True, pl_group[o][1:] != pl_group[o][:-1]]] if len(o) else o
    label = np.zeros(n_groups, np.int64)
    share = np.zeros(n_groups)
    label[pl_group[top]] = pl_label[top]
    share[pl_group[top]] = pl_count[top] / np.maximum(count[pl_group[top]], 1)
    return label, share


def _verdicts(
    first: _FirstBorders,
    second: _SecondBorders,
    centre: _CentreTests,
    reached: np.ndarray,
    best_group: np.ndarray,
    matched: np.ndarray,
    qualifies: np.ndarray,
    b2_label: np.ndarray,
    b2_share: np.ndarray,
) -> list[_Verdict]:
    """One :class:`_Verdict` per component, for its kept side."""
    g = best_group
    fitted = second.compact[g]  # -1 (not fitted) picks the appended placeholder
    b2_fit = (
        np.r_[second.fits.mse, np.nan][fitted],
        np.r_[second.fits.max_abs_slope, np.nan][fitted],
        np.r_[second.mse_ok, False][fitted],
    )
    columns = (
        first.valid,
        first.mse_ok,
        first.fits.mse,
        first.fits.max_abs_slope,
        first.fits.count,
        g,
        reached[g],
        qualifies[g],
        second.ratio[g],
        matched[g],
        *b2_fit,
        centre.fraction[g],
        centre.edges[g],
        centre.count[g],
        centre.diff[g],
        b2_label[g],
        b2_share[g],
    )
    return [
        _Verdict(*row)
        for row in zip(*(np.asarray(column).tolist() for column in columns), strict=True)
    ]


def _rejection(
    verdict: _Verdict, label: int, pix1: np.ndarray, pix2: np.ndarray, params: Parameters
) -> Rejection | None:
    """The first test of 3.2.3.2-3.2.3.3 the component failed on its kept side, or None."""
    t = verdict

    def failed(test: str, measured: float, limit: float, pixels: np.ndarray, detail: str = ""):
        return Rejection(STAGE, "component", label, test, measured, limit, pixels, detail)

    if not t.valid:
        if not t.mse_ok:
            return failed(TEST_B1_MSE, t.mse, params.max_fit_mse, pix1)
        return failed(TEST_B1_SLOPE, t.slope, params.max_border_slope, pix1)
    side_name = "+" if t.group % 2 == 0 else "-"
    if t.reached == _FAIL_PARALLEL:
        if t.qualifies:
            measured, note = t.ratio, f"biggest cluster on side {side_name}"
        else:
            measured = t.matched / t.size
            note = (
                f"only {t.matched} of {t.size} B1 pixels found an edge on side "
                f"{side_name} (upper bound of |B2|)"
            )
        return failed(TEST_PARALLEL, measured, params.min_parallel_fraction, pix1, note)
    both = np.concatenate([pix1, pix2])
    if t.reached == _FAIL_B2:
        detail = f"B2 of {len(pix2)} px on side {side_name}"
        if not t.b2_mse_ok:
            return failed(TEST_B2_MSE, t.b2_mse, params.max_fit_mse, both, detail)
        return failed(TEST_B2_SLOPE, t.b2_slope, params.max_border_slope, both, detail)
    if t.reached == _FAIL_CENTRE:
        return failed(
            TEST_CENTRE_EDGES,
            t.centre_fraction,
            params.max_centre_edge_fraction,
            both,
            f"{int(t.centre_edges)} of {t.centre_count} centre pixels",
        )
    if t.reached == _FAIL_DIFF:
        return failed(TEST_DIFF, t.diff, params.max_diff_curvature, both)
    return None


def _collect_candidates(
    first: _FirstBorders,
    matches: _Matches,
    second: _SecondBorders,
    centre: _CentreTests,
    reached: np.ndarray,
    matched: np.ndarray,
    qualifies: np.ndarray,
    labels: np.ndarray,
    params: Parameters,
):
    """Keep each component's side that got furthest (then the larger B2) and make the candidates.

    Components are taken largest first; one that failed a test gets its
    rejection, one whose pair is an accepted candidate seen from its other
    border is a duplicate. Returns (candidates, rejections, candidate components).
    """
    height, width = labels.shape
    n_labels = len(first.fits.count)
    n_groups = first.n_groups
    size = first.fits.count
    g = matches.group
    side_score = reached.astype(np.int64) * (4 * size.max() + 4) + second.count
    side_score = side_score.reshape(n_labels, 2)
    best_group = 2 * np.arange(n_labels) + np.argmax(side_score, axis=1)
    # B2 pixels of each group (distinct, in B1 order) and each group's pairs
    pair_start = np.searchsorted(g, np.arange(n_groups + 1))
    first_seen = np.sort(second.first_match)
    b2_xy = np.stack([matches.x[first_seen], matches.y[first_seen]], 1).astype(np.int32)
    b2_start = np.searchsorted(g[first_seen], np.arange(n_groups + 1)).tolist()
    b2_of = [b2_xy[a:e] for a, e in pairwise(b2_start)]
    all_pairs = np.stack([first.x[matches.b1], first.y[matches.b1], matches.x, matches.y], 1)
    all_pairs = all_pairs.astype(np.float64)
    all_centre = (all_pairs[:, :2] + all_pairs[:, 2:]) / 2
    all_thickness = np.hypot(all_pairs[:, 2] - all_pairs[:, 0], all_pairs[:, 3] - all_pairs[:, 1])
    # the fits of the pairs that passed every test, as BorderFit objects
    passed = np.nonzero(reached[best_group] == _PASSED)[0]
    fit1_of = dict(zip(passed.tolist(), first.fits.fit_list(passed), strict=True))
    fit2 = second.fits.fit_list(second.compact[best_group[passed]])
    fit2_of = dict(zip(passed.tolist(), fit2, strict=True))
    b2_label, b2_share = _b2_owners(matches, second.count, n_labels, labels)
    verdicts = _verdicts(
        first, second, centre, reached, best_group, matched, qualifies, b2_label, b2_share
    )
    rejections: list[Rejection] = []
    candidates: list[LineCandidate] = []
    components: list[int] = []
    candidate_of: dict[int, int] = {}  # B1 label -> candidate id
    b2_owner = np.zeros(
        (height + 2, width + 2), np.int32
    )  # candidate whose B2 is within 1 px (padded by 1)
    ring_y, ring_x = np.divmod(np.arange(9), 3)
    for c in np.argsort(-size, kind="stable").tolist():
        label, verdict, pix1 = c + 1, verdicts[c], first.pixels[c]
        pix2 = b2_of[verdict.group]
        failed = _rejection(verdict, label, pix1, pix2, params)
        if failed is not None:
            rejections.append(failed)
            continue
        earlier = candidate_of.get(verdict.b2_label) if verdict.b2_share >= 0.5 else None
        if earlier is not None:
            covered = float(np.mean(b2_owner[pix1[:, 1] + 1, pix1[:, 0] + 1] == earlier))
            if covered >= 0.5:
                rejections.append(
                    Rejection(
                        STAGE,
                        "component",
                        label,
                        TEST_DUPLICATE,
                        covered,
                        0.5,
                        np.concatenate([pix1, pix2]),
                        f"the pair of candidate {earlier} seen from its other border",
                    )
                )
                continue
        cid = len(candidates) + 1
        candidate_of[label] = cid
        b2_owner[pix2[:, 1, None] + ring_y, pix2[:, 0, None] + ring_x] = cid
        pairs = slice(pair_start[verdict.group], pair_start[verdict.group + 1])
        candidates.append(
            LineCandidate(
                id=cid,
                border1=pix1,
                border2=pix2,
                fit1=fit1_of[c],
                fit2=fit2_of[c],
                pairs=all_pairs[pairs],
                centre=all_centre[pairs],
                thickness_px=all_thickness[pairs],
                source_ids=(),
            )
        )
        components.append(label)
    return tuple(candidates), tuple(rejections), tuple(components)
