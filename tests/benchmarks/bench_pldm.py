"""Detection on the 50 real PLDM photographs (PLD-UAV test split, 540x360): 2D stages only.

Each image runs through ``pipeline.run.run_mono`` (pre-processing without
rectification, feature extraction, 2D detection; TABLE 7 defaults) and is
scored with the project's chapter-4 scoring (``annotations.run_scoring.score``):
true lines are the 8-connected components of the ``.mat`` ground truth
(``annotations.run_mono.load_mono_truth``), each with a 5 px tolerance band; a
detection is correct when 90 % of its pixels lie on the bands. Reported:
per-line TPR, FPPI and FPPEL, and the pixel F-measure with a tolerance of
0.0075 of the image diagonal (BSDS maxDist), matched one to one
("bipartite", as BSDS' correspondPixels) and, for comparison, by distance
only (thick detections not penalised). The feature extraction's edge map
(E_filtered, 3.2.2) is scored the same way at pixel level as the in-run
reference for what 2D detection adds (distance matching only: the
one-to-one matching of a dense edge map can take minutes on one image).
Time per image: one run each.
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


def run() -> list[dict]:
    root = shared("pldm")
    if root is None or not (root / "images").is_dir() or not (root / "gt").is_dir():
        return skipped(SECTION, "PLDM data absent (../shared/data/pldm/images and gt/)")
    try:
        from annotations.matching import PixelScore, pixel_score
        from annotations.run_mono import load_mono_truth, mono_images
        from annotations.run_records import pair_run_from_result
        from annotations.run_scoring import score
        from pipeline.fileio import read_image
        from pipeline.parameters import Parameters
        from pipeline.run import run_mono
    except ImportError as exc:
        return skipped(SECTION, f"needs pipeline.run.run_mono and annotations.runs: {exc}")
    params = Parameters()
    items, times, edges, skipped_names = [], [], [], []
    for name, path in mono_images(root / "images").items():
        gt = root / "gt" / f"{name}.mat"
        if not gt.is_file():
            skipped_names.append(name)
            continue
        rgb = read_image(path)
        start = time.perf_counter()
        result = run_mono(rgb, params)
        times.append(time.perf_counter() - start)
        truth = load_mono_truth(gt, "bsds")
        items.append((pair_run_from_result(name, result), truth))
        edges.append((np.asarray(result.features.edge_map, bool), truth != 0))
    if not items:
        return skipped(SECTION, f"{root}: no image has a ground-truth .mat")
    rows = []
    for method in ("bipartite", "distance"):
        evaluation = score("PLDM", items, pixel_method=method, truth_source="bsds")
        s = evaluation.summaries[0]
        p = s.pixel
        row = {
            "section": SECTION,
            "detections": f"{s.stage} (pixel match: {method})",
            "images": s.images,
            "P": s.P,
            "TP": s.TP,
            "FP": s.FP,
            "TPR": s.TPR,
            "FPPI": s.FPPI,
            "FPPEL": s.FPPEL,
            "pixel P": p.precision,
            "pixel R": p.recall,
            "pixel F": p.f_measure,
        }
        if method == "bipartite":
            row.update(
                {"median s/image": statistics.median(times), "mean s/image": statistics.mean(times)}
            )
        rows.append(row)
    for method in (
        "distance",
    ):  # bipartite on edge maps: 219 s on 164.jpg alone (maximum_bipartite_matching)
        scores = [pixel_score(e, t, method=method) for e, t in edges]
        p = PixelScore(
            *(
                sum(getattr(x, k) for x in scores)
                for k in ("detected", "matched_detected", "truth", "matched_truth")
            ),
            scores[0].max_dist_px,
            method,
        )
        rows.append(
            {
                "section": SECTION,
                "detections": f"reference: edge map E_filtered (pixel match: {method})",
                "images": len(scores),
                "pixel P": p.precision,
                "pixel R": p.recall,
                "pixel F": p.f_measure,
            }
        )
    if skipped_names:
        rows.append(
            {
                "section": SECTION,
                "detections": "images without ground truth",
                "images": len(skipped_names),
            }
        )
    return rows
