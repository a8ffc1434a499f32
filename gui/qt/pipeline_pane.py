"""The Pipeline pane: parameters, runs in a worker thread, and each stage's overlay with its time.

Left: the parameters editor (TABLE 7, generated from the metadata). Centre:
the pair with the selected stage's overlay, its legend, colour bar and the
hover text (why a candidate was removed, the measured value and the limit).
Right: the stage selector with each stage's time. Runs go through
:func:`pipeline.run.run_pipeline` in a :class:`gui.qt.workers.Worker`; the UI
stays live, progress is shown and Cancel stops at the next report.
"""

from __future__ import annotations

import html

from PySide6 import QtCore, QtWidgets

from annotations.depth_scoring import write_pair_lines
from annotations.executor import closing_executor, default_workers, run_project_parallel
from annotations.metrics import evaluate_pair
from annotations.run_catalog import check_new_run, run_for
from annotations.run_records import open_project_run, pair_run_from_result
from pipeline.errors import CatenaryError, InputError

from .cluster_settings import open_spec
from .dialogs import plain_message, show_error
from .document import ProjectDocument
from .image_view import ColourBar, StereoImageView
from .parameters_editor import ParametersEditor
from .run_selector import RunLoader, RunSelector
from .stage_views import Shown, stage_views
from .verification_panel import ThresholdSlider, apply_threshold, with_verification
from .workers import Worker, WorkerSlot


def run_and_score(
    project, name, pair_ids, params, truths, on_pair, progress=None, cancel=None, executor_spec=""
):
    """Run ``name`` of the project on ``pair_ids`` (worker thread), as ``catenary detect --run
    NAME``.

    :func:`annotations.runs.run_project` (pairs in worker processes, one per core:
    annotations.executor) saves each pair's record under
    ``runs/NAME`` (so ``catenary evaluate`` scores the same run) and keeps the
    run's other pairs: the caller picks ``name`` with
    :func:`annotations.run_catalog.run_for`, so ``params`` are the run's own.
    ``on_pair(pair_id, result, record, evaluation)`` hands each result to the UI
    with its PairRun and chapter-4 evaluation against ``truths[pair_id]`` when the pair has truth.
    ``executor_spec``: a Dask cluster to run on (gui.qt.cluster_settings; empty: local processes).
    """
    existing = open_project_run(project, name)
    if existing is not None and existing.load_parameters() != params:
        raise InputError(f"run {name!r} was made with other parameters; its results are kept")

    def done(pair_id, result, folder):
        result.depth.dense.ensure()  # the disparity view reads it all: not on the UI thread
        truth = truths.get(pair_id)
        record = pair_run_from_result(pair_id, result)
        evaluation = evaluate_pair(record, truth) if truth is not None else None
        on_pair(pair_id, result, record, evaluation)

    with closing_executor(open_spec(executor_spec)) as executor:
        return run_project_parallel(
            project,
            name,
            params,
            pair_ids,
            workers=default_workers(len(pair_ids)),
            rerun=True,
            progress=progress,
            cancel=cancel,
            on_pair=done,
            worker_outputs=write_pair_lines,
            executor=executor,
        )


class RunWorker(Worker):
    """:func:`run_and_score` in a thread; each pair's outcome arrives as :attr:`pairDone` when it is
    known."""

    pairDone = QtCore.Signal(
        str, object, object, object
    )  # id, PipelineResult, PairRun, PairEvaluation|None

    def __init__(self, project, name, pair_ids, params, truths, executor_spec=""):
        super().__init__(
            run_and_score, project, name, pair_ids, params, truths, executor_spec=executor_spec
        )
        self.kwargs["on_pair"] = self.pairDone.emit


class PipelinePane(QtWidgets.QWidget):
    """Run the detector and look at what every stage kept and removed."""

    message = QtCore.Signal(str)

    def __init__(self, document: ProjectDocument, parent: QtWidgets.QWidget | None = None):
        super().__init__(parent)
        self.document = document
        self.threshold_slider = ThresholdSlider()
        self.views = with_verification(stage_views(), self.threshold_slider)
        self.slot = WorkerSlot(self)
        self.executor_spec = ""  # where runs go (gui.qt.cluster_settings; empty: local processes)
        self.slot.busyChanged.connect(self._busy)
        self.pair_id: str | None = None
        self._stale = False  # the pair or its result changed while the pane was hidden
        self._reload: list[str] = []  # pairs the run had before that the app does not show yet
        self.shown: Shown | None = None
        self._wanted: list[str] = []

        self.editor = ParametersEditor(parameters=document.parameters)
        self.editor.setMinimumWidth(250)
        self.editor.parametersChanged.connect(document.set_parameters)

        self.run_button = QtWidgets.QPushButton(
            "Run on this pair", toolTip="Run every stage on the current pair (F5)"
        )
        self.run_all_button = QtWidgets.QPushButton(
            "Run on all pairs", toolTip="Run every stage on every pair and score them (Shift+F5)"
        )
        self.cancel_button = QtWidgets.QPushButton("Cancel", toolTip="Stop the run (Ctrl+.)")
        self.cancel_button.setEnabled(False)
        self.run_button.clicked.connect(self.run_current)
        self.run_all_button.clicked.connect(self.run_all)
        self.cancel_button.clicked.connect(self.cancel)
        self.progress = QtWidgets.QProgressBar()
        self.progress.setRange(0, 1000)
        self.progress.setTextVisible(False)
        self.progress.setMaximumWidth(220)
        self.progress.setVisible(False)
        self.progress_label = QtWidgets.QLabel("Not run yet: press Run.")
        self.progress_label.setSizePolicy(
            QtWidgets.QSizePolicy.Policy.Ignored, QtWidgets.QSizePolicy.Policy.Preferred
        )
        self.run_selector = RunSelector(document)
        top = QtWidgets.QHBoxLayout()
        for w in (self.run_button, self.run_all_button, self.cancel_button, self.progress):
            top.addWidget(w)
        top.addWidget(self.progress_label, 1)
        runs = QtWidgets.QHBoxLayout()
        runs.addWidget(self.run_selector, 1)

        self.view = StereoImageView()
        self.view.hovered.connect(self._hovered)
        self.legend = QtWidgets.QLabel()
        self.legend.setWordWrap(True)
        self.legend.setTextFormat(QtCore.Qt.TextFormat.RichText)
        self.colour_bar = ColourBar()
        self.colour_bar.setVisible(False)
        self.hover_label = QtWidgets.QLabel()
        self.hover_label.setWordWrap(True)
        self.hover_label.setTextFormat(QtCore.Qt.TextFormat.RichText)
        self.hover_label.setMinimumHeight(48)
        self.hover_label.setAlignment(
            QtCore.Qt.AlignmentFlag.AlignTop | QtCore.Qt.AlignmentFlag.AlignLeft
        )

        centre = QtWidgets.QWidget()
        centre_layout = QtWidgets.QVBoxLayout(centre)
        centre_layout.setContentsMargins(0, 0, 0, 0)
        centre_layout.addLayout(top)
        centre_layout.addLayout(runs)
        centre_layout.addWidget(self.view, 1)
        centre_layout.addWidget(self.legend)
        centre_layout.addWidget(self.colour_bar)
        centre_layout.addWidget(self.threshold_slider)
        self.threshold_slider.thresholdChanged.connect(lambda _: self.show_stage())
        self.threshold_slider.applyRequested.connect(
            lambda value: apply_threshold(self.document, self.current_view(), value)
        )
        centre_layout.addWidget(self.hover_label)

        self.stage_list = QtWidgets.QTreeWidget()
        self.stage_list.setHeaderLabels(["Stage view", "Time"])
        self.stage_list.setRootIsDecorated(False)
        self.stage_list.header().setStretchLastSection(False)
        self.stage_list.header().setSectionResizeMode(0, QtWidgets.QHeaderView.ResizeMode.Stretch)
        self.stage_list.header().setSectionResizeMode(
            1, QtWidgets.QHeaderView.ResizeMode.ResizeToContents
        )
        self.stage_list.setWordWrap(True)
        for k, view in enumerate(self.views):
            item = QtWidgets.QTreeWidgetItem([f"{k + 1}. {view.short}", ""])
            item.setToolTip(0, view.title)
            self.stage_list.addTopLevelItem(item)
        self.stage_list.currentItemChanged.connect(lambda *_: self.show_stage())
        self.total_label = QtWidgets.QLabel()
        right = QtWidgets.QWidget()
        right_layout = QtWidgets.QVBoxLayout(right)
        right_layout.setContentsMargins(0, 0, 0, 0)
        right_layout.addWidget(
            QtWidgets.QLabel("<b>Stages</b> (click to show; times of the last run)")
        )
        right_layout.addWidget(self.stage_list, 1)
        right_layout.addWidget(self.total_label)
        right.setMinimumWidth(190)

        splitter = QtWidgets.QSplitter()
        splitter.addWidget(self.editor)
        splitter.addWidget(centre)
        splitter.addWidget(right)
        splitter.setStretchFactor(1, 1)
        splitter.setSizes([290, 1000, 240])  # the image gets the room on a 1280 px screen
        layout = QtWidgets.QVBoxLayout(self)
        layout.setContentsMargins(0, 0, 0, 0)
        layout.addWidget(splitter)

        document.currentPairChanged.connect(self.show_pair)
        document.resultChanged.connect(self._result_changed)
        document.projectOpened.connect(self._project_opened)
        document.runChanged.connect(self._run_changed)
        self.stage_list.setCurrentItem(self.stage_list.topLevelItem(len(self.views) - 1))
        self._busy(False)

    # ------------------------------------------------------------------ runs
    def _project_opened(self) -> None:
        self._busy(self.slot.busy)
        self.pair_id = None
        self.progress.setValue(0)
        self.progress_label.setText("Not run yet: press Run.")

    def _run_changed(self, name: str) -> None:
        """Another run is shown: edit its parameters (so Run adds to it) and draw its result."""
        params = self.document.run_parameters
        if params is not None and not self.slot.busy and params != self.document.parameters:
            self.editor.set_parameters(params)
        self._stale = True
        if not self.slot.busy:
            self.progress_label.setText(f"Showing run {name} (results in runs/{name}).")
        if self.isVisible():
            self.show_stage()

    def _start(self, pair_ids: list[str]) -> bool:
        doc = self.document
        if self.slot.busy:
            self.message.emit("A run is already going; cancel it first")
            return False
        if doc.project is None or not pair_ids:
            return False
        try:
            doc.calibration()
            truths = {p: doc.truth(p) for p in pair_ids if doc.has_truth(p)}
        except CatenaryError as exc:
            show_error(self, "Cannot run the pipeline", exc)
            return False
        if doc.save_all():
            show_error(
                self,
                "Cannot run the pipeline",
                "Save the annotations first (File > Save annotations).",
            )
            return False
        params = doc.parameters
        project = doc.newest_project
        name = self._run_name(project, params)
        if name is None:
            return False
        if name != doc.run_name:  # another run: the one shown keeps its results on disk
            doc.set_run(name, params, {}, {}, {})
        doc.run_parameters = params
        record = open_project_run(project, name)
        self._reload = (
            sorted(set(record.done()) - set(pair_ids) - set(doc.records)) if record else []
        )
        worker = RunWorker(project, name, list(pair_ids), params, truths, self.executor_spec)
        worker.pairDone.connect(self._pair_done)
        worker.progressed.connect(self._progress)
        worker.failed.connect(self._failed)
        worker.cancelled.connect(lambda: self._finished("Run cancelled.", None))
        worker.succeeded.connect(lambda record: self._finished("Done.", record))
        worker.finished.connect(self.document.merge_disk_changes)
        self._wanted = list(pair_ids)
        self.progress.setValue(0)
        self.progress_label.setText("Starting…")
        self.slot.start(worker)
        return True

    def _run_name(self, project, params) -> str | None:
        """The run these parameters go to: the one shown while its parameters are these, else a new
        named run (asked, with a suggested name) so no run loses its results (None: the user
        cancelled)."""
        choice = run_for(project, self.document.run_name, params)
        if not choice.new:
            if choice.reason:
                self.message.emit(f"Results go to run {choice.name}: {choice.reason}")
            return choice.name
        while True:
            name, ok = QtWidgets.QInputDialog.getText(
                self,
                "A new run",
                f"{choice.reason[0].upper()}{choice.reason[1:]}.\nIts results are kept; "
                "these parameters make a new run (runs/NAME). Name of the new run:",
                QtWidgets.QLineEdit.EchoMode.Normal,
                choice.name,
            )
            if not ok:
                return None
            try:
                check_new_run(project, name.strip(), params)
            except CatenaryError as exc:
                show_error(self, "Pick another run name", exc)
                continue
            return name.strip()

    def run_current(self) -> bool:
        return self._start([self.document.current_pair] if self.document.current_pair else [])

    def run_all(self) -> bool:
        return self._start(list(self.document.pair_ids))

    def cancel(self) -> None:
        if self.slot.busy:
            self.slot.cancel()
            self.progress_label.setText("Cancelling…")

    def shutdown(self) -> None:
        self.slot.cancel()
        self.slot.wait()

    def _busy(self, busy: bool) -> None:
        self.progress.setVisible(busy)
        idle = not busy and self.document.project is not None
        self.run_button.setEnabled(idle)
        self.run_all_button.setEnabled(idle)
        self.cancel_button.setEnabled(busy)
        self.editor.setEnabled(not busy)

    def _progress(self, fraction: float, message: str) -> None:
        self.progress.setValue(int(fraction * 1000))
        n = len(self._wanted)
        if n and not message.startswith(tuple(self._wanted)):
            k = min(int(fraction * n), n - 1)
            message = (
                f"{self._wanted[k]} ({k + 1}/{n}): {message}"
                if n > 1
                else f"{self._wanted[0]}: {message}"
            )
        self.progress_label.setText(message)

    def _finished(self, text: str, record) -> None:
        failures = {}
        if record is not None:
            failures = {
                p.id: p.error for p in record.pairs if p.status == "failed" and p.id in self._wanted
            }
            for pair_id, error in failures.items():
                self.document.set_run_error(pair_id, error or "failed")
            done = len([p for p in self._wanted if p in self.document.results])
            text = f"Done: {done} pair(s) detected, results in runs/{record.name}."
        if failures:
            text += f" {len(failures)} pair(s) failed."
            show_error(
                self, "Some pairs failed", "\n".join(f"{p}: {m}" for p, m in failures.items())
            )
        self.progress_label.setText(text)
        self.message.emit(text)
        loader = RunLoader.of(self.document)
        loader.refresh()
        if record is not None and self._reload:
            loader.load(
                record.name, self._reload
            )  # the run had other pairs done before: show them too

    def _failed(self, message: str) -> None:
        """The run stopped on an unexpected error: the pair it was on says so (not "press Run")."""
        stopped = next((p for p in self._wanted if p not in self.document.results), None)
        if stopped is not None:
            self.document.set_run_error(stopped, f"the run stopped here: {message}")
        text = "The run stopped with an error."
        self.progress_label.setText(text)
        self.message.emit(text)
        RunLoader.of(self.document).refresh()
        show_error(self, "The run failed", message)

    def _pair_done(self, pair_id: str, result, record, evaluation) -> None:
        self.document.set_result(pair_id, result, record)
        if evaluation is not None:
            self.document.set_scores(pair_id, evaluation)

    # ------------------------------------------------------------------ showing
    def show_pair(self, pair_id: str) -> None:
        self.pair_id = pair_id
        self._stale = True
        try:
            self.document.images(pair_id)  # cached by the document's pair change
        except CatenaryError as exc:  # the document's pairUnreadable signal gives the one dialog
            self.view.set_placeholder(f"Pair {pair_id} cannot be shown: {plain_message(exc)}")
            return
        if self.isVisible():
            self.show_stage()

    def _result_changed(self, pair_id: str) -> None:
        if pair_id == self.pair_id:
            self._stale = True
            if self.isVisible():
                self.show_stage()

    def showEvent(self, event) -> None:
        super().showEvent(event)
        if self._stale and self.pair_id is not None:
            self.show_stage()

    def current_view(self):
        item = self.stage_list.currentItem()
        return (
            self.views[self.stage_list.indexOfTopLevelItem(item)]
            if item is not None
            else self.views[-1]
        )

    def show_stage(self) -> None:
        """Draw the selected stage's overlay of the current pair: from this session's result, else
        the run's stored record; the hover text of the stage shown before is cleared."""
        if self.pair_id is None:
            return
        self._stale = False
        self.hover_label.setText("")
        self.view.graphics.setToolTip("")
        doc = self.document
        result = doc.results.get(self.pair_id)
        record = doc.records.get(self.pair_id)
        self._update_times(result, record)
        left, right = self.view.panel("left"), self.view.panel("right")
        try:
            images = doc.images(self.pair_id)
        except CatenaryError as exc:  # the document's pairUnreadable signal gives the one dialog
            self.shown = None
            self.legend.setText("")
            self.view.set_placeholder(f"Pair {self.pair_id} cannot be shown: {plain_message(exc)}")
            return
        same = all(
            shown is given for shown, given in zip(self.view.images[:2], images[:2], strict=False)
        )
        if self.view.showing_placeholder or not same:
            self.view.set_images(*images)  # not again for a new stage or threshold of the same pair
        for panel in (left, right):
            panel.clear_layers()
        view = self.current_view()
        self.threshold_slider.setVisible(False)
        self.colour_bar.set_scale(None)
        self.shown = None
        error = doc.run_errors.get(self.pair_id)
        if result is None and record is None:
            name = html.escape(doc.run_name)
            self.legend.setText(
                f"<span style='color:#e05050'>Run {name} failed on this pair: "
                f"{html.escape(error)}</span> Fix the cause and run it again (F5)."
                if error
                else f"Run {name} has no result for this pair yet: press "
                "<b>Run on this pair</b> (F5)."
            )
            return
        try:
            self.shown = (
                view.show(left, right, result)
                if result is not None
                else view.show_record(left, images[0], record)
            )
        except Exception as exc:  # a result this view cannot draw is reported, not raised
            self.shown = None
            self.legend.setText(
                f"<span style='color:#e05050'>Cannot draw {view.title}: "
                f"{html.escape(plain_message(exc))}</span>"
            )
            return
        if self.shown is None:
            self.legend.setText(
                f"<b>{view.title}.</b> Not kept in the stored records of run "
                f"{html.escape(doc.run_name)}: run this pair (F5) to see it, "
                "or pick a line stage."
            )
            return
        self.legend.setText(f"<b>{view.title}.</b> {self.shown.legend}")
        if self.shown.colour_bar is not None:
            self.colour_bar.set_scale(*self.shown.colour_bar)

    def _update_times(self, result, record=None) -> None:
        timings = dict(getattr(result, "timings", {}) or {}) if result is not None else {}
        if result is None and record is not None:  # the stored run's times (run.json)
            stored = RunLoader.of(self.document).record
            same = stored is not None and stored.name == self.document.run_name
            status = stored.status(self.pair_id) if same else None
            timings = dict(status.timings) if status is not None else {}
        previous = None
        for k, view in enumerate(self.views):
            t = timings.get(view.stage)
            same = view.stage == previous  # views of one stage share its time: show it once
            previous = view.stage
            item = self.stage_list.topLevelItem(k)
            item.setText(1, "" if t is None else ("same" if same else f"{t:.2f} s"))
            item.setToolTip(1, f"{view.stage}: {t:.3f} s" if t is not None else "")
        total = timings.get("total")
        self.total_label.setText(f"Total {total:.2f} s for this pair." if total is not None else "")

    def _hovered(self, view: str, x: float, y: float) -> None:
        if not view:
            self.view.info.setText("")
            return
        self.view.info.setText(f"{view} ({x:.0f}, {y:.0f})")
        text = self.shown.hover(view, x, y) if self.shown is not None else ""
        self.hover_label.setText(text)
        if text:
            self.view.graphics.setToolTip(text)
        else:
            self.view.graphics.setToolTip("")

    def activated(self) -> None:
        if self.pair_id is None and self.document.current_pair:
            self.show_pair(self.document.current_pair)
