"""Which errors of a run a person has looked at: ``runs/<name>/review.json``.

Format ``catenary.review-marks`` version 1::

    {"format": "catenary.review-marks", "version": 1,
     "marks": [{"pair": "pair_000", "stage": "growing", "kind": "FP", "id": 12,
                "mark": "reviewed"}, ...]}

A mark is ``reviewed`` (seen, the verdict stands) or ``ignored`` (seen, not
worth acting on, e.g. a truth gap). Keys are (pair, stage, kind, id) of
:class:`annotations.explanations.ErrorItem`. Written atomically, read strictly.
"""

from __future__ import annotations

from pathlib import Path

from pipeline.errors import InputError
from pipeline.fileio import atomic_write_json

from .records import read_document, saving

MARKS_FORMAT = "catenary.review-marks"
MARKS_VERSION = 1
MARKS_FILE = "review.json"
MARKS = ("reviewed", "ignored")
KINDS = ("TP", "FP", "FN")

Key = tuple[str, str, str, int]


def marks_path(run_folder: str | Path) -> Path:
    return Path(run_folder) / MARKS_FILE


def load_marks(run_folder: str | Path) -> dict[Key, str]:
    """The run's marks (empty when it has none yet); errors name the file and field."""
    path = marks_path(run_folder)
    if not path.is_file():
        return {}
    reader, doc = read_document(path, MARKS_FORMAT, MARKS_VERSION, "review marks")
    marks: dict[Key, str] = {}
    for i, item in enumerate(reader.get(doc, "marks", "", reader.array)):
        at = f"marks[{i}]"
        item = reader.obj(item, at)
        kind = reader.get(item, "kind", at, reader.string)
        if kind not in KINDS:
            raise reader.fail(f"{at}.kind", f"must be one of {', '.join(KINDS)}, got {kind!r}")
        mark = reader.get(item, "mark", at, reader.string)
        if mark not in MARKS:
            raise reader.fail(f"{at}.mark", f"must be one of {', '.join(MARKS)}, got {mark!r}")
        key = (
            reader.get(item, "pair", at, reader.nonempty_string),
            reader.get(item, "stage", at, reader.nonempty_string),
            kind,
            reader.get(item, "id", at, reader.integer),
        )
        marks[key] = mark
    return marks


def save_marks(run_folder: str | Path, marks: dict[Key, str]) -> Path:
    """Write every mark atomically (sorted, so the file diffs well)."""
    for key, mark in marks.items():
        if mark not in MARKS:
            raise InputError(
                f"review mark of {key} must be one of {', '.join(MARKS)}, got {mark!r}"
            )
    doc = {
        "format": MARKS_FORMAT,
        "version": MARKS_VERSION,
        "marks": [
            {"pair": p, "stage": s, "kind": k, "id": int(i), "mark": marks[(p, s, k, i)]}
            for p, s, k, i in sorted(marks)
        ],
    }
    path = marks_path(run_folder)
    return saving("review marks", path, lambda: atomic_write_json(path, doc))
