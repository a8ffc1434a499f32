"""The Sync pane's export: the dialog that writes synchronised, rectified pairs into the project in
a worker."""

from __future__ import annotations

from typing import TYPE_CHECKING

from PySide6 import QtWidgets

from annotations.sync_export import export_pairs
from annotations.sync_model import Match
from pipeline.errors import CatenaryError, InputError

from .dialogs import show_error
from .workers import Worker, WorkerSlot

if TYPE_CHECKING:
    from .sync_pane import SyncPane


class ExportDialog(QtWidgets.QDialog):
    """Which frames to export, then the export in a worker with progress and cancel."""

    def __init__(self, pane: SyncPane):
        super().__init__(pane)
        self.pane = pane
        self.setWindowTitle("Export synchronised pairs")
        self.setMinimumWidth(480)
        model = pane.model
        n = pane.left.frame_count if pane.left else 1
        self.current = QtWidgets.QRadioButton(f"The current frames (left {pane.i}, right {pane.j})")
        self.every = QtWidgets.QRadioButton("Every n-th synchronised frame (needs the sync model)")
        self.listed = QtWidgets.QRadioButton("These left frames (the model picks the right ones):")
        self.current.setChecked(model is None)
        self.every.setChecked(model is not None)
        self.every.setEnabled(model is not None)
        self.listed.setEnabled(model is not None)
        self.step = QtWidgets.QSpinBox(minimum=1, maximum=max(1, n), value=min(25, max(1, n)))
        self.step.setSuffix(" frames")
        self.start = QtWidgets.QSpinBox(minimum=0, maximum=n - 1, value=0)
        self.stop = QtWidgets.QSpinBox(minimum=0, maximum=n - 1, value=n - 1)
        self.frames = QtWidgets.QLineEdit()
        self.frames.setPlaceholderText("e.g. 12, 40, 97")
        self.prefix = QtWidgets.QLineEdit("frame_")
        self.prefix.setToolTip(
            "Pair ids are this prefix and the left frame number, e.g. frame_000012"
        )
        form = QtWidgets.QGridLayout()
        form.addWidget(self.current, 0, 0, 1, 4)
        form.addWidget(self.every, 1, 0, 1, 4)
        form.addWidget(QtWidgets.QLabel("    every"), 2, 0)
        form.addWidget(self.step, 2, 1)
        form.addWidget(QtWidgets.QLabel("from left frame"), 3, 0)
        form.addWidget(self.start, 3, 1)
        form.addWidget(QtWidgets.QLabel("to"), 3, 2)
        form.addWidget(self.stop, 3, 3)
        form.addWidget(self.listed, 4, 0, 1, 4)
        form.addWidget(self.frames, 5, 0, 1, 4)
        form.addWidget(QtWidgets.QLabel("Pair id prefix"), 6, 0)
        form.addWidget(self.prefix, 6, 1, 1, 3)
        self.target = QtWidgets.QLabel()
        self.target.setWordWrap(True)
        self.progress = QtWidgets.QProgressBar()
        self.progress.setRange(0, 1000)
        self.status = QtWidgets.QLabel("")
        self.status.setWordWrap(True)
        self.buttons = QtWidgets.QDialogButtonBox()
        self.export_button = self.buttons.addButton(
            "Export", QtWidgets.QDialogButtonBox.ButtonRole.AcceptRole
        )
        self.cancel_button = self.buttons.addButton(
            "Cancel", QtWidgets.QDialogButtonBox.ButtonRole.RejectRole
        )
        self.export_button.clicked.connect(self.start_export)
        self.cancel_button.clicked.connect(self._cancel)
        layout = QtWidgets.QVBoxLayout(self)
        layout.addLayout(form)
        layout.addWidget(self.target)
        layout.addWidget(self.progress)
        layout.addWidget(self.status)
        layout.addWidget(self.buttons)
        self.slot = WorkerSlot(self)
        self.slot.busyChanged.connect(self._busy)
        self.result = None
        self._update_target()

    def _update_target(self) -> None:
        project = self.pane.project
        self.target.setText(
            f"Into project {project.name!r} ({project.folder}); pairs are rectified and "
            "cropped with its calibration."
            if project is not None
            else "No project is open: you will be asked for a project folder."
        )

    def matches(self) -> list[Match]:
        pane = self.pane
        if self.current.isChecked():  # the person's choice; the model's residual when it agrees
            m = pane.model.propose(pane.i) if pane.model is not None else None
            residual = m.residual if m is not None and m.right == pane.j else float("nan")
            margin = m.margin if m is not None and m.right == pane.j else float("nan")
            return [Match(pane.i, pane.j, residual, "matched", margin)]
        model = pane.model
        if self.every.isChecked():
            if self.stop.value() < self.start.value():
                raise InputError("the last frame to export comes before the first")
            return model.synchronised(self.step.value(), self.start.value(), self.stop.value())
        text = self.frames.text().replace(";", ",").replace(" ", ",")
        try:
            frames = sorted({int(t) for t in text.split(",") if t.strip()})
        except ValueError:
            raise InputError(
                f"the frames list {self.frames.text()!r} must be whole numbers separated by commas"
            ) from None
        if not frames:
            raise InputError("list the left frames to export, e.g. 12, 40, 97")
        for f in frames:
            if not 0 <= f < model.left_count:
                raise InputError(f"left frame {f} is outside 0..{model.left_count - 1}")
        return [model.propose(f) for f in frames]

    def start_export(self) -> None:
        if self.slot.busy:
            return
        try:
            matches = self.matches()
            project = self.pane.export_project(self)
        except CatenaryError as exc:
            show_error(self, "Cannot export", exc)
            return
        if project is None:
            return
        if not matches:
            show_error(self, "Nothing to export", "No synchronised frame in that range.")
            return
        worker = Worker(
            export_pairs,
            project,
            self.pane.left,
            self.pane.right,
            matches,
            prefix=self.prefix.text() or "frame_",
            label="export",
        )
        worker.progressed.connect(self._progress)
        worker.failed.connect(
            lambda message: (
                show_error(self, "The export failed", message),
                self.status.setText("The export failed."),
            )
        )
        worker.succeeded.connect(self._done)
        self.status.setText(f"Exporting {len(matches)} pair(s)…")
        self.slot.start(worker)

    def _busy(self, busy: bool) -> None:
        self.export_button.setEnabled(not busy)
        self.cancel_button.setText("Cancel export" if busy else "Close")

    def _progress(self, fraction: float, message: str) -> None:
        self.progress.setValue(int(fraction * 1000))
        self.status.setText(message)

    def _done(self, result) -> None:
        self.result = result
        self.pane.exported(result)
        skipped = f"; skipped {len(result.skipped)}" if result.skipped else ""
        reasons = sorted({why for _, why in result.skipped})[:3]
        why = (": " + "; ".join(reasons)) if reasons else ""
        state = "Cancelled after" if result.cancelled else "Added"
        self.status.setText(
            f"{state} {len(result.added)} pair(s) to {result.project.name!r}{skipped}{why}."
        )
        if not result.cancelled:
            self.progress.setValue(1000)

    def _cancel(self) -> None:
        if self.slot.busy:
            self.slot.cancel()
            self.status.setText("Cancelling… (the pairs written so far are kept)")
        else:
            self.reject()

    def closeEvent(self, event) -> None:
        if self.slot.busy:
            self.slot.cancel()
            self.slot.wait()
        super().closeEvent(event)
