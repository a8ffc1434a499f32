"""What every local batch worker needs, imported once by the workers' fork server (issue 15).

:func:`annotations.executor.worker_pool` forks its workers from a server
process that imported this module first, so the pipeline, scikit-learn and
the shipped verification model (3.2.3 / 3.2.5 verification) are loaded once
per batch and shared by every worker, not loaded again in each (1.5 s CPU a
worker, against ~2.5 s a 1080p pair). Nothing here starts a thread or runs a
computation, so forking after it is safe.
"""

from __future__ import annotations

import contextlib

import pipeline.run  # noqa: F401  (the stages and their libraries)
from pipeline.errors import CatenaryError
from pipeline.verification import SHIPPED_MODEL, load_model

from . import executor, project, run_records  # noqa: F401  (what a worker task imports)

# cached: a worker using the shipped model reads it no more; a missing or mismatched model is
# left for the worker's own load to report
with contextlib.suppress(CatenaryError):
    load_model(SHIPPED_MODEL)
