"""Stereo ground truth: one energy line marked in both rectified views gives its true depth.

In a rectified pair a point of the line at row ``y`` and column ``x`` in the
left view is seen at ``(x - d, y)`` in the right view, with ``d = f B / Z``
(eq. 53 through the calibration's ``Q``). Two operations:

* :func:`propose_right` searches each left stroke point's row for the best
  match of a small patch across the wire (zero-mean normalised correlation,
  disparities ``0..max``, sub-pixel by a parabola through the best three
  costs), giving the right-view stroke to accept or redraw.
* :func:`stereo_line` intersects each row of the left centre line with the
  right-view strokes: the disparity where the line crosses rows, hence depth and
  3D points. Where the line runs within ``min_angle_deg`` of the rows the
  crossing is ill-posed (the case the depth stage flags, section 3.4): those
  points are *not measurable* and get a disparity interpolated along the curve.
"""

from __future__ import annotations

from dataclasses import dataclass

import cv2
import numpy as np

from pipeline.errors import InputError
from pipeline.line_disparity import robust_spread
from pipeline.progress import report

from .truth import LineInstance, Stroke

DEFAULT_MIN_ANGLE_DEG = 5.0
"""Stretches within this many degrees of the rows are not measurable."""
STEP_PX = 1.0
"""Arc-length spacing of the centre-line points."""
SIGMA_PX = 1.0
"""Gaussian weight across the wire (px; at least half the stroke width): the wire, not the
background."""
ALONG_PX = 3.0
SMOOTH_PX = 7
STEP_PENALTY = 0.1
"""Cost (in 1 - correlation) of a 1 px disparity step between neighbouring curve points."""
"""Half-window (points, ~px) of the smoothing of proposed disparities along the curve."""
_CHUNK = 128
_REMAP_ROWS = 32000


def centre_polylines(strokes) -> list[np.ndarray]:
    """The centre polylines ``(N, 2)`` of the non-erase strokes, in order."""
    return [s.points_array() for s in strokes if s.kind != "erase"]


def resample(points: np.ndarray, step: float = STEP_PX) -> np.ndarray:
    """Points every ``step`` px of arc length along the polyline (both ends kept)."""
    points = np.asarray(points, dtype=np.float64).reshape(-1, 2)
    if len(points) < 2:
        return points.copy()
    keep = np.r_[True, np.any(np.diff(points, axis=0) != 0, axis=1)]
    points = points[keep]
    if len(points) < 2:
        return points
    arc = np.r_[0.0, np.cumsum(np.linalg.norm(np.diff(points, axis=0), axis=1))]
    at = np.r_[np.arange(0.0, arc[-1], step), arc[-1]]
    return np.column_stack([np.interp(at, arc, points[:, 0]), np.interp(at, arc, points[:, 1])])


def tangents(points: np.ndarray) -> np.ndarray:
    """Unit tangents ``(N, 2)`` of a resampled polyline (central differences)."""
    if len(points) < 2:
        return np.tile([0.0, 1.0], (len(points), 1))
    t = np.gradient(points, axis=0)
    norm = np.linalg.norm(t, axis=1, keepdims=True)
    return t / np.where(norm > 0, norm, 1.0)


def crosses_rows(points: np.ndarray, min_angle_deg: float = DEFAULT_MIN_ANGLE_DEG) -> np.ndarray:
    """Whether the curve at each point is more than ``min_angle_deg`` away from the rows (bool)."""
    return np.abs(tangents(points)[:, 1]) > np.sin(np.radians(min_angle_deg))


def _fill_along(values: np.ndarray, good: np.ndarray) -> np.ndarray:
    """``values`` where ``good``, elsewhere interpolated linearly along the index (ends held)."""
    idx = np.arange(len(values))
    if not np.any(good):
        return np.full(len(values), np.nan)
    return np.interp(idx, idx[good], values[good])


@dataclass(frozen=True)
class Proposal:
    """A proposed right-view stroke for one left-view stroke."""

    points_left: np.ndarray  # (N, 2) resampled left centre line
    disparity: np.ndarray  # (N,) px; interpolated where not measurable
    measurable: np.ndarray  # (N,) bool: crosses rows and matched well
    score: np.ndarray  # (N,) best zero-mean normalised correlation

    @property
    def points_right(self) -> np.ndarray:
        return self.points_left - np.column_stack([self.disparity, np.zeros(len(self.disparity))])

    def stroke(self, width: float) -> Stroke:
        """The proposal as one right-view polyline stroke ``width`` px wide."""
        return Stroke(
            "polyline",
            tuple((round(float(x), 3), round(float(y), 3)) for x, y in self.points_right),
            width,
        )


def _grey(image: np.ndarray) -> np.ndarray:
    image = np.asarray(image)
    if image.ndim == 3:
        image = (
            cv2.cvtColor(image[..., :3], cv2.COLOR_RGB2GRAY)
            if image.shape[2] >= 3
            else image[..., 0]
        )
    return image.astype(np.float32)


def propose_right(
    points: np.ndarray,
    left: np.ndarray,
    right: np.ndarray,
    max_disparity: int,
    width: float = 2.0,
    min_angle_deg: float = DEFAULT_MIN_ANGLE_DEG,
    min_score: float = 0.5,
    progress=None,
    cancel=None,
) -> Proposal:
    """Match a left stroke along its rows in the right view (the patch search of this module's doc).

    The patch runs ``2 * max(4, 1.5 width)`` px across the wire and 5 px along
    it, sampled every 0.5 px across; points where the curve is near
    horizontal or the best correlation is below ``min_score`` take the
    disparity interpolated from their neighbours along the curve.
    """
    if max_disparity < 1:
        raise InputError(f"the disparity range must be at least 1 px, got {max_disparity!r}")
    grey_l, grey_r = _grey(left), _grey(right)
    if grey_l.shape != grey_r.shape:
        raise InputError(f"the views differ in size: {grey_l.shape[::-1]} and {grey_r.shape[::-1]}")
    pts = resample(points)
    t = tangents(pts)
    n = np.column_stack([-t[:, 1], t[:, 0]])
    sigma = max(SIGMA_PX, 0.5 * float(width))
    half = 3.0 * sigma
    across = np.arange(-half, half + 1e-9, 0.5)
    along = np.arange(-ALONG_PX, ALONG_PX + 1e-9, 1.0)
    a, b = (v.ravel() for v in np.meshgrid(along, across))
    weight = np.exp(-0.5 * (b / sigma) ** 2).astype(np.float32)
    weight /= weight.sum()
    offsets = a[None, :, None] * t[:, None, :] + b[None, :, None] * n[:, None, :]  # (N, P, 2)
    samples = (pts[:, None, :] + offsets).astype(np.float32)
    D = int(max_disparity) + 1
    disparities = np.arange(D, dtype=np.float32)
    scores = np.empty((len(pts), D), dtype=np.float32)
    chunk = max(1, min(_CHUNK, _REMAP_ROWS // samples.shape[1]))  # cv2.remap maps stay < 32767 rows
    for start in range(0, len(pts), chunk):
        report(progress, start / max(len(pts), 1), "matching the stroke in the right view", cancel)
        s = samples[start : start + chunk]  # (C, P, 2)
        lp = cv2.remap(
            grey_l, s[..., 0], s[..., 1], cv2.INTER_LINEAR, borderMode=cv2.BORDER_REPLICATE
        )
        mx = (s[..., 0].reshape(-1, 1) - disparities[None, :]).astype(np.float32)  # (C*P, D)
        my = np.repeat(s[..., 1].reshape(-1, 1), D, axis=1).astype(np.float32)
        rp = cv2.remap(grey_r, mx, my, cv2.INTER_LINEAR, borderMode=cv2.BORDER_REPLICATE)
        rp = rp.reshape(s.shape[0], s.shape[1], D)
        lz = lp - (lp * weight).sum(axis=1, keepdims=True)
        rz = rp - np.einsum("p,cpd->cd", weight, rp)[:, None, :]
        num = np.einsum("cp,cpd->cd", lz * weight, rz)
        den = (
            np.sqrt(
                (lz * lz * weight).sum(axis=1)[:, None] * np.einsum("p,cpd->cd", weight, rz * rz)
            )
            + 1e-6
        )
        scores[start : start + chunk] = num / den
    crossing = crosses_rows(pts, min_angle_deg)
    best = _smooth_path(np.where(crossing[:, None], 1.0 - scores, 0.0))
    rows = np.arange(len(pts))
    lo, hi = np.clip(best - 1, 0, D - 1), np.clip(best + 1, 0, D - 1)
    c0, c1, c2 = scores[rows, lo], scores[rows, best], scores[rows, hi]
    curvature = c0 - 2 * c1 + c2
    inner = (best > 0) & (best < D - 1) & (curvature < 0)
    shift = np.where(inner, 0.5 * (c0 - c2) / np.where(inner, curvature, -1.0), 0.0)
    disparity = best + np.clip(shift, -0.5, 0.5)
    good = crossing & (c1 >= min_score)
    report(progress, 1.0, "right-view stroke proposed", cancel)
    planar = _plane_fit(pts, disparity, good)
    final = planar if planar is not None else _smooth_along(_fill_along(disparity, good))
    return Proposal(pts, final, good, scores[rows, best])


def _plane_fit(
    pts: np.ndarray, disparity: np.ndarray, good: np.ndarray, passes: int = 4
) -> np.ndarray | None:
    """Disparity ``a x + b y + c`` fitted robustly to the matched points, or None when it does not
    hold.

    A wire hangs in a vertical plane and the disparity ``f B / Z`` of a
    plane's points is affine in the image coordinates (``1 / Z`` is, eq. 53),
    so one span's disparity is such a function along its whole image; the fit
    drops points more than 3 robust deviations (at least 0.3 px) off and is
    refused when under half of the matched points agree.
    """
    if np.count_nonzero(good) < 10:
        return None
    design = np.column_stack([pts, np.ones(len(pts))])
    inliers = good.copy()
    for _ in range(passes):
        coef, *_ = np.linalg.lstsq(design[inliers], disparity[inliers], rcond=None)
        residual = np.abs(design @ coef - disparity)
        spread = robust_spread(residual[inliers])
        inliers = good & (residual <= max(3.0 * spread, 0.3))
        if np.count_nonzero(inliers) < max(10, 0.5 * np.count_nonzero(good)):
            return None
    return design @ coef


def _smooth_path(cost: np.ndarray, penalty: float = STEP_PENALTY) -> np.ndarray:
    """The disparity path of least total cost along the curve, moving at most 1 px per point.

    Dynamic programming over ``cost`` (N, D): a wire's disparity changes
    slowly along it, so a neighbouring wire's or the background's better
    match at one point cannot pull the path away.
    """
    n, d = cost.shape
    total = cost[0].astype(np.float64).copy()
    back = np.zeros((n, d), dtype=np.int64)
    for i in range(1, n):
        options = np.stack(
            [total, np.r_[np.inf, total[:-1]] + penalty, np.r_[total[1:], np.inf] + penalty]
        )
        pick = np.argmin(options, axis=0)
        back[i] = np.arange(d) + np.array([0, -1, 1])[pick]
        total = options[pick, np.arange(d)] + cost[i]
    path = np.empty(n, dtype=np.int64)
    path[-1] = int(np.argmin(total))
    for i in range(n - 1, 0, -1):
        path[i - 1] = back[i, path[i]]
    return path


def _smooth_along(values: np.ndarray, half: int = SMOOTH_PX) -> np.ndarray:
    """Running median then running mean over ``2 half + 1`` points along the curve (ends clamped).

    A wire's disparity ``f B / Z`` changes slowly along it; per-point matches are noisy.
    """
    if len(values) < 3 or np.isnan(values).all():
        return values
    index = np.clip(
        np.arange(len(values))[:, None] + np.arange(-half, half + 1)[None, :], 0, len(values) - 1
    )
    median = np.median(values[index], axis=1)
    return median[index].mean(axis=1)


def _profiles(
    grey: np.ndarray, centres: np.ndarray, t: np.ndarray, n: np.ndarray, s: np.ndarray
) -> np.ndarray:
    """Grey values across the curve ``(N, len(s))``, averaged over 5 px along it."""
    along = np.arange(-2.0, 2.0 + 1e-9, 1.0)
    pos = (
        centres[:, None, None, :]
        + along[None, :, None, None] * t[:, None, None, :]
        + s[None, None, :, None] * n[:, None, None, :]
    ).astype(np.float32)
    values = cv2.remap(
        grey,
        pos[..., 0].reshape(len(centres), -1),
        pos[..., 1].reshape(len(centres), -1),
        cv2.INTER_LINEAR,
        borderMode=cv2.BORDER_REPLICATE,
    )
    return values.reshape(len(centres), len(along), len(s)).mean(axis=1)


@dataclass(frozen=True)
class StereoLine:
    """One line's stereo truth: left centre-line points, disparity, measurability and 3D points."""

    line_id: int
    points_left: np.ndarray  # (N, 2) px
    disparity: np.ndarray  # (N,) px, interpolated where not measurable (NaN when nothing is)
    measurable: np.ndarray  # (N,) bool
    xyz: np.ndarray  # (N, 3) in the calibration's unit (eq. 53), NaN where disparity <= 0

    @property
    def depth(self) -> np.ndarray:
        return self.xyz[:, 2]


def _row_crossings(polylines: list[np.ndarray], y: float) -> np.ndarray:
    """The columns where the polylines cross row ``y`` (segments with a y-span containing it),
    deduplicated."""
    xs = []
    for line in polylines:
        if len(line) < 2:
            continue
        p, q = line[:-1], line[1:]
        y0, y1 = p[:, 1], q[:, 1]
        hit = (np.minimum(y0, y1) <= y) & (y <= np.maximum(y0, y1)) & (y0 != y1)
        if np.any(hit):
            u = (y - y0[hit]) / (y1[hit] - y0[hit])
            xs.append(p[hit, 0] + u * (q[hit, 0] - p[hit, 0]))
    if not xs:
        return np.zeros(0)
    found = np.sort(np.concatenate(xs))
    return found[np.r_[True, np.diff(found) > 1e-6]]


def world_points(points: np.ndarray, disparity: np.ndarray, Q: np.ndarray) -> np.ndarray:
    """Eq. 53: ``Q [x y d 1]^T`` in Cartesian coordinates per point; NaN where ``d <= 0`` or
    unknown."""
    Q = np.asarray(Q, dtype=np.float64)
    h = np.column_stack([points, disparity, np.ones(len(points))]) @ Q.T
    with np.errstate(divide="ignore", invalid="ignore"):
        xyz = h[:, :3] / h[:, 3:4]
    xyz[~(np.asarray(disparity) > 0) | ~(xyz[:, 2] > 0)] = np.nan
    return xyz


def stereo_line(
    line: LineInstance,
    Q: np.ndarray,
    max_disparity: float,
    min_angle_deg: float = DEFAULT_MIN_ANGLE_DEG,
) -> StereoLine | None:
    """Disparity, depth and 3D points along a line marked in both views; None without right strokes.

    Every left centre-line point (every :data:`STEP_PX` along each stroke)
    takes the right strokes' crossing of its row with a disparity in
    ``0..max_disparity``; where several qualify, the one nearest the disparity
    interpolated from the unambiguous points. Points on stretches near the
    rows, or whose row the right strokes do not cross, are not measurable.
    """
    if not line.right_strokes:
        return None
    right = centre_polylines(line.right_strokes)
    pts_all, disp_all, good_all = [], [], []
    for poly in centre_polylines(line.strokes):
        pts = resample(poly)
        ok = crosses_rows(pts, min_angle_deg)
        candidates = [pts[i, 0] - _row_crossings(right, pts[i, 1]) for i in range(len(pts))]
        candidates = [c[(c >= 0) & (c <= max_disparity)] for c in candidates]
        single = np.array([len(c) == 1 for c in candidates]) & ok
        prior = _fill_along(np.array([c[0] if len(c) == 1 else np.nan for c in candidates]), single)
        disp = np.full(len(pts), np.nan)
        for i, c in enumerate(candidates):
            if len(c) and ok[i]:
                disp[i] = (
                    c[0]
                    if len(c) == 1 or np.isnan(prior[i])
                    else c[np.argmin(np.abs(c - prior[i]))]
                )
        pts_all.append(pts)
        disp_all.append(disp)
        good_all.append(ok & np.isfinite(disp))
    if not pts_all:
        return None
    pts, disp, good = np.concatenate(pts_all), np.concatenate(disp_all), np.concatenate(good_all)
    filled = _fill_along(disp, good)
    return StereoLine(line.id, pts, filled, good, world_points(pts, filled, Q))


def distance_to_polylines(points: np.ndarray, polylines: list[np.ndarray]) -> np.ndarray:
    """Euclidean distance of each point to the nearest of the polylines (px); inf without any."""
    points = np.asarray(points, dtype=np.float64).reshape(-1, 2)
    best = np.full(len(points), np.inf)
    for line in polylines:
        p, q = (line[:-1], line[1:]) if len(line) > 1 else (line, line)
        d = q - p
        length2 = np.maximum((d * d).sum(axis=1), 1e-12)
        for start in range(0, len(points), 512):
            x = points[start : start + 512, None, :] - p[None]
            u = np.clip((x * d[None]).sum(axis=2) / length2[None], 0.0, 1.0)
            dist = np.linalg.norm(x - u[..., None] * d[None], axis=2).min(axis=1)
            best[start : start + 512] = np.minimum(best[start : start + 512], dist)
    return best
