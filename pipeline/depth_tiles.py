"""Depth where it is read (3.2.4, issue 15): the matcher's maps computed tile by tile.

:class:`DepthMaps` holds the disparity, valid and window maps of the left
view and computes a tile the first time a stage reads it, with exactly the
dense matcher's values there (the solvers' ``block``:
:class:`pipeline.sad_matcher.SadSolver`, :class:`pipeline.sgm.SgmSolver`);
:func:`plan_blocks` joins the tiles asked for into blocks whose shared
margins pay for themselves; :class:`LazyMap` is one map read like an array.
"""

from __future__ import annotations

import os
import threading
from concurrent.futures import ThreadPoolExecutor, as_completed
from typing import TYPE_CHECKING

import cv2
import numpy as np

from .progress import report

if TYPE_CHECKING:
    from .sad_matcher import SadSolver
    from .sgm import SgmSolver


TILE_ROWS, TILE_COLS = 32, 64
"""Rows and columns of the tiles in which :class:`DepthMaps` matches when first read."""


class DepthMaps:
    """The matcher's maps (disparity, valid, window), computed tile by tile where read (3.2.4).

    The variable-window SAD map of a pixel depends only on the views within
    a few rows and ``max_disparity`` plus a few columns of it, so a tile is
    computed on its own with margins (:meth:`pipeline.sad_matcher.SadSolver.block`) and has
    exactly the dense matcher's values; stages read disparity only at and around
    candidate lines, so most tiles are never computed. :meth:`ensure_all`
    computes the rest (the disparity overlay, PFM export); uncomputed pixels
    hold NaN. Thread-safe; pickled copies match what they read (:meth:`__getstate__`).
    """

    def __init__(
        self,
        shape: tuple[int, int],
        solver: SadSolver | SgmSolver | None = None,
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

            in_pool(run, blocks, progress, "depth: SAD block", cancel)
            return len(todo)

    def ensure_pixels(self, rows, cols, progress=None, cancel=None) -> None:
        """Compute the tiles holding pixels ``(rows, cols)``."""
        if not self.complete:
            self.ensure(self.tiles_of(rows, cols), progress, cancel)

    def ensure_around(self, xy, radius: int = 1, progress=None, cancel=None) -> None:
        """Compute the tiles holding every pixel within ``radius`` px (a square) of the points."""
        if not self.complete:
            self.ensure(self.tiles_around(xy, radius), progress, cancel)

    def tiles_around(self, xy, radius: int = 1) -> np.ndarray:
        """:meth:`tiles_of` every pixel within ``radius`` px (a square) of the points."""
        xy = np.asarray(xy, np.float64).reshape(-1, 2)
        xy = xy[np.isfinite(xy).all(axis=1)]
        offsets = np.arange(-radius, radius + 1)
        cols = (np.floor(xy[:, 0])[:, None] + offsets[None, :]).astype(np.int64)
        rows = (np.floor(xy[:, 1])[:, None] + offsets[None, :]).astype(np.int64)
        # tiles are wider than the squares: the corners of each square are enough
        corners_r = np.stack([rows[:, 0], rows[:, -1]], axis=1).repeat(2, axis=1)
        corners_c = np.stack([cols[:, 0], cols[:, -1]] * 2, axis=1)
        return self.tiles_of(corners_r, corners_c)

    def ensure_all(self, progress=None, cancel=None) -> None:
        """Every pixel: the dense matcher in full-width strips
        (:func:`pipeline.sad_matcher.variable_window_sad`)."""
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
    (:meth:`SadSolver.block`), so a block costs about ``BLOCK_OVERHEAD_PX + (rows + margin) x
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


def in_pool(fn, items, progress, message, cancel, threads=None):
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
        return read_only(getattr(self.maps, self.name)[key])

    def around(self, xy, radius: int = 1) -> np.ndarray:
        self.maps.ensure_around(xy, radius)
        return read_only(getattr(self.maps, self.name))


def read_only(values):
    if isinstance(values, np.ndarray):
        values = values.view()
        values.flags.writeable = False
    return values
