"""`catenary evaluate` scores depth against stereo truth; the numbers match a recount from exact
truth."""

from __future__ import annotations

import csv
import json
import subprocess
import sys

import numpy as np
import pytest

from annotations.project import open_project
from annotations.sample import write_synthetic_project
from annotations.stereo_truth import resample
from pipeline.synthetic import SceneConfig, generate_pair

CONFIG = SceneConfig(image_size=(960, 540))
SEED = 1


@pytest.fixture(scope="module")
def evaluated(tmp_path_factory):
    folder = write_synthetic_project(tmp_path_factory.mktemp("stereo") / "proj", [SEED], CONFIG)
    done = subprocess.run(
        [sys.executable, "-m", "gui.cli.main", "evaluate", str(folder)],
        capture_output=True,
        text=True,
    )
    assert done.returncode == 0, done.stderr
    return folder, done.stdout


def _exact_depth_m(pair, line_id: int, points: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Exact camera Z (m) of the generator's 3D polyline at the nearest of its projected points, and
    that point's image distance: the recount's truth, independent of the stereo strokes."""
    line = next(candidate for candidate in pair.lines if candidate.id == line_id)
    ok = line.visibility & line.visibility_right
    # dense samples of the projected polyline with their Z, by linear interpolation of the vertices
    t = np.linspace(0, 1, 9)[:-1]
    xy, z = [], []
    for i in np.flatnonzero(ok[:-1] & ok[1:]):
        xy.append(
            line.points_left[i] + t[:, None] * (line.points_left[i + 1] - line.points_left[i])
        )
        z.append(line.polyline[i, 2] + t * (line.polyline[i + 1, 2] - line.polyline[i, 2]))
    xy, z = np.concatenate(xy), np.concatenate(z)
    dist = np.linalg.norm(points[:, None, :] - xy[None], axis=2)
    k = np.argmin(dist, axis=1)
    return z[k] / 1000.0, dist[np.arange(len(points)), k]


def test_evaluate_lists_depth_error_per_line_equal_to_a_recount(evaluated):
    folder, stdout = evaluated
    assert "depth error against stereo truth" in stdout
    report = folder / "runs" / "default" / "report"
    rows = list(csv.DictReader((report / "depth_lines.csv").open()))
    pairs = list(csv.DictReader((report / "depth_pairs.csv").open()))
    assert rows and pairs and pairs[0]["Image pair"] == "pair_000"
    summary = json.loads((report / "summary.json").read_text())
    assert summary  # the rest of the report is still written
    pair = generate_pair(SEED, CONFIG)
    doc = json.loads((folder / "runs" / "default" / "pair_000" / "lines.json").read_text())
    lines = {line["id"]: line for line in doc["lines"]}
    checked = 0
    for row in rows:
        line = lines[int(row["detection"])]
        centre = np.asarray(line["centre"], float).reshape(-1, 2)
        depth = np.array([np.nan if v is None else v for v in line["depth_m"]])
        true, dist = _exact_depth_m(pair, int(row["truth line"]), centre)
        use = np.isfinite(depth) & (dist <= 5.0)
        err = np.abs(depth[use] - true[use])
        # the stereo truth's points are ~1 px apart and within one disparity step of the exact
        # depth, so the recount differs from the report by far less than the errors themselves
        assert abs(int(row["points"]) - np.count_nonzero(use)) <= 0.02 * np.count_nonzero(use) + 2
        assert float(row["median |error| m"]) == pytest.approx(np.median(err), rel=0.03, abs=0.002)
        assert float(row["p90 |error| m"]) == pytest.approx(
            np.percentile(err, 90), rel=0.03, abs=0.004
        )
        assert float(row["median relative"]) == pytest.approx(
            np.median(err / true[use]), rel=0.03, abs=0.002
        )
        checked += 1
    assert checked >= 2


def test_depth_scoring_needs_the_lines_of_the_run(evaluated, tmp_path):
    """A run without lines.json (made before this scoring) is listed as not scored, not an error."""
    from annotations.depth_scoring import depth_errors
    from annotations.run_scoring import evaluate_run

    folder, _ = evaluated
    project = open_project(folder)
    evaluation = evaluate_run(project, "default")
    errors, skipped = depth_errors(project, "default", evaluation)
    assert errors and not skipped
    # the truth evaluate scored against is reused, not read again
    assert set(evaluation.truths) == {"pair_000"}
    with pytest.MonkeyPatch.context() as patch:
        patch.setattr(type(project), "load_truth", lambda *a: pytest.fail("truth read twice"))
        again, _ = depth_errors(project, "default", evaluation)
    assert [e.stats() for e in again] == [e.stats() for e in errors]
    (folder / "runs" / "default" / "pair_000" / "lines.json").rename(tmp_path / "lines.json")
    try:
        errors, skipped = depth_errors(project, "default", evaluation)
        assert not errors and skipped[0][0] == "pair_000" and "lines.json" in skipped[0][1]
    finally:
        (tmp_path / "lines.json").rename(folder / "runs" / "default" / "pair_000" / "lines.json")


def test_resampled_points_are_one_px_apart():
    pts = resample(np.array([[0.0, 0.0], [10.0, 0.0], [10.0, 5.5]]))
    steps = np.linalg.norm(np.diff(pts, axis=0), axis=1)
    assert len(pts) == 17 and np.allclose(steps[:-1], 1.0) and steps[-1] == pytest.approx(0.5)
