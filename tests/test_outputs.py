"""Outputs: energy lines in 3D, the depth overlay (Figure 100), the PLY (Figure 101), the lines
JSON."""

from __future__ import annotations

import json
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest
from test_filtering_3d import H, W, scene

from pipeline.errors import FileFormatError, InputError
from pipeline.outputs import (
    EnergyLine,
    energy_lines,
    line_points,
    read_lines_json,
    read_point_cloud,
    write_lines_json,
    write_point_cloud,
)
from pipeline.overlays import COLOUR_BAR_WIDTH, depth_overlay
from pipeline.parameters import Parameters

REPO = Path(__file__).resolve().parents[1]


@pytest.fixture()
def final_lines():
    detection, depth, pre = scene()
    pre.left_lightness = np.full((H, W), 128.0)  # featureless: no twin evidence
    pre.right_rgb = np.full((H, W, 3), 128, np.uint8)
    return energy_lines(detection.candidates[:2], depth, pre, Parameters()), pre


def test_energy_lines_measure_depth_diameter_and_distance(final_lines):
    (near, far), pre = final_lines
    assert isinstance(near, EnergyLine) and near.id == 1 and near.source_ids == (1,)
    assert np.allclose(near.disparity, 30.0) and np.allclose(
        near.depth_m, 1.0
    )  # 1000 px * 30 mm / 30 px
    assert near.diameter_cm == pytest.approx(1.0)  # 10 px at 1 m
    x, y = near.centre[150]
    cx, cy = -pre.Q[0, 3], -pre.Q[1, 3]
    assert np.allclose(near.xyz_m[150], [(x - cx) / 1000.0, (y - cy) / 1000.0, 1.0])
    assert near.nearest_distance_m == pytest.approx(np.linalg.norm(near.xyz_m, axis=1).min())
    assert near.nearest_distance_m >= 1.0
    assert np.allclose(far.depth_m, 6.0) and far.diameter_cm == pytest.approx(6.0)


def test_ply_round_trip(final_lines, tmp_path):
    lines, pre = final_lines
    points, colours = line_points(lines, pre)
    assert len(points) == 2 * 301 * 11  # every pixel between the borders, 10 px apart
    assert np.allclose(points[:, 2][: 301 * 11], 1.0) and np.allclose(points[:, 2][301 * 11 :], 6.0)
    assert (colours[0] != colours[-1]).any()  # coloured by depth
    path = write_point_cloud(tmp_path / "lines.ply", points, colours)
    back_points, back_colours = read_point_cloud(path)
    assert np.allclose(back_points, points) and np.allclose(back_colours, colours, atol=1 / 255)
    empty = write_point_cloud(tmp_path / "none.ply", np.zeros((0, 3)), np.zeros((0, 3)))
    assert len(read_point_cloud(empty)[0]) == 0
    (tmp_path / "bad.ply").write_text("not a cloud")
    with pytest.raises(FileFormatError, match="not a PLY"):
        read_point_cloud(tmp_path / "bad.ply")
    with pytest.raises(InputError, match="no such"):
        read_point_cloud(tmp_path / "missing.ply")


def test_lines_json_round_trip_and_strict_reading(final_lines, tmp_path):
    lines, _ = final_lines
    path = write_lines_json(
        tmp_path / "lines.json", lines, (W, H), stereo=True, source={"pair": "p1"}
    )
    doc = read_lines_json(path)
    assert doc["format"] == "catenary.lines" and doc["version"] == 2 and doc["image_size"] == [W, H]
    assert doc["units"]["xyz"] == "m" and doc["units"]["diameter"] == "cm"
    first = doc["lines"][0]
    assert (
        first["id"] == 1
        and len(first["centre"]) == 301
        and first["diameter_cm"] == pytest.approx(1.0)
    )
    assert np.allclose(first["xyz_m"], lines[0].xyz_m, atol=1e-6)
    assert first["border1"] == lines[0].border1.tolist()
    broken = json.loads(path.read_text())
    del broken["lines"][1]["depth_m"]
    (tmp_path / "broken.json").write_text(json.dumps(broken))
    with pytest.raises(FileFormatError, match=r"lines\[1\].*depth_m"):
        read_lines_json(tmp_path / "broken.json")
    # version 1 (before the 3D models) is still read; version 2 needs the model fields
    version_1 = json.loads(path.read_text())
    version_1["version"] = 1
    for record in version_1["lines"]:
        for name in ("nearest_interval_m", "depth_reliable", "flags", "model", "depth_sigma_m"):
            del record[name]
    (tmp_path / "v1.json").write_text(json.dumps(version_1))
    assert read_lines_json(tmp_path / "v1.json")["lines"][0]["diameter_cm"] == pytest.approx(1.0)
    version_1["version"] = 2
    (tmp_path / "v1.json").write_text(json.dumps(version_1))
    with pytest.raises(FileFormatError, match=r"lines\[0\].*nearest_interval_m"):
        read_lines_json(tmp_path / "v1.json")
    broken["version"] = 7
    (tmp_path / "broken.json").write_text(json.dumps(broken))
    with pytest.raises(FileFormatError, match="version"):
        read_lines_json(tmp_path / "broken.json")


def test_gaps_are_bridged_and_missing_depth_is_null_in_json(tmp_path):
    from pipeline.depth import DepthEstimate

    detection, depth, pre = scene()
    pre.left_lightness = np.full((H, W), 128.0)  # featureless: no twin evidence
    pre.right_rgb = np.full((H, W, 3), 128, np.uint8)
    holed = depth.disparity.copy()
    holed[:, 200:300] = (
        np.nan
    )  # no disparity over a third of the real line: bridged along the curve
    valid = depth.valid.copy()
    valid[:, 100:140] = False  # failed the left-right check: not trusted, bridged too
    holed[95:116, 100:140] = 3.0
    holed[145:166, :] = np.nan  # nothing at all on the far candidate: no depth
    depth = DepthEstimate.from_arrays(
        holed,
        valid,
        depth.window,
        pre.Q,
        max_disparity=60,
        matcher="test",
        unit="mm",
        window_sizes=(3,),
    )
    lines = energy_lines(detection.candidates[:2], depth, pre, Parameters())
    assert np.allclose(lines[0].depth_m, 1.0)
    assert np.isnan(lines[1].depth_m).all() and np.isnan(lines[1].diameter_cm)
    doc = read_lines_json(write_lines_json(tmp_path / "l.json", lines, (W, H), stereo=True))
    assert doc["lines"][0]["depth_m"][200] == pytest.approx(1.0)
    assert doc["lines"][1]["depth_m"][0] is None and doc["lines"][1]["diameter_cm"] is None
    assert doc["lines"][1]["nearest_distance_m"] is None


def test_depth_overlay_colours_lines_and_adds_a_bar(final_lines):
    lines, _ = final_lines
    rgb = np.full((H, W, 3), 128, np.uint8)
    out = depth_overlay(rgb, lines)
    assert out.shape == (H, W + COLOUR_BAR_WIDTH, 3) and out.dtype == np.uint8
    near_colour, far_colour = out[105, 200], out[155, 200]
    assert near_colour[0] > near_colour[2] and far_colour[2] > far_colour[0]  # near red, far blue
    assert (out[50, 200] == out[50, 201]).all()  # background untouched by lines
    assert depth_overlay(rgb, ()).shape == out.shape


def test_horizontal_lines_are_flagged_and_labelled_with_a_range(final_lines, tmp_path):
    """The scene's lines are horizontal (epipolar): a range with '?' in orange, flagged in JSON."""
    from pipeline.overlays import FLAGGED_RGB

    lines, _ = final_lines
    near = lines[0]
    assert near.flags and "epipolar" in near.flags[0]
    lo, hi = near.nearest_interval_m
    assert lo <= near.nearest_distance_m <= hi
    assert near.label().endswith("m ?")
    out = depth_overlay(np.full((H, W, 3), 128, np.uint8), lines)
    assert np.all(out[..., :3] == FLAGGED_RGB, axis=-1).any()  # the flagged labels' text colour
    record = read_lines_json(write_lines_json(tmp_path / "l.json", lines, (W, H), stereo=True))[
        "lines"
    ][0]
    assert record["depth_reliable"] is False and "epipolar" in record["flags"][0]
    assert record["nearest_interval_m"][0] == pytest.approx(lo, abs=1e-6)
    assert record["model"]["support"] == 1.0 and len(record["depth_sigma_m"]) == len(near.centre)


def test_ply_is_read_by_open3d_and_open3d_files_by_us(tmp_path):
    """The numpy PLY writer's file is open3d's layout: each reads the other's (open3d installed)."""
    o3d = pytest.importorskip("open3d")
    rng = np.random.default_rng(4)
    points, colours = rng.normal(0, 3, (257, 3)), rng.uniform(0, 1, (257, 3))
    ours = write_point_cloud(tmp_path / "ours.ply", points, colours)
    cloud = o3d.io.read_point_cloud(str(ours), format="ply")
    np.testing.assert_array_equal(np.asarray(cloud.points), points)
    np.testing.assert_allclose(np.asarray(cloud.colors), np.rint(colours * 255) / 255, atol=1e-12)
    theirs = tmp_path / "theirs.ply"
    assert o3d.io.write_point_cloud(str(theirs), cloud, write_ascii=False)
    back_points, back_colours = read_point_cloud(theirs)
    np.testing.assert_array_equal(back_points, points)
    np.testing.assert_allclose(back_colours, np.rint(colours * 255) / 255, atol=1e-12)
    as_text = tmp_path / "text.ply"
    assert o3d.io.write_point_cloud(str(as_text), cloud, write_ascii=True)
    np.testing.assert_allclose(
        read_point_cloud(as_text)[0], points, rtol=1e-5, atol=1e-5
    )  # 6 digits
    (tmp_path / "cut.ply").write_bytes(ours.read_bytes()[:-10])
    with pytest.raises(FileFormatError, match="257 vertices announced"):
        read_point_cloud(tmp_path / "cut.ply")


def test_writing_a_ply_does_not_import_open3d(tmp_path):
    code = (
        "import sys, numpy as np; "
        "from pipeline.outputs import write_point_cloud, read_point_cloud; "
        f"write_point_cloud(r'{tmp_path / 'a.ply'}', np.ones((3, 3)), np.zeros((3, 3))); "
        f"read_point_cloud(r'{tmp_path / 'a.ply'}'); print('open3d' in sys.modules)"
    )
    done = subprocess.run(
        [sys.executable, "-c", code], capture_output=True, text=True, cwd=str(REPO)
    )
    assert done.stdout.strip() == "False", done.stderr
