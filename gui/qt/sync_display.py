"""The Sync pane's widgets and display: building the controls and actions, drawing the frames,
the texts and the measurement of clicked features
(a mixin of :class:`gui.qt.sync_pane.SyncPane`)."""

from __future__ import annotations

import math
from typing import Any

import cv2
import numpy as np
from PySide6 import QtCore, QtGui, QtWidgets

from pipeline.calibration import LENGTH_UNITS_IN_CM
from pipeline.errors import CatenaryError

from .dialogs import show_error
from .sync_plots import ModelPanel
from .sync_views import GUIDE_SPACING, LAYOUTS, StreamViews, compose

KEYS = (
    ("A / D", "left stream -1 / +1 frame (Shift: 10)"),
    ("J / L", "right stream -1 / +1 frame (Shift: 10)"),
    ("← / →", "both streams -1 / +1 frame (Shift: 10)"),
    ("G / Shift+G", "jump: type the left / right frame"),
    ("K", "lock the streams at their current offset"),
    ("Shift+P", "follow the sync model (right = proposed match)"),
    ("P", "right stream to the model's match of the left frame"),
    ("M", "mark the current frames as an anchor"),
    ("O", "next unsure stretch of the proposal"),
    ("Ctrl+Z / Ctrl+Shift+Z", "undo / redo an anchor change"),
    ("V", "raw / rectified"),
    ("B", "next layout: side by side, blend, difference, anaglyph"),
    ("R", "row guides on / off"),
    ("Esc", "clear the clicked points"),
    ("Ctrl+E", "export pairs into the project"),
)


class SyncPaneDisplay:
    """Widgets, actions, display and measurement of the Sync pane (see
    :class:`gui.qt.sync_pane.SyncPane`)."""

    # ------------------------------------------------------------------ building
    def _build(self) -> None:
        self.view = StreamViews()
        self.view.clicked.connect(self._clicked)
        self.view.scaleChanged.connect(self.refresh)

        bar = QtWidgets.QHBoxLayout()
        self.open_button = QtWidgets.QPushButton("Open footage…")
        self.open_button.setToolTip("Two video files or two image folders (left and right)")
        self.open_button.clicked.connect(self.open_footage_dialog)
        self.mode_combo = QtWidgets.QComboBox()
        self.mode_combo.addItems(["Raw", "Rectified"])
        self.mode_combo.setToolTip(
            "Raw frames, or undistorted and rectified with the calibration (V)"
        )
        self.mode_combo.currentIndexChanged.connect(self._mode_changed)
        self.layout_combo = QtWidgets.QComboBox()
        self.layout_combo.addItems([name.capitalize() for name in LAYOUTS])
        self.layout_combo.setToolTip(
            "Side by side, or both views overlaid (B). In an overlay, click sets the "
            "left point and Shift+click the right one."
        )
        self.layout_combo.currentIndexChanged.connect(self._layout_changed)
        self.blend_slider = QtWidgets.QSlider(QtCore.Qt.Orientation.Horizontal)
        self.blend_slider.setRange(0, 100)
        self.blend_slider.setValue(50)
        self.blend_slider.setMaximumWidth(120)
        self.blend_slider.setToolTip("Blend: share of the right view")
        self.blend_slider.valueChanged.connect(self.refresh)
        self.guides_check = QtWidgets.QCheckBox("Row guides")
        self.guides_check.setChecked(True)
        self.guides_check.setToolTip(
            f"Horizontal lines every {GUIDE_SPACING} px: matching features of a "
            "rectified, synchronised pair lie on the same row (R)"
        )
        self.guides_check.toggled.connect(self.view.set_guides_visible)
        self.lock_check = QtWidgets.QCheckBox("Lock offset")
        self.lock_check.setToolTip("Step both streams together, keeping right − left (K)")
        self.lock_check.toggled.connect(self._lock_toggled)
        self.follow_check = QtWidgets.QCheckBox("Follow model")
        self.follow_check.setToolTip(
            "Stepping the left stream moves the right one to the model's match (Shift+P)"
        )
        self.follow_check.toggled.connect(self._follow_toggled)
        self.keys_button = QtWidgets.QToolButton(text="Keys")
        self.keys_button.setToolTip("\n".join(f"{k}: {what}" for k, what in KEYS))
        self.keys_button.clicked.connect(self.show_keys)
        for w in (
            self.open_button,
            QtWidgets.QLabel("Display"),
            self.mode_combo,
            self.layout_combo,
            self.blend_slider,
            self.guides_check,
            self.lock_check,
            self.follow_check,
        ):
            bar.addWidget(w)
        bar.addStretch(1)
        self.export_button = QtWidgets.QPushButton("Export pairs… (Ctrl+E)")
        self.export_button.clicked.connect(self.export_dialog)
        bar.addWidget(self.export_button)
        bar.addWidget(self.keys_button)

        steps = QtWidgets.QHBoxLayout()
        self._step_buttons: list[QtWidgets.QToolButton] = []
        self.spins: dict[str, QtWidgets.QSpinBox] = {}
        self.time_labels: dict[str, QtWidgets.QLabel] = {}
        for view, keys in (("left", ("A", "D")), ("right", ("J", "L"))):
            box = QtWidgets.QGroupBox(f"{view.capitalize()} stream")
            row = QtWidgets.QHBoxLayout(box)
            row.setContentsMargins(6, 2, 6, 2)
            for n in (-10, -1):
                row.addWidget(
                    self._step_button(view, n, f"Shift+{keys[0]}" if n == -10 else keys[0])
                )
            spin = QtWidgets.QSpinBox(minimum=0, maximum=0)
            spin.setKeyboardTracking(False)
            spin.setToolTip(
                f"{view} frame: type a number and Enter to jump "
                f"(G{'' if view == 'left' else ' with Shift'})"
            )
            spin.valueChanged.connect(lambda value, v=view: self.jump(v, value))
            spin.editingFinished.connect(self._spin_done)
            spin.setMinimumWidth(64)
            spin.setMaximumWidth(90)
            row.addWidget(spin)
            for n in (1, 10):
                row.addWidget(
                    self._step_button(view, n, f"Shift+{keys[1]}" if n == 10 else keys[1])
                )
            label = QtWidgets.QLabel("")
            label.setMinimumWidth(
                40
            )  # elided by the layout on narrow screens (1280 px wide must fit)
            label.setSizePolicy(
                QtWidgets.QSizePolicy.Policy.Ignored, QtWidgets.QSizePolicy.Policy.Preferred
            )
            row.addWidget(label, 1)
            self.spins[view], self.time_labels[view] = spin, label
            steps.addWidget(box, 1)
            if view == "left":
                both = QtWidgets.QGroupBox("Both")
                brow = QtWidgets.QHBoxLayout(both)
                brow.setContentsMargins(6, 2, 6, 2)
                brow.addWidget(self._step_button("both", -1, "←"))
                brow.addWidget(self._step_button("both", 1, "→"))
                steps.addWidget(both)
        anchor_box = QtWidgets.QGroupBox("Sync")
        arow = QtWidgets.QHBoxLayout(anchor_box)
        arow.setContentsMargins(6, 2, 6, 2)
        self.mark_button = QtWidgets.QPushButton("Mark anchor (M)")
        self.mark_button.setToolTip("The current left and right frames show the same moment")
        self.mark_button.clicked.connect(self.mark_anchor)
        self.match_button = QtWidgets.QPushButton("Go to match (P)")
        self.match_button.setToolTip("Move the right stream to the model's match of the left frame")
        self.match_button.clicked.connect(self.go_to_match)
        arow.addWidget(self.mark_button)
        arow.addWidget(self.match_button)
        steps.addWidget(anchor_box)

        self.info = QtWidgets.QLabel("Open two streams to start (video files or image folders).")
        self.info.setWordWrap(True)
        self.measure = QtWidgets.QLabel(
            "Click a feature in the left view and the same feature in the right "
            "view to measure the row difference, disparity and depth."
        )
        self.measure.setWordWrap(True)
        self.measure.setStyleSheet("color: #555")
        self.open_progress = QtWidgets.QProgressBar()
        self.open_progress.setRange(0, 1000)
        self.open_progress.setMaximumWidth(260)
        self.open_cancel = QtWidgets.QPushButton("Cancel")
        self.open_cancel.clicked.connect(self.open_slot.cancel)
        self.open_progress.hide()
        self.open_cancel.hide()
        status = QtWidgets.QHBoxLayout()
        texts = QtWidgets.QVBoxLayout()
        texts.addWidget(self.info)
        texts.addWidget(self.measure)
        status.addLayout(texts, 1)
        status.addWidget(self.open_progress)
        status.addWidget(self.open_cancel)

        self.model_panel = ModelPanel()
        self.model_panel.goTo.connect(lambda i, j: self.set_frames(i, j, follow=False))
        self.model_panel.deleteAnchor.connect(self.delete_anchor)
        self.model_panel.unsureClicked.connect(lambda i: self.set_frames(i, None))
        self.tabs = QtWidgets.QTabWidget()
        self.tabs.addTab(self.model_panel, "Sync model")

        top = QtWidgets.QWidget()
        top_layout = QtWidgets.QVBoxLayout(top)
        top_layout.setContentsMargins(0, 0, 0, 0)
        top_layout.addWidget(self.view, 1)
        top_layout.addLayout(steps)
        top_layout.addLayout(status)
        self.splitter = QtWidgets.QSplitter(QtCore.Qt.Orientation.Vertical)
        self.splitter.addWidget(top)
        self.splitter.addWidget(self.tabs)
        self.splitter.setStretchFactor(0, 3)
        self.splitter.setStretchFactor(1, 1)
        self.splitter.setSizes([640, 230])
        layout = QtWidgets.QVBoxLayout(self)
        layout.setContentsMargins(4, 4, 4, 4)
        layout.addLayout(bar)
        layout.addWidget(self.splitter, 1)
        self._layout_changed()

    def _step_button(self, view: str, n: int, key: str) -> QtWidgets.QToolButton:
        button = QtWidgets.QToolButton(text=f"{n:+d}")
        self._step_buttons.append(button)
        button.setToolTip(f"{view} {n:+d} frame{'s' if abs(n) > 1 else ''} ({key})")
        button.setAutoRepeat(True)
        button.clicked.connect(lambda _=False: self.step(view, n))
        return button

    def _build_actions(self) -> None:
        self.actions: dict[str, QtGui.QAction] = {}

        def action(name: str, keys, slot) -> None:
            act = QtGui.QAction(name, self)
            act.setShortcuts(
                [
                    QtGui.QKeySequence(k)
                    for k in (keys if isinstance(keys, (list, tuple)) else [keys])
                ]
            )
            act.setShortcutContext(QtCore.Qt.ShortcutContext.WidgetWithChildrenShortcut)
            act.setAutoRepeat(True)
            act.triggered.connect(slot)
            self.addAction(act)
            self.actions[name] = act

        for view, (back, forward) in (("left", ("A", "D")), ("right", ("J", "L"))):
            action(f"{view} -1", back, lambda _=False, v=view: self.step(v, -1))
            action(f"{view} +1", forward, lambda _=False, v=view: self.step(v, 1))
            action(f"{view} -10", f"Shift+{back}", lambda _=False, v=view: self.step(v, -10))
            action(f"{view} +10", f"Shift+{forward}", lambda _=False, v=view: self.step(v, 10))
        action("both -1", "Left", lambda: self.step("both", -1))
        action("both +1", "Right", lambda: self.step("both", 1))
        action("both -10", "Shift+Left", lambda: self.step("both", -10))
        action("both +10", "Shift+Right", lambda: self.step("both", 10))
        action("jump left", "G", lambda: self._focus_spin("left"))
        action("jump right", "Shift+G", lambda: self._focus_spin("right"))
        action("lock", "K", self.lock_check.toggle)
        action("follow", "Shift+P", self.follow_check.toggle)
        action("match", "P", self.go_to_match)
        action("mark anchor", "M", self.mark_anchor)
        action(
            "delete anchor",
            [QtGui.QKeySequence.StandardKey.Delete, "Backspace"],
            self._delete_selected,
        )
        action("next unsure", "O", self.next_unsure)
        if self.document is None:  # in the main window its Edit menu's undo / redo call the pane's
            action("undo", QtGui.QKeySequence.StandardKey.Undo, self.undo)
            action("redo", [QtGui.QKeySequence.StandardKey.Redo, "Ctrl+Shift+Z"], self.redo)
        action("raw/rectified", "V", self.toggle_rectified)
        action(
            "layout",
            "B",
            lambda: self.layout_combo.setCurrentIndex(
                (self.layout_combo.currentIndex() + 1) % len(LAYOUTS)
            ),
        )
        action("guides", "R", self.guides_check.toggle)
        action("clear points", "Escape", self.clear_points)
        action("export", "Ctrl+E", self.export_dialog)
        for act in self.actions.values():
            if act.text().startswith(("left", "right", "both")):
                continue
            act.setAutoRepeat(False)

    def _set_enabled(self, enabled: bool) -> None:
        for w in (
            self.mode_combo,
            self.layout_combo,
            self.blend_slider,
            self.lock_check,
            self.follow_check,
            self.mark_button,
            self.match_button,
            self.export_button,
            *self.spins.values(),
        ):
            w.setEnabled(enabled)
        for button in self._step_buttons:
            button.setEnabled(enabled)
        if enabled:
            self._update_mode_choice()
            self.match_button.setEnabled(self.model is not None)
            self.follow_check.setEnabled(self.model is not None)

    def _update_mode_choice(self) -> None:
        usable = self._rectification_usable()
        item = self.mode_combo.model().item(1)
        item.setEnabled(usable is None)
        self.mode_combo.setItemData(
            1,
            usable or "Undistort and rectify with the calibration",
            QtCore.Qt.ItemDataRole.ToolTipRole,
        )
        if usable is not None and self.mode_combo.currentIndex() == 1:
            self.mode_combo.setCurrentIndex(0)

    def _rectification_usable(self) -> str | None:
        """None when rectified display is possible, else why not."""
        if self.calibration is None:
            return "No calibration: open a project with one, or start with --calib"
        if self.left is not None:
            size = self.calibration.image_size
            for stream in (self.left, self.right):
                if tuple(stream.index.frame_size) != tuple(size):
                    w, h = stream.index.frame_size
                    return (
                        f"The footage is {w}x{h} but the calibration is "
                        f"for {size[0]}x{size[1]} images"
                    )
        return None

    # ------------------------------------------------------------------ display
    def rectified(self) -> bool:
        return (
            self.mode_combo.currentIndex() == 1
            and self.display is not None
            and self._rectification_usable() is None
        )

    def _display_frame(self, view: str, index: int, factor: int) -> np.ndarray:
        key = (view, index, factor, self.rectified())
        cached = self._display_cache.get(key)
        if cached is not None:
            self._display_cache.move_to_end(key)
            return cached
        stream = self.left if view == "left" else self.right
        raw = np.asarray(stream.frame(index))
        if self.rectified():
            image = self.display.rectify(view, raw, factor)
        elif factor > 1:
            h, w = raw.shape[:2]
            image = cv2.resize(
                raw,
                (max(1, math.ceil(w / factor)), max(1, math.ceil(h / factor))),
                interpolation=cv2.INTER_AREA,
            )
        else:
            image = raw
        self._display_cache[key] = image
        self._display_bytes += image.nbytes
        while self._display_bytes > self.DISPLAY_CACHE_BYTES and len(self._display_cache) > 2:
            _, old = self._display_cache.popitem(last=False)
            self._display_bytes -= old.nbytes
        return image

    def _clear_display_cache(self) -> None:
        self._display_cache.clear()
        self._display_bytes = 0

    def _full_size(self, view: str) -> tuple[int, int]:
        if self.rectified():
            return tuple(self.display.size)
        stream = self.left if view == "left" else self.right
        return tuple(stream.index.frame_size)

    def refresh(self) -> None:
        """Redraw the views for the current frames, mode and layout."""
        if self.left is None:
            return
        factor = self.view.display_factor()
        try:
            left = self._display_frame("left", self.i, factor)
            right = self._display_frame("right", self.j, factor)
        except CatenaryError as exc:
            show_error(self, "A frame cannot be read", exc)
            return
        layout = LAYOUTS[self.layout_combo.currentIndex()]
        sizes = {"left": self._full_size("left"), "right": self._full_size("right")}
        if layout == "side by side":
            self.view.set_images({"left": left, "right": right}, sizes)
        else:
            image = compose(layout, left, right, self.blend_slider.value() / 100.0)
            self.view.set_images({"left": image}, {"left": sizes["left"], "right": sizes["right"]})
        self._update_texts()
        self.view.set_points(self.points)

    def _mode_changed(self) -> None:
        self.points = {
            "left": None,
            "right": None,
        }  # raw and rectified pixels differ: measure again
        self.refresh()
        self._update_measure()

    def _layout_changed(self) -> None:
        layout = LAYOUTS[self.layout_combo.currentIndex()]
        self.blend_slider.setVisible(layout == "blend")
        self.view.set_layout(layout)
        self.refresh()

    def _stream_title(self, view: str) -> str:
        stream = self.left if view == "left" else self.right
        index = self.i if view == "left" else self.j
        t = stream.index.time_of(index)
        when = f" · {t:.3f} s" if t is not None else ""
        return f"{view} · {stream.path.name} · frame {index} / {stream.frame_count - 1}{when}"

    def _update_texts(self) -> None:
        mode = "rectified" if self.rectified() else "raw"
        layout = LAYOUTS[self.layout_combo.currentIndex()]
        if layout == "side by side":
            self.view.set_titles(self._stream_title("left"), self._stream_title("right"))
        else:
            self.view.set_titles(
                f"{layout} of left frame {self.i} and right frame {self.j} ({mode})"
                + (" · left red, right cyan" if layout == "anaglyph" else ""),
                "",
            )
        for view in ("left", "right"):
            stream = self.left if view == "left" else self.right
            index = self.i if view == "left" else self.j
            t = stream.index.time_of(index)
            self.time_labels[view].setText(
                f"of {stream.frame_count - 1}" + (f" · {t:.3f} s" if t is not None else "")
            )
        parts = [f"Left {self.i}, right {self.j}: offset {self.j - self.i:+d} frames"]
        if self.model is not None:
            m = self.model.propose(self.i)
            if m.status == "matched":
                agree = (
                    "✓ these frames match"
                    if m.right == self.j
                    else f"the images say right {m.right}"
                )
                parts.append(
                    f"{agree} (margin {m.margin:.1f})" if m.margin < 1e5 else f"{agree} (anchor)"
                )
            elif m.status == "unsure":
                parts.append(
                    f"? unsure: best guess right {m.right} (margin {m.margin:.1f}, not clear): "
                    "check the frames and mark an anchor (M) if they match"
                )
            elif m.status == "dropped":
                parts.append(
                    f"the right frame of this moment was dropped (nearest right {m.right}, "
                    f"{round(m.residual, 2) + 0.0:+.2f} frames away)"
                )
            else:
                parts.append("the right stream does not cover this moment")
        else:
            parts.append("no sync proposal yet")
        if any(
            a.left == self.i and a.right == self.j
            for a in (self.state.anchors if self.state else ())
        ):
            parts.append("anchor")
        self.info.setText(" · ".join(parts))
        self._update_measure()

    # ------------------------------------------------------------------ clicked features
    def _clicked(self, view: str, x: float, y: float) -> None:
        self.points[view] = (x, y)
        self.view.set_points(self.points)
        self._update_measure()

    def clear_points(self) -> None:
        self.points = {"left": None, "right": None}
        self.view.set_points(self.points)
        self._update_measure()

    def measurement(self) -> dict | None:
        """Row difference, disparity and depth of the clicked pair of points (rectified
        coordinates)."""
        pl, pr = self.points["left"], self.points["right"]
        if pl is None or pr is None:
            return None
        out: dict[str, Any] = {"rectified": False}
        if self.rectified():
            (xl, yl), (xr, yr) = pl, pr
            out["rectified"] = True
        elif self.display is not None and self._rectification_usable() is None:
            (xl, yl), (xr, yr) = (
                self.display.to_rectified("left", *pl),
                self.display.to_rectified("right", *pr),
            )
            out["rectified"] = True
        else:
            (xl, yl), (xr, yr) = pl, pr
        out["row_difference"] = yl - yr
        out["disparity"] = xl - xr
        if out["rectified"]:
            Q = self.display.Q
            X = Q @ np.array([xl, yl, xl - xr, 1.0])
            if abs(X[3]) > 1e-12:
                out["depth"] = float(X[2] / X[3])
                out["unit"] = self.calibration.unit
        return out

    def _update_measure(self) -> None:
        m = self.measurement()
        if m is None:
            which = [v for v in ("left", "right") if self.points[v] is None]
            if len(which) == 2:
                text = (
                    "Click a feature in the left view and the same feature in the "
                    "right view to measure the row difference, disparity and depth."
                    if self.view.layout_name == "side by side"
                    else "Click a feature for the left point and "
                    "Shift+click it for the right point."
                )
            else:
                text = f"Now click the same feature in the {which[0]} view."
            self.measure.setText(text)
            return
        where = "rectified" if m["rectified"] else "raw (no usable calibration)"
        text = (
            f"Row difference {m['row_difference']:+.1f} px (rectification or sync error) · "
            f"disparity {m['disparity']:.1f} px · {where}"
        )
        if "depth" in m:
            depth, unit = m["depth"], m["unit"]
            if unit in LENGTH_UNITS_IN_CM:
                text += f" · depth {depth * LENGTH_UNITS_IN_CM[unit] / 100.0:.2f} m"
            else:
                text += f" · depth {depth:.1f} (calibration units)"
            if m["disparity"] <= 0:
                text += " (disparity ≤ 0: the points are not a match, or the views are swapped)"
        self.measure.setText(text)
