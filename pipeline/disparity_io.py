"""Dense disparity maps (3.2.4) in the formats other stereo tools read: PFM and KITTI's 16-bit PNG.

- PFM (Portable Float Map, the Middlebury 2014 exchange format): float32,
  one channel, written and read by OpenCV (rows stored bottom to top,
  little endian); pixels without a disparity are ``inf``, as in
  Middlebury's ground truth.
- KITTI's disparity PNG: uint16 holding ``round(d * 256)``, 0 = no
  disparity; disparities must lie in (0, 255.996] px.

Both write atomically (:func:`pipeline.fileio.atomic_write_bytes`); reading
returns float32 with NaN where there is no disparity.
"""

from __future__ import annotations

from pathlib import Path

import cv2
import numpy as np

from .errors import FileFormatError, InputError
from .fileio import atomic_write_bytes

KITTI_SCALE = 256.0
KITTI_MAX = 65535 / KITTI_SCALE


def _map(disparity) -> np.ndarray:
    d = np.asarray(disparity, np.float32)
    if d.ndim != 2 or d.size == 0:
        raise InputError(f"a disparity map must be a non-empty 2D array, got shape {d.shape}")
    return d


def write_pfm(path: str | Path, disparity) -> Path:
    """Write a disparity map (px, NaN = none) as PFM; missing pixels become ``inf``."""
    d = _map(disparity)
    ok, buffer = cv2.imencode(".pfm", np.where(np.isfinite(d), d, np.inf).astype(np.float32))
    if not ok:
        raise InputError(f"{path}: could not encode the disparity map as PFM")
    return atomic_write_bytes(path, buffer.tobytes())


def read_pfm(path: str | Path) -> np.ndarray:
    """Read a one-channel PFM disparity map (float32, NaN where the file holds inf or NaN)."""
    raw = _read_bytes(path)
    if raw[:3] not in (b"Pf\n", b"PF\n"):
        raise FileFormatError(path, "not a PFM file (must start with 'Pf' or 'PF')")
    image = cv2.imdecode(np.frombuffer(raw, np.uint8), cv2.IMREAD_UNCHANGED)
    if image is None:
        raise FileFormatError(path, "a PFM header but unreadable data (truncated?)")
    if image.ndim == 3:
        raise FileFormatError(path, "a colour PFM ('PF'): a disparity map has one channel ('Pf')")
    d = image.astype(np.float32)
    d[~np.isfinite(d)] = np.nan
    return d


def write_kitti_png(path: str | Path, disparity) -> Path:
    """Write a disparity map as KITTI's uint16 PNG (``d * 256``, 0 = none); NaN and d <= 0 are
    none."""
    d = _map(disparity)
    has = np.isfinite(d) & (d > 0)
    if has.any() and float(d[has].max()) > KITTI_MAX:
        raise InputError(
            f"{path}: disparity {float(d[has].max()):.2f} px exceeds the KITTI PNG's "
            f"{KITTI_MAX:.2f} px"
        )
    encoded = np.where(has, np.clip(np.rint(d * KITTI_SCALE), 1, 65535), 0).astype(np.uint16)
    ok, buffer = cv2.imencode(".png", encoded)
    if not ok:
        raise InputError(f"{path}: could not encode the disparity map as PNG")
    return atomic_write_bytes(path, buffer.tobytes())


def read_kitti_png(path: str | Path) -> np.ndarray:
    """Read a KITTI disparity PNG (uint16, one channel) as float32 px, NaN where it holds 0."""
    raw = _read_bytes(path)
    image = cv2.imdecode(np.frombuffer(raw, np.uint8), cv2.IMREAD_UNCHANGED)
    if image is None:
        raise FileFormatError(path, "not a readable image")
    if image.dtype != np.uint16 or image.ndim != 2:
        channels = 1 if image.ndim == 2 else image.shape[2]
        raise FileFormatError(
            path,
            f"a KITTI disparity PNG is 16-bit with one channel, this one is "
            f"{image.dtype} with {channels} channel(s)",
        )
    d = image.astype(np.float32) / KITTI_SCALE
    d[image == 0] = np.nan
    return d


def _read_bytes(path: str | Path) -> bytes:
    path = Path(path)
    if not path.is_file():
        raise InputError(f"{path}: no such disparity file")
    return path.read_bytes()
