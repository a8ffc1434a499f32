"""The Sync pane: step two raw streams independently, mark anchors, fit the sync model, export
pairs.

The dissertation's tool (3.1) stepped each recording frame by frame, undistorted
and rectified, until a person saw the two frames match. This pane does that over
:mod:`annotations.footage` (frame-exact indexed streams) and
:mod:`annotations.sync_model` (the images' proposal through the anchors, drops,
margins), :mod:`annotations.sync` (the sync file) and :mod:`annotations.sync_export`:
every number it shows comes from them.

- Views: left and right side by side with row guides (raw, or undistorted and
  rectified with the calibration), or overlaid (blend, difference, anaglyph).
  Click a feature in both views: the row difference (rectification or sync
  error), the disparity and the depth are shown.
- Stepping: left A/D, right J/L (Shift: 10 frames), both arrows, jump to a frame,
  lock the streams at their offset, or follow the sync model.
- On opening, the images propose every left frame's right frame with a margin
  (:mod:`annotations.sync_alignment`); anchors (M) constrain the proposal, with
  undo and redo (Ctrl+Z, Ctrl+Shift+Z). The offset per frame, the drops and the
  unsure stretches are plotted and listed; O goes to the next unsure stretch.
- Export (Ctrl+E) writes rectified, cropped pairs into the project in a worker.

The pane lives in the app (``catenary gui PROJECT``, Sync tab); ``catenary sync``
(:mod:`gui.cli.commands.sync`) does the same headless.

Modules: this one wires the pane (project, footage, stepping, saving, export);
:mod:`gui.qt.sync_anchors` changes the anchors (undo, redo) and refits the model in a worker,
:mod:`gui.qt.sync_display` builds its widgets and draws, :mod:`gui.qt.sync_views` holds
the stream views and display rectifier, :mod:`gui.qt.sync_plots` the model plot,
:mod:`gui.qt.sync_export` the export dialog, :mod:`gui.qt.sync_open` the opening of footage.
"""

from __future__ import annotations

import dataclasses
import threading
from collections import OrderedDict
from pathlib import Path
from typing import Any

import numpy as np
from PySide6 import QtCore, QtWidgets

from annotations.footage import FootageStream
from annotations.sync import (
    SYNC_FILE,
    SyncState,
    footage_reference,
    load_sync,
    resolve_footage,
    save_sync,
)
from annotations.sync_model import Anchor, SyncModel
from pipeline.calibration import StereoCalibration
from pipeline.errors import CatenaryError, InputError
from pipeline.progress import CancelToken

from .dialogs import show_error
from .sync_anchors import SyncPaneAnchors
from .sync_display import KEYS, SyncPaneDisplay
from .sync_export import ExportDialog
from .sync_open import OpenedFootage, OpenFootageDialog, index_cache_dir, open_pair
from .sync_views import DisplayRectifier
from .workers import Worker, WorkerSlot


class SyncPane(SyncPaneAnchors, SyncPaneDisplay, QtWidgets.QWidget):
    """Footage synchronisation: views, stepping, anchors, proposal and model, export.

    ``source`` is the main window's project document (its ``project`` is used and
    followed), an :class:`annotations.project.Project`, a project folder, or None;
    ``left``/``right`` open footage directly and ``calibration`` (a
    :class:`StereoCalibration` or a calibration file) is used when there is no project.
    """

    message = QtCore.Signal(str)
    framesChanged = QtCore.Signal(int, int)
    modelChanged = QtCore.Signal()
    footageOpened = QtCore.Signal()
    pairsExported = QtCore.Signal(object)

    SAVE_DELAY_MS = 600
    DISPLAY_CACHE_BYTES = 128 * 1024 * 1024
    PREFETCH_DELAY_MS = 200
    PREFETCH_FRAMES = (
        12  # decoded behind the current frames while idle, so stepping back is a cache hit
    )
    PREFETCH_AHEAD = 4  # and ahead, so stepping on at a person's pace is one too

    def __init__(
        self,
        source: Any = None,
        left: str | Path | None = None,
        right: str | Path | None = None,
        calibration: StereoCalibration | str | Path | None = None,
        parent: QtWidgets.QWidget | None = None,
    ):
        super().__init__(parent)
        self.document = source if hasattr(source, "projectOpened") else None
        self.project = None
        self._own_calibration = calibration
        self.calibration: StereoCalibration | None = None
        self.display: DisplayRectifier | None = None
        self.left: FootageStream | None = None
        self.right: FootageStream | None = None
        self.state: SyncState | None = None
        self.model: SyncModel | None = None
        self.model_error = ""
        self._undo: list[tuple[tuple[Anchor, ...], str]] = []
        self._redo: list[tuple[tuple[Anchor, ...], str]] = []
        self.i = self.j = 0
        self.points: dict[str, tuple[float, float] | None] = {"left": None, "right": None}
        self.sync_path: Path | None = None
        self._pending_open: tuple[Path, Path] | None = None
        self._display_cache: OrderedDict[tuple, np.ndarray] = OrderedDict()
        self._display_bytes = 0
        self.open_slot = WorkerSlot(self)
        self.open_slot.busyChanged.connect(self._opening)
        self._refit_worker: Worker | None = None  # aligning through the anchors, not yet shown
        self._free = None  # the images' alignment without anchors (flags contradicting anchors)
        self._save_timer = QtCore.QTimer(self)
        self._save_timer.setSingleShot(True)
        self._save_timer.setInterval(self.SAVE_DELAY_MS)
        self._save_timer.timeout.connect(self.save_state)
        self._plot_timer = QtCore.QTimer(self)
        self._plot_timer.setSingleShot(True)
        self._plot_timer.setInterval(150)
        self._plot_timer.timeout.connect(lambda: self.model_panel.set_current(self.i))
        self._prefetch_timer = QtCore.QTimer(self)
        self._prefetch_timer.setSingleShot(True)
        self._prefetch_timer.setInterval(self.PREFETCH_DELAY_MS)
        self._prefetch_timer.timeout.connect(self._prefetch)
        self._prefetch_cancel: CancelToken | None = None
        self._prefetch_thread: threading.Thread | None = None
        self._build()
        self._build_actions()
        self._set_enabled(False)
        if self.document is not None:
            self.document.projectOpened.connect(self._document_project_opened)
            if getattr(self.document, "project", None) is not None:
                self._document_project_opened()
        elif source is not None:
            from annotations.project import Project, open_project

            self.set_project(source if isinstance(source, Project) else open_project(source))
        if self.project is None:
            self._load_own_calibration()
        if left is not None and right is not None:
            self.open_footage(Path(left), Path(right))

    # ------------------------------------------------------------------ project and footage
    def _document_project_opened(self) -> None:
        project = getattr(self.document, "project", None)
        if (
            project is not None
            and self.project is not None
            and project.folder == self.project.folder
            and self.left is not None
        ):
            self.project = project
            return
        self.set_project(project)

    def set_project(self, project) -> None:
        """Use ``project``: its footage calibration (the footage's own, else the project's) and its
        footage (from the project file or footage/sync.json)."""
        self.close_footage()
        self.project = project
        self.calibration, self.display = None, None
        if project is None:
            self._load_own_calibration()
            return
        self.sync_path = project.folder / SYNC_FILE
        if project.calibration_path is not None or (project.footage or {}).get("calibration"):
            try:
                self._set_calibration(project.footage_calibration())
            except CatenaryError as exc:
                self.message.emit(
                    f"Sync: the project's calibration cannot be read ({exc}); raw display only"
                )
        state = self._read_state()
        footage = project.footage or {}
        left = footage.get("left") or (state.left if state else None)
        right = footage.get("right") or (state.right if state else None)
        if left and right:
            paths = (resolve_footage(left, project.folder), resolve_footage(right, project.folder))
            if self.document is not None and not self.isVisible():
                self._pending_open = paths  # index when the pane is first shown
            else:
                self.open_footage(*paths)
        else:
            self.info.setText(
                f"Project {project.name!r} has no footage yet: open two streams to sync "
                "(video files or image folders)."
            )

    def _read_state(self) -> SyncState | None:
        if self.sync_path is None or not self.sync_path.is_file():
            return None
        try:
            return load_sync(self.sync_path)
        except CatenaryError as exc:
            show_error(self, "The sync file cannot be read", exc)
            return None

    def _load_own_calibration(self) -> None:
        calibration = self._own_calibration
        if calibration is None:
            return
        if not isinstance(calibration, StereoCalibration):
            from pipeline.calibration_io import load_calibration

            try:
                calibration = load_calibration(calibration)
            except CatenaryError as exc:
                show_error(self, "The calibration cannot be read", exc)
                return
        self._set_calibration(calibration)

    def _set_calibration(self, calibration: StereoCalibration) -> None:
        self.calibration = calibration
        self.display = DisplayRectifier(calibration)
        self._clear_display_cache()

    def showEvent(self, event) -> None:
        super().showEvent(event)
        if self._pending_open is not None:
            paths, self._pending_open = self._pending_open, None
            QtCore.QTimer.singleShot(0, lambda: self.open_footage(*paths))

    def open_footage_dialog(self) -> None:
        start = self.project.folder if self.project is not None else None
        dialog = OpenFootageDialog(self, start)
        if dialog.exec() == QtWidgets.QDialog.DialogCode.Accepted:
            left, right = dialog.paths()
            if not str(left) or not str(right) or str(left) == "." or str(right) == ".":
                show_error(self, "Open footage", "Choose both a left and a right stream.")
                return
            self.open_footage(left, right)

    def open_footage(self, left: Path, right: Path, allow_truncated: bool = False) -> Worker | None:
        """Index both streams in a worker (progress bar, cancel); the views fill when done."""
        running = self.open_slot.worker
        if self.open_slot.busy and (running.result is not None or running.error is not None):
            self.open_slot.wait(5000)  # it has delivered its result and is finishing
        if self.open_slot.busy:
            return None
        cache = index_cache_dir(self.project.folder if self.project is not None else None)
        worker = Worker(
            open_pair,
            Path(left),
            Path(right),
            cache,
            allow_truncated,
            self.calibration,
            label="index",
        )
        worker.progressed.connect(
            lambda f, msg: (self.open_progress.setValue(int(f * 1000)), self.info.setText(msg))
        )
        worker.succeeded.connect(lambda result: self._opened(result, left, right))
        worker.failed.connect(self._open_failed)
        worker.cancelled.connect(lambda: self.info.setText("Opening the footage was cancelled."))
        self.close_footage()
        self.info.setText(f"Indexing {Path(left).name} and {Path(right).name}…")
        return self.open_slot.start(worker)

    def _opening(self, busy: bool) -> None:
        self.open_progress.setVisible(busy)
        self.open_cancel.setVisible(busy)
        self.open_button.setEnabled(not busy)

    def _open_failed(self, message: str) -> None:
        self.info.setText("The footage could not be opened.")
        show_error(self, "The footage cannot be opened", message)

    def _opened(self, result: OpenedFootage, left: Path, right: Path) -> None:
        if result.truncated:
            self.info.setText("The footage is truncated.")
            answer = QtWidgets.QMessageBox.question(
                self,
                "Truncated footage",
                f"{result.truncated}\n\nOpen the frames that decode anyway?",
            )
            if answer == QtWidgets.QMessageBox.StandardButton.Yes:
                QtCore.QTimer.singleShot(
                    0, lambda: self.open_footage(left, right, allow_truncated=True)
                )
            return
        self._footage_opened(result.left, result.right, result.proposal, result.proposal_error)

    def _footage_opened(
        self,
        left: FootageStream,
        right: FootageStream,
        proposal: SyncModel | None,
        proposal_error: str = "",
    ) -> None:
        self.left, self.right = left, right
        self._clear_display_cache()
        folder = self.project.folder if self.project is not None else None
        state = self._read_state() if self.sync_path is not None else None
        refs = (footage_reference(left.path, folder), footage_reference(right.path, folder))
        if state is not None and (
            resolve_footage(state.left, folder).resolve(),
            resolve_footage(state.right, folder).resolve(),
        ) == (left.path.resolve(), right.path.resolve()):
            self.state = dataclasses.replace(state, left=refs[0], right=refs[1])
        else:
            self.state = SyncState(refs[0], refs[1])
        for view, stream in (("left", left), ("right", right)):
            spin = self.spins[view]
            spin.blockSignals(True)
            spin.setMaximum(stream.frame_count - 1)
            spin.blockSignals(False)
        self._undo, self._redo = [], []
        self.model_panel.plot.setXRange(0, max(1, left.frame_count - 1), padding=0.01)
        self._set_enabled(True)
        self._free = proposal.alignment if proposal is not None else None
        # the opening worker aligned the streams without anchors (or said why it cannot)
        self._show_model(proposal, proposal_error)
        if self.state.anchors:
            self._start_refit()
        i = min(self.state.left_frame, left.frame_count - 1)
        j = min(self.state.right_frame, right.frame_count - 1)
        self.set_frames(i, j, follow=False, save=False)
        self.view.fit()
        self.footageOpened.emit()
        self.message.emit(
            f"Sync: {left.path.name} ({left.frame_count} frames) and "
            f"{right.path.name} ({right.frame_count} frames) indexed"
        )

    def close_footage(self) -> None:
        self._stop_prefetch(wait=True)
        self._cancel_refit()
        self._free = None
        if self._save_timer.isActive():
            self._save_timer.stop()
            self.save_state()
        for stream in (self.left, self.right):
            if stream is not None:
                stream.close()
        self.left = self.right = None
        self.state = self.model = None
        self._clear_display_cache()
        self.view.clear_images()
        self.points = {"left": None, "right": None}
        self.view.set_points(self.points)
        self.model_panel.show_model((), None)
        self._set_enabled(False)

    # ------------------------------------------------------------------ stepping
    def step(self, view: str, n: int) -> None:
        if self.left is None:
            return
        if view == "both" or self.lock_check.isChecked():
            self.set_frames(self.i + n, self.j + n, follow=False)
        elif view == "left":
            self.set_frames(self.i + n, None)
        else:
            self.set_frames(None, self.j + n, follow=False)

    def jump(self, view: str, value: int) -> None:
        if self.left is None:
            return
        if view == "left" and value != self.i:
            if self.lock_check.isChecked():
                self.set_frames(value, self.j + value - self.i, follow=False)
            else:
                self.set_frames(value, None)
        elif view == "right" and value != self.j:
            if self.lock_check.isChecked():
                self.set_frames(self.i + value - self.j, value, follow=False)
            else:
                self.set_frames(None, value, follow=False)

    def set_frames(
        self, i: int | None, j: int | None, follow: bool = True, save: bool = True
    ) -> None:
        """Show left frame ``i`` and right frame ``j`` (None keeps one; clamped to the streams)."""
        if self.left is None:
            return
        i = self.i if i is None else int(np.clip(i, 0, self.left.frame_count - 1))
        if follow and self.follow_check.isChecked() and self.model is not None:
            j = self.model.propose(i).right
        j = self.j if j is None else int(np.clip(j, 0, self.right.frame_count - 1))
        self.i, self.j = i, j
        for view, value in (("left", i), ("right", j)):
            spin = self.spins[view]
            if spin.value() != value:
                spin.blockSignals(True)
                spin.setValue(value)
                spin.blockSignals(False)
        self.refresh()
        # the plots follow the current frame, coalesced while stepping fast
        self._plot_timer.start()
        self._stop_prefetch()
        self._prefetch_timer.start()
        self.framesChanged.emit(i, j)
        if save:
            self._save_timer.start()

    def _prefetch(self) -> None:
        """Decode the frames just before the current ones in a background thread (streams are
        thread-safe)."""
        if self.left is None:
            return
        token = CancelToken()
        jobs = [(self.left, self.i), (self.right, self.j)]

        def work() -> None:
            for stream, centre in jobs:
                try:
                    stream.prefetch(centre, self.PREFETCH_FRAMES, self.PREFETCH_AHEAD, cancel=token)
                except CatenaryError:
                    return  # shown when the person gets there

        self._prefetch_cancel = token
        self._prefetch_thread = threading.Thread(target=work, name="sync-prefetch", daemon=True)
        self._prefetch_thread.start()

    def _stop_prefetch(self, wait: bool = False) -> None:
        self._prefetch_timer.stop()
        if self._prefetch_cancel is not None:
            self._prefetch_cancel.cancel()
        if wait and self._prefetch_thread is not None:
            self._prefetch_thread.join(5.0)

    def toggle_rectified(self) -> None:
        """V: raw <-> rectified; says why when the calibration cannot rectify this footage."""
        if self.left is None:
            return
        why = self._rectification_usable()
        if why is not None:
            self.measure.setText(f"Rectified display unavailable: {why}.")
            self.message.emit(f"Sync: rectified display unavailable: {why}")
            return
        self.mode_combo.setCurrentIndex(1 - self.mode_combo.currentIndex())

    def _focus_spin(self, view: str) -> None:
        self.spins[view].setFocus()
        self.spins[view].selectAll()

    def _spin_done(self) -> None:
        """Enter in a frame box: the view takes the focus back, so that A/D and J/L step again."""
        if any(spin.hasFocus() for spin in self.spins.values()):
            self.view.setFocus()

    def _lock_toggled(self, on: bool) -> None:
        if on and self.follow_check.isChecked():
            self.follow_check.setChecked(False)

    def _follow_toggled(self, on: bool) -> None:
        if on:
            if self.lock_check.isChecked():
                self.lock_check.setChecked(False)
            self.go_to_match()

    def go_to_match(self) -> None:
        if self.model is None or self.left is None:
            return
        self.set_frames(self.i, self.model.propose(self.i).right, follow=False)

    def next_unsure(self) -> None:
        """O: go to the next unsure stretch after the current left frame (wrapping), at its best
        guess."""
        if self.model is None:
            return
        stretches = self.model.unsure_stretches()
        if not stretches:
            self.message.emit("Sync: no unsure stretch: every match is clear")
            return
        after = [s for s in stretches if s[0] > self.i]
        first = (after or stretches)[0][0]
        self.set_frames(first, self.model.propose(first).right, follow=False)
        self.message.emit(f"Sync: unsure stretch at left {first}")

    def shortcuts(self) -> list[tuple[str, str]]:
        """(keys, what they do) of this pane, for the main window's F1 list."""
        return list(KEYS)

    # ------------------------------------------------------------------ saving
    def save_state(self) -> None:
        if self.state is None or self.sync_path is None:
            return
        self.state = dataclasses.replace(self.state, left_frame=self.i, right_frame=self.j)
        try:
            save_sync(self.state, self.sync_path, self.model)
        except CatenaryError as exc:
            show_error(self, "The sync state was not saved", exc)

    # ------------------------------------------------------------------ export
    def export_dialog(self) -> ExportDialog | None:
        if self.left is None:
            return None
        dialog = ExportDialog(self)
        dialog.setModal(True)
        dialog.show()
        return dialog

    def export_project(self, parent: QtWidgets.QWidget):
        """The project to export into: the open one, else one the person picks or creates."""
        if self.project is not None:
            if self.document is not None and getattr(self.document, "store", None) is not None:
                return self.document.store.project
            return self.project
        folder = QtWidgets.QFileDialog.getExistingDirectory(
            parent, "Project folder to export into (existing or new, empty)"
        )
        if not folder:
            return None
        from annotations.project import PROJECT_FILE, create_project, open_project

        folder = Path(folder)
        if (folder / PROJECT_FILE).is_file():
            project = open_project(folder)
        else:
            if self.calibration is None:
                raise InputError(
                    "a new project needs a calibration: start with --calib FILE, "
                    "or export into a project that has one"
                )
            project = create_project(folder, folder.name, self.calibration)
        self.project = project
        self.sync_path = project.folder / SYNC_FILE
        if self.state is not None:
            refs = (
                footage_reference(self.left.path, project.folder),
                footage_reference(self.right.path, project.folder),
            )
            self.state = dataclasses.replace(self.state, left=refs[0], right=refs[1])
            self.save_state()
        if self.calibration is None and project.calibration_path is not None:
            self._set_calibration(project.footage_calibration())
            self._update_mode_choice()
        return project

    def exported(self, result) -> None:
        """An export finished: keep the project it produced (through the document's saver in the
        app)."""
        document = self.document
        if document is not None and getattr(document, "store", None) is not None:
            document.saver.update_project(lambda store: store.refresh())  # the export saved them
            document.saver.flush()
            self.project = document.store.project
            document.pairs_added(result.added)
        else:
            self.project = result.project
        self.pairsExported.emit(result)
        self.message.emit(f"Sync: {len(result.added)} pair(s) exported")

    # ------------------------------------------------------------------ misc
    def show_keys(self) -> None:
        text = "<table>" + "".join(
            f"<tr><td><b>{k}</b>&nbsp;&nbsp;</td><td>{what}</td></tr>" for k, what in KEYS
        )
        QtWidgets.QMessageBox.information(self, "Sync pane keys", text + "</table>")

    def shutdown(self) -> None:
        """Stop workers and save the sync state (the main window calls this on close)."""
        self._stop_prefetch(wait=True)
        self._cancel_refit()
        self.open_slot.cancel()
        self.open_slot.wait()
        if self._save_timer.isActive():
            self._save_timer.stop()
        self.save_state()

    def closeEvent(self, event) -> None:
        self.shutdown()
        super().closeEvent(event)
