"""`catenary bench`: speed and accuracy against references measured in the same run.

Runs the benchmark modules ``tests/benchmarks/bench_*.py`` of a source
checkout (each exposes ``run() -> list[dict]``: one dict a table row with a
``section`` key), prints one table per section and writes all rows as JSON.
A module whose data is absent returns a row with a ``skipped`` message.
"""

from __future__ import annotations

import importlib.util
import platform
import sys
import time
from pathlib import Path

from pipeline.errors import InputError
from pipeline.fileio import atomic_write_json

HELP = "measure speed and accuracy against references (prints a table, writes JSON)"
CHECKOUT = Path(__file__).resolve().parents[3]
BENCH_DIR = CHECKOUT / "tests" / "benchmarks"


def add_arguments(parser):
    parser.add_argument(
        "--only",
        nargs="*",
        metavar="NAME",
        help="run only these benchmark modules (e.g. speed stereo)",
    )
    parser.add_argument(
        "--out",
        type=Path,
        default=Path("bench-results/bench.json"),
        help="JSON file for all rows (default: %(default)s)",
    )
    parser.add_argument("--list", action="store_true", help="list the benchmark modules and exit")


def _modules():
    if not ((CHECKOUT / "pyproject.toml").is_file() and BENCH_DIR.is_dir()):
        raise InputError(
            f"benchmarks need a source checkout of catenary (tests/benchmarks/ beside gui/); "
            f"this copy is installed in {CHECKOUT}"
        )
    return sorted(BENCH_DIR.glob("bench_*.py"))


def _load(path: Path):
    spec = importlib.util.spec_from_file_location(f"catenary_bench_{path.stem}", path)
    if spec is None or spec.loader is None:
        raise InputError(f"{path}: not a Python module that can be loaded")
    module = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(module)
    return module


def format_table(rows: list[dict]) -> str:
    """Rows grouped by section, columns in first-seen order, numbers to 4 significant digits."""
    out = []
    sections: dict[str, list[dict]] = {}
    for row in rows:
        sections.setdefault(str(row.get("section", "")), []).append(row)
    for section, items in sections.items():
        columns = []
        for row in items:
            columns += [k for k in row if k != "section" and k not in columns]

        def cell(v):
            if isinstance(v, float):
                return f"{v:.4g}"
            return "" if v is None else str(v)

        table = [columns] + [[cell(r.get(c)) for c in columns] for r in items]
        widths = [max(len(line[i]) for line in table) for i in range(len(columns))]
        out.append(f"== {section}")
        for i, line in enumerate(table):
            out.append("  ".join(v.ljust(w) for v, w in zip(line, widths, strict=True)).rstrip())
            if i == 0:
                out.append("  ".join("-" * w for w in widths))
        out.append("")
    return "\n".join(out)


def run(args) -> int:
    modules = _modules()
    if args.list:
        for path in modules:
            print(path.stem.removeprefix("bench_"))
        return 0
    if args.only:
        wanted = {f"bench_{name}" for name in args.only}
        unknown = wanted - {p.stem for p in modules}
        if unknown:
            raise InputError(
                f"no such benchmark: {', '.join(sorted(n.removeprefix('bench_') for n in unknown))}"
            )
        modules = [p for p in modules if p.stem in wanted]
    rows: list[dict] = []
    for path in modules:
        name = path.stem.removeprefix("bench_")
        print(f"bench: running {name} ...", file=sys.stderr, flush=True)
        started = time.perf_counter()
        try:
            module_rows = _load(path).run()
        except Exception as exc:  # one broken module must not lose the other sections
            module_rows = [{"section": name, "failed": f"{type(exc).__name__}: {exc}"}]
        print(
            f"bench: {name} took {time.perf_counter() - started:.1f} s", file=sys.stderr, flush=True
        )
        print(format_table(module_rows), flush=True)
        rows += module_rows
    atomic_write_json(
        args.out,
        {
            "format": "catenary.bench",
            "version": 1,
            "machine": {
                "python": platform.python_version(),
                "cpus": _cpus(),
                "platform": platform.platform(),
            },
            "rows": rows,
        },
    )
    print(f"bench: wrote {args.out}", file=sys.stderr)
    return 0


def _cpus() -> int:
    import os

    return len(os.sched_getaffinity(0)) if hasattr(os, "sched_getaffinity") else os.cpu_count() or 1
