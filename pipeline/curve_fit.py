"""The rotated parabola fit of 3.2.3.1 (eq. 36-45), vectorised over every rotation and many point sets.

The method rotates a border's points through angles in [0, pi) in discrete
steps, fits ``v = a0 + a1 u + a2 u^2`` by least squares at each rotation
(eq. 39-45) and keeps the rotation with the smallest residual (eq. 40).

The least-squares system of eq. 44 only needs the power sums
``sum u^p`` (p <= 4), ``sum u^q v`` (q <= 2) and ``sum v^2`` of the rotated
points, and each of those is a fixed linear combination of the raw moments
``sum x^i y^j`` (i + j <= 4) of the unrotated points. So the moments are
computed once per point set (one ``bincount`` per moment for all sets at
once) and every rotation costs a handful of operations, independent of the
number of points. Points are centred and scaled per set first so the sums
stay well conditioned; the fit is converted back to image coordinates at the
end. Moments add up, which the parallel border search uses to test unions of
clusters without touching their points again.
"""

from __future__ import annotations

from dataclasses import dataclass
from math import comb

import numpy as np

from .lines import BorderFit

#: Monomials ``x^i y^j`` with ``i + j <= 4``; a moment vector lists their sums in this order.
MONOMIALS: tuple[tuple[int, int], ...] = tuple((i, d - i) for d in range(5) for i in range(d + 1))
_MONOMIAL_INDEX = {m: n for n, m in enumerate(MONOMIALS)}
#: Power sums of the centred points needed by eq. 44 and eq. 40: (p, q) means ``sum u^p v^q``.
#: (``sum u`` and ``sum v`` vanish for centred points, ``sum 1`` is the count.)
_POWER_SUMS = ((2, 0), (3, 0), (4, 0), (1, 1), (2, 1), (0, 2))
_CHUNK_ROWS = 256


def rotation_angles(angle_step: float) -> np.ndarray:
    """The rotations tried by the fit: ``0, step, 2 step, ...`` below pi."""
    return np.arange(int(np.ceil(np.pi / angle_step - 1e-9)), dtype=np.float64) * angle_step


def rotation_transform(angles: np.ndarray) -> tuple[tuple[tuple[int, np.ndarray], ...], ...]:
    """For each power sum, the monomials it needs and their weights at every angle.

    With ``u = c x + s y`` and ``v = -s x + c y``,
    ``u^p v^q = sum_ij C(p,i) C(q,j) c^i s^(p-i) (-s)^j c^(q-j) x^(i+j) y^(p+q-i-j)``;
    only monomials of degree p + q occur.
    """
    c, s = np.cos(angles), np.sin(angles)
    out = []
    for p, q in _POWER_SUMS:
        terms: dict[int, np.ndarray] = {}
        for i in range(p + 1):
            for j in range(q + 1):
                coefficient = comb(p, i) * comb(q, j) * c ** i * s ** (p - i) * (-s) ** j * c ** (q - j)
                m = _MONOMIAL_INDEX[(i + j, p + q - i - j)]
                terms[m] = terms.get(m, 0.0) + coefficient
        out.append(tuple(terms.items()))
    return tuple(out)


def _centred_moments(moments: np.ndarray):
    """Shift moments to the points' centroid and scale them to unit RMS radius.

    Returns ``(centred moments, centroid (G, 2), radius (G,))`` in the input's coordinates.
    """
    n = np.maximum(moments[:, 0], 1e-300)
    mx, my = moments[:, _MONOMIAL_INDEX[(1, 0)]] / n, moments[:, _MONOMIAL_INDEX[(0, 1)]] / n
    powx = [np.ones_like(mx), -mx, mx * mx, -mx ** 3, mx ** 4]
    powy = [np.ones_like(my), -my, my * my, -my ** 3, my ** 4]
    centred = np.zeros_like(moments)
    for t, (i, j) in enumerate(MONOMIALS):
        for a in range(i + 1):
            for b in range(j + 1):
                centred[:, t] += comb(i, a) * comb(j, b) * powx[i - a] * powy[j - b] * moments[:, _MONOMIAL_INDEX[(a, b)]]
    radius = np.sqrt(np.maximum(centred[:, _MONOMIAL_INDEX[(2, 0)]] + centred[:, _MONOMIAL_INDEX[(0, 2)]], 0) / n)
    radius[~(radius > 1e-12)] = 1.0
    for t, (i, j) in enumerate(MONOMIALS):
        centred[:, t] /= radius ** (i + j)
    return centred, np.stack([mx, my], 1), radius


def _residuals(moments: np.ndarray, transform):
    """Residual (eq. 40) at every angle of centred, unit-radius moments, and the pieces to solve eq. 45."""
    sums = []
    for terms in transform:
        total = None
        for m, weight in terms:
            term = moments[:, m, None] * weight[None, :]
            total = term if total is None else np.add(total, term, out=total)
        sums.append(total)
    s2, s3, s4, t1, t2, v2 = sums
    n = moments[:, 0, None]
    # normal equations [[n, 0, s2], [0, s2, s3], [s2, s3, s4]] a = [0, t1, t2] (sum u = sum v = 0)
    c11 = n * s4 - s2 * s2
    c12 = -n * s3
    c22 = n * s2
    det = s2 * c11 - n * s3 * s3
    q = c11 * t1 * t1
    q += 2 * c12 * t1 * t2
    q += c22 * t2 * t2
    ok = det > 1e-10 * np.maximum(n, 1.0) ** 3
    with np.errstate(divide="ignore", invalid="ignore"):
        residual = np.where(ok, np.maximum(v2 - q / det, 0.0), np.inf)
    return residual, (s2, s3, t1, t2, c11, c12, c22, det)


@dataclass(frozen=True)
class MomentFrame:
    """Per point set: the centre and scale the moments were taken in."""

    centre: np.ndarray  # (G, 2)
    scale: np.ndarray  # (G,)


def group_frame(xy: np.ndarray, group: np.ndarray, n_groups: int) -> MomentFrame:
    """Centroid and RMS radius of each group's points (scale 1 for degenerate groups)."""
    xy = np.asarray(xy, np.float64)
    count = np.maximum(np.bincount(group, minlength=n_groups), 1)
    centre = np.stack([np.bincount(group, xy[:, 0], n_groups), np.bincount(group, xy[:, 1], n_groups)], 1)
    centre /= count[:, None]
    d = xy - centre[group]
    scale = np.sqrt(np.bincount(group, (d * d).sum(1), n_groups) / count)
    scale[~(scale > 1e-9)] = 1.0
    return MomentFrame(centre, scale)


def point_moments(xy: np.ndarray, group: np.ndarray, n_groups: int, frame: MomentFrame,
                  frame_index: np.ndarray | None = None) -> np.ndarray:
    """Raw moments (G, 15) of each group's points in the centred, scaled coordinates of ``frame``.

    ``frame_index`` maps each point to the row of ``frame`` to use (default: its group).
    """
    xy = np.asarray(xy, np.float64)
    idx = group if frame_index is None else frame_index
    xs = (xy[:, 0] - frame.centre[idx, 0]) / frame.scale[idx]
    ys = (xy[:, 1] - frame.centre[idx, 1]) / frame.scale[idx]
    xp = [np.ones_like(xs), xs, xs * xs, xs ** 3, xs ** 4]
    yp = [np.ones_like(ys), ys, ys * ys, ys ** 3, ys ** 4]
    out = np.empty((n_groups, len(MONOMIALS)))
    for n, (i, j) in enumerate(MONOMIALS):
        out[:, n] = np.bincount(group, xp[i] * yp[j], n_groups)
    return out


def fit_moments(moments: np.ndarray, angles: np.ndarray, transform=None):
    """Least squares (eq. 45) at every angle; returns the best angle per set.

    ``moments`` (G, 15) are raw moments in any frame (for example from
    :func:`point_moments`). Returns ``(angle_index, coefficients (G, 3),
    residual (G,))`` in that same frame; the residual is eq. 40 (infinite
    when the normal equations are singular at every angle).
    """
    moments = np.atleast_2d(np.asarray(moments, np.float64))
    if transform is None:
        transform = rotation_transform(angles)
    centred, centroid, radius = _centred_moments(moments)
    g = len(moments)
    best = np.zeros(g, np.int64)
    coefficients = np.zeros((g, 3))
    residual = np.zeros(g)
    for start in range(0, g, _CHUNK_ROWS):
        part = slice(start, min(start + _CHUNK_ROWS, g))
        res, (s2, s3, t1, t2, c11, c12, c22, det) = _residuals(centred[part], transform)
        k = np.argmin(res, axis=1)
        rows = np.arange(len(k))
        best[part] = k
        residual[part] = res[rows, k]
        s2, s3, t1, t2 = s2[rows, k], s3[rows, k], t1[rows, k], t2[rows, k]
        c11, c12, c22, det = c11[rows, k], c12[rows, k], c22[rows, k], det[rows, k]
        with np.errstate(divide="ignore", invalid="ignore"):
            coefficients[part] = np.stack([(s2 * s3 * t1 - s2 * s2 * t2) / det, (c11 * t1 + c12 * t2) / det,
                                           (c12 * t1 + c22 * t2) / det], 1)
    coefficients = to_image_coefficients(coefficients, angles[best], MomentFrame(centroid, radius))
    return best, coefficients, residual * radius ** 2


@dataclass(frozen=True)
class GroupFits:
    """Rotated parabola fits of many point sets (arrays indexed by set)."""

    angle: np.ndarray  # (G,) alpha of the best rotation
    coefficients: np.ndarray  # (G, 3) a0 a1 a2 in image coordinates (eq. 39)
    mse: np.ndarray  # (G,) mean squared residual along v, px^2
    u_range: np.ndarray  # (G, 2) extent of the points along u
    max_abs_slope: np.ndarray  # (G,) largest |dv/du| over u_range (3.2.3.3)
    count: np.ndarray  # (G,) points fitted
    frame: MomentFrame  # centre and scale of each set's moments

    def fit(self, g: int) -> BorderFit:
        return BorderFit(angle=float(self.angle[g]), coefficients=tuple(float(a) for a in self.coefficients[g]),
                         mse=float(self.mse[g]), u_range=(float(self.u_range[g, 0]), float(self.u_range[g, 1])))

    def valid(self, max_mse: float, max_slope: float) -> np.ndarray:
        """Border validation of 3.2.3.3: MSE <= max_mse and |slope| < max_slope over the interval."""
        return (self.mse <= max_mse) & (self.max_abs_slope < max_slope)


def to_image_coefficients(coefficients: np.ndarray, angle: np.ndarray, frame: MomentFrame) -> np.ndarray:
    """Convert ``v' = a0 + a1 u' + a2 u'^2`` in centred, scaled coordinates to image ``(u, v)``."""
    c, s = np.cos(angle), np.sin(angle)
    cx, cy = frame.centre[:, 0], frame.centre[:, 1]
    sc = frame.scale
    uc, vc = cx * c + cy * s, -cx * s + cy * c
    a0, a1, a2 = coefficients[:, 0], coefficients[:, 1], coefficients[:, 2]
    return np.stack([vc + sc * a0 - a1 * uc + a2 * uc * uc / sc, a1 - 2 * a2 * uc / sc, a2 / sc], 1)


def fit_groups(xy: np.ndarray, group: np.ndarray, n_groups: int, angle_step: float,
               chunk: int = 4096) -> GroupFits:
    """Fit a rotated parabola to each group of points (3.2.3.1), all rotations at once."""
    xy = np.asarray(xy, np.float64).reshape(-1, 2)
    group = np.asarray(group, np.int64)
    angles = rotation_angles(angle_step)
    transform = rotation_transform(angles)
    frame = group_frame(xy, group, n_groups)
    moments = point_moments(xy, group, n_groups, frame)
    best = np.zeros(n_groups, np.int64)
    coefficients = np.zeros((n_groups, 3))
    residual = np.zeros(n_groups)
    for start in range(0, n_groups, chunk):
        part = slice(start, min(start + chunk, n_groups))
        best[part], coefficients[part], residual[part] = fit_moments(moments[part], angles, transform)
    angle = angles[best]
    count = np.bincount(group, minlength=n_groups)
    mse = residual * frame.scale ** 2 / np.maximum(count, 1)
    image_coefficients = to_image_coefficients(coefficients, angle, frame)
    u = xy[:, 0] * np.cos(angle[group]) + xy[:, 1] * np.sin(angle[group])
    u_range = np.zeros((n_groups, 2))
    u_range[:, 0], u_range[:, 1] = np.inf, -np.inf
    np.minimum.at(u_range[:, 0], group, u)
    np.maximum.at(u_range[:, 1], group, u)
    empty = count == 0
    u_range[empty] = 0.0
    a1, a2 = image_coefficients[:, 1], image_coefficients[:, 2]
    max_abs_slope = np.maximum(np.abs(a1 + 2 * a2 * u_range[:, 0]), np.abs(a1 + 2 * a2 * u_range[:, 1]))
    max_abs_slope[~np.isfinite(residual)] = np.inf
    return GroupFits(angle, image_coefficients, mse, u_range, max_abs_slope, count, frame)


def fit_rotated_parabola(xy: np.ndarray, angle_step: float) -> BorderFit:
    """Fit one set of ``(x, y)`` points (3.2.3.1)."""
    xy = np.asarray(xy, np.float64).reshape(-1, 2)
    return fit_groups(xy, np.zeros(len(xy), np.int64), 1, angle_step).fit(0)
