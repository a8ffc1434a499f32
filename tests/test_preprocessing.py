"""Pre-processing (3.2.1.3-3.2.1.6): rectification + crop, L*a*b* lightness, Yang's enhancement (eq.
28-30)."""

from __future__ import annotations

import cv2
import numpy as np
import pytest

from pipeline.calibration import BoardSpec, StereoCalibration, calibrate, find_board
from pipeline.errors import InputError, ParameterError
from pipeline.fileio import read_image
from pipeline.parameters import Parameters
from pipeline.preprocessing import (
    PreprocessedImage,
    PreprocessedPair,
    Rectifier,
    enhance,
    lab_lightness,
    preprocess_image,
    preprocess_pair,
)

IDS = ("02", "05", "08", "11", "14", "17", "20", "23")
BOARD = BoardSpec(9, 6)


def enhance_by_loops(L: np.ndarray, A: float, B: float) -> np.ndarray:
    """Eq. 28-30 evaluated literally, pixel by pixel, neighbours outside the image replicated."""
    h, w = L.shape
    G = np.zeros((h, w))
    for m in range(h):
        for n in range(w):
            sharp = bright = 0.0
            for i in (-1, 0, 1):
                for j in (-1, 0, 1):
                    if i == 0 and j == 0:
                        continue
                    here, there = (
                        float(L[m, n]),
                        float(L[min(max(m + i, 0), h - 1), min(max(n + j, 0), w - 1)]),
                    )
                    x = (here - there) / 255.0
                    sharp += np.sign(x) * abs(x) ** (3 / 5)
                    bright += ((here + there) / (2 * 255.0)) ** (3 / 2)
            G[m, n] = 2 * here - A * bright + B * sharp
    return G


@pytest.mark.parametrize("A, B", [(35.0, 12.0), (10.0, 40.0), (0.0, 0.0)])
def test_enhance_matches_a_loop_evaluation(A, B):
    rng = np.random.default_rng(7)
    L = (rng.random((11, 14)) * 255).astype(np.float32)
    L[3:6, :] = 250.0  # a bright bar and a dark pixel: large differences of both signs
    L[8, 4] = 0.0
    G = enhance(L, A, B)
    assert G.dtype == np.float32 and G.shape == L.shape
    assert np.abs(G - enhance_by_loops(L, A, B)).max() < 1e-3


def test_enhance_on_a_flat_image_is_the_brightness_curve():
    for c in (0.0, 60.0, 128.0, 255.0):
        G = enhance(np.full((5, 6), c, np.float32), 35.0, 12.0)
        assert np.allclose(G, 2 * c - 35.0 * 8 * (c / 255.0) ** 1.5, atol=1e-3)


def test_enhance_sharpens_with_a_sign_preserving_power_and_is_not_clipped():
    L = np.full((7, 7), 128.0, np.float32)
    L[3, 3] = 255.0
    G = enhance(L)
    flat = enhance(np.full((7, 7), 128.0, np.float32))[0, 0]
    assert G[3, 3] > 255.0  # overshoot kept (not clipped)
    assert G[3, 2] < flat and G[2, 2] < flat  # neighbours of a brighter pixel are lowered
    dark = L.copy()
    dark[3, 3] = 0.0
    assert enhance(dark)[3, 2] > flat  # ... and raised next to a darker one


def test_enhance_rejects_bad_input():
    with pytest.raises(InputError):
        enhance(np.zeros((3, 3, 3), np.float32))
    with pytest.raises(InputError):
        enhance(np.array([[np.nan, 1.0]], np.float32))
    with pytest.raises(ParameterError):
        enhance(np.zeros((3, 3), np.float32), gain_a=-1.0)


def test_lab_lightness_matches_matlab_rgb2lab_scaled_to_255():
    # MATLAB rgb2lab (sRGB, D65) L* of red, green, blue, white, black, grey 128.
    rgb = np.array(
        [[[255, 0, 0], [0, 255, 0], [0, 0, 255], [255, 255, 255], [0, 0, 0], [128, 128, 128]]],
        np.uint8,
    )
    matlab_L = np.array([53.2408, 87.7347, 32.2970, 100.0, 0.0, 53.5850])
    L = lab_lightness(rgb)
    assert L.dtype == np.float32
    assert np.abs(L[0] - matlab_L * 2.55).max() < 0.02 * 2.55
    assert np.allclose(lab_lightness(np.full((2, 2), 128, np.uint8)), L[0, 5], atol=1e-4)
    assert np.allclose(lab_lightness(rgb.astype(np.float32) / 255), L, atol=1e-3)
    with pytest.raises(InputError):
        lab_lightness(np.zeros((2, 2, 4), np.uint8))


# --------------------------------------------------------------------------- rectification
def _ideal_pair(shape=(48, 64)):
    rng = np.random.default_rng(3)
    left = rng.integers(0, 256, (*shape, 3), dtype=np.uint8)
    right = rng.integers(0, 256, (*shape, 3), dtype=np.uint8)
    return left, right, StereoCalibration.ideal((shape[1], shape[0]), 80.0, 120.0)


def test_ideal_calibration_is_the_identity():
    left, right, ideal = _ideal_pair()
    rectifier = Rectifier(ideal)
    out_left, out_right = rectifier.rectify(left, right)
    assert np.array_equal(out_left, left) and np.array_equal(out_right, right)
    assert rectifier.crop_offset == (0, 0) and np.array_equal(rectifier.Q, ideal.Q)
    params = Parameters()
    for rectified in (False, True):
        pair = preprocess_pair(left, right, ideal, params, rectified=rectified)
        assert np.array_equal(pair.left_rgb, left) and np.array_equal(pair.right_rgb, right)
        assert np.array_equal(pair.Q, ideal.Q) and pair.crop_offset == (0, 0)
        assert pair.focal_px == 80.0 and pair.baseline == pytest.approx(120.0) and pair.unit == "mm"
        assert np.allclose(pair.left_enhanced, enhance(lab_lightness(left), 35.0, 12.0))
        assert np.array_equal(pair.left_lightness, lab_lightness(left))


def test_preprocessed_pair_is_frozen():
    left, right, ideal = _ideal_pair()
    pair = preprocess_pair(left, right, ideal, Parameters())
    assert isinstance(pair, PreprocessedPair)
    for array in (pair.left_rgb, pair.left_lightness, pair.left_enhanced, pair.Q):
        assert not array.flags.writeable
    with pytest.raises(AttributeError):
        pair.focal_px = 1.0
    before = left[0, 0].copy()
    left[0, 0] = 255 - before  # the caller's array is copied, not shared
    assert np.array_equal(pair.left_rgb[0, 0], before)


def test_preprocess_image_uses_the_parameters():
    left, _, _ = _ideal_pair()
    result = preprocess_image(left, Parameters(enhancement_gain_a=10.0, enhancement_gain_b=3.0))
    assert isinstance(result, PreprocessedImage)
    assert np.allclose(result.enhanced, enhance(lab_lightness(left), 10.0, 3.0))
    assert np.array_equal(result.rgb, left)


def test_size_errors_name_the_image_and_the_problem():
    left, right, ideal = _ideal_pair()
    with pytest.raises(InputError, match=r"right image: image is 32x48 but left image is 64x48"):
        preprocess_pair(left, right[:, :32], ideal, Parameters())
    with pytest.raises(
        InputError, match=r"left image: image is 32x24 but the calibration's image size is 64x48"
    ):
        preprocess_pair(left[:24, :32], right[:24, :32], ideal, Parameters())
    with pytest.raises(InputError, match=r"common ROI"):
        preprocess_pair(left[:24, :32], right[:24, :32], ideal, Parameters(), rectified=True)
    other = StereoCalibration.ideal((64, 48), 90.0, 120.0)
    with pytest.raises(InputError, match="another calibration"):
        preprocess_pair(left, right, ideal, Parameters(), rectifier=Rectifier(other))


@pytest.fixture(scope="module")
def real(test_data):
    folder = test_data / "stereo-calibration"
    calib = calibrate(
        [folder / f"left{i}.jpg" for i in IDS], [folder / f"right{i}.jpg" for i in IDS], BOARD
    )
    return folder, calib


def test_rectified_real_pair_has_matching_rows(real):
    """Corners found again in the remapped, cropped images lie on the same rows (< 0.5 px)."""
    folder, calib = real
    rectifier = Rectifier(calib)
    errors = []
    for i in ("02", "14"):
        left, right = rectifier.rectify(
            read_image(folder / f"left{i}.jpg"), read_image(folder / f"right{i}.jpg")
        )
        assert (left.shape[1], left.shape[0]) == calib.rectified_size == rectifier.output_size
        corners = [
            find_board(cv2.cvtColor(view, cv2.COLOR_RGB2GRAY), BOARD) for view in (left, right)
        ]
        assert corners[0] is not None and corners[1] is not None
        errors.append(np.abs(corners[0][:, 1] - corners[1][:, 1]))
    assert np.concatenate(errors).mean() < 0.5


def test_cropped_q_gives_the_same_world_points(real):
    _, calib = real
    rectifier = Rectifier(calib)
    ox, oy = rectifier.crop_offset
    assert (ox, oy) == calib.common_roi[:2] and (ox, oy) != (0, 0)
    rng = np.random.default_rng(0)
    cropped = np.c_[
        rng.uniform(0, 500, 20), rng.uniform(0, 400, 20), rng.uniform(-80, -10, 20), np.ones(20)
    ]
    full = cropped + [ox, oy, 0, 0]
    world_cropped = (rectifier.Q @ cropped.T).T
    world_full = (calib.Q @ full.T).T
    assert np.allclose(
        world_cropped[:, :3] / world_cropped[:, 3:], world_full[:, :3] / world_full[:, 3:]
    )
    # The full-size rectified image holds the crop at the offset.
    left = read_image(real[0] / "left05.jpg")
    right = read_image(real[0] / "right05.jpg")
    full_left, _ = rectifier.rectify(left, right, crop=False)
    crop_left, _ = rectifier.rectify(left, right)
    w, h = calib.rectified_size
    assert np.array_equal(full_left[oy : oy + h, ox : ox + w], crop_left)
    pair = preprocess_pair(left, right, calib, Parameters(), rectifier=rectifier)
    assert np.array_equal(pair.Q, rectifier.Q) and pair.crop_offset == (ox, oy)
    # A project pair already rectified + cropped takes the same Q without remapping.
    again = preprocess_pair(pair.left_rgb, pair.right_rgb, calib, Parameters(), rectified=True)
    assert np.array_equal(again.Q, pair.Q) and np.array_equal(
        again.left_enhanced, pair.left_enhanced
    )


def test_rectifier_rejects_a_pair_of_another_size(real):
    _, calib = real
    image = np.zeros((480, 640, 3), np.uint8)
    with pytest.raises(
        InputError, match=r"left\.png: image is 640x480 but the calibration's image size is 640x512"
    ):
        Rectifier(calib).rectify(image, image, left_name="left.png", right_name="right.png")
