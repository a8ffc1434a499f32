"""`catenary rectify`: undistort, rectify and crop one raw pair (3.2.1.3-3.2.1.4) for a visual
check."""

from __future__ import annotations

from pathlib import Path

import numpy as np

from pipeline.calibration_io import load_calibration
from pipeline.errors import InputError
from pipeline.fileio import atomic_write_image, read_image
from pipeline.preprocessing import Rectifier, check_pair

HELP = (
    "rectify and crop a raw stereo pair with a calibration; also write a side-by-side check image"
)

LINE_SPACING = 32
LINE_COLOUR = (0, 255, 0)


def add_arguments(parser):
    parser.add_argument("left", metavar="LEFT", type=Path, help="raw left image")
    parser.add_argument("right", metavar="RIGHT", type=Path, help="raw right image")
    parser.add_argument(
        "--calib",
        required=True,
        type=Path,
        help="calibration file (from 'catenary calibrate', or the intrinsics.yml of OpenCV's "
        "stereo_calib sample together with --extrinsics)",
    )
    parser.add_argument(
        "--extrinsics",
        type=Path,
        default=None,
        help="extrinsics.yml of OpenCV's stereo_calib sample, when --calib is its intrinsics.yml",
    )
    parser.add_argument(
        "--out", required=True, type=Path, help="folder for the outputs (created if missing)"
    )


def side_by_side(left: np.ndarray, right: np.ndarray, spacing: int = LINE_SPACING) -> np.ndarray:
    """Left and right next to each other with horizontal lines every ``spacing`` rows (rows must
    line up)."""
    image = np.concatenate([left, right], axis=1)
    if image.ndim == 2:
        image = np.repeat(image[:, :, None], 3, axis=2)
    image = image.copy()
    image[::spacing, :] = LINE_COLOUR
    return image


def output_names(left: Path, right: Path) -> tuple[str, str, str]:
    """Rectified left, right and side-by-side file names; inputs of one name (cam0/f01, cam1/f01)
    get sides."""
    if left.stem == right.stem:
        stem = left.stem
        return (
            f"{stem}_left_rectified.png",
            f"{stem}_right_rectified.png",
            f"{stem}_side_by_side.png",
        )
    return (
        f"{left.stem}_rectified.png",
        f"{right.stem}_rectified.png",
        f"{left.stem}_{right.stem}_side_by_side.png",
    )


def run(args) -> int:
    left = read_image(args.left)
    right = read_image(args.right)
    check_pair(left, right, left_name=str(args.left), right_name=str(args.right))
    calib = load_calibration(args.calib, args.extrinsics, image_size=(left.shape[1], left.shape[0]))
    check_pair(
        left,
        right,
        calib.image_size,
        str(args.left),
        str(args.right),
        expected=f"the calibration's image size ({args.calib})",
    )
    rectifier = Rectifier(calib)
    left_rect, right_rect = rectifier.rectify(
        left, right, left_name=str(args.left), right_name=str(args.right)
    )
    out = args.out
    names = output_names(args.left, args.right)
    inputs = {args.left.resolve(), args.right.resolve()}
    for name in names:
        if (out / name).resolve() in inputs:
            raise InputError(
                f"{out / name}: the output would overwrite an input image; give another --out"
            )
    paths = [
        atomic_write_image(out / names[0], left_rect),
        atomic_write_image(out / names[1], right_rect),
        atomic_write_image(out / names[2], side_by_side(left_rect, right_rect)),
    ]
    x, y = rectifier.crop_offset
    w, h = rectifier.output_size
    print(f"rectified and cropped to the common ROI: {w}x{h} at x={x} y={y} of the rectified image")
    print(f"focal length {calib.focal_px:.2f} px, baseline {calib.baseline:.4g} {calib.unit}")
    for path in paths:
        print(f"wrote {path}")
    return 0
