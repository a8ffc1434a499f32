"""One module per ``catenary`` subcommand.

Each module defines ``HELP`` (one line), ``add_arguments(parser)`` and
``run(args) -> int``. Only ``gui`` imports Qt, and only inside ``run``.
"""

COMMAND_NAMES = (
    "calibrate",
    "rectify",
    "synth",
    "sync",
    "detect",
    "evaluate",
    "train",
    "demo",
    "gui",
    "bench",
)
