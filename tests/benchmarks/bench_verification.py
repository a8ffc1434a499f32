"""Verification: precision on data the shipped model never saw, its share of the time, training
time.

1. Generated 1080p pairs with seeds never used in training or tuning (the
   shipped model was trained on seeds 1000-1599 and tuned on 2000-2599):
   the full pipeline with the defaults (verification on, shipped model) and
   with ``resources/presets/dissertation.json``; chapter-4 TPR, FPPI and
   pixel F (distance matching) after every line stage.
2. PLDM (50 real photographs, ``--mono``; ``../shared/data/pldm`` or
   ``$CATENARY_SHARED_DATA/pldm``), 5-fold cross-validation by image:
   a 2D model is trained on 40 images' candidates (``annotations.training``)
   and scores the other 10; per-line TPR, FPPI and BSDS pixel F of 2D
   detection, of 2D verification, and of OpenCV's LSD (segments of at least
   40 px drawn 3 px wide) scored by the same code.
3. Verification's share of the pipeline's time (its two stages over the
   total, from part 1) and the seconds ``annotations.training.train`` takes
   on 50 images' candidates.
"""

from __future__ import annotations

import os
import sys
import time
from pathlib import Path

import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parent))
from common import REPO, shared, skipped  # noqa: E402

SECTION = "verification: precision on unseen data"
SEEDS = (301, 302, 303, 304, 305, 306, 307, 308)
LSD_MIN_LENGTH = 40.0
LSD_WIDTH = 3


def _pairs() -> tuple[int, ...]:
    n = int(os.environ.get("CATENARY_BENCH_VERIFICATION_PAIRS", 4))
    return SEEDS[: max(1, n)]


def _rows(label, evaluation):
    return [
        {
            "section": SECTION,
            "data": label,
            "stage": s.stage,
            "images": s.images,
            "P": s.P,
            "TP": s.TP,
            "FP": s.FP,
            "TPR": s.TPR,
            "FPPI": s.FPPI,
            "pixel F": s.pixel_f,
        }
        for s in evaluation.summaries
    ]


def generated() -> tuple[list[dict], float]:
    from annotations.run_records import pair_run_from_result
    from annotations.run_scoring import score
    from pipeline.parameters import Parameters
    from pipeline.run import run_pipeline
    from pipeline.synthetic import SceneConfig, generate_pair

    presets = {
        "defaults": Parameters(),
        "dissertation preset": Parameters.load(
            REPO / "resources" / "presets" / "dissertation.json"
        ),
    }
    rows, share = [], []
    from pipeline.verification import SHIPPED_MODEL, load_model

    started = time.perf_counter()
    load_model(SHIPPED_MODEL)  # once per process: not part of a pair's time
    rows.append(
        {
            "section": SECTION,
            "data": "time",
            "stage": "loading the shipped model (once per process)",
            "seconds": time.perf_counter() - started,
        }
    )
    for label, params in presets.items():
        items = []
        for seed in _pairs():
            pair = generate_pair(seed, SceneConfig())
            result = run_pipeline(
                pair.left_rgb, pair.right_rgb, pair.calibration, params, rectified=True
            )
            items.append((pair_run_from_result(f"seed_{seed}", result), pair.instance_mask_left))
            if label == "defaults":
                t = result.timings
                share.append((t["2D verification"] + t["3D verification"]) / t["total"])
        seeds = _pairs()
        rows += _rows(
            f"generated 1080p seeds {seeds[0]}..{seeds[-1]}, {label}",
            score(label, items, truth_source="synthetic", pixel_method="distance"),
        )
    return rows, float(np.mean(share))


def _lsd_run(name, rgb):
    import cv2

    from annotations.matching import detections_from_masks
    from annotations.metrics import PairRun, StageRecord

    grey = cv2.cvtColor(rgb, cv2.COLOR_RGB2GRAY)
    segments = cv2.createLineSegmentDetector().detect(grey)[0]
    masks = []
    for k, (x1, y1, x2, y2) in enumerate(
        np.zeros((0, 4)) if segments is None else segments.reshape(-1, 4)
    ):
        if np.hypot(x2 - x1, y2 - y1) < LSD_MIN_LENGTH:
            continue
        mask = np.zeros(grey.shape, np.uint8)
        cv2.line(
            mask, (int(round(x1)), int(round(y1))), (int(round(x2)), int(round(y2))), 1, LSD_WIDTH
        )
        masks.append((k + 1, mask.astype(bool)))
    return PairRun(name, grey.shape, (StageRecord("LSD", detections_from_masks(masks)),))


def pldm() -> tuple[list[dict], float]:
    from sklearn.model_selection import KFold

    from annotations.matching import detections_from_lines
    from annotations.metrics import PairRun, StageRecord
    from annotations.run_mono import load_mono_truth, mono_images
    from annotations.run_scoring import score
    from annotations.training import examples_from_result, train
    from pipeline.fileio import read_image
    from pipeline.parameters import Parameters
    from pipeline.run import run_mono

    root = shared("pldm") or (
        Path(os.environ["CATENARY_SHARED_DATA"]) / "pldm"
        if os.environ.get("CATENARY_SHARED_DATA")
        else None
    )
    if root is None or not root.is_dir():
        return skipped(SECTION, "PLDM data absent (../shared/data/pldm)"), float("nan")
    params = Parameters(verification="off")
    names, results, truths, examples, lsd = [], [], [], [], []
    for name, path in mono_images(root / "images").items():
        gt = root / "gt" / f"{name}.mat"
        if not gt.is_file():
            continue
        rgb = read_image(path)
        result = run_mono(rgb, params)
        truth = load_mono_truth(gt, "bsds")
        names.append(name)
        results.append(result)
        truths.append(truth)
        examples.append(examples_from_result(name, "pldm", result, truth, params))
        lsd.append((_lsd_run(name, rgb), truth))
    started = time.perf_counter()
    train(examples)
    train_seconds = time.perf_counter() - started
    kept: dict[int, set] = {}
    for train_idx, test_idx in KFold(5, shuffle=True, random_state=0).split(names):
        model, _ = train([examples[i] for i in train_idx])
        for i in test_idx:
            scores = model.score("2D", examples[i].features["2D"])
            ids = [c.id for c in results[i].detection_2d.candidates]
            kept[i] = {c for c, s in zip(ids, scores, strict=True) if s >= model.thresholds["2D"]}
    items = []
    for i, (name, result, truth) in enumerate(zip(names, results, truths, strict=True)):
        shape = truth.shape
        cands = result.detection_2d.candidates
        stages = (
            StageRecord("2D detection", detections_from_lines(cands, shape)),
            StageRecord(
                "2D verification (5-fold CV)",
                detections_from_lines([c for c in cands if c.id in kept[i]], shape),
            ),
        )
        items.append((PairRun(name, shape, stages), truth))
    rows = _rows(
        "PLDM 50 photographs", score("PLDM", items, pixel_method="bsds", truth_source="bsds")
    )
    rows += _rows(
        "PLDM 50 photographs, baseline", score("LSD", lsd, pixel_method="bsds", truth_source="bsds")
    )
    return rows, train_seconds


def run() -> list[dict]:
    try:
        from pipeline.verification import SHIPPED_MODEL
    except ImportError as exc:
        return skipped(SECTION, f"needs pipeline.verification: {exc}")
    if not SHIPPED_MODEL.is_file():
        return skipped(SECTION, f"{SHIPPED_MODEL}: no shipped model (see README, Verification)")
    rows, share = generated()
    pldm_rows, seconds = pldm()
    rows += pldm_rows
    rows.append(
        {
            "section": SECTION,
            "data": "time",
            "stage": "verification share of the pipeline (defaults)",
            "share": share,
        }
    )
    rows.append(
        {
            "section": SECTION,
            "data": "time",
            "stage": "training on 50 PLDM images' candidates",
            "seconds": seconds,
        }
    )
    return rows
