"""The runs of the open project: a selector (name, date, pairs done, parameters) and their loading.

Opening a project shows its newest run at once: :class:`RunLoader` reads
the run's stored pair records and scores them in a worker thread
(:func:`annotations.run_catalog.load_run_results`), then hands them to the
document (:meth:`gui.qt.document.ProjectDocument.set_run`), so the pair list,
the Pipeline pane's stored stage pictures, the Review pane and Export
report show that run. Every :class:`RunSelector` lists the project's runs
side by side; picking one loads it.
"""

from __future__ import annotations

import weakref

from PySide6 import QtCore, QtWidgets

from annotations.run_catalog import RunInfo, latest_run, load_run_results, project_runs
from annotations.run_records import open_project_run
from pipeline.errors import CatenaryError, InputError

from .dialogs import show_error
from .document import ProjectDocument
from .workers import Worker, WorkerSlot


class PairStream(Worker):
    """:func:`load_run_results` in a thread; each pair arrives as :attr:`pairLoaded` when read and
    scored.

    Pixel figures use the fast ``"distance"`` matching: the app shows counts and rates, and
    Export report scores the run again exactly as ``catenary evaluate`` does."""

    pairLoaded = QtCore.Signal(
        str, object, object, object
    )  # pair id, PairRun or None, evaluation, error

    def __init__(self, project, name, truths, first, pair_ids=None):
        super().__init__(
            load_run_results,
            project,
            name,
            truths,
            first,
            pixel_method="distance",
            pair_ids=pair_ids,
        )
        self.kwargs["on_pair"] = self.pairLoaded.emit


class RunLoader(QtCore.QObject):
    """Loads a run of the document's project in a worker; one per document (:meth:`of`)."""

    busyChanged = QtCore.Signal(bool)
    runsChanged = QtCore.Signal()  # the project's list of runs may have changed
    message = QtCore.Signal(str)
    _loaders: weakref.WeakKeyDictionary[ProjectDocument, RunLoader] = weakref.WeakKeyDictionary()

    @classmethod
    def of(cls, document: ProjectDocument) -> RunLoader:
        loader = cls._loaders.get(document)
        if loader is None:
            loader = cls._loaders[document] = cls(document)
        return loader

    def __init__(self, document: ProjectDocument):
        super().__init__(document)
        self.document = document
        self.slot = WorkerSlot(self)
        self.slot.busyChanged.connect(self.busyChanged)
        self.pending: str | None = None
        self.record = None  # the RunRecord of the run loaded last (its pairs' times)
        self.last_error: str | None = None
        self._generation = 0  # a load started before the project changed is dropped
        document.projectOpened.connect(self._opened)

    @property
    def busy(self) -> bool:
        return self.slot.busy

    def runs(self) -> tuple[RunInfo, ...]:
        project = self._project()
        return project_runs(project) if project is not None else ()

    def _project(self):
        doc = self.document
        return doc.newest_project

    def _opened(self) -> None:
        self._generation += 1
        self.runsChanged.emit()
        project = self._project()
        latest = latest_run(project) if project is not None else None
        if latest is not None:
            try:
                self.load(latest.name)
            except CatenaryError as exc:
                self.message.emit(f"Run {latest.name} not shown: {exc}")

    def load(self, name: str, pair_ids=None) -> bool:
        """Show run ``name``: its parameters and failures at once, each pair's record and scores as
        a worker reads them (the current pair first); raises CatenaryError when run.json is
        unreadable.

        ``pair_ids``: add only these pairs of the run shown (the others stay as they are)."""
        doc = self.document
        project = self._project()
        if project is None:
            return False
        if self.slot.busy:
            self.slot.cancel()
            self.slot.wait()
        record = open_project_run(project, name)
        if record is None:
            raise InputError(f"project {project.name!r} has no run {name!r}")
        params = record.load_parameters()
        self._generation += 1
        self.record = record
        if pair_ids is None or name != doc.run_name:
            pair_ids = None
            doc.set_run(
                name,
                params,
                {},
                {},
                {p.id: p.error or "failed" for p in record.pairs if p.status == "failed"},
            )
        truths = {
            p: h.current for p, h in doc.histories.items()
        }  # this session's strokes, saved or not
        first = [doc.current_pair] if doc.current_pair else []
        worker = PairStream(project, name, truths, first, pair_ids)
        generation = self._generation
        worker.pairLoaded.connect(lambda *args: self._pair_loaded(generation, *args))
        worker.succeeded.connect(lambda loaded: self._loaded(loaded, generation))
        worker.failed.connect(self._failed)
        worker.cancelled.connect(lambda: setattr(self, "pending", None))
        worker.progressed.connect(lambda _f, text: self.message.emit(text))
        self.pending = name
        self.last_error = None
        self.slot.start(worker)
        return True

    def _pair_loaded(self, generation: int, pair_id: str, record, evaluation, error) -> None:
        if generation != self._generation or self.document.project is None:
            return  # another run or project is shown now
        if record is None:
            self.document.set_run_error(pair_id, error)
        else:
            self.document.set_record(pair_id, record, evaluation)

    def _loaded(self, loaded, generation: int) -> None:
        if generation != self._generation or self.document.project is None:
            return  # the project was closed or another one opened meanwhile
        self.pending = None
        self.runsChanged.emit()
        failed = f", {len(loaded.errors)} failed" if loaded.errors else ""
        self.message.emit(
            f"Showing run {loaded.name}: {len(loaded.records)} pair(s) detected, "
            f"{len(loaded.evaluations)} scored{failed}"
        )

    def _failed(self, message: str) -> None:
        self.pending = None
        self.last_error = message
        show_error(None, "Cannot show the run", message)

    def refresh(self) -> None:
        """A run was made or extended: list the runs again."""
        self.runsChanged.emit()

    def wait(self, ms: int = 60000) -> bool:
        return self.slot.wait(ms)


class RunSelector(QtWidgets.QWidget):
    """``Run: [name · date · 12/12 pairs · parameters ▾]``: which run every pane shows."""

    def __init__(self, document: ProjectDocument, parent: QtWidgets.QWidget | None = None):
        super().__init__(parent)
        self.document = document
        self.loader = RunLoader.of(document)
        self.combo = QtWidgets.QComboBox()
        self.combo.setSizeAdjustPolicy(
            QtWidgets.QComboBox.SizeAdjustPolicy.AdjustToMinimumContentsLengthWithIcon
        )
        self.combo.setMinimumContentsLength(18)
        self.combo.setToolTip(
            "The run shown (results in runs/NAME): name, date, pairs done, parameters "
            "that differ from TABLE 7. Pick another to show its results."
        )
        self.combo.activated.connect(self._picked)
        layout = QtWidgets.QHBoxLayout(self)
        layout.setContentsMargins(0, 0, 0, 0)
        layout.addWidget(QtWidgets.QLabel("Run"))
        layout.addWidget(self.combo, 1)
        self.loader.runsChanged.connect(self.rebuild)
        self.loader.busyChanged.connect(lambda busy: self.combo.setEnabled(not busy))
        document.runChanged.connect(lambda _name: self.rebuild())
        document.projectOpened.connect(self.rebuild)
        self.rebuild()

    def rebuild(self) -> None:
        doc = self.document
        self.combo.blockSignals(True)
        self.combo.clear()
        runs = self.loader.runs() if doc.project is not None else ()
        n = len(doc.pair_ids)
        for info in runs:
            self.combo.addItem(info.label(n), info.name)
            self.combo.setItemData(
                self.combo.count() - 1, _tooltip(info, n), QtCore.Qt.ItemDataRole.ToolTipRole
            )
        names = [info.name for info in runs]
        if doc.run_name not in names:
            self.combo.addItem(f"{doc.run_name} · not run yet", doc.run_name)
            names.append(doc.run_name)
        self.combo.setCurrentIndex(names.index(doc.run_name))
        self.combo.blockSignals(False)

    def _picked(self, index: int) -> None:
        name = self.combo.itemData(index)
        if name and name != self.document.run_name:
            try:
                self.loader.load(name)
            except CatenaryError as exc:
                show_error(self, "Cannot show the run", exc)


def _tooltip(info: RunInfo, pairs: int) -> str:
    if info.error:
        return info.error
    return (
        f"run {info.name} in {info.folder}\nmade {info.created or '(no date)'}\n"
        f"{info.done} of {pairs} pairs done, {info.failed} failed\nparameters: {info.summary}"
    )
