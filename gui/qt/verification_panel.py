"""The verification stages in the Pipeline pane: candidates coloured by score and a threshold
slider.

The slider re-partitions the scores the run already computed
(:meth:`pipeline.verification.Verification.kept_at`): moving it redraws at
once, nothing is re-run. The threshold it shows is only a preview until it is
written to the parameters (``verification_min_score_2d/3d``) by the button.
"""

from __future__ import annotations

import html

import numpy as np
from PySide6 import QtCore, QtWidgets

from pipeline import overlays

from .stage_views import HoverIndex, Shown, StageView, _bar, _layer


class ThresholdSlider(QtWidgets.QWidget):
    """A 0..1 threshold slider with its value; ``thresholdChanged(float)`` while it moves, -1 = the
    stage's own."""

    thresholdChanged = QtCore.Signal(float)
    applyRequested = QtCore.Signal(float)

    def __init__(self, parent=None):
        super().__init__(parent)
        self.slider = QtWidgets.QSlider(QtCore.Qt.Orientation.Horizontal)
        self.slider.setRange(0, 100)
        self.slider.setToolTip(
            "Preview another verification threshold on this pair without running again"
        )
        self.value_label = QtWidgets.QLabel()
        self.value_label.setMinimumWidth(150)
        self.reset_button = QtWidgets.QPushButton("Model's threshold")
        self.apply_button = QtWidgets.QPushButton("Use in parameters")
        self.apply_button.setToolTip(
            "Write this threshold into the parameters (the next run uses it)"
        )
        layout = QtWidgets.QHBoxLayout(self)
        layout.setContentsMargins(0, 0, 0, 0)
        layout.addWidget(QtWidgets.QLabel("Verification threshold"))
        layout.addWidget(self.slider, 1)
        layout.addWidget(self.value_label)
        layout.addWidget(self.reset_button)
        layout.addWidget(self.apply_button)
        self.override: float | None = None
        self.slider.valueChanged.connect(self._moved)
        self.reset_button.clicked.connect(self.reset)
        self.apply_button.clicked.connect(
            lambda: self.applyRequested.emit(self.slider.value() / 100)
        )

    def show_stage(self, threshold: float) -> None:
        """Show the slider for a stage whose own threshold is ``threshold`` (kept while
        overridden)."""
        self.setVisible(True)
        value = self.override if self.override is not None else threshold
        self.slider.blockSignals(True)
        self.slider.setValue(int(round(value * 100)))
        self.slider.blockSignals(False)
        self.value_label.setText(
            f"{value:.2f}" + ("" if self.override is not None else " (model's)")
        )

    def _moved(self, value: int) -> None:
        self.override = value / 100
        self.value_label.setText(f"{self.override:.2f} (preview)")
        self.thresholdChanged.emit(self.override)

    def reset(self) -> None:
        self.override = None
        self.thresholdChanged.emit(-1.0)


class VerificationView(StageView):
    """One verification stage: every candidate coloured by score, kept thick and removed thin."""

    def __init__(self, kind: str, slider: ThresholdSlider | None = None):
        self.kind = kind
        self.slider = slider
        self.stage = f"{kind} verification"
        self.title = f"{kind} verification: candidates by score"
        self.short = f"{kind} verification: scores"

    def verification(self, result):
        return getattr(result, "verification_2d" if self.kind == "2D" else "verification_3d", None)

    def show(self, left, right, result):
        verification = self.verification(result)
        if verification is None:
            return Shown("This result has no verification stage.")
        override = self.slider.override if self.slider is not None else None
        threshold = (
            verification.threshold if override is None or not verification.enabled else override
        )
        if self.slider is not None:
            self.slider.show_stage(verification.threshold)
        rgb = (
            result.preprocessing.left_rgb
            if hasattr(result.preprocessing, "left_rgb")
            else result.preprocessing.rgb
        )
        _layer(left, overlays.verification_overlay(rgb, verification, threshold))
        index = HoverIndex(left.shape)
        score = dict(zip(verification.ids.tolist(), verification.scores.tolist(), strict=True))
        for line in tuple(verification.kept) + tuple(verification.removed):
            s = score.get(line.id, float("nan"))
            verdict = "kept" if s >= threshold else "removed"
            index.add_pixels(
                np.rint(line.centre),
                f"<b>Candidate {line.id}</b>: score {s:.2f}, {verdict} at "
                f"threshold {threshold:.2f}",
            )
        if not verification.enabled:
            legend = "Verification is off (parameters): every candidate is kept."
        else:
            kept = int(np.count_nonzero(verification.scores >= threshold))
            legend = (
                f"{kept} of {len(verification.ids)} candidates score at least {threshold:.2f} "
                f"({html.escape('thick: kept, thin: removed')}); drag the threshold to preview."
            )
        return Shown(
            legend,
            colour_bar=(_bar(0.0, 1.0), 0.0, 1.0, "score"),
            hover=lambda view, x, y: index.lookup(x, y, 4) if view == "left" else "",
        )


def verification_views(slider: ThresholdSlider) -> list[VerificationView]:
    """The two verification entries of the stage selector, sharing one slider."""
    return [VerificationView("2D", slider), VerificationView("3D", slider)]


def with_verification(views: list[StageView], slider: ThresholdSlider) -> list[StageView]:
    """``views`` with the 2D verification entry after 2D detection's and the 3D one after 3D
    filtering's."""
    out = list(views)
    for view, after in zip(
        verification_views(slider), ("2D detection", "3D filtering"), strict=True
    ):
        at = max((k for k, v in enumerate(out) if v.stage == after), default=len(out) - 1)
        out.insert(at + 1, view)
    return out


def apply_threshold(document, view, value: float) -> None:
    """Write the slider's threshold for ``view``'s stage into the document's parameters."""
    if isinstance(view, VerificationView):
        name = "verification_min_score_2d" if view.kind == "2D" else "verification_min_score_3d"
        document.set_parameters(document.parameters.replace(**{name: float(value)}))
