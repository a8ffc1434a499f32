"""Stereo calibration (3.2.1.1-3.2.1.4) on real chessboard pairs, the calibration file, and bad
input."""

from __future__ import annotations

import math
from pathlib import Path

import cv2
import numpy as np
import pytest

from pipeline.calibration import BoardSpec, StereoCalibration, calibrate, intersect_rois, valid_roi
from pipeline.calibration_io import calibration_yaml, load_calibration, save_calibration
from pipeline.errors import Cancelled, FileFormatError, InputError, ParameterError
from pipeline.progress import CancelToken

SUBSET_IDS = ("02", "05", "08", "11", "14", "17", "20", "23")
BOARD = BoardSpec(9, 6)
AUTHOR_SIZE = (640, 512)


def _pairs(folder: Path, ids) -> tuple[list[Path], list[Path]]:
    return [folder / f"left{i}.jpg" for i in ids], [folder / f"right{i}.jpg" for i in ids]


@pytest.fixture(scope="module")
def subset_folder(test_data) -> Path:
    return test_data / "stereo-calibration"


@pytest.fixture(scope="module")
def subset_calibration(subset_folder) -> StereoCalibration:
    return calibrate(*_pairs(subset_folder, SUBSET_IDS), BOARD)


@pytest.fixture(scope="module")
def author(subset_folder) -> StereoCalibration:
    return load_calibration(
        subset_folder / "intrinsics.yml", subset_folder / "extrinsics.yml", image_size=AUTHOR_SIZE
    )


def _check_quality(calib: StereoCalibration, author: StereoCalibration, pairs: int) -> None:
    assert len(calib.used_pairs) == pairs and calib.skipped_pairs == ()
    assert calib.image_size == AUTHOR_SIZE
    assert calib.rms_stereo < 0.3, calib.rms_stereo
    assert calib.epipolar_error < 0.5, calib.epipolar_error
    for K in (calib.K1, calib.K2):
        for axis in (0, 1):
            assert abs(K[axis, axis] / author.K1[axis, axis] - 1) < 0.03, (K, author.K1)
    assert (
        len(calib.pair_errors)
        == len(calib.left_view_errors)
        == len(calib.pair_epipolar_errors)
        == pairs
    )
    assert max(calib.pair_errors) < 0.6
    assert calib.common_roi == intersect_rois(calib.roi1, calib.roi2)
    assert calib.common_roi[2] > 0.8 * AUTHOR_SIZE[0] and calib.common_roi[3] > 0.8 * AUTHOR_SIZE[1]
    assert calib.D1.shape == (1, 14) and calib.distortion_model == "rational"
    # CALIB_ZERO_DISPARITY: both rectified principal points coincide, so Q[3, 3] = 0.
    assert calib.P1[0, 2] == pytest.approx(calib.P2[0, 2]) and abs(calib.Q[3, 3]) < 1e-9
    assert calib.focal_px == pytest.approx(calib.Q[2, 3])


def test_subset_of_real_boards_meets_the_quality_bars(subset_calibration, author):
    _check_quality(subset_calibration, author, len(SUBSET_IDS))
    assert subset_calibration.used_pairs[0] == "left02.jpg + right02.jpg"


def test_all_25_real_pairs(shared_data):
    folder = shared_data / "stereo-calibration"
    ids = [f"{i:02d}" for i in range(1, 26)]
    author = load_calibration(
        folder / "intrinsics.yml", folder / "extrinsics.yml", image_size=AUTHOR_SIZE
    )
    calib = calibrate(*_pairs(folder, ids), BOARD)
    _check_quality(calib, author, 25)
    # The author's rig: same baseline direction; T in squares vs mm differ by the square size only.
    cos = float(calib.T.ravel() @ author.T.ravel()) / (
        np.linalg.norm(calib.T) * np.linalg.norm(author.T)
    )
    assert cos > 0.999


def test_standard_model_is_selectable(subset_folder, author):
    calib = calibrate(*_pairs(subset_folder, SUBSET_IDS[:6]), BOARD, rational=False)
    assert calib.D1.shape == (1, 5) and calib.distortion_model == "standard"
    assert calib.rms_stereo < 0.3 and calib.epipolar_error < 0.5


def test_stereo_rms_is_recomputed_with_the_full_distortion_model(subset_calibration, subset_folder):
    """Guards the OpenCV 5.1 workaround: the reported RMS is the full-model reprojection error of
    the raw corners."""
    c = subset_calibration
    obj = BOARD.object_points()
    grey = cv2.imread(str(subset_folder / "left02.jpg"), cv2.IMREAD_GRAYSCALE)
    found, corners = cv2.findChessboardCorners(
        grey, BOARD.pattern_size, flags=cv2.CALIB_CB_ADAPTIVE_THRESH | cv2.CALIB_CB_NORMALIZE_IMAGE
    )
    assert found
    corners = cv2.cornerSubPix(
        grey,
        corners.reshape(-1, 1, 2),
        (11, 11),
        (-1, -1),
        (cv2.TERM_CRITERIA_EPS + cv2.TERM_CRITERIA_MAX_ITER, 30, 1e-3),
    ).reshape(-1, 2)
    ok, rvec, tvec = cv2.solvePnP(obj, corners, c.K1, c.D1)
    projected = cv2.projectPoints(obj, rvec, tvec, c.K1, c.D1)[0].reshape(-1, 2)
    assert np.sqrt(((projected - corners) ** 2).sum(1).mean()) < 0.3
    # Truncating D1 to 5 coefficients (what OpenCV 5.1's stereoCalibrate does) must make it clearly
    # worse.
    truncated = cv2.projectPoints(obj, rvec, tvec, c.K1, c.D1[:, :5])[0].reshape(-1, 2)
    assert np.sqrt(((truncated - corners) ** 2).sum(1).mean()) > 1.0


def test_progress_reaches_one_and_cancel_stops(subset_folder):
    seen = []
    calibrate(*_pairs(subset_folder, SUBSET_IDS[:6]), BOARD, progress=lambda f, m: seen.append(f))
    assert seen[-1] == 1.0 and seen == sorted(seen)
    token = CancelToken()
    token.cancel()
    with pytest.raises(Cancelled):
        calibrate(*_pairs(subset_folder, SUBSET_IDS), BOARD, cancel=token)


# --------------------------------------------------------------------------- board spec
def test_board_spec_parse_and_points():
    board = BoardSpec.parse("9x6", 3.4, "mm")
    assert board.pattern_size == (9, 6) and board.square_size == 3.4 and board.unit == "mm"
    points = board.object_points()
    assert points.shape == (54, 3) and points.dtype == np.float32
    assert (
        np.allclose(points[1], (3.4, 0, 0))
        and np.allclose(points[9], (0, 3.4, 0))
        and np.all(points[:, 2] == 0)
    )
    for bad in ("9", "9x", "0x6", "ninexsix"):
        with pytest.raises(ParameterError):
            BoardSpec.parse(bad)
    with pytest.raises(ParameterError):
        BoardSpec(9, 6, square_size=-1)
    with pytest.raises(ParameterError):
        BoardSpec(9, 6, unit="inch")


# --------------------------------------------------------------------------- files
def test_save_load_round_trip(subset_calibration, tmp_path):
    path = save_calibration(subset_calibration, tmp_path / "calib.yml")
    loaded = load_calibration(path)
    for name in ("K1", "D1", "K2", "D2", "R", "T", "E", "F", "R1", "R2", "P1", "P2", "Q"):
        assert np.array_equal(getattr(loaded, name), getattr(subset_calibration, name)), name
    for name in (
        "image_size",
        "roi1",
        "roi2",
        "common_roi",
        "unit",
        "rms_left",
        "rms_right",
        "rms_stereo",
        "epipolar_error",
        "pair_errors",
        "left_view_errors",
        "right_view_errors",
        "pair_epipolar_errors",
        "used_pairs",
        "skipped_pairs",
        "board_corners",
        "square_size",
        "distortion_model",
        "rectify_alpha",
    ):
        assert getattr(loaded, name) == getattr(subset_calibration, name), name
    assert not list(tmp_path.glob(".*.tmp"))


def test_our_file_has_the_stereo_calib_keys(subset_calibration, tmp_path):
    path = save_calibration(subset_calibration, tmp_path / "calib.yml")
    fs = cv2.FileStorage(str(path), cv2.FILE_STORAGE_READ)
    for key in ("M1", "D1", "M2", "D2", "R", "T", "R1", "R2", "P1", "P2", "Q"):
        assert fs.getNode(key).mat() is not None, key
    assert (
        fs.getNode("format").string() == "catenary.calibration"
        and fs.getNode("version").real() == 1
    )
    assert np.allclose(fs.getNode("M1").mat(), subset_calibration.K1)


def test_unknown_keys_are_kept(subset_calibration, tmp_path):
    text = calibration_yaml(subset_calibration) + 'operator: "rig A"\nnotes:\n   lens: "4 mm"\n'
    (tmp_path / "a.yml").write_text(text)
    loaded = load_calibration(tmp_path / "a.yml")
    assert loaded.extra == {"operator": "rig A", "notes": {"lens": "4 mm"}}
    again = load_calibration(save_calibration(loaded, tmp_path / "b.yml"))
    assert again.extra == loaded.extra


def test_author_files_load_through_the_same_reader(author, subset_folder):
    assert author.K1[0, 0] == pytest.approx(518.0516, abs=1e-3)
    assert author.D1.shape == (1, 14) and author.P1.shape == (3, 4) and author.Q.shape == (4, 4)
    assert author.focal_px == pytest.approx(457.765239, abs=1e-5)
    # No ROIs in those files: computed from the maps; the author rectified with alpha = 1.
    rect = cv2.stereoRectify(
        author.K1,
        author.D1,
        author.K2,
        author.D2,
        AUTHOR_SIZE,
        author.R,
        author.T,
        flags=cv2.CALIB_ZERO_DISPARITY,
        alpha=1,
    )
    assert np.allclose(rect[4], author.Q, rtol=2e-3, atol=0.5)  # another OpenCV version, same rig
    for ours, opencv in ((author.roi1, rect[5]), (author.roi2, rect[6])):
        assert np.abs(np.subtract(ours, opencv)).max() <= 2
    # E, F computed from R, T: x2^T F x1 = 0 for corresponding rays.
    x1 = np.array([300.0, 200.0, 1.0])
    ray = np.linalg.inv(author.K1) @ x1 * 500
    x2 = author.K2 @ (author.R @ ray + author.T.ravel())
    x2 /= x2[2]
    assert abs(x2 @ author.F @ x1) < 1e-6


def test_valid_roi_agrees_with_stereo_rectify(subset_calibration):
    c = subset_calibration
    for K, D, R, P, roi in ((c.K1, c.D1, c.R1, c.P1, c.roi1), (c.K2, c.D2, c.R2, c.P2, c.roi2)):
        assert np.abs(np.subtract(valid_roi(K, D, R, P, c.image_size), roi)).max() <= 2


def test_author_intrinsics_alone_names_the_missing_key(subset_folder):
    with pytest.raises(FileFormatError) as err:
        load_calibration(subset_folder / "intrinsics.yml", image_size=AUTHOR_SIZE)
    assert (
        "'R'" in str(err.value)
        and "intrinsics.yml" in str(err.value)
        and "extrinsics" in str(err.value)
    )


def test_author_files_need_an_image_size(subset_folder):
    with pytest.raises(FileFormatError) as err:
        load_calibration(subset_folder / "intrinsics.yml", subset_folder / "extrinsics.yml")
    assert "image_size" in str(err.value)


def _without_key(text: str, key: str) -> str:
    """Drop ``key`` and its indented block from FileStorage YAML text."""
    out, skipping = [], False
    for line in text.splitlines():
        if line.startswith(f"{key}:"):
            skipping = True
            continue
        if skipping and line.startswith(" "):
            continue
        skipping = False
        out.append(line)
    return "\n".join(out) + "\n"


@pytest.mark.parametrize("key", ["M1", "D2", "R", "T", "P2", "Q"])
def test_missing_key_is_named(subset_calibration, tmp_path, key):
    path = tmp_path / "calib.yml"
    path.write_text(_without_key(calibration_yaml(subset_calibration), key))
    with pytest.raises(FileFormatError) as err:
        load_calibration(path)
    assert f"missing key '{key}'" in str(err.value) and str(path) in str(err.value)


def test_missing_key_in_the_extrinsics_file_names_that_file(subset_folder, tmp_path):
    path = tmp_path / "extrinsics.yml"
    path.write_text(_without_key((subset_folder / "extrinsics.yml").read_text(), "P1"))
    with pytest.raises(FileFormatError) as err:
        load_calibration(subset_folder / "intrinsics.yml", path, image_size=AUTHOR_SIZE)
    assert "missing key 'P1'" in str(err.value) and str(path) in str(err.value)


@pytest.mark.parametrize(
    "replacement, words",
    [
        (
            "Q: !!opencv-matrix\n   rows: 3\n   cols: 3\n   dt: d\n "
            "  data: [ 1., 0., 0., 0., 1., 0., 0., 0., 1. ]\n",
            ["Q", "4x4", "3x3"],
        ),
        ("Q: 3\n", ["Q", "opencv-matrix"]),
        (
            "Q: !!opencv-matrix\n   rows: 4\n   cols: 4\n   dt: d\n   data: [ 1., 2. ]\n",
            ["Q", "malformed"],
        ),
        (
            "Q: !!opencv-matrix\n   rows: 4\n   cols: 4\n   dt: d\n   data: [ 1., "
            "0., 0., 0., 0., 1., 0., 0., 0., 0., 0., .nan, 0., 0., 1., 0. ]\n",
            ["Q", "non-finite"],
        ),
    ],
)
def test_malformed_key_is_named(subset_calibration, tmp_path, replacement, words):
    path = tmp_path / "calib.yml"
    path.write_text(_without_key(calibration_yaml(subset_calibration), "Q") + replacement)
    with pytest.raises(FileFormatError) as err:
        load_calibration(path)
    assert str(path) in str(err.value)
    for word in words:
        assert word in str(err.value)


@pytest.mark.parametrize(
    "content, words",
    [
        ("", ["empty"]),
        ("hello: [1, 2\n", ["not valid OpenCV FileStorage YAML"]),
        ("just text\n", ["not valid OpenCV FileStorage YAML"]),
        (
            '%YAML:1.0\n---\nformat: "something.else"\nversion: 1\n',
            ["format", "not a calibration file"],
        ),
        (
            '%YAML:1.0\n---\nformat: "catenary.calibration"\nversion: 7\n',
            ["version", "unsupported"],
        ),
    ],
)
def test_bad_calibration_files(tmp_path, content, words):
    path = tmp_path / "calib.yml"
    path.write_text(content)
    with pytest.raises(FileFormatError) as err:
        load_calibration(path)
    assert str(path) in str(err.value)
    for word in words:
        assert word in str(err.value)


def test_bad_roi_and_binary_and_missing_files(subset_calibration, tmp_path):
    path = tmp_path / "calib.yml"
    path.write_text(
        _without_key(calibration_yaml(subset_calibration), "common_roi")
        + "common_roi: [ 0, 0, 0 ]\n"
    )
    with pytest.raises(FileFormatError, match="common_roi.*4 numbers"):
        load_calibration(path)
    path.write_bytes(b"\xff\xd8\xff\xe0binary")
    with pytest.raises(FileFormatError, match="not a text file"):
        load_calibration(path)
    with pytest.raises(InputError, match="no such calibration file"):
        load_calibration(tmp_path / "absent.yml")


# --------------------------------------------------------------------------- bad input to calibrate
def _blank(path: Path, size=(640, 512)) -> Path:
    cv2.imwrite(str(path), np.full((size[1], size[0]), 90, np.uint8))
    return path


def test_failing_pair_is_skipped_and_listed(subset_folder, tmp_path):
    left, right = _pairs(subset_folder, SUBSET_IDS)
    blank = _blank(tmp_path / "blank.png")
    calib = calibrate(left + [blank], right + [subset_folder / "right02.jpg"], BOARD)
    assert len(calib.used_pairs) == len(SUBSET_IDS)
    assert calib.skipped_pairs == ("blank.png + right02.jpg: board not found in the left view",)


def test_too_few_pairs_is_a_clear_error(subset_folder, tmp_path):
    left, right = _pairs(subset_folder, SUBSET_IDS[:3])
    blank = _blank(tmp_path / "blank.png")
    with pytest.raises(InputError) as err:
        calibrate(left + [blank], right + [blank], BOARD, min_pairs=6)
    message = str(err.value)
    assert (
        "only 3 of 4 pairs" in message
        and "at least 6" in message
        and "blank.png + blank.png" in message
    )


def test_no_board_in_any_pair(subset_folder):
    left, right = _pairs(subset_folder, SUBSET_IDS[:2])
    with pytest.raises(InputError) as err:
        calibrate(left, right, BoardSpec(7, 5))
    assert "found in none of the 2 pairs" in str(err.value) and str(subset_folder) in str(err.value)


def test_unreadable_missing_and_mismatched_images(subset_folder, tmp_path):
    left, right = _pairs(subset_folder, SUBSET_IDS[:2])
    broken = tmp_path / "broken.jpg"
    broken.write_bytes(b"not a jpeg at all")
    with pytest.raises(InputError, match=r"broken\.jpg: not a readable image"):
        calibrate([left[0], broken], right, BOARD)
    with pytest.raises(InputError, match=r"absent\.jpg: no such image file"):
        calibrate([left[0], tmp_path / "absent.jpg"], right, BOARD)
    small = _blank(tmp_path / "small.png", (320, 256))
    with pytest.raises(
        InputError, match=r"small\.png: image is 320x256 but .*left02\.jpg is 640x512"
    ):
        calibrate(left, [small, right[1]], BOARD)
    with pytest.raises(InputError, match="2 left images but 1 right"):
        calibrate(left, right[:1], BOARD)
    with pytest.raises(InputError, match="no calibration images"):
        calibrate([], [], BOARD)


def test_ideal_calibration_file_round_trip(tmp_path):
    ideal = StereoCalibration.ideal((320, 240), 400.0, 120.0, unit="mm")
    loaded = load_calibration(save_calibration(ideal, tmp_path / "ideal.yml"))
    assert (
        np.array_equal(loaded.Q, ideal.Q)
        and loaded.common_roi == (0, 0, 320, 240)
        and loaded.unit == "mm"
    )
    assert math.isnan(loaded.square_size) and loaded.used_pairs == ()
    assert loaded.baseline == pytest.approx(120.0)
