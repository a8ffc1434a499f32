"""The threshold of a single image (issue 13, PLDM): its 2D verification is its output, so per
image size it is the 2D threshold of the last stage's budget of false candidates per image
(annotations.training.single_image_thresholds), measured on images it was not trained on."""

from __future__ import annotations

import json

import numpy as np
import pytest

from annotations.training import FALSE_PER_IMAGE, ImageExamples, train
from pipeline.errors import FileFormatError
from pipeline.verification import card_path, load_model, save_model

SIZE = (540, 360)
TRUE_LINES, FALSE_PER = 3, 30


def _images(n: int, seed: int, size=SIZE) -> list[ImageExamples]:
    """Images whose candidates have one feature: a true line's ~ N(2.5, 1), a false one's
    ~ N(0, 1) (the two overlap, as on real photos); one correct candidate per line."""
    rng = np.random.default_rng(seed)
    out = []
    for k in range(n):
        y = np.r_[np.ones(TRUE_LINES, bool), np.zeros(FALSE_PER, bool)]
        x = np.where(y, 2.5, 0.0) + rng.normal(size=len(y))
        ex = ImageExamples(f"{seed}-{k}", "test", size, TRUE_LINES)
        ex.features["2D"] = x[:, None]
        ex.labels["2D"] = y
        ex.line_ids["2D"] = np.where(y, np.arange(1, len(y) + 1), 0)
        ex.lengths["2D"] = np.full(len(y), 100.0)
        out.append(ex)
    return out


def _false_and_lines(model, images, threshold):
    false = lines = 0
    for ex in images:
        keep = model.score("2D", ex.features["2D"]) >= threshold
        false += int(np.count_nonzero(keep & ~ex.labels["2D"]))
        lines += int(np.count_nonzero(keep & ex.labels["2D"]))
    return false / len(images), lines / (TRUE_LINES * len(images))


def test_a_single_image_lets_the_last_stages_budget_through_on_other_images():
    model, _ = train(_images(20, seed=1))
    (row,) = model.single_image_thresholds
    assert row["size"] == "540x360" and row["images"] == 20 and model.size_thresholds == ()
    assert row["false_per_image"] <= FALSE_PER_IMAGE["3D"]  # out of fold, on the training images
    diagonal = float(np.hypot(*SIZE))
    assert model.single_image_threshold(diagonal) == row["2D"]
    held_out = _images(200, seed=2)
    false, lines = _false_and_lines(model, held_out, row["2D"])
    # the line share (99 % of 60 lines) alone: the weakest line sets the threshold
    false_by_lines, lines_by_lines = _false_and_lines(model, held_out, model.thresholds["2D"])
    # measured: 0.88 false per image at 72 % of the lines, against 12.1 at 98 %
    assert 0.3 <= false <= 1.5 * FALSE_PER_IMAGE["3D"] < false_by_lines
    assert lines > 0.6 and lines_by_lines >= lines


def test_sizes_with_fewer_images_fall_back_to_the_nearest_size_or_the_2d_threshold():
    few = _images(12, seed=3) + _images(6, seed=4, size=(960, 540))
    model, _ = train(few, min_size_pairs=10)
    assert [r["size"] for r in model.single_image_thresholds] == ["540x360"]
    small, large = np.hypot(*SIZE), np.hypot(960, 540)
    assert model.single_image_threshold(large) == model.single_image_threshold(small)
    alone, _ = train(_images(6, seed=4, size=(960, 540)))
    assert alone.single_image_thresholds == ()
    assert alone.single_image_threshold(large) == alone.threshold("2D", large)


def test_single_image_thresholds_round_trip_a_card_without_them_loads_and_a_bad_one_is_refused(
    tmp_path,
):
    model, _ = train(_images(12, seed=5))
    path = save_model(model, tmp_path / "m.skops")
    (back,) = load_model(path).single_image_thresholds
    assert back == {
        "diagonal": pytest.approx(np.hypot(*SIZE)),
        "2D": pytest.approx(model.single_image_thresholds[0]["2D"]),
    }
    card = json.loads(card_path(path).read_text())
    del card["single_image_thresholds"]  # a card written before them
    card_path(path).write_text(json.dumps(card))
    older = load_model(path)
    assert older.single_image_thresholds == ()
    assert older.single_image_threshold(1000.0) == older.threshold("2D", 1000.0)
    card["single_image_thresholds"] = [{"diagonal": 649.0, "2D": 1.5}]
    card_path(path).write_text(json.dumps(card))
    with pytest.raises(FileFormatError, match="single_image_thresholds"):
        load_model(path)
