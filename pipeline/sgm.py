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
matcher's (:func:`pipeline.sad_matcher.subpixel_offset`), and the map is
median-filtered (``Parameters.median_passes``) as in 3.2.4.

Paths running the whole image would make a pixel depend on every other
one; here they run within a band of :data:`BAND_ROWS` rows and
:data:`MARGIN_ROWS` rows above and below it (the whole width: a row's
paths and the left-right check are exact), so a band is matched on its own
and the depth stage computes only the bands it reads
(:class:`pipeline.depth_tiles.DepthMaps`, whose dense map is the same bands). On
the Middlebury pairs these margins change under 0.1 % of the pixels' bad-1
against whole-image paths (tests/benchmarks/bench_stereo.py).

Implementation (the same integers as the textbook recursion): costs and
path values are uint8 when they fit (``2 COST_SCALE + 2 P2 <= 255``), the
volume is ``(row, d, column)`` so minima over ``d`` are element-wise, a step
is ``C + min(N(d), N(d +- 1) + P1, P2)`` on ``N = L' - min L'`` with a guard
row beside the disparities (:class:`_Paths`), and the horizontal paths,
which depend on their row alone, advance over every row of
:data:`DENSE_GROUP` bands at once in :meth:`SgmSolver.dense`, which also
computes those rows' costs once.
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
DENSE_GROUP = 4
"""Neighbouring bands whose rows' costs and horizontal paths :meth:`SgmSolver.dense` computes
once."""


def census(grey: np.ndarray) -> np.ndarray:
    """Census signature of each pixel: one bit per neighbour in :data:`CENSUS_SIZE` darker
    than it (image sides reflected), eight neighbours to a byte of the pixel's uint64 (only
    Hamming distances between signatures are used)."""
    ry, rx = CENSUS_SIZE[0] // 2, CENSUS_SIZE[1] // 2
    h, w = grey.shape
    pad = cv2.copyMakeBorder(grey, ry, ry, rx, rx, cv2.BORDER_REFLECT_101)
    signature = np.zeros((h, w, 8), np.uint8)
    byte = np.zeros((h, w), np.uint8)
    neighbours = [(dy, dx) for dy in range(-ry, ry + 1) for dx in range(-rx, rx + 1) if dy or dx]
    for k, (dy, dx) in enumerate(neighbours):
        darker = pad[ry + dy : ry + dy + h, rx + dx : rx + dx + w] < grey
        byte |= darker.view(np.uint8) << (k % 8)
        if k % 8 == 7 or k == len(neighbours) - 1:
            signature[..., k // 8], byte[:] = byte, 0
    return signature.view(np.uint64)[..., 0]


def ad_census_costs(
    census_l: np.ndarray, census_r: np.ndarray, rgb_l: np.ndarray, rgb_r: np.ndarray, dmax: int
) -> np.ndarray:
    """Cost volume ``(rows, dmax + 1, cols)`` (uint8) of left pixel ``x`` and right pixel
    ``x - d``: ``(1 - exp(-census / 30)) + (1 - exp(-AD / 10))`` (Mei et al. 2011) in units of
    1/:data:`COST_SCALE`, each term rounded; census is the Hamming distance of the signatures and
    AD the mean absolute difference over the colour planes and a 3x3 window (eq. 49-50); the
    largest cost where ``x - d`` leaves the view. Disparity is the middle axis, so the paths'
    minima over it are element-wise (:func:`aggregate`)."""
    h, w = census_l.shape
    costs = np.full((h, dmax + 1, w), 2 * COST_SCALE, np.uint8)
    census_term = np.zeros(256, np.uint8)  # a table over every uint8 Hamming distance
    census_term[:65] = np.rint(COST_SCALE * (1 - np.exp(-np.arange(65) / LAMBDA_CENSUS)))
    ad_term = np.rint(COST_SCALE * (1 - np.exp(-np.arange(9 * 3 * 255 + 1) / (27 * LAMBDA_AD))))
    ad_term = ad_term.astype(np.uint8)
    planes_l = [np.ascontiguousarray(rgb_l[..., c], dtype=np.uint16) for c in range(3)]
    planes_r = [np.ascontiguousarray(rgb_r[..., c], dtype=np.uint16) for c in range(3)]
    sums, plane, box = (np.empty((h, w), np.uint16) for _ in range(3))
    for d in range(min(dmax + 1, w)):
        sums[:, :d] = 3 * 255
        ad, p = sums[:, d:], plane[:, d:]
        cv2.absdiff(planes_l[0][:, d:], planes_r[0][:, : w - d], dst=ad)
        for c in (1, 2):
            cv2.absdiff(planes_l[c][:, d:], planes_r[c][:, : w - d], dst=p)
            cv2.add(ad, p, dst=ad)
        cv2.boxFilter(
            sums, cv2.CV_16U, (3, 3), dst=box, normalize=False, borderType=cv2.BORDER_REFLECT_101
        )
        differ = cv2.bitwise_xor(
            census_l[:, d:].view(np.uint8), census_r[:, : w - d].view(np.uint8)
        )
        hamming = np.bitwise_count(differ.view(np.uint64))  # uint8
        cost = cv2.LUT(hamming, census_term)
        cv2.add(cost, np.take(ad_term, box[:, d:]), dst=cost)
        costs[:, d, d:] = cost
    return costs


def _path_dtype(p1: int, p2: int) -> type[np.uint8] | type[np.int16]:
    """uint8 when every path value fits: ``L <= 2 COST_SCALE + P2`` and a step adds at most P2
    more; int16 otherwise (the same integers either way)."""
    return np.uint8 if 2 * COST_SCALE + 2 * max(p1, p2) <= 255 else np.int16


class _Paths:
    """Path values ``(..., d, n)`` with a row above the first and below the last disparity
    holding :attr:`beside`, so a step's neighbours ``d - 1`` and ``d + 1`` are two slices: a
    value so large that, plus P1, it never wins over the ``P2`` term (and never is the least)."""

    def __init__(self, p1: int, p2: int):
        self.dtype = _path_dtype(p1, p2)
        self.p1, self.p2 = self.dtype(p1), self.dtype(p2)
        self.beside = np.iinfo(self.dtype).max - self.p1
        self._p2_rows: dict[int, np.ndarray] = {}  # np.minimum with a scalar runs ~15x slower

    def padded(self, shape: tuple[int, ...]) -> np.ndarray:
        """Zeros ``shape`` (``d`` second-last) with the rows beside the disparities."""
        values = np.zeros(shape[:-2] + (shape[-2] + 2, shape[-1]), self.dtype)
        values[..., 0, :] = values[..., -1, :] = self.beside
        return values

    def step(self, prev: np.ndarray, costs: np.ndarray, out: np.ndarray, norm: np.ndarray):
        """Hirschmüller's eq. 13, ``L = C + min(L'(d), L'(d +- 1) + P1, min_k L'(k) + P2) -
        min_k L'(k)``, computed as ``C + min(N(d), N(d +- 1) + P1, P2)`` with ``N = L' -
        min_k L'(k)`` (the same integers): ``prev`` padded, ``out`` not, ``norm`` a buffer
        like ``prev``."""
        least = prev[..., 1:-1, :].min(axis=-2, keepdims=True)
        np.subtract(prev, least, out=norm)
        np.minimum(norm[..., :-2, :], norm[..., 2:, :], out=out)
        out += self.p1
        np.minimum(out, norm[..., 1:-1, :], out=out)
        n = out.shape[-1]
        if n not in self._p2_rows:
            self._p2_rows[n] = np.full(n, self.p2, self.dtype)
        np.minimum(out, self._p2_rows[n], out=out)
        out += costs
        return out


def vertical_sums(costs: np.ndarray, p1: int, p2: int, keep: slice, cancel=None) -> np.ndarray:
    """The sums (int16, rows ``keep`` of ``costs``) over the 6 paths that advance a row at a
    time: down and up, each from ``x - 1``, ``x`` and ``x + 1``; a path starts at the volume's
    side with its own costs."""
    rows, nd, cols = costs.shape
    first, last = range(rows)[keep][0], range(rows)[keep][-1]
    total = np.zeros((last - first + 1, nd, cols), np.int16)
    steps = max(last + 1, rows - first)  # down paths must reach row last, up paths row first
    paths = _Paths(p1, p2)
    # [down, up] x [from x-1, from x, from x+1]; the values reaching each column, then the new
    shifted, prev = paths.padded((2, 3, nd, cols)), paths.padded((2, 3, nd, cols))
    norm = np.empty_like(prev)
    here = np.empty((2, 1, nd, cols), paths.dtype)
    for i in range(steps):
        if cancel is not None and cancel.cancelled:
            raise Cancelled()
        shifted[:, 0, :, 1:], shifted[:, 1], shifted[:, 2, :, :-1] = (
            prev[:, 0, :, :-1],
            prev[:, 1],
            prev[:, 2, :, 1:],
        )
        here[0, 0], here[1, 0] = costs[i], costs[rows - 1 - i]
        paths.step(shifted, here, prev[..., 1:-1, :], norm)
        for side, row in ((0, i), (1, rows - 1 - i)):
            if first <= row <= last:
                at = total[row - first]
                for path in range(3):
                    np.add(at, prev[side, path, 1:-1], out=at, dtype=np.int16)
    return total


def horizontal_sums(costs: np.ndarray, p1: int, p2: int) -> np.ndarray:
    """The sums (int16, same shape as ``costs``) over the 2 paths along each row, left to right
    and right to left; rows are independent, so a step is one operation over every row given.

    Both directions advance together over ``(column, direction, d, row)`` planes (the right to
    left one on the columns reversed), each step written in place of the paths' store.
    """
    rows, nd, cols = costs.shape
    paths = _Paths(p1, p2)
    steps = np.empty((cols, 2, nd, rows), paths.dtype)
    for d in range(nd):  # one 2D transpose per disparity (cv2: blocked, far faster than strides)
        by_column = cv2.transpose(costs[:, d, :])
        steps[:, 0, d], steps[:, 1, d] = by_column, by_column[::-1]
    values = paths.padded((cols, 2, nd, rows))
    values[0, :, 1:-1] = steps[0]  # a path starts at the side with its own costs
    norm = np.empty_like(values[0])
    for j in range(1, cols):
        paths.step(values[j - 1], steps[j], values[j, :, 1:-1], norm)
    del steps  # before the sums: the peak is two stores, not three
    total = np.empty(costs.shape, np.int16)
    for d in range(nd):
        both = np.add(values[:, 0, d + 1], values[::-1, 1, d + 1], dtype=np.int16)
        total[:, d, :] = cv2.transpose(both)
    return total


def aggregate(costs: np.ndarray, p1: int, p2: int, cancel=None) -> np.ndarray:
    """The sums over 8 paths of the path costs (int16, same shape as ``costs``: rows, d, cols)."""
    if costs.shape[1] < 2:
        raise InputError("semi-global matching needs at least 2 disparities")
    total = vertical_sums(costs, p1, p2, slice(None), cancel)
    total += horizontal_sums(costs, p1, p2)
    return total


def winners(total: np.ndarray):
    """Left disparities (winner takes all; ties to the smaller) and the right view's, from the
    same sums ``(rows, d, cols)``: right pixel ``x`` at ``d`` is left pixel ``x + d``.

    Both are minima of the keys ``sum * 2^b + d`` (int32, ``2^b`` above the largest ``d``): the
    low bits of the least key are its disparity, and equal sums keep the smaller one.
    """
    rows, nd, cols = total.shape
    bits = max(1, (nd - 1).bit_length())
    keys = total.astype(np.int32)
    keys <<= bits
    keys += np.arange(nd, dtype=np.int32)[None, :, None]
    right = keys[:, 0].copy()
    for d in range(1, min(nd, cols)):
        np.minimum(right[:, : cols - d], keys[:, d, d:], out=right[:, : cols - d])
    mask = np.int32((1 << bits) - 1)
    return keys.min(axis=1) & mask, right & mask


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
    """The semi-global matcher on one pair, band by band (``depth_tiles.DepthMaps``)."""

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
        """:class:`pipeline.depth_tiles.DepthMaps`' tile: whole-width bands."""
        return BAND_ROWS, self.grey_l.shape[1]

    def _rows(self, y0: int, y1: int) -> tuple[int, int, int, int]:
        """Rows ``a:e`` over which the paths of band ``y0:y1`` run (:data:`MARGIN_ROWS` beyond,
        clipped) and rows ``r0:r1`` the median filter reads (``median_passes`` beyond)."""
        h = self.grey_l.shape[0]
        a, e = max(0, y0 - MARGIN_ROWS), min(h, y1 + MARGIN_ROWS)
        m = self.median_passes
        return a, e, max(a, y0 - m), min(e, y1 + m)

    def _costs(self, a: int, e: int) -> np.ndarray:
        """AD-census costs of rows ``a:e`` (the census reads 2 rows beyond them and the 3x3 mean
        of AD one, clipped): a row's costs depend on the views alone, not on the band."""
        h = self.grey_l.shape[0]
        ba, be = max(0, a - 1), min(h, e + 1)
        ry = CENSUS_SIZE[0] // 2
        ca, ce = max(0, ba - ry), min(h, be + ry)
        cl = census(self.grey_l[ca:ce])[ba - ca : be - ca]
        cr = census(self.grey_r[ca:ce])[ba - ca : be - ca]
        costs = ad_census_costs(cl, cr, self.rgb_l[ba:be], self.rgb_r[ba:be], self.dmax)
        return costs[a - ba : e - ba]

    def _decide(self, total, y0, y1, r0, x0, x1):
        """Winners, left-right check, sub-pixel, fill and median of rows ``r0..`` of the sums;
        rows ``y0:y1``, columns ``x0:x1`` returned."""
        from .sad_matcher import NO_COST, subpixel_offset

        left, right = winners(total)
        valid = left_right_check(left, right)
        disparity = left.astype(np.float32)
        if self.subpixel != "none":
            rows, nd, cols = total.shape
            flat = total.reshape(-1)
            at = (np.arange(rows)[:, None] * nd + left) * cols + np.arange(cols)  # total[r, d, c]

            def cost(k):  # int32: the sums are int16, and NO_COST (65535) must not wrap to -1
                return np.take(flat, at + (k - left).clip(-left, nd - 1 - left) * cols).astype(
                    np.int32
                )

            disparity += subpixel_offset(
                np.where(left > 0, cost(left - 1), NO_COST),
                cost(left),
                np.where(left < nd - 1, cost(left + 1), NO_COST),
                self.subpixel,
            )
        disparity = fill_from_background(disparity, valid)
        for _ in range(self.median_passes):
            disparity = cv2.medianBlur(disparity, 3)
        core = slice(y0 - r0, y1 - r0), slice(x0, x1)
        size = np.full(disparity[core].shape, self.window, np.uint8)
        return disparity[core], valid[core], size

    def block(self, y0, y1, x0=0, x1=None, cancel=None):
        """Disparity, valid, window of rows ``y0:y1`` (columns ``x0:x1`` cut from whole rows).

        The vertical and diagonal paths run over rows ``y0 - MARGIN_ROWS`` to
        ``y1 + MARGIN_ROWS`` (clipped); the sums are needed on the rows the
        median filter reads (``median_passes`` around the band).
        """
        if self.dmax < 1:
            raise InputError("semi-global matching needs at least 2 disparities")
        a, e, r0, r1 = self._rows(y0, y1)
        costs = self._costs(a, e)
        total = vertical_sums(costs, self.p1, self.p2, slice(r0 - a, r1 - a), cancel)
        total += horizontal_sums(costs[r0 - a : r1 - a], self.p1, self.p2)
        return self._decide(total, y0, y1, r0, x0, self.grey_l.shape[1] if x1 is None else x1)

    def dense(self, progress=None, cancel=None):
        """Every band (:data:`BAND_ROWS`), each with its margins: the same values as bands read
        one by one. :data:`DENSE_GROUP` neighbouring bands share their rows' costs and the
        horizontal paths (which depend on their row alone), computed once."""
        from .depth_tiles import in_pool

        h, w = self.grey_l.shape
        if self.dmax < 1:
            raise InputError("semi-global matching needs at least 2 disparities")
        disparity = np.empty((h, w), np.float32)
        valid = np.empty((h, w), bool)
        window = np.empty((h, w), np.uint8)
        starts = list(range(0, h, BAND_ROWS))

        def run(group):
            first, last, r_first, r_last = self._rows(group[0], min(h, group[-1] + BAND_ROWS))
            costs = self._costs(first, last)
            across = horizontal_sums(costs[r_first - first : r_last - first], self.p1, self.p2)
            for y0 in group:
                y1 = min(h, y0 + BAND_ROWS)
                a, e, r0, r1 = self._rows(y0, y1)
                total = vertical_sums(
                    costs[a - first : e - first], self.p1, self.p2, slice(r0 - a, r1 - a), cancel
                )
                total += across[r0 - r_first : r1 - r_first]
                disparity[y0:y1], valid[y0:y1], window[y0:y1] = self._decide(
                    total, y0, y1, r0, 0, w
                )

        groups = [starts[i : i + DENSE_GROUP] for i in range(0, len(starts), DENSE_GROUP)]
        in_pool(run, groups, progress, "depth: SGM bands", cancel)
        return disparity, valid, window
