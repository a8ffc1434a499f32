"""A project written by the synthetic writer scores the same from its truth strokes as from the
exact masks."""

import pytest

from annotations.project import open_project
from annotations.run_scoring import evaluate_run
from annotations.runs import run_project
from annotations.sample import write_synthetic_project
from pipeline.synthetic import SceneConfig


@pytest.mark.slow
def test_stroke_truth_scores_like_the_generators_exact_masks(tmp_path):
    folder = write_synthetic_project(tmp_path / "p", [3, 11], SceneConfig(image_size=(480, 360)))
    run_project(open_project(folder))
    project = open_project(folder)
    strokes = evaluate_run(project)
    exact = evaluate_run(project, truth_source="synthetic")
    assert [e.counts for e in strokes.evaluations] == [e.counts for e in exact.evaluations]
    assert sum(s.TP for s in strokes.summaries) > 0 and strokes.summaries[0].FP > 0
