"""Training scenes with far lines: `catenary synth --line-distance` and what it draws."""

from __future__ import annotations

import json
import subprocess
import sys

from pipeline.synthetic import SceneConfig, generate_pair


def _catenary(*args):
    return subprocess.run(
        [sys.executable, "-m", "gui.cli.main", *map(str, args)], capture_output=True, text=True
    )


def test_line_distance_sets_the_nearest_visible_depth_of_every_line(tmp_path):
    done = _catenary(
        "synth", "--pairs", 1, "--seed", 40, "--size", "320x180", "--line-distance", "3,6",
        "--out", tmp_path / "far",
    )  # fmt: skip
    assert done.returncode == 0, done.stderr
    scene = json.loads((tmp_path / "far" / "synthetic" / "pair_000_scene.json").read_text())
    assert scene["config"]["line_distance_mm"] == [3000.0, 6000.0]
    pair = generate_pair(40, SceneConfig(image_size=(320, 180), line_distance_mm=(3000, 6000)))
    assert pair.lines
    for line in pair.lines:
        z = line.polyline[line.visibility, 2]
        assert len(z) == 0 or 3000 * 0.95 <= z.min() <= 6000  # vertices, 5 % sampling slack
    for bad, says in (("6,3", "larger than maximum"), ("3", "MIN,MAX"), ("0.01,1", "within")):
        done = _catenary("synth", "--line-distance", bad, "--out", tmp_path / "bad")
        assert done.returncode == 2 and says in done.stderr and len(done.stderr.splitlines()) == 1


def test_clutter_urban_draws_branches_beside_the_lines_and_bad_clutter_exits_2(tmp_path):
    done = _catenary(
        "synth", "--pairs", 1, "--seed", 41, "--size", "320x180", "--clutter", "urban",
        "--out", tmp_path / "urban",
    )  # fmt: skip
    assert done.returncode == 0, done.stderr
    scene = json.loads((tmp_path / "urban" / "synthetic" / "pair_000_scene.json").read_text())
    assert scene["config"]["clutter"] == "urban"
    kinds = [o["kind"] for o in scene["objects"]]
    assert "branch" in kinds and "tree" in kinds
    done = _catenary("synth", "--clutter", "jungle", "--out", tmp_path / "bad")
    assert done.returncode == 2 and "jungle" in done.stderr
