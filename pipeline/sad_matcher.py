"""The method's variable-window SAD matcher (3.2.4, Figure 85, eq. 49-52) and the StereoSGBM
reference.

The cost of one disparity ``d`` over the whole image is one
``cv2.absdiff`` per colour plane; the same cost array, box-filtered once per
window size (``cv2.boxFilter``, integer sums), gives the left map's cost at
columns ``x >= d`` and, shifted by ``d``, the right map's cost (eq. 51 is
eq. 49 at ``x + d``), so the right map costs nothing but a minimum. The
winner-takes-all runs as a running minimum over packed keys
``cost * K + d`` (exact in float32), so one ``cv2.min`` per map, window and
disparity replaces an argmin over a cost volume that would not fit in cache.
Horizontal strips keep the working set in cache and run on a thread pool
(OpenCV releases the GIL); :meth:`SadSolver.block` matches one block of
tiles with the margins that make its values the dense map's
(:class:`pipeline.depth_tiles.DepthMaps`).
"""

from __future__ import annotations

import math

import cv2
import numpy as np

from .depth_tiles import in_pool
from .errors import Cancelled, InputError

STRIP_ROWS = 64
"""Rows of one strip of the matcher: small enough that a strip's buffers stay in cache."""

_RGB_SAD_MAX = 3 * 255
NO_COST = np.iinfo(np.uint16).max
"""A neighbour cost that does not exist (winner 0 or the largest disparity, or the image side)."""
_FLOAT32_EXACT = 1 << 24


class SadSolver:
    """The method's matcher (Figure 85) on one pair: whole maps (:meth:`dense`) or a
    :meth:`block`."""

    def __init__(self, left, right, dmax, windows, median_passes, subpixel):
        self.windows = tuple(int(s) for s in windows)
        self.key_scale = 1 << max(
            int(dmax).bit_length(), 1
        )  # K > dmax, a power of two: d = key mod K
        if _RGB_SAD_MAX * max(self.windows) ** 2 * self.key_scale >= _FLOAT32_EXACT:
            raise InputError(
                f"window {max(self.windows)} with {dmax + 1} disparities exceeds the matcher's "
                "exact cost range"
            )
        self.left, self.right = left, right
        self.dmax, self.median_passes, self.subpixel = int(dmax), int(median_passes), subpixel
        self.map_type = np.uint8 if dmax < 256 else np.uint16
        halo = max(self.windows) // 2
        self.margins = (  # what :meth:`block` matches around a block: rows, columns
            2 * (self.median_passes + halo),
            2 * (self.median_passes + halo) + self.dmax,
        )

    def _planes(self, rows: slice, cols: slice):
        return (
            [np.ascontiguousarray(self.left[rows, cols, c], dtype=np.uint16) for c in range(3)],
            [np.ascontiguousarray(self.right[rows, cols, c], dtype=np.uint16) for c in range(3)],
        )

    def dense(self, progress=None, cancel=None):
        return variable_window_sad(
            self.left,
            self.right,
            self.dmax,
            self.windows,
            self.median_passes,
            progress,
            cancel,
            subpixel=self.subpixel,
        )[:3]

    def block(self, y0, y1, x0, x1, cancel=None):
        """Disparity, valid, window of rows ``y0:y1``, columns ``x0:x1``: :meth:`dense`'s values.

        The median filter (``m`` passes) reads ``m`` px around the block, the
        window sums half the largest window around that, and eq. 52 the
        right map up to ``max_disparity`` px to the left, whose sums reach
        ``max_disparity`` px to the right: the block is matched with these
        margins (clipped to the image, where the borders are the dense map's)
        and cut out.
        """
        h, w = self.left.shape[:2]
        m, halo = self.median_passes, max(self.windows) // 2
        py0, py1 = max(0, y0 - m), min(h, y1 + m)  # pre-median rows and columns
        px0, px1 = max(0, x0 - m), min(w, x1 + m)
        ys, ye = max(0, py0 - halo), min(h, py1 + halo)
        xs, xe = (
            max(0, px0 - self.dmax - halo),
            min(w, px1 + self.dmax + halo),
        )  # what match_strip reads
        planes_l, planes_r = self._planes(slice(ys, ye), slice(xs, xe))
        maps = match_strip(
            planes_l,
            planes_r,
            py0 - ys,
            py1 - ys,
            self.dmax,
            self.windows,
            self.key_scale,
            self.map_type,
            cancel,
            self.subpixel,
            px0 - xs,
            px1 - xs,
        )
        d, ok, size, _ = combine_windows(
            maps, self.windows, right_origin=max(0, px0 - self.dmax) - px0
        )
        if self.subpixel == "none":
            d = d.astype(self.map_type)
        for _ in range(m):
            d = cv2.medianBlur(d, 3)
        core = (slice(y0 - py0, y1 - py0), slice(x0 - px0, x1 - px0))
        return d[core].astype(np.float32), ok[core], size[core]


def variable_window_sad(
    left, right, dmax, windows, median_passes, progress, cancel, threads=None, subpixel="none"
):
    """The method's matcher (Figure 85) on whole views: per window the maps, eq. 52, then the
    median.

    Strips of rows run on a thread pool; the left-right check is row-local
    (rectified views), so each strip finishes its pixels before it returns.
    Unless ``subpixel`` is ``"none"`` each winner is refined from its
    neighbours' costs (:func:`match_strip`), the map is float and the median
    filter runs on the float values.
    """
    h, w = left.shape[:2]
    windows = tuple(int(s) for s in windows)
    key_scale = 1 << max(int(dmax).bit_length(), 1)  # K > dmax, a power of two: d = key mod K
    if _RGB_SAD_MAX * max(windows) ** 2 * key_scale >= _FLOAT32_EXACT:
        raise InputError(
            f"window {max(windows)} with {dmax + 1} disparities "
            "exceeds the matcher's exact cost range"
        )
    map_type = np.uint8 if dmax < 256 else np.uint16
    planes_l = [np.ascontiguousarray(left[..., c], dtype=np.uint16) for c in range(3)]
    planes_r = [np.ascontiguousarray(right[..., c], dtype=np.uint16) for c in range(3)]
    disparity = np.empty((h, w), np.float32 if subpixel != "none" else map_type)
    valid = np.empty((h, w), bool)
    window = np.empty((h, w), np.uint8)
    counts = np.zeros(len(windows), np.int64)
    strips = [(y, min(y + STRIP_ROWS, h)) for y in range(0, h, STRIP_ROWS)]

    def run(strip):
        nonlocal counts
        y0, y1 = strip
        maps = match_strip(
            planes_l, planes_r, y0, y1, dmax, windows, key_scale, map_type, cancel, subpixel
        )
        d, ok, size, new = combine_windows(maps, windows)
        disparity[y0:y1], valid[y0:y1], window[y0:y1] = d, ok, size
        counts = counts + new

    with_progress = None if progress is None else (lambda f, msg: progress(0.9 * f, msg))
    in_pool(run, strips, with_progress, "depth: SAD strip", cancel, threads)
    for _ in range(median_passes):
        disparity = cv2.medianBlur(disparity, 3)
    return disparity.astype(np.float32), valid, window, tuple(float(c) / (h * w) for c in counts)


def subpixel_offset(below, best, above, fit: str) -> np.ndarray:
    """Sub-pixel position of a cost minimum from the costs at ``d - 1``, ``d`` and ``d + 1``.

    ``"parabola"``: the vertex of the parabola through the three costs,
    ``(c- - c+) / (2 (c- - 2 c0 + c+))``; ``"equiangular"`` (Shimizu and
    Okutomi 2001, for the V-shaped minima of SAD): two lines of opposite
    slopes through them, ``(c- - c+) / (2 max(c- - c0, c+ - c0))``. A missing
    neighbour (:data:`NO_COST`) or three equal costs give 0; a winner whose neighbour
    costs less (the median filter may leave one) moves half a pixel towards
    it. Offsets lie in -0.5..0.5 px.
    """
    lo, c0, hi = (np.asarray(a, np.float32) for a in (below, best, above))
    known = (np.asarray(below) != NO_COST) & (np.asarray(above) != NO_COST)
    scale = 2.0 * (lo - 2.0 * c0 + hi) if fit == "parabola" else 2.0 * np.maximum(lo - c0, hi - c0)
    ok = known & (scale > 0)
    offset = np.where(ok, (lo - hi) / np.where(ok, scale, 1.0), 0.0)
    return np.clip(offset, -0.5, 0.5).astype(np.float32)


def combine_windows(maps, windows, right_origin: int = 0):
    """Figure 85's loop over windows: a pixel takes the first window that passes eq. 52.

    ``maps`` holds one ``(left, right, offset)`` triple per window (offset:
    the left winner's sub-pixel refinement). Pixels that pass at no window
    keep the largest window's disparity. Returns the disparity (float32,
    winner plus offset), the valid mask, the window per pixel and the number
    of pixels that became valid at each window. ``right_origin``: the right
    maps' first column relative to the left maps' (:func:`left_right_consistent`).
    """
    disparity = maps[0][0] + maps[0][2]
    valid = np.zeros(disparity.shape, bool)
    window = np.full(disparity.shape, windows[0], np.uint8)
    new_counts = np.zeros(len(windows), np.int64)
    for i, (size, (dl, dr, offset)) in enumerate(zip(windows, maps, strict=True)):
        todo = ~valid
        if i:
            np.copyto(disparity, dl + offset, where=todo)
            window[todo] = size
        passed = left_right_consistent(dl, dr, right_origin) & todo
        new_counts[i] = np.count_nonzero(passed)
        valid |= passed
    return disparity, valid, window, new_counts


def left_right_consistent(dl: np.ndarray, dr: np.ndarray, right_origin: int = 0) -> np.ndarray:
    """Eq. 52: ``d_l(u, v) == d_r(u - d_l(u, v), v)`` (False where ``u - d_l`` leaves the image).

    Column ``u`` of ``dr`` is right pixel ``u + right_origin`` of ``dl``'s
    columns (``right_origin <= 0`` for a block whose right map starts further
    left; a left pixel whose match lies before the right map's start fails,
    which is the image side when ``u + right_origin == 0`` is the image's first column).
    """
    rows, w = dl.shape
    target = np.arange(w, dtype=np.int32)[None, :] - dl
    inside = target >= right_origin
    flat = (target - right_origin).clip(0, dr.shape[1] - 1)
    flat += (np.arange(rows, dtype=np.int32) * dr.shape[1])[:, None]
    return inside & (dr.ravel()[flat] == dl)


def match_strip(
    planes_l,
    planes_r,
    y0,
    y1,
    dmax,
    windows,
    key_scale,
    map_type=np.uint8,
    cancel=None,
    subpixel="none",
    x0=0,
    x1=None,
):
    """Left and right disparity maps of rows ``y0:y1`` per window (eq. 49-51, winner takes all).

    ``planes_l``/``planes_r`` are the views' colour planes (uint16). Returns
    one ``(left, right, offset)`` triple per window; ties go to the smaller
    disparity. Left maps and ``offset`` cover left columns ``x0:x1``, the
    right maps right columns ``max(0, x0 - dmax):x1`` (what eq. 52 reads;
    the whole width by default), each with the whole row's values: the
    costs of disparity ``d`` are taken over left columns from ``x0 - dmax -
    halo + d`` to ``x1 + halo + d`` (clipped to the image).
    ``offset`` (float32, -0.5..0.5 px) refines the left winner by
    :func:`subpixel_offset` from the window sums at its two neighbours (zeros
    for ``subpixel="none"``): the sweep keeps the window sums of every
    disparity for the rows and columns matched (small for a tile's block;
    tracking only the winner's neighbours during the sweep costs more
    passes than it saves here).
    """
    h, w = planes_l[0].shape
    x1 = w if x1 is None else x1
    halo = max(windows) // 2
    ys, ye = max(0, y0 - halo), min(h, y1 + halo)
    top, rows = y0 - ys, y1 - y0
    cx0 = max(0, x0 - dmax - halo)  # local column 0; disparity d's costs start at local column d
    cols = min(w, x1 + halo + dmax) - cx0
    lp = [p[ys:ye] for p in planes_l]
    rp = [p[ys:ye] for p in planes_r]
    cost = np.empty((ye - ys, cols), np.uint16)
    plane = np.empty((ye - ys, cols), np.uint16)
    box = np.empty((ye - ys, cols), np.uint16)
    key = np.empty((ye - ys, cols), np.float32)
    best_l = [np.full((rows, cols), np.inf, np.float32) for _ in windows]
    best_r = [
        np.full((rows, cols), np.inf, np.float32) for _ in windows
    ]  # right pixel cx0 + column
    refine = subpixel != "none"
    lc0, lc1 = x0 - cx0, x1 - cx0  # the left map's local columns: the sums kept
    sums = (
        [np.full((dmax + 1, rows, lc1 - lc0), NO_COST, np.uint16) for _ in windows]
        if refine
        else []
    )
    for d in range(dmax + 1):
        if cancel is not None and cancel.cancelled:
            raise Cancelled()
        start, end = (
            cx0 + d,
            min(w, x1 + halo + d),
        )  # left columns start:end meet right start - d:end - d
        n = end - start
        if n <= 0:
            break
        c, p, b, k = cost[:, :n], plane[:, :n], box[:, :n], key[:, :n]
        cv2.absdiff(lp[0][:, start:end], rp[0][:, cx0 : end - d], dst=c)  # eq. 49, per colour plane
        for channel in (1, 2):
            cv2.absdiff(lp[channel][:, start:end], rp[channel][:, cx0 : end - d], dst=p)
            cv2.add(c, p, dst=c)
        at = slice(d, d + n)
        kept = slice(max(lc0, d) - d, max(min(lc1, d + n), max(lc0, d)) - d)  # of b's columns
        for i, size in enumerate(windows):  # eq. 50: the window sums
            cv2.boxFilter(
                c,
                cv2.CV_16U,
                (size, size),
                dst=b,
                normalize=False,
                borderType=cv2.BORDER_REFLECT_101,
            )
            cv2.addWeighted(b, float(key_scale), b, 0.0, float(d), dst=k, dtype=cv2.CV_32F)
            core = k[top : top + rows]
            left_view = best_l[i][:, at]
            cv2.min(left_view, core, dst=left_view)  # left pixel x = cx0 + column
            right_view = best_r[i][:, :n]
            cv2.min(right_view, core, dst=right_view)  # eq. 51: right pixel x = cx0 + column
            if refine:  # left pixel x's sum at d, for the left map's columns
                sums[i][d, :, kept.start + d - lc0 : kept.stop + d - lc0] = b[
                    top : top + rows, kept
                ]
    mask = key_scale - 1
    left_cols = slice(lc0, lc1)
    right_cols = slice(max(0, x0 - dmax) - cx0, x1 - cx0)
    out = []
    if refine:  # flat index of (row, left column) in one disparity's sums
        flat = np.arange(rows)[:, None] * (lc1 - lc0) + np.arange(lc1 - lc0)[None, :]
    for i in range(len(windows)):
        keys = best_l[i][:, left_cols].astype(np.int32)
        winner = keys & mask
        offset = np.zeros(winner.shape, np.float32)
        if refine:
            per_d = rows * (lc1 - lc0)
            below = np.take(sums[i], np.maximum(winner - 1, 0) * per_d + flat)
            above = np.take(sums[i], np.minimum(winner + 1, dmax) * per_d + flat)
            offset = subpixel_offset(
                np.where(winner > 0, below, NO_COST),
                keys // key_scale,
                np.where(winner < dmax, above, NO_COST),
                subpixel,
            )
        right = (best_r[i][:, right_cols].astype(np.int32) & mask).astype(map_type)
        out.append((winner.astype(map_type), right, offset))
    return out


def sgbm(left, right, dmax, block):
    """OpenCV StereoSGBM (MODE_SGBM, its own left-right check and speckle filter) for comparison."""
    ndisp = 16 * math.ceil((dmax + 1) / 16)
    matcher = cv2.StereoSGBM.create(
        minDisparity=0,
        numDisparities=ndisp,
        blockSize=block,
        P1=8 * 3 * block * block,
        P2=32 * 3 * block * block,
        disp12MaxDiff=1,
        uniquenessRatio=10,
        speckleWindowSize=100,
        speckleRange=2,
        mode=cv2.STEREO_SGBM_MODE_SGBM,
    )
    raw = matcher.compute(left, right)
    valid = raw >= 0
    disparity = raw.astype(np.float32) / 16.0
    disparity[~valid] = np.nan
    window = np.where(valid, block, 0).astype(np.uint8)
    return disparity, valid, window, (float(valid.mean()),)
