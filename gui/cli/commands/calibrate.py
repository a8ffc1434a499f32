"""`catenary calibrate`: stereo calibration from chessboard pairs (3.2.1.1-3.2.1.4)."""

from __future__ import annotations

import glob
import sys
from pathlib import Path

from pipeline.calibration import DEFAULT_ALPHA, MIN_PAIRS, BoardSpec, StereoCalibration, calibrate
from pipeline.calibration_io import save_calibration
from pipeline.errors import InputError
from pipeline.fileio import natural_key
from pipeline.progress import TerminalProgress

HELP = "calibrate a stereo rig from chessboard image pairs and write the calibration file"


def add_arguments(parser):
    parser.add_argument(
        "left_glob",
        metavar="LEFT_GLOB",
        help="left-camera board images, e.g. 'boards/left*.jpg' "
        "(quote it; files are paired with RIGHT_GLOB's in natural sort order)",
    )
    parser.add_argument(
        "right_glob",
        metavar="RIGHT_GLOB",
        help="right-camera board images, e.g. 'boards/right*.jpg'",
    )
    parser.add_argument(
        "--board",
        default="9x6",
        help="inner corners as COLUMNSxROWS (a board of 10x7 squares "
        "has 9x6 inner corners; default 9x6)",
    )
    parser.add_argument(
        "--square", type=float, default=1.0, help="side of one square, in --unit (default 1.0)"
    )
    parser.add_argument(
        "--unit",
        default="unit",
        choices=("mm", "cm", "m", "unit"),
        help="length unit of --square and of the baseline; 3D measurements need mm, cm or m "
        "(default 'unit', unknown)",
    )
    parser.add_argument(
        "--standard-model",
        action="store_true",
        help="use the 5-coefficient distortion model (eq. "
        "22) instead of the rational model (eq. 23)",
    )
    parser.add_argument(
        "--alpha",
        type=float,
        default=DEFAULT_ALPHA,
        help="stereoRectify free scaling: -1 keeps the cameras' focal length (default), "
        "0 zooms to valid pixels only, 1 keeps all pixels",
    )
    parser.add_argument(
        "--min-pairs",
        type=int,
        default=MIN_PAIRS,
        help=f"fewest pairs with the board found in both views (default {MIN_PAIRS})",
    )
    parser.add_argument(
        "--out",
        required=True,
        type=Path,
        help="calibration file to write (OpenCV YAML, e.g. calib.yml)",
    )


def expand(pattern: str, label: str) -> list[Path]:
    """Files matching a glob (or the one file named), in natural order; none is an error naming the
    pattern."""
    matches = sorted((p for p in glob.glob(pattern) if Path(p).is_file()), key=natural_key)
    if not matches:
        raise InputError(f"{pattern}: no files match {label}")
    return [Path(p) for p in matches]


def quality_table(calib: StereoCalibration) -> str:
    """The printed report: RMS per camera, stereo RMS, epipolar error, pairs used/skipped, per-pair
    errors."""
    lines = [
        f"distortion model: {calib.distortion_model}; board "
        f"{calib.board_corners[0]}x{calib.board_corners[1]} inner corners, {calib.square_size:g} "
        f"{calib.unit} squares; image {calib.image_size[0]}x{calib.image_size[1]}",
        "",
        f"{'quality':<38}{'value':>10}",
        f"{'RMS reprojection, left camera (px)':<38}{calib.rms_left:>10.4f}",
        f"{'RMS reprojection, right camera (px)':<38}{calib.rms_right:>10.4f}",
        f"{'RMS reprojection, stereo (px)':<38}{calib.rms_stereo:>10.4f}",
        f"{'rectified epipolar error (px)':<38}{calib.epipolar_error:>10.4f}",
        f"{'pairs used':<38}{len(calib.used_pairs):>10d}",
        f"{'pairs skipped':<38}{len(calib.skipped_pairs):>10d}",
        "",
        f"rectified focal length {calib.focal_px:.2f} px, baseline "
        f"{calib.baseline:.4g} {calib.unit}, alpha {calib.rectify_alpha:g}",
        f"common ROI x={calib.common_roi[0]} y={calib.common_roi[1]} "
        f"{calib.common_roi[2]}x{calib.common_roi[3]} (left ROI "
        f"{calib.roi1}, right ROI {calib.roi2})",
        "",
        f"{'pair':<36}{'left px':>9}{'right px':>9}{'stereo px':>10}{'epipolar px':>12}",
    ]
    for name, el, er, es, ee in zip(
        calib.used_pairs,
        calib.left_view_errors,
        calib.right_view_errors,
        calib.pair_errors,
        calib.pair_epipolar_errors,
        strict=True,
    ):
        lines.append(f"{name:<36}{el:>9.4f}{er:>9.4f}{es:>10.4f}{ee:>12.4f}")
    for skipped in calib.skipped_pairs:
        lines.append(f"skipped {skipped}")
    if calib.right_is_left_of_left:
        lines.append(
            "note: T_x > 0, the 'right' camera is left of the 'left' one, so disparities come out "
            "negative; swap LEFT_GLOB and RIGHT_GLOB if that is not intended"
        )
    return "\n".join(lines)


def run(args) -> int:
    board = BoardSpec.parse(args.board, args.square, args.unit)
    left = expand(args.left_glob, "LEFT_GLOB")
    right = expand(args.right_glob, "RIGHT_GLOB")
    try:
        calib = calibrate(
            left,
            right,
            board,
            rational=not args.standard_model,
            progress=TerminalProgress("calibrating"),
            alpha=args.alpha,
            min_pairs=args.min_pairs,
        )
    except BaseException:
        if sys.stderr.isatty():  # end the half-drawn bar so the error gets its own line
            sys.stderr.write("\n")
        raise
    path = save_calibration(calib, args.out)
    print(quality_table(calib))
    print(f"wrote {path}")
    sys.stdout.flush()
    return 0
