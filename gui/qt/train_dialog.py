"""Pipeline > Train...: train the verification stage on the open project's ground truth, in a
worker.

The detector runs (verification off) on every pair with painted truth, the
classifiers are trained and cross-validated by pair
(:mod:`annotations.training`), and the model is written into the project
folder (``models/verification.skops`` and its card). The dialog then offers
to use it in the parameters and re-run all pairs.
"""

from __future__ import annotations

from pathlib import Path

from PySide6 import QtCore, QtWidgets

from .dialogs import show_error
from .workers import Worker

MODEL_NAME = Path("models") / "verification.skops"


def train_project(project, params, out: Path, progress=None, cancel=None):
    """Collect, train and save; returns (model path, figure lines)."""
    from annotations.training import collect_project, train
    from pipeline.progress import sub_progress
    from pipeline.verification import save_model

    examples = collect_project(
        project, params, progress=sub_progress(progress, 0.0, 0.85), cancel=cancel
    )
    model, figures = train(
        examples,
        sources=[str(project.folder)],
        progress=sub_progress(progress, 0.85, 1.0),
        cancel=cancel,
    )
    save_model(model, out)
    return out, [f.line() for f in figures]


class TrainDialog(QtWidgets.QDialog):
    """Progress of a training run with Cancel; on success the figures and "Use and re-run"."""

    def __init__(self, document, parent=None):
        super().__init__(parent)
        self.setWindowTitle("Train verification")
        self.document = document
        self.rerun_requested = False
        self.label = QtWidgets.QLabel("Running the detector on every pair with ground truth...")
        self.label.setWordWrap(True)
        self.bar = QtWidgets.QProgressBar()
        self.bar.setRange(0, 1000)
        self.buttons = QtWidgets.QDialogButtonBox()
        self.cancel_button = self.buttons.addButton(
            QtWidgets.QDialogButtonBox.StandardButton.Cancel
        )
        self.use_button = self.buttons.addButton(
            "Use and re-run all pairs", QtWidgets.QDialogButtonBox.ButtonRole.AcceptRole
        )
        self.use_button.setEnabled(False)
        self.cancel_button.clicked.connect(self._cancel)
        self.use_button.clicked.connect(self._use)
        layout = QtWidgets.QVBoxLayout(self)
        layout.addWidget(self.label)
        layout.addWidget(self.bar)
        layout.addWidget(self.buttons)
        self.resize(640, 200)
        project = document.project
        self.out = Path(project.folder) / MODEL_NAME
        self.worker = Worker(train_project, project, document.parameters, self.out, label="train")
        self.worker.progressed.connect(
            lambda f, m: (self.bar.setValue(int(f * 1000)), self.label.setText(m))
        )
        self.worker.succeeded.connect(self._done)
        self.worker.failed.connect(self._failed)
        self.worker.cancelled.connect(self.reject)
        self.worker.start()

    def _cancel(self) -> None:
        if self.worker.isRunning():
            self.label.setText("Cancelling...")
            self.worker.cancel()
        else:
            self.reject()

    def _done(self, result) -> None:
        path, lines = result
        self.bar.setValue(1000)
        self.label.setText(f"Wrote {path}.<br>Cross-validated by pair:<br>" + "<br>".join(lines))
        self.use_button.setEnabled(True)
        self.cancel_button.setText("Close")

    def _failed(self, message: str) -> None:
        show_error(self, "Training failed", message)
        self.reject()

    def _use(self) -> None:
        self.document.set_parameters(
            self.document.parameters.replace(verification="on", verification_model=str(self.out))
        )
        self.rerun_requested = True
        self.accept()

    def closeEvent(self, event) -> None:
        if self.worker.isRunning():
            self.worker.cancel()
            self.worker.wait(10000)
        super().closeEvent(event)


def open_train_dialog(window) -> None:
    """Pipeline > Train...: needs an open project; re-runs all pairs when the user takes the
    model."""
    if window.document.project is None:
        QtWidgets.QMessageBox.information(
            window, "Train verification", "Open a project with painted truth first."
        )
        return
    dialog = TrainDialog(window.document, window)
    if dialog.exec() == QtWidgets.QDialog.DialogCode.Accepted and dialog.rerun_requested:
        QtCore.QTimer.singleShot(0, window.pipeline_pane.run_all)
