"""The ``catenary`` command: subcommands, one-line errors, exit codes.

Exit codes: 0 success, 1 the job ran but found a problem it reports
(for example a quality check failed), 2 bad input or usage, 130 interrupted.
"""

from __future__ import annotations

import argparse
import importlib
import sys

from gui.cli.commands import COMMAND_NAMES
from pipeline.errors import CatenaryError
from pipeline.locations import append_crash_log


def build_parser() -> argparse.ArgumentParser:
    parser = argparse.ArgumentParser(
        prog="catenary",
        description="Detect overhead energy lines and their 3D position in stereo footage: "
        "sync footage into pairs, annotate ground truth, run and review the detector.",
    )
    sub = parser.add_subparsers(dest="command", metavar="COMMAND")
    for name in COMMAND_NAMES:
        module = importlib.import_module(f"gui.cli.commands.{name}")
        command = sub.add_parser(name, help=module.HELP, description=module.HELP)
        module.add_arguments(command)
        command.set_defaults(_run=module.run)
    return parser


def main(argv: list[str] | None = None) -> int:
    parser = build_parser()
    try:
        args = parser.parse_args(argv)
    except (
        SystemExit
    ) as exc:  # argparse's usage errors (2) and --help (0), as codes for in-process callers
        return int(exc.code or 0)
    if not getattr(args, "_run", None):
        parser.print_help()
        return 2
    try:
        return int(args._run(args) or 0)
    except CatenaryError as exc:
        print(f"catenary {args.command}: error: {exc}", file=sys.stderr)
        return 2
    except KeyboardInterrupt:
        print(f"catenary {args.command}: interrupted", file=sys.stderr)
        return 130
    except OSError as exc:
        where = f": {exc.filename}" if getattr(exc, "filename", None) else ""
        print(f"catenary {args.command}: error{where}: {exc.strerror or exc}", file=sys.stderr)
        return 2
    except Exception as exc:  # a bug: one line for the user, the traceback in the log
        log = append_crash_log(exc)
        print(
            f"catenary {args.command}: internal error: {type(exc).__name__}: {exc} "
            f"(details in {log})",
            file=sys.stderr,
        )
        return 3


if __name__ == "__main__":
    sys.exit(main())
