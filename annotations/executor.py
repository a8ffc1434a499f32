"""Project runs with pairs detected in worker processes (issue 15): ``detect --workers N``, the app's Run all.

:func:`run_project_parallel` is :func:`annotations.runs.run_project` (same
records, same parameter rules, same order of run.json updates) with the
pairs' pipelines running ahead in ``workers`` processes. Workers are
``spawn``-ed (no copy of the caller's threads or Qt state) and each one
watches its parent: when the parent is gone, even killed with SIGKILL, the
worker exits within :data:`PARENT_POLL_S` instead of staying behind with
its few hundred MB. Cancelling (the token, Ctrl+C, an error) terminates the
workers at once.

Without ``on_pair`` the workers also save each pair's record
(:func:`annotations.runs.save_pair_run`) and write ``worker_outputs``, so
only small answers cross between processes; with it (the app, which shows
every result) each worker returns its whole :class:`pipeline.run.PipelineResult`.
"""

from __future__ import annotations

import os
import threading
import time
from concurrent.futures import ProcessPoolExecutor
from concurrent.futures import TimeoutError as FutureTimeout
from dataclasses import dataclass
from multiprocessing import get_context
from pathlib import Path
from typing import Any
from collections.abc import Callable, Sequence

from pipeline.parameters import Parameters

from .project import Project
from .runs import DEFAULT_RUN, RunRecord, open_project_run, run_folder, run_project, save_result

PARENT_POLL_S = 0.5
"""How often a worker checks that its parent process is still alive (seconds)."""
_WAIT_S = 0.2


def default_workers(pairs: int) -> int:
    """Worker processes for ``pairs`` pairs: one per CPU core, no more than pairs (1: run in this process)."""
    return max(1, min(os.cpu_count() or 1, pairs))


def worker_pool(workers: int) -> ProcessPoolExecutor:
    """``workers`` spawned processes that end when this process ends, however it ends."""
    return ProcessPoolExecutor(max_workers=workers, mp_context=get_context("spawn"),
                               initializer=_watch_parent, initargs=(os.getpid(),))


def _watch_parent(parent_pid: int) -> None:
    """Worker initializer: a daemon thread ends this process when the parent is no longer its parent."""

    def watch() -> None:
        while os.getppid() == parent_pid:
            time.sleep(PARENT_POLL_S)
        os._exit(1)

    threading.Thread(target=watch, name="catenary-parent-watch", daemon=True).start()


def _detect_pair(folder: str, pair_id: str, run_dir: str, params: Parameters, save: bool,
                 worker_outputs: Callable[[str, Any, Path], None] | None):
    """Worker process: one pair's pipeline; its record saved here (``save``) or the whole result returned."""
    from .project import open_project
    from pipeline.run import run_pipeline

    project = open_project(folder)
    left, right = project.load_pair(pair_id)
    rectified = project.pair(pair_id).rectified
    result = run_pipeline(left, right, project.calibration(), params, rectified=rectified)
    if worker_outputs is not None:
        worker_outputs(pair_id, result, Path(run_dir))
    if not save:
        return result
    return save_result(pair_id, result, Path(run_dir))


@dataclass
class BatchUsage:
    """Wall and CPU seconds of a batch (this process and its finished workers): CPU per wall second shows
    how many cores it kept busy, whatever else the machine was doing."""

    wall_s: float = 0.0
    cpu_s: float = 0.0

    @property
    def cpu_per_wall(self) -> float:
        return self.cpu_s / self.wall_s if self.wall_s > 0 else 0.0


def _cpu_seconds() -> float:
    """CPU seconds of this process and of its children that ended (all threads)."""
    times = os.times()
    return times.user + times.system + times.children_user + times.children_system


def _pending(project: Project, name: str, params: Parameters | None, pair_ids: Sequence[str], rerun: bool):
    """The pairs :func:`run_project` will detect, in its order, and the parameters it will use."""
    existing = open_project_run(project, name)
    existing_params = existing.load_parameters() if existing is not None else None
    keep = existing is not None and (params is None or existing_params == params)
    run_params = params or existing_params or Parameters()
    done = set(existing.done()) if keep and existing is not None else set()
    return [p for p in pair_ids if rerun or p not in done], run_params


def run_project_parallel(project: Project, name: str = DEFAULT_RUN, params: Parameters | None = None,
                         pair_ids: Sequence[str] | None = None, workers: int = 2, rerun: bool = False,
                         progress=None, cancel=None, on_pair: Callable[[str, Any, Path], None] | None = None,
                         worker_outputs: Callable[[str, Any, Path], None] | None = None,
                         usage: BatchUsage | None = None) -> RunRecord:
    """:func:`annotations.runs.run_project` with the pairs detected in ``workers`` worker processes.

    ``on_pair(pair_id, result, run_folder)`` runs here with each pair's whole
    result; ``worker_outputs`` (a module-level function: it is pickled) runs
    in the worker. ``usage`` receives the batch's wall and CPU seconds.
    With ``workers`` 1 everything runs in this process.
    """
    started, cpu = time.perf_counter(), _cpu_seconds()
    pair_ids = list(project.pair_ids) if pair_ids is None else list(pair_ids)
    try:
        if workers <= 1:
            def both(pid, result, folder):
                for call in (worker_outputs, on_pair):
                    if call is not None:
                        call(pid, result, folder)

            return run_project(project, name, params, pair_ids, rerun=rerun, progress=progress, cancel=cancel,
                               on_pair=both if (worker_outputs or on_pair) else None)
        todo, run_params = _pending(project, name, params, pair_ids, rerun)
        folder = str(run_folder(project, name))
        pool = worker_pool(min(workers, max(len(todo), 1)))
        try:
            detector = _WorkerDetector(lambda pid: pool.submit(_detect_pair, str(project.folder), pid, folder,
                                                               run_params, on_pair is None, worker_outputs))
            detector.submit(todo)
            record = run_project(project, name, params, pair_ids, rerun=rerun, progress=progress,
                                 cancel=cancel, on_pair=on_pair, detector=detector)
        except BaseException:
            _terminate(pool)
            raise
        pool.shutdown(wait=True)
        return record
    finally:
        if usage is not None:
            usage.wall_s, usage.cpu_s = time.perf_counter() - started, _cpu_seconds() - cpu


class _WorkerDetector:
    """What :func:`annotations.runs.run_project` calls per pair: waits for its worker (cancel: at once).

    The pairs run_project will ask for are submitted ahead (:meth:`submit`);
    one it asks for anyway is submitted then.
    """

    by_pair_id = True

    def __init__(self, submit_one: Callable[[str], Any]):
        self.submit_one = submit_one
        self.futures: dict[str, Any] = {}

    def submit(self, pair_ids: Sequence[str]) -> None:
        for pid in pair_ids:
            self.futures[pid] = self.submit_one(pid)

    def __call__(self, pair_id: str, progress=None, cancel=None):
        if pair_id not in self.futures:
            self.submit([pair_id])
        future = self.futures.pop(pair_id)
        while True:
            if cancel is not None:
                cancel.raise_if_cancelled()
            try:
                return future.result(timeout=_WAIT_S)
            except FutureTimeout:
                continue


def _terminate(pool: ProcessPoolExecutor) -> None:
    """Stop a pool now: queued pairs dropped, running ones killed (a pipeline run has no point to stop at)."""
    processes = list((getattr(pool, "_processes", None) or {}).values())
    pool.shutdown(wait=False, cancel_futures=True)
    for process in processes:
        process.terminate()
    for process in processes:
        process.join(5)
