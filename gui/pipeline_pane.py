"""The Pipeline pane: parameters, runs in a worker thread, and each stage's overlay with its time.

Left: the parameters editor (TABLE 7, generated from the metadata). Centre:
the pair with the selected stage's overlay, its legend, colour bar and the
hover text (why a candidate was removed, the measured value and the limit).
Right: the stage selector with each stage's time. Runs go through
:func:`pipeline.run.run_pipeline` in a :class:`gui.workers.Worker`; the UI
stays live, progress is shown and Cancel stops at the next report.
"""

from __future__ import annotations

import dataclasses
import html

from PySide6 import QtCore, QtWidgets

from annotations.metrics import evaluate_pair
from annotations.project import open_project
from annotations.runs import DEFAULT_RUN, pair_run_from_result, run_project
from pipeline.errors import CatenaryError

from .dialogs import plain_message, show_error
from .document import ProjectDocument
from .image_view import ColourBar, StereoImageView
from .parameters_editor import ParametersEditor
from .stage_views import Shown, stage_views
from .verification_panel import ThresholdSlider, apply_threshold, with_verification
from .workers import Worker, WorkerSlot


def run_and_score(project, pair_ids, params, truths, on_pair, progress=None, cancel=None):
    """The project's run :data:`DEFAULT_RUN` on ``pair_ids`` (worker thread), as ``catenary detect`` makes it.

    :func:`annotations.runs.run_project` saves each pair's record under
    ``runs/default`` (so ``catenary evaluate`` scores the same run);
    ``on_pair(pair_id, result, evaluation)`` hands each result to the UI with its
    chapter-4 evaluation against ``truths[pair_id]`` when the pair has truth.
    """

    def done(pair_id, result, folder):
        truth = truths.get(pair_id)
        evaluation = evaluate_pair(pair_run_from_result(pair_id, result), truth) if truth is not None else None
        on_pair(pair_id, result, evaluation)

    return run_project(project, DEFAULT_RUN, params, pair_ids, rerun=True, progress=progress, cancel=cancel,
                       on_pair=done)


class RunWorker(Worker):
    """:func:`run_and_score` in a thread; each pair's outcome arrives as :attr:`pairDone` when it is known."""

    pairDone = QtCore.Signal(str, object, object)  # pair id, PipelineResult, PairEvaluation or None

    def __init__(self, project, pair_ids, params, truths):
        super().__init__(run_and_score, project, pair_ids, params, truths)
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
        self.slot.busyChanged.connect(self._busy)
        self.pair_id: str | None = None
        self.shown: Shown | None = None
        self._wanted: list[str] = []

        self.editor = ParametersEditor(parameters=document.parameters)
        self.editor.setMinimumWidth(330)
        self.editor.parametersChanged.connect(document.set_parameters)

        self.run_button = QtWidgets.QPushButton("Run on this pair", toolTip="Run every stage on the current pair (F5)")
        self.run_all_button = QtWidgets.QPushButton("Run on all pairs",
                                                    toolTip="Run every stage on every pair and score them (Shift+F5)")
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
        self.progress_label.setSizePolicy(QtWidgets.QSizePolicy.Policy.Ignored, QtWidgets.QSizePolicy.Policy.Preferred)
        top = QtWidgets.QHBoxLayout()
        for w in (self.run_button, self.run_all_button, self.cancel_button, self.progress):
            top.addWidget(w)
        top.addWidget(self.progress_label, 1)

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
        self.hover_label.setAlignment(QtCore.Qt.AlignmentFlag.AlignTop | QtCore.Qt.AlignmentFlag.AlignLeft)

        centre = QtWidgets.QWidget()
        centre_layout = QtWidgets.QVBoxLayout(centre)
        centre_layout.setContentsMargins(0, 0, 0, 0)
        centre_layout.addLayout(top)
        centre_layout.addWidget(self.view, 1)
        centre_layout.addWidget(self.legend)
        centre_layout.addWidget(self.colour_bar)
        centre_layout.addWidget(self.threshold_slider)
        self.threshold_slider.thresholdChanged.connect(lambda _: self.show_stage())
        self.threshold_slider.applyRequested.connect(
            lambda value: apply_threshold(self.document, self.current_view(), value))
        centre_layout.addWidget(self.hover_label)

        self.stage_list = QtWidgets.QTreeWidget()
        self.stage_list.setHeaderLabels(["Stage view", "Time"])
        self.stage_list.setRootIsDecorated(False)
        self.stage_list.header().setStretchLastSection(False)
        self.stage_list.header().setSectionResizeMode(0, QtWidgets.QHeaderView.ResizeMode.Stretch)
        self.stage_list.header().setSectionResizeMode(1, QtWidgets.QHeaderView.ResizeMode.ResizeToContents)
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
        right_layout.addWidget(QtWidgets.QLabel("<b>Stages</b> (click to show; times of the last run)"))
        right_layout.addWidget(self.stage_list, 1)
        right_layout.addWidget(self.total_label)
        right.setMinimumWidth(300)

        splitter = QtWidgets.QSplitter()
        splitter.addWidget(self.editor)
        splitter.addWidget(centre)
        splitter.addWidget(right)
        splitter.setStretchFactor(1, 1)
        splitter.setSizes([340, 900, 300])
        layout = QtWidgets.QVBoxLayout(self)
        layout.setContentsMargins(0, 0, 0, 0)
        layout.addWidget(splitter)

        document.currentPairChanged.connect(self.show_pair)
        document.resultChanged.connect(self._result_changed)
        document.projectOpened.connect(self._project_opened)
        self.stage_list.setCurrentItem(self.stage_list.topLevelItem(len(self.views) - 1))
        self._busy(False)

    # ------------------------------------------------------------------ runs
    def _project_opened(self) -> None:
        self._busy(self.slot.busy)
        self.pair_id = None
        self.progress.setValue(0)
        self.progress_label.setText("Not run yet: press Run.")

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
            show_error(self, "Cannot run the pipeline", "Save the annotations first (File > Save annotations).")
            return False
        params = doc.parameters
        if doc.results and doc.run_parameters != params:
            doc.clear_results()  # results of other parameters belong to a run this one replaces
        doc.run_parameters = params
        worker = RunWorker(doc.saver.project, list(pair_ids), params, truths)
        worker.pairDone.connect(self._pair_done)
        worker.progressed.connect(self._progress)
        worker.failed.connect(lambda message: show_error(self, "The run failed", message))
        worker.cancelled.connect(lambda: self._finished("Run cancelled.", None))
        worker.succeeded.connect(lambda record: self._finished("Done.", record))
        worker.finished.connect(self._keep_run_entry)
        self._wanted = list(pair_ids)
        self.progress.setValue(0)
        self.progress_label.setText("Starting…")
        self.slot.start(worker)
        return True

    def _keep_run_entry(self) -> None:
        """The run wrote the project file from its own copy: keep its run entries, the saver's pairs."""
        folder = self.document.folder
        if self.document.saver is None or folder is None:
            return

        def merge(project):
            runs = open_project(folder).runs
            if runs == project.runs:
                return project
            project = dataclasses.replace(project, runs=runs)
            project.save()
            return project

        self.document.saver.update_project(merge)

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
            message = f"{self._wanted[k]} ({k + 1}/{n}): {message}" if n > 1 else f"{self._wanted[0]}: {message}"
        self.progress_label.setText(message)

    def _finished(self, text: str, record) -> None:
        failures = {}
        if record is not None:
            failures = {p.id: p.error for p in record.pairs if p.status == "failed" and p.id in self._wanted}
            for pair_id, error in failures.items():
                self.document.set_run_error(pair_id, error or "failed")
            done = len([p for p in self._wanted if p in self.document.results])
            text = f"Done: {done} pair(s) detected, results in runs/{record.name}."
        if failures:
            text += f" {len(failures)} pair(s) failed."
            show_error(self, "Some pairs failed", "\n".join(f"{p}: {m}" for p, m in failures.items()))
        self.progress_label.setText(text)
        self.message.emit(text)

    def _pair_done(self, pair_id: str, result, evaluation) -> None:
        self.document.set_result(pair_id, result)
        if evaluation is not None:
            self.document.set_scores(pair_id, evaluation)

    # ------------------------------------------------------------------ showing
    def show_pair(self, pair_id: str) -> None:
        self.pair_id = pair_id
        try:
            left, right = self.document.images(pair_id)
        except CatenaryError as exc:
            show_error(self, "Cannot read the pair", exc)
            return
        self.view.set_images(left, right)
        self.show_stage()

    def _result_changed(self, pair_id: str) -> None:
        if pair_id == self.pair_id:
            self.show_stage()

    def current_view(self):
        item = self.stage_list.currentItem()
        return self.views[self.stage_list.indexOfTopLevelItem(item)] if item is not None else self.views[-1]

    def show_stage(self) -> None:
        """Draw the selected stage's overlay of the current pair's result."""
        if self.pair_id is None:
            return
        result = self.document.results.get(self.pair_id)
        self._update_times(result)
        left, right = self.view.panel("left"), self.view.panel("right")
        for panel in (left, right):
            panel.clear_layers()
        images = self.document.images(self.pair_id)
        view = self.current_view()
        self.threshold_slider.setVisible(False)
        if result is None:
            self.view.set_images(*images)
            error = self.document.run_errors.get(self.pair_id)
            self.legend.setText(f"<span style='color:#e05050'>The last run failed on this pair: {error}</span>"
                                if error else "No result for this pair yet: press <b>Run on this pair</b> (F5).")
            self.colour_bar.set_scale(None)
            self.shown = None
            return
        self.view.set_images(*images)
        try:
            self.shown = view.show(left, right, result)
        except Exception as exc:  # a result this view cannot draw is reported, not raised
            self.shown = None
            self.legend.setText(f"<span style='color:#e05050'>Cannot draw {view.title}: "
                                f"{html.escape(plain_message(exc))}</span>")
            return
        self.legend.setText(f"<b>{view.title}.</b> {self.shown.legend}")
        if self.shown.colour_bar is not None:
            self.colour_bar.set_scale(*self.shown.colour_bar)
        else:
            self.colour_bar.set_scale(None)

    def _update_times(self, result) -> None:
        timings = dict(getattr(result, "timings", {}) or {}) if result is not None else {}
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
