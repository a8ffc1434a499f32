"""Detection on the 50 real PLDM photographs (PLD-UAV test split, 540x360): 2D stages, held out.

Each image runs through ``pipeline.run.run_mono`` (pre-processing without
rectification, feature extraction, 2D detection, 2D verification; TABLE 7 defaults) and is
scored with the project's chapter-4 scoring (``annotations.run_scoring.score``):
true lines are the wires of the ``.mat`` ground truth
(``annotations.run_mono.load_mono_truth``: outlines with their insides), each
with a 5 px tolerance band; a detection is correct when 90 % of its pixels
lie on the bands. Reported: per-line TPR, FPPI, and the BSDS pixel F-measure
(boundary maps thinned, matched one to one within 0.0075 of the diagonal).

Rows:

- 2D detection: every candidate;
- 2D verification, 5-fold cross-validation by image
  (``annotations.run_mono.cross_validated_kept``): a model trained on 40
  images' candidates (``annotations.training.train``) decides on the other 10
  at its single-image threshold (the last stage's budget of false candidates
  per image), and the kept lines that duplicate longer ones are dropped
  as ``run_mono`` drops them (``pipeline.duplicates``); one row per fold
  shuffle (seeds 0-4: with 50 images one shuffle moves FP by a factor of 2)
  and their mean;
- 2D verification with the shipped model: trained on these 50 images among
  others, so not a held-out figure;
- OpenCV's LSD (segments of at least 40 px drawn 3 px wide), and the
  PLD-UAV authors' CNN (``cnn-nms/*.png``, their PLDM-nms edge maps)
  thresholded at its best dataset-wide pixel F (ODS, chosen on these images:
  favours the CNN), lines = 8-connected pieces of at least 40 px; both by
  the same scoring.

Then, per image, what the held-out verifier (seed 0) kept wrongly and lost:
false positives split into pieces of a true line (>= 30 % of their pixels on
its band, under the 90 % rule) and clutter, and how many are ridge candidates
(thin-wire ridges, ``ridge_sigma``), missed lines split into never found by 2D
detection and dropped by verification.
"""

from __future__ import annotations

import statistics
import sys
import time
from pathlib import Path

import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parent))
from common import shared, skipped  # noqa: E402

SECTION = "PLDM: 50 real photographs, 2D stages"
ERRORS = "PLDM: held-out errors per image (verification, seed 0)"
SEEDS = (0, 1, 2, 3, 4)
MIN_LENGTH = 40.0
CNN_LEVELS = tuple(range(8, 256, 16))
PIECE = 0.3


def _row(label, s, **extra):
    return {
        "section": SECTION,
        "detections": label,
        "images": s.images,
        "P": s.P,
        "TP": s.TP,
        "FP": s.FP,
        "TPR": s.TPR,
        "FPPI": s.FPPI,
        "pixel P": s.pixel.precision,
        "pixel R": s.pixel.recall,
        "pixel F": s.pixel_f,
        **extra,
    }


def _pieces(mask):
    import cv2

    from annotations.matching import detections_from_masks

    n, labels = cv2.connectedComponents(mask.astype(np.uint8), connectivity=8)
    sizes = np.bincount(labels.ravel(), minlength=n)
    return detections_from_masks([(k, labels == k) for k in range(1, n) if sizes[k] >= MIN_LENGTH])


def _cnn_threshold(maps, truths):
    """The level of the CNN maps with the best pixel F over all images (BSDS ODS)."""
    from annotations.matching import f_measure, pixel_score

    best = (-1.0, CNN_LEVELS[0])
    for level in CNN_LEVELS:
        scores = [
            pixel_score(m >= level, t != 0, method="bsds")
            for m, t in zip(maps, truths, strict=True)
        ]
        matched = sum(s.matched_detected for s in scores)
        p = matched / max(sum(s.detected for s in scores), 1)
        r = sum(s.matched_truth for s in scores) / max(sum(s.truth for s in scores), 1)
        best = max(best, (f_measure(p, r), level))
    return best[1]


def _errors(names, examples, candidates, kept, truths, ridges):
    from annotations.matching import score_stage

    rows = []
    for name, ex, cands, keep, truth, ridge in zip(
        names, examples, candidates, kept, truths, ridges, strict=True
    ):
        labels, line_ids = ex.labels["2D"], ex.line_ids["2D"]
        wrong = np.nonzero(keep & ~labels)[0]
        on = [score_stage([cands[j]], truth).matches[0].on_truth for j in wrong]
        true_ids = sorted(int(v) for v in np.unique(truth[truth > 0]))
        found = set(line_ids[labels].tolist())
        kept_lines = set(line_ids[labels & keep].tolist())
        never = [k for k in true_ids if k not in found]
        dropped = [k for k in true_ids if k in found and k not in kept_lines]
        if not (len(wrong) or never or dropped):
            continue
        rows.append(
            {
                "section": ERRORS,
                "image": name,
                "true lines": len(true_ids),
                "FP": len(wrong),
                "FP pieces of a true line": int(sum(o >= PIECE for o in on)),
                "FP clutter": int(sum(o < PIECE for o in on)),
                "FP ridge candidates": int(np.count_nonzero(ridge[wrong])),
                "never found (2D)": len(never),
                "dropped by verification": len(dropped),
            }
        )
    return rows


def run() -> list[dict]:
    root = shared("pldm")
    if root is None or not (root / "images").is_dir() or not (root / "gt").is_dir():
        return skipped(SECTION, "PLDM data absent (../shared/data/pldm/images and gt/)")
    try:
        from annotations.matching import detections_from_lines
        from annotations.metrics import PairRun, StageRecord
        from annotations.run_mono import (
            cross_validated_kept,
            load_mono_truth,
            lsd_baseline,
            mono_images,
        )
        from annotations.run_scoring import score
        from annotations.training import examples_from_result
        from pipeline.fileio import read_image
        from pipeline.parameters import Parameters
        from pipeline.run import run_mono
    except ImportError as exc:
        return skipped(SECTION, f"needs pipeline.run.run_mono and annotations.training: {exc}")
    off, defaults = Parameters(verification="off"), Parameters()
    names, rgbs, truths, candidates, examples, shipped, times = [], [], [], [], [], [], []
    ridges = []
    for name, path in mono_images(root / "images").items():
        gt = root / "gt" / f"{name}.mat"
        if not gt.is_file():
            continue
        rgb = read_image(path)
        truth = load_mono_truth(gt, "bsds")
        result = run_mono(rgb, off)
        start = time.perf_counter()
        verified = run_mono(rgb, defaults)
        times.append(time.perf_counter() - start)
        names.append(name)
        rgbs.append(rgb)
        truths.append(truth)
        candidates.append(tuple(result.detection_2d.candidates))
        ridges.append(np.array([c < 0 for c in result.detection_2d.candidate_components], bool))
        examples.append(examples_from_result(name, "pldm", result, truth, off))
        shipped.append(tuple(verified.verification_2d.kept))
    if not names:
        return skipped(SECTION, f"{root}: no image has a ground-truth .mat")

    def scored(label, per_image):
        items = [
            (PairRun(n, t.shape, (StageRecord(label, d),)), t)
            for n, t, d in zip(names, truths, per_image, strict=True)
        ]
        return score("PLDM", items, pixel_method="bsds", truth_source="bsds").summaries[0]

    def lines(per_image):
        return [detections_from_lines(c, t.shape) for c, t in zip(per_image, truths, strict=True)]

    rows = [_row("2D detection (every candidate)", scored("2D", lines(candidates)))]
    folds, first = [], None
    for seed in SEEDS:
        kept = cross_validated_kept(examples, seed=seed, candidates=candidates)
        first = kept if first is None else first
        chosen = [
            tuple(c for c, k in zip(cs, ks, strict=True) if k)
            for cs, ks in zip(candidates, kept, strict=True)
        ]
        s = scored("CV", lines(chosen))
        folds.append(s)
        rows.append(_row(f"2D verification, 5-fold CV by image, shuffle {seed}", s))
    rows.append(
        {
            "section": SECTION,
            "detections": f"2D verification, 5-fold CV by image, mean of {len(SEEDS)} shuffles",
            "images": len(names),
            "P": folds[0].P,
            "TP": statistics.mean(s.TP for s in folds),
            "FP": statistics.mean(s.FP for s in folds),
            "TPR": statistics.mean(s.TPR for s in folds),
            "FPPI": statistics.mean(s.FPPI for s in folds),
            "pixel F": statistics.mean(s.pixel_f for s in folds),
        }
    )
    rows.append(
        _row(
            "2D verification, shipped model (trained on these images: not held out)",
            scored("shipped", lines(shipped)),
            **{"median s/image": statistics.median(times)},
        )
    )
    rows.append(
        _row("baseline: OpenCV LSD, segments >= 40 px", scored("LSD", map(lsd_baseline, rgbs)))
    )
    cnn = root / "cnn-nms"
    if cnn.is_dir() and all((cnn / f"{n}.png").is_file() for n in names):
        maps = [read_image(cnn / f"{n}.png", "grey") for n in names]
        level = _cnn_threshold(maps, truths)
        rows.append(
            _row(
                f"reference: PLD-UAV CNN (PLDM-nms) >= {level}/255 (ODS), pieces >= 40 px",
                scored("CNN", [_pieces(m >= level) for m in maps]),
            )
        )
    else:
        rows += skipped(SECTION, f"{cnn}: no CNN reference maps for every image")
    assert first is not None
    return rows + _errors(names, examples, candidates, first, truths, ridges)
