"""The parameters editor, generated from the metadata of :class:`pipeline.parameters.Parameters`.

One group per stage in TABLE 7 order; each field gets an editor fitting its
type and range, a label with the paper's symbol, its unit, and a tooltip
citing the section or equation. Values changed from the TABLE 7 defaults are
shown in bold. Invalid combinations (``Parameters`` raises
:class:`~pipeline.errors.ParameterError`) are shown on the editor and not
passed on.
"""

from __future__ import annotations

import dataclasses
import html
import math
from pathlib import Path
from typing import Any

from PySide6 import QtCore, QtWidgets

from pipeline.errors import CatenaryError, ParameterError
from pipeline.parameters import Parameters, parameter_fields

from .dialogs import show_error

DEFAULTS = Parameters()


def _title(name: str) -> str:
    words = name.replace("_", " ")
    return words[0].upper() + words[1:]


def field_tooltip(f: dataclasses.Field) -> str:
    """Rich-text tooltip: symbol, description, unit, source in the dissertation, range and
    default."""
    meta = f.metadata
    default = getattr(DEFAULTS, f.name)
    rows = [
        f"<b>{html.escape(meta['symbol'])}</b> &mdash; {html.escape(meta['description'])}",
        f"Unit: {html.escape(meta['unit'])}",
        f"Source: {html.escape(meta['source'])} ({html.escape(meta['stage'])})",
    ]
    if meta.get("choices"):
        rows.append("Choices: " + ", ".join(html.escape(c) for c in meta["choices"]))
    elif meta.get("minimum") is not None or meta.get("maximum") is not None:
        rows.append(f"Range: [{meta.get('minimum')}, {meta.get('maximum')}]")
    shown = default if not isinstance(default, float) else f"{default:.6g}"
    if meta["unit"] == "rad":
        shown = f"{shown} ({math.degrees(default):.4g}&deg;)"
    rows.append(f"Default (TABLE 7): {shown}")
    rows.append(f"Field: <code>{f.name}</code>")
    return "<br>".join(rows)


class ParametersEditor(QtWidgets.QWidget):
    """Edit a :class:`Parameters`; emits :attr:`parametersChanged` with each valid new object."""

    parametersChanged = QtCore.Signal(object)

    def __init__(
        self, parent: QtWidgets.QWidget | None = None, parameters: Parameters | None = None
    ):
        super().__init__(parent)
        self._values: dict[str, Any] = (parameters or DEFAULTS).to_dict()
        self._parameters = parameters or DEFAULTS
        self._pending: dict[str, Any] = {}
        self._editors: dict[str, QtWidgets.QWidget] = {}
        self._labels: dict[str, QtWidgets.QLabel] = {}
        self._units: dict[str, QtWidgets.QLabel] = {}
        self.source_path: Path | None = None

        title = QtWidgets.QLabel("<b>Parameters</b> (TABLE 7)")
        buttons = QtWidgets.QHBoxLayout()
        buttons.addWidget(title)
        buttons.addStretch(1)
        self.load_button = QtWidgets.QPushButton("Load…", toolTip="Load a parameters file (JSON)")
        self.save_button = QtWidgets.QPushButton("Save…", toolTip="Save these parameters to a file")
        self.reset_button = QtWidgets.QPushButton(
            "Defaults", toolTip="Reset every value to TABLE 7"
        )
        for b in (self.load_button, self.save_button, self.reset_button):
            buttons.addWidget(b)
        self.load_button.clicked.connect(self._load_clicked)
        self.save_button.clicked.connect(self._save_clicked)
        self.reset_button.clicked.connect(self.reset)

        self.status = QtWidgets.QLabel()
        self.status.setWordWrap(True)

        body = QtWidgets.QWidget()
        body_layout = QtWidgets.QVBoxLayout(body)
        body_layout.setContentsMargins(2, 2, 2, 2)
        groups: dict[str, QtWidgets.QFormLayout] = {}
        for f in parameter_fields():
            stage = f.metadata["stage"] or "other"
            if stage not in groups:
                box = QtWidgets.QGroupBox(stage[0].upper() + stage[1:])
                form = QtWidgets.QFormLayout(box)
                form.setFieldGrowthPolicy(
                    QtWidgets.QFormLayout.FieldGrowthPolicy.AllNonFixedFieldsGrow
                )
                form.setRowWrapPolicy(QtWidgets.QFormLayout.RowWrapPolicy.WrapAllRows)
                form.setLabelAlignment(QtCore.Qt.AlignmentFlag.AlignLeft)
                body_layout.addWidget(box)
                groups[stage] = form
            self._add_row(groups[stage], f)
        body_layout.addStretch(1)
        scroll = QtWidgets.QScrollArea()
        scroll.setWidgetResizable(True)
        scroll.setWidget(body)
        scroll.setHorizontalScrollBarPolicy(QtCore.Qt.ScrollBarPolicy.ScrollBarAlwaysOff)

        layout = QtWidgets.QVBoxLayout(self)
        layout.setContentsMargins(0, 0, 0, 0)
        layout.addLayout(buttons)
        layout.addWidget(self.status)
        layout.addWidget(scroll, 1)
        self._refresh()

    # ------------------------------------------------------------------ building
    def _add_row(self, form: QtWidgets.QFormLayout, f: dataclasses.Field) -> None:
        meta = f.metadata
        value = self._values[f.name]
        tip = field_tooltip(f)
        if meta.get("choices"):
            editor = QtWidgets.QComboBox()
            editor.addItems(list(meta["choices"]))
            editor.currentTextChanged.connect(lambda text, n=f.name: self._edited(n, text))
        elif f.name == "window_sizes":
            editor = QtWidgets.QLineEdit()
            editor.setPlaceholderText("odd sizes, e.g. 3, 5, 7, 9")
            editor.editingFinished.connect(
                lambda n=f.name, e=editor: self._edited_sizes(n, e.text())
            )
        elif f.type in ("str", str):
            editor = QtWidgets.QLineEdit()
            editor.setPlaceholderText("(default)")
            editor.editingFinished.connect(
                lambda n=f.name, e=editor: self._edited(n, e.text().strip())
            )
        elif f.type in ("int", int):
            editor = QtWidgets.QSpinBox()
            editor.setRange(
                int(meta.get("minimum") or 0), int(min(meta.get("maximum") or 2**31 - 1, 2**31 - 1))
            )
            editor.setKeyboardTracking(False)
            editor.valueChanged.connect(lambda v, n=f.name: self._edited(n, int(v)))
        else:
            editor = QtWidgets.QDoubleSpinBox()
            decimals = 5 if meta["unit"] == "rad" else 4
            editor.setDecimals(decimals)
            editor.setRange(
                float(meta.get("minimum") if meta.get("minimum") is not None else -1e9),
                float(meta.get("maximum") if meta.get("maximum") is not None else 1e9),
            )
            editor.setSingleStep(0.01 if meta["unit"] in ("rad", "fraction") else 0.1)
            editor.setKeyboardTracking(False)
            editor.valueChanged.connect(lambda v, n=f.name: self._edited(n, float(v)))
        editor.setToolTip(tip)
        symbol = meta["symbol"] if meta["symbol"] not in ("-", "") else ""
        label = QtWidgets.QLabel(_title(f.name) + (f"  ({symbol})" if symbol else ""))
        label.setToolTip(tip)
        unit = QtWidgets.QLabel()
        unit.setMinimumWidth(40)
        unit.setToolTip(tip)
        row = QtWidgets.QHBoxLayout()
        row.setContentsMargins(0, 0, 0, 0)
        if not isinstance(editor, QtWidgets.QLineEdit):
            editor.setFixedWidth(200 if isinstance(editor, QtWidgets.QComboBox) else 120)
        row.addWidget(editor)
        row.addWidget(unit)
        row.addStretch(1)
        holder = QtWidgets.QWidget()
        holder.setLayout(row)
        form.addRow(label, holder)
        self._editors[f.name] = editor
        self._labels[f.name] = label
        self._units[f.name] = unit
        self._show_value(f.name, value)

    def _show_value(self, name: str, value: Any) -> None:
        editor = self._editors[name]
        editor.blockSignals(True)
        try:
            if isinstance(editor, QtWidgets.QComboBox):
                editor.setCurrentText(str(value))
            elif isinstance(editor, QtWidgets.QLineEdit):
                editor.setText(
                    value if isinstance(value, str) else ", ".join(str(v) for v in value)
                )
            else:
                editor.setValue(value)
        finally:
            editor.blockSignals(False)
        meta = next(f.metadata for f in parameter_fields() if f.name == name)
        unit = meta["unit"] if meta["unit"] not in ("-",) else ""
        if meta["unit"] == "rad":
            unit = f"rad = {math.degrees(float(value)):.3g}°"
        self._units[name].setText(unit)

    # ------------------------------------------------------------------ editing
    def _edited_sizes(self, name: str, text: str) -> None:
        try:
            sizes = [
                int(part)
                for part in text.replace(";", ",").replace(" ", ",").split(",")
                if part.strip()
            ]
        except ValueError:
            self._pending[name] = text
            self._invalid(name, f"{name}: write whole numbers separated by commas, got {text!r}")
            return
        self._edited(name, sizes)

    def _edited(self, name: str, value: Any) -> None:
        # Edits that are only invalid together with another value (w_min >= w_max) wait in
        # ``_pending`` until the other one is changed too.
        values = {**self._values, **self._pending, name: value}
        try:
            params = Parameters(**values)
        except ParameterError as exc:
            self._pending[name] = value
            self._invalid(name, str(exc))
            return
        shown = set(self._pending) | {name}
        self._pending = {}
        self._values = params.to_dict()
        self._parameters = params
        for key in shown:
            self._show_value(key, self._values[key])
        self._refresh()
        self.parametersChanged.emit(params)

    def _invalid(self, name: str, message: str) -> None:
        self._refresh()
        for key in self._pending:
            self._editors[key].setStyleSheet(
                "background: #5c2323;" if self._dark() else "background: #ffd6d6;"
            )
        self._editors[name].setStyleSheet(
            "background: #5c2323;" if self._dark() else "background: #ffd6d6;"
        )
        self.status.setText(
            f"<span style='color:#e05050'>Not applied: {html.escape(message)}</span>"
        )

    def _dark(self) -> bool:
        return self.palette().window().color().lightness() < 128

    def _refresh(self) -> None:
        changed = 0
        defaults = DEFAULTS.to_dict()
        for name, label in self._labels.items():
            differs = self._values[name] != defaults[name]
            changed += differs
            font = label.font()
            font.setBold(differs)
            label.setFont(font)
            self._editors[name].setStyleSheet("")
        source = f" from {self.source_path.name}" if self.source_path else ""
        if changed:
            self.status.setText(f"{changed} value(s) differ from TABLE 7 (bold){source}.")
        else:
            self.status.setText(
                f"TABLE 7 defaults{source}. Hover a name for its symbol, unit and source."
            )

    # ------------------------------------------------------------------ public API
    def parameters(self) -> Parameters:
        return self._parameters

    def set_parameters(
        self, params: Parameters, source: Path | None = None, emit: bool = True
    ) -> None:
        self._parameters = params
        self._values = params.to_dict()
        self._pending = {}
        self.source_path = source
        for name, value in self._values.items():
            self._show_value(name, value)
        self._refresh()
        if emit:
            self.parametersChanged.emit(params)

    def reset(self) -> None:
        self.set_parameters(Parameters())

    def load(self, path: str | Path) -> Parameters:
        params = Parameters.load(path)
        self.set_parameters(params, Path(path))
        return params

    def save(self, path: str | Path) -> Path:
        written = self._parameters.save(path)
        self.source_path = Path(path)
        self._refresh()
        return written

    def _load_clicked(self) -> None:
        path, _ = QtWidgets.QFileDialog.getOpenFileName(
            self, "Load parameters", str(self._start_folder()), "Parameters (*.json);;All files (*)"
        )
        if path:
            try:
                self.load(path)
            except CatenaryError as exc:
                show_error(self, "Cannot load parameters", exc)

    def _save_clicked(self) -> None:
        start = self._start_folder() / "parameters.json"
        path, _ = QtWidgets.QFileDialog.getSaveFileName(
            self, "Save parameters", str(start), "Parameters (*.json)"
        )
        if path:
            try:
                self.save(path)
            except (CatenaryError, OSError) as exc:
                show_error(self, "Cannot save parameters", exc)

    def _start_folder(self) -> Path:
        if self.source_path is not None:
            return self.source_path.parent
        return Path(self.property("startFolder") or Path.home())
