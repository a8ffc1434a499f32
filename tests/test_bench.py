"""`catenary bench`: module discovery, table formatting, and a tiny benchmark run end to end."""

from __future__ import annotations

import json
import os
import subprocess
import sys

import numpy as np
import pytest

from gui.cli.commands.bench import BENCH_DIR, _load, format_table

OWN_MODULES = ("calibration", "detection", "pldm", "speed", "stereo")


def _catenary(*args, env=None):
    return subprocess.run(
        [sys.executable, "-m", "gui.cli.main", *args],
        capture_output=True,
        text=True,
        env={**os.environ, **(env or {})},
    )


def test_bench_list_names_every_module():
    done = _catenary("bench", "--list")
    assert done.returncode == 0, done.stderr
    names = done.stdout.split()
    assert names == sorted(names)
    for name in OWN_MODULES:
        assert name in names
    assert "common" not in names  # helpers are not benchmarks


def test_unknown_benchmark_is_a_one_line_error():
    done = _catenary("bench", "--only", "no_such_bench")
    assert done.returncode == 2
    assert done.stderr.strip().count("\n") == 0
    assert "no such benchmark: no_such_bench" in done.stderr


def test_format_table_groups_sections_and_formats_cells():
    rows = [
        {"section": "a", "item": "x", "s": 1.234567, "n": 3},
        {"section": "b", "skipped": "data absent"},
        {"section": "a", "item": "y", "s": None, "extra": 0.000123456},
    ]
    lines = format_table(rows).splitlines()
    assert lines[0] == "== a"
    assert lines[1].split() == ["item", "s", "n", "extra"]  # columns in first-seen order
    assert set(lines[2].replace(" ", "")) == {"-"}
    assert lines[3].split() == ["x", "1.235", "3"]
    assert lines[4].split() == ["y", "0.0001235"]  # None is an empty cell
    assert lines[6:10] == ["== b", "skipped", "-" * len("data absent"), "data absent"]


def test_stereo_module_on_the_repo_middlebury_pairs(test_data, monkeypatch):
    module = _load(BENCH_DIR / "bench_stereo.py")
    monkeypatch.setenv("CATENARY_BENCH_REPEATS", "1")
    monkeypatch.setattr(module, "data_root", lambda: test_data / "middlebury")
    monkeypatch.setattr(module, "PAIRS", ("cones",))
    monkeypatch.setattr(module, "SPEED_SIZE", (480, 270))
    rows = module.run()
    cones = [r for r in rows if r.get("pair") == "cones"]
    assert [r["matcher"].split()[0] for r in cones] == [
        "default",
        "method",
        "method,",
        "census_sgm",
        "OpenCV",
        "OpenCV",
        "OpenCV",
    ]  # the dense map shown; sub-pixel, whole pixels, semi-global; StereoBM, StereoSGBM, filled
    for r in cones:
        assert 0 < r["bad-2 %"] <= r["bad-1 %"] < 60
        assert r["median s"] > 0 and r["disparities"] == 60
    assert cones[1]["density %"] == 100  # the method gives every pixel a disparity
    assert cones[1]["bad-2 %"] < 25  # cones: the matcher's bad-2 is about 9.5 %
    targets = [r for r in rows if r["section"] == module.TARGET_SECTION]
    assert [r["verdict"] for r in targets] == ["met", "met"]  # cones, then every pair (of 1)
    assert cones[0]["bad-1 %"] <= cones[4]["bad-1 %"] and cones[0]["at or below SGBM"]
    speed = {r["matcher"]: r for r in rows if r["section"] == module.SPEED_SECTION}
    assert (
        set(speed) == {module.DEFAULT_DENSE, module.SGBM} and speed[module.SGBM]["cpu / SGBM"] == 1
    )
    assert (
        speed[module.DEFAULT_DENSE]["cpu s"] > 0
        and speed[module.DEFAULT_DENSE]["size"] == "480x270"
    )
    table = format_table(rows)
    assert table.startswith("== stereo: Middlebury bad-n on non-occluded pixels\npair")
    assert "mean of 1" in table


def test_bad_rates_count_missing_disparities_as_bad():
    module = _load(BENCH_DIR / "bench_stereo.py")
    truth = np.full((2, 4), 10.0, np.float32)
    disparity = np.array([[10, 11.5, 12.5, np.nan], [10, 10, 10, 10]], np.float32)
    mask = np.ones((2, 4), bool)
    mask[1, 3] = False
    bad1, bad2, density = module.bad_rates(disparity, truth, mask)
    assert (bad1, bad2) == pytest.approx((3 / 7, 2 / 7))
    assert density == pytest.approx(6 / 7)


def test_speed_scaling_verdict():
    module = _load(BENCH_DIR / "bench_speed.py")
    w, h = module.scaled_size(2.0)
    assert w * h / (1920 * 1080) == pytest.approx(2.0, rel=1e-3)
    pixels = np.array([1e6, 2e6, 4e6])
    assert module.exponent(pixels, 3e-6 * pixels) == pytest.approx(1.0)
    assert module.verdict(module.exponent(pixels, 1e-9 * pixels**1.5)) == "superlinear"
    assert module.verdict(module.exponent(pixels, 0.5 + 0 * pixels)) == "sublinear"


def test_speed_targets_one_line_each_met_or_not():
    module = _load(BENCH_DIR / "bench_speed.py")
    rows = [
        {"section": module.SECTION, "item": "ratio pipeline / SGBM, CPU time", "mean": 0.8},
        {"section": module.SECTION, "item": "ratio pipeline / SGBM", "mean": 1.3},
        {"section": module.SECTION, "item": "depth s", "mean": 0.3},
        {"section": module.SECTION, "item": "growing s", "mean": 0.05},
        {"section": module.LINEARITY_SECTION, "time of": "growing", "k in time ~ pixels^k": 1.1},
        {"section": module.LINEARITY_SECTION, "time of": "merging", "k in time ~ pixels^k": 1.6},
        {
            "section": module.LINEARITY_SECTION,
            "time of": module.PER_STEP,
            "k in time ~ pixels^k": 2,
        },
        {
            "section": module.LINEARITY_SECTION,
            "time of": "pipeline total, wall",
            "k in time ~ pixels^k": 1.4,
        },
        {
            "section": module.LINEARITY_SECTION,
            "time of": "StereoSGBM, CPU (same run)",
            "k in time ~ pixels^k": 1.0,
        },
        {"section": module.SCALE_SECTION, "scale": "1x", "peak RSS MiB": 280.0},
        {"section": module.SCALE_SECTION, "scale": "4K", "peak RSS MiB": 900.0},
        {"section": module.BATCH_SECTION, "workers": 2, "speed-up vs 1": 1.5, "CPU / wall": 1.9},
    ]
    targets = {r["target"]: r for r in module.target_rows(rows, ("depth", "growing"))}
    assert {t: r["verdict"] for t, r in targets.items()} == {
        "pipeline / SGBM, CPU time": "met",
        "pipeline / SGBM, wall time": "not met",
        "slowest stage, wall s at 1080p": "not met",
        "k of growing (time ~ pixels^k)": "met",
        "k of merging (time ~ pixels^k)": "not met",
        "peak RSS at 1080p, MiB": "met",
        "peak RSS at 4K, MiB": "",
        "2 workers over 1 on a batch, speed-up": "not met",
    }
    assert targets["slowest stage, wall s at 1080p"]["measured"] == 0.3
    assert "depth" in targets["slowest stage, wall s at 1080p"]["note"]
    assert "1.90 CPU s per wall s" in targets["2 workers over 1 on a batch, speed-up"]["note"]


def test_bench_command_writes_the_rows_as_json(tmp_path):
    out = tmp_path / "bench.json"
    done = _catenary(
        "bench", "--only", "stereo", "--out", str(out), env={"CATENARY_BENCH_REPEATS": "1"}
    )
    assert done.returncode == 0, done.stderr
    doc = json.loads(out.read_text())
    assert doc["format"] == "catenary.bench" and doc["version"] == 1
    sections = {r["section"] for r in doc["rows"]}
    assert sections == {
        "stereo: Middlebury bad-n on non-occluded pixels",
        "stereo: target (issue 14), default dense map vs StereoSGBM",
        "stereo: the default dense map's time at 1080p vs StereoSGBM (one run)",
    }
    assert "== stereo: Middlebury" in done.stdout


def test_a_failing_module_becomes_a_row_and_the_others_still_run(tmp_path, monkeypatch):
    import argparse

    from gui.cli.commands import bench

    (tmp_path / "bench_broken.py").write_text("def run():\n    raise RuntimeError('boom')\n")
    (tmp_path / "bench_fine.py").write_text(
        "def run():\n    return [{'section': 'fine', 'value': 1.0}]\n"
    )
    monkeypatch.setattr(bench, "BENCH_DIR", tmp_path)
    out = tmp_path / "rows.json"
    assert bench.run(argparse.Namespace(list=False, only=None, out=out)) == 0
    rows = json.loads(out.read_text())["rows"]
    assert rows == [
        {"section": "broken", "failed": "RuntimeError: boom"},
        {"section": "fine", "value": 1.0},
    ]
