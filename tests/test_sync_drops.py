"""Where a drop lies: each stream's own motion energy, and trends taken over moments (3.1).

Where the rig moves smoothly, frames one apart look alike in both streams, so the two
streams' comparison barely says at which frame a drop happened; the stream that dropped
shows it itself (the time between its two frames is twice as long, and so is their motion
energy's lag). The footage is tests/sync_footage.py's (a pan at a varying speed) and the
synthetic generator's (seed 131: a rig moving along the lines, one left drop).
"""

from __future__ import annotations

from types import SimpleNamespace

import numpy as np
import pytest
from sync_footage import generator_truth, write_test_footage

from annotations.footage import open_stream
from annotations.footage_index import MOTION_LAGS
from annotations.sync_model import Anchor, fit_sync
from annotations.sync_scoring import CLEAR_DROP, AlignSettings, _running_median, stream_signal


@pytest.mark.parametrize(
    "drops",
    [
        {"right_drops": ((60, 1), (131, 2), (197, 1))},
        {"right_drops": ((90, 3),), "left_drops": ((150, 1), (40, 2))},
    ],
)
def test_a_drop_stands_out_in_its_own_streams_motion_energy(tmp_path, drops):
    """The frames right after each true gap carry the most evidence of a drop in their stream,
    and nearly every other frame carries evidence against one."""
    truth = write_test_footage(tmp_path, left_count=220, offset=4, **drops)
    for path, gaps in ((truth.left, truth.left_drops), (truth.right, truth.right_drops)):
        evidence = stream_signal(open_stream(path).index).drops
        after = sorted(k + 1 for k, _ in gaps)
        top = sorted(np.argsort(-evidence)[: len(after)].tolist())
        assert top == after, (path.name, top, after)
        assert np.all(evidence[after] > 2.0)
        others = np.delete(evidence, after)
        assert np.mean(others < 0) > 0.9


def _ramp_index(times: np.ndarray, speed: np.ndarray) -> SimpleNamespace:
    """A stream exposed at ``times`` (frame times) of a rig moving at ``speed``: the motion
    energy at lag m is the speed times the time since the frame m before."""
    motion = np.full((times.size, MOTION_LAGS), np.nan)
    for m in range(1, MOTION_LAGS + 1):
        motion[m:, m - 1] = speed[times[m:]] * (times[m:] - times[:-m])
    return SimpleNamespace(
        motion=motion.astype(np.float32),
        shifts=np.zeros((times.size, 4)),
        responses=np.ones((times.size, 2)),
    )


def test_trends_over_moments_cancel_in_true_pairs_beside_a_drop():
    """The rig's speed varies smoothly and the left stream misses 3 frames at moment 60. Over
    frames, a left window beside the drop reaches 3 frame times further than the right's
    around the same moment and its median differs, so true pairs would disagree; the left's
    own energy shows the drop, and over moments the trends agree."""
    t = np.arange(160)
    speed = np.exp(np.sin(t / 8.0))
    left_times = np.delete(t, [60, 61, 62])
    left = stream_signal(_ramp_index(left_times, speed))
    right = stream_signal(_ramp_index(t, speed))
    assert left.drops[60] > CLEAR_DROP and np.all(np.delete(left.drops, 60)[6:] < CLEAR_DROP)
    rows = np.delete(np.arange(45, 78), 15)  # left frames beside the drop (60), at their moments
    h = np.minimum(left.reach[rows], right.reach[left_times[rows]])
    gap = np.abs(left.detrended(rows, 1, h) - right.detrended(left_times[rows], 1, h))
    assert gap.max() < 0.05  # measured 0.028 (the missing moments are interpolated)
    over_frames = _running_median(left.energy[:, 0], 25)[rows]
    assert np.max(np.abs(over_frames - right.trends[12, left_times[rows]])) > 0.1  # 0.155


@pytest.mark.slow
def test_a_smooth_moving_scene_gets_its_drop_in_place(tmp_path):
    """Generated case 131 (the rig moves along the lines, 1 left drop after left frame 233):
    without the stream's own evidence the drop was placed 27 frames late and another stretch
    was one frame off through two needless drops (86.3 % without anchors, 86.6 % with end
    anchors); with it every left frame gets its true right frame, and no wrong match is sure."""
    from sync_footage import write_generated
    from test_sync_generated import _scored, _streams

    doc = write_generated(tmp_path / "footage", 131)
    assert doc["left_drops"] == [{"after_left_frame": 233, "first_slot": 234, "length": 1}]
    l2r = generator_truth(doc)
    left, right = _streams(tmp_path / "footage")
    ends = [Anchor(min(l2r), l2r[min(l2r)]), Anchor(max(l2r), l2r[max(l2r)])]
    for anchors in ([], ends):
        share, wrong_sure = _scored(fit_sync(anchors, left.index, right.index), l2r)
        assert share == 1.0 and not wrong_sure, (share, wrong_sure)
        blind = AlignSettings(own_drop_evidence=1e-6)  # the streams' comparison alone
        share, wrong_sure = _scored(fit_sync(anchors, left.index, right.index, blind), l2r)
        assert share < 0.95 and not wrong_sure, share
