"""`catenary gui [PROJECT]`: the desktop app (Sync, Annotate, Pipeline, Review, 3D)."""

from __future__ import annotations

from pathlib import Path

from pipeline.errors import InputError

HELP = "open the desktop app on a project folder (the built-in sample project when none is given)"


def add_arguments(parser):
    parser.add_argument(
        "project",
        nargs="?",
        type=Path,
        metavar="PROJECT",
        help="a project folder (holding catenary-project.json); default: the sample project",
    )


def run(args) -> int:
    if args.project is not None and not args.project.exists():
        raise InputError(f"{args.project}: no such project folder")
    from gui.qt.app import main  # Qt is imported only here, so the other commands run without it

    return main([str(args.project)] if args.project else [])
