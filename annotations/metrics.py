"""Chapter 4's figures for every stage of a run, and what happened to each line.

Per image and stage (:class:`StageCounts`): P, TP, FN, FP (TABLE 3) and,
after the first stage, N and TN (TABLE 5) where TN are 2D detections that a
later stage rightly removed: 2D false positives whose candidate id no longer
appears in any line of that stage (``LineCandidate.source_ids``), and
N = TN + FP (eq. 78). Over a set of images (:class:`StageSummary`):
TPR = TP / P (eq. 73-74), FPPI = sum FP / n (eq. 76), FPPEL = sum FP /
sum TP (eq. 77), FPR = FP / N (eq. 79), accuracy = (TP + TN) / (P + N)
(eq. 80), and TABLE 6's 2D / stage ratios of FPPI and FPPEL.

Attribution (:class:`LineFate`, :class:`FalsePositiveTrace`): for each true
line the stage that lost it and why (no edge pixels, components below
MinCCSize, cut apart, which 2D test, which 3D test...), read from the
feature extraction labels and the stages' Rejection records; for each 2D
false positive the stages it survived and the test that removed it; and
(:class:`MadeFalse`) the later-stage false positives a stage made out of
segments that were correct before it.
"""

from __future__ import annotations

import itertools
import math
from collections import Counter
from collections.abc import Mapping, Sequence
from dataclasses import dataclass, field

import numpy as np

from pipeline.errors import InputError
from pipeline.lines import Rejection

from .matching import (
    BSDS_MAX_DIST,
    DEFAULT_MIN_ON_TRUTH,
    Detection,
    PixelScore,
    StageScore,
    pixel_score,
    score_stage,
    truth_line_masks,
)
from .truth import DEFAULT_TOLERANCE_PX, Truth, tolerance_band

ATTRIBUTION_OVERLAP = 0.5
"""A component, rejected subject or candidate "lies on" a true line when this fraction of its pixels
is on its band."""


# ---------------------------------------------------------------------- what a run kept of one pair
@dataclass(frozen=True)
class StageRecord:
    """One stage's lines on one pair and what the stage removed (its Rejection records).

    ``scores``: each line's verification score by line id (when the run was
    verified; :func:`annotations.run_records.stage_scores`), ``threshold`` the score
    the deciding verification stage required.
    """

    stage: str
    detections: tuple[Detection, ...]
    rejections: tuple[Rejection, ...] = ()
    scores: Mapping[int, float] = field(default_factory=dict)
    threshold: float | None = None


@dataclass(frozen=True)
class EdgeEvidence:
    """Feature extraction's maps needed to say why a line never became a candidate (3.2.2)."""

    edge_map_initial: np.ndarray  # bool, Canny
    labels_initial: np.ndarray  # int32 components before the direction cut, small ones removed
    labels: np.ndarray  # int32 components after the cut


@dataclass(frozen=True)
class PairRun:
    """What scoring needs of a run on one pair: the lines of each stage in order, 2D detection
    first."""

    pair_id: str
    shape: tuple[int, int]  # (height, width)
    stages: tuple[StageRecord, ...]
    evidence: EdgeEvidence | None = None

    def stage(self, name: str) -> StageRecord:
        for record in self.stages:
            if record.stage == name:
                return record
        raise InputError(f"pair {self.pair_id}: the run has no stage {name!r}")


# ---------------------------------------------------------------------- per image
@dataclass(frozen=True)
class StageCounts:
    """One row of TABLE 3 (first stage) or TABLE 5 (later stages) for one image."""

    pair_id: str
    stage: str
    P: int
    TP: int
    FN: int
    FP: int
    N: int | None = None  # TN + FP, later stages only
    TN: int | None = None
    removed_correct: int | None = (
        None  # correct 2D detections this stage (or an earlier one) removed
    )


@dataclass(frozen=True)
class LineFate:
    """What became of one true line: detected to the end, or the stage that lost it and why."""

    line_id: int
    detected_in: tuple[str, ...]
    lost_at: str | None  # None: detected by the last stage
    reason: str
    tests: tuple[str, ...] = ()


@dataclass(frozen=True)
class FalsePositiveTrace:
    """A 2D false positive: the stages it survived and what removed it."""

    candidate_id: int
    on_truth: float
    survived: tuple[str, ...]
    removed_at: str | None
    removed_by: tuple[str, ...] = ()


@dataclass(frozen=True)
class MadeFalse:
    """A false positive of a later stage built from segments that were correct before it
    (merged with false segments, or grown off the truth)."""

    stage: str
    line_id: int
    source_ids: tuple[int, ...]
    on_truth: float


@dataclass(frozen=True)
class PairEvaluation:
    pair_id: str
    scores: tuple[StageScore, ...]
    counts: tuple[StageCounts, ...]
    pixels: tuple[PixelScore, ...]
    line_fates: tuple[LineFate, ...]
    false_positives: tuple[FalsePositiveTrace, ...]
    made_false: tuple[MadeFalse, ...] = ()

    @property
    def stages(self) -> tuple[str, ...]:
        return tuple(c.stage for c in self.counts)

    def count(self, stage: str) -> StageCounts:
        for c in self.counts:
            if c.stage == stage:
                return c
        raise InputError(f"pair {self.pair_id} has no stage {stage!r}")


def evaluate_pair(
    run: PairRun,
    truth: Truth | np.ndarray | Mapping[int, np.ndarray],
    tolerance_px: int = DEFAULT_TOLERANCE_PX,
    min_on_truth: float = DEFAULT_MIN_ON_TRUTH,
    max_dist: float = BSDS_MAX_DIST,
    pixel_method: str = "bipartite",
) -> PairEvaluation:
    """Score every stage of ``run`` against ``truth`` and attribute losses and false positives."""
    if not run.stages:
        raise InputError(f"pair {run.pair_id}: the run has no stages to score")
    masks = truth_line_masks(truth)
    shape = (int(run.shape[0]), int(run.shape[1]))
    for m in masks.values():
        if m.shape != shape:
            raise InputError(
                f"pair {run.pair_id}: the truth is {m.shape[1]}x{m.shape[0]} px, "
                f"the run's images {shape[1]}x{shape[0]} px"
            )
    truth_arg = masks if masks else np.zeros(shape, np.uint16)
    scores = tuple(
        score_stage(r.detections, truth_arg, tolerance_px, min_on_truth, r.stage)
        for r in run.stages
    )
    first = scores[0]
    first_fp = set(first.false_positive_ids)
    first_correct = set(first.correct_ids())
    counts = [StageCounts(run.pair_id, first.stage, first.P, first.TP, first.FN, first.FP)]
    for record, score in zip(run.stages[1:], scores[1:], strict=True):
        present = _present_sources(record)
        tn = len(first_fp - present)
        counts.append(
            StageCounts(
                run.pair_id,
                score.stage,
                score.P,
                score.TP,
                score.FN,
                score.FP,
                N=tn + score.FP,
                TN=tn,
                removed_correct=len(first_correct - present),
            )
        )
    truth_map = np.zeros(shape, bool)
    for m in masks.values():
        truth_map |= m
    pixels = tuple(
        pixel_score(_union(r.detections, shape), truth_map, max_dist, pixel_method)
        for r in run.stages
    )
    fates = tuple(
        _line_fate(k, masks[k], run, scores, tolerance_px, min_on_truth)
        for k in sorted(masks)
        if masks[k].any()
    )
    traces = tuple(_false_positive_trace(m, run) for m in first.matches if not m.correct)
    made_false = []
    for before, after in itertools.pairwise(scores):
        correct_sources = {s for m in before.matches if m.correct for s in m.source_ids}
        made_false += [
            MadeFalse(after.stage, m.id, m.source_ids, m.on_truth)
            for m in after.matches
            if not m.correct and correct_sources & set(m.source_ids)
        ]
    return PairEvaluation(
        run.pair_id, scores, tuple(counts), pixels, fates, traces, tuple(made_false)
    )


def _present_sources(record: StageRecord) -> set[int]:
    return {s for d in record.detections for s in d.source_ids}


def _union(detections: Sequence[Detection], shape: tuple[int, int]) -> np.ndarray:
    out = np.zeros(shape[0] * shape[1], bool)
    for d in detections:
        out[d.pixels] = True
    return out.reshape(shape)


def _removing_tests(run: PairRun, index: int, source_ids: set[int]) -> tuple[str, ...]:
    """Tests of stage ``index`` that removed the lines (of stage index-1) made from
    ``source_ids``."""
    previous = run.stages[index - 1]
    ids = {d.id for d in previous.detections if source_ids & set(d.source_ids)}
    return tuple(
        dict.fromkeys(
            r.test
            for r in run.stages[index].rejections
            if r.subject == "candidate" and r.subject_id in ids
        )
    )


def _line_fate(
    line_id: int,
    mask: np.ndarray,
    run: PairRun,
    scores: Sequence[StageScore],
    tolerance_px: int,
    min_on_truth: float,
) -> LineFate:
    detected_in = tuple(s.stage for s in scores if line_id in s.detected_line_ids)
    last = max((i for i, s in enumerate(scores) if line_id in s.detected_line_ids), default=-1)
    if last == len(scores) - 1:
        return LineFate(line_id, detected_in, None, "detected")
    if last >= 0:
        stage = scores[last + 1].stage
        sources = {s for m in scores[last].matches if m.line_id == line_id for s in m.source_ids}
        tests = _removing_tests(run, last + 1, sources)
        if tests:
            return LineFate(
                line_id, detected_in, stage, f"removed by {stage}: {', '.join(tests)}", tests
            )
        after = [m for m in scores[last + 1].matches if sources & set(m.source_ids)]
        if after:
            best = max(m.on_truth for m in after)
            return LineFate(
                line_id,
                detected_in,
                stage,
                f"{stage} changed its segments: at best {best:.0%} of their "
                f"pixels lie on the truth (needs {min_on_truth:.0%})",
            )
        return LineFate(line_id, detected_in, stage, f"removed by {stage} (no rejection record)")
    # never a correct 2D detection: look for the earliest evidence of it
    band = tolerance_band(mask, tolerance_px).ravel()
    first_stage = run.stages[0]
    near = [
        (float(band[d.pixels].mean()), m.on_truth)
        for d, m in zip(first_stage.detections, scores[0].matches, strict=True)
        if d.pixels.size and band[d.pixels].mean() >= ATTRIBUTION_OVERLAP
    ]
    rejected: Counter = Counter()
    width = run.shape[1]
    for r in first_stage.rejections:
        if len(r.pixels):
            flat = r.pixels[:, 1].astype(np.int64) * width + r.pixels[:, 0]
            flat = flat[(flat >= 0) & (flat < band.size)]
            on = band[flat]
            if flat.size and on.mean() >= ATTRIBUTION_OVERLAP:
                rejected[r.test] += int(on.sum())
    tests = tuple(t for t, _ in rejected.most_common())
    if near:
        best = max(o for _, o in near)
        return LineFate(
            line_id,
            (),
            first_stage.stage,
            f"{first_stage.stage}: {len(near)} candidate(s) lie on it but at best {best:.0%} of "
            f"their pixels are on the truth (needs {min_on_truth:.0%})",
            tests,
        )
    if tests:
        detail = ", ".join(f"{t} ({n} px)" for t, n in rejected.most_common())
        return LineFate(
            line_id,
            (),
            first_stage.stage,
            f"rejected by {first_stage.stage} test(s): {detail}",
            tests,
        )
    evidence = run.evidence
    if evidence is None:
        return LineFate(
            line_id,
            (),
            first_stage.stage,
            f"not found by {first_stage.stage} (no feature maps saved)",
        )
    band2 = band.reshape(run.shape)
    if _components_on(evidence.labels, band2):
        return LineFate(
            line_id,
            (),
            first_stage.stage,
            f"{first_stage.stage}: its edge components gave no candidate (no rejection record)",
        )
    if _components_on(evidence.labels_initial, band2):
        return LineFate(
            line_id,
            (),
            "feature extraction",
            "feature extraction: cut apart (the pieces "
            "after the direction cut are below MinCCSize)",
        )
    edge_px = int(np.count_nonzero(evidence.edge_map_initial & band2))
    if edge_px:
        return LineFate(
            line_id,
            (),
            "feature extraction",
            f"feature extraction: never an edge component ({edge_px} edge px on it, in components "
            "below MinCCSize)",
        )
    return LineFate(line_id, (), "feature extraction", "feature extraction: no edge pixels on it")


def _components_on(labels: np.ndarray, band: np.ndarray) -> bool:
    """Whether some component of ``labels`` has at least ATTRIBUTION_OVERLAP of its pixels on
    ``band``."""
    labels = np.asarray(labels).ravel().astype(np.int64)
    if labels.size == 0 or labels.max() <= 0:
        return False
    total = np.bincount(labels, minlength=labels.max() + 1)
    on = np.bincount(labels[band.ravel()], minlength=labels.max() + 1)
    total[0] = 0
    return bool(np.any((total > 0) & (on >= ATTRIBUTION_OVERLAP * total)))


def _false_positive_trace(match, run: PairRun) -> FalsePositiveTrace:
    candidate = match.id
    survived = []
    removed_at: str | None = None
    removed_by: tuple[str, ...] = ()
    for i, record in enumerate(run.stages):
        if candidate in _present_sources(record):
            survived.append(record.stage)
            continue
        removed_at = record.stage
        removed_by = _removing_tests(run, i, {candidate})
        break
    return FalsePositiveTrace(candidate, match.on_truth, tuple(survived), removed_at, removed_by)


# ---------------------------------------------------------------------- over images
@dataclass(frozen=True)
class StageSummary:
    """A stage over all images: the sums and the rates of eq. 73-80."""

    stage: str
    images: int
    P: int
    TP: int
    FN: int
    FP: int
    N: int | None
    TN: int | None
    pixel: PixelScore | None = None

    @property
    def TPR(self) -> float:
        return _ratio(self.TP, self.P)

    @property
    def FPPI(self) -> float:
        return _ratio(self.FP, self.images)

    @property
    def FPPEL(self) -> float:
        return _ratio(self.FP, self.TP)

    @property
    def FPR(self) -> float:
        return _ratio(self.FP, self.N) if self.N is not None else math.nan

    @property
    def accuracy(self) -> float:
        return (
            _ratio(self.TP + self.TN, self.P + self.N)
            if self.N is not None and self.TN is not None
            else math.nan
        )

    @property
    def pixel_f(self) -> float:
        return self.pixel.f_measure if self.pixel else math.nan


def _ratio(a: float, b: float | None) -> float:
    return a / b if b else math.nan


def summarise(evaluations: Sequence[PairEvaluation]) -> tuple[StageSummary, ...]:
    """Sum the per-image counts of each stage (stages in the order of the first evaluation)."""
    if not evaluations:
        return ()
    out = []
    for stage in evaluations[0].stages:
        px = [e.pixels[e.stages.index(stage)] for e in evaluations]
        pixel = PixelScore(
            sum(p.detected for p in px),
            sum(p.matched_detected for p in px),
            sum(p.truth for p in px),
            sum(p.matched_truth for p in px),
            float(np.mean([p.max_dist_px for p in px])),
            px[0].method,
        )
        out.append(summarise_counts([e.count(stage) for e in evaluations], pixel))
    return tuple(out)


def summarise_counts(rows: Sequence[StageCounts], pixel: PixelScore | None = None) -> StageSummary:
    """One stage's per-image rows (TABLE 3 or TABLE 5) summed; N and TN only when every row has
    them."""
    if not rows:
        raise InputError("no images to summarise")
    stages = {r.stage for r in rows}
    if len(stages) != 1:
        raise InputError(f"rows of several stages cannot be summed together: {sorted(stages)}")
    ns = [r.N for r in rows if r.N is not None]
    tns = [r.TN for r in rows if r.TN is not None]
    later = len(ns) == len(tns) == len(rows)
    return StageSummary(
        rows[0].stage,
        len(rows),
        sum(r.P for r in rows),
        sum(r.TP for r in rows),
        sum(r.FN for r in rows),
        sum(r.FP for r in rows),
        sum(ns) if later else None,
        sum(tns) if later else None,
        pixel,
    )


@dataclass(frozen=True)
class Comparison:
    """TABLE 6: FPPI and FPPEL of the first stage and of a later one, and their ratio (2D /
    stage)."""

    stage: str
    fppi_first: float
    fppi: float
    fppel_first: float
    fppel: float

    @property
    def fppi_ratio(self) -> float:
        return _ratio(self.fppi_first, self.fppi)

    @property
    def fppel_ratio(self) -> float:
        return _ratio(self.fppel_first, self.fppel)


def compare_stages(summaries: Sequence[StageSummary]) -> tuple[Comparison, ...]:
    """TABLE 6 for every stage after the first."""
    if not summaries:
        return ()
    first = summaries[0]
    return tuple(
        Comparison(s.stage, first.FPPI, s.FPPI, first.FPPEL, s.FPPEL) for s in summaries[1:]
    )
