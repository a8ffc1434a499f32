"""Detection runs of a project: the detector on its pairs, each pair's record saved as it ends.

A run applies the detector with one parameter set to a project's pairs; the
records it keeps (layout and formats) are :mod:`annotations.run_records`, their
scoring :mod:`annotations.run_scoring`. Main call: :func:`run_project` (run pairs
with progress / cancel, save as they finish); the CLI and the GUI both call it.
"""

from __future__ import annotations

import dataclasses
import datetime as _dt
import time
from collections.abc import Callable, Sequence
from pathlib import Path
from typing import Any

from pipeline.errors import Cancelled, CatenaryError, InputError
from pipeline.fileio import file_lock, remove_stale_temps
from pipeline.parameters import Parameters
from pipeline.progress import report, sub_progress

from .project import Project, ProjectStore, RunEntry
from .records import saving
from .run_records import (
    DEFAULT_RUN,
    RUN_FILE,
    PairStatus,
    RunRecord,
    SavedPairRun,
    open_project_run,
    run_folder,
    save_result,
)
from .store import lock_path

Detector = Callable[..., Any]
"""``detector(left_rgb, right_rgb, calibration, params, rectified=..., progress=..., cancel=...)``
returning a PipelineResult (pipeline.run.run_pipeline's signature)."""


def run_project(
    project: Project,
    name: str = DEFAULT_RUN,
    params: Parameters | None = None,
    pair_ids: Sequence[str] | None = None,
    rerun: bool = False,
    progress=None,
    cancel=None,
    on_pair: Callable[[str, Any, Path], None] | None = None,
    detector: Detector | None = None,
) -> RunRecord:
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
    remove_stale_temps(
        project.folder
    )  # what writes killed before their rename left (pairs, truth, runs)
    with file_lock(
        lock_path(folder / RUN_FILE), what="run"
    ):  # one process starts a run, others join it
        record = open_project_run(project, name)
        old = record.base if record is not None else None
        if record is not None and params is not None and record.load_parameters() != params:
            if not rerun:
                raise InputError(
                    f"run {name!r} was made with other parameters "
                    f"({folder / record.parameters}); "
                    "use another run name or rerun it"
                )
            record = None  # new parameters: every pair's old result is void
        if record is None:
            chosen = params or Parameters()
            saving(
                "parameters",
                folder / "parameters.json",
                lambda: chosen.save(folder / "parameters.json"),
            )
            created = _dt.datetime.now(_dt.UTC).isoformat(timespec="seconds")
            record = RunRecord(folder, name, "parameters.json", (), (), created, base=old).saved()
    if name not in {r.name for r in project.runs}:
        rel = folder.relative_to(project.folder).as_posix()
        project = ProjectStore(project).add_run(RunEntry(name, rel, f"{rel}/{record.parameters}"))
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
            if getattr(
                detect, "by_pair_id", False
            ):  # annotations.executor: a worker reads the pair itself
                result = detect(pid, progress=pair_progress, cancel=cancel)
            else:
                left, right = project.load_pair(pid)
                result = detect(
                    left,
                    right,
                    calibration,
                    params,
                    rectified=project.pair(pid).rectified,
                    progress=pair_progress,
                    cancel=cancel,
                )
            saved = result if isinstance(result, SavedPairRun) else save_result(pid, result, folder)
            path, stages, timings = saved.path, saved.stages, saved.timings
            if stages != record.stages:
                record = dataclasses.replace(record, stages=stages)
            if on_pair is not None:
                on_pair(pid, result, folder)
            status = PairStatus(
                pid,
                "done",
                path.relative_to(folder).as_posix(),
                None,
                time.perf_counter() - started,
                timings,
            )
        except Cancelled:
            raise
        except CatenaryError as exc:
            status = PairStatus(pid, "failed", None, str(exc), time.perf_counter() - started)
        record = record.with_pair(status).saved()
    report(progress, 1.0, f"run {name}: {len(record.done())} pair(s) done", cancel)
    return record
