"""The ground-truth options `evaluate` and `train` share: which truth labels a project's pairs, and
single images (``--mono --images DIR --gt DIR --format``) with their truth (chapter 4 data sets)."""

from __future__ import annotations

from pathlib import Path

from pipeline.errors import InputError


def add_truth_source(parser, what: str) -> None:
    """``--truth project|synthetic``; ``what`` says what the truth does ("score", "label")."""
    parser.add_argument(
        "--truth",
        choices=("project", "synthetic"),
        default="project",
        help=f"{what} with the project's annotated truth (default) or, for generated projects, "
        "the generator's exact instance masks",
    )


def add_mono_arguments(parser, title: str, mono_help: str):
    """The group ``--mono``, ``--images``, ``--gt``, ``--format``; returned for a command's own
    options."""
    mono = parser.add_argument_group(title)
    mono.add_argument("--mono", action="store_true", help=mono_help)
    mono.add_argument("--images", type=Path, help="folder of images")
    mono.add_argument(
        "--gt", type=Path, help="folder of ground truth: NAME.mat (BSDS/PLD-UAV) or NAME.png masks"
    )
    mono.add_argument(
        "--format",
        choices=("bsds", "mask"),
        default="bsds",
        help="ground-truth format (default bsds)",
    )
    return mono


def check_mono(args) -> None:
    """With ``--mono``: both folders given, else one line."""
    if args.mono and (args.images is None or args.gt is None):
        raise InputError("--mono needs --images FOLDER and --gt FOLDER")
