"""Stereo calibration of a rig (3.2.1.1-3.2.1.2) and its rectification (3.2.1.3-3.2.1.4).

The :class:`StereoCalibration` record holds everything later stages need:
intrinsics and distortion of both cameras, R/T/E/F between them, the
rectification R1 R2 P1 P2 Q, the valid ROIs and their intersection (the
common ROI), the quality figures and the length unit of T.

:func:`calibrate` follows the method (Figure 65): ``findChessboardCorners`` +
``cornerSubPix`` on every pair, ``calibrateCamera`` once per camera (rational
model, eq. 23), ``stereoCalibrate`` with the intrinsics fixed (Brahmbhatt's
recommendation), ``stereoRectify`` with ``CALIB_ZERO_DISPARITY`` and the common
ROI. Calibration files are :mod:`pipeline.calibration_io`'s.
"""

from __future__ import annotations

import math
import re
from collections.abc import Sequence
from dataclasses import dataclass, field
from pathlib import Path

import cv2
import numpy as np

from .errors import InputError, ParameterError
from .fileio import read_image
from .lines import frozen_array
from .progress import report

LENGTH_UNITS_IN_CM = {"mm": 0.1, "cm": 1.0, "m": 100.0}
"""Centimetres per unit, for the units a calibration may state. ``"unit"`` means unknown."""

MIN_PAIRS = 6
"""Default smallest number of pairs with the board found in both views."""
DEFAULT_ALPHA = -1.0
"""stereoRectify's free scaling: -1 keeps the cameras' own focal length (see :func:`calibrate`)."""

_SUBPIX_CRITERIA = (cv2.TERM_CRITERIA_EPS + cv2.TERM_CRITERIA_MAX_ITER, 30, 1e-3)
_SOLVER_CRITERIA = (cv2.TERM_CRITERIA_EPS + cv2.TERM_CRITERIA_COUNT, 100, 1e-8)


def length_in_cm(value: float, unit: str) -> float:
    """Convert a length in ``unit`` to centimetres (the unit of TABLE 7's Wmin/Wmax)."""
    if unit not in LENGTH_UNITS_IN_CM:
        raise InputError(
            f"the calibration's length unit is {unit!r}: 3D measurements need mm, cm or m "
            "(calibrate with --square and --unit)"
        )
    return value * LENGTH_UNITS_IN_CM[unit]


# --------------------------------------------------------------------------- board
@dataclass(frozen=True)
class BoardSpec:
    """Chessboard geometry: inner corners per row (``columns``) and per column (``rows``), square
    side.

    The paper's board has 10x7 squares, i.e. 9x6 inner corners, with 3.4 mm squares
    (3.2.1.1); its 3D points are ``(k * square, l * square, 0)``.
    """

    columns: int
    rows: int
    square_size: float = 1.0
    unit: str = "unit"

    def __post_init__(self) -> None:
        for name in ("columns", "rows"):
            value = getattr(self, name)
            if isinstance(value, bool) or not isinstance(value, (int, np.integer)) or value < 2:
                raise ParameterError(
                    f"board {name} (inner corners) must be a whole number >= 2, got {value!r}"
                )
            object.__setattr__(self, name, int(value))
        if (
            isinstance(self.square_size, bool)
            or not isinstance(self.square_size, (int, float))
            or not math.isfinite(self.square_size)
            or self.square_size <= 0
        ):
            raise ParameterError(
                f"board square size must be a positive number, got {self.square_size!r}"
            )
        object.__setattr__(self, "square_size", float(self.square_size))
        if self.unit not in LENGTH_UNITS_IN_CM and self.unit != "unit":
            raise ParameterError(f"board unit must be one of mm, cm, m or unit, got {self.unit!r}")

    @classmethod
    def parse(cls, text: str, square_size: float = 1.0, unit: str = "unit") -> BoardSpec:
        """``"9x6"`` (inner corners, columns x rows) -> BoardSpec."""
        match = re.fullmatch(r"\s*(\d+)\s*[xX*]\s*(\d+)\s*", str(text))
        if not match:
            raise ParameterError(
                f"board must be inner corners as COLUMNSxROWS, e.g. 9x6, got {text!r}"
            )
        return cls(int(match.group(1)), int(match.group(2)), square_size, unit)

    @property
    def pattern_size(self) -> tuple[int, int]:
        """OpenCV's patternSize: (corners per row, corners per column)."""
        return (self.columns, self.rows)

    @property
    def corner_count(self) -> int:
        return self.columns * self.rows

    def object_points(self) -> np.ndarray:
        """(N, 3) float32 board points in OpenCV's corner order, Z = 0 (3.2.1.1)."""
        grid = np.mgrid[0 : self.columns, 0 : self.rows].T.reshape(-1, 2)
        points = np.zeros((self.corner_count, 3), np.float32)
        points[:, :2] = grid * self.square_size
        return points

    def __str__(self) -> str:
        return f"{self.columns}x{self.rows} inner corners, {self.square_size:g} {self.unit} squares"


def find_board(grey: np.ndarray, board: BoardSpec) -> np.ndarray | None:
    """Corners of ``board`` in a grey image, refined to sub-pixel, as (N, 2) float32; None if not
    found."""
    flags = cv2.CALIB_CB_ADAPTIVE_THRESH | cv2.CALIB_CB_NORMALIZE_IMAGE
    found, corners = cv2.findChessboardCorners(grey, board.pattern_size, flags=flags)
    if not found or corners is None:
        return None
    corners = cv2.cornerSubPix(
        grey, corners.reshape(-1, 1, 2).astype(np.float32), (11, 11), (-1, -1), _SUBPIX_CRITERIA
    )
    return corners.reshape(-1, 2)


# --------------------------------------------------------------------------- record
@dataclass(frozen=True)
class StereoCalibration:
    """One rig's calibration; matrices follow OpenCV's conventions and names (K = M in its
    files)."""

    image_size: tuple[int, int]  # (width, height) of the raw images
    K1: np.ndarray
    D1: np.ndarray
    K2: np.ndarray
    D2: np.ndarray
    R: np.ndarray
    T: np.ndarray
    R1: np.ndarray
    R2: np.ndarray
    P1: np.ndarray
    P2: np.ndarray
    Q: np.ndarray
    roi1: tuple[int, int, int, int]  # (x, y, w, h) valid pixels of the rectified left view
    roi2: tuple[int, int, int, int]
    common_roi: tuple[int, int, int, int]  # intersection of roi1 and roi2 (3.2.1.4)
    unit: str = "unit"  # length unit of T (and of the board's squares): mm, cm, m or unit
    E: np.ndarray = field(default_factory=lambda: np.zeros((3, 3)))
    F: np.ndarray = field(default_factory=lambda: np.zeros((3, 3)))
    rms_left: float = float("nan")
    rms_right: float = float("nan")
    rms_stereo: float = float("nan")
    epipolar_error: float = float("nan")  # mean |row difference| of rectified matching corners, px
    pair_errors: tuple[float, ...] = ()  # per used pair, stereo reprojection RMS, px
    used_pairs: tuple[str, ...] = ()
    skipped_pairs: tuple[str, ...] = ()  # "left + right: reason"
    left_view_errors: tuple[
        float, ...
    ] = ()  # per used pair, calibrateCamera RMS of the left view, px
    right_view_errors: tuple[float, ...] = ()
    pair_epipolar_errors: tuple[float, ...] = ()  # per used pair, mean |row difference|, px
    board_corners: tuple[int, int] = (0, 0)  # inner corners (columns, rows); (0, 0) unknown
    square_size: float = float("nan")  # in ``unit``
    distortion_model: str = ""  # "rational" (eq. 23), "standard" (eq. 22) or "" unknown
    rectify_alpha: float = float("nan")  # stereoRectify's alpha; NaN unknown
    extra: dict = field(
        default_factory=dict
    )  # keys of the file this build does not know, kept on save

    def __post_init__(self) -> None:
        for name in ("K1", "D1", "K2", "D2", "R", "T", "R1", "R2", "P1", "P2", "Q", "E", "F"):
            object.__setattr__(self, name, frozen_array(getattr(self, name), np.float64))
        object.__setattr__(self, "T", self.T.reshape(3, 1))
        object.__setattr__(self, "image_size", (int(self.image_size[0]), int(self.image_size[1])))
        for name in ("roi1", "roi2", "common_roi"):
            object.__setattr__(self, name, tuple(int(v) for v in getattr(self, name)))
        object.__setattr__(self, "board_corners", tuple(int(v) for v in self.board_corners))
        for name in (
            "pair_errors",
            "left_view_errors",
            "right_view_errors",
            "pair_epipolar_errors",
        ):
            object.__setattr__(self, name, tuple(float(v) for v in getattr(self, name)))
        for name in ("used_pairs", "skipped_pairs"):
            object.__setattr__(self, name, tuple(str(v) for v in getattr(self, name)))

    @property
    def focal_px(self) -> float:
        """Rectified focal length f in pixels (P1[0, 0], Q[2, 3])."""
        return float(self.P1[0, 0])

    @property
    def baseline(self) -> float:
        """Baseline B in the calibration's unit (1 / Q[3, 2] in magnitude)."""
        return float(abs(1.0 / self.Q[3, 2]))

    @property
    def baseline_cm(self) -> float:
        return length_in_cm(self.baseline, self.unit)

    @property
    def crop_offset(self) -> tuple[int, int]:
        """(x, y) of the common ROI in the rectified, uncropped image."""
        return (self.common_roi[0], self.common_roi[1])

    @property
    def rectified_size(self) -> tuple[int, int]:
        """(width, height) of the rectified pair once cropped to the common ROI."""
        return (self.common_roi[2], self.common_roi[3])

    @property
    def right_is_left_of_left(self) -> bool:
        """True when the 'right' camera sits left of the 'left' one (T_x > 0): disparities come out
        negative."""
        return float(self.T[0, 0]) > 0

    def cropped_Q(self, offset: tuple[int, int] | None = None) -> np.ndarray:
        """Q for images cropped at ``offset`` (default the common ROI's corner).

        A pixel (x', y') of the cropped image is (x' + ox, y' + oy) of the rectified one,
        so ``Q' = Q @ [[1,0,0,ox],[0,1,0,oy],[0,0,1,0],[0,0,0,1]]``: only the cx, cy
        entries change and world points of the cropped image equal the uncropped ones
        (both views are cropped by the same offset, so disparities do not change).
        """
        ox, oy = self.crop_offset if offset is None else offset
        shift = np.eye(4)
        shift[0, 3] = ox
        shift[1, 3] = oy
        return frozen_array(self.Q @ shift, np.float64)

    @classmethod
    def ideal(
        cls,
        image_size: tuple[int, int],
        focal_px: float,
        baseline: float,
        cx: float | None = None,
        cy: float | None = None,
        unit: str = "mm",
    ) -> StereoCalibration:
        """An already rectified parallel rig with no distortion (TABLE 7's Q is one such rig).

        Rectifying with it is the identity, the common ROI is the whole image.
        """
        w, h = image_size
        cx = (w - 1) / 2.0 if cx is None else cx
        cy = (h - 1) / 2.0 if cy is None else cy
        K = np.array([[focal_px, 0, cx], [0, focal_px, cy], [0, 0, 1]], dtype=np.float64)
        P1 = np.hstack([K, np.zeros((3, 1))])
        P2 = P1.copy()
        P2[0, 3] = -focal_px * baseline
        Q = np.array(
            [[1, 0, 0, -cx], [0, 1, 0, -cy], [0, 0, 0, focal_px], [0, 0, 1.0 / baseline, 0]]
        )
        T = np.array([[-baseline], [0.0], [0.0]])
        E = np.array([[0, 0, 0], [0, 0, baseline], [0, -baseline, 0]], dtype=np.float64)
        Kinv = np.linalg.inv(K)
        F = Kinv.T @ E @ Kinv
        roi = (0, 0, int(w), int(h))
        return cls(
            image_size=(int(w), int(h)),
            K1=K,
            D1=np.zeros((1, 5)),
            K2=K,
            D2=np.zeros((1, 5)),
            R=np.eye(3),
            T=T,
            R1=np.eye(3),
            R2=np.eye(3),
            P1=P1,
            P2=P2,
            Q=Q,
            roi1=roi,
            roi2=roi,
            common_roi=roi,
            unit=unit,
            E=E,
            F=F,
            rms_left=0.0,
            rms_right=0.0,
            rms_stereo=0.0,
            epipolar_error=0.0,
        )


def as_roi(r: Sequence[int]) -> tuple[int, int, int, int]:
    """An (x, y, w, h) rectangle as OpenCV returns it, as four ints."""
    x, y, w, h = (int(v) for v in r)
    return x, y, w, h


def intersect_rois(a: Sequence[int], b: Sequence[int]) -> tuple[int, int, int, int]:
    """Intersection of two (x, y, w, h) rectangles; (0, 0, 0, 0) when they do not overlap."""
    x0, y0 = max(a[0], b[0]), max(a[1], b[1])
    x1, y1 = min(a[0] + a[2], b[0] + b[2]), min(a[1] + a[3], b[1] + b[3])
    if x1 <= x0 or y1 <= y0:
        return (0, 0, 0, 0)
    return (int(x0), int(y0), int(x1 - x0), int(y1 - y0))


def valid_roi(
    K: np.ndarray,
    D: np.ndarray,
    R: np.ndarray,
    P: np.ndarray,
    image_size: tuple[int, int],
    samples: int = 64,
) -> tuple[int, int, int, int]:
    """Rectangle of the rectified view whose pixels all come from inside the raw image.

    The raw image border is mapped through ``undistortPoints`` (R, P) and the largest
    rectangle inside it is taken, as ``stereoRectify`` does for its ROIs. Used for
    files that do not store ROIs (OpenCV's ``stereo_calib`` sample).
    """
    w, h = image_size
    xs = np.linspace(0, w - 1, samples)
    ys = np.linspace(0, h - 1, samples)

    def rectified(points: np.ndarray) -> np.ndarray:
        return cv2.undistortPoints(
            points.reshape(-1, 1, 2).astype(np.float64), K, D, R=R, P=P, criteria=_SOLVER_CRITERIA
        ).reshape(-1, 2)

    left = rectified(np.c_[np.zeros(samples), ys])[:, 0].max()
    right = rectified(np.c_[np.full(samples, w - 1.0), ys])[:, 0].min()
    top = rectified(np.c_[xs, np.zeros(samples)])[:, 1].max()
    bottom = rectified(np.c_[xs, np.full(samples, h - 1.0)])[:, 1].min()
    x0, y0 = max(0, int(math.ceil(left))), max(0, int(math.ceil(top)))
    x1, y1 = min(w - 1, int(math.floor(right))), min(h - 1, int(math.floor(bottom)))
    if x1 < x0 or y1 < y0:
        return (0, 0, 0, 0)
    return (x0, y0, x1 - x0 + 1, y1 - y0 + 1)


def essential_fundamental(
    K1: np.ndarray, K2: np.ndarray, R: np.ndarray, T: np.ndarray
) -> tuple[np.ndarray, np.ndarray]:
    """E = [T]x R and F = K2^-T E K1^-1 (OpenCV's stereoCalibrate conventions)."""
    t = np.asarray(T, np.float64).ravel()
    tx = np.array([[0, -t[2], t[1]], [t[2], 0, -t[0]], [-t[1], t[0], 0]])
    E = tx @ np.asarray(R, np.float64)
    F = np.linalg.inv(K2).T @ E @ np.linalg.inv(K1)
    return E, F / F[2, 2] if abs(F[2, 2]) > 1e-12 else F


# --------------------------------------------------------------------------- calibrate
def _pair_name(left: Path, right: Path) -> str:
    return f"{left.name} + {right.name}"


def _same_direction(left: np.ndarray, right: np.ndarray) -> bool:
    """findChessboardCorners may number a board from the opposite corner in one view; compare grid
    axes."""
    return float(np.dot(left[-1] - left[0], right[-1] - right[0])) >= 0


def _project(
    object_points: np.ndarray, rvec: np.ndarray, tvec: np.ndarray, K: np.ndarray, D: np.ndarray
) -> np.ndarray:
    return cv2.projectPoints(object_points, rvec, tvec, K, D)[0].reshape(-1, 2)


def calibrate(
    left_paths: Sequence[str | Path],
    right_paths: Sequence[str | Path],
    board: BoardSpec,
    rational: bool = True,
    progress=None,
    cancel=None,
    *,
    alpha: float = DEFAULT_ALPHA,
    min_pairs: int = MIN_PAIRS,
) -> StereoCalibration:
    """Calibrate a stereo rig from chessboard pairs (3.2.1.1-3.2.1.4).

    Pairs are matched by position in the two lists. A pair is skipped (and listed
    in ``skipped_pairs`` with the reason) when either view does not show the board;
    fewer than ``min_pairs`` usable pairs is an :class:`InputError`.

    ``rational`` selects ``CALIB_RATIONAL_MODEL`` (eq. 23, the method's choice: k1..k6,
    p1, p2) or the standard model of eq. 22 (k1, k2, k3, p1, p2).

    ``alpha`` is stereoRectify's free scaling. The default -1 keeps the rectified
    focal length at the cameras' own (no zoom): thin lines keep their width in
    pixels, and the invalid border left by undistortion is removed by the common-ROI
    crop of 3.2.1.4 instead. alpha = 0 zooms in until no invalid pixel remains
    (up-sampling, the ROIs become the whole image); alpha = 1 keeps every source
    pixel (down-sampling, large invalid corners that the crop then removes).

    OpenCV 5.1's ``stereoCalibrate`` silently truncates distortion vectors to the
    five coefficients of eq. 22, so with the rational model it would optimise R, T
    against the wrong model (measured on the real boards: stereo RMS 11.7 px with
    k3..k6 free instead of 0.18 px). The corners are therefore first undistorted
    with each camera's full model (``undistortPoints`` with P = K), then
    ``stereoCalibrate`` runs with ``CALIB_FIX_INTRINSIC`` on those ideal points
    and zero distortion. The stereo RMS and per-pair errors reported are then
    recomputed with the full model (``projectPoints`` of the raw corners).
    """
    lefts = [Path(p) for p in left_paths]
    rights = [Path(p) for p in right_paths]
    if not lefts or not rights:
        raise InputError(
            "no calibration images given (both the left and the right list must be non-empty)"
        )
    if len(lefts) != len(rights):
        raise InputError(
            f"{len(lefts)} left images but {len(rights)} right images: pairs need one of each "
            f"(first left {lefts[0]}, first right {rights[0]})"
        )
    if isinstance(min_pairs, bool) or not isinstance(min_pairs, int) or min_pairs < 1:
        raise ParameterError(f"min_pairs must be a whole number >= 1, got {min_pairs!r}")
    if not isinstance(alpha, (int, float)) or not (alpha == -1 or 0 <= alpha <= 1):
        raise ParameterError(f"alpha must be -1 or lie in [0, 1], got {alpha!r}")

    size: tuple[int, int] | None = None
    size_source: Path | None = None
    used: list[tuple[Path, Path, np.ndarray, np.ndarray]] = []
    skipped: list[str] = []
    n = len(lefts)
    for i, (lp, rp) in enumerate(zip(lefts, rights, strict=True)):
        report(progress, 0.7 * i / n, f"finding the board in {lp.name}", cancel)
        views = []
        for path in (lp, rp):
            grey = read_image(path, "grey")
            shape = (grey.shape[1], grey.shape[0])
            if size is None:
                size, size_source = shape, path
            elif shape != size:
                raise InputError(
                    f"{path}: image is {shape[0]}x{shape[1]} but {size_source} is "
                    f"{size[0]}x{size[1]}: all calibration images must have one size"
                )
            views.append(find_board(grey, board))
        corners_left, corners_right = views
        if corners_left is None or corners_right is None:
            where = (
                "both views"
                if corners_left is None and corners_right is None
                else ("the left view" if corners_left is None else "the right view")
            )
            skipped.append(f"{_pair_name(lp, rp)}: board not found in {where}")
            continue
        if not _same_direction(corners_left, corners_right):
            corners_right = corners_right[::-1].copy()
        used.append((lp, rp, corners_left, corners_right))

    if not used:
        folder = lefts[0].parent
        raise InputError(
            f"{folder}: the board ({board}) was found in none of the {n} pairs "
            f"(first pair {_pair_name(lefts[0], rights[0])}); check --board: "
            "it counts inner corners, e.g. a board of 10x7 squares has 9x6"
        )
    if len(used) < min_pairs:
        raise InputError(
            f"{lefts[0].parent}: only {len(used)} of {n} pairs show the board ({board}) in both "
            f"views, at least {min_pairs} are needed; skipped: " + "; ".join(skipped)
        )
    assert size is not None  # set by the first image read
    report(progress, 0.7, "calibrating the left camera", cancel)

    objects = [board.object_points() for _ in used]
    left_corners = [u[2] for u in used]
    right_corners = [u[3] for u in used]
    flags = cv2.CALIB_RATIONAL_MODEL if rational else 0
    cams = []
    for k, corners in enumerate((left_corners, right_corners)):
        try:
            # the stubs miss that None outputs (camera matrix, distortion) are allocated
            rms, K, D, rvecs, tvecs, _, _, view_errors = cv2.calibrateCameraExtended(  # type: ignore[call-overload]
                objects, corners, size, None, None, flags=flags, criteria=_SOLVER_CRITERIA
            )
        except cv2.error as exc:
            raise InputError(
                f"{lefts[0].parent}: calibrateCamera failed for the "
                f"{'left' if k == 0 else 'right'} camera ({exc.err})"
            ) from None
        cams.append((float(rms), K, D.reshape(1, -1), view_errors.ravel()))
        report(
            progress,
            0.8 + 0.05 * k,
            "calibrating the right camera" if k == 0 else "stereo calibration",
            cancel,
        )
    (rms_left, K1, D1, errors_left), (rms_right, K2, D2, errors_right) = cams

    ideal_left = [
        cv2.undistortPoints(c.reshape(-1, 1, 2), K1, D1, P=K1, criteria=_SOLVER_CRITERIA).astype(
            np.float32
        )
        for c in left_corners
    ]
    ideal_right = [
        cv2.undistortPoints(c.reshape(-1, 1, 2), K2, D2, P=K2, criteria=_SOLVER_CRITERIA).astype(
            np.float32
        )
        for c in right_corners
    ]
    zero = np.zeros((1, 5))
    try:
        stereo = cv2.stereoCalibrateExtended(  # type: ignore[call-overload]  # None outputs: as above
            objects,
            ideal_left,
            ideal_right,
            K1,
            zero,
            K2,
            zero,
            size,
            None,
            None,
            flags=cv2.CALIB_FIX_INTRINSIC,
            criteria=_SOLVER_CRITERIA,
        )
    except cv2.error as exc:
        raise InputError(f"{lefts[0].parent}: stereoCalibrate failed ({exc.err})") from None
    R, T, rvecs, tvecs = stereo[5], stereo[6].reshape(3, 1), stereo[9], stereo[10]
    E, F = essential_fundamental(K1, K2, R, T)

    pair_errors, squared = [], []
    for obj, cl, cr, rvec, tvec in zip(
        objects, left_corners, right_corners, rvecs, tvecs, strict=True
    ):
        rvec, tvec = np.asarray(rvec).reshape(3, 1), np.asarray(tvec).reshape(3, 1)
        r_right = cv2.Rodrigues(R @ cv2.Rodrigues(rvec)[0])[0]
        d2 = np.concatenate(
            [
                ((_project(obj, rvec, tvec, K1, D1) - cl) ** 2).sum(1),
                ((_project(obj, r_right, R @ tvec + T, K2, D2) - cr) ** 2).sum(1),
            ]
        )
        squared.append(d2)
        pair_errors.append(float(np.sqrt(d2.mean())))
    rms_stereo = float(np.sqrt(np.concatenate(squared).mean()))
    report(progress, 0.9, "rectification", cancel)

    R1, R2, P1, P2, Q, roi1, roi2 = cv2.stereoRectify(
        K1, D1, K2, D2, size, R, T, flags=cv2.CALIB_ZERO_DISPARITY, alpha=float(alpha)
    )
    common = intersect_rois(roi1, roi2)
    if common[2] == 0 or common[3] == 0:
        raise InputError(
            f"{lefts[0].parent}: the rectified views do not overlap (ROIs {tuple(roi1)} and "
            f"{tuple(roi2)}): the calibration is unusable"
        )
    pair_epipolar, all_rows = [], []
    for cl, cr in zip(left_corners, right_corners, strict=True):
        rows = np.abs(
            cv2.undistortPoints(
                cl.reshape(-1, 1, 2), K1, D1, R=R1, P=P1, criteria=_SOLVER_CRITERIA
            )[:, 0, 1]
            - cv2.undistortPoints(
                cr.reshape(-1, 1, 2), K2, D2, R=R2, P=P2, criteria=_SOLVER_CRITERIA
            )[:, 0, 1]
        )
        all_rows.append(rows)
        pair_epipolar.append(float(rows.mean()))
    report(progress, 1.0, "calibrated", cancel)
    return StereoCalibration(
        image_size=size,
        K1=K1,
        D1=D1,
        K2=K2,
        D2=D2,
        R=R,
        T=T,
        R1=R1,
        R2=R2,
        P1=P1,
        P2=P2,
        Q=Q,
        roi1=as_roi(roi1),
        roi2=as_roi(roi2),
        common_roi=common,
        unit=board.unit,
        E=E,
        F=F,
        rms_left=rms_left,
        rms_right=rms_right,
        rms_stereo=rms_stereo,
        epipolar_error=float(np.concatenate(all_rows).mean()),
        pair_errors=tuple(pair_errors),
        used_pairs=tuple(_pair_name(u[0], u[1]) for u in used),
        skipped_pairs=tuple(skipped),
        left_view_errors=tuple(errors_left),
        right_view_errors=tuple(errors_right),
        pair_epipolar_errors=tuple(pair_epipolar),
        board_corners=board.pattern_size,
        square_size=board.square_size,
        distortion_model="rational" if rational else "standard",
        rectify_alpha=float(alpha),
    )
