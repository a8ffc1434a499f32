"""Footage: the two raw streams of a rig, indexed for frame-exact random access (3.1, FIGURE 62).

Opening a stream indexes it once (:mod:`annotations.footage_index`: timestamps, fingerprints,
motion energy, image shifts, row profiles), or reuses the cached index.

Random access then decodes sequentially when moving forwards, keeps a small
LRU cache of decoded frames, and seeks otherwise; every decoded frame is
checked against its fingerprint, and a seek that lands elsewhere is
corrected by decoding forward from an earlier point (ultimately from the
start, which reproduces the indexing pass exactly). Image-sequence folders
(one image per frame, natural sort order) are streams too.

Frames are RGB ``uint8`` ``(H, W, 3)``, returned read-only (they are shared
with the cache).
"""

from __future__ import annotations

import contextlib
import threading
from collections import OrderedDict
from dataclasses import dataclass
from pathlib import Path

import cv2
import numpy as np

from pipeline.errors import InputError
from pipeline.fileio import read_image
from pipeline.progress import CancelToken, ProgressCallback, report

from .footage_index import (
    StreamIndex,
    ViewRectification,
    fingerprint,
    index_cache_path,
    index_stream,
    load_index,
    open_capture,
    save_index,
)

DEFAULT_CACHE_BYTES = 256 * 1024 * 1024

# -- random access ---------------------------------------------------------------------------------


@dataclass
class AccessStats:
    """How frames were obtained (for tests and the benchmark)."""

    cache_hits: int = 0
    decoded: int = 0
    seeks: int = 0
    corrected_seeks: int = 0
    restarts: int = 0


class FootageStream:
    """Frame-exact random access to one indexed stream (thread-safe).

    ``frame(i)`` returns the same pixels as the ``i``-th frame of the indexing
    pass, whatever was read before; ``prefetch`` fills the cache around a
    position (the GUI calls it from a worker so that stepping back is a cache hit).
    """

    def __init__(
        self, index: StreamIndex, cache_bytes: int = DEFAULT_CACHE_BYTES, backward_chunk: int = 12
    ) -> None:
        self.index = index
        self.cache_bytes = int(cache_bytes)
        self.backward_chunk = int(backward_chunk)
        self.stats = AccessStats()
        self._cache: OrderedDict[int, np.ndarray] = OrderedDict()
        self._cached_bytes = 0
        self._lock = threading.RLock()
        self._capture: cv2.VideoCapture | None = None
        self._next = 0  # index of the frame the capture's next read returns

    # public -----------------------------------------------------------------------------------
    @property
    def frame_count(self) -> int:
        return self.index.frame_count

    @property
    def path(self) -> Path:
        return self.index.path

    def frame(self, i: int) -> np.ndarray:
        """Frame ``i`` as read-only RGB ``uint8``."""
        i = int(i)
        if not 0 <= i < self.index.frame_count:
            raise InputError(
                f"{self.index.name}: frame {i} is outside 0..{self.index.frame_count - 1}"
            )
        with self._lock:
            cached = self._cache.get(i)
            if cached is not None:
                self._cache.move_to_end(i)
                self.stats.cache_hits += 1
                return cached
            if self.index.kind == "images":
                return self._remember(i, read_image(self.index.files[i]))
            return self._decode_video(i)

    def prefetch(
        self, centre: int, before: int, after: int = 0, cancel: CancelToken | None = None
    ) -> None:
        """Decode frames ``centre - before .. centre + after`` into the cache.

        The frames ahead come first (the decoder is usually just there), then those behind
        in increasing order (one seek, then forward).
        """
        centre = int(centre)
        lo = max(0, centre - int(before))
        hi = min(self.index.frame_count - 1, centre + int(after))
        for k in list(range(centre + 1, hi + 1)) + list(range(lo, min(centre, hi) + 1)):
            if cancel is not None and cancel.cancelled:
                return
            with self._lock:
                if k not in self._cache:
                    self.frame(k)

    def is_cached(self, i: int) -> bool:
        with self._lock:
            return int(i) in self._cache

    def close(self) -> None:
        with self._lock:
            if self._capture is not None:
                self._capture.release()
                self._capture = None
            self._cache.clear()
            self._cached_bytes = 0

    def __enter__(self) -> FootageStream:
        return self

    def __exit__(self, *exc) -> None:
        self.close()

    # internals --------------------------------------------------------------------------------
    def _remember(self, i: int, rgb: np.ndarray) -> np.ndarray:
        rgb = np.ascontiguousarray(rgb)
        rgb.setflags(write=False)
        if i in self._cache:
            return self._cache[i]
        self._cache[i] = rgb
        self._cached_bytes += rgb.nbytes
        while self._cached_bytes > self.cache_bytes and len(self._cache) > 2:
            _, old = self._cache.popitem(last=False)
            self._cached_bytes -= old.nbytes
        return rgb

    def _ensure_capture(self) -> cv2.VideoCapture:
        if self._capture is None:
            self._capture = open_capture(self.index.path)
            self._next = 0
        return self._capture

    def _read_next(self) -> np.ndarray | None:
        """Decode the frame at ``self._next``; None when the decoder does not deliver it."""
        ok, frame = self._ensure_capture().read()
        if not ok or frame is None:
            return None
        self.stats.decoded += 1
        return cv2.cvtColor(frame, cv2.COLOR_BGR2RGB)

    def _forward_to(self, target: int) -> np.ndarray | None:
        """Decode from ``self._next`` to ``target``, checking fingerprints; None on a mismatch.

        Frames far before the target are only grabbed (decoded, not converted): the
        target's own fingerprint then checks that the position was right.
        """
        prints = self.index.fingerprints
        while self._next <= target:
            k = self._next
            if target - k > self.backward_chunk:
                if not self._ensure_capture().grab():
                    self._next = -1
                    return None
                self.stats.decoded += 1
                self._next = k + 1
                continue
            rgb = self._read_next()
            if rgb is None or fingerprint(rgb) != int(prints[k]):
                self._next = -1  # position unknown
                return None
            self._next = k + 1
            if k == target:
                return self._remember(k, rgb)
            if target - k <= self.backward_chunk:
                self._remember(
                    k, rgb
                )  # frames just before the target: stepping back hits the cache
        return None

    def _seek(self, start: int) -> bool:
        """Position the capture so the next read is frame ``start``; verified by fingerprint."""
        capture = self._ensure_capture()
        self.stats.seeks += 1
        if start == 0:
            return self._restart()
        capture.set(cv2.CAP_PROP_POS_FRAMES, float(start))
        rgb = self._read_next()
        if rgb is None:
            return False
        got = fingerprint(rgb)
        prints = self.index.fingerprints
        if got == int(prints[start]):
            self._remember(start, rgb)
            self._next = start + 1
            return True
        # landed elsewhere: find where, near the target
        lo, hi = max(0, start - 512), min(self.index.frame_count, start + 512)
        hits = np.flatnonzero(prints[lo:hi] == np.uint64(got)) + lo
        before = hits[hits <= start]
        if before.size:
            self.stats.corrected_seeks += 1
            self._next = int(before[-1]) + 1
            return True
        self._next = -1
        return False

    def _restart(self) -> bool:
        self.stats.restarts += 1
        if self._capture is not None:
            self._capture.release()
            self._capture = None
        self._ensure_capture()
        return True

    def _decode_video(self, i: int) -> np.ndarray:
        # sequential when the target is a little ahead
        if 0 <= self._next <= i <= self._next + 48:
            got = self._forward_to(i)
            if got is not None:
                return got
        # seek to a bit before the target (stepping back then hits the cache), verify, and
        # fall back further until decoding from the start, which reproduces the indexing pass
        back = self.backward_chunk if (self._next < 0 or i < self._next) else 0
        while True:
            start = max(0, i - back)
            if self._seek(start):
                got = self._cache.get(i) if self._next > i else self._forward_to(i)
                if got is not None:
                    return got
            if start == 0:
                break
            back = max(16, back * 4)
        raise InputError(
            f"{self.index.name}: frame {i} does not decode to the same pixels as when the "
            "file was indexed (the file changed, or the decoder is not deterministic)"
        )


def index_view_task(
    path: str, cache_dir: str, calibration_path: str, view: str, cancel=None
) -> StreamIndex:
    """Worker task: the index of one stream of the rig (``view`` "left" or "right"), saved to and
    reused from ``cache_dir`` like :func:`open_stream`'s; the two streams index in parallel."""
    from pipeline.calibration_io import load_calibration

    from .executor import task_cancel

    rectification = ViewRectification(load_calibration(calibration_path), view)
    with task_cancel(cancel) as token:
        return open_stream(
            path, None, token, index_cache_dir=cache_dir, rectification=rectification
        ).index


def open_stream(
    path: str | Path,
    progress: ProgressCallback | None = None,
    cancel: CancelToken | None = None,
    allow_truncated: bool = False,
    index_cache_dir: str | Path | None = None,
    cache_bytes: int = DEFAULT_CACHE_BYTES,
    rectification: ViewRectification | None = None,
) -> FootageStream:
    """Index ``path`` (video file or image folder) and open it for random access.

    With ``index_cache_dir`` a video's index is saved there and reused while
    the file's size, modification time and the profiles' rectification are unchanged.
    ``rectification`` (this stream's view of the rig's calibration) rectifies the row profiles.
    """
    path = Path(path)
    index = None
    cache_file = None
    if index_cache_dir is not None and path.is_file():
        cache_file = index_cache_path(index_cache_dir, path)
        index = load_index(cache_file, path, rectification)
        if index is not None and index.truncated and not allow_truncated:
            index = None  # re-index to raise the truncation error
    if index is None:
        if cache_file is not None and cache_file.is_file():
            report(
                progress,
                0.0,
                f"{path.name}: the cached index is out of date (an older index version, another "
                "calibration, or the file changed): indexing again",
                cancel,
            )
        index = index_stream(path, progress, cancel, allow_truncated, rectification)
        if cache_file is not None and index.kind == "video":
            with contextlib.suppress(OSError):  # a read-only project folder only loses the cache
                save_index(index, cache_file)
    else:
        report(progress, 1.0, f"{path.name}: index loaded", cancel)
    return FootageStream(index, cache_bytes=cache_bytes)
