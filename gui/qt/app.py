"""The Catenary desktop app: one window with the Sync, Annotate, Pipeline, Review and 3D panes.

``catenary gui [PROJECT]`` opens a project folder; without one it opens the
built-in sample project (generated on first use). The pair browser on the
left picks the pair every pane shows. Recent projects and the window layout
are remembered (QSettings; ``CATENARY_SETTINGS`` names an ini file instead).
Errors show as dialogs with plain messages; closing saves the annotations
and refuses to drop unsaved work without asking.
"""

from __future__ import annotations

import contextlib
import os
import sys
import traceback
from pathlib import Path

import pyqtgraph as pg
from PySide6 import QtCore, QtGui, QtWidgets

from pipeline.errors import Cancelled, CatenaryError

from .annotate_pane import AnnotatePane
from .cluster_settings import edit_cluster, load_setting
from .compare_pane import ComparePane
from .dialogs import plain_message, run_with_progress, show_error
from .document import ProjectDocument
from .import_export import save_view_dialog
from .pair_browser import PairBrowser
from .pipeline_pane import PipelinePane
from .review_pane import ReviewPane
from .run_selector import RunLoader
from .sync_pane import SyncPane
from .train_dialog import open_train_dialog
from .view3d_pane import View3DPane

APP_NAME = "Catenary"
MAX_RECENT = 8
PANES = ("Sync", "Annotate", "Pipeline", "Review", "3D", "Compare")
NO_PAIR_LIST = ("Sync", "3D", "Compare")
"""Panes where the Pairs panel does nothing: it is hidden there."""


def make_settings() -> QtCore.QSettings:
    path = os.environ.get("CATENARY_SETTINGS")
    if path:
        return QtCore.QSettings(path, QtCore.QSettings.Format.IniFormat)
    return QtCore.QSettings("Catenary", "catenary")


class MainWindow(QtWidgets.QMainWindow):
    """The main window; :attr:`document` is the open project."""

    def __init__(self, settings: QtCore.QSettings | None = None):
        super().__init__()
        self.settings = settings or make_settings()
        self.document = ProjectDocument(self)
        self.setWindowTitle(APP_NAME)
        screen = QtGui.QGuiApplication.primaryScreen()
        room = screen.availableGeometry().size() if screen is not None else QtCore.QSize(1500, 920)
        self.resize(
            min(1500, room.width()), min(920, room.height())
        )  # a 1280x720 screen shows it whole

        self.sync_pane = SyncPane(self.document)
        self.annotate_pane = AnnotatePane(self.document)
        self.pipeline_pane = PipelinePane(self.document)
        self.review_pane = ReviewPane(self.document)
        self.view3d_pane = View3DPane(self.document)
        self.compare_pane = ComparePane(self.document)
        self.tabs = QtWidgets.QTabWidget()
        self.tabs.setDocumentMode(True)
        for name, pane in zip(PANES, self.panes(), strict=True):
            self.tabs.addTab(pane, name)
        self.tabs.setCurrentIndex(1)
        self.tabs.currentChanged.connect(self._tab_changed)
        self.setCentralWidget(self.tabs)

        self.browser = PairBrowser(self.document)
        self.browser_dock = QtWidgets.QDockWidget("Pairs", self)
        self.browser_dock.setObjectName("pairs")
        self.browser_dock.setWidget(self.browser)
        self.browser_dock.setFeatures(
            QtWidgets.QDockWidget.DockWidgetFeature.DockWidgetMovable
            | QtWidgets.QDockWidget.DockWidgetFeature.DockWidgetClosable
        )
        self.addDockWidget(QtCore.Qt.DockWidgetArea.LeftDockWidgetArea, self.browser_dock)
        self.resizeDocks([self.browser_dock], [270], QtCore.Qt.Orientation.Horizontal)

        self.pair_label = QtWidgets.QLabel()
        self.save_label = QtWidgets.QLabel()
        for label in (self.pair_label, self.save_label):
            label.setContentsMargins(8, 0, 8, 0)
        self.statusBar().addPermanentWidget(self.save_label)
        self.statusBar().addPermanentWidget(self.pair_label)
        for pane in self.panes():
            if hasattr(pane, "message"):
                pane.message.connect(lambda text: self.statusBar().showMessage(text, 6000))
        RunLoader.of(self.document).message.connect(
            lambda text: self.statusBar().showMessage(text, 6000)
        )

        self._failures_shown: set[str] = set()
        self._pairs_hidden = False  # hidden by _pairs_panel_for, not by the user
        self.document.projectOpened.connect(self._project_opened)
        self.document.currentPairChanged.connect(self._pair_changed)
        self.document.saveFailed.connect(self._save_failed)
        self.document.pairUnreadable.connect(
            lambda pair, text: show_error(self, f"Cannot show pair {pair}", text)
        )
        self.document.saveStateChanged.connect(self._save_state)
        self._build_menus()
        self._restore()

    def panes(self) -> tuple[QtWidgets.QWidget, ...]:
        return (
            self.sync_pane,
            self.annotate_pane,
            self.pipeline_pane,
            self.review_pane,
            self.view3d_pane,
            self.compare_pane,
        )

    # ------------------------------------------------------------------ menus
    def _action(
        self, menu: QtWidgets.QMenu, text: str, slot, keys=None, tip: str = ""
    ) -> QtGui.QAction:
        action = QtGui.QAction(text, self)
        if keys:
            seqs = keys if isinstance(keys, (list, tuple)) else [keys]
            action.setShortcuts([QtGui.QKeySequence(k) for k in seqs])
        if tip:
            action.setStatusTip(tip)
        action.triggered.connect(slot)
        menu.addAction(action)
        return action

    def _build_menus(self) -> None:
        bar = self.menuBar()
        file = bar.addMenu("&File")
        self._action(
            file,
            "&New project…",
            self.new_project_dialog,
            QtGui.QKeySequence.StandardKey.New,
            "Make a project folder from a calibration file (then add pairs in the Sync pane)",
        )
        self._action(
            file,
            "&Open project…",
            self.open_project_dialog,
            QtGui.QKeySequence.StandardKey.Open,
            "Open a project folder (the one holding catenary-project.json)",
        )
        self.recent_menu = file.addMenu("Open &recent")
        self._action(
            file,
            "Open the &sample project",
            self.open_sample,
            tip="Open the built-in synthetic sample project (made on first use)",
        )
        file.addSeparator()
        self._action(
            file,
            "&Save annotations",
            self.save_annotations,
            QtGui.QKeySequence.StandardKey.Save,
            "Save every pair's strokes now (they are also saved after each stroke)",
        )
        self._action(file, "&Load parameters…", self.pipeline_pane.editor._load_clicked)
        self._action(file, "Save &parameters…", self.pipeline_pane.editor._save_clicked)
        self._action(
            file,
            "Export &report…",
            self.review_pane.export_report_dialog,
            tip="Write the evaluation report of the last run (as catenary evaluate does)",
        )
        self._action(
            file,
            "Export P&LY…",
            self.view3d_pane.export_ply_dialog,
            tip="Write the detected lines' 3D points as a PLY point cloud",
        )
        self.annotate_pane.files.populate_menu(file.addMenu("&Annotations"))
        file.addSeparator()
        self._action(file, "&Quit", self.close, QtGui.QKeySequence.StandardKey.Quit)

        edit = bar.addMenu("&Edit")
        self.undo_action = self._action(
            edit,
            "&Undo stroke",
            self.undo,
            QtGui.QKeySequence.StandardKey.Undo,
            "Undo the last change to this pair's truth",
        )
        self.redo_action = self._action(
            edit,
            "&Redo stroke",
            self.redo,
            ["Ctrl+Shift+Z", "Ctrl+Y"],
            "Redo the change undone last",
        )
        edit.addSeparator()
        annotate = self.annotate_pane.actions
        for name in (
            "brush",
            "polyline",
            "eraser",
            "select",
            "smaller",
            "larger",
            "new line",
            "delete line",
            "band",
        ):
            action = annotate[name]
            edit.addAction(action)
            action.triggered.connect(lambda _=False: self.tabs.setCurrentWidget(self.annotate_pane))

        view = bar.addMenu("&View")
        for k, name in enumerate(PANES):
            self._action(
                view,
                f"{name} pane",
                lambda _=False, i=k: self.tabs.setCurrentIndex(i),
                f"Ctrl+{k + 1}",
            )
        view.addSeparator()
        self._action(
            view, "&Fit image", lambda: self._view_call("fit"), "F", "Fit the image to the window"
        )
        for key, mode in (("1", "left"), ("2", "right"), ("3", "both")):
            self._action(
                view,
                f"{mode.capitalize()} view",
                lambda _=False, m=mode: self._view_call("set_mode", m),
                key,
            )
        view.addSeparator()
        self._action(view, "&Previous pair", lambda: self.document.step_pair(-1), "PgUp")
        self._action(view, "&Next pair", lambda: self.document.step_pair(1), "PgDown")
        view.addAction(self.browser_dock.toggleViewAction())
        self._action(
            view,
            "Save view as &image…",
            lambda: save_view_dialog(self, getattr(self.tabs.currentWidget(), "view", None)),
        )

        run = bar.addMenu("&Pipeline")
        self._action(
            run, "Run on &this pair", self._run_pair, "F5", "Run every stage on the current pair"
        )
        self._action(
            run,
            "Run on &all pairs",
            self._run_all,
            "Shift+F5",
            "Run every stage on every pair and score it",
        )
        self._action(run, "&Cancel run", self.pipeline_pane.cancel, "Ctrl+.")
        self._action(
            run,
            "Run on a c&luster...",
            lambda: edit_cluster(self),
            tip="Where Run on all pairs runs: a Dask cluster, or this machine",
        )
        load_setting(self)
        run.addSeparator()
        self._action(
            run,
            "T&rain verification...",
            lambda: open_train_dialog(self),
            tip="Train the verification stage on this project's ground truth, then re-run",
        )
        self._action(run, "&Reset parameters to TABLE 7", self.pipeline_pane.editor.reset)

        help_menu = bar.addMenu("&Help")
        self._action(help_menu, "&Keyboard shortcuts", self.show_shortcuts, "F1")
        self._action(help_menu, "&About Catenary", self.show_about)
        self._update_recent_menu()

    def _view_call(self, method: str, *args) -> None:
        view = getattr(self.tabs.currentWidget(), "view", None)
        if view is not None and hasattr(view, method):
            getattr(view, method)(*args)

    def _run_pair(self) -> None:
        self.tabs.setCurrentWidget(self.pipeline_pane)
        self.pipeline_pane.run_current()

    def _run_all(self) -> None:
        self.tabs.setCurrentWidget(self.pipeline_pane)
        self.pipeline_pane.run_all()

    # ------------------------------------------------------------------ projects
    def open_project(self, folder: str | Path) -> bool:
        """Open ``folder``; a failure shows a dialog and keeps the current project."""
        if not self._save_before_leaving("opening another project"):
            return False
        try:
            self.document.open(folder)
        except Exception as exc:  # a bad project file is shown, never raised to the user
            show_error(self, "Cannot open the project", exc)
            return False
        self._remember(self.document.folder)
        return True

    def open_project_dialog(self) -> None:
        start = str(self.document.folder.parent if self.document.folder else Path.home())
        folder = QtWidgets.QFileDialog.getExistingDirectory(
            self, "Open a Catenary project folder", start
        )
        if folder:
            self.open_project(folder)

    def new_project(self, folder: str | Path, calibration_file: str | Path | None) -> bool:
        """Create a project in ``folder`` with the rig's calibration (or none) and open it."""
        from annotations.project import create_project
        from pipeline.calibration_io import load_calibration

        try:
            calibration = load_calibration(calibration_file) if calibration_file else None
            create_project(folder, Path(folder).name, calibration)
        except Exception as exc:  # a bad calibration or an unwritable folder is shown, never raised
            show_error(self, "Cannot make the project", exc)
            return False
        return self.open_project(folder)

    def new_project_dialog(self) -> None:
        start = str(self.document.folder.parent if self.document.folder else Path.home())
        folder = QtWidgets.QFileDialog.getExistingDirectory(
            self, "New project: pick or make an empty folder", start
        )
        if not folder:
            return
        calibration, _ = QtWidgets.QFileDialog.getOpenFileName(
            self,
            "The rig's calibration file (Cancel: none, monocular images only)",
            folder,
            "Calibration (*.yml *.yaml *.xml);;All files (*)",
        )
        self.new_project(folder, calibration or None)

    def open_sample(self) -> bool:
        """Open the built-in sample project, generating it first (with a progress dialog)."""
        try:
            from annotations.sample import ensure_sample_project
        except ImportError:
            show_error(
                self, "No sample project", "The built-in sample project is not part of this build."
            )
            return False
        try:
            folder = run_with_progress(
                self, "Preparing the sample project (first use only)…", ensure_sample_project
            )
        except Cancelled:
            self.statusBar().showMessage("Sample project not made (cancelled)", 6000)
            return False
        except CatenaryError as exc:
            show_error(self, "Cannot make the sample project", exc)
            return False
        return self.open_project(folder)

    def _remember(self, folder: Path) -> None:
        recent = [str(folder)] + [p for p in self._recent() if p != str(folder)]
        self.settings.setValue("recentProjects", recent[:MAX_RECENT])
        self._update_recent_menu()

    def _recent(self) -> list[str]:
        value = self.settings.value("recentProjects", [])
        if isinstance(value, str):
            value = [value]
        return [str(v) for v in (value or [])]

    def _update_recent_menu(self) -> None:
        self.recent_menu.clear()
        recent = self._recent()
        for k, path in enumerate(recent):
            action = self.recent_menu.addAction(f"&{k + 1} {path}")
            action.triggered.connect(lambda _=False, p=path: self.open_project(p))
        if not recent:
            self.recent_menu.addAction("(none yet)").setEnabled(False)
        else:
            self.recent_menu.addSeparator()
            self.recent_menu.addAction(
                "Clear list",
                lambda: (self.settings.remove("recentProjects"), self._update_recent_menu()),
            )

    def _project_opened(self) -> None:
        project = self.document.project
        self.setWindowTitle(f"{project.name} — {APP_NAME}")
        self.pipeline_pane.editor.setProperty("startFolder", str(project.folder))
        self._failures_shown.clear()
        self.statusBar().showMessage(f"Opened {project.folder} ({len(project.pairs)} pairs)", 8000)

    def _pair_changed(self, pair_id: str) -> None:
        ids = self.document.pair_ids
        self.pair_label.setText(f"Pair {pair_id}  ({ids.index(pair_id) + 1} of {len(ids)})")
        self._save_state(pair_id)

    # ------------------------------------------------------------------ saving
    def undo(self) -> None:
        self._in_pane("undo")

    def redo(self) -> None:
        self._in_pane("redo")

    def _in_pane(self, name: str) -> None:
        """Undo and redo act on the pane on show only; a pane without a history says so."""
        pane = self.tabs.currentWidget()
        if hasattr(pane, name):
            return getattr(pane, name)()
        tab = self.tabs.tabText(self.tabs.currentIndex())
        self.statusBar().showMessage(f"Nothing to {name} in the {tab} pane", 6000)

    def save_annotations(self) -> bool:
        failures = self.document.save_all()
        if failures:
            show_error(self, "Annotations not saved", self._failure_text(failures))
            return False
        self.statusBar().showMessage("All annotations saved", 5000)
        return True

    @staticmethod
    def _failure_text(failures: dict[str, str]) -> str:
        lines = [f"{pair}: {message}" for pair, message in failures.items()]
        return (
            "These pairs' annotations could not be saved:\n\n"
            + "\n".join(lines)
            + "\n\nThe strokes are still here; fix the cause "
            "(disk full, permissions) and save again (Ctrl+S)."
        )

    def _save_failed(self, pair_id: str, message: str) -> None:
        if not pair_id:  # a change to the project file itself
            show_error(
                self, "Project file not saved", f"{message}\n\nThe annotations are not affected."
            )
            return
        if pair_id in self._failures_shown:
            return
        self._failures_shown.add(pair_id)
        show_error(self, "Annotations not saved", self._failure_text({pair_id: message}))

    def _save_state(self, pair_id: str) -> None:
        saver = self.document.saver
        if saver is not None and pair_id not in saver.errors:
            self._failures_shown.discard(pair_id)
        if pair_id != self.document.current_pair:
            return
        dirty = self.document.dirty_pairs()
        errors = dict(saver.errors) if saver is not None else {}
        if errors:
            self.save_label.setText(f"⚠ {len(errors)} pair(s) not saved")
        elif dirty:
            self.save_label.setText("Saving…")
        else:
            self.save_label.setText("All saved")

    def _save_before_leaving(self, what: str) -> bool:
        """Save everything; when that fails ask whether to go on (losing unsaved strokes)."""
        if self.document.project is None:
            return True
        failures = self.document.save_all()
        if not failures:
            return True
        answer = QtWidgets.QMessageBox.warning(
            self,
            "Annotations not saved",
            self._failure_text(failures) + f"\n\nDiscard the unsaved strokes and go on {what}?",
            QtWidgets.QMessageBox.StandardButton.Retry
            | QtWidgets.QMessageBox.StandardButton.Discard
            | QtWidgets.QMessageBox.StandardButton.Cancel,
            QtWidgets.QMessageBox.StandardButton.Retry,
        )
        if answer == QtWidgets.QMessageBox.StandardButton.Retry:
            return self._save_before_leaving(what)
        return answer == QtWidgets.QMessageBox.StandardButton.Discard

    # ------------------------------------------------------------------ window state
    def _restore(self) -> None:
        geometry = self.settings.value("window/geometry")
        if geometry is not None:
            self.restoreGeometry(geometry)
        state = self.settings.value("window/state")
        if state is not None:
            self.restoreState(state)
        tab = self.settings.value("window/pane")
        if tab is not None:
            self.tabs.setCurrentIndex(int(tab))

    def closeEvent(self, event: QtGui.QCloseEvent) -> None:
        if not self._save_before_leaving("closing"):
            event.ignore()
            return
        for pane in self.panes():
            if hasattr(pane, "shutdown"):
                pane.shutdown()
        if self._pairs_hidden:  # remember the user's choice, not the pane's
            self.browser_dock.show()
        self.settings.setValue("window/geometry", self.saveGeometry())
        self.settings.setValue("window/state", self.saveState())
        self.settings.setValue("window/pane", self.tabs.currentIndex())
        self.settings.sync()
        self.document.close()
        event.accept()

    def _tab_changed(self, index: int) -> None:
        pane = self.tabs.widget(index)
        self._pairs_panel_for(pane)
        if hasattr(pane, "activated"):
            pane.activated()
        view = getattr(pane, "view", None)
        if view is not None and hasattr(view, "viewport"):
            view.viewport().setFocus()

    # ------------------------------------------------------------------ help
    def shortcut_sections(self) -> list[tuple[str, list[tuple[str, str]]]]:
        """Help > Keyboard shortcuts: the window's keys, then each pane's own (its
        ``shortcuts()``)."""
        window = [
            ("Ctrl+O / Ctrl+N", "open / make a project"),
            ("Ctrl+S", "save annotations"),
            ("Ctrl+Z / Ctrl+Shift+Z", "undo / redo"),
            (f"Ctrl+1 … Ctrl+{len(PANES)}", ", ".join(PANES) + " pane"),
            ("PgUp / PgDn", "previous / next pair"),
            ("F", "fit the image"),
            ("1 / 2 / 3", "left / right / both views"),
            ("Wheel, middle-drag", "zoom, pan (left-drag pans outside the drawing tools)"),
            ("F5 / Shift+F5", "run on this pair / all pairs"),
            ("Ctrl+.", "cancel the run"),
            ("F1", "this list"),
        ]
        annotate = [
            ("B / P / E / S", "brush, polyline, eraser, select"),
            ("[ / ]", "smaller / larger brush"),
            ("N", "new line instance"),
            ("Delete", "delete the selected line"),
            ("T", "tolerance band"),
            ("Enter / Esc", "finish / cancel a polyline"),
        ]
        sections = [("Everywhere", window)]
        for name, pane in zip(PANES, self.panes(), strict=True):
            rows = list(pane.shortcuts()) if hasattr(pane, "shortcuts") else []
            if pane is self.annotate_pane and not rows:
                rows = annotate
            if rows:
                sections.append((f"{name} pane", rows))
        return sections

    def show_shortcuts(self) -> None:
        parts = []
        for title, rows in self.shortcut_sections():
            parts.append(f"<tr><td colspan=2><br><b><u>{title}</u></b></td></tr>")
            parts += [f"<tr><td><b>{k}</b>&nbsp;&nbsp;</td><td>{v}</td></tr>" for k, v in rows]
        QtWidgets.QMessageBox.information(
            self, "Keyboard shortcuts", "<table>" + "".join(parts) + "</table>"
        )

    def _pairs_panel_for(self, pane: QtWidgets.QWidget) -> None:
        """Hide the Pairs panel on panes where it does nothing; bring it back (unless the user
        closed it)."""
        wanted = self.tabs.tabText(self.tabs.indexOf(pane)) not in NO_PAIR_LIST
        if not wanted and self.browser_dock.isVisible():
            self._pairs_hidden = True
            self.browser_dock.hide()
        elif wanted and self._pairs_hidden:
            self._pairs_hidden = False
            self.browser_dock.show()

    def show_about(self) -> None:
        QtWidgets.QMessageBox.about(
            self,
            "About Catenary",
            "<b>Catenary</b><br>Detects overhead energy lines and their 3D "
            "position in stereo footage (the method of the dissertation, "
            "chapter 3), with annotation and chapter-4 scoring.",
        )


def _excepthook(window_ref: list) -> callable:
    def hook(kind, exc, tb) -> None:
        if issubclass(kind, KeyboardInterrupt):
            sys.__excepthook__(kind, exc, tb)
            return
        traceback.print_exception(kind, exc, tb)
        parent = window_ref[0] if window_ref else None
        with contextlib.suppress(Exception):  # never let the hook itself fail
            show_error(parent, "Something went wrong", plain_message(exc))

    return hook


def main(argv: list[str] | None = None) -> int:
    """Start the app; ``argv`` is ``[PROJECT]`` (optional)."""
    argv = list(sys.argv[1:] if argv is None else argv)
    project = argv[0] if argv else None
    app = QtWidgets.QApplication.instance() or QtWidgets.QApplication([sys.argv[0]])
    app.setApplicationName(APP_NAME)
    app.setOrganizationName("Catenary")
    pg.setConfigOptions(imageAxisOrder="row-major", antialias=False)
    window = MainWindow()
    window_ref = [window]
    sys.excepthook = _excepthook(window_ref)
    window.show()
    opened = window.open_project(project) if project else window.open_sample()
    if not opened:
        window.statusBar().showMessage(
            "No project open: File > Open project… (Ctrl+O), New project… (Ctrl+N) "
            "or Open the sample project"
        )
    return app.exec()
