"""The sync model on the synthetic generator's footage (pipeline/synthetic/footage.py), in a
synthetic project.

That footage is rendered through the raw rig (lens distortion, rotated cameras) with
a chronometer in view; the rig moves steadily along the lines and shakes a little
(the same shake in both views), which gives motion energy its timing. The project
records the raw rig's calibration at the footage's size as the footage's own, so
its pairs export rectified from its footage. Kept small (320x180, 3 s) because
rendering takes most of this module's time; the shake is scaled (0.6 degrees) to move
these small frames by as many pixels as 0.1 degrees moves 1080p ones.
"""

from __future__ import annotations

import numpy as np
import pytest
from sync_footage import generator_truth

from annotations.footage import open_stream
from annotations.footage_index import ViewRectification
from annotations.project import open_project
from annotations.sample import write_synthetic_project
from annotations.sync_export import export_pairs
from annotations.sync_model import Anchor, fit_sync
from pipeline.fileio import read_json
from pipeline.preprocessing import Rectifier
from pipeline.synthetic import SceneConfig
from pipeline.synthetic.footage import FootageConfig
from pipeline.synthetic.rig import RawRig

pytestmark = pytest.mark.slow
SIZE = (320, 180)


def _streams(folder):
    """Both streams of a generated footage folder, profiles rectified by its calibration."""
    from pipeline.calibration_io import load_calibration

    calibration = load_calibration(folder / "calibration.yml")
    return tuple(
        open_stream(folder / f"{v}.avi", rectification=ViewRectification(calibration, v))
        for v in ("left", "right")
    )


@pytest.fixture(scope="module")
def generated(tmp_path_factory):
    folder = write_synthetic_project(
        tmp_path_factory.mktemp("generated") / "project",
        [3],
        SceneConfig(image_size=SIZE),
        footage=True,
        footage_config=FootageConfig(image_size=SIZE, duration_s=3.0, shake_deg=0.6),
    )
    doc = read_json(folder / "footage" / "sync_truth.json", "sync truth")
    left, right = _streams(folder / "footage")
    return doc, left, right


def _model(generated):
    doc, left, right = generated
    l2r = generator_truth(doc)
    first, last = min(l2r), max(l2r)
    return fit_sync(
        [Anchor(first, l2r[first]), Anchor(last, l2r[last])], left.index, right.index
    ), l2r


def test_end_anchors_find_every_drop_of_the_generated_footage(generated):
    doc, left, _ = generated
    model, l2r = _model(generated)
    true_drops = {("right", d["after_right_frame"], d["length"]) for d in doc["drops"]}
    assert len(true_drops) == 3
    assert true_drops <= {(d.stream, d.after, d.size) for d in model.drops}
    correct = sum(
        (i in l2r and m.proposed and m.right == l2r[i]) or (i not in l2r and not m.proposed)
        for i, m in enumerate(model.propose_all())
    )
    assert correct / left.frame_count >= 0.93  # measured 71/75 (target 100 %)
    assert not [m for m in model.propose_all() if m.matched and m.right != l2r.get(m.left)]


def test_the_images_alone_find_the_true_offset(generated):
    """The rig's shake moves both views alike: without anchors the proposal has the true offset."""
    doc, left, right = generated
    model = fit_sync([], left.index, right.index)
    assert abs(model.offset - doc["offset_frames"]) < 1.0, model.summary()
    l2r = generator_truth(doc)
    assert not [m for m in model.propose_all() if m.matched and m.right != l2r.get(m.left)]


def test_project_records_the_footage_calibration_at_the_footage_size(generated, tmp_path):
    doc, left, _ = generated
    project = open_project(left.path.parent.parent)
    assert project.footage["calibration"] == "footage/calibration.yml"
    footage_calibration = project.footage_calibration()
    assert footage_calibration.image_size == SIZE == tuple(left.index.frame_size)
    want = RawRig.from_dict(doc["rig"]).calibration()
    for name in ("K1", "D1", "K2", "D2", "R", "T", "P1", "P2", "Q"):
        assert np.allclose(getattr(footage_calibration, name), getattr(want, name)), name
    assert footage_calibration.common_roi == want.common_roi
    # the project's own calibration stays the ideal rig of its pairs
    assert project.calibration().image_size == SIZE and np.allclose(project.calibration().D1, 0)


def test_the_project_exports_rectified_true_matches_from_its_own_footage(generated, tmp_path):
    import shutil

    doc, left, right = generated
    model, l2r = _model(generated)
    folder = tmp_path / "copy"
    shutil.copytree(left.path.parent.parent, folder)
    project = open_project(
        folder
    )  # the generated project, footage and all, without a rectifier given
    result = export_pairs(project, left, right, model.synchronised(step=15))
    assert len(result.added) >= 2  # of 5 on the step: the clear matches only
    calibration = RawRig.from_dict(doc["rig"]).calibration()
    rectifier = Rectifier(calibration)
    project = open_project(folder)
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
        assert (
            abs(times[source["right_frame"]] - doc["left"][source["left_frame"]]["time_s"])
            <= 0.5 / doc["fps"]
        )


def test_the_sync_pane_rectifies_the_project_footage_with_its_calibration(generated, qtbot):
    from gui.qt.sync_pane import SyncPane

    doc, left, _ = generated
    project = open_project(left.path.parent.parent)
    pane = SyncPane(project)
    qtbot.addWidget(pane)
    try:
        with qtbot.waitSignal(pane.footageOpened, timeout=60000):
            pane.show()
        assert pane.calibration is not None and pane.calibration.image_size == SIZE
        assert np.allclose(pane.calibration.K1, RawRig.from_dict(doc["rig"]).calibration().K1)
        assert pane._rectification_usable() is None
        pane.mode_combo.setCurrentIndex(1)
        assert pane.rectified()
    finally:
        pane.shutdown()


# lower bounds (no anchors, end anchors); measured 97.5 / 100 % and 46 / 86 %: seed 1's short
# overlap (offset -26) leaves the shifts too few sure matches to check the profiles by, so they are
# not used
MEASURED = {0: (0.97, 1.0), 1: (0.46, 0.86)}


def _scored(model, l2r) -> tuple[float, list[int]]:
    matches = model.propose_all()
    share = sum((m.right if m.proposed else None) == l2r.get(m.left) for m in matches) / len(
        matches
    )
    return share, [m.left for m in matches if m.matched and m.right != l2r.get(m.left)]


@pytest.mark.parametrize("seed", [0, 1])
def test_generated_cases_still_and_moving(seed, tmp_path):
    """Random offset, drift and drops in both streams (tests/sync_footage.generated_case), 160
    frames.

    Seed 0 is a still scene (only the shake), seed 1 a moving one. The bench runs more seeds.
    """
    from sync_footage import generated_case, write_generated

    doc = write_generated(tmp_path / "footage", seed, frames=160)
    config = generated_case(seed, frames=160)
    assert (config.speed_mm_s > 0) == bool(seed % 2)
    l2r = generator_truth(doc)
    left, right = _streams(tmp_path / "footage")
    # never a sure wrong match (targets 98 % without anchors, 100 % with end anchors)
    share, wrong_sure = _scored(fit_sync([], left.index, right.index), l2r)
    assert share >= MEASURED[seed][0] and not wrong_sure, (share, wrong_sure)
    ends = [Anchor(min(l2r), l2r[min(l2r)]), Anchor(max(l2r), l2r[max(l2r)])]
    share, wrong_sure = _scored(fit_sync(ends, left.index, right.index), l2r)
    assert share >= MEASURED[seed][1] and not wrong_sure, (share, wrong_sure)


def test_the_built_in_sample_footage_with_three_anchors_is_all_right():
    """The issue's check: anchors 0:7, 60:63, 140:142 on the sample's footage give every true
    match."""
    from annotations.sample import sample_folder

    footage = sample_folder() / "footage"
    if not (footage / "sync_truth.json").is_file():
        pytest.skip(
            f"the built-in sample is not generated here ({footage}): run 'catenary demo' once"
        )
    l2r = generator_truth(read_json(footage / "sync_truth.json", "sync truth"))
    left, right = _streams(footage)
    share, wrong_sure = _scored(
        fit_sync([Anchor(0, 7), Anchor(60, 63), Anchor(140, 142)], left.index, right.index), l2r
    )
    assert share == 1.0 and not wrong_sure
    share, wrong_sure = _scored(fit_sync([], left.index, right.index), l2r)
    assert share >= 0.84 and not wrong_sure  # measured 90.7 % without anchors (main: 94 %)


def test_a_stretch_one_frame_off_beside_a_drop_is_never_sure(tmp_path):
    """Generated case 163 (moving scene, 1-frame left drop after left frame 252): the images make
    left 253-265 one frame off (the drop placed 13 frames late), and that stretch must not be sure.

    Moving the drop costs no prior, so the margin is the images' evidence alone; one frame's
    scores (left 260: 10.7 of the 12.4 units) decided it. Bounded per frame
    (``AlignSettings.frame_evidence``) and taken against the neighbouring moment (the rig's
    smooth motion makes the next frame look alike), the margin leaves the stretch unsure.
    """
    from sync_footage import write_generated

    doc = write_generated(tmp_path / "footage", 163)
    assert {"after_left_frame": 252, "first_slot": 257, "length": 1} in doc["left_drops"]
    l2r = generator_truth(doc)
    left, right = _streams(tmp_path / "footage")
    ends = [Anchor(min(l2r), l2r[min(l2r)]), Anchor(max(l2r), l2r[max(l2r)])]
    for anchors in ([], ends):
        share, wrong_sure = _scored(fit_sync(anchors, left.index, right.index), l2r)
        # measured 93.2 / 88.8 % (89.2 / 89.2 % before the streams' own drop evidence; 90.8 /
        # 91.2 % before the peaks weighted the shifts): the drops after left 203 and right 224
        # are placed some frames off, unsure
        assert share >= 0.88 and not wrong_sure, (share, wrong_sure)


def test_a_featureless_half_beside_a_drop_leaves_every_match_right(tmp_path):
    """Generated case 155 (moving rig, offset +30, five right drops): around left 227-234 one
    half of both views is featureless (its phase correlation peaks under 0.5 in every frame
    there) and a right drop lies just before. Read as the rig's motion, that half's shifts
    (noise) made the path skip left 227-234 (96.6 / 97.3 %); weighted by their peaks
    (:func:`annotations.sync_scoring._view_shifts`) they carry little, and every match is right.
    """
    from sync_footage import write_generated

    doc = write_generated(tmp_path / "footage", 155)
    assert doc["offset_frames"] == 30 and len(doc["drops"]) == 5
    l2r = generator_truth(doc)
    left, right = _streams(tmp_path / "footage")
    assert np.mean(np.min(left.index.responses[227:235], axis=1) < 0.5) == 1.0
    ends = [Anchor(min(l2r), l2r[min(l2r)]), Anchor(max(l2r), l2r[max(l2r)])]
    for anchors in ([], ends):
        share, wrong_sure = _scored(fit_sync(anchors, left.index, right.index), l2r)
        assert share == 1.0 and not wrong_sure, (share, wrong_sure)
