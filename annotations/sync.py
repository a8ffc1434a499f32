"""The sync state of a project: ``footage/sync.json`` keeps the footage, the anchors and the
position (3.1).

The model itself is rebuilt from the anchors and the images
(:mod:`annotations.sync_model`, :mod:`annotations.sync_alignment`); the file
also records it, for readers. Pairs are exported by :mod:`annotations.sync_export`.
"""

from __future__ import annotations

import dataclasses
import math
from dataclasses import dataclass, field
from pathlib import Path

from pipeline.fileio import atomic_write_json

from .records import extra_fields, read_document, saving
from .sync_model import Anchor, SyncModel

SYNC_FORMAT = "catenary.sync"
SYNC_VERSION = 1
SYNC_FILE = "footage/sync.json"


# ---------------------------------------------------------------------------------- sync state file
@dataclass(frozen=True)
class SyncState:
    """What ``footage/sync.json`` keeps: the footage, the anchors and where the person was."""

    left: str
    right: str
    anchors: tuple[Anchor, ...] = ()
    left_frame: int = 0
    right_frame: int = 0
    extra: dict = field(default_factory=dict, compare=False, repr=False)

    def with_anchor(self, anchor: Anchor) -> SyncState:
        """Add an anchor (replacing one on the same left frame), kept sorted by left frame."""
        kept = [a for a in self.anchors if a.left != anchor.left]
        return dataclasses.replace(
            self, anchors=tuple(sorted(kept + [anchor], key=lambda a: a.left))
        )

    def without_anchor(self, anchor: Anchor) -> SyncState:
        return dataclasses.replace(self, anchors=tuple(a for a in self.anchors if a != anchor))

    def to_json(self, model: SyncModel | None = None) -> dict:
        doc = {
            "format": SYNC_FORMAT,
            "version": SYNC_VERSION,
            "left": self.left,
            "right": self.right,
            "anchors": [{"left": a.left, "right": a.right} for a in self.anchors],
            "position": {"left": self.left_frame, "right": self.right_frame},
        }
        if model is not None:  # derived, for readers; rebuilt from the anchors on load
            doc["model"] = {
                "offset": model.offset,
                "drift": model.drift,
                "rms": model.rms if math.isfinite(model.rms) else None,
                "drops": [
                    {"stream": d.stream, "after": d.after, "size": d.size, "source": d.source}
                    for d in model.drops
                ],
                "unsure": [list(s) for s in model.unsure_stretches()],
            }
        for key, value in self.extra.items():
            doc.setdefault(key, value)
        return doc


def save_sync(state: SyncState, path: str | Path, model: SyncModel | None = None) -> Path:
    """Write the sync state atomically (a failure keeps the previous file and raises InputError)."""
    path = Path(path)
    return saving("sync state", path, lambda: atomic_write_json(path, state.to_json(model)))


def load_sync(path: str | Path) -> SyncState:
    """Read ``sync.json`` strictly: errors name the file, the field and the problem."""
    reader, doc = read_document(path, SYNC_FORMAT, SYNC_VERSION, "sync state")
    left = reader.get(doc, "left", "", reader.nonempty_string)
    right = reader.get(doc, "right", "", reader.nonempty_string)
    anchors = []
    for k, item in enumerate(reader.get(doc, "anchors", "", reader.array)):
        at = f"anchors[{k}]"
        item = reader.obj(item, at)
        a = Anchor(
            reader.get(item, "left", at, reader.integer),
            reader.get(item, "right", at, reader.integer),
        )
        if a.left < 0 or a.right < 0:
            raise reader.fail(at, "frame numbers must not be negative")
        anchors.append(a)
    position = reader.get(doc, "position", "", reader.obj, optional=True, default={})
    lf = reader.get(position, "left", "position", reader.integer, optional=True, default=0)
    rf = reader.get(position, "right", "position", reader.integer, optional=True, default=0)
    extra = extra_fields(
        doc, ("format", "version", "left", "right", "anchors", "position", "model")
    )
    return SyncState(left, right, tuple(sorted(anchors, key=lambda a: a.left)), lf, rf, extra)


def footage_reference(path: str | Path, project_folder: str | Path | None) -> str:
    """How sync.json names a footage file: relative to the project folder when inside it."""
    path = Path(path).resolve()
    if project_folder is not None:
        try:
            return path.relative_to(Path(project_folder).resolve()).as_posix()
        except ValueError:
            pass
    return str(path)


def resolve_footage(reference: str, project_folder: str | Path | None) -> Path:
    p = Path(reference)
    if not p.is_absolute() and project_folder is not None:
        p = Path(project_folder) / p
    return p
