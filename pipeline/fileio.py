"""File reading and atomic writing shared by every layer.

Files users create are written atomically: a temporary file in the same
folder, flushed and fsync'ed, then ``os.replace`` over the target, so a
crash or a failed write leaves the previous file intact.
"""

from __future__ import annotations

import contextlib
import json
import os
import re
import shutil
import socket
import sys
import tempfile
import threading
import time
import zlib
from pathlib import Path
from typing import Any, Literal

import cv2
import numpy as np

from .errors import FileFormatError, InputError

_UMASK = os.umask(0)
os.umask(_UMASK)

MAX_IMAGE_PIXELS = 40_000_000
"""Largest image read or made (40 MP, e.g. 7680x4320 or 8000x5000): the pipeline needs ~100 bytes a
pixel."""
MAX_IMAGE_SIDE = 16384


def check_image_size(width: int, height: int, what: str) -> None:
    """Refuse an image size outside 1..MAX_IMAGE_SIDE a side or above MAX_IMAGE_PIXELS, before
    allocating."""
    if width < 1 or height < 1:
        raise InputError(f"{what}: the image size must be positive, got {width}x{height}")
    if width > MAX_IMAGE_SIDE or height > MAX_IMAGE_SIDE or width * height > MAX_IMAGE_PIXELS:
        raise InputError(
            f"{what}: {width}x{height} px is larger than catenary handles (at most "
            f"{MAX_IMAGE_SIDE} px a side and {MAX_IMAGE_PIXELS / 1e6:.0f} MP); "
            "scale it down first"
        )


def image_header_size(data: bytes) -> tuple[int, int] | None:
    """(width, height) from a PNG, JPEG, BMP or TIFF header without decoding; None for other
    formats."""
    if data[:8] == b"\x89PNG\r\n\x1a\n" and len(data) >= 24:
        return int.from_bytes(data[16:20], "big"), int.from_bytes(data[20:24], "big")
    if data[:2] == b"BM" and len(data) >= 26:
        return (
            abs(int.from_bytes(data[18:22], "little", signed=True)),
            abs(int.from_bytes(data[22:26], "little", signed=True)),
        )
    if data[:2] == b"\xff\xd8":
        i = 2
        while i + 9 < len(data):
            if data[i] != 0xFF:
                return None
            marker = data[i + 1]
            if marker in (0xD8, 0x01) or 0xD0 <= marker <= 0xD7 or marker == 0xFF:
                i += 1 if marker == 0xFF else 2
                continue
            if 0xC0 <= marker <= 0xCF and marker not in (
                0xC4,
                0xC8,
                0xCC,
            ):  # a start-of-frame segment
                return int.from_bytes(data[i + 7 : i + 9], "big"), int.from_bytes(
                    data[i + 5 : i + 7], "big"
                )
            i += 2 + int.from_bytes(data[i + 2 : i + 4], "big")
        return None
    if data[:4] in (b"II*\x00", b"MM\x00*") and len(data) >= 8:
        order: Literal["little", "big"] = "little" if data[:2] == b"II" else "big"
        ifd = int.from_bytes(data[4:8], order)
        if ifd + 2 > len(data):
            return None
        size = {}
        for k in range(int.from_bytes(data[ifd : ifd + 2], order)):
            entry = data[ifd + 2 + 12 * k : ifd + 14 + 12 * k]
            if len(entry) < 12:
                break
            tag, kind = int.from_bytes(entry[0:2], order), int.from_bytes(entry[2:4], order)
            if tag in (256, 257):
                size[tag] = int.from_bytes(entry[8:10] if kind == 3 else entry[8:12], order)
        return (size[256], size[257]) if len(size) == 2 else None
    return None


def _writer_tag() -> str:
    """``<pid>-<host hash>``: which process on which machine made a temporary file."""
    host = zlib.crc32(socket.gethostname().encode("utf-8", "replace")) & 0xFFFFFF
    return f"{os.getpid()}-{host:06x}"


def temp_file_for(path: Path, suffix: str = ".tmp", folder: bool = False) -> str:
    """A new ``.<name>.<pid>-<host>.<random><suffix>`` file (or folder) beside ``path``, for an
    atomic write.

    :func:`remove_stale_temps` recognises the name and deletes it once its writer is gone.
    """
    path.parent.mkdir(parents=True, exist_ok=True)
    prefix = f".{path.name}.{_writer_tag()}."
    if folder:
        return tempfile.mkdtemp(prefix=prefix, suffix=suffix, dir=path.parent)
    fd, tmp = tempfile.mkstemp(prefix=prefix, suffix=suffix, dir=path.parent)
    os.close(fd)
    os.chmod(tmp, 0o666 & ~_UMASK)  # mkstemp makes 0600; users expect their umask
    return tmp


def commit_temp(tmp: str | Path, path: str | Path) -> Path:
    """Flush ``tmp`` to disk, rename it over ``path`` and make the rename durable (fsync of the
    folder)."""
    with open(tmp, "rb+") as handle:
        os.fsync(handle.fileno())
    os.replace(tmp, path)
    fsync_folder(Path(path).parent)
    return Path(path)


def atomic_write_bytes(path: str | Path, data: bytes) -> Path:
    """Write ``data`` to ``path`` atomically (temp file, fsync, ``os.replace``, fsync of the
    folder)."""
    path = Path(path)
    tmp = temp_file_for(path)
    try:
        with open(tmp, "wb") as handle:
            handle.write(data)
        commit_temp(tmp, path)
    except BaseException:
        with contextlib.suppress(FileNotFoundError):
            os.unlink(tmp)
        raise
    return path


def fsync_folder(folder: str | Path) -> None:
    """Make a rename in ``folder`` durable (POSIX); a no-op where folders cannot be opened
    (Windows)."""
    if sys.platform == "win32":
        return
    fd = os.open(folder, os.O_RDONLY)
    try:
        os.fsync(fd)
    finally:
        os.close(fd)


STALE_TEMP_SECONDS = 3600.0
"""A temporary file this old is left over from a killed write even when its writer's pid is in use
again (or it was made on another machine sharing the folder)."""


_TEMP_NAME = re.compile(
    r"^\.(?P<target>.+)\.(?P<pid>\d+)-(?P<host>[0-9a-f]{6})\.[^.]+"
    r"\.tmp(\.[A-Za-z0-9]+)?$"
)


_OLD_TEMP_NAME = re.compile(r"^\..+\.[a-z0-9_]{8}\.tmp$")
"""``.<name>.<random>.tmp`` of earlier versions (no writer recorded: removed by age only)."""


def _writer_gone(tmp: Path) -> bool:
    """Whether the process that made ``tmp`` (:func:`temp_file_for`) has ended; unknown counts as
    alive."""
    match = _TEMP_NAME.match(tmp.name)
    if sys.platform == "win32" or match is None or match["host"] != _writer_tag().split("-")[1]:
        return False
    pid = int(match["pid"])
    if pid == os.getpid():
        return False
    try:
        os.kill(pid, 0)
    except ProcessLookupError:
        return True
    except OSError:
        return False
    return False


def remove_stale_temps(
    folder: str | Path, recursive: bool = True, age_s: float = STALE_TEMP_SECONDS
) -> int:
    """Delete the temporary files and folders of writes killed before their rename; returns how
    many.

    One is stale when the process that made it has ended (same machine), or it is older than
    ``age_s``.
    """
    folder = Path(folder)
    if not folder.is_dir():
        return 0
    now, removed = time.time(), 0
    for tmp in sorted(folder.rglob(".*.tmp*") if recursive else folder.glob(".*.tmp*")):
        try:
            if tmp.is_symlink() or not (
                _TEMP_NAME.match(tmp.name) or _OLD_TEMP_NAME.match(tmp.name)
            ):
                continue  # not a name catenary makes: a user's file
            if not _writer_gone(tmp) and now - tmp.stat().st_mtime <= age_s:
                continue
            if tmp.is_dir():
                shutil.rmtree(tmp)
            else:
                tmp.unlink()
            removed += 1
        except OSError:
            pass  # gone already (inside a folder removed before), or not ours to delete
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
                raise InputError(
                    f"{path}: another catenary process has held the lock on this {what} "
                    f"for {timeout_s:.0f} s; try again when it is done"
                )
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
        raise FileFormatError(
            path, f"not valid JSON: {exc.msg}", f"line {exc.lineno} column {exc.colno}"
        ) from None
    except RecursionError:
        raise FileFormatError(
            path, "nested too deeply to be a catenary file (not valid input)"
        ) from None
    except ValueError as exc:  # e.g. a number of more than 4300 digits
        raise FileFormatError(path, f"not valid input ({exc})") from None


_STDERR_LOCK = threading.Lock()


def _decode(data: np.ndarray, flags: int, path: Path) -> np.ndarray | None:
    """``cv2.imdecode``; a JPEG whose decoder warns (corrupt data it decodes anyway) is refused.

    libjpeg only prints its warnings ("Corrupt JPEG data: ...") on the process's
    stderr, so for JPEGs that descriptor is caught while decoding.
    """
    if data[:2].tobytes() != b"\xff\xd8":
        return cv2.imdecode(data, flags)
    with _STDERR_LOCK, tempfile.TemporaryFile() as caught:
        sys.stderr.flush()
        saved = os.dup(2)
        os.dup2(caught.fileno(), 2)
        try:
            image = cv2.imdecode(data, flags)
        finally:
            os.dup2(saved, 2)
            os.close(saved)
        caught.seek(0)
        warnings = [
            line for line in caught.read().decode("utf-8", "replace").splitlines() if line.strip()
        ]
    corrupt = [w for w in warnings if "JPEG" in w or "jpeg" in w]
    if corrupt:
        raise InputError(
            f"{path}: corrupt JPEG data, the decoder says: {corrupt[0].strip()} "
            "(the picture would be partly garbage; re-export or re-copy the file)"
        )
    if warnings:  # someone else's output while we held the descriptor: pass it on
        sys.stderr.write("\n".join(warnings) + "\n")
    return image


def read_image(path: str | Path, mode: str = "rgb") -> np.ndarray:
    """Read an image as ``rgb`` (H, W, 3 uint8), ``grey`` (H, W) or ``unchanged``.

    Raises :class:`InputError` naming the file when it is missing or not a readable image.
    """
    path = Path(path)
    if not path.is_file():
        raise InputError(f"{path}: no such image file")
    flags = {
        "rgb": cv2.IMREAD_COLOR,
        "grey": cv2.IMREAD_GRAYSCALE,
        "unchanged": cv2.IMREAD_UNCHANGED,
    }[mode]
    data = np.fromfile(str(path), dtype=np.uint8)
    size = image_header_size(data[:65536].tobytes())
    if size is not None:
        check_image_size(*size, str(path))
    image = _decode(data, flags, path) if data.size else None
    if image is None:
        raise InputError(f"{path}: not a readable image (corrupt or unsupported format)")
    check_image_size(image.shape[1], image.shape[0], str(path))
    if mode == "rgb":
        image = cv2.cvtColor(image, cv2.COLOR_BGR2RGB)
    return image


def natural_key(name: str) -> list:
    """Sort key that orders numbered names as people count: frame2 before frame10, case ignored."""
    return [int(part) if part.isdigit() else part.lower() for part in re.split(r"(\d+)", name)]
