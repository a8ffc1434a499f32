"""Energy line candidates and the records stages keep about them.

Shared by 2D detection (3.2.3), 3D filtering (3.2.5), merging (3.2.6),
growing (3.2.7), the outputs and the evaluation, so that a candidate keeps
its identity from the stage that found it to the stage that removed it.
Point arrays are ``(N, 2)`` in ``(x, y)`` order.
"""

from __future__ import annotations

from dataclasses import dataclass, field

import cv2
import numpy as np


def frozen_array(values, dtype=None) -> np.ndarray:
    """A read-only copy, so frozen dataclasses really are immutable."""
    array = np.array(values, dtype=dtype, copy=True)
    array.flags.writeable = False
    return array


@dataclass(frozen=True)
class BorderFit:
    """A rotated, shifted parabola (eq. 36) fitted as in 3.2.3.1.

    Points are rotated by ``angle`` (alpha) into ``(u, v)`` with
    ``u = x cos(alpha) + y sin(alpha)``, ``v = -x sin(alpha) + y cos(alpha)``;
    there ``v = a0 + a1 u + a2 u^2`` (eq. 39) over ``u_range``.
    """

    angle: float
    coefficients: tuple[float, float, float]
    mse: float
    u_range: tuple[float, float]

    def to_rotated(self, xy: np.ndarray) -> np.ndarray:
        c, s = np.cos(self.angle), np.sin(self.angle)
        xy = np.asarray(xy, dtype=np.float64).reshape(-1, 2)
        return np.stack([xy[:, 0] * c + xy[:, 1] * s, -xy[:, 0] * s + xy[:, 1] * c], axis=1)

    def from_rotated(self, uv: np.ndarray) -> np.ndarray:
        c, s = np.cos(self.angle), np.sin(self.angle)
        uv = np.asarray(uv, dtype=np.float64).reshape(-1, 2)
        return np.stack([uv[:, 0] * c - uv[:, 1] * s, uv[:, 0] * s + uv[:, 1] * c], axis=1)

    def v(self, u: np.ndarray) -> np.ndarray:
        a0, a1, a2 = self.coefficients
        u = np.asarray(u, dtype=np.float64)
        return a0 + a1 * u + a2 * u * u

    def slope(self, u: np.ndarray) -> np.ndarray:
        """dv/du, the first derivative validated in 3.2.3.3 and compared by eq. 48."""
        _, a1, a2 = self.coefficients
        return a1 + 2.0 * a2 * np.asarray(u, dtype=np.float64)

    def normal_angle(self, u: np.ndarray) -> np.ndarray:
        """Direction of the normal in image coordinates (eq. 46): atan(dp/dx) + alpha + pi/2."""
        return np.arctan(self.slope(u)) + self.angle + np.pi / 2

    def points(self, step: float = 1.0) -> np.ndarray:
        """The fitted curve sampled every ``step`` along u, in image ``(x, y)``."""
        lo, hi = self.u_range
        n = max(int(np.ceil((hi - lo) / step)) + 1, 2)
        u = np.linspace(lo, hi, n)
        return self.from_rotated(np.stack([u, self.v(u)], axis=1))


@dataclass(frozen=True)
class LineCandidate:
    """Two borders B1 and B2 of one energy line (3.2.3) and what they imply.

    ``pairs`` are matching border points ``(x1, y1, x2, y2)`` (Fig. 87),
    ``centre`` their midpoints (the centre curve, eq. 58) and
    ``thickness_px`` their Euclidean distances (the ``w`` of eq. 54).
    ``source_ids`` lists the 2D candidates this line was made from (several
    after merging).
    """

    id: int
    border1: np.ndarray
    border2: np.ndarray
    fit1: BorderFit
    fit2: BorderFit
    pairs: np.ndarray
    centre: np.ndarray
    thickness_px: np.ndarray
    source_ids: tuple[int, ...] = ()

    def __post_init__(self) -> None:
        object.__setattr__(self, "border1", frozen_array(self.border1, np.int32).reshape(-1, 2))
        object.__setattr__(self, "border2", frozen_array(self.border2, np.int32).reshape(-1, 2))
        object.__setattr__(self, "pairs", frozen_array(self.pairs, np.float64).reshape(-1, 4))
        object.__setattr__(self, "centre", frozen_array(self.centre, np.float64).reshape(-1, 2))
        object.__setattr__(
            self, "thickness_px", frozen_array(self.thickness_px, np.float64).reshape(-1)
        )
        if not self.source_ids:
            object.__setattr__(self, "source_ids", (self.id,))

    @property
    def length_px(self) -> float:
        if len(self.centre) < 2:
            return 0.0
        return float(np.sum(np.linalg.norm(np.diff(self.centre, axis=0), axis=1)))

    def mask(self, shape: tuple[int, int]) -> np.ndarray:
        """The line's pixels: the region between its borders, borders included (bool, ``shape``)."""
        out = np.zeros(shape[:2], dtype=np.uint8)
        draw_line_region(out, self, 1)
        return out.astype(bool)


def draw_line_region(canvas: np.ndarray, line: LineCandidate, value: int) -> None:
    """Fill the region between a line's borders into ``canvas`` with ``value`` (in place)."""
    if len(line.pairs):
        side1 = line.pairs[:, 0:2]
        side2 = line.pairs[:, 2:4][::-1]
        polygon = np.round(np.concatenate([side1, side2])).astype(np.int32)
        cv2.fillPoly(canvas, [polygon], int(value))
        for side in (line.pairs[:, 0:2], line.pairs[:, 2:4]):
            cv2.polylines(canvas, [np.round(side).astype(np.int32)], False, int(value), 1)
    for border in (line.border1, line.border2):
        inside = (
            (border[:, 0] >= 0)
            & (border[:, 0] < canvas.shape[1])
            & (border[:, 1] >= 0)
            & (border[:, 1] < canvas.shape[0])
        )
        canvas[border[inside, 1], border[inside, 0]] = value


def lines_to_instance_mask(lines, shape: tuple[int, int]) -> np.ndarray:
    """16-bit instance image: 0 background, k = the k-th line (1-based) of ``lines``."""
    out = np.zeros(shape[:2], dtype=np.uint16)
    for k, line in enumerate(lines, start=1):
        draw_line_region(out, line, k)
    return out


@dataclass(frozen=True)
class Rejection:
    """Why a stage removed something: which test, the measured value and the limit it broke.

    ``subject`` is ``"component"`` (an edge component, before it became a
    candidate) or ``"candidate"``; ``subject_id`` its label or candidate id;
    ``pixels`` the ``(x, y)`` pixels concerned, for drawing and attribution.
    """

    stage: str
    subject: str
    subject_id: int
    test: str
    measured: float
    limit: float
    pixels: np.ndarray = field(default_factory=lambda: np.zeros((0, 2), np.int32))
    detail: str = ""

    def __post_init__(self) -> None:
        object.__setattr__(self, "pixels", frozen_array(self.pixels, np.int32).reshape(-1, 2))

    def describe(self) -> str:
        text = f"{self.stage}: {self.test} = {self.measured:.4g} (limit {self.limit:.4g})"
        return text + (f"; {self.detail}" if self.detail else "")
