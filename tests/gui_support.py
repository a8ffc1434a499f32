"""Small projects for the GUI tests: a few synthetic-looking pairs at small size."""

from __future__ import annotations

from pathlib import Path

import numpy as np

from annotations.project import ProjectStore, create_project


def striped_pair(seed: int, size: tuple[int, int] = (160, 120)) -> tuple[np.ndarray, np.ndarray]:
    """A sky-like gradient with two dark lines; the right view is the left shifted by 6 px."""
    w, h = size
    rng = np.random.default_rng(seed)
    y = np.linspace(150, 230, h)[:, None]
    base = np.repeat(np.repeat(y, w, axis=1)[..., None], 3, axis=2)
    base = base + rng.normal(0, 3, base.shape)
    for row in (h // 3, 2 * h // 3):
        base[row - 1 : row + 2, :, :] = 40
    left = np.clip(base, 0, 255).astype(np.uint8)
    right = np.roll(left, -6, axis=1)
    return left, right


def small_project(
    folder: Path, pairs: int = 2, size: tuple[int, int] = (160, 120), calibration=None
):
    project = create_project(folder, "gui-test", calibration)
    store = ProjectStore(project)
    for k in range(pairs):
        left, right = striped_pair(k, size)
        project = store.add_pair(f"pair_{k:03d}", left, right)
    return project


def synthetic_project(folder: Path, seeds=(2, 3), size: tuple[int, int] = (320, 240)):
    """A stereo project of small synthetic pairs whose truth is the generator's exact instance
    mask."""
    from annotations.truth import lines_from_instance_mask, truth_from_masks
    from pipeline.synthetic import SceneConfig, generate_pair

    pairs = [generate_pair(seed, SceneConfig(image_size=size)) for seed in seeds]
    project = create_project(folder, "gui-synthetic", pairs[0].calibration)
    store = ProjectStore(project)
    for k, pair in enumerate(pairs):
        pair_id = f"pair_{k:03d}"
        truth = truth_from_masks(pair_id, lines_from_instance_mask(pair.instance_mask_left), size)
        project = store.add_pair(pair_id, pair.left_rgb, pair.right_rgb, truth=truth)
    return project


def shown_annotate_pane(qtbot, folder: Path, size: tuple[int, int]):
    """An Annotate pane on a new document, shown at ``size`` (width, height) with the project at
    ``folder`` open."""
    from gui.qt.annotate_pane import AnnotatePane
    from gui.qt.document import ProjectDocument

    document = ProjectDocument()
    pane = AnnotatePane(document)
    qtbot.addWidget(pane)
    pane.resize(*size)
    pane.show()
    qtbot.waitExposed(pane)
    document.open(folder)
    return pane


def shown_main_window(qtbot, folder: Path, size: tuple[int, int] | None = None):
    """The main window with its settings in ``folder/settings.ini``, shown (at ``size`` if
    given)."""
    from PySide6 import QtCore

    from gui.qt.app import MainWindow

    settings = QtCore.QSettings(str(folder / "settings.ini"), QtCore.QSettings.Format.IniFormat)
    window = MainWindow(settings)
    qtbot.addWidget(window)
    if size is not None:
        window.resize(*size)
    window.show()
    qtbot.waitExposed(window)
    return window
