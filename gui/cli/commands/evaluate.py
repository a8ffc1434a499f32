"""`catenary evaluate`: score a project run (or a monocular run folder) as chapter 4 does and write
the report."""

from __future__ import annotations

import sys
from pathlib import Path

from pipeline.errors import InputError
from pipeline.parameters import Parameters
from pipeline.progress import TerminalProgress

from . import executor_options, truth_options

HELP = (
    "score detections against the ground truth (chapter 4: TABLES 3, 5, 6) and write an HTML report"
)


def add_arguments(parser):
    parser.add_argument(
        "project",
        metavar="PROJECT",
        nargs="?",
        type=Path,
        help="project folder; pairs not yet run in --run are detected first",
    )
    parser.add_argument(
        "--run", default="default", help="run name (folder runs/NAME; default 'default')"
    )
    parser.add_argument(
        "--params", type=Path, help="parameters file for a new run (TABLE 7 defaults otherwise)"
    )
    parser.add_argument(
        "--rerun", action="store_true", help="run the detector again on every pair of the run"
    )
    executor_options.add_arguments(parser, "pairs detected in parallel local processes (default 1)")
    parser.add_argument(
        "--no-detect",
        action="store_true",
        help="only score: pairs without a result in the run are an error",
    )
    truth_options.add_truth_source(parser, "score")
    parser.add_argument(
        "--skip-missing",
        action="store_true",
        help="skip (and list) pairs without ground truth or result instead of failing",
    )
    parser.add_argument(
        "--tolerance", type=int, default=5, help="tolerance band: truth dilated by PX (default 5)"
    )
    parser.add_argument(
        "--min-on-truth",
        type=float,
        default=0.9,
        help="fraction of a detection's pixels on the band for a correct detection (default 0.9)",
    )
    parser.add_argument(
        "--max-dist",
        type=float,
        default=0.0075,
        help="pixel scores: tolerance as a fraction of the image diagonal (BSDS, default 0.0075)",
    )
    parser.add_argument(
        "--pixel-matching",
        choices=("bipartite", "distance", "bsds"),
        default=None,
        help="pixel scores: one-to-one matching of the line pixels as they are ('bipartite', "
        "default for projects), one to one between the boundaries of detections and truth "
        "thinned to 1 px as the BSDS boundary benchmark does ('bsds', default with --mono), "
        "or nearest distance ('distance')",
    )
    parser.add_argument(
        "--out",
        type=Path,
        help="report folder (default PROJECT/runs/NAME/report, "
        "or PRED/report / ./catenary-mono-report with --mono)",
    )
    mono = truth_options.add_mono_arguments(
        parser,
        "monocular images (a `catenary detect --mono` folder or none)",
        "score single images instead of a project",
    )
    mono.add_argument(
        "--pred",
        type=Path,
        help="folder with NAME_lines.png (16-bit line ids); without it the 2D "
        "detector runs on the images",
    )


def _scoring(args) -> dict:
    from annotations.truth import MAX_TOLERANCE_PX

    if not 0 <= args.tolerance <= MAX_TOLERANCE_PX:
        raise InputError(f"--tolerance must lie in 0..{MAX_TOLERANCE_PX} px, got {args.tolerance}")
    if not 0 < args.min_on_truth <= 1:
        raise InputError(f"--min-on-truth must lie in (0, 1], got {args.min_on_truth}")
    if not 0 < args.max_dist <= 1:
        raise InputError(
            f"--max-dist is a fraction of the image diagonal in (0, 1], got {args.max_dist}"
        )
    method = args.pixel_matching or ("bsds" if args.mono else "bipartite")
    return {
        "tolerance_px": args.tolerance,
        "min_on_truth": args.min_on_truth,
        "max_dist": args.max_dist,
        "pixel_method": method,
    }


def run(args) -> int:
    from annotations.depth_scoring import depth_errors, format_depth_summary, write_pair_lines
    from annotations.executor import run_project_parallel
    from annotations.project import open_project
    from annotations.report import report_run, write_report
    from annotations.report_tables import format_summary
    from annotations.run_mono import evaluate_mono, mono_pair_source
    from annotations.run_records import open_project_run
    from annotations.run_scoring import evaluate_run

    scoring = _scoring(args)
    executor_options.checked_workers(args)
    if args.mono and (args.scheduler or args.cluster or args.workers != 1):
        raise InputError(
            "--workers, --scheduler and --cluster detect a project's pairs, not --mono images"
        )
    depth_text = ""
    params = Parameters.load(args.params) if args.params else None
    if args.mono:
        if args.project is not None:
            raise InputError("--mono scores an image folder: give --images and --gt, not a PROJECT")
        truth_options.check_mono(args)
        if args.pred is not None and params is not None:
            raise InputError(
                "--params applies when evaluate runs the detector itself; the lines in --pred "
                "were made with the parameters given to `catenary detect --mono`"
            )
        out = args.out or (args.pred / "report" if args.pred else Path("catenary-mono-report"))
        evaluation = evaluate_mono(
            args.images,
            args.gt,
            args.format,
            args.pred,
            None if args.pred else out,
            params,
            skip_missing=args.skip_missing,
            progress=TerminalProgress("score"),
            **scoring,
        )
        source = mono_pair_source(args.images, args.gt, args.format, args.pred or out)
        page = write_report(evaluation, out, source, progress=TerminalProgress("report"))
    else:
        if args.project is None:
            raise InputError("give a PROJECT folder (or --mono with --images and --gt)")
        project = open_project(args.project)
        missing = project.pairs_without_truth() if args.truth == "project" else ()
        if missing and not args.skip_missing:
            raise InputError(
                f"{project.folder}: pairs without ground truth: {', '.join(missing)} "
                "(annotate them in `catenary gui`, or pass --skip-missing)"
            )
        record = open_project_run(project, args.run)
        todo = [
            p
            for p in project.pair_ids
            if p not in missing and (args.rerun or record is None or p not in record.done())
        ]
        if (todo or params is not None) and not args.no_detect:
            print(
                f"catenary evaluate: detecting on {len(todo)} pair(s) into run {args.run!r}",
                file=sys.stderr,
            )
            with executor_options.executor(args) as runner:
                run_project_parallel(
                    project,
                    args.run,
                    params,
                    pair_ids=todo,
                    rerun=args.rerun,
                    workers=args.workers,
                    executor=runner,
                    progress=TerminalProgress("detect"),
                    worker_outputs=write_pair_lines,
                )
            project = open_project(project.folder)
        evaluation = evaluate_run(
            project,
            args.run,
            skip_missing=args.skip_missing,
            truth_source=args.truth,
            progress=TerminalProgress("score"),
            **scoring,
        )
        depth = depth_errors(project, args.run, evaluation)
        page = report_run(
            project,
            evaluation,
            args.run,
            args.out,
            progress=TerminalProgress("report"),
            depth=depth,
        )
        depth_text = format_depth_summary(*depth)
    print(format_summary(evaluation))
    if depth_text:
        print(depth_text)
    print(f"report: {page}")
    return 0
