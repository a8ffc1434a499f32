"""`catenary demo`: the built-in sample project, detected, scored and reported in one go."""

from __future__ import annotations

import sys

from pipeline.progress import TerminalProgress

HELP = (
    "run the detector on the built-in sample project, "
    "score it (chapter 4) and write the HTML report"
)


def add_arguments(parser):
    parser.add_argument(
        "--run", default="default", help="run name inside the sample project (default 'default')"
    )
    parser.add_argument(
        "--rerun", action="store_true", help="detect again even if the run has results"
    )


def run(args) -> int:
    from annotations.depth_scoring import write_pair_lines
    from annotations.project import open_project
    from annotations.report import report_run
    from annotations.report_tables import format_summary
    from annotations.run_scoring import evaluate_run
    from annotations.runs import run_project
    from annotations.sample import ensure_sample_project

    folder = ensure_sample_project(progress=TerminalProgress("sample project"))
    project = open_project(folder)
    print(
        f"catenary demo: sample project {project.folder} ({len(project.pairs)} pairs)",
        file=sys.stderr,
    )
    # each pair's lines JSON too, as detect --project and evaluate write it (the 3D pane and the
    # depth scoring read it)
    run_project(
        project,
        args.run,
        rerun=args.rerun,
        progress=TerminalProgress("detect"),
        on_pair=write_pair_lines,
    )
    project = open_project(folder)
    evaluation = evaluate_run(project, args.run, progress=TerminalProgress("score"))
    page = report_run(project, evaluation, args.run, progress=TerminalProgress("report"))
    print(format_summary(evaluation))
    print(f"report: {page}")
    print(f"review it in the GUI: catenary gui {project.folder}")
    return 0
