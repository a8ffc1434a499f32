"""Project runs on a Dask cluster against local worker processes, on the same batch (issue 20).

One small generated project (``CATENARY_BENCH_CLUSTER_PAIRS`` pairs, default 8,
480x270) is run with 1 local worker (this process), 2 local worker processes
(annotations.executor.LocalExecutor) and a 2-worker Dask ``LocalCluster``
(annotations.cluster.DaskExecutor). Each executor first runs a warm-up batch of
one pair per worker (a fresh process pays its imports on its first pair), then
the timed batch. Reported: pairs per second, CPU seconds per wall second (this
process and the workers), and per pair the worker time outside the pipeline
(wall x workers / pairs minus the pipeline's own mean ``total`` seconds: reading
the pair, saving its record, the executor's scheduling and transfers, idle
workers at the end), as a share of the pipeline time measured in the same batch
(the machine's other load slows both alike). The Dask overhead per pair is
(target under 5 %): the cluster's outside share minus the 2 local processes'
("batch"), and the round trip of an empty task (submit to answer, one at a time,
``EMPTY_TASKS`` of them) on the cluster minus on the local processes, as a share
of the cluster's pipeline time per pair ("empty task": an upper bound, since a
batch submits its pairs ahead). Medians of ``CATENARY_BENCH_REPEATS`` timed
batches (default 1). The machine's other load moves every number: compare
within one run.
"""

from __future__ import annotations

import os
import statistics
import sys
import tempfile
import time
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parent))

from common import skipped

SECTION = "Cluster executor"
SIZE = (480, 270)
OVERHEAD_TARGET_PCT = 5.0
EMPTY_TASKS = 20


def _pairs() -> int:
    return max(2, int(os.environ.get("CATENARY_BENCH_CLUSTER_PAIRS", "8")))


def _repeats() -> int:
    return max(1, int(os.environ.get("CATENARY_BENCH_REPEATS", "1")))


def _project(folder: Path, count: int):
    from annotations.project import ProjectStore, create_project
    from pipeline.synthetic import SceneConfig, generate_pair

    config = SceneConfig(
        image_size=SIZE,
        focal_px=491.25,
        line_distance_mm=(800.0, 2500.0),
        line_diameter_mm=(9.0, 18.0),
    )
    pairs = [generate_pair(100 + k, config) for k in range(count)]
    project = create_project(folder, "bench-cluster", pairs[0].calibration)
    store = ProjectStore(project)
    for k, pair in enumerate(pairs):
        project = store.add_pair(f"pair_{k:03d}", pair.left_rgb, pair.right_rgb)
    return project


def _batch(project, name: str, executor, pair_ids, workers: int = 1):
    """One run of ``pair_ids`` into run ``name``: wall s, CPU s (this process and the workers) and
    the pipeline's mean seconds per pair."""
    from annotations.executor import BatchUsage, run_project_parallel
    from annotations.project import open_project

    usage = BatchUsage()
    record = run_project_parallel(
        open_project(project.folder),
        name,
        pair_ids=pair_ids,
        workers=workers,
        executor=executor,
        usage=usage,
    )
    done = [p for p in record.pairs if p.status == "done"]
    if len(done) != len(pair_ids):
        raise RuntimeError(f"run {name}: not every pair was detected")
    return usage.wall_s, usage.cpu_s, statistics.mean(p.timings["total"] for p in done)


def _round_trip_s(executor) -> float:
    """Median seconds from submitting an empty task to holding its answer, one task at a time."""
    times = []
    for _ in range(EMPTY_TASKS):
        started = time.perf_counter()
        future = executor.submit(os.getpid)
        while True:
            try:
                executor.result(future, 0.2)
                break
            except TimeoutError:
                continue
        times.append(time.perf_counter() - started)
    return statistics.median(times)


def _measure(project, key: str, label: str, executor, workers: int, pair_ids) -> dict:
    warm = pair_ids[: max(1, workers)]
    _batch(project, f"{key}-warm", executor, warm, workers)
    runs = [_batch(project, f"{key}-{r}", executor, pair_ids, workers) for r in range(_repeats())]
    wall = statistics.median(w for w, _, _ in runs)
    cpu = statistics.median(c for _, c, _ in runs)
    pipeline = statistics.median(t for _, _, t in runs)
    per_pair = wall * workers / len(pair_ids)
    row = {
        "section": SECTION,
        "executor": label,
        "workers": workers,
        "pairs": len(pair_ids),
        "wall s": wall,
        "pairs / s": len(pair_ids) / wall,
        "CPU / wall": cpu / wall,
        "worker s per pair": per_pair,
        "pipeline s per pair": pipeline,
        "outside % of pipeline": 100.0 * (per_pair - pipeline) / pipeline,
    }
    if executor is not None:
        row["empty task ms"] = 1000.0 * _round_trip_s(executor)
    return row


def run() -> list[dict]:
    try:
        import distributed  # noqa: F401
    except ImportError:
        return skipped(
            SECTION, "dask[distributed] is not installed (pip install 'catenary[cluster]')"
        )
    from annotations.cluster import DaskExecutor
    from annotations.executor import LocalExecutor

    with tempfile.TemporaryDirectory(prefix="catenary-bench-cluster-") as tmp:
        project = _project(Path(tmp) / "proj", _pairs())
        pair_ids = list(project.pair_ids)
        rows = [_measure(project, "local1", "1 local worker (this process)", None, 1, pair_ids)]
        local = LocalExecutor(2)
        try:
            rows.append(_measure(project, "local2", "2 local worker processes", local, 2, pair_ids))
        finally:
            local.close()
        with DaskExecutor(local=2) as dask:
            rows.append(
                _measure(project, "dask2", "Dask LocalCluster, 2 workers", dask, 2, pair_ids)
            )
    pool, cluster = rows[1], rows[2]
    cluster["Dask overhead % (batch)"] = (
        cluster["outside % of pipeline"] - pool["outside % of pipeline"]
    )
    extra_s = (cluster["empty task ms"] - pool["empty task ms"]) / 1000.0
    cluster["Dask overhead % (empty task)"] = 100.0 * extra_s / cluster["pipeline s per pair"]
    cluster["target %"] = OVERHEAD_TARGET_PCT
    return rows


if __name__ == "__main__":
    for row in run():
        print(row)
