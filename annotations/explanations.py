"""Every TP, FP and FN of a scored pair, in words: what the Review pane lists and the report can
print.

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
from collections.abc import Mapping
from dataclasses import dataclass
from typing import Literal

import numpy as np

from pipeline.verification import TEST

from .metrics import PairEvaluation, PairRun

ErrorKind = Literal["TP", "FP", "FN"]
"""What an :class:`ErrorItem` is: a true positive, a false positive or a false negative (4.1)."""

KIND_WORDS: dict[ErrorKind, str] = {
    "FP": "false positive (detection off the truth)",
    "FN": "false negative (missed true line)",
    "TP": "true positive",
}


@dataclass(frozen=True)
class ErrorItem:
    """One FP, FN or TP of one stage on one pair, with what explains it.

    ``ident``: the detection id (FP, TP) or the true line id (FN); ``size``: its
    pixels; ``score``: the detection's verification score when the run records one
    (``StageRecord.scores``); for a line verification removed (FN), the best
    score of its removed candidates; else None.
    """

    pair_id: str
    stage: str
    kind: ErrorKind
    ident: int
    text: str
    centre: tuple[float, float]
    span: float
    size: int = 0
    score: float | None = None

    @property
    def key(self) -> tuple[str, str, str, int]:
        return (self.pair_id, self.stage, self.kind, self.ident)


def verification_rejections(run: PairRun, stage: str, candidate_ids) -> list:
    """The verification Rejections of ``stage`` on these candidates (``measured`` = score,
    ``limit`` = threshold)."""
    ids = set(candidate_ids)
    return [
        r
        for s in run.stages
        if s.stage == stage
        for r in s.rejections
        if r.test == TEST and r.subject == "candidate" and r.subject_id in ids
    ]


def _removal_words(rejections) -> str:
    """``"removed by verification, score 0.12 < 0.40"`` (the lowest-scored when several)."""
    worst = min(rejections, key=lambda r: r.measured)
    return f"removed by verification, score {worst.measured:.2f} < {worst.limit:.2f}"


def fp_text(
    match,
    stage: str,
    traces: Mapping,
    run: PairRun | None = None,
    score: float | None = None,
    threshold: float | None = None,
) -> str:
    """Where a false positive came from, what it survived and what removed it
    (FalsePositiveTrace)."""
    on = f"{match.on_truth:.0%} of its {match.n_pixels} px on the truth band (a TP needs 90 %)"
    worded = set()  # the scores already given by "removed by verification, score ..."
    sources = [traces[s] for s in match.source_ids if s in traces]
    if not sources:
        made = ", ".join(map(str, match.source_ids))
        return (
            f"made by {html.escape(stage)} from candidates {made}, which were correct before "
            f"it; {on}" + _score_words(score, threshold)
        )
    parts = []
    for t in sources:  # stage and test names come from the run's record files: escaped
        survived = html.escape(", ".join(t.survived) or "no stage")
        verified = (
            verification_rejections(run, t.removed_at, (t.candidate_id,))
            if run and t.removed_at
            else []
        )
        if verified:
            worded.add(round(min(r.measured for r in verified), 2))
            parts.append(
                f"candidate {t.candidate_id}: introduced by 2D detection, "
                f"{html.escape(_removal_words(verified))} at {html.escape(t.removed_at)}"
            )
        elif t.removed_at:
            tests = f" ({html.escape(', '.join(t.removed_by))})" if t.removed_by else ""
            parts.append(
                f"candidate {t.candidate_id}: introduced by 2D detection, "
                f"removed by {html.escape(t.removed_at)}{tests}"
            )
        else:
            parts.append(
                f"candidate {t.candidate_id}: introduced by 2D detection, survived {survived}"
            )
    said = score is not None and round(score, 2) in worded
    return "; ".join(parts) + f"; {on}" + ("" if said else _score_words(score, threshold))


def _score_words(score: float | None, threshold: float | None) -> str:
    """``"; verification score 0.55 (threshold 0.40)"``, or "" without a score."""
    if score is None:
        return ""
    limit = f" (threshold {threshold:.2f})" if threshold is not None else ""
    return f"; verification score {score:.2f}{limit}"


def fn_text(fate, stage: str, verified=()) -> str:
    """Where a true line was lost and why (LineFate); ``verified``: the verification Rejections
    that lost it."""
    if fate is None:
        return f"not found by {html.escape(stage)}"
    found = f"detected in {html.escape(', '.join(fate.detected_in))}; " if fate.detected_in else ""
    where = f"lost at {html.escape(fate.lost_at)}" if fate.lost_at else "detected at the end"
    reason = _removal_words(verified) if verified else fate.reason
    return f"{found}{where}: {html.escape(reason)}"


def _lost_to_verification(evaluation: PairEvaluation, run: PairRun, fate) -> list:
    """The verification Rejections that removed the candidates a true line was detected by, if that
    lost it."""
    if fate is None or fate.lost_at is None or TEST not in fate.tests:
        return []
    stages = [s.stage for s in evaluation.scores]
    before = stages.index(fate.lost_at) - 1 if fate.lost_at in stages else -1
    if before < 0:
        return []
    sources = {
        s
        for m in evaluation.scores[before].matches
        if m.line_id == fate.line_id
        for s in m.source_ids
    }
    return verification_rejections(run, fate.lost_at, sources)


def tp_text(match) -> str:
    return f"lies {match.on_truth:.0%} on true line {match.line_id}"


def _flat_extent(pixels: np.ndarray, width: int) -> tuple[tuple[float, float], float]:
    """Centre and larger side of the bounding box of sorted flat pixel indices (rows are
    monotonic)."""
    if not len(pixels):
        return (0.0, 0.0), 0.0
    ys = pixels // width
    xs = pixels - ys * width
    x0, x1, y0, y1 = int(xs.min()), int(xs.max()), int(ys[0]), int(ys[-1])
    return ((x0 + x1) / 2, (y0 + y1) / 2), float(max(x1 - x0, y1 - y0))


def pair_items(
    evaluation: PairEvaluation, run: PairRun, truth_masks: Mapping[int, np.ndarray]
) -> list[ErrorItem]:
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
    lost = {
        line_id: _lost_to_verification(evaluation, run, fates.get(line_id)) for line_id in missed
    }
    for score in evaluation.scores:
        record = records.get(score.stage)
        detections = {d.id: d for d in record.detections} if record is not None else {}
        scores = record.scores if record is not None else {}
        threshold = record.threshold if record is not None else None
        for m in score.matches:
            d = detections.get(m.id)
            centre, span = _flat_extent(d.pixels, width) if d is not None else ((0.0, 0.0), 0.0)
            value = scores.get(m.id)
            kind: ErrorKind = "TP" if m.correct else "FP"
            text = (
                tp_text(m) if m.correct else fp_text(m, score.stage, traces, run, value, threshold)
            )
            items.append(
                ErrorItem(
                    evaluation.pair_id,
                    score.stage,
                    kind,
                    m.id,
                    text,
                    centre,
                    span,
                    m.n_pixels,
                    value,
                )
            )
        for line_id in score.missed_line_ids:
            centre, span, size = truth_extent.get(line_id, ((0.0, 0.0), 0.0, 0))
            verified = lost.get(line_id, [])
            best = max((r.measured for r in verified), default=None)
            items.append(
                ErrorItem(
                    evaluation.pair_id,
                    score.stage,
                    "FN",
                    line_id,
                    fn_text(fates.get(line_id), score.stage, verified),
                    centre,
                    span,
                    size,
                    best,
                )
            )
    return items
