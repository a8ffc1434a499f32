"""The dense disparity map shown and exported (pipeline/dense_map.py, Parameters.dense_matcher).

The default dense map meets tuned StereoSGBM on a Middlebury pair while
the line stages keep reading the method's SAD (their results do not
change); a run nobody looks at (``detect`` without ``--disparity``) does
not compute it, a pickled result computes it where it is read, and what the
disparity overlay shows is what the PFM / KITTI PNG exports hold.
"""

from __future__ import annotations

import pickle

import numpy as np
import pytest
from test_depth import bad_rates, middlebury

from gui.cli.commands.detect import write_pair_outputs
from pipeline import overlays
from pipeline.depth import DepthEstimate, estimate_depth
from pipeline.disparity_io import read_kitti_png, read_pfm
from pipeline.fileio import read_image
from pipeline.locations import resource
from pipeline.parameters import Parameters
from pipeline.run import run_pipeline
from pipeline.synthetic import SceneConfig, generate_pair


def test_default_dense_map_meets_tuned_sgbm_on_middlebury_teddy(test_data):
    if not (test_data / "middlebury" / "teddy" / "groundtruth.png").is_file():
        pytest.skip("Middlebury teddy is absent from tests/data/middlebury")
    pair, truth, mask, _ = middlebury(test_data, "teddy")
    estimate = estimate_depth(pair, Parameters())
    assert estimate.dense.matcher == Parameters().dense_matcher == "census_sgm"
    dense = bad_rates(estimate.dense.disparity, truth, mask)
    sgbm = bad_rates(estimate_depth(pair, Parameters(matcher="sgbm")).disparity, truth, mask)
    lines = bad_rates(estimate.disparity, truth, mask)  # the SAD the line stages read
    print(f"\nteddy bad-1/bad-2: dense {dense}, StereoSGBM {sgbm}, lines' SAD {lines}")
    assert dense[0] <= sgbm[0] and dense[1] <= sgbm[1]
    assert lines[0] > dense[0]  # a different map: the SAD alone misses the target here


@pytest.fixture(scope="module")
def scene():
    return generate_pair(7, SceneConfig(image_size=(480, 270)))


def run(scene, params):
    return run_pipeline(scene.left_rgb, scene.right_rgb, scene.calibration, params, rectified=True)


@pytest.fixture(scope="module")
def result(scene):
    return run(scene, Parameters())


def test_a_run_does_not_compute_the_dense_map_and_a_pickled_copy_computes_it_alike(result):
    assert not result.depth.dense.computed
    copy = pickle.loads(pickle.dumps(result))
    assert not copy.depth.dense.computed
    np.testing.assert_array_equal(copy.depth.dense.disparity, result.depth.dense.disparity)
    assert result.depth.dense.computed


def test_the_line_stages_read_the_same_disparities_whatever_the_dense_matcher(scene, result):
    sad = run(scene, Parameters(dense_matcher="variable_window_sad"))
    assert len(result.lines) == len(sad.lines) > 0
    for a, b in zip(result.lines, sad.lines, strict=True):
        np.testing.assert_array_equal(a.disparity, b.disparity)
        np.testing.assert_array_equal(a.depth_m, b.depth_m)
    assert sad.depth.dense.matcher == "variable_window_sad"
    np.testing.assert_array_equal(sad.depth.dense.disparity, sad.depth.disparity)
    shown, read = result.depth.dense.disparity, result.depth.disparity
    assert np.mean(np.abs(shown - read) > 1) > 0.01  # census_sgm's own map, not the SAD's


def test_the_dense_map_is_its_matchers_own_map(scene):
    """The dense map matched from the views (exposure gains applied as for the lines) equals the
    map of the same matcher used for the lines."""
    from pipeline.preprocessing import preprocess_pair

    params = Parameters()
    pre = preprocess_pair(scene.left_rgb, scene.right_rgb, scene.calibration, params, None, True)
    shown = estimate_depth(pre, params).dense
    own = estimate_depth(pre, params.replace(matcher=params.dense_matcher))
    assert shown.matcher == own.matcher == own.dense.matcher
    np.testing.assert_array_equal(shown.disparity, own.disparity)
    np.testing.assert_array_equal(shown.valid, own.valid)


def test_the_dissertation_preset_shows_the_methods_own_map():
    preset = Parameters.load(resource("presets", "dissertation.json"))
    assert preset.matcher == preset.dense_matcher == "variable_window_sad"


def test_outputs_without_disparity_do_not_compute_the_dense_map(scene, tmp_path):
    """``catenary detect`` without ``--disparity``: every other output, no dense map matched."""
    plain = run(scene, Parameters())
    names = {path.name for path in write_pair_outputs(plain, tmp_path)}
    assert "lines.json" in names and not names & {"disparity.pfm", "04_disparity.png"}
    assert not plain.depth.dense.computed and not plain.depth.maps.complete


def test_what_the_overlay_shows_is_what_is_exported(result, tmp_path):
    write_pair_outputs(result, tmp_path, disparity=True)
    exported = read_pfm(tmp_path / "disparity.pfm")
    shown = result.depth.dense.disparity
    np.testing.assert_array_equal(exported, shown)
    kitti = read_kitti_png(tmp_path / "disparity_kitti.png")
    assert np.nanmax(np.abs(kitti - shown)) <= 0.5 / 256
    from_file = DepthEstimate.from_arrays(
        exported,
        result.depth.dense.valid,
        result.depth.dense.window,
        result.depth.Q,
        result.depth.max_disparity,
        result.depth.dense.matcher,
        result.depth.unit,
        (7,),
    )
    overlay = overlays.disparity_overlay(from_file)
    written = read_image(tmp_path / "04_disparity.png")
    body = (slice(40, None), slice(None))  # below the title, which names the lines' matcher too
    np.testing.assert_array_equal(written[body], overlay[body])
    assert not np.array_equal(  # the SAD the lines read would be drawn differently
        overlays.disparity_overlay(
            DepthEstimate.from_arrays(
                result.depth.disparity,
                result.depth.valid,
                result.depth.window,
                result.depth.Q,
                result.depth.max_disparity,
                result.depth.matcher,
                result.depth.unit,
                (3, 5, 7, 9),
            )
        )[body],
        written[body],
    )
