"""The 3D pane: fitted curves and their distances, depth errors in generated projects, Open3D
viewers closed.

A one-pair generated project (640x360, seed 4) is run through the
pipeline; its true depth (synthetic/pair_000_truth.npz) gives each line's
depth error, which the pane lists beside the model's distance.
"""

from __future__ import annotations

import dataclasses
import sys

import numpy as np
import pytest
from PySide6 import QtCore

from annotations.depth_errors import line_depth_errors, truth_depth
from annotations.sample import write_synthetic_project
from gui.qt.document import ProjectDocument
from gui.qt.view3d_pane import View3DPane, model_curves
from pipeline.errors import FileFormatError
from pipeline.fileio import read_image
from pipeline.parameters import Parameters
from pipeline.run import run_pipeline
from pipeline.synthetic import SceneConfig


@pytest.fixture(scope="module")
def generated(tmp_path_factory):
    folder = write_synthetic_project(
        tmp_path_factory.mktemp("p") / "project", [4], SceneConfig(image_size=(640, 360))
    )
    document = ProjectDocument()
    project = document.open(folder)
    left = read_image(folder / "pairs" / "pair_000_left.png")
    right = read_image(folder / "pairs" / "pair_000_right.png")
    # verification off: this test is about depth errors, and the learned stage removes this pair's
    # only line that reaches the end (a far line under 1 px of disparity; see issue 13's note)
    params = dataclasses.replace(Parameters(), verification="off")
    result = run_pipeline(left, right, project.calibration(), params, rectified=True)
    yield folder, document, result
    document.close()


def test_depth_errors_of_a_generated_pair(generated):
    folder, _, result = generated
    instance, depth = truth_depth(folder, "pair_000")
    errors = line_depth_errors(result.lines, instance, depth, result.preprocessing.Q)
    assert errors, "the pair's lines lie on true lines"
    print("\n" + "\n".join(f"line {e.line_id}: {e.nearest_m:.2f} m {e.describe()}" for e in errors))
    # the nearest distance's error and the points' median error tell the same story (seed 4 at
    # 640x360: a line at 6.7 m, under 1 px of disparity, measured at 0.6 m on its neighbour:
    # flagged, see test_line_model)
    for e in errors:
        assert abs(abs(e.relative_error) - e.point_error) < 0.1
    for e in errors:
        assert e.describe().startswith(
            f"truth {e.true_nearest_m:.2f} m, error {e.relative_error:+.1%}"
        )
        assert e.describe().endswith("outside its interval") != e.inside
    assert truth_depth(folder, "no_such_pair") is None
    for e in errors:  # per point: the detected depth is the truth plus the error
        assert len(e.true_depth_m) == len(e.error_m) > 0
        assert abs(float(np.median(np.abs(e.error_m) / e.true_depth_m)) - e.point_error) < 1e-12


def test_a_truncated_truth_file_is_a_file_error(generated, tmp_path):
    folder = tmp_path / "project"
    (folder / "synthetic").mkdir(parents=True)
    data = (generated[0] / "synthetic" / "pair_000_truth.npz").read_bytes()
    (folder / "synthetic" / "pair_000_truth.npz").write_bytes(data[: len(data) // 2])
    with pytest.raises(FileFormatError, match=r"pair_000_truth\.npz.*not a readable \.npz"):
        truth_depth(folder, "pair_000")


@pytest.mark.slow
def test_pane_lists_curves_distances_and_errors(qtbot, generated):
    _, document, result = generated
    document.set_current_pair("pair_000")
    document.set_result("pair_000", result)
    pane = View3DPane(document)
    qtbot.addWidget(pane)
    pane.show()
    qtbot.waitExposed(pane)
    curves = model_curves(result.lines)
    assert len(pane.curves) == len(curves) == sum(line.model is not None for line in result.lines)
    text = pane.distances.text()
    for c in pane.curves:
        assert f"line {c['id']}: {c['label']}" in text
        assert (c["near"][:, 2] <= c["curve"][:, 2] + 1e-9).all()  # the band's near edge is nearer
    assert "truth" in text


def test_closing_ends_open3d_viewers(qtbot, tmp_path):
    """A viewer still open when the app closes is ended (here a stand-in process that would run a
    minute)."""
    document = ProjectDocument()
    pane = View3DPane(document)
    qtbot.addWidget(pane)
    process = QtCore.QProcess(pane)
    process.finished.connect(lambda *_: None)
    process.errorOccurred.connect(lambda *_: None)
    pane._processes.append(process)
    process.start(sys.executable, ["-c", "import time; time.sleep(60)"])
    assert process.waitForStarted(10_000)
    pane.shutdown()
    assert process.state() == QtCore.QProcess.ProcessState.NotRunning
    assert pane._processes == []


def test_pane_draws_truth_points_beside_the_detections(qtbot, generated, tmp_path):
    """Truth in 3D (issue 21): the generated pair's stereo strokes and exact depth, toggled by T,
    with a legend;
    the exact points are the depth map's back-projection, the stereo ones lie on them."""
    from scipy.spatial import cKDTree

    from gui.qt.view3d_pane import ProjectionCloud

    folder, document, result = generated
    document.set_current_pair("pair_000")
    document.results.pop("pair_000", None)
    pane = View3DPane(document)
    qtbot.addWidget(pane)
    pane.resize(1280, 720)
    pane.show()
    qtbot.waitExposed(pane)
    # before any run the truth is shown alone
    assert set(pane.truth) == {"stereo", "exact"} and not len(pane.points)
    instance, depth = truth_depth(folder, "pair_000")
    exact = pane.truth["exact"]
    on = np.isfinite(depth[instance > 0])
    assert len(exact) == min(int(on.sum()), 20000)
    # projected back through the rig (x f / z + cx) each exact point lands on a true line pixel of
    # that depth
    Q = document.calibration().cropped_Q()
    f, cx, cy = Q[2, 3], -Q[0, 3], -Q[1, 3]
    u = np.rint(exact[:, 0] * f / exact[:, 2] + cx).astype(int)
    v = np.rint(exact[:, 1] * f / exact[:, 2] + cy).astype(int)
    assert (instance[v, u] > 0).all() and np.allclose(depth[v, u] / 1000.0, exact[:, 2])
    gap, _ = cKDTree(exact).query(pane.truth["stereo"])
    z = pane.truth["stereo"][:, 2]
    assert np.median(gap / z) < 0.02  # stereo truth within 2 % of the depth of the exact points
    assert "stereo truth" in pane.legend.text() and "exact depth" in pane.legend.text()
    document.set_result("pair_000", result)
    assert len(pane.points) and set(pane.truth) == {"stereo", "exact"}
    if isinstance(pane.cloud, ProjectionCloud):
        assert len(pane.cloud.truth_items) == 4  # two kinds in two projections
    pane.grab().save(str(tmp_path / "view3d_truth.png"))
    with qtbot.waitActive(pane):
        pane.activateWindow()
    pane.export_button.setFocus()
    qtbot.keyClick(pane.export_button, QtCore.Qt.Key.Key_T)
    assert (
        not pane.truth_check.isChecked()
        and pane.truth == {}
        and "stereo truth" not in pane.legend.text()
    )
    if isinstance(pane.cloud, ProjectionCloud):
        assert pane.cloud.truth_items == []
    pane.truth_check.setChecked(True)
    assert set(pane.truth) == {"stereo", "exact"}


def test_a_stored_run_draws_as_the_session_result_did(qtbot, generated, tmp_path):
    """Issue 21/14: a run on disk (its lines JSON) opened in a fresh document draws the same
    points, curves, distances and depth errors as the pipeline result it was written from; a
    truncated file is a message in the info line."""
    import shutil

    from annotations.depth_scoring import write_pair_lines
    from annotations.project import open_project
    from annotations.runs import run_project

    folder = tmp_path / "project"
    shutil.copytree(generated[0], folder)
    results = {}

    def keep(pair_id, result, run):
        results[pair_id] = result
        write_pair_lines(pair_id, result, run)

    params = dataclasses.replace(Parameters(), verification="off")
    run_project(open_project(folder), params=params, on_pair=keep)
    document = ProjectDocument()
    document.open(folder)
    document.set_current_pair("pair_000")
    pane = View3DPane(document)
    qtbot.addWidget(pane)
    pane.resize(1280, 720)
    pane.show()
    qtbot.waitExposed(pane)
    try:
        assert "From the stored run 'default' (lines.json)" in pane.info.text()
        stored = pane.points.copy(), [dict(c) for c in pane.curves], pane.distances.text()
        qtbot.wait(300)  # the layout settles before the screenshot
        pane.grab().save(str(tmp_path / "view3d_stored.png"))
        # Export PLY writes the stored lines' points and curves (a curve's sample count may move
        # by one with the file's rounding of its length)
        from pipeline.outputs import curve_points, read_point_cloud

        ply, _ = read_point_cloud(pane.export_ply(tmp_path / "stored.ply"))
        want = len(stored[0]) + len(curve_points(results["pair_000"].lines)[0])
        assert abs(len(ply) - want) <= len(stored[1])
        document.set_result("pair_000", results["pair_000"])
        assert "stored run" not in pane.info.text()
        assert len(pane.points) == len(stored[0]) > 0
        assert np.allclose(pane.points, stored[0], atol=1e-5)  # the file keeps 6 decimals
        assert len(pane.curves) == len(stored[1]) > 0
        for c, s in zip(pane.curves, stored[1], strict=True):
            assert (c["id"], c["label"], c["flagged"], c["flags"]) == (
                s["id"],
                s["label"],
                s["flagged"],
                s["flags"],
            )
            assert np.allclose(c["curve"], s["curve"], atol=1e-4)
        assert pane.distances.text() == stored[2] and "truth" in stored[2]
        path = folder / "runs" / "default" / "pair_000" / "lines.json"
        data = path.read_bytes()
        path.write_bytes(data[: len(data) // 2])
        document.results.pop("pair_000")
        messages = []
        pane.message.connect(messages.append)
        pane.refresh()
        assert pane.info.text().startswith("The stored run's lines cannot be drawn: ")
        assert "lines.json" in messages[0] and not len(pane.points) and pane.curves == []
    finally:
        document.close()
