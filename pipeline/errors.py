"""Errors a user can act on: the CLI prints them on one line, the GUI in a dialog."""

from __future__ import annotations

from pathlib import Path


class CatenaryError(Exception):
    """Base of every error whose message is meant for the user (no traceback)."""


class InputError(CatenaryError):
    """Bad input: unreadable or missing file, wrong sizes, empty scene."""


class ParameterError(CatenaryError, ValueError):
    """A parameter value outside its allowed range; the message names the field and value."""


class FileFormatError(CatenaryError):
    """A file that exists but is not what it should be: says which file, where, and what is
    wrong."""

    def __init__(self, path: str | Path, problem: str, where: str | None = None):
        self.path = Path(path)
        self.problem = problem
        self.where = where
        location = f"{self.path}" + (f": {where}" if where else "")
        super().__init__(f"{location}: {problem}")

    def __reduce__(self):
        """Pickle by the constructor's arguments (a worker process raises it in its parent)."""
        return type(self), (self.path, self.problem, self.where)


class Cancelled(CatenaryError):
    """Long work stopped because the user asked for it."""

    def __init__(self, message: str = "cancelled"):
        super().__init__(message)
