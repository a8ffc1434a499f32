"""Long work off the UI thread: a worker runs a pipeline/annotations function with progress and
cancel.

The function is called as ``fn(*args, progress=..., cancel=..., **kwargs)``
in a ``QThread``; progress reaches the UI through queued signals at most
every 50 ms so a chatty stage cannot flood the event loop. Errors arrive as
plain messages (:func:`gui.qt.dialogs.plain_message`), never tracebacks.
"""

from __future__ import annotations

import time
from collections.abc import Callable
from typing import Any

from PySide6 import QtCore

from pipeline.errors import Cancelled
from pipeline.progress import CancelToken

from .dialogs import plain_message


class Worker(QtCore.QThread):
    """Runs ``fn`` once in its own thread; connect the signals before :meth:`start`."""

    progressed = QtCore.Signal(float, str)
    succeeded = QtCore.Signal(object)
    failed = QtCore.Signal(str)
    cancelled = QtCore.Signal()

    PROGRESS_INTERVAL = 0.05

    def __init__(self, fn: Callable[..., Any], *args: Any, label: str = "", **kwargs: Any):
        super().__init__()
        self.fn, self.args, self.kwargs = fn, args, kwargs
        self.label = label
        self.cancel_token = CancelToken()
        self.result: Any = None
        self.error: str | None = None
        self._last_emit = 0.0

    def cancel(self) -> None:
        """Ask the work to stop at its next progress report."""
        self.cancel_token.cancel()

    def _progress(self, fraction: float, message: str) -> None:
        now = time.monotonic()
        if fraction >= 1.0 or now - self._last_emit >= self.PROGRESS_INTERVAL:
            self._last_emit = now
            self.progressed.emit(float(fraction), str(message))

    def run(self) -> None:  # noqa: D401 - QThread entry point
        try:
            self.result = self.fn(
                *self.args, progress=self._progress, cancel=self.cancel_token, **self.kwargs
            )
        except Cancelled:
            self.cancelled.emit()
            return
        except BaseException as exc:  # every failure becomes a message for a dialog
            self.error = plain_message(exc)
            self.failed.emit(self.error)
            return
        self.succeeded.emit(self.result)


class WorkerSlot(QtCore.QObject):
    """At most one running worker for a pane: start, cancel, and know when it is busy."""

    busyChanged = QtCore.Signal(bool)

    def __init__(self, parent: QtCore.QObject | None = None):
        super().__init__(parent)
        self.worker: Worker | None = None

    @property
    def busy(self) -> bool:
        return self.worker is not None and self.worker.isRunning()

    def start(self, worker: Worker) -> Worker:
        if self.busy:
            raise RuntimeError("a task is already running")
        self.worker = worker
        worker.finished.connect(self._finished)
        worker.start()
        self.busyChanged.emit(True)
        return worker

    def cancel(self) -> None:
        if self.worker is not None:
            self.worker.cancel()

    def wait(self, ms: int = 30000) -> bool:
        return self.worker.wait(ms) if self.worker is not None else True

    def _finished(self) -> None:
        self.busyChanged.emit(self.busy)
