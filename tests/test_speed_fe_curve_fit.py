"""The rotated-parabola scan (3.2.3.1, eq. 40-45) with reused buffers equals the plain one.

:func:`pipeline.curve_fit._scan` computes the power sums and the residual at every rotation into
buffers it reuses; the reference below is the plain form (one temporary per operation, the same
operations in the same order). Both must give the same rotation and residual bit for bit, in
single and double precision, and fits through :func:`fit_groups` must not change.
"""

from __future__ import annotations

import numpy as np
import pytest

from pipeline import curve_fit
from pipeline.curve_fit import _centred_moments, fit_groups, point_moments, rotation_table


def _reference_power_sums(moments, table, single):
    weights = table.weights32 if single else table.weights
    picked = moments[:, table.monomial]
    out = np.empty((len(moments), len(table.starts), weights.shape[1]), weights.dtype)
    ends = np.r_[table.starts[1:], len(table.monomial)]
    for k, (lo, hi) in enumerate(zip(table.starts.tolist(), ends.tolist(), strict=True)):
        out[:, k] = picked[:, lo, None] * weights[lo]
        for t in range(lo + 1, hi):
            out[:, k] += picked[:, t, None] * weights[t]
    return out


def _reference_scan(centred, spread, table, single):
    g = len(centred)
    best = np.zeros(g, np.int64)
    value = np.zeros(g)
    for start in range(0, g, curve_fit._CHUNK_ROWS):
        part = slice(start, min(start + curve_fit._CHUNK_ROWS, g))
        sums = _reference_power_sums(centred[part], table, single)
        s2, s3, s4, t1, t2 = (sums[:, k] for k in range(5))
        n, d = centred[part, 0, None], spread[part, None]
        with np.errstate(divide="ignore", invalid="ignore", over="ignore"):
            alpha = s3 / s2
            t2p = t2 - alpha * t1
            s4p = s4 - alpha * s3 - s2 * s2 / n
            ok = (s2 > 1e-2 * n) & (s4p > 1e-2 * s4)
            res = np.where(ok, np.maximum(d / s2 - t2p * t2p / s4p, 0.0), np.inf)
        low = res.min(axis=1, keepdims=True)
        tied = res <= low * (1 + 1e-6) + 1e-9 * centred[part, :1]
        k = np.argmax(np.where(tied, s2, -np.inf), axis=1)
        best[part] = k
        value[part] = res[np.arange(len(k)), k]
    return best, value


def _point_sets(seed: int, n_sets: int):
    """Arcs of random length, bend, angle and noise (pixel-rounded or not), straight rows (ties),
    a single point and two points."""
    rng = np.random.default_rng(seed)
    xy, group = [], []
    for g in range(n_sets):
        kind = g % 7
        if kind == 0:
            n = 1 + g % 2
            pts = rng.uniform(0, 1000, (n, 2))
        elif kind == 1:  # an exactly straight pixel row or column
            n = int(rng.integers(3, 400))
            t = np.arange(n, dtype=np.float64)
            c = float(rng.integers(0, 1000))
            pts = np.stack([t, np.full(n, c)], 1) if g % 2 else np.stack([np.full(n, c), t], 1)
        else:
            n = int(rng.integers(3, 600))
            t = np.linspace(-1, 1, n) * rng.uniform(5, 500)
            bend = rng.normal(0, 1e-3 if kind < 4 else 1e-1)
            a = rng.uniform(0, np.pi)
            u, v = t, bend * t * t + rng.normal(0, rng.uniform(0, 3), n)
            pts = np.stack([u * np.cos(a) - v * np.sin(a), u * np.sin(a) + v * np.cos(a)], 1)
            pts += rng.uniform(0, 1500, 2)
            if kind % 2:
                pts = np.rint(pts)
        xy.append(pts)
        group.append(np.full(len(pts), g))
    return np.concatenate(xy), np.concatenate(group)


@pytest.mark.parametrize("seed", [0, 1, 2])
@pytest.mark.parametrize("single", [True, False])
def test_scan_equals_reference_bit_for_bit(seed, single):
    xy, group = _point_sets(seed, 300)
    frame = curve_fit.group_frame(xy, group, 300)
    centred, _, _ = _centred_moments(point_moments(xy, group, 300, frame))
    spread = np.maximum(centred[:, 3] * centred[:, 5] - centred[:, 4] ** 2, 0.0)
    if single:
        centred, spread = centred.astype(np.float32), spread.astype(np.float32)
    table = rotation_table(np.pi / 180)
    best, value = curve_fit._scan(centred, spread, table, single)
    ref_best, ref_value = _reference_scan(centred, spread, table, single)
    np.testing.assert_array_equal(best, ref_best)
    np.testing.assert_array_equal(value, ref_value)
    assert np.isfinite(value).sum() > 200  # the sets are mostly fitted, not all singular


def test_fit_groups_unchanged_by_the_buffered_scan(monkeypatch):
    xy, group = _point_sets(5, 400)
    step = np.pi / 180
    fits = fit_groups(xy, group, 400, step)
    monkeypatch.setattr(curve_fit, "_scan", _reference_scan)
    ref = fit_groups(xy, group, 400, step)
    for name in ("angle", "coefficients", "mse", "u_range", "max_abs_slope"):
        np.testing.assert_array_equal(getattr(fits, name), getattr(ref, name), err_msg=name)
    # a straight pixel row is fitted along itself (the tie rule), with zero error
    row = np.nonzero(np.arange(400) % 7 == 1)[0]
    assert np.all(fits.mse[row] < 1e-12)


def test_point_moments_with_one_product_buffer_equal_fresh_products():
    xy, group = _point_sets(9, 120)
    frame = curve_fit.group_frame(xy, group, 120)
    xs = (xy[:, 0] - frame.centre[group, 0]) / frame.scale[group]
    ys = (xy[:, 1] - frame.centre[group, 1]) / frame.scale[group]
    ref = np.stack(
        [np.bincount(group, _power(xs, i) * _power(ys, j), 120) for i, j in curve_fit.MONOMIALS],
        1,
    )
    np.testing.assert_array_equal(point_moments(xy, group, 120, frame), ref)


def _power(v: np.ndarray, p: int) -> np.ndarray:
    """v^p as point_moments forms it: v, v*v, (v*v)*v, (v*v)*(v*v)."""
    square = v * v
    return [np.ones_like(v), v, square, square * v, square * square][p]
