"""The Review pane's depth errors: per-line table and plot against exact and stereo truth,
cached."""

from __future__ import annotations

import csv
import shutil
import subprocess
import sys

import numpy as np
import pytest

from annotations.depth_errors import truth_depth
from annotations.depth_scoring import exact_pair_errors
from annotations.sample import write_synthetic_project
from pipeline.outputs import read_lines_json
from pipeline.synthetic import SceneConfig

pytest.importorskip("pytestqt")
pytestmark = pytest.mark.gui


@pytest.fixture(scope="module")
def evaluated(tmp_path_factory):
    """A generated pair (seed 1, 960x540) with stereo truth strokes, run and scored by `catenary
    evaluate`
    (which writes each pair's lines.json)."""
    folder = write_synthetic_project(
        tmp_path_factory.mktemp("depth") / "proj", [1], SceneConfig(image_size=(960, 540))
    )
    done = subprocess.run(
        [sys.executable, "-m", "gui.cli.main", "evaluate", str(folder)],
        capture_output=True,
        text=True,
        check=False,
    )
    assert done.returncode == 0, done.stderr
    return folder


def _review(qtbot, tmp_path, folder, wait=True):
    from gui.qt.run_selector import RunLoader
    from tests.gui_support import shown_main_window

    window = shown_main_window(qtbot, tmp_path, (1600, 1000))
    assert window.open_project(folder)
    loader = RunLoader.of(window.document)
    qtbot.waitUntil(lambda: not loader.busy and loader.pending is None, timeout=60_000)
    review = window.review_pane
    window.tabs.setCurrentWidget(review)
    review.refresh()
    review.left_tabs.setCurrentWidget(review.depth)
    if wait:
        qtbot.waitUntil(
            lambda: not review.depth.slot.busy and bool(review.depth.cache), timeout=60_000
        )
    return window, review


def _close(window):
    from gui.qt.run_selector import RunLoader

    window.review_pane.depth.shutdown()
    RunLoader.of(window.document).wait()
    window.document.close()


def _table(review) -> list[dict]:
    from gui.qt.review_depth import COLUMNS

    t = review.depth.table
    return [{c: t.item(r, k).text() for k, c in enumerate(COLUMNS)} for r in range(t.rowCount())]


def test_exact_depth_rows_plot_and_cache(qtbot, tmp_path, evaluated, monkeypatch):
    folder = tmp_path / "proj"
    shutil.copytree(evaluated, folder)
    window, review = _review(qtbot, tmp_path, folder)
    try:
        doc = read_lines_json(folder / "runs" / "default" / "pair_000" / "lines.json")
        Q = window.document.calibration().cropped_Q()
        expected = exact_pair_errors("pair_000", truth_depth(folder, "pair_000"), doc["lines"], Q)
        expected = [e for e in expected if e.points]
        rows = _table(review)
        assert len(rows) == len(expected) >= 1 and {r["Truth"] for r in rows} == {"exact"}
        by_line = {int(r["Line"]): r for r in rows}
        for e in expected:
            s, row = e.stats(), by_line[e.detection_id]
            assert (
                int(row["Points"]) == s["points"]
                and row["Median |err| (m)"] == f"{s['median_m']:.3f}"
            )
            assert (
                row["Median rel."] == f"{s['relative']:.1%}"
                and row["Distance (m)"] == f"{s['distance_m']:.2f}"
            )
            assert row["Depth"].startswith("flagged" if e.flagged else "trusted")
            # an independent look at the truth: the detected depth of each point within its error
            # of the map
            assert s["relative"] < 0.2
        plotted = sum(len(item.data) for item in review.depth.points.values())
        assert plotted == sum(e.points for e in expected)
        assert len(review.depth.medians.data) == len(expected)
        window.grab().save(str(tmp_path / "review_depth.png"))
        # the info line comes from the cache: redrawing the pair compares nothing again
        import gui.qt.review_depth as module

        calls = []
        monkeypatch.setattr(module, "pair_depth_errors", lambda *a, **k: calls.append(a) or [])
        window.document.set_current_pair("pair_000")
        review._draw_pair("pair_000")
        review._draw_pair("pair_000")
        review.refresh()
        qtbot.wait(50)
        assert not calls and "Median depth error: line" in review.view.info.text()
        # a changed lines file is compared again
        path = folder / "runs" / "default" / "pair_000" / "lines.json"
        path.write_text(path.read_text())
        review.refresh()
        qtbot.waitUntil(lambda: bool(calls) and not review.depth.slot.busy, timeout=30_000)
    finally:
        _close(window)


def test_stereo_truth_rows_equal_evaluates_table(qtbot, tmp_path, evaluated):
    """Without the generator's depth map the pane scores against the stereo strokes, as evaluate
    does."""
    folder = tmp_path / "proj"
    shutil.copytree(evaluated, folder)
    (folder / "synthetic" / "pair_000_truth.npz").unlink()
    report = list(
        csv.DictReader((evaluated / "runs" / "default" / "report" / "depth_lines.csv").open())
    )
    window, review = _review(qtbot, tmp_path, folder)
    try:
        rows = _table(review)
        assert rows and {r["Truth"] for r in rows} == {"stereo"}
        mine = {(r["Line"], r["Truth line"]): r for r in rows}
        assert len(mine) == len([r for r in report if int(r["points"])])
        for r in report:
            if not int(r["points"]):
                continue
            row = mine[(r["detection"], r["truth line"])]
            assert int(row["Points"]) == int(r["points"])
            assert np.isclose(
                float(row["Median |err| (m)"]), float(r["median |error| m"]), atol=6e-4
            )
            assert np.isclose(float(row["p90 |err| (m)"]), float(r["p90 |error| m"]), atol=6e-4)
    finally:
        _close(window)


def test_a_result_of_this_session_is_compared_without_a_lines_file(qtbot, tmp_path, evaluated):
    """A pair run in the app (its result in memory, no lines.json): the rows come from the
    result."""
    import dataclasses

    from annotations.metrics import evaluate_pair
    from pipeline.fileio import read_image
    from pipeline.parameters import Parameters
    from pipeline.run import run_pipeline

    folder = tmp_path / "proj"
    shutil.copytree(evaluated, folder)
    shutil.rmtree(folder / "runs")
    window, review = _review(qtbot, tmp_path, folder, wait=False)
    try:
        doc = window.document
        assert not review.depth.cache  # no run: nothing to compare
        left, right = (
            read_image(folder / "pairs" / f"pair_000_{side}.png") for side in ("left", "right")
        )
        params = dataclasses.replace(Parameters(), verification="off")
        result = run_pipeline(left, right, doc.calibration(), params, rectified=True)
        doc.set_result("pair_000", result)
        doc.set_scores("pair_000", evaluate_pair(doc.records["pair_000"], doc.truth("pair_000")))
        review.refresh()
        qtbot.waitUntil(
            lambda: not review.depth.slot.busy and bool(review.depth.cache), timeout=60_000
        )
        expected = [
            e
            for e in exact_pair_errors(
                "pair_000", truth_depth(folder, "pair_000"), result.lines, result.preprocessing.Q
            )
            if e.points
        ]
        rows = _table(review)
        assert sorted(int(r["Line"]) for r in rows) == sorted(e.detection_id for e in expected)
        assert sorted(int(r["Points"]) for r in rows) == sorted(e.points for e in expected)
    finally:
        _close(window)
