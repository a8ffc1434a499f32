"""File reading and atomic writing shared by every layer.

Files users create are written atomically: a temporary file in the same
folder, flushed and fsync'ed, then ``os.replace`` over the target, so a
crash or a failed write leaves the previous file intact.
"""

from __future__ import annotations

import contextlib
import json
import os
import sys
import tempfile
import threading
import time
from pathlib import Path
from typing import Any

import cv2
import numpy as np

from .errors import FileFormatError, InputError

_UMASK = os.umask(0)
os.umask(_UMASK)


def atomic_write_bytes(path: str | Path, data: bytes) -> Path:
    """Write ``data`` to ``path`` atomically (temp file, fsync, ``os.replace``)."""
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    fd, tmp = tempfile.mkstemp(prefix=f".{path.name}.{os.getpid()}.", suffix=".tmp", dir=path.parent)
    try:
        os.chmod(tmp, 0o666 & ~_UMASK)  # mkstemp makes 0600; users expect their umask
        with os.fdopen(fd, "wb") as handle:
            handle.write(data)
            handle.flush()
            os.fsync(handle.fileno())
        os.replace(tmp, path)
        fsync_folder(path.parent)
    except BaseException:
        try:
            os.unlink(tmp)
        except FileNotFoundError:
            pass
        raise
    return path


def fsync_folder(folder: str | Path) -> None:
    """Make a rename in ``folder`` durable (POSIX); a no-op where folders cannot be opened (Windows)."""
    if sys.platform == "win32":
        return
    fd = os.open(folder, os.O_RDONLY)
    try:
        os.fsync(fd)
    finally:
        os.close(fd)


STALE_TEMP_SECONDS = 3600.0
"""A temporary file this old is left over from a killed write even when its writer's pid is in use again."""


def _writer_alive(tmp: Path) -> bool:
    """Whether the process that made ``.<name>.<pid>.<random>.tmp`` still runs (POSIX; elsewhere: assume so)."""
    parts = tmp.name[:-len(".tmp")].rsplit(".", 2)
    if sys.platform == "win32" or len(parts) != 3 or not parts[1].isdigit():
        return True
    pid = int(parts[1])
    if pid == os.getpid():
        return True
    try:
        os.kill(pid, 0)
    except ProcessLookupError:
        return False
    except OSError:
        return True
    return True


def remove_stale_temps(folder: str | Path, recursive: bool = True, age_s: float = STALE_TEMP_SECONDS) -> int:
    """Delete the temporary files of writes killed before their rename (their writer is gone); returns how many."""
    folder = Path(folder)
    if not folder.is_dir():
        return 0
    now, removed = time.time(), 0
    for tmp in (folder.rglob(".*.tmp") if recursive else folder.glob(".*.tmp")):
        try:
            if tmp.is_file() and not tmp.is_symlink() and (not _writer_alive(tmp)
                                                           or now - tmp.stat().st_mtime > age_s):
                tmp.unlink()
                removed += 1
        except OSError:
            pass  # gone already, or not ours to delete
    return removed


_HELD = threading.local()


@contextlib.contextmanager
def file_lock(path: str | Path, timeout_s: float = 120.0, what: str = "file"):
    """Hold an exclusive lock on ``path`` (created if missing) across processes and threads.

    ``fcntl.flock`` on POSIX, ``msvcrt.locking`` on Windows: the operating system
    frees the lock when its holder dies, so a killed writer never leaves it held.
    Re-entrant within a thread.
    """
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    key = str(path.resolve())
    held = _HELD.__dict__.setdefault("paths", set())
    if key in held:  # this thread holds it already (a save inside a locked read-modify-write)
        yield path
        return
    fd = os.open(path, os.O_RDWR | os.O_CREAT, 0o666 & ~_UMASK)
    deadline = time.monotonic() + timeout_s
    try:
        while not _try_lock(fd):
            if time.monotonic() > deadline:
                raise InputError(f"{path}: another catenary process has held the lock on this {what} "
                                 f"for {timeout_s:.0f} s; try again when it is done")
            time.sleep(0.01)
        held.add(key)
        try:
            yield path
        finally:
            held.discard(key)
            _unlock(fd)
    finally:
        os.close(fd)


if sys.platform == "win32":
    import msvcrt

    def _try_lock(fd: int) -> bool:
        try:
            os.lseek(fd, 0, os.SEEK_SET)
            msvcrt.locking(fd, msvcrt.LK_NBLCK, 1)
            return True
        except OSError:
            return False

    def _unlock(fd: int) -> None:
        os.lseek(fd, 0, os.SEEK_SET)
        msvcrt.locking(fd, msvcrt.LK_UNLCK, 1)
else:
    import fcntl

    def _try_lock(fd: int) -> bool:
        try:
            fcntl.flock(fd, fcntl.LOCK_EX | fcntl.LOCK_NB)
            return True
        except BlockingIOError:
            return False

    def _unlock(fd: int) -> None:
        fcntl.flock(fd, fcntl.LOCK_UN)


def atomic_write_text(path: str | Path, text: str) -> Path:
    return atomic_write_bytes(path, text.encode("utf-8"))


def atomic_write_json(path: str | Path, obj: Any) -> Path:
    return atomic_write_text(path, json.dumps(obj, indent=2, sort_keys=False) + "\n")


def atomic_write_image(path: str | Path, image: np.ndarray, rgb: bool = True) -> Path:
    """Encode ``image`` by the path's extension and write it atomically.

    Colour images are taken as RGB (the pipeline's convention) unless ``rgb`` is False.
    """
    path = Path(path)
    if image.ndim == 3 and rgb:
        image = cv2.cvtColor(image, cv2.COLOR_RGB2BGR)
    ok, buffer = cv2.imencode(path.suffix or ".png", image)
    if not ok:
        raise InputError(f"cannot encode image for {path}")
    return atomic_write_bytes(path, buffer.tobytes())


def read_json(path: str | Path, kind: str) -> Any:
    """Read a JSON file; a missing or malformed file raises an error naming it."""
    path = Path(path)
    if not path.is_file():
        raise InputError(f"{path}: no such {kind} file")
    try:
        return json.loads(path.read_text(encoding="utf-8"))
    except UnicodeDecodeError as exc:
        raise FileFormatError(path, f"not a text file ({exc.reason})") from None
    except json.JSONDecodeError as exc:
        raise FileFormatError(path, f"not valid JSON: {exc.msg}", f"line {exc.lineno} column {exc.colno}") from None


def read_image(path: str | Path, mode: str = "rgb") -> np.ndarray:
    """Read an image as ``rgb`` (H, W, 3 uint8), ``grey`` (H, W) or ``unchanged``.

    Raises :class:`InputError` naming the file when it is missing or not a readable image.
    """
    path = Path(path)
    if not path.is_file():
        raise InputError(f"{path}: no such image file")
    flags = {"rgb": cv2.IMREAD_COLOR, "grey": cv2.IMREAD_GRAYSCALE, "unchanged": cv2.IMREAD_UNCHANGED}[mode]
    data = np.fromfile(str(path), dtype=np.uint8)
    image = cv2.imdecode(data, flags) if data.size else None
    if image is None:
        raise InputError(f"{path}: not a readable image (corrupt or unsupported format)")
    if mode == "rgb":
        image = cv2.cvtColor(image, cv2.COLOR_BGR2RGB)
    return image
