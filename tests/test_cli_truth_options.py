"""`evaluate` and `train` read the ground-truth options through one helper (gui/cli/commands/
truth_options.py): the same flags give the same values and the same one-line refusals."""

from __future__ import annotations

from pathlib import Path

import pytest

from gui.cli.commands import truth_options
from gui.cli.main import build_parser
from pipeline.errors import InputError

FLAGS = ["--mono", "--images", "imgs", "--gt", "gt", "--format", "mask", "--truth", "synthetic"]


def test_evaluate_and_train_parse_the_truth_options_alike():
    parser = build_parser()
    evaluate = parser.parse_args(["evaluate", *FLAGS])
    train = parser.parse_args(["train", *FLAGS, "--out", "m.skops"])
    for args in (evaluate, train):
        assert (args.mono, args.images, args.gt, args.format, args.truth) == (
            True,
            Path("imgs"),
            Path("gt"),
            "mask",
            "synthetic",
        )
    defaults = [parser.parse_args(argv) for argv in (["evaluate"], ["train", "--out", "m.skops"])]
    assert {(a.mono, a.images, a.gt, a.format, a.truth) for a in defaults} == {
        (False, None, None, "bsds", "project")
    }
    with pytest.raises(SystemExit):
        parser.parse_args(["train", "--out", "m.skops", "--format", "coco"])


def test_mono_without_both_folders_is_refused_in_one_line():
    parser = build_parser()
    for argv in (["evaluate", "--mono", "--images", "x"], ["train", "--mono", "--out", "m.skops"]):
        with pytest.raises(InputError, match="^--mono needs --images FOLDER and --gt FOLDER$"):
            truth_options.check_mono(parser.parse_args(argv))
    truth_options.check_mono(parser.parse_args(["evaluate", *FLAGS]))
