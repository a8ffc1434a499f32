"""Progress reporting and cancellation for long work.

Long functions take ``progress`` (a callable ``(fraction, message)`` with
``fraction`` in [0, 1]) and ``cancel`` (a :class:`CancelToken`), both
optional. The GUI runs them in a worker thread and connects these to a
progress bar and a Cancel button; the CLI draws a bar on stderr.
"""

from __future__ import annotations

import sys
import threading
import time
from collections.abc import Callable

from .errors import Cancelled

ProgressCallback = Callable[[float, str], None]


class CancelToken:
    """Thread-safe flag set by the UI and polled by the worker."""

    def __init__(self) -> None:
        self._event = threading.Event()

    def cancel(self) -> None:
        self._event.set()

    @property
    def cancelled(self) -> bool:
        return self._event.is_set()

    def raise_if_cancelled(self) -> None:
        if self._event.is_set():
            raise Cancelled()


def report(
    progress: ProgressCallback | None,
    fraction: float,
    message: str = "",
    cancel: CancelToken | None = None,
) -> None:
    """Report ``fraction`` done and stop with :class:`Cancelled` if asked to."""
    if cancel is not None:
        cancel.raise_if_cancelled()
    if progress is not None:
        progress(min(max(float(fraction), 0.0), 1.0), message)


def sub_progress(
    progress: ProgressCallback | None, start: float, end: float
) -> ProgressCallback | None:
    """Map a nested task's [0, 1] onto [start, end] of the outer one."""
    if progress is None:
        return None
    span = end - start
    return lambda f, msg: progress(start + span * f, msg)


class TerminalProgress:
    """A progress bar on stderr for the CLI; silent when stderr is not a terminal except for
    milestones."""

    def __init__(self, label: str, stream=None, width: int = 30) -> None:
        self.label = label
        self.stream = stream or sys.stderr
        self.width = width
        self._last_draw = 0.0
        self._last_decile = -1
        self._tty = hasattr(self.stream, "isatty") and self.stream.isatty()

    def __call__(self, fraction: float, message: str = "") -> None:
        now = time.monotonic()
        if self._tty:
            if fraction < 1.0 and now - self._last_draw < 0.1:
                return
            self._last_draw = now
            filled = int(round(self.width * fraction))
            bar = "#" * filled + "-" * (self.width - filled)
            self.stream.write(f"\r{self.label} [{bar}] {fraction * 100:5.1f}% {message[:40]:<40}")
            if fraction >= 1.0:
                self.stream.write("\n")
            self.stream.flush()
        else:
            decile = int(fraction * 10)
            if decile != self._last_decile:
                self._last_decile = decile
                self.stream.write(f"{self.label}: {fraction * 100:3.0f}% {message}\n")
                self.stream.flush()
