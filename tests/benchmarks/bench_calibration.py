"""Calibration accuracy on the 25 real chessboard pairs of ``../shared/data/stereo-calibration/``.

``pipeline.calibration.calibrate`` runs with the rational model (eq. 23,
the method's) and the standard one (eq. 22) on all pairs (9x6 inner
corners, squares of 1 unit: the data set does not state their size).
Reported per calibration:

- RMS: ``calibrateCamera``'s reprojection RMS of each camera and the stereo
  RMS of both views with the stereo extrinsics (px);
- rectified epipolar error: mean |row difference| of matching corners after
  rectification, mean over all corners and the worst pair's mean (px);
- epipolar distance (F): mean distance of a corner to the epipolar line of
  its match, both ways, on undistorted corners (OpenCV's ``stereo_calib``
  sample check, halved to a per-point distance), px.

The reference row is the data set author's own calibration
(``intrinsics.yml`` / ``extrinsics.yml``) measured on the same corners by
the same code; its per-camera RMS uses board poses from ``solvePnP`` with
its intrinsics, its stereo RMS the left pose moved by its R, T (with T
converted to squares by the square size its baselines imply).
"""

from __future__ import annotations

import sys
import time
from pathlib import Path

import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parent))
from common import shared, skipped  # noqa: E402

SECTION = "calibration: real chessboard pairs"
BOARD = (9, 6)
IMAGE_SIZE = (640, 512)


def board_corners(left_paths, right_paths, board):
    """Corners of the pairs where both views show the board, right corners in the left's order."""
    from pipeline.calibration import find_board
    from pipeline.fileio import read_image

    pairs = []
    for lp, rp in zip(left_paths, right_paths, strict=True):
        cl, cr = (find_board(read_image(p, "grey"), board) for p in (lp, rp))
        if cl is None or cr is None:
            continue
        if (
            np.dot(cl[-1] - cl[0], cr[-1] - cr[0]) < 0
        ):  # the detector may number the board from the other end
            cr = cr[::-1].copy()
        pairs.append((cl, cr))
    return pairs


def epipolar_errors(calib, pairs) -> dict:
    """Rectified row differences (mean, worst pair) and the mean point-to-epiline distance (F)."""
    import cv2

    rows, per_pair, distances = [], [], []
    for cl, cr in pairs:
        yl = cv2.undistortPoints(cl.reshape(-1, 1, 2), calib.K1, calib.D1, R=calib.R1, P=calib.P1)[
            :, 0, 1
        ]
        yr = cv2.undistortPoints(cr.reshape(-1, 1, 2), calib.K2, calib.D2, R=calib.R2, P=calib.P2)[
            :, 0, 1
        ]
        diff = np.abs(yl - yr)
        rows.append(diff)
        per_pair.append(diff.mean())
        ul = cv2.undistortPoints(cl.reshape(-1, 1, 2), calib.K1, calib.D1, P=calib.K1).reshape(
            -1, 2
        )
        ur = cv2.undistortPoints(cr.reshape(-1, 1, 2), calib.K2, calib.D2, P=calib.K2).reshape(
            -1, 2
        )
        lines_r = cv2.computeCorrespondEpilines(ul.reshape(-1, 1, 2), 1, calib.F).reshape(-1, 3)
        lines_l = cv2.computeCorrespondEpilines(ur.reshape(-1, 1, 2), 2, calib.F).reshape(-1, 3)
        d_r = np.abs((lines_r[:, :2] * ur).sum(1) + lines_r[:, 2]) / np.hypot(
            lines_r[:, 0], lines_r[:, 1]
        )
        d_l = np.abs((lines_l[:, :2] * ul).sum(1) + lines_l[:, 2]) / np.hypot(
            lines_l[:, 0], lines_l[:, 1]
        )
        distances.append((d_r + d_l) / 2)
    return {
        "rectified": float(np.concatenate(rows).mean()),
        "worst pair": float(max(per_pair)),
        "F": float(np.concatenate(distances).mean()),
    }


def reference_rms(calib, pairs, board) -> tuple[float, float, float, float]:
    """Per-camera RMS with solvePnP poses, stereo RMS with the left pose moved by R, T, and the
    square size.

    The files' T is in the author's unit, the board's squares are 1 unit
    here: the square size in the author's unit is |T| over the median length
    of the per-pair baselines ``t_right - R t_left`` measured in squares.
    """
    import cv2

    obj = board.object_points()
    poses = []
    for cl, cr in pairs:
        poses.append(
            [
                cv2.solvePnP(obj, corners, K, D)[1:]
                for corners, K, D in ((cl, calib.K1, calib.D1), (cr, calib.K2, calib.D2))
            ]
        )
    baselines = [
        np.linalg.norm(tr.reshape(3) - calib.R @ tl.reshape(3)) for ((_, tl), (_, tr)) in poses
    ]
    square = float(np.linalg.norm(calib.T) / np.median(baselines))
    sq = {"left": [], "right": [], "stereo": []}
    for (cl, cr), ((rl, tl), (rr, tr)) in zip(pairs, poses, strict=True):
        left = cv2.projectPoints(obj, rl, tl, calib.K1, calib.D1)[0].reshape(-1, 2)
        right = cv2.projectPoints(obj, rr, tr, calib.K2, calib.D2)[0].reshape(-1, 2)
        sq["left"].append(((left - cl) ** 2).sum(1))
        sq["right"].append(((right - cr) ** 2).sum(1))
        r_moved = cv2.Rodrigues(calib.R @ cv2.Rodrigues(rl)[0])[0]
        t_moved = calib.R @ tl.reshape(3, 1) + calib.T.reshape(3, 1) / square
        moved = cv2.projectPoints(obj, r_moved, t_moved, calib.K2, calib.D2)[0].reshape(-1, 2)
        sq["stereo"].append(np.concatenate([((left - cl) ** 2).sum(1), ((moved - cr) ** 2).sum(1)]))
    rms = tuple(float(np.sqrt(np.concatenate(sq[k]).mean())) for k in ("left", "right", "stereo"))
    return rms + (square,)


def run() -> list[dict]:
    root = shared("stereo-calibration")
    if root is None:
        return skipped(
            SECTION, "stereo calibration data absent (../shared/data/stereo-calibration/)"
        )
    try:
        from pipeline.calibration import BoardSpec, calibrate
        from pipeline.calibration_io import load_calibration
    except ImportError as exc:
        return skipped(SECTION, f"needs pipeline.calibration.calibrate: {exc}")
    left = sorted(root.glob("left*.jpg"))
    right = sorted(root.glob("right*.jpg"))
    if not left or len(left) != len(right):
        return skipped(SECTION, f"{root}: expected matching left*.jpg / right*.jpg pairs")
    board = BoardSpec(*BOARD)
    pairs = board_corners(left, right, board)
    rows = []
    for rational in (True, False):
        start = time.perf_counter()
        calib = calibrate(left, right, board, rational=rational)
        seconds = time.perf_counter() - start
        epi = epipolar_errors(calib, pairs)
        rows.append(
            {
                "section": SECTION,
                "calibration": "calibrate, "
                f"{'rational (eq. 23)' if rational else 'standard (eq. 22)'}",
                "pairs used": f"{len(calib.used_pairs)}/{len(left)}",
                "RMS left px": calib.rms_left,
                "RMS right px": calib.rms_right,
                "RMS stereo px": calib.rms_stereo,
                "epipolar rectified px": calib.epipolar_error,
                "worst pair px": max(calib.pair_epipolar_errors),
                "epipolar distance (F) px": epi["F"],
                "fx px": float(calib.K1[0, 0]),
                "baseline": f"{calib.baseline:.4g} squares",
                "s (1 run)": seconds,
            }
        )
    intrinsics, extrinsics = root / "intrinsics.yml", root / "extrinsics.yml"
    if intrinsics.is_file() and extrinsics.is_file():
        author = load_calibration(intrinsics, extrinsics, image_size=IMAGE_SIZE)
        epi = epipolar_errors(author, pairs)
        rms_l, rms_r, rms_s, square = reference_rms(author, pairs, board)
        rows.append(
            {
                "section": SECTION,
                "calibration": "reference: the data set author's files",
                "pairs used": f"{len(pairs)}/{len(left)}",
                "RMS left px": rms_l,
                "RMS right px": rms_r,
                "RMS stereo px": rms_s,
                "epipolar rectified px": epi["rectified"],
                "worst pair px": epi["worst pair"],
                "epipolar distance (F) px": epi["F"],
                "fx px": float(author.K1[0, 0]),
                "baseline": f"{author.baseline:.4g} (square = {square:.4g} in its unit)",
            }
        )
    else:
        rows.append(
            {
                "section": SECTION,
                "calibration": "reference: the data set author's files",
                "skipped": "intrinsics.yml / extrinsics.yml absent",
            }
        )
    return rows
