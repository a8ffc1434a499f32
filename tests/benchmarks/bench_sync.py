"""Sync pane latency: one step of the streams with the rectified 1080p display (target 50 ms).

The Sync pane (gui/sync_pane.py) shows two 1920x1080 MJPG streams rendered
through a distorted, rotated rig, undistorted and rectified, side by side in a
1600x1000 window (offscreen Qt unless a platform is set). Each timing runs from
the step call until the event loop has run and the view has repainted, so it
holds the decode (or cache hit), the remap at display scale, the image upload
and the painting. Stepping back right after stepping forward is a cache hit;
"back, cold" starts from a fresh stream at frame 35, so the first step back
seeks (verified) and decodes the frames before it, and later ones hit the cache;
"after a pause" gives the pane the idle time in which it decodes the 12 frames
before the current ones in the background.
The export row is the rectify + PNG write per pair of pipeline.preprocessing's
Rectifier, for comparison. Each row also gives the process's CPU time per step:
on a loaded machine the wall time grows, the CPU time barely.
"""

from __future__ import annotations

import os
import statistics
import sys
import tempfile
import time
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parent))
sys.path.insert(0, str(Path(__file__).resolve().parents[1]))

SECTION = "Sync pane latency"
TARGET_MS = 50.0
SIZE = (1920, 1080)
FRAMES = 48


def _stats(times: list[tuple[float, float]]) -> dict:
    """Wall time (what the person waits) and the process's CPU time (the work, whatever the machine's load)."""
    ms = sorted(t[0] * 1000.0 for t in times)
    cpu = sorted(t[1] * 1000.0 for t in times)
    return {"median ms": statistics.median(ms), "p95 ms": ms[min(len(ms) - 1, int(round(0.95 * (len(ms) - 1))))],
            "max ms": ms[-1], "cpu median ms": statistics.median(cpu), "samples": len(ms)}


def _meets(stats: dict) -> str:
    if stats["median ms"] > TARGET_MS:
        return "no"
    return "yes" if stats["p95 ms"] <= TARGET_MS else "median yes, p95 no"


def _painted(app, pane, action) -> tuple[float, float]:
    start, cpu = time.perf_counter(), time.process_time()
    action()
    app.processEvents()
    pane.view.viewport().repaint()
    return time.perf_counter() - start, time.process_time() - cpu


def _calibration():
    from pipeline.synthetic.rig import RawRig

    return RawRig.default(SIZE).calibration()


def run() -> list[dict]:
    os.environ.setdefault("QT_QPA_PLATFORM", "offscreen")
    from PySide6 import QtWidgets

    import numpy as np

    from gui.sync_pane import SyncPane
    from sync_footage import write_test_footage

    app = QtWidgets.QApplication.instance() or QtWidgets.QApplication([])
    rows = []
    with tempfile.TemporaryDirectory() as tmp:
        os.environ["CATENARY_CACHE"] = str(Path(tmp) / "cache")
        footage = write_test_footage(Path(tmp) / "footage", left_count=FRAMES, offset=3, right_drops=((20, 1),),
                                     size=SIZE)
        calibration = _calibration()

        def opened_pane():
            pane = SyncPane(calibration=calibration)
            pane.resize(1600, 1000)
            pane.show()
            worker = pane.open_footage(footage.left, footage.right)
            worker.wait()
            deadline = time.perf_counter() + 60
            while pane.left is None and time.perf_counter() < deadline:
                app.processEvents()
            pane.mode_combo.setCurrentIndex(1)
            app.processEvents()
            return pane

        pane = opened_pane()
        factor = pane.view.display_factor()
        cases = {}
        for name, view, n, count in (("left +1 (decode forward)", "left", 1, 20),
                                     ("left -1 (back over frames just shown)", "left", -1, 15),
                                     ("both +1", "both", 1, 15),
                                     ("right +10", "right", 10, 2),
                                     ("right -10", "right", -10, 2)):
            cases[name] = [_painted(app, pane, lambda v=view, k=n: pane.step(v, k)) for _ in range(count)]
        pane.mode_combo.setCurrentIndex(0)
        app.processEvents()
        pane.set_frames(5, 5, follow=False)
        cases["raw: left +1 (for comparison)"] = [_painted(app, pane, lambda: pane.step("left", 1)) for _ in range(15)]
        pane.shutdown()
        pane.close()
        pane.deleteLater()
        app.processEvents()

        cold = opened_pane()
        cold.set_frames(35, 35, follow=False)
        for stream in (cold.left, cold.right):
            stream.close()  # empty caches: the next steps back must seek
        cases["left -1, cold (seek back, verified)"] = [_painted(app, cold, lambda: cold.step("left", -1))
                                                        for _ in range(12)]
        cold.set_frames(40, 40, follow=False)
        for stream in (cold.left, cold.right):
            stream.close()
        pause = time.perf_counter() + 20  # a person looking at the frames: the pane prefetches behind them
        wanted = range(40 - cold.PREFETCH_FRAMES, 41)
        while time.perf_counter() < pause and not all(s.is_cached(k) for s in (cold.left, cold.right) for k in wanted):
            app.processEvents()
            time.sleep(0.01)
        cases["left -1 after a pause (prefetched while idle)"] = [
            _painted(app, cold, lambda: cold.step("left", -1)) for _ in range(12)]
        cold.shutdown()
        cold.close()
        cold.deleteLater()
        app.processEvents()

        for name, times in cases.items():
            stats = _stats(times)
            rows.append({"section": SECTION, "item": f"step {name} -> painted, rectified side by side"
                         if not name.startswith("raw") else f"step {name} -> painted, raw side by side",
                         "image": f"{SIZE[0]}x{SIZE[1]}", "display scale": f"1/{factor}", **stats,
                         "target ms": TARGET_MS, "meets": _meets(stats)})

        from annotations.footage import open_stream
        from pipeline.fileio import atomic_write_image
        from pipeline.preprocessing import Rectifier

        rectifier = Rectifier(calibration)
        left, right = open_stream(footage.left), open_stream(footage.right)
        times = []
        for k in range(5):
            start, cpu = time.perf_counter(), time.process_time()
            a, b = rectifier.rectify(np.asarray(left.frame(k)), np.asarray(right.frame(k)))
            atomic_write_image(Path(tmp) / f"l{k}.png", a)
            atomic_write_image(Path(tmp) / f"r{k}.png", b)
            times.append((time.perf_counter() - start, time.process_time() - cpu))
        rows.append({"section": SECTION, "item": "export one pair: decode, Rectifier.rectify, 2 PNG writes",
                     "image": f"{SIZE[0]}x{SIZE[1]}", **_stats(times)})
    return rows


if __name__ == "__main__":
    for row in run():
        print(row)
