"""Stereo accuracy: bad-1 and bad-2 on the four Middlebury pairs for the method's matcher and
OpenCV's.

For each pair of ``../shared/data/middlebury/{tsukuba,venus,teddy,cones}``
(truth disparity = groundtruth.png / scale of info.txt line 1, 0 = unknown;
its line 2 is the largest disparity) and each matcher, bad-n is the
fraction of non-occluded pixels (nonocc.png == 255) with known truth whose
disparity is off by more than n px; a pixel without a disparity counts as
bad, and ``density`` is the fraction of those pixels that have one. Times
are medians of ``CATENARY_BENCH_REPEATS`` runs (default 5) after a warm-up.

Matchers:

- the default dense map: ``estimate_depth(..., Parameters()).dense``, the
  map the app shows and ``catenary detect`` exports (``dense_matcher``,
  pipeline/dense_map.py), whatever that default is; its row names it;
- the method's (3.2.4), the matcher the line stages read by default:
  ``pipeline.depth.estimate_depth`` with ``matcher="variable_window_sad"``
  (TABLE 7 windows 3..9, left-right check, 5 median passes, the default
  equiangular sub-pixel fit; and once with whole pixels,
  ``subpixel="none"``), on a rig whose nearest working distance gives
  exactly the pair's largest disparity. Tsukuba's truth is whole pixels, so
  a sub-pixel estimate one step off counts in bad-1 where a whole-pixel one
  does not;
- semi-global matching on AD-census costs (``matcher="census_sgm"``,
  pipeline/sgm.py; P1 8, P2 24, the same sub-pixel fit, fill and median
  passes), the option that meets the target on every pair;
- OpenCV StereoBM on the grey views (blockSize 9, numDisparities the
  largest disparity rounded up to 16, its default pre-filter, uniqueness 10,
  speckle window 100 / range 2, disp12MaxDiff 1);
- OpenCV StereoSGBM on the RGB views (blockSize 5, MODE_SGBM,
  P1 = 8*3*25, P2 = 32*3*25, same numDisparities and post-filters); and,
  to show what its missing pixels cost it, the same map with each missing
  pixel given the smaller of the nearest disparities on its row (the fill
  census_sgm uses; ``pipeline.sgm.fill_from_background``).

The comparison the issue sets is with the plain StereoSGBM row: Middlebury
scores every non-occluded pixel, so a matcher that leaves a pixel without
a disparity is charged for it (the method's matcher gives every pixel
one). ``cpu s`` is the process CPU time of one run (all threads), and
``cpu / SGBM`` its ratio to StereoSGBM's on the same pair in the same run.
Then the issue's target: the default dense map at or below StereoSGBM in
bad-1 and bad-2 on every pair, "met" or "not met"; and the default dense
map's CPU and wall time on a generated 1080p pair as ratios to StereoSGBM's
in the same run (:func:`dense_speed_rows`).
"""

from __future__ import annotations

import math
import os
import sys
import time
from pathlib import Path

import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parent))
from common import median_time, shared, skipped  # noqa: E402

SECTION = "stereo: Middlebury bad-n on non-occluded pixels"
TARGET_SECTION = "stereo: target (issue 14), default dense map vs StereoSGBM"
SPEED_SECTION = "stereo: the default dense map's time at 1080p vs StereoSGBM (one run)"
SPEED_SEED, SPEED_SIZE = 101, (1920, 1080)
"""The generated pair timed (fixed so runs compare) and its size."""
PAIRS = ("tsukuba", "venus", "teddy", "cones")
BM_BLOCK = 9
SGBM_BLOCK = 5
SGBM = f"OpenCV StereoSGBM (block {SGBM_BLOCK})"


def _default_dense_matcher() -> str:
    from pipeline.parameters import Parameters

    return Parameters().dense_matcher


DEFAULT_DENSE = f"default dense map ({_default_dense_matcher()})"
"""The row of the map users see and export (``Parameters().dense_matcher``)."""


def repeats() -> int:
    return max(1, int(os.environ.get("CATENARY_BENCH_REPEATS", "5")))


def load_pair(folder: Path):
    """Views (RGB), truth disparity (float32, 0 unknown), the scored mask and the largest
    disparity."""
    from pipeline.fileio import read_image

    lines = (folder / "info.txt").read_text().split()
    scale, max_disp = float(lines[0]), int(float(lines[1]))
    left, right = read_image(folder / "imL.png"), read_image(folder / "imR.png")
    truth = read_image(folder / "groundtruth.png", "grey").astype(np.float32) / scale
    nonocc = read_image(folder / "nonocc.png", "grey") == 255
    return left, right, truth, nonocc & (truth > 0), max_disp


def bad_rates(
    disparity: np.ndarray, truth: np.ndarray, mask: np.ndarray
) -> tuple[float, float, float]:
    """(bad-1, bad-2, density) over ``mask``; NaN disparities count as bad."""
    error = np.abs(disparity.astype(np.float32) - truth)[mask]
    has = np.isfinite(error)
    error = np.where(has, error, np.inf)
    return float((error > 1).mean()), float((error > 2).mean()), float(has.mean())


def method_matcher(
    left,
    right,
    max_disp,
    subpixel: str = "equiangular",
    matcher: str = "variable_window_sad",
    dense: bool = False,
):
    """``estimate_depth`` with ``matcher`` on a rig with nearest-distance disparity
    ``max_disp``; ``dense``: the default parameters' dense map instead (the one shown and
    exported)."""
    from pipeline.calibration import StereoCalibration
    from pipeline.depth import estimate_depth
    from pipeline.parameters import Parameters
    from pipeline.preprocessing import PreprocessedPair

    params = Parameters() if dense else Parameters(matcher=matcher, subpixel=subpixel)
    h, w = left.shape[:2]
    # px; baseline in mm so that f * B / Z_near = max_disp at Z_near = min_working_distance
    focal = 1000.0
    baseline = max_disp * params.min_working_distance * 10.0 / focal
    calib = StereoCalibration.ideal((w, h), focal, baseline, unit="mm")
    zeros = np.zeros((h, w), np.float32)
    pre = PreprocessedPair(
        left_rgb=left,
        right_rgb=right,
        left_enhanced=zeros,
        Q=calib.Q,
        focal_px=calib.focal_px,
        baseline=calib.baseline,
        unit=calib.unit,
        crop_offset=(0, 0),
    )

    def compute():
        estimate = estimate_depth(pre, params)
        if estimate.max_disparity != max_disp:
            raise RuntimeError(
                f"the rig gave {estimate.max_disparity} disparities, wanted {max_disp}"
            )
        return estimate.dense.disparity if dense else estimate.disparity

    return compute


def opencv_matchers(left, right, max_disp):
    import cv2

    ndisp = 16 * math.ceil((max_disp + 1) / 16)
    common = dict(disp12MaxDiff=1, uniquenessRatio=10, speckleWindowSize=100, speckleRange=2)
    bm = cv2.StereoBM_create(numDisparities=ndisp, blockSize=BM_BLOCK)
    for name, value in common.items():
        getattr(bm, "set" + name[0].upper() + name[1:])(value)
    sgbm = cv2.StereoSGBM_create(
        minDisparity=0,
        numDisparities=ndisp,
        blockSize=SGBM_BLOCK,
        P1=8 * 3 * SGBM_BLOCK**2,
        P2=32 * 3 * SGBM_BLOCK**2,
        mode=cv2.STEREO_SGBM_MODE_SGBM,
        **common,
    )
    grey_l, grey_r = cv2.cvtColor(left, cv2.COLOR_RGB2GRAY), cv2.cvtColor(right, cv2.COLOR_RGB2GRAY)

    def as_disparity(raw):
        d = raw.astype(np.float32) / 16.0
        d[raw < 0] = np.nan  # OpenCV marks pixels without a disparity below minDisparity
        return d

    def filled():
        from pipeline.sgm import fill_from_background

        d = as_disparity(sgbm.compute(left, right))
        return fill_from_background(np.nan_to_num(d), np.isfinite(d))

    return {
        f"OpenCV StereoBM (block {BM_BLOCK})": lambda: as_disparity(bm.compute(grey_l, grey_r)),
        SGBM: lambda: as_disparity(sgbm.compute(left, right)),
        f"{SGBM}, missing pixels filled": filled,
    }


def cpu_seconds(fn) -> float:
    """Process CPU time of one run of ``fn`` (every thread)."""
    start = time.process_time()
    fn()
    return time.process_time() - start


def data_root() -> Path | None:
    return shared("middlebury")


def run() -> list[dict]:
    root = data_root()
    if root is None:
        return skipped(SECTION, "Middlebury data absent (../shared/data/middlebury/)")
    missing = [p for p in PAIRS if not (root / p / "groundtruth.png").is_file()]
    try:
        import pipeline.depth  # noqa: F401
    except ImportError as exc:
        return skipped(SECTION, f"needs pipeline.depth.estimate_depth: {exc}")
    rows = []
    totals: dict[str, list[tuple[float, float, float]]] = {}
    for name in PAIRS:
        if name in missing:
            rows.append({"section": SECTION, "pair": name, "matcher": "", "skipped": "pair absent"})
            continue
        left, right, truth, mask, max_disp = load_pair(root / name)
        matchers = {
            DEFAULT_DENSE: method_matcher(left, right, max_disp, dense=True),
            "method (variable-window SAD, 3.2.4)": method_matcher(left, right, max_disp),
            "method, whole pixels (subpixel none)": method_matcher(left, right, max_disp, "none"),
            "census_sgm (semi-global, AD-census)": method_matcher(
                left, right, max_disp, matcher="census_sgm"
            ),
        }
        matchers.update(opencv_matchers(left, right, max_disp))
        pair_rows = []
        for matcher, compute in matchers.items():
            disparity = compute()
            seconds, _ = median_time(
                compute, repeats=repeats(), warmup=0
            )  # compute() above warmed up
            cpu = cpu_seconds(compute)
            bad1, bad2, density = bad_rates(disparity, truth, mask)
            pair_rows.append(
                {
                    "section": SECTION,
                    "pair": name,
                    "matcher": matcher,
                    "bad-1 %": 100 * bad1,
                    "bad-2 %": 100 * bad2,
                    "density %": 100 * density,
                    "median s": seconds,
                    "cpu s": cpu,
                    "size": f"{left.shape[1]}x{left.shape[0]}",
                    "disparities": max_disp + 1,
                }
            )
        reference = next(r for r in pair_rows if r["matcher"] == SGBM)
        for row in pair_rows:
            row["cpu / SGBM"] = row["cpu s"] / max(reference["cpu s"], 1e-9)
            row["at or below SGBM"] = (
                row["bad-1 %"] <= reference["bad-1 %"] and row["bad-2 %"] <= reference["bad-2 %"]
            )
            totals.setdefault(row["matcher"], []).append(
                tuple(row[k] / 100 for k in ("bad-1 %", "bad-2 %", "density %"))
                + (row["median s"], row["at or below SGBM"])
            )
        rows += pair_rows
    for matcher, values in totals.items():
        b1, b2, dens, secs, _ = (float(np.mean(v)) for v in zip(*values, strict=True))
        rows.append(
            {
                "section": SECTION,
                "pair": f"mean of {len(values)}",
                "matcher": matcher,
                "bad-1 %": 100 * b1,
                "bad-2 %": 100 * b2,
                "density %": 100 * dens,
                "median s": secs,
                "at or below SGBM": f"{sum(v[4] for v in values)} of {len(values)} pairs",
            }
        )
    return rows + target_rows(rows) + dense_speed_rows()


def target_rows(rows: list[dict]) -> list[dict]:
    """Issue 14's target: the default dense map's bad-1 and bad-2 at or below StereoSGBM's on
    every pair measured (one row per pair, then the verdict)."""
    dense = [r for r in rows if r.get("matcher") == DEFAULT_DENSE and r["pair"] in PAIRS]
    if not dense:
        return []
    sgbm = {r["pair"]: r for r in rows if r.get("matcher") == SGBM}
    out = [
        {
            "section": TARGET_SECTION,
            "target": f"{r['pair']}: bad-1 / bad-2 %",
            "measured": f"{r['bad-1 %']:.2f} / {r['bad-2 %']:.2f}",
            "limit": f"<= {sgbm[r['pair']]['bad-1 %']:.2f} / {sgbm[r['pair']]['bad-2 %']:.2f}",
            "verdict": "met" if r["at or below SGBM"] else "not met",
        }
        for r in dense
    ]
    met = all(r["at or below SGBM"] for r in dense)
    out.append(
        {
            "section": TARGET_SECTION,
            "target": f"{DEFAULT_DENSE} at or below {SGBM} on every pair",
            "measured": f"{sum(r['at or below SGBM'] for r in dense)} of {len(dense)} pairs",
            "limit": f"{len(dense)} of {len(dense)}",
            "verdict": "met" if met else "not met",
        }
    )
    return out


def dense_speed_rows(seed: int = SPEED_SEED) -> list[dict]:
    """The default dense map of a generated 1920x1080 pair (:data:`SPEED_SIZE`) against
    StereoSGBM on the same views (block 5, MODE_SGBM, the pair's disparities rounded up to 16),
    alternating in one run: medians over ``repeats()`` after a warm-up, CPU seconds of the
    process (the dense map runs on a thread pool, StereoSGBM's MODE_SGBM on one thread) and wall
    seconds."""
    import cv2

    from pipeline.depth import estimate_depth
    from pipeline.parameters import Parameters
    from pipeline.preprocessing import PreprocessedPair
    from pipeline.synthetic import SceneConfig, generate_pair

    pair = generate_pair(seed, SceneConfig(image_size=SPEED_SIZE))
    cal = pair.calibration
    h, w = pair.left_rgb.shape[:2]
    pre = PreprocessedPair(
        left_rgb=pair.left_rgb,
        right_rgb=pair.right_rgb,
        left_enhanced=np.zeros((h, w), np.float32),
        Q=cal.Q,
        focal_px=cal.focal_px,
        baseline=cal.baseline,
        unit=cal.unit,
        crop_offset=(0, 0),
    )
    params = Parameters()
    dmax = estimate_depth(pre, params).max_disparity
    sgbm = cv2.StereoSGBM_create(
        minDisparity=0,
        numDisparities=16 * math.ceil((dmax + 1) / 16),
        blockSize=SGBM_BLOCK,
        P1=8 * 3 * SGBM_BLOCK**2,
        P2=32 * 3 * SGBM_BLOCK**2,
        mode=cv2.STEREO_SGBM_MODE_SGBM,
    )
    runs = {
        DEFAULT_DENSE: lambda: estimate_depth(pre, params).dense.ensure(),
        SGBM: lambda: sgbm.compute(pair.left_rgb, pair.right_rgb),
    }
    times: dict[str, list[tuple[float, float]]] = {name: [] for name in runs}
    for round_ in range(1 + repeats()):
        for name, fn in runs.items():
            wall, cpu = time.perf_counter(), time.process_time()
            fn()
            if round_:  # the first round warms up
                times[name].append((time.process_time() - cpu, time.perf_counter() - wall))
    medians = {
        name: tuple(float(np.median(v)) for v in zip(*t, strict=True)) for name, t in times.items()
    }
    reference = medians[SGBM]
    return [
        {
            "section": SPEED_SECTION,
            "matcher": name,
            "cpu s": cpu,
            "wall s": wall,
            "cpu / SGBM": cpu / reference[0],
            "wall / SGBM": wall / reference[1],
            "size": f"{w}x{h}",
            "disparities": dmax + 1,
            "seed": seed,
        }
        for name, (cpu, wall) in medians.items()
    ]
