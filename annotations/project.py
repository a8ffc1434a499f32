"""A project folder: calibration, footage, pairs, their truth and detection runs.

Layout (paths in the project file are relative to the folder)::

    PROJECT/
      catenary-project.json            this module's file (format "catenary.project")
      calibration.yml                  pipeline.calibration_io.save_calibration format
      pairs/<id>_left.png, <id>_right.png   rectified + cropped pair images
      truth/<id>.json, <id>_mask.png   strokes (source) and derived instance mask
      synthetic/<id>_truth.npz, <id>_scene.json   generator-only exact truth
      footage/                         optional raw streams; the project file's "footage"
                                       entry names "left", "right" and optionally their own
                                       "calibration"
      runs/<name>/                     detection runs (see annotations.run_records)

A :class:`Project` is an immutable value that never writes; every change goes
through a :class:`ProjectStore` (``add_pair``, ``set_truth``, ``add_run``,
``update``), which writes the files, locks and merges the project file
(annotations.store) so concurrent writers (two CLI runs, the app's saver)
never drop each other's pairs or runs, and holds the merged project for
whoever keeps it. Unknown fields are kept.

Every path the project file names stays inside the folder: absolute paths,
``..`` and symbolic links that lead out are refused when the file is opened
and wherever a path is used (:meth:`Project.path`).
Only pairs added with :meth:`ProjectStore.add_external_pair` (``"external": true``)
and footage marked ``"external": true`` may name files elsewhere; they are
only ever read.
"""

from __future__ import annotations

import dataclasses
import functools
import os
import re
import threading
from collections.abc import Callable
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np

from pipeline.errors import InputError
from pipeline.fileio import atomic_write_image, read_image

from .records import StrictReader, extra_fields, read_document, saving
from .store import merge_documents, merged_save
from .truth import Truth, load_truth, save_truth

PROJECT_FORMAT = "catenary.project"
PROJECT_VERSION = 1
PROJECT_FILE = "catenary-project.json"
CALIBRATION_FILE = "calibration.yml"
SOURCE_KEYS = ("left_frame", "right_frame", "left_time", "right_time")
_ID = re.compile(r"^[A-Za-z0-9][A-Za-z0-9_.-]*$")


def check_name(name: str, what: str) -> str:
    """Pair ids and run names become file names: letters, digits, ``_ . -``."""
    if not isinstance(name, str) or not _ID.match(name):
        raise InputError(
            f"{what} {name!r} must start with a letter or digit and contain only "
            "letters, digits, '_', '.' and '-'"
        )
    return name


_PARTS = re.compile(r"[\\/]+")


def _leaves(value: str) -> str | None:
    """Why a relative path of a project file would lead out of the folder by its text, or None."""
    if value.startswith(("/", "\\")) or re.match(r"^[A-Za-z]:", value):
        return "is an absolute path"
    if ".." in _PARTS.split(value):
        return "climbs out with '..'"
    return None


def inside_folder(folder: Path, value: str) -> Path:
    """``folder / value``; InputError when it leads outside ``folder`` (absolute, ``..``, or through
    a link).

    Only the components below ``folder`` are looked at (one ``lstat`` each); a link among them is
    followed.
    """
    why = _leaves(value)
    if why is None:
        current = str(folder)
        for part in _PARTS.split(value):
            current = os.path.join(current, part)
            if os.path.islink(current):
                real = (folder / value).resolve()
                if not real.is_relative_to(folder.resolve()):
                    why = f"is a link to {real}"
                break
    if why is not None:
        raise InputError(f"{value!r} leaves the project folder {folder} ({why})")
    return folder / value


@dataclass(frozen=True)
class PairEntry:
    """One synchronised, rectified pair: its image files, where it came from and its truth file."""

    id: str
    left: str
    right: str
    rectified: bool = True
    source: dict | None = None  # left_frame, right_frame, left_time, right_time (any may be null)
    truth: str | None = None
    extra: dict = field(default_factory=dict, compare=False, repr=False)
    external: bool = (
        False  # images outside the project folder (absolute paths), added explicitly, read only
    )

    def to_json(self) -> dict:
        doc = {
            "id": self.id,
            "left": self.left,
            "right": self.right,
            "rectified": self.rectified,
            "source": self.source,
            "truth": self.truth,
            **self.extra,
        }
        return {**doc, "external": True} if self.external else doc


@dataclass(frozen=True)
class RunEntry:
    """A detection run: its folder and the parameters file it used."""

    name: str
    folder: str
    parameters: str | None = None
    extra: dict = field(default_factory=dict, compare=False, repr=False)

    def to_json(self) -> dict:
        return {
            "name": self.name,
            "folder": self.folder,
            "parameters": self.parameters,
            **self.extra,
        }


@dataclass(frozen=True)
class Project:
    """A project folder's contents as recorded in its project file: a value that reads the files it
    names and never writes (changes go through :class:`ProjectStore`)."""

    folder: Path
    name: str
    calibration_path: str | None = CALIBRATION_FILE
    footage: dict | None = None
    pairs: tuple[PairEntry, ...] = ()
    runs: tuple[RunEntry, ...] = ()
    extra: dict = field(default_factory=dict, compare=False, repr=False)
    base: dict | None = field(default=None, compare=False, repr=False)
    """The project file as this value last read or wrote it: what a save merges against."""

    # ------------------------------------------------------------------ paths and queries
    @property
    def file(self) -> Path:
        return self.folder / PROJECT_FILE

    def path(self, relative: str) -> Path:
        """A path of the project file resolved against the folder; InputError when it leads out of
        it."""
        return inside_folder(self.folder, relative)

    def pair_image_paths(self, pair_id: str) -> tuple[Path, Path]:
        """The (left, right) image files of a pair: inside the folder, or where an external pair
        names them"""
        entry = self.pair(pair_id)
        if entry.external:
            return Path(entry.left), Path(entry.right)
        return self.path(entry.left), self.path(entry.right)

    @property
    def pair_ids(self) -> tuple[str, ...]:
        return tuple(p.id for p in self.pairs)

    def pair(self, pair_id: str) -> PairEntry:
        for entry in self.pairs:
            if entry.id == pair_id:
                return entry
        raise InputError(f"project {self.name!r} ({self.folder}) has no pair {pair_id!r}")

    def run(self, name: str) -> RunEntry:
        for entry in self.runs:
            if entry.name == name:
                return entry
        known = ", ".join(r.name for r in self.runs) or "none"
        raise InputError(f"project {self.name!r} has no run {name!r} (runs: {known})")

    def pairs_without_truth(self) -> tuple[str, ...]:
        """Pairs with no truth file (their truth paths were checked when read or recorded)."""
        return tuple(
            p.id for p in self.pairs if p.truth is None or not (self.folder / p.truth).is_file()
        )

    def calibration(self):
        """The rig's :class:`~pipeline.calibration.StereoCalibration`."""
        if self.calibration_path is None:
            raise InputError(f"project {self.name!r} ({self.folder}) has no calibration")
        from pipeline.calibration_io import load_calibration

        return load_calibration(self.path(self.calibration_path))

    def footage_calibration(self):
        """The calibration that rectifies the footage's frames: the footage's own ``calibration``
        (the raw rig at the footage's size) when the project records one, else
        :meth:`calibration`."""
        path = (self.footage or {}).get("calibration")
        if path is None:
            return self.calibration()
        from pipeline.calibration_io import load_calibration

        return load_calibration(self.path(path))

    def load_pair(self, pair_id: str) -> tuple[np.ndarray, np.ndarray]:
        """The pair's (left, right) RGB images."""
        left, right = self.pair_image_paths(pair_id)
        return read_image(left), read_image(right)

    def truth_path(self, pair_id: str) -> Path:
        """Where the pair's truth is (or would be) stored."""
        entry = self.pair(pair_id)
        return self.path(entry.truth if entry.truth else f"truth/{pair_id}.json")

    def load_truth(self, pair_id: str) -> Truth | None:
        """The pair's truth, or None when it has none yet."""
        entry = self.pair(pair_id)
        if entry.truth is None:
            return None
        path = self.path(entry.truth)
        if not path.is_file():
            return None
        truth = load_truth(path)
        if truth.pair_id != pair_id:
            raise InputError(
                f"{path}: the truth is for pair {truth.pair_id!r}, the project expects {pair_id!r}"
            )
        return truth

    def to_json(self) -> dict:
        return {
            "format": PROJECT_FORMAT,
            "version": PROJECT_VERSION,
            "name": self.name,
            "calibration": self.calibration_path,
            "footage": self.footage,
            "pairs": [p.to_json() for p in self.pairs],
            "runs": [r.to_json() for r in self.runs],
            **self.extra,
        }


class ProjectStore:
    """The one writer of a project folder: holds the project's current value, and each change
    writes its files and merges the project file (annotations.store) under the file's lock.

    :class:`Project` stays a plain value that never writes; whoever keeps the store (the app's
    document, a CLI run) reads :attr:`project` and so never holds a stale one. A save merges three
    ways, pairs by id and runs by name, so a writer never drops what another process added
    (two CLI runs, the app's saver). Changes from several threads are applied one at a time.
    """

    KEYED = {"pairs": "id", "runs": "name"}

    def __init__(self, project: Project):
        self.folder = project.folder.resolve()
        self.file = self.folder / PROJECT_FILE
        self._project = project
        self._changing = threading.RLock()

    @classmethod
    def open(cls, folder: str | Path) -> ProjectStore:
        """The store of the project in ``folder`` (read strictly, see :func:`open_project`)."""
        return cls(open_project(folder))

    @property
    def project(self) -> Project:
        """The project as this store last read or wrote it, with every change made through it."""
        return self._project

    # ------------------------------------------------------------------ changes
    def save(self, project: Project | None = None) -> Project:
        """Merge ``project`` (default: the current one) into the file on disk under its lock; the
        merged project becomes the current one and is returned."""
        with self._changing:
            value = self._project if project is None else project
            doc = saving(
                "project file",
                self.file,
                lambda: merged_save(
                    self.file, value.base, value.to_json(), self._read, self.KEYED, "project file"
                ),
            )
            self._project = _project_from_doc(self._reader(), doc, self.folder)
            return self._project

    def update(self, change: Callable[[Project], Project]) -> Project:
        """Save ``change(current project)``: a value edited with ``dataclasses.replace``."""
        with self._changing:
            return self.save(change(self._project))

    def add_pair(
        self,
        pair_id: str,
        left_rgb: np.ndarray,
        right_rgb: np.ndarray,
        source: dict | None = None,
        truth: Truth | None = None,
        rectified: bool = True,
    ) -> Project:
        """Write the pair's images (and truth) atomically, add it, save the project file."""
        self._check_new_pair(pair_id)
        for name, image in (("left", left_rgb), ("right", right_rgb)):
            if not isinstance(image, np.ndarray) or image.ndim not in (2, 3) or image.size == 0:
                raise InputError(
                    f"pair {pair_id}: the {name} image must be a non-empty (H, W[, 3]) array"
                )
        if left_rgb.shape[:2] != right_rgb.shape[:2]:
            raise InputError(
                f"pair {pair_id}: left {left_rgb.shape[:2]} and right {right_rgb.shape[:2]} "
                "images differ in size"
            )
        source = _check_source(source, f"pair {pair_id}")
        left, right = f"pairs/{pair_id}_left.png", f"pairs/{pair_id}_right.png"
        for rel, image in ((left, left_rgb), (right, right_rgb)):
            target = self._project.path(rel)
            saving("pair image", target, functools.partial(atomic_write_image, target, image))
        self._add_entry(PairEntry(pair_id, left, right, bool(rectified), source, None))
        if truth is not None:
            return self.set_truth(pair_id, truth)
        return self._project

    def add_external_pair(
        self,
        pair_id: str,
        left: str | Path,
        right: str | Path,
        rectified: bool = True,
        source: dict | None = None,
    ) -> Project:
        """Add a pair whose images stay where they are (outside the folder); they are read, never
        written."""
        self._check_new_pair(pair_id)
        paths = [Path(p).resolve() for p in (left, right)]
        images = [read_image(p) for p in paths]
        if images[0].shape[:2] != images[1].shape[:2]:
            raise InputError(
                f"pair {pair_id}: {paths[0]} {images[0].shape[:2]} and {paths[1]} "
                f"{images[1].shape[:2]} differ in size"
            )
        entry = PairEntry(
            pair_id,
            str(paths[0]),
            str(paths[1]),
            bool(rectified),
            _check_source(source, f"pair {pair_id}"),
            None,
            external=True,
        )
        return self._add_entry(entry)

    def _check_new_pair(self, pair_id: str) -> None:
        check_name(pair_id, "pair id")
        if pair_id in self._project.pair_ids:
            raise InputError(f"project {self._project.name!r} already has a pair {pair_id!r}")

    def _add_entry(self, entry: PairEntry) -> Project:
        def add(project: Project) -> Project:
            if entry.id in project.pair_ids:  # another thread of this process added it meanwhile
                raise InputError(f"project {project.name!r} already has a pair {entry.id!r}")
            return dataclasses.replace(project, pairs=project.pairs + (entry,))

        return self.update(add)

    def set_truth(self, pair_id: str, truth: Truth) -> Project:
        """Save ``truth`` as the pair's truth file (+ mask), record it, save the project file."""
        entry = self._project.pair(pair_id)
        if truth.pair_id != pair_id:
            raise InputError(f"the truth is for pair {truth.pair_id!r}, not {pair_id!r}")
        rel = entry.truth or f"truth/{pair_id}.json"
        save_truth(truth, self._project.path(rel))  # path() refuses a truth file outside the folder
        if entry.truth == rel:
            return self._project

        def record(project: Project) -> Project:
            new = dataclasses.replace(project.pair(pair_id), truth=rel)
            return dataclasses.replace(
                project, pairs=tuple(new if p.id == pair_id else p for p in project.pairs)
            )

        return self.update(record)

    def add_run(self, run: RunEntry) -> Project:
        """Record ``run`` (replacing a run of the same name) and save the project file."""
        check_name(run.name, "run name")
        for value in (run.folder, run.parameters):
            if value is not None:
                self._project.path(value)
        return self.update(
            lambda project: dataclasses.replace(
                project, runs=tuple(r for r in project.runs if r.name != run.name) + (run,)
            )
        )

    # ------------------------------------------------------------------ other writers
    def _reader(self) -> StrictReader:
        """Merges read fields strictly but leave paths to :meth:`Project.path`, which checks every
        use."""
        reader = StrictReader(self.file)
        reader.check_paths = False
        return reader

    def _read(self) -> dict:
        reader, doc = _read_project_doc(self.file)
        reader.check_paths = False
        return _project_from_doc(reader, doc, self.folder).to_json()

    def changed(self) -> bool:
        """Whether the file on disk differs from what the current project last read or wrote."""
        try:
            return self._read() != self._project.base
        except (OSError, InputError):
            return False  # being replaced right now, or damaged: the next save reports it

    def refresh(self) -> Project:
        """Take in the changes other writers saved since the current project's base (nothing is
        written); returns the new current project."""
        with self._changing:
            project = self._project
            theirs = self._read()
            doc = merge_documents(project.base, project.to_json(), theirs, self.KEYED)
            merged = _project_from_doc(self._reader(), doc, self.folder)
            self._project = dataclasses.replace(merged, base=theirs)
            return self._project


def _check_source(source: dict | None, what: str) -> dict | None:
    if source is None:
        return None
    if not isinstance(source, dict):
        raise InputError(f"{what}: source must be a mapping of {', '.join(SOURCE_KEYS)}")
    out = dict(source)
    for key in SOURCE_KEYS:
        value = out.get(key)
        if value is not None and (isinstance(value, bool) or not isinstance(value, (int, float))):
            raise InputError(f"{what}: source {key} must be a number or null, got {value!r}")
    return out


def create_project(folder: str | Path, name: str, calibration=None) -> Project:
    """Start a project in ``folder`` (created; must not hold a project yet).

    ``calibration`` (a :class:`~pipeline.calibration.StereoCalibration`) is
    saved as ``calibration.yml``; None makes a project without one (monocular images).
    """
    folder = Path(folder)
    if (folder / PROJECT_FILE).exists():
        raise InputError(f"{folder} already holds a project ({PROJECT_FILE})")
    if not isinstance(name, str) or not name.strip():
        raise InputError("a project needs a name")
    folder.mkdir(parents=True, exist_ok=True)
    calibration_path = None
    if calibration is not None:
        from pipeline.calibration_io import save_calibration

        target = folder / CALIBRATION_FILE
        saving("calibration", target, lambda: save_calibration(calibration, target))
        calibration_path = CALIBRATION_FILE
    return ProjectStore(Project(folder.resolve(), name, calibration_path)).save()


def open_project(folder: str | Path) -> Project:
    """Read a project (the folder or its project file) strictly: errors name file, field and
    problem."""
    folder = Path(folder)
    file = folder if folder.name == PROJECT_FILE or folder.is_file() else folder / PROJECT_FILE
    if not file.is_file():
        if not file.parent.exists():
            raise InputError(f"{file.parent}: no such project folder")
        raise InputError(f"{file.parent} is not a catenary project (no {PROJECT_FILE})")
    return _project_from_doc(*_read_project_doc(file), file.parent.resolve())


def _read_project_doc(file: Path) -> tuple[StrictReader, dict]:
    return read_document(file, PROJECT_FORMAT, PROJECT_VERSION, "project")


def _path_field(reader: StrictReader, folder: Path, value: str | None, where: str) -> None:
    if value is not None and reader.check_paths:
        try:
            inside_folder(folder, value)
        except InputError:
            why = _leaves(value) or "a link out"
            raise reader.fail(
                where,
                f"{value!r} leaves the project folder ({why}); every path must stay inside it",
            ) from None


def _project_from_doc(reader: StrictReader, doc: dict, folder: Path) -> Project:
    """Check a project document (every field, every path inside ``folder``) and build the value."""
    name = reader.get(doc, "name", "", reader.nonempty_string)
    calibration = reader.get(doc, "calibration", "", reader.nonempty_string, optional=True)
    _path_field(reader, folder, calibration, "calibration")
    footage = reader.get(doc, "footage", "", reader.obj, optional=True)
    if footage is not None:
        external = reader.get(
            footage, "external", "footage", reader.boolean, optional=True, default=False
        )
        for key in ("left", "right", "calibration"):
            value = reader.get(footage, key, "footage", reader.nonempty_string, optional=True)
            if key == "calibration" or not external:
                _path_field(reader, folder, value, f"footage.{key}")
    pairs: list[PairEntry] = []
    for i, item in enumerate(reader.get(doc, "pairs", "", reader.array)):
        pairs.append(_pair_from_json(reader, item, f"pairs[{i}]", folder))
        if pairs[-1].id in {p.id for p in pairs[:-1]}:
            raise reader.fail(f"pairs[{i}].id", f"pair id {pairs[-1].id!r} is used twice")
    runs: list[RunEntry] = []
    for i, item in enumerate(reader.get(doc, "runs", "", reader.array, optional=True, default=[])):
        at = f"runs[{i}]"
        item = reader.obj(item, at)
        run_name = reader.get(item, "name", at, reader.nonempty_string)
        _check_id(reader, run_name, f"{at}.name")
        if run_name in {r.name for r in runs}:
            raise reader.fail(f"{at}.name", f"run name {run_name!r} is used twice")
        run_folder = reader.get(item, "folder", at, reader.nonempty_string)
        parameters = reader.get(item, "parameters", at, reader.nonempty_string, optional=True)
        _path_field(reader, folder, run_folder, f"{at}.folder")
        _path_field(reader, folder, parameters, f"{at}.parameters")
        runs.append(
            RunEntry(
                run_name,
                run_folder,
                parameters,
                extra_fields(item, ("name", "folder", "parameters")),
            )
        )
    extra = extra_fields(
        doc, ("format", "version", "name", "calibration", "footage", "pairs", "runs")
    )
    project = Project(folder, name, calibration, footage, tuple(pairs), tuple(runs), extra)
    return dataclasses.replace(project, base=project.to_json())


def _check_id(reader: StrictReader, value: str, where: str) -> None:
    if not _ID.match(value):
        raise reader.fail(where, f"{value!r} must contain only letters, digits, '_', '.' and '-'")


def _pair_from_json(reader: StrictReader, item: Any, at: str, folder: Path) -> PairEntry:
    item = reader.obj(item, at)
    pair_id = reader.get(item, "id", at, reader.nonempty_string)
    _check_id(reader, pair_id, f"{at}.id")
    left = reader.get(item, "left", at, reader.nonempty_string)
    right = reader.get(item, "right", at, reader.nonempty_string)
    rectified = reader.get(item, "rectified", at, reader.boolean, optional=True, default=True)
    source = reader.get(item, "source", at, reader.obj, optional=True)
    if source is not None:
        for key in SOURCE_KEYS:
            reader.get(source, key, f"{at}.source", reader.number, optional=True)
    truth = reader.get(item, "truth", at, reader.nonempty_string, optional=True)
    external = reader.get(item, "external", at, reader.boolean, optional=True, default=False)
    for key, value in (("left", left), ("right", right)):
        if not external:
            _path_field(reader, folder, value, f"{at}.{key}")
        elif reader.check_paths and not Path(value).is_absolute():
            raise reader.fail(
                f"{at}.{key}", f"an external pair names its images by absolute path, got {value!r}"
            )
    _path_field(reader, folder, truth, f"{at}.truth")
    return PairEntry(
        pair_id,
        left,
        right,
        rectified,
        source,
        truth,
        extra_fields(item, ("id", "left", "right", "rectified", "source", "truth", "external")),
        external,
    )
