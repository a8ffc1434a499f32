"""The whole method on generated scenes (pipeline.synthetic): 3D filtering, stereo depth, empty and
noise pairs.

Scenes use TABLE 7's rig (f = 491.25 px, B = 30 mm) on a 640x360 crop of its
1920x1080 sensor, so pixels and disparities are the rig's. Lines are drawn
where the method can measure them: their nearest visible point at
0.8-2.5 m and diameters 9-18 mm, inside TABLE 7's Wmin-Wmax (0.75-2 cm).
Farther, a line is narrower than Canny's smoothing (sigma = sqrt 2) and its
border distance stays near 3 px whatever its width, so 3.2.5.2 measures more
than Wmax beyond about f Wmax / 3 px = 3.3 m; at the bounds of Wmin-Wmax one
pixel of border rounding decides. Both are properties of the method, not of
these tests.
"""

from __future__ import annotations

import numpy as np
import pytest
from scipy import ndimage

from annotations.matching import score_stage
from pipeline.calibration import StereoCalibration
from pipeline.errors import Cancelled
from pipeline.filtering_3d import centre_pixels, depth_resolution
from pipeline.parameters import Parameters
from pipeline.progress import CancelToken
from pipeline.run import LINE_STAGES, STAGES, run_mono, run_pipeline
from pipeline.synthetic import SceneConfig, generate_pair

WORKING_RANGE = SceneConfig(
    image_size=(640, 360),
    focal_px=491.25,
    line_distance_mm=(800.0, 2500.0),
    line_diameter_mm=(9.0, 18.0),
)
SEEDS = range(16)


@pytest.fixture(scope="module")
def runs():
    out = []
    for seed in SEEDS:
        pair = generate_pair(seed, WORKING_RANGE)
        # the method's own stages and candidates: 3D filtering sees every border-pair candidate
        # (tests/test_verification.py: verification; tests/test_detection_2d.py: ridge candidates)
        result = run_pipeline(
            pair.left_rgb,
            pair.right_rgb,
            pair.calibration,
            Parameters(verification="off", ridge_sigma=0.0),
            rectified=True,
        )
        out.append((pair, result))
    return out


@pytest.mark.slow
def test_3d_filtering_divides_false_positives_and_keeps_the_lines(runs):
    P = tp_2d = tp_3d = fp_2d = fp_3d = 0
    for pair, result in runs:
        before = score_stage(result.detection_2d.candidates, pair.instance_mask_left)
        after = score_stage(result.filtering_3d.kept, pair.instance_mask_left)
        P += before.P
        tp_2d, tp_3d = tp_2d + before.TP, tp_3d + after.TP
        fp_2d, fp_3d = fp_2d + before.FP, fp_3d + after.FP
    n = len(runs)
    fppi_2d, fppi_3d = fp_2d / n, fp_3d / n
    tpr_2d, tpr_3d = tp_2d / P, tp_3d / P
    print(
        f"\nFPPI {fppi_2d:.1f} -> {fppi_3d:.1f} (/{fppi_2d / max(fppi_3d, 1e-9):.1f}); "
        f"TPR {tpr_2d:.1%} -> {tpr_3d:.1%} over {P} lines in {n} scenes"
    )
    assert P >= 30 and fppi_2d > 10  # the scenes do hold lines and line-like clutter
    assert fppi_3d * 5 <= fppi_2d
    assert tpr_2d - tpr_3d <= 0.05


@pytest.mark.slow
def test_stereo_depth_of_detected_lines_is_within_the_depth_resolution(runs):
    """Eq. 19 with r = 1 px, at every centre point of every final line that is a correct
    detection."""
    within = []
    for pair, result in runs:
        truth = pair.instance_mask_left
        h, w = truth.shape
        _, (near_y, near_x) = ndimage.distance_transform_edt(truth == 0, return_indices=True)
        fb = pair.calibration.focal_px * pair.calibration.baseline  # px mm
        score = score_stage([line.line for line in result.lines], truth)
        correct = {m.id for m in score.matches if m.correct}
        for line in result.lines:
            if line.id not in correct:
                continue
            c = centre_pixels(line.line, (h, w))
            z_true = pair.depth_left[
                near_y[c[:, 1], c[:, 0]], near_x[c[:, 1], c[:, 0]]
            ]  # mm, nearest line pixel
            z_stereo = line.depth_m * 1000.0
            within.append(np.abs(z_stereo - z_true) <= depth_resolution(z_true, fb, 1.0))
    within = np.concatenate(within)
    print(f"\n{within.mean():.1%} of {within.size} centre points within the depth resolution")
    assert within.size > 2000
    assert within.mean() >= 0.90


@pytest.mark.slow
def test_result_holds_every_stage_with_timings(runs):
    pair, result = runs[0]
    assert list(result.timings) == list(STAGES) + ["outputs", "total"]
    assert all(v >= 0 for v in result.timings.values())
    stage_lines = result.stage_lines()
    assert list(stage_lines) == list(LINE_STAGES)
    assert stage_lines["3D filtering"] == result.filtering_3d.kept
    assert [line.line for line in result.lines] == list(result.growing.lines)
    assert len(result.filtering_3d.measurements) == len(result.detection_2d.candidates)
    removed = {r.subject_id for r in result.filtering_3d.rejections}
    assert removed == {c.id for c in result.filtering_3d.removed}


def _no_lines_scene():
    return SceneConfig(
        image_size=(480, 270),
        focal_px=491.25,
        line_count=(0, 0),
        trees=(0, 0),
        wall_probability=0.0,
        fence_probability=0.0,
        pole_probability=0.0,
    )


def test_pair_without_lines_reports_none():
    pair = generate_pair(3, _no_lines_scene())
    result = run_pipeline(
        pair.left_rgb, pair.right_rgb, pair.calibration, Parameters(), rectified=True
    )
    assert result.lines == () and result.growing.lines == ()


def test_noise_pair_reports_no_lines():
    rng = np.random.default_rng(11)
    left = rng.integers(0, 256, (270, 480, 3), dtype=np.uint8)
    right = rng.integers(0, 256, (270, 480, 3), dtype=np.uint8)
    calibration = StereoCalibration.ideal((480, 270), 491.25, 30.0, unit="mm")
    progress = []
    result = run_pipeline(
        left, right, calibration, Parameters(), progress=lambda f, m: progress.append(f)
    )
    assert result.lines == ()
    assert progress[-1] == 1.0 and progress == sorted(progress)
    assert run_mono(left, Parameters()).detection_2d is not None


def test_cancel_stops_the_pipeline():
    pair = generate_pair(1, SceneConfig(image_size=(320, 180)))
    token = CancelToken()
    calls = []

    def progress(fraction, message):
        calls.append(message)
        if "depth" in message or "2D" in message:
            token.cancel()

    with pytest.raises(Cancelled):
        run_pipeline(
            pair.left_rgb,
            pair.right_rgb,
            pair.calibration,
            Parameters(),
            rectified=True,
            progress=progress,
            cancel=token,
        )
    assert not any("growing" in m for m in calls)
