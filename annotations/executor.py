"""Where per-pair work runs (issues 15, 20): ``--workers``, ``--scheduler``, ``--cluster``, Run all.

:func:`run_project_parallel` is :func:`annotations.runs.run_project` (same
records, same parameter rules, same order of run.json updates) with the
pairs' pipelines running ahead on an executor: by default a
:class:`LocalExecutor` of ``workers`` processes, or an
:class:`annotations.cluster.DaskExecutor` (a Dask cluster). Both offer
``submit(fn, *args)``, ``result(future, timeout)``, ``worker_cancel()`` (the
token a task polls), ``stop()`` (drop queued work, stop running work) and
``close()``. Local workers are forked from a fork server, a fresh process
(no copy of the caller's threads or Qt state) that imported
:mod:`annotations.worker_start` (the pipeline, scikit-learn, the shipped
model) once, so a worker starts in milliseconds instead of 1.5 s of imports;
where there is no fork server they are ``spawn``-ed. Each worker watches the
process that asked for it: when that is gone, even killed with SIGKILL, the
worker exits within :data:`PARENT_POLL_S` instead of staying behind with its
few hundred MB. Cancelling (the token, Ctrl+C, an
error) stops the workers at once.

Without ``on_pair`` the workers also save each pair's record
(:func:`annotations.run_records.save_result`) and write ``worker_outputs``, so
only small answers cross between processes; with it (the app, which shows
every result) each worker returns its whole :class:`pipeline.run.PipelineResult`.
The client alone writes ``run.json`` (under its lock).
"""

from __future__ import annotations

import os
import threading
import time
from collections.abc import Callable, Iterator, Sequence
from concurrent.futures import ProcessPoolExecutor
from concurrent.futures import TimeoutError as FutureTimeout
from contextlib import AbstractContextManager, contextmanager, nullcontext
from dataclasses import dataclass
from pathlib import Path
from typing import Any, Protocol

from pipeline.errors import InputError
from pipeline.parameters import Parameters
from pipeline.progress import report

from . import worker_server
from .project import Project
from .run_records import DEFAULT_RUN, RunRecord, open_project_run, run_folder, save_result
from .runs import PairOutputs, run_project

PARENT_POLL_S = 0.5
"""How often a worker checks that its parent process is still alive (seconds)."""
_WAIT_S = 0.2


def default_workers(pairs: int) -> int:
    """Worker processes for ``pairs`` pairs: one per CPU core, at most pairs (1: this process)."""
    return max(1, min(os.cpu_count() or 1, pairs))


def worker_pool(workers: int) -> ProcessPoolExecutor:
    """``workers`` worker processes that end when this process ends, however it ends.

    Each gets its share of the cores for OpenCV's threads (depth's tile pool among them), so
    the workers together do not ask for more threads than there are cores.
    """
    return ProcessPoolExecutor(
        max_workers=workers,
        mp_context=worker_server.context(),
        initializer=_start_worker,
        initargs=(os.getpid(), max(1, (os.cpu_count() or 1) // max(workers, 1))),
    )


def _start_worker(client_pid: int, threads: int) -> None:
    """Worker initializer: OpenCV's thread count, and a watch on the client."""
    import cv2

    cv2.setNumThreads(threads)
    _watch_parent(client_pid)


def _alive(pid: int) -> bool:
    try:
        os.kill(pid, 0)
    except ProcessLookupError:
        return False
    except PermissionError:  # the pid is another user's process now: the client is gone
        return False
    return True


def _watch_parent(client_pid: int) -> None:
    """A daemon thread ends this process when the client that asked for it, or its own parent
    (the fork server, or the client itself when spawned), is gone."""
    parent = os.getppid()

    def watch() -> None:
        while os.getppid() == parent and _alive(client_pid):
            time.sleep(PARENT_POLL_S)
        os._exit(1)

    threading.Thread(target=watch, name="catenary-parent-watch", daemon=True).start()


class Executor(Protocol):
    """What runs per-pair tasks: :class:`LocalExecutor` or :class:`.cluster.DaskExecutor`."""

    @property
    def where(self) -> str: ...

    def require_folder(self, folder: str) -> None: ...

    def submit(self, fn: Callable, *args) -> Any: ...

    def result(self, future: Any, timeout: float) -> Any: ...

    def worker_cancel(self) -> Any: ...

    def stop(self) -> None: ...

    def worker_cpu_seconds(self) -> float: ...

    def close(self) -> None: ...


class LocalExecutor:
    """``workers`` spawned processes on this machine that end with it (the default executor)."""

    def __init__(self, workers: int):
        self.where = f"{workers} local worker process(es)"
        self.pool = worker_pool(workers)

    def require_folder(self, folder: str) -> None:
        """Nothing to check: the workers run on this machine."""

    def submit(self, fn: Callable, *args) -> Any:
        return self.pool.submit(fn, *args)

    def result(self, future, timeout: float) -> Any:
        return future.result(timeout=timeout)

    def worker_cancel(self) -> None:
        """None: :meth:`stop` kills the processes (a pipeline run has no point to stop at)."""

    def stop(self) -> None:
        _terminate(self.pool)

    def worker_cpu_seconds(self) -> float:
        """CPU seconds of the live worker processes (Linux /proc; 0 elsewhere: they count in
        this process's children times once :meth:`close` ended them)."""
        ticks = os.sysconf("SC_CLK_TCK") if hasattr(os, "sysconf") else 100
        total = 0.0
        for process in list((getattr(self.pool, "_processes", None) or {}).values()):
            try:
                fields = Path(f"/proc/{process.pid}/stat").read_text().rsplit(")", 1)[1].split()
            except (OSError, IndexError):
                continue
            total += (int(fields[11]) + int(fields[12])) / ticks  # utime, stime (proc(5): 14, 15)
        return total

    def close(self) -> None:
        self.pool.shutdown(wait=True)


def open_executor(scheduler: str | None = None, cluster: str | None = None) -> Executor | None:
    """A Dask executor for ``--scheduler ADDRESS`` or ``--cluster local:N``; None: local workers."""
    from .cluster import DaskExecutor, check_scheduler, local_cluster_size

    if scheduler is not None and cluster is not None:
        raise InputError("give --scheduler or --cluster, not both")
    if scheduler is not None:
        return DaskExecutor(address=check_scheduler(scheduler))
    if cluster is not None:
        return DaskExecutor(local=local_cluster_size(cluster))
    return None


@contextmanager
def closing_executor(executor: Executor | None) -> Iterator[Executor | None]:
    """``executor`` (None: the call's local workers) for a ``with`` block that closes it after."""
    try:
        yield executor
    finally:
        if executor is not None:
            executor.close()


def task_cancel(cancel) -> AbstractContextManager:
    """In a task: its ``worker_cancel()`` token, watched while the block runs (None: no token)."""
    return cancel.watching() if cancel is not None else nullcontext()


def _detect_pair(
    folder: str,
    pair_id: str,
    run_dir: str,
    params: Parameters,
    save: bool,
    worker_outputs: PairOutputs | None,
    cancel=None,
):
    """Worker: one pair's pipeline; its record saved here (``save``) or the result returned."""
    from pipeline.run import run_pipeline

    from .project import open_project

    project = open_project(folder)
    left, right = project.load_pair(pair_id)
    rectified = project.pair(pair_id).rectified
    with task_cancel(cancel) as token:
        result = run_pipeline(
            left, right, project.calibration(), params, rectified=rectified, cancel=token
        )
    if worker_outputs is not None:
        worker_outputs(pair_id, result, Path(run_dir))
    if not save:
        return result
    return save_result(pair_id, result, Path(run_dir))


@dataclass
class BatchUsage:
    """Wall and CPU seconds of a batch (this process and its workers): CPU per wall second
    shows how many cores it kept busy, whatever else the machine was doing."""

    wall_s: float = 0.0
    cpu_s: float = 0.0

    @property
    def cpu_per_wall(self) -> float:
        return self.cpu_s / self.wall_s if self.wall_s > 0 else 0.0


def _cpu_seconds() -> float:
    """CPU seconds of this process and of its children that ended (all threads)."""
    times = os.times()
    return times.user + times.system + times.children_user + times.children_system


def _tree_cpu_seconds() -> float:
    """:func:`_cpu_seconds` plus every live descendant's own and ended children's CPU seconds.

    Each process's time counts once: in itself while it lives, then in the process that reaped
    it. The fork server and the workers forked from it are this process's descendants but not
    its children, so their time never reaches :func:`_cpu_seconds` (Linux /proc; elsewhere only
    :func:`_cpu_seconds`).
    """
    ticks = os.sysconf("SC_CLK_TCK") if hasattr(os, "sysconf") else 100
    children: dict[int, list[int]] = {}
    times: dict[int, int] = {}
    for stat in Path("/proc").glob("[0-9]*/stat"):
        try:
            fields = stat.read_text().rsplit(")", 1)[1].split()
        except (OSError, IndexError):
            continue
        pid = int(stat.parent.name)
        children.setdefault(int(fields[1]), []).append(pid)  # ppid (proc(5): field 4)
        times[pid] = sum(int(f) for f in fields[11:15])  # utime stime cutime cstime (14-17)
    total, todo = 0, list(children.get(os.getpid(), ()))
    while todo:
        pid = todo.pop()
        total += times[pid]
        todo += children.get(pid, ())
    return _cpu_seconds() + total / ticks


def _pending(
    project: Project, name: str, params: Parameters | None, pair_ids: Sequence[str], rerun: bool
):
    """The pairs :func:`run_project` will detect, in its order, and the parameters it will use."""
    existing = open_project_run(project, name)
    existing_params = existing.load_parameters() if existing is not None else None
    keep = existing is not None and (params is None or existing_params == params)
    run_params = params or existing_params or Parameters()
    done = set(existing.done()) if keep and existing is not None else set()
    return [p for p in pair_ids if rerun or p not in done], run_params


def run_project_parallel(
    project: Project,
    name: str = DEFAULT_RUN,
    params: Parameters | None = None,
    pair_ids: Sequence[str] | None = None,
    workers: int = 2,
    rerun: bool = False,
    progress=None,
    cancel=None,
    on_pair: PairOutputs | None = None,
    worker_outputs: PairOutputs | None = None,
    usage: BatchUsage | None = None,
    executor: Executor | None = None,
) -> RunRecord:
    """:func:`annotations.runs.run_project` with the pairs detected on ``executor``.

    ``on_pair(pair_id, result, run_folder)`` runs here with each pair's whole
    result; ``worker_outputs`` (a module-level function: it is pickled) runs
    in the worker. ``usage`` receives the batch's wall and CPU seconds.
    Without ``executor`` the pairs run on ``workers`` local processes (1: in
    this process); a given executor is stopped on cancel, not closed.
    """
    # own workers are counted as descendants; a given executor's workers (maybe on other
    # machines) through the executor
    measure = _cpu_seconds if executor is not None else _tree_cpu_seconds
    started, cpu = time.perf_counter(), measure()
    worker_cpu = executor.worker_cpu_seconds() if executor is not None else 0.0
    pair_ids = list(project.pair_ids) if pair_ids is None else list(pair_ids)
    try:
        if executor is None and workers <= 1:

            def both(pid, result, folder):
                for call in (worker_outputs, on_pair):
                    if call is not None:
                        call(pid, result, folder)

            return run_project(
                project,
                name,
                params,
                pair_ids,
                rerun=rerun,
                progress=progress,
                cancel=cancel,
                on_pair=both if (worker_outputs or on_pair) else None,
            )
        todo, run_params = _pending(project, name, params, pair_ids, rerun)
        folder = str(run_folder(project, name))
        own = executor is None
        runner: Executor = (
            LocalExecutor(min(workers, max(len(todo), 1))) if executor is None else executor
        )
        monotone = _Monotone(progress)
        try:
            runner.require_folder(str(project.folder))
            token = runner.worker_cancel()
            detector = _WorkerDetector(
                runner,
                lambda pid: runner.submit(
                    _detect_pair,
                    str(project.folder),
                    pid,
                    folder,
                    run_params,
                    on_pair is None,
                    worker_outputs,
                    token,
                ),
                len(todo),
                monotone,
            )
            detector.submit(todo)
            record = run_project(
                project,
                name,
                params,
                pair_ids,
                rerun=rerun,
                progress=monotone,
                cancel=cancel,
                on_pair=on_pair,
                detector=detector,
            )
        except BaseException:
            runner.stop()
            raise
        finally:
            if own:
                runner.close()
        return record
    finally:
        if usage is not None:
            usage.wall_s = time.perf_counter() - started
            usage.cpu_s = measure() - cpu
            if executor is not None:
                usage.cpu_s += executor.worker_cpu_seconds() - worker_cpu


class _Monotone:
    """A progress callback that never goes back (pairs finish out of order on several workers)."""

    def __init__(self, progress):
        self.progress, self.fraction = progress, 0.0

    def __call__(self, fraction: float, message: str) -> None:
        self.fraction = max(self.fraction, fraction)
        if self.progress is not None:
            self.progress(self.fraction, message)


class _WorkerDetector:
    """What :func:`annotations.runs.run_project` calls per pair: waits for its worker (or cancel).

    The pairs run_project will ask for are submitted ahead (:meth:`submit`);
    one it asks for anyway is submitted then. While it waits, the share of
    the batch done on every worker goes to ``progress``.
    """

    by_pair_id = True

    def __init__(
        self, executor: Executor, submit_one: Callable[[str], Any], total: int, progress=None
    ):
        self.executor, self.submit_one = executor, submit_one
        self.total, self.progress = max(total, 1), progress
        self.futures: dict[str, Any] = {}
        self.taken = self.reported = 0

    def submit(self, pair_ids: Sequence[str]) -> None:
        for pid in pair_ids:
            self.futures[pid] = self.submit_one(pid)

    def __call__(self, pair_id: str, progress=None, cancel=None):
        if pair_id not in self.futures:
            self.submit([pair_id])
        future = self.futures.pop(pair_id)
        try:
            while True:
                if cancel is not None:
                    cancel.raise_if_cancelled()
                try:
                    return self.executor.result(future, _WAIT_S)
                except FutureTimeout:
                    done = self.taken + sum(f.done() for f in self.futures.values())
                    if done != self.reported:
                        self.reported = done
                        report(
                            self.progress,
                            done / self.total,
                            f"{pair_id}: running ({done}/"
                            f"{self.total} pairs done, {self.executor.where})",
                        )
        finally:
            self.taken += 1


def map_ordered(
    executor: Executor, fn: Callable, tasks: dict[str, tuple], progress=None, cancel=None
) -> dict[str, Any]:
    """``fn(*args, worker_cancel)`` of each task on ``executor``: answers by key, in task order.

    Progress counts the tasks finished on every worker; cancel or an error
    stops them all.
    """
    monotone = _Monotone(progress)
    token = executor.worker_cancel()
    detector = _WorkerDetector(
        executor, lambda key: executor.submit(fn, *tasks[key], token), len(tasks), monotone
    )
    try:
        detector.submit(list(tasks))
        return {key: detector(key, cancel=cancel) for key in tasks}
    except BaseException:
        executor.stop()
        raise


def _terminate(pool: ProcessPoolExecutor) -> None:
    """Stop a pool now: queued pairs dropped, running ones killed (a pipeline has no stop point)."""
    processes = list((getattr(pool, "_processes", None) or {}).values())
    pool.shutdown(wait=False, cancel_futures=True)
    for process in processes:
        process.terminate()
    for process in processes:
        process.join(5)
