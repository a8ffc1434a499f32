"""Hand-built scenes with exact truth for the merging and growing tests.

A bright sky with dark energy lines of known centre curve, width and
disparity, and optional occluders (nearer disparity). Edges come from
cv2.Canny, the gradient magnitude from cv2.Sobel; the stage inputs are plain
namespaces with the attribute names of the stage contract (DepthEstimate,
FeatureExtraction, PreprocessedPair).
"""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass, field
from types import SimpleNamespace

import cv2
import numpy as np

from pipeline.curve_fit import fit_rotated_parabola
from pipeline.lines import LineCandidate

FOCAL_PX = 1000.0
BASELINE_MM = 30.0
SKY_DISPARITY = 4.0


@dataclass
class Curve:
    """Centre curve y(x) over [x0, x1], drawn ``width`` px thick with ``disparity`` px."""

    y: Callable[[np.ndarray], np.ndarray]
    x0: float
    x1: float
    width: int = 8
    disparity: float = 20.0
    colour: tuple[int, int, int] = (55, 55, 60)

    def points(self, x0=None, x1=None, step=0.25) -> np.ndarray:
        x = np.arange(self.x0 if x0 is None else x0, (self.x1 if x1 is None else x1) + 1e-9, step)
        return np.stack([x, self.y(x)], axis=1)

    def normal(self, x: np.ndarray) -> np.ndarray:
        dy = self.y(x + 0.5) - self.y(x - 0.5)
        t = np.stack([np.ones_like(x), dy], axis=1)
        t /= np.linalg.norm(t, axis=1, keepdims=True)
        return np.stack([-t[:, 1], t[:, 0]], axis=1)


@dataclass
class Scene:
    rgb: np.ndarray
    disparity: np.ndarray
    masks: list[np.ndarray]
    edge_map: np.ndarray
    magnitude: np.ndarray
    curves: list[Curve] = field(default_factory=list)

    @property
    def depth(self):
        valid = np.isfinite(self.disparity)
        return SimpleNamespace(
            disparity=self.disparity,
            valid=valid,
            disparity_map=self.disparity,
            valid_map=valid,
            shape=self.disparity.shape,
            window=np.full(self.disparity.shape, 3, np.uint8),
            max_disparity=float(np.nanmax(self.disparity)),
        )

    @property
    def features(self):
        return SimpleNamespace(
            edge_map=self.edge_map,
            edge_map_initial=self.edge_map,
            gradient_magnitude=self.magnitude,
        )

    @property
    def preprocessed(self):
        return SimpleNamespace(
            left_rgb=self.rgb,
            right_rgb=self.rgb,
            left_enhanced=self.magnitude,
            Q=None,
            focal_px=FOCAL_PX,
            baseline=BASELINE_MM,
            unit="mm",
        )


def render(
    curves: list[Curve],
    occluders: list[tuple[np.ndarray, float]] = (),
    size=(480, 240),
    seed: int = 0,
) -> Scene:
    """Draw ``curves`` then ``occluders`` (polygon (N, 2), disparity) over a sky; exact disparity
    per pixel."""
    w, h = size
    rng = np.random.default_rng(seed)
    rows = np.linspace(0, 1, h)[:, None, None]
    sky = np.array([150, 185, 235]) * (1 - 0.15 * rows) + np.zeros((1, w, 3))
    rgb = np.clip(sky + rng.normal(0, 2.0, (h, w, 3)), 0, 255).astype(np.uint8)
    disparity = np.full((h, w), SKY_DISPARITY, np.float32)
    masks = []
    for curve in curves:
        mask = np.zeros((h, w), np.uint8)
        pts = np.rint(curve.points() * 16).astype(np.int32)
        cv2.polylines(mask, [pts], False, 1, thickness=curve.width, lineType=cv2.LINE_8, shift=4)
        masks.append(mask.astype(bool))
        rgb[mask.astype(bool)] = curve.colour
        disparity[mask.astype(bool)] = curve.disparity
    for polygon, disp in occluders:
        mask = np.zeros((h, w), np.uint8)
        cv2.fillPoly(mask, [np.rint(polygon).astype(np.int32)], 1)
        rgb[mask.astype(bool)] = (95, 70, 45)
        disparity[mask.astype(bool)] = disp
        for m in masks:
            m &= ~mask.astype(bool)
    gray = cv2.cvtColor(rgb, cv2.COLOR_RGB2GRAY)
    edge_map = cv2.Canny(gray, 40, 100) > 0
    g = gray.astype(np.float32)
    magnitude = cv2.magnitude(cv2.Sobel(g, cv2.CV_32F, 1, 0), cv2.Sobel(g, cv2.CV_32F, 0, 1))
    return Scene(rgb, disparity, masks, edge_map, magnitude, list(curves))


def candidate(
    curve: Curve, x0: float, x1: float, line_id: int, flip: bool = False
) -> LineCandidate:
    """A candidate whose borders sit at +-width/2 about the true centre curve over [x0, x1]."""
    x = np.arange(x0, x1 + 1e-9, 1.0)
    centre = np.stack([x, curve.y(x)], axis=1)
    n = curve.normal(x)
    half = curve.width / 2.0
    side1, side2 = centre + half * n, centre - half * n
    if flip:
        side1, side2 = side2, side1
    border1 = np.unique(np.rint(side1).astype(np.int32), axis=0)
    border2 = np.unique(np.rint(side2).astype(np.int32), axis=0)
    fit1 = fit_rotated_parabola(border1, np.pi / 180)
    fit2 = fit_rotated_parabola(border2, np.pi / 180)
    pairs = np.concatenate([side1, side2], axis=1)
    return LineCandidate(
        id=line_id,
        border1=border1,
        border2=border2,
        fit1=fit1,
        fit2=fit2,
        pairs=pairs,
        centre=0.5 * (side1 + side2),
        thickness_px=np.linalg.norm(side1 - side2, axis=1),
    )


def vertical_bar(x0: float, x1: float, height: int) -> np.ndarray:
    return np.array([[x0, -1], [x1, -1], [x1, height + 1], [x0, height + 1]], dtype=np.float64)


def candidate_from_polyline(
    points: np.ndarray, diameter_px: np.ndarray, line_id: int
) -> LineCandidate:
    """A candidate along a true polyline (e.g. a generated line's ``points_left``), resampled every
    pixel."""
    points = np.asarray(points, dtype=np.float64)
    step = np.linalg.norm(np.diff(points, axis=0), axis=1)
    s = np.concatenate([[0.0], np.cumsum(step)])
    t = np.arange(0.0, s[-1] + 1e-9, 1.0)
    centre = np.stack([np.interp(t, s, points[:, 0]), np.interp(t, s, points[:, 1])], axis=1)
    half = 0.5 * np.interp(t, s, diameter_px)
    tangent = np.gradient(centre, axis=0)
    tangent /= np.linalg.norm(tangent, axis=1, keepdims=True)
    normal = np.stack([-tangent[:, 1], tangent[:, 0]], axis=1)
    side1, side2 = centre + half[:, None] * normal, centre - half[:, None] * normal
    border1 = np.unique(np.rint(side1).astype(np.int32), axis=0)
    border2 = np.unique(np.rint(side2).astype(np.int32), axis=0)
    return LineCandidate(
        id=line_id,
        border1=border1,
        border2=border2,
        fit1=fit_rotated_parabola(border1, np.pi / 180),
        fit2=fit_rotated_parabola(border2, np.pi / 180),
        pairs=np.concatenate([side1, side2], axis=1),
        centre=centre,
        thickness_px=np.linalg.norm(side1 - side2, axis=1),
    )


def resample(points: np.ndarray, step: float = 1.0) -> np.ndarray:
    """A polyline resampled every ``step`` px of arc length."""
    points = np.asarray(points, dtype=np.float64)
    s = np.concatenate([[0.0], np.cumsum(np.linalg.norm(np.diff(points, axis=0), axis=1))])
    t = np.arange(0.0, s[-1] + 1e-9, step)
    return np.stack([np.interp(t, s, points[:, 0]), np.interp(t, s, points[:, 1])], axis=1)


def visible_samples(
    instance_mask: np.ndarray, line_id: int, polyline: np.ndarray, diameter_px: np.ndarray
):
    """Which samples of a 1 px resampled ``polyline`` show at least half the line's width.

    The width is read on line ``line_id`` of the instance mask along the
    normal, searched 1.5 px beyond it, as the generator's polyline and its
    rasterised mask may differ by a pixel.
    """
    h, w = instance_mask.shape
    tangent = np.gradient(polyline, axis=0)
    tangent /= np.linalg.norm(tangent, axis=1, keepdims=True)
    normal = np.stack([-tangent[:, 1], tangent[:, 0]], axis=1)
    reach = 0.5 * np.asarray(diameter_px) + 1.5
    t = np.linspace(-1.0, 1.0, 21)
    pts = polyline[:, None, :] + (t[None, :] * reach[:, None])[..., None] * normal[:, None, :]
    col, row = np.rint(pts[..., 0]).astype(int), np.rint(pts[..., 1]).astype(int)
    inside = (col >= 0) & (col < w) & (row >= 0) & (row < h)
    on = np.zeros(col.shape, bool)
    on[inside] = instance_mask[row[inside], col[inside]] == line_id
    return on.mean(axis=1) * 2 * reach >= 0.5 * np.asarray(diameter_px)


def visible_runs(seen: np.ndarray, min_length: int) -> list[tuple[int, int]]:
    """``(first, last)`` sample of every run of visible samples at least ``min_length`` long."""
    edges = np.diff(np.concatenate([[0], seen.astype(int), [0]]))
    starts, stops = np.nonzero(edges == 1)[0], np.nonzero(edges == -1)[0] - 1
    return [(int(a), int(b)) for a, b in zip(starts, stops, strict=True) if b - a + 1 >= min_length]


@dataclass
class GeneratedLine:
    """One generated line in the left view: in-image centre polyline every pixel, its width, what is
    visible."""

    id: int
    polyline: np.ndarray
    diameter_px: np.ndarray
    seen: np.ndarray


def generated_scene(seed: int, config, stereo: bool = False):
    """A generated pair through the real pre-processing and feature extraction.

    Returns ``(pair, preprocessed, features, depths, lines)``; ``depths`` maps
    ``"exact"`` to the generator's disparity and, with ``stereo=True``,
    ``"stereo"`` to the matcher's (pipeline.depth).
    """
    from pipeline.feature_extraction import extract_features
    from pipeline.parameters import Parameters
    from pipeline.preprocessing import preprocess_pair
    from pipeline.synthetic import generate_pair

    params = Parameters()
    pair = generate_pair(seed, config)
    pre = preprocess_pair(pair.left_rgb, pair.right_rgb, pair.calibration, params, rectified=True)
    features = extract_features(pre.left_enhanced, params)
    depths = {
        "exact": SimpleNamespace(
            disparity=pair.disparity_left,
            disparity_map=pair.disparity_left,
            shape=pair.disparity_left.shape,
            max_disparity=float(pair.disparity_left.max()),
        )
    }
    if stereo:
        from pipeline.depth import estimate_depth

        depths["stereo"] = estimate_depth(pre, params)
    h, w = pair.instance_mask_left.shape
    lines = []
    for line in pair.lines:
        poly = resample(line.points_left)
        arc = np.concatenate(
            [[0.0], np.cumsum(np.linalg.norm(np.diff(line.points_left, axis=0), axis=1))]
        )
        dia = np.interp(np.arange(len(poly)), arc, line.diameter_px)
        inside = (
            (poly[:, 0] >= 0) & (poly[:, 0] <= w - 1) & (poly[:, 1] >= 0) & (poly[:, 1] <= h - 1)
        )
        poly, dia = poly[inside], dia[inside]
        lines.append(
            GeneratedLine(
                line.id, poly, dia, visible_samples(pair.instance_mask_left, line.id, poly, dia)
            )
        )
    return pair, pre, features, depths, lines


def visible_ends(seen: np.ndarray, polyline: np.ndarray, start: int, stop: int):
    """The true visible ends around samples ``start..stop``: walk outward while the samples are
    visible."""
    lo, hi = start, stop
    while lo > 0 and seen[lo - 1]:
        lo -= 1
    while hi < len(polyline) - 1 and seen[hi + 1]:
        hi += 1
    return polyline[lo], polyline[hi]
