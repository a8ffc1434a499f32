"""Trees and loose branches of a synthetic scene, and the urban clutter they make around the
energy lines.

A tree is a trunk with limbs that fork recursively into thinner branches (tubes of capsules for
:mod:`pipeline.synthetic.render`), ending in clumps of small leaves. Urban clutter: street trees
grown through the lines (crowns at a line's own depth, so branches cross in front of and behind
it) and loose branches lying beside a line, nearly parallel: the distractors a pruning robot
works among.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import TYPE_CHECKING

import cv2
import numpy as np

from .energy_lines import LineSpec, inside_image, unit
from .render import Camera, Capsules, tube
from .shading import BARK, LEAF
from .textures import srgb_to_linear

if TYPE_CHECKING:
    from .scene import _Builder


@dataclass(frozen=True)
class Foliage:
    """The leaves of one tree or branch: leaves per clump (0: bare), leaf size (mm) and the leaves'
    mean hue and saturation (HSV, 0-1)."""

    leaves: int
    leaf_size: float
    hue: float
    sat: float


def _branch(
    rng: np.random.Generator,
    start,
    direction,
    length: float,
    radius: float,
    level: int,
    max_level: int,
    oid: int,
    foliage: Foliage,
    parts: list[Capsules],
) -> None:
    """A wavering branch (more segments the lower its ``level``) that forks into 2-3 thinner ones
    until ``max_level``; its twigs end in leaf clumps."""
    nseg = 3 + max_level - level
    path = [np.asarray(start, float)]
    d = unit(direction)
    for _ in range(nseg):
        d = unit(d + rng.normal(0, 0.18, 3) + np.array([0, 0, 0.08]))
        path.append(path[-1] + d * length / nseg)
    pts = np.array(path)
    radii = np.linspace(radius, radius * 0.6, len(pts))
    tone = srgb_to_linear(np.array([95, 80, 65]) * rng.uniform(0.75, 1.15))
    parts.append(tube(pts, radii, tone, oid, BARK))
    if level >= max_level or radius < 3.0:
        if foliage.leaves:
            _leaf_clumps(rng, pts[-1], d, length, foliage, oid, parts)
        return
    children = int(rng.integers(2, 4))
    for _ in range(children):
        k = int(rng.integers(len(pts) // 2, len(pts)))
        axis = unit(np.cross(d, rng.normal(0, 1, 3)))
        ang = rng.uniform(0.45, 0.95)
        nd = d * math.cos(ang) + np.cross(axis, d) * math.sin(ang)
        _branch(
            rng,
            pts[k],
            nd,
            length * rng.uniform(0.55, 0.8),
            radii[k] * rng.uniform(0.55, 0.72),
            level + 1,
            max_level,
            oid,
            foliage,
            parts,
        )


def _leaf_clumps(
    rng: np.random.Generator,
    tip,
    direction,
    length: float,
    foliage: Foliage,
    oid: int,
    parts: list[Capsules],
) -> None:
    """Clumps of small leaves around a twig's tip; leaves deep inside a clump are darker (less
    sky)."""
    for _ in range(int(rng.integers(1, 3))):
        radius = rng.uniform(150, 380) * (0.6 + 0.4 * min(length / 1000.0, 1.5))
        centre = tip + direction * rng.uniform(0, radius) + rng.normal(0, radius * 0.3, 3)
        n = int(foliage.leaves * rng.uniform(0.7, 1.3))
        offs = rng.normal(0, 1, (n, 3))
        offs /= np.linalg.norm(offs, axis=1, keepdims=True)
        depth = rng.random(n) ** (1 / 3)
        offs *= (depth * radius)[:, None] * np.array([1.0, 1.0, 0.7])
        hue = foliage.hue + rng.normal(0, 0.015, n)
        sat = np.clip(foliage.sat + rng.normal(0, 0.08, n), 0.2, 0.95)
        val = np.clip(rng.uniform(0.35, 0.7, n) * (0.45 + 0.55 * depth), 0.05, 1.0)
        hsv = np.stack([hue * 179, sat * 255, val * 255], axis=1).clip(0, 255).astype(np.uint8)
        rgb = cv2.cvtColor(hsv.reshape(-1, 1, 3), cv2.COLOR_HSV2RGB).reshape(-1, 3)
        centres = centre + offs
        parts.append(
            Capsules(
                centres,
                centres.copy(),
                rng.uniform(0.6, 1.3, n) * foliage.leaf_size,
                np.zeros(n),
                srgb_to_linear(rgb),
                np.full(n, oid, np.int32),
                np.full(n, LEAF, np.int32),
            )
        )


def tree(b: _Builder, crown: np.ndarray, ground_z: float) -> None:
    """A tree whose crown is centred near ``crown`` (world, mm), standing on the ground at
    ``ground_z``: bare, sparse or full foliage."""
    rng = b.rng
    dist = float(np.linalg.norm(crown))
    crown_r = min(rng.uniform(1500, 4000), 0.6 * dist)
    height = crown[2] - ground_z
    if height < crown_r + 1000:
        crown = crown + np.array([0, 0, crown_r + 1000 - height])
        height = crown_r + 1000
    foliage = str(rng.choice(["bare", "sparse", "full"], p=[0.3, 0.35, 0.35]))
    leaves = {"bare": 0, "sparse": 30, "full": 90}[foliage]
    leaf_size = rng.uniform(10, 18) if foliage == "sparse" else rng.uniform(12, 22)
    hue = rng.uniform(0.2, 0.29)
    sat = rng.uniform(0.45, 0.8)
    leafage = Foliage(leaves, leaf_size, hue, sat)
    oid = b.new_id("tree", crown=crown.tolist(), crown_radius=crown_r, foliage=foliage)
    root = np.array([crown[0] + rng.normal(0, 300), crown[1] + rng.normal(0, 300), ground_z])
    trunk_len = max(height - 0.4 * crown_r, 800.0)
    radius = max(60.0, height * rng.uniform(0.012, 0.02))
    parts: list[Capsules] = []
    # the trunk, then limbs from its upper part that fan out through the crown
    top = root + np.array([0, 0, trunk_len])
    pts = np.linspace(root, top, 6) + np.concatenate(
        [[[0, 0, 0]], rng.normal(0, 120, (5, 3)) * [1, 1, 0]]
    )
    parts.append(
        tube(
            pts,
            np.linspace(radius * 1.2, radius * 0.7, 6),
            srgb_to_linear([90, 78, 66]),
            oid,
            BARK,
        )
    )
    max_level = 3 if foliage != "bare" else 4
    for _ in range(int(rng.integers(3, 6))):
        start = pts[int(rng.integers(3, 6))]
        d = unit(rng.normal(0, 1, 3) * [1, 1, 0] + np.array([0, 0, rng.uniform(0.6, 1.6)]))
        _branch(
            rng,
            start,
            d,
            crown_r * rng.uniform(0.7, 1.0),
            radius * rng.uniform(0.45, 0.6),
            1,
            max_level,
            oid,
            leafage,
            parts,
        )
    b.caps.extend(parts)


def _visible_vertex(
    cam: Camera, rng: np.random.Generator, spec: LineSpec
) -> tuple[np.ndarray, np.ndarray] | None:
    """A random vertex of a line inside ``cam``'s image and the line's direction there."""
    inside = np.flatnonzero(inside_image(cam, spec.points)[0])
    inside = inside[(inside > 0) & (inside < len(spec.points) - 1)]
    if not len(inside):
        return None
    k = int(rng.choice(inside))
    return spec.points[k], unit(spec.points[k + 1] - spec.points[k - 1])


def urban_clutter(b: _Builder, lines: list[LineSpec]) -> None:
    """1-3 street trees grown through the lines and 1-5 loose branches beside them."""
    rng = b.rng
    if not lines:
        return
    for _ in range(int(rng.integers(1, 4))):
        at = _visible_vertex(b.cam_w, rng, lines[int(rng.integers(len(lines)))])
        if at is not None:
            p = at[0]
            tree(b, p * rng.uniform(0.8, 1.25) + rng.normal(0, 300, 3), b.ground_z)
    for _ in range(int(rng.integers(1, 6))):
        at = _visible_vertex(b.cam_w, rng, lines[int(rng.integers(len(lines)))])
        if at is None:
            continue
        p, tangent = at
        depth = float(np.linalg.norm(p))
        side = unit(np.cross(tangent, rng.normal(0, 1, 3)))
        d = unit(tangent * rng.choice([-1, 1]) + rng.normal(0, 0.2, 3))
        length = rng.uniform(800, 3000) * (depth / 4000.0) ** 0.5
        start = p + side * depth * rng.uniform(0.005, 0.08) - d * length * rng.uniform(0, 0.6)
        foliage = str(rng.choice(["bare", "sparse"]))
        hue = rng.uniform(0.2, 0.29)
        sat = rng.uniform(0.45, 0.8)
        oid = b.new_id("branch", start=start.tolist(), foliage=foliage)
        parts: list[Capsules] = []
        radius = rng.uniform(6, 35)
        leafage = Foliage(30 if foliage == "sparse" else 0, rng.uniform(10, 18), hue, sat)
        _branch(rng, start, d, length, radius, 2, 3, oid, leafage, parts)
        b.caps.extend(parts)
