"""Detection runs of a project and their scoring: what the CLI and the GUI both call.

A run applies the detector with one parameter set to a project's pairs and
keeps, per pair, what chapter 4's scoring needs: every stage's lines (their
exact pixels and source candidates), every stage's Rejection records and
feature extraction's maps for attribution. Layout::

    runs/<name>/run.json                 format "catenary.run": parameters, stages, per-pair status
    runs/<name>/parameters.json          pipeline.parameters format
    runs/<name>/pairs/<id>.json          format "catenary.run-pair": lines and rejections per stage
    runs/<name>/pairs/<id>.npz           their pixels + edge_map_initial, labels_initial, labels
    runs/<name>/pairs/<id>_lines.png     16-bit ids of the last stage's lines (as `detect --mono`)
    runs/<name>/pairs/<id>_<stage>.png   16-bit ids of each stage's lines, for viewing
    runs/<name>/report/                  written by :func:`annotations.report.write_report`

Main calls: :func:`run_project` (run pairs with progress / cancel, save as
they finish), :func:`evaluate_run` (score a run against the project's truth),
:func:`evaluate_mono` (score a monocular run folder against .mat or mask truth).
"""

from __future__ import annotations

import dataclasses
import datetime as _dt
import functools
import io
import math
import time
import zipfile
import zlib
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any, TypeVar
from collections.abc import Callable, Iterable, Mapping, Sequence

import numpy as np

from pipeline.errors import Cancelled, CatenaryError, FileFormatError, InputError
from pipeline.fileio import (atomic_write_bytes, atomic_write_image, atomic_write_json, file_lock, read_image,
                             remove_stale_temps)
from pipeline.lines import Rejection
from pipeline.parameters import Parameters
from pipeline.progress import report, sub_progress

from .matching import (BSDS_MAX_DIST, DEFAULT_MIN_ON_TRUTH, Detection, detections_from_instance_mask,
                       detections_from_lines, truth_line_masks)
from .metrics import (Comparison, EdgeEvidence, PairEvaluation, PairRun, StageRecord, StageSummary, compare_stages,
                      evaluate_pair, summarise)
from .project import Project, RunEntry, check_name, inside_folder
from .records import StrictReader, extra_fields, read_document, saving
from .store import lock_path, merged_save
from .truth import DEFAULT_TOLERANCE_PX, Truth

RUN_FORMAT = "catenary.run"
RUN_VERSION = 1
PAIR_FORMAT = "catenary.run-pair"
PAIR_VERSION = 2
"""2: lines may carry their verification ``score``, stages the ``threshold`` it was held to (1
still read)."""
RUN_FILE = "run.json"
DEFAULT_RUN = "default"
STAGE_RESULTS = {"2D detection": "detection_2d", "2D verification": "verification_2d",
                 "3D filtering": "filtering_3d", "3D verification": "verification_3d", "merging": "merging",
                 "growing": "growing"}
"""Stage name (``PipelineResult.stage_lines()`` key) -> the PipelineResult field holding its rejections."""
TRUTH_SOURCES = ("project", "synthetic")


NPZ_ERRORS = (ValueError, OSError, EOFError, KeyError, zipfile.BadZipFile, zlib.error)
"""What numpy raises for a truncated or damaged .npz (a write killed before atomic saving, a bad copy)."""


def stage_slug(stage: str) -> str:
    return stage.lower().replace(" ", "_")


# ---------------------------------------------------------------------- a pipeline result as a PairRun
def pair_run_from_result(pair_id: str, result) -> PairRun:
    """What scoring needs of a ``pipeline.run.PipelineResult`` (or ``run_mono``'s result)."""
    features = result.features
    shape = tuple(features.labels.shape[:2])
    stages = []
    scored = stage_scores(result)
    for name, lines in result.stage_lines().items():
        stage_result = getattr(result, STAGE_RESULTS.get(name, ""), None)
        scores, threshold = scored.get(name, ({}, None))
        stages.append(StageRecord(name, detections_from_lines(lines, shape),
                                  tuple(getattr(stage_result, "rejections", ()) or ()), scores, threshold))
    evidence = EdgeEvidence(np.asarray(features.edge_map_initial, bool), np.asarray(features.labels_initial, np.int32),
                            np.asarray(features.labels, np.int32))
    return PairRun(pair_id, shape, tuple(stages), evidence)


def stage_scores(result) -> dict[str, tuple[dict[int, float], float]]:
    """Each stage's lines' verification scores and the threshold that applied (issue 13).

    Lines up to 2D verification carry 2D verification's score; 3D filtering's
    and later ones 3D verification's (2D's when the model has no 3D
    classifier). A merged or grown line takes the lowest score of the
    candidates it was made from (its weakest part). Empty when verification
    was off.
    """
    tables = []
    for kind in ("verification_2d", "verification_3d"):
        v = getattr(result, kind, None)
        if v is not None and v.enabled:
            scores = dict(zip(v.ids.tolist(), v.scores.tolist(), strict=True))
            tables.append((scores, float(v.threshold)))
    if not tables:
        return {}
    out = {}
    for name, lines in result.stage_lines().items():
        table, threshold = tables[0] if name in ("2D detection", "2D verification") else tables[-1]
        scores = {}
        for line in lines:
            known = [table[s] for s in (line.source_ids or (line.id,)) if s in table]
            if known:
                scores[int(line.id)] = float(min(known))
        out[name] = (scores, threshold)
    return out


# ---------------------------------------------------------------------- pair files
def _finite(value: float) -> float | None:
    return float(value) if math.isfinite(value) else None


def save_pair_run(run: PairRun, folder: str | Path, timings: dict | None = None) -> Path:
    """Write a pair's run record (JSON + NPZ + instance PNGs) atomically into ``folder``; returns the JSON."""
    folder = Path(folder)
    check_name(run.pair_id, "pair id")
    h, w = run.shape
    arrays: dict[str, np.ndarray] = {}
    stages = []
    for i, record in enumerate(run.stages):
        arrays[f"s{i}_line_pixels"] = (np.concatenate([d.pixels for d in record.detections])
                                       if record.detections else np.zeros(0, np.int64)).astype(np.int64)
        arrays[f"s{i}_rejection_pixels"] = (np.concatenate([r.pixels for r in record.rejections])
                                            if record.rejections else np.zeros((0, 2), np.int32)).astype(np.int32)
        stages.append({
            "name": record.stage,
            "lines": [{"id": d.id, "source_ids": list(d.source_ids), "pixels": int(d.pixels.size)}
                      | ({"score": record.scores[d.id]} if d.id in record.scores else {})
                      for d in record.detections],
            **({"threshold": record.threshold} if record.threshold is not None else {}),
            "rejections": [{"stage": r.stage, "subject": r.subject, "subject_id": int(r.subject_id), "test": r.test,
                            "measured": _finite(r.measured), "limit": _finite(r.limit), "detail": r.detail,
                            "pixels": int(len(r.pixels))} for r in record.rejections]})
    if run.evidence is not None:
        arrays["edge_map_initial"] = np.asarray(run.evidence.edge_map_initial, bool)
        arrays["labels_initial"] = np.asarray(run.evidence.labels_initial, np.int32)
        arrays["labels"] = np.asarray(run.evidence.labels, np.int32)
    buffer = io.BytesIO()
    np.savez_compressed(buffer, allow_pickle=False, **arrays)
    npz = folder / f"{run.pair_id}.npz"
    saving("run arrays", npz, lambda: atomic_write_bytes(npz, buffer.getvalue()))
    for record in run.stages:
        png = folder / f"{run.pair_id}_{stage_slug(record.stage)}.png"
        saving("stage lines image", png, functools.partial(atomic_write_image, png, _instances(record, run.shape)))
    if run.stages:
        final = folder / f"{run.pair_id}_lines.png"
        saving("lines image", final, lambda: atomic_write_image(final, _instances(run.stages[-1], run.shape)))
    doc = {"format": PAIR_FORMAT, "version": PAIR_VERSION, "pair": run.pair_id, "image_size": [w, h],
           "arrays": npz.name, "evidence": run.evidence is not None, "stages": stages, "timings": timings or {}}
    path = folder / f"{run.pair_id}.json"
    saving("run record", path, lambda: atomic_write_json(path, doc))
    return path


@dataclass(frozen=True)
class SavedPairRun:
    """A pair's record already saved by :func:`save_pair_run` elsewhere (an annotations.executor worker)."""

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
    """Read a pair's run record strictly (the JSON and its NPZ); errors name file, field and problem."""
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
        threshold = reader.get(item, "threshold", at, lambda v, w: _fraction(reader, v, w), optional=True)
        for j, line in enumerate(reader.get(item, "lines", at, reader.array)):
            lat = f"{at}.lines[{j}]"
            line = reader.obj(line, lat)
            n = reader.get(line, "pixels", lat, reader.integer)
            if n < 0 or start + n > len(pixels):
                raise reader.fail(f"{lat}.pixels", f"{n} pixels do not fit the {len(pixels)} stored for the stage")
            chunk = pixels[start:start + n]
            if n and (chunk.min() < 0 or chunk.max() >= w * h):
                raise reader.fail(f"{lat}.pixels", f"pixels lie outside the {w}x{h} image")
            sources = tuple(reader.integer(s, f"{lat}.source_ids[{k}]")
                            for k, s in enumerate(reader.get(line, "source_ids", lat, reader.array)))
            detections.append(Detection(reader.get(line, "id", lat, reader.integer), chunk, sources))
            score = reader.get(line, "score", lat, lambda v, w: _fraction(reader, v, w), optional=True)
            if score is not None:
                scores[detections[-1].id] = score
            start += n
        if start != len(pixels):
            raise reader.fail(f"{at}.lines", f"the lines hold {start} pixels, the arrays file {len(pixels)}")
        rejections, start = [], 0
        for j, rec in enumerate(reader.get(item, "rejections", at, reader.array)):
            rat = f"{at}.rejections[{j}]"
            rec = reader.obj(rec, rat)
            n = reader.get(rec, "pixels", rat, reader.integer)
            if n < 0 or start + n > len(rpixels):
                raise reader.fail(f"{rat}.pixels", f"{n} pixels do not fit the {len(rpixels)} stored for the stage")
            rejections.append(Rejection(
                reader.get(rec, "stage", rat, reader.string), reader.get(rec, "subject", rat, reader.string),
                reader.get(rec, "subject_id", rat, reader.integer), reader.get(rec, "test", rat, reader.string),
                reader.get(rec, "measured", rat, reader.number, optional=True, default=math.nan),
                reader.get(rec, "limit", rat, reader.number, optional=True, default=math.nan),
                rpixels[start:start + n], reader.get(rec, "detail", rat, reader.string, optional=True, default="")))
            start += n
        if start != len(rpixels):
            raise reader.fail(f"{at}.rejections", f"the records hold {start} pixels, the arrays file {len(rpixels)}")
        stages.append(StageRecord(name, tuple(detections), tuple(rejections), scores, threshold))
    evidence = None
    if reader.get(doc, "evidence", "", reader.boolean, optional=True, default=False):
        maps = [_array(npz, arrays, k, 2) for k in ("edge_map_initial", "labels_initial", "labels")]
        for k, m in zip(("edge_map_initial", "labels_initial", "labels"), maps, strict=True):
            if m.shape != (h, w):
                raise npz.fail(k, f"is {m.shape[1]}x{m.shape[0]}, the record says {w}x{h}")
        evidence = EdgeEvidence(maps[0].astype(bool), maps[1].astype(np.int32), maps[2].astype(np.int32))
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
    status: str  # "done" or "failed"
    record: str | None  # relative to the run folder
    error: str | None = None
    seconds: float = 0.0
    timings: dict = field(default_factory=dict, compare=False)
    extra: dict = field(default_factory=dict, compare=False, repr=False)


@dataclass(frozen=True)
class RunRecord:
    """A run folder's ``run.json``."""

    folder: Path
    name: str
    parameters: str
    stages: tuple[str, ...]
    pairs: tuple[PairStatus, ...]
    created: str = ""
    extra: dict = field(default_factory=dict, compare=False, repr=False)
    base: dict | None = field(default=None, compare=False, repr=False)
    """``run.json`` as this value last read or wrote it: what a save merges against (annotations.store)."""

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
        return {"format": RUN_FORMAT, "version": RUN_VERSION, "name": self.name, "created": self.created,
                "parameters": self.parameters, "stages": list(self.stages),
                "pairs": [{"id": p.id, "status": p.status, "record": p.record, "error": p.error,
                           "seconds": p.seconds, "timings": p.timings, **p.extra} for p in self.pairs],
                **self.extra}

    def save(self) -> Path:
        """Merge into ``run.json`` under its lock: pairs other writers recorded meanwhile are kept."""
        self.saved()
        return self.folder / RUN_FILE

    def saved(self) -> RunRecord:
        """:meth:`save` and return the record as written (with the pairs other processes added)."""
        path = self.folder / RUN_FILE
        doc = saving("run file", path, lambda: merged_save(
            path, self.base, self.to_json(), lambda: open_run(self.folder).to_json(), {"pairs": "id"}, "run"))
        return _run_from_doc(StrictReader(path), doc, self.folder)

    def with_pair(self, status: PairStatus) -> RunRecord:
        return dataclasses.replace(self, pairs=tuple(p for p in self.pairs if p.id != status.id) + (status,))


def open_run(folder: str | Path) -> RunRecord:
    """Read a run folder's ``run.json`` strictly."""
    folder = Path(folder)
    return _run_from_doc(*read_document(folder / RUN_FILE, RUN_FORMAT, RUN_VERSION, "run"), folder)


_RunPath = TypeVar("_RunPath", str, None)  # a required path stays a str, an optional one may be None


def _inside_run(reader: StrictReader, folder: Path, value: _RunPath, where: str) -> _RunPath:
    """A path of run.json must stay inside the run folder (as a project file's paths stay in the project)."""
    if value is not None:
        try:
            inside_folder(folder, value)
        except InputError:
            raise reader.fail(where, f"{value!r} leaves the run folder; every path must stay inside it") from None
    return value


def _run_from_doc(reader: StrictReader, doc: dict, folder: Path) -> RunRecord:
    pairs = []
    for i, item in enumerate(reader.get(doc, "pairs", "", reader.array)):
        at = f"pairs[{i}]"
        item = reader.obj(item, at)
        status = reader.get(item, "status", at, reader.string)
        if status not in ("done", "failed"):
            raise reader.fail(f"{at}.status", f"must be \"done\" or \"failed\", got {status!r}")
        pairs.append(PairStatus(reader.get(item, "id", at, reader.nonempty_string), status,
                                _inside_run(reader, folder, reader.get(item, "record", at, reader.nonempty_string,
                                                                       optional=True), f"{at}.record"),
                                reader.get(item, "error", at, reader.string, optional=True),
                                reader.get(item, "seconds", at, reader.number, optional=True, default=0.0),
                                reader.get(item, "timings", at, reader.obj, optional=True, default={}),
                                extra_fields(item, ("id", "status", "record", "error", "seconds", "timings"))))
    stages = tuple(reader.string(s, f"stages[{i}]") for i, s in enumerate(reader.get(doc, "stages", "", reader.array)))
    record = RunRecord(folder, reader.get(doc, "name", "", reader.nonempty_string),
                       _inside_run(reader, folder, reader.get(doc, "parameters", "", reader.nonempty_string),
                                   "parameters"), stages, tuple(pairs),
                       reader.get(doc, "created", "", reader.string, optional=True, default=""),
                       extra_fields(doc, ("format", "version", "name", "created", "parameters", "stages",
                                          "pairs")))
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


# ---------------------------------------------------------------------- running
Detector = Callable[..., Any]
"""``detector(left_rgb, right_rgb, calibration, params, rectified=..., progress=..., cancel=...)``
returning a PipelineResult (pipeline.run.run_pipeline's signature)."""


def run_project(project: Project, name: str = DEFAULT_RUN, params: Parameters | None = None,
                pair_ids: Sequence[str] | None = None, rerun: bool = False, progress=None, cancel=None,
                on_pair: Callable[[str, Any, Path], None] | None = None,
                detector: Detector | None = None) -> RunRecord:
    """Run the detector on the project's pairs and save each pair's record as it finishes.

    ``params``: the parameter set (TABLE 7 defaults for a new run; an existing
    run keeps its own and refuses a different set unless ``rerun``).
    ``pair_ids``: the pairs to run (all by default); pairs already done are
    skipped unless ``rerun``. A pair whose input is bad (a CatenaryError) is
    recorded as failed and the run goes on; Cancelled stops after saving the
    pairs done. ``on_pair(pair_id, result, run_folder)`` lets a caller write
    more outputs of each pipeline result (``catenary detect --project``).
    A ``detector`` with ``by_pair_id`` true is called with the pair id
    instead of the images and may return a :class:`SavedPairRun` instead of
    a result (annotations.executor's worker processes read and save the
    pair themselves).
    """
    if detector is None:
        from pipeline.run import run_pipeline
        detect: Detector = run_pipeline
    else:
        detect = detector
    folder = run_folder(project, name)
    remove_stale_temps(project.folder)  # what writes killed before their rename left (pairs, truth, runs)
    with file_lock(lock_path(folder / RUN_FILE), what="run"):  # one process starts a run, others join it
        record = open_project_run(project, name)
        old = record.base if record is not None else None
        if record is not None and params is not None and record.load_parameters() != params:
            if not rerun:
                raise InputError(f"run {name!r} was made with other parameters "
                                 f"({folder / record.parameters}); "
                                 "use another run name or rerun it")
            record = None  # new parameters: every pair's old result is void
        if record is None:
            chosen = params or Parameters()
            saving("parameters", folder / "parameters.json", lambda: chosen.save(folder / "parameters.json"))
            created = _dt.datetime.now(_dt.UTC).isoformat(timespec="seconds")
            record = RunRecord(folder, name, "parameters.json", (), (), created, base=old).saved()
    if name not in {r.name for r in project.runs}:
        rel = folder.relative_to(project.folder).as_posix()
        project = project.with_run(RunEntry(name, rel, f"{rel}/{record.parameters}"))
    params = record.load_parameters()
    wanted = list(pair_ids) if pair_ids is not None else list(project.pair_ids)
    for pid in wanted:
        project.pair(pid)
    todo = [p for p in wanted if rerun or p not in record.done()]
    calibration = project.calibration() if todo else None
    for i, pid in enumerate(todo):
        report(progress, i / max(len(todo), 1), f"{pid}: detecting", cancel)
        started = time.perf_counter()
        try:
            pair_progress = sub_progress(progress, i / len(todo), (i + 1) / len(todo))
            if getattr(detect, "by_pair_id", False):  # annotations.executor: a worker reads the pair itself
                result = detect(pid, progress=pair_progress, cancel=cancel)
            else:
                left, right = project.load_pair(pid)
                result = detect(left, right, calibration, params, rectified=project.pair(pid).rectified,
                                  progress=pair_progress, cancel=cancel)
            saved = result if isinstance(result, SavedPairRun) else save_result(pid, result, folder)
            path, stages, timings = saved.path, saved.stages, saved.timings
            if stages != record.stages:
                record = dataclasses.replace(record, stages=stages)
            if on_pair is not None:
                on_pair(pid, result, folder)
            status = PairStatus(pid, "done", path.relative_to(folder).as_posix(), None,
                                time.perf_counter() - started, timings)
        except Cancelled:
            raise
        except CatenaryError as exc:
            status = PairStatus(pid, "failed", None, str(exc), time.perf_counter() - started)
        record = record.with_pair(status).saved()
    report(progress, 1.0, f"run {name}: {len(record.done())} pair(s) done", cancel)
    return record


# ---------------------------------------------------------------------- scoring
@dataclass(frozen=True)
class Evaluation:
    """A scored run: per-image evaluations, per-stage summaries, TABLE 6 and the settings used."""

    title: str
    evaluations: tuple[PairEvaluation, ...]
    summaries: tuple[StageSummary, ...]
    comparisons: tuple[Comparison, ...]
    settings: dict
    skipped: tuple[tuple[str, str], ...] = ()  # (pair id, why)
    truths: dict = field(default_factory=dict, compare=False, repr=False)
    """The project truth each pair was scored against, by pair id (depth scoring reuses it)."""


def score(title: str, items: Iterable[tuple[PairRun, Truth | np.ndarray | Mapping[int, np.ndarray]]], tolerance_px: int = DEFAULT_TOLERANCE_PX,
          min_on_truth: float = DEFAULT_MIN_ON_TRUTH, max_dist: float = BSDS_MAX_DIST, pixel_method: str = "bipartite",
          truth_source: str = "project", skipped: Sequence[tuple[str, str]] = ()) -> Evaluation:
    """Evaluate (run, truth) pairs and summarise them."""
    evaluations = tuple(evaluate_pair(run, truth, tolerance_px, min_on_truth, max_dist, pixel_method)
                        for run, truth in items)
    if not evaluations:
        raise InputError(f"{title}: no pair to score")
    stages = evaluations[0].stages
    odd = [e.pair_id for e in evaluations if e.stages != stages]
    if odd:
        raise InputError(f"{title}: pairs {', '.join(odd)} have other stages than {', '.join(stages)}")
    summaries = summarise(evaluations)
    settings = {"tolerance_px": int(tolerance_px), "min_on_truth": float(min_on_truth), "max_dist": float(max_dist),
                "pixel_method": pixel_method, "truth": truth_source}
    return Evaluation(title, evaluations, summaries, compare_stages(summaries), settings, tuple(skipped))


def read_truth_arrays(path: Path, keys: Sequence[str]) -> tuple[np.ndarray, ...]:
    """Arrays ``keys`` of a generator truth file (``synthetic/<id>_truth.npz``), read strictly."""
    try:
        with np.load(path, allow_pickle=False) as data:
            for key in keys:
                if key not in data.files:
                    raise FileFormatError(path, "missing", key)
            return tuple(np.asarray(data[key]) for key in keys)
    except NPZ_ERRORS as exc:
        raise FileFormatError(path, f"not a readable .npz file ({exc})") from None


def synthetic_truth(project: Project, pair_id: str) -> np.ndarray:
    """The generator's exact left instance mask of a synthetic pair (``synthetic/<id>_truth.npz``)."""
    path = project.path(f"synthetic/{pair_id}_truth.npz")
    if not path.is_file():
        raise InputError(f"{path}: no generator truth for pair {pair_id} (not a synthetic pair)")
    return read_truth_arrays(path, ("instance_left",))[0].astype(np.uint16)


PairSource = Callable[[str], tuple[np.ndarray, dict, PairRun]]
"""``source(pair_id) -> (left RGB, {line id: bool mask}, PairRun)``: what a report draws for a pair."""


def _project_truth(project: Project, pair_id: str, truth_source: str,
                   loaded: dict | None = None) -> dict[int, np.ndarray]:
    """The pair's true line masks; the project truth read is kept in ``loaded`` when given."""
    if truth_source == "synthetic":
        return truth_line_masks(synthetic_truth(project, pair_id))
    truth = project.load_truth(pair_id)
    if truth is None:
        raise InputError(f"pair {pair_id} has no ground truth")
    if loaded is not None:
        loaded[pair_id] = truth
    return truth.line_masks()


def project_pair_source(project: Project, name: str = DEFAULT_RUN, truth_source: str = "project") -> PairSource:
    """The pair source of a project run, for :func:`annotations.report.write_report`."""
    record = open_project_run(project, name)
    if record is None:
        raise InputError(f"project {project.name!r} has no run {name!r}")
    return lambda pid: (project.load_pair(pid)[0], _project_truth(project, pid, truth_source), record.load_pair(pid))


def evaluate_run(project: Project, name: str = DEFAULT_RUN, pair_ids: Sequence[str] | None = None,
                 tolerance_px: int = DEFAULT_TOLERANCE_PX, min_on_truth: float = DEFAULT_MIN_ON_TRUTH,
                 max_dist: float = BSDS_MAX_DIST, pixel_method: str = "bipartite", truth_source: str = "project",
                 skip_missing: bool = False, progress=None, cancel=None) -> Evaluation:
    """Score run ``name`` of ``project`` against the project's truth (or the generator's, ``truth_source="synthetic"``).

    Pairs without truth, or without a result in the run, are an error that
    lists them, unless ``skip_missing`` (then they are listed in ``skipped``).
    """
    if truth_source not in TRUTH_SOURCES:
        raise InputError(f"truth source must be one of {', '.join(TRUTH_SOURCES)}, got {truth_source!r}")
    record = open_project_run(project, name)
    if record is None:
        raise InputError(f"project {project.name!r} has no run {name!r} yet (run the detector first)")
    wanted = list(pair_ids) if pair_ids is not None else list(project.pair_ids)
    if truth_source == "project":
        without = set(project.pairs_without_truth())
        no_truth = [p for p in wanted if p in without]
    else:
        no_truth = [p for p in wanted if not project.path(f"synthetic/{p}_truth.npz").is_file()]
    no_result = [p for p in wanted if p not in record.done()]
    if (no_truth or no_result) and not skip_missing:
        parts = []
        if no_truth:
            parts.append(f"pairs without ground truth: {', '.join(no_truth)}")
        if no_result:
            failed = [f"{p} ({status.error})" for p in no_result if (status := record.status(p))]
            missing = [p for p in no_result if not record.status(p)]
            if failed:
                parts.append(f"pairs the run failed on: {', '.join(failed)}")
            if missing:
                parts.append(f"pairs not run yet: {', '.join(missing)}")
        raise InputError(f"cannot score run {name!r} of {project.folder}: " + "; ".join(parts))
    skipped = [(p, "no ground truth") for p in no_truth] + [(p, "no result in the run") for p in no_result
                                                             if p not in no_truth]
    usable = [p for p in wanted if p not in no_truth and p not in no_result]
    items: list[tuple[PairRun, dict[int, np.ndarray]]] = []
    truths: dict[str, Truth] = {}
    for i, pid in enumerate(usable):
        report(progress, i / max(len(usable), 1), f"{pid}: scoring", cancel)
        items.append((record.load_pair(pid), _project_truth(project, pid, truth_source, truths)))
    evaluation = dataclasses.replace(score(f"{project.name} / run {name}", items, tolerance_px, min_on_truth,
                                           max_dist, pixel_method, truth_source, skipped), truths=truths)
    report(progress, 1.0, "scored", cancel)
    return evaluation


# ---------------------------------------------------------------------- monocular
IMAGE_SUFFIXES = (".jpg", ".jpeg", ".png", ".bmp", ".tif", ".tiff")


MONO_OUTPUT_SUFFIXES = ("_lines", "_overlay")
"""``catenary detect --mono`` writes ``<name>_lines.png`` and ``<name>_overlay.png`` beside ``<name>_lines.json``."""


def is_mono_output(path: Path) -> bool:
    """Whether ``path`` is an image ``catenary detect --mono`` wrote (its ``<name>_lines.json`` is beside it)."""
    for suffix in MONO_OUTPUT_SUFFIXES:
        if path.suffix.lower() == ".png" and path.stem.endswith(suffix):
            return (path.parent / f"{path.stem[:-len(suffix)]}_lines.json").is_file()
    return False


def mono_images(folder: str | Path) -> dict[str, Path]:
    """Images of a folder by name (file stem), sorted; ``catenary detect --mono`` outputs are not images."""
    folder = Path(folder)
    if not folder.is_dir():
        raise InputError(f"{folder}: no such image folder")
    files = [p for p in sorted(folder.iterdir()) if p.suffix.lower() in IMAGE_SUFFIXES and p.is_file()]
    images: dict[str, Path] = {}
    outputs = 0
    for path in files:
        if is_mono_output(path):
            outputs += 1
        elif path.stem in images:
            raise InputError(f"{folder}: {images[path.stem].name} and {path.name} have the same name; "
                             "results and ground truth are matched by name, keep one of them")
        else:
            images[path.stem] = path
    if not images:
        if outputs:
            raise InputError(f"{folder} holds `catenary detect --mono` results but no images: give the "
                             "photographs' folder as --images and this one as --pred")
        raise InputError(f"{folder}: no images ({', '.join(IMAGE_SUFFIXES)})")
    return images


def _names(names: Sequence[str], limit: int = 8) -> str:
    """A list of names for a message: the first ``limit`` and how many more."""
    shown = ", ".join(names[:limit])
    return shown + (f" and {len(names) - limit} more" if len(names) > limit else "")


def mono_truth_path(gt_folder: Path, name: str, fmt: str) -> Path:
    return gt_folder / (f"{name}.mat" if fmt == "bsds" else f"{name}.png")


def load_mono_truth(path: Path, fmt: str) -> np.ndarray:
    """16-bit instance ids of a monocular truth file: BSDS .mat boundaries or a mask PNG (binary: by components)."""
    from .formats import import_bsds_mat, import_mask_png

    truth = import_bsds_mat(path) if fmt == "bsds" else import_mask_png(path)
    return truth.instance_mask()


def mono_prediction(pred_folder: Path, name: str) -> PairRun:
    """A monocular run's lines of one image: ``<name>_lines.png`` (16-bit ids, one detection per id)."""
    path = pred_folder / f"{name}_lines.png"
    image = read_image(path, "unchanged")
    if image.ndim != 2:
        raise FileFormatError(path, f"must be a one-channel instance image, has {image.shape[2]} channels")
    return PairRun(name, image.shape, (StageRecord("2D detection", detections_from_instance_mask(image)),))


def mono_pair_source(images_folder: str | Path, gt_folder: str | Path, fmt: str,
                     pred_folder: str | Path) -> PairSource:
    """The pair source of a monocular run folder (``<name>_lines.png`` or saved run records)."""
    images = mono_images(images_folder)
    pred, gt = Path(pred_folder), Path(gt_folder)

    def source(name: str):
        truth = truth_line_masks(load_mono_truth(mono_truth_path(gt, name, fmt), fmt))
        return read_image(images[name]), truth, _mono_run(pred, name)
    return source


def _check_truth_size(path: Path, truth: np.ndarray, shape: tuple[int, int], what: str) -> None:
    if tuple(truth.shape[:2]) != tuple(shape[:2]):
        raise InputError(f"{path}: the ground truth is {truth.shape[1]}x{truth.shape[0]} px, {what} "
                         f"{shape[1]}x{shape[0]} px (the ground truth of another image?)")


def _mono_run(pred: Path, name: str) -> PairRun:
    record = pred / "pairs" / f"{name}.json"
    return load_pair_run(record) if record.is_file() else mono_prediction(pred, name)


def evaluate_mono(images_folder: str | Path, gt_folder: str | Path, fmt: str = "bsds",
                  pred_folder: str | Path | None = None, out_folder: str | Path | None = None,
                  params: Parameters | None = None, tolerance_px: int = DEFAULT_TOLERANCE_PX,
                  min_on_truth: float = DEFAULT_MIN_ON_TRUTH, max_dist: float = BSDS_MAX_DIST,
                  pixel_method: str = "bipartite", skip_missing: bool = False, progress=None,
                  cancel=None) -> Evaluation:
    """Score monocular detections of the images in ``images_folder`` against ``gt_folder``.

    ``fmt``: ``"bsds"`` (``<name>.mat``, PLD-UAV) or ``"mask"`` (``<name>.png``).
    With ``pred_folder`` the lines are read from there: ``pairs/<name>.json``
    run records when present, else ``<name>_lines.png`` (16-bit ids, as
    ``catenary detect --mono`` writes). Without it the 2D pipeline
    (``pipeline.run.run_mono``) runs on each image and its records are saved
    under ``out_folder/pairs/`` (which then serves as the prediction folder),
    with feature maps and rejections, so attribution works.
    """
    if fmt not in ("bsds", "mask"):
        raise InputError(f"truth format must be bsds or mask, got {fmt!r}")
    images = mono_images(images_folder)
    gt_folder = Path(gt_folder)
    if not gt_folder.is_dir():
        raise InputError(f"{gt_folder}: no such ground-truth folder")
    if pred_folder is None and out_folder is None:
        raise InputError("evaluate_mono needs a prediction folder or an output folder to run the detector into")
    pred = Path(pred_folder) if pred_folder is not None else None
    if pred is not None and not pred.is_dir():
        raise InputError(f"{pred}: no such prediction folder")
    no_truth = [n for n in images if not mono_truth_path(gt_folder, n, fmt).is_file()]
    no_pred = [n for n in images if pred is not None and not (pred / f"{n}_lines.png").is_file()
               and not (pred / "pairs" / f"{n}.json").is_file()]
    if (no_truth or no_pred) and not skip_missing:
        parts = []
        if no_truth:
            wanted = mono_truth_path(gt_folder, "NAME", fmt).name
            parts.append(f"images without ground truth in {gt_folder} (expected {wanted} for image NAME): "
                         f"{_names(no_truth)}")
            if len(no_truth) == len(images):
                found = sorted(p.name for p in gt_folder.iterdir() if p.is_file())
                parts[-1] += (f"; the folder holds {_names(found, 4)}" if found else "; the folder is empty")
        if no_pred:
            parts.append(f"images without <name>_lines.png in {pred}: {_names(no_pred)}")
        raise InputError("; ".join(parts) + " (or pass --skip-missing)")
    names = [n for n in images if n not in no_truth and n not in no_pred]
    detect: Detector | None = None
    if pred is None:
        from pipeline.run import run_mono
        detect = run_mono
        params = params or Parameters()
        assert out_folder is not None  # checked above
        pred = Path(out_folder)
        saving("parameters", pred / "parameters.json", lambda: params.save(pred / "parameters.json"))
    items = []
    for i, name in enumerate(names):
        report(progress, i / max(len(names), 1), name, cancel)
        truth_path = mono_truth_path(gt_folder, name, fmt)
        truth = load_mono_truth(truth_path, fmt)
        if detect is not None:
            check_name(name, "image name")
            rgb = read_image(images[name])
            _check_truth_size(truth_path, truth, rgb.shape[:2], images[name].name)
            result = detect(rgb, params,
                            progress=sub_progress(progress, i / len(names), (i + 1) / len(names)), cancel=cancel)
            save_pair_run(pair_run_from_result(name, result), pred / "pairs",
                          {k: float(v) for k, v in getattr(result, "timings", {}).items()})
        run = _mono_run(pred, name)
        _check_truth_size(truth_path, truth, run.shape, f"the lines of {name} in {pred}")
        items.append((run, truth))
    skipped = [(n, "no ground truth") for n in no_truth] + [(n, "no prediction") for n in no_pred if n not in no_truth]
    evaluation = score(f"monocular {Path(images_folder).name}", items, tolerance_px, min_on_truth, max_dist,
                       pixel_method, fmt, skipped)
    report(progress, 1.0, "scored", cancel)
    return evaluation
