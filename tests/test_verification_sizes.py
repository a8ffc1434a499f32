"""Verification thresholds per image size: a budget of false candidates per image, measured on
generated pairs of two sizes with exact truth (annotations.training.size_thresholds)."""

from __future__ import annotations

import dataclasses
import json

import numpy as np
import pytest

from annotations.training import FALSE_PER_IMAGE, examples_from_result, train
from pipeline.errors import FileFormatError
from pipeline.parameters import Parameters
from pipeline.run import run_mono, run_pipeline
from pipeline.synthetic import SceneConfig, generate_pair
from pipeline.verification import card_path, load_model, save_model, verify_2d

SIZES = {(640, 360): (851, 852, 853, 854, 855, 856), (960, 540): (861, 862, 863, 864, 865, 866)}
HELD_OUT = {(640, 360): (857, 858), (960, 540): (867, 868)}
OFF = Parameters(verification="off")
pytestmark = pytest.mark.slow  # sixteen small pairs through the pipeline once per module


def _run(seed, size):
    pair = generate_pair(seed, SceneConfig(image_size=size))
    result = run_pipeline(pair.left_rgb, pair.right_rgb, pair.calibration, OFF, rectified=True)
    return result, pair.instance_mask_left


@pytest.fixture(scope="module")
def runs():
    return {
        (size, seed): _run(seed, size)
        for table in (SIZES, HELD_OUT)
        for size, seeds in table.items()
        for seed in seeds
    }


@pytest.fixture(scope="module")
def trained(runs):
    examples = [
        examples_from_result(f"{size[0]}/{seed}", "test", *runs[size, seed], OFF)
        for size, seeds in SIZES.items()
        for seed in seeds
    ]
    return train(examples, folds=4, min_size_pairs=6)[0]


def test_each_size_gets_thresholds_that_let_through_its_budget_of_false_candidates(trained):
    rows = trained.size_thresholds
    assert [r["size"] for r in rows] == ["640x360", "960x540"]
    for row in rows:
        assert row["pairs"] == 6
        assert row["false_per_image"] <= FALSE_PER_IMAGE["3D"]
        assert 0 < row["line_recall"] <= 1  # out of fold on six pairs: 0.47 and 0.93 measured
        assert trained.threshold("2D", row["diagonal"]) == pytest.approx(row["2D"])


def _kept(model, runs, size, seeds, thresholds):
    """(true lines, lines both stages keep, false candidates kept per image) at ``thresholds``."""
    lines = kept = false = 0
    for seed in seeds:
        ex = examples_from_result(str(seed), "test", *runs[size, seed], OFF)
        keep = (model.score("2D", ex.features["2D"]) >= thresholds["2D"]) & (
            model.score("3D", ex.features["3D"]) >= thresholds["3D"]
        )
        y, ids = ex.labels["2D"], ex.line_ids["2D"]
        lines += len(np.unique(ids[y]))
        kept += len(np.unique(ids[y & keep]))
        false += int(np.count_nonzero(~y & keep))
    return lines, kept, false / len(seeds)


def test_the_size_thresholds_keep_the_lines_of_other_pairs_with_fewer_false_ones_than_one_threshold(
    runs, trained
):
    for size, seeds in HELD_OUT.items():
        diagonal = float(np.hypot(*size))
        own = {kind: trained.threshold(kind, diagonal) for kind in ("2D", "3D")}
        lines, kept, false = _kept(trained, runs, size, seeds, own)
        _, kept_global, false_global = _kept(trained, runs, size, seeds, trained.thresholds)
        # measured (features version 6): 4 of 5 and 3 of 3 lines at 1.0 and 2.0 false per image
        # (two pairs each), the line-share thresholds 5 of 5 and 3 of 3 at 4.5 and 18.5
        assert kept >= 0.75 * lines and kept >= kept_global - 1, size
        assert false <= 2.5 and false <= 0.5 * false_global, size


def test_an_image_between_two_sizes_gets_thresholds_between_theirs_a_single_image_too(
    runs, trained, tmp_path
):
    small, large = trained.size_thresholds
    middle = float(np.sqrt(small["diagonal"] * large["diagonal"]))
    for kind in ("2D", "3D"):
        between = trained.threshold(kind, middle)
        assert min(small[kind], large[kind]) <= between <= max(small[kind], large[kind])
        assert between == pytest.approx(0.5 * (small[kind] + large[kind]))
        assert trained.threshold(kind, 10.0) == pytest.approx(small[kind])
        assert trained.threshold(kind, 1e5) == pytest.approx(large[kind])
    result, _ = runs[(640, 360), HELD_OUT[640, 360][0]]
    args = (result.detection_2d.candidates, result.features, result.preprocessing.left_rgb)
    path = save_model(trained, tmp_path / "m.skops")
    assert verify_2d(*args, Parameters(), trained).threshold == pytest.approx(small["2D"])
    mono = run_mono(result.preprocessing.left_rgb, Parameters(verification_model=str(path)))
    single = trained.single_image_threshold(small["diagonal"])  # its 2D stage is its last
    assert mono.verification_2d.threshold == pytest.approx(single) and single > small["2D"]


def test_the_size_thresholds_round_trip_and_a_bad_one_is_refused(trained, tmp_path):
    path = save_model(trained, tmp_path / "m.skops")
    loaded = load_model(path)
    for row, back in zip(trained.size_thresholds, loaded.size_thresholds, strict=True):
        assert back["diagonal"] == pytest.approx(row["diagonal"])
        assert back["3D"] == pytest.approx(row["3D"])
    card = json.loads(card_path(path).read_text())
    card["size_thresholds"][0]["3D"] = 1.5
    card_path(path).write_text(json.dumps(card))
    with pytest.raises(FileFormatError, match="size_thresholds"):
        load_model(path)


def _single(example):
    """``example`` as a single image's: its 2D candidates only."""
    return dataclasses.replace(
        example,
        image_id=f"single/{example.image_id}",
        **{
            k: {"2D": getattr(example, k)["2D"]}
            for k in ("features", "labels", "line_ids", "lengths")
        },
    )


def test_single_images_get_their_own_classifier_and_leave_the_stereo_pairs_one_unchanged(
    runs, trained, tmp_path
):
    """Trained on stereo pairs and single images, the stereo 2D classifier and its thresholds are
    exactly those of the stereo pairs alone; single images (run_mono) are scored by the "mono"
    classifier of every image."""
    stereo = [
        examples_from_result(f"{size[0]}/{seed}", "test", *runs[size, seed], OFF)
        for size, seeds in SIZES.items()
        for seed in seeds
    ]
    mixed = train(stereo + [_single(e) for e in stereo[::2]], folds=4, min_size_pairs=6)[0]
    assert set(mixed.classifiers) == {"2D", "3D", "mono"} and mixed.single_image_kind == "mono"
    assert trained.single_image_kind == "2D"
    result, truth = runs[(640, 360), HELD_OUT[640, 360][0]]
    x = examples_from_result("held", "test", result, truth, OFF)
    features = x.features["2D"]
    np.testing.assert_array_equal(mixed.score("2D", features), trained.score("2D", features))
    assert mixed.size_thresholds == trained.size_thresholds
    assert not np.allclose(mixed.score("mono", features), mixed.score("2D", features))
    assert mixed.card["cross_validation"]["2D"]["images"] == len(stereo)
    assert mixed.card["cross_validation"]["mono"]["images"] == len(stereo) + len(stereo[::2])
    loaded = load_model(save_model(mixed, tmp_path / "mixed.skops"))
    assert loaded.single_image_kind == "mono"
    mono = run_mono(result.preprocessing.left_rgb, Parameters(verification_model=str(loaded.path)))
    verified = mono.verification_2d
    np.testing.assert_allclose(verified.scores, loaded.score("mono", verified.features))
    assert verified.threshold == pytest.approx(loaded.single_image_threshold(np.hypot(*x.size)))
