"""Project runs in worker processes (annotations.executor): a serial run's records; workers die with
it."""

from __future__ import annotations

import json
import os
import signal
import subprocess
import sys
import textwrap
import time
from pathlib import Path

import pytest

from annotations.executor import BatchUsage, default_workers, run_project_parallel
from pipeline.synthetic import SceneConfig, generate_pair

SMALL = SceneConfig(
    image_size=(480, 270),
    focal_px=491.25,
    line_distance_mm=(800.0, 2500.0),
    line_diameter_mm=(9.0, 18.0),
)
REPO = Path(__file__).resolve().parents[1]


def _project(folder: Path, seeds):
    from annotations.project import ProjectStore, create_project

    pairs = [generate_pair(seed, SMALL) for seed in seeds]
    project = create_project(folder, "executor-test", pairs[0].calibration)
    store = ProjectStore(project)
    for k, pair in enumerate(pairs):
        project = store.add_pair(f"pair_{k:03d}", pair.left_rgb, pair.right_rgb)
    return project


def _pair_records(folder: Path) -> dict:
    """Each pair's record file without its timings (they differ from run to run)."""
    out = {}
    for path in sorted((folder / "pairs").glob("*.json")):
        doc = json.loads(path.read_text())
        doc.pop("timings", None)
        out[path.name] = doc
    return out


def _worker_state() -> dict:
    """In a worker: what it had loaded before its first task, and who its parent is."""
    from pipeline.verification import _cache

    return {
        "modules": {m for m in ("pipeline.run", "sklearn.ensemble") if m in sys.modules},
        "models": len(_cache),
        "ppid": os.getppid(),
    }


def _burn(seconds: float) -> float:
    """In a worker: spin for ``seconds`` of CPU time; returns the CPU seconds it spent."""
    began = time.process_time()
    while time.process_time() - began < seconds:
        pass
    return time.process_time() - began


@pytest.mark.skipif(
    "forkserver" not in __import__("multiprocessing").get_all_start_methods(),
    reason="workers fork from a fork server only where there is one",
)
def test_workers_start_with_the_pipeline_and_the_model_loaded():
    """Workers fork from one server that imported the pipeline and read the shipped model, so
    none of them imports or loads it again; a second pool's workers fork from the same server."""
    from annotations.executor import worker_pool

    with worker_pool(2) as pool:
        first = [pool.submit(_worker_state).result(60) for _ in range(2)]
    with worker_pool(1) as pool:
        second = pool.submit(_worker_state).result(60)
    for state in first + [second]:
        assert state["modules"] == {"pipeline.run", "sklearn.ensemble"}
        assert state["models"] == 1
        assert state["ppid"] != os.getpid()
    assert second["ppid"] == first[0]["ppid"]


def test_batch_cpu_counts_forked_workers():
    """The fork server's workers are not this process's children: the batch's CPU seconds read
    them from /proc, so work done in a worker is counted (it was 0 s before)."""
    from annotations.executor import _tree_cpu_seconds, worker_pool

    with worker_pool(1) as pool:
        pool.submit(os.getpid).result(60)  # the server and the worker are up
        before = _tree_cpu_seconds()
        spent = pool.submit(_burn, 0.5).result(60)
        after = _tree_cpu_seconds()
    assert spent >= 0.5
    assert after - before >= 0.9 * spent


def test_default_workers():
    assert default_workers(1) == 1
    assert 1 <= default_workers(100) == min(os.cpu_count() or 1, 100)


@pytest.mark.slow
def test_parallel_run_records_what_a_serial_run_records(tmp_path):
    """Three pairs, one with a corrupt image: same records, the bad pair failed in both, CPU time
    counted."""
    from annotations.project import open_project
    from annotations.run_records import open_project_run
    from annotations.runs import run_project

    project = _project(tmp_path / "proj", (5, 6, 7))
    project.path(project.pair("pair_001").left).write_bytes(b"not a PNG")
    run_project(project, "serial")
    usage = BatchUsage()
    record = run_project_parallel(open_project(project.folder), "parallel", workers=2, usage=usage)
    serial = open_project_run(open_project(project.folder), "serial")
    assert [(p.id, p.status) for p in record.pairs] == [(p.id, p.status) for p in serial.pairs]
    assert [p.status for p in record.pairs] == ["done", "failed", "done"]
    assert record.pairs[1].error == serial.pairs[1].error and "pair_001" in record.pairs[1].error
    assert _pair_records(record.folder) == _pair_records(serial.folder)
    assert len(_pair_records(record.folder)) == 2
    assert usage.wall_s > 0 and usage.cpu_s > 0  # the workers' CPU time is counted once they ended
    # a second call finds both good pairs done and detects nothing
    again = run_project_parallel(open_project(project.folder), "parallel", workers=2)
    assert again.done() == record.done()


_PARENT = textwrap.dedent("""
    import sys, time
    from annotations.executor import worker_pool
    pool = worker_pool(2)
    futures = [pool.submit(time.sleep, 120) for _ in range(2)]
    while len(pool._processes) < 2:
        time.sleep(0.05)
    print(" ".join(str(pid) for pid in pool._processes), flush=True)
    time.sleep(120)
""")


def _alive(pid: int) -> bool:
    """Running (a zombie no PID 1 reaps counts as gone)."""
    try:
        state = Path(f"/proc/{pid}/stat").read_text().rsplit(")", 1)[1].split()[0]
    except (OSError, IndexError):
        return False
    return state != "Z"


@pytest.mark.slow
@pytest.mark.skipif(not Path("/proc/self/stat").exists(), reason="reads process states from /proc")
def test_workers_exit_when_their_parent_is_killed():
    parent = subprocess.Popen(
        [sys.executable, "-c", _PARENT], stdout=subprocess.PIPE, text=True, cwd=str(REPO)
    )
    workers: list[int] = []
    try:
        workers = [int(pid) for pid in parent.stdout.readline().split()]
        assert len(workers) == 2 and all(_alive(pid) for pid in workers)
        os.kill(parent.pid, signal.SIGKILL)
        parent.wait(10)
        deadline = time.monotonic() + 10
        while any(_alive(pid) for pid in workers) and time.monotonic() < deadline:
            time.sleep(0.1)
        assert not any(_alive(pid) for pid in workers), "workers outlived their parent"
    finally:
        if parent.poll() is None:
            parent.kill()
        for pid in workers:
            if _alive(pid):
                os.kill(pid, signal.SIGKILL)


def test_workers_import_the_clients_modules_not_the_working_directorys(tmp_path):
    """A ``pipeline`` package where the command runs does not replace the installed one."""
    here = tmp_path / "work"
    (here / "pipeline").mkdir(parents=True)
    (here / "pipeline" / "__init__.py").write_text("SHADOW = True\n")
    client = tmp_path / "bin" / "client.py"
    client.parent.mkdir()
    client.write_text(
        "from annotations.executor import worker_pool\n"
        "import pipeline\n"
        "if __name__ == '__main__':\n"
        "    with worker_pool(1) as pool:\n"
        "        print(pipeline.__file__)\n"
        "        print(pool.submit(eval, \"__import__('pipeline').__file__\").result())\n"
    )
    env = {k: v for k, v in os.environ.items() if k != "PYTHONSAFEPATH"}
    out = subprocess.run(
        [sys.executable, str(client)],
        cwd=here,
        env=env,
        capture_output=True,
        text=True,
        timeout=120,
        check=True,
    ).stdout.split()
    assert len(out) == 2 and out[0] == out[1], out
    assert not out[1].startswith(str(here)), out
