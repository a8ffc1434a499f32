"""The server local batch workers fork from (issue 15), startable before the caller's own imports.

Only the standard library is imported here, so ``catenary detect --workers N``
can start the server first thing: it imports :data:`PRELOAD` (the pipeline,
scikit-learn, the shipped model: ~1.7 s CPU) on another core while the
command imports its own modules, instead of after them.
"""

from __future__ import annotations

import os
from multiprocessing import get_all_start_methods, get_context
from multiprocessing.context import BaseContext

PRELOAD = "annotations.worker_start"
"""The module the fork server imports before it forks any worker."""


def context() -> BaseContext:
    """The fork server (preloading :data:`PRELOAD`) where the platform has one, else spawn.

    There is one fork server per client process; it starts with the first pool (or
    :func:`start`) and serves every later one (the app's second Run all starts its workers at
    once). The server is started as ``python -c``, which would put the working directory first
    on its ``sys.path``: a ``pipeline.py`` or a checkout where the command runs would then be
    what the workers import. ``PYTHONSAFEPATH`` leaves it out, so the server finds the modules
    the client has.
    """
    if "forkserver" not in get_all_start_methods():
        return get_context("spawn")
    os.environ["PYTHONSAFEPATH"] = "1"
    forkserver = get_context("forkserver")
    forkserver.set_forkserver_preload([PRELOAD])
    return forkserver


def start() -> None:
    """Start the fork server now if there is one (it would start with the first worker)."""
    if context().get_start_method() == "forkserver":
        from multiprocessing import forkserver

        forkserver.ensure_running()
