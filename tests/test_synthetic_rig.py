"""The raw rig: boards that calibrate back to it, footage that reads back frame-exactly with its
sync truth."""

from __future__ import annotations

import cv2
import numpy as np
import pytest

from pipeline.calibration_io import load_calibration
from pipeline.errors import ParameterError
from pipeline.synthetic.boards import BoardConfig, write_boards
from pipeline.synthetic.footage import FootageConfig, read_frames, sync_schedule, write_footage
from pipeline.synthetic.rig import DistortedView, RawRig


def test_distorted_view_inverts_the_lens_model_exactly():
    rig = RawRig.default((320, 180))
    view = DistortedView(rig, "right")
    norm = view.normalised.reshape(-1, 2)
    points = np.concatenate([norm, np.ones((len(norm), 1))], axis=1)
    back = cv2.projectPoints(points, np.zeros(3), np.zeros(3), rig.K2, rig.D2)[0].reshape(-1, 2)
    ys, xs = np.mgrid[0:180, 0:320]
    assert np.abs(back - np.stack([xs.ravel(), ys.ravel()], axis=1)).max() < 1e-6
    # the ideal canvas holds every raw pixel
    assert (view.map_x >= 0).all() and (view.map_x < view.ideal_size[0] - 1).all()


@pytest.mark.slow
def test_boards_calibrate_back_to_the_rig(tmp_path):
    from pipeline.calibration import BoardSpec, calibrate

    rig = RawRig.default()
    config = BoardConfig(image_size=(960, 540), pairs=12)
    paths = write_boards(tmp_path, rig, config, seed=3)
    truth = rig.scaled((960, 540))
    calib = calibrate(
        [p[0] for p in paths], [p[1] for p in paths], BoardSpec(9, 6, 25.0, "mm"), rational=True
    )
    for got, want in (
        (calib.K1[0, 0], truth.K1[0, 0]),
        (calib.K1[1, 1], truth.K1[1, 1]),
        (calib.K2[0, 0], truth.K2[0, 0]),
        (calib.K2[1, 1], truth.K2[1, 1]),
    ):
        assert got == pytest.approx(want, rel=0.01)
    assert np.linalg.norm(calib.T) == pytest.approx(truth.baseline, rel=0.02)
    assert calib.rms_stereo < 0.3 and calib.rms_left < 0.3 and calib.rms_right < 0.3
    assert len(calib.used_pairs) >= 10


def test_sync_schedule_follows_the_model():
    config = FootageConfig(duration_s=10.0, fps=25.0, offset_frames=7, clock_ratio=1.0008, drops=3)
    truth = sync_schedule(config, np.random.default_rng(1), 100.0)
    slots = np.array(truth.right_slots)
    assert len(truth.dropped_slots) >= 3 and len(slots) == 250 - len(truth.dropped_slots)
    gaps = np.diff(slots)
    assert (gaps >= 1).all() and (gaps > 1).sum() == 3 and gaps.max() <= 3  # 3 drops of 1-2 frames
    for s, m, t in zip(slots, truth.right_to_left, truth.right_times, strict=True):
        exposure = (s - 7) / 1.0008
        if m is None:
            assert exposure < -0.5 or exposure > 249.5
        else:
            assert abs(m - exposure) <= 0.5
            assert abs(truth.left_times[m] - t) <= 0.5 / 25 + 1e-9
    # the first left frames have no right frame before the offset is used up: right frame 7 is left
    # frame 0
    assert truth.right_to_left[7] == 0


def test_footage_reads_back_frame_exactly_with_its_truth(tmp_path):
    config = FootageConfig(
        image_size=(256, 144), duration_s=1.2, offset_frames=3, drops=2, drop_length=(1, 2)
    )
    doc = write_footage(tmp_path, RawRig.default(), config, seed=5)
    left, right = read_frames(tmp_path / "left.avi"), read_frames(tmp_path / "right.avi")
    assert len(left) == doc["left_frames"] == 30
    assert (
        len(right)
        == doc["right_frames"]
        == len(doc["right"])
        == 30 - sum(d["length"] for d in doc["drops"])
    )
    assert left[0].shape == (144, 256, 3)
    # frame-accurate: a second read and random access give the same pixels
    again = read_frames(tmp_path / "right.avi")
    assert all(np.array_equal(a, b) for a, b in zip(right, again, strict=True))
    capture = cv2.VideoCapture(str(tmp_path / "right.avi"))
    capture.set(cv2.CAP_PROP_POS_FRAMES, 17)
    ok, frame = capture.read()
    capture.release()
    assert ok and np.array_equal(cv2.cvtColor(frame, cv2.COLOR_BGR2RGB), right[17])
    # the rig moves: consecutive frames differ, far frames differ more
    d1 = np.abs(left[1].astype(int) - left[0].astype(int)).mean()
    d20 = np.abs(left[25].astype(int) - left[0].astype(int)).mean()
    assert 0 < d1 < d20
    # truth: every right frame names its slot, time and the left frame nearest in time
    for entry in doc["right"]:
        if entry["left_frame"] is not None:
            assert (
                abs(doc["left"][entry["left_frame"]]["time_s"] - entry["time_s"])
                <= 0.5 / config.fps + 1e-6
            )
    assert doc["files"] == {
        "left": "left.avi",
        "right": "right.avi",
        "calibration": "calibration.yml",
    }
    # the raw rig's calibration at the footage's size rectifies these frames
    calibration = load_calibration(tmp_path / "calibration.yml")
    assert calibration.image_size == (256, 144)
    assert np.allclose(calibration.K1, RawRig.default().scaled((256, 144)).K1) and np.allclose(
        calibration.D1.ravel(), RawRig.default().D1
    )
    assert not list(tmp_path.glob(".*partial*")), "temporary video files are renamed or removed"


def test_same_seed_same_footage_bytes(tmp_path):
    config = FootageConfig(image_size=(160, 90), duration_s=0.4, offset_frames=1, drops=0)
    write_footage(tmp_path / "a", RawRig.default(), config, seed=2)
    write_footage(tmp_path / "b", RawRig.default(), config, seed=2)
    for name in ("left.avi", "right.avi", "sync_truth.json"):
        assert (tmp_path / "a" / name).read_bytes() == (tmp_path / "b" / name).read_bytes()


@pytest.mark.parametrize(
    "make, words",
    [
        (lambda: FootageConfig(offset_frames=10**6), ["offset_frames", "1000000"]),
        (lambda: FootageConfig(clock_ratio=2.0), ["clock_ratio", "2.0"]),
        (lambda: FootageConfig(codec="H264"), ["codec", "H264"]),
        (lambda: BoardConfig(square_mm=-2.0), ["square_mm", "-2.0"]),
        (lambda: BoardConfig(columns=1), ["columns", "1"]),
        (lambda: RawRig.default(baseline_mm=0.0), ["baseline_mm", "0.0"]),
    ],
)
def test_bad_rig_parameters_are_refused_by_name_and_value(make, words):
    with pytest.raises(ParameterError) as info:
        make()
    for word in words:
        assert word in str(info.value)
