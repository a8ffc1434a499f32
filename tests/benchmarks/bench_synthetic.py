"""Render time of synthetic pairs (issue target: a 1080p pair in under 3 s on the 2-core machine).

Per image size: median wall time and CPU time of ``generate_pair`` over the
same seeds (after one warm-up), and the slowest seed. CPU time counts both
rendering threads, so on an idle 2-core machine the wall time is about half
of it; on a shared machine the wall time says more about the neighbours.
"""

from __future__ import annotations

import os
import statistics
import time

SECTION = "synthetic: render time per pair"
SEEDS = (0, 2, 7, 10, 16)


def run() -> list[dict]:
    from pipeline.synthetic import SceneConfig, generate_pair

    repeats = max(1, int(os.environ.get("CATENARY_BENCH_REPEATS", "1")))
    generate_pair(SEEDS[0], SceneConfig(image_size=(640, 360)))  # warm-up: imports, ray caches
    rows = []
    for size in ((640, 360), (1920, 1080)):
        walls, cpus = [], []
        for seed in SEEDS:
            for _ in range(repeats):
                wall, cpu = time.perf_counter(), time.process_time()
                generate_pair(seed, SceneConfig(image_size=size))
                walls.append(time.perf_counter() - wall)
                cpus.append(time.process_time() - cpu)
        rows.append(
            {
                "section": SECTION,
                "item": f"{size[0]}x{size[1]}",
                "pairs": len(walls),
                "median wall s": round(statistics.median(walls), 2),
                "max wall s": round(max(walls), 2),
                "median CPU s": round(statistics.median(cpus), 2),
                "max CPU s": round(max(cpus), 2),
                "target": "< 3 s wall" if size == (1920, 1080) else "",
            }
        )
    return rows
