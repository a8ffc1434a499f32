"""Project runs on a Dask cluster (issue 20): local records, dead workers, cancel."""

from __future__ import annotations

import json
import os
import signal
import threading
import time
from pathlib import Path

import pytest

from pipeline.errors import Cancelled, InputError
from pipeline.progress import CancelToken
from pipeline.synthetic import SceneConfig, generate_pair

TINY = SceneConfig(
    image_size=(320, 180),
    focal_px=327.5,
    line_distance_mm=(800.0, 2500.0),
    line_diameter_mm=(9.0, 18.0),
)
SEEDS = (5, 6, 7, 8)


def _project(folder: Path, seeds=SEEDS):
    from annotations.project import ProjectStore, create_project

    pairs = [generate_pair(seed, TINY) for seed in seeds]
    project = create_project(folder, "cluster-test", pairs[0].calibration)
    store = ProjectStore(project)
    for k, pair in enumerate(pairs):
        project = store.add_pair(f"pair_{k:03d}", pair.left_rgb, pair.right_rgb)
    return project


def _records(run_folder: Path) -> dict:
    """Every pair record file of a run, the JSON without its timings and the other files' bytes."""
    out: dict = {}
    for path in sorted((run_folder / "pairs").iterdir()):
        if path.suffix == ".json":
            doc = json.loads(path.read_text())
            doc.pop("timings", None)
            out[path.name] = doc
        else:
            out[path.name] = path.read_bytes()
    return out


def _statuses(run_folder: Path) -> list:
    doc = json.loads((run_folder / "run.json").read_text())
    return sorted((p["id"], p["status"], p["record"], p["error"]) for p in doc["pairs"])


# ---------------------------------------------------------------------- options (no cluster needed)
@pytest.mark.parametrize(
    "args, message",
    [
        (("--scheduler", "my-host"), "give the Dask scheduler's address"),
        (("--cluster", "local:0"), "local:N with N worker processes in 1..64"),
        (("--cluster", "remote:2"), "local:N"),
        (("--cluster", "local:2", "--workers", "2"), "--workers is for local worker processes"),
        (("--cluster", "local:2", "--scheduler", "tcp://h:8786"), "not both"),
    ],
)
def test_bad_cluster_options_are_one_line_and_exit_2(cli, tmp_path, args, message):
    project = _project(tmp_path / "proj", SEEDS[:1])
    done = cli("detect", "--project", project.folder, "--all", *args)
    assert done.returncode == 2
    assert message in done.stderr and len(done.stderr.strip().splitlines()) == 1


def test_cluster_options_need_a_project(cli, tmp_path):
    done = cli(
        "detect", "--mono", tmp_path / "x.png", "--out", tmp_path / "out", "--cluster", "local:2"
    )
    assert done.returncode == 2 and "give --project DIR" in done.stderr


def test_missing_extra_is_one_clear_error(monkeypatch):
    import sys

    from annotations.cluster import EXTRA_MISSING
    from annotations.executor import open_executor

    monkeypatch.setitem(sys.modules, "distributed", None)  # import distributed raises ImportError
    with pytest.raises(InputError, match=r"catenary\[cluster\]") as info:
        open_executor(cluster="local:2")
    assert str(info.value) == EXTRA_MISSING


def test_unreachable_scheduler_is_an_input_error(monkeypatch):
    pytest.importorskip("distributed")
    from annotations import cluster

    monkeypatch.setattr(cluster, "CONNECT_TIMEOUT_S", 1.0)
    with pytest.raises(InputError, match="cannot reach a Dask scheduler"):
        cluster.DaskExecutor(address="tcp://127.0.0.1:9")


# ------------------------------------------------------------- on a LocalCluster of 2 processes
@pytest.fixture(scope="module")
def serial_run(tmp_path_factory):
    """A project (one pair's image corrupt) and its run in this process: what a cluster records."""
    from annotations.runs import run_project

    project = _project(tmp_path_factory.mktemp("cluster") / "proj")
    project.path(project.pair("pair_002").left).write_bytes(b"not a PNG")
    record = run_project(project, "serial")
    assert [p.status for p in sorted(record.pairs, key=lambda p: p.id)].count("failed") == 1
    return project, record.folder


@pytest.fixture(scope="module")
def cluster():
    """A LocalCluster of 2 single-threaded worker processes, reached by address as a remote one."""
    distributed = pytest.importorskip("distributed")
    import logging

    with distributed.LocalCluster(
        n_workers=2,
        threads_per_worker=1,
        processes=True,
        dashboard_address="127.0.0.1:0",
        silence_logs=logging.ERROR,
    ) as local:
        yield local


def _fresh(project, name):
    from annotations.project import open_project

    return open_project(project.folder), project.folder / "runs" / name


@pytest.mark.slow
def test_cluster_run_records_what_a_local_run_records(cli, serial_run):
    """`detect --project --cluster local:2`: the same run.json statuses, byte-identical records."""
    project, serial = serial_run
    done = cli(
        "detect", "--project", project.folder, "--all", "--run", "dask", "--cluster", "local:2"
    )
    assert done.returncode == 1, done.stderr  # the corrupt pair failed, as in the serial run
    assert "2 Dask worker(s) at tcp://" in done.stdout
    folder = project.folder / "runs" / "dask"
    assert [s[1:] for s in _statuses(folder)] == [s[1:] for s in _statuses(serial)]
    assert _records(folder) == _records(serial)
    assert len([n for n in _records(folder) if n.endswith(".json")]) == len(SEEDS) - 1
    assert (folder / "pair_000" / "lines.json").is_file()  # worker_outputs ran on the workers


def _names(folder: Path) -> list:
    return sorted(p.name for p in folder.iterdir()) if folder.is_dir() else []


def _busy_workers(client) -> dict:
    """Worker address -> keys it is computing."""
    return {w: keys for w, keys in client.processing().items() if keys}


def _wait(condition, timeout: float, what: str):
    deadline = time.monotonic() + timeout
    while time.monotonic() < deadline:
        value = condition()
        if value:
            return value
        time.sleep(0.05)
    raise AssertionError(f"timed out waiting for {what}")


@pytest.mark.slow
def test_a_worker_killed_mid_run_has_its_pairs_retried(serial_run, cluster):
    from annotations.cluster import DaskExecutor
    from annotations.executor import run_project_parallel

    project, serial = serial_run
    fresh, folder = _fresh(project, "killed")
    with DaskExecutor(address=cluster.scheduler_address) as executor:
        client = executor.client
        out: dict = {}
        runner = threading.Thread(
            target=lambda: out.update(
                record=run_project_parallel(fresh, "killed", executor=executor)
            )
        )
        runner.start()
        busy = _wait(
            lambda: len(_busy_workers(client)) == 2 and _busy_workers(client),
            120,
            "both workers busy",
        )
        victim = min(busy)
        pid = client.run(os.getpid, workers=[victim])[victim]
        os.kill(pid, signal.SIGKILL)
        runner.join(600)
        assert not runner.is_alive()
    record = out["record"]
    assert sorted(record.done()) == sorted(s[0] for s in _statuses(serial) if s[1] == "done")
    assert _records(folder) == _records(serial)


@pytest.mark.slow
def test_cancel_stops_every_worker(serial_run, cluster):
    """Cancelled while both workers compute: it raises, no task runs after, no record is added."""
    from annotations.cluster import DaskExecutor
    from annotations.cluster import _worker_cpu_seconds as _cpu
    from annotations.executor import run_project_parallel
    from annotations.run_records import open_project_run

    project, _ = serial_run
    fresh, folder = _fresh(project, "cancelled")
    token = CancelToken()
    with DaskExecutor(address=cluster.scheduler_address) as executor:
        client = executor.client
        out: dict = {}

        def run():
            try:
                run_project_parallel(fresh, "cancelled", executor=executor, cancel=token)
            except Cancelled:
                out["cancelled"] = True

        runner = threading.Thread(target=run)
        runner.start()
        _wait(lambda: len(_busy_workers(client)) == 2, 120, "both workers busy")
        token.cancel()
        runner.join(30)
        assert not runner.is_alive() and out.get("cancelled")
        _wait(lambda: not _busy_workers(client), 10, "the scheduler to drop every task")
        time.sleep(3.0)  # running tasks see the cancel event within CANCEL_POLL_S, next check
        files = _names(folder / "pairs")
        cpu = sum(client.run(_cpu).values())
        time.sleep(3.0)
        idle = sum(client.run(_cpu).values()) - cpu
        after = _names(folder / "pairs")
    assert idle < 0.5, f"the workers used {idle:.2f} CPU s in 3 s after the cancel"
    assert after == files
    record = open_project_run(_fresh(project, "cancelled")[0], "cancelled")
    assert len(record.pairs) < len(SEEDS)


@pytest.mark.slow
def test_training_examples_on_the_cluster_are_the_local_ones(tmp_path, cluster):
    """`train --scheduler`: each pair's labelled candidates equal a local collection's."""
    import numpy as np

    from annotations.cluster import DaskExecutor
    from annotations.training import collect_project
    from tests.gui_support import synthetic_project

    project = synthetic_project(tmp_path / "proj", seeds=(2, 3), size=(320, 240))
    local = collect_project(project)
    with DaskExecutor(address=cluster.scheduler_address) as executor:
        remote = collect_project(project, executor=executor)
    assert (
        [e.image_id for e in remote]
        == [e.image_id for e in local]
        == ["gui-synthetic/pair_000", "gui-synthetic/pair_001"]
    )
    for a, b in zip(local, remote, strict=True):
        assert a.true_lines == b.true_lines and set(a.features) == set(b.features) == {"2D", "3D"}
        for kind in a.features:
            np.testing.assert_array_equal(a.features[kind], b.features[kind])
            np.testing.assert_array_equal(a.labels[kind], b.labels[kind])
            np.testing.assert_array_equal(a.line_ids[kind], b.line_ids[kind])
    assert sum(int(e.labels["2D"].sum()) for e in local) > 0  # some candidate is on a true line


@pytest.mark.slow
def test_evaluate_on_the_cluster_scores_what_a_local_evaluate_scores(cli, tmp_path, cluster):
    from tests.gui_support import synthetic_project

    project = synthetic_project(tmp_path / "proj", seeds=(2, 3), size=(320, 240))
    local = cli("evaluate", project.folder, "--run", "here")
    remote = cli(
        "evaluate", project.folder, "--run", "there", "--scheduler", cluster.scheduler_address
    )
    assert local.returncode == remote.returncode == 0, remote.stderr
    table = local.stdout.split("report:")[0].splitlines()
    assert "stage" in table[1] and len(table) > 3
    # the first line, the title, names the run
    assert remote.stdout.split("report:")[0].splitlines()[1:] == table[1:]
    runs = project.folder / "runs"
    assert _records(runs / "there") == _records(runs / "here")
    assert (runs / "there" / "pair_001" / "lines.json").is_file()  # written on a worker


@pytest.mark.slow
def test_a_project_the_workers_cannot_see_is_one_clear_error(tmp_path, cluster):
    from annotations.cluster import DaskExecutor

    with DaskExecutor(address=cluster.scheduler_address) as executor:
        executor.require_folder(str(tmp_path))  # this machine's workers see it
        with pytest.raises(InputError, match="share the project folder at the same path") as info:
            executor.require_folder(str(tmp_path / "elsewhere"))
    assert str(tmp_path / "elsewhere") in str(info.value)
