"""The report's page (``index.html``) from ``resources/templates/report.html`` (jinja2,
autoescaped): summaries, TABLE 6, per-stage tables, what lost each missed line, the last stage's
errors in the Review pane's words, confusion matrices and thumbnails."""

from __future__ import annotations

from collections.abc import Sequence

import jinja2
from markupsafe import Markup

from pipeline.locations import resource

from .depth_scoring import pair_rows, report_extras
from .evaluation_json import DepthScores
from .explanations import KIND_WORDS, fn_text, fp_text
from .report_tables import fmt, table_file, table_rows
from .run_records import stage_slug
from .run_scoring import Evaluation

PIXEL_METHOD_NOTES = {
    "bipartite": ": detected and true line pixels matched one to one",
    "bsds": ": the boundaries of the detected lines (their borders) and of "
    "the truth, thinned to 1 px as the BSDS boundary benchmark "
    "thins, matched one to one; pixel counts are boundary pixels",
    "distance": ": a pixel is matched when the other map has a pixel within the tolerance",
}


def _environment() -> jinja2.Environment:
    """The templates shipped in ``resources/templates``, HTML-escaped unless marked safe."""
    env = jinja2.Environment(
        loader=jinja2.FileSystemLoader(resource("templates")),
        autoescape=jinja2.select_autoescape(["html"]),
        undefined=jinja2.StrictUndefined,
        keep_trailing_newline=True,
    )
    env.filters["fmt"] = fmt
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


def report_page(
    evaluation: Evaluation,
    thumbs: dict[str, list[str]],
    depth: DepthScores | None,
    files: Sequence[str],
) -> str:
    """index.html from ``templates/report.html``: every value is escaped by the template.

    ``thumbs``: each pair's thumbnail files by stage; ``files``: the report's other files.
    """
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
            "file": table_file(i, s.stage),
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
