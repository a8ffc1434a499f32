"""Speed: per-stage and total pipeline time on generated 1080p pairs against OpenCV StereoSGBM.

Sections (rows for ``catenary bench``):

- ``speed: 1080p pipeline vs StereoSGBM``: per stage, the median seconds
  of ``pipeline.run.run_pipeline`` on each generated pair (fixed seeds),
  and StereoSGBM (numDisparities 64, blockSize 5, MODE_SGBM) on the same
  pairs. Pipeline and SGBM runs alternate within each round, so both see
  the same machine load; the ratio pipeline / SGBM is what to compare
  across machines (product target: at or below 1.0; the dissertation took
  about 100 s a pair).
- ``speed: scale``: total time at 0.5x, 1x and 2x the pixel count of one
  scene (same seed; the rig's focal length, and so the disparity range,
  scales with the width), SGBM on the same views, and peak memory: the
  peak RSS (``VmHWM``) of a child process running the pipeline once, and
  at 1x the peak of Python/numpy allocations during one run in this
  process (``tracemalloc``, OpenCV's internal buffers not included).
  ``speed: scale, linearity`` gives the exponent k of time ~ pixels^k
  (least squares on log-log, CPU seconds) of the pipeline, each stage
  (verification stages included) and SGBM (the same-run reference), with a
  verdict (linear for k in 0.85..1.15); the
  number of 2D candidates and of accepted growth steps at each size shows
  how much of it is content (more edge components pass the fixed MinCCSize
  at higher resolution, and more lines reach growing); ``growing per step``
  is growing's CPU time per accepted step, its cost per unit of content.
- ``speed: batch``: ``catenary detect --project DIR --all`` on a project of
  generated pairs with 1 and 2 worker processes, wall time, speed-up and
  CPU seconds per wall second (on a busy machine the speed-up shows the
  machine; CPU per wall shows how many cores the run got). The CPU seconds
  are the command's own count of its batch (it and every process under it:
  the workers fork from a server that is not its child) or, when larger,
  the command's as this process's child.
- ``speed: targets``: one line per target of issue 15 with the measured
  value and "met" / "not met": pipeline / SGBM by CPU and by wall time
  (<= 1.0), the stretch pipeline / SGBM_3WAY (CPU) and slowest stage
  (< 0.1 s wall), the exponent k of every stage and the total (<= 1.15),
  peak RSS at 1080p (< 300 MiB; 4K reported), 2 workers' speed-up (>= 1.8).

Medians of ``CATENARY_BENCH_REPEATS`` runs (default 5) after one warm-up.
"""

from __future__ import annotations

import json
import math
import os
import re
import shutil
import statistics
import subprocess
import sys
import tempfile
import time
from pathlib import Path

import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parent))
from common import REPO, peak_memory_mb, skipped  # noqa: E402

SECTION = "speed: 1080p pipeline vs StereoSGBM"
SCALE_SECTION = "speed: scale"
LINEARITY_SECTION = "speed: scale, linearity"
BATCH_SECTION = "speed: batch"
TARGET_SECTION = "speed: targets"

SEEDS = (101, 102)
"""Generated 1080p pairs timed (fixed so runs compare)."""
SCALE_SEED = SEEDS[0]
SCALES = (0.5, 1.0, 2.0)
"""Pixel-count factors of the 1920x1080 pair."""
BATCH_SEEDS = (201, 202, 203, 204)
BATCH_WORKERS = (1, 2)
SGBM = dict(numDisparities=64, blockSize=5, mode="MODE_SGBM")
LINEAR_EXPONENT = (0.85, 1.15)
"""time ~ pixels^k counts as linear when k lies in this range."""
TARGET_RATIO = 1.0
TARGET_EXPONENT = 1.15
TARGET_STAGE_S = 0.1
"""Stretch: wall seconds per stage at 1080p."""
TARGET_PEAK_MIB = 300.0
TARGET_SPEEDUP = 1.8
"""2 workers over 1 on a batch (an idle 2-core machine)."""
SIZE_4K = (3840, 2160)
PER_STEP = "growing per growth step, CPU"
"""Growing's CPU time over its accepted steps: its cost per unit of content (no target)."""


def repeats() -> int:
    """Timed runs per measurement (env ``CATENARY_BENCH_REPEATS``, default 5)."""
    return max(1, int(os.environ.get("CATENARY_BENCH_REPEATS", "5")))


def batch_repeats() -> int:
    """Timed batch runs per worker count (env ``CATENARY_BENCH_BATCH_REPEATS``, default 1: each run
    is a whole project)."""
    return max(1, int(os.environ.get("CATENARY_BENCH_BATCH_REPEATS", "1")))


def sgbm_matcher(mode: str = SGBM["mode"]):
    import cv2

    block = SGBM["blockSize"]
    return cv2.StereoSGBM_create(
        minDisparity=0,
        numDisparities=SGBM["numDisparities"],
        blockSize=block,
        P1=8 * 3 * block * block,
        P2=32 * 3 * block * block,
        mode=getattr(cv2, "STEREO_SGBM_" + mode),
    )


def scaled_size(factor: float) -> tuple[int, int]:
    """(width, height) of 1920x1080 with ``factor`` times its pixels (aspect kept)."""
    s = math.sqrt(factor)
    return int(round(1920 * s)), int(round(1080 * s))


def _pair(seed: int, size=(1920, 1080)):
    from pipeline.synthetic import SceneConfig, generate_pair

    return generate_pair(seed, SceneConfig(image_size=size))


def time_pairs(pairs, rounds: int, warmup: int = 1):
    """Pipeline timings and SGBM times per pair, alternating within each round.

    Returns ``{seed: {"stages": [timings dict per run], "stage_cpu": [cpu_seconds dict per run],
    "sgbm": [s per run], "cpu": [pipeline CPU s per run], "sgbm_cpu": [...],
    "sgbm3_cpu": [SGBM_3WAY CPU s], "dmax": int, "candidates": 2D candidates,
    "growth_steps": accepted growth steps}}``
    (CPU: this process's, all threads).
    """
    from pipeline.parameters import Parameters
    from pipeline.run import run_pipeline

    params = Parameters()
    matcher, three_way = sgbm_matcher(), sgbm_matcher("MODE_SGBM_3WAY")
    out = {
        seed: {
            "stages": [],
            "stage_cpu": [],
            "sgbm": [],
            "cpu": [],
            "sgbm_cpu": [],
            "sgbm3_cpu": [],
            "dmax": 0,
            "candidates": 0,
            "growth_steps": 0,
        }
        for seed in pairs
    }
    for r in range(warmup + rounds):
        for seed, pair in pairs.items():
            cpu = time.process_time()
            result = run_pipeline(
                pair.left_rgb, pair.right_rgb, pair.calibration, params, rectified=True
            )
            cpu = time.process_time() - cpu
            start, sgbm_cpu = time.perf_counter(), time.process_time()
            matcher.compute(pair.left_rgb, pair.right_rgb)
            sgbm, sgbm_cpu = time.perf_counter() - start, time.process_time() - sgbm_cpu
            sgbm3_cpu = time.process_time()
            three_way.compute(pair.left_rgb, pair.right_rgb)
            sgbm3_cpu = time.process_time() - sgbm3_cpu
            out[seed]["dmax"] = int(result.depth.max_disparity)
            out[seed]["candidates"] = len(result.detection_2d.candidates)
            out[seed]["growth_steps"] = sum(len(r.steps) for r in result.growing.records)
            if r >= warmup:
                out[seed]["stages"].append(dict(result.timings))
                out[seed]["stage_cpu"].append(dict(result.cpu_seconds))
                for key, value in (
                    ("sgbm", sgbm),
                    ("cpu", cpu),
                    ("sgbm_cpu", sgbm_cpu),
                    ("sgbm3_cpu", sgbm3_cpu),
                ):
                    out[seed][key].append(value)
    return out


def _median_stage(runs: list[dict], stage: str) -> float:
    return statistics.median(t.get(stage, math.nan) for t in runs)


def speed_rows(timed: dict, stages: tuple[str, ...]) -> list[dict]:
    """One row per stage (median seconds per pair), SGBM, their ratio, CPU times and their ratio."""
    seeds = list(timed)
    med = {
        key: {s: statistics.median(timed[s][key]) for s in seeds}
        for key in ("sgbm", "cpu", "sgbm_cpu", "sgbm3_cpu")
    }
    totals = {s: _median_stage(timed[s]["stages"], "total") for s in seeds}
    mean_total = statistics.mean(totals.values())

    def row(item, values, mean=None, note=""):
        return {
            "section": SECTION,
            "item": item,
            **{f"seed {s}": values[s] for s in seeds},
            "mean": statistics.mean(values.values()) if mean is None else mean,
            "note": note,
        }

    rows = []
    cpu_total = statistics.mean(_median_stage(timed[s]["stage_cpu"], "total") for s in seeds)
    for stage in stages + ("outputs", "total"):
        per = {s: _median_stage(timed[s]["stages"], stage) for s in seeds}
        cpu = statistics.mean(_median_stage(timed[s]["stage_cpu"], stage) for s in seeds)
        rows.append(
            {
                **row(
                    f"{stage} s",
                    per,
                    note=f"{statistics.mean(per.values()) / mean_total:.0%} of total",
                ),
                "CPU s (mean)": cpu,
                "CPU share": f"{cpu / cpu_total:.0%}",
            }
        )
    rows.append(row("StereoSGBM s (64 disp, block 5, MODE_SGBM)", med["sgbm"]))
    overall = sum(totals.values()) / sum(med["sgbm"].values())
    rows.append(
        row(
            "ratio pipeline / SGBM",
            {s: totals[s] / med["sgbm"][s] for s in seeds},
            overall,
            "meets the target <= 1.0" if overall <= TARGET_RATIO else "above the target 1.0",
        )
    )
    rows.append(row("pipeline CPU s (all threads)", med["cpu"]))
    rows.append(row("StereoSGBM CPU s", med["sgbm_cpu"]))
    rows.append(
        row(
            "ratio pipeline / SGBM, CPU time",
            {s: med["cpu"][s] / med["sgbm_cpu"][s] for s in seeds},
            sum(med["cpu"].values()) / sum(med["sgbm_cpu"].values()),
            "less sensitive to machine load",
        )
    )
    rows.append(row("StereoSGBM_3WAY CPU s", med["sgbm3_cpu"]))
    rows.append(
        row(
            "ratio pipeline / SGBM_3WAY, CPU time",
            {s: med["cpu"][s] / med["sgbm3_cpu"][s] for s in seeds},
            sum(med["cpu"].values()) / sum(med["sgbm3_cpu"].values()),
        )
    )
    rows.append(
        row(
            "max disparity px",
            {s: timed[s]["dmax"] for s in seeds},
            note=f"medians of {len(timed[seeds[0]]['sgbm'])} runs after 1 warm-up; "
            "dissertation: about 100 s a pair",
        )
    )
    return rows


def exponent(pixels, times) -> float:
    """k of time ~ pixels^k by least squares on log-log."""
    x, y = np.log(np.asarray(pixels, float)), np.log(np.asarray(times, float))
    return float(np.polyfit(x, y, 1)[0])


def verdict(k: float) -> str:
    lo, hi = LINEAR_EXPONENT
    if lo <= k <= hi:
        return "linear"
    return "superlinear" if k > hi else "sublinear"


# --------------------------------------------------------------------------- memory (child process)
def _save_pair(pair, folder: Path) -> None:
    np.save(folder / "left.npy", pair.left_rgb)
    np.save(folder / "right.npy", pair.right_rgb)
    c = pair.calibration
    (folder / "rig.json").write_text(
        json.dumps(
            {
                "size": list(c.image_size),
                "focal": c.focal_px,
                "baseline": c.baseline,
                "unit": c.unit,
                "cx": float(-c.Q[0, 3]),
                "cy": float(-c.Q[1, 3]),
            }
        )
    )


def _status_kib(field: str) -> int | None:
    """A ``VmRSS``/``VmHWM`` figure of this process in KiB (Linux ``/proc/self/status``), None
    elsewhere."""
    try:
        text = Path("/proc/self/status").read_text()
    except OSError:
        return None
    match = re.search(rf"^{field}:\s+(\d+) kB", text, re.M)
    return int(match.group(1)) if match else None


def _reset_peak_rss() -> bool:
    """Reset the kernel's peak-RSS mark (``VmHWM``) to the current RSS (Linux >= 4.0)."""
    try:
        Path("/proc/self/clear_refs").write_text("5")
        return True
    except OSError:
        return False


def _memory_child(folder: str) -> None:
    """Run in a fresh interpreter: the peak RSS of one pipeline run.

    ``ru_maxrss`` is kept across fork and exec (it starts at the parent's
    RSS), so the peak is read from ``VmHWM``, reset just before the run;
    ``ru_maxrss`` is the fallback where ``/proc`` is absent.
    """
    import resource

    from pipeline.calibration import StereoCalibration
    from pipeline.parameters import Parameters
    from pipeline.run import run_pipeline

    folder = Path(folder)
    left, right = np.load(folder / "left.npy"), np.load(folder / "right.npy")
    rig = json.loads((folder / "rig.json").read_text())
    calib = StereoCalibration.ideal(
        tuple(rig["size"]), rig["focal"], rig["baseline"], rig["cx"], rig["cy"], rig["unit"]
    )
    before = _status_kib("VmRSS")
    if before is None or not _reset_peak_rss():
        before = resource.getrusage(resource.RUSAGE_SELF).ru_maxrss
    run_pipeline(left, right, calib, Parameters(), rectified=True)
    peak = _status_kib("VmHWM") or resource.getrusage(resource.RUSAGE_SELF).ru_maxrss
    print(json.dumps({"rss_before_kib": before, "rss_peak_kib": peak}))


def child_memory(pair) -> dict:
    """Peak memory of one pipeline run on ``pair`` in a child process (see
    :func:`_memory_child`)."""
    with tempfile.TemporaryDirectory(prefix="catenary-bench-") as tmp:
        _save_pair(pair, Path(tmp))
        done = subprocess.run(
            [sys.executable, str(Path(__file__).resolve()), "--memory-child", tmp],
            capture_output=True,
            text=True,
            cwd=str(REPO),
        )
    if done.returncode != 0:
        raise RuntimeError(f"memory child failed: {done.stderr.strip()[-500:]}")
    return json.loads(done.stdout.strip().splitlines()[-1])


def scale_rows(base_pair, base_timed: dict, stages: tuple[str, ...]) -> list[dict]:
    """Total time, SGBM time and peak memory of one scene at each of :data:`SCALES`, and the
    exponents k.

    1x reuses the main section's timings of that pair; the other sizes run
    without a warm-up (the process is warm by then). The exponents come
    from CPU times (each stage's ``PipelineResult.cpu_seconds``, SGBM's in
    the same run) and, for the total, wall time too. Depth tiles that a
    later stage reads first are that stage's time (pipeline.depth_tiles.DepthMaps).
    """
    from pipeline.parameters import Parameters
    from pipeline.run import run_pipeline

    measured = []
    for factor in SCALES:
        size = scaled_size(factor)
        if factor == 1.0:
            pair, timed = base_pair, base_timed
            traced = peak_memory_mb(
                lambda pair=pair: run_pipeline(
                    pair.left_rgb, pair.right_rgb, pair.calibration, Parameters(), rectified=True
                )
            )
        else:
            pair = _pair(SCALE_SEED, size)
            timed = time_pairs({SCALE_SEED: pair}, repeats(), warmup=0)[SCALE_SEED]
            traced = None
        measured.append((factor, size, timed, child_memory(pair), traced))
    pixels = [size[0] * size[1] for _, size, *_ in measured]
    per_stage = {
        stage: [_median_stage(m[2]["stages"], stage) for m in measured]
        for stage in stages + ("total",)
    }
    totals, depth = per_stage["total"], per_stage["depth"]
    sgbm = [statistics.median(m[2]["sgbm"]) for m in measured]
    base = SCALES.index(1.0)
    rows = []
    for i, (factor, size, timed, memory, traced) in enumerate(measured):
        rows.append(
            {
                "section": SCALE_SECTION,
                "scale": f"{factor:g}x",
                "size": f"{size[0]}x{size[1]}",
                "max disparity": timed["dmax"],
                "2D candidates": timed["candidates"],
                "growth steps": timed["growth_steps"],
                "total s": totals[i],
                "per pixel vs 1x": (totals[i] / pixels[i]) / (totals[base] / pixels[base]),
                "depth s": depth[i],
                "SGBM s": sgbm[i],
                "ratio": totals[i] / sgbm[i],
                "peak RSS MiB": memory["rss_peak_kib"] / 1024.0,
                "RSS growth MiB": (memory["rss_peak_kib"] - memory["rss_before_kib"]) / 1024.0,
                "tracemalloc peak MiB": traced,
                "runs": len(timed["sgbm"]),
            }
        )
    cpu = {
        stage: [_median_stage(m[2]["stage_cpu"], stage) for m in measured]
        for stage in stages + ("outputs", "total")
    }
    steps = [max(m[2]["growth_steps"], 1) for m in measured]
    measures = (
        [("pipeline total, CPU", cpu["total"]), ("pipeline total, wall", totals)]
        + [(f"{stage}, CPU", cpu[stage]) for stage in stages + ("outputs",)]
        + [(PER_STEP, [t / n for t, n in zip(cpu["growing"], steps, strict=True)])]
        + [("StereoSGBM, CPU (same run)", [statistics.median(m[2]["sgbm_cpu"]) for m in measured])]
    )
    for quantity, times in measures:
        if not min(times) > 0:
            continue
        k = exponent(pixels, times)
        rows.append(
            {
                "section": LINEARITY_SECTION,
                "time of": quantity,
                "k in time ~ pixels^k": k,
                "verdict": verdict(k),
            }
        )
    return rows


def memory_4k_rows() -> list[dict]:
    """Peak RSS of one pipeline run on a generated 4K pair (child process; reported, no target)."""
    memory = child_memory(_pair(SCALE_SEED, SIZE_4K))
    return [
        {
            "section": SCALE_SECTION,
            "scale": "4K",
            "size": f"{SIZE_4K[0]}x{SIZE_4K[1]}",
            "peak RSS MiB": memory["rss_peak_kib"] / 1024.0,
            "RSS growth MiB": (memory["rss_peak_kib"] - memory["rss_before_kib"]) / 1024.0,
            "runs": 1,
        }
    ]


# ----------------------------------------------------------------------------- batch
def _detect_help() -> str:
    done = subprocess.run(
        [sys.executable, "-m", "gui.cli.main", "detect", "--help"],
        capture_output=True,
        text=True,
        cwd=str(REPO),
    )
    return done.stdout if done.returncode == 0 else ""


def _children_cpu() -> float:
    import resource

    usage = resource.getrusage(resource.RUSAGE_CHILDREN)
    return usage.ru_utime + usage.ru_stime


def batch_rows() -> list[dict]:
    try:
        from annotations.sample import write_synthetic_project
        from pipeline.synthetic import SceneConfig
    except ImportError as exc:
        return skipped(BATCH_SECTION, f"needs annotations.sample.write_synthetic_project: {exc}")
    text = _detect_help()
    if not all(option in text for option in ("--project", "--all", "--workers")):
        return skipped(
            BATCH_SECTION, "`catenary detect --project DIR --all --workers N` is not built yet"
        )
    rows = []
    with tempfile.TemporaryDirectory(prefix="catenary-bench-batch-") as tmp:
        source = Path(tmp) / "source"
        write_synthetic_project(source, BATCH_SEEDS, SceneConfig(), name="bench")
        times, cpu = {}, {}
        for workers in BATCH_WORKERS:
            runs = []
            for r in range(batch_repeats()):
                project = Path(tmp) / f"w{workers}_{r}"
                shutil.copytree(source, project)
                start, cpu_start = time.perf_counter(), _children_cpu()
                done = subprocess.run(
                    [
                        sys.executable,
                        "-m",
                        "gui.cli.main",
                        "detect",
                        "--project",
                        str(project),
                        "--all",
                        "--workers",
                        str(workers),
                    ],
                    capture_output=True,
                    text=True,
                    cwd=str(REPO),
                )
                wall, cpu_s = time.perf_counter() - start, _children_cpu() - cpu_start
                # the workers fork from a server that is not the command's child: their CPU is in
                # the command's own count of the batch (all its processes), not in ours
                said = re.search(r"([0-9.]+) s CPU", done.stdout)
                runs.append((wall, max(cpu_s, float(said.group(1))) if said else cpu_s))
                if done.returncode != 0:
                    return skipped(
                        BATCH_SECTION,
                        f"`catenary detect --project --all --workers {workers}` failed "
                        f"(exit {done.returncode}): {done.stderr.strip().splitlines()[-1:]}",
                    )
                shutil.rmtree(project, ignore_errors=True)
            times[workers] = statistics.median(t for t, _ in runs)
            cpu[workers] = statistics.median(c for _, c in runs)
        for workers in BATCH_WORKERS:
            rows.append(
                {
                    "section": BATCH_SECTION,
                    "workers": workers,
                    "pairs": len(BATCH_SEEDS),
                    "wall s": times[workers],
                    "s per pair": times[workers] / len(BATCH_SEEDS),
                    "speed-up vs 1": times[BATCH_WORKERS[0]] / times[workers],
                    "CPU s (all processes)": cpu[workers],
                    "CPU / wall": cpu[workers] / times[workers],
                    "runs": batch_repeats(),
                }
            )
    return rows


# ----------------------------------------------------------------------------- targets
def target_rows(rows: list[dict], stages: tuple[str, ...]) -> list[dict]:
    """One row per target of issue 15: the measured value (from ``rows``), the limit and "met" /
    "not met".

    Targets whose measurement is missing (a skipped section) get no row.
    """
    out = []

    def find(section, **match):
        return next(
            (
                r
                for r in rows
                if r.get("section") == section and all(r.get(k) == v for k, v in match.items())
            ),
            None,
        )

    def add(target, value, limit, met, note=""):
        verdict = "" if met is None else ("met" if met else "not met")
        out.append(
            {
                "section": TARGET_SECTION,
                "target": target,
                "measured": value,
                "limit": limit,
                "verdict": verdict,
                "note": note,
            }
        )

    for item, target, note in (
        ("ratio pipeline / SGBM, CPU time", "pipeline / SGBM, CPU time", ""),
        ("ratio pipeline / SGBM", "pipeline / SGBM, wall time", "the machine's load shows"),
        ("ratio pipeline / SGBM_3WAY, CPU time", "pipeline / SGBM_3WAY, CPU time", "stretch"),
    ):
        row = find(SECTION, item=item)
        if row is not None:
            add(target, row["mean"], f"<= {TARGET_RATIO:g}", row["mean"] <= TARGET_RATIO, note)
    stage_s = {
        stage: row["mean"]
        for stage in stages
        if (row := find(SECTION, item=f"{stage} s")) is not None
    }
    if stage_s:
        slowest = max(stage_s, key=stage_s.get)
        add(
            "slowest stage, wall s at 1080p",
            stage_s[slowest],
            f"< {TARGET_STAGE_S:g}",
            stage_s[slowest] < TARGET_STAGE_S,
            f"stretch; {slowest}",
        )
    for row in rows:
        if (
            row.get("section") == LINEARITY_SECTION
            and not row["time of"].startswith("StereoSGBM")
            and not row["time of"].endswith("wall")
            and row["time of"] != PER_STEP
        ):
            k = row["k in time ~ pixels^k"]
            add(
                f"k of {row['time of']} (time ~ pixels^k)",
                k,
                f"<= {TARGET_EXPONENT:g}",
                k <= TARGET_EXPONENT,
                "0.5x / 1x / 2x pixels",
            )
    row = find(SCALE_SECTION, scale="1x")
    if row is not None:
        mib = row["peak RSS MiB"]
        add("peak RSS at 1080p, MiB", mib, f"< {TARGET_PEAK_MIB:g}", mib < TARGET_PEAK_MIB)
    row = find(SCALE_SECTION, scale="4K")
    if row is not None:
        add("peak RSS at 4K, MiB", row["peak RSS MiB"], "", None, "reported, no target")
    row = find(BATCH_SECTION, workers=2)
    if row is not None:
        add(
            "2 workers over 1 on a batch, speed-up",
            row["speed-up vs 1"],
            f">= {TARGET_SPEEDUP:g}",
            row["speed-up vs 1"] >= TARGET_SPEEDUP,
            f"{row['CPU / wall']:.2f} CPU s per wall s (idle 2 cores: 2)",
        )
    return out


# ----------------------------------------------------------------------------- entry
def run() -> list[dict]:
    try:
        from pipeline.run import STAGES, run_pipeline  # noqa: F401
        from pipeline.synthetic import generate_pair  # noqa: F401
    except ImportError as exc:
        return (
            skipped(
                SECTION,
                f"needs pipeline.run.run_pipeline and pipeline.synthetic.generate_pair: {exc}",
            )
            + skipped(SCALE_SECTION, "needs the pipeline")
            + batch_rows()
        )
    pairs = {seed: _pair(seed) for seed in SEEDS}
    timed = time_pairs(pairs, repeats())
    rows = speed_rows(timed, tuple(STAGES))
    rows += scale_rows(pairs[SCALE_SEED], timed[SCALE_SEED], tuple(STAGES))
    rows += memory_4k_rows()
    rows += batch_rows()
    return rows + target_rows(rows, tuple(STAGES))


if __name__ == "__main__" and len(sys.argv) == 3 and sys.argv[1] == "--memory-child":
    _memory_child(sys.argv[2])
