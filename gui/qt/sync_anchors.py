"""The Sync pane's anchors: mark, move and delete them with undo and redo, and refit the sync
model through them in a worker (3.1).

A mixin of :class:`gui.qt.sync_pane.SyncPane` (its state, model, views and messages): every
change of the anchors aligns the streams again (:func:`annotations.sync_model.fit_sync`) off
the UI thread; a newer change cancels an older refit, and anchors the alignment cannot use
are put back as they were.
"""

from __future__ import annotations

import dataclasses

from annotations.sync_model import Anchor, SyncModel, fit_sync

from .dialogs import show_error
from .workers import Worker


class SyncPaneAnchors:
    """Anchors, undo and redo, and the refit of the model (mixed into the Sync pane)."""

    def mark_anchor(self) -> None:
        if self.state is None:
            return
        anchor = Anchor(self.i, self.j)
        before = next((a for a in self.state.anchors if a.left == anchor.left), None)
        if before == anchor:
            return
        what = (
            f"moved anchor at left {anchor.left} from right {before.right} to {anchor.right}"
            if before
            else f"added anchor left {anchor.left} = right {anchor.right}"
        )
        self._change_anchors(self.state.with_anchor(anchor).anchors, what, show=True)

    def delete_anchor(self, anchor: Anchor) -> None:
        if self.state is None:
            return
        self._change_anchors(
            self.state.without_anchor(anchor).anchors,
            f"removed anchor left {anchor.left} = right {anchor.right}",
        )

    def _change_anchors(
        self, anchors: tuple[Anchor, ...], what: str, show: bool = False, record: bool = True
    ) -> None:
        """Set the anchors and refit them in a worker; kept for undo unless ``record`` is False.

        Anchors the alignment cannot use are put back as they were (a dialog when ``show``)."""
        previous = self.state.anchors
        self.state = dataclasses.replace(self.state, anchors=anchors)
        if record:
            self._undo.append((previous, what))
            self._redo.clear()
        self.message.emit(f"Sync: {what}")
        self._update_texts()
        self._start_refit((previous, record, show))

    @property
    def refitting(self) -> bool:
        """An alignment through changed anchors is running or its result is not shown yet."""
        return self._refit_worker is not None

    def _cancel_refit(self) -> None:
        worker, self._refit_worker = self._refit_worker, None
        if worker is not None:
            worker.cancel()
            worker.wait()

    def _start_refit(self, undo: tuple[tuple[Anchor, ...], bool, bool] | None = None) -> None:
        """Align the streams through the current anchors in a worker (a newer change cancels it).

        ``undo`` is (anchors before, recorded, show a dialog): what to restore if these fail."""
        if self.left is None or self.state is None:
            return
        self._cancel_refit()
        worker = Worker(
            fit_sync,
            self.state.anchors,
            self.left.index,
            self.right.index,
            free=self._free,
            label="align",
        )
        worker.succeeded.connect(lambda model, w=worker: self._refitted(w, model))
        worker.failed.connect(lambda error, w=worker: self._refit_failed(w, error, undo))
        worker.progressed.connect(
            lambda f, _msg: self.info.setText(f"Aligning through the anchors… {int(100 * f)} %")
        )
        self._refit_worker = worker
        worker.start()

    def _refitted(self, worker: Worker, model: SyncModel) -> None:
        if worker is not self._refit_worker:
            return  # superseded by a newer change
        self._refit_worker = None
        self._show_model(model)
        self._save_timer.start()
        self._update_texts()

    def _refit_failed(self, worker: Worker, error: str, undo) -> None:
        if worker is not self._refit_worker:
            return
        self._refit_worker = None
        if undo is None:  # the saved anchors cannot be used: say so, keep the images' proposal
            self.model_error = error
            self.message.emit(f"Sync: the saved anchors cannot be used: {error}")
            return
        previous, recorded, show = undo
        if recorded and self._undo:
            self._undo.pop()
        self.state = dataclasses.replace(self.state, anchors=previous)
        if show:
            show_error(self, "This anchor cannot be used", error)
        self.message.emit(f"Sync: anchor change undone: {error}")
        self._start_refit()

    def undo(self) -> None:
        """Ctrl+Z: undo the last anchor change and say what was undone."""
        if self.state is None or not self._undo:
            self.message.emit("Sync: nothing to undo")
            return
        anchors, what = self._undo.pop()
        self._redo.append((self.state.anchors, what))
        self._change_anchors(anchors, f"undone: {what}", record=False)

    def redo(self) -> None:
        """Ctrl+Shift+Z: redo the last undone anchor change."""
        if self.state is None or not self._redo:
            self.message.emit("Sync: nothing to redo")
            return
        anchors, what = self._redo.pop()
        self._undo.append((self.state.anchors, what))
        self._change_anchors(anchors, f"redone: {what}", record=False)

    def _delete_selected(self) -> None:
        anchor = self.model_panel.selected_anchor()
        if anchor is not None:
            self.delete_anchor(anchor)

    def _show_model(self, model: SyncModel | None, error: str = "") -> None:
        self.model, self.model_error = model, error
        self.model_panel.show_model(self.state.anchors if self.state else (), model, error)
        self.model_panel.set_current(self.i)
        has_model = model is not None
        self.match_button.setEnabled(has_model)
        self.follow_check.setEnabled(has_model)
        if not has_model:
            self.follow_check.setChecked(False)
        self.modelChanged.emit()
