"""The images' alignment and sync model, dropped frames, the sync state file and export
(annotations.sync*).

The footage (tests/sync_footage.py) mirrors the synthetic generator's recipe: the right
stream is 7 frames ahead, its clock runs 1.0008 times the left's, and it drops 1, 2 and
1 frames; the truth is the left frame nearest in time to every right frame.
"""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np
import pytest
from sync_footage import write_test_footage

from annotations.footage import open_stream
from annotations.footage_index import StreamIndex, synthetic_timestamps
from annotations.project import create_project, open_project
from annotations.sync import SyncState, load_sync, save_sync
from annotations.sync_export import export_pairs
from annotations.sync_model import Anchor, Match, fit_sync
from pipeline.calibration import StereoCalibration
from pipeline.errors import FileFormatError, InputError
from pipeline.progress import CancelToken


@pytest.fixture(scope="module")
def footage(tmp_path_factory):
    truth = write_test_footage(
        tmp_path_factory.mktemp("footage"),
        left_count=250,
        offset=7,
        clock_ratio=1.0008,
        right_drops=((60, 1), (131, 2), (197, 1)),
    )
    return truth, open_stream(truth.left), open_stream(truth.right)


@pytest.fixture(scope="module")
def footage_with_left_drop(tmp_path_factory):
    truth = write_test_footage(
        tmp_path_factory.mktemp("footage_l"),
        left_count=250,
        offset=-5,
        clock_ratio=0.9993,
        right_drops=((90, 2),),
        left_drops=((150, 1),),
        seed=4,
    )
    return truth, open_stream(truth.left), open_stream(truth.right)


def _end_anchors(truth) -> list[Anchor]:
    l2r = truth.left_to_right()
    first, last = min(l2r), max(l2r)
    return [Anchor(first, l2r[first]), Anchor(last, l2r[last])]


def _match_rate(model, truth) -> float:
    """Share of left frames whose proposal (sure or not) is right: the true right frame, or none
    when it has none."""
    l2r = truth.left_to_right()
    right = 0
    for i in range(model.left_count):
        m = model.propose(i)
        if i in l2r:
            right += m.proposed and m.right == l2r[i]
        else:
            right += not m.proposed
    return right / model.left_count


def _flagged(model) -> set[tuple[str, int, int]]:
    return {(d.stream, d.after, d.size) for d in model.drops}


def _true_drops(truth) -> set[tuple[str, int, int]]:
    return {("right", a, n) for a, n in truth.right_drops} | {
        ("left", a, n) for a, n in truth.left_drops
    }


def _wrong_and_sure(model, truth) -> list[int]:
    l2r = truth.left_to_right()
    return [
        i
        for i in range(model.left_count)
        if model.propose(i).matched and model.propose(i).right != l2r.get(i)
    ]


@pytest.mark.parametrize("case", ["footage", "footage_with_left_drop"])
def test_the_images_alone_give_the_true_matches_and_never_a_sure_wrong_one(case, request):
    truth, left, right = request.getfixturevalue(case)
    model = fit_sync([], left.index, right.index)
    assert _match_rate(model, truth) >= 0.98
    assert not _wrong_and_sure(model, truth)
    assert abs(model.offset - truth.offset) < 1.0


@pytest.mark.parametrize("case", ["footage", "footage_with_left_drop"])
def test_end_anchors_give_every_true_match_and_flag_every_drop(case, request):
    truth, left, right = request.getfixturevalue(case)
    model = fit_sync(_end_anchors(truth), left.index, right.index)
    # measured: 250/250 and 248/250 (the two frames after a 2-frame drop, both unsure); target 100 %
    assert _match_rate(model, truth) >= 0.99
    assert not _wrong_and_sure(model, truth)
    for stream, after, _ in _true_drops(
        truth
    ):  # each true drop is found there (its size may be split)
        assert any(d.stream == stream and abs(d.after - after) <= 1 for d in model.drops), (
            stream,
            after,
        )
    l2r = truth.left_to_right()
    inside = range(min(l2r), max(l2r) + 1)
    missing = {i for i in inside if i not in l2r}
    assert len(missing ^ set(model.dropped_left_frames())) <= 1


def test_the_path_passes_through_the_anchors(footage):
    truth, left, right = footage
    l2r = truth.left_to_right()
    anchors = [Anchor(i, l2r[i]) for i in (0, 30, 90, 160, 240)]
    anchors[2] = Anchor(90, l2r[90] + 3)  # a wrong one: the path bends to it
    model = fit_sync(anchors, left.index, right.index)
    assert all(model.propose(a.left).right == a.right for a in anchors)
    assert model.propose(90).margin > 1e5  # an anchor is certain by definition
    good = fit_sync([a for k, a in enumerate(anchors) if k != 2], left.index, right.index)
    assert _match_rate(good, truth) >= 0.99 and not _wrong_and_sure(good, truth)


def test_bad_anchor_sets_are_refused(footage):
    _, left, right = footage
    with pytest.raises(InputError, match="outside the footage"):
        fit_sync([Anchor(0, 9999)], left.index, right.index)
    with pytest.raises(InputError, match="cross"):
        fit_sync([Anchor(10, 50), Anchor(60, 20)], left.index, right.index)
    with pytest.raises(InputError, match="share a right frame"):
        fit_sync([Anchor(10, 50), Anchor(60, 50)], left.index, right.index)


def _signal_index(
    shifts: np.ndarray,
    timestamps=None,
    fps: float = 25.0,
    halves: np.ndarray | None = None,
    responses: np.ndarray | None = None,
) -> StreamIndex:
    """An index with these (pan, tilt) shifts in both halves (or ``halves``: N x 4), motion energy
    from ``shifts`` (at lag m, the length of the view's move over the m frames before), and the
    halves' phase-correlation peaks (default: all 1)."""
    n = shifts.shape[0]
    view = np.cumsum(shifts, axis=0)
    energy = np.full((n, 6), np.nan, np.float32)
    for m in range(1, 7):
        move = view[m:] - view[:-m] if m < n else np.zeros((0, 2))
        energy[m:, m - 1] = np.hypot(move[:, 0], move[:, 1])
    energy[0, 0] = np.hypot(shifts[0, 0], shifts[0, 1])
    return StreamIndex(
        path=Path("x.mp4"),
        kind="video",
        frame_count=n,
        frame_size=(64, 36),
        fps=fps,
        timestamps=timestamps,
        fingerprints=np.zeros(n, np.uint64),
        motion=energy,
        shifts=(np.column_stack([shifts, shifts]) if halves is None else halves).astype(np.float32),
        responses=(np.ones((n, 2)) if responses is None else responses).astype(np.float32),
        timestamps_synthetic=synthetic_timestamps(timestamps, fps),
    )


def _shake(n: int, rng) -> np.ndarray:
    from scipy import ndimage

    return ndimage.gaussian_filter1d(rng.normal(0, 1, (n, 2)), 1.5, axis=0)


def test_measured_timestamps_fix_a_drop_the_images_cannot_show():
    """A still stretch hides a right drop; variable-rate timestamps show it, constant-rate ones are
    synthetic."""
    rng = np.random.default_rng(3)
    n = 160
    slots = np.delete(np.arange(n + 4), [80, 81])[:n]  # right slots 80, 81 dropped
    base = _shake(n + 4, rng)
    base[60:110] = 0.0  # the rig stands still around the drop
    left = _signal_index(base[:n] + rng.normal(0, 0.05, (n, 2)))
    right_shifts = np.diff(np.concatenate([[[0, 0]], np.cumsum(base, axis=0)[slots]]), axis=0)
    right_shifts = right_shifts + rng.normal(0, 0.05, (n, 2))
    truth = {int(s): k for k, s in enumerate(slots) if s < n}
    constant = _signal_index(right_shifts, timestamps=np.arange(n) / 25.0)
    assert constant.timestamps_synthetic
    blind = fit_sync([], left, constant)
    assert not any(
        blind.propose(i).matched and blind.propose(i).right != truth.get(i) for i in range(n)
    )
    assert any(not blind.propose(i).matched for i in range(70, 100))  # the still stretch is unsure
    assert any(
        "right file's timestamps are synthetic" in w for w in blind.warnings
    )  # the UI says so
    measured = _signal_index(right_shifts, timestamps=slots / 25.0)
    assert not measured.timestamps_synthetic
    model = fit_sync([], left, measured)
    assert any("right file's measured timestamps" in w for w in model.warnings)
    assert ("right", 79, 2) in _flagged(model)
    assert all(model.propose(i).right == truth[i] for i in range(n) if i in truth and i < 150)


def test_a_half_without_texture_carries_no_shift_evidence():
    """Left frames 50-130 see an even sky in their right half: its phase correlation peaks low
    (0.1) and gives noise (2 px), in each camera its own. Read as the rig's motion that noise
    outweighs the shake and the path leaves the true matches around a right drop placed in the
    sky; weighted by the peaks (AlignSettings.min_response, noise factor 1 / peak^4), the sky
    half carries nothing and the other half's shifts give every true match."""
    rng = np.random.default_rng(5)
    n = 200
    slots = np.delete(np.arange(n + 8), [95, 96])[: n + 4]  # right slots 95, 96 dropped
    base = _shake(n + 8, rng)
    sky = np.zeros(n + 8, bool)
    sky[50:131] = True

    def halves(shifts: np.ndarray, in_sky: np.ndarray, noise) -> tuple[np.ndarray, np.ndarray]:
        out = np.column_stack([shifts, shifts]) + noise.normal(0, 0.05, (shifts.shape[0], 4))
        out[in_sky, 2:] = noise.normal(0, 2.0, (int(in_sky.sum()), 2))
        peaks = np.full((shifts.shape[0], 2), 0.9)
        peaks[in_sky, 1] = 0.1
        return out, peaks

    lh, lp = halves(base[:n], sky[:n], rng)
    left = _signal_index(base[:n], halves=lh, responses=lp)
    right_base = np.diff(np.concatenate([[[0, 0]], np.cumsum(base, axis=0)[slots]]), axis=0)
    rh, rp = halves(right_base, sky[slots], rng)
    right = _signal_index(right_base, halves=rh, responses=rp)
    truth = {int(s): k for k, s in enumerate(slots) if s < n}
    ends = [Anchor(min(truth), truth[min(truth)]), Anchor(max(truth), truth[max(truth)])]
    for anchors in ([], ends):
        model = fit_sync(anchors, left, right)
        got = {i: m.right for i, m in enumerate(model.propose_all()) if m.proposed}
        wrong = [i for i in range(n) if got.get(i) != truth.get(i)]
        assert not wrong, wrong
        assert ("right", 94, 2) in _flagged(model)


def test_sync_state_round_trip_keeps_unknown_fields(tmp_path, footage):
    truth, left, right = footage
    state = SyncState("footage/left.avi", "footage/right.avi", (Anchor(0, 7),), 12, 19)
    state = (
        state.with_anchor(Anchor(240, 243))
        .with_anchor(Anchor(100, 105))
        .with_anchor(Anchor(100, 106))
    )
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


@pytest.mark.parametrize(
    "edit, where",
    [
        (lambda d: d.update(format="other"), "format"),
        (lambda d: d.update(version=99), "version"),
        (lambda d: d["anchors"].append({"left": "x", "right": 1}), r"anchors\[1\]\.left"),
        (lambda d: d["anchors"].append({"left": 3}), r"anchors\[1\]\.right"),
        (lambda d: d.pop("left"), "left"),
    ],
)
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
    assert len(matches) >= 7 and all(m.matched for m in matches)  # clear matches only
    progress = []
    result = export_pairs(
        _project(tmp_path), left, right, matches, progress=lambda f, m: progress.append(f)
    )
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
        assert np.array_equal(left_img, left.frame(i)) and np.array_equal(
            right_img, right.frame(l2r[i])
        )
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

    result = export_pairs(
        _project(tmp_path),
        left,
        right,
        model.synchronised(step=10),
        progress=progress,
        cancel=token,
    )
    assert result.cancelled and len(result.added) == 3
    assert open_project(tmp_path / "project").pair_ids == result.added


def test_export_skips_unmatched_and_refuses_a_calibration_of_another_size(tmp_path, footage):
    truth, left, right = footage
    model = fit_sync(_end_anchors(truth), left.index, right.index)
    dropped = model.dropped_left_frames()[0]
    result = export_pairs(
        _project(tmp_path), left, right, [model.propose(dropped), model.propose(5)]
    )
    assert result.added == ("frame_000005",) and result.skipped[0][0] == dropped
    other = create_project(
        tmp_path / "other",
        "other",
        StereoCalibration.ideal((640, 360), focal_px=300.0, baseline=30.0),
    )
    with pytest.raises(InputError, match="calibration is for 640x360"):
        export_pairs(other, left, right, [Match(5, 12, 0.0, "matched")])


def test_an_anchor_the_images_contradict_is_flagged(footage):
    """The images alone clearly match a left frame elsewhere: an anchor 3 frames off is flagged."""
    truth, left, right = footage
    l2r = truth.left_to_right()
    free = fit_sync([], left.index, right.index)
    i = next(
        k for k in range(100, 200) if free.propose(k).matched and free.propose(k).right == l2r[k]
    )
    wrong = Anchor(i, l2r[i] + 3)
    model = fit_sync([wrong], left.index, right.index, free=free.alignment)
    assert model.contradicted == (wrong,)
    assert any("contradicts the images" in w and f"right {l2r[i]}" in w for w in model.warnings)
    assert model.propose(i).right == wrong.right  # kept: the person may know better
    assert fit_sync([Anchor(i, l2r[i])], left.index, right.index).contradicted == ()


def test_energy_trend_at_a_stream_end_is_not_its_last_frame():
    """The running median removed from the log motion energy (3.1) uses the frames that exist
    near a stream's ends: an edge frame padded over half the window would set the trend to its
    own value there, and the two streams' energies would disagree at the ends of the overlap."""
    from annotations.sync_scoring import _running_median

    x = np.random.default_rng(3).normal(size=300)
    x[-1] = x[0] = 50.0
    trend = _running_median(x, 25)
    assert trend[-1] == pytest.approx(np.median(x[-13:]))
    assert trend[0] == pytest.approx(np.median(x[:13]))
    assert abs(trend[-1]) < 1 and abs(trend[0]) < 1
    assert trend[150] == pytest.approx(np.median(x[138:163]))


def test_a_pair_near_a_stream_end_is_detrended_over_one_span_of_time():
    """Left and right see the same motion energy over time (plus each camera's own level); the
    right stream starts 20 frames later, so near the left's end the right frame has a whole
    window and the left one only half. Detrended over the window both have whole (the scorer's
    choice) the true pairs agree (the trend takes each camera's level away); over each stream's
    own window (the old way) they do not."""
    from types import SimpleNamespace

    from annotations.footage_index import MOTION_LAGS
    from annotations.sync_alignment import stream_signal

    rng = np.random.default_rng(5)
    t = np.arange(140)
    motion = np.exp(np.sin(t / 9.0) * 2.0 + rng.normal(scale=0.3, size=t.size))

    def index(times, level):
        m = np.repeat((motion[times] * level)[:, None], MOTION_LAGS, axis=1)
        return SimpleNamespace(
            motion=m.astype(np.float32),
            shifts=np.zeros((times.size, 4)),
            responses=np.ones((times.size, 2)),
        )

    left = stream_signal(index(t[:100], 1.0))
    right = stream_signal(index(t[20:], 3.0))
    rows = np.arange(85, 100)  # the left's last frames, right frames 65..79
    h = np.minimum(left.reach[rows], right.reach[rows - 20])
    common = left.detrended(rows, 1, h) - right.detrended(rows - 20, 1, h)
    own = left.detrended(rows, 1) - right.detrended(rows - 20, 1)
    assert np.all(np.abs(common) < 0.1)
    assert np.max(np.abs(own)) > 0.3


@pytest.mark.parametrize(
    "jolt", [{"left_jolted": (30, 5)}, {"left_jolted": (40, 6)}, {"right_jolted": (45, 6)}]
)
def test_a_stretch_only_one_camera_saw_jolted_is_not_skipped_through_extra_drops(tmp_path, jolt):
    """One-camera jolts make every candidate of those frames look unrelated; uncalibrated,
    that counted as evidence against all of them and the path left them unmatched through a
    right drop and a left drop that did not happen (measured before: 6 wrong frames each)."""
    truth = write_test_footage(tmp_path, left_count=120, offset=5, right_drops=((90, 2),), **jolt)
    left, right = open_stream(truth.left), open_stream(truth.right)
    model = fit_sync([], left.index, right.index)
    l2r = truth.left_to_right()
    first, n = next(iter(jolt.values()))
    if "right_jolted" in jolt:  # right slot s shows left time s - offset
        first -= truth.offset
    for i in range(first - 2, first + n + 2):
        m = model.propose(i)
        assert m.proposed and m.right == l2r[i], (i, m, l2r[i])
    assert not _wrong_and_sure(model, truth)
    assert {(d.stream, d.after, d.size) for d in model.drops} == set(_true_drops(truth))


@pytest.mark.parametrize(
    "jolt",
    [
        {"left_jolted": (40, 12)},
        {"left_jolted": (40, 16)},
        {"left_jolted": (40, 20)},
        {"right_jolted": (45, 16)},
        {"left_jolted": (40, 12), "right_jolted": (55, 12)},
        {"left_jolted": (40, 16), "right_jolted": (53, 16)},
    ],
    ids=["left 12", "left 16", "left 20", "right 16", "left 12, right 12", "both 16"],
)
def test_long_jolts_of_one_or_both_cameras_are_matched_right_with_and_without_end_anchors(
    tmp_path, jolt
):
    """Jolts of 12 frames or more, of one camera or of both in turn: the jolted frames' shifts
    and (the whole view moved) motion energy are left out and do not bend the path. Measured
    before, each through a left and a right drop that did not happen: left 12 91.7 % with end
    anchors, left 20 96.7 % without, both cameras 92.5-96.7 % with 2 wrong matches shown sure;
    left 16 and right 16 fell to 87-88 % when only the shifts were left out.

    A knocked camera's halves peak low (0.1-0.2): their shifts carry no evidence now, so when
    both cameras are knocked alike 15 frames apart ("left 12, right 12") the images alone pair
    the two knocks (77.5 %, every wrong match unsure; it was 100 % when the knocks' shifts
    counted); end anchors give every match."""
    truth = write_test_footage(tmp_path, left_count=120, offset=5, right_drops=((90, 2),), **jolt)
    left, right = open_stream(truth.left), open_stream(truth.right)
    alone = 0.77 if jolt == {"left_jolted": (40, 12), "right_jolted": (55, 12)} else 1.0
    for anchors, least in (([], alone), (_end_anchors(truth), 1.0)):
        model = fit_sync(anchors, left.index, right.index)
        assert _match_rate(model, truth) >= least, anchors
        assert not _wrong_and_sure(model, truth)
        if least == 1.0:
            assert _flagged(model) == _true_drops(truth)


def test_a_jolt_is_only_what_the_other_stream_does_not_see():
    """Three frames off their neighbours' in one stream are jolted; the same deviation in the
    other stream within the band is the rig's motion; a drop's two deviating frames are not a
    jolt."""
    from annotations.sync_alignment import _jolted

    rng = np.random.default_rng(3)
    a = rng.normal(0.0, 1.0, (80, 3))
    b = a.copy()
    a[30:33, 1] += [12.0, -24.0, 12.0]  # left alone: a 3-frame jolt
    a[50:53, 0] += [12.0, -24.0, 12.0]  # both, 4 frames apart: the rig's
    b[54:57, 0] += [12.0, -24.0, 12.0]
    a[65, :] *= 4.0  # a drop: one step four times as long
    noise = np.full(3, 0.2)
    jl, jr = _jolted(a, b, np.arange(-10, 11), 4.0, noise)
    assert set(np.flatnonzero(jl)) == {29, 30, 31, 32}  # the view of 29..32 is off its neighbours'
    assert not jr.any()


def test_row_calibration_lifts_only_rows_unlike_every_candidate():
    from annotations.sync_scoring import NEG, _row_calibration

    scores = np.array(
        [
            [-6.0, -6.0, -6.0, NEG],  # unlike every candidate: lifted by 6
            [-6.0, -6.0, 6.0, -6.0],  # one clear match: mean ratio above 1, untouched
            [NEG, NEG, NEG, NEG],  # no candidate inside the right stream
        ],
        dtype=np.float32,
    )
    lift = _row_calibration(scores)
    assert lift[0] == pytest.approx(-6.0, abs=1e-5)
    assert lift[1] == 0.0 and lift[2] == 0.0


def test_the_drift_is_reported_with_what_whole_frame_matches_cannot_resolve(footage):
    truth, left, right = footage
    model = fit_sync(_end_anchors(truth), left.index, right.index)
    sure = [m.left for m in model.propose_all() if m.matched]
    span = model.left_clock[max(sure)] - model.left_clock[min(sure)]
    assert model.drift_resolution == pytest.approx(1.0 / span)
    # the footage's true drift (1.0008 over 250 frames) is within what the matches cannot show
    assert abs(truth.clock_ratio - model.drift) <= model.drift_resolution
    assert f"+-{model.drift_resolution:.4f}" in model.summary()
