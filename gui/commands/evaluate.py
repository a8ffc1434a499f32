"""`catenary evaluate` (placeholder until its issue lands)."""

from pipeline.errors import CatenaryError

HELP = "(not built yet)"


def add_arguments(parser):
    pass


def run(args):
    raise CatenaryError("'catenary evaluate' is not built yet")
