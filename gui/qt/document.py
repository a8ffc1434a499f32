"""The app's model: one open project, evented with Qt signals, over the pure annotations objects.

Panes never talk to each other; they read :class:`ProjectDocument` and
listen to its signals (napari-style model/view split). The truth of a pair
is an immutable :class:`annotations.truth.Truth`; each edit pushes a new one
on that pair's :class:`TruthHistory` (unlimited undo/redo, kept when
switching pairs) and asks the :class:`TruthSaver` to write it atomically
through the document's :class:`annotations.project.ProjectStore` (``set_truth``) in a background
thread (30 ms after the stroke, once its overlay is painted), so a crash
loses at most the stroke in progress. Pipeline results
(:class:`pipeline.run.PipelineResult`) and their scores are kept per pair.
"""

from __future__ import annotations

import itertools
import threading
from collections import OrderedDict
from collections.abc import Callable
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np
from PySide6 import QtCore

from annotations.project import Project, ProjectStore
from annotations.run_records import DEFAULT_RUN, pair_run_from_result
from annotations.truth import Truth
from pipeline.errors import CatenaryError, InputError
from pipeline.parameters import Parameters

from .dialogs import plain_message


class TruthHistory:
    """Every state of one pair's truth, oldest first; ``index`` is the current one.

    ``labels[k]`` says what change made ``states[k]`` (for "Undid brush stroke on line 2").
    """

    def __init__(self, truth: Truth):
        self.states: list[Truth] = [truth]
        self.labels: list[str] = ["opening the pair"]
        self.index = 0
        self.saved: Truth = truth  # the state on disk

    @property
    def current(self) -> Truth:
        return self.states[self.index]

    @property
    def can_undo(self) -> bool:
        return self.index > 0

    @property
    def can_redo(self) -> bool:
        return self.index < len(self.states) - 1

    @property
    def dirty(self) -> bool:
        return self.saved is not self.current and self.saved != self.current

    def push(self, truth: Truth, label: str = "change") -> None:
        del self.states[self.index + 1 :]
        del self.labels[self.index + 1 :]
        self.states.append(truth)
        self.labels.append(label)
        self.index += 1

    def undo(self) -> str | None:
        """Step back; the label of the change undone, or None when there is none."""
        if not self.can_undo:
            return None
        self.index -= 1
        return self.labels[self.index + 1]

    def redo(self) -> str | None:
        """Step forward; the label of the change redone, or None when there is none."""
        if not self.can_redo:
            return None
        self.index += 1
        return self.labels[self.index]


@dataclass(frozen=True)
class TruthSave:
    """Save ``truth`` as the pair's truth file; a newer one for the pair replaces it queued."""

    pair_id: str
    truth: Truth

    @property
    def key(self) -> str:
        return self.pair_id


@dataclass(frozen=True)
class ProjectChange:
    """Call ``change(store)`` (it changes the project through the store) in its queue turn."""

    change: Callable[[ProjectStore], object]
    number: int

    @property
    def key(self) -> tuple[str, int]:
        return ("project change", self.number)


class TruthSaver(QtCore.QThread):
    """Writes truth files one at a time, newest state per pair only, off the UI thread.

    It is the app's one writer of the project file, through the document's store;
    :meth:`update_project` queues other changes to it (such as the run entries a pipeline
    run added) behind the saves.
    """

    saved = QtCore.Signal(str, object)  # pair id, the Truth now on disk
    failed = QtCore.Signal(str, object, str)  # pair id, the Truth not saved, plain message

    def __init__(self, store: ProjectStore):
        super().__init__()
        self.store = store
        self._pending: OrderedDict[str | tuple[str, int], TruthSave | ProjectChange] = OrderedDict()
        self._changes = itertools.count()
        self._busy = False
        self._stop = False
        self._cond = threading.Condition()
        self.errors: dict[str, str] = {}

    def request(self, pair_id: str, truth: Truth) -> None:
        self._queue(TruthSave(pair_id, truth))

    def update_project(self, change: Callable[[ProjectStore], object]) -> None:
        """Queue ``change(store)`` (it changes the project through the store) after the pending
        saves."""
        self._queue(ProjectChange(change, next(self._changes)))

    def _queue(self, task: TruthSave | ProjectChange) -> None:
        with self._cond:
            self._pending[task.key] = task
            self._pending.move_to_end(task.key)
            self._cond.notify_all()

    def flush(self, timeout: float = 60.0) -> bool:
        """Wait until every requested save is done (or failed); False on timeout."""
        with self._cond:
            return self._cond.wait_for(lambda: not self._pending and not self._busy, timeout)

    def stop(self) -> None:
        self.flush()
        with self._cond:
            self._stop = True
            self._cond.notify_all()
        self.wait()

    def run(self) -> None:
        while True:
            with self._cond:
                self._cond.wait_for(lambda: self._pending or self._stop)
                if self._stop and not self._pending:
                    return
                _, task = self._pending.popitem(last=False)
                self._busy = True
            if isinstance(task, ProjectChange):
                message = None
                try:
                    task.change(self.store)
                except BaseException as exc:  # reported like a failed save
                    message = plain_message(exc)
                with self._cond:
                    self._busy = False
                    self._cond.notify_all()
                if message is not None:
                    self.failed.emit("", None, message)
                continue
            pair_id, truth = task.pair_id, task.truth
            try:
                self.store.set_truth(pair_id, truth)
            except BaseException as exc:  # reported to the UI as a dialog
                message = plain_message(exc)
                with self._cond:
                    self.errors[pair_id] = message
                    self._busy = False
                    self._cond.notify_all()
                self.failed.emit(pair_id, truth, message)
                continue
            with self._cond:
                self.errors.pop(pair_id, None)
                self._busy = False
                self._cond.notify_all()
            self.saved.emit(pair_id, truth)


class ProjectDocument(QtCore.QObject):
    """The open project, its pairs' truth histories, pipeline results and scores."""

    projectOpened = QtCore.Signal()
    pairsAdded = QtCore.Signal(object)  # ids of pairs added to the open project (Sync export)
    currentPairChanged = QtCore.Signal(str)
    truthChanged = QtCore.Signal(
        str, object
    )  # pair id, changed region (x0, y0, x1, y1) or None = all
    saveStateChanged = QtCore.Signal(str)  # pair id: saved / unsaved changed
    saveFailed = QtCore.Signal(str, str)  # pair id, plain message
    resultChanged = QtCore.Signal(str)  # pair id: a pipeline result arrived or was cleared
    scoresChanged = QtCore.Signal(str)  # pair id: its evaluation arrived or went stale
    parametersChanged = QtCore.Signal(object)
    statusChanged = QtCore.Signal(str)  # pair id: annotated / detected / errors changed
    runChanged = QtCore.Signal(str)  # the run shown changed (its name); gui.qt.run_selector
    pairUnreadable = QtCore.Signal(
        str, str
    )  # pair id, plain message: its images or truth cannot be read

    IMAGE_CACHE = 6
    AUTOSAVE_DELAY_MS = 30
    """Autosave a stroke this long after it ends, so the saver thread starts after the overlay is
    painted."""

    def __init__(self, parent: QtCore.QObject | None = None):
        super().__init__(parent)
        self.store: ProjectStore | None = None  # the open project's one writer: its newest value
        self.project: Project | None = None  # the value the panes show (set on the UI thread)
        self.current_pair: str | None = None
        self.parameters = Parameters()
        self.run_parameters: Parameters | None = None  # what the results were made with
        self.histories: dict[str, TruthHistory] = {}
        self.results: dict[str, Any] = {}
        self.run_name = DEFAULT_RUN  # the run the results, records and scores belong to
        self.records: dict[str, Any] = {}  # its PairRun per pair (stored, or made this session)
        self.run_errors: dict[str, str] = {}
        self.scores: dict[str, Any] = {}
        self.read_errors: dict[str, str] = {}  # pair id -> why its images or truth cannot be read
        self._images: OrderedDict[str, tuple[np.ndarray, np.ndarray]] = OrderedDict()
        self._calibration = None
        self.saver: TruthSaver | None = None
        self._to_save: set[str] = set()
        self._autosave = QtCore.QTimer(self)
        self._autosave.setSingleShot(True)
        self._autosave.setInterval(self.AUTOSAVE_DELAY_MS)
        self._autosave.timeout.connect(self._request_saves)
        self._disk_watch = QtCore.QFileSystemWatcher(
            self
        )  # another process saving the project file
        self._disk_watch.directoryChanged.connect(self.merge_disk_changes)

    # ------------------------------------------------------------------ project
    def open(self, folder: str | Path) -> Project:
        """Open a project folder (errors name the file and field); the previous one is saved
        first."""
        store = ProjectStore.open(folder)
        self.close()
        self.store = store
        self.project = project = store.project
        self.saver = TruthSaver(store)
        self.saver.saved.connect(self._saved)
        self.saver.failed.connect(self._save_failed)
        self.saver.start()
        self._disk_watch.addPath(str(project.folder))
        self.projectOpened.emit()
        if project.pair_ids:
            self.set_current_pair(project.pair_ids[0])
        return project

    def close(self) -> None:
        """Finish pending saves and forget the project (call :meth:`save_all` first to check
        errors)."""
        self._autosave.stop()
        self._request_saves()
        if self._disk_watch.directories():
            self._disk_watch.removePaths(self._disk_watch.directories())
        if self.saver is not None:
            self.saver.stop()
            self.saver = None
        self.store = None
        self.project = None
        self.current_pair = None
        self.histories.clear()
        self.run_parameters = None
        self.results.clear()
        self.records.clear()
        self.run_name = DEFAULT_RUN
        self.run_errors.clear()
        self.scores.clear()
        self.read_errors.clear()
        self._images.clear()
        self._calibration = None

    def pairs_added(self, added) -> None:
        """The store's project gained pairs (the Sync pane exported them, another process added
        them): show them, keep everything else."""
        if self.store is None:
            return
        self.project = self.store.project
        self.pairsAdded.emit(tuple(added))
        if self.current_pair is None and self.project.pair_ids:
            self.set_current_pair(self.project.pair_ids[0])

    def merge_disk_changes(self, _folder: str = "") -> None:
        """The project file changed on disk (a watcher, or a run that wrote it): take it into the
        store's project (:meth:`ProjectStore.refresh`, in the saver's turn)."""
        if self.store is None or self.saver is None or not self.store.changed():
            return
        self.saver.update_project(ProjectStore.refresh)
        self.saver.flush()
        self.pairs_added([p for p in self.store.project.pair_ids if p not in self.pair_ids])

    @property
    def newest_project(self) -> Project | None:
        """The store's project: as on disk, with what other writers added that the panes'
        :attr:`project` may not show yet (runs, pairs). None when no project is open."""
        return self.store.project if self.store is not None else None

    @property
    def folder(self) -> Path | None:
        return self.project.folder if self.project else None

    @property
    def pair_ids(self) -> tuple[str, ...]:
        return self.project.pair_ids if self.project else ()

    def calibration(self):
        """The project's calibration (read once); raises InputError when it has none."""
        if self._calibration is None:
            if self.project is None:
                raise InputError("no project is open")
            self._calibration = self.project.calibration()
        return self._calibration

    # ------------------------------------------------------------------ pairs
    def set_current_pair(self, pair_id: str) -> None:
        """Make ``pair_id`` current; when its images or truth cannot be read the panes show a
        placeholder (see :attr:`read_errors`) and :attr:`pairUnreadable` carries the one message."""
        if self.project is None or pair_id == self.current_pair:
            return
        self.project.pair(pair_id)
        self.current_pair = pair_id
        try:
            self.images(pair_id)
            self.history(pair_id)
        except CatenaryError:
            pass  # recorded in read_errors by images() / history()
        self.currentPairChanged.emit(pair_id)
        if pair_id in self.read_errors:
            self.pairUnreadable.emit(pair_id, self.read_errors[pair_id])

    def step_pair(self, step: int) -> None:
        ids = self.pair_ids
        if not ids:
            return
        index = ids.index(self.current_pair) if self.current_pair in ids else 0
        self.set_current_pair(ids[(index + step) % len(ids)])

    def images(self, pair_id: str) -> tuple[np.ndarray, np.ndarray]:
        """The pair's (left, right) RGB images, cached for the last few pairs."""
        if pair_id in self._images:
            self._images.move_to_end(pair_id)
            return self._images[pair_id]
        if self.project is None:
            raise InputError("no project is open")
        try:
            images = self.project.load_pair(pair_id)
        except CatenaryError as exc:
            self.read_errors[pair_id] = plain_message(exc)
            raise
        self.read_errors.pop(pair_id, None)
        self._images[pair_id] = images
        while len(self._images) > self.IMAGE_CACHE:
            self._images.popitem(last=False)
        return images

    # ------------------------------------------------------------------ truth
    def history(self, pair_id: str) -> TruthHistory:
        """The pair's truth history, loaded from its truth file (or empty) on first use."""
        history = self.histories.get(pair_id)
        if history is None:
            try:
                truth = self.project.load_truth(pair_id)
            except CatenaryError as exc:
                self.read_errors[pair_id] = plain_message(exc)
                raise
            if truth is None:
                left, _ = self.images(pair_id)
                truth = Truth(
                    pair_id, (left.shape[1], left.shape[0])
                )  # nothing to save until a stroke
            history = TruthHistory(truth)
            self.histories[pair_id] = history
        return history

    def truth(self, pair_id: str) -> Truth:
        return self.history(pair_id).current

    def edit(
        self,
        pair_id: str,
        truth: Truth,
        region: tuple[int, int, int, int] | None = None,
        label: str = "change",
    ) -> None:
        """Make ``truth`` the pair's new state (one undo step, called ``label``) and autosave it."""
        if pair_id in self.read_errors:
            raise InputError(
                f"pair {pair_id} cannot be read, so its truth is not changed: "
                f"{self.read_errors[pair_id]}"
            )
        self.history(pair_id).push(truth, label)
        self._changed(pair_id, region)

    def undo(self, pair_id: str) -> str | None:
        """Undo the pair's last change; returns its label, or None when there is nothing to undo."""
        label = self.history(pair_id).undo()
        if label is not None:
            self._changed(pair_id, None)
        return label

    def redo(self, pair_id: str) -> str | None:
        """Redo the change undone last; returns its label, or None when there is nothing to redo."""
        label = self.history(pair_id).redo()
        if label is not None:
            self._changed(pair_id, None)
        return label

    def _changed(self, pair_id: str, region) -> None:
        if self.scores.pop(pair_id, None) is not None:
            self.scoresChanged.emit(pair_id)
        self.truthChanged.emit(pair_id, region)
        self._to_save.add(pair_id)
        self._autosave.start()
        self.saveStateChanged.emit(pair_id)
        self.statusChanged.emit(pair_id)

    def _request_saves(self) -> None:
        if self.saver is not None:
            for pair_id in sorted(self._to_save):
                if pair_id in self.histories:
                    self.saver.request(pair_id, self.histories[pair_id].current)
        self._to_save.clear()

    def has_truth(self, pair_id: str) -> bool:
        """Whether the pair is annotated: it has a truth file, or strokes made in this session."""
        history = self.histories.get(pair_id)
        if history is not None and history.current.lines:
            return True
        if self.project is None:
            return False
        entry = self.project.pair(pair_id)  # one file looked at, not every pair's (callers loop)
        return entry.truth is not None and (self.project.folder / entry.truth).is_file()

    def dirty_pairs(self) -> list[str]:
        return [p for p, h in self.histories.items() if h.dirty]

    def save_all(self) -> dict[str, str]:
        """Save every unsaved pair now and wait; returns the failures (pair id -> message)."""
        if self.saver is None:
            return {}
        self._autosave.stop()
        self._to_save.clear()
        for pair_id in self.dirty_pairs():
            self.saver.request(pair_id, self.histories[pair_id].current)
        self.saver.flush()
        QtCore.QCoreApplication.processEvents()
        return {p: m for p, m in dict(self.saver.errors).items() if p in self.dirty_pairs()}

    def _saved(self, pair_id: str, truth: Truth) -> None:
        history = self.histories.get(pair_id)
        if self.store is None or history is None:
            return  # a save finished after the project was closed
        self.project = self.store.project
        history.saved = truth
        self.saveStateChanged.emit(pair_id)

    def _save_failed(self, pair_id: str, truth: Truth, message: str) -> None:
        if self.saver is None or (pair_id and pair_id not in self.histories):
            return
        if not pair_id:
            self.saveFailed.emit("", message)
            return
        if pair_id not in self.saver.errors:
            return  # a later save of this pair succeeded
        self.saveStateChanged.emit(pair_id)
        self.saveFailed.emit(pair_id, message)

    # ------------------------------------------------------------------ parameters and results
    def set_parameters(self, params: Parameters) -> None:
        if params != self.parameters:
            self.parameters = params
            self.parametersChanged.emit(params)

    def set_result(self, pair_id: str, result: Any, record: Any = None) -> None:
        """A pipeline result of the current run; ``record`` its PairRun (made from it when None)."""
        if record is None:
            record = pair_run_from_result(pair_id, result)
        self.results[pair_id] = result
        self.records[pair_id] = record
        self.run_errors.pop(pair_id, None)
        self.scores.pop(pair_id, None)
        self.resultChanged.emit(pair_id)
        self.scoresChanged.emit(pair_id)
        self.statusChanged.emit(pair_id)

    def set_run_error(self, pair_id: str, message: str) -> None:
        self.run_errors[pair_id] = message
        self.results.pop(pair_id, None)
        self.records.pop(pair_id, None)
        self.scores.pop(pair_id, None)
        self.resultChanged.emit(pair_id)
        self.scoresChanged.emit(pair_id)
        self.statusChanged.emit(pair_id)

    def set_run(
        self, name: str, parameters: Parameters | None, records: dict, scores: dict, errors: dict
    ) -> None:
        """Show run ``name``: its stored records, their scores and failures replace the results
        shown."""
        self.run_name = name
        self.run_parameters = parameters
        changed = {*self.results, *self.records, *self.run_errors, *self.scores, *records, *errors}
        self.results.clear()
        self.records, self.scores, self.run_errors = dict(records), dict(scores), dict(errors)
        self.runChanged.emit(name)
        for pair_id in [p for p in self.pair_ids if p in changed]:
            self.resultChanged.emit(pair_id)
            self.scoresChanged.emit(pair_id)
            self.statusChanged.emit(pair_id)

    def set_record(self, pair_id: str, record: Any, evaluation: Any = None) -> None:
        """A stored record of the run shown (and its evaluation, when the pair has truth)."""
        self.records[pair_id] = record
        self.run_errors.pop(pair_id, None)
        if evaluation is not None:
            self.scores[pair_id] = evaluation
        self.resultChanged.emit(pair_id)
        self.scoresChanged.emit(pair_id)
        self.statusChanged.emit(pair_id)

    def set_scores(self, pair_id: str, evaluation: Any) -> None:
        """The chapter-4 evaluation (:class:`annotations.metrics.PairEvaluation`) of the pair's
        result."""
        self.scores[pair_id] = evaluation
        self.scoresChanged.emit(pair_id)
        self.statusChanged.emit(pair_id)
