"""Issue 17, crash hygiene: kill -9 a project run and an evaluate at several moments, rerun,
compare.

After every kill the files on disk must be valid (the project, run.json, every
pair record it lists, a report page whose files all exist); after a rerun the
results must equal an uninterrupted run's, and no temporary file may be left.
"""

from __future__ import annotations

import json
import os
import re
import shutil
import signal
import subprocess
import sys
import time
from pathlib import Path

import numpy as np
import pytest

from annotations.project import open_project
from annotations.run_records import open_project_run

pytestmark = pytest.mark.slow

CATENARY = [sys.executable, "-m", "gui.cli.main"]


def _start(*args) -> subprocess.Popen:
    return subprocess.Popen(
        CATENARY + [str(a) for a in args],
        stdout=subprocess.DEVNULL,
        stderr=subprocess.DEVNULL,
        start_new_session=True,
    )


def _kill_when(process: subprocess.Popen, ready, timeout: float = 240.0) -> bool:
    """SIGKILL ``process`` as soon as ``ready()`` is true; False when it ended first."""
    deadline = time.monotonic() + timeout
    while process.poll() is None and time.monotonic() < deadline:
        if ready():
            os.killpg(process.pid, signal.SIGKILL)
            process.wait()
            return True
        time.sleep(0.005)
    process.wait(timeout)
    return False


def _pair_records(folder: Path, run: str) -> dict:
    """Each done pair's lines per stage (ids and pixels): what a run's results are."""
    record = open_project_run(open_project(folder), run)
    out = {}
    for pid in record.done():
        pair = record.load_pair(pid)  # strict: a damaged record fails here
        out[pid] = [
            (
                s.stage,
                [(d.id, d.pixels.tolist(), d.source_ids) for d in s.detections],
                [(r.test, r.subject_id) for r in s.rejections],
            )
            for s in pair.stages
        ]
    return out


def _check_report(report: Path) -> dict | None:
    """A report folder is either absent, or complete: its page's pictures all exist and summary.json
    reads."""
    page = report / "index.html"
    if not page.is_file():
        return None
    text = page.read_text()
    for src in re.findall(r"src='([^']+)'", text):
        assert (report / src).is_file(), f"{page} shows a missing {src}"
    summary = json.loads((report / "summary.json").read_text())
    band = f"the truth dilated by {summary['settings']['tolerance_px']} px"
    assert band in text, "index.html and summary.json come from different evaluations"
    summary.pop("title")
    return summary


def _temps(folder: Path) -> list[Path]:
    return [p for p in folder.rglob(".*") if ".tmp" in p.name]


def test_kill_during_detect_and_evaluate_then_rerun(tmp_path, cli):
    project = tmp_path / "p"
    assert cli("synth", "--pairs", 3, "--size", "320x180", "--out", project).returncode == 0
    reference = subprocess.run(
        CATENARY + ["evaluate", str(project), "--run", "ref", "--truth", "synthetic"],
        capture_output=True,
        text=True,
        timeout=600,
    )
    assert reference.returncode == 0, reference.stderr
    expected = _pair_records(project, "ref")
    expected_summary = _check_report(project / "runs" / "ref" / "report")
    assert len(expected) == 3 and expected_summary["stages"]

    run = project / "runs" / "k"
    moments = {
        "run folder made": lambda: run.is_dir(),
        "first arrays written": lambda: (
            (run / "pairs").is_dir() and any((run / "pairs").glob("*.npz"))
        ),
        "a temporary file open": lambda: bool(_temps(run)) if run.is_dir() else False,
        "one pair recorded": lambda: (
            '"done"' in (run / "run.json").read_text() if (run / "run.json").is_file() else False
        ),
    }
    killed = []
    for name, ready in moments.items():
        if _kill_when(_start("detect", "--project", project, "--all", "--run", "k"), ready):
            killed.append(name)
        open_project(project)  # valid after every kill
        if (run / "run.json").is_file():
            _pair_records(project, "k")
    assert len(killed) >= 3, f"killed only at {killed}"
    done = subprocess.run(
        CATENARY + ["detect", "--project", str(project), "--all", "--run", "k"],
        capture_output=True,
        text=True,
        timeout=600,
    )
    assert done.returncode == 0, done.stderr
    assert _pair_records(project, "k") == expected
    assert [r.name for r in open_project(project).runs] == ["ref", "k"]

    report = run / "report"
    earlier = [
        "evaluate",
        project,
        "--run",
        "k",
        "--no-detect",
        "--truth",
        "synthetic",
        "--tolerance",
        "3",
    ]
    first = subprocess.run(CATENARY + [str(a) for a in earlier], capture_output=True, timeout=600)
    assert first.returncode == 0, first.stderr
    earlier_summary = _check_report(report)
    assert earlier_summary != expected_summary
    staging = lambda: [p for p in run.glob(".report.*.tmp")]  # noqa: E731
    moments = {
        "report folder started": lambda: bool(staging()),
        "thumbnails started": lambda: any((p / "thumbnails").is_dir() for p in staging()),
        "old page moved out": lambda: report.is_dir() and not (report / "index.html").is_file(),
    }
    score = ["evaluate", project, "--run", "k", "--no-detect", "--truth", "synthetic"]
    for name, ready in moments.items():
        _kill_when(_start(*score), ready)
        partial = _check_report(
            report
        )  # a whole report, the earlier or the new one, or none during a swap
        assert partial in (None, earlier_summary, expected_summary), (
            f"a kill at '{name}' left a mixed report"
        )
    rerun = subprocess.run(
        CATENARY + [str(a) for a in score], capture_output=True, text=True, timeout=600
    )
    assert rerun.returncode == 0, rerun.stderr
    assert _check_report(report) == expected_summary
    assert np.array_equal(
        sorted(p.name for p in (report / "thumbnails").iterdir()),
        sorted(p.name for p in (project / "runs/ref/report/thumbnails").iterdir()),
    )
    subprocess.run(
        CATENARY + ["detect", "--project", str(project), "--all", "--run", "k"],
        capture_output=True,
        timeout=600,
        check=True,
    )  # a run start sweeps killed writes
    assert _temps(project) == [], _temps(project)
    shutil.rmtree(project / "runs" / "k")
