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

The SAD matcher itself is :mod:`pipeline.sad_matcher`; the maps are computed
tile by tile where a stage reads them (:mod:`pipeline.depth_tiles`).
``Parameters.matcher = "census_sgm"`` is
semi-global matching on census costs (:mod:`pipeline.sgm`), matched in
whole-width bands where read; OpenCV's StereoSGBM (``"sgbm"``) is the
reference, so a reviewer can tell a matcher's miss from the method's.
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from dataclasses import dataclass
from typing import TYPE_CHECKING

import cv2
import numpy as np

from .calibration import length_in_cm
from .depth_tiles import DepthMaps, LazyMap, read_only
from .errors import InputError
from .lines import frozen_array
from .parameters import Parameters
from .progress import report
from .sad_matcher import SadSolver, sgbm

if TYPE_CHECKING:
    from .dense_map import DenseMap
    from .lines import LineCandidate
    from .preprocessing import PreprocessedPair
    from .sgm import SgmSolver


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
        return read_only(getattr(self.maps, name))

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
                self.maps.world = read_only(world_points(self.disparity, self.Q))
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
    around: np.ndarray | None = None,
) -> DepthEstimate:
    """Disparity of the left view and world points (3.2.4, eq. 49-53) with ``params.matcher``.

    ``preprocessed`` is a :class:`pipeline.preprocessing.PreprocessedPair`
    (its rectified RGB views, ``Q`` and ``unit`` are used). The matcher's
    maps are computed now only in the tiles holding the pixels of ``lines``
    (candidates: their border pairs and centres) and the pixels within 1 px
    of the ``around`` points (``(x, y)``: what a later stage will read), in
    one plan of blocks; elsewhere when first read.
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
        disparity, valid, window, _ = sgbm(left, right, dmax, params.sgbm_block_size)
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
    if isinstance(solver, SadSolver):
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
    tiles = [maps.tiles_around(around)] if around is not None and len(around) else []
    if pixels:
        xy = np.rint(np.concatenate(pixels)).astype(np.int64)
        tiles.append(maps.tiles_of(xy[:, 1], xy[:, 0]))
    if tiles:
        maps.ensure(np.unique(np.concatenate(tiles), axis=0), progress, cancel)
    report(
        progress, 1.0, f"depth: {int(maps.done.sum())} of {maps.done.size} tiles matched", cancel
    )
    dense = dense_map_for(*views, gains, dmax, params)
    return DepthEstimate(maps, Q, dmax, params.matcher, preprocessed.unit, windows, gains, dense)


def matcher_solver(
    matcher: str, left: np.ndarray, right: np.ndarray, dmax: int, params: Parameters
) -> SadSolver | SgmSolver:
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
    return SadSolver(left, right, dmax, windows, params.median_passes, params.subpixel)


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
