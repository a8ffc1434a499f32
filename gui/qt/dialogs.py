"""Dialogs: errors as plain messages (never tracebacks), progress for long work.

:func:`plain_message` turns any exception into one or two sentences a user
can act on; unexpected ones (bugs) also go to the crash log with their
traceback, and the message says where.
"""

from __future__ import annotations

from collections.abc import Callable
from typing import Any

from PySide6 import QtCore, QtWidgets

from pipeline.errors import CatenaryError
from pipeline.locations import append_crash_log


def plain_message(exc: BaseException) -> str:
    """The user-facing text of ``exc``: its message for expected errors, a short note for bugs."""
    if isinstance(exc, CatenaryError):
        return str(exc)
    if isinstance(exc, MemoryError):
        return "Not enough memory for this job; try smaller images or close other programs."
    if isinstance(exc, OSError):
        where = f"{exc.filename}: " if getattr(exc, "filename", None) else ""
        return f"{where}{exc.strerror or exc}"
    log = append_crash_log(exc)
    return f"Internal error ({type(exc).__name__}: {exc}). Details were written to {log}."


def show_error(parent: QtWidgets.QWidget | None, title: str, message: str | BaseException) -> None:
    """A modal error box with a plain message."""
    text = plain_message(message) if isinstance(message, BaseException) else str(message)
    QtWidgets.QMessageBox.critical(parent, title, text)


def run_with_progress(
    parent: QtWidgets.QWidget | None, title: str, fn: Callable[..., Any], *args: Any, **kwargs: Any
) -> Any:
    """Run ``fn(progress=, cancel=)`` in a worker behind a modal progress dialog; re-raise its
    error.

    Returns the result; raises :class:`pipeline.errors.Cancelled` when the user cancels
    and :class:`pipeline.errors.CatenaryError` with the plain message when it fails.
    """
    from pipeline.errors import Cancelled

    from .workers import Worker

    dialog = QtWidgets.QProgressDialog(title, "Cancel", 0, 1000, parent)
    dialog.setWindowTitle("Catenary")
    dialog.setWindowModality(QtCore.Qt.WindowModality.WindowModal)
    dialog.setMinimumDuration(0)
    dialog.setAutoClose(False)
    dialog.setAutoReset(False)
    dialog.setMinimumWidth(420)
    worker = Worker(fn, *args, **kwargs)
    loop = QtCore.QEventLoop()
    worker.progressed.connect(
        lambda f, msg: (
            dialog.setValue(int(f * 1000)),
            dialog.setLabelText(f"{title}\n{msg}" if msg else title),
        )
    )
    worker.finished.connect(loop.quit)
    dialog.canceled.connect(worker.cancel)
    worker.start()
    dialog.show()
    if not worker.isFinished():
        loop.exec()
    worker.wait()
    dialog.close()
    dialog.deleteLater()
    if worker.error is not None:
        raise CatenaryError(worker.error)
    if worker.cancel_token.cancelled and worker.result is None:
        raise Cancelled()
    return worker.result
