"""Run records: a run folder's ``run.json`` and each pair's record, written and read strictly.

What chapter 4's scoring needs of a pipeline result (:class:`~annotations.metrics.PairRun`):
every line stage's lines (their exact pixels and source candidates), every stage's
Rejection records and feature extraction's maps for attribution. Layout::

    runs/<name>/run.json                 format "catenary.run": parameters, stages, per-pair status
    runs/<name>/parameters.json          pipeline.parameters format
    runs/<name>/pairs/<id>.json          format "catenary.run-pair": lines, rejections per stage
    runs/<name>/pairs/<id>.npz           their pixels + edge_map_initial, labels_initial, labels
    runs/<name>/pairs/<id>_lines.png     16-bit ids of the last stage's lines (as `detect --mono`)
    runs/<name>/pairs/<id>_<stage>.png   16-bit ids of each stage's lines, for viewing
    runs/<name>/report/                  written by :func:`annotations.report.write_report`

A :class:`RunRecord` (``run.json``) is a value that never writes; :class:`RunStore` is the one
writer of a run folder's ``run.json`` (locked, merged, atomic). Running is
:mod:`annotations.runs`, scoring :mod:`annotations.run_scoring`, monocular folders
:mod:`annotations.run_mono`.
"""

from __future__ import annotations

import dataclasses
import functools
import io
import math
import threading
import zipfile
import zlib
from dataclasses import dataclass, field
from pathlib import Path
from typing import Literal, TypeVar, cast, get_args

import numpy as np

from pipeline.errors import FileFormatError, InputError
from pipeline.fileio import atomic_write_bytes, atomic_write_image, atomic_write_json
from pipeline.lines import Rejection
from pipeline.parameters import Parameters
from pipeline.stages import LineStageResult, Stage
from pipeline.verification import Verification

from .matching import Detection, detections_from_lines
from .metrics import EdgeEvidence, PairRun, StageRecord
from .project import Project, check_name, inside_folder
from .records import StrictReader, extra_fields, read_document, saving
from .store import merged_save

RUN_FORMAT = "catenary.run"
RUN_VERSION = 1
PAIR_FORMAT = "catenary.run-pair"
PAIR_VERSION = 2
"""2: lines may carry their verification ``score``, stages the ``threshold`` it was held to (1
still read)."""
RUN_FILE = "run.json"
DEFAULT_RUN = "default"
PairState = Literal["done", "failed"]
"""What ``run.json`` says of a pair: its record was saved, or the run failed on it."""
PAIR_STATES: tuple[PairState, ...] = get_args(PairState)


NPZ_ERRORS = (ValueError, OSError, EOFError, KeyError, zipfile.BadZipFile, zlib.error)
"""What numpy raises for a truncated or damaged .npz (a write killed before atomic saving, a bad
copy)."""


def stage_slug(stage: str) -> str:
    return stage.lower().replace(" ", "_")


def line_stage_results(result) -> dict[Stage, LineStageResult]:
    """Each line stage's result of a ``PipelineResult`` or ``MonoResult``, in the order they ran.

    The results' fields are named as their stages (``Stage.DETECTION_2D`` -> ``detection_2d``).
    """
    return {Stage(name): getattr(result, Stage(name).name.lower()) for name in result.stage_lines()}


# ------------------------------------------------------------------- a pipeline result as a PairRun
def pair_run_from_result(pair_id: str, result) -> PairRun:
    """What scoring needs of a ``pipeline.run.PipelineResult`` (or ``run_mono``'s result)."""
    features = result.features
    shape = tuple(features.labels.shape[:2])
    results = line_stage_results(result)
    scored = stage_scores(result)
    stages = []
    for stage, stage_result in results.items():
        scores, threshold = scored.get(stage, ({}, None))
        stages.append(
            StageRecord(
                stage,
                detections_from_lines(stage_result.lines, shape),
                tuple(stage_result.rejections),
                scores,
                threshold,
            )
        )
    evidence = EdgeEvidence(
        np.asarray(features.edge_map_initial, bool),
        np.asarray(features.labels_initial, np.int32),
        np.asarray(features.labels, np.int32),
    )
    return PairRun(pair_id, shape, tuple(stages), evidence)


def stage_scores(result) -> dict[Stage, tuple[dict[int, float], float]]:
    """Each stage's lines' verification scores and the threshold that applied (issue 13).

    Lines up to 2D verification carry 2D verification's score; 3D filtering's
    and later ones 3D verification's (2D's when the model has no 3D
    classifier). A merged or grown line takes the lowest score of the
    candidates it was made from (its weakest part). Empty when verification
    was off.
    """
    results = line_stage_results(result)
    tables = []
    for stage in (Stage.VERIFICATION_2D, Stage.VERIFICATION_3D):
        v = results.get(stage)
        if isinstance(v, Verification) and v.enabled:
            scores = dict(zip(v.ids.tolist(), v.scores.tolist(), strict=True))
            tables.append((scores, float(v.threshold)))
    if not tables:
        return {}
    out = {}
    for stage, stage_result in results.items():
        early = stage in (Stage.DETECTION_2D, Stage.VERIFICATION_2D)
        table, threshold = tables[0] if early else tables[-1]
        scores = {}
        for line in stage_result.lines:
            known = [table[s] for s in (line.source_ids or (line.id,)) if s in table]
            if known:
                scores[int(line.id)] = float(min(known))
        out[stage] = (scores, threshold)
    return out


# ---------------------------------------------------------------------- pair files
def _finite(value: float) -> float | None:
    return float(value) if math.isfinite(value) else None


def save_pair_run(run: PairRun, folder: str | Path, timings: dict | None = None) -> Path:
    """Write a pair's run record (JSON + NPZ + instance PNGs) atomically into ``folder``; returns
    the JSON."""
    folder = Path(folder)
    check_name(run.pair_id, "pair id")
    h, w = run.shape
    arrays: dict[str, np.ndarray] = {}
    stages = []
    for i, record in enumerate(run.stages):
        arrays[f"s{i}_line_pixels"] = (
            np.concatenate([d.pixels for d in record.detections])
            if record.detections
            else np.zeros(0, np.int64)
        ).astype(np.int64)
        arrays[f"s{i}_rejection_pixels"] = (
            np.concatenate([r.pixels for r in record.rejections])
            if record.rejections
            else np.zeros((0, 2), np.int32)
        ).astype(np.int32)
        stages.append(
            {
                "name": record.stage,
                "lines": [
                    {"id": d.id, "source_ids": list(d.source_ids), "pixels": int(d.pixels.size)}
                    | ({"score": record.scores[d.id]} if d.id in record.scores else {})
                    for d in record.detections
                ],
                **({"threshold": record.threshold} if record.threshold is not None else {}),
                "rejections": [
                    {
                        "stage": r.stage,
                        "subject": r.subject,
                        "subject_id": int(r.subject_id),
                        "test": r.test,
                        "measured": _finite(r.measured),
                        "limit": _finite(r.limit),
                        "detail": r.detail,
                        "pixels": int(len(r.pixels)),
                    }
                    for r in record.rejections
                ],
            }
        )
    if run.evidence is not None:
        arrays["edge_map_initial"] = np.asarray(run.evidence.edge_map_initial, bool)
        arrays["labels_initial"] = np.asarray(run.evidence.labels_initial, np.int32)
        arrays["labels"] = np.asarray(run.evidence.labels, np.int32)
    buffer = io.BytesIO()
    _savez_fast(buffer, arrays)
    npz = folder / f"{run.pair_id}.npz"
    saving("run arrays", npz, lambda: atomic_write_bytes(npz, buffer.getvalue()))
    for record in run.stages:
        png = folder / f"{run.pair_id}_{stage_slug(record.stage)}.png"
        saving(
            "stage lines image",
            png,
            functools.partial(atomic_write_image, png, _instances(record, run.shape)),
        )
    if run.stages:
        final = folder / f"{run.pair_id}_lines.png"
        saving(
            "lines image",
            final,
            lambda: atomic_write_image(final, _instances(run.stages[-1], run.shape)),
        )
    doc = {
        "format": PAIR_FORMAT,
        "version": PAIR_VERSION,
        "pair": run.pair_id,
        "image_size": [w, h],
        "arrays": npz.name,
        "evidence": run.evidence is not None,
        "stages": stages,
        "timings": timings or {},
    }
    path = folder / f"{run.pair_id}.json"
    saving("run record", path, lambda: atomic_write_json(path, doc))
    return path


_NPZ_LEVEL = 1
"""zlib level of a record's arrays: numpy's savez_compressed uses 6, which took 0.40 s CPU of a
1080p pair's record against 0.08 s at 1 (files ~30 % larger; the same arrays read back)."""


def _savez_fast(buffer, arrays: dict) -> None:
    """``np.savez_compressed(buffer, **arrays)`` (an .npz np.load reads) at :data:`_NPZ_LEVEL`."""
    with zipfile.ZipFile(buffer, "w", zipfile.ZIP_DEFLATED, compresslevel=_NPZ_LEVEL) as archive:
        for name, value in arrays.items():
            with archive.open(f"{name}.npy", "w", force_zip64=True) as member:
                np.lib.format.write_array(member, np.asanyarray(value), allow_pickle=False)


@dataclass(frozen=True)
class SavedPairRun:
    """A pair's record already saved by :func:`save_pair_run` elsewhere (an annotations.executor
    worker)."""

    path: Path
    stages: tuple[str, ...]
    timings: dict


def save_result(pair_id: str, result, run_dir: Path) -> SavedPairRun:
    """Save a pipeline result's record under ``run_dir/pairs`` with its stage timings."""
    timings = {k: float(v) for k, v in getattr(result, "timings", {}).items()}
    pair_run = pair_run_from_result(pair_id, result)
    path = save_pair_run(pair_run, run_dir / "pairs", timings)
    return SavedPairRun(path, tuple(r.stage for r in pair_run.stages), timings)


def _instances(record: StageRecord, shape: tuple[int, int]) -> np.ndarray:
    """16-bit image: k = the k-th line of the stage (1-based); overlaps keep the later line."""
    out = np.zeros(shape[0] * shape[1], np.uint16)
    for k, d in enumerate(record.detections, start=1):
        out[d.pixels] = min(k, 65535)
    return out.reshape(shape)


def load_pair_run(path: str | Path) -> PairRun:
    """Read a pair's run record strictly (the JSON and its NPZ); errors name file, field and
    problem."""
    path = Path(path)
    reader, doc = read_document(path, PAIR_FORMAT, PAIR_VERSION, "run record")
    pair = reader.get(doc, "pair", "", reader.nonempty_string)
    size = reader.get(doc, "image_size", "", reader.array)
    if len(size) != 2:
        raise reader.fail("image_size", "must be [width, height]")
    w, h = reader.integer(size[0], "image_size[0]"), reader.integer(size[1], "image_size[1]")
    arrays_name = reader.get(doc, "arrays", "", reader.nonempty_string)
    if Path(arrays_name).name != arrays_name:
        raise reader.fail("arrays", f"must be a file name beside the record, got {arrays_name!r}")
    npz_path = path.parent / arrays_name
    if not npz_path.is_file():
        raise reader.fail("arrays", f"the arrays file {npz_path.name} is missing")
    try:
        with np.load(npz_path, allow_pickle=False) as data:
            arrays = {k: data[k] for k in data.files}
    except NPZ_ERRORS as exc:
        raise FileFormatError(npz_path, f"not a readable .npz file ({exc})") from None
    npz = StrictReader(npz_path)
    stages = []
    for i, item in enumerate(reader.get(doc, "stages", "", reader.array)):
        at = f"stages[{i}]"
        item = reader.obj(item, at)
        name = reader.get(item, "name", at, reader.nonempty_string)
        pixels = _array(npz, arrays, f"s{i}_line_pixels", 1)
        rpixels = _array(npz, arrays, f"s{i}_rejection_pixels", 2)
        detections, scores, start = [], {}, 0
        threshold = reader.get(
            item, "threshold", at, lambda v, w: _fraction(reader, v, w), optional=True
        )
        for j, line in enumerate(reader.get(item, "lines", at, reader.array)):
            lat = f"{at}.lines[{j}]"
            line = reader.obj(line, lat)
            n = reader.get(line, "pixels", lat, reader.integer)
            if n < 0 or start + n > len(pixels):
                raise reader.fail(
                    f"{lat}.pixels", f"{n} pixels do not fit the {len(pixels)} stored for the stage"
                )
            chunk = pixels[start : start + n]
            if n and (chunk.min() < 0 or chunk.max() >= w * h):
                raise reader.fail(f"{lat}.pixels", f"pixels lie outside the {w}x{h} image")
            sources = tuple(
                reader.integer(s, f"{lat}.source_ids[{k}]")
                for k, s in enumerate(reader.get(line, "source_ids", lat, reader.array))
            )
            detections.append(
                Detection(reader.get(line, "id", lat, reader.integer), chunk, sources)
            )
            score = reader.get(
                line, "score", lat, lambda v, w: _fraction(reader, v, w), optional=True
            )
            if score is not None:
                scores[detections[-1].id] = score
            start += n
        if start != len(pixels):
            raise reader.fail(
                f"{at}.lines", f"the lines hold {start} pixels, the arrays file {len(pixels)}"
            )
        rejections, start = [], 0
        for j, rec in enumerate(reader.get(item, "rejections", at, reader.array)):
            rat = f"{at}.rejections[{j}]"
            rec = reader.obj(rec, rat)
            n = reader.get(rec, "pixels", rat, reader.integer)
            if n < 0 or start + n > len(rpixels):
                raise reader.fail(
                    f"{rat}.pixels",
                    f"{n} pixels do not fit the {len(rpixels)} stored for the stage",
                )
            rejections.append(
                Rejection(
                    reader.get(rec, "stage", rat, reader.string),
                    reader.get(rec, "subject", rat, reader.string),
                    reader.get(rec, "subject_id", rat, reader.integer),
                    reader.get(rec, "test", rat, reader.string),
                    reader.get(
                        rec, "measured", rat, reader.number, optional=True, default=math.nan
                    ),
                    reader.get(rec, "limit", rat, reader.number, optional=True, default=math.nan),
                    rpixels[start : start + n],
                    reader.get(rec, "detail", rat, reader.string, optional=True, default=""),
                )
            )
            start += n
        if start != len(rpixels):
            raise reader.fail(
                f"{at}.rejections",
                f"the records hold {start} pixels, the arrays file {len(rpixels)}",
            )
        stages.append(StageRecord(name, tuple(detections), tuple(rejections), scores, threshold))
    evidence = None
    if reader.get(doc, "evidence", "", reader.boolean, optional=True, default=False):
        maps = [_array(npz, arrays, k, 2) for k in ("edge_map_initial", "labels_initial", "labels")]
        for k, m in zip(("edge_map_initial", "labels_initial", "labels"), maps, strict=True):
            if m.shape != (h, w):
                raise npz.fail(k, f"is {m.shape[1]}x{m.shape[0]}, the record says {w}x{h}")
        evidence = EdgeEvidence(
            maps[0].astype(bool), maps[1].astype(np.int32), maps[2].astype(np.int32)
        )
    return PairRun(pair, (h, w), tuple(stages), evidence)


def _fraction(reader: StrictReader, value, where: str) -> float:
    """A verification score or threshold: a number in [0, 1]."""
    number = reader.number(value, where)
    if not 0.0 <= number <= 1.0:
        raise reader.fail(where, f"must lie in [0, 1], got {number!r}")
    return number


def _array(reader: StrictReader, arrays: dict, key: str, ndim: int) -> np.ndarray:
    if key not in arrays:
        raise reader.fail(key, "missing")
    value = arrays[key]
    if value.ndim != ndim:
        raise reader.fail(key, f"must have {ndim} dimension(s), has {value.ndim}")
    return value


# ---------------------------------------------------------------------- the run file
@dataclass(frozen=True)
class PairStatus:
    id: str
    status: PairState
    record: str | None  # relative to the run folder
    error: str | None = None
    seconds: float = 0.0
    timings: dict = field(default_factory=dict, compare=False)
    extra: dict = field(default_factory=dict, compare=False, repr=False)


@dataclass(frozen=True)
class RunRecord:
    """A run folder's ``run.json`` as a value that never writes (:class:`RunStore` saves it)."""

    folder: Path
    name: str
    parameters: str
    stages: tuple[str, ...]
    pairs: tuple[PairStatus, ...]
    created: str = ""
    extra: dict = field(default_factory=dict, compare=False, repr=False)
    base: dict | None = field(default=None, compare=False, repr=False)
    """``run.json`` as this value last read or wrote it: what a save merges against
    (annotations.store)."""

    def status(self, pair_id: str) -> PairStatus | None:
        for p in self.pairs:
            if p.id == pair_id:
                return p
        return None

    def done(self) -> tuple[str, ...]:
        return tuple(p.id for p in self.pairs if p.status == "done")

    def load_parameters(self) -> Parameters:
        return Parameters.load(self.folder / self.parameters)

    def load_pair(self, pair_id: str) -> PairRun:
        status = self.status(pair_id)
        if status is None or status.status != "done" or not status.record:
            raise InputError(f"run {self.name!r} has no result for pair {pair_id!r}")
        return load_pair_run(self.folder / status.record)

    def to_json(self) -> dict:
        return {
            "format": RUN_FORMAT,
            "version": RUN_VERSION,
            "name": self.name,
            "created": self.created,
            "parameters": self.parameters,
            "stages": list(self.stages),
            "pairs": [
                {
                    "id": p.id,
                    "status": p.status,
                    "record": p.record,
                    "error": p.error,
                    "seconds": p.seconds,
                    "timings": p.timings,
                    **p.extra,
                }
                for p in self.pairs
            ],
            **self.extra,
        }

    def with_pair(self, status: PairStatus) -> RunRecord:
        """This record with ``status`` in place of the pair's earlier one (a value: nothing is
        written; :meth:`RunStore.record_pair` saves it)."""
        return dataclasses.replace(
            self, pairs=tuple(p for p in self.pairs if p.id != status.id) + (status,)
        )


class RunStore:
    """The one writer of a run folder's ``run.json``: holds the record's current value, and each
    change merges into the file (annotations.store) under its lock.

    :class:`RunRecord` stays a plain value that never writes; whoever keeps the store (a run in
    progress) reads :attr:`record` and so never holds a stale one. A save merges three ways, pairs
    by id, so pairs other processes recorded meanwhile (two ``catenary detect`` on one run) are
    kept and become part of the current record. Changes from several threads are applied one at a
    time.
    """

    KEYED = {"pairs": "id"}

    def __init__(self, record: RunRecord):
        self.folder = record.folder
        self.file = record.folder / RUN_FILE
        self._record = record
        self._changing = threading.RLock()

    @classmethod
    def open(cls, folder: str | Path) -> RunStore:
        """The store of the run in ``folder`` (``run.json`` read strictly, see :func:`open_run`)."""
        return cls(open_run(folder))

    @property
    def record(self) -> RunRecord:
        """The record as this store last read or wrote it, with every change made through it."""
        return self._record

    def save(self, record: RunRecord | None = None) -> RunRecord:
        """Merge ``record`` (default: the current one) into ``run.json`` under its lock; the merged
        record (with the pairs other writers added) becomes the current one and is returned."""
        with self._changing:
            value = self._record if record is None else record
            doc = saving(
                "run file",
                self.file,
                lambda: merged_save(
                    self.file,
                    value.base,
                    value.to_json(),
                    lambda: open_run(self.folder).to_json(),
                    self.KEYED,
                    "run",
                ),
            )
            self._record = _run_from_doc(StrictReader(self.file), doc, self.folder)
            return self._record

    def record_pair(self, status: PairStatus, stages: tuple[str, ...] | None = None) -> RunRecord:
        """Save a pair's status (replacing its earlier one) and, when given, the stages its record
        holds, in one write."""
        with self._changing:
            record = self._record.with_pair(status)
            if stages is not None and stages != record.stages:
                record = dataclasses.replace(record, stages=stages)
            return self.save(record)


def open_run(folder: str | Path) -> RunRecord:
    """Read a run folder's ``run.json`` strictly."""
    folder = Path(folder)
    return _run_from_doc(*read_document(folder / RUN_FILE, RUN_FORMAT, RUN_VERSION, "run"), folder)


_RunPath = TypeVar(
    "_RunPath", str, None
)  # a required path stays a str, an optional one may be None


def _inside_run(reader: StrictReader, folder: Path, value: _RunPath, where: str) -> _RunPath:
    """A path of run.json must stay inside the run folder (as a project file's paths stay in the
    project)."""
    if value is not None:
        try:
            inside_folder(folder, value)
        except InputError:
            raise reader.fail(
                where, f"{value!r} leaves the run folder; every path must stay inside it"
            ) from None
    return value


def _run_from_doc(reader: StrictReader, doc: dict, folder: Path) -> RunRecord:
    pairs = []
    for i, item in enumerate(reader.get(doc, "pairs", "", reader.array)):
        at = f"pairs[{i}]"
        item = reader.obj(item, at)
        status = reader.get(item, "status", at, reader.string)
        if status not in PAIR_STATES:
            raise reader.fail(f"{at}.status", f'must be "done" or "failed", got {status!r}')
        pairs.append(
            PairStatus(
                reader.get(item, "id", at, reader.nonempty_string),
                cast(PairState, status),
                _inside_run(
                    reader,
                    folder,
                    reader.get(item, "record", at, reader.nonempty_string, optional=True),
                    f"{at}.record",
                ),
                reader.get(item, "error", at, reader.string, optional=True),
                reader.get(item, "seconds", at, reader.number, optional=True, default=0.0),
                reader.get(item, "timings", at, reader.obj, optional=True, default={}),
                extra_fields(item, ("id", "status", "record", "error", "seconds", "timings")),
            )
        )
    stages = tuple(
        reader.string(s, f"stages[{i}]")
        for i, s in enumerate(reader.get(doc, "stages", "", reader.array))
    )
    record = RunRecord(
        folder,
        reader.get(doc, "name", "", reader.nonempty_string),
        _inside_run(
            reader, folder, reader.get(doc, "parameters", "", reader.nonempty_string), "parameters"
        ),
        stages,
        tuple(pairs),
        reader.get(doc, "created", "", reader.string, optional=True, default=""),
        extra_fields(
            doc, ("format", "version", "name", "created", "parameters", "stages", "pairs")
        ),
    )
    return dataclasses.replace(record, base=record.to_json())


def run_folder(project: Project, name: str) -> Path:
    check_name(name, "run name")
    for entry in project.runs:
        if entry.name == name:
            return project.path(entry.folder)
    return project.path(f"runs/{name}")


def open_project_run(project: Project, name: str = DEFAULT_RUN) -> RunRecord | None:
    """The project's run ``name``, or None when it was never started."""
    folder = run_folder(project, name)
    return open_run(folder) if (folder / RUN_FILE).is_file() else None
