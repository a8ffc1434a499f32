"""Merging energy line segments (3.2.6, Figure 90).

Two candidates are segments of one energy line when, at their closest
extremes,

1. the directions of both borders' extremes agree (eq. 66, within
   ``MaxExtremeDiff``),
2. the lines linking the borders' closest extremes point the same way as
   those extremes,
3. one rotated parabola per border fitted to both segments passes the border
   validation of 3.2.3.3 (MSE and first derivative), and
4. the disparity along the centre curve across the gap is the one expected
   from a second-degree fit of both segments' centre-curve disparities, or
   larger (nearer: an occluder in front of the line). The fit is robust
   (:func:`pipeline.line_disparity.robust_polyfit`, the one growing reads
   eq. 67 from), in both presets: a few wrong matches on the segments do not
   move it. By default (``merge_gap_expectation = "in front"``) the fit must
   predict a positive disparity all across the gap: two wires at different
   depths bend it to zero or below over a long gap, where every reading then
   looks "nearer than expected".
5. The gap is explained (beyond the dissertation; ``merge_min_gap_evidence``,
   0 in its preset): at each gap sample both predicted borders lie on a
   Canny edge (3.2.2's map before the size filter, which drops the short
   pieces a faint line breaks into: the line is seen there), or the
   disparity is nearer than expected (an occluder hides it), or the sample
   lies within M of an end (where eq. 66's end directions predict the line);
   at least that share of the samples must be. Two wires agreeing in
   direction and depth across an empty stretch of sky are not one line.

The merged line's pairs follow the joint border fits across the gap, so the
line is drawn along the fitted curve rather than a chord.

Pairs are tested until no pair merges; every tested pair that failed is
kept as a :class:`~pipeline.lines.Rejection` with subject ``"pair"``
(merging removes no line, so these never count as a stage losing one).
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass, field, replace
from typing import TYPE_CHECKING

import numpy as np

from .curve_fit import fit_groups
from .line_disparity import robust_polyfit
from .lines import BorderFit, LineCandidate, Rejection, frozen_array, max_in_square
from .parameters import Parameters
from .progress import report
from .stages import Stage

if TYPE_CHECKING:
    from .depth import DepthEstimate, LazyMap
    from .feature_extraction import FeatureExtraction
    from .preprocessing import PreprocessedPair

STAGE = Stage.MERGING
END_NAMES = ("start", "end")


# ---------------------------------------------------------------- validation
def fit_borders(
    border1: np.ndarray, border2: np.ndarray, angle_step: float
) -> tuple[BorderFit, BorderFit]:
    """Rotated parabola fits (3.2.3.1) of two borders in one pass of
    :func:`pipeline.curve_fit.fit_groups`."""
    xy = np.concatenate([border1, border2]).astype(np.float64)
    group = np.repeat([0, 1], [len(border1), len(border2)])
    fits = fit_groups(xy, group, 2, angle_step)
    return fits.fit(0), fits.fit(1)


def border_fit_failure(fit: BorderFit, params: Parameters) -> tuple[str, float, float] | None:
    """The 3.2.3.3 border validation: ``(test, measured, limit)`` of the first failed test, or
    None."""
    if fit.mse > params.max_fit_mse:
        return "fit MSE", fit.mse, params.max_fit_mse
    slope = float(
        np.max(np.abs(fit.slope(np.array(fit.u_range))))
    )  # linear in u: extreme at an end
    if slope >= params.max_border_slope:
        return "fit first derivative", slope, params.max_border_slope
    return None


# ---------------------------------------------------------------- helpers
def ordered_pairs(line: LineCandidate) -> np.ndarray:
    """The line's matching border points sorted along B1's fitted curve (u of ``fit1``)."""
    pairs = np.asarray(line.pairs, dtype=np.float64)
    if len(pairs) < 2:
        return pairs
    u = line.fit1.to_rotated(pairs[:, 0:2])[:, 0]
    return pairs[np.argsort(u, kind="stable")]


def line_from_pairs(
    line_id: int,
    pairs: np.ndarray,
    border1: np.ndarray,
    border2: np.ndarray,
    fit1: BorderFit,
    fit2: BorderFit,
    source_ids: tuple[int, ...],
) -> LineCandidate:
    """A candidate whose centre curve (eq. 58) and pixel thickness follow from its pairs."""
    pairs = np.asarray(pairs, dtype=np.float64).reshape(-1, 4)
    centre = 0.5 * (pairs[:, 0:2] + pairs[:, 2:4])
    thickness = np.linalg.norm(pairs[:, 0:2] - pairs[:, 2:4], axis=1)
    return LineCandidate(
        id=int(line_id),
        border1=border1,
        border2=border2,
        fit1=fit1,
        fit2=fit2,
        pairs=pairs,
        centre=centre,
        thickness_px=thickness,
        source_ids=tuple(source_ids),
    )


def unique_points(points: np.ndarray) -> np.ndarray:
    """``np.unique(points, axis=0)`` of integer ``(N, 2)`` points (sorted by x, then y), via one 1D
    key.

    ``np.unique`` with ``axis=0`` sorts a structured view, many times slower
    on the thousands of border pixels a joint fit gathers.
    """
    points = np.asarray(points)
    if len(points) == 0:
        return np.unique(points, axis=0)
    wide = points.astype(np.int64)
    low = wide.min(axis=0)
    span = int(wide[:, 1].max() - low[1]) + 1
    key = np.unique((wide[:, 0] - low[0]) * span + (wide[:, 1] - low[1]))
    return np.stack([key // span + low[0], key % span + low[1]], axis=1).astype(points.dtype)


def sample_map(image: np.ndarray | LazyMap, xy: np.ndarray) -> np.ndarray:
    """Values of ``image`` at the rounded ``(x, y)`` points; NaN outside the image."""
    xy = np.asarray(xy, dtype=np.float64).reshape(-1, 2)
    col = np.rint(xy[:, 0]).astype(np.int64)
    row = np.rint(xy[:, 1]).astype(np.int64)
    inside = (col >= 0) & (col < image.shape[1]) & (row >= 0) & (row < image.shape[0])
    out = np.full(len(xy), np.nan, dtype=np.float64)
    out[inside] = image[row[inside], col[inside]]
    return out


def on_fit(fit: BorderFit, xy: np.ndarray) -> np.ndarray:
    """The points of the fitted curve at the ``u`` of the ``(x, y)`` points (in ``fit``'s frame)."""
    u = fit.to_rotated(xy)[:, 0]
    return fit.from_rotated(np.stack([u, fit.v(u)], axis=1))


def on_edge(edge_map: np.ndarray, xy: np.ndarray) -> np.ndarray:
    """Whether an edge pixel lies within 1 px (3 x 3) of each rounded ``(x, y)`` point."""
    xy = np.rint(np.asarray(xy, dtype=np.float64).reshape(-1, 2)).astype(np.int64)
    return max_in_square(np.asarray(edge_map, dtype=bool), xy[:, 0], xy[:, 1])


def angle_difference(a, b):
    """Difference of two undirected directions (eq. 66 gives arctangents of slopes), in [0,
    pi/2]."""
    d = np.mod(np.asarray(a) - np.asarray(b) + np.pi / 2, np.pi) - np.pi / 2
    return np.abs(d)


def end_direction(side: np.ndarray, end: int, inner_distance: float) -> float:
    """Direction (eq. 66) from the point ``inner_distance`` px inside to the extreme of ordered
    ``side``."""
    pts = side if end == 1 else side[::-1]
    extreme = pts[-1]
    dist = np.linalg.norm(pts - extreme, axis=1)
    farther = np.nonzero(dist >= inner_distance)[0]
    inner = pts[farther[-1]] if len(farther) else pts[0]
    return float(np.arctan2(extreme[1] - inner[1], extreme[0] - inner[0]))


@dataclass(frozen=True)
class MergeRecord:
    """One accepted merge and the values its tests measured (for overlays and reports).

    ``links`` are the two border links ``(x_a, y_a, x_b, y_b)`` (yellow in
    Figure 91); ``gap_points`` the centre curve sampled across the gap, where
    ``gap_disparity`` was read and ``expected_disparity`` predicted (medians);
    ``gap_evidence`` the share of the gap explained (NaN without a gap).
    """

    new_id: int
    first_id: int
    second_id: int
    first_end: str
    second_end: str
    end_direction_diff: float
    link_direction_diff: float
    fit_mse: tuple[float, float]
    gap_length_px: float
    gap_disparity: float
    expected_disparity: float
    gap_evidence: float = float("nan")
    links: np.ndarray = field(default_factory=lambda: np.zeros((0, 4)))
    gap_points: np.ndarray = field(default_factory=lambda: np.zeros((0, 2)))

    def __post_init__(self) -> None:
        object.__setattr__(self, "links", frozen_array(self.links, np.float64).reshape(-1, 4))
        object.__setattr__(
            self, "gap_points", frozen_array(self.gap_points, np.float64).reshape(-1, 2)
        )


@dataclass(frozen=True)
class Merging:
    """Lines after merging (3.2.6).

    ``merges`` lists, for each merged output line, the ids of the input lines
    joined into it (in the order they were joined); ``records`` every accepted merge
    with its measurements (merged lines get new ids, ``source_ids`` keep the
    2D candidates they came from); ``rejections`` every tested pair that
    failed, with the test, measured value and limit.
    """

    lines: tuple[LineCandidate, ...]
    merges: tuple[tuple[int, ...], ...] = ()
    rejections: tuple[Rejection, ...] = ()
    records: tuple[MergeRecord, ...] = ()


@dataclass(frozen=True)
class _Ends:
    """A line's ordered pairs and, per end, its extremes and border directions."""

    pairs: np.ndarray
    directions: np.ndarray  # (2 ends, 2 sides) eq. 66
    extremes: np.ndarray  # (2 ends, 2 sides, 2)
    centres: np.ndarray  # (2 ends, 2)


def _ends(line: LineCandidate, inner: float) -> _Ends:
    pairs = ordered_pairs(line)
    sides = (pairs[:, 0:2], pairs[:, 2:4])
    directions = np.array([[end_direction(sides[s], e, inner) for s in (0, 1)] for e in (0, 1)])
    extremes = np.array([[sides[s][-1 if e else 0] for s in (0, 1)] for e in (0, 1)])
    centres = extremes.mean(axis=1)
    return _Ends(pairs, directions, extremes, centres)


@dataclass(frozen=True)
class _Outcome:
    merged: LineCandidate | None = None
    record: MergeRecord | None = None
    gap: float = 0.0
    failure: Rejection | None = None


@dataclass(frozen=True)
class _Joint:
    """A pair that passed the angle tests, ready for its joint border fits (3.2.6)."""

    a: LineCandidate
    b: LineCandidate
    ends: tuple[int, int]
    links: np.ndarray
    end_diff: float
    link_diff: float
    pa: np.ndarray  # a's pairs ending at its extreme
    pb: np.ndarray  # then b's, starting at its extreme (sides matched to a's)
    border1: np.ndarray
    border2: np.ndarray


def _failure(
    a_id: int, b_id: int, ends, links, test, measured, limit, pixels=None, detail=""
) -> _Outcome:
    pix = links.reshape(-1, 2) if pixels is None else pixels
    ends_detail = f"with line {b_id}; ends {END_NAMES[ends[0]]}/{END_NAMES[ends[1]]}"
    detail = ends_detail + (f"; {detail}" if detail else "")
    return _Outcome(
        failure=Rejection(
            STAGE,
            "pair",
            a_id,
            test,
            float(measured),
            float(limit),
            np.rint(pix).astype(np.int32),
            detail,
        )
    )


def _angle_tests(a: LineCandidate, b: LineCandidate, ea_: _Ends, eb_: _Ends, params: Parameters):
    """Figure 90 up to the joint fits for one pair: the closest ends, eq. 66 and the link
    directions.

    Returns the failed pair's :class:`_Outcome` or a :class:`_Joint` with the
    borders to fit.
    """
    dist = np.linalg.norm(ea_.centres[:, None, :] - eb_.centres[None, :, :], axis=2)
    ea, eb = np.unravel_index(int(np.argmin(dist)), dist.shape)
    A, B = ea_.extremes[ea], eb_.extremes[eb]  # (2 sides, 2)
    straight = np.linalg.norm(A[0] - B[0]) + np.linalg.norm(A[1] - B[1])
    crossed = np.linalg.norm(A[0] - B[1]) + np.linalg.norm(A[1] - B[0])
    swap = bool(crossed < straight)
    match = (1, 0) if swap else (0, 1)  # B's side matching A's side 0, 1
    links = np.array([[*A[s], *B[match[s]]] for s in (0, 1)])
    ends = (int(ea), int(eb))

    limit = params.max_extreme_diff
    theta_a = ea_.directions[ea]
    theta_b = eb_.directions[eb][list(match)]
    end_diff = float(np.max(angle_difference(theta_a, theta_b)))
    if end_diff > limit:
        return _failure(a.id, b.id, ends, links, "end direction difference", end_diff, limit)

    link_vec = links[:, 2:4] - links[:, 0:2]
    link_len = np.linalg.norm(link_vec, axis=1)
    usable = link_len >= params.merge_min_link_length
    link_diff = 0.0
    if np.any(usable):
        theta_link = np.arctan2(link_vec[usable, 1], link_vec[usable, 0])
        link_diff = float(
            max(
                np.max(angle_difference(theta_link, theta_a[usable])),
                np.max(angle_difference(theta_link, theta_b[usable])),
            )
        )
        if link_diff > limit:
            return _failure(a.id, b.id, ends, links, "link direction difference", link_diff, limit)

    # joint fit: a's pairs ending at its extreme, then b's starting at its extreme
    pa = ea_.pairs if ea == 1 else ea_.pairs[::-1]
    pb = eb_.pairs if eb == 0 else eb_.pairs[::-1]
    b_borders = (b.border1, b.border2)
    if swap:
        pb = pb[:, [2, 3, 0, 1]]
        b_borders = b_borders[::-1]
    border1 = unique_points(np.concatenate([a.border1, b_borders[0]]))
    border2 = unique_points(np.concatenate([a.border2, b_borders[1]]))
    return _Joint(a, b, ends, links, end_diff, link_diff, pa, pb, border1, border2)


def _joint_fits(joints: list[_Joint], angle_step: float) -> list[tuple[BorderFit, BorderFit]]:
    """Both joint border fits of every pair in one :func:`fit_groups` pass (each fits as it would
    alone)."""
    if not joints:
        return []
    borders = [border for joint in joints for border in (joint.border1, joint.border2)]
    group = np.repeat(np.arange(len(borders)), [len(border) for border in borders])
    fits = fit_groups(np.concatenate(borders).astype(np.float64), group, len(borders), angle_step)
    listed = fits.fit_list(range(len(borders)))
    return list(zip(listed[0::2], listed[1::2], strict=True))


def _gap_test(
    joint: _Joint,
    fits: tuple[BorderFit, BorderFit],
    new_id: int,
    disparity: LazyMap,
    edge_map: np.ndarray,
    params: Parameters,
) -> _Outcome:
    """Figure 90 after the angle tests: joint border validation, gap disparity; the merged line if
    passed."""
    a, b, links = joint.a, joint.b, joint.links

    def fail(test, measured, limit, pixels=None, detail=""):
        return _failure(a.id, b.id, joint.ends, links, test, measured, limit, pixels, detail)

    for k, (fit, border) in enumerate(
        zip(fits, (joint.border1, joint.border2), strict=True), start=1
    ):
        failure = border_fit_failure(fit, params)
        if failure is not None:
            return fail(f"joint border {k} {failure[0]}", failure[1], failure[2], pixels=border)

    # gap disparity against a second-degree fit of the centre-curve disparities; the centre curve is
    # parametrised by u of the validated joint fit of border 1 (|dv/du| < max_border_slope there)
    pa, pb = joint.pa, joint.pb
    pairs = np.concatenate([pa, pb])
    frame = fits[0]
    centre = 0.5 * (pairs[:, 0:2] + pairs[:, 2:4])
    cuv = frame.to_rotated(centre)
    ua = frame.to_rotated(0.5 * (pa[:, 0:2] + pa[:, 2:4]))[:, 0]
    ub = frame.to_rotated(0.5 * (pb[:, 0:2] + pb[:, 2:4]))[:, 0]
    if ua.max() < ub.min():
        lo, hi = ua.max(), ub.min()
    elif ub.max() < ua.min():
        lo, hi = ub.max(), ua.min()
    else:
        lo = hi = 0.0  # overlapping segments: no gap
    gap_u = np.arange(lo + 1.0, hi, 1.0) if hi - lo > 1.0 else np.zeros(0)
    gap_pts = np.zeros((0, 2))
    if len(gap_u):
        centre_v = np.polynomial.Polynomial.fit(cuv[:, 0], cuv[:, 1], deg=2)
        gap_pts = frame.from_rotated(np.stack([gap_u, centre_v(gap_u)], axis=1))
    gap_disp = sample_map(disparity, gap_pts)
    gap_ok = np.isfinite(gap_disp)
    measured = expected = share = float("nan")
    if len(gap_pts):
        cd = sample_map(disparity, centre)
        valid = np.isfinite(cd)
        if valid.sum() < 3:
            return fail(
                "centre-curve disparities",
                int(valid.sum()),
                3,
                pixels=centre,
                detail="too few valid disparities on the segments to predict the gap",
            )
        if not np.any(gap_ok):
            return fail(
                "gap disparity minus expected",
                float("nan"),
                -params.merge_gap_disparity_tol,
                pixels=gap_pts,
                detail="no valid disparity in the gap",
            )
        # second degree (3.2.6), robust: a few wrong matches on the segments do not move it
        expected_d = robust_polyfit(cuv[:, 0], cd, 2, params.merge_gap_disparity_tol)
        if expected_d is None:
            return fail(
                "centre-curve disparities",
                int(valid.sum()),
                3,
                pixels=centre,
                detail="too few consistent disparities on the segments to predict the gap",
            )
        if params.merge_gap_expectation == "in front":
            lowest = float(np.min(expected_d(gap_u)))
            if lowest <= 0.0:
                return fail(
                    "expected gap disparity",
                    lowest,
                    0.0,
                    pixels=gap_pts,
                    detail="the segments' disparities predict no point in front of the cameras "
                    "across the gap: not one line",
                )
        exp_gap = expected_d(gap_u[gap_ok])
        diff = float(np.median(gap_disp[gap_ok] - exp_gap))
        measured, expected = float(np.median(gap_disp[gap_ok])), float(np.median(exp_gap))
        if diff < -params.merge_gap_disparity_tol:
            return fail(
                "gap disparity minus expected",
                diff,
                -params.merge_gap_disparity_tol,
                pixels=gap_pts,
                detail=f"gap {measured:.2f} px, expected {expected:.2f} px (farther than the line)",
            )
        gap_borders = np.concatenate([on_fit(fits[0], gap_pts), on_fit(fits[1], gap_pts)], axis=1)
        occluded = np.zeros(len(gap_pts), dtype=bool)
        occluded[gap_ok] = gap_disp[gap_ok] - exp_gap > params.merge_gap_disparity_tol
        seen = on_edge(edge_map, gap_borders[:, 0:2]) & on_edge(edge_map, gap_borders[:, 2:4])
        # within M of an end the end directions (eq. 66, read over M px) predict the line
        reach = np.minimum(gap_u - lo, hi - gap_u) <= params.merge_inner_distance
        share = float(np.mean(seen | occluded | reach))
        if share < params.merge_min_gap_evidence:  # never with 0 (off)
            return fail(
                "gap evidence",
                share,
                params.merge_min_gap_evidence,
                pixels=gap_pts[~(seen | occluded | reach)],
                detail="share of the gap where an edge shows the line or an occluder hides it",
            )
        # the merged line follows the joint fits across the gap (a's end to b's start)
        if np.linalg.norm(gap_borders[0, 0:2] - pa[-1, 0:2]) > np.linalg.norm(
            gap_borders[-1, 0:2] - pa[-1, 0:2]
        ):
            gap_borders = gap_borders[::-1]
        pairs = np.concatenate([pa, gap_borders, pb])

    merged = line_from_pairs(
        new_id,
        pairs,
        joint.border1,
        joint.border2,
        fits[0],
        fits[1],
        tuple(a.source_ids) + tuple(b.source_ids),
    )
    gap = float(max(hi - lo, 0.0))
    record = MergeRecord(
        new_id=new_id,
        first_id=a.id,
        second_id=b.id,
        first_end=END_NAMES[joint.ends[0]],
        second_end=END_NAMES[joint.ends[1]],
        end_direction_diff=joint.end_diff,
        link_direction_diff=joint.link_diff,
        fit_mse=(fits[0].mse, fits[1].mse),
        gap_length_px=gap,
        gap_disparity=measured,
        expected_disparity=expected,
        gap_evidence=share,
        links=links,
        gap_points=gap_pts,
    )
    return _Outcome(merged=merged, record=record, gap=gap)


SCREEN_MARGIN = 1e-9
"""Screened values this close to a limit or a tie are left to the full test of
:func:`_test_pair`."""


def _screen_directions(
    todo: list[tuple[int, int]], ends: dict[int, _Ends], params: Parameters
) -> dict[tuple[int, int], tuple[str, float, np.ndarray, str]]:
    """The end and link direction tests of :func:`_test_pair` on all ``todo`` pairs at once.

    Returns ``(test, measured, links, ends_detail)`` of each pair that
    certainly fails one of them, so only the others reach the joint fits;
    a pair whose values lie within :data:`SCREEN_MARGIN` of a limit or of a
    tie in choosing its ends is not screened.
    """
    if not todo:
        return {}
    ii = [i for i, _ in todo]
    jj = [j for _, j in todo]
    centres_a = np.stack([ends[i].centres for i in ii])  # (P, 2 ends, 2)
    centres_b = np.stack([ends[j].centres for j in jj])
    dist = np.linalg.norm(centres_a[:, :, None, :] - centres_b[:, None, :, :], axis=3).reshape(
        len(todo), 4
    )
    best = np.argmin(dist, axis=1)
    rows = np.arange(len(todo))
    ordered = np.sort(dist, axis=1)
    clear = ordered[:, 1] - ordered[:, 0] > SCREEN_MARGIN
    ea, eb = best // 2, best % 2
    A = np.stack([ends[i].extremes for i in ii])[rows, ea]  # (P, 2 sides, 2)
    B = np.stack([ends[j].extremes for j in jj])[rows, eb]
    straight = np.linalg.norm(A[:, 0] - B[:, 0], axis=1) + np.linalg.norm(A[:, 1] - B[:, 1], axis=1)
    crossed = np.linalg.norm(A[:, 0] - B[:, 1], axis=1) + np.linalg.norm(A[:, 1] - B[:, 0], axis=1)
    clear &= np.abs(crossed - straight) > SCREEN_MARGIN
    swap = crossed < straight
    match = np.where(swap[:, None], [1, 0], [0, 1])
    B = B[rows[:, None], match]
    links = np.concatenate([A, B], axis=2)  # (P, 2 sides, 4)
    theta_a = np.stack([ends[i].directions for i in ii])[rows, ea]  # (P, 2)
    theta_b = np.stack([ends[j].directions for j in jj])[rows, eb][rows[:, None], match]
    limit = params.max_extreme_diff
    end_diff = np.max(angle_difference(theta_a, theta_b), axis=1)
    clear &= np.abs(end_diff - limit) > SCREEN_MARGIN
    link_vec = links[..., 2:4] - links[..., 0:2]
    link_len = np.linalg.norm(link_vec, axis=2)
    usable = link_len >= params.merge_min_link_length
    clear_links = np.all(np.abs(link_len - params.merge_min_link_length) > SCREEN_MARGIN, axis=1)
    theta_link = np.arctan2(link_vec[..., 1], link_vec[..., 0])
    per_side = np.maximum(
        angle_difference(theta_link, theta_a), angle_difference(theta_link, theta_b)
    )
    link_diff = np.max(np.where(usable, per_side, -np.inf), axis=1)
    end_fails = clear & (end_diff > limit)
    link_fails = (
        clear
        & ~end_fails
        & clear_links
        & (link_diff > limit)
        & (np.abs(link_diff - limit) > SCREEN_MARGIN)
    )
    out = {}
    for p in np.nonzero(end_fails | link_fails)[0]:
        detail = f"with line {todo[p][1]}; ends {END_NAMES[ea[p]]}/{END_NAMES[eb[p]]}"
        if end_fails[p]:
            out[todo[p]] = ("end direction difference", float(end_diff[p]), links[p], detail)
        else:
            out[todo[p]] = ("link direction difference", float(link_diff[p]), links[p], detail)
    return out


def merge_lines(
    lines: Sequence[LineCandidate],
    depth: DepthEstimate,
    features: FeatureExtraction,
    preprocessed: PreprocessedPair,
    params: Parameters,
    progress=None,
    cancel=None,
) -> Merging:
    """Join segments of the same energy line until no pair merges (3.2.6, Figure 90).

    Uses ``depth.disparity`` (NaN where invalid) and ``features.edge_map_initial``
    (Canny's map, the gap evidence); ``preprocessed`` is part of the stage interface but not
    needed here.
    Each round tests every pair not tested before and merges the passing pair
    with the shortest gap; the merged line replaces both and is tested again.
    """
    current = {line.id: line for line in lines}
    members: dict[int, tuple[int, ...]] = {line.id: (line.id,) for line in lines}
    used = [line.id for line in lines] + [s for line in lines for s in line.source_ids]
    next_id = max(used, default=0) + 1
    disparity = depth.disparity_map  # computed where read (pipeline.depth.LazyMap)
    inner = float(params.merge_inner_distance)
    ends = {lid: _ends(line, inner) for lid, line in current.items() if len(line.pairs) >= 2}
    n_tested = 0  # pairs tested in earlier rounds (progress only)
    passing: dict[
        tuple[int, int], _Outcome
    ] = {}  # tested pairs that merge, both lines still current
    rejections: list[Rejection] = []
    records: list[MergeRecord] = []
    report(progress, 0.0, "merging", cancel)
    n = len(ends)
    expected_tests = max(n * (n - 1) // 2, 1)  # the first round; each merge adds up to n - 2 more
    ids = sorted(ends)
    todo = [(i, j) for m, i in enumerate(ids) for j in ids[m + 1 :]]
    fraction = 0.0
    while True:
        screened = _screen_directions(todo, ends, params)
        outcomes: list[_Outcome | None] = [None] * len(todo)
        joints: list[tuple[int, _Joint]] = []
        for k, (i, j) in enumerate(todo):
            if (i, j) in screened:
                test, measured, links, detail = screened[(i, j)]
                pixels = np.rint(links.reshape(-1, 2)).astype(np.int32)
                outcomes[k] = _Outcome(
                    failure=Rejection(
                        STAGE, "pair", i, test, measured, params.max_extreme_diff, pixels, detail
                    )
                )
                continue
            tested_angles = _angle_tests(current[i], current[j], ends[i], ends[j], params)
            if isinstance(tested_angles, _Outcome):
                outcomes[k] = tested_angles
            else:
                joints.append((k, tested_angles))
        for done, ((k, joint), fits) in enumerate(
            zip(
                joints, _joint_fits([j for _, j in joints], params.parabola_angle_step), strict=True
            )
        ):
            outcomes[k] = _gap_test(
                joint, fits, next_id, disparity, features.edge_map_initial, params
            )
            if done % 16 == 0:
                fraction = max(
                    fraction, min(0.95, (n_tested + k) / (expected_tests + len(records) * n))
                )
                report(
                    progress,
                    fraction,
                    f"merging: {n_tested + k} pairs tested, {len(records)} merged",
                    cancel,
                )
        n_tested += len(todo)
        for key, outcome in zip(todo, outcomes, strict=True):
            assert outcome is not None  # every pair got one above
            if outcome.failure is not None:
                rejections.append(outcome.failure)
            elif outcome.merged is not None:
                passing[key] = outcome
        if not passing:
            break
        _, (i, j) = min((o.gap, key) for key, o in passing.items())
        outcome = passing[(i, j)]
        merged, record = outcome.merged, outcome.record
        assert merged is not None and record is not None  # passing holds merges only
        if merged.id != next_id:  # tested in an earlier round: give it the next free id
            merged = line_from_pairs(
                next_id,
                merged.pairs,
                merged.border1,
                merged.border2,
                merged.fit1,
                merged.fit2,
                merged.source_ids,
            )
            record = replace(record, new_id=next_id)
        records.append(record)
        members[merged.id] = members.pop(i) + members.pop(j)
        for lid in (i, j):
            del current[lid], ends[lid]
        passing = {key: o for key, o in passing.items() if not {i, j} & set(key)}
        current[merged.id] = merged
        ends[merged.id] = _ends(merged, inner)
        next_id += 1
        # every other pair was tested in an earlier round: only the new line's are new
        todo = [(lid, merged.id) for lid in sorted(ends) if lid != merged.id]
    report(progress, 1.0, "merging done", cancel)
    input_ids = {line.id for line in lines}
    kept = tuple(line for line in lines if line.id in current)
    new = tuple(current[lid] for lid in sorted(current) if lid not in input_ids)
    merges = tuple(members[line.id] for line in new)
    return Merging(
        lines=kept + new, merges=merges, rejections=tuple(rejections), records=tuple(records)
    )
