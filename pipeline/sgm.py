"""Semi-global matching on AD-census costs: a matcher choice of the depth stage (3.2.4 addition).

Hirschmüller (2008), "Stereo processing by semiglobal matching and mutual
information", on the AD-census cost of Mei et al. (2011): the cost of
disparity ``d`` at a left pixel combines the Hamming distance between the
7x5 census signatures (Zabih and Woodfill 1994) of the grey views at ``x``
and ``x - d`` (robust to the cameras' gains) with the colour planes' mean
absolute difference over 3x3 (eq. 49-50, which places thin wires). The
costs are aggregated along 8 image paths, ``L(p, d) = C(p, d) +
min(L(p-r, d), L(p-r, d+-1) + P1, min_k L(p-r, k) + P2) - min_k L(p-r,
k)``, summed, and the winner takes all. The right view's disparities come
from the same sums (right pixel ``x`` at ``d`` is left pixel ``x + d``); a
left pixel passes the left-right check (eq. 52) when the two differ by at
most one. Pixels that fail take the smaller (farther) of the nearest
passing disparities on their row (occlusions show the background), the
winner is refined to sub-pixel from its neighbours' sums like the SAD
matcher's (:func:`pipeline.depth.subpixel_offset`), and the map is
median-filtered (``Parameters.median_passes``) as in 3.2.4.

Paths running the whole image would make a pixel depend on every other
one; here they run within a band of :data:`BAND_ROWS` rows and
:data:`MARGIN_ROWS` rows above and below it (the whole width: a row's
paths and the left-right check are exact), so a band is matched on its own
and the depth stage computes only the bands it reads
(:class:`pipeline.depth.DepthMaps`, whose dense map is the same bands). On
the Middlebury pairs these margins change under 0.1 % of the pixels' bad-1
against whole-image paths (tests/benchmarks/bench_stereo.py).
"""

from __future__ import annotations

import cv2
import numpy as np

from .errors import Cancelled, InputError

BAND_ROWS = 32
"""Rows of one band: the unit in which the semi-global matcher is computed where read."""
MARGIN_ROWS = 16
"""Rows above and below a band over which its paths also run."""
CENSUS_SIZE = (5, 7)
"""Rows and columns of the census window (34 bits, one uint64 per pixel)."""
_CENSUS_BITS = CENSUS_SIZE[0] * CENSUS_SIZE[1] - 1
LAMBDA_CENSUS, LAMBDA_AD = 30.0, 10.0
"""Scales of the census (bits) and colour (levels) terms of the AD-census cost (Mei et al. 2011)."""
COST_SCALE = 32
"""Integer cost units per unit of each AD-census term (P1 and P2 are in these units)."""
LR_TOLERANCE_PX = 1
"""Largest difference of the left and right disparities that passes the left-right check."""


def census(grey: np.ndarray) -> np.ndarray:
    """Census signature of each pixel: one bit per neighbour in :data:`CENSUS_SIZE` darker
    than it (image sides reflected)."""
    ry, rx = CENSUS_SIZE[0] // 2, CENSUS_SIZE[1] // 2
    h, w = grey.shape
    pad = cv2.copyMakeBorder(grey, ry, ry, rx, rx, cv2.BORDER_REFLECT_101)
    bits = np.zeros((h, w), np.uint64)
    one = np.uint64(1)
    for dy in range(-ry, ry + 1):
        for dx in range(-rx, rx + 1):
            if dy or dx:
                bits <<= one
                bits |= (pad[ry + dy : ry + dy + h, rx + dx : rx + dx + w] < grey).astype(np.uint64)
    return bits


def ad_census_costs(
    census_l: np.ndarray, census_r: np.ndarray, rgb_l: np.ndarray, rgb_r: np.ndarray, dmax: int
) -> np.ndarray:
    """Cost volume ``(rows, cols, dmax + 1)`` (int16) of left pixel ``x`` and right pixel
    ``x - d``: ``(1 - exp(-census / 30)) + (1 - exp(-AD / 10))`` (Mei et al. 2011) in units of
    1/:data:`COST_SCALE`, each term rounded; census is the Hamming distance of the signatures and
    AD the mean absolute difference over the colour planes and a 3x3 window (eq. 49-50); the
    largest cost where ``x - d`` leaves the view."""
    h, w = census_l.shape
    by_disparity = np.full((dmax + 1, h, w), 2 * COST_SCALE, np.int16)
    census_term = np.rint(COST_SCALE * (1 - np.exp(-np.arange(65) / LAMBDA_CENSUS)))
    ad_term = np.rint(COST_SCALE * (1 - np.exp(-np.arange(9 * 3 * 255 + 1) / (27 * LAMBDA_AD))))
    census_term, ad_term = census_term.astype(np.int16), ad_term.astype(np.int16)
    planes_l = [np.ascontiguousarray(rgb_l[..., c], dtype=np.uint16) for c in range(3)]
    planes_r = [np.ascontiguousarray(rgb_r[..., c], dtype=np.uint16) for c in range(3)]
    sums, plane = np.empty((h, w), np.uint16), np.empty((h, w), np.uint16)
    for d in range(min(dmax + 1, w)):
        sums[:, :d] = 3 * 255
        ad, p = sums[:, d:], plane[:, d:]
        cv2.absdiff(planes_l[0][:, d:], planes_r[0][:, : w - d], dst=ad)
        for c in (1, 2):
            cv2.absdiff(planes_l[c][:, d:], planes_r[c][:, : w - d], dst=p)
            cv2.add(ad, p, dst=ad)
        box = cv2.boxFilter(
            sums, cv2.CV_16U, (3, 3), normalize=False, borderType=cv2.BORDER_REFLECT_101
        )
        hamming = np.bitwise_count(census_l[:, d:] ^ census_r[:, : w - d])
        census_cost = np.take(census_term, hamming.astype(np.intp))
        by_disparity[d, :, d:] = census_cost + np.take(ad_term, box[:, d:].astype(np.intp))
    return np.ascontiguousarray(by_disparity.transpose(1, 2, 0))


def _step(prev, costs, p1, p2, out):
    """One step of Hirschmüller's eq. 13 from the paths' previous values ``prev`` (axis -2 d)."""
    least = prev.min(axis=-2, keepdims=True)
    np.minimum(prev[..., :-2, :], prev[..., 2:, :], out=out[..., 1:-1, :])
    out[..., 0, :], out[..., -1, :] = prev[..., 1, :], prev[..., -2, :]
    out += p1
    np.minimum(out, prev, out=out)
    np.minimum(out, least + p2, out=out)
    out -= least
    out += costs
    return out


def aggregate(costs: np.ndarray, p1: int, p2: int, cancel=None) -> np.ndarray:
    """The sums over 8 paths of the path costs (int16, same shape as ``costs``).

    The vertical and diagonal paths advance a row at a time, the 3 downward
    and 3 upward ones together; the horizontal two a column at a time. A
    path starts at the volume's side with its own costs. Inside, disparity
    is the second-last axis, so the minima over it are element-wise.
    """
    rows, cols, nd = costs.shape
    if nd < 2:
        raise InputError("semi-global matching needs at least 2 disparities")
    small, large = np.int16(p1), np.int16(p2)
    by_row = np.ascontiguousarray(costs.transpose(0, 2, 1))  # (rows, d, cols)
    total = np.zeros_like(by_row)
    prev = np.zeros((2, 3, nd, cols), np.int16)  # [down, up] x [from x-1, from x, from x+1]
    shifted, out = np.zeros_like(prev), np.empty_like(prev)
    here = np.empty((2, 1, nd, cols), np.int16)
    for i in range(rows):
        if cancel is not None and cancel.cancelled:
            raise Cancelled()
        shifted[:, 0, :, 1:], shifted[:, 1], shifted[:, 2, :, :-1] = (
            prev[:, 0, :, :-1],
            prev[:, 1],
            prev[:, 2, :, 1:],
        )
        here[0, 0], here[1, 0] = by_row[i], by_row[rows - 1 - i]
        prev, out = _step(shifted, here, small, large, out), prev
        total[i] += prev[0].sum(axis=0, dtype=np.int16)
        total[rows - 1 - i] += prev[1].sum(axis=0, dtype=np.int16)
    by_column = np.ascontiguousarray(costs.transpose(1, 2, 0))  # (cols, d, rows)
    sums = np.zeros_like(by_column)
    prev = np.zeros((2, nd, rows), np.int16)  # [left to right, right to left]
    out, here = np.empty_like(prev), np.empty_like(prev)
    for j in range(cols):
        here[0], here[1] = by_column[j], by_column[cols - 1 - j]
        prev, out = _step(prev, here, small, large, out), prev
        sums[j] += prev[0]
        sums[cols - 1 - j] += prev[1]
    return np.ascontiguousarray(total.transpose(0, 2, 1) + sums.transpose(2, 0, 1))


def winners(total: np.ndarray):
    """Left disparities (winner takes all; ties to the smaller) and the right view's, from the
    same sums: right pixel ``x`` at ``d`` is left pixel ``x + d``."""
    rows, cols, nd = total.shape
    left = total.argmin(axis=-1).astype(np.int32)
    right_costs = np.full(total.shape, np.iinfo(np.int16).max, np.int16)
    for d in range(min(nd, cols)):
        right_costs[:, : cols - d, d] = total[:, d:, d]
    return left, right_costs.argmin(axis=-1).astype(np.int32)


def left_right_check(left: np.ndarray, right: np.ndarray) -> np.ndarray:
    """Eq. 52 within :data:`LR_TOLERANCE_PX`: ``|d_l(x) - d_r(x - d_l(x))| <= 1``."""
    cols = left.shape[1]
    target = np.arange(cols, dtype=np.int32)[None, :] - left
    seen = np.take_along_axis(right, target.clip(0, cols - 1), axis=1)
    return (target >= 0) & (np.abs(seen - left) <= LR_TOLERANCE_PX)


def fill_from_background(disparity: np.ndarray, valid: np.ndarray) -> np.ndarray:
    """Each pixel failing the check takes the smaller of the nearest passing disparities to its
    left and right on its row (one side where the other has none; its own where neither has)."""
    rows, cols = disparity.shape
    at = np.arange(cols)[None, :]
    before = np.maximum.accumulate(np.where(valid, at, -1), axis=1)
    after = np.minimum.accumulate(np.where(valid, at, cols)[:, ::-1], axis=1)[:, ::-1]
    inf = np.float32(np.inf)
    from_left = np.where(before >= 0, np.take_along_axis(disparity, before.clip(0), axis=1), inf)
    from_right = np.where(
        after < cols, np.take_along_axis(disparity, after.clip(max=cols - 1), axis=1), inf
    )
    fill = np.minimum(from_left, from_right)
    fill = np.where(np.isfinite(fill), fill, disparity)
    return np.where(valid, disparity, fill).astype(np.float32)


class SgmSolver:
    """The semi-global matcher on one pair, band by band (:class:`pipeline.depth.DepthMaps`)."""

    def __init__(self, left, right, dmax, p1, p2, median_passes, subpixel):
        if median_passes > MARGIN_ROWS:
            raise InputError(
                f"median_passes {median_passes} exceeds the semi-global matcher's margin "
                f"of {MARGIN_ROWS} rows"
            )
        self.rgb_l, self.rgb_r = left, right
        self.grey_l = cv2.cvtColor(left, cv2.COLOR_RGB2GRAY)
        self.grey_r = cv2.cvtColor(right, cv2.COLOR_RGB2GRAY)
        self.dmax, self.p1, self.p2 = int(dmax), int(p1), int(p2)
        self.median_passes, self.subpixel = int(median_passes), subpixel
        self.window = CENSUS_SIZE[1]

    @property
    def tile(self) -> tuple[int, int]:
        """:class:`pipeline.depth.DepthMaps`' tile: whole-width bands."""
        return BAND_ROWS, self.grey_l.shape[1]

    def block(self, y0, y1, x0=0, x1=None, cancel=None):
        """Disparity, valid, window of rows ``y0:y1`` (columns ``x0:x1`` cut from whole rows).

        The paths run over rows ``y0 - MARGIN_ROWS`` to ``y1 + MARGIN_ROWS``
        (clipped), the census reads 2 rows beyond, and the median filter
        reads ``median_passes`` rows of this window around the band.
        """
        from .depth import _NO_COST, subpixel_offset

        h, w = self.grey_l.shape
        a, e = max(0, y0 - MARGIN_ROWS), min(h, y1 + MARGIN_ROWS)
        ba, be = max(0, a - 1), min(h, e + 1)  # the 3x3 mean of AD reads a row beyond
        ry = CENSUS_SIZE[0] // 2
        ca, ce = max(0, ba - ry), min(h, be + ry)  # and the census two more
        cl = census(self.grey_l[ca:ce])[ba - ca : be - ca]
        cr = census(self.grey_r[ca:ce])[ba - ca : be - ca]
        costs = ad_census_costs(cl, cr, self.rgb_l[ba:be], self.rgb_r[ba:be], self.dmax)
        costs = costs[a - ba : e - ba]
        total = aggregate(costs, self.p1, self.p2, cancel)
        m = self.median_passes
        r0, r1 = max(a, y0 - m), min(e, y1 + m)
        total = total[r0 - a : r1 - a]
        left, right = winners(total)
        valid = left_right_check(left, right)
        disparity = left.astype(np.float32)
        if self.subpixel != "none":
            nd = total.shape[2]

            def cost(k):
                return np.take_along_axis(total, k.clip(0, nd - 1)[..., None], -1)[..., 0]

            disparity += subpixel_offset(
                np.where(left > 0, cost(left - 1), _NO_COST),
                cost(left),
                np.where(left < nd - 1, cost(left + 1), _NO_COST),
                self.subpixel,
            )
        disparity = fill_from_background(disparity, valid)
        for _ in range(m):
            disparity = cv2.medianBlur(disparity, 3)
        core = slice(y0 - r0, y1 - r0), slice(x0, w if x1 is None else x1)
        size = np.full(disparity[core].shape, self.window, np.uint8)
        return disparity[core], valid[core], size

    def dense(self, progress=None, cancel=None):
        """Every band (:data:`BAND_ROWS`), each with its margins: the same values as bands read
        one by one."""
        from .depth import _in_pool

        h, w = self.grey_l.shape
        disparity = np.empty((h, w), np.float32)
        valid = np.empty((h, w), bool)
        window = np.empty((h, w), np.uint8)

        def run(y0):
            y1 = min(h, y0 + BAND_ROWS)
            disparity[y0:y1], valid[y0:y1], window[y0:y1] = self.block(y0, y1, 0, w, cancel)

        _in_pool(run, list(range(0, h, BAND_ROWS)), progress, "depth: SGM band", cancel)
        return disparity, valid, window
