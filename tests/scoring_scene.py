"""Hand-made scenes with known chapter-4 answers, and a stand-in detector returning them as a
PipelineResult would."""

from __future__ import annotations

from types import SimpleNamespace

import numpy as np

from annotations.truth import Stroke, Truth
from pipeline.errors import InputError
from pipeline.lines import BorderFit, LineCandidate, Rejection

SHAPE = (50, 120)  # (H, W)


def two_line_truth(pair_id: str = "p") -> Truth:
    """Line 1 along row 10, line 2 along row 30, 1 px wide, x 5..114."""
    t = Truth(pair_id, (SHAPE[1], SHAPE[0])).with_new_line().with_new_line()
    t = t.with_stroke(1, Stroke("polyline", ((5, 10), (114, 10)), 1.0))
    return t.with_stroke(2, Stroke("polyline", ((5, 30), (114, 30)), 1.0))


def candidate(cid: int, row: int, x0: int, x1: int, sources=()) -> LineCandidate:
    """A 3 px thick horizontal candidate: borders on rows row-1 and row+1 over x0..x1."""
    xs = np.arange(x0, x1 + 1)
    b1 = np.stack([xs, np.full_like(xs, row - 1)], 1)
    b2 = np.stack([xs, np.full_like(xs, row + 1)], 1)
    fit = BorderFit(0.0, (float(row), 0.0, 0.0), 0.0, (float(x0), float(x1)))
    pairs = np.concatenate([b1, b2], 1).astype(float)
    return LineCandidate(
        cid, b1, b2, fit, fit, pairs, (b1 + b2) / 2.0, np.full(len(xs), 2.0), tuple(sources)
    )


def fake_result(seed: int = 0):
    """2D: candidate 1 on line 1, 2..4 false; 3D removes 3 and 4 (depth agreement); merging and
    growing keep all.

    Line 2 has edges only in a cut-apart component, so attribution must say "cut apart".
    """
    c2d = (
        candidate(1, 10, 10, 60 + seed),
        candidate(2, 45, 10, 40),
        candidate(3, 45, 60, 90),
        candidate(4, 20, 10, 40),
    )
    kept = (c2d[0], c2d[1])
    edges = np.zeros(SHAPE, bool)
    edges[9, 10:61], edges[11, 10:61], edges[31, 40:90] = True, True, True
    labels_initial = np.zeros(SHAPE, np.int32)
    labels_initial[31, 40:90] = 7
    labels = np.zeros(SHAPE, np.int32)
    labels[9, 10:61] = 1
    rej2d = (
        Rejection(
            "2D detection",
            "component",
            5,
            "B1 fit mse",
            3.0,
            1.0,
            np.stack([np.arange(100, 110), np.full(10, 2)], 1),
        ),
    )
    rej3d = tuple(
        Rejection("3D filtering", "candidate", k, "depth agreement", 0.1, 0.75) for k in (3, 4)
    )
    stages = {"2D detection": c2d, "3D filtering": kept, "merging": kept, "growing": kept}
    return SimpleNamespace(
        features=SimpleNamespace(
            edge_map_initial=edges, labels_initial=labels_initial, labels=labels
        ),
        detection_2d=SimpleNamespace(candidates=c2d, lines=c2d, rejections=rej2d),
        filtering_3d=SimpleNamespace(kept=kept, lines=kept, rejections=rej3d),
        merging=SimpleNamespace(lines=kept, rejections=()),
        growing=SimpleNamespace(lines=kept, rejections=()),
        timings={"2D detection": 0.01},
        stage_lines=lambda: dict(stages),
    )


class FakeDetector:
    """Stands in for pipeline.run.run_pipeline; fails on the pairs named in ``fail``."""

    def __init__(self, fail=(), cancel_after=None, token=None):
        self.calls = []
        self.fail = set(fail)
        self.cancel_after = cancel_after
        self.token = token

    def __call__(
        self, left, right, calibration, params, rectified=True, progress=None, cancel=None
    ):
        self.calls.append(left[0, 0, 0])
        if self.cancel_after is not None and len(self.calls) > self.cancel_after:
            self.token.cancel()
            cancel.raise_if_cancelled()
        if int(left[0, 0, 0]) in self.fail:
            raise InputError("the left image is too dark")
        return fake_result(int(left[0, 0, 0]))
