"""Pipeline > Run on a cluster… (gui.qt.cluster_settings): field, check, setting, Run all on it."""

from __future__ import annotations

import pytest

pytest.importorskip("pytestqt")
from PySide6 import QtWidgets  # noqa: E402

from tests.gui_support import shown_main_window, synthetic_project  # noqa: E402

pytestmark = pytest.mark.gui


@pytest.fixture
def window(qtbot, tmp_path, monkeypatch):
    calls = []
    monkeypatch.setattr(
        QtWidgets.QMessageBox,
        "critical",
        lambda parent, title, text, *a, **kw: (
            calls.append((title, text)) or QtWidgets.QMessageBox.StandardButton.Ok
        ),
    )
    window = shown_main_window(qtbot, tmp_path, (1400, 900))
    window.dialogs = calls
    yield window
    window.pipeline_pane.shutdown()
    window.document.close()


def _answer(monkeypatch, text: str):
    """Make the dialog's exec() type ``text`` and press OK (accept() may refuse it)."""
    from gui.qt.cluster_settings import ClusterDialog

    def exec_(dialog):
        dialog.field.setText(text)
        dialog.accept()
        return dialog.result()

    monkeypatch.setattr(ClusterDialog, "exec", exec_)


def test_the_cluster_field_is_checked_kept_and_read_back(qtbot, window, monkeypatch, tmp_path):
    from gui.qt.cluster_settings import SETTING, edit_cluster

    _answer(monkeypatch, "my-host")
    edit_cluster(window)
    assert window.dialogs and "tcp://HOST:8786" in window.dialogs[0][1]
    assert window.pipeline_pane.executor_spec == ""  # refused: nothing kept
    _answer(monkeypatch, " tcp://10.0.0.5:8786 ")
    edit_cluster(window)
    assert window.pipeline_pane.executor_spec == "tcp://10.0.0.5:8786"
    assert window.settings.value(SETTING) == "tcp://10.0.0.5:8786"
    window.settings.sync()
    again = shown_main_window(qtbot, tmp_path)
    assert again.pipeline_pane.executor_spec == "tcp://10.0.0.5:8786"
    again.document.close()


@pytest.mark.slow
def test_run_all_on_a_local_dask_cluster(qtbot, window, tmp_path):
    pytest.importorskip("distributed")
    from annotations.run_records import open_project_run

    project = synthetic_project(tmp_path / "proj", seeds=(2, 3), size=(320, 240))
    assert window.open_project(project.folder)
    pane = window.pipeline_pane
    pane.executor_spec = "local:2"
    assert pane.run_all()
    qtbot.waitUntil(lambda: not pane.slot.busy, timeout=600_000)
    assert not window.dialogs, window.dialogs
    assert "Done: 2 pair(s) detected" in pane.progress_label.text()
    assert set(window.document.results) == {"pair_000", "pair_001"}
    record = open_project_run(project, window.document.run_name)
    assert sorted(record.done()) == ["pair_000", "pair_001"]
