"""Issue 17, concurrency: writers of one project file and one run record never lose each other's
work."""

from __future__ import annotations

import dataclasses
import json
import multiprocessing

import numpy as np
import pytest
from scoring_scene import SHAPE, FakeDetector, two_line_truth

from annotations.project import ProjectStore, create_project, open_project
from annotations.run_records import open_project_run
from annotations.runs import run_project
from annotations.store import merge_documents
from pipeline.calibration import StereoCalibration

PAIRS = 12


def _project(folder, n=PAIRS):
    store = ProjectStore(
        create_project(
            folder, "concurrent", StereoCalibration.ideal((SHAPE[1], SHAPE[0]), 100.0, 30.0)
        )
    )
    for i in range(n):
        left = np.full(SHAPE + (3,), i, np.uint8)
        store.add_pair(f"pair_{i:03d}", left, left.copy())
    return store.project


def _detect(folder, pair_ids):
    run_project(open_project(folder), "s", pair_ids=pair_ids, detector=FakeDetector())


def _edit_project(folder, rounds):
    """Another writer: each round opens the project, adds a pair and a field of its own, saves."""
    for k in range(rounds):
        store = ProjectStore.open(folder)
        left = np.full(SHAPE + (3,), 200 + k, np.uint8)
        store.add_pair(f"extra_{k:02d}", left, left.copy())
        note = {f"note_{k:02d}": k}
        store.update(lambda p, note=note: dataclasses.replace(p, extra={**p.extra, **note}))


def test_two_runs_and_a_project_writer_lose_nothing(tmp_path):
    folder = _project(tmp_path / "proj").folder
    ids = [f"pair_{i:03d}" for i in range(PAIRS)]
    ctx = multiprocessing.get_context("fork")
    workers = [
        ctx.Process(target=_detect, args=(folder, ids[0::2])),
        ctx.Process(target=_detect, args=(folder, ids[1::2])),
        ctx.Process(target=_edit_project, args=(folder, 8)),
    ]
    for w in workers:
        w.start()
    for w in workers:
        w.join(120)
        assert w.exitcode == 0
    project = open_project(folder)
    record = open_project_run(project, "s")
    assert sorted(record.done()) == ids, "run.json must list every pair both runs did"
    assert [r.name for r in project.runs] == ["s"]
    assert [p for p in project.pair_ids if p.startswith("extra_")] == [
        f"extra_{k:02d}" for k in range(8)
    ]
    assert all(project.extra[f"note_{k:02d}"] == k for k in range(7)), (
        "the writer's own edits are kept"
    )
    assert not list(folder.rglob(".*.tmp"))


def test_app_value_saved_late_keeps_a_run_the_cli_added(tmp_path):
    """The issue's case: the app holds an old project, the CLI adds a run, the app saves a
    stroke."""
    old = _project(tmp_path / "proj", 2)
    run_project(open_project(old.folder), "cli", detector=FakeDetector())
    saved = ProjectStore(old).set_truth("pair_000", two_line_truth("pair_000"))
    assert [r.name for r in saved.runs] == ["cli"]
    assert [r.name for r in open_project(old.folder).runs] == ["cli"]
    assert open_project(old.folder).pair("pair_000").truth == "truth/pair_000.json"


def test_refresh_merges_disk_changes_keeping_unsaved_ones(tmp_path):
    project = _project(tmp_path / "proj", 2)
    store = ProjectStore(project)
    assert not store.changed()
    mine = ProjectStore(dataclasses.replace(project, extra={"mine": 1}))
    run_project(open_project(project.folder), "cli", detector=FakeDetector())
    assert store.changed() and mine.changed()
    merged = mine.refresh()
    assert [r.name for r in merged.runs] == ["cli"] and merged.extra == {"mine": 1}
    assert mine.project is merged and not mine.changed()
    assert json.loads(project.file.read_text()).get("mine") is None  # refresh does not write


@pytest.mark.parametrize(
    "base,ours,theirs,expected",
    [
        (
            {"l": [{"k": 1}]},
            {"l": [{"k": 1}, {"k": 2}]},
            {"l": [{"k": 1}, {"k": 3}]},
            [1, 3, 2],
        ),  # both add
        (
            {"l": [{"k": 1}, {"k": 2}]},
            {"l": [{"k": 1}, {"k": 2}]},
            {"l": [{"k": 2}]},
            [2],
        ),  # theirs removed 1
        (
            {"l": [{"k": 1}, {"k": 2}]},
            {"l": [{"k": 2}]},
            {"l": [{"k": 1}, {"k": 2}, {"k": 3}]},
            [2, 3],
        ),  # ours removed 1
        (
            None,
            {"l": [{"k": 2}]},
            {"l": [{"k": 1}]},
            [1, 2],
        ),  # a writer that never read the file drops nothing
    ],
)
def test_merge_entries(base, ours, theirs, expected):
    assert [e["k"] for e in merge_documents(base, ours, theirs, {"l": "k"})["l"]] == expected


def test_merge_fields_edited_on_both_sides():
    base = {"a": 1, "b": 1, "c": 1}
    out = merge_documents(base, {"a": 2, "b": 1, "c": 1}, {"a": 1, "b": 3}, {})
    assert out == {"a": 2, "b": 3}  # ours changed a, theirs changed b and removed c


@pytest.mark.gui
def test_app_notices_the_project_changed_on_disk(qtbot, tmp_path):
    from gui.qt.document import ProjectDocument

    folder = _project(tmp_path / "proj", 2).folder
    document = ProjectDocument()
    document.open(folder)
    try:
        run_project(open_project(folder), "cli", detector=FakeDetector())
        left = np.full(SHAPE + (3,), 99, np.uint8)
        ProjectStore.open(folder).add_pair("from_cli", left, left.copy())
        qtbot.waitUntil(
            lambda: "from_cli" in document.pair_ids and bool(document.project.runs), timeout=5000
        )
        document.edit("pair_000", two_line_truth("pair_000"))
        assert document.save_all() == {}
    finally:
        document.close()
    project = open_project(folder)
    assert [r.name for r in project.runs] == ["cli"] and "from_cli" in project.pair_ids
    assert project.pair("pair_000").truth == "truth/pair_000.json"


@pytest.mark.slow
def test_two_cli_detects_on_disjoint_pairs_record_all(tmp_path, cli):
    """Two `catenary detect --project P --pair X --run s` at once, as in the issue (3 of 6 pairs
    kept)"""
    import subprocess
    import sys

    assert cli("synth", "--pairs", 4, "--size", "320x180", "--out", tmp_path / "p").returncode == 0
    command = [
        sys.executable,
        "-m",
        "gui.cli.main",
        "detect",
        "--project",
        str(tmp_path / "p"),
        "--run",
        "s",
    ]
    runs = [
        subprocess.Popen(
            command + ["--pair", a, "--pair", b],
            stdout=subprocess.DEVNULL,
            stderr=subprocess.DEVNULL,
        )
        for a, b in (("pair_000", "pair_002"), ("pair_001", "pair_003"))
    ]
    assert [r.wait(300) for r in runs] == [0, 0]
    record = open_project_run(open_project(tmp_path / "p"), "s")
    assert sorted(record.done()) == ["pair_000", "pair_001", "pair_002", "pair_003"]
    assert [r.name for r in open_project(tmp_path / "p").runs] == ["s"]
