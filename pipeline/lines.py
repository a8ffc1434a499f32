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
        top, left, region = line_region(self, shape)
        out = np.zeros(shape[:2], dtype=bool)
        out[top : top + region.shape[0], left : left + region.shape[1]] = region
        return out

    def pixel_indices(self, shape: tuple[int, int]) -> np.ndarray:
        """``np.flatnonzero(self.mask(shape))`` without an image-sized mask (ascending)."""
        top, left, region = line_region(self, shape)
        rows, cols = np.nonzero(region)
        return (rows + top) * int(shape[1]) + (cols + left)


def max_in_square(image: np.ndarray, xs: np.ndarray, ys: np.ndarray) -> np.ndarray:
    """The maximum of ``image`` (values >= 0) over the 3 x 3 square around each pixel ``(xs, ys)``,
    reading only those squares; neighbours beyond the image are left out (0 where none is inside).

    For pixels inside the image it is ``cv2.dilate(image, 3x3)[ys, xs]``.
    """
    height, width = image.shape[:2]
    out = np.zeros(len(xs), image.dtype)
    for dy, dx in np.ndindex(3, 3):
        col, row = xs + dx - 1, ys + dy - 1
        inside = (col >= 0) & (col < width) & (row >= 0) & (row < height)
        out[inside] = np.maximum(out[inside], image[row[inside], col[inside]])
    return out


def draw_line_region(
    canvas: np.ndarray, line: LineCandidate, value: int, origin: tuple[int, int] = (0, 0)
) -> None:
    """Fill the region between a line's borders into ``canvas`` with ``value`` (in place).

    ``origin``: the image pixel ``(x, y)`` at the canvas's first row and column.
    """
    shift = np.array(origin, np.int32)
    if len(line.pairs):
        side1, side2 = _rounded_sides(line)
        cv2.fillPoly(canvas, [np.concatenate([side1, side2[::-1]]) - shift], int(value))
        for side in (side1, side2):
            cv2.polylines(canvas, [side - shift], False, int(value), 1)
    for border in (line.border1, line.border2):
        border = border - shift
        inside = (
            (border[:, 0] >= 0)
            & (border[:, 0] < canvas.shape[1])
            & (border[:, 1] >= 0)
            & (border[:, 1] < canvas.shape[0])
        )
        canvas[border[inside, 1], border[inside, 0]] = value


def _rounded_sides(line: LineCandidate) -> tuple[np.ndarray, np.ndarray]:
    """The border points of ``line.pairs`` rounded to pixels (int32), as they are drawn."""
    return (
        np.round(line.pairs[:, 0:2]).astype(np.int32),
        np.round(line.pairs[:, 2:4]).astype(np.int32),
    )


def line_region(line: LineCandidate, shape: tuple[int, int]) -> tuple[int, int, np.ndarray]:
    """``(top, left, region)``: the line's pixels (:meth:`LineCandidate.mask`) in the smallest
    box of an image of ``shape`` holding them, so a line costs its box, not the image.

    Drawing never reaches beyond the points drawn (polygon and polyline
    vertices, border pixels), so the box is their bounding box; a line with
    a point outside the image is drawn on the whole image (where OpenCV clips).
    """
    h, w = int(shape[0]), int(shape[1])
    points = [line.border1, line.border2]
    if len(line.pairs):
        points += list(_rounded_sides(line))
    xy = np.concatenate(points) if points else np.zeros((0, 2), np.int32)
    if not len(xy):
        return 0, 0, np.zeros((0, 0), bool)
    (x0, y0), (x1, y1) = xy.min(axis=0), xy.max(axis=0)
    if x0 < 0 or y0 < 0 or x1 >= w or y1 >= h:
        x0, y0, x1, y1 = 0, 0, w - 1, h - 1
    region = np.zeros((int(y1 - y0) + 1, int(x1 - x0) + 1), np.uint8)
    draw_line_region(region, line, 1, (int(x0), int(y0)))
    return int(y0), int(x0), region.view(bool)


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
