"""Footage indexing: one sequential pass over a stream measures every frame (3.1, FIGURE 62).

The dissertation's authors synced their cameras by stepping each recording
forwards and backwards frame by frame. That needs every frame by its index,
and the same pixels whichever way one arrives at it. Container seeking alone
does not guarantee this (seeks land on keyframes, some containers report
wrong positions), so opening a stream makes one sequential indexing pass
that records, for every frame:

- its timestamp where the container has one (``CAP_PROP_POS_MSEC``),
- a fingerprint of its decoded pixels (every eighth pixel, hashed),
- its motion energy: the mean absolute grey-level difference to the frames
  1..``MOTION_LAGS`` before it, on a small blurred thumbnail;
- its image shifts: the translation of the left and of the right half of the
  image from the frame before it (phase correlation on a ``SHIFT_WIDTH`` px grey
  thumbnail, in full-frame pixels; their mean is the pan and tilt, their
  difference shows the roll), each with its phase correlation's peak response
  (near 1 for a textured view, near 0 where the half has no texture to lock on:
  its shift is then noise, not the rig's motion). The
  rig's shake and motion move both views alike, so the two streams' shifts are
  the same time signal whatever the disparity and exposure (what the sync
  alignment of :mod:`annotations.sync_alignment` compares);
- its row profile: on the ``SHIFT_WIDTH`` thumbnail, rectified with the rig's
  calibration when one is given (:class:`ViewRectification`) and cropped to the
  common ROI, the mean grey level of each row in ``PROFILE_STRIPS`` vertical
  strips, resampled to ``PROFILE_ROWS + 1`` rows, differenced down the rows and
  normalised per strip. Rectified views of the same moment have the same rows
  (disparity only moves content along a row, within a strip), whatever the
  exposure; the rig's tilt and roll between two moments change them. This is
  how the alignment compares the images themselves.

Random access to the indexed frames is :mod:`annotations.footage`'s.
"""

from __future__ import annotations

import hashlib
import io
import math
from dataclasses import dataclass, field
from pathlib import Path

import cv2
import numpy as np

from pipeline.calibration import StereoCalibration
from pipeline.errors import FileFormatError, InputError
from pipeline.fileio import atomic_write_bytes, natural_key, read_image
from pipeline.progress import CancelToken, ProgressCallback, report

MOTION_LAGS = 6
"""Lags (in frames) of the motion energy kept per frame; a drop of up to MOTION_LAGS - 1 frames can
be sized."""

THUMBNAIL_WIDTH = 160
SHIFT_WIDTH = 480
IMAGE_EXTENSIONS = (".png", ".jpg", ".jpeg", ".tif", ".tiff", ".bmp", ".webp", ".pgm", ".ppm")
PROFILE_STRIPS = 6
PROFILE_ROWS = 64
INDEX_FORMAT = "catenary.footage-index"
INDEX_VERSION = 6  # 6: the phase correlations' peak responses


class TruncatedVideoError(InputError):
    """The video decodes to fewer frames than its container declares (reopen with
    ``allow_truncated``)."""


def fingerprint(frame: np.ndarray) -> int:
    """64-bit hash of every eighth pixel of a decoded frame (rows and columns): which frame it
    is."""
    sample = np.ascontiguousarray(frame[::8, ::8])
    return int.from_bytes(hashlib.blake2b(sample.tobytes(), digest_size=8).digest(), "little")


def _shrunk(grey: np.ndarray, width: int) -> np.ndarray:
    """A grey frame resized (area averaging) to ``width`` columns at most, as float32."""
    h, w = grey.shape
    tw = min(width, w)
    small = cv2.resize(grey, (tw, max(1, int(round(h * tw / w)))), interpolation=cv2.INTER_AREA)
    return small.astype(np.float32)


class ViewRectification:
    """Undistort-rectify maps of one view at thumbnail scale, and the common ROI there (3.2.1.3-4).

    Built per thumbnail size; ``digest`` names the calibration and view (index cache key).
    """

    def __init__(self, calibration: StereoCalibration, view: str):
        if view not in ("left", "right"):
            raise InputError(f"view {view!r}: must be 'left' or 'right'")
        self.calibration, self.view = calibration, view
        c = calibration
        parts = [c.K1, c.D1, c.R1, c.P1] if view == "left" else [c.K2, c.D2, c.R2, c.P2]
        self._camera = [np.asarray(m, dtype=np.float64) for m in parts]
        blob = np.concatenate([m.ravel() for m in self._camera] + [np.asarray(c.common_roi, float)])
        self.digest = view + ":" + hashlib.blake2b(blob.tobytes(), digest_size=8).hexdigest()
        self._maps: dict[tuple[int, int], tuple[np.ndarray, np.ndarray, tuple[int, ...]]] = {}

    def usable(self, frame_size: tuple[int, int]) -> bool:
        """The calibration is for frames of this size."""
        return tuple(frame_size) == tuple(self.calibration.image_size)

    def apply(self, grey: np.ndarray) -> np.ndarray:
        """The rectified, ROI-cropped view of a thumbnail of a raw frame."""
        h, w = grey.shape
        if (w, h) not in self._maps:
            s = w / self.calibration.image_size[0]
            K, D, R, P = (m.copy() for m in self._camera)
            K[:2] *= s
            P[:2] *= s
            mx, my = cv2.initUndistortRectifyMap(K, D, R, P, (w, h), cv2.CV_32FC1)
            x, y, rw, rh = (round(v * s) for v in self.calibration.common_roi)
            x, y = min(max(x, 0), w - 2), min(max(y, 0), h - 2)
            roi = (x, y, max(2, min(rw, w - x)), max(PROFILE_ROWS // 4, min(rh, h - y)))
            self._maps[(w, h)] = (mx, my, roi)
        mx, my, (x, y, rw, rh) = self._maps[(w, h)]
        rectified = cv2.remap(grey, mx, my, cv2.INTER_LINEAR, borderMode=cv2.BORDER_REPLICATE)
        return rectified[y : y + rh, x : x + rw]


def row_profile(grey: np.ndarray) -> np.ndarray:
    """``(PROFILE_STRIPS * PROFILE_ROWS,)`` float32: differenced row means per strip, unit norm."""
    grey = np.asarray(grey, dtype=np.float32)
    small = cv2.resize(grey, (PROFILE_STRIPS, PROFILE_ROWS + 1), interpolation=cv2.INTER_AREA)
    prof = np.diff(small, axis=0).T  # strips x rows
    prof = prof - prof.mean(axis=1, keepdims=True)
    norm = np.linalg.norm(prof, axis=1, keepdims=True)
    prof = np.where(norm > 1e-6, prof / np.maximum(norm, 1e-6), 0.0) / math.sqrt(PROFILE_STRIPS)
    return prof.ravel().astype(np.float32)


@dataclass(frozen=True)
class StreamIndex:
    """What the indexing pass measured of one stream.

    ``motion[k, m - 1]`` is the motion energy between frame ``k`` and frame
    ``k - m`` (mean absolute grey difference on the thumbnail, grey levels),
    NaN where ``k < m``. ``timestamps`` are seconds from the container, or
    None when it has none (image sequences); ``timestamps_synthetic`` says they
    are only index / fps (a constant-rate container: drops cannot show in them).
    ``declared_frame_count`` is what the container claims; fewer decodable frames means the file is
    truncated. ``profiles`` are the row profiles (module doc), rectified as ``rectification`` names
    (empty: raw frames).
    """

    path: Path
    kind: str  # "video" or "images"
    frame_count: int
    frame_size: tuple[int, int]  # (width, height)
    fps: float  # nominal frame rate from the container; NaN if unknown
    timestamps: np.ndarray | None
    fingerprints: np.ndarray  # (N,) uint64
    motion: np.ndarray  # (N, MOTION_LAGS) float32
    shifts: (
        np.ndarray
    )  # (N, 4) float32: (dx, dy) of the left and the right half from the frame before,
    # full-frame pixels; NaN for frame 0
    responses: np.ndarray  # (N, 2) float32: peak response of each half's phase correlation; NaN
    # for frame 0
    declared_frame_count: int | None = None
    truncated: bool = False
    files: tuple[Path, ...] = ()
    file_size: int = 0
    file_mtime_ns: int = 0
    timestamps_synthetic: bool = False  # the container's timestamps are index / fps (constant rate)
    profiles: np.ndarray = field(
        default_factory=lambda: np.zeros((0, PROFILE_STRIPS * PROFILE_ROWS), np.float16)
    )
    rectification: str = ""  # ViewRectification.digest of the profiles; "" = raw frames

    @property
    def motion_energy(self) -> np.ndarray:
        """Frame-to-frame motion energy (lag 1); element 0 is NaN."""
        return self.motion[:, 0]

    @property
    def name(self) -> str:
        return self.path.name

    def time_of(self, frame: int) -> float | None:
        """Timestamp of ``frame`` in seconds: the container's, else index / fps, else None."""
        if self.timestamps is not None:
            return float(self.timestamps[frame])
        if math.isfinite(self.fps) and self.fps > 0:
            return frame / self.fps
        return None


class _MotionAccumulator:
    """Motion energy at lags 1..MOTION_LAGS while frames stream past."""

    def __init__(self, rectification: ViewRectification | None = None) -> None:
        self.rectification = rectification
        self.profiles: list[np.ndarray] = []
        self.recent: list[np.ndarray] = []
        self.rows: list[np.ndarray] = []
        self.shifts: list[tuple[float, ...]] = []
        self.responses: list[tuple[float, float]] = []
        self._previous: np.ndarray | None = None
        self._window: np.ndarray | None = None

    def add(self, rgb: np.ndarray) -> None:
        full_grey = cv2.cvtColor(rgb, cv2.COLOR_RGB2GRAY)
        grey = _shrunk(full_grey, SHIFT_WIDTH)
        half = grey.shape[1] // 2
        if self._previous is None or self._previous.shape != grey.shape:
            self.shifts.append((math.nan,) * 4)
            self.responses.append((math.nan, math.nan))
            self._window = cv2.createHanningWindow((half, grey.shape[0]), cv2.CV_32F)
        else:
            scale = rgb.shape[1] / grey.shape[1]
            shift, response = [], []
            for part in (slice(0, half), slice(grey.shape[1] - half, grey.shape[1])):
                (dx, dy), peak = cv2.phaseCorrelate(
                    self._previous[:, part], grey[:, part], self._window
                )
                shift += [dx * scale, dy * scale]
                response.append(peak)
            self.shifts.append(tuple(shift))
            self.responses.append((response[0], response[1]))
        self._previous = grey
        size = (rgb.shape[1], rgb.shape[0])
        if self.rectification is not None and not self.rectification.usable(size):
            self.rectification = None  # the calibration is for another frame size: raw profiles
        self.profiles.append(
            row_profile(grey if self.rectification is None else self.rectification.apply(grey))
        )
        thumb = cv2.GaussianBlur(_shrunk(full_grey, THUMBNAIL_WIDTH), (3, 3), 0)
        row = np.full(MOTION_LAGS, np.nan, dtype=np.float32)
        for m, previous in enumerate(reversed(self.recent), start=1):
            if previous.shape == thumb.shape:
                row[m - 1] = float(cv2.absdiff(thumb, previous).mean())
        self.rows.append(row)
        self.recent.append(thumb)
        if len(self.recent) > MOTION_LAGS:
            self.recent.pop(0)

    def stream_index(self, count: int, **fields) -> StreamIndex:
        """The :class:`StreamIndex` of the first ``count`` frames added, with the other
        ``fields`` (path, kind, timestamps, ...) as given."""
        width = PROFILE_STRIPS * PROFILE_ROWS
        motion = np.vstack(self.rows) if self.rows else np.zeros((0, MOTION_LAGS))
        return StreamIndex(
            frame_count=count,
            motion=motion.astype(np.float32)[:count],
            shifts=np.asarray(self.shifts, dtype=np.float32).reshape(-1, 4)[:count],
            responses=np.asarray(self.responses, dtype=np.float32).reshape(-1, 2)[:count],
            profiles=np.asarray(self.profiles, dtype=np.float16).reshape(-1, width)[:count],
            rectification=self.rectification.digest if self.rectification is not None else "",
            **fields,
        )


def open_capture(path: Path) -> cv2.VideoCapture:
    capture = cv2.VideoCapture(str(path), cv2.CAP_FFMPEG)
    if not capture.isOpened():
        capture.release()
        capture = cv2.VideoCapture(str(path))
    if not capture.isOpened():
        raise InputError(
            f"{path}: cannot be opened as a video (not a video file, damaged, "
            "or a codec this OpenCV build cannot decode)"
        )
    return capture


def _usable_timestamps(stamps: np.ndarray) -> np.ndarray | None:
    """The container's timestamps in seconds, or None when they carry no timing (all zero, not
    increasing)."""
    if stamps.size < 2 or not np.all(np.isfinite(stamps)):
        return None
    if np.all(stamps == stamps[0]) or np.any(np.diff(stamps) <= 0):
        return None
    return stamps


def synthetic_timestamps(stamps: np.ndarray | None, fps: float) -> bool:
    """True when the timestamps are index / fps (to 0.1 ms): a constant-rate container's, not
    measured."""
    if stamps is None or not (math.isfinite(fps) and fps > 0):
        return False
    return bool(np.all(np.abs(stamps - stamps[0] - np.arange(stamps.size) / fps) < 1e-4))


def index_video(
    path: str | Path,
    progress: ProgressCallback | None = None,
    cancel: CancelToken | None = None,
    allow_truncated: bool = False,
    rectification: ViewRectification | None = None,
) -> StreamIndex:
    """Decode a video once, sequentially, and measure every frame (see the module doc).

    Raises :class:`InputError` if the file is missing, cannot be opened,
    holds no decodable frame, or is truncated (decodes to fewer frames than
    the container declares) unless ``allow_truncated``; then the frames that
    decode are kept, less the last one, which may be incomplete.
    """
    path = Path(path)
    if not path.is_file():
        raise InputError(f"{path}: no such video file")
    stat = path.stat()
    if stat.st_size == 0:
        raise InputError(f"{path}: the file is empty")
    capture = open_capture(path)
    try:
        declared = int(capture.get(cv2.CAP_PROP_FRAME_COUNT) or 0)
        fps = float(capture.get(cv2.CAP_PROP_FPS) or float("nan"))
        if not (math.isfinite(fps) and 0 < fps < 10000):
            fps = float("nan")
        motion = _MotionAccumulator(rectification)
        prints: list[int] = []
        stamps: list[float] = []
        size: tuple[int, int] | None = None
        expected = max(declared, 1)
        while True:
            ok, frame = capture.read()
            if not ok or frame is None:
                break
            rgb = cv2.cvtColor(frame, cv2.COLOR_BGR2RGB)
            this_size = (rgb.shape[1], rgb.shape[0])
            if size is None:
                size = this_size
            elif this_size != size:
                raise FileFormatError(
                    path,
                    f"frame size changes from {size[0]}x{size[1]} to {this_size[0]}x{this_size[1]}",
                    f"frame {len(prints)}",
                )
            stamps.append(float(capture.get(cv2.CAP_PROP_POS_MSEC)) / 1000.0)
            prints.append(fingerprint(rgb))
            motion.add(rgb)
            n = len(prints)
            if n % 10 == 0:
                report(
                    progress, min(n / expected, 0.99), f"indexing {path.name}: frame {n}", cancel
                )
    finally:
        capture.release()
    count = len(prints)
    if count == 0:
        raise InputError(f"{path}: no frame could be decoded (damaged file or unsupported codec)")
    assert size is not None  # set by the first decoded frame
    missing = declared - count
    truncated = missing > max(2, int(0.002 * declared))
    if truncated:
        if not allow_truncated:
            raise TruncatedVideoError(
                f"{path}: truncated or damaged: the container declares {declared} "
                f"frames but only {count} decode (the file is cut short?)"
            )
        count = max(1, count - 1)
    report(progress, 1.0, f"indexed {path.name}: {count} frames", cancel)
    timestamps = _usable_timestamps(np.asarray(stamps[:count], dtype=np.float64))
    return motion.stream_index(
        count,
        path=path,
        kind="video",
        frame_size=size,
        fps=fps,
        timestamps=timestamps,
        fingerprints=np.asarray(prints[:count], dtype=np.uint64),
        declared_frame_count=declared or None,
        truncated=truncated,
        file_size=stat.st_size,
        file_mtime_ns=stat.st_mtime_ns,
        timestamps_synthetic=synthetic_timestamps(timestamps, fps),
    )


def image_sequence_files(folder: str | Path) -> tuple[Path, ...]:
    """The images of a folder in natural order (frame2 before frame10)."""
    folder = Path(folder)
    files = [
        p
        for p in folder.iterdir()
        if p.is_file() and p.suffix.lower() in IMAGE_EXTENSIONS and not p.name.startswith(".")
    ]
    return tuple(sorted(files, key=lambda path: natural_key(path.name)))


def index_images(
    folder: str | Path,
    progress: ProgressCallback | None = None,
    cancel: CancelToken | None = None,
    rectification: ViewRectification | None = None,
) -> StreamIndex:
    """Index a folder of images as a stream (one image per frame, natural order, no timestamps)."""
    folder = Path(folder)
    if not folder.is_dir():
        raise InputError(f"{folder}: no such folder")
    files = image_sequence_files(folder)
    if not files:
        raise InputError(f"{folder}: no images ({', '.join(IMAGE_EXTENSIONS)}) in the folder")
    motion = _MotionAccumulator(rectification)
    prints: list[int] = []
    size: tuple[int, int] | None = None
    for k, file in enumerate(files):
        rgb = read_image(file)
        this_size = (rgb.shape[1], rgb.shape[0])
        if size is None:
            size = this_size
        elif this_size != size:
            raise FileFormatError(
                file,
                f"is {this_size[0]}x{this_size[1]} but the sequence's first image "
                f"is {size[0]}x{size[1]}",
            )
        prints.append(fingerprint(rgb))
        motion.add(rgb)
        if k % 5 == 0:
            report(
                progress,
                k / len(files),
                f"indexing {folder.name}: image {k + 1}/{len(files)}",
                cancel,
            )
    report(progress, 1.0, f"indexed {folder.name}: {len(files)} images", cancel)
    assert size is not None  # set by the first of the (non-empty) files
    return motion.stream_index(
        len(files),
        path=folder,
        kind="images",
        frame_size=size,
        fps=float("nan"),
        timestamps=None,
        fingerprints=np.asarray(prints, dtype=np.uint64),
        declared_frame_count=len(files),
        files=files,
    )


def index_stream(
    path: str | Path,
    progress: ProgressCallback | None = None,
    cancel: CancelToken | None = None,
    allow_truncated: bool = False,
    rectification: ViewRectification | None = None,
) -> StreamIndex:
    """Index a video file or an image-sequence folder (profiles rectified by ``rectification``)."""
    path = Path(path)
    if path.is_dir():
        return index_images(path, progress, cancel, rectification)
    return index_video(path, progress, cancel, allow_truncated, rectification)


# -- index cache -----------------------------------------------------------------------------------


def index_cache_path(cache_dir: str | Path, source: str | Path) -> Path:
    """Where the index of ``source`` is cached in ``cache_dir`` (name + hash of the absolute
    path)."""
    source = Path(source).resolve()
    digest = hashlib.blake2b(str(source).encode("utf-8"), digest_size=6).hexdigest()
    return Path(cache_dir) / f"{source.name}.{digest}.index.npz"


def save_index(index: StreamIndex, path: str | Path) -> Path:
    """Write an index to a ``.npz`` file atomically (for video streams; reopening skips the
    pass)."""
    buffer = io.BytesIO()
    header = _header(index.rectification)
    np.savez(
        buffer,
        header=np.array(repr(header)),
        path=np.array(str(index.path.resolve())),
        kind=np.array(index.kind),
        frame_size=np.array(index.frame_size),
        fps=np.array(index.fps),
        timestamps=index.timestamps if index.timestamps is not None else np.zeros(0),
        has_timestamps=np.array(index.timestamps is not None),
        fingerprints=index.fingerprints,
        motion=index.motion,
        shifts=index.shifts,
        responses=index.responses,
        profiles=index.profiles,
        timestamps_synthetic=np.array(index.timestamps_synthetic),
        declared=np.array(index.declared_frame_count or 0),
        truncated=np.array(index.truncated),
        file_size=np.array(index.file_size),
        file_mtime_ns=np.array(index.file_mtime_ns),
    )
    return atomic_write_bytes(path, buffer.getvalue())


def _header(rectification: str) -> dict:
    return {
        "format": INDEX_FORMAT,
        "version": INDEX_VERSION,
        "motion_lags": MOTION_LAGS,
        "thumbnail_width": THUMBNAIL_WIDTH,
        "shift_width": SHIFT_WIDTH,
        "profile": [PROFILE_STRIPS, PROFILE_ROWS],
        "rectification": rectification,
    }


def load_index(
    path: str | Path, source: str | Path, rectification: ViewRectification | None = None
) -> StreamIndex | None:
    """The cached index of video ``source`` (profiles by ``rectification``), or None when absent,
    stale or unreadable."""
    path, source = Path(path), Path(source)
    try:
        with np.load(path, allow_pickle=False) as data:
            header = str(data["header"])
            digest = rectification.digest if rectification is not None else ""
            expected = _header(digest)
            raw = _header("")
            stat = source.stat()
            frame_size = (int(data["frame_size"][0]), int(data["frame_size"][1]))
            # raw profiles stand when the calibration is for another frame size (indexing
            # ignores it then)
            raw_stands = rectification is None or not rectification.usable(frame_size)
            if (
                not (header == repr(expected) or (header == repr(raw) and raw_stands))
                or str(data["path"]) != str(source.resolve())
                or int(data["file_size"]) != stat.st_size
                or int(data["file_mtime_ns"]) != stat.st_mtime_ns
            ):
                return None
            declared = int(data["declared"])
            return StreamIndex(
                path=source,
                kind=str(data["kind"]),
                frame_count=int(data["fingerprints"].size),
                frame_size=frame_size,
                fps=float(data["fps"]),
                timestamps=np.array(data["timestamps"]) if bool(data["has_timestamps"]) else None,
                fingerprints=np.array(data["fingerprints"], dtype=np.uint64),
                motion=np.array(data["motion"], dtype=np.float32),
                shifts=np.array(data["shifts"], dtype=np.float32).reshape(-1, 4),
                responses=np.array(data["responses"], dtype=np.float32).reshape(-1, 2),
                declared_frame_count=declared or None,
                truncated=bool(data["truncated"]),
                file_size=stat.st_size,
                file_mtime_ns=stat.st_mtime_ns,
                timestamps_synthetic=bool(data["timestamps_synthetic"]),
                profiles=np.array(data["profiles"], dtype=np.float16),
                rectification=digest if header == repr(expected) else "",
            )
    except (OSError, KeyError, ValueError):
        return None
