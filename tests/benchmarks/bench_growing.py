"""Merging (3.2.6) and growing (3.2.7) on generated pairs with exact truth: lines they turn from
correct to false, true lines they lose, and how much of each true line they complete.

Each pair (``pipeline.synthetic.generate_pair``, 960x540, fixed seeds, plain and urban) runs through
``pipeline.run.run_pipeline``; the lines after 3D verification, after merging and after growing
(the growth guard included) are scored by the chapter-4 rule (5 px band, 90 % on it). Reported per
set: TP after each stage; lines a stage turned false (a merged line false although one of its
parts was correct; a grown line false although the line it grew from was correct); true lines a
stage lost; pixel recall (share of each true line's pixels within 5 px of its correct
detections, summed over lines); and, for each correct final line, the growth stops that came
early (the true line continues 10 px beyond the extreme) by the test that stopped them, and the
failed merges of two pieces of one true line by test.
``CATENARY_BENCH_GROWING_PAIRS`` sets how many of :data:`SEEDS` (and :data:`URBAN_SEEDS`) run.
"""

from __future__ import annotations

import collections
import os
import sys
from pathlib import Path

import cv2
import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parent))

SECTION = "growing and merging: lines turned false, true lines completed"
SEEDS = tuple(range(2000, 2008))
"""Generated 960x540 validation pairs (fixed so runs compare)."""
URBAN_SEEDS = tuple(range(4000, 4008))
"""The same with ``clutter="urban"`` (trees through the lines, close and twisted conductors)."""
BEYOND_PX = 10.0
"""A growth stop came early when the true line continues this far beyond the extreme."""


def seeds(listed: tuple[int, ...] = SEEDS) -> tuple[int, ...]:
    n = int(os.environ.get("CATENARY_BENCH_GROWING_PAIRS", len(listed)))
    return listed[: max(1, n)]


def band(mask: np.ndarray, px: int = 5) -> np.ndarray:
    disc = cv2.getStructuringElement(cv2.MORPH_ELLIPSE, (2 * px + 1, 2 * px + 1))
    return cv2.dilate(mask.astype(np.uint8), disc).astype(bool)


def completion(lines, ids, truth: np.ndarray) -> float:
    """Share of the true line's pixels within 5 px of the lines ``ids``."""
    covered = np.zeros(truth.shape, bool)
    for line in lines:
        if line.id in ids:
            covered |= line.mask(truth.shape)
    return float(band(covered)[truth].mean())


def stopped_early(line, end: int, truth_band: np.ndarray) -> bool:
    """Whether the true line goes on :data:`BEYOND_PX` beyond the line's extreme ``end``."""
    centre = np.asarray(line.centre, dtype=np.float64)
    if len(centre) < 4:
        return False
    centre = centre[np.argsort(line.fit1.to_rotated(centre)[:, 0])]
    k = min(10, len(centre) - 1)
    tip, inner = (centre[0], centre[k]) if end == 0 else (centre[-1], centre[-1 - k])
    out = (tip - inner) / max(float(np.linalg.norm(tip - inner)), 1e-9)
    x, y = np.rint(tip + BEYOND_PX * out).astype(int)
    h, w = truth_band.shape
    return 0 <= x < w and 0 <= y < h and bool(truth_band[y, x])


def pair_counts(result, mask: np.ndarray, counts: collections.Counter) -> None:
    """Add one pair's figures to ``counts``."""
    from annotations.matching import score_stage

    stages = (result.verification_3d.kept, result.merging.lines, result.growing.lines)
    before, merged, grown = (score_stage(lines, mask) for lines in stages)
    correct_before = {m.id for m in before.matches if m.correct}
    merged_by_id = {m.id: m for m in merged.matches}
    grown_by_id = {m.id: m for m in grown.matches}
    new = result.merging.lines[len(result.merging.lines) - len(result.merging.merges) :]
    for parts, line in zip(result.merging.merges, new, strict=True):
        counts["merging turned false"] += bool(
            not merged_by_id[line.id].correct and correct_before & set(parts)
        )
    for record in result.growing.records:
        if record.new_id != record.line_id and record.new_id in grown_by_id:
            counts["growing turned false"] += bool(
                merged_by_id[record.line_id].correct and not grown_by_id[record.new_id].correct
            )
    for name, a, b in (("merging", before, merged), ("growing", merged, grown)):
        counts[f"true lines lost by {name}"] += len(
            set(a.detected_line_ids) - set(b.detected_line_ids)
        )
    counts["P"] += grown.P
    for key, score in (("3D", before), ("merging", merged), ("growing", grown)):
        counts[f"TP {key}"] += score.TP
    counts["FP growing"] += grown.FP
    final = {line.id: line for line in result.growing.lines}
    for k in grown.true_line_ids:
        truth = mask == k
        counts["truth px"] += int(truth.sum())
        for key, lines, score in (
            ("3D", stages[0], before),
            ("merging", stages[1], merged),
            ("growing", stages[2], grown),
        ):
            counts[f"px {key}"] += completion(lines, set(score.correct_ids(k)), truth) * truth.sum()
        truth_band = band(truth, 3)
        for r in result.growing.rejections:
            if r.subject == "line end" and r.subject_id in grown.correct_ids(k):
                end = 0 if r.detail.startswith("start") else 1
                if stopped_early(final[r.subject_id], end, truth_band):
                    counts[f"early stop: {r.test}"] += 1
        pieces = set(merged.correct_ids(k))
        for r in result.merging.rejections:
            other = int(r.detail.split()[2].rstrip(";"))
            if r.subject_id in pieces and other in pieces:
                counts[f"failed merge: {r.test}"] += 1


def run() -> list[dict]:
    return [scene_row("plain", seeds(SEEDS)), scene_row("urban", seeds(URBAN_SEEDS))]


def scene_row(clutter: str, listed: tuple[int, ...]) -> dict:
    """One row: the figures of :func:`pair_counts` over the ``listed`` pairs of one clutter."""
    from pipeline.parameters import Parameters
    from pipeline.run import run_pipeline
    from pipeline.synthetic import SceneConfig, generate_pair

    counts: collections.Counter = collections.Counter()
    params = Parameters()
    for seed in listed:
        pair = generate_pair(seed, SceneConfig(image_size=(960, 540), clutter=clutter))
        result = run_pipeline(
            pair.left_rgb, pair.right_rgb, pair.calibration, params, rectified=True
        )
        pair_counts(result, pair.instance_mask_left, counts)
    px = max(counts["truth px"], 1)
    row = {
        "section": SECTION,
        "clutter": clutter,
        "pairs": len(listed),
        "size": "960x540",
        "P": counts["P"],
        "TP after 3D / merging / growing": (
            f"{counts['TP 3D']} / {counts['TP merging']} / {counts['TP growing']}"
        ),
        "FP per image after growing": round(counts["FP growing"] / len(listed), 2),
        "merging turned false": counts["merging turned false"],
        "growing turned false": counts["growing turned false"],
        "true lines lost by merging": counts["true lines lost by merging"],
        "true lines lost by growing": counts["true lines lost by growing"],
        "pixel recall after 3D / merging / growing": " / ".join(
            f"{counts[f'px {key}'] / px:.3f}" for key in ("3D", "merging", "growing")
        ),
    }
    causes = sorted(
        ((k, v) for k, v in counts.items() if k.startswith(("early stop", "failed merge"))),
        key=lambda kv: -kv[1],
    )
    row.update(dict(causes))
    return row


if __name__ == "__main__":
    for r in run():
        print(r)
