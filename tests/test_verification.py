"""Verification: a model trained on a few generated pairs, its file, and the stage's rejections."""

from __future__ import annotations

import json

import numpy as np
import pytest

from annotations.training import examples_from_result, train
from pipeline.errors import FileFormatError
from pipeline.parameters import Parameters
from pipeline.run import run_pipeline
from pipeline.synthetic import SceneConfig, generate_pair
from pipeline.verification import TEST, card_path, load_model, save_model, verify_2d

SIZE = (960, 540)
TRAIN_SEEDS = (811, 812, 813, 814, 815, 816, 817, 818)
TEST_SEEDS = (821, 822, 823)
OFF = Parameters(verification="off")
pytestmark = pytest.mark.slow  # eleven 960x540 pairs through the pipeline once per module


def _run(seed):
    pair = generate_pair(seed, SceneConfig(image_size=SIZE))
    result = run_pipeline(pair.left_rgb, pair.right_rgb, pair.calibration, OFF, rectified=True)
    return result, pair.instance_mask_left


@pytest.fixture(scope="module")
def runs():
    return {seed: _run(seed) for seed in TRAIN_SEEDS + TEST_SEEDS}


@pytest.fixture(scope="module")
def trained(runs):
    examples = [examples_from_result(str(s), "test", *runs[s], OFF) for s in TRAIN_SEEDS]
    return train(examples, folds=4)  # the default threshold rule (99 % of the lines 2D, 97 % 3D)


@pytest.fixture()
def model_file(trained, tmp_path):
    return save_model(trained[0], tmp_path / "m.skops")


def test_a_model_trained_on_a_few_pairs_removes_most_false_candidates_elsewhere_and_keeps_the_lines(
    runs, trained
):
    model, figures = trained
    assert [f.kind for f in figures] == ["2D", "3D"]
    false_before = false_after = lines = lines_kept = 0
    for seed in TEST_SEEDS:
        ex = examples_from_result(str(seed), "test", *runs[seed], OFF)
        # a candidate survives both stages: 2D verification, then 3D verification
        keep = (model.score("2D", ex.features["2D"]) >= model.thresholds["2D"]) & (
            model.score("3D", ex.features["3D"]) >= model.thresholds["3D"]
        )
        y, line_ids = ex.labels["2D"], ex.line_ids["2D"]
        false_before += int(np.count_nonzero(~y))
        false_after += int(np.count_nonzero(~y & keep))
        present = set(line_ids[y].tolist())
        lines += len(present)
        lines_kept += len(set(line_ids[y & keep].tolist()))
    assert false_before > 50
    assert false_after <= 0.2 * false_before
    assert lines_kept >= 0.9 * lines


def test_the_stage_removes_candidates_under_the_threshold_with_a_rejection_that_carries_the_score(
    runs, model_file
):
    result, _ = runs[TEST_SEEDS[0]]
    params = Parameters(verification_model=str(model_file), verification_min_score_2d=0.5)
    verified = verify_2d(
        result.detection_2d.candidates, result.features, result.preprocessing.left_rgb, params
    )
    assert verified.threshold == 0.5 and verified.rejections
    assert len(verified.kept) + len(verified.removed) == len(result.detection_2d.candidates)
    for rejection in verified.rejections:
        assert (
            rejection.stage == "2D verification"
            and rejection.test == TEST
            and rejection.limit == 0.5
        )
        assert rejection.measured == pytest.approx(verified.score_of(rejection.subject_id))
        assert rejection.measured < 0.5
        assert "score" in rejection.describe()
    assert all(verified.score_of(c.id) >= 0.5 for c in verified.kept)
    assert set(verified.kept_at(0.0).tolist()) == {c.id for c in result.detection_2d.candidates}


def test_verification_off_keeps_every_candidate(runs):
    result, _ = runs[TEST_SEEDS[0]]
    assert result.verification_2d.kept == result.detection_2d.candidates
    assert (
        result.verification_3d.kept == result.filtering_3d.kept
        and not result.verification_3d.rejections
    )


def test_the_model_file_round_trips(runs, trained, model_file):
    model = trained[0]
    loaded = load_model(model_file)
    ex = examples_from_result("x", "test", *runs[TEST_SEEDS[1]], OFF)
    for kind in ("2D", "3D"):
        assert loaded.thresholds[kind] == pytest.approx(model.thresholds[kind])
    np.testing.assert_allclose(
        loaded.score("2D", ex.features["2D"]), model.score("2D", ex.features["2D"])
    )
    card = json.loads(card_path(model_file).read_text())
    assert card["training"]["images"] == len(TRAIN_SEEDS)
    assert set(card["cross_validation"]) == {"2D", "3D"} and "threshold_rule" in card


def test_a_tampered_model_file_is_refused(model_file):
    data = bytearray(model_file.read_bytes())
    data[len(data) // 2] ^= 0xFF
    model_file.write_bytes(bytes(data))
    with pytest.raises(FileFormatError, match="SHA-256"):
        load_model(model_file)


@pytest.mark.parametrize(
    "change, message",
    [
        (lambda c: c.update(version=99), "unsupported model version 99"),
        (lambda c: c["versions"].update({"scikit-learn": "0.1.0"}), "scikit-learn 0.1.0"),
        (lambda c: c["versions"].update(features=0), "features version 0"),
        (lambda c: c.update(format="something"), "not a verification model card"),
    ],
)
def test_a_model_of_another_version_is_refused(model_file, change, message):
    card = json.loads(card_path(model_file).read_text())
    change(card)
    card_path(model_file).write_text(json.dumps(card))
    with pytest.raises(FileFormatError, match=message):
        load_model(model_file)


def test_a_missing_model_is_one_clear_error(tmp_path):
    with pytest.raises(FileFormatError, match="not found"):
        load_model(tmp_path / "none.skops")
