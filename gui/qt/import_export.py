"""The Annotations menu: import and export truth (:mod:`annotations.formats`), pre-annotate from a
run.

Import into the current pair: LabelMe ``.json``, mask ``.png``, BSDS ``.mat``; into every pair of
the project: a COCO instance ``.json``. Export the current pair in those three formats, or every
annotated pair as one COCO file or one file per pair. *Pre-annotate from a run* turns a run's
detected lines into truth for the pairs without truth (:func:`annotations.preannotate.preannotate`).
Every change to a pair's truth is one undo step of that pair and is saved like a stroke; long work
runs in a worker with a progress dialog and Cancel.
"""

from __future__ import annotations

from pathlib import Path

from PySide6 import QtCore, QtGui, QtWidgets

from annotations import formats
from annotations.preannotate import preannotate
from annotations.run_records import open_project_run
from annotations.truth import Truth
from pipeline.errors import Cancelled, CatenaryError, InputError
from pipeline.fileio import read_image
from pipeline.progress import report

from .dialogs import run_with_progress, show_error

PAIR_FORMATS = {
    "LabelMe JSON (*.json)": "labelme",
    "Mask PNG, 16-bit ids (*.png)": "mask",
    "BSDS boundaries (*.mat)": "mat",
}
SUFFIX = {"labelme": ".json", "mask": ".png", "mat": ".mat"}
REPLACE, ADD = "replace", "add"


def export_pair(truth: Truth, path: str | Path, fmt: str) -> Path:
    """Write one pair's truth as ``fmt`` (labelme, mask, mat)."""
    if fmt == "labelme":
        return formats.export_labelme(truth, path, f"{truth.pair_id}_left.png")
    if fmt == "mask":
        return formats.export_mask_png(truth, path)
    if fmt == "mat":
        return formats.export_bsds_mat(truth, path)
    raise InputError(f"unknown truth format {fmt!r} (use labelme, mask or mat)")


def merged(current: Truth, imported: Truth) -> Truth:
    """``current`` plus the lines of ``imported`` under new ids (their strokes and labels kept)."""
    import dataclasses

    for line in imported.lines:
        current = current.with_line(dataclasses.replace(line, id=current.next_line_id(), color=""))
    return current


def save_view_dialog(parent: QtWidgets.QWidget, view) -> None:
    """Save what a pane's image view shows (image and overlays at the screen's zoom) as a PNG."""
    if view is None or not hasattr(view, "graphics"):
        QtWidgets.QMessageBox.information(
            parent, "Save view as image", "This pane has no image view."
        )
        return
    path, _ = QtWidgets.QFileDialog.getSaveFileName(
        parent, "Save view as image", "view.png", "PNG image (*.png);;JPEG image (*.jpg)"
    )
    if path and not view.graphics.grab().save(path):
        show_error(parent, "Cannot save the view", f"{path}: could not write the image")


class AnnotationFiles(QtCore.QObject):
    """The menu actions of the Annotate pane that read or write truth files."""

    def __init__(self, pane):
        super().__init__(pane)
        self.pane = pane
        self.document = pane.document

    # ------------------------------------------------------------------ menu
    def populate_menu(self, menu: QtWidgets.QMenu) -> None:
        """Add the import, export and pre-annotate actions to ``menu``."""

        def add(text: str, slot, tip: str) -> QtGui.QAction:
            action = menu.addAction(text)
            action.setStatusTip(tip)
            action.triggered.connect(slot)
            return action

        add(
            "&Import truth into this pair…",
            self.import_pair_dialog,
            "Read LabelMe .json, a mask .png or a BSDS .mat as this pair's truth",
        )
        add(
            "Import &COCO truth into the project…",
            self.import_coco_dialog,
            "Read a COCO instance .json; its images are matched to pairs by name",
        )
        menu.addSeparator()
        add(
            "&Export this pair's truth…",
            self.export_pair_dialog,
            "Write this pair's truth as LabelMe, mask or .mat",
        )
        add(
            "Export all truth as C&OCO JSON…",
            self.export_coco_dialog,
            "Every annotated pair in one COCO instance file "
            "(segmentation polygons of each line's band)",
        )
        add(
            "Export all truth to a &folder…",
            self.export_folder_dialog,
            "One LabelMe, mask or .mat file per annotated pair",
        )
        menu.addSeparator()
        add(
            "&Pre-annotate from a run…",
            self.preannotate_dialog,
            "Turn a run's detected lines into truth for the pairs without truth",
        )

    # ------------------------------------------------------------------ helpers
    def _ready(self) -> bool:
        if self.document.project is None:
            show_error(self.pane, "No project", "Open a project first (File > Open project…).")
            return False
        return True

    def _truth_of(self, pair_id: str) -> Truth | None:
        """The pair's current truth (with unsaved strokes) when it was opened, else its file (or
        None)."""
        history = self.document.histories.get(pair_id)
        if history is not None:
            return history.current
        return self.document.project.load_truth(pair_id)

    def _start(self) -> str:
        return str(self.document.folder or Path.home())

    def _apply(self, pair_id: str, truth: Truth, label: str, mode: str = REPLACE) -> None:
        current = self.document.truth(pair_id)
        if truth.image_size != current.image_size:
            raise InputError(
                f"the truth is {truth.image_size[0]}x{truth.image_size[1]} px, pair {pair_id}'s "
                f"images {current.image_size[0]}x{current.image_size[1]} px"
            )
        new = (
            merged(current, truth)
            if mode == ADD
            else Truth(pair_id, current.image_size, truth.lines, current.view)
        )
        if new != current:
            self.document.edit(pair_id, new, label=label)

    def _ask_mode(self, what: str) -> str | None:
        box = QtWidgets.QMessageBox(
            QtWidgets.QMessageBox.Icon.Question,
            "Import truth",
            f"{what} already annotated. Replace the lines there or add the imported "
            "ones to them? (Ctrl+Z undoes either on each pair.)",
            parent=self.pane,
        )
        replace = box.addButton("Replace", QtWidgets.QMessageBox.ButtonRole.DestructiveRole)
        add = box.addButton("Add", QtWidgets.QMessageBox.ButtonRole.AcceptRole)
        box.addButton(QtWidgets.QMessageBox.StandardButton.Cancel)
        box.exec()
        return {replace: REPLACE, add: ADD}.get(box.clickedButton())

    # ------------------------------------------------------------------ import
    def import_pair(self, path: str | Path, mode: str | None = None) -> bool:
        """Import ``path`` into the current pair (``mode`` replace/add; None: ask when it has
        lines)."""
        pair_id = self.document.current_pair
        if not self._ready() or pair_id is None or pair_id in self.document.read_errors:
            self.pane.message.emit("No pair to import into")
            return False
        try:
            truth = formats.import_truth(path, pair_id)
            if mode is None:
                mode = (
                    self._ask_mode(f"Pair {pair_id} is")
                    if self.document.truth(pair_id).lines
                    else REPLACE
                )
            if mode is None:
                return False
            self._apply(pair_id, truth, f"importing {Path(path).name}", mode)
        except CatenaryError as exc:
            show_error(self.pane, "Cannot import the truth", exc)
            return False
        self.pane.message.emit(
            f"Imported {len(truth.lines)} line(s) from {Path(path).name} into {pair_id} "
            "(Ctrl+Z undoes)"
        )
        return True

    def import_pair_dialog(self) -> None:
        if self._ready():
            path, _ = QtWidgets.QFileDialog.getOpenFileName(
                self.pane,
                "Import truth into this pair",
                self._start(),
                "Truth files (*.json *.png *.mat);;LabelMe (*.json);;Mask (*.png);;BSDS (*.mat)",
            )
            if path:
                self.import_pair(path)

    def import_coco(self, path: str | Path, mode: str | None = None) -> dict[str, int] | None:
        """Import a COCO file into the pairs named by its images; returns lines imported per
        pair."""
        if not self._ready():
            return None
        try:
            truths = formats.import_coco(path)
        except CatenaryError as exc:
            show_error(self.pane, "Cannot import the COCO file", exc)
            return None
        known = [
            p for p in truths if p in self.document.pair_ids and p not in self.document.read_errors
        ]
        if not known:
            show_error(
                self.pane,
                "Nothing imported",
                f"{Path(path).name} names none of this project's pairs "
                f"(its images: {', '.join(sorted(truths)[:5])}…)",
            )
            return None
        annotated = [p for p in known if (t := self._truth_of(p)) is not None and t.lines]
        if annotated and mode is None:
            mode = self._ask_mode(f"{len(annotated)} of its {len(known)} pairs are")
            if mode is None:
                return None
        done, failed = {}, {}
        for pair_id in known:
            try:
                self._apply(
                    pair_id, truths[pair_id], f"importing {Path(path).name}", mode or REPLACE
                )
                done[pair_id] = len(truths[pair_id].lines)
            except CatenaryError as exc:
                failed[pair_id] = str(exc)
        if failed:
            show_error(
                self.pane,
                "Some pairs not imported",
                "\n".join(f"{p}: {m}" for p, m in failed.items()),
            )
        self.pane.message.emit(
            f"Imported {sum(done.values())} line(s) into {len(done)} pair(s) from {Path(path).name}"
        )
        return done

    def import_coco_dialog(self) -> None:
        if self._ready():
            path, _ = QtWidgets.QFileDialog.getOpenFileName(
                self.pane, "Import COCO truth", self._start(), "COCO instance JSON (*.json)"
            )
            if path:
                self.import_coco(path)

    # ------------------------------------------------------------------ export
    def export_pair_dialog(self) -> None:
        pair_id = self.document.current_pair
        if not self._ready() or pair_id is None or pair_id in self.document.read_errors:
            return
        path, chosen = QtWidgets.QFileDialog.getSaveFileName(
            self.pane,
            f"Export the truth of {pair_id}",
            str(Path(self._start()) / f"{pair_id}.json"),
            ";;".join(PAIR_FORMATS),
        )
        if not path:
            return
        by_suffix = {v: k for k, v in SUFFIX.items()}
        fmt = PAIR_FORMATS.get(chosen) or by_suffix.get(Path(path).suffix.lower(), "labelme")
        try:
            written = export_pair(self.document.truth(pair_id), path, fmt)
        except CatenaryError as exc:
            show_error(self.pane, "Cannot export the truth", exc)
            return
        self.pane.message.emit(f"Wrote {written}")

    def annotated_pairs(self) -> list[str]:
        """Pairs with truth (a file, or lines drawn in this session)."""
        without = set(self.document.project.pairs_without_truth())
        drawn = {p for p, h in self.document.histories.items() if h.current.lines}
        return [
            p
            for p in self.document.pair_ids
            if (p not in without or p in drawn) and p not in self.document.read_errors
        ]

    def _collect(self, pair_ids, progress=None, cancel=None) -> list[Truth]:
        out = []
        for k, pair_id in enumerate(pair_ids):
            report(progress, k / max(len(pair_ids), 1), f"reading {pair_id}", cancel)
            truth = self._truth_of(pair_id)
            if truth is not None:
                out.append(truth)
        return out

    def export_coco(self, path: str | Path) -> Path | None:
        """Every annotated pair's truth in one COCO file (file names: the pairs' left images)."""
        project = self.document.project
        pairs = self.annotated_pairs()

        def work(progress=None, cancel=None):
            truths = self._collect(pairs, progress, cancel)
            return formats.export_coco([(t, project.pair(t.pair_id).left) for t in truths], path)

        return self._run(
            "Exporting COCO truth…", work, lambda p: f"Wrote {len(pairs)} pair(s) to {p}"
        )

    def export_coco_dialog(self) -> None:
        if self._ready():
            path, _ = QtWidgets.QFileDialog.getSaveFileName(
                self.pane,
                "Export all truth as COCO",
                str(Path(self._start()) / "truth_coco.json"),
                "COCO instance JSON (*.json)",
            )
            if path:
                self.export_coco(path)

    def export_folder(self, folder: str | Path, fmt: str) -> list[Path] | None:
        """One ``fmt`` file per annotated pair into ``folder`` (named ``<pair id>.<ext>``)."""
        folder = Path(folder)
        pairs = self.annotated_pairs()

        def work(progress=None, cancel=None):
            folder.mkdir(parents=True, exist_ok=True)
            truths = self._collect(pairs, progress, cancel)
            return [export_pair(t, folder / f"{t.pair_id}{SUFFIX[fmt]}", fmt) for t in truths]

        return self._run("Exporting truth…", work, lambda w: f"Wrote {len(w)} file(s) to {folder}")

    def export_folder_dialog(self) -> None:
        if not self._ready():
            return
        name, ok = QtWidgets.QInputDialog.getItem(
            self.pane, "Export all truth", "Format", list(PAIR_FORMATS), 0, False
        )
        if not ok:
            return
        folder = QtWidgets.QFileDialog.getExistingDirectory(
            self.pane, "Export all truth into", self._start()
        )
        if folder:
            self.export_folder(folder, PAIR_FORMATS[name])

    def _run(self, title: str, work, done_text):
        try:
            result = run_with_progress(self.pane, title, work)
        except Cancelled:
            self.pane.message.emit("Cancelled")
            return None
        except CatenaryError as exc:
            show_error(self.pane, "Export failed", exc)
            return None
        self.pane.message.emit(done_text(result))
        return result

    # ------------------------------------------------------------------ pre-annotation
    def run_names(self) -> list[str]:
        """The project's runs that have a run file on disk."""
        project = self.document.project
        names = []
        for entry in project.runs if project else ():
            try:
                if open_project_run(project, entry.name) is not None:
                    names.append(entry.name)
            except CatenaryError:
                continue
        return names

    def preannotate(self, run_name: str, stage: str | None = None, include_annotated: bool = False):
        """Truth from the run's detected lines (the last line stage unless ``stage``) for the
        project's pairs; each changed pair gets one undo step. Returns the :class:`PreAnnotation`
        (None when cancelled or failed)."""
        project = self.document.project
        try:
            record = open_project_run(project, run_name)
            if record is None:
                raise InputError(f"run {run_name!r} has no run file yet")
        except CatenaryError as exc:
            show_error(self.pane, "Cannot pre-annotate", exc)
            return None
        stage = stage or record.stages[-1]
        pairs = [p for p in self.document.pair_ids if p not in self.document.read_errors]
        opened = {p: h.current for p, h in self.document.histories.items()}

        def truth_of(pair_id: str) -> Truth | None:
            return opened[pair_id] if pair_id in opened else project.load_truth(pair_id)

        def image_size(pair_id: str) -> tuple[int, int]:
            image = read_image(project.path(project.pair(pair_id).left))
            return image.shape[1], image.shape[0]

        try:
            made = run_with_progress(
                self.pane,
                f"Pre-annotating from run {run_name}…",
                preannotate,
                record,
                stage,
                pairs,
                truth_of,
                image_size,
                include_annotated,
            )
        except Cancelled:
            self.pane.message.emit("Pre-annotation cancelled: no pair changed")
            return None
        except CatenaryError as exc:
            show_error(self.pane, "Cannot pre-annotate", exc)
            return None
        for pair_id, truth in made.truths.items():
            self.document.edit(pair_id, truth, label=f"pre-annotation from run {run_name}")
        skipped = len(made.skipped)
        lines = sum(made.added.values())
        self.pane.message.emit(
            f"Pre-annotated {len(made.truths)} pair(s) with {lines} line(s) "
            f"from run {run_name} ({stage}); {skipped} skipped"
        )
        return made

    def preannotate_dialog(self) -> None:
        if not self._ready():
            return
        names = self.run_names()
        if not names:
            show_error(
                self.pane,
                "No run yet",
                "Run the pipeline on the pairs first (Pipeline > Run on all pairs).",
            )
            return
        dialog = QtWidgets.QDialog(self.pane)
        dialog.setWindowTitle("Pre-annotate from a run")
        form = QtWidgets.QFormLayout(dialog)
        run_box = QtWidgets.QComboBox()
        run_box.addItems(names)
        stage_box = QtWidgets.QComboBox()

        def fill_stages() -> None:
            stage_box.clear()
            try:
                record = open_project_run(self.document.project, run_box.currentText())
            except CatenaryError:
                record = None
            stages = list(record.stages) if record is not None else []
            stage_box.addItems(stages)
            stage_box.setCurrentIndex(len(stages) - 1)

        run_box.currentTextChanged.connect(lambda _: fill_stages())
        fill_stages()
        include = QtWidgets.QCheckBox(
            "Also pairs that already have truth (adds only lines not on it)"
        )
        form.addRow("Run", run_box)
        form.addRow("Lines after stage", stage_box)
        form.addRow(include)
        buttons = QtWidgets.QDialogButtonBox(
            QtWidgets.QDialogButtonBox.StandardButton.Ok
            | QtWidgets.QDialogButtonBox.StandardButton.Cancel
        )
        buttons.accepted.connect(dialog.accept)
        buttons.rejected.connect(dialog.reject)
        form.addRow(buttons)
        if dialog.exec() == QtWidgets.QDialog.DialogCode.Accepted:
            self.preannotate(
                run_box.currentText(), stage_box.currentText() or None, include.isChecked()
            )
