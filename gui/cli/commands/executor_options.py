"""Where per-pair work runs for `detect --project`, `evaluate` and `train` (issue 20).

Local worker processes by default (``--workers N``); a Dask cluster with
``--scheduler tcp://HOST:8786`` (running ``dask scheduler`` / ``dask worker``)
or ``--cluster local:N`` (a LocalCluster of N processes on this machine).
"""

from __future__ import annotations

from pipeline.errors import InputError


def add_arguments(parser, workers_help: str) -> None:
    """``--workers N`` (what the local processes do: ``workers_help``), then the Dask options."""
    parser.add_argument("--workers", type=int, default=1, help=workers_help)
    group = parser.add_argument_group("distributed runs (optional extra catenary[cluster])")
    group.add_argument(
        "--scheduler",
        metavar="ADDRESS",
        help="run the pairs on the Dask cluster of this scheduler "
        "(tcp://HOST:8786); every worker must see the project folder "
        "at the same path",
    )
    group.add_argument(
        "--cluster",
        metavar="local:N",
        help="run the pairs on a Dask LocalCluster of N worker processes here",
    )


MAX_WORKERS = 64
"""The most local worker processes ``--workers`` takes (README, Limits)."""


def checked_workers(args) -> int:
    """``--workers``, refused outside 1..MAX_WORKERS with one line."""
    if not 1 <= args.workers <= MAX_WORKERS:
        raise InputError(f"--workers must lie in 1..{MAX_WORKERS}, got {args.workers}")
    return int(args.workers)


def executor(args, local: bool = False):
    """For a ``with`` block: the Dask executor ``args`` ask for (closed after), or None.

    ``local``: ``--workers N`` above 1 gives a LocalExecutor of N processes, not None.
    """
    from annotations.executor import LocalExecutor, closing_executor, open_executor

    workers = getattr(args, "workers", 1)
    if (args.scheduler or args.cluster) and workers != 1:
        raise InputError("--workers is for local worker processes; a Dask cluster has its own")
    runner = open_executor(args.scheduler, args.cluster)
    if runner is None and local and workers > 1:
        runner = LocalExecutor(workers)
    return closing_executor(runner)
