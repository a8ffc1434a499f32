"""Depth estimation (3.2.4): a dense disparity map of the left view and its world points.

The method's matcher is a simplification of Bleyer and Gelautz (2005)
(Figure 85): sums of absolute differences over the RGB pair (eq. 49-51) in a
square window that grows 3x3, 5x5, 7x7, 9x9. Every pixel starts invalid; the
left and right disparity maps are computed with the smallest window and the
pixels passing the left-right consistency check (eq. 52) become valid; the
rest are recomputed with the next window, and so on. Pixels that never pass
keep the disparity of the largest window (the method re-projects every
pixel). A 3x3 median filter is then applied five times, and eq. 53 gives the
world points of every pixel from Q. One addition: unless
``Parameters.exposure_compensation`` is ``"none"``, the right view's colour
channels are first scaled to the left view's means (:func:`exposure_gains`),
since SAD is not robust to cameras that expose differently.

Implementation: the cost of one disparity ``d`` over the whole image is one
``cv2.absdiff`` per colour plane; the same cost array, box-filtered once per
window size (``cv2.boxFilter``, integer sums), gives the left map's cost at
columns ``x >= d`` and, shifted by ``d``, the right map's cost (eq. 51 is
eq. 49 at ``x + d``), so the right map costs nothing but a minimum. The
winner-takes-all runs as a running minimum over packed keys
``cost * K + d`` (exact in float32), so one ``cv2.min`` per map, window and
disparity replaces an argmin over a cost volume that would not fit in cache.
Horizontal strips keep the working set in cache and run on a thread pool
(OpenCV releases the GIL). OpenCV's StereoSGBM is the other matcher
(``Parameters.matcher = "sgbm"``), so a reviewer can tell a matcher's miss
from the method's.
"""

from __future__ import annotations

import math
import os
from concurrent.futures import ThreadPoolExecutor, as_completed
from dataclasses import dataclass

import cv2
import numpy as np

from .calibration import length_in_cm
from .errors import Cancelled, InputError
from .lines import frozen_array
from .parameters import Parameters
from .progress import report

STRIP_ROWS = 64
"""Rows of one strip of the matcher: small enough that a strip's buffers stay in cache."""

_RGB_SAD_MAX = 3 * 255
_NO_COST = np.iinfo(np.uint16).max
"""A neighbour cost that does not exist (the winner is 0 or the largest disparity, or at the image side)."""
_FLOAT32_EXACT = 1 << 24


@dataclass(frozen=True)
class DepthEstimate:
    """The depth stage's result (3.2.4).

    ``disparity`` is in pixels with the left view as reference (float32; NaN
    only where the matcher gives no value at all: StereoSGBM's rejected pixels).
    ``valid`` marks pixels that passed the left-right check (eq. 52) at some
    window; ``window`` the window size (px) that gave each pixel's disparity
    (the largest for pixels that never passed, 0 where there is none).
    ``world_points`` are eq. 53's ``(X, Y, Z)`` per pixel in the calibration's
    length unit ``unit`` (NaN where the point is at infinity or behind the rig).
    ``valid_fraction`` holds, per window of ``window_sizes``, the fraction of
    all pixels that became valid there; ``right_gains`` the per-channel gains
    applied to the right view before matching (:func:`exposure_gains`).
    """

    disparity: np.ndarray
    valid: np.ndarray
    window: np.ndarray
    world_points: np.ndarray
    max_disparity: int
    matcher: str
    unit: str
    window_sizes: tuple[int, ...]
    valid_fraction: tuple[float, ...]
    right_gains: tuple[float, float, float] = (1.0, 1.0, 1.0)

    def __post_init__(self) -> None:
        object.__setattr__(self, "disparity", frozen_array(self.disparity, np.float32))
        object.__setattr__(self, "valid", frozen_array(self.valid, bool))
        object.__setattr__(self, "window", frozen_array(self.window, np.uint8))
        object.__setattr__(self, "world_points", frozen_array(self.world_points, np.float32))

    @property
    def depth(self) -> np.ndarray:
        """Z of every pixel (calibration unit)."""
        return self.world_points[..., 2]


def max_disparity_for(Q: np.ndarray, unit: str, nearest_cm: float, width: int) -> int:
    """The largest disparity to search: that of a point at the nearest working distance.

    Solves ``Z = Q[2,3] / (Q[3,2] d + Q[3,3])`` (eq. 53) for ``d`` with ``Z`` the
    nearest working distance converted from cm into the calibration's ``unit``;
    at most ``width - 1``.
    """
    nearest = nearest_cm / length_in_cm(1.0, unit)
    Q = np.asarray(Q, dtype=np.float64)
    if Q[3, 2] == 0 or Q[2, 3] == 0:
        raise InputError("the calibration's Q matrix has no baseline or no focal length: cannot compute depth")
    d = (Q[2, 3] / nearest - Q[3, 3]) / Q[3, 2]
    if not math.isfinite(d) or d < 1:
        raise InputError(f"the nearest working distance {nearest_cm:g} cm gives a maximum disparity of {d:.3g} px "
                         "with this rig: check the calibration's unit and baseline")
    return int(min(math.ceil(d - 1e-9), width - 1))


def estimate_depth(preprocessed, params: Parameters, progress=None, cancel=None) -> DepthEstimate:
    """Disparity of the left view and world points (3.2.4, eq. 49-53) with ``params.matcher``.

    ``preprocessed`` is a :class:`pipeline.preprocessing.PreprocessedPair`
    (its rectified RGB views, ``Q`` and ``unit`` are used).
    """
    left = np.ascontiguousarray(preprocessed.left_rgb)
    right = np.ascontiguousarray(preprocessed.right_rgb)
    if left.ndim != 3 or left.shape[2] != 3 or left.dtype != np.uint8:
        raise InputError(f"depth needs RGB uint8 views, got {left.dtype} {left.shape}")
    if left.shape != right.shape:
        raise InputError(f"the left and right views differ in size: {left.shape[:2]} and {right.shape[:2]}")
    h, w = left.shape[:2]
    if w < 2 or h < 1:
        raise InputError(f"the views are too small for stereo matching: {w}x{h} px")
    Q = np.asarray(preprocessed.Q, dtype=np.float64)
    dmax = max_disparity_for(Q, preprocessed.unit, params.min_working_distance, w)
    report(progress, 0.0, f"depth: {params.matcher}, disparities 0..{dmax}", cancel)
    gains = (1.0, 1.0, 1.0)
    if params.exposure_compensation == "gain":
        gains = exposure_gains(left, right)
        right = cv2.multiply(right, gains + (0.0,))
    if params.matcher == "sgbm":
        disparity, valid, window, fractions = _sgbm(left, right, dmax, params.sgbm_block_size)
        windows: tuple[int, ...] = (params.sgbm_block_size,)
    else:
        windows = tuple(params.window_sizes)
        disparity, valid, window, fractions = _variable_window_sad(
            left, right, dmax, windows, params.median_passes, progress, cancel, subpixel=params.subpixel)
    report(progress, 0.95, "depth: world points (eq. 53)", cancel)
    world = world_points(disparity, Q)
    report(progress, 1.0, "depth: done", cancel)
    return DepthEstimate(disparity=disparity, valid=valid, window=window, world_points=world,
                         max_disparity=dmax, matcher=params.matcher, unit=preprocessed.unit,
                         window_sizes=windows, valid_fraction=fractions, right_gains=gains)


def exposure_gains(left: np.ndarray, right: np.ndarray) -> tuple[float, float, float]:
    """Per colour channel, the mean of the left view over the mean of the right view.

    SAD (eq. 49) compares intensities: when the cameras expose differently a
    smooth sky matches best at a wrong disparity, consistently in both maps.
    Both views show the same scene but for a strip at most ``max_disparity``
    wide at their sides, so whole-view means compare the same things.
    """
    lm, rm = cv2.mean(left)[:3], cv2.mean(right)[:3]
    red, green, blue = (float(a / b) if b > 0 else 1.0 for a, b in zip(lm, rm, strict=True))
    return red, green, blue


def world_points(disparity: np.ndarray, Q: np.ndarray) -> np.ndarray:
    """Eq. 53 for every pixel: ``Q [u v d 1]^T`` in Cartesian coordinates; NaN at infinity or behind."""
    d = np.asarray(disparity, dtype=np.float32)
    Q = np.asarray(Q, dtype=np.float64)
    homogeneous_w = d * np.float32(Q[3, 2]) + np.float32(Q[3, 3])
    ahead = (homogeneous_w * np.float32(Q[2, 3])) > 0  # Z = Q[2,3] / W > 0; False for NaN
    xyz = cv2.reprojectImageTo3D(np.where(ahead, d, np.float32(1.0)), Q)
    if not ahead.all():
        xyz[~ahead] = np.nan
    return xyz


# ----------------------------------------------------------------------------- SAD matcher
def _variable_window_sad(left, right, dmax, windows, median_passes, progress, cancel, threads=None,
                         subpixel="none"):
    """The method's matcher (Figure 85): per window the left/right maps and eq. 52, then the median filter.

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
        raise InputError(f"window {max(windows)} with {dmax + 1} disparities exceeds the matcher's exact cost range")
    map_type = np.uint8 if dmax < 256 else np.uint16
    refine = subpixel != "none"
    planes_l = [np.ascontiguousarray(left[..., c], dtype=np.uint16) for c in range(3)]
    planes_r = [np.ascontiguousarray(right[..., c], dtype=np.uint16) for c in range(3)]
    disparity = np.empty((h, w), np.float32 if refine else map_type)
    valid = np.empty((h, w), bool)
    window = np.empty((h, w), np.uint8)
    counts = np.zeros(len(windows), np.int64)
    strips = [(y, min(y + STRIP_ROWS, h)) for y in range(0, h, STRIP_ROWS)]

    def run(strip):
        y0, y1 = strip
        maps = match_strip(planes_l, planes_r, y0, y1, dmax, windows, key_scale, map_type, cancel, subpixel)
        d, ok, size, new = combine_windows(maps, windows)
        disparity[y0:y1], valid[y0:y1], window[y0:y1] = d, ok, size
        return new

    workers = threads or max(1, min(os.cpu_count() or 1, cv2.getNumThreads()))
    with ThreadPoolExecutor(max_workers=workers, thread_name_prefix="catenary-sad") as pool:
        futures = [pool.submit(run, strip) for strip in strips]
        try:
            for done, future in enumerate(as_completed(futures), start=1):
                counts += future.result()
                report(progress, 0.9 * done / len(strips), f"depth: SAD strip {done}/{len(strips)}", cancel)
        except BaseException:
            for future in futures:
                future.cancel()
            raise
    for _ in range(median_passes):
        disparity = cv2.medianBlur(disparity, 3)
    return disparity.astype(np.float32), valid, window, tuple(float(c) / (h * w) for c in counts)


def subpixel_offset(below, best, above, fit: str) -> np.ndarray:
    """Sub-pixel position of a cost minimum from the costs at ``d - 1``, ``d`` and ``d + 1``.

    ``"parabola"``: the vertex of the parabola through the three costs,
    ``(c- - c+) / (2 (c- - 2 c0 + c+))``; ``"equiangular"`` (Shimizu and
    Okutomi 2001, for the V-shaped minima of SAD): two lines of opposite
    slopes through them, ``(c- - c+) / (2 max(c- - c0, c+ - c0))``. A missing
    neighbour (:data:`_NO_COST`) or three equal costs give 0; a winner whose neighbour
    costs less (the median filter may leave one) moves half a pixel towards
    it. Offsets lie in -0.5..0.5 px.
    """
    lo, c0, hi = (np.asarray(a, np.float32) for a in (below, best, above))
    known = (np.asarray(below) != _NO_COST) & (np.asarray(above) != _NO_COST)
    scale = 2.0 * (lo - 2.0 * c0 + hi) if fit == "parabola" else 2.0 * np.maximum(lo - c0, hi - c0)
    ok = known & (scale > 0)
    offset = np.where(ok, (lo - hi) / np.where(ok, scale, 1.0), 0.0)
    return np.clip(offset, -0.5, 0.5).astype(np.float32)


def combine_windows(maps, windows):
    """Figure 85's loop over windows for some rows: a pixel takes the first window that passes eq. 52.

    ``maps`` holds one ``(left, right, offset)`` triple per window (offset:
    the left winner's sub-pixel refinement). Pixels that pass at no window
    keep the largest window's disparity. Returns the disparity (float32,
    winner plus offset), the valid mask, the window per pixel and the number
    of pixels that became valid at each window.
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
        passed = left_right_consistent(dl, dr) & todo
        new_counts[i] = np.count_nonzero(passed)
        valid |= passed
    return disparity, valid, window, new_counts


def left_right_consistent(dl: np.ndarray, dr: np.ndarray) -> np.ndarray:
    """Eq. 52: ``d_l(u, v) == d_r(u - d_l(u, v), v)`` (False where ``u - d_l`` leaves the image)."""
    rows, w = dl.shape
    target = np.arange(w, dtype=np.int32)[None, :] - dl
    inside = target >= 0
    flat = target.clip(0, None)
    flat += (np.arange(rows, dtype=np.int32) * w)[:, None]
    return inside & (dr.ravel()[flat] == dl)


def match_strip(planes_l, planes_r, y0, y1, dmax, windows, key_scale, map_type=np.uint8, cancel=None,
                subpixel="none"):
    """Left and right disparity maps of rows ``y0:y1`` for each window (eq. 49-51, winner takes all).

    ``planes_l``/``planes_r`` are the views' colour planes (uint16). Returns
    one ``(left, right, offset)`` triple of ``(y1 - y0, W)`` maps per window;
    ties go to the smaller disparity. ``offset`` (float32, -0.5..0.5 px)
    refines the left winner by :func:`subpixel_offset` from the window sums
    at its two neighbours (zeros for ``subpixel="none"``): the sweep keeps
    every window sum of the strip (one copy per window and disparity) and
    reads the winner's neighbours once it is known.
    """
    h, w = planes_l[0].shape
    halo = max(windows) // 2
    ys, ye = max(0, y0 - halo), min(h, y1 + halo)
    top, rows = y0 - ys, y1 - y0
    lp = [p[ys:ye] for p in planes_l]
    rp = [p[ys:ye] for p in planes_r]
    cost = np.empty((ye - ys, w), np.uint16)
    plane = np.empty((ye - ys, w), np.uint16)
    box = np.empty((ye - ys, w), np.uint16)
    key = np.empty((ye - ys, w), np.float32)
    best_l = [np.full((rows, w), np.inf, np.float32) for _ in windows]
    best_r = [np.full((rows, w), np.inf, np.float32) for _ in windows]
    refine = subpixel != "none"
    sums = [np.full((dmax + 1, rows, w), _NO_COST, np.uint16) for _ in windows] if refine else []
    for d in range(dmax + 1):
        if cancel is not None and cancel.cancelled:
            raise Cancelled()
        n = w - d
        c, p, b, k = cost[:, :n], plane[:, :n], box[:, :n], key[:, :n]
        cv2.absdiff(lp[0][:, d:], rp[0][:, :n], dst=c)  # eq. 49, per colour plane
        for channel in (1, 2):
            cv2.absdiff(lp[channel][:, d:], rp[channel][:, :n], dst=p)
            cv2.add(c, p, dst=c)
        for i, size in enumerate(windows):  # eq. 50: the window sums
            cv2.boxFilter(c, cv2.CV_16U, (size, size), dst=b, normalize=False, borderType=cv2.BORDER_REFLECT_101)
            cv2.addWeighted(b, float(key_scale), b, 0.0, float(d), dst=k, dtype=cv2.CV_32F)
            core = k[top:top + rows]
            left_view = best_l[i][:, d:]
            cv2.min(left_view, core, dst=left_view)  # left pixel x = column + d
            right_view = best_r[i][:, :n]
            cv2.min(right_view, core, dst=right_view)  # eq. 51: right pixel x = column
            if refine:
                sums[i][d, :, d:] = b[top:top + rows]  # left pixel x's sum at d
    mask = key_scale - 1
    out = []
    for i, (bl, br) in enumerate(zip(best_l, best_r, strict=True)):
        keys = bl.astype(np.int32)
        winner = keys & mask
        offset = np.zeros((rows, w), np.float32)
        if refine:
            at = np.arange(rows * w, dtype=np.int32).reshape(rows, w)
            below = np.take(sums[i], np.maximum(winner - 1, 0) * (rows * w) + at)
            above = np.take(sums[i], np.minimum(winner + 1, dmax) * (rows * w) + at)
            offset = subpixel_offset(np.where(winner > 0, below, _NO_COST), keys // key_scale,
                                     np.where(winner < dmax, above, _NO_COST), subpixel)
        out.append((winner.astype(map_type), (br.astype(np.int32) & mask).astype(map_type), offset))
    return out


# ----------------------------------------------------------------------------- SGBM
def _sgbm(left, right, dmax, block):
    """OpenCV StereoSGBM (MODE_SGBM, its own left-right check and speckle filter) for comparison."""
    ndisp = 16 * math.ceil((dmax + 1) / 16)
    matcher = cv2.StereoSGBM.create(minDisparity=0, numDisparities=ndisp, blockSize=block,
                                    P1=8 * 3 * block * block, P2=32 * 3 * block * block,
                                    disp12MaxDiff=1, uniquenessRatio=10, speckleWindowSize=100,
                                    speckleRange=2, mode=cv2.STEREO_SGBM_MODE_SGBM)
    raw = matcher.compute(left, right)
    valid = raw >= 0
    disparity = raw.astype(np.float32) / 16.0
    disparity[~valid] = np.nan
    window = np.where(valid, block, 0).astype(np.uint8)
    return disparity, valid, window, (float(valid.mean()),)
