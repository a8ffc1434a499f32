"""The sync model on the synthetic generator's footage (pipeline/synthetic/footage.py).

That footage is rendered through the raw rig (lens distortion, rotated cameras) with
a chronometer in view; the rig moves slowly and steadily, so motion energy changes
little from frame to frame apart from the dropped frames. Kept small (320x180, 3 s)
because rendering it takes most of this module's time.
"""

from __future__ import annotations


import numpy as np
import pytest

from annotations.footage import open_stream
from annotations.project import create_project, open_project
from annotations.sync import Anchor, export_pairs, fit_sync, suggest_offset
from pipeline.preprocessing import Rectifier
from sync_footage import generator_truth, rig_calibration

pytestmark = pytest.mark.slow


@pytest.fixture(scope="module")
def generated(tmp_path_factory):
    from pipeline.synthetic.footage import FootageConfig, write_footage
    from pipeline.synthetic.rig import RawRig

    folder = tmp_path_factory.mktemp("generated")
    config = FootageConfig(image_size=(320, 180), duration_s=3.0)
    doc = write_footage(folder, RawRig.default(), config, seed=3)
    left, right = open_stream(folder / doc["files"]["left"]), open_stream(folder / doc["files"]["right"])
    return doc, left, right


def _model(generated):
    doc, left, right = generated
    l2r = generator_truth(doc)
    first, last = min(l2r), max(l2r)
    return fit_sync([Anchor(first, l2r[first]), Anchor(last, l2r[last])], left.index, right.index), l2r


def test_end_anchors_find_every_drop_of_the_generated_footage(generated):
    doc, left, _ = generated
    model, l2r = _model(generated)
    true_drops = {("right", d["after_right_frame"], d["length"]) for d in doc["drops"]}
    assert len(true_drops) == 3
    assert true_drops <= {(d.stream, d.after, d.size) for d in model.drops}
    correct = sum((i in l2r and m.matched and m.right == l2r[i]) or (i not in l2r and not m.matched)
                  for i, m in enumerate(model.propose_all()))
    assert correct / left.frame_count >= 0.98


def test_offset_suggestion_says_when_motion_cannot_tell(generated):
    """Steady motion carries little timing: the suggestion may fail here, but never confidently."""
    doc, left, right = generated
    s = suggest_offset(left.index, right.index)
    if s.confident:
        assert abs(s.offset - doc["offset_frames"]) <= 1, (s.offset, s.peak, s.runner_up)


def test_exported_generated_pairs_are_rectified_true_matches(generated, tmp_path):
    doc, left, right = generated
    model, l2r = _model(generated)
    calibration = rig_calibration(doc["rig"])
    project = create_project(tmp_path / "project", "generated", calibration)
    result = export_pairs(project, left, right, model.synchronised(step=15))
    assert len(result.added) >= 4
    rectifier = Rectifier(calibration)
    project = open_project(tmp_path / "project")
    for pair_id in result.added:
        source = project.pair(pair_id).source
        i, j = source["left_frame"], source["right_frame"]
        assert j == l2r[i]
        want_l, want_r = rectifier.rectify(np.asarray(left.frame(i)), np.asarray(right.frame(j)))
        got_l, got_r = project.load_pair(pair_id)
        assert np.array_equal(got_l, want_l) and np.array_equal(got_r, want_r)
        assert got_l.shape[1::-1] == tuple(calibration.common_roi[2:])
    # the chronometer of a matched pair shows times within half a frame
    times = {item["frame"]: item["time_s"] for item in doc["right"]}
    for pair_id in result.added:
        source = project.pair(pair_id).source
        assert abs(times[source["right_frame"]] - doc["left"][source["left_frame"]]["time_s"]) <= 0.5 / doc["fps"]
