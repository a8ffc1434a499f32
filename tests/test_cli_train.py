"""`catenary train`: a generated project in, a model and its card out; bad input is one line, exit
2."""

from __future__ import annotations

import json

import pytest

from annotations.sample import write_synthetic_project
from pipeline.synthetic import SceneConfig
from pipeline.verification import card_path, load_model


@pytest.mark.slow
def test_train_writes_a_model_that_loads_and_prints_cross_validated_figures(cli, tmp_path):
    project = write_synthetic_project(
        tmp_path / "p", (831, 832, 833), SceneConfig(image_size=(640, 360))
    )
    out = tmp_path / "m.skops"
    done = cli(
        "train", project, "--truth", "synthetic", "--folds", "3", "--workers", "2", "--out", out
    )
    assert done.returncode == 0, done.stderr
    assert (
        "cross-validated by image" in done.stdout and "2D:" in done.stdout and "3D:" in done.stdout
    )
    model = load_model(out)
    card = json.loads(card_path(out).read_text())
    assert card["training"]["images"] == 3 and model.thresholds["2D"] == card["thresholds"]["2D"]
    pairs = [name.split("/")[-1] for name in card["training"]["image_ids"]]
    assert pairs == ["pair_000", "pair_001", "pair_002"]  # in the project's order


@pytest.mark.parametrize(
    "args, message",
    [
        (("--out", "m.skops"), "give at least one PROJECT"),
        (("--mono", "--out", "m.skops"), "--mono needs --images"),
        (("--mono", "--images", ".", "--gt", ".", "--out", "m.pkl"), "must end in .skops"),
        (("p", "--workers", "0", "--out", "m.skops"), "--workers must lie in 1..64"),
        (
            ("p", "--min-line-recall-3d", "0", "--out", "m.skops"),
            "--min-line-recall-3d must lie in (0, 1]",
        ),
        (("p", "--false-per-image", "-1", "--out", "m.skops"), "--false-per-image must be >= 0"),
        (("p", "--false-per-image-3d", "nan", "--out", "m.skops"), "--false-per-image-3d must"),
    ],
)
def test_bad_train_arguments_are_one_line_and_exit_2(cli, args, message):
    done = cli("train", *args)
    assert (
        done.returncode == 2
        and message in done.stderr
        and len(done.stderr.strip().splitlines()) == 1
    )
