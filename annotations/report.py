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

This module writes the folder; what goes in it is made by annotations.evaluation_json
(summary.json), annotations.report_tables (the tables' rows), annotations.report_pictures
(the PNGs) and annotations.report_page (index.html).
"""

from __future__ import annotations

import json
import os
import re
import shutil
from pathlib import Path

import numpy as np

from pipeline.errors import InputError
from pipeline.fileio import (
    atomic_write_image,
    atomic_write_json,
    atomic_write_text,
    fsync_folder,
    remove_stale_temps,
    temp_file_for,
)
from pipeline.progress import report as report_progress
from pipeline.progress import sub_progress

from .depth_scoring import depth_errors, report_extras
from .evaluation_json import EVALUATION_FORMAT, DepthScores, evaluation_json
from .records import saving
from .report_page import report_page
from .report_pictures import confusion_image, overlay_image
from .report_tables import csv_text, per_image_rows, table_file, table_rows
from .run_records import stage_slug
from .run_scoring import Evaluation, PairSource, evaluate_run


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
            table_file(i, s.stage),
            lambda t, i=i: atomic_write_text(t, csv_text(table_rows(evaluation, i))),
        )
    put("per_image.csv", lambda t: atomic_write_text(t, csv_text(per_image_rows(evaluation))))
    attribution: list[list] = [["Image pair", "line", "detected in", "lost at", "reason"]]
    attribution += [
        [e.pair_id, f.line_id, "; ".join(f.detected_in), f.lost_at or "", f.reason]
        for e in evaluation.evaluations
        for f in e.line_fates
    ]
    put("attribution.csv", lambda t: atomic_write_text(t, csv_text(attribution)))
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
    put("false_positives.csv", lambda t: atomic_write_text(t, csv_text(fps)))
    made: list[list] = [["Image pair", "stage", "line", "source candidates", "on truth"]]
    made += [
        [e.pair_id, m.stage, m.line_id, " ".join(map(str, m.source_ids)), f"{m.on_truth:.3f}"]
        for e in evaluation.evaluations
        for m in e.made_false
    ]
    put("made_false.csv", lambda t: atomic_write_text(t, csv_text(made)))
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
    saving(
        "report",
        page,
        lambda: atomic_write_text(page, report_page(evaluation, thumbs, depth, files)),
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


def score_and_report(project, name: str, folder: Path | None, progress=None, cancel=None) -> Path:
    """Score run ``name`` (pairs without a record skipped) and write its report with the depth
    errors, as ``catenary evaluate`` does; returns index.html (the Review pane's Export report)."""
    evaluation = evaluate_run(
        project, name, skip_missing=True, cancel=cancel, progress=sub_progress(progress, 0.0, 0.3)
    )
    return report_run(
        project,
        evaluation,
        name,
        folder,
        cancel=cancel,
        progress=sub_progress(progress, 0.3, 1.0),
        depth=depth_errors(project, name, evaluation),
    )
