"""Footage indexing and frame-exact random access (annotations.footage)."""

from __future__ import annotations

import cv2
import numpy as np
import pytest
from sync_footage import write_test_footage

import annotations.footage as footage
import annotations.footage_index as footage_index
from annotations.footage import open_stream
from annotations.footage_index import index_stream
from pipeline.errors import FileFormatError, InputError


def _decode_all(path) -> list[np.ndarray]:
    """Reference frames: one plain sequential decode with OpenCV, independent of the module."""
    capture = cv2.VideoCapture(str(path))
    frames = []
    while True:
        ok, frame = capture.read()
        if not ok:
            break
        frames.append(cv2.cvtColor(frame, cv2.COLOR_BGR2RGB))
    capture.release()
    return frames


@pytest.fixture(
    scope="module", params=[("MJPG", "avi"), ("mp4v", "mp4")], ids=["mjpg-avi", "mpeg4-mp4"]
)
def video(request, tmp_path_factory):
    fourcc, ext = request.param
    truth = write_test_footage(
        tmp_path_factory.mktemp(fourcc),
        left_count=90,
        offset=3,
        right_drops=((40, 1),),
        fourcc=fourcc,
        ext=ext,
    )
    return truth.left, _decode_all(truth.left)


def test_index_counts_frames_and_reads_timestamps(video):
    path, reference = video
    index = index_stream(path)
    assert index.frame_count == len(reference) == 90
    assert index.frame_size == (320, 180)
    assert index.fps == pytest.approx(25.0)
    assert index.timestamps is not None
    assert np.allclose(np.diff(index.timestamps), 0.04, atol=1e-3)
    assert index.motion.shape == (90, footage_index.MOTION_LAGS)
    assert np.isnan(index.motion[0]).all() and np.all(index.motion_energy[1:] > 0.5)


def test_stepping_back_and_forth_returns_identical_frames(video):
    path, reference = video
    stream = open_stream(path, cache_bytes=8 * 320 * 180 * 3)  # a small cache: forces seeks
    n = stream.frame_count
    order = list(range(0, n)) + list(range(n - 1, -1, -1))  # forward, then every step back
    order += [50, 40, 30, 31, 20, 10, 0, 10, 89, 79, 69, 70, 71, 5, 88, 2]  # +-10 jumps
    order += list(np.random.default_rng(3).integers(0, n, 40))
    for i in order:
        frame = stream.frame(int(i))
        assert np.array_equal(frame, reference[int(i)]), (
            f"frame {i} differs from the sequential decode"
        )
    assert stream.stats.seeks > 0  # the test did exercise seeking, not only the cache


def test_cold_backward_stepping_from_the_end(video):
    path, reference = video
    stream = open_stream(path, cache_bytes=4 * 320 * 180 * 3)
    for i in range(stream.frame_count - 1, stream.frame_count - 30, -1):
        assert np.array_equal(stream.frame(i), reference[i])
    with pytest.raises(ValueError):
        stream.frame(3)[0, 0, 0] = 1  # frames are shared with the cache: read-only


class _WrongSeeks:
    """A capture whose frame seeks land ``miss`` frames away from the target (as with bad keyframe
    seeks)."""

    def __init__(self, capture, miss: int):
        self.capture, self.miss = capture, miss

    def set(self, prop, value):
        if prop == cv2.CAP_PROP_POS_FRAMES:
            value = max(0.0, value + self.miss)
        return self.capture.set(prop, value)

    def __getattr__(self, name):
        return getattr(self.capture, name)


@pytest.mark.parametrize("miss", [-3, 2])
def test_seeks_that_land_elsewhere_are_corrected(video, monkeypatch, miss):
    path, reference = video
    stream = open_stream(path, cache_bytes=2 * 320 * 180 * 3)
    real_open = footage.open_capture
    monkeypatch.setattr(footage, "open_capture", lambda p: _WrongSeeks(real_open(p), miss))
    for i in (70, 60, 59, 20, 85, 10, 11, 50):
        assert np.array_equal(stream.frame(i), reference[i]), f"frame {i} after a wrong seek"
    assert stream.stats.corrected_seeks + stream.stats.restarts > 0


def test_image_sequence_in_natural_order(tmp_path):
    rng = np.random.default_rng(0)
    images = {}
    for k in (1, 2, 10, 11, 3):
        image = rng.integers(0, 255, (40, 60, 3), dtype=np.uint8)
        cv2.imwrite(str(tmp_path / f"frame{k}.png"), image[:, :, ::-1])
        images[k] = image
    (tmp_path / "notes.txt").write_text("not an image")
    stream = open_stream(tmp_path)
    assert stream.index.kind == "images" and stream.frame_count == 5
    assert [p.name for p in stream.index.files] == [
        "frame1.png",
        "frame2.png",
        "frame3.png",
        "frame10.png",
        "frame11.png",
    ]
    for k, number in enumerate((1, 2, 3, 10, 11)):
        assert np.array_equal(stream.frame(k), images[number])
    assert stream.index.timestamps is None


def test_truncated_video_gives_a_clear_error(video, tmp_path):
    path, reference = video
    data = path.read_bytes()
    cut = tmp_path / f"cut{path.suffix}"
    cut.write_bytes(data[: int(len(data) * 0.6)])
    with pytest.raises(InputError) as err:
        open_stream(cut)
    assert str(cut) in str(err.value)
    message = str(err.value).replace(str(cut), "FILE")
    assert "truncated" in message or "cannot be opened" in message
    if (
        "truncated" in message
    ):  # the container still opens: the decodable part can be used on request
        stream = open_stream(cut, allow_truncated=True)
        assert 0 < stream.frame_count < len(reference)
        assert np.array_equal(
            stream.frame(stream.frame_count - 1), reference[stream.frame_count - 1]
        )


def test_truncated_avi_is_reported_as_truncated(tmp_path):
    truth = write_test_footage(tmp_path / "avi", left_count=60, offset=0, right_drops=())
    data = truth.left.read_bytes()
    cut = tmp_path / "cut.avi"
    cut.write_bytes(data[: len(data) // 2])
    with pytest.raises(InputError, match=r"truncated .*declares 60 frames but only \d+ decode"):
        open_stream(cut)


@pytest.mark.parametrize("content", [b"", b"RIFF\x00\x00not a video at all" * 50])
def test_unreadable_video_gives_a_clear_error(tmp_path, content):
    bad = tmp_path / "bad.avi"
    bad.write_bytes(content)
    with pytest.raises(InputError, match="bad.avi"):
        open_stream(bad)


def test_missing_inputs_give_clear_errors(tmp_path):
    with pytest.raises(InputError, match="no such video file"):
        open_stream(tmp_path / "absent.mp4")
    (tmp_path / "empty").mkdir()
    with pytest.raises(InputError, match="no images"):
        open_stream(tmp_path / "empty")


def test_image_sequence_with_a_broken_or_odd_image(tmp_path):
    good = np.zeros((20, 30, 3), np.uint8)
    cv2.imwrite(str(tmp_path / "a1.png"), good)
    (tmp_path / "a2.png").write_bytes(b"not a png")
    with pytest.raises(InputError, match="a2.png"):
        open_stream(tmp_path)
    (tmp_path / "a2.png").unlink()
    cv2.imwrite(str(tmp_path / "a3.png"), np.zeros((21, 30, 3), np.uint8))
    with pytest.raises(FileFormatError, match="a3.png"):
        open_stream(tmp_path)


def test_index_cache_is_reused_until_the_file_changes(video, tmp_path, monkeypatch):
    path, _ = video
    first = open_stream(path, index_cache_dir=tmp_path)
    assert footage_index.index_cache_path(tmp_path, path).is_file()

    def must_not_index(*args, **kwargs):
        raise AssertionError("the cached index was not used")

    monkeypatch.setattr(footage, "index_stream", must_not_index)
    again = open_stream(path, index_cache_dir=tmp_path)
    assert np.array_equal(again.index.fingerprints, first.index.fingerprints)
    assert np.allclose(again.index.motion, first.index.motion, equal_nan=True)
    monkeypatch.undo()
    copy = tmp_path / f"copy{path.suffix}"
    copy.write_bytes(path.read_bytes())
    assert (
        footage_index.load_index(footage_index.index_cache_path(tmp_path, path), copy) is None
    )  # other file: stale


def test_an_index_of_an_older_version_is_rebuilt_and_says_so(video, tmp_path):
    """Index version 6 records each half's phase-correlation peak: a version-5 index (without
    them) is not read but rebuilt, and the progress says why."""
    path, _ = video
    cached = footage_index.index_cache_path(tmp_path, path)
    first = open_stream(path, index_cache_dir=tmp_path).index
    assert first.responses.shape == (first.frame_count, 2)
    assert np.all(np.isnan(first.responses[0])) and np.all(np.isfinite(first.responses[1:]))
    with np.load(cached, allow_pickle=False) as data:
        fields = {k: data[k] for k in data.files if k != "responses"}
    old = dict(footage_index._header(""), version=5)
    fields["header"] = np.array(repr(old))
    np.savez(cached, **fields)
    assert footage_index.load_index(cached, path) is None
    said = []
    again = open_stream(path, lambda f, msg: said.append(msg), index_cache_dir=tmp_path).index
    assert any("out of date" in m and "older index version" in m for m in said), said
    assert np.array_equal(again.responses, first.responses, equal_nan=True)
    assert footage_index.load_index(cached, path) is not None  # rewritten as version 6


def test_prefetch_fills_the_cache_around_a_frame(video):
    path, reference = video
    stream = open_stream(path)
    stream.frame(50)
    stream.prefetch(50, before=12, after=3)
    assert all(stream.is_cached(k) for k in range(38, 54))
    hits = stream.stats.cache_hits
    for k in range(53, 37, -1):
        assert np.array_equal(stream.frame(k), reference[k])
    assert stream.stats.cache_hits - hits == 16


def _texture(rng, shape=(180, 320)) -> np.ndarray:
    return cv2.GaussianBlur(rng.normal(128, 60, shape).astype(np.float32), (0, 0), 3.0)


def test_row_profiles_tolerate_disparity_and_exposure_but_see_a_tilt():
    """Rectified views of one moment: content shifted along the rows, another gain: nearly the same
    profile; the same view tilted by 2 px (a shake between two moments) differs far more."""
    rng = np.random.default_rng(5)
    scene = _texture(rng, (200, 360))
    left = scene[10:190, 20:340]
    right = 0.85 * scene[10:190, 26:346] + 7.0  # 6 px disparity, other exposure
    tilted = scene[12:192, 20:340]
    profile = footage_index.row_profile
    same = 1.0 - float(profile(left) @ profile(right))
    moved = 1.0 - float(profile(left) @ profile(tilted))
    assert same < moved / 4, (same, moved)


def test_the_index_cache_keeps_profiles_per_calibration(video, tmp_path):
    """A cached index is reused with the same calibration and view only (the profiles need it)."""
    from pipeline.calibration import StereoCalibration

    path, _ = video
    calibration = StereoCalibration.ideal((320, 180), focal_px=300.0, baseline=30.0)
    rectified = footage_index.ViewRectification(calibration, "left")
    first = open_stream(path, index_cache_dir=tmp_path, rectification=rectified)
    assert first.index.rectification == rectified.digest
    assert first.index.profiles.shape[0] == first.frame_count
    cached = footage_index.index_cache_path(tmp_path, path)
    assert footage_index.load_index(cached, path, rectified) is not None
    assert footage_index.load_index(cached, path) is None  # raw profiles wanted: stale
    assert (
        footage_index.load_index(
            cached, path, footage_index.ViewRectification(calibration, "right")
        )
        is None
    )
    other = StereoCalibration.ideal((640, 360), focal_px=600.0, baseline=30.0)
    raw = open_stream(path, rectification=footage_index.ViewRectification(other, "left"))
    assert raw.index.rectification == ""  # a calibration for another frame size is not used
