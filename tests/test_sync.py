"""Sync model, dropped frames, offset suggestion, sync state file and export (annotations.sync).

The footage (tests/sync_footage.py) mirrors the synthetic generator's recipe: the right
stream is 7 frames ahead, its clock runs 1.0008 times the left's, and it drops 1, 2 and
1 frames; the truth is the left frame nearest in time to every right frame.
"""

from __future__ import annotations

import json

import numpy as np
import pytest

from annotations.footage import StreamIndex, open_stream
from annotations.project import create_project, open_project
from annotations.sync import (Anchor, Match, SyncSettings, SyncState, export_pairs, fit_sync, load_sync,
                              save_sync, suggest_offset, timestamp_drops)
from pipeline.calibration import StereoCalibration
from pipeline.errors import FileFormatError, InputError
from pipeline.progress import CancelToken
from sync_footage import write_test_footage


@pytest.fixture(scope="module")
def footage(tmp_path_factory):
    truth = write_test_footage(tmp_path_factory.mktemp("footage"), left_count=250, offset=7,
                               clock_ratio=1.0008, right_drops=((60, 1), (131, 2), (197, 1)))
    return truth, open_stream(truth.left), open_stream(truth.right)


@pytest.fixture(scope="module")
def footage_with_left_drop(tmp_path_factory):
    truth = write_test_footage(tmp_path_factory.mktemp("footage_l"), left_count=250, offset=-5,
                               clock_ratio=0.9993, right_drops=((90, 2),), left_drops=((150, 1),), seed=4)
    return truth, open_stream(truth.left), open_stream(truth.right)


def _end_anchors(truth) -> list[Anchor]:
    l2r = truth.left_to_right()
    first, last = min(l2r), max(l2r)
    return [Anchor(first, l2r[first]), Anchor(last, l2r[last])]


def _match_rate(model, truth) -> float:
    """Share of left frames whose proposal is right: the true right frame, or 'dropped' when it has none."""
    l2r = truth.left_to_right()
    right = 0
    for i in range(model.left_count):
        m = model.propose(i)
        if i in l2r:
            right += m.matched and m.right == l2r[i]
        else:
            right += not m.matched
    return right / model.left_count


def _flagged(model) -> set[tuple[str, int, int]]:
    return {(d.stream, d.after, d.size) for d in model.drops}


def _true_drops(truth) -> set[tuple[str, int, int]]:
    return {("right", a, n) for a, n in truth.right_drops} | {("left", a, n) for a, n in truth.left_drops}


def test_suggested_offset_is_the_true_one(footage):
    truth, left, right = footage
    s = suggest_offset(left.index, right.index)
    assert abs(s.offset - truth.offset) <= 1, (s.offset, s.raw_offset)
    assert s.confident
    # what the plot shows: both signals, the correlation over the lags, its peak at the offset
    assert s.left_signal.size >= left.frame_count and s.right_signal.size >= right.frame_count
    assert s.lags.shape == s.correlation.shape
    assert s.lags[np.nanargmax(s.correlation)] == s.offset


def test_suggested_offset_with_drops_in_both_streams(footage_with_left_drop):
    truth, left, right = footage_with_left_drop
    s = suggest_offset(left.index, right.index)
    assert abs(s.offset - truth.offset) <= 1, (s.offset, s.raw_offset)


@pytest.mark.parametrize("case", ["footage", "footage_with_left_drop"])
def test_end_anchors_give_the_true_matches_and_flag_every_drop(case, request):
    truth, left, right = request.getfixturevalue(case)
    model = fit_sync(_end_anchors(truth), left.index, right.index)
    assert _match_rate(model, truth) >= 0.98
    assert _true_drops(truth) <= _flagged(model), model.drops
    assert not model.warnings
    # every left frame whose right frame was dropped is flagged as such
    l2r = truth.left_to_right()
    inside = range(min(l2r), max(l2r) + 1)
    assert {i for i in inside if i not in l2r} == set(model.dropped_left_frames())


def test_one_anchor_gives_the_offset_with_the_nominal_drift(footage):
    truth, left, right = footage
    anchor = _end_anchors(truth)[0]
    model = fit_sync([anchor], left.index, right.index)
    assert model.drift == 1.0
    assert model.propose(anchor.left).right == anchor.right
    assert model.propose(40).right == truth.left_to_right()[40]


def test_anchor_residual_jumps_flag_drops_motion_cannot_see(footage):
    truth, left, right = footage
    blind = SyncSettings(spike_ratio=1e9, spike_z=1e9)  # no motion candidates at all
    l2r = truth.left_to_right()
    anchors = [Anchor(i, l2r[i]) for i in (0, 40, 100, 170, 240)]
    model = fit_sync(anchors, left.index, right.index, settings=blind)
    jumps = [d for d in model.drops if d.source == "anchors"]
    assert sum(d.size for d in jumps) == 4 and all(d.stream == "right" for d in jumps)
    assert len(jumps) == 3
    assert np.abs(model.residuals).max() < 0.5
    # each drop is placed between the anchors that bracket the true one
    for (after, _), d in zip(sorted(truth.right_drops), sorted(jumps, key=lambda d: d.after)):
        lo = max(a.right for a in anchors if a.right <= after)
        hi = min(a.right for a in anchors if a.right > after)
        assert lo <= d.after < hi


def test_a_wrong_anchor_is_flagged_not_followed(footage):
    truth, left, right = footage
    l2r = truth.left_to_right()
    anchors = [Anchor(i, l2r[i]) for i in (0, 30, 90, 160, 240)]
    anchors[2] = Anchor(90, l2r[90] + 3)
    model = fit_sync(anchors, left.index, right.index)
    assert model.outliers == (2,)
    assert any("disagrees" in w for w in model.warnings)
    assert _match_rate(model, truth) >= 0.98


def test_bad_anchor_sets_are_refused(footage):
    _, left, right = footage
    with pytest.raises(InputError, match="at least one anchor"):
        fit_sync([], left.index, right.index)
    with pytest.raises(InputError, match="outside the footage"):
        fit_sync([Anchor(0, 9999)], left.index, right.index)
    with pytest.raises(InputError, match="cross"):
        fit_sync([Anchor(10, 50), Anchor(60, 20)], left.index, right.index)


def test_timestamp_gaps_are_drops():
    stamps = np.array([0, 40, 80, 200, 240, 280, 360], dtype=float) / 1000.0
    index = StreamIndex(path=__import__("pathlib").Path("x.mp4"), kind="video", frame_count=7,
                        frame_size=(4, 4), fps=25.0, timestamps=stamps,
                        fingerprints=np.zeros(7, np.uint64), motion=np.full((7, 6), np.nan, np.float32))
    drops = timestamp_drops(index, "left")
    assert [(d.after, d.size, d.source) for d in drops] == [(2, 2, "timestamps"), (5, 1, "timestamps")]


def test_sync_state_round_trip_keeps_unknown_fields(tmp_path, footage):
    truth, left, right = footage
    state = SyncState("footage/left.avi", "footage/right.avi", (Anchor(0, 7),), 12, 19)
    state = state.with_anchor(Anchor(240, 243)).with_anchor(Anchor(100, 105)).with_anchor(Anchor(100, 106))
    assert [a.left for a in state.anchors] == [0, 100, 240] and state.anchors[1].right == 106
    model = fit_sync(state.anchors, left.index, right.index)
    path = tmp_path / "footage" / "sync.json"
    save_sync(state, path, model)
    doc = json.loads(path.read_text())
    assert doc["format"] == "catenary.sync" and doc["version"] == 1 and "model" in doc
    doc["comment"] = "kept"
    path.write_text(json.dumps(doc))
    again = load_sync(path)
    assert again == state and again.extra == {"comment": "kept"}
    save_sync(again, path)
    assert json.loads(path.read_text())["comment"] == "kept"


@pytest.mark.parametrize("edit, where", [
    (lambda d: d.update(format="other"), "format"),
    (lambda d: d.update(version=99), "version"),
    (lambda d: d["anchors"].append({"left": "x", "right": 1}), r"anchors\[1\]\.left"),
    (lambda d: d["anchors"].append({"left": 3}), r"anchors\[1\]\.right"),
    (lambda d: d.pop("left"), "left"),
])
def test_sync_state_is_read_strictly(tmp_path, edit, where):
    path = tmp_path / "sync.json"
    save_sync(SyncState("l.avi", "r.avi", (Anchor(0, 7),)), path)
    doc = json.loads(path.read_text())
    edit(doc)
    path.write_text(json.dumps(doc))
    with pytest.raises(FileFormatError, match=where):
        load_sync(path)


def _project(tmp_path, size=(320, 180)):
    calibration = StereoCalibration.ideal(size, focal_px=300.0, baseline=30.0)
    return create_project(tmp_path / "project", "sync test", calibration)


def test_exported_pairs_are_the_true_matches(tmp_path, footage):
    truth, left, right = footage
    model = fit_sync(_end_anchors(truth), left.index, right.index)
    matches = model.synchronised(step=25)
    assert len(matches) >= 9
    progress = []
    result = export_pairs(_project(tmp_path), left, right, matches, progress=lambda f, m: progress.append(f))
    assert not result.cancelled and len(result.added) == len(matches)
    assert progress[-1] == 1.0
    project = open_project(tmp_path / "project")
    l2r = truth.left_to_right()
    for pair_id in result.added:
        entry = project.pair(pair_id)
        i, j = entry.source["left_frame"], entry.source["right_frame"]
        assert j == l2r[i]
        assert entry.source["left_time"] == pytest.approx(i / 25.0)
        assert entry.source["right_time"] == pytest.approx(j / 25.0)
        left_img, right_img = project.load_pair(pair_id)
        # the ideal rig rectifies to the identity: the pair holds exactly those frames
        assert np.array_equal(left_img, left.frame(i)) and np.array_equal(right_img, right.frame(l2r[i]))
    again = export_pairs(project, left, right, matches[:2])
    assert not again.added and all("already" in why for _, why in again.skipped)


def test_export_can_be_cancelled_and_keeps_what_it_wrote(tmp_path, footage):
    truth, left, right = footage
    model = fit_sync(_end_anchors(truth), left.index, right.index)
    token = CancelToken()
    seen = []

    def progress(fraction, message):
        seen.append(fraction)
        if len(seen) == 3:
            token.cancel()

    result = export_pairs(_project(tmp_path), left, right, model.synchronised(step=10), progress=progress,
                          cancel=token)
    assert result.cancelled and len(result.added) == 3
    assert open_project(tmp_path / "project").pair_ids == result.added


def test_export_skips_unmatched_and_refuses_a_calibration_of_another_size(tmp_path, footage):
    truth, left, right = footage
    model = fit_sync(_end_anchors(truth), left.index, right.index)
    dropped = model.dropped_left_frames()[0]
    result = export_pairs(_project(tmp_path), left, right, [model.propose(dropped), model.propose(5)])
    assert result.added == ("frame_000005",) and result.skipped[0][0] == dropped
    other = create_project(tmp_path / "other", "other",
                           StereoCalibration.ideal((640, 360), focal_px=300.0, baseline=30.0))
    with pytest.raises(InputError, match="calibration is for 640x360"):
        export_pairs(other, left, right, [Match(5, 12, 0.0, "matched")])
