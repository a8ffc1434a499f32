"""Runs in the app: a run is never overwritten by other parameters, and runs on disk are shown at
once."""

from __future__ import annotations

import shutil

import numpy as np
import pytest

pytest.importorskip("pytestqt")
from PySide6 import QtCore, QtWidgets  # noqa: E402

from annotations.project import open_project  # noqa: E402
from annotations.run_records import open_project_run  # noqa: E402
from annotations.runs import run_project  # noqa: E402
from gui.qt.run_selector import RunLoader  # noqa: E402
from gui.qt.stage_views import STAGE_LAYER  # noqa: E402
from pipeline.parameters import Parameters  # noqa: E402
from tests.gui_support import shown_main_window, synthetic_project  # noqa: E402

pytestmark = pytest.mark.gui


@pytest.fixture(scope="module")
def run_folder(tmp_path_factory):
    """A two-pair synthetic project with a finished run 'default' (TABLE 7 defaults)."""
    folder = tmp_path_factory.mktemp("runs") / "project"
    project = synthetic_project(folder)
    record = run_project(project, "default")
    assert len(record.done()) == 2
    return folder


@pytest.fixture
def project_copy(run_folder, tmp_path):
    target = tmp_path / "project"
    shutil.copytree(run_folder, target)
    return target


@pytest.fixture
def window(qtbot, tmp_path, monkeypatch):
    calls = []
    for kind in ("critical", "warning", "information"):
        monkeypatch.setattr(
            QtWidgets.QMessageBox,
            kind,
            lambda parent, title, text, *a, k=kind, **kw: (
                calls.append((k, title, text)) or QtWidgets.QMessageBox.StandardButton.Ok
            ),
        )
    window = shown_main_window(qtbot, tmp_path, (1400, 900))
    window.dialogs = calls
    yield window
    RunLoader.of(window.document).wait()
    window.document.close()


def open_and_wait(qtbot, window, folder):
    assert window.open_project(folder)
    loader = RunLoader.of(window.document)
    qtbot.waitUntil(lambda: not loader.busy and loader.pending is None, timeout=60_000)
    qtbot.wait(20)


def test_opening_a_project_shows_its_finished_run(qtbot, window, project_copy):
    """Defect 3: a complete runs/default shows its detections, scores, stage pictures and report at
    once."""
    open_and_wait(qtbot, window, project_copy)
    doc = window.document
    assert doc.run_name == "default"
    assert set(doc.records) == set(doc.pair_ids) and set(doc.scores) == set(doc.pair_ids)
    record = open_project_run(open_project(project_copy), "default")
    for pair_id in doc.pair_ids:
        stored = record.load_pair(pair_id)
        item = window.browser._items[pair_id]
        n = len(stored.stages[-1].detections)
        assert item.text(2) == f"{n} line{'s' if n != 1 else ''}"
        last = doc.scores[pair_id].counts[-1]
        assert item.text(3) == f"FP {last.FP} · FN {last.FN}"
    assert "default" in window.pipeline_pane.run_selector.combo.currentText()
    assert "2/2 pairs" in window.pipeline_pane.run_selector.combo.currentText()
    # the Pipeline pane draws the stored lines of a line stage over the image
    pane = window.pipeline_pane
    window.tabs.setCurrentWidget(pane)
    views = [v.short for v in pane.views]
    pane.stage_list.setCurrentItem(
        pane.stage_list.topLevelItem(views.index("2D detection: candidates"))
    )
    assert pane.shown is not None and "stored run record" in pane.legend.text()
    assert pane.view.panel("left").rasters.get(STAGE_LAYER) is not None
    assert (
        pane.stage_list.topLevelItem(views.index("2D detection: candidates"))
        .toolTip(1)
        .endswith(" s")
    )
    # Review lists the run's errors; Export report writes it
    review = window.review_pane
    window.tabs.setCurrentWidget(review)
    review.refresh()
    assert "No run yet" not in review.status.text() and "2 pair(s) scored" in review.status.text()
    fps = sum(c.FP for e in doc.scores.values() for c in e.counts)
    assert len([i for i in review.items if i.kind == "FP"]) == fps
    page = review.export_report(project_copy / "report")
    assert page.is_file()
    assert not [c for c in window.dialogs if c[0] == "critical"], window.dialogs


def test_other_parameters_make_a_new_run_and_keep_the_old(qtbot, window, project_copy, monkeypatch):
    """Defect 2: a one-pair run with changed parameters asks for a new run name; the old run keeps
    its pairs."""
    asked = []

    def get_text(parent, title, label, echo, text):
        asked.append((title, label, text))
        return text, True

    monkeypatch.setattr(QtWidgets.QInputDialog, "getText", get_text)
    open_and_wait(qtbot, window, project_copy)
    doc, pane = window.document, window.pipeline_pane
    params = doc.parameters.replace(canny_low_ratio=0.35)
    pane.editor.set_parameters(params)
    assert doc.parameters == params
    window.tabs.setCurrentWidget(pane)
    assert pane.run_current()
    qtbot.waitUntil(lambda: not pane.slot.busy, timeout=120_000)
    qtbot.wait(50)
    assert len(asked) == 1 and asked[0][2] == "run-2" and "other parameters" in asked[0][1]
    project = open_project(project_copy)
    assert len(open_project_run(project, "default").done()) == 2  # untouched
    new = open_project_run(project, "run-2")
    assert new.done() == (doc.current_pair,) and new.load_parameters() == params
    assert doc.run_name == "run-2" and set(doc.records) == {doc.current_pair}
    names = [pane.run_selector.combo.itemData(i) for i in range(pane.run_selector.combo.count())]
    assert names == ["default", "run-2"]
    # the same parameters again: no question, the pair is added to run-2
    doc.step_pair(1)
    assert pane.run_current()
    qtbot.waitUntil(lambda: not pane.slot.busy, timeout=120_000)
    qtbot.wait(50)
    assert len(asked) == 1
    assert set(open_project_run(open_project(project_copy), "run-2").done()) == set(doc.pair_ids)
    # picking the old run shows it again, with its parameters
    pane.run_selector._picked(names.index("default"))
    loader = RunLoader.of(doc)
    qtbot.waitUntil(lambda: not loader.busy and loader.pending is None, timeout=60_000)
    qtbot.wait(20)
    assert doc.run_name == "default" and set(doc.records) == set(doc.pair_ids)
    assert doc.parameters == open_project_run(project, "default").load_parameters()
    assert not [c for c in window.dialogs if c[0] == "critical"], window.dialogs


def review_ready(qtbot, window, folder):
    open_and_wait(qtbot, window, folder)
    review = window.review_pane
    window.tabs.setCurrentWidget(review)
    review.refresh()
    return review


def test_review_list_sorts_filters_and_keeps_marks(qtbot, window, project_copy):
    """The error list: sort by any column, filter by pair / size / mark, R marks saved in
    runs/NAME/review.json, J / K step through the errors and the view follows to their pair."""
    from annotations.review_marks import load_marks

    review = review_ready(qtbot, window, project_copy)
    doc = window.document
    rows = review.visible_items()
    assert len(rows) == sum(c.FP + c.FN for e in doc.scores.values() for c in e.counts) > 3
    columns = review.model.columns
    review.errors.sortByColumn(columns.index("Size (px)"), QtCore.Qt.SortOrder.DescendingOrder)
    sizes = [i.size for i in review.visible_items()]
    assert sizes == sorted(sizes, reverse=True) and len(sizes) == len(rows)
    review.errors.sortByColumn(columns.index("Pair"), QtCore.Qt.SortOrder.AscendingOrder)
    pairs = [i.pair_id for i in review.visible_items()]
    assert pairs == sorted(pairs)
    # filters: one pair, then a least size
    other = doc.pair_ids[1]
    review.pair_filter.setCurrentText(other)
    assert {i.pair_id for i in review.visible_items()} == {other}
    assert len(review.visible_items()) == len([i for i in rows if i.pair_id == other])
    review.pair_filter.setCurrentIndex(0)
    cut = sorted(sizes)[len(sizes) // 2]
    review.size_filter.setValue(cut)
    assert len(review.visible_items()) == len([i for i in rows if i.size >= cut])
    review.size_filter.setValue(0)
    # J steps to the next error, its pair becomes current and the view is centred on it
    review.errors.setFocus()
    review.step(1)
    first = review.selected
    assert first is not None and doc.current_pair == first.pair_id
    qtbot.keyClick(review.errors, QtCore.Qt.Key.Key_J)
    assert review.selected is not None and review.selected != first
    qtbot.keyClick(review.errors, QtCore.Qt.Key.Key_K)
    assert review.selected == first
    # R marks the selected rows reviewed, saved atomically in the run folder, read back strictly
    qtbot.keyClick(review.errors, QtCore.Qt.Key.Key_R)
    marks = load_marks(project_copy / "runs" / "default")
    assert marks == {first.key: "reviewed"}
    review.mark_filter.setCurrentText("Not reviewed")
    assert first not in review.visible_items() and len(review.visible_items()) == len(rows) - 1
    review.mark_filter.setCurrentText("Reviewed")
    assert review.visible_items() == [first]
    # another window on the same project shows the mark
    review.mark_filter.setCurrentIndex(0)
    window.document.close()
    second = review_ready(qtbot, window, project_copy)
    assert second.marks == {first.key: "reviewed"}


def test_show_fn_draws_no_false_positive(qtbot, window, project_copy):
    """Defect 7: after Show: FN the image keeps no red false positive of the previous filter."""
    from annotations.review_view import FP_RGB

    review = review_ready(qtbot, window, project_copy)
    doc = window.document
    fp = next(i for i in review.visible_items() if i.kind == "FP")
    doc.set_current_pair(fp.pair_id)
    review.stage_filter.setCurrentText(fp.stage)

    def red() -> int:
        rgba = review.view.panel("left").rasters["review"].rgba
        return int(np.all(rgba[..., :3] == FP_RGB, axis=2).sum())

    review._draw_pair(fp.pair_id)
    assert red() > 0
    review.kind_filter.setCurrentText("FN")
    assert red() == 0
    assert all(i.kind == "FN" for i in review.visible_items())


def test_export_status_and_hover_and_failed_legend(
    qtbot, window, project_copy, monkeypatch, tmp_path
):
    """Defect 7: the status says the report was written; a stage change clears the old hover text;
    a pair the run stopped on says it failed (not "press Run")."""
    from PySide6 import QtGui

    import pipeline.run

    review = review_ready(qtbot, window, project_copy)
    monkeypatch.setattr(
        QtWidgets.QFileDialog, "getExistingDirectory", lambda *a, **k: str(tmp_path / "out")
    )
    monkeypatch.setattr(QtGui.QDesktopServices, "openUrl", lambda *a: True)
    review.export_report_dialog()
    assert "written" in review.status.text() and (tmp_path / "out" / "index.html").is_file()
    pane = window.pipeline_pane
    window.tabs.setCurrentWidget(pane)
    doc = window.document
    record = doc.records[doc.current_pair]
    pane.stage_list.setCurrentItem(pane.stage_list.topLevelItem(4))  # 2D detection
    d = record.stage("2D detection").detections[0]
    y, x = divmod(int(d.pixels[0]), record.shape[1])
    pane._hovered("left", float(x), float(y))
    assert pane.hover_label.text()
    pane.stage_list.setCurrentItem(pane.stage_list.topLevelItem(3))
    assert pane.hover_label.text() == ""

    def broken(*args, **kwargs):
        raise RuntimeError("a bug in a stage")

    monkeypatch.setattr(pipeline.run, "run_pipeline", broken)
    assert pane.run_current()
    qtbot.waitUntil(lambda: not pane.slot.busy, timeout=60_000)
    qtbot.wait(50)
    assert "failed" in pane.legend.text() and "press" not in pane.legend.text(), pane.legend.text()
    assert [c for c in window.dialogs if c[1] == "The run failed"]


def test_compare_pane_shows_both_runs(qtbot, window, project_copy):
    """Compare: per-stage figures of run A and B, the changed lines, both overlays of a pair."""
    from annotations.run_compare import compare_runs

    project = open_project(project_copy)
    run_project(project, "sparse", Parameters().replace(canny_nonedge_fraction=0.97))
    open_and_wait(qtbot, window, project_copy)
    pane = window.compare_pane
    window.tabs.setCurrentWidget(pane)
    assert not window.browser_dock.isVisible()  # the Pairs panel does nothing here
    assert [pane.run_a.itemData(i) for i in range(pane.run_a.count())] == ["default", "sparse"]
    assert pane.run_a.currentData() == "default" and pane.run_b.currentData() == "sparse"
    assert pane.compare()
    qtbot.waitUntil(lambda: pane.comparison is not None, timeout=120_000)
    expected = compare_runs(open_project(project_copy), "default", "sparse")
    stages = [pane.table.item(r, 0).text() for r in range(pane.table.rowCount())]
    assert stages == list(expected.stages)
    header = [pane.table.horizontalHeaderItem(c).text() for c in range(pane.table.columnCount())]
    for r, stage in enumerate(stages):
        for run in "AB":
            s = expected.summary(run, stage)
            assert pane.table.item(r, header.index(f"FP {run}")).text() == str(s.FP)
            assert pane.table.item(r, header.index(f"TP {run}")).text() == str(s.TP)
    assert pane.changes.rowCount() == len(expected.changes)
    assert pane.deltas.rowCount() == len(expected.pairs)
    pane.show_pair(expected.pairs[0])
    for view, name in (("left", "default"), ("right", "sparse")):
        rgba = pane.view.panel(view).rasters["compare"].rgba
        record = open_project_run(open_project(project_copy), name).load_pair(expected.pairs[0])
        drawn = np.flatnonzero(rgba[..., 3].ravel() == 220)
        pixels = [d.pixels for d in record.stages[-1].detections] or [np.zeros(0, int)]
        want = np.unique(np.concatenate(pixels))
        assert np.array_equal(drawn, want), view
    window.tabs.setCurrentWidget(window.review_pane)
    assert window.browser_dock.isVisible()


def test_help_lists_every_panes_shortcuts_and_the_window_fits_1280x720(qtbot, window, project_copy):
    """F1 lists the keys of each pane that has some (from its shortcuts()); the panes fit
    1280x720."""
    open_and_wait(qtbot, window, project_copy)
    sections = dict(window.shortcut_sections())
    assert ("J / K", "next / previous error of the list") in sections["Review pane"]
    assert "Annotate pane" in sections and "Everywhere" in sections
    for name, pane in zip(
        ("Sync", "Annotate", "Pipeline", "Review", "3D", "Compare"), window.panes(), strict=True
    ):
        if hasattr(pane, "shortcuts"):
            assert sections[f"{name} pane"] == list(pane.shortcuts())
    window.tabs.setCurrentWidget(window.sync_pane)
    assert not window.browser_dock.isVisible()
    window.tabs.setCurrentWidget(window.view3d_pane)
    assert not window.browser_dock.isVisible()
    window.tabs.setCurrentWidget(window.annotate_pane)
    assert window.browser_dock.isVisible()
    dock = window.browser_dock.minimumSizeHint().width()
    for pane in (window.pipeline_pane, window.review_pane, window.compare_pane, window.view3d_pane):
        hint = pane.minimumSizeHint()
        assert hint.width() + dock <= 1280 - 16 and hint.height() <= 720 - 120, (
            type(pane).__name__,
            hint,
        )
    assert (
        window.sync_pane.minimumSizeHint().width() <= 1280 - 16
    )  # the Pairs panel is hidden there
    hint = window.minimumSizeHint()
    assert hint.width() <= 1280 and hint.height() <= 720


def test_the_score_column_shows_and_filters_when_items_carry_scores(qtbot):
    from annotations.explanations import ErrorItem
    from gui.qt.review_list import ErrorFilter, ErrorModel

    model, proxy = ErrorModel(), ErrorFilter()
    proxy.setSourceModel(model)
    plain = [
        ErrorItem("p", "growing", "FP", k, "why", (0.0, 0.0), 0.0, 10 * k) for k in range(1, 5)
    ]
    model.set_items(plain, {})
    assert "Score" not in model.columns
    scored = [
        ErrorItem("p", "growing", "FP", k, "why", (0.0, 0.0), 0.0, 10 * k, k / 4)
        for k in range(1, 5)
    ]
    model.set_items(scored, {})
    assert "Score" in model.columns
    proxy.configure(min_score=0.5)
    assert [i.ident for i in proxy.items()] == [2, 3, 4]
    proxy.sort(model.columns.index("Score"), QtCore.Qt.SortOrder.DescendingOrder)
    assert [i.ident for i in proxy.items()] == [4, 3, 2]
    assert proxy.index(0, model.columns.index("Score")).data() == "1.000"
