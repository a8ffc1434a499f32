"""Saving shared files without losing another writer's work: lock, re-read, merge, write.

The project file and each run's ``run.json`` can be written by several
processes at once (two ``catenary detect`` runs, the app's truth saver, a
script). Each writer keeps the document as it last read it (its *base*); a
save takes the file's lock, reads what is on disk now (*theirs*) and merges
three ways: a field or list entry the writer changed since its base is
written as the writer has it, everything else is taken from disk. So no
entry another writer added, changed or removed is lost, and the writer's own
changes all land.
"""

from __future__ import annotations

import copy
from pathlib import Path
from typing import Any

from pipeline.fileio import atomic_write_json, file_lock

_MISSING = object()


def merge_documents(
    base: dict | None, ours: dict, theirs: dict | None, keyed: dict[str, str]
) -> dict:
    """Three-way merge of JSON objects; ``keyed`` names the lists merged entry by entry (list -> key
    field).

    A top-level field or a keyed entry that ``ours`` changed relative to
    ``base`` (added, edited or removed) comes from ``ours``; every other one
    from ``theirs``. Entries keep ``theirs``' order, ours' new ones follow.
    """
    if theirs is None:
        return copy.deepcopy(ours)
    base = base or {}
    out: dict[str, Any] = {}
    for key in list(theirs) + [k for k in ours if k not in theirs]:
        if key in keyed:
            out[key] = _merge_entries(
                base.get(key) or [], ours.get(key) or [], theirs.get(key) or [], keyed[key]
            )
            continue
        mine, before, disk = (
            ours.get(key, _MISSING),
            base.get(key, _MISSING),
            theirs.get(key, _MISSING),
        )
        value = mine if mine != before else disk
        if value is not _MISSING:
            out[key] = copy.deepcopy(value)
    return out


def _merge_entries(base: list, ours: list, theirs: list, key: str) -> list:
    index = {
        name: {e.get(key): e for e in entries if isinstance(e, dict)}
        for name, entries in (("base", base), ("ours", ours), ("theirs", theirs))
    }
    keys = list(index["theirs"]) + [k for k in index["ours"] if k not in index["theirs"]]
    out = []
    for k in keys:
        mine, before = index["ours"].get(k), index["base"].get(k)
        value = mine if mine != before else index["theirs"].get(k)
        if value is not None:
            out.append(copy.deepcopy(value))
    return out


def lock_path(file: str | Path) -> Path:
    """The lock file guarding ``file``: ``.<name>.lock`` beside it (never deleted: deleting
    races)."""
    file = Path(file)
    return file.with_name(f".{file.stem}.lock")


def merged_save(
    file: Path, base: dict | None, ours: dict, read_theirs, keyed: dict[str, str], what: str
) -> dict:
    """Under ``file``'s lock: ``read_theirs()`` (None when absent), merge, write atomically; returns
    it."""
    with file_lock(lock_path(file), what=what):
        theirs = read_theirs() if file.is_file() else None
        doc = merge_documents(base, ours, theirs, keyed)
        atomic_write_json(file, doc)
        return doc
