"""Stereo ground truth (issue 21): right-view strokes, their proposal and the depth they give."""

from __future__ import annotations

import json

import numpy as np
import pytest

from annotations import stereo_truth as st
from annotations.sample import truth_strokes
from annotations.truth import LineInstance, Stroke, Truth, load_truth, save_truth
from pipeline.depth import max_disparity_for
from pipeline.errors import FileFormatError
from pipeline.filtering_3d import depth_resolution
from pipeline.synthetic import SceneConfig, generate_pair

SIZE = (960, 540)
SEEDS = (1, 2, 4)


@pytest.fixture(scope="module")
def pairs():
    return [generate_pair(seed, SceneConfig(image_size=SIZE)) for seed in SEEDS]


def _dmax(calibration) -> int:
    return max_disparity_for(calibration.Q, calibration.unit, 50.0, SIZE[0])


# ---------------------------------------------------------------------- format
def test_right_strokes_round_trip_and_version_1_still_reads(tmp_path):
    line = LineInstance(
        1,
        (Stroke("polyline", ((10, 5), (12, 60)), 3.0),),
        right_strokes=(Stroke("polyline", ((7.5, 5), (9.5, 60)), 3.0),),
    )
    truth = Truth("p", (64, 64), (line,))
    path = save_truth(truth, tmp_path / "p.json")
    doc = json.loads(path.read_text())
    assert doc["version"] == 2 and doc["lines"][0]["right_strokes"][0]["points"] == [
        [7.5, 5.0],
        [9.5, 60.0],
    ]
    back = load_truth(path)
    assert back == truth and back.has_stereo and back.lines[0].right_mask((64, 64)).sum() > 0
    assert back.with_right_strokes(1, ()).has_stereo is False
    doc["version"] = 1
    doc["lines"][0].pop("right_strokes")
    path.write_text(json.dumps(doc))
    old = load_truth(path)
    assert (
        old.lines[0].strokes == line.strokes
        and old.lines[0].right_strokes == ()
        and not old.has_stereo
    )


def test_a_bad_right_stroke_names_its_field(tmp_path):
    truth = Truth(
        "p",
        (64, 64),
        (
            LineInstance(
                1,
                (Stroke("brush", ((1, 1),), 2.0),),
                right_strokes=(Stroke("brush", ((1, 1),), 2.0),),
            ),
        ),
    )
    path = save_truth(truth, tmp_path / "p.json")
    doc = json.loads(path.read_text())
    doc["lines"][0]["right_strokes"][0]["width"] = -1
    path.write_text(json.dumps(doc))
    with pytest.raises(FileFormatError, match=r"lines\[0\]\.right_strokes\[0\]\.width"):
        load_truth(path)


# ---------------------------------------------------------------------- generated truth
def test_generated_right_strokes_follow_the_exact_right_mask(pairs):
    """The right strokes' row crossings sit on the centre of the right instance mask's thin row
    runs."""
    offsets = []
    for pair in pairs:
        truth = truth_strokes(pair, "p")
        for line in truth.lines:
            polylines = st.centre_polylines(line.right_strokes)
            mask = pair.instance_mask_right == line.id
            for y in range(mask.shape[0]):
                xs = np.flatnonzero(mask[y])
                if (
                    len(xs) > 0 and xs[-1] - xs[0] <= 3
                ):  # a thin run: the line crosses this row steeply
                    cross = st._row_crossings(polylines, float(y))
                    if len(cross):
                        offsets.append(np.min(np.abs(cross - xs.mean())))
    offsets = np.array(offsets)
    assert len(offsets) > 500
    assert np.median(offsets) < 0.3 and np.mean(offsets <= 1.0) >= 0.95


def test_depth_from_stereo_strokes_is_within_the_eq19_resolution(pairs):
    """Target: >= 95 % of measurable points within one disparity step (eq. 19) of the exact
    depth."""
    within, measured = 0, 0
    for pair in pairs:
        calib = pair.calibration
        fb = calib.focal_px * calib.baseline
        for line in truth_strokes(pair, "p").lines:
            sl = st.stereo_line(line, calib.Q, _dmax(calib))
            if sl is None:
                continue
            xi = np.clip(np.rint(sl.points_left[:, 0]).astype(int), 0, SIZE[0] - 1)
            yi = np.clip(np.rint(sl.points_left[:, 1]).astype(int), 0, SIZE[1] - 1)
            on = pair.instance_mask_left[yi, xi] == line.id  # the exact depth there is the wire's
            m = sl.measurable & on
            z_true = pair.depth_left[yi[m], xi[m]].astype(np.float64)
            within += int(
                np.count_nonzero(np.abs(sl.depth[m] - z_true) <= depth_resolution(z_true, fb, 1.0))
            )
            measured += int(np.count_nonzero(m))
            assert np.allclose(sl.xyz[m, 2], fb / sl.disparity[m])  # Q gives Z = f B / d
    assert measured > 2000
    assert within / measured >= 0.95


def test_near_horizontal_stretches_are_not_measurable():
    flat = Stroke("polyline", ((10, 50), (200, 52)), 2.0)  # under 1 degree from the rows
    steep = Stroke("polyline", ((20, 10), (60, 150)), 2.0)
    line = LineInstance(
        1,
        (flat, steep),
        right_strokes=(
            Stroke("polyline", ((5, 50), (195, 52)), 2.0),
            Stroke("polyline", ((14, 10), (54, 150)), 2.0),
        ),
    )
    Q = np.array([[1, 0, 0, -100], [0, 1, 0, -80], [0, 0, 0, 500.0], [0, 0, 1 / 30.0, 0]])
    sl = st.stereo_line(line, Q, 40)
    n_flat = len(st.resample(flat.points_array()))
    assert not sl.measurable[:n_flat].any() and sl.measurable[n_flat:].all()
    assert np.allclose(sl.disparity[n_flat:], 6.0)
    assert np.allclose(sl.depth[n_flat:], 500.0 * 30.0 / 6.0)


# ---------------------------------------------------------------------- proposals
def test_proposed_right_strokes_land_on_the_true_right_centre_line(pairs):
    """Target: >= 95 % of points of lines not near horizontal within 0.5 px of the right centre
    line."""
    distances = []
    for pair in pairs:
        truth = truth_strokes(pair, "p")
        for sl in pair.lines:
            right = st.centre_polylines(truth.line(sl.id).right_strokes)
            for run in sl.visible_runs():
                width = float(np.maximum(sl.diameter_px[run], 1.0).mean())
                proposal = st.propose_right(
                    sl.points_left[run],
                    pair.left_rgb,
                    pair.right_rgb,
                    _dmax(pair.calibration),
                    width,
                )
                steep = st.crosses_rows(proposal.points_left, 10.0)
                distances.append(st.distance_to_polylines(proposal.points_right[steep], right))
    distances = np.concatenate(distances)
    assert len(distances) > 3000
    assert np.mean(distances <= 0.5) >= 0.95
