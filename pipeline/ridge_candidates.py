"""Candidates of thin-wire ridges (3.2.3 addition, not in the dissertation; ``ridge_sigma`` > 0).

A wire one or two pixels wide has no pair of Canny borders, but
:func:`pipeline.feature_extraction.ridge_centres` finds its centre line. Each
ridge piece, joined to the pieces that continue it (:func:`_linked_pieces`), is
fitted and validated as a border would be (3.2.3.1, 3.2.3.3);
its borders are the first maximum of the gradient magnitude along the normal
of the fit on either side of it, within ``3 ridge_sigma + 1`` px. A piece
of which at least half the pixels lie on (or within 1 px of) one border-pair
candidate is that candidate again; the others are candidates after the
border-pair ones.
"""

from __future__ import annotations

from itertools import pairwise
from typing import TYPE_CHECKING

import numpy as np
from scipy.spatial import cKDTree

from .curve_fit import fit_groups
from .feature_extraction import remap_points
from .lines import LineCandidate, Rejection, draw_line_region, max_in_square
from .parameters import Parameters
from .stages import Stage

if TYPE_CHECKING:
    from .feature_extraction import FeatureExtraction

STAGE = Stage.DETECTION_2D
TEST_RIDGE_MSE = "ridge centre-line fit mean squared error (px^2)"
TEST_RIDGE_SLOPE = "ridge centre-line largest |dv/du|"
TEST_RIDGE_COVERED = "ridge pixels on one border-pair candidate (fraction)"


def ridge_candidates(
    features: FeatureExtraction, found: tuple[LineCandidate, ...], params: Parameters
) -> tuple[tuple[LineCandidate, ...], tuple[Rejection, ...], tuple[int, ...]]:
    """Candidates of the ridge pieces that are no border-pair candidate (see the module text).

    Returns the candidates (ids after ``found``'s), the rejections and each candidate's ridge label.
    """
    labels = np.asarray(features.ridge_labels)
    height, width = labels.shape
    ys, xs = np.nonzero(labels)
    piece = labels[ys, xs].astype(np.int64) - 1
    comp = _linked_pieces(xs, ys, piece, params)
    n = int(comp.max()) + 1
    first_label = np.full(n, labels.max(), np.int64)  # a line's smallest ridge label names it
    np.minimum.at(first_label, comp, piece + 1)
    xy = np.stack([xs, ys], 1).astype(np.float64)
    fits = fit_groups(xy, comp, n, params.parabola_angle_step)
    alpha = fits.angle[comp]
    u = xs * np.cos(alpha) + ys * np.sin(alpha)
    order = np.lexsort((u, comp))
    xs, ys, comp, u = xs[order], ys[order], comp[order], u[order]
    a0, a1, a2 = fits.coefficients[comp].T
    theta = np.arctan(a1 + 2 * a2 * u) + fits.angle[comp] + np.pi / 2
    normal = np.stack([np.cos(theta), np.sin(theta)], 1)
    # each ridge pixel moved onto the fitted centre line (v of eq. 39 at its u)
    v, cos, sin = a0 + a1 * u + a2 * u * u, np.cos(fits.angle[comp]), np.sin(fits.angle[comp])
    centre = np.stack([u * cos - v * sin, u * sin + v * cos], 1)
    # the border on each side: the first maximum of the gradient magnitude along the normal
    steps = np.arange(0.5, 3 * params.ridge_sigma + 1 + 1e-9, 0.5)
    magnitude = np.asarray(features.gradient_magnitude, np.float32)
    ends = []
    for side in (1.0, -1.0):
        at = centre[:, None, :] + side * steps[None, :, None] * normal[:, None, :]
        sampled = remap_points(magnitude, at.reshape(-1, 2)).reshape(len(centre), len(steps))
        falls = np.diff(sampled, axis=1) <= 0
        peak = np.where(falls.any(1), np.argmax(falls, 1), len(steps) - 1)
        ends.append(centre + side * steps[peak][:, None] * normal)
    borders = [np.clip(np.rint(e), 0, [width - 1, height - 1]).astype(np.int64) for e in ends]
    border_fits = [fit_groups(b, comp, n, params.parabola_angle_step) for b in borders]
    # a piece half on one border-pair candidate (its region grown by 1 px) is that candidate again
    canvas = np.zeros((height, width), np.float32)
    for line in found:
        draw_line_region(canvas, line, line.id)
    owner = max_in_square(canvas, xs, ys).astype(np.int64)
    on = owner > 0
    key, count = np.unique(comp[on] * (len(found) + 1) + owner[on], return_counts=True)
    covered = np.zeros(n)
    np.maximum.at(covered, key // (len(found) + 1), count)
    covered /= np.maximum(fits.count, 1)
    start = np.searchsorted(comp, np.arange(n + 1)).tolist()
    pairs_all = np.concatenate([ends[0], ends[1]], 1)
    thickness_all = np.hypot(*(ends[0] - ends[1]).T)
    fit_of = fits.fit_list(np.arange(n))
    b1_of, b2_of = (f.fit_list(np.arange(n)) for f in border_fits)
    candidates: list[LineCandidate] = []
    rejections: list[Rejection] = []
    kept: list[int] = []
    for k, (a, e) in enumerate(pairwise(start)):
        label, pixels = int(first_label[k]), np.stack([xs[a:e], ys[a:e]], 1)
        tests = (
            (TEST_RIDGE_MSE, fit_of[k].mse, params.max_fit_mse, fit_of[k].mse > params.max_fit_mse),
            (
                TEST_RIDGE_SLOPE,
                float(fits.max_abs_slope[k]),
                params.max_border_slope,
                fits.max_abs_slope[k] >= params.max_border_slope,
            ),
            (TEST_RIDGE_COVERED, float(covered[k]), 0.5, covered[k] >= 0.5),
        )
        failed = next((t for t in tests if t[3]), None)
        if failed is not None:
            rejections.append(Rejection(STAGE, "ridge", label, *failed[:3], pixels))
            continue
        pairs = pairs_all[a:e]
        candidates.append(
            LineCandidate(
                id=len(found) + len(candidates) + 1,
                border1=_distinct(borders[0][a:e]),
                border2=_distinct(borders[1][a:e]),
                fit1=b1_of[k],
                fit2=b2_of[k],
                pairs=pairs,
                centre=(pairs[:, :2] + pairs[:, 2:]) / 2,
                thickness_px=thickness_all[a:e],
            )
        )
        kept.append(label)
    return tuple(candidates), tuple(rejections), tuple(kept)


def _linked_pieces(xs: np.ndarray, ys: np.ndarray, piece: np.ndarray, params: Parameters):
    """Join ridge pieces end to end while the union is a valid border (3.2.3.3); new piece ids.

    The direction cut (Figures 75-79) splits a wire's ridge wherever clutter
    touches it; two pieces whose ends lie within ``ridge_link_gap`` px are one
    line when a rotated parabola fitted to both (3.2.3.1) has MSE <=
    ``max_fit_mse`` and |dv/du| < ``max_border_slope``. Closest ends first;
    each join is tested on the whole lines joined so far.
    """
    n = int(piece.max()) + 1
    if params.ridge_link_gap <= 0 or n < 2:
        return piece
    xy = np.stack([xs, ys], 1).astype(np.float64)
    fits = fit_groups(xy, piece, n, params.parabola_angle_step)
    u = xy[:, 0] * np.cos(fits.angle[piece]) + xy[:, 1] * np.sin(fits.angle[piece])
    order = np.lexsort((u, piece))
    start = np.searchsorted(piece[order], np.arange(n + 1))
    ends = xy[order[np.r_[start[:-1], start[1:] - 1]]]  # first ends, then last ends
    pairs = cKDTree(ends).query_pairs(params.ridge_link_gap, output_type="ndarray")
    pairs = pairs[(pairs[:, 0] % n) != (pairs[:, 1] % n)]
    gap = np.hypot(*(ends[pairs[:, 0]] - ends[pairs[:, 1]]).T)
    root = np.arange(n)
    members = {k: [k] for k in range(n)}
    points = [xy[order[a:e]] for a, e in pairwise(start.tolist())]

    def find(k: int) -> int:
        while root[k] != k:
            k = int(root[k])
        return k

    todo = (pairs[np.argsort(gap, kind="stable")] % n).tolist()
    # a union's verdict, kept while neither line changes (the same points in the same order fit
    # the same): a batch fits only the unions no earlier batch fitted as they stand
    version = [0] * n
    verdict: dict[tuple[int, int, int, int], bool] = {}
    while todo:
        # the next joins' unions, fitted at once as the lines stand, are taken in order until one
        # meets a line an earlier join of the batch changed (it is fitted anew in the next batch)
        batch = [(find(a), find(b)) for a, b in todo[:_LINK_BATCH]]
        tried = [i for i, (ra, rb) in enumerate(batch) if ra != rb]
        keys = [(ra, rb, version[ra], version[rb]) for ra, rb in (batch[i] for i in tried)]
        new = list(dict.fromkeys(key for key in keys if key not in verdict))
        unions = [members[ra] + members[rb] for ra, rb, _, _ in new]
        sizes = [sum(len(points[k]) for k in union) for union in unions]
        xy_all = np.concatenate(
            [points[k] for union in unions for k in union] or [np.zeros((0, 2))]
        )
        group = np.repeat(np.arange(len(unions)), sizes)
        ok = fit_groups(xy_all, group, len(unions), params.parabola_angle_step).valid(
            params.max_fit_mse, params.max_border_slope
        )
        verdict.update(zip(new, ok.tolist(), strict=True))
        changed: set[int] = set()
        done = len(batch)
        for i, key in zip(tried, keys, strict=True):
            ra, rb = batch[i]
            if ra in changed or rb in changed:
                done = i
                break
            if verdict[key]:
                root[rb] = ra
                members[ra] += members.pop(rb)
                changed.update((ra, rb))
                version[ra] += 1
        todo = todo[done:]
    roots = np.array([find(k) for k in range(n)])
    return np.unique(roots, return_inverse=True)[1][piece]


_LINK_BATCH = 256


def _distinct(pixels: np.ndarray) -> np.ndarray:
    """The distinct rows of ``pixels`` (x, y >= 0) in their first order."""
    _, first = np.unique(
        pixels[:, 1] * (int(pixels[:, 0].max(initial=0)) + 1) + pixels[:, 0], return_index=True
    )
    return pixels[np.sort(first)]
