"""`catenary sync`: index two raw streams, match their frames from the images, export pairs (3.1).

The same code as the Sync pane: :func:`annotations.footage.open_stream` indexes,
:func:`annotations.sync_model.fit_sync` aligns through the anchors, and
:func:`annotations.sync_export.export_pairs` writes the clear matches rectified
and cropped into the project, each with its frame numbers, times and margin. The
anchors and the model go to the project's ``footage/sync.json`` (the pane opens
there), every left frame's match with its confidence to a JSON file.
"""

from __future__ import annotations

import json
import math
import re
from pathlib import Path

from pipeline.errors import InputError

from . import executor_options

HELP = (
    "match the frames of two unsynchronised streams from their images (anchors "
    "optional) and export synchronised, rectified pairs into a project"
)
MATCHES_FORMAT = "catenary.sync-matches"


def add_arguments(parser):
    parser.add_argument("left", metavar="LEFT", type=Path, help="left video file or image folder")
    parser.add_argument(
        "right", metavar="RIGHT", type=Path, help="right video file or image folder"
    )
    parser.add_argument(
        "--calib",
        required=True,
        type=Path,
        help="calibration of the rig at the footage's size (from 'catenary calibrate')",
    )
    parser.add_argument(
        "--anchors",
        type=Path,
        default=None,
        help="matches you confirmed: a sync.json of the Sync pane, or a text file with one "
        "LEFT:RIGHT frame pair per line (# starts a comment)",
    )
    parser.add_argument(
        "--out",
        required=True,
        type=Path,
        help="project folder to export into (created with --calib when it has no project)",
    )
    parser.add_argument(
        "--step", type=int, default=10, help="export every STEP-th left frame (default 10)"
    )
    parser.add_argument("--no-export", action="store_true", help="only match, write no pairs")
    parser.add_argument(
        "--json",
        type=Path,
        default=None,
        help="where to write every left frame's match and confidence "
        "(default PROJECT/footage/sync_matches.json)",
    )
    executor_options.add_arguments(
        parser, "index the two streams in 2 local worker processes (default 1: here)"
    )


def read_anchors(path: Path):
    """Anchors from a Sync pane ``sync.json`` or a ``LEFT:RIGHT`` text file; errors name the
    line."""
    from annotations.sync import SYNC_FORMAT, load_sync
    from annotations.sync_model import Anchor

    try:
        text = path.read_text(encoding="utf-8")
    except FileNotFoundError:
        raise InputError(f"{path}: no such anchors file") from None
    except UnicodeDecodeError:
        raise InputError(f"{path}: not a text file") from None
    if text.lstrip().startswith("{"):
        try:
            is_sync = json.loads(text).get("format") == SYNC_FORMAT
        except (json.JSONDecodeError, AttributeError):
            is_sync = False
        if not is_sync:
            raise InputError(
                f"{path}: a JSON anchors file must be a Sync pane sync.json "
                f"(format {SYNC_FORMAT!r})"
            )
        return load_sync(path).anchors
    anchors = []
    for number, line in enumerate(text.splitlines(), start=1):
        line = line.split("#", 1)[0].strip()
        if not line:
            continue
        match = re.fullmatch(r"(\d+)\s*[:,\s]\s*(\d+)", line)
        if match is None:
            raise InputError(
                f"{path}, line {number}: {line!r} is not LEFT:RIGHT (two frame numbers)"
            )
        anchors.append(Anchor(int(match.group(1)), int(match.group(2))))
    return tuple(anchors)


def _project(out: Path, calibration, calib_path: Path):
    from annotations.project import PROJECT_FILE, create_project, open_project

    if (out / PROJECT_FILE).is_file():
        return open_project(out)
    if out.exists() and any(out.iterdir()):
        raise InputError(
            f"{out}: not a project folder and not empty: give a project folder or a new one"
        )
    return create_project(out, out.name, calibration)


def run(args) -> int:
    from annotations.executor import map_ordered
    from annotations.footage import FootageStream, index_view_task, open_stream
    from annotations.footage_index import ViewRectification
    from annotations.sync import SYNC_FILE, SyncState, footage_reference, save_sync
    from annotations.sync_export import export_pairs
    from annotations.sync_model import fit_sync
    from pipeline.calibration_io import load_calibration
    from pipeline.fileio import atomic_write_json
    from pipeline.preprocessing import Rectifier
    from pipeline.progress import TerminalProgress

    if args.step < 1:
        raise InputError(f"--step {args.step}: must be at least 1 frame")
    if not 1 <= args.workers <= 2:
        raise InputError(f"--workers must be 1 or 2 (one process a stream), got {args.workers}")
    anchors = read_anchors(args.anchors) if args.anchors is not None else ()
    for path in (args.left, args.right):
        if not path.exists():
            raise InputError(f"{path}: no such video file or image folder")
    calibration = load_calibration(args.calib)
    project = _project(args.out, calibration, args.calib)
    cache = project.folder / "footage" / "index"
    views = (("left", args.left), ("right", args.right))
    with executor_options.executor(args, local=True) as runner:
        if runner is None:
            left, right = (
                open_stream(
                    path,
                    TerminalProgress(f"index {view}"),
                    index_cache_dir=cache,
                    rectification=ViewRectification(calibration, view),
                )
                for view, path in views
            )
        else:
            runner.require_folder(str(project.folder))
            tasks = {
                view: (str(path.resolve()), str(cache), str(args.calib.resolve()), view)
                for view, path in views
            }
            indexes = map_ordered(runner, index_view_task, tasks, TerminalProgress("index"))
            left, right = (FootageStream(indexes[view]) for view, _ in views)
    for stream in (left, right):
        if tuple(stream.index.frame_size) != tuple(calibration.image_size):
            w, h = stream.index.frame_size
            raise InputError(
                f"{stream.path}: frames are {w}x{h} but {args.calib} is for "
                f"{calibration.image_size[0]}x{calibration.image_size[1]} images"
            )
    model = fit_sync(anchors, left.index, right.index, progress=TerminalProgress("align"))
    left_ref, right_ref = (footage_reference(s.path, project.folder) for s in (left, right))
    state = SyncState(left_ref, right_ref, model.anchors)
    save_sync(state, project.folder / SYNC_FILE, model)
    added: tuple[str, ...] = ()
    if not args.no_export:
        result = export_pairs(
            project,
            left,
            right,
            model.synchronised(step=args.step),
            Rectifier(calibration),
            progress=TerminalProgress("export"),
        )
        added = result.added
    doc = {
        "format": MATCHES_FORMAT,
        "version": 1,
        "left": str(left.path),
        "right": str(right.path),
        "anchors": [{"left": a.left, "right": a.right} for a in model.anchors],
        "summary": model.summary(),
        "offset": model.offset,
        "drift": model.drift,
        "drift_resolution": model.drift_resolution
        if math.isfinite(model.drift_resolution)
        else None,
        "contradicted_anchors": [{"left": a.left, "right": a.right} for a in model.contradicted],
        "sure_margin": model.alignment.settings.sure_margin,
        "drops": [
            {"stream": d.stream, "after": d.after, "size": d.size, "detail": d.detail}
            for d in model.drops
        ],
        "unsure": [{"first": a, "last": b} for a, b in model.unsure_stretches()],
        "warnings": list(model.warnings),
        "exported": list(added),
        "matches": model.matches_json(),
    }
    out_json = args.json or project.folder / "footage" / "sync_matches.json"
    atomic_write_json(out_json, doc)
    print(model.summary())
    for warning in model.warnings:
        print(f"warning: {warning}")
    for a, b in model.unsure_stretches():
        print(
            f"unsure: left {a}"
            + (f"-{b}" if b > a else "")
            + ": check these frames, add an anchor there"
        )
    print(f"wrote {len(added)} pairs into {project.folder}; matches in {out_json}")
    left.close()
    right.close()
    return 0
