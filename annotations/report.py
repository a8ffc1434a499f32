"""The evaluation report folder: chapter 4's tables, confusion matrices and per-pair pictures.

The report is written into a temporary folder beside its place and swapped
in whole when complete, so a killed ``evaluate`` never leaves a page mixing
two runs (the earlier report stays until the new one is ready). Files::

    index.html                  the page to read: summaries, TABLE 6, per-image tables, confusion
                                matrices, what lost each missed line, thumbnails
    summary.json                format "catenary.evaluation": settings, per-stage sums and rates,
                                TABLE 6, per-pair counts, line fates and false-positive traces
    table3_2d_detection.csv     TABLE 3 layout: Image pair, P, TP, FP
    table5_<stage>.csv          TABLE 5 layout for each later stage: Image pair, P, N, TP, FP, TN
    per_image.csv               every stage of every image, with FN and pixel precision / recall / F
    attribution.csv             each true line: detected in which stages, lost at which, why
    false_positives.csv         each 2D false positive: stages survived, removed at, by which test
    made_false.csv              later-stage false positives made from once correct segments
    confusion.png               TABLE 4 confusion matrix of every stage side by side
    confusion_<stage>.png       one stage's confusion matrix
    thumbnails/<pair>_<stage>.png   the left image: TP lines green, FP red, missed (FN) truth blue
"""

from __future__ import annotations

import csv
import io
import json
import math
import os
import re
import shutil
from collections.abc import Sequence
from pathlib import Path

import cv2
import jinja2
import numpy as np
from markupsafe import Markup

from pipeline.errors import InputError
from pipeline.fileio import (
    atomic_write_image,
    atomic_write_json,
    atomic_write_text,
    fsync_folder,
    remove_stale_temps,
    temp_file_for,
)
from pipeline.locations import resource
from pipeline.progress import report as report_progress

from .depth_scoring import LineDepthError, depth_stats, pair_rows, report_extras
from .explanations import KIND_WORDS, fn_text, fp_text
from .matching import PixelScore
from .metrics import PairEvaluation, PairRun, StageSummary
from .records import saving
from .run_records import stage_slug
from .run_scoring import Evaluation, PairSource

EVALUATION_FORMAT = "catenary.evaluation"
EVALUATION_VERSION = 1
TP_COLOUR = (0, 200, 0)
FP_COLOUR = (230, 0, 0)
FN_COLOUR = (0, 90, 255)
THUMBNAIL_WIDTH = 480
DepthScores = tuple[Sequence[LineDepthError], Sequence[tuple[str, str]]]
"""What :func:`annotations.depth_scoring.depth_errors` returns: errors, (pair, why) not scored."""
PIXEL_METHOD_NOTES = {
    "bipartite": ": detected and true line pixels matched one to one",
    "bsds": ": the boundaries of the detected lines (their borders) and of "
    "the truth, thinned to 1 px as the BSDS boundary benchmark "
    "thins, matched one to one; pixel counts are boundary pixels",
    "distance": ": a pixel is matched when the other map has a pixel within the tolerance",
}


def _num(value: float | None) -> float | None:
    return (
        None if value is None or (isinstance(value, float) and not math.isfinite(value)) else value
    )


def _pixel_json(p: PixelScore | None) -> dict | None:
    if p is None:
        return None
    return {
        "precision": _num(p.precision),
        "recall": _num(p.recall),
        "f_measure": _num(p.f_measure),
        "detected_px": p.detected,
        "matched_detected_px": p.matched_detected,
        "truth_px": p.truth,
        "matched_truth_px": p.matched_truth,
        "max_dist_px": p.max_dist_px,
        "method": p.method,
    }


def _summary_json(s: StageSummary) -> dict:
    return {
        "stage": s.stage,
        "images": s.images,
        "P": s.P,
        "TP": s.TP,
        "FN": s.FN,
        "FP": s.FP,
        "N": s.N,
        "TN": s.TN,
        "TPR": _num(s.TPR),
        "FPPI": _num(s.FPPI),
        "FPPEL": _num(s.FPPEL),
        "FPR": _num(s.FPR),
        "accuracy": _num(s.accuracy),
        "pixel": _pixel_json(s.pixel),
    }


def _depth_json(depth: DepthScores) -> dict:
    """summary.json's ``depth``: the numbers of depth_lines.csv and depth_pairs.csv, unrounded."""
    errors, skipped = depth
    by_pair: dict[str, list] = {}
    for err in errors:
        by_pair.setdefault(err.pair_id, []).append(err)
    pairs = [
        {
            "pair": pair_id,
            "lines": len(mine),
            **depth_stats(
                np.concatenate([m.error_m for m in mine]),
                np.concatenate([m.true_depth_m for m in mine]),
            ),
        }
        for pair_id, mine in by_pair.items()
    ]
    lines = [
        {"pair": err.pair_id, "detection": err.detection_id, "line": err.line_id, **err.stats()}
        for err in errors
    ]
    return {
        "files": [name for name, _ in report_extras(errors)],
        "pairs": pairs,
        "lines": lines,
        "skipped": [{"pair": p, "why": w} for p, w in skipped],
    }


def evaluation_json(evaluation: Evaluation, depth: DepthScores | None = None) -> dict:
    """The summary document (``summary.json``); ``depth`` adds the depth errors (stereo truth)."""
    pairs = []
    for e in evaluation.evaluations:
        pairs.append(
            {
                "pair": e.pair_id,
                "stages": [
                    {
                        "stage": c.stage,
                        "P": c.P,
                        "TP": c.TP,
                        "FN": c.FN,
                        "FP": c.FP,
                        "N": c.N,
                        "TN": c.TN,
                        "removed_correct": c.removed_correct,
                        "pixel": _pixel_json(p),
                        "detections": [
                            {
                                "id": m.id,
                                "source_ids": list(m.source_ids),
                                "pixels": m.n_pixels,
                                "on_truth": m.on_truth,
                                "line": m.line_id,
                            }
                            for m in s.matches
                        ],
                    }
                    for c, p, s in zip(e.counts, e.pixels, e.scores, strict=True)
                ],
                "lines": [
                    {
                        "id": f.line_id,
                        "detected_in": list(f.detected_in),
                        "lost_at": f.lost_at,
                        "reason": f.reason,
                        "tests": list(f.tests),
                    }
                    for f in e.line_fates
                ],
                "false_positives": [
                    {
                        "candidate": t.candidate_id,
                        "on_truth": t.on_truth,
                        "survived": list(t.survived),
                        "removed_at": t.removed_at,
                        "removed_by": list(t.removed_by),
                    }
                    for t in e.false_positives
                ],
                "made_false": [
                    {
                        "stage": m.stage,
                        "line": m.line_id,
                        "source_ids": list(m.source_ids),
                        "on_truth": m.on_truth,
                    }
                    for m in e.made_false
                ],
            }
        )
    doc = {
        "format": EVALUATION_FORMAT,
        "version": EVALUATION_VERSION,
        "title": evaluation.title,
        "settings": evaluation.settings,
        "stages": [_summary_json(s) for s in evaluation.summaries],
        "table6": [
            {
                "stage": c.stage,
                "FPPI_2D": _num(c.fppi_first),
                "FPPI": _num(c.fppi),
                "FPPI_ratio": _num(c.fppi_ratio),
                "FPPEL_2D": _num(c.fppel_first),
                "FPPEL": _num(c.fppel),
                "FPPEL_ratio": _num(c.fppel_ratio),
            }
            for c in evaluation.comparisons
        ],
        "pairs": pairs,
        "skipped": [{"pair": p, "why": w} for p, w in evaluation.skipped],
    }
    if depth is not None:
        doc["depth"] = _depth_json(depth)
    return doc


def _csv(rows: Sequence[Sequence]) -> str:
    buffer = io.StringIO()
    writer = csv.writer(buffer, lineterminator="\n")
    writer.writerows(rows)
    return buffer.getvalue()


def _fmt(value, digits: int = 3) -> str:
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
                    _fmt(c.N),
                    _fmt(c.TN),
                    _fmt(p.precision, 4),
                    _fmt(p.recall, 4),
                    _fmt(p.f_measure, 4),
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
                _fmt(s.N),
                _fmt(s.TN),
                _fmt(s.TPR),
                _fmt(s.FPPI, 2),
                _fmt(s.FPPEL, 2),
                _fmt(s.FPR),
                _fmt(s.accuracy),
                _fmt(s.pixel_f),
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


# ---------------------------------------------------------------------- pictures
def confusion_image(summary: StageSummary, size: int = 320) -> np.ndarray:
    """TABLE 4's confusion matrix of one stage (RGB): real class in columns, classification in
    rows."""
    cell = size // 2
    top, left = 56, 120
    img = np.full((top + 2 * cell + 10, left + 2 * cell + 10, 3), 255, np.uint8)
    values: list[list[int | None]] = [[summary.TP, summary.FP], [summary.FN, summary.TN]]
    finite = [v for row in values for v in row if v is not None]
    peak = max(finite + [1])
    font = cv2.FONT_HERSHEY_SIMPLEX
    cv2.putText(img, summary.stage, (8, 20), font, 0.55, (0, 0, 0), 1, cv2.LINE_AA)
    for j, text in enumerate(("line present", "line absent")):
        cv2.putText(
            img, text, (left + j * cell + 8, top - 10), font, 0.45, (0, 0, 0), 1, cv2.LINE_AA
        )
    for i, text in enumerate(("detected", "not detected")):
        cv2.putText(
            img, text, (6, top + i * cell + cell // 2 + 5), font, 0.45, (0, 0, 0), 1, cv2.LINE_AA
        )
    names = [["TP", "FP"], ["FN", "TN"]]
    for i in range(2):
        for j in range(2):
            v = values[i][j]
            good = i == j
            shade = 0.15 + 0.85 * (v / peak if v is not None else 0.0)
            base = np.array((40, 160, 40) if good else (200, 50, 50), float)
            colour = (
                tuple(int(c) for c in 255 - shade * (255 - base))
                if v is not None
                else (225, 225, 225)
            )
            y0, x0 = top + i * cell, left + j * cell
            cv2.rectangle(img, (x0, y0), (x0 + cell - 2, y0 + cell - 2), colour, -1)
            ink = (255, 255, 255) if shade > 0.6 and v is not None else (0, 0, 0)
            cv2.putText(img, names[i][j], (x0 + 8, y0 + 22), font, 0.5, ink, 1, cv2.LINE_AA)
            cv2.putText(
                img,
                "-" if v is None else str(v),
                (x0 + 10, y0 + cell // 2 + 12),
                font,
                0.9,
                ink,
                2,
                cv2.LINE_AA,
            )
    return img


def overlay_image(
    rgb: np.ndarray, evaluation: PairEvaluation, stage_index: int, truth_masks: dict, run: PairRun
) -> np.ndarray:
    """``rgb`` with this stage's correct detections green, false ones red and missed truth lines
    blue.

    Images wider than THUMBNAIL_WIDTH are reduced to it; the marks are widened
    by the reduction factor first so that thin lines stay visible.
    """
    out = rgb.copy() if rgb.ndim == 3 else np.repeat(rgb[..., None], 3, axis=2)
    h, w = out.shape[:2]
    score = evaluation.scores[stage_index]
    kind = np.zeros(
        h * w, np.uint8
    )  # 0 nothing, 1 missed truth, 2 false, 3 correct (drawn in this order)
    for k in score.missed_line_ids:
        kind[truth_masks[k].ravel()] = 1
    for match, detection in zip(score.matches, run.stages[stage_index].detections, strict=True):
        kind[detection.pixels] = np.maximum(kind[detection.pixels], 3 if match.correct else 2)
    kind = kind.reshape(h, w)
    scale = w / THUMBNAIL_WIDTH
    if scale > 1:
        size = int(np.ceil(scale))
        kind = cv2.dilate(kind, np.ones((size, size), np.uint8))  # max keeps the drawing order
    for value, colour in ((1, FN_COLOUR), (2, FP_COLOUR), (3, TP_COLOUR)):
        m = kind == value
        out[m] = (0.35 * out[m] + 0.65 * np.array(colour)).astype(np.uint8)
    if scale > 1:
        out = cv2.resize(
            out, (THUMBNAIL_WIDTH, max(1, round(h / scale))), interpolation=cv2.INTER_AREA
        )
    return out


# ---------------------------------------------------------------------- writing
def write_report(
    evaluation: Evaluation,
    folder: str | Path,
    pair_source: PairSource | None = None,
    progress=None,
    cancel=None,
    depth: DepthScores | None = None,
) -> Path:
    """Write the report folder (see the module notes); returns the path of ``index.html``.

    ``pair_source(pair_id) -> (left RGB, {line id: bool mask}, PairRun)`` gives
    what the thumbnails show (see annotations.run_scoring); without it there are none.
    ``depth``: :func:`annotations.depth_scoring.depth_errors`' ``(errors, skipped)``,
    written as depth_lines.csv and depth_pairs.csv, summarised in summary.json and the page.
    """
    final = Path(folder)
    _check_replaceable(final)
    remove_stale_temps(final.parent, recursive=False)  # the temporary folders of killed reports
    if final.is_dir():
        remove_stale_temps(final, recursive=False)
    folder = Path(saving("report", final, lambda: temp_file_for(final, ".tmp", folder=True)))
    try:
        _write_files(evaluation, folder, pair_source, progress, cancel, depth)
        saving("report", final, lambda: _swap_in(folder, final))
    finally:
        if folder.exists():
            shutil.rmtree(folder, ignore_errors=True)
    report_progress(progress, 1.0, "report written", cancel)
    return final / "index.html"


REPORT_ENTRY = re.compile(
    r"^(index\.html|summary\.json|table[35]_.+\.csv|per_image\.csv|attribution\.csv|"
    r"false_positives\.csv|made_false\.csv|confusion(_.+)?\.png|thumbnails|"
    r"depth_(lines|pairs)\.csv)$"
)
"""What a report folder holds; anything else in it (a monocular run's records) is left alone."""


def _check_replaceable(final: Path) -> None:
    """Refuse a folder with files of a report's names that is not a catenary report: never replace
    them."""
    if not final.is_dir():
        return
    clashes = sorted(e.name for e in final.iterdir() if REPORT_ENTRY.match(e.name))
    if not clashes:
        return
    try:
        is_report = (
            json.loads((final / "summary.json").read_text(encoding="utf-8")).get("format")
            == EVALUATION_FORMAT
        )
    except (OSError, ValueError, AttributeError):
        is_report = False
    if not is_report:
        raise InputError(
            f"{final} holds {', '.join(clashes[:4])} but is not a catenary report folder; "
            "give a new or empty folder (or an earlier report) for the report"
        )


def _swap_in(new: Path, final: Path) -> None:
    """Put the complete report folder ``new`` in place of ``final``'s report.

    The old index.html goes first and the new one comes last, so no page ever
    shows a mix; summary.json is replaced in one rename, so the folder always
    reads as a report (:func:`_check_replaceable`) even when a kill stops this.
    """
    if not final.exists():
        os.replace(new, final)
        fsync_folder(final.parent)
        return
    old = Path(temp_file_for(final / "old", ".tmp", folder=True))
    ours = sorted(
        (e for e in final.iterdir() if REPORT_ENTRY.match(e.name) and e.name != "summary.json"),
        key=lambda e: e.name != "index.html",
    )
    for entry in ours:
        os.replace(entry, old / entry.name)
    for entry in sorted(
        new.iterdir(), key=lambda e: (e.name != "summary.json", e.name == "index.html")
    ):
        os.replace(entry, final / entry.name)
    fsync_folder(final)
    shutil.rmtree(old, ignore_errors=True)


def _table_file(stage_index: int, stage: str) -> str:
    return f"{'table3' if stage_index == 0 else 'table5'}_{stage_slug(stage)}.csv"


def _write_files(
    evaluation: Evaluation,
    folder: Path,
    pair_source: PairSource | None,
    progress,
    cancel,
    depth: DepthScores | None,
) -> None:
    written: list[str] = []

    def put(name: str, write):
        target = folder / name
        saving("report", target, lambda: write(target))
        if "/" not in name:
            written.append(name)

    put("summary.json", lambda t: atomic_write_json(t, evaluation_json(evaluation, depth)))
    for i, s in enumerate(evaluation.summaries):
        put(
            _table_file(i, s.stage),
            lambda t, i=i: atomic_write_text(t, _csv(table_rows(evaluation, i))),
        )
    put("per_image.csv", lambda t: atomic_write_text(t, _csv(per_image_rows(evaluation))))
    attribution: list[list] = [["Image pair", "line", "detected in", "lost at", "reason"]]
    attribution += [
        [e.pair_id, f.line_id, "; ".join(f.detected_in), f.lost_at or "", f.reason]
        for e in evaluation.evaluations
        for f in e.line_fates
    ]
    put("attribution.csv", lambda t: atomic_write_text(t, _csv(attribution)))
    fps: list[list] = [
        ["Image pair", "candidate", "on truth", "survived", "removed at", "removed by"]
    ]
    fps += [
        [
            e.pair_id,
            t.candidate_id,
            f"{t.on_truth:.3f}",
            "; ".join(t.survived),
            t.removed_at or "",
            "; ".join(t.removed_by),
        ]
        for e in evaluation.evaluations
        for t in e.false_positives
    ]
    put("false_positives.csv", lambda t: atomic_write_text(t, _csv(fps)))
    made: list[list] = [["Image pair", "stage", "line", "source candidates", "on truth"]]
    made += [
        [e.pair_id, m.stage, m.line_id, " ".join(map(str, m.source_ids)), f"{m.on_truth:.3f}"]
        for e in evaluation.evaluations
        for m in e.made_false
    ]
    put("made_false.csv", lambda t: atomic_write_text(t, _csv(made)))
    if depth is not None:
        for name, write in report_extras(depth[0]):
            put(name, write)
    matrices = [confusion_image(s) for s in evaluation.summaries]
    for s, m in zip(evaluation.summaries, matrices, strict=True):
        put(f"confusion_{stage_slug(s.stage)}.png", lambda t, m=m: atomic_write_image(t, m))
    put("confusion.png", lambda t: atomic_write_image(t, np.concatenate(matrices, axis=1)))
    thumbs: dict[str, list[str]] = {}
    if pair_source is not None:
        n = len(evaluation.evaluations)
        for k, e in enumerate(evaluation.evaluations):
            report_progress(progress, k / max(n, 1), f"{e.pair_id}: thumbnails", cancel)
            rgb, truth, run = pair_source(e.pair_id)
            names = []
            for i, stage in enumerate(e.stages):
                name = f"thumbnails/{e.pair_id}_{stage_slug(stage)}.png"
                image = overlay_image(rgb, e, i, truth, run)
                put(name, lambda t, image=image: atomic_write_image(t, image))
                names.append(name)
            thumbs[e.pair_id] = names
    files = [name for name in written if not name.endswith(".png")]
    page = folder / "index.html"
    saving("report", page, lambda: atomic_write_text(page, _html(evaluation, thumbs, depth, files)))


def _environment() -> jinja2.Environment:
    """The templates shipped in ``resources/templates``, HTML-escaped unless marked safe."""
    env = jinja2.Environment(
        loader=jinja2.FileSystemLoader(resource("templates")),
        autoescape=jinja2.select_autoescape(["html"]),
        undefined=jinja2.StrictUndefined,
        keep_trailing_newline=True,
    )
    env.filters["fmt"] = _fmt
    return env


def _last_stage_errors(evaluation: Evaluation) -> list[dict]:
    """The last stage's FPs and FNs of every pair, explained as the Review pane explains them."""
    errors = []
    for e in evaluation.evaluations:
        score = e.scores[-1]
        traces = {t.candidate_id: t for t in e.false_positives}
        fates = {f.line_id: f for f in e.line_fates}
        errors += [
            {
                "pair": e.pair_id,
                "kind": "FP",
                "ident": m.id,
                "text": Markup(fp_text(m, score.stage, traces)),
            }
            for m in score.matches
            if not m.correct
        ]
        errors += [
            {
                "pair": e.pair_id,
                "kind": "FN",
                "ident": k,
                "text": Markup(fn_text(fates.get(k), score.stage)),
            }
            for k in score.missed_line_ids
        ]
    return errors


def _fp_fates(evaluation: Evaluation) -> list[list]:
    """The 2D false positives counted by the last stage they survived and what removed them."""
    survived: dict[tuple, int] = {}
    for e in evaluation.evaluations:
        for t in e.false_positives:
            key = (
                t.survived[-1] if t.survived else "-",
                t.removed_at or "(kept to the end)",
                ", ".join(t.removed_by) or "-",
            )
            survived[key] = survived.get(key, 0) + 1
    rows: list[list] = [["last stage survived", "removed at", "removed by", "2D false positives"]]
    return rows + [[*k, v] for k, v in sorted(survived.items(), key=lambda kv: -kv[1])]


def _html(
    evaluation: Evaluation,
    thumbs: dict[str, list[str]],
    depth: DepthScores | None,
    files: Sequence[str],
) -> str:
    """index.html from ``templates/report.html``: every value is escaped by the template."""
    summary: list[list] = [
        [
            "stage",
            "images",
            "P",
            "TP",
            "FN",
            "FP",
            "N",
            "TN",
            "TPR (eq. 73)",
            "FPPI (eq. 76)",
            "FPPEL (eq. 77)",
            "FPR (eq. 79)",
            "accuracy (eq. 80)",
            "pixel P",
            "pixel R",
            "pixel F",
        ]
    ]
    for s in evaluation.summaries:
        p = s.pixel
        summary.append(
            [
                s.stage,
                s.images,
                s.P,
                s.TP,
                s.FN,
                s.FP,
                s.N,
                s.TN,
                s.TPR,
                s.FPPI,
                s.FPPEL,
                s.FPR,
                s.accuracy,
                p.precision if p else None,
                p.recall if p else None,
                s.pixel_f,
            ]
        )
    table6: list[list] = []
    comparisons = evaluation.comparisons
    if comparisons:
        table6 = [
            ["", "2D"] + [c.stage for c in comparisons] + [f"2D / {c.stage}" for c in comparisons],
            ["FPPI", comparisons[0].fppi_first]
            + [c.fppi for c in comparisons]
            + [c.fppi_ratio for c in comparisons],
            ["FPPEL", comparisons[0].fppel_first]
            + [c.fppel for c in comparisons]
            + [c.fppel_ratio for c in comparisons],
        ]
    stage_tables = [
        {
            "stage": s.stage,
            "layout": "TABLE 3 layout" if i == 0 else "TABLE 5 layout",
            "file": _table_file(i, s.stage),
            "rows": table_rows(evaluation, i),
        }
        for i, s in enumerate(evaluation.summaries)
    ]
    last = evaluation.summaries[-1].stage
    fates = [
        {"pair": e.pair_id, "line": f.line_id, "text": Markup(fn_text(f, last))}
        for e in evaluation.evaluations
        for f in e.line_fates
    ]
    made: list[list] = [["Image pair", "stage", "line", "source candidates", "on truth"]]
    made += [
        [e.pair_id, m.stage, m.line_id, " ".join(map(str, m.source_ids)), m.on_truth]
        for e in evaluation.evaluations
        for m in e.made_false
    ]
    pairs = [
        {
            "id": e.pair_id,
            "counts": ", ".join(f"{c.stage}: TP {c.TP} FP {c.FP} FN {c.FN}" for c in e.counts),
            "thumbnails": [
                {"src": n, "stage": stage}
                for n, stage in zip(thumbs[e.pair_id], e.stages, strict=True)
            ],
        }
        for e in evaluation.evaluations
        if e.pair_id in thumbs
    ]
    depth_context = None
    if depth is not None and (depth[0] or depth[1]):
        depth_context = {
            "pairs": pair_rows(depth[0]),
            "skipped": depth[1],
            "files": [name for name, _ in report_extras(depth[0])],
        }
    st = evaluation.settings
    return (
        _environment()
        .get_template("report.html")
        .render(
            title=evaluation.title,
            settings=st,
            pixel_note=PIXEL_METHOD_NOTES.get(st["pixel_method"], ""),
            summary=summary,
            table6=table6,
            stage_tables=stage_tables,
            last_stage=last,
            fates=fates,
            errors=_last_stage_errors(evaluation),
            kind_words=KIND_WORDS,
            fp_fates=_fp_fates(evaluation),
            made_false=made,
            depth=depth_context,
            skipped=evaluation.skipped,
            pairs=pairs,
            files=files,
            confusion=[
                {"src": f"confusion_{stage_slug(s.stage)}.png", "stage": s.stage}
                for s in evaluation.summaries
            ],
        )
    )


def report_run(
    project,
    evaluation: Evaluation,
    name: str,
    folder: str | Path | None = None,
    progress=None,
    cancel=None,
    depth: DepthScores | None = None,
) -> Path:
    """Write the report of a scored project run (default folder ``runs/<name>/report``); returns
    index.html."""
    from .run_records import run_folder
    from .run_scoring import project_pair_source

    target = Path(folder) if folder is not None else run_folder(project, name) / "report"
    return write_report(
        evaluation,
        target,
        project_pair_source(project, name, evaluation.settings["truth"]),
        progress,
        cancel,
        depth,
    )
