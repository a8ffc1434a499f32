"""`catenary train`: train the verification stage on projects' (and single images') ground truth."""

from __future__ import annotations

import sys
import time
from pathlib import Path

from pipeline.errors import InputError
from pipeline.parameters import Parameters
from pipeline.progress import TerminalProgress

from . import executor_options, truth_options

HELP = (
    "train the verification stage's classifiers on ground "
    "truth and write a model (.skops + model card)"
)


def add_arguments(parser) -> None:
    parser.add_argument(
        "projects",
        metavar="PROJECT",
        nargs="*",
        type=Path,
        help="project folders; every pair with ground truth is an example",
    )
    parser.add_argument(
        "--out",
        required=True,
        type=Path,
        help="model file to write (NAME.skops; the model card NAME.card.json is written beside it)",
    )
    truth_options.add_truth_source(parser, "label")
    parser.add_argument(
        "--params",
        type=Path,
        help="parameters file the detector runs with (TABLE 7 defaults "
        "otherwise; verification is always off while collecting)",
    )
    parser.add_argument(
        "--folds", type=int, default=5, help="cross-validation folds, by image (default 5)"
    )
    # defaults: annotations.training.MIN_LINE_RECALL, MIN_LENGTH_RECALL and FALSE_PER_IMAGE (not
    # imported: a fast --help)
    parser.add_argument(
        "--min-line-recall",
        type=float,
        default=0.99,
        help="threshold rule of 2D verification: keep this share of the true "
        "lines out of fold (default 0.99)",
    )
    parser.add_argument(
        "--min-line-recall-3d",
        type=float,
        default=0.97,
        help="the same for 3D verification (default 0.97)",
    )
    parser.add_argument(
        "--min-length-recall",
        type=float,
        default=0.0,
        help="threshold rule: also keep this share of the correct candidates' length (default 0)",
    )
    parser.add_argument(
        "--false-per-image",
        type=float,
        default=5.0,
        help="per image size with 10 stereo pairs or more: 2D verification's threshold lets "
        "through this many false candidates per image out of fold (default 5)",
    )
    parser.add_argument(
        "--false-per-image-3d",
        type=float,
        default=0.75,
        help="the same for 3D verification, of what 2D keeps (default 0.75)",
    )
    executor_options.add_arguments(
        parser, "pairs run in parallel local processes while collecting (default 1)"
    )
    truth_options.add_mono_arguments(
        parser, "single images (2D features only)", "also train on single images"
    )


def run(args) -> int:
    from annotations.project import open_project
    from annotations.training import collect_mono, collect_project, train
    from pipeline.progress import sub_progress
    from pipeline.verification import card_path, save_model

    if not args.projects and not args.mono:
        raise InputError("give at least one PROJECT, or --mono --images DIR --gt DIR")
    truth_options.check_mono(args)
    if args.out.suffix != ".skops":
        raise InputError(f"--out {args.out}: the model file must end in .skops")
    executor_options.checked_workers(args)
    if args.folds < 2:
        raise InputError(f"--folds {args.folds}: need at least 2")
    if not 0 <= args.min_length_recall <= 1:
        raise InputError(f"--min-length-recall must lie in [0, 1], got {args.min_length_recall}")
    for name in ("min_line_recall", "min_line_recall_3d"):
        if not 0 < getattr(args, name) <= 1:
            raise InputError(
                f"--{name.replace('_', '-')} must lie in (0, 1], got {getattr(args, name)}"
            )
    for name in ("false_per_image", "false_per_image_3d"):
        if not getattr(args, name) >= 0:
            raise InputError(f"--{name.replace('_', '-')} must be >= 0, got {getattr(args, name)}")
    params = Parameters.load(args.params) if args.params else Parameters()
    projects = [open_project(p) for p in args.projects]
    progress = TerminalProgress("train")
    sources = len(projects) + int(args.mono) + 1
    started = time.perf_counter()
    examples, names = [], []
    with executor_options.executor(args, local=True) as runner:
        for i, project in enumerate(projects):
            part = sub_progress(progress, i / sources, (i + 1) / sources)
            examples += collect_project(
                project, params, truth_source=args.truth, executor=runner, progress=part
            )
            names.append(str(project.folder))
    if args.mono:
        examples += collect_mono(
            args.images,
            args.gt,
            args.format,
            params,
            progress=sub_progress(progress, len(projects) / sources, (sources - 1) / sources),
        )
        names.append(str(args.images))
    collected = time.perf_counter() - started
    recall = {"2D": args.min_line_recall, "3D": args.min_line_recall_3d}
    model, figures = train(
        examples,
        args.folds,
        recall,
        args.min_length_recall,
        names,
        progress=sub_progress(progress, (sources - 1) / sources, 1.0),
        false_per_image={"2D": args.false_per_image, "3D": args.false_per_image_3d},
    )
    save_model(model, args.out)
    print(
        f"{len(examples)} images: detector {collected:.1f} s, "
        f"training {model.card['training']['seconds']:.1f} s"
    )
    print(
        f"cross-validated by image ({args.folds} folds), "
        "out-of-fold scores at the chosen thresholds:"
    )
    for figure in figures:
        print("  " + figure.line())
    for row in model.size_thresholds:
        print(
            f"  stereo pairs of {row['size']} ({row['pairs']}): thresholds 2D {row['2D']:.3f}, "
            f"3D {row['3D']:.3f}: keep {100 * row['line_recall']:.1f} % of the lines at "
            f"{row['false_per_image']:.2f} false candidates per image"
        )
    for row in model.single_image_thresholds:
        print(
            f"  single images of {row['size']} ({row['images']}): threshold {row['2D']:.3f}: "
            f"keep {100 * row['line_recall']:.1f} % of the lines at "
            f"{row['false_per_image']:.2f} false candidates per image"
        )
    print(f"wrote {args.out} and {card_path(args.out)}", file=sys.stderr)
    return 0
