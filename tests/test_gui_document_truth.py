"""ProjectDocument.has_truth: which pairs are annotated, looking at one truth file per question."""

from __future__ import annotations

from pathlib import Path

import numpy as np
from scoring_scene import two_line_truth

from annotations.project import ProjectStore, create_project
from gui.qt.document import ProjectDocument
from pipeline.calibration import StereoCalibration

N_PAIRS = 6


def test_has_truth_follows_the_truth_files_and_stats_one_file_a_call(tmp_path, qtbot, monkeypatch):
    calibration = StereoCalibration.ideal((120, 50), 100.0, 30.0)
    project = create_project(tmp_path / "proj", "truth", calibration)
    store = ProjectStore(project)
    image = np.zeros((50, 120, 3), np.uint8)
    for k in range(N_PAIRS):
        pair_id = f"pair_{k:03d}"
        truth = two_line_truth(pair_id) if k % 2 == 0 else None
        project = store.add_pair(pair_id, image, image.copy(), truth=truth)
    document = ProjectDocument()
    document.open(project.folder)
    (project.folder / project.pair("pair_002").truth).unlink()  # deleted behind the app's back
    looked_at = []
    is_file = Path.is_file

    def counting(path: Path) -> bool:
        looked_at.append(path)
        return is_file(path)

    monkeypatch.setattr(Path, "is_file", counting)
    annotated = [p for p in document.pair_ids if document.has_truth(p)]
    assert annotated == ["pair_000", "pair_004"]
    assert len(looked_at) <= N_PAIRS  # was ~N_PAIRS ** 2 / 2: every truth file for each question
    document.close()
