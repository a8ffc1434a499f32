"""The Annotate pane: draw energy line truth as strokes on the left view.

Tools: brush (B, size with ``[`` and ``]``), polyline (P: click vertices,
double-click or Enter to finish, Esc to cancel), eraser (E: clears the lines
under it) and select (S: click a line; drag pans). ``N`` starts a new line
instance, ``Delete`` removes the selected one; each line has its own colour.
``T`` shows the 5 px tolerance band the scores use. Tabs: Lines, Detections (accept a run's lines
as truth), Display (layer list; contrast limits and gamma). Every finished stroke
is one undo step (Ctrl+Z / Ctrl+Shift+Z, per pair) and is saved at once.
Middle-drag pans and the wheel zooms with every tool.

The pane holds the tools, the line list and the side tabs; strokes on the left view are drawn by
:mod:`gui.qt.stroke_painter`, vertex edits by :mod:`gui.qt.vertex_editor` and the right view's
stereo marks by :mod:`gui.qt.stereo_annotate`.
"""

from __future__ import annotations

import math

from PySide6 import QtCore, QtGui, QtWidgets

from annotations.preannotate import with_detections
from pipeline.errors import CatenaryError

from .detections_panel import DETECTION_LAYER, DetectionsPanel
from .dialogs import plain_message
from .display_controls import DisplayControls
from .document import ProjectDocument
from .image_view import ImagePanel, StereoImageView
from .import_export import AnnotationFiles
from .layers_panel import LayersPanel
from .stereo_annotate import RightView
from .stroke_painter import StrokePainter
from .truth_layer import BAND_COLOUR, BAND_LAYER, TRUTH_LAYER, TruthLayer
from .vertex_editor import VertexEditor

TOOLS = ("brush", "polyline", "eraser", "select", "edit")
TOOL_KEYS = {"brush": "B", "polyline": "P", "eraser": "E", "select": "S", "edit": "V"}
TOOL_TIPS = {
    "brush": "Brush: paint the selected line (B); [ and ] change the size",
    "polyline": "Polyline: click vertices, double-click or Enter to finish, Esc to cancel (P)",
    "eraser": "Eraser: clear the lines under the cursor (E)",
    "select": "Select: click a line to select it; drag to pan (S)",
    "edit": "Edit: click a stroke, drag its vertices, press on it to insert "
    "one, Delete removes one; the width box sets its width (V)",
}
DEFAULT_WIDTHS = {"brush": 9.0, "polyline": 4.0, "eraser": 15.0}


def _swatch(colour: str, size: int = 14) -> QtGui.QIcon:
    pixmap = QtGui.QPixmap(size, size)
    pixmap.fill(QtGui.QColor(colour))
    return QtGui.QIcon(pixmap)


class AnnotatePane(QtWidgets.QWidget):
    """Truth editing on the current pair of a :class:`ProjectDocument`."""

    message = QtCore.Signal(str)  # for the status bar

    def __init__(self, document: ProjectDocument, parent: QtWidgets.QWidget | None = None):
        super().__init__(parent)
        self.document = document
        self.view = StereoImageView(modes=("left", "both"))
        self.view.opacity.setValue(80)
        self.layer = TruthLayer(self.view.panel("left"))
        self.view.mouse_handler = self
        self.view.focus_scope = self
        self.view.hovered.connect(self._hovered)
        self.view.clicked.connect(self._clicked)
        self.tool = "brush"
        self.widths = dict(DEFAULT_WIDTHS)
        self.active_line: int | None = None
        self.pair_id: str | None = None
        self.drawable = False  # the shown pair's images and truth were read: strokes may be drawn
        self.painter = StrokePainter(self)  # brush, eraser and polyline strokes

        self.editor = VertexEditor(self, self.view.panel("left"))
        self._build_controls()
        layout = QtWidgets.QHBoxLayout(self)
        layout.setContentsMargins(0, 0, 0, 0)
        layout.addWidget(self.view, 1)
        layout.addWidget(self.side)

        document.projectOpened.connect(self._project_opened)
        document.currentPairChanged.connect(self.show_pair)
        document.truthChanged.connect(self._truth_changed)
        document.saveStateChanged.connect(self._save_state)
        document.resultChanged.connect(self.detections.result_changed)
        document.truthChanged.connect(lambda pair_id, _: self.detections.truth_changed(pair_id))
        self.files = AnnotationFiles(self)  # the Annotations menu (populate_menu)
        self._set_tool("brush")
        self.side.setEnabled(False)  # until a pair is shown

    # ------------------------------------------------------------------ controls
    def _build_controls(self) -> None:
        self.side = QtWidgets.QWidget()
        self.side.setFixedWidth(250)
        side = QtWidgets.QVBoxLayout(self.side)
        side.setContentsMargins(6, 6, 6, 6)

        tools_box = QtWidgets.QGroupBox("Tool")
        grid = QtWidgets.QGridLayout(tools_box)
        self.tool_buttons: dict[str, QtWidgets.QToolButton] = {}
        group = QtWidgets.QButtonGroup(self)
        for k, tool in enumerate(TOOLS):
            button = QtWidgets.QToolButton(
                text=f"{tool.capitalize()} ({TOOL_KEYS[tool]})", checkable=True
            )
            button.setToolTip(TOOL_TIPS[tool])
            button.setToolButtonStyle(QtCore.Qt.ToolButtonStyle.ToolButtonTextOnly)
            button.setSizePolicy(
                QtWidgets.QSizePolicy.Policy.Expanding, QtWidgets.QSizePolicy.Policy.Fixed
            )
            button.clicked.connect(lambda _=False, t=tool: self._set_tool(t))
            group.addButton(button)
            grid.addWidget(button, k // 2, k % 2)
            self.tool_buttons[tool] = button
        self.width_label = QtWidgets.QLabel("Width")
        self.width_spin = QtWidgets.QDoubleSpinBox(
            minimum=1.0, maximum=200.0, decimals=1, singleStep=1.0
        )
        self.width_spin.setSuffix(" px")
        self.width_spin.setToolTip("Stroke width in pixels of the image ([ smaller, ] larger)")
        self.width_spin.setKeyboardTracking(
            False
        )  # typing "12" is one change (one undo step), not 1 then 12
        self.width_spin.valueChanged.connect(self._width_changed)
        grid.addWidget(self.width_label, 3, 0)
        grid.addWidget(self.width_spin, 3, 1)
        side.addWidget(tools_box)

        lines_box = QtWidgets.QWidget()
        lines = QtWidgets.QVBoxLayout(lines_box)
        lines.setContentsMargins(4, 4, 4, 4)
        self.line_list = QtWidgets.QListWidget()
        self.line_list.setToolTip("The line instances of this pair; strokes go to the selected one")
        self.line_list.currentItemChanged.connect(self._line_picked)
        lines.addWidget(self.line_list, 1)
        row = QtWidgets.QHBoxLayout()
        self.new_button = QtWidgets.QPushButton("New (N)", toolTip="Start a new line instance (N)")
        self.delete_button = QtWidgets.QPushButton(
            "Delete", toolTip="Delete the selected line (Delete)"
        )
        self.colour_button = QtWidgets.QPushButton(
            "Colour…", toolTip="Change the selected line's colour"
        )
        self.new_button.clicked.connect(self.new_line)
        self.delete_button.clicked.connect(self.delete_line)
        self.colour_button.clicked.connect(self._pick_colour)
        for b in (self.new_button, self.delete_button, self.colour_button):
            row.addWidget(b)
        lines.addLayout(row)
        self.right_view = RightView(self)  # stereo truth: the selected line in the right view
        stereo = QtWidgets.QHBoxLayout()
        for b in self.right_view.widgets():
            stereo.addWidget(b)
        lines.addLayout(stereo)
        lines.addWidget(self.right_view.status)
        self.detections = DetectionsPanel(self.document, self.view.panel("left"))
        self.detections.accepted.connect(self.accept_detections)
        self.detections.message.connect(self.message)
        self.side_tabs = QtWidgets.QTabWidget()
        self.side_tabs.setDocumentMode(True)
        self.side_tabs.addTab(lines_box, "Lines")
        self.side_tabs.addTab(self.detections, "Detections")
        self.side_tabs.setTabToolTip(1, "The run result's lines of this pair: accept them as truth")
        display = QtWidgets.QWidget()
        display_layout = QtWidgets.QVBoxLayout(display)
        display_layout.setContentsMargins(4, 4, 4, 4)
        display_layout.addWidget(QtWidgets.QLabel("<b>Layers</b>"))
        left = self.view.panel("left")
        self.layers = LayersPanel()
        self.layers.add_layer(
            TRUTH_LAYER,
            "Truth",
            True,
            lambda v: left.set_layer_visible(TRUTH_LAYER, v),
            tip="The annotated lines, each in its colour",
        )
        self.layers.add_layer(
            BAND_LAYER,
            "Tolerance band, 5 px (T)",
            False,
            self.layer.set_band_visible,
            BAND_COLOUR,
            "The truth dilated by 5 px: detections must lie >= 90 % on it (chapter 4)",
        )
        self.layers.add_layer(
            DETECTION_LAYER,
            "Detections (run result)",
            True,
            lambda v: left.set_layer_visible(DETECTION_LAYER, v),
            "#00dcff",
            "The lines of the Detections tab's stage",
        )
        self.layers.setMaximumHeight(self.layers.sizeHintForRow(0) * 3 + 8)
        display_layout.addWidget(self.layers)
        display_layout.addWidget(QtWidgets.QLabel("<b>Image</b> (display only)"))
        self.display = DisplayControls()
        self.display.source = lambda: self.view.images[0]
        self.view.display_transform = self.display.transform
        self.display.changed.connect(self.view.redisplay)
        display_layout.addWidget(self.display)
        display_layout.addStretch(1)
        self.side_tabs.addTab(display, "Display")
        self.side_tabs.setTabToolTip(
            2, "Show or hide layers; contrast limits and gamma of the image"
        )
        side.addWidget(self.side_tabs, 1)

        history = QtWidgets.QHBoxLayout()
        self.undo_button = QtWidgets.QPushButton(
            "Undo", toolTip="Undo the last stroke of this pair (Ctrl+Z)"
        )
        self.redo_button = QtWidgets.QPushButton("Redo", toolTip="Redo (Ctrl+Shift+Z)")
        self.save_button = QtWidgets.QPushButton(
            "Save", toolTip="Save now (strokes are also saved as you draw) (Ctrl+S)"
        )
        self.undo_button.clicked.connect(self.undo)
        self.redo_button.clicked.connect(self.redo)
        self.save_button.clicked.connect(self.save)
        for b in (self.undo_button, self.redo_button, self.save_button):
            history.addWidget(b)
        side.addLayout(history)
        self.save_label = QtWidgets.QLabel()
        self.save_label.setWordWrap(True)
        side.addWidget(self.save_label)
        hint = QtWidgets.QLabel("Wheel: zoom · middle-drag: pan · F: fit")
        hint.setStyleSheet("color: gray")
        side.addWidget(hint)

        self.actions: dict[str, QtGui.QAction] = {}

        def action(name: str, text: str, keys, slot) -> None:
            act = QtGui.QAction(text, self)
            act.setShortcuts(
                [
                    QtGui.QKeySequence(k)
                    for k in (keys if isinstance(keys, (list, tuple)) else [keys])
                ]
            )
            act.setShortcutContext(QtCore.Qt.ShortcutContext.WidgetWithChildrenShortcut)
            act.triggered.connect(slot)
            self.addAction(act)
            self.actions[name] = act

        for tool in TOOLS:
            action(
                tool,
                f"{tool.capitalize()} tool",
                TOOL_KEYS[tool],
                lambda _=False, t=tool: self._set_tool(t),
            )
        action("smaller", "Smaller brush", "[", lambda: self.change_width(1 / 1.25))
        action("larger", "Larger brush", "]", lambda: self.change_width(1.25))
        action("new line", "New line instance", "N", self.new_line)
        action(
            "delete line",
            "Delete selected line",
            [QtGui.QKeySequence.StandardKey.Delete, "Backspace"],
            self._delete_key,
        )
        action(
            "band",
            "Show tolerance band",
            "T",
            lambda: self.layers.set_visible(BAND_LAYER, not self.layers.is_visible(BAND_LAYER)),
        )
        action("finish", "Finish polyline", ["Return", "Enter"], self.finish_polyline)
        action("cancel", "Cancel polyline", "Escape", self.cancel_polyline)
        action("accept", "Accept checked detections as truth", "A", self.detections.accept)

    # ------------------------------------------------------------------ tools
    def _set_tool(self, tool: str) -> None:
        if self.painter.polyline_open and tool != "polyline":
            self.finish_polyline()
        self.tool = tool
        self.tool_buttons[tool].setChecked(True)
        if tool != "edit":
            self.editor.clear()
        self._show_width()
        self.painter.hide_cursor()
        self.view.viewport().setCursor(
            QtCore.Qt.CursorShape.ArrowCursor
            if tool == "select"
            else QtCore.Qt.CursorShape.CrossCursor
        )
        self.message.emit(TOOL_TIPS[tool])

    def _show_width(self) -> None:
        """The width box shows the tool's width, or the picked stroke's with the Edit tool."""
        tool = self.tool
        value = (
            self.editor.width if tool == "edit" and self.editor.active else self.widths.get(tool)
        )
        self.width_spin.setEnabled(value is not None)
        if value is not None:
            self.width_spin.blockSignals(True)
            self.width_spin.setValue(value)
            self.width_spin.blockSignals(False)
        self.width_label.setText(
            "Stroke width"
            if tool == "edit"
            else f"{tool.capitalize()} width"
            if value is not None
            else "Width"
        )

    def _width_changed(self, value: float) -> None:
        if self.tool == "edit":
            self.editor.set_width(float(value))
        elif self.tool in self.widths:
            self.widths[self.tool] = float(value)
            self.painter.update_band()

    def change_width(self, factor: float) -> None:
        editing = self.tool == "edit" and self.editor.active
        current = self.editor.width if editing else self.widths.get(self.tool)
        if current is not None:
            value = current * factor
            value = max(1.0, min(200.0, math.floor(value) if factor < 1 else math.ceil(value)))
            self.width_spin.setValue(value)

    def showEvent(self, event: QtGui.QShowEvent) -> None:
        """The image view takes the keyboard focus with the pane, so B, N, [ ... work at once."""
        super().showEvent(event)
        QtCore.QTimer.singleShot(0, self._take_focus)

    def _take_focus(self) -> None:
        focus = QtWidgets.QApplication.focusWidget()
        if self.isVisible() and (focus is None or not self.isAncestorOf(focus)):
            self.view.viewport().setFocus(QtCore.Qt.FocusReason.OtherFocusReason)

    # ------------------------------------------------------------------ pair and truth
    def _project_opened(self) -> None:
        self.pair_id = None
        self.drawable = False
        self.active_line = None
        self.side.setEnabled(False)

    def show_pair(self, pair_id: str) -> None:
        """Show the pair's left view and truth; a pair that cannot be read shows why, and drawing is
        off."""
        self.cancel_polyline()
        self.painter.reset()
        self.editor.clear()
        self.pair_id = pair_id
        try:
            left, right = self.document.images(pair_id)
            truth = self.document.truth(pair_id)
        except CatenaryError as exc:
            self.drawable = False
            self.active_line = None
            self.layer.clear()
            self.line_list.clear()
            self.view.set_placeholder(
                f"Pair {pair_id} cannot be shown, so drawing is off for it:\n\n"
                f"{plain_message(exc)}\n\nRestore the file, or pick another pair."
            )
            self.save_label.setText("")
            self.side.setEnabled(False)
            self.detections.set_pair(None)
            return
        self.drawable = True
        self.view.set_images(left, right)
        self.active_line = truth.line_ids[-1] if truth.lines else None
        self.layer.show(truth, self.active_line)
        self._fill_lines()
        self._save_state(pair_id)
        self.side.setEnabled(True)
        self.right_view.refresh()
        self.detections.set_pair(pair_id)

    def _truth_changed(self, pair_id: str, region) -> None:
        if pair_id != self.pair_id or not self.drawable:
            return
        truth = self.document.truth(pair_id)
        if truth is not self.layer.truth:
            if self.active_line not in truth.line_ids:
                self.active_line = truth.line_ids[-1] if truth.lines else None
            self.layer.show(truth, self.active_line)
        self.editor.sync(truth)
        self._show_width()
        self._fill_lines()
        self.right_view.refresh()

    def _fill_lines(self) -> None:
        """One row per line, then the "new line" row (id 0) the next stroke starts when it is
        selected."""
        truth = self.layer.truth
        role = QtCore.Qt.ItemDataRole.UserRole
        shown = [self.line_list.item(r).data(role) for r in range(self.line_list.count())]
        if shown == list(truth.line_ids) + [
            0
        ]:  # same lines: only the stroke counts and colours change
            for row, line in enumerate(truth.lines):
                item = self.line_list.item(row)
                item.setText(f"Line {line.id}  ·  {len(line.strokes)} stroke(s)")
                item.setIcon(_swatch(line.color))
            self._select_row(self.active_line)
            self._update_buttons()
            return
        self.line_list.blockSignals(True)
        self.line_list.clear()
        for line in truth.lines:
            item = QtWidgets.QListWidgetItem(
                _swatch(line.color), f"Line {line.id}  ·  {len(line.strokes)} stroke(s)"
            )
            item.setData(role, line.id)
            item.setToolTip(f"{line.label}, colour {line.color}")
            self.line_list.addItem(item)
        item = QtWidgets.QListWidgetItem(f"+ new line {truth.next_line_id()} (N)")
        item.setData(role, 0)
        item.setToolTip(
            "Select to start a new line with the next stroke; it is saved once it has one"
        )
        item.setForeground(QtGui.QColor("gray"))
        self.line_list.addItem(item)
        self.line_list.blockSignals(False)
        self._select_row(self.active_line)
        self._update_buttons()

    def _select_row(self, line_id: int | None) -> None:
        role = QtCore.Qt.ItemDataRole.UserRole
        for row in range(self.line_list.count()):
            item = self.line_list.item(row)
            if item.data(role) == (line_id or 0):
                self.line_list.blockSignals(True)
                self.line_list.setCurrentItem(item)
                self.line_list.blockSignals(False)
        last = self.line_list.item(self.line_list.count() - 1)
        if last is not None and last.data(role) == 0 and self.layer.truth is not None:
            last.setText(f"+ new line {self.layer.truth.next_line_id()} (N)")

    def _update_buttons(self) -> None:
        has = self.active_line is not None
        self.delete_button.setEnabled(has)
        self.colour_button.setEnabled(has)
        history = self.document.history(self.pair_id)
        self.undo_button.setEnabled(history.can_undo)
        self.redo_button.setEnabled(history.can_redo)

    def _line_picked(self, item: QtWidgets.QListWidgetItem | None, _previous=None) -> None:
        if item is not None:
            self.select_line(int(item.data(QtCore.Qt.ItemDataRole.UserRole)) or None)

    def select_line(self, line_id: int | None) -> None:
        """Strokes go to ``line_id``; None: the next stroke starts a new line."""
        self.active_line = line_id
        self.layer.set_selected(line_id)
        self._select_row(line_id)
        self.delete_button.setEnabled(line_id is not None)
        self.colour_button.setEnabled(line_id is not None)
        self.painter.update_band()
        self.right_view.refresh()

    def new_line(self) -> None:
        """The next stroke starts a new line (an empty line is never made, so never saved)."""
        if not self.drawable:
            return
        self.select_line(None)
        self.message.emit(f"New line {self.layer.truth.next_line_id()}: the next stroke starts it")

    def delete_line(self) -> None:
        if not self.drawable or self.active_line is None:
            return
        truth = self.document.truth(self.pair_id)
        if self.active_line not in truth.line_ids:
            return
        deleted = self.active_line
        self.active_line = None
        self.document.edit(
            self.pair_id, truth.without_line(deleted), label=f"deleting line {deleted}"
        )
        self.message.emit(f"Deleted line {deleted} (Ctrl+Z brings it back)")

    def _delete_key(self) -> None:
        if self.tool == "edit" and self.editor.active:
            if not self.editor.delete_vertex():
                self.message.emit(
                    "A stroke keeps at least one vertex (delete the line with the Select tool)"
                )
        elif self.painter.polyline_open:
            self.painter.drop_vertex()
        else:
            self.delete_line()

    def _pick_colour(self) -> None:
        if not self.drawable or self.active_line is None:
            return
        truth = self.document.truth(self.pair_id)
        colour = QtWidgets.QColorDialog.getColor(
            QtGui.QColor(truth.line(self.active_line).color),
            self,
            f"Colour of line {self.active_line}",
        )
        if colour.isValid():
            new = truth.with_line_properties(self.active_line, color=colour.name())
            self.document.edit(self.pair_id, new, label=f"colour of line {self.active_line}")

    def undo(self) -> None:
        """Undo the shown pair's last change and say what it was."""
        if not self.drawable:
            self.message.emit("Nothing to undo: this pair cannot be shown")
            return
        self.cancel_polyline()
        label = self.document.undo(self.pair_id)
        self.message.emit(
            f"Undid {label} on {self.pair_id} (Ctrl+Shift+Z redoes it)"
            if label
            else f"Nothing to undo on {self.pair_id}"
        )

    def redo(self) -> None:
        if not self.drawable:
            self.message.emit("Nothing to redo: this pair cannot be shown")
            return
        label = self.document.redo(self.pair_id)
        self.message.emit(
            f"Redid {label} on {self.pair_id}" if label else f"Nothing to redo on {self.pair_id}"
        )

    def accept_detections(self, detections) -> None:
        """Detected lines (annotations.matching.Detection) become truth lines: one undo step."""
        if not self.drawable:
            return
        truth = self.document.truth(self.pair_id)
        if self.detections.shape != truth.shape:
            (h, w), (pw, ph) = self.detections.shape, truth.image_size
            self.message.emit(
                f"The result is {w}x{h} px, the pair {pw}x{ph} px: cannot accept its lines"
            )
            return
        new, added = with_detections(truth, detections)
        known = len(detections) - len(added)
        if not added:
            self.message.emit(f"The {known} checked line(s) are already on the truth")
            return
        self.active_line = new.line_ids[-1]
        self.document.edit(self.pair_id, new, label=f"accepting {len(added)} detected line(s)")
        self.detections._check_all(False)
        self.message.emit(
            f"Accepted {len(added)} detected line(s) as truth (Ctrl+Z undoes)"
            + (f"; {known} already on the truth" if known else "")
        )

    def save(self) -> None:
        failures = self.document.save_all()
        if not failures:
            self.message.emit("All annotations saved")

    def _save_state(self, pair_id: str) -> None:
        if pair_id != self.pair_id or not self.drawable:
            return
        history = self.document.history(pair_id)
        error = self.document.saver.errors.get(pair_id) if self.document.saver else None
        if error:
            self.save_label.setText(f"<span style='color:#e05050'>Not saved: {error}</span>")
        elif history.dirty:
            self.save_label.setText("Saving…")
        else:
            path = self.document.project.truth_path(pair_id) if history.current.lines else None
            self.save_label.setText(
                f"Saved to {path.relative_to(self.document.folder)}"
                if path and path.exists()
                else "No strokes yet"
            )

    # ------------------------------------------------------------------ mouse (MouseHandler)
    def press(self, panel: ImagePanel, x: float, y: float, event: QtGui.QMouseEvent) -> bool:
        double_click = event.type() == QtCore.QEvent.Type.MouseButtonDblClick
        if (
            panel.name == "right"
            and self.pair_id is not None
            and self.drawable
            and event.button() == QtCore.Qt.MouseButton.LeftButton
            and self.tool != "select"
        ):
            return self.right_view.press(x, y, double_click)
        if (
            panel.name != "left"
            or self.pair_id is None
            or not self.drawable
            or event.button() != QtCore.Qt.MouseButton.LeftButton
        ):
            return False
        if self.view.focus_click():
            self.message.emit("That click gave the image the keyboard focus; click again to draw")
            return True
        if self.tool == "select":
            return False
        if self.tool == "edit":
            self.editor.press(self.document.truth(self.pair_id), x, y)
            if self.editor.active:
                self.select_line(self.editor.line_id)
            self._show_width()
            return True
        return self.painter.press(x, y, double_click)

    def move(self, panel: ImagePanel, x: float, y: float, event: QtGui.QMouseEvent) -> bool:
        if panel.name == "right":
            return self.right_view.move(x, y)
        if self.tool == "edit":
            self.editor.move(x, y)
            return True
        return self.painter.move(x, y)

    def release(self, panel: ImagePanel, x: float, y: float, event: QtGui.QMouseEvent) -> bool:
        if panel.name == "right":
            return self.right_view.release(x, y)
        if self.tool == "edit":
            self.editor.release()
            return True
        return self.painter.release()

    def hover(self, panel: ImagePanel, x: float, y: float, event: QtGui.QMouseEvent) -> None:
        if panel.name != "left":
            self.painter.hide_cursor()
            if panel.name == "right":
                self.right_view.hover(x, y)
            return
        self.painter.hover(x, y)

    # ------------------------------------------------------------------ polyline
    def finish_polyline(self) -> None:
        if not self.right_view.finish():
            self.painter.finish_polyline()

    def cancel_polyline(self) -> None:
        if not self.right_view.cancel():
            self.painter.cancel_polyline()

    # ------------------------------------------------------------------ select tool
    def _clicked(self, view: str, x: float, y: float) -> None:
        if self.tool != "select" or view != "left" or not self.drawable:
            return
        if self.detections.toggle_at(x, y):
            return
        line_id = self.layer.line_at(x, y)
        if line_id is not None:
            self.select_line(line_id)
            self.message.emit(f"Selected line {line_id}")
        else:
            self.message.emit("No line here (clicks pick the line within 5 px)")

    def _hovered(self, view: str, x: float, y: float) -> None:
        if not view:
            self.painter.hide_cursor()
            self.view.info.setText("")
            return
        text = f"{view} ({x:.0f}, {y:.0f})"
        if view == "left" and self.layer.instance is not None:
            line_id = self.layer.line_at(x, y, radius=0)
            if line_id:
                text += f"  line {line_id}"
        self.view.info.setText(text)
