"""GUI latency: a brush stroke to the updated overlay on 1080p (target 16 ms), switching pairs in
the
Annotate pane (first visit 300 ms, cached 200 ms), panning 1080p and 4K.

The Annotate pane is driven with real mouse events on the view's viewport
(offscreen Qt platform unless one is set); each timing runs from sending the
event until the event loop has handled it and painted the viewport (Qt
repaints only the changed region, as in use), so it includes the truth
update, the overlay tiles and the painting; a move without a paint is
not counted. At the release the stroke is committed to the truth (undo
step, autosave queued) and redrawn exactly; it repaints only if that
differs from what the drag showed. The truth already
holds 4 lines of 120 strokes each (like the synthetic writer's 16 px pieces),
and the row "full re-rasterise" is what redrawing the whole instance mask
(``Truth.instance_mask``) would cost instead of the local update.
"""

from __future__ import annotations

import os
import statistics
import tempfile
import time
from pathlib import Path

SECTION = "GUI latency"
TARGET_MS = 16.0


def _stats(times: list[float]) -> dict:
    ms = sorted(t * 1000.0 for t in times)
    return {
        "median ms": statistics.median(ms),
        "p95 ms": ms[min(len(ms) - 1, int(round(0.95 * (len(ms) - 1))))],
        "samples": len(ms),
    }


def _meets(stats: dict) -> str:
    """Judged on the median (a shared, loaded machine makes the tail noisy); the p95 is shown
    too."""
    if stats["median ms"] > TARGET_MS:
        return "no"
    return "yes" if stats["p95 ms"] <= TARGET_MS else "median yes, p95 no"


def _prefilled(truth, lines: int = 4, strokes: int = 120):
    from annotations.truth import Stroke

    w, h = truth.image_size
    for k in range(lines):
        truth = truth.with_new_line()
        line_id = truth.line_ids[-1]
        for j in range(strokes):
            x = j * w / strokes
            y = h * (k + 1) / (lines + 1) + 0.05 * x
            truth = truth.with_stroke(
                line_id, Stroke("polyline", ((x, y), (x + w / strokes, y + 0.8)), 6.0)
            )
    return truth


class _PaintCounter:
    """Counts paint events of a widget (an event filter)."""

    def __init__(self, widget):
        from PySide6 import QtCore

        class Filter(QtCore.QObject):
            def eventFilter(inner, obj, event):  # noqa: N805
                if event.type() == QtCore.QEvent.Type.Paint:
                    self.count += 1
                return False

        self.count = 0
        self.filter = Filter()
        widget.installEventFilter(self.filter)


def _handled(app, viewport, event, counter, times: list[float], need_paint: bool = True) -> None:
    """Send ``event`` and let the loop paint; keep the time (only when it painted, if
    ``need_paint``)."""
    from PySide6 import QtWidgets

    before = counter.count
    start = time.perf_counter()
    QtWidgets.QApplication.sendEvent(viewport, event)
    app.processEvents()
    elapsed = time.perf_counter() - start
    if counter.count > before or not need_paint:
        times.append(elapsed)


def _mouse(kind, pos, buttons):
    from PySide6 import QtCore, QtGui

    button = (
        QtCore.Qt.MouseButton.LeftButton
        if kind != QtCore.QEvent.Type.MouseMove
        else QtCore.Qt.MouseButton.NoButton
    )
    p = QtCore.QPointF(pos)
    return QtGui.QMouseEvent(kind, p, p, button, buttons, QtCore.Qt.KeyboardModifier.NoModifier)


def _stroke_latency(
    size: tuple[int, int], strokes: int = 10, moves: int = 30
) -> tuple[dict, dict, float]:
    import numpy as np
    from PySide6 import QtCore, QtWidgets

    from annotations.project import ProjectStore, create_project
    from gui.qt.annotate_pane import AnnotatePane
    from gui.qt.document import ProjectDocument

    app = QtWidgets.QApplication.instance() or QtWidgets.QApplication([])
    with tempfile.TemporaryDirectory() as tmp:
        w, h = size
        sky = np.repeat(np.linspace(140, 230, h, dtype=np.float32)[:, None], w, axis=1)
        rgb = np.repeat(sky[..., None], 3, axis=2).astype(np.uint8)
        ProjectStore(create_project(Path(tmp) / "project", "bench")).add_pair("pair_000", rgb, rgb)
        document = ProjectDocument()
        pane = AnnotatePane(document)
        pane.resize(1600, 1000)
        pane.show()
        document.open(Path(tmp) / "project")
        pair = document.current_pair
        document.edit(pair, _prefilled(document.truth(pair)))
        app.processEvents()
        pane.view.fit()
        app.processEvents()
        viewport = pane.view.viewport()
        counter = _PaintCounter(viewport)
        move_times, release_times = [], []
        left = QtCore.Qt.MouseButton.LeftButton
        none = QtCore.Qt.MouseButton.NoButton
        for s in range(strokes):
            y = h * (0.15 + 0.7 * s / max(strokes - 1, 1))
            pts = [
                pane.view.pixel_to_widget(w * (0.1 + 0.8 * k / moves), y + 20 * (k % 3))
                for k in range(moves + 1)
            ]
            QtWidgets.QApplication.sendEvent(
                viewport, _mouse(QtCore.QEvent.Type.MouseButtonPress, pts[0], left)
            )
            app.processEvents()
            for p in pts[1:]:
                _handled(
                    app,
                    viewport,
                    _mouse(QtCore.QEvent.Type.MouseMove, p, left),
                    counter,
                    move_times,
                )
            _handled(
                app,
                viewport,
                _mouse(QtCore.QEvent.Type.MouseButtonRelease, pts[-1], none),
                counter,
                release_times,
                need_paint=False,
            )
            settle = (
                time.perf_counter() + 0.1
            )  # the autosave starts 30 ms after the stroke, beside the UI:
            while time.perf_counter() < settle:  # let it finish before timing the next stroke
                app.processEvents()
            document.saver.flush()
        truth = document.truth(pair)
        start = time.perf_counter()
        truth.instance_mask()
        full = time.perf_counter() - start
        document.saver.flush()
        document.close()
        pane.close()
        pane.deleteLater()
        app.processEvents()
    return _stats(move_times), _stats(release_times), full


def _pan_latency(size: tuple[int, int], frames: int = 30) -> dict:
    import numpy as np
    from PySide6 import QtWidgets

    from gui.qt.image_view import StereoImageView

    app = QtWidgets.QApplication.instance() or QtWidgets.QApplication([])
    view = StereoImageView()
    view.resize(1600, 1000)
    view.show()
    rng = np.random.default_rng(0)
    w, h = size
    image = rng.integers(0, 255, (h, w, 3), dtype=np.uint8)
    view.set_images(image, image, fit=True)
    overlay = np.zeros((h, w, 4), np.uint8)
    overlay[h // 2 - 4 : h // 2 + 4] = (255, 0, 0, 255)
    view.panel("left").set_raster("bench", overlay, z=10)
    app.processEvents()
    vb = view.panel("left").viewbox
    vb.scaleBy((0.5, 0.5))
    app.processEvents()
    counter = _PaintCounter(view.viewport())
    times = []
    for k in range(frames):
        before = counter.count
        start = time.perf_counter()
        vb.translateBy(x=w / 200 * (1 if k % 2 else -1))
        app.processEvents()
        if counter.count > before:
            times.append(time.perf_counter() - start)
    view.close()
    view.deleteLater()
    app.processEvents()
    return _stats(times)


def _switch_latency(size: tuple[int, int], pairs: int = 6, rounds: int = 3) -> tuple[dict, dict]:
    """PgDn in the Annotate pane (1080p pairs with truth): first visit (images read) and cached
    pairs."""
    import numpy as np
    from PySide6 import QtWidgets

    from annotations.project import ProjectStore, create_project
    from gui.qt.annotate_pane import AnnotatePane
    from gui.qt.document import ProjectDocument

    app = QtWidgets.QApplication.instance() or QtWidgets.QApplication([])
    with tempfile.TemporaryDirectory() as tmp:
        w, h = size
        rng = np.random.default_rng(0)
        project = create_project(Path(tmp) / "project", "bench")
        store = ProjectStore(project)
        for k in range(pairs):
            rgb = rng.integers(120, 240, (h, w, 3), dtype=np.uint8)
            from annotations.truth import Truth

            project = store.add_pair(
                f"pair_{k:03d}",
                rgb,
                rgb,
                truth=_prefilled(Truth(f"pair_{k:03d}", (w, h)), lines=4, strokes=30),
            )
        document = ProjectDocument()
        document.IMAGE_CACHE = pairs
        pane = AnnotatePane(document)
        pane.resize(1600, 1000)
        pane.show()
        document.open(Path(tmp) / "project")
        app.processEvents()
        first, cached = [], []
        for r in range(rounds + 1):
            for _ in range(pairs):
                start = time.perf_counter()
                document.step_pair(1)
                app.processEvents()
                (first if r == 0 else cached).append(time.perf_counter() - start)
        document.close()
        pane.close()
        pane.deleteLater()
        app.processEvents()
    return _stats(first[:-1]), _stats(cached)


def run() -> list[dict]:
    os.environ.setdefault("QT_QPA_PLATFORM", "offscreen")
    import pyqtgraph as pg

    pg.setConfigOptions(imageAxisOrder="row-major")
    rows = []
    move, release, full = _stroke_latency((1920, 1080))
    for item, stats in (
        ("brush drag: mouse move -> overlay painted", move),
        ("stroke end: release -> truth updated, overlay painted", release),
    ):
        rows.append(
            {
                "section": SECTION,
                "item": item,
                "image": "1920x1080",
                **stats,
                "target ms": TARGET_MS,
                "meets": _meets(stats),
            }
        )
    rows.append(
        {
            "section": SECTION,
            "item": "for comparison: full re-rasterise (Truth.instance_mask)",
            "image": "1920x1080",
            "median ms": full * 1000.0,
            "samples": 1,
        }
    )
    new, cached = _switch_latency((1920, 1080))
    for item, stats, target in (
        ("next pair (PgDn) -> Annotate pane shown, first visit", new, 300.0),
        ("next pair (PgDn) -> Annotate pane shown, cached pair", cached, 200.0),
    ):
        rows.append(
            {
                "section": SECTION,
                "item": item,
                "image": "1920x1080",
                **stats,
                "target ms": target,
                "meets": "yes" if stats["median ms"] <= target else "no",
            }
        )
    for size in ((1920, 1080), (3840, 2160)):
        stats = _pan_latency(size)
        rows.append(
            {
                "section": SECTION,
                "item": "pan one step -> painted (zoomed 2x, one overlay)",
                "image": f"{size[0]}x{size[1]}",
                **stats,
                "target ms": TARGET_MS,
                "meets": _meets(stats),
            }
        )
    return rows


if __name__ == "__main__":
    from gui.cli.commands.bench import format_table

    print(format_table(run()))
