"""The raw (unrectified) rig: two cameras with rational lens distortion and a small rotation.

Boards and footage are rendered through it, so calibrating them must give
back its intrinsics, distortion, R and T (3.2.1.1-3.2.1.2). OpenCV's
convention: a left-camera point ``X`` is ``R X + T`` in the right camera;
distortion vectors are the rational model's ``(k1, k2, p1, p2, k3, k4, k5, k6)`` (eq. 23).
"""

from __future__ import annotations

from dataclasses import dataclass

import cv2
import numpy as np

from ..calibration import StereoCalibration, as_roi, essential_fundamental, intersect_rois
from ..errors import ParameterError
from .render import Camera

_UNDISTORT_CRITERIA = (cv2.TERM_CRITERIA_COUNT | cv2.TERM_CRITERIA_EPS, 100, 1e-12)


@dataclass(frozen=True)
class RawRig:
    """Intrinsics ``K1 K2`` (3x3), distortion ``D1 D2`` (8), ``R`` (3x3), ``T`` (3, mm) for
    ``image_size``."""

    image_size: tuple[int, int]
    K1: np.ndarray
    D1: np.ndarray
    K2: np.ndarray
    D2: np.ndarray
    R: np.ndarray
    T: np.ndarray

    def __post_init__(self) -> None:
        for name, shape in (
            ("K1", (3, 3)),
            ("K2", (3, 3)),
            ("R", (3, 3)),
            ("D1", (8,)),
            ("D2", (8,)),
            ("T", (3,)),
        ):
            value = np.array(getattr(self, name), np.float64).reshape(shape)
            value.flags.writeable = False
            object.__setattr__(self, name, value)
        w, h = (int(v) for v in self.image_size)
        object.__setattr__(self, "image_size", (w, h))
        if np.linalg.norm(self.T) <= 0:
            raise ParameterError(f"rig baseline T = {self.T.tolist()!r}: the cameras must be apart")

    @classmethod
    def default(
        cls, image_size: tuple[int, int] = (1920, 1080), baseline_mm: float = 30.0
    ) -> RawRig:
        """A small rig like the method's: 30 mm baseline, barrel distortion, cameras off by about a
        degree."""
        if not baseline_mm > 0:
            raise ParameterError(f"baseline_mm = {baseline_mm!r}: must be a positive length in mm")
        w, h = image_size
        s = w / 1920.0
        K1 = np.array([[1000.0 * s, 0, 955.0 * s], [0, 1002.0 * s, 548.0 * h / 1080], [0, 0, 1]])
        K2 = np.array([[1004.0 * s, 0, 970.0 * s], [0, 1005.5 * s, 541.0 * h / 1080], [0, 0, 1]])
        D1 = np.array([-0.11, 0.045, 0.0006, -0.0004, -0.003, 0.06, 0.012, 0.0])
        D2 = np.array([-0.105, 0.04, -0.0003, 0.0005, -0.002, 0.055, 0.01, 0.0])
        R = cv2.Rodrigues(np.radians([0.35, -0.6, 0.25]))[0]
        T = np.array([-baseline_mm, 0.18, -0.25])
        return cls((w, h), K1, D1, K2, D2, R, T)

    def scaled(self, image_size: tuple[int, int]) -> RawRig:
        """The same rig with its sensor read out at another resolution (intrinsics scaled)."""
        sx = image_size[0] / self.image_size[0]
        sy = image_size[1] / self.image_size[1]
        scale = np.diag([sx, sy, 1.0])
        return RawRig(
            image_size, scale @ self.K1, self.D1, scale @ self.K2, self.D2, self.R, self.T
        )

    @property
    def baseline(self) -> float:
        return float(np.linalg.norm(self.T))

    def camera_pose(self, view: str) -> tuple[np.ndarray, np.ndarray]:
        """(rotation world->camera, centre) of a view in the left camera's frame."""
        if view == "left":
            return np.eye(3), np.zeros(3)
        return self.R, -self.R.T @ self.T

    def intrinsics(self, view: str) -> tuple[np.ndarray, np.ndarray]:
        return (self.K1, self.D1) if view == "left" else (self.K2, self.D2)

    @classmethod
    def from_dict(cls, doc: dict) -> RawRig:
        """The rig of :meth:`to_dict` (as recorded in ``sync_truth.json`` and ``boards.json``)."""
        return cls(
            tuple(doc["image_size"]), doc["K1"], doc["D1"], doc["K2"], doc["D2"], doc["R"], doc["T"]
        )

    def calibration(self) -> StereoCalibration:
        """The :class:`~pipeline.calibration.StereoCalibration` a perfect calibration of this rig
        gives.

        Its true K, D, R, T at :attr:`image_size`, rectified by ``cv2.stereoRectify``
        (zero disparity at infinity, ``alpha = -1``) as :func:`pipeline.calibration.calibrate` does.
        """
        D1, D2, T = self.D1.reshape(1, -1), self.D2.reshape(1, -1), self.T.reshape(3, 1)
        R1, R2, P1, P2, Q, roi1, roi2 = cv2.stereoRectify(
            self.K1,
            D1,
            self.K2,
            D2,
            self.image_size,
            self.R,
            T,
            flags=cv2.CALIB_ZERO_DISPARITY,
            alpha=-1,
        )
        E, F = essential_fundamental(self.K1, self.K2, self.R, T)
        return StereoCalibration(
            image_size=self.image_size,
            K1=self.K1,
            D1=D1,
            K2=self.K2,
            D2=D2,
            R=self.R,
            T=T,
            R1=R1,
            R2=R2,
            P1=P1,
            P2=P2,
            Q=Q,
            roi1=as_roi(roi1),
            roi2=as_roi(roi2),
            common_roi=intersect_rois(roi1, roi2),
            unit="mm",
            E=E,
            F=F,
        )

    def to_dict(self) -> dict:
        return {
            "image_size": list(self.image_size),
            "K1": self.K1.tolist(),
            "D1": self.D1.tolist(),
            "K2": self.K2.tolist(),
            "D2": self.D2.tolist(),
            "R": self.R.tolist(),
            "T": self.T.tolist(),
            "unit": "mm",
            "distortion_model": "rational (k1 k2 p1 p2 k3 k4 k5 k6)",
            "convention": "X_right = R X_left + T",
        }


class DistortedView:
    """One raw camera: where each raw pixel's ray goes, and the ideal pinhole canvas that covers
    them.

    ``ideal`` is a distortion-free camera with the same focal lengths and a
    canvas large enough to hold every raw pixel's undistorted position (its
    focal lengths times ``scale``: below 1 the canvas has about as many pixels
    as the raw image, where the lens squeezes the field anyway);
    :meth:`distort` resamples an image rendered by it into the raw image.
    """

    def __init__(self, rig: RawRig, view: str, margin: int = 4, scale: float = 1.0):
        self.K, self.D = rig.intrinsics(view)
        w, h = rig.image_size
        self.size = (w, h)
        ys, xs = np.mgrid[0:h, 0:w].astype(np.float64)
        raw = np.stack([xs.ravel(), ys.ravel()], axis=1).reshape(-1, 1, 2)
        norm = cv2.undistortPoints(
            raw, self.K, self.D, None, None, None, _UNDISTORT_CRITERIA
        ).reshape(h, w, 2)
        self.normalised = norm.astype(
            np.float64
        )  # (h, w, 2) ideal x/z, y/z of each raw pixel centre
        fx, fy = self.K[0, 0] * scale, self.K[1, 1] * scale
        lo = norm.reshape(-1, 2).min(axis=0)
        hi = norm.reshape(-1, 2).max(axis=0)
        cx = -lo[0] * fx + margin
        cy = -lo[1] * fy + margin
        iw = int(np.ceil((hi[0] - lo[0]) * fx)) + 2 * margin + 1
        ih = int(np.ceil((hi[1] - lo[1]) * fy)) + 2 * margin + 1
        self.ideal_K = np.array([[fx, 0, cx], [0, fy, cy], [0, 0, 1.0]])
        self.ideal_size = (iw, ih)
        self.map_x = (norm[:, :, 0] * fx + cx).astype(np.float32)
        self.map_y = (norm[:, :, 1] * fy + cy).astype(np.float32)

    def ideal_camera(self, R: np.ndarray, C: np.ndarray) -> Camera:
        return Camera(self.ideal_K, self.ideal_size, R, C)

    def distort(self, image: np.ndarray, interpolation: int = cv2.INTER_LINEAR) -> np.ndarray:
        """Resample an image of :meth:`ideal_camera` into this raw camera (lens distortion
        applied)."""
        return cv2.remap(
            image, self.map_x, self.map_y, interpolation, borderMode=cv2.BORDER_REPLICATE
        )
