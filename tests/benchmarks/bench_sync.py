"""Sync: the pane's stepping latency, the proposal's speed, and its accuracy over many generated
seeds.

Proposal speed ("Sync proposal"): two 300-frame 1920x1080 MJPG streams
(tests/sync_footage.py's panning scene, 7 frames apart, 3 right drops) are indexed
(decode, fingerprints, motion energy, image shifts), then aligned without anchors
and with end anchors (annotations.sync_model.fit_sync); target: under 10 s.

Accuracy ("Sync accuracy"): seeds of tests/sync_footage.generated_case (the
synthetic generator: offsets -30..+30, drift up to 1/1000, 0-5 drops of 1-3
frames in each stream, still scenes for even seeds, moving ones for odd) at
320x180, 300 frames, without anchors and with anchors on the first and last true
matches: share of left frames given their true right frame (or none when it has
none) and the number of wrong matches shown as sure (must be 0); each seed's row
names its wrong stretches (left frames, what was proposed against the truth, the
status and margin) so a failure can be read. Targets: >= 98 % without anchors,
100 % with end anchors. The images are compared rectified with each footage's own
calibration. Protocol: seeds 1-20 are for development (settings are tuned on them);
the bench reports seeds 101-112 by default (looked at while fixing, so no longer
independent); 113-120 were the fresh seeds of one session and were then diagnosed in
the next; 121-132 were rendered and scored once, after the last change of that next
session: run ``CATENARY_BENCH_SYNC_SEEDS=121-132`` for them. Later sessions developed on
101-112 and 121-168 (all seen now); 169-192 were rendered in session 6 and scored once, after
its last change (old and new code), then developed on in session 7; 193-216 were rendered in
session 7 and scored once, after its last change (old and new code). Use fresh seeds (217 on,
the lead's) for an independent figure after any change.
Renders are cached in ``$CATENARY_CACHE/bench-sync`` (a seed takes 25-60 s of CPU);
``CATENARY_BENCH_SYNC_SEEDS`` (e.g. ``1-5`` or ``101-130``) picks other seeds. The
built-in sample's footage with anchors 0:7, 60:63, 140:142 is scored too when it exists.

Pane latency: one step of the streams with the rectified 1080p display (target 50 ms).

The Sync pane (gui/qt/sync_pane.py) shows two 1920x1080 MJPG streams rendered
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
    """Wall time (what the person waits) and the process's CPU time (the work, whatever the
    machine's load)."""
    ms = sorted(t[0] * 1000.0 for t in times)
    cpu = sorted(t[1] * 1000.0 for t in times)
    return {
        "median ms": statistics.median(ms),
        "p95 ms": ms[min(len(ms) - 1, int(round(0.95 * (len(ms) - 1))))],
        "max ms": ms[-1],
        "cpu median ms": statistics.median(cpu),
        "samples": len(ms),
    }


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


def latency_rows() -> list[dict]:
    os.environ.setdefault("QT_QPA_PLATFORM", "offscreen")
    import numpy as np
    from PySide6 import QtWidgets
    from sync_footage import write_test_footage

    from gui.qt.sync_pane import SyncPane

    app = QtWidgets.QApplication.instance() or QtWidgets.QApplication([])
    rows = []
    with tempfile.TemporaryDirectory() as tmp:
        os.environ["CATENARY_CACHE"] = str(Path(tmp) / "cache")
        footage = write_test_footage(
            Path(tmp) / "footage", left_count=FRAMES, offset=3, right_drops=((20, 1),), size=SIZE
        )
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
        for name, view, n, count in (
            ("left +1 (decode forward)", "left", 1, 20),
            ("left -1 (back over frames just shown)", "left", -1, 15),
            ("both +1", "both", 1, 15),
            ("right +10", "right", 10, 2),
            ("right -10", "right", -10, 2),
        ):
            cases[name] = [
                _painted(app, pane, lambda v=view, k=n: pane.step(v, k)) for _ in range(count)
            ]
        pane.mode_combo.setCurrentIndex(0)
        app.processEvents()
        pane.set_frames(5, 5, follow=False)
        cases["raw: left +1 (for comparison)"] = [
            _painted(app, pane, lambda: pane.step("left", 1)) for _ in range(15)
        ]
        pane.shutdown()
        pane.close()
        pane.deleteLater()
        app.processEvents()

        cold = opened_pane()
        cold.set_frames(35, 35, follow=False)
        for stream in (cold.left, cold.right):
            stream.close()  # empty caches: the next steps back must seek
        cases["left -1, cold (seek back, verified)"] = [
            _painted(app, cold, lambda: cold.step("left", -1)) for _ in range(12)
        ]
        cold.set_frames(40, 40, follow=False)
        for stream in (cold.left, cold.right):
            stream.close()
        pause = (
            time.perf_counter() + 20
        )  # a person looking at the frames: the pane prefetches behind them
        wanted = range(40 - cold.PREFETCH_FRAMES, 41)
        while time.perf_counter() < pause and not all(
            s.is_cached(k) for s in (cold.left, cold.right) for k in wanted
        ):
            app.processEvents()
            time.sleep(0.01)
        cases["left -1 after a pause (prefetched while idle)"] = [
            _painted(app, cold, lambda: cold.step("left", -1)) for _ in range(12)
        ]
        cold.shutdown()
        cold.close()
        cold.deleteLater()
        app.processEvents()

        for name, times in cases.items():
            stats = _stats(times)
            rows.append(
                {
                    "section": SECTION,
                    "item": f"step {name} -> painted, rectified side by side"
                    if not name.startswith("raw")
                    else f"step {name} -> painted, raw side by side",
                    "image": f"{SIZE[0]}x{SIZE[1]}",
                    "display scale": f"1/{factor}",
                    **stats,
                    "target ms": TARGET_MS,
                    "meets": _meets(stats),
                }
            )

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
        rows.append(
            {
                "section": SECTION,
                "item": "export one pair: decode, Rectifier.rectify, 2 PNG writes",
                "image": f"{SIZE[0]}x{SIZE[1]}",
                **_stats(times),
            }
        )
    return rows


def _score(model, l2r: dict) -> tuple[float, int, int]:
    """(share of left frames right, wrong matches shown as sure, sure matches)."""
    matches = model.propose_all()
    right = sum((m.right if m.proposed else None) == l2r.get(m.left) for m in matches)
    wrong_sure = sum(m.matched and m.right != l2r.get(m.left) for m in matches)
    return right / len(matches), wrong_sure, sum(m.matched for m in matches)


def failures(model, l2r: dict) -> str:
    """The wrong stretches: "left a-b: got x.. want y.. (status, margin m)", at most three."""
    wrong = [m for m in model.propose_all() if (m.right if m.proposed else None) != l2r.get(m.left)]
    runs: list[list] = []
    for m in wrong:
        if runs and runs[-1][-1].left == m.left - 1:
            runs[-1].append(m)
        else:
            runs.append([m])
    parts = []
    for run in runs[:3]:
        first = run[0]
        got = first.right if first.proposed else "none"
        statuses = sorted({m.status for m in run})
        want = l2r.get(first.left, "none")
        parts.append(
            f"left {first.left}-{run[-1].left}: got {got} want {want} "
            f"({'/'.join(statuses)}, margin {min(m.margin for m in run):.1f})"
        )
    return "; ".join(parts) + (f"; +{len(runs) - 3} more" if len(runs) > 3 else "")


def open_footage(folder: Path):
    """Both streams of a generated footage folder, profiles rectified with its own calibration."""
    from annotations.footage import open_stream
    from annotations.footage_index import ViewRectification
    from pipeline.calibration_io import load_calibration

    calibration = load_calibration(folder / "calibration.yml")
    return tuple(
        open_stream(folder / f"{v}.avi", rectification=ViewRectification(calibration, v))
        for v in ("left", "right")
    )


def proposal_rows() -> list[dict]:
    """Indexing vs proposal time for 2 x 300 frames at 1080p."""
    from sync_footage import write_test_footage

    from annotations.footage import open_stream
    from annotations.sync_model import Anchor, fit_sync

    rows = []
    with tempfile.TemporaryDirectory() as tmp:
        truth = write_test_footage(
            Path(tmp),
            left_count=300,
            offset=7,
            right_drops=((60, 1), (131, 2), (230, 1)),
            size=SIZE,
        )
        start, cpu = time.perf_counter(), time.process_time()
        left, right = open_stream(truth.left), open_stream(truth.right)
        index = (time.perf_counter() - start, time.process_time() - cpu)
        l2r = truth.left_to_right()
        ends = [Anchor(min(l2r), l2r[min(l2r)]), Anchor(max(l2r), l2r[max(l2r)])]
        rows.append(
            {
                "section": "Sync proposal",
                "item": "index both streams (decode, motion, shifts)",
                "frames": f"{left.frame_count} + {right.frame_count}",
                "image": f"{SIZE[0]}x{SIZE[1]}",
                "wall s": round(index[0], 2),
                "cpu s": round(index[1], 2),
            }
        )
        for name, anchors in (("no anchors", []), ("end anchors", ends)):
            start, cpu = time.perf_counter(), time.process_time()
            model = fit_sync(anchors, left.index, right.index)
            wall, used = time.perf_counter() - start, time.process_time() - cpu
            share, wrong_sure, _ = _score(model, l2r)
            rows.append(
                {
                    "section": "Sync proposal",
                    "item": f"proposal, {name}",
                    "image": f"{SIZE[0]}x{SIZE[1]}",
                    "wall s": round(wall, 2),
                    "cpu s": round(used, 2),
                    "vs indexing": f"{wall / index[0]:.2f}x",
                    "correct %": round(100 * share, 1),
                    "wrong shown sure": wrong_sure,
                    "target s": 10.0,
                    "meets": "yes"
                    if index[0] + wall <= 10.0
                    else ("proposal yes" if wall <= 10 else "no"),
                }
            )
    return rows


def _seeds() -> list[int]:
    text = os.environ.get("CATENARY_BENCH_SYNC_SEEDS", "101-112")
    out = []
    for part in text.split(","):
        lo, _, hi = part.partition("-")
        out += list(range(int(lo), int(hi or lo) + 1))
    return out


def accuracy_rows() -> list[dict]:
    """Share of true matches and sure wrong matches over generated seeds, and on the built-in
    sample."""
    import json

    from sync_footage import generated_case, generator_truth, write_generated

    from annotations.sync_model import Anchor, fit_sync

    cache = (
        Path(os.environ.get("CATENARY_CACHE") or Path.home() / ".cache" / "catenary") / "bench-sync"
    )
    rows = []
    totals = {"no anchors": [], "end anchors": []}
    for seed in _seeds():
        folder = cache / f"seed-{seed}-320x180"
        if not (folder / "sync_truth.json").is_file():
            write_generated(folder, seed)
        doc = json.loads((folder / "sync_truth.json").read_text())
        l2r = generator_truth(doc)
        left, right = open_footage(folder)
        config = generated_case(seed)
        ends = [Anchor(min(l2r), l2r[min(l2r)]), Anchor(max(l2r), l2r[max(l2r)])]
        for name, anchors in (("no anchors", []), ("end anchors", ends)):
            model = fit_sync(anchors, left.index, right.index)
            share, wrong_sure, sure = _score(model, l2r)
            totals[name].append((share, wrong_sure))
            rows.append(
                {
                    "section": "Sync accuracy",
                    "item": f"seed {seed}, {name}",
                    "scene": "moving" if config.speed_mm_s else "still",
                    "offset": config.offset_frames,
                    "drift": f"{config.clock_ratio - 1:+.5f}",
                    "drops R/L": f"{config.drops}/{config.left_drops}",
                    "correct %": round(100 * share, 1),
                    "sure %": round(100 * sure / left.frame_count, 1),
                    "wrong shown sure": wrong_sure,
                    "wrong stretches": failures(model, l2r),
                }
            )
        left.close()
        right.close()
    for name, target in (("no anchors", 98.0), ("end anchors", 100.0)):
        if totals[name]:
            shares = [s for s, _ in totals[name]]
            rows.append(
                {
                    "section": "Sync accuracy",
                    "item": f"all seeds, {name}",
                    "correct %": round(100 * statistics.mean(shares), 1),
                    "worst seed %": round(100 * min(shares), 1),
                    "wrong shown sure": sum(w for _, w in totals[name]),
                    "target %": target,
                    "meets": "yes"
                    if min(shares) * 100 >= target and not sum(w for _, w in totals[name])
                    else "no",
                }
            )
    from annotations.sample import sample_folder

    footage = sample_folder() / "footage"
    if (footage / "sync_truth.json").is_file():
        l2r = generator_truth(json.loads((footage / "sync_truth.json").read_text()))
        left, right = open_footage(footage)
        for name, anchors in (
            ("no anchors", []),
            ("anchors 0:7 60:63 140:142", [Anchor(0, 7), Anchor(60, 63), Anchor(140, 142)]),
        ):
            model = fit_sync(anchors, left.index, right.index)
            share, wrong_sure, sure = _score(model, l2r)
            rows.append(
                {
                    "section": "Sync accuracy",
                    "item": f"built-in sample, {name}",
                    "correct %": round(100 * share, 1),
                    "sure %": round(100 * sure / left.frame_count, 1),
                    "wrong shown sure": wrong_sure,
                    "wrong stretches": failures(model, l2r),
                    "target %": 100.0 if anchors else None,
                }
            )
    return rows


def run() -> list[dict]:
    return proposal_rows() + accuracy_rows() + latency_rows()


if __name__ == "__main__":
    for row in run():
        print(row)
