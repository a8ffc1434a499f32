"""Synthetic projects on disk: layout, truth strokes against the exact truth, same bytes, the
sample, the CLI."""

from __future__ import annotations

import hashlib
import json
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest

from annotations.project import open_project
from annotations.sample import (
    RECIPE_PATH,
    ensure_sample_project,
    load_recipe,
    sample_folder,
    write_synthetic_project,
)
from pipeline.errors import FileFormatError, InputError
from pipeline.synthetic import SceneConfig

TINY = SceneConfig(image_size=(320, 180))


def _tree_digest(folder: Path) -> dict[str, str]:
    return {
        str(p.relative_to(folder)): hashlib.sha256(p.read_bytes()).hexdigest()
        for p in sorted(folder.rglob("*"))
        if p.is_file()
    }


def test_project_layout_and_truth_match_the_exact_masks(tmp_path):
    folder = write_synthetic_project(tmp_path / "proj", [3, 4], SceneConfig(image_size=(640, 360)))
    project = open_project(folder)
    assert project.pair_ids == ("pair_000", "pair_001")
    calib = project.calibration()
    assert calib.unit == "mm" and calib.baseline == pytest.approx(30.0)
    assert calib.focal_px == pytest.approx(491.25 * 640 / 1920)
    for pair_id in project.pair_ids:
        left, right = project.load_pair(pair_id)
        assert left.shape == right.shape == (360, 640, 3)
        exact = np.load(folder / "synthetic" / f"{pair_id}_truth.npz")
        assert set(exact.files) >= {
            "instance_left",
            "instance_right",
            "disparity_left",
            "depth_left",
        }
        assert (
            exact["instance_left"].dtype == np.uint16
            and exact["disparity_left"].dtype == np.float32
        )
        scene = json.loads((folder / "synthetic" / f"{pair_id}_scene.json").read_text())
        assert scene["format"] == "catenary.synthetic-scene"
        truth = project.load_truth(pair_id)
        drawn = truth.instance_mask()
        for k in np.unique(exact["instance_left"])[1:]:
            a, b = drawn == k, exact["instance_left"] == k
            if b.sum() < 30:
                continue
            # strokes are the visible runs at the projected width: nearly the exact pixels
            assert (a & b).sum() / (a | b).sum() > 0.7, (pair_id, k)
        # every stroke is a short polyline piece (about 16 px) at least 1 px wide
        for line in truth.lines:
            for stroke in line.strokes:
                pts = np.array(stroke.points)
                assert stroke.kind == "polyline" and stroke.width >= 1.0
                assert np.linalg.norm(np.diff(pts, axis=0), axis=1).sum() < 40


def test_same_seeds_same_bytes(tmp_path):
    a = write_synthetic_project(tmp_path / "a", [5, 6], TINY)
    b = write_synthetic_project(tmp_path / "b", [5, 6], TINY)
    c = write_synthetic_project(tmp_path / "c", [5, 7], TINY)
    da, db, dc = _tree_digest(a), _tree_digest(b), _tree_digest(c)
    assert da == db
    assert da != dc


def test_unwritable_or_occupied_output_folder_is_refused(tmp_path):
    blocker = tmp_path / "a-file"
    blocker.write_text("x")
    with pytest.raises(InputError, match="a-file"):
        write_synthetic_project(blocker / "proj", [1], TINY)
    occupied = tmp_path / "occupied"
    occupied.mkdir()
    (occupied / "notes.txt").write_text("mine")
    with pytest.raises(InputError, match="not empty"):
        write_synthetic_project(occupied, [1], TINY)
    assert (occupied / "notes.txt").read_text() == "mine"


def test_builtin_recipe_is_a_dozen_pairs_with_boards_and_footage():
    recipe = load_recipe(RECIPE_PATH)
    assert 10 <= len(recipe["seeds"]) <= 14
    assert recipe["boards"] is not None and recipe["footage"] is not None
    assert recipe["scene"].focal == pytest.approx(491.25)


def test_sample_is_generated_once_into_the_cache(tmp_path, monkeypatch):
    monkeypatch.setenv("CATENARY_CACHE", str(tmp_path / "cache"))
    recipe = tmp_path / "recipe.json"
    recipe.write_text(
        json.dumps(
            {
                "format": "catenary.sample-recipe",
                "version": 1,
                "name": "mini",
                "seeds": [1, 2],
                "scene": {"image_size": [320, 180]},
                "boards": None,
                "footage": None,
            }
        )
    )
    first = ensure_sample_project(recipe_path=recipe)
    assert first == sample_folder(recipe) and first.parent == tmp_path / "cache"
    assert open_project(first).pair_ids == ("pair_000", "pair_001")
    stamp = (first / "catenary-project.json").stat().st_mtime_ns
    assert ensure_sample_project(recipe_path=recipe) == first
    assert (first / "catenary-project.json").stat().st_mtime_ns == stamp, (
        "a second call must not regenerate"
    )
    assert [p.name for p in (tmp_path / "cache").iterdir()] == [first.name], (
        "no leftovers of the work folder"
    )
    recipe.write_text(recipe.read_text().replace("[1, 2]", "[1, 3]"))
    assert sample_folder(recipe) != first


def test_bad_recipe_names_file_and_field(tmp_path):
    recipe = tmp_path / "recipe.json"
    recipe.write_text(
        json.dumps(
            {
                "format": "catenary.sample-recipe",
                "version": 1,
                "seeds": [1],
                "scene": {"line_diameter_mm": [-1, 5]},
            }
        )
    )
    with pytest.raises(FileFormatError) as info:
        load_recipe(recipe)
    assert "recipe.json" in str(info.value) and "line_diameter_mm" in str(info.value)


def _catenary(*args):
    return subprocess.run(
        [sys.executable, "-m", "gui.cli.main", *args], capture_output=True, text=True
    )


def test_synth_command_writes_a_project_and_refuses_bad_input(tmp_path):
    done = _catenary(
        "synth", "--pairs", "1", "--seed", "4", "--out", str(tmp_path / "p"), "--size", "320x180"
    )
    assert done.returncode == 0, done.stderr
    assert "synth" in done.stderr  # the progress bar on stderr
    assert open_project(tmp_path / "p").pair_ids == ("pair_000",)
    done = _catenary("synth", "--pairs", "0", "--out", str(tmp_path / "q"))
    assert done.returncode == 2 and "--pairs 0" in done.stderr
    blocker = tmp_path / "file"
    blocker.write_text("x")
    done = _catenary("synth", "--pairs", "1", "--out", str(blocker / "sub"), "--size", "320x180")
    assert done.returncode == 2 and str(blocker) in done.stderr
