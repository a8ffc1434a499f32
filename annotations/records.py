"""Strict reading and atomic saving of the versioned files in ``annotations/``.

Every file is a JSON object ``{"format": ..., "version": ..., ...}``. Readers
check each field they use and raise :class:`FileFormatError` naming the
file, the field (``lines[2].strokes[0].width``) and the problem; fields they
do not know are returned separately so that saving writes them back.
"""

from __future__ import annotations

import math
from collections.abc import Callable
from pathlib import Path
from typing import Any

from pipeline.errors import FileFormatError, InputError
from pipeline.fileio import read_json


class StrictReader:
    """Field access on one parsed file; every failure names the file and the field."""

    check_paths = True
    """Whether paths a file names are checked to stay inside its folder (annotations.project)."""

    def __init__(self, path: str | Path):
        self.path = Path(path)

    def fail(self, where: str, problem: str) -> FileFormatError:
        return FileFormatError(self.path, problem, where or None)

    def obj(self, value: Any, where: str) -> dict:
        if not isinstance(value, dict):
            raise self.fail(where, f"must be an object, got {_kind(value)}")
        return value

    def get(
        self,
        obj: dict,
        key: str,
        where: str,
        check: Callable[[Any, str], Any],
        optional: bool = False,
        default: Any = None,
    ) -> Any:
        """``check(obj[key])``; a missing key is an error unless ``optional``; null passes when
        optional."""
        at = f"{where}.{key}" if where else key
        if key not in obj:
            if optional:
                return default
            raise self.fail(at, "missing")
        if obj[key] is None and optional:
            return default
        return check(obj[key], at)

    def string(self, value: Any, where: str) -> str:
        if not isinstance(value, str):
            raise self.fail(where, f"must be a string, got {_kind(value)}")
        return value

    def nonempty_string(self, value: Any, where: str) -> str:
        if not self.string(value, where).strip():
            raise self.fail(where, "must not be empty")
        return value

    def boolean(self, value: Any, where: str) -> bool:
        if not isinstance(value, bool):
            raise self.fail(where, f"must be true or false, got {_kind(value)}")
        return value

    def number(self, value: Any, where: str) -> float:
        if (
            isinstance(value, bool)
            or not isinstance(value, (int, float))
            or not math.isfinite(value)
        ):
            raise self.fail(where, f"must be a finite number, got {_kind(value)}")
        return float(value)

    def integer(self, value: Any, where: str) -> int:
        if isinstance(value, bool) or not isinstance(value, int):
            raise self.fail(where, f"must be a whole number, got {_kind(value)}")
        return value

    def array(self, value: Any, where: str) -> list:
        if not isinstance(value, list):
            raise self.fail(where, f"must be a list, got {_kind(value)}")
        return value

    def point(self, value: Any, where: str) -> tuple[float, float]:
        if not isinstance(value, list) or len(value) != 2:
            raise self.fail(where, f"must be a point [x, y], got {_kind(value)}")
        return (self.number(value[0], f"{where}[0]"), self.number(value[1], f"{where}[1]"))

    def header(self, doc: Any, fmt: str, version: int) -> dict:
        """Check ``format`` and ``version``; a newer version is refused with a clear message."""
        if not isinstance(doc, dict):
            raise self.fail("", f"not a {fmt} file (the top level must be an object)")
        if doc.get("format") != fmt:
            raise self.fail(
                "format", f'not a {fmt} file ("format" is {doc.get("format")!r}, expected "{fmt}")'
            )
        found = doc.get("version")
        if isinstance(found, bool) or not isinstance(found, int):
            raise self.fail("version", f"must be a whole number, got {_kind(found)}")
        if found > version:
            raise self.fail(
                "version",
                f"version {found} is newer than this build reads ({version}); update catenary",
            )
        if found < 1:
            raise self.fail("version", f"unsupported version {found}")
        return doc


def _kind(value: Any) -> str:
    if value is None:
        return "null"
    if isinstance(value, bool):
        return f"{str(value).lower()}"
    if isinstance(value, (int, float)):
        return repr(value)
    if isinstance(value, str):
        return repr(value) if len(value) <= 40 else "a string"
    names: dict[type, str] = {dict: "an object", list: "a list"}
    return names.get(type(value), type(value).__name__)


def extra_fields(obj: dict, known: set[str] | tuple[str, ...]) -> dict:
    """The fields of ``obj`` this build does not use, kept to be written back unchanged."""
    return {k: v for k, v in obj.items() if k not in known}


def read_document(path: str | Path, fmt: str, version: int, kind: str) -> tuple[StrictReader, dict]:
    """Read a versioned JSON file; returns its reader and the checked top-level object."""
    reader = StrictReader(path)
    return reader, reader.header(read_json(path, kind), fmt, version)


def saving(kind: str, path: str | Path, write: Callable[[], Any]) -> Any:
    """Run ``write``; a failed save becomes an :class:`InputError` naming the file (the old file
    stays)."""
    try:
        return write()
    except OSError as exc:
        raise InputError(
            f"{path}: could not save the {kind} ({exc.strerror or exc}); "
            "the previous file is unchanged"
        ) from exc
