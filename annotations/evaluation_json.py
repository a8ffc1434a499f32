"""The evaluation summary file (``summary.json``, format "catenary.evaluation"): chapter 4's counts
and rates of every stage and pair, TABLE 6, each true line's fate and each false positive's trace,
and the depth errors when the pairs have stereo truth."""

from __future__ import annotations

import math
from collections.abc import Sequence

import numpy as np

from .depth_scoring import LineDepthError, depth_stats, report_extras
from .matching import PixelScore
from .metrics import StageSummary
from .run_scoring import Evaluation

EVALUATION_FORMAT = "catenary.evaluation"
EVALUATION_VERSION = 1
DepthScores = tuple[Sequence[LineDepthError], Sequence[tuple[str, str]]]
"""What :func:`annotations.depth_scoring.depth_errors` returns: errors, (pair, why) not scored."""


def _num(value: float | None) -> float | None:
    return (
        None if value is None or (isinstance(value, float) and not math.isfinite(value)) else value
    )


def _pixel_json(p: PixelScore | None) -> dict | None:
    if p is None:
        return None
    return {
        "precision": _num(p.precision),
        "recall": _num(p.recall),
        "f_measure": _num(p.f_measure),
        "detected_px": p.detected,
        "matched_detected_px": p.matched_detected,
        "truth_px": p.truth,
        "matched_truth_px": p.matched_truth,
        "max_dist_px": p.max_dist_px,
        "method": p.method,
    }


def _summary_json(s: StageSummary) -> dict:
    return {
        "stage": s.stage,
        "images": s.images,
        "P": s.P,
        "TP": s.TP,
        "FN": s.FN,
        "FP": s.FP,
        "N": s.N,
        "TN": s.TN,
        "TPR": _num(s.TPR),
        "FPPI": _num(s.FPPI),
        "FPPEL": _num(s.FPPEL),
        "FPR": _num(s.FPR),
        "accuracy": _num(s.accuracy),
        "pixel": _pixel_json(s.pixel),
    }


def _depth_json(depth: DepthScores) -> dict:
    """summary.json's ``depth``: the numbers of depth_lines.csv and depth_pairs.csv, unrounded."""
    errors, skipped = depth
    by_pair: dict[str, list] = {}
    for err in errors:
        by_pair.setdefault(err.pair_id, []).append(err)
    pairs = [
        {
            "pair": pair_id,
            "lines": len(mine),
            **depth_stats(
                np.concatenate([m.error_m for m in mine]),
                np.concatenate([m.true_depth_m for m in mine]),
            ),
        }
        for pair_id, mine in by_pair.items()
    ]
    lines = [
        {"pair": err.pair_id, "detection": err.detection_id, "line": err.line_id, **err.stats()}
        for err in errors
    ]
    return {
        "files": [name for name, _ in report_extras(errors)],
        "pairs": pairs,
        "lines": lines,
        "skipped": [{"pair": p, "why": w} for p, w in skipped],
    }


def evaluation_json(evaluation: Evaluation, depth: DepthScores | None = None) -> dict:
    """The summary document (``summary.json``); ``depth`` adds the depth errors (stereo truth)."""
    pairs = []
    for e in evaluation.evaluations:
        pairs.append(
            {
                "pair": e.pair_id,
                "stages": [
                    {
                        "stage": c.stage,
                        "P": c.P,
                        "TP": c.TP,
                        "FN": c.FN,
                        "FP": c.FP,
                        "N": c.N,
                        "TN": c.TN,
                        "removed_correct": c.removed_correct,
                        "pixel": _pixel_json(p),
                        "detections": [
                            {
                                "id": m.id,
                                "source_ids": list(m.source_ids),
                                "pixels": m.n_pixels,
                                "on_truth": m.on_truth,
                                "line": m.line_id,
                            }
                            for m in s.matches
                        ],
                    }
                    for c, p, s in zip(e.counts, e.pixels, e.scores, strict=True)
                ],
                "lines": [
                    {
                        "id": f.line_id,
                        "detected_in": list(f.detected_in),
                        "lost_at": f.lost_at,
                        "reason": f.reason,
                        "tests": list(f.tests),
                    }
                    for f in e.line_fates
                ],
                "false_positives": [
                    {
                        "candidate": t.candidate_id,
                        "on_truth": t.on_truth,
                        "survived": list(t.survived),
                        "removed_at": t.removed_at,
                        "removed_by": list(t.removed_by),
                    }
                    for t in e.false_positives
                ],
                "made_false": [
                    {
                        "stage": m.stage,
                        "line": m.line_id,
                        "source_ids": list(m.source_ids),
                        "on_truth": m.on_truth,
                    }
                    for m in e.made_false
                ],
            }
        )
    doc = {
        "format": EVALUATION_FORMAT,
        "version": EVALUATION_VERSION,
        "title": evaluation.title,
        "settings": evaluation.settings,
        "stages": [_summary_json(s) for s in evaluation.summaries],
        "table6": [
            {
                "stage": c.stage,
                "FPPI_2D": _num(c.fppi_first),
                "FPPI": _num(c.fppi),
                "FPPI_ratio": _num(c.fppi_ratio),
                "FPPEL_2D": _num(c.fppel_first),
                "FPPEL": _num(c.fppel),
                "FPPEL_ratio": _num(c.fppel_ratio),
            }
            for c in evaluation.comparisons
        ],
        "pairs": pairs,
        "skipped": [{"pair": p, "why": w} for p, w in evaluation.skipped],
    }
    if depth is not None:
        doc["depth"] = _depth_json(depth)
    return doc
