"""The rotated parabola fit of 3.2.3.1 (eq. 36-45), vectorised over every rotation and many point
sets.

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
from functools import lru_cache
from math import comb

import numpy as np

from .lines import BorderFit

#: Monomials ``x^i y^j`` with ``i + j <= 4``; a moment vector lists their sums in this order.
MONOMIALS: tuple[tuple[int, int], ...] = tuple((i, d - i) for d in range(5) for i in range(d + 1))
_MONOMIAL_INDEX = {m: n for n, m in enumerate(MONOMIALS)}
#: Power sums of the centred points needed by eq. 44 and eq. 40: (p, q) means ``sum u^p v^q``.
#: (``sum u`` and ``sum v`` vanish for centred points, ``sum 1`` is the count.)
_POWER_SUMS = ((2, 0), (3, 0), (4, 0), (1, 1), (2, 1))
_CHUNK_ROWS = 128


def rotation_angles(angle_step: float) -> np.ndarray:
    """The rotations tried by the fit: ``0, step, 2 step, ...`` below pi."""
    return np.arange(int(np.ceil(np.pi / angle_step - 1e-9)), dtype=np.float64) * angle_step


@dataclass(frozen=True)
class RotationTable:
    """The rotations tried and the weights that turn moments into the power sums at each of them.

    Power sum ``k`` at angle ``a`` is ``sum_t moments[:, monomial[t]] * weights[t, a]`` over its
    terms ``t`` in ``starts[k]:starts[k + 1]``.
    """

    angles: np.ndarray
    monomial: np.ndarray  # (T,) monomial of each term
    starts: np.ndarray  # (5,) first term of each power sum
    weights: np.ndarray  # (T, A) double precision
    weights32: np.ndarray  # (T, A) single precision, for the scan


def rotation_transform(angles: np.ndarray) -> RotationTable:
    """Weights of the power sums at every angle.

    With ``u = c x + s y`` and ``v = -s x + c y``,
    ``u^p v^q = sum_ij C(p,i) C(q,j) c^i s^(p-i) (-s)^j c^(q-j) x^(i+j) y^(p+q-i-j)``;
    only monomials of degree p + q occur.
    """
    angles = np.asarray(angles, np.float64)
    c, s = np.cos(angles), np.sin(angles)
    monomial: list[int] = []
    weights: list[np.ndarray] = []
    starts: list[int] = []
    for p, q in _POWER_SUMS:
        terms: dict[int, np.ndarray] = {}
        for i in range(p + 1):
            for j in range(q + 1):
                coefficient = (
                    comb(p, i) * comb(q, j) * c**i * s ** (p - i) * (-s) ** j * c ** (q - j)
                )
                m = _MONOMIAL_INDEX[(i + j, p + q - i - j)]
                terms[m] = terms.get(m, 0.0) + coefficient
        starts.append(len(monomial))
        monomial += list(terms)
        weights += list(terms.values())
    table = np.array(weights)
    return RotationTable(
        angles, np.array(monomial), np.array(starts), table, table.astype(np.float32)
    )


@lru_cache(maxsize=8)
def rotation_table(angle_step: float) -> RotationTable:
    """:func:`rotation_transform` of :func:`rotation_angles`, built once per step (read-only
    arrays).

    Building it costs more than fitting a few thousand points, and merging
    and growing fit once per tested pair.
    """
    table = rotation_transform(rotation_angles(angle_step))
    for array in (table.angles, table.monomial, table.starts, table.weights, table.weights32):
        array.flags.writeable = False
    return table


def _shift_table():
    """Terms of the binomial shift of moments to the centroid: target, source, x and y exponents,
    weight."""
    rows = []
    for t, (i, j) in enumerate(MONOMIALS):
        for a in range(i + 1):
            for b in range(j + 1):
                rows.append((t, _MONOMIAL_INDEX[(a, b)], i - a, j - b, comb(i, a) * comb(j, b)))
    table = np.array(rows, dtype=np.float64)
    starts = np.nonzero(np.r_[True, table[1:, 0] != table[:-1, 0]])[0]
    return (
        table[:, 1].astype(np.int64),
        table[:, 2].astype(np.int64),
        table[:, 3].astype(np.int64),
        table[:, 4],
        starts,
    )


_SHIFT = _shift_table()
_DEGREE = np.array([i + j for i, j in MONOMIALS], dtype=np.float64)


def _centred_moments(moments: np.ndarray):
    """Shift moments to the points' centroid and scale them to unit RMS radius.

    Returns ``(centred moments, centroid (G, 2), radius (G,))`` in the input's coordinates.
    """
    source, ex, ey, weight, starts = _SHIFT
    n = np.maximum(moments[:, 0], 1e-300)
    mx, my = moments[:, _MONOMIAL_INDEX[(1, 0)]] / n, moments[:, _MONOMIAL_INDEX[(0, 1)]] / n
    powx = np.cumprod(np.column_stack([np.ones_like(mx)] + [-mx] * 4), axis=1)
    powy = np.cumprod(np.column_stack([np.ones_like(my)] + [-my] * 4), axis=1)
    terms = weight * powx[:, ex] * powy[:, ey] * moments[:, source]
    centred = np.add.reduceat(terms, starts, axis=1)
    radius = np.sqrt(
        np.maximum(centred[:, _MONOMIAL_INDEX[(2, 0)]] + centred[:, _MONOMIAL_INDEX[(0, 2)]], 0) / n
    )
    radius[~(radius > 1e-12)] = 1.0
    centred /= radius[:, None] ** _DEGREE
    return centred, np.stack([mx, my], 1), radius


def _power_sums(moments: np.ndarray, table: RotationTable, at: np.ndarray) -> np.ndarray:
    """The five power sums (G, 5) at angle ``at[g]`` of each set (double precision)."""
    picked = moments[:, table.monomial]
    return np.add.reduceat(picked * table.weights[:, at].T, table.starts, axis=1)


def _solve(moments: np.ndarray, sums, spread: np.ndarray):
    """Eq. 45 and eq. 40 for centred, unit-radius moments (sum u = sum v = 0), at one angle per set.

    Solved in the orthogonal basis ``1, u, u^2 - (S3/S2) u - S2/n`` of the
    normal equations (eq. 44): the residual is
    ``D / S2 - T2'^2 / S4'``, where ``D = sum u^2 sum v^2 - (sum u v)^2`` is
    the determinant of the points' scatter matrix, the same at every angle
    (``spread``, computed once in double precision). This form has no
    cancellation for (nearly) straight borders, so the scan over the angles
    (:func:`_scan`, the same steps at every angle) can run in single precision.
    ``sums`` are (G, 5). Returns the residual and the pieces that
    :func:`_coefficients` turns into ``a0, a1, a2``.
    """
    s2, s3, s4, t1, t2 = (sums[:, k] for k in range(5))
    n = moments[:, 0]
    with np.errstate(divide="ignore", invalid="ignore", over="ignore"):
        alpha = s3 / s2
        t2p = t2 - alpha * t1
        s4p = s4 - alpha * s3 - s2 * s2 / n
        # rotations across which the set spreads less than a tenth of its radius along u are not
        # fitted (the sums there are mostly cancellation; no border is fitted best that way round)
        ok = (s2 > 1e-2 * n) & (s4p > 1e-2 * s4)
        residual = np.where(ok, np.maximum(spread / s2 - t2p * t2p / s4p, 0.0), np.inf)
    return residual, (ok, n, s2, t1, alpha, t2p, s4p)


def _coefficients(pieces) -> np.ndarray:
    """``a0, a1, a2`` (G, 3) from :func:`_solve`'s pieces at one angle per set (zero where
    singular)."""
    ok, n, s2, t1, alpha, t2p, s4p = pieces
    with np.errstate(divide="ignore", invalid="ignore", over="ignore"):
        c1, c2 = t1 / s2, t2p / s4p
        a = np.stack([-c2 * s2 / n, c1 - c2 * alpha, c2], 1).astype(np.float64)
    a[~ok] = 0.0
    return a


@dataclass(frozen=True)
class MomentFrame:
    """Per point set: the centre and scale the moments were taken in."""

    centre: np.ndarray  # (G, 2)
    scale: np.ndarray  # (G,)


def group_frame(xy: np.ndarray, group: np.ndarray, n_groups: int) -> MomentFrame:
    """Centroid and RMS radius of each group's points (scale 1 for degenerate groups)."""
    xy = np.asarray(xy, np.float64)
    count = np.maximum(np.bincount(group, minlength=n_groups), 1)
    sums = np.stack(
        [np.bincount(group, xy[:, 0], n_groups), np.bincount(group, xy[:, 1], n_groups)], 1
    )
    centre = sums.astype(np.float64) / count[:, None]
    d = xy - centre[group]
    scale = np.sqrt(np.bincount(group, (d * d).sum(1), n_groups) / count)
    scale[~(scale > 1e-9)] = 1.0
    return MomentFrame(centre, scale)


def point_moments(
    xy: np.ndarray,
    group: np.ndarray,
    n_groups: int,
    frame: MomentFrame,
    frame_index: np.ndarray | None = None,
) -> np.ndarray:
    """Raw moments (G, 15) of each group's points in the centred, scaled coordinates of ``frame``.

    ``frame_index`` maps each point to the row of ``frame`` to use (default: its group).
    """
    xy = np.asarray(xy, np.float64)
    idx = group if frame_index is None else frame_index
    xs = (xy[:, 0] - frame.centre[idx, 0]) / frame.scale[idx]
    ys = (xy[:, 1] - frame.centre[idx, 1]) / frame.scale[idx]
    xp = [np.ones_like(xs), xs, xs * xs]
    xp += [xp[2] * xs, xp[2] * xp[2]]
    yp = [np.ones_like(ys), ys, ys * ys]
    yp += [yp[2] * ys, yp[2] * yp[2]]
    out = np.empty((n_groups, len(MONOMIALS)))
    term = np.empty_like(xs)  # one buffer for the 15 products (a temporary each was a mapping)
    for n, (i, j) in enumerate(MONOMIALS):
        out[:, n] = np.bincount(group, np.multiply(xp[i], yp[j], out=term), n_groups)
    return out


def _scan(centred: np.ndarray, spread: np.ndarray, table: RotationTable, single: bool):
    """Best rotation (index) and its residual for each set, scanning every rotation in chunks.

    The power sums and eq. 45/40 (as :func:`_solve`: the same operations in the same order, so the
    same values) are computed for :data:`_CHUNK_ROWS` sets at every angle at once, into buffers
    reused across chunks (allocating the temporaries of 19 products and 10 quotients per angle
    took a third of the scan's time).
    """
    g = len(centred)
    best = np.zeros(g, np.int64)
    value = np.zeros(g)
    weights = table.weights32 if single else table.weights
    ends = [*table.starts[1:].tolist(), len(table.monomial)]
    terms = list(zip(table.starts.tolist(), ends, strict=True))
    rows = min(_CHUNK_ROWS, g)
    sums_buffer = np.empty((len(terms), rows, weights.shape[1]), weights.dtype)
    buffers = np.empty((3, rows, weights.shape[1]), weights.dtype)
    for start in range(0, g, _CHUNK_ROWS):
        stop = min(start + _CHUNK_ROWS, g)
        part = centred[start:stop]
        picked = part[:, table.monomial]
        sums = sums_buffer[:, : stop - start]
        term, other, alpha = buffers[:, : stop - start]
        for k, (lo, hi) in enumerate(terms):
            np.multiply(picked[:, lo, None], weights[lo], out=sums[k])
            for t in range(lo + 1, hi):
                sums[k] += np.multiply(picked[:, t, None], weights[t], out=term)
        s2, s3, s4, t1, t2 = sums
        n = part[:, :1]
        with np.errstate(divide="ignore", invalid="ignore", over="ignore"):
            np.divide(s3, s2, out=alpha)
            t2 -= np.multiply(alpha, t1, out=term)  # t2p
            s4p = np.subtract(s4, np.multiply(alpha, s3, out=term), out=term)
            s4p -= np.divide(np.multiply(s2, s2, out=other), n, out=other)
            ok = (s2 > 1e-2 * n) & (s4p > 1e-2 * s4)
            fitted = np.divide(np.multiply(t2, t2, out=alpha), s4p, out=alpha)
            residual = np.divide(spread[start:stop, None], s2, out=other)
            residual -= fitted
            res = np.where(ok, np.maximum(residual, 0.0, out=residual), np.inf)
        low = res.min(axis=1, keepdims=True)
        # (near) ties, as for an exactly straight row of pixels, go to the rotation along the points
        tied = res <= low * (1 + 1e-6) + 1e-9 * n
        k = np.argmax(np.where(tied, s2, -np.inf), axis=1)
        best[start:stop] = k
        value[start:stop] = res[np.arange(len(k)), k]
    return best, value


def fit_moments(moments: np.ndarray, table: RotationTable):
    """Least squares (eq. 45) at every rotation of ``table``; returns the best rotation per set.

    ``moments`` (G, 15) are raw moments in any frame (for example from
    :func:`point_moments`). Returns ``(angle_index, coefficients (G, 3),
    residual (G,))`` in that same frame; the residual is eq. 40 (infinite
    when the normal equations are singular at every angle). The scan over
    the rotations runs in single precision and the solution at the best one
    is recomputed in double precision; a set whose double-precision residual
    there disagrees with the scan is scanned again in double precision.
    """
    moments = np.atleast_2d(np.asarray(moments, np.float64))
    centred, centroid, radius = _centred_moments(moments)
    i20, i11, i02 = _MONOMIAL_INDEX[(2, 0)], _MONOMIAL_INDEX[(1, 1)], _MONOMIAL_INDEX[(0, 2)]
    spread = np.maximum(centred[:, i20] * centred[:, i02] - centred[:, i11] ** 2, 0.0)
    best, scanned = _scan(centred.astype(np.float32), spread.astype(np.float32), table, True)

    def solve_at(rows, k):
        res, pieces = _solve(centred[rows], _power_sums(centred[rows], table, k), spread[rows])
        return res, _coefficients(pieces)

    everything = np.arange(len(moments))
    residual, coefficients = solve_at(everything, best)
    doubtful = np.nonzero(
        ~(residual <= 1.01 * scanned + 1e-9 * moments[:, 0]) & np.isfinite(scanned)
    )[0]
    if len(doubtful):
        best[doubtful], _ = _scan(centred[doubtful], spread[doubtful], table, False)
        residual[doubtful], coefficients[doubtful] = solve_at(doubtful, best[doubtful])
    coefficients = to_image_coefficients(
        coefficients, table.angles[best], MomentFrame(centroid, radius)
    )
    return best, coefficients, residual * radius**2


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
        return self.fit_list([g])[0]

    def fit_list(self, indices) -> list[BorderFit]:
        """:class:`~pipeline.lines.BorderFit` objects of the sets ``indices``."""
        idx = np.asarray(indices, np.int64)
        return [
            BorderFit(angle=a, coefficients=tuple(c), mse=m, u_range=tuple(r))
            for a, c, m, r in zip(
                self.angle[idx].tolist(),
                self.coefficients[idx].tolist(),
                self.mse[idx].tolist(),
                self.u_range[idx].tolist(),
                strict=True,
            )
        ]

    def valid(self, max_mse: float, max_slope: float) -> np.ndarray:
        """Border validation of 3.2.3.3: MSE <= max_mse and |slope| < max_slope over the
        interval."""
        return (self.mse <= max_mse) & (self.max_abs_slope < max_slope)


def to_image_coefficients(
    coefficients: np.ndarray, angle: np.ndarray, frame: MomentFrame
) -> np.ndarray:
    """Convert ``v' = a0 + a1 u' + a2 u'^2`` in centred, scaled coordinates to image ``(u, v)``."""
    c, s = np.cos(angle), np.sin(angle)
    cx, cy = frame.centre[:, 0], frame.centre[:, 1]
    sc = frame.scale
    uc, vc = cx * c + cy * s, -cx * s + cy * c
    a0, a1, a2 = coefficients[:, 0], coefficients[:, 1], coefficients[:, 2]
    return np.stack([vc + sc * a0 - a1 * uc + a2 * uc * uc / sc, a1 - 2 * a2 * uc / sc, a2 / sc], 1)


def fit_groups(
    xy: np.ndarray, group: np.ndarray, n_groups: int, angle_step: float, chunk: int = 4096
) -> GroupFits:
    """Fit a rotated parabola to each group of points (3.2.3.1), all rotations at once."""
    xy = np.asarray(xy, np.float64).reshape(-1, 2)
    group = np.asarray(group, np.int64)
    table = rotation_table(angle_step)
    angles = table.angles
    frame = group_frame(xy, group, n_groups)
    moments = point_moments(xy, group, n_groups, frame)
    best = np.zeros(n_groups, np.int64)
    coefficients = np.zeros((n_groups, 3))
    residual = np.zeros(n_groups)
    for start in range(0, n_groups, chunk):
        part = slice(start, min(start + chunk, n_groups))
        best[part], coefficients[part], residual[part] = fit_moments(moments[part], table)
    angle = angles[best]
    count = np.bincount(group, minlength=n_groups)
    mse = residual * frame.scale**2 / np.maximum(count, 1)
    image_coefficients = to_image_coefficients(coefficients, angle, frame)
    u = xy[:, 0] * np.cos(angle[group]) + xy[:, 1] * np.sin(angle[group])
    u_range = np.zeros((n_groups, 2))
    u_range[:, 0], u_range[:, 1] = np.inf, -np.inf
    np.minimum.at(u_range[:, 0], group, u)
    np.maximum.at(u_range[:, 1], group, u)
    empty = count == 0
    u_range[empty] = 0.0
    a1, a2 = image_coefficients[:, 1], image_coefficients[:, 2]
    max_abs_slope = np.maximum(
        np.abs(a1 + 2 * a2 * u_range[:, 0]), np.abs(a1 + 2 * a2 * u_range[:, 1])
    )
    max_abs_slope[~np.isfinite(residual)] = np.inf
    return GroupFits(angle, image_coefficients, mse, u_range, max_abs_slope, count, frame)


def fit_rotated_parabola(xy: np.ndarray, angle_step: float) -> BorderFit:
    """Fit one set of ``(x, y)`` points (3.2.3.1)."""
    xy = np.asarray(xy, np.float64).reshape(-1, 2)
    return fit_groups(xy, np.zeros(len(xy), np.int64), 1, angle_step).fit(0)
