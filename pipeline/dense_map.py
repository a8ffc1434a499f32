"""The dense disparity map users see and export (3.2.4 addition): ``Parameters.dense_matcher``.

The line stages (3D filtering, merging, growing, outputs) read
``Parameters.matcher``'s disparities along the candidates only
(:class:`pipeline.depth_tiles.DepthMaps`); the whole map is for people: the
disparity overlay and the PFM / 16-bit PNG exports. Its matcher is a
separate choice, by default semi-global matching on AD-census costs
(:mod:`pipeline.sgm`), which meets tuned StereoSGBM on the Middlebury pairs
where the method's variable-window SAD does not (bench ``stereo``), while
the SAD stays what the lines read (it keeps thin wires off the background).
The map is computed when first read, once (thread-safe), and never by a run
that nobody looks at; with ``dense_matcher == matcher`` it is the line
stages' own map, completed.
"""

from __future__ import annotations

import threading
from typing import TYPE_CHECKING

import cv2
import numpy as np

from .parameters import Parameters

if TYPE_CHECKING:
    from .depth import DepthMaps


class DenseMap:
    """The dense map (disparity px, left-right check, window px) of one pair, made by ``matcher``.

    ``maps`` given: the line stages' :class:`pipeline.depth_tiles.DepthMaps` are
    that matcher's, so the dense map is theirs, completed. Otherwise the
    views, the right view's exposure ``gains`` (applied before matching, as
    for the line stages), the largest disparity and ``params`` are kept and
    :meth:`ensure` matches the whole pair. A pickled copy carries what is
    computed and the views, so it computes where it is first read.
    """

    def __init__(
        self,
        matcher: str,
        shape: tuple[int, int],
        maps: DepthMaps | None = None,
        views: tuple[np.ndarray, np.ndarray] | None = None,
        gains: tuple[float, float, float] = (1.0, 1.0, 1.0),
        max_disparity: int = 0,
        params: Parameters | None = None,
    ):
        if maps is None and (views is None or params is None):
            raise ValueError("a dense map needs the line stages' maps or the views and parameters")
        self.matcher, self.shape = matcher, (int(shape[0]), int(shape[1]))
        self._maps, self._views, self._gains = maps, views, tuple(gains)
        self._max_disparity, self._params = int(max_disparity), params
        self._arrays: tuple[np.ndarray, np.ndarray, np.ndarray] | None = None
        self._lock = threading.Lock()

    def __getstate__(self) -> dict:
        state = dict(self.__dict__)
        del state["_lock"]
        return state

    def __setstate__(self, state: dict) -> None:
        self.__dict__.update(state)
        self._lock = threading.Lock()

    @property
    def computed(self) -> bool:
        """Whether the whole map exists already (reading it costs nothing more)."""
        return self._arrays is not None or (self._maps is not None and self._maps.complete)

    def ensure(self, progress=None, cancel=None) -> None:
        """Match the whole pair now (a worker thread's job in the GUI); cached."""
        if self._maps is not None:
            self._maps.ensure_all(progress, cancel)
            return
        with self._lock:
            if self._arrays is None:
                self._arrays = _match(
                    self.matcher,
                    self._views,
                    self._gains,
                    self._max_disparity,
                    self._params,
                    progress,
                    cancel,
                )
                self._views = None  # the map is made: the views are not needed any more

    def _array(self, index: int) -> np.ndarray:
        self.ensure()
        if self._maps is not None:
            values = (self._maps.disparity, self._maps.valid, self._maps.window)[index]
        else:
            assert self._arrays is not None
            values = self._arrays[index]
        values = values.view()
        values.flags.writeable = False
        return values

    @property
    def disparity(self) -> np.ndarray:
        """Disparity of the left view (float32 px; NaN where the matcher gives none)."""
        return self._array(0)

    @property
    def valid(self) -> np.ndarray:
        """Pixels that passed the left-right check (eq. 52)."""
        return self._array(1)

    @property
    def window(self) -> np.ndarray:
        """The window (px) that gave each pixel's disparity (SAD: 3..9; census_sgm: the census
        width)."""
        return self._array(2)


def _match(matcher, views, gains, dmax, params, progress, cancel):
    """The whole map of ``matcher`` on the views (3.2.4; :mod:`pipeline.sgm`; StereoSGBM)."""
    from .depth import matcher_solver
    from .sad_matcher import sgbm

    left, right = views
    if gains != (1.0, 1.0, 1.0):
        right = cv2.multiply(right, gains + (0.0,))
    if matcher == "sgbm":
        disparity, valid, window, _ = sgbm(left, right, dmax, params.sgbm_block_size)
        return disparity, valid, window
    return matcher_solver(matcher, left, right, dmax, params).dense(progress, cancel)


def dense_map_for(
    left: np.ndarray,
    right: np.ndarray,
    gains: tuple[float, float, float],
    max_disparity: int,
    params: Parameters,
) -> DenseMap | None:
    """The pair's dense map with ``params.dense_matcher``, matched from the views (``right``
    before the exposure ``gains``) when first read; None when it is ``params.matcher``'s (the
    line stages' maps, completed: :class:`pipeline.depth.DepthEstimate`)."""
    if params.dense_matcher == params.matcher:
        return None
    return DenseMap(
        params.dense_matcher,
        left.shape[:2],
        views=(left, right),
        gains=gains,
        max_disparity=max_disparity,
        params=params,
    )
