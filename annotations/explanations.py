"""Every TP, FP and FN of a scored pair, in words: what the Review pane lists and the report can print.

An :class:`ErrorItem` is one stage's verdict on one detection (TP, FP) or
one true line (FN, 4.1) with where it lies (centre, span, size in pixels)
and why, from the attribution of :mod:`annotations.metrics`: the 2D
candidate a false positive came from, the stages it survived and the test
that removed it (:class:`FalsePositiveTrace`), and the stage that lost a
true line and why (:class:`LineFate`). The texts use ``<b>``-free plain
words with HTML escaping, so a web page and a Qt label show the same.
"""

from __future__ import annotations

import html
from dataclasses import dataclass
from collections.abc import Mapping

import numpy as np

from .metrics import PairEvaluation, PairRun

KIND_WORDS = {"FP": "false positive (detection off the truth)", "FN": "false negative (missed true line)",
              "TP": "true positive"}


@dataclass(frozen=True)
class ErrorItem:
    """One FP, FN or TP of one stage on one pair, with what explains it.

    ``ident``: the detection id (FP, TP) or the true line id (FN); ``size``: its
    pixels; ``score``: the detection's verification score when the run records one
    (``Detection.score`` or ``StageRecord.scores[id]``), else None.
    """

    pair_id: str
    stage: str
    kind: str
    ident: int
    text: str
    centre: tuple[float, float]
    span: float
    size: int = 0
    score: float | None = None

    @property
    def key(self) -> tuple[str, str, str, int]:
        return (self.pair_id, self.stage, self.kind, self.ident)


def fp_text(match, stage: str, traces: Mapping) -> str:
    """Where a false positive came from, what it survived and what removed it (FalsePositiveTrace)."""
    on = f"{match.on_truth:.0%} of its {match.n_pixels} px on the truth band (a TP needs 90 %)"
    sources = [traces[s] for s in match.source_ids if s in traces]
    if not sources:
        made = ", ".join(map(str, match.source_ids))
        return f"made by {stage} from candidates {made}, which were correct before it; {on}"
    parts = []
    for t in sources:
        survived = ", ".join(t.survived) or "no stage"
        if t.removed_at:
            tests = f" ({', '.join(t.removed_by)})" if t.removed_by else ""
            parts.append(f"candidate {t.candidate_id}: introduced by 2D detection, "
                         f"removed by {t.removed_at}{tests}")
        else:
            parts.append(f"candidate {t.candidate_id}: introduced by 2D detection, survived {survived}")
    return "; ".join(parts) + f"; {on}"


def fn_text(fate, stage: str) -> str:
    """Where a true line was lost and why (LineFate)."""
    if fate is None:
        return f"not found by {stage}"
    found = f"detected in {', '.join(fate.detected_in)}; " if fate.detected_in else ""
    where = f"lost at {fate.lost_at}" if fate.lost_at else "detected at the end"
    return f"{found}{where}: {html.escape(fate.reason)}"


def tp_text(match) -> str:
    return f"lies {match.on_truth:.0%} on true line {match.line_id}"


def _flat_extent(pixels: np.ndarray, width: int) -> tuple[tuple[float, float], float]:
    """Centre and larger side of the bounding box of sorted flat pixel indices (rows are monotonic)."""
    if not len(pixels):
        return (0.0, 0.0), 0.0
    ys = pixels // width
    xs = pixels - ys * width
    x0, x1, y0, y1 = int(xs.min()), int(xs.max()), int(ys[0]), int(ys[-1])
    return ((x0 + x1) / 2, (y0 + y1) / 2), float(max(x1 - x0, y1 - y0))


def pair_items(evaluation: PairEvaluation, run: PairRun,
               truth_masks: Mapping[int, np.ndarray]) -> list[ErrorItem]:
    """Every TP, FP and FN of every stage of one scored pair, with its explanation."""
    items: list[ErrorItem] = []
    width = run.shape[1]
    fates = {f.line_id: f for f in evaluation.line_fates}
    traces = {t.candidate_id: t for t in evaluation.false_positives}
    missed = {k for score in evaluation.scores for k in score.missed_line_ids}
    truth_extent = {}
    for line_id in missed & set(truth_masks):
        flat = np.flatnonzero(truth_masks[line_id])
        truth_extent[line_id] = (*_flat_extent(flat, width), len(flat))
    records = {r.stage: r for r in run.stages}
    for score in evaluation.scores:
        record = records.get(score.stage)
        detections = {d.id: d for d in record.detections} if record is not None else {}
        scores = getattr(record, "scores", None) or {}  # verification scores by line id, when recorded
        for m in score.matches:
            d = detections.get(m.id)
            centre, span = _flat_extent(d.pixels, width) if d is not None else ((0.0, 0.0), 0.0)
            value = getattr(d, "score", None) if d is not None else None
            value = scores.get(m.id) if value is None else value
            kind, text = ("TP", tp_text(m)) if m.correct else ("FP", fp_text(m, score.stage, traces))
            items.append(ErrorItem(evaluation.pair_id, score.stage, kind, m.id, text, centre, span,
                                   m.n_pixels, None if value is None else float(value)))
        for line_id in score.missed_line_ids:
            centre, span, size = truth_extent.get(line_id, ((0.0, 0.0), 0.0, 0))
            items.append(ErrorItem(evaluation.pair_id, score.stage, "FN", line_id,
                                   fn_text(fates.get(line_id), score.stage), centre, span, size))
    return items
