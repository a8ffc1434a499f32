"""`catenary detect` end to end: outputs of a pair, of a project run and of monocular images; bad
input."""

from __future__ import annotations

import json
import subprocess
import sys

import numpy as np
import pytest

from pipeline.calibration_io import save_calibration
from pipeline.fileio import atomic_write_image, read_image
from pipeline.outputs import read_lines_json, read_point_cloud
from pipeline.synthetic import SceneConfig, generate_pair

SMALL = SceneConfig(
    image_size=(480, 270),
    focal_px=491.25,
    line_distance_mm=(800.0, 2500.0),
    line_diameter_mm=(9.0, 18.0),
)


def catenary(*args, cwd=None):
    return subprocess.run(
        [sys.executable, "-m", "gui.cli.main", *map(str, args)],
        capture_output=True,
        text=True,
        cwd=cwd,
    )


@pytest.fixture(scope="module")
def pair_files(tmp_path_factory):
    folder = tmp_path_factory.mktemp("pair")
    pair = generate_pair(4, SMALL)
    atomic_write_image(folder / "left.png", pair.left_rgb)
    atomic_write_image(folder / "right.png", pair.right_rgb)
    save_calibration(pair.calibration, folder / "calib.yml")
    return folder, pair


@pytest.mark.slow
def test_detect_pair_writes_every_output(pair_files, tmp_path):
    folder, pair = pair_files
    out = tmp_path / "out"
    done = catenary(
        "detect",
        folder / "left.png",
        folder / "right.png",
        "--calib",
        folder / "calib.yml",
        "--out",
        out,
        "--disparity",
    )
    assert done.returncode == 0, done.stderr
    for name in (
        "00_preprocessing",
        "01_edges",
        "02_components",
        "03_candidates_2d",
        "04_disparity",
        "05_filtering_3d",
        "06_merged",
        "07_grown",
        "08_depth_overlay",
    ):
        image = read_image(out / f"{name}.png")
        assert image.shape[0] == 270 and image.shape[1] >= 480
    assert read_image(out / "08_depth_overlay.png").shape[1] > 480  # the colour bar
    doc = read_lines_json(out / "lines.json")
    assert doc["stereo"] and doc["image_size"] == [480, 270] and doc["lines"]
    points, colours = read_point_cloud(out / "lines.ply")
    assert len(points) > 100 and colours.shape == points.shape
    from pipeline.disparity_io import read_kitti_png, read_pfm

    pfm, kitti = read_pfm(out / "disparity.pfm"), read_kitti_png(out / "disparity_kitti.png")
    assert pfm.shape == (270, 480) and np.nanmax(np.abs(pfm - kitti)[pfm > 0]) <= 0.5 / 256 + 1e-6
    assert 0.3 < np.median(points[:, 2]) < 10.0  # metres
    timings = json.loads((out / "timings.json").read_text())["seconds"]
    assert {"depth", "3D filtering", "growing", "total"} <= set(timings)
    assert "depth" in (out / "timings.txt").read_text() and "depth" in done.stdout
    assert json.loads((out / "parameters.json").read_text())["format"] == "catenary.parameters"
    assert "detect:" in done.stderr  # progress on stderr
    assert "energy line(s)" in done.stdout


@pytest.mark.slow
def test_bad_input_is_one_line_and_exit_2(pair_files, tmp_path):
    folder, _ = pair_files
    cases = [
        (
            "detect",
            folder / "left.png",
            tmp_path / "missing.png",
            "--calib",
            folder / "calib.yml",
            "--out",
            tmp_path,
        ),
        ("detect", folder / "left.png", "--calib", folder / "calib.yml", "--out", tmp_path),
        ("detect", folder / "left.png", folder / "right.png", "--out", tmp_path),
        (
            "detect",
            folder / "left.png",
            folder / "right.png",
            "--calib",
            folder / "left.png",
            "--out",
            tmp_path,
        ),
        ("detect", "--mono", tmp_path / "missing.png", "--out", tmp_path),
        ("detect", "--mono", "--images", tmp_path / "nothing", "--out", tmp_path),
        ("detect", "--project", tmp_path / "no-project", "--all"),
        ("detect", "--project", tmp_path, "--all", "--workers", "0"),
    ]
    half = read_image(folder / "right.png")[:, :200]
    atomic_write_image(tmp_path / "half.png", half)
    cases.append(
        (
            "detect",
            folder / "left.png",
            tmp_path / "half.png",
            "--calib",
            folder / "calib.yml",
            "--out",
            tmp_path / "o",
        )
    )
    for args in cases:
        done = catenary(*args)
        assert done.returncode == 2, (args, done.stdout, done.stderr)
        lines = done.stderr.strip().splitlines()
        assert len(lines) == 1 and lines[0].startswith("catenary detect: error:"), (
            args,
            done.stderr,
        )
        assert "Traceback" not in done.stderr
    assert "half.png" in done.stderr and "480x270" in done.stderr


@pytest.mark.slow
def test_detect_mono_image_and_folder(pair_files, tmp_path):
    folder, pair = pair_files
    images = tmp_path / "images"
    images.mkdir()
    atomic_write_image(images / "a.png", pair.left_rgb)
    atomic_write_image(images / "b.jpg", pair.right_rgb)
    done = catenary("detect", "--mono", images / "a.png", "--out", tmp_path / "one")
    assert done.returncode == 0, done.stderr
    ids = read_image(tmp_path / "one" / "a_lines.png", "unchanged")
    assert ids.dtype == np.uint16 and ids.shape == (270, 480) and ids.max() >= 1
    doc = read_lines_json(tmp_path / "one" / "a_lines.json")
    assert not doc["stereo"] and len(doc["lines"]) == ids.max()
    assert f"{ids.max()} line(s) (2D verification)" in done.stdout  # the stage they come from
    done = catenary(
        "detect", "--mono", "--images", images, "--out", tmp_path / "many", "--workers", "2"
    )
    assert done.returncode == 0, done.stderr
    for name in ("a", "b"):
        for suffix in ("_lines.png", "_lines.json", "_overlay.png"):
            assert (tmp_path / "many" / f"{name}{suffix}").is_file()
    assert "detect:" in done.stderr


@pytest.mark.slow
def test_detect_project_all(tmp_path):
    from annotations.project import ProjectStore, create_project, open_project
    from annotations.run_records import open_project_run

    pairs = [generate_pair(seed, SMALL) for seed in (5, 6)]
    project = create_project(tmp_path / "proj", "cli-test", pairs[0].calibration)
    store = ProjectStore(project)
    for k, pair in enumerate(pairs):
        project = store.add_pair(f"pair_{k:03d}", pair.left_rgb, pair.right_rgb)
    done = catenary(
        "detect", "--project", project.folder, "--all", "--run", "first", "--workers", "2"
    )
    assert done.returncode == 0, done.stderr
    run_folder = project.folder / "runs" / "first"
    for pid in ("pair_000", "pair_001"):
        assert (run_folder / pid / "lines.json").is_file() and (
            run_folder / pid / "08_depth_overlay.png"
        ).is_file()
        assert (run_folder / pid / "lines.ply").is_file()
        assert not (run_folder / pid / "disparity.pfm").exists()  # only with --disparity
        assert not (run_folder / pid / "04_disparity.png").exists()
    record = open_project_run(open_project(project.folder), "first")
    assert set(record.done()) == {"pair_000", "pair_001"}
    again = catenary("detect", "--project", project.folder, "--pair", "pair_001", "--run", "first")
    assert again.returncode == 0, again.stderr
    assert "2 pair(s) done" in again.stdout
