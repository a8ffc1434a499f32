"""Chapter 4's tables as rows (TABLE 3 and TABLE 5 per stage, every stage of every image) and the
per-stage summary as text: what the report's CSV files and page, and ``catenary evaluate``, show."""

from __future__ import annotations

import csv
import io
import math
from collections.abc import Sequence

from .run_records import stage_slug
from .run_scoring import Evaluation


def csv_text(rows: Sequence[Sequence]) -> str:
    """``rows`` as CSV text (one line each, ``\\n`` endings)."""
    buffer = io.StringIO()
    writer = csv.writer(buffer, lineterminator="\n")
    writer.writerows(rows)
    return buffer.getvalue()


def fmt(value, digits: int = 3) -> str:
    """A table cell: floats to ``digits`` places, a missing or infinite value as "-"."""
    if value is None or (isinstance(value, float) and not math.isfinite(value)):
        return "-"
    if isinstance(value, float):
        return f"{value:.{digits}f}"
    return str(value)


def table_rows(evaluation: Evaluation, stage_index: int) -> list[list]:
    """TABLE 3 (first stage) or TABLE 5 (later stages) rows, header first."""
    if stage_index == 0:
        rows: list[list] = [["Image pair", "P", "TP", "FP"]]
        rows += [
            [e.pair_id, c.P, c.TP, c.FP] for e in evaluation.evaluations for c in [e.counts[0]]
        ]
        return rows
    rows = [["Image pair", "P", "N", "TP", "FP", "TN"]]
    rows += [
        [e.pair_id, c.P, c.N, c.TP, c.FP, c.TN]
        for e in evaluation.evaluations
        for c in [e.counts[stage_index]]
    ]
    return rows


def per_image_rows(evaluation: Evaluation) -> list[list]:
    rows: list[list] = [
        [
            "Image pair",
            "stage",
            "P",
            "TP",
            "FN",
            "FP",
            "N",
            "TN",
            "pixel precision",
            "pixel recall",
            "pixel F",
        ]
    ]
    for e in evaluation.evaluations:
        for c, p in zip(e.counts, e.pixels, strict=True):
            rows.append(
                [
                    e.pair_id,
                    c.stage,
                    c.P,
                    c.TP,
                    c.FN,
                    c.FP,
                    fmt(c.N),
                    fmt(c.TN),
                    fmt(p.precision, 4),
                    fmt(p.recall, 4),
                    fmt(p.f_measure, 4),
                ]
            )
    return rows


def format_summary(evaluation: Evaluation) -> str:
    """The per-stage summary as a text table (what ``catenary evaluate`` and ``demo`` print)."""
    head = [
        "stage",
        "images",
        "P",
        "TP",
        "FP",
        "N",
        "TN",
        "TPR",
        "FPPI",
        "FPPEL",
        "FPR",
        "accuracy",
        "pixel F",
    ]
    rows = [head]
    for s in evaluation.summaries:
        rows.append(
            [
                s.stage,
                str(s.images),
                str(s.P),
                str(s.TP),
                str(s.FP),
                fmt(s.N),
                fmt(s.TN),
                fmt(s.TPR),
                fmt(s.FPPI, 2),
                fmt(s.FPPEL, 2),
                fmt(s.FPR),
                fmt(s.accuracy),
                fmt(s.pixel_f),
            ]
        )
    widths = [max(len(r[i]) for r in rows) for i in range(len(head))]
    lines = [evaluation.title]
    for k, r in enumerate(rows):
        lines.append(
            "  ".join(v.ljust(widths[i]) if i == 0 else v.rjust(widths[i]) for i, v in enumerate(r))
        )
        if k == 0:
            lines.append("  ".join("-" * w for w in widths))
    if evaluation.skipped:
        lines.append("skipped: " + ", ".join(f"{p} ({w})" for p, w in evaluation.skipped))
    return "\n".join(lines)


def table_file(stage_index: int, stage: str) -> str:
    """The CSV file of a stage's table: TABLE 3 for the first stage, TABLE 5 for the others."""
    return f"{'table3' if stage_index == 0 else 'table5'}_{stage_slug(stage)}.csv"
