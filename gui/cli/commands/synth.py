"""`catenary synth`: write a project of synthetic stereo pairs with exact truth (and footage,
boards)."""

from __future__ import annotations

import re
import sys

from pipeline.errors import ParameterError
from pipeline.fileio import check_image_size

MAX_PAIRS = 10_000
HELP = (
    "write a project of synthetic stereo pairs with "
    "exact ground truth (optionally footage and boards)"
)


def _size(text: str) -> tuple[int, int]:
    match = re.fullmatch(r"\s*(\d+)\s*[xX]\s*(\d+)\s*", text)
    if not match:
        raise ParameterError(f"--size {text!r}: expected WIDTHxHEIGHT, e.g. 1920x1080")
    return int(match.group(1)), int(match.group(2))


def _distance(text: str) -> tuple[float, float]:
    """``MIN,MAX`` in metres -> the scene's line_distance_mm (checked by SceneConfig)."""
    match = re.fullmatch(r"\s*([0-9.]+)\s*,\s*([0-9.]+)\s*", text)
    if not match:
        raise ParameterError(f"--line-distance {text!r}: expected MIN,MAX in metres, e.g. 2.5,8")
    try:
        lo, hi = float(match.group(1)), float(match.group(2))
    except ValueError:
        raise ParameterError(f"--line-distance {text!r}: expected MIN,MAX in metres") from None
    return lo * 1000.0, hi * 1000.0


def add_arguments(parser) -> None:
    parser.add_argument(
        "--pairs", type=int, default=12, help="number of pairs (pair k uses seed S+k; default 12)"
    )
    parser.add_argument("--seed", type=int, default=0, help="first seed S (default 0)")
    parser.add_argument(
        "--out", required=True, help="empty or new folder to write the project into"
    )
    parser.add_argument(
        "--footage",
        action="store_true",
        help="add unsynchronised raw footage (footage/left.avi, right.avi, sync_truth.json)",
    )
    parser.add_argument(
        "--boards",
        action="store_true",
        help="add chessboard pairs through the raw rig (boards/left01.png ..., boards.json)",
    )
    parser.add_argument(
        "--size",
        default="1920x1080",
        help="pair image size WIDTHxHEIGHT; the focal length "
        "scales with the width (default 1920x1080)",
    )
    parser.add_argument(
        "--view",
        default="any",
        choices=("any", "below", "oblique", "horizontal", "sloped"),
        help="viewing angle of the scenes (default any: a mix)",
    )
    parser.add_argument(
        "--line-distance",
        default="0.5,8",
        metavar="MIN,MAX",
        help="distance range in metres of each line's nearest visible point (default 0.5,8; "
        "drawn log-uniformly)",
    )
    parser.add_argument(
        "--clutter",
        default="plain",
        choices=("plain", "urban"),
        help="distractors: plain (default) or urban (trees grown through the lines, loose "
        "branches beside them, close and twisted parallel conductors)",
    )
    parser.add_argument("--name", default="synthetic", help="project name (default synthetic)")


def run(args) -> int:
    from annotations.sample import write_synthetic_project
    from pipeline.progress import TerminalProgress
    from pipeline.synthetic import SceneConfig

    if not 1 <= args.pairs <= MAX_PAIRS:
        raise ParameterError(f"--pairs {args.pairs}: must lie in 1..{MAX_PAIRS}")
    if args.seed < 0:
        raise ParameterError(f"--seed {args.seed}: must be a non-negative whole number")
    size = _size(args.size)
    check_image_size(*size, f"--size {args.size}")
    config = SceneConfig(
        image_size=size,
        view=args.view,
        line_distance_mm=_distance(args.line_distance),
        clutter=args.clutter,
    )
    seeds = range(args.seed, args.seed + args.pairs)
    folder = write_synthetic_project(
        args.out,
        seeds,
        config,
        footage=args.footage,
        boards=args.boards,
        progress=TerminalProgress("synth"),
        name=args.name,
    )
    print(f"wrote {args.pairs} synthetic pair(s) to {folder}", file=sys.stderr)
    return 0
