"""`catenary detect`: run the method on a stereo pair, every pair of a project, or monocular images.

Forms::

    catenary detect LEFT RIGHT --calib calib.yml --out DIR [--params FILE] [--rectified]
                    [--disparity]
    catenary detect --project DIR --all [--run NAME] [--params FILE] [--disparity]
                    [--workers N | --scheduler tcp://HOST:8786 | --cluster local:N]
    catenary detect --mono IMAGE --out DIR            (2D detection only)
    catenary detect --mono --images FOLDER --out DIR  [--workers N]

Monocular runs write ``<name>_lines.png`` (16-bit line ids), ``<name>_lines.json``,
``<name>_overlay.png`` per image and the ``parameters.json`` used.

A stereo pair writes one overlay per stage, the depth overlay (Figure 100),
the point cloud (Figure 101), the lines JSON, the parameters used and a
timing table, and with ``--disparity`` the dense disparity map (its overlay,
PFM, KITTI PNG: only then is the whole map matched); a project run also
writes the run records `catenary evaluate` scores (annotations.run_records).
"""

from __future__ import annotations

import functools
import sys
import time
from concurrent.futures import ThreadPoolExecutor, as_completed
from pathlib import Path

from pipeline.errors import InputError
from pipeline.fileio import atomic_write_image, atomic_write_json, atomic_write_text, read_image
from pipeline.parameters import Parameters
from pipeline.progress import TerminalProgress, report

from . import executor_options

HELP = (
    "detect energy lines: one stereo pair, every pair of a "
    "project (--project), or single images (--mono)"
)

_OUTPUT_THREADS = 4
"""Threads drawing and writing a pair's overlays (more than the cores: writes wait on fsync)."""

STAGE_OVERLAYS = (
    "00_preprocessing",
    "01_edges",
    "02_components",
    "03_candidates_2d",
    "04_disparity",
    "05_filtering_3d",
    "06_merged",
    "07_grown",
    "08_depth_overlay",
)


def add_arguments(parser):
    parser.add_argument(
        "images",
        metavar="IMAGE",
        nargs="*",
        type=Path,
        help="LEFT RIGHT of a stereo pair, or one IMAGE with --mono",
    )
    parser.add_argument(
        "--calib", type=Path, help="calibration file of the rig (from 'catenary calibrate')"
    )
    parser.add_argument("--out", type=Path, help="output folder (created if missing)")
    parser.add_argument("--params", type=Path, help="parameters file (TABLE 7 defaults otherwise)")
    parser.add_argument(
        "--disparity",
        action="store_true",
        help="also write the dense disparity map (04_disparity.png, disparity.pfm, "
        "disparity_kitti.png): the whole map is matched for it, as long as the rest of a run",
    )
    parser.add_argument(
        "--rectified",
        action="store_true",
        help="LEFT and RIGHT are already rectified and "
        "cropped to the common ROI (as project pairs)",
    )
    project = parser.add_argument_group("project runs")
    project.add_argument("--project", type=Path, help="project folder")
    project.add_argument("--all", action="store_true", help="run every pair of the project")
    project.add_argument(
        "--pair", action="append", default=[], metavar="ID", help="run this pair (repeatable)"
    )
    project.add_argument(
        "--run",
        default="default",
        help="run name: results in PROJECT/runs/NAME (default 'default')",
    )
    project.add_argument(
        "--rerun", action="store_true", help="run pairs again that the run already has"
    )
    executor_options.add_arguments(
        parser, "pairs or images processed in parallel processes (default 1)"
    )
    mono = parser.add_argument_group("monocular images (2D detection only)")
    mono.add_argument("--mono", action="store_true", help="2D detection on single images, no depth")
    mono.add_argument(
        "--images",
        dest="folder",
        type=Path,
        metavar="FOLDER",
        help="folder of images (with --mono)",
    )


# ----------------------------------------------------------------------------- writing results
def write_pair_outputs(
    result, out: Path, source: dict | None = None, disparity: bool = False
) -> list[Path]:
    """Every output of a stereo pair's :class:`pipeline.run.PipelineResult` into ``out``.

    ``disparity``: the dense map's too (overlay, PFM, KITTI PNG); only then is the whole map
    matched (3.2.4: the stages read it in tiles around the lines).
    """
    import numpy as np

    from pipeline import overlays as ov
    from pipeline.disparity_io import write_kitti_png, write_pfm
    from pipeline.outputs import curve_points, line_points, write_lines_json, write_point_cloud

    pre = result.preprocessing
    left = pre.left_rgb
    overlays = {
        "00_preprocessing": lambda: ov.preprocessing_overlay(pre),
        "01_edges": lambda: ov.edges_overlay(left, result.features),
        "02_components": lambda: ov.components_overlay(left, result.features),
        "03_candidates_2d": lambda: ov.lines_overlay(
            left,
            result.detection_2d.candidates,
            rejections=result.detection_2d.rejections,
            title=f"2D detection: {len(result.detection_2d.candidates)} candidates, "
            f"{len(result.detection_2d.rejections)} components rejected",
        ),
        "05_filtering_3d": lambda: ov.filtering_overlay(left, result.filtering_3d),
        "06_merged": lambda: ov.merging_overlay(left, result.merging),
        "07_grown": lambda: ov.growing_overlay(left, result.growing),
        "08_depth_overlay": lambda: ov.depth_overlay(left, result.lines),
    }
    if disparity:
        overlays["04_disparity"] = lambda: ov.disparity_overlay(result.depth)

    def draw(name: str) -> Path:
        return atomic_write_image(out / f"{name}.png", overlays[name]())

    # drawn, encoded and written on threads: OpenCV and fsync release the GIL
    with ThreadPoolExecutor(max_workers=_OUTPUT_THREADS) as pool:
        paths = list(pool.map(draw, overlays))
    points, colours = line_points(result.lines, pre)
    curve, curve_colours = curve_points(
        result.lines
    )  # the fitted 3D models, white (magenta: unreliable)
    paths.append(
        write_point_cloud(
            out / "lines.ply",
            np.concatenate([points, curve]),
            np.concatenate([colours, curve_colours]),
        )
    )
    if disparity:
        dense = result.depth.dense  # the map the disparity overlay shows (dense_matcher)
        paths.append(write_pfm(out / "disparity.pfm", dense.disparity))
        paths.append(write_kitti_png(out / "disparity_kitti.png", dense.disparity))
    h, w = left.shape[:2]
    paths.append(
        write_lines_json(
            out / "lines.json",
            result.lines,
            (w, h),
            stereo=True,
            crop_offset=pre.crop_offset,
            source=source,
        )
    )
    paths.append(result.params.save(out / "parameters.json"))
    paths.append(
        atomic_write_json(
            out / "timings.json",
            {"format": "catenary.timings", "version": 1, "seconds": result.timings},
        )
    )
    paths.append(atomic_write_text(out / "timings.txt", timing_table(result.timings)))
    return paths


def timing_table(timings: dict[str, float]) -> str:
    """Seconds per stage and their share of the total, as a text table."""
    total = timings.get("total") or sum(v for k, v in timings.items() if k != "total") or 1.0
    lines = [f"{'stage':<20} {'seconds':>9} {'share':>6}", "-" * 37]
    for name, seconds in timings.items():
        if name != "total":
            lines.append(f"{name:<20} {seconds:9.3f} {seconds / total:6.1%}")
    lines += ["-" * 37, f"{'total':<20} {total:9.3f}"]
    return "\n".join(lines) + "\n"


def summary(result) -> str:
    lines = result.lines
    if not lines:
        return "no energy lines detected"
    near = min((line.nearest_distance_m for line in lines), default=float("nan"))
    return f"{len(lines)} energy line(s); nearest {near:.2f} m from the camera"


def write_mono_outputs(result, rgb, out: Path, name: str) -> list[Path]:
    """``<name>_lines.png`` (16-bit ids), ``<name>_lines.json`` and ``<name>_overlay.png``."""
    from pipeline import overlays as ov
    from pipeline.lines import lines_to_instance_mask
    from pipeline.outputs import write_lines_json

    h, w = rgb.shape[:2]
    lines = result.lines
    overlay = ov.lines_overlay(
        rgb,
        lines,
        rejections=result.detection_2d.rejections,
        distinct=True,
        title=f"{name}: {len(lines)} line(s) ({result.last_stage})",
    )
    return [
        atomic_write_image(out / f"{name}_lines.png", lines_to_instance_mask(lines, (h, w))),
        write_lines_json(
            out / f"{name}_lines.json", lines, (w, h), stereo=False, source={"image": name}
        ),
        atomic_write_image(out / f"{name}_overlay.png", overlay),
    ]


# ----------------------------------------------------------------------------- the forms
def _params(args) -> Parameters:
    return Parameters.load(args.params) if args.params else Parameters()


def run(args) -> int:
    if args.project is not None:
        return _run_project(args)
    if args.scheduler or args.cluster:
        raise InputError("--scheduler and --cluster run a project's pairs: give --project DIR")
    if args.mono:
        return _run_mono(args)
    return _run_pair(args)


def _run_pair(args) -> int:
    from pipeline.calibration_io import load_calibration
    from pipeline.preprocessing import check_pair
    from pipeline.run import run_pipeline

    if args.folder is not None:
        raise InputError("--images FOLDER is for --mono; a stereo pair is given as LEFT RIGHT")
    if len(args.images) != 2:
        raise InputError(
            f"give LEFT and RIGHT images (got {len(args.images)} path(s)), "
            "or --project DIR --all, or --mono IMAGE"
        )
    if args.calib is None or args.out is None:
        raise InputError("a stereo pair needs --calib FILE and --out DIR")
    params = _params(args)
    left, right = read_image(args.images[0]), read_image(args.images[1])
    calibration = load_calibration(args.calib)
    if args.rectified:
        size, what = (
            calibration.rectified_size,
            f"the common ROI of {args.calib} (rectified, cropped size)",
        )
    else:
        size, what = calibration.image_size, f"the image size of {args.calib}"
    check_pair(left, right, size, str(args.images[0]), str(args.images[1]), expected=what)
    result = run_pipeline(
        left,
        right,
        calibration,
        params,
        rectified=args.rectified,
        progress=TerminalProgress("detect"),
    )
    paths = write_pair_outputs(
        result,
        args.out,
        {"left": str(args.images[0]), "right": str(args.images[1]), "calibration": str(args.calib)},
        disparity=args.disparity,
    )
    print(timing_table(result.timings), end="")
    print(summary(result))
    print(f"wrote {len(paths)} files to {args.out}")
    return 0


def _project_outputs(pair_id, result, run_folder, disparity: bool = False):
    write_pair_outputs(result, Path(run_folder) / pair_id, {"pair": pair_id}, disparity)


def _run_project(args) -> int:
    if args.workers > 1 and not (args.scheduler or args.cluster):
        from annotations.worker_server import start

        start()  # the workers' server imports the pipeline while this process imports its own
    from annotations.executor import BatchUsage, run_project_parallel
    from annotations.project import open_project
    from annotations.run_records import run_folder

    if args.images or args.mono or args.folder is not None or args.calib is not None:
        raise InputError(
            "--project runs the project's own pairs with its calibration: "
            "do not give images, --mono or --calib"
        )
    if not args.all and not args.pair:
        raise InputError("say which pairs: --all, or --pair ID (repeatable)")
    if args.all and args.pair:
        raise InputError("give --all or --pair, not both")
    workers = executor_options.checked_workers(args)
    project = open_project(args.project)
    params = _params(args) if args.params else None
    pair_ids = list(project.pair_ids) if args.all else args.pair
    if not pair_ids:
        raise InputError(f"project {project.name!r} ({project.folder}) has no pairs")
    folder = run_folder(project, args.run)
    usage = BatchUsage()
    with executor_options.executor(args) as runner:
        where = runner.where if runner is not None else f"{workers} worker(s)"
        record = run_project_parallel(
            project,
            args.run,
            params,
            pair_ids,
            workers=workers,
            rerun=args.rerun,
            progress=TerminalProgress("detect"),
            worker_outputs=functools.partial(_project_outputs, disparity=args.disparity),
            usage=usage,
            executor=runner,
        )
    failed = [p for p in record.pairs if p.status == "failed" and p.id in pair_ids]
    print(
        f"run {args.run!r}: {len(record.done())} pair(s) "
        f"done, {len(failed)} failed; results in {folder}"
    )
    print(
        f"{usage.wall_s:.1f} s wall, {usage.cpu_s:.1f} s CPU "
        f"({usage.cpu_per_wall:.2f} CPU s per wall s, {where})"
    )
    for p in failed:
        print(f"  {p.id}: {p.error}", file=sys.stderr)
    return 1 if failed else 0


def _detect_image(path: str, out: str, params: Parameters) -> str:
    """Worker: one monocular image; returns a one-line summary."""
    from pipeline.run import run_mono

    rgb = read_image(path)
    result = run_mono(rgb, params)
    write_mono_outputs(result, rgb, Path(out), Path(path).stem)
    return f"{Path(path).name}: {len(result.lines)} line(s)"


def _run_mono(args) -> int:
    from pipeline.run import run_mono

    if args.out is None:
        raise InputError("--mono needs --out DIR")
    if args.calib is not None or args.rectified or args.disparity:
        raise InputError("--mono is 2D only: --calib, --rectified and --disparity do not apply")
    params = _params(args)
    if args.folder is not None:
        if args.images:
            raise InputError("give one IMAGE or --images FOLDER, not both")
        from annotations.run_mono import mono_images

        paths = list(
            mono_images(args.folder).values()
        )  # not the outputs of an earlier run into this folder
        workers = executor_options.checked_workers(args)
        progress = TerminalProgress("detect")
        started = time.perf_counter()
        if workers == 1:
            for i, path in enumerate(paths):
                report(progress, i / len(paths), path.name)
                print(_detect_image(str(path), str(args.out), params))
        else:
            from annotations.executor import worker_pool

            with worker_pool(workers) as pool:
                futures = [pool.submit(_detect_image, str(p), str(args.out), params) for p in paths]
                for i, future in enumerate(as_completed(futures), start=1):
                    print(future.result())
                    report(progress, i / len(paths), f"{i}/{len(paths)} images")
        report(progress, 1.0, f"{len(paths)} images")
        seconds = time.perf_counter() - started
        params.save(args.out / "parameters.json")
        print(
            f"wrote {3 * len(paths) + 1} files to {args.out}; {len(paths)} images in "
            f"{seconds:.1f} s ({seconds / len(paths):.2f} s per image, {workers} worker(s))"
        )
        return 0
    if len(args.images) != 1:
        raise InputError(f"--mono takes one IMAGE (got {len(args.images)}) or --images FOLDER")
    rgb = read_image(args.images[0])
    result = run_mono(rgb, params, progress=TerminalProgress("detect"))
    paths = write_mono_outputs(result, rgb, args.out, args.images[0].stem) + [
        params.save(args.out / "parameters.json")
    ]
    print(timing_table(result.timings), end="")
    print(
        f"{len(result.lines)} line(s) ({result.last_stage}); wrote {len(paths)} files to {args.out}"
    )
    return 0
