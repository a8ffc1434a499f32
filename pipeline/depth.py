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
(OpenCV releases the GIL). ``Parameters.matcher = "census_sgm"`` is
semi-global matching on census costs (:mod:`pipeline.sgm`), matched in
whole-width bands where read; OpenCV's StereoSGBM (``"sgbm"``) is the
reference, so a reviewer can tell a matcher's miss from the method's.
"""

from __future__ import annotations

import math
import os
import threading
from collections.abc import Sequence
from concurrent.futures import ThreadPoolExecutor, as_completed
from dataclasses import dataclass
from typing import TYPE_CHECKING

import cv2
import numpy as np

from .calibration import length_in_cm
from .errors import Cancelled, InputError
from .lines import frozen_array
from .parameters import Parameters
from .progress import report

if TYPE_CHECKING:
    from .dense_map import DenseMap
    from .lines import LineCandidate
    from .preprocessing import PreprocessedPair
    from .sgm import SgmSolver

STRIP_ROWS = 64
"""Rows of one strip of the matcher: small enough that a strip's buffers stay in cache."""

_RGB_SAD_MAX = 3 * 255
_NO_COST = np.iinfo(np.uint16).max
"""A neighbour cost that does not exist (winner 0 or the largest disparity, or the image side)."""
_FLOAT32_EXACT = 1 << 24


TILE_ROWS, TILE_COLS = 32, 64
"""Rows and columns of the tiles in which :class:`DepthMaps` matches when first read."""


class DepthMaps:
    """The matcher's maps (disparity, valid, window), computed tile by tile where read (3.2.4).

    The variable-window SAD map of a pixel depends only on the views within
    a few rows and ``max_disparity`` plus a few columns of it, so a tile is
    computed on its own with margins (:func:`sad_block`) and has exactly the
    dense matcher's values; stages read disparity only at and around
    candidate lines, so most tiles are never computed. :meth:`ensure_all`
    computes the rest (the disparity overlay, PFM export); uncomputed pixels
    hold NaN. Thread-safe; pickled copies match what they read (:meth:`__getstate__`).
    """

    def __init__(
        self,
        shape: tuple[int, int],
        solver: _SadSolver | SgmSolver | None = None,
        tile: tuple[int, int] = (TILE_ROWS, TILE_COLS),
    ):
        h, w = shape
        self.tile = tile
        self.shape = (int(h), int(w))
        self.disparity = np.full(self.shape, np.nan, np.float32)
        self.valid = np.zeros(self.shape, bool)
        self.window = np.zeros(self.shape, np.uint8)
        self.done = np.zeros((-(-h // tile[0]), -(-w // tile[1])), bool)
        self.solver = solver
        self.world: np.ndarray | None = None
        self._lock = threading.RLock()

    @classmethod
    def whole(cls, disparity: np.ndarray, valid: np.ndarray, window: np.ndarray) -> DepthMaps:
        """Maps that are complete already (StereoSGBM, tests)."""
        maps = cls(np.asarray(disparity).shape)
        maps.disparity[:] = disparity
        maps.valid[:] = valid
        maps.window[:] = window
        maps.done[:] = True
        return maps

    def __getstate__(self) -> dict:
        """A copy sent to another process (the app's workers' results) keeps its solver: the
        tiles not matched yet are matched there when read, not all of them here."""
        with self._lock:
            state = dict(self.__dict__)
        del state["_lock"]
        return state

    def __setstate__(self, state: dict) -> None:
        self.__dict__.update(state)
        self._lock = threading.RLock()

    @property
    def complete(self) -> bool:
        return bool(self.done.all())

    def tiles_of(self, rows, cols) -> np.ndarray:
        """The ``(tile row, tile column)`` pairs holding pixels ``(rows, cols)`` (clipped)."""
        r = np.clip(np.asarray(rows, np.int64).reshape(-1), 0, self.shape[0] - 1) // self.tile[0]
        c = np.clip(np.asarray(cols, np.int64).reshape(-1), 0, self.shape[1] - 1) // self.tile[1]
        flat = np.unique(r * self.done.shape[1] + c)
        return np.column_stack([flat // self.done.shape[1], flat % self.done.shape[1]])

    def ensure(self, tiles: np.ndarray, progress=None, cancel=None) -> int:
        """Compute the given tiles not computed yet; returns how many were.

        Missing tiles next to each other in a row of tiles are matched as one
        block (their margins shared), blocks on a thread pool when several.
        """
        with self._lock:
            tiles = np.asarray(tiles, np.int64).reshape(-1, 2)
            todo = tiles[~self.done[tiles[:, 0], tiles[:, 1]]] if len(tiles) else tiles
            if not len(todo):
                return 0
            if len(todo) * 2 > self.done.size:  # most of the map: whole strips cost less than tiles
                self.ensure_all(progress, cancel)
                return len(todo)
            solver = self.solver
            assert solver is not None  # maps given whole are complete
            th, tw = self.tile
            h, w = self.shape
            blocks = [
                (r0 * th, min(r1 * th, h), c0 * tw, min(c1 * tw, w), (r0, r1, c0, c1))
                for r0, r1, c0, c1 in plan_blocks(
                    todo, self.tile, self.shape, getattr(solver, "margins", None)
                )
            ]

            def run(block):
                y0, y1, x0, x1, (r0, r1, c0, c1) = block
                d, ok, size = solver.block(y0, y1, x0, x1, cancel)
                self.disparity[y0:y1, x0:x1], self.valid[y0:y1, x0:x1] = d, ok
                self.window[y0:y1, x0:x1] = size
                self.done[r0:r1, c0:c1] = True

            _in_pool(run, blocks, progress, "depth: SAD block", cancel)
            return len(todo)

    def ensure_pixels(self, rows, cols, progress=None, cancel=None) -> None:
        """Compute the tiles holding pixels ``(rows, cols)``."""
        if not self.complete:
            self.ensure(self.tiles_of(rows, cols), progress, cancel)

    def ensure_around(self, xy, radius: int = 1, progress=None, cancel=None) -> None:
        """Compute the tiles holding every pixel within ``radius`` px (a square) of the points."""
        if self.complete:
            return
        xy = np.asarray(xy, np.float64).reshape(-1, 2)
        xy = xy[np.isfinite(xy).all(axis=1)]
        offsets = np.arange(-radius, radius + 1)
        cols = (np.floor(xy[:, 0])[:, None] + offsets[None, :]).astype(np.int64)
        rows = (np.floor(xy[:, 1])[:, None] + offsets[None, :]).astype(np.int64)
        # tiles are wider than the squares: the corners of each square are enough
        corners_r = np.stack([rows[:, 0], rows[:, -1]], axis=1).repeat(2, axis=1)
        corners_c = np.stack([cols[:, 0], cols[:, -1]] * 2, axis=1)
        self.ensure(self.tiles_of(corners_r, corners_c), progress, cancel)

    def ensure_all(self, progress=None, cancel=None) -> None:
        """Every pixel: the dense matcher in full-width strips (:func:`_variable_window_sad`)."""
        with self._lock:
            if self.complete:
                return
            assert self.solver is not None  # maps given whole are complete
            d, ok, size = self.solver.dense(progress, cancel)
            self.disparity[:], self.valid[:], self.window[:] = d, ok, size
            self.done[:] = True


BLOCK_OVERHEAD_PX = 8000
"""A block's fixed cost in pixels matched: ~2.3 ms of OpenCV calls per block at 0.28 us a pixel
(1080p, 31 disparities, measured); :func:`plan_blocks` joins blocks while that pays."""
_MAX_BLOCK_PX = 32000
"""Joined blocks stay under this many pixels with margins: the sub-pixel fit keeps every
disparity's window sums of a block (memory: a 1080p run's peak RSS), and the cost per pixel
rises once they leave the cache."""


def plan_blocks(todo, tile, shape, margins=None) -> list[tuple[int, int, int, int]]:
    """Rectangles of tiles ``(row0, row1, col0, col1)`` (ends exclusive) covering ``todo``.

    Each rectangle is matched as one block with margins ``(rows, cols)`` around it
    (:meth:`_SadSolver.block`), so a block costs about ``BLOCK_OVERHEAD_PX + (rows + margin) x
    (cols + margin)``. Runs of tiles in a row of tiles are joined across gaps, then with runs
    in the next row of tiles, wherever the joined rectangle costs less than its parts and
    overlaps no other; a rectangle may cover tiles not asked for (matched exactly all the
    same). Without ``margins`` (a solver that matches whole bands) the runs are returned.
    """
    todo = np.asarray(todo, np.int64).reshape(-1, 2)
    todo = todo[np.lexsort((todo[:, 1], todo[:, 0]))]
    breaks = np.flatnonzero((np.diff(todo[:, 0]) != 0) | (np.diff(todo[:, 1]) != 1)) + 1
    runs = [
        (int(r[0, 0]), int(r[0, 0]) + 1, int(r[0, 1]), int(r[-1, 1]) + 1)
        for r in np.split(todo, breaks)
    ]
    if margins is None or len(runs) < 2:
        return runs
    (th, tw), (h, w), (my, mx) = tile, shape, margins

    def area(b):
        rows = min(b[1] * th, h) - b[0] * th + my
        cols = min(b[3] * tw, w) - b[2] * tw + mx
        return rows * cols

    def joined(a, b):
        j = (min(a[0], b[0]), max(a[1], b[1]), min(a[2], b[2]), max(a[3], b[3]))
        pays = area(j) < BLOCK_OVERHEAD_PX + area(a) + area(b)
        return j if pays and area(j) <= _MAX_BLOCK_PX else None

    rows: list[tuple[int, int, int, int]] = []
    for b in runs:  # along rows of tiles: across gaps
        j = joined(rows[-1], b) if rows and rows[-1][0] == b[0] else None
        if j is not None:
            rows[-1] = j
        else:
            rows.append(b)
    blocks: list[tuple[int, int, int, int]] = []
    for b in rows:  # with the row of tiles above, when nothing else lies in between
        if any(c[0] <= b[0] and b[1] <= c[1] and c[2] <= b[2] and b[3] <= c[3] for c in blocks):
            continue  # inside a block joined already
        for k in range(len(blocks) - 1, -1, -1):
            a = blocks[k]
            if a[1] != b[0] or a[3] <= b[2] or b[3] <= a[2]:
                continue
            j = joined(a, b)
            if j is not None and not any(
                i != k and c[0] < j[1] and j[0] < c[1] and c[2] < j[3] and j[2] < c[3]
                for i, c in enumerate(blocks)
            ):
                blocks[k] = j
                break
        else:
            blocks.append(b)
    return blocks


def _in_pool(fn, items, progress, message, cancel, threads=None):
    """``fn`` on every item, on a thread pool when there are several (OpenCV releases the GIL)."""
    workers = min(len(items), threads or max(1, min(os.cpu_count() or 1, cv2.getNumThreads())))
    if workers <= 1:
        for done, item in enumerate(items, start=1):
            fn(item)
            report(progress, done / len(items), f"{message} {done}/{len(items)}", cancel)
        return
    with ThreadPoolExecutor(max_workers=workers, thread_name_prefix="catenary-sad") as pool:
        futures = [pool.submit(fn, item) for item in items]
        try:
            for done, future in enumerate(as_completed(futures), start=1):
                future.result()
                report(progress, done / len(items), f"{message} {done}/{len(items)}", cancel)
        except BaseException:
            for future in futures:
                future.cancel()
            raise


class LazyMap:
    """One of :class:`DepthMaps`' maps by index: ``m[rows, cols]`` computes only the tiles read.

    Supports integer (array) and slice indices like an ndarray of ``shape``;
    :meth:`around` gives the whole array with the pixels around some points
    computed (NaN/False elsewhere until computed), for interpolating readers.
    """

    def __init__(self, maps: DepthMaps, name: str):
        self.maps, self.name = maps, name

    @property
    def shape(self) -> tuple[int, int]:
        return self.maps.shape

    @property
    def dtype(self):
        return getattr(self.maps, self.name).dtype

    def __getitem__(self, key):
        rows, cols = key if isinstance(key, tuple) else (key, slice(None))
        if isinstance(rows, slice) or isinstance(cols, slice):
            r = np.arange(self.shape[0])[rows].reshape(-1)
            c = np.arange(self.shape[1])[cols].reshape(-1)
            if len(r) and len(c):
                th, tw = self.maps.tile
                rr, cc = np.meshgrid(np.unique(r // th) * th, np.unique(c // tw) * tw)
                self.maps.ensure_pixels(rr, cc)
        else:
            r, c = np.broadcast_arrays(np.asarray(rows), np.asarray(cols))
            self.maps.ensure_pixels(r, c)
        return _read_only(getattr(self.maps, self.name)[key])

    def around(self, xy, radius: int = 1) -> np.ndarray:
        self.maps.ensure_around(xy, radius)
        return _read_only(getattr(self.maps, self.name))


def _read_only(values):
    if isinstance(values, np.ndarray):
        values = values.view()
        values.flags.writeable = False
    return values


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
    ``dense`` is the dense map shown and exported, ``Parameters.dense_matcher``'s
    (:class:`pipeline.dense_map.DenseMap`; these maps completed when absent).

    These whole-image arrays are computed when first read and cached; the
    stages read ``disparity_map``/``valid_map`` (:class:`LazyMap`) and
    :meth:`depth_at`, which compute only the tiles they touch, with the
    same values.
    """

    maps: DepthMaps
    Q: np.ndarray
    max_disparity: int
    matcher: str
    unit: str
    window_sizes: tuple[int, ...]
    right_gains: tuple[float, float, float] = (1.0, 1.0, 1.0)
    dense: DenseMap | None = None

    def __post_init__(self) -> None:
        object.__setattr__(self, "Q", frozen_array(self.Q, np.float64))
        if self.dense is None:
            from .dense_map import DenseMap

            object.__setattr__(self, "dense", DenseMap(self.matcher, self.shape, maps=self.maps))

    @classmethod
    def from_arrays(
        cls,
        disparity,
        valid,
        window,
        Q,
        max_disparity: int,
        matcher: str,
        unit: str,
        window_sizes: tuple[int, ...],
        right_gains=(1.0, 1.0, 1.0),
        dense=None,
    ) -> DepthEstimate:
        """An estimate from complete maps (StereoSGBM; tests)."""
        return cls(
            DepthMaps.whole(disparity, valid, window),
            Q,
            max_disparity,
            matcher,
            unit,
            tuple(window_sizes),
            tuple(right_gains),
            dense,
        )

    @property
    def shape(self) -> tuple[int, int]:
        return self.maps.shape

    @property
    def disparity_map(self) -> LazyMap:
        return LazyMap(self.maps, "disparity")

    @property
    def valid_map(self) -> LazyMap:
        return LazyMap(self.maps, "valid")

    def _whole(self, name: str) -> np.ndarray:
        self.maps.ensure_all()
        return _read_only(getattr(self.maps, name))

    @property
    def disparity(self) -> np.ndarray:
        return self._whole("disparity")

    @property
    def valid(self) -> np.ndarray:
        return self._whole("valid")

    @property
    def window(self) -> np.ndarray:
        return self._whole("window")

    @property
    def valid_fraction(self) -> tuple[float, ...]:
        valid, window = self.valid, self.window
        return tuple(
            float(np.count_nonzero(valid & (window == s))) / valid.size for s in self.window_sizes
        )

    @property
    def world_points(self) -> np.ndarray:
        """Eq. 53 for every pixel (computed once)."""
        with self.maps._lock:
            if self.maps.world is None:
                self.maps.world = _read_only(world_points(self.disparity, self.Q))
            return self.maps.world

    @property
    def depth(self) -> np.ndarray:
        """Z of every pixel (calibration unit)."""
        return self.world_points[..., 2]

    def depth_at(self, rows, cols) -> np.ndarray:
        """``depth[rows, cols]``, computing only the tiles read (eq. 53: Z from the disparity
        alone)."""
        d = self.disparity_map[np.asarray(rows), np.asarray(cols)]
        Q = self.Q
        if (
            Q[2, 0] or Q[2, 1] or Q[3, 0] or Q[3, 1]
        ):  # not a rectified rig's Q: Z depends on the pixel too
            return self.depth[rows, cols]
        return world_points(np.asarray(d, np.float32).reshape(-1, 1), Q)[:, 0, 2].reshape(
            np.shape(d)
        )


def max_disparity_for(Q: np.ndarray, unit: str, nearest_cm: float, width: int) -> int:
    """The largest disparity to search: that of a point at the nearest working distance.

    Solves ``Z = Q[2,3] / (Q[3,2] d + Q[3,3])`` (eq. 53) for ``d`` with ``Z`` the
    nearest working distance converted from cm into the calibration's ``unit``;
    at most ``width - 1``.
    """
    nearest = nearest_cm / length_in_cm(1.0, unit)
    Q = np.asarray(Q, dtype=np.float64)
    if Q[3, 2] == 0 or Q[2, 3] == 0:
        raise InputError(
            "the calibration's Q matrix has no baseline or no focal length: cannot compute depth"
        )
    d = (Q[2, 3] / nearest - Q[3, 3]) / Q[3, 2]
    if not math.isfinite(d) or d < 1:
        raise InputError(
            f"the nearest working distance {nearest_cm:g} cm gives a maximum disparity "
            f"of {d:.3g} px with this rig: check the calibration's unit and baseline"
        )
    return int(min(math.ceil(d - 1e-9), width - 1))


def estimate_depth(
    preprocessed: PreprocessedPair,
    params: Parameters,
    lines: Sequence[LineCandidate] = (),
    progress=None,
    cancel=None,
) -> DepthEstimate:
    """Disparity of the left view and world points (3.2.4, eq. 49-53) with ``params.matcher``.

    ``preprocessed`` is a :class:`pipeline.preprocessing.PreprocessedPair`
    (its rectified RGB views, ``Q`` and ``unit`` are used). The SAD matcher's
    maps are computed now only in the tiles holding the pixels of ``lines``
    (candidates: their border pairs and centres), elsewhere when first read.
    """
    left = np.ascontiguousarray(preprocessed.left_rgb)
    right = np.ascontiguousarray(preprocessed.right_rgb)
    if left.ndim != 3 or left.shape[2] != 3 or left.dtype != np.uint8:
        raise InputError(f"depth needs RGB uint8 views, got {left.dtype} {left.shape}")
    if left.shape != right.shape:
        raise InputError(
            f"the left and right views differ in size: {left.shape[:2]} and {right.shape[:2]}"
        )
    h, w = left.shape[:2]
    if w < 2 or h < 1:
        raise InputError(f"the views are too small for stereo matching: {w}x{h} px")
    Q = np.asarray(preprocessed.Q, dtype=np.float64)
    dmax = max_disparity_for(Q, preprocessed.unit, params.min_working_distance, w)
    report(progress, 0.0, f"depth: {params.matcher}, disparities 0..{dmax}", cancel)
    from .dense_map import dense_map_for

    gains, views = (1.0, 1.0, 1.0), (left, right)
    if params.exposure_compensation == "gain":
        gains = exposure_gains(left, right)
        right = cv2.multiply(right, gains + (0.0,))
    if params.matcher == "sgbm":
        disparity, valid, window, _ = _sgbm(left, right, dmax, params.sgbm_block_size)
        report(progress, 1.0, "depth: done", cancel)
        return DepthEstimate.from_arrays(
            disparity,
            valid,
            window,
            Q,
            dmax,
            params.matcher,
            preprocessed.unit,
            (params.sgbm_block_size,),
            gains,
            dense_map_for(*views, gains, dmax, params),
        )
    solver = matcher_solver(params.matcher, left, right, dmax, params)
    windows: tuple[int, ...]
    if isinstance(solver, _SadSolver):
        windows = solver.windows
        maps = DepthMaps((h, w), solver)
    else:
        windows = (solver.window,)
        maps = DepthMaps((h, w), solver, solver.tile)
    pixels = [
        p.reshape(-1, 2)
        for line in lines
        for p in (line.pairs[:, 0:2], line.pairs[:, 2:4], line.centre)
    ]
    if pixels:
        xy = np.rint(np.concatenate(pixels)).astype(np.int64)
        maps.ensure_pixels(xy[:, 1], xy[:, 0], progress, cancel)
    report(
        progress, 1.0, f"depth: {int(maps.done.sum())} of {maps.done.size} tiles matched", cancel
    )
    dense = dense_map_for(*views, gains, dmax, params)
    return DepthEstimate(maps, Q, dmax, params.matcher, preprocessed.unit, windows, gains, dense)


def matcher_solver(
    matcher: str, left: np.ndarray, right: np.ndarray, dmax: int, params: Parameters
) -> _SadSolver | SgmSolver:
    """The solver of ``matcher`` (``"variable_window_sad"``, 3.2.4; ``"census_sgm"``,
    :mod:`pipeline.sgm`) on the views (``right`` after its exposure gains), matching where read."""
    if matcher == "census_sgm":
        from .sgm import SgmSolver

        return SgmSolver(
            left,
            right,
            dmax,
            params.sgm_small_penalty,
            params.sgm_large_penalty,
            params.median_passes,
            params.subpixel,
        )
    windows = tuple(int(s) for s in params.window_sizes)
    return _SadSolver(left, right, dmax, windows, params.median_passes, params.subpixel)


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
    """Eq. 53 for every pixel: ``Q [u v d 1]^T`` in Cartesian coordinates; NaN at
    infinity/behind."""
    d = np.asarray(disparity, dtype=np.float32)
    Q = np.asarray(Q, dtype=np.float64)
    homogeneous_w = d * np.float32(Q[3, 2]) + np.float32(Q[3, 3])
    ahead = (homogeneous_w * np.float32(Q[2, 3])) > 0  # Z = Q[2,3] / W > 0; False for NaN
    xyz = cv2.reprojectImageTo3D(np.where(ahead, d, np.float32(1.0)), Q)
    if not ahead.all():
        xyz[~ahead] = np.nan
    return xyz


# ----------------------------------------------------------------------------- SAD matcher
class _SadSolver:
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
        return _variable_window_sad(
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


def _variable_window_sad(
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
    _in_pool(run, strips, with_progress, "depth: SAD strip", cancel, threads)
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
        [np.full((dmax + 1, rows, lc1 - lc0), _NO_COST, np.uint16) for _ in windows]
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
                np.where(winner > 0, below, _NO_COST),
                keys // key_scale,
                np.where(winner < dmax, above, _NO_COST),
                subpixel,
            )
        right = (best_r[i][:, right_cols].astype(np.int32) & mask).astype(map_type)
        out.append((winner.astype(map_type), right, offset))
    return out


# ----------------------------------------------------------------------------- SGBM
def _sgbm(left, right, dmax, block):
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
