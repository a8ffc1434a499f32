"""Verification: precision on data the shipped model never saw, its share of the time, training
time.

1. Generated 1080p pairs with seeds never used in training or tuning (the
   shipped model was trained on seeds 1000-1599 and tuned on 2000-2599):
   the full pipeline with the defaults (verification on, shipped model) and
   with ``resources/presets/dissertation.json``; chapter-4 TPR, FPPI and
   pixel F (distance matching) after every line stage.
2. The seconds ``annotations.training.train`` takes on the 2D candidates of
   the 50 PLDM photographs (``../shared/data/pldm`` or
   ``$CATENARY_SHARED_DATA/pldm``); their held-out figures (5-fold
   cross-validation by image, LSD and the CNN beside them) are
   ``bench_pldm``'s.
3. Verification's share of the pipeline's time (its two stages over the
   total, from part 1).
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


def pldm_training_seconds() -> float | None:
    """Seconds ``annotations.training.train`` takes on the 50 PLDM images' 2D candidates."""
    from annotations.run_mono import load_mono_truth, mono_images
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
        return None
    params = Parameters(verification="off")
    examples = []
    for name, path in mono_images(root / "images").items():
        gt = root / "gt" / f"{name}.mat"
        if gt.is_file():
            result = run_mono(read_image(path), params)
            truth = load_mono_truth(gt, "bsds")
            examples.append(examples_from_result(name, "pldm", result, truth, params))
    started = time.perf_counter()
    train(examples)
    return time.perf_counter() - started


def run() -> list[dict]:
    try:
        from pipeline.verification import SHIPPED_MODEL
    except ImportError as exc:
        return skipped(SECTION, f"needs pipeline.verification: {exc}")
    if not SHIPPED_MODEL.is_file():
        return skipped(SECTION, f"{SHIPPED_MODEL}: no shipped model (see README, Verification)")
    rows, share = generated()
    rows.append(
        {
            "section": SECTION,
            "data": "time",
            "stage": "verification share of the pipeline (defaults)",
            "share": share,
        }
    )
    seconds = pldm_training_seconds()
    if seconds is None:
        rows += skipped(SECTION, "PLDM data absent (../shared/data/pldm): no training time")
    else:
        rows.append(
            {
                "section": SECTION,
                "data": "time",
                "stage": "training on 50 PLDM images' candidates",
                "seconds": seconds,
            }
        )
    return rows
