"""Detection on generated 1080p pairs with exact truth: chapter 4's rates per stage and the lines'
depth error.

Each pair (fixed seeds, ``pipeline.synthetic.generate_pair`` with the
default scene config) runs through ``pipeline.run.run_pipeline``; every
line stage is scored against the generator's left instance mask with the
project's own chapter-4 scoring (``annotations.run_scoring.score``: 5 px tolerance
band, a detection is correct when 90 % of its pixels lie on it): TPR, FPPI
and FPPEL after 2D detection; TPR, FPR, FPPI and accuracy after 3D
filtering, merging and growing (TN = 2D false positives a later stage
removed, eq. 78-80), and the pixel F-measure (tolerance 0.0075 of the
diagonal, each pixel matched when the other map has one within it).

Depth: every centre point of a correctly detected line of a stage (its 3D
point as ``pipeline.outputs.energy_lines`` computes it) is compared with the
true depth of the nearest pixel of the true line it was matched to (within
``MATCH_PX``). Reported: median and 90th percentile of |error|, relative
error, and |error| as a fraction of the depth resolution at the true depth,
eq. 19 ``R = r Z^2 / (f b - r Z)`` with r = ``Parameters.pixel_size`` (1 px).

Per line (final lines, correct detections): the nearest distance of the
line's model against the true nearest distance of the same centre points
(their true 3D points), its relative error, whether the 95 % interval holds
the truth (coverage; target 93-97 %), the interval's width, and how many
lines are flagged ill-posed; lines within 5 degrees of horizontal must be
flagged or inside their interval. ``CATENARY_BENCH_SUBPIXEL`` (default the
parameters' own, ``equiangular``; ``none`` for whole pixels) sets the
matcher's sub-pixel fit, so the two can be compared.
"""

from __future__ import annotations

import os
import sys
import time
from pathlib import Path

import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parent))
from common import skipped  # noqa: E402

SECTION = "detection: generated pairs, chapter-4 rates per stage"
DEPTH_SECTION = "detection: depth of correctly detected line points"
LINE_SECTION = "detection: nearest distance of correctly detected final lines"
SEEDS = tuple(range(301, 309))
"""Generated 1080p pairs scored (fixed so runs compare)."""
MATCH_PX = 3.0
"""A centre point is compared with the nearest true-line pixel within this distance."""
PIXEL_METHOD = "distance"
"""Pixel F-measure matching here: the one-to-one ("bipartite") matching takes ~10 s per stage on a
1080p pair with hundreds of 2D detections; the PLDM bench reports the bipartite one."""
DEPTH_BINS_M = ((0.0, 2.0), (2.0, 5.0), (5.0, float("inf")))


def seeds() -> tuple[int, ...]:
    """The seeds (env ``CATENARY_BENCH_DETECTION_PAIRS`` = how many of :data:`SEEDS`)."""
    n = int(os.environ.get("CATENARY_BENCH_DETECTION_PAIRS", len(SEEDS)))
    return SEEDS[: max(1, n)]


def _num(value: float):
    return None if value is None or not np.isfinite(value) else float(value)


def rate_rows(evaluation) -> list[dict]:
    rows = []
    for i, s in enumerate(evaluation.summaries):
        first = i == 0
        rows.append(
            {
                "section": SECTION,
                "stage": s.stage,
                "images": s.images,
                "P": s.P,
                "TP": s.TP,
                "FP": s.FP,
                "TN": s.TN,
                "N": s.N,
                "TPR": _num(s.TPR),
                "FPPI": _num(s.FPPI),
                "FPPEL": _num(s.FPPEL),
                "FPR": None if first else _num(s.FPR),
                "accuracy": None if first else _num(s.accuracy),
                f"pixel F ({PIXEL_METHOD})": _num(s.pixel_f),
            }
        )
    return rows


def line_depth_errors(lines, score, pair, params) -> dict[str, np.ndarray]:
    """|error| (mm), true depth (mm) and eq. 19's R (mm) of the centre points of correct detections.

    ``lines`` are EnergyLines of one stage, ``score`` that stage's StageScore
    (which true line each detection is a correct detection of).
    """
    from scipy.spatial import cKDTree

    matched = {m.id: m.line_id for m in score.matches if m.line_id is not None}
    f, b = pair.calibration.focal_px, pair.calibration.baseline  # px, mm
    r = params.pixel_size
    errors, truths, missing = [], [], 0
    trees = {}
    for line in lines:
        line_id = matched.get(line.id)
        if line_id is None:
            continue
        if line_id not in trees:
            ys, xs = np.nonzero(pair.instance_mask_left == line_id)
            trees[line_id] = (cKDTree(np.column_stack([xs, ys])), xs, ys)
        tree, xs, ys = trees[line_id]
        dist, idx = tree.query(np.asarray(line.centre, float), distance_upper_bound=MATCH_PX)
        near = np.isfinite(dist)
        z_true = pair.depth_left[ys[idx[near]], xs[idx[near]]].astype(np.float64)
        z_est = np.asarray(line.depth_m, float)[near] * 1000.0
        has = np.isfinite(z_est)
        missing += int((~has).sum())
        errors.append(np.abs(z_est[has] - z_true[has]))
        truths.append(z_true[has])
    error = np.concatenate(errors) if errors else np.zeros(0)
    z = np.concatenate(truths) if truths else np.zeros(0)
    with np.errstate(divide="ignore", invalid="ignore"):
        resolution = np.where(f * b - r * z > 0, r * z * z / (f * b - r * z), np.inf)
    return {"error": error, "z": z, "R": resolution, "missing": np.array([missing])}


def line_distance_records(lines, score, pair) -> list[dict]:
    """Per correct final line (:func:`annotations.depth_errors.line_depth_errors`): distances,
    flags."""
    from annotations.depth_errors import line_depth_errors
    from pipeline.line_model import epipolar_share

    correct = {m.id for m in score.matches if m.line_id is not None}
    by_id = {line.id: line for line in lines}
    out = []
    for e in line_depth_errors(
        [line for line in lines if line.id in correct],
        pair.instance_mask_left,
        pair.depth_left,
        pair.calibration.Q,
        MATCH_PX,
    ):
        out.append(
            {
                "truth": e.true_nearest_m,
                "estimate": e.nearest_m,
                "lo": e.interval_m[0],
                "hi": e.interval_m[1],
                "flagged": e.flagged,
                "horizontal": epipolar_share(by_id[e.line_id].centre, np.radians(5.0)) > 0.5,
            }
        )
    return out


def line_rows(records: list[dict], subpixel: str) -> list[dict]:
    rows = []
    for name, sel in (
        ("all", lambda r: True),
        ("trusted", lambda r: not r["flagged"]),
        ("flagged", lambda r: r["flagged"]),
    ):
        part = [r for r in records if sel(r)]
        row = {"section": LINE_SECTION, "sub-pixel": subpixel, "lines": name, "count": len(part)}
        if part:
            truth = np.array([r["truth"] for r in part])
            est = np.array([r["estimate"] for r in part], float)
            lo, hi = np.array([r["lo"] for r in part]), np.array([r["hi"] for r in part])
            inside = (truth >= lo) & (truth <= hi)
            row.update(
                {
                    "median |err|/d %": float(np.nanmedian(np.abs(est - truth) / truth) * 100),
                    "coverage %": float(inside.mean() * 100),
                    "median width/d %": float(np.median((hi - lo) / truth) * 100),
                }
            )
        rows.append(row)
    horizontal = [r for r in records if r["horizontal"]]
    rows.append(
        {
            "section": LINE_SECTION,
            "sub-pixel": subpixel,
            "lines": "within 5 deg of horizontal",
            "count": len(horizontal),
            "flagged or inside %": float(
                np.mean([r["flagged"] or r["lo"] <= r["truth"] <= r["hi"] for r in horizontal])
                * 100
            )
            if horizontal
            else None,
        }
    )
    return rows


def depth_rows(collected: dict[str, list[dict]]) -> list[dict]:
    rows = []
    for stage, parts in collected.items():
        error = np.concatenate([p["error"] for p in parts])
        z = np.concatenate([p["z"] for p in parts])
        R = np.concatenate([p["R"] for p in parts])
        missing = int(sum(p["missing"][0] for p in parts))
        bins = [("all", np.ones(len(z), bool))] + [
            (
                f"{lo:g}-{hi:g} m" if np.isfinite(hi) else f">= {lo:g} m",
                (z >= lo * 1000) & (z < hi * 1000),
            )
            for lo, hi in DEPTH_BINS_M
        ]
        for name, sel in bins:
            row = {
                "section": DEPTH_SECTION,
                "stage": stage,
                "true depth": name,
                "points": int(sel.sum()),
            }
            if sel.any():
                e, zz, rr = error[sel], z[sel], R[sel]
                row.update(
                    {
                        "median |err| mm": float(np.median(e)),
                        "p90 |err| mm": float(np.percentile(e, 90)),
                        "median |err|/Z %": float(np.median(e / zz) * 100),
                        "median R mm": float(np.median(rr)),
                        "median |err|/R": float(np.median(e / rr)),
                        "p90 |err|/R": float(np.percentile(e / rr, 90)),
                    }
                )
            if name == "all":
                row["no depth"] = missing
            rows.append(row)
    return rows


def run() -> list[dict]:
    try:
        from annotations.run_records import pair_run_from_result
        from annotations.run_scoring import score
        from pipeline.outputs import energy_lines
        from pipeline.parameters import Parameters
        from pipeline.run import run_pipeline
        from pipeline.synthetic import SceneConfig, generate_pair
    except ImportError as exc:
        return skipped(
            SECTION, f"needs pipeline.run, pipeline.synthetic and annotations.runs: {exc}"
        )
    params = Parameters()
    subpixel = os.environ.get("CATENARY_BENCH_SUBPIXEL", params.subpixel)
    params = params.replace(subpixel=subpixel)
    items, kept = [], []
    started = time.perf_counter()
    for seed in seeds():
        pair = generate_pair(seed, SceneConfig())
        result = run_pipeline(
            pair.left_rgb, pair.right_rgb, pair.calibration, params, rectified=True
        )
        items.append((pair_run_from_result(f"seed_{seed}", result), pair.instance_mask_left))
        stage_lines = {
            "3D filtering": energy_lines(
                result.filtering_3d.kept, result.depth, result.preprocessing, params
            ),
            "growing": result.lines,
        }
        kept.append((pair, stage_lines))
    seconds = time.perf_counter() - started
    evaluation = score(
        f"generated pairs, seeds {seeds()[0]}..{seeds()[-1]}",
        items,
        truth_source="synthetic",
        pixel_method=PIXEL_METHOD,
    )
    rows = rate_rows(evaluation)
    rows[0]["s per pair (render + run)"] = seconds / len(items)
    collected: dict[str, list[dict]] = {}
    records: list[dict] = []
    for (pair, stage_lines), pe in zip(kept, evaluation.evaluations, strict=True):
        for stage, lines in stage_lines.items():
            stage_score = pe.scores[pe.stages.index(stage)]
            collected.setdefault(stage, []).append(
                line_depth_errors(lines, stage_score, pair, params)
            )
        records += line_distance_records(
            stage_lines["growing"], pe.scores[pe.stages.index("growing")], pair
        )
    depth = depth_rows(collected)
    for row in depth:
        row["sub-pixel"] = subpixel
    return rows + depth + line_rows(records, subpixel)
