"""The threshold of a verification model trained on single images only (issue 13, PLDM): per image
size, the 2D threshold of the last stage's budget of false candidates per image
(annotations.training.single_image_thresholds), measured on images it was not trained on."""

from __future__ import annotations

import numpy as np

from annotations.training import FALSE_PER_IMAGE, ImageExamples, train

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


def test_a_single_image_model_lets_the_last_stages_budget_through_on_other_images():
    model, _ = train(_images(20, seed=1))
    (row,) = model.size_thresholds
    assert row["size"] == "540x360" and row["images"] == 20 and "3D" not in row
    assert row["false_per_image"] <= FALSE_PER_IMAGE["3D"]  # out of fold, on the training images
    diagonal = float(np.hypot(*SIZE))
    assert model.threshold("2D", diagonal) == row["2D"]
    held_out = _images(200, seed=2)
    false, lines = _false_and_lines(model, held_out, model.threshold("2D", diagonal))
    # the line share (99 % of 60 lines) alone: the weakest line sets the threshold
    false_by_lines, lines_by_lines = _false_and_lines(model, held_out, model.thresholds["2D"])
    assert 0.3 <= false <= 1.5 * FALSE_PER_IMAGE["3D"] < false_by_lines
    assert lines > 0.6 and lines_by_lines >= lines


def test_sizes_with_fewer_single_images_keep_the_line_share_threshold():
    few = _images(12, seed=3) + _images(6, seed=4, size=(960, 540))
    model, _ = train(few, min_size_pairs=10)
    assert [r["size"] for r in model.size_thresholds] == ["540x360"]
    small, large = np.hypot(*SIZE), np.hypot(960, 540)
    assert model.threshold("2D", large) == model.threshold("2D", small)  # held at the end value
    alone, _ = train(_images(6, seed=4, size=(960, 540)))
    assert alone.size_thresholds == () and alone.threshold("2D", large) == alone.thresholds["2D"]
