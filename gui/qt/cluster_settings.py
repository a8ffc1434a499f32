"""Pipeline > Run on a cluster…: where Run on all pairs runs its pairs (issue 20).

Empty: this machine's worker processes, one per core (the default). ``tcp://HOST:8786``:
the Dask scheduler of a cluster whose workers see the project folder at the same path;
``local:N``: a Dask LocalCluster of N processes here. Kept in the app's settings.
"""

from __future__ import annotations

from PySide6 import QtWidgets

from annotations.cluster import check_scheduler, local_cluster_size
from annotations.executor import open_executor
from pipeline.errors import CatenaryError

from .dialogs import show_error

SETTING = "pipeline/executor"


def check_spec(spec: str) -> str:
    """``spec`` stripped when it is empty, ``local:N`` or a scheduler address; else InputError."""
    spec = spec.strip()
    if spec.startswith("local:"):
        local_cluster_size(spec)
    elif spec:
        check_scheduler(spec)
    return spec


def open_spec(spec: str):
    """The executor of a checked ``spec`` (None: local worker processes)."""
    if not spec:
        return None
    if spec.startswith("local:"):
        return open_executor(cluster=spec)
    return open_executor(scheduler=spec)


class ClusterDialog(QtWidgets.QDialog):
    """One field: the scheduler address, ``local:N`` or empty."""

    def __init__(self, spec: str, parent: QtWidgets.QWidget | None = None):
        super().__init__(parent)
        self.setWindowTitle("Run on a cluster")
        self.field = QtWidgets.QLineEdit(spec, placeholderText="empty: this machine's cores")
        self.field.setMinimumWidth(320)
        text = QtWidgets.QLabel(
            "Where <b>Run on all pairs</b> detects the pairs.<br>"
            "<tt>tcp://HOST:8786</tt>: a Dask scheduler (<tt>dask scheduler</tt>, then "
            "<tt>dask worker tcp://HOST:8786</tt> on each machine); every worker must see "
            "this project folder at the same path.<br>"
            "<tt>local:N</tt>: a Dask cluster of N processes on this machine.<br>"
            "Empty: worker processes here, one per core."
        )
        text.setWordWrap(True)
        buttons = QtWidgets.QDialogButtonBox(
            QtWidgets.QDialogButtonBox.StandardButton.Ok
            | QtWidgets.QDialogButtonBox.StandardButton.Cancel
        )
        buttons.accepted.connect(self.accept)
        buttons.rejected.connect(self.reject)
        layout = QtWidgets.QFormLayout(self)
        layout.addRow(text)
        layout.addRow("Dask scheduler:", self.field)
        layout.addRow(buttons)

    def accept(self) -> None:
        try:
            self.spec = check_spec(self.field.text())
        except CatenaryError as exc:
            show_error(self, "Not a cluster address", exc)
            return
        super().accept()


def edit_cluster(window) -> None:
    """Ask for the cluster, keep it in ``window.settings`` and give it to the Pipeline pane."""
    dialog = ClusterDialog(window.pipeline_pane.executor_spec, window)
    if dialog.exec() == QtWidgets.QDialog.DialogCode.Accepted:
        window.settings.setValue(SETTING, dialog.spec)
        window.pipeline_pane.executor_spec = dialog.spec
        where = dialog.spec or "this machine's worker processes"
        window.statusBar().showMessage(f"Run on all pairs runs on {where}", 5000)


def load_setting(window) -> None:
    """The cluster kept in the settings (ignored when it no longer reads as one)."""
    try:
        spec = str(window.settings.value(SETTING, "") or "")
        window.pipeline_pane.executor_spec = check_spec(spec)
    except CatenaryError:
        window.pipeline_pane.executor_spec = ""
