"""Per-pair work on a Dask distributed cluster (issue 20): ``--scheduler``, ``--cluster local:N``.

:class:`DaskExecutor` is the :class:`annotations.executor.LocalExecutor`
interface over a ``distributed.Client``: the same worker functions run on the
cluster's workers, which read the pairs from the project folder and write each
pair's record there themselves (a shared filesystem, the same path on every
machine); only small answers come back and the client alone writes
``run.json``. Dask reschedules the tasks of a worker that dies on the others
(``distributed.scheduler.allowed-failures``); a pair that killed that many
workers is recorded as failed. Stopping cancels every task: queued ones are
dropped and running ones see a ``distributed.Event`` through the pipeline's
cancel token and stop at the next check.

``dask[distributed]`` is the optional extra ``catenary[cluster]``: this
module imports it only when a cluster is asked for.
"""

from __future__ import annotations

import logging
import re
import threading
import uuid
from collections.abc import Callable, Iterator
from contextlib import contextmanager
from typing import Any, Self

from pipeline.errors import Cancelled, CatenaryError, InputError

MAX_LOCAL_WORKERS = 64
CONNECT_TIMEOUT_S = 10.0
CANCEL_POLL_S = 0.5
"""How long a task's watcher waits on the scheduler's cancel event per call (seconds)."""
LOCAL_CLUSTER_CONFIG = {
    # Dask's MALLOC_TRIM_THRESHOLD_=65536 for worker processes made a pair's pipeline ~1.6x slower
    # (0.85 s against 0.55 s warm, 320x180): None leaves it unset
    "distributed.nanny.pre-spawn-environ.MALLOC_TRIM_THRESHOLD_": None,
    # no statistical profiler sampling the pipeline's thread every 10 ms (nobody reads it)
    "distributed.worker.profile.enabled": False,
}
"""Dask settings of the LocalCluster ``--cluster local:N`` starts (README: the same for workers)."""
_SCHEDULER = re.compile(r"(tcp|tls|ws|wss)://[^\s/:]+(:\d+)?")
_LOCAL = re.compile(r"local:(\d+)")
EXTRA_MISSING = (
    "the cluster executor needs the optional extra: pip install 'catenary[cluster]' "
    "(dask[distributed])"
)


def _distributed():
    try:
        import distributed
    except ImportError:
        raise InputError(EXTRA_MISSING) from None
    return distributed


def check_scheduler(address: str) -> str:
    """``address`` when it reads as a scheduler address (``tcp://HOST:8786``), else InputError."""
    if not _SCHEDULER.fullmatch(address):
        raise InputError(
            f"--scheduler {address!r}: give the Dask scheduler's address, e.g. tcp://HOST:8786"
        )
    return address


def local_cluster_size(spec: str) -> int:
    """N of ``local:N`` (a LocalCluster of N worker processes), else InputError."""
    match = _LOCAL.fullmatch(spec)
    if match is None or not 1 <= int(match.group(1)) <= MAX_LOCAL_WORKERS:
        raise InputError(
            f"--cluster {spec!r}: give local:N with N worker processes in 1..{MAX_LOCAL_WORKERS}"
        )
    return int(match.group(1))


class ClusterCancel:
    """The pipeline's cancel token in a task: set when the client cancels (a ``distributed.Event``).

    While :meth:`watching` runs, a thread of the task waits on the scheduler's
    event, so the pipeline's checks (depth checks once per disparity) read a
    local flag and never wait for the network.
    """

    def __init__(self, name: str):
        self.name = name
        self._flag = threading.Event()

    def __getstate__(self) -> dict:
        return {"name": self.name}

    def __setstate__(self, state: dict) -> None:
        self.name = state["name"]
        self._flag = threading.Event()

    @contextmanager
    def watching(self) -> Iterator[ClusterCancel]:
        """In the task's thread (where the worker's client is known): watch the event meanwhile."""
        distributed = _distributed()
        event = distributed.Event(self.name, client=distributed.get_client())
        done = threading.Event()

        def watch() -> None:
            while not done.is_set():
                if event.wait(timeout=CANCEL_POLL_S):
                    self._flag.set()
                    return

        threading.Thread(target=watch, name="catenary-cancel-watch", daemon=True).start()
        try:
            yield self
        finally:
            done.set()

    @property
    def cancelled(self) -> bool:
        return self._flag.is_set()

    def raise_if_cancelled(self) -> None:
        if self.cancelled:
            raise Cancelled()


def _worker_cpu_seconds() -> float:
    """On a worker: CPU seconds of its process and its ended children (what it spent on tasks)."""
    import os

    times = os.times()
    return times.user + times.system + times.children_user + times.children_system


class DaskExecutor:
    """Tasks on a Dask cluster: an existing scheduler (``address``) or a ``local`` LocalCluster."""

    def __init__(self, address: str | None = None, local: int | None = None):
        if (address is None) == (local is None):
            raise InputError("give a scheduler address or a local cluster size (one of them)")
        distributed = _distributed()
        self.cluster = None
        if local is not None:
            import dask

            with dask.config.set(LOCAL_CLUSTER_CONFIG):
                self.cluster = distributed.LocalCluster(
                    n_workers=local,
                    threads_per_worker=1,
                    processes=True,
                    dashboard_address="127.0.0.1:0",
                    silence_logs=logging.CRITICAL,
                )
            address = self.cluster.scheduler_address
        try:
            self.client = distributed.Client(
                address, timeout=CONNECT_TIMEOUT_S, set_as_default=False
            )
            self.client.wait_for_workers(1, timeout=CONNECT_TIMEOUT_S)
        except (OSError, TimeoutError) as exc:
            self._close_cluster()
            raise InputError(
                f"cannot reach a Dask scheduler with workers at {address}: {exc}"
            ) from None
        self.address = address
        workers = len(self.client.scheduler_info(n_workers=-1)["workers"])
        self.where = f"{workers} Dask worker(s) at {address}"
        self._event = self._new_event()
        self._futures: set = set()  # submitted, answer not taken yet: what stop() cancels

    def _new_event(self):
        event = _distributed().Event(f"catenary-cancel-{uuid.uuid4().hex}", client=self.client)
        event.clear()
        return event

    def require_folder(self, folder: str) -> None:
        """InputError naming the workers that do not see ``folder`` (not shared at that path)."""
        import os.path

        blind = sorted(w for w, seen in self.client.run(os.path.isdir, folder).items() if not seen)
        if blind:
            raise InputError(
                f"Dask worker(s) {', '.join(blind)} do not see {folder}: share the "
                "project folder at the same path on every machine"
            )

    def submit(self, fn: Callable, *args) -> Any:
        future = self.client.submit(fn, *args, pure=False)
        self._futures.add(future)
        return future

    def worker_cancel(self) -> ClusterCancel:
        return ClusterCancel(self._event.name)

    def result(self, future, timeout: float):
        """The task's answer; TimeoutError while it runs; CatenaryError if it killed its workers."""
        distributed = _distributed()
        try:
            answer = future.result(timeout=timeout)
        except TimeoutError:
            raise
        except distributed.client.FutureCancelledError:
            raise Cancelled() from None
        except distributed.KilledWorker:
            self._futures.discard(future)
            raise CatenaryError(
                "every Dask worker that ran it died (allowed-failures reached)"
            ) from None
        except BaseException:
            self._futures.discard(future)
            raise
        self._futures.discard(future)
        return answer

    def stop(self) -> None:
        """Cancel the batch's tasks: queued ones dropped, running ones stop at their next check."""
        self._event.set()
        if self._futures:
            self.client.cancel(list(self._futures), force=True)
        self._futures = set()
        self._event = self._new_event()

    def worker_cpu_seconds(self) -> float:
        """CPU seconds the workers spent so far (summed over the live worker processes)."""
        return float(sum(self.client.run(_worker_cpu_seconds).values()))

    def close(self) -> None:
        self._futures = set()
        self.client.close()
        self._close_cluster()

    def _close_cluster(self) -> None:
        if self.cluster is not None:
            self.cluster.close()
            self.cluster = None

    def __enter__(self) -> Self:
        return self

    def __exit__(self, *exc) -> None:
        self.close()
