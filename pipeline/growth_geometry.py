"""Geometry of growing (3.2.7), batched over tries: straight fits and fanned predictions
(Figures 93, 96), edge crossings of a catheter path, samples along predictions, eq. 69 and 71."""

from __future__ import annotations

from typing import TYPE_CHECKING

import numpy as np

from .merging import sample_map

if TYPE_CHECKING:
    from .depth import LazyMap


def straight_fits(points: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Total least-squares lines through ordered point sets ``(B, M, 2)``, extreme last.

    Returns per set the extreme projected on the line, the unit direction
    pointing out of the extreme and the unit normal (direction rotated by
    +90 deg), each ``(B, 2)``. One batched SVD: each set gives the same bits
    as a fit of its own.
    """
    mean = points.mean(axis=1)
    _, _, vt = np.linalg.svd(points - mean[:, None], full_matrices=False)
    direction = vt[:, 0]
    outward = np.sum((points[:, -1] - points[:, 0]) * direction, axis=1)
    direction = np.where(outward[:, None] < 0, -direction, direction)
    normal = np.stack([-direction[:, 1], direction[:, 0]], axis=1)
    start = mean + np.sum((points[:, -1] - mean) * direction, axis=1)[:, None] * direction
    return start, direction, normal


def fan_predictions(
    start, direction, normal, length: int, offsets: np.ndarray, fan_length
) -> np.ndarray:
    """``length`` points predicted 1 px apart per set, lateral offsets growing linearly (Figure 93 /
    96).

    Prediction ``c`` of set ``b`` is ``start + t d + (offsets[c] t / fan_length[b]) n``,
    ``t = 1..length``: the offset is reached ``fan_length`` px out, so a
    shortened prediction keeps the directions of the full one; shape
    ``(B, len(offsets), length, 2)`` for ``start``, ``direction``, ``normal`` of shape ``(B, 2)``.
    """
    t = np.arange(1, length + 1, dtype=np.float64)
    fan = np.asarray(fan_length, dtype=np.float64).reshape(-1, 1)
    lateral = np.asarray(offsets, dtype=np.float64)[None, :, None] * (t[None, :] / fan)[:, None, :]
    return (
        start[:, None, None]
        + t[None, None, :, None] * direction[:, None, None]
        + lateral[..., None] * normal[:, None, None]
    )


def edge_directions(edge_map: np.ndarray, col: np.ndarray, row: np.ndarray, radius: int = 2):
    """Local direction of the edge through each given edge pixel: principal axis of the edge pixels
    around it.

    Returns the angle (rad, undirected) and whether the edge pixels there
    have a clear direction (an isolated pixel or a blob has none).
    """
    h, w = edge_map.shape
    d = np.arange(-radius, radius + 1)
    dy, dx = (g.ravel() for g in np.meshgrid(d, d, indexing="ij"))
    cc, rr = col[:, None] + dx[None], row[:, None] + dy[None]
    ok = (cc >= 0) & (cc < w) & (rr >= 0) & (rr < h)
    weight = np.zeros(cc.shape)
    weight[ok] = edge_map[rr[ok], cc[ok]]
    # the weighted moment sums in one product (sums of small integers: exact in any order)
    sums = weight @ np.stack([np.ones(len(dx)), dx, dy, dx * dx, dy * dy, dx * dy], axis=1).astype(
        np.float64
    )
    n = sums[:, 0]
    mx, my = sums[:, 1] / n, sums[:, 2] / n
    cxx = sums[:, 3] / n - mx * mx
    cyy = sums[:, 4] / n - my * my
    cxy = sums[:, 5] / n - mx * my
    angle = 0.5 * np.arctan2(2 * cxy, cxx - cyy)
    spread = np.sqrt((cxx - cyy) ** 2 + 4 * cxy**2)  # eigenvalue difference
    clear = (n >= 3) & (spread > 0.5 * (cxx + cyy))
    return angle, clear


def edge_crossings(
    edge_map: np.ndarray, start: np.ndarray, ends: np.ndarray, parallel_angle: float = 0.0
) -> tuple[np.ndarray, np.ndarray]:
    """Edge pixels blocking the segments from ``start[b]`` to each ``ends[b, c]``; whether each
    stays inside.

    ``start`` is ``(B, 2)``, ``ends`` ``(B, C, 2)``; returns two ``(B, C)``
    arrays. The segments of set ``b`` are sampled every half pixel of its
    longest one; a diagonal step between two samples counts as a crossing
    when both pixels beside it are edges (an 8-connected edge passed through
    its corner). An edge pixel whose edge runs within ``parallel_angle`` of
    the segment does not block it: the centre of a line may hold an edge
    along it (the shading of a round conductor) as long as it "does not
    block the path" (3.2.7.1).
    """
    h, w = edge_map.shape
    delta = ends - start[:, None]
    lengths = np.linalg.norm(delta, axis=2)
    n = np.maximum(np.ceil(2 * lengths.max(axis=1)).astype(np.int64), 1)  # samples per set
    f = np.arange(1, int(n.max()) + 1, dtype=np.float64)[None, :] / n[:, None]  # (B, N)
    sampled = (np.arange(f.shape[1])[None, :] < n[:, None])[:, None, :]  # (B, 1, N)
    pts = start[:, None, None] + f[:, None, :, None] * delta[:, :, None, :]  # (B, C, N, 2)
    col = np.rint(pts[..., 0]).astype(np.int64)
    row = np.rint(pts[..., 1]).astype(np.int64)
    inside = np.all((col >= 0) & (col < w) & (row >= 0) & (row < h) | ~sampled, axis=2)
    col, row = np.minimum(np.maximum(col, 0), w - 1), np.minimum(np.maximum(row, 0), h - 1)
    hits = edge_map[row, col] & sampled
    first_col = np.broadcast_to(
        np.rint(start[:, 0]).astype(np.int64)[:, None, None], col.shape[:2] + (1,)
    )
    first_row = np.broadcast_to(
        np.rint(start[:, 1]).astype(np.int64)[:, None, None], col.shape[:2] + (1,)
    )
    c0 = np.minimum(np.maximum(np.concatenate([first_col, col[..., :-1]], axis=2), 0), w - 1)
    r0 = np.minimum(np.maximum(np.concatenate([first_row, row[..., :-1]], axis=2), 0), h - 1)
    diagonal = (np.abs(col - c0) == 1) & (np.abs(row - r0) == 1) & sampled
    corner = diagonal & edge_map[r0, col] & edge_map[row, c0]
    if parallel_angle > 0 and np.any(hits):
        b, c, s = np.nonzero(hits)
        angle, clear = edge_directions(edge_map, col[b, c, s], row[b, c, s])
        seg = np.arctan2(ends[b, c, 1] - start[b, 1], ends[b, c, 0] - start[b, 0])
        diff = np.abs(np.mod(angle - seg + np.pi / 2, np.pi) - np.pi / 2)
        along = clear & (diff <= parallel_angle)
        hits[b[along], c[along], s[along]] = False
    # a pixel visited by several consecutive samples counts once
    first = np.concatenate(
        [
            np.ones(col.shape[:2] + (1,), bool),
            (col[..., 1:] != col[..., :-1]) | (row[..., 1:] != row[..., :-1]),
        ],
        axis=2,
    )
    return (hits & first).sum(axis=2) + corner.sum(axis=2), inside


def bilinear(image: np.ndarray, xy: np.ndarray) -> np.ndarray:
    """Bilinear samples of ``image`` at ``(x, y)`` (NaN outside), so sub-pixel border offsets are
    told apart."""
    xy = np.asarray(xy, dtype=np.float64).reshape(-1, 2)
    h, w = image.shape
    x, y = xy[:, 0], xy[:, 1]
    inside = (x >= 0) & (x <= w - 1) & (y >= 0) & (y <= h - 1)
    x0 = np.minimum(np.maximum(np.floor(x), 0), w - 2).astype(np.int64)
    y0 = np.minimum(np.maximum(np.floor(y), 0), h - 2).astype(np.int64)
    fx, fy = np.minimum(np.maximum(x - x0, 0), 1), np.minimum(np.maximum(y - y0, 0), 1)
    top = image[y0, x0] * (1 - fx) + image[y0, x0 + 1] * fx
    bottom = image[y0 + 1, x0] * (1 - fx) + image[y0 + 1, x0 + 1] * fx
    out = top * (1 - fy) + bottom * fy
    return np.where(inside, out, np.nan)


def median_of_three(values: np.ndarray) -> np.ndarray:
    """3-sample median filter along the last axis, edges repeated (along a predicted border,
    3.2.7.2).

    What ``scipy.ndimage.median_filter`` with size 3 along that axis and
    ``mode="nearest"`` returns, as three min/max operations: the filter's
    per-call setup cost more than the filtering of these short rows.
    """
    before = np.concatenate([values[..., :1], values[..., :-1]], axis=-1)
    after = np.concatenate([values[..., 1:], values[..., -1:]], axis=-1)
    return np.maximum(np.minimum(before, values), np.minimum(np.maximum(before, values), after))


def width_weight(predicted, measured) -> np.ndarray:
    """K of eq. 71: 1 while the squared width error is at most 1 px^2, else its inverse (1 where no
    width is predicted); ``predicted`` and ``measured`` broadcast."""
    predicted = np.asarray(predicted, dtype=np.float64)
    with np.errstate(invalid="ignore"):
        sq = (predicted - np.asarray(measured, dtype=np.float64)) ** 2
        return np.where(
            np.isfinite(predicted), np.where(sq <= 1.0, 1.0, 1.0 / np.maximum(sq, 1e-12)), 1.0
        )


def real_world_thickness(
    line_pairs: np.ndarray, disparity: np.ndarray | LazyMap, focal_px: float, baseline: float
) -> float:
    """RWT of eq. 69: median of ``z w / f`` over the line's pairs, z from the centre disparity (z =
    f B / d)."""
    centre = 0.5 * (line_pairs[:, 0:2] + line_pairs[:, 2:4])
    width = np.linalg.norm(line_pairs[:, 0:2] - line_pairs[:, 2:4], axis=1)
    d = sample_map(disparity, centre)
    ok = np.isfinite(d) & (d > 0)
    if not np.any(ok):
        return float("nan")
    z = focal_px * baseline / d[ok]
    return float(np.median(z * width[ok] / focal_px))
