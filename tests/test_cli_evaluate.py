"""`catenary evaluate`: exit codes, one-line errors, the report it writes."""

import json
import subprocess
import sys

import numpy as np
import pytest
from scoring_scene import SHAPE, FakeDetector, two_line_truth

from annotations.project import ProjectStore, create_project
from annotations.run_mono import load_mono_truth
from annotations.runs import run_project
from pipeline.calibration import StereoCalibration
from pipeline.fileio import atomic_write_image


def _one_line_error(done, text):
    assert done.returncode == 2, done.stderr
    lines = done.stderr.strip().splitlines()
    assert (
        len(lines) == 1 and lines[0].startswith("catenary evaluate: error: ") and text in lines[0]
    ), done.stderr


def _project(tmp_path, truth=True):
    project = create_project(
        tmp_path / "proj", "cli", StereoCalibration.ideal((SHAPE[1], SHAPE[0]), 100.0, 30.0)
    )
    store = ProjectStore(project)
    for i in range(2):
        left = np.full(SHAPE + (3,), i, np.uint8)
        project = store.add_pair(
            f"pair_{i:03d}", left, left, truth=two_line_truth(f"pair_{i:03d}") if truth else None
        )
    return project


def test_errors_are_one_line_with_exit_code_2(tmp_path, cli):
    _one_line_error(cli("evaluate", tmp_path / "nope"), "no such project folder")
    _one_line_error(cli("evaluate"), "give a PROJECT folder")
    _one_line_error(
        cli("evaluate", "--mono", "--images", tmp_path), "--mono needs --images FOLDER and --gt"
    )
    _project(tmp_path, truth=False)
    _one_line_error(
        cli("evaluate", tmp_path / "proj"), "pairs without ground truth: pair_000, pair_001"
    )


def test_scores_a_run_and_writes_the_report(tmp_path, cli):
    project = _project(tmp_path)
    _one_line_error(cli("evaluate", project.folder, "--no-detect"), "has no run 'default' yet")
    run_project(project, "r1", detector=FakeDetector())
    done = cli("evaluate", project.folder, "--run", "r1", "--no-detect")
    assert done.returncode == 0, done.stderr
    assert "2D detection" in done.stdout and "3D filtering" in done.stdout
    report = project.folder / "runs" / "r1" / "report" / "index.html"
    assert f"report: {report}" in done.stdout and report.is_file()
    summary = json.loads((report.parent / "summary.json").read_text())
    assert [s["TP"] for s in summary["stages"]] == [2, 2, 2, 2] and summary["stages"][0]["FP"] == 6
    done = cli("evaluate", project.folder, "--run", "r1", "--no-detect", "--tolerance", "-1")
    _one_line_error(done, "--tolerance must lie in 0..100 px")


def _perfect_predictions(test_data, folder):
    folder.mkdir()
    for name in ("104", "109", "12"):
        wires = load_mono_truth(test_data / "pldm" / "gt" / f"{name}.mat", "bsds")
        atomic_write_image(folder / f"{name}_lines.png", wires)


def test_mono_scores_a_prediction_folder(test_data, tmp_path, cli):
    pred = tmp_path / "pred"
    _perfect_predictions(test_data, pred)
    done = cli(
        "evaluate",
        "--mono",
        "--images",
        test_data / "pldm" / "images",
        "--gt",
        test_data / "pldm" / "gt",
        "--pred",
        pred,
    )
    assert done.returncode == 0, done.stderr
    summary = json.loads((pred / "report" / "summary.json").read_text())
    stage = summary["stages"][0]
    assert (stage["P"], stage["TP"], stage["FP"]) == (6, 6, 0) and stage["pixel"][
        "f_measure"
    ] == 1.0
    assert (pred / "report" / "thumbnails" / "12_2d_detection.png").is_file()
    (pred / "109_lines.png").unlink()
    done = cli(
        "evaluate",
        "--mono",
        "--images",
        test_data / "pldm" / "images",
        "--gt",
        test_data / "pldm" / "gt",
        "--pred",
        pred,
    )
    _one_line_error(done, "images without <name>_lines.png in")
    done = cli(
        "evaluate",
        "--mono",
        "--images",
        test_data / "pldm" / "images",
        "--gt",
        test_data / "pldm" / "gt",
        "--format",
        "mask",
        "--pred",
        pred,
    )
    _one_line_error(done, "images without ground truth in")


@pytest.mark.slow
def test_mono_runs_the_2d_detector_when_no_predictions_are_given(test_data, tmp_path):
    """Through the installed entry point, in a fresh process."""
    out = tmp_path / "out"
    args = [
        "evaluate",
        "--mono",
        "--images",
        test_data / "pldm" / "images",
        "--gt",
        test_data / "pldm" / "gt",
        "--out",
        out,
    ]
    done = subprocess.run(
        [sys.executable, "-m", "gui.cli.main", *map(str, args)], capture_output=True, text=True
    )
    assert done.returncode == 0, done.stderr
    summary = json.loads((out / "summary.json").read_text())
    assert summary["stages"][0]["P"] == 6 and [p["pair"] for p in summary["pairs"]] == [
        "104",
        "109",
        "12",
    ]
    assert (out / "pairs" / "104.json").is_file() and (out / "pairs" / "104_lines.png").is_file()
    assert all(f["reason"] for p in summary["pairs"] for f in p["lines"])
