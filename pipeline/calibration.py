"""Stereo calibration of a rig (3.2.1.1-3.2.1.2) and its rectification (3.2.1.3-3.2.1.4).

The :class:`StereoCalibration` record holds everything later stages need:
intrinsics and distortion of both cameras, R/T/E/F between them, the
rectification R1 R2 P1 P2 Q, the valid ROIs and their intersection (the
common ROI), the quality figures and the length unit of T.
"""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np

from .lines import frozen_array

LENGTH_UNITS_IN_CM = {"mm": 0.1, "cm": 1.0, "m": 100.0}
"""Centimetres per unit, for the units a calibration may state. ``"unit"`` means unknown."""


def length_in_cm(value: float, unit: str) -> float:
    """Convert a length in ``unit`` to centimetres (the unit of TABLE 7's Wmin/Wmax)."""
    from .errors import InputError

    if unit not in LENGTH_UNITS_IN_CM:
        raise InputError(f"the calibration's length unit is {unit!r}: 3D measurements need mm, cm or m "
                         "(calibrate with --square and --unit)")
    return value * LENGTH_UNITS_IN_CM[unit]


@dataclass(frozen=True)
class StereoCalibration:
    """One rig's calibration; matrices follow OpenCV's conventions and names (K = M in its files)."""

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
    skipped_pairs: tuple[str, ...] = ()

    def __post_init__(self) -> None:
        for name in ("K1", "D1", "K2", "D2", "R", "T", "R1", "R2", "P1", "P2", "Q", "E", "F"):
            object.__setattr__(self, name, frozen_array(getattr(self, name), np.float64))
        object.__setattr__(self, "T", self.T.reshape(3, 1))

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

    @classmethod
    def ideal(cls, image_size: tuple[int, int], focal_px: float, baseline: float,
              cx: float | None = None, cy: float | None = None, unit: str = "mm") -> "StereoCalibration":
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
        Q = np.array([[1, 0, 0, -cx], [0, 1, 0, -cy], [0, 0, 0, focal_px], [0, 0, 1.0 / baseline, 0]])
        T = np.array([[-baseline], [0.0], [0.0]])
        E = np.array([[0, 0, 0], [0, 0, baseline], [0, -baseline, 0]], dtype=np.float64)
        Kinv = np.linalg.inv(K)
        F = Kinv.T @ E @ Kinv
        roi = (0, 0, int(w), int(h))
        return cls(image_size=(int(w), int(h)), K1=K, D1=np.zeros((1, 5)), K2=K, D2=np.zeros((1, 5)),
                   R=np.eye(3), T=T, R1=np.eye(3), R2=np.eye(3), P1=P1, P2=P2, Q=Q,
                   roi1=roi, roi2=roi, common_roi=roi, unit=unit, E=E, F=F,
                   rms_left=0.0, rms_right=0.0, rms_stereo=0.0, epipolar_error=0.0)
