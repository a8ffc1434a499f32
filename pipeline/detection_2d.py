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

Everything is vectorised over all components: the fits through moments, the
normal search as (pixels, offsets) arrays, the clusters with run-length
logic, and the sequential cluster merging in lock-step over all borders.
"""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np

from .curve_fit import fit_groups, fit_moments, group_frame, point_moments, rotation_table
from .errors import InputError
from .lines import BorderFit, LineCandidate, Rejection, frozen_array
from .parameters import Parameters
from .progress import report

STAGE = "2D detection"
TEST_B1_MSE = "B1 fit mean squared error (px^2)"
TEST_B1_SLOPE = "B1 largest |dv/du|"
TEST_PARALLEL = "parallel border size |B2|/|B1|"
TEST_B2_MSE = "B2 fit mean squared error (px^2)"
TEST_B2_SLOPE = "B2 largest |dv/du|"
TEST_CENTRE_EDGES = "edge pixels on the centre curve (fraction)"
TEST_DIFF = "mean |dB1 - dB2| (eq. 48)"
TEST_DUPLICATE = "pixels within 1 px of B2 of the larger candidate it pairs with (fraction)"

# how far a (component, side) got: failed the parallel size, the B2 fit, the centre edges, eq. 48, or passed
_FAIL_PARALLEL, _FAIL_B2, _FAIL_CENTRE, _FAIL_DIFF, _PASSED = range(5)
_OFFSET_BLOCK = 5


@dataclass(frozen=True)
class Detection2D:
    """Result of 3.2.3.

    ``candidates`` are the accepted border pairs (ids 1..n in the order
    found, largest B1 first) and ``candidate_components`` the label of each
    one's B1 in ``features.labels``; ``rejections``
    one record per component that did not become a candidate, with the test
    that stopped it (``subject_id`` = its label in ``features.labels``;
    ``pixels`` = B1's pixels, followed by B2's when a pair was tested).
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

    def border_fit(self, label: int) -> BorderFit:
        """The rotated parabola fitted to component ``label`` as B1 (3.2.3.1)."""
        k = label - 1
        c0, c1, c2 = (float(a) for a in self.fit_coefficients[k])
        return BorderFit(float(self.fit_angle[k]), (c0, c1, c2),
                         float(self.fit_mse[k]), (float(self.fit_u_range[k, 0]), float(self.fit_u_range[k, 1])))

    def rejection_of(self, label: int) -> Rejection | None:
        for r in self.rejections:
            if r.subject_id == label:
                return r
        return None


def _normal_search(x, y, own, theta, side, edge_flat, label_flat, row_length, pad, offsets):
    """First edge pixel along the normal (eq. 47), with the two diagonal guards (3.2.3.2).

    ``edge_flat`` / ``label_flat`` are E_filtered and the labels padded by
    ``pad`` and flattened (rows of ``row_length``). At each offset the pixel
    on the normal, then ``(X - sign(cos), Y)`` and ``(X, Y - sign(sin))``
    are looked at; edge pixels of B1 itself (label ``own``) do not count.
    Offsets are tried in blocks; only pixels without a match go on to the
    next block. Returns the offset index of the match (-1: none) and its pixel.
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
    row_length = np.int32(row_length)
    remaining = np.arange(m)
    for lo in range(0, offsets.shape[1], _OFFSET_BLOCK):
        if not len(remaining):
            break
        block = offsets[:, lo:lo + _OFFSET_BLOCK]
        r = remaining
        ox = np.floor(dx_all[r, None] * block + 0.5).astype(np.int32)
        oy = np.floor(dy_all[r, None] * block + 0.5).astype(np.int32)
        main = base_all[r, None] + oy * row_length + ox
        guard1 = main - sx_all[r, None]
        guard2 = main - (sy_all[r] * row_length)[:, None]
        hits = (edge_flat[main], edge_flat[guard1], edge_flat[guard2])
        places = (main, guard1, guard2)

        def first_hit(rows, hits=hits, places=places):
            h = hits[0][rows] | hits[1][rows] | hits[2][rows]
            f = np.argmax(h, 1)
            w = np.where(hits[0][rows, f], 0, np.where(hits[1][rows, f], 1, 2))
            return h.any(1), f, w, np.choose(w, [p[rows, f] for p in places])

        rows = np.nonzero((hits[0] | hits[1] | hits[2]).any(1))[0]
        _, first, which, where = first_hit(rows)
        valid = np.ones(len(rows), bool)
        mine = np.nonzero(label_flat[where] == own[r[rows]])[0]
        while len(mine):  # the first edge met is B1 itself: drop it and look on in these rows
            for k in range(3):
                sel = mine[which[mine] == k]
                hits[k][rows[sel], first[sel]] = False
            has, first[mine], which[mine], where[mine] = first_hit(rows[mine])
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


def _merge_clusters(cluster_group, cluster_moments, first_xy, last_xy, frame, group_label, params, table, cancel):
    """Merge neighbouring clusters while a fit over both is a valid border (3.2.3.2); returns run ids."""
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
        mse = residual * sc ** 2 / np.maximum(union[:, 0], 1.0)
        a = table.angles[best]
        cos, sin = np.cos(a), np.sin(a)
        slope = []
        for p in (run_first[active], last_xy[c]):
            u = ((p[:, 0] - centre[active, 0]) * cos + (p[:, 1] - centre[active, 1]) * sin) / sc
            slope.append(np.abs(coef[:, 1] + 2 * coef[:, 2] * u))
        ok = (mse <= params.max_fit_mse) & (np.maximum(slope[0], slope[1]) < params.max_border_slope)
        run[c[ok]] = run[c[ok] - 1]
        current[active[ok]] = union[ok]
        fresh = active[~ok]
        current[fresh] = cluster_moments[c[~ok]]
        run_first[fresh] = first_xy[c[~ok]]
    return run


def detect_2d(features, params: Parameters, progress=None, cancel=None) -> Detection2D:
    """2D energy line detection of 3.2.3 on a :class:`~pipeline.feature_extraction.FeatureExtraction`."""
    labels = np.asarray(features.labels)
    if labels.ndim != 2:
        raise InputError(f"2D detection needs a 2D label image, got shape {labels.shape}")
    height, width = labels.shape
    n_labels = int(labels.max(initial=0))
    report(progress, 0.0, "fitting borders", cancel)
    if n_labels == 0:
        return Detection2D((), (), (height, width))
    ys, xs = np.nonzero(labels)
    comp = labels[ys, xs].astype(np.int64) - 1
    xy = np.stack([xs, ys], 1).astype(np.float64)
    table = rotation_table(params.parabola_angle_step)
    fits1 = fit_groups(xy, comp, n_labels, params.parabola_angle_step)
    size = fits1.count
    mse_ok = fits1.mse <= params.max_fit_mse
    slope_ok = fits1.max_abs_slope < params.max_border_slope
    valid1 = mse_ok & slope_ok

    # B1 pixels in order along the fitted curve (sorted by label, then u)
    report(progress, 0.2, "searching parallel borders", cancel)
    alpha = fits1.angle[comp]
    u = xs * np.cos(alpha) + ys * np.sin(alpha)
    order_all = np.lexsort((u, comp))
    all_start = np.searchsorted(comp[order_all], np.arange(n_labels + 1))
    order = order_all[valid1[comp[order_all]]]
    bx, by, bcomp, bu = xs[order].astype(np.int64), ys[order].astype(np.int64), comp[order], u[order]
    a1, a2 = fits1.coefficients[bcomp, 1], fits1.coefficients[bcomp, 2]
    theta = np.arctan(a1 + 2 * a2 * bu) + fits1.angle[bcomp] + np.pi / 2
    offsets = np.arange(params.min_offset, params.max_offset + 1, dtype=np.float64)[None, :]
    pad = params.max_offset + 2
    labels_padded = np.pad(labels, pad)
    row_length = labels_padded.shape[1]
    label_flat = labels_padded.ravel()
    edge_flat = label_flat > 0
    own = bcomp + 1
    # matches of both sides; group g = 2 * component + side index
    g_list, b_list, off_list, mx_list, my_list = [], [], [], [], []
    for side_index, side in enumerate((1.0, -1.0)):
        found, mx, my = _normal_search(bx, by, own, theta, side, edge_flat, label_flat, row_length, pad, offsets)
        hit = np.nonzero(found >= 0)[0]
        g_list.append(2 * bcomp[hit] + side_index)
        b_list.append(hit)
        off_list.append(found[hit])
        mx_list.append(mx[hit])
        my_list.append(my[hit])
    g = np.concatenate(g_list)
    b = np.concatenate(b_list)
    off = np.concatenate(off_list)
    mx = np.concatenate(mx_list)
    my = np.concatenate(my_list)
    srt = np.lexsort((b, g))
    g, b, off, mx, my = g[srt], b[srt], off[srt], mx[srt], my[srt]
    n_groups = 2 * n_labels
    matched = np.bincount(g, minlength=n_groups)
    group_size = size[np.arange(n_groups) // 2]
    qualifies = matched >= params.min_parallel_fraction * group_size
    keep = qualifies[g]
    g, b, off, mx, my = g[keep], b[keep], off[keep], mx[keep], my[keep]

    # clusters of consecutive matches whose offsets differ by at most 1 px, merged while the union
    # fits. The offset is measured as the distance B1 -> match: along a diagonal normal the search
    # reaches only diagonal pixels, so consecutive offset indices can be sqrt(2) px apart and one
    # pixel step of the border changes the index by 2 (a 45 degree line would fall apart into
    # one-match clusters). A step of up to one diagonal pixel (sqrt 2) keeps the cluster.
    report(progress, 0.45, "clustering parallel matches", cancel)
    distance = np.hypot(mx - bx[b], my - by[b])
    new_cluster = np.r_[True, (g[1:] != g[:-1]) | (np.abs(np.diff(distance)) > 1.5)][:len(g)]
    cluster = np.cumsum(new_cluster) - 1
    n_clusters = int(cluster[-1]) + 1 if len(cluster) else 0
    cluster_start = np.nonzero(new_cluster)[0]
    cluster_end = np.r_[cluster_start[1:], len(g)][:len(cluster_start)] - 1
    cluster_group = g[cluster_start]
    frame1 = group_frame(xy, comp, n_labels)
    match_xy = np.stack([mx, my], 1).astype(np.float64)
    cmoments = point_moments(match_xy, cluster, n_clusters, frame1, frame_index=g // 2)
    run = _merge_clusters(cluster_group, cmoments, match_xy[cluster_start], match_xy[cluster_end], frame1,
                          np.arange(n_groups) // 2, params, table, cancel)
    run_size = np.bincount(run[cluster], minlength=n_clusters)
    # the biggest run of each group (first on ties)
    run_of_cluster = run
    run_group = cluster_group  # run ids are cluster ids of the run's first cluster
    is_run = run_of_cluster == np.arange(n_clusters)
    candidates_runs = np.nonzero(is_run)[0]
    best_run = np.full(n_groups, -1, np.int64)
    if len(candidates_runs):
        o = np.lexsort((candidates_runs, -run_size[candidates_runs], run_group[candidates_runs]))
        r = candidates_runs[o]
        first = np.r_[True, run_group[r][1:] != run_group[r][:-1]]
        best_run[run_group[r][first]] = r[first]
    chosen = run[cluster] == best_run[g]
    g, b, off, mx, my = g[chosen], b[chosen], off[chosen], mx[chosen], my[chosen]

    # |B2| = the matches in the chosen cluster (one per B1 pixel; a B2 pixel may match two B1 pixels
    # where B1 is a 4-connected staircase and B2 a diagonal one); B2's pixels are the distinct ones
    b2_count = np.bincount(g, minlength=n_groups)
    ratio = b2_count / np.maximum(group_size, 1)
    key = (g * height + my) * width + mx
    ukey, uidx = np.unique(key, return_index=True)
    ug = g[uidx]
    stage = np.full(n_groups, _FAIL_PARALLEL, np.int8)
    pass_parallel = qualifies & (ratio >= params.min_parallel_fraction) & (np.bincount(ug, minlength=n_groups) >= 3)
    stage[pass_parallel] = _FAIL_B2

    # fit and validate B2
    report(progress, 0.6, "validating parallel borders", cancel)
    u_sel = pass_parallel[ug]
    b2_groups = np.nonzero(pass_parallel)[0]
    compact = np.full(n_groups, -1, np.int64)
    compact[b2_groups] = np.arange(len(b2_groups))
    b2_xy = np.stack([mx[uidx][u_sel], my[uidx][u_sel]], 1).astype(np.float64)
    fits2 = fit_groups(b2_xy, compact[ug[u_sel]], len(b2_groups), params.parabola_angle_step)
    b2_mse_ok = fits2.mse <= params.max_fit_mse
    b2_slope_ok = fits2.max_abs_slope < params.max_border_slope
    pass_b2 = np.zeros(n_groups, bool)
    pass_b2[b2_groups] = b2_mse_ok & b2_slope_ok
    stage[pass_b2] = _FAIL_CENTRE

    # centre curve: edge pixels on it, and eq. 48
    pairs_sel = pass_b2[g]
    pg, pb, pmx, pmy = g[pairs_sel], b[pairs_sel], mx[pairs_sel], my[pairs_sel]
    px1, py1 = bx[pb], by[pb]
    cx = np.floor((px1 + pmx) / 2 + 0.5).astype(np.int64)
    cy = np.floor((py1 + pmy) / 2 + 0.5).astype(np.int64)
    ckey = (pg * height + cy) * width + cx
    cuk, cui = np.unique(ckey, return_index=True)
    cg, ccx, ccy = pg[cui], cx[cui], cy[cui]
    on_edge = np.asarray(features.edge_map_initial)[ccy, ccx] & (labels[ccy, ccx] != cg // 2 + 1)
    b2_keys = ukey[pass_b2[ug]]  # sorted: a subset of np.unique's output
    at = np.minimum(np.searchsorted(b2_keys, cuk), max(len(b2_keys) - 1, 0))
    if len(b2_keys):
        on_edge &= b2_keys[at] != cuk
    centre_count = np.bincount(cg, minlength=n_groups)
    centre_edges = np.bincount(cg, on_edge.astype(np.float64), minlength=n_groups)
    centre_fraction = centre_edges / np.maximum(centre_count, 1)
    pass_centre = pass_b2 & (centre_fraction <= params.max_centre_edge_fraction)
    stage[pass_centre] = _FAIL_DIFF

    comp_of_pair = pg // 2
    c2 = compact[pg]
    alpha1 = fits1.angle[comp_of_pair]
    d1 = fits1.coefficients[comp_of_pair, 1] + 2 * fits1.coefficients[comp_of_pair, 2] * bu[pb]
    alpha2 = fits2.angle[c2]
    u2 = pmx * np.cos(alpha2) + pmy * np.sin(alpha2)
    phi2 = alpha2 + np.arctan(fits2.coefficients[c2, 1] + 2 * fits2.coefficients[c2, 2] * u2)
    d2 = np.tan(phi2 - alpha1)
    diff = np.bincount(pg, np.abs(d1 - d2), minlength=n_groups) / np.maximum(np.bincount(pg, minlength=n_groups), 1)
    pass_diff = pass_centre & (diff <= params.max_diff_curvature)
    stage[pass_diff] = _PASSED

    # per component: the side that got furthest, then the larger B2
    report(progress, 0.8, "collecting candidates", cancel)
    side_score = stage.astype(np.int64) * (4 * size.max() + 4) + b2_count
    side_score = side_score.reshape(n_labels, 2)
    best_side = np.argmax(side_score, axis=1)
    best_group = 2 * np.arange(n_labels) + best_side

    # B1 pixels of each component (in order along u), B2 pixels of each group (distinct, in B1 order)
    all_xy = np.stack([xs[order_all], ys[order_all]], 1).astype(np.int32)
    b1_of = [all_xy[a:e] for a, e in zip(all_start[:-1].tolist(), all_start[1:].tolist(), strict=True)]
    pair_start = np.searchsorted(g, np.arange(n_groups + 1))
    first_seen = np.sort(uidx)
    b2_xy = np.stack([mx[first_seen], my[first_seen]], 1).astype(np.int32)
    b2_start = np.searchsorted(g[first_seen], np.arange(n_groups + 1)).tolist()
    b2_of = [b2_xy[a:e] for a, e in zip(b2_start[:-1], b2_start[1:], strict=True)]

    all_pairs = np.stack([bx[b], by[b], mx, my], 1).astype(np.float64)
    all_centre = (all_pairs[:, :2] + all_pairs[:, 2:]) / 2
    all_thickness = np.hypot(all_pairs[:, 2] - all_pairs[:, 0], all_pairs[:, 3] - all_pairs[:, 1])
    rejections: list[Rejection] = []
    candidates: list[LineCandidate] = []
    candidate_components: list[int] = []
    # the fits of the pairs that passed every test, as BorderFit objects
    passed = np.nonzero(stage[best_group] == _PASSED)[0]
    fit1_of = dict(zip(passed.tolist(), fits1.fit_list(passed), strict=True))
    fit2_of = dict(zip(passed.tolist(), fits2.fit_list(compact[best_group[passed]]), strict=True))
    # the component most of each group's B2 lies on, and its share of the matches
    pair_label = labels[my, mx].astype(np.int64)
    pl_key, pl_count = np.unique(g * (n_labels + 1) + pair_label, return_counts=True)
    pl_group, pl_label = np.divmod(pl_key, n_labels + 1)
    o = np.lexsort((-pl_count, pl_group))
    top = o[np.r_[True, pl_group[o][1:] != pl_group[o][:-1]]] if len(o) else o
    b2_label = np.zeros(n_groups, np.int64)
    b2_share = np.zeros(n_groups)
    b2_label[pl_group[top]] = pl_label[top]
    b2_share[pl_group[top]] = pl_count[top] / np.maximum(b2_count[pl_group[top]], 1)
    candidate_of: dict[int, int] = {}  # B1 label -> candidate id
    b2_owner = np.zeros((height + 2, width + 2), np.int32)  # candidate whose B2 is within 1 px (padded by 1)
    # scalars as Python lists: the loop below touches each component once
    valid1_l, mse_ok_l, mse1_l, slope1_l = valid1.tolist(), mse_ok.tolist(), fits1.mse.tolist(), \
        fits1.max_abs_slope.tolist()
    group_l, stage_l, qualifies_l, ratio_l = best_group.tolist(), stage.tolist(), qualifies.tolist(), ratio.tolist()
    matched_l, size_l, compact_l = matched.tolist(), size.tolist(), compact.tolist()
    mse2_l, slope2_l, mse2_ok_l = fits2.mse.tolist(), fits2.max_abs_slope.tolist(), b2_mse_ok.tolist()
    centre_l, centre_edges_l, centre_count_l = centre_fraction.tolist(), centre_edges.tolist(), centre_count.tolist()
    diff_l, b2_label_l, b2_share_l = diff.tolist(), b2_label.tolist(), b2_share.tolist()
    ring_y, ring_x = np.divmod(np.arange(9), 3)
    for c in np.argsort(-size, kind="stable").tolist():
        label = c + 1
        if not valid1_l[c]:
            if not mse_ok_l[c]:
                rejections.append(Rejection(STAGE, "component", label, TEST_B1_MSE, mse1_l[c], params.max_fit_mse,
                                            b1_of[c]))
            else:
                rejections.append(Rejection(STAGE, "component", label, TEST_B1_SLOPE, slope1_l[c],
                                            params.max_border_slope, b1_of[c]))
            continue
        grp = group_l[c]
        side_name = "+" if grp % 2 == 0 else "-"
        s = stage_l[grp]
        pix1 = b1_of[c]
        if s == _FAIL_PARALLEL:
            if qualifies_l[grp]:
                measured, note = ratio_l[grp], f"biggest cluster on side {side_name}"
            else:
                measured = matched_l[grp] / size_l[c]
                note = (f"only {matched_l[grp]} of {size_l[c]} B1 pixels found an edge on side "
                        f"{side_name} (upper bound of |B2|)")
            rejections.append(Rejection(STAGE, "component", label, TEST_PARALLEL, measured,
                                        params.min_parallel_fraction, pix1, note))
            continue
        pix2 = b2_of[grp]
        both = np.concatenate([pix1, pix2])
        if s == _FAIL_B2:
            k2 = compact_l[grp]
            detail = f"B2 of {len(pix2)} px on side {side_name}"
            if not mse2_ok_l[k2]:
                rejections.append(Rejection(STAGE, "component", label, TEST_B2_MSE, mse2_l[k2], params.max_fit_mse,
                                            both, detail))
            else:
                rejections.append(Rejection(STAGE, "component", label, TEST_B2_SLOPE, slope2_l[k2],
                                            params.max_border_slope, both, detail))
            continue
        if s == _FAIL_CENTRE:
            rejections.append(Rejection(STAGE, "component", label, TEST_CENTRE_EDGES, centre_l[grp],
                                        params.max_centre_edge_fraction, both,
                                        f"{int(centre_edges_l[grp])} of {centre_count_l[grp]} centre pixels"))
            continue
        if s == _FAIL_DIFF:
            rejections.append(Rejection(STAGE, "component", label, TEST_DIFF, diff_l[grp], params.max_diff_curvature,
                                        both))
            continue
        earlier = candidate_of.get(b2_label_l[grp]) if b2_share_l[grp] >= 0.5 else None
        if earlier is not None:
            covered = float(np.mean(b2_owner[pix1[:, 1] + 1, pix1[:, 0] + 1] == earlier))
            if covered >= 0.5:
                rejections.append(Rejection(STAGE, "component", label, TEST_DUPLICATE, covered, 0.5, both,
                                            f"the pair of candidate {earlier} seen from its other border"))
                continue
        cid = len(candidates) + 1
        candidate_of[label] = cid
        b2_owner[pix2[:, 1, None] + ring_y, pix2[:, 0, None] + ring_x] = cid
        sl = slice(pair_start[grp], pair_start[grp + 1])
        candidates.append(LineCandidate(
            id=cid, border1=pix1, border2=pix2, fit1=fit1_of[c], fit2=fit2_of[c],
            pairs=all_pairs[sl], centre=all_centre[sl], thickness_px=all_thickness[sl], source_ids=()))
        candidate_components.append(label)
    report(progress, 1.0, f"{len(candidates)} candidates", cancel)
    return Detection2D(tuple(candidates), tuple(rejections), (height, width), tuple(candidate_components),
                       frozen_array(fits1.angle), frozen_array(fits1.coefficients), frozen_array(fits1.mse),
                       frozen_array(fits1.u_range), frozen_array(fits1.max_abs_slope))
