"""`catenary sync` (gui/cli/commands/sync.py): headless matching and export on footage with known
truth."""

from __future__ import annotations

import json

import pytest
from sync_footage import write_test_footage

from annotations.project import open_project
from annotations.sync import load_sync
from pipeline.calibration import StereoCalibration
from pipeline.calibration_io import save_calibration


@pytest.fixture(scope="module")
def footage(tmp_path_factory):
    folder = tmp_path_factory.mktemp("cli_footage")
    truth = write_test_footage(
        folder, left_count=150, offset=-4, right_drops=((50, 2),), left_drops=((100, 1),), seed=2
    )
    calib = save_calibration(
        StereoCalibration.ideal((320, 180), focal_px=300.0, baseline=30.0),
        folder / "calibration.yml",
    )
    return truth, calib


def test_sync_matches_and_exports_clear_pairs_with_provenance(cli, footage, tmp_path):
    truth, calib = footage
    l2r = truth.left_to_right()
    anchors = tmp_path / "anchors.txt"
    anchors.write_text(
        f"# first and last\n{min(l2r)}:{l2r[min(l2r)]}\n{max(l2r)} {l2r[max(l2r)]}\n"
    )
    out = tmp_path / "project"
    done = cli(
        "sync",
        truth.left,
        truth.right,
        "--calib",
        calib,
        "--anchors",
        anchors,
        "--out",
        out,
        "--step",
        30,
    )
    assert done.returncode == 0, done.stderr
    assert "align" in done.stderr and "index left" in done.stderr  # progress on stderr
    doc = json.loads((out / "footage" / "sync_matches.json").read_text())
    assert doc["format"] == "catenary.sync-matches" and len(doc["matches"]) == truth.left_count
    for m in doc["matches"]:
        assert m["right"] == l2r.get(m["left"]), m
        if m["right"] is not None:  # sure means a margin past the threshold (None: an anchor)
            assert m["sure"] == (m["margin"] is None or m["margin"] >= doc["sure_margin"])
    project = open_project(out)
    sure_on_step = [f"frame_{m['left']:06d}" for m in doc["matches"][::30] if m["sure"]]
    assert list(project.pair_ids) == doc["exported"] == sure_on_step and len(sure_on_step) >= 3
    for pair_id in project.pair_ids:
        source = project.pair(pair_id).source
        assert (
            source["right_frame"] == l2r[source["left_frame"]]
            and source["sync_status"] == "matched"
        )
    state = load_sync(out / "footage" / "sync.json")
    ends = [(min(l2r), l2r[min(l2r)]), (max(l2r), l2r[max(l2r)])]
    assert [(a.left, a.right) for a in state.anchors] == ends
    # the pane's file gives the same anchors back to the CLI
    again = cli(
        "sync",
        truth.left,
        truth.right,
        "--calib",
        calib,
        "--anchors",
        out / "footage" / "sync.json",
        "--out",
        out,
        "--no-export",
        "--json",
        tmp_path / "m.json",
    )
    assert again.returncode == 0, again.stderr
    assert json.loads((tmp_path / "m.json").read_text())["matches"] == doc["matches"]


@pytest.mark.parametrize(
    "content, message",
    [
        ("0:5\nfive:6\n", "line 2"),
        ('{"format": "other"}', "sync.json"),
    ],
)
def test_bad_anchor_files_are_one_line_errors(cli, footage, tmp_path, content, message):
    truth, calib = footage
    anchors = tmp_path / "anchors.txt"
    anchors.write_text(content)
    done = cli(
        "sync",
        truth.left,
        truth.right,
        "--calib",
        calib,
        "--anchors",
        anchors,
        "--out",
        tmp_path / "p",
    )
    assert (
        done.returncode == 2
        and message in done.stderr
        and len(done.stderr.strip().splitlines()) == 1
    )


def test_a_calibration_of_another_size_is_refused(cli, footage, tmp_path):
    truth, _ = footage
    other = StereoCalibration.ideal((640, 360), focal_px=300.0, baseline=30.0)
    calib = save_calibration(other, tmp_path / "c.yml")
    done = cli("sync", truth.left, truth.right, "--calib", calib, "--out", tmp_path / "p")
    assert done.returncode == 2 and "is for 640x360" in done.stderr.splitlines()[-1]


@pytest.mark.parametrize(
    "executor",
    [("--workers", "2"), pytest.param(("--cluster", "local:2"), marks=pytest.mark.slow)],
    ids=["local-workers", "dask"],
)
def test_streams_indexed_in_workers_give_the_same_matches(cli, footage, tmp_path, executor):
    """Issue 20: the two streams index in parallel workers (local processes or a Dask
    LocalCluster), with the same matches as indexing here."""
    if executor[0] == "--cluster":
        pytest.importorskip("distributed")
    truth, calib = footage
    docs = []
    for folder, extra in (("here", ()), ("workers", executor)):
        out = tmp_path / folder
        done = cli(
            "sync", truth.left, truth.right, "--calib", calib, "--out", out, "--no-export", *extra
        )
        assert done.returncode == 0, done.stderr
        docs.append(json.loads((out / "footage" / "sync_matches.json").read_text()))
        assert len(list((out / "footage" / "index").iterdir())) == 2  # both streams' index cached
    assert docs[1]["matches"] == docs[0]["matches"] and docs[1]["drops"] == docs[0]["drops"]


def test_more_than_two_sync_workers_is_refused(cli, footage, tmp_path):
    truth, calib = footage
    done = cli(
        "sync", truth.left, truth.right, "--calib", calib, "--out", tmp_path / "p", "--workers", "3"
    )
    assert done.returncode == 2 and "--workers must be 1 or 2" in done.stderr
