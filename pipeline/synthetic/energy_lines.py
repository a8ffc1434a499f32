"""The energy lines of a synthetic scene: catenaries between two poles, in bundles of parallel
conductors (urban scenes: conductors close together or twisted around each other).

Each energy line is a catenary ``z = a (cosh(s / a) - 1)`` in its vertical plane (3.2.5's model of
a hanging cable), built in the scene's gravity-aligned world frame (Z up, mm) and sampled as a
polyline for :mod:`pipeline.synthetic.render`.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field
from typing import TYPE_CHECKING

import numpy as np

from .render import Camera

if TYPE_CHECKING:
    from .scene import _Builder


@dataclass
class LineSpec:
    """One energy line as generated: its catenary and the polyline sampled from it (world, mm)."""

    instance: int
    diameter: float
    a: float  # catenary parameter, mm
    vertex: np.ndarray  # lowest point of the catenary
    direction: np.ndarray  # horizontal unit vector of its vertical plane
    span: tuple[float, float]  # s range, mm, from the vertex
    points: np.ndarray = field(default_factory=lambda: np.zeros((0, 3)))
    twist: tuple[float, float, float] | None = (
        None  # helix around the catenary: radius, pitch (mm), phase
    )


def unit(v) -> np.ndarray:
    """``v`` scaled to unit length along its last axis."""
    v = np.asarray(v, np.float64)
    return v / np.linalg.norm(v, axis=-1, keepdims=True)


def catenary_points(spec: LineSpec, s: np.ndarray) -> np.ndarray:
    """Points of the catenary at ``s``; a twisted conductor winds a helix around it (a twisted
    service drop or aerial bundled cable)."""
    up = np.array([0.0, 0.0, 1.0])
    p = (
        spec.vertex[None, :]
        + s[:, None] * spec.direction[None, :]
        + (spec.a * (np.cosh(s / spec.a) - 1.0))[:, None] * up[None, :]
    )
    if spec.twist is None:
        return p
    radius, pitch, phase = spec.twist
    side = np.array([-spec.direction[1], spec.direction[0], 0.0])
    tangent = unit(spec.direction[None, :] + np.sinh(s / spec.a)[:, None] * up[None, :])
    normal = np.cross(tangent, side)
    turn = phase + 2 * math.pi * s / pitch
    return p + radius * (np.cos(turn)[:, None] * side[None, :] + np.sin(turn)[:, None] * normal)


def sample_line(cam: Camera, spec: LineSpec) -> np.ndarray:
    """The catenary as a polyline, vertices about 8 px apart on ``cam``'s screen (or 2 m off
    screen)."""
    w, h = cam.size
    s0, s1 = spec.span
    s = np.linspace(s0, s1, max(int((s1 - s0) / 5.0), 2) + 1)
    p = catenary_points(spec, s)
    uv, z = cam.project(p)
    on = (z > 50) & (uv[:, 0] > -w) & (uv[:, 0] < 2 * w) & (uv[:, 1] > -h) & (uv[:, 1] < 2 * h)
    step_px = np.zeros(len(p))
    both = on[1:] & on[:-1]
    step_px[1:][both] = np.linalg.norm(np.diff(uv, axis=0)[both], axis=1)
    # a twisted conductor's helix needs shorter chords to stay within a tenth of a pixel
    key = np.cumsum(step_px) / (8.0 if spec.twist is None else 3.0) + (s - s0) / 2000.0
    keep = np.concatenate([[True], np.floor(key[1:]) != np.floor(key[:-1])])
    keep[-1] = True
    return p[keep]


def inside_image(cam: Camera, points: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Which points project inside ``cam``'s image (in front of it), their pixels and depths."""
    w, h = cam.size
    uv, z = cam.project(points)
    inside = (z > 50) & (uv[:, 0] >= 0) & (uv[:, 0] < w) & (uv[:, 1] >= 0) & (uv[:, 1] < h)
    return inside, uv, z


def line_view_stats(cam: Camera, points: np.ndarray) -> tuple[float, float]:
    """Nearest depth and projected length of the part of a polyline inside ``cam``'s image."""
    inside, uv, z = inside_image(cam, points)
    if inside.sum() < 2:
        return math.inf, 0.0
    both = inside[1:] & inside[:-1]
    length = float(np.linalg.norm(np.diff(uv, axis=0)[both], axis=1).sum())
    return float(z[inside].min()), length


def make_lines(b: _Builder) -> list[LineSpec]:
    """The scene's energy lines: one bundle, or two crossing runs, each line's nearest visible point
    within the configured distances and at least a fifth of the image wide."""
    rng, cfg = b.rng, b.config
    n = int(rng.integers(cfg.line_count[0], cfg.line_count[1] + 1))
    if n == 0:
        return []
    dmin, dmax = cfg.line_distance_mm
    # urban streets carry crossing runs of lines more often than open country
    single = 0.75 if cfg.clutter == "plain" else 0.5
    for _attempt in range(80):
        bundles = [n] if (n < 2 or rng.random() < single) else [n - n // 2, n // 2]
        lines: list[LineSpec] = []
        for count in bundles:
            lines.extend(_bundle(b, count, len(lines)))
        ok = True
        for spec in lines:
            spec.points = sample_line(b.cam_w, spec)
            near, length = line_view_stats(b.cam_w, spec.points)
            if not (dmin <= near <= dmax) or length < 0.2 * b.w:
                ok = False
                break
        if ok:
            return lines
    # the view cannot hold this many lines within the distances: keep the ones that fit
    kept = [s for s in lines if dmin <= line_view_stats(b.cam_w, s.points)[0] <= dmax]
    for k, spec in enumerate(kept, start=1):
        spec.instance = k
    return kept


def _bundle_layout(
    rng: np.random.Generator, clutter: str, depth: float, diameter: float
) -> tuple[str, float, tuple[float, float, float]]:
    """How a bundle's conductors lie: layout, spacing (mm) and, for twisted conductors, the helix
    (radius, pitch in mm, phase)."""
    if clutter == "plain":
        layout = rng.choice(["flat", "vertical", "mixed"])
        spacing = rng.uniform(250, 900) * (depth / 4000.0) ** 0.3
        twist = (0.0, 1.0, 0.0)
    else:
        # urban bundles: conductors a few diameters to a metre apart, or twisted together
        layout = rng.choice(["flat", "vertical", "mixed", "twisted"], p=[0.3, 0.2, 0.2, 0.3])
        spacing = math.exp(rng.uniform(math.log(60), math.log(900))) * (depth / 4000.0) ** 0.3
        twist = (
            diameter * rng.uniform(1.0, 3.0),
            rng.uniform(250, 900),
            rng.uniform(0, 2 * math.pi),
        )
    return str(layout), spacing, twist


def _bundle(b: _Builder, count: int, first: int) -> list[LineSpec]:
    """``count`` parallel conductors of one span through a random point of the view, numbered
    from ``first + 1``."""
    rng, cfg = b.rng, b.config
    dmin, dmax = cfg.line_distance_mm
    x, y = b.random_pixel(0.2)
    depth = math.exp(rng.uniform(math.log(dmin * 1.05), math.log(dmax * 0.9)))
    x0 = b.pixel_ray(x, y) * depth
    # the span's horizontal direction: any seen from below, else across the view
    turn = math.pi / 2 if b.kind == "below" else 1.2
    alpha = rng.uniform(-turn, turn)
    h = np.array([math.cos(alpha), math.sin(alpha), 0.0])
    m = np.array([-h[1], h[0], 0.0])
    # a span between two poles: sag 1-6 % of its length (a = L / (8 sag)); on a slope the
    # catenary's vertex lies outside the span, so the whole span climbs
    span = rng.uniform(18_000, 70_000)
    a = span / (8.0 * rng.uniform(0.01, 0.06))
    shift = rng.uniform(-1.3, 1.3) if b.kind == "sloped" else rng.uniform(-0.3, 0.3)
    s_start = (-0.5 + shift) * span
    at = rng.uniform(0.1, 0.9) * span  # where along the span the line passes the chosen point
    diameter = rng.uniform(*cfg.line_diameter_mm)
    layout, spacing, twist = _bundle_layout(rng, cfg.clutter, depth, diameter)
    out = []
    for j in range(count):
        c = j - (count - 1) / 2
        if layout == "twisted":
            off = np.zeros(3)
        elif layout == "flat":
            off = m * c * spacing
        elif layout == "vertical":
            off = np.array([0, 0, 1.0]) * c * spacing * 0.7
        else:
            off = m * c * spacing + np.array([0, 0, 1.0]) * rng.uniform(-0.3, 0.3) * spacing
        aj = a * rng.uniform(0.92, 1.08) if layout != "twisted" else a
        s0 = s_start + at
        xj = x0 + off
        vertex = xj - s0 * h - np.array([0, 0, aj * (math.cosh(s0 / aj) - 1)])
        d = float(np.clip(diameter * rng.uniform(0.9, 1.1), *cfg.line_diameter_mm))
        out.append(LineSpec(first + j + 1, d, aj, vertex, h.copy(), (s_start, s_start + span)))
        if layout == "twisted":
            radius, pitch, phase = twist
            out[-1].twist = (radius, pitch, phase + 2 * math.pi * j / count)
    return out
