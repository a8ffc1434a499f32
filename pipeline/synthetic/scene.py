"""Random outdoor scenes around energy lines: catenaries, trees, buildings, fences, poles, sky.

A scene is built in a gravity-aligned world frame (Z up, the left camera at
the origin looking along +Y, pitched and rolled by the view) and stored in
the left camera's frame (x right, y down, z forward, mm), so every output
of :func:`pipeline.synthetic.generate_pair` is in that frame. Each energy
line is a catenary ``z = a (cosh(s / a) - 1)`` in its vertical plane
(3.2.5's model of a hanging cable) between two poles.
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from dataclasses import dataclass, field

import cv2
import numpy as np

from .config import SceneConfig
from .render import (
    Camera,
    Capsules,
    Frame,
    Hits,
    Rect,
    Wire,
    render_capsules,
    render_rect,
    render_wire,
    spheres,
    tube,
)
from .shading import (
    BARK,
    INSULATOR,
    LEAF,
    METAL,
    PAINT,
    WOOD,
    ShadowMap,
    WireShader,
    capsule_shaders,
    wire_shader,
)
from .textures import (
    Light,
    brick,
    fractal_noise,
    ground,
    hash_unit,
    plaster,
    sample,
    shade,
    sky,
    srgb_to_linear,
)

FIRST_OBJECT_ID = 100
VIEW_KINDS = ("below", "oblique", "horizontal", "sloped")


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


@dataclass
class Scene:
    """Everything needed to render both views, in the left camera's frame."""

    left: Camera
    right: Camera
    light: Light
    capsules: Capsules
    rects: list[Rect]
    wires: list[Wire]
    shaders: dict
    wire_shaders: list[WireShader]
    clouds: np.ndarray
    cloud_cover: float
    haze: np.ndarray
    shadow: ShadowMap | None
    description: dict
    _sky: dict = field(default_factory=dict)

    def render(self, cam: Camera, extra: Sequence[Rect] = ()) -> Frame:
        """Radiance, depth, object ids and energy-line ids seen by ``cam`` (``extra``: rectangles of
        this view only)."""
        frame = Frame.empty(cam.size)
        for rect in list(self.rects) + list(extra):
            render_rect(frame, cam, rect)
        render_capsules(frame, cam, self.capsules, self.shaders)
        for wire, shader in zip(self.wires, self.wire_shaders, strict=True):
            render_wire(frame, cam, wire, shader)
        open_sky = ~np.isfinite(frame.depth)
        if open_sky.any():
            frame.colour[open_sky] = self.sky_image(cam)[open_sky]
        # aerial perspective: far surfaces fade towards the horizon's haze
        far = np.flatnonzero(
            np.isfinite(frame.depth.reshape(-1)) & (frame.depth.reshape(-1) > 20_000)
        )
        if len(far):
            fade = (1.0 - np.exp(-frame.depth.reshape(-1)[far] / 900_000.0)).astype(np.float32)[
                :, None
            ]
            flat = frame.colour.reshape(-1, 3)
            flat[far] = flat[far] * (1 - fade) + self.haze.astype(np.float32) * fade
        return frame

    def sky_image(self, cam: Camera) -> np.ndarray:
        """The sky over the whole image, computed on a 4x coarser grid (it is smooth) and resized.

        It depends on the direction only, so the views of a rectified pair share it (zero
        disparity).
        """
        key = (cam.K.tobytes(), cam.R.tobytes(), tuple(cam.size))
        image = self._sky.get(key)
        if image is None:
            w, h = cam.size
            sw, sh = max(w // 4, 2), max(h // 4, 2)
            ys, xs = np.mgrid[0:sh, 0:sw]
            d, _ = cam.rays(
                (xs.reshape(-1) + 0.5) * (w / sw) - 0.5, (ys.reshape(-1) + 0.5) * (h / sh) - 0.5
            )
            small = sky(d, self.light, self.clouds, self.cloud_cover, self.haze).reshape(sh, sw, 3)
            image = cv2.resize(small, (w, h), interpolation=cv2.INTER_LINEAR)
            if len(self._sky) >= 4:
                self._sky.clear()  # footage: a new orientation every frame
            self._sky[key] = image
        return image


# -- geometry helpers ---------------------------------------------------------------------------


def _unit(v) -> np.ndarray:
    v = np.asarray(v, np.float64)
    return v / np.linalg.norm(v, axis=-1, keepdims=True)


def _shift(hits: Hits, du: float) -> Hits:
    tex = hits.texcoord.copy()
    tex[:, 0] += du
    return Hits(hits.pixel, hits.point, hits.normal, hits.view, hits.depth, hits.item, tex)


def _world_to_camera(pitch: float, roll: float) -> np.ndarray:
    """Rotation whose rows are the camera axes (x right, y down, z forward) in world coordinates."""
    f = np.array([0.0, math.cos(pitch), math.sin(pitch)])
    x0 = np.array([1.0, 0.0, 0.0])
    y0 = np.cross(f, x0)
    x = math.cos(roll) * x0 + math.sin(roll) * y0
    y = -math.sin(roll) * x0 + math.cos(roll) * y0
    return np.stack([x, y, f])


def _catenary_points(spec: LineSpec, s: np.ndarray) -> np.ndarray:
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
    tangent = _unit(spec.direction[None, :] + np.sinh(s / spec.a)[:, None] * up[None, :])
    normal = np.cross(tangent, side)
    turn = phase + 2 * math.pi * s / pitch
    return p + radius * (np.cos(turn)[:, None] * side[None, :] + np.sin(turn)[:, None] * normal)


class _Builder:
    """Builds one random scene; ``rng`` drives every choice (same seed, same scene)."""

    # the scene's ground and light, set by build_scene before any shader runs
    ground_z: float
    haze: np.ndarray
    light: Light
    clouds: np.ndarray
    cloud_cover: float
    cloud_shadow: float
    cloud_axes: tuple[np.ndarray, np.ndarray]
    shadow: ShadowMap | None

    def __init__(self, rng: np.random.Generator, config: SceneConfig):
        self.rng = rng
        self.config = config
        self.w, self.h = config.image_size
        f = config.focal
        cx, cy = config.principal_point
        self.K = np.array([[f, 0, cx], [0, f, cy], [0, 0, 1.0]])
        self.caps: list[Capsules] = []
        self.rects: list[Rect] = []
        self.objects: list[dict] = []
        self.next_id = FIRST_OBJECT_ID
        self.noise = fractal_noise(rng, 256, 2.0)
        self.noise_fine = fractal_noise(rng, 256, 1.2)

    # camera and view ------------------------------------------------------------------------
    def choose_view(self) -> None:
        rng = self.rng
        kind = self.config.view
        if kind == "any":
            kind = str(rng.choice(VIEW_KINDS, p=[0.3, 0.3, 0.2, 0.2]))
        deg = math.radians
        pitch = {
            "below": rng.uniform(45, 85),
            "oblique": rng.uniform(15, 45),
            "horizontal": rng.uniform(-8, 15),
            "sloped": rng.uniform(10, 60),
        }[kind]
        roll = rng.choice([-1, 1]) * rng.uniform(15, 35) if kind == "sloped" else rng.uniform(-8, 8)
        self.kind = kind
        self.pitch, self.roll = deg(pitch), deg(roll)
        self.Rw = _world_to_camera(self.pitch, self.roll)  # world -> left camera
        self.cam_w = Camera(self.K, (self.w, self.h), self.Rw, np.zeros(3))

    def pixel_ray(self, x: float, y: float) -> np.ndarray:
        """World direction of pixel (x, y), scaled so its camera depth is 1."""
        dc = np.array([(x - self.K[0, 2]) / self.K[0, 0], (y - self.K[1, 2]) / self.K[1, 1], 1.0])
        return self.Rw.T @ dc

    def random_pixel(self, margin: float = 0.1) -> tuple[float, float]:
        return (
            self.rng.uniform(margin, 1 - margin) * self.w,
            self.rng.uniform(margin, 1 - margin) * self.h,
        )

    def new_id(self, kind: str, **info) -> int:
        oid = self.next_id
        self.next_id += 1
        self.objects.append({"id": oid, "kind": kind, **info})
        return oid

    # energy lines ----------------------------------------------------------------------------
    def sample_line(self, spec: LineSpec) -> np.ndarray:
        """The catenary as a polyline, vertices about 8 px apart on screen (or 2 m off screen)."""
        s0, s1 = spec.span
        s = np.linspace(s0, s1, max(int((s1 - s0) / 5.0), 2) + 1)
        p = _catenary_points(spec, s)
        uv, z = self.cam_w.project(p)
        on = (
            (z > 50)
            & (uv[:, 0] > -self.w)
            & (uv[:, 0] < 2 * self.w)
            & (uv[:, 1] > -self.h)
            & (uv[:, 1] < 2 * self.h)
        )
        step_px = np.zeros(len(p))
        both = on[1:] & on[:-1]
        step_px[1:][both] = np.linalg.norm(np.diff(uv, axis=0)[both], axis=1)
        # a twisted conductor's helix needs shorter chords to stay within a tenth of a pixel
        key = np.cumsum(step_px) / (8.0 if spec.twist is None else 3.0) + (s - s0) / 2000.0
        keep = np.concatenate([[True], np.floor(key[1:]) != np.floor(key[:-1])])
        keep[-1] = True
        return p[keep]

    def line_view_stats(self, points: np.ndarray) -> tuple[float, float]:
        """Nearest depth and projected length of the part of a polyline inside the left image."""
        uv, z = self.cam_w.project(points)
        inside = (
            (z > 50) & (uv[:, 0] >= 0) & (uv[:, 0] < self.w) & (uv[:, 1] >= 0) & (uv[:, 1] < self.h)
        )
        if inside.sum() < 2:
            return math.inf, 0.0
        both = inside[1:] & inside[:-1]
        length = float(np.linalg.norm(np.diff(uv, axis=0)[both], axis=1).sum())
        return float(z[inside].min()), length

    def make_lines(self) -> list[LineSpec]:
        rng, cfg = self.rng, self.config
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
                lines.extend(self._bundle(count, len(lines)))
            ok = True
            for spec in lines:
                spec.points = self.sample_line(spec)
                near, length = self.line_view_stats(spec.points)
                if not (dmin <= near <= dmax) or length < 0.2 * self.w:
                    ok = False
                    break
            if ok:
                return lines
        # the view cannot hold this many lines within the distances: keep the ones that fit
        kept = [s for s in lines if dmin <= self.line_view_stats(s.points)[0] <= dmax]
        for k, spec in enumerate(kept, start=1):
            spec.instance = k
        return kept

    def _bundle(self, count: int, first: int) -> list[LineSpec]:
        rng, cfg = self.rng, self.config
        dmin, dmax = cfg.line_distance_mm
        x, y = self.random_pixel(0.2)
        depth = math.exp(rng.uniform(math.log(dmin * 1.05), math.log(dmax * 0.9)))
        x0 = self.pixel_ray(x, y) * depth
        if self.kind == "below":
            alpha = rng.uniform(-math.pi / 2, math.pi / 2)
        else:
            alpha = rng.uniform(-1.2, 1.2)
        h = np.array([math.cos(alpha), math.sin(alpha), 0.0])
        m = np.array([-h[1], h[0], 0.0])
        # a span between two poles: sag 1-6 % of its length (a = L / (8 sag)); on a slope the
        # catenary's vertex lies outside the span, so the whole span climbs
        span = rng.uniform(18_000, 70_000)
        a = span / (8.0 * rng.uniform(0.01, 0.06))
        shift = rng.uniform(-1.3, 1.3) if self.kind == "sloped" else rng.uniform(-0.3, 0.3)
        s_start = (-0.5 + shift) * span
        at = rng.uniform(0.1, 0.9) * span  # where along the span the line passes the chosen point
        diameter = rng.uniform(*cfg.line_diameter_mm)
        if cfg.clutter == "plain":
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

    # distractors -----------------------------------------------------------------------------
    def _branch(
        self, start, direction, length, radius, level, max_level, oid, leaves, leaf_size, parts
    ):
        rng = self.rng
        nseg = 3 + max_level - level
        path = [np.asarray(start, float)]
        d = _unit(direction)
        for _ in range(nseg):
            d = _unit(d + rng.normal(0, 0.18, 3) + np.array([0, 0, 0.08]))
            path.append(path[-1] + d * length / nseg)
        pts = np.array(path)
        radii = np.linspace(radius, radius * 0.6, len(pts))
        tone = srgb_to_linear(np.array([95, 80, 65]) * rng.uniform(0.75, 1.15))
        parts.append(tube(pts, radii, tone, oid, BARK))
        if level >= max_level or radius < 3.0:
            if leaves:
                self._leaf_clumps(pts[-1], d, length, leaves, leaf_size, oid, parts)
            return
        children = int(rng.integers(2, 4))
        for _ in range(children):
            k = int(rng.integers(len(pts) // 2, len(pts)))
            axis = _unit(np.cross(d, rng.normal(0, 1, 3)))
            ang = rng.uniform(0.45, 0.95)
            nd = d * math.cos(ang) + np.cross(axis, d) * math.sin(ang)
            self._branch(
                pts[k],
                nd,
                length * rng.uniform(0.55, 0.8),
                radii[k] * rng.uniform(0.55, 0.72),
                level + 1,
                max_level,
                oid,
                leaves,
                leaf_size,
                parts,
            )

    def _leaf_clumps(self, tip, direction, length, leaves, leaf_size, oid, parts) -> None:
        """Clumps of small leaves around a twig's tip; leaves deep inside a clump are darker (less
        sky)."""
        rng = self.rng
        for _ in range(int(rng.integers(1, 3))):
            radius = rng.uniform(150, 380) * (0.6 + 0.4 * min(length / 1000.0, 1.5))
            centre = tip + direction * rng.uniform(0, radius) + rng.normal(0, radius * 0.3, 3)
            n = int(leaves * rng.uniform(0.7, 1.3))
            offs = rng.normal(0, 1, (n, 3))
            offs /= np.linalg.norm(offs, axis=1, keepdims=True)
            depth = rng.random(n) ** (1 / 3)
            offs *= (depth * radius)[:, None] * np.array([1.0, 1.0, 0.7])
            hue = self.leaf_hue + rng.normal(0, 0.015, n)
            sat = np.clip(self.leaf_sat + rng.normal(0, 0.08, n), 0.2, 0.95)
            val = np.clip(rng.uniform(0.35, 0.7, n) * (0.45 + 0.55 * depth), 0.05, 1.0)
            hsv = np.stack([hue * 179, sat * 255, val * 255], axis=1).clip(0, 255).astype(np.uint8)
            rgb = cv2.cvtColor(hsv.reshape(-1, 1, 3), cv2.COLOR_HSV2RGB).reshape(-1, 3)
            centres = centre + offs
            parts.append(
                Capsules(
                    centres,
                    centres.copy(),
                    rng.uniform(0.6, 1.3, n) * leaf_size,
                    np.zeros(n),
                    srgb_to_linear(rgb),
                    np.full(n, oid, np.int32),
                    np.full(n, LEAF, np.int32),
                )
            )

    def tree(self, crown: np.ndarray, ground_z: float) -> None:
        rng = self.rng
        dist = float(np.linalg.norm(crown))
        crown_r = min(rng.uniform(1500, 4000), 0.6 * dist)
        height = crown[2] - ground_z
        if height < crown_r + 1000:
            crown = crown + np.array([0, 0, crown_r + 1000 - height])
            height = crown_r + 1000
        foliage = str(rng.choice(["bare", "sparse", "full"], p=[0.3, 0.35, 0.35]))
        leaves = {"bare": 0, "sparse": 30, "full": 90}[foliage]
        leaf_size = rng.uniform(10, 18) if foliage == "sparse" else rng.uniform(12, 22)
        self.leaf_hue = rng.uniform(0.2, 0.29)
        self.leaf_sat = rng.uniform(0.45, 0.8)
        oid = self.new_id("tree", crown=crown.tolist(), crown_radius=crown_r, foliage=foliage)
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
            d = _unit(rng.normal(0, 1, 3) * [1, 1, 0] + np.array([0, 0, rng.uniform(0.6, 1.6)]))
            self._branch(
                start,
                d,
                crown_r * rng.uniform(0.7, 1.0),
                radius * rng.uniform(0.45, 0.6),
                1,
                max_level,
                oid,
                leaves,
                leaf_size,
                parts,
            )
        self.caps.extend(parts)

    def visible_vertex(self, spec: LineSpec) -> tuple[np.ndarray, np.ndarray] | None:
        """A random vertex of a line inside the left image and the line's direction there."""
        uv, z = self.cam_w.project(spec.points)
        inside = np.flatnonzero(
            (z > 50) & (uv[:, 0] >= 0) & (uv[:, 0] < self.w) & (uv[:, 1] >= 0) & (uv[:, 1] < self.h)
        )
        inside = inside[(inside > 0) & (inside < len(spec.points) - 1)]
        if not len(inside):
            return None
        k = int(self.rng.choice(inside))
        return spec.points[k], _unit(spec.points[k + 1] - spec.points[k - 1])

    def urban_clutter(self, lines: list[LineSpec]) -> None:
        """Street trees grown through the lines (crowns at the line's own depth, so branches cross
        in front of and behind it) and loose branches lying beside a line, nearly parallel: the
        distractors a pruning robot works among."""
        rng = self.rng
        if not lines:
            return
        for _ in range(int(rng.integers(1, 4))):
            at = self.visible_vertex(lines[int(rng.integers(len(lines)))])
            if at is not None:
                p = at[0]
                self.tree(p * rng.uniform(0.8, 1.25) + rng.normal(0, 300, 3), self.ground_z)
        for _ in range(int(rng.integers(1, 6))):
            at = self.visible_vertex(lines[int(rng.integers(len(lines)))])
            if at is None:
                continue
            p, tangent = at
            depth = float(np.linalg.norm(p))
            side = _unit(np.cross(tangent, rng.normal(0, 1, 3)))
            d = _unit(tangent * rng.choice([-1, 1]) + rng.normal(0, 0.2, 3))
            length = rng.uniform(800, 3000) * (depth / 4000.0) ** 0.5
            start = p + side * depth * rng.uniform(0.005, 0.08) - d * length * rng.uniform(0, 0.6)
            foliage = str(rng.choice(["bare", "sparse"]))
            self.leaf_hue = rng.uniform(0.2, 0.29)
            self.leaf_sat = rng.uniform(0.45, 0.8)
            oid = self.new_id("branch", start=start.tolist(), foliage=foliage)
            parts: list[Capsules] = []
            self._branch(
                start,
                d,
                length,
                rng.uniform(6, 35),
                2,
                3,
                oid,
                30 if foliage == "sparse" else 0,
                rng.uniform(10, 18),
                parts,
            )
            self.caps.extend(parts)

    def building(self, centre: np.ndarray, ground_z: float) -> None:
        rng = self.rng
        horiz = _unit(np.array([centre[0], centre[1], 0.0]))
        yaw = rng.uniform(-0.7, 0.7)
        normal = -np.array(
            [
                horiz[0] * math.cos(yaw) - horiz[1] * math.sin(yaw),
                horiz[0] * math.sin(yaw) + horiz[1] * math.cos(yaw),
                0.0,
            ]
        )
        U = np.array([-normal[1], normal[0], 0.0])
        V = np.array([0.0, 0.0, 1.0])
        width = rng.uniform(8000, 30000)
        roof = min(centre[2] + rng.uniform(-1500, 7000), ground_z + 40000)
        roof = max(roof, ground_z + 3500)
        height = roof - ground_z
        origin = np.array([centre[0], centre[1], ground_z]) - U * width * rng.uniform(0.2, 0.8)
        material = str(rng.choice(["brick", "plaster"]))
        wall_rgb = tuple(
            float(v)
            for v in rng.choice(
                [
                    [205, 195, 175],
                    [190, 180, 170],
                    [215, 205, 185],
                    [170, 160, 150],
                    [200, 170, 140],
                ]
            )
        )
        oid = self.new_id(
            "building",
            material=material,
            width=width,
            height=height,
            origin=origin.tolist(),
            normal=normal.tolist(),
        )
        floor = rng.uniform(2800, 3300)
        win_w, win_h = rng.uniform(900, 1500), rng.uniform(1200, 1700)
        pitch_x = win_w + rng.uniform(900, 2200)
        seed = int(rng.integers(1 << 30))
        frame_rgb = srgb_to_linear(rng.choice([[235, 235, 230], [90, 60, 40], [60, 60, 65]]))
        noise = self.noise

        def facade(hits: Hits, colour, object_id, _seed=seed):
            u, v = hits.texcoord[:, 0], hits.texcoord[:, 1]
            if material == "brick":
                alb = brick(u, v, noise, _seed, self.footprint(hits))
            else:
                alb = plaster(u, v, noise, wall_rgb)
            # windows: glass that mirrors the sky, frames, sills
            fu = np.mod(u - pitch_x * 0.5, pitch_x)
            fv = np.mod(v - 900.0, floor)
            in_win = (fu < win_w) & (fv < win_h) & (v > 900.0) & (v < height - 600)
            frame_w = 70.0
            glass = (
                in_win
                & (fu > frame_w)
                & (fu < win_w - frame_w)
                & (fv > frame_w)
                & (fv < win_h - frame_w)
                & (np.abs(fu - win_w / 2) > frame_w / 2)
            )
            sill = (
                (fu > -60)
                & (fu < win_w + 60)
                & (fv > win_h)
                & (fv < win_h + 60)
                & (v < height - 600)
            )
            alb = np.where((in_win & ~glass)[:, None] | sill[:, None], frame_rgb[None, :], alb)
            out = shade(hits, alb, self.light, self.sun_lit(hits.point, object_id))
            if glass.any():
                refl = sky(
                    hits.view[glass] * np.array([-1, -1, -1])
                    + 2
                    * hits.normal[glass]
                    * np.einsum("ij,ij->i", hits.view[glass], hits.normal[glass])[:, None],
                    self.light,
                    self.clouds,
                    self.cloud_cover,
                    self.haze,
                )
                inside = srgb_to_linear([40, 42, 45]) * (
                    0.6 + 0.4 * sample(noise, u[glass] / 200, v[glass] / 200)[:, None]
                )
                out[glass] = (0.35 * refl + inside).astype(np.float32)
            return out

        self.rects.append(Rect(origin, U, V, width, height, oid, facade))
        # gutter along the roof edge and a downpipe: long thin straight edges
        gutter = np.array(
            [origin + V * height + normal * 120, origin + U * width + V * height + normal * 120]
        )
        gid = self.new_id("gutter")
        self.caps.append(
            tube(
                np.linspace(gutter[0], gutter[1], max(int(width / 1500), 2)),
                55.0,
                srgb_to_linear([120, 120, 118]),
                gid,
                METAL,
            )
        )
        pipe_x = rng.uniform(0.05, 0.95) * width
        pipe = np.array(
            [origin + U * pipe_x + normal * 90, origin + U * pipe_x + V * height + normal * 90]
        )
        self.caps.append(
            tube(
                np.linspace(pipe[0], pipe[1], max(int(height / 1500), 2)),
                45.0,
                srgb_to_linear([125, 125, 122]),
                gid,
                METAL,
            )
        )
        if rng.random() < 0.5:
            # a side wall: the building's vertical corner edge against the sky
            side_u = -normal
            side_origin = origin + (U * width if rng.random() < 0.5 else np.zeros(3))
            sid = self.new_id("building side", material="plaster")
            noise2 = self.noise

            def side(hits: Hits, colour, object_id):
                alb = plaster(hits.texcoord[:, 0], hits.texcoord[:, 1], noise2, wall_rgb, 0.35)
                return shade(hits, alb * 0.95, self.light, self.sun_lit(hits.point, object_id))

            self.rects.append(
                Rect(side_origin, side_u, V, rng.uniform(6000, 15000), height, sid, side)
            )

    def fence(self, centre: np.ndarray) -> None:
        rng = self.rng
        alpha = rng.uniform(-1.0, 1.0)
        along = np.array([math.cos(alpha), math.sin(alpha), 0.0])
        length = rng.uniform(8000, 20000)
        start = centre - along * length / 2
        height = rng.uniform(1100, 1800)
        kind = str(rng.choice(["bars", "pickets"]))
        oid = self.new_id("fence", style=kind, length=length, height=height, start=start.tolist())
        up = np.array([0, 0, 1.0])
        post_gap = rng.uniform(2000, 2800)
        posts = np.arange(0, length + 1, post_gap)
        wood_rgb = srgb_to_linear([125, 100, 75] if kind == "pickets" else [70, 72, 74])
        mat = WOOD if kind == "pickets" else PAINT
        for p in posts:
            base = start + along * p
            self.caps.append(
                tube(np.array([base, base + up * (height + 100)]), 45.0, wood_rgb, oid, mat)
            )
        for rail_h in (0.2, 0.85) if kind == "pickets" else (0.1, 0.5, 0.95):
            pts = np.linspace(
                start + up * height * rail_h,
                start + along * length + up * height * rail_h,
                max(int(length / 1000), 2),
            )
            self.caps.append(tube(pts, 22.0 if kind == "bars" else 30.0, wood_rgb, oid, mat))
        if kind == "bars":
            xs = np.arange(60, length, rng.uniform(100, 160))
            for x in xs:
                base = start + along * x
                self.caps.append(
                    tube(np.array([base + up * 60, base + up * height]), 9.0, wood_rgb, oid, PAINT)
                )
        else:
            normal = np.cross(up, along)
            gap = rng.uniform(120, 180)
            pw = gap * rng.uniform(0.55, 0.8)
            noise = self.noise
            pick_rgb = srgb_to_linear(
                rng.choice([[200, 195, 185], [130, 100, 70], [160, 140, 110]])
            )

            def picket(hits: Hits, colour, object_id):
                grain = sample(noise, hits.texcoord[:, 0] / 2.0, hits.texcoord[:, 1] / 40.0)
                alb = pick_rgb[None, :] * np.clip(1 + 0.2 * grain, 0.4, 1.5)[:, None]
                return shade(hits, alb, self.light, self.sun_lit(hits.point, object_id))

            def pickets(u, v):
                # the boards with pointed tops, the gaps between them cut out of one plane
                f = np.mod(u, gap)
                tip = height - 0.5 * pw * np.abs(2 * f / pw - 1)
                return (f < pw) & (v <= tip)

            self.rects.append(
                Rect(
                    start + along * 40 + normal * 40,
                    along,
                    up,
                    length - 80,
                    height,
                    oid,
                    picket,
                    mask=pickets,
                )
            )

    def pole(
        self, base: np.ndarray, top_z: float, kind: str, arm_dir: np.ndarray | None = None
    ) -> None:
        up = np.array([0, 0, 1.0])
        top = np.array([base[0], base[1], top_z])
        if kind == "wood":
            oid = self.new_id("pole", material="wood", base=base.tolist(), height=top_z - base[2])
            self.caps.append(
                tube(
                    np.linspace(base, top, 8),
                    np.linspace(150, 110, 8),
                    srgb_to_linear([105, 85, 65]),
                    oid,
                    WOOD,
                )
            )
            if arm_dir is not None:
                arm = np.array([top - up * 400 - arm_dir * 1100, top - up * 400 + arm_dir * 1100])
                self.caps.append(tube(arm, 55.0, srgb_to_linear([100, 82, 64]), oid, WOOD))
        else:
            oid = self.new_id("pole", material="steel", base=base.tolist(), height=top_z - base[2])
            grey = srgb_to_linear([150, 152, 150])
            self.caps.append(
                tube(np.linspace(base, top, 8), np.linspace(95, 55, 8), grey, oid, PAINT)
            )
            d = arm_dir if arm_dir is not None else np.array([1.0, 0, 0])
            arm = np.array([top, top + d * 1200 + up * 200, top + d * 1800 + up * 150])
            self.caps.append(tube(arm, 35.0, grey, oid, PAINT))
            self.caps.append(
                spheres(arm[-1:] - up * 80, 140.0, srgb_to_linear([200, 200, 195]), oid, INSULATOR)
            )

    def skyline(self) -> None:
        """A ring of distant tree lines and rooftops (150-400 m) so the ground does not end at the
        sky."""
        rng = self.rng
        radius = rng.uniform(150_000, 400_000)
        kind = str(rng.choice(["trees", "city", "mixed"]))
        oid = self.new_id("skyline", style=kind, distance=radius)
        sides = 12
        side = 2 * radius * math.tan(math.pi / sides)
        noise = self.noise
        top = rng.uniform(8_000, 25_000)
        seed = int(rng.integers(1 << 30))
        tree_rgb = srgb_to_linear([55, 75, 45]) * rng.uniform(0.8, 1.2)
        town_rgbs = srgb_to_linear(
            np.array(
                [[150, 140, 125], [110, 105, 100], [165, 150, 130], [95, 90, 92], [130, 110, 95]],
                float,
            )
        )

        def height(u):
            hills = top * (0.6 + 0.25 * sample(noise, u / 9000.0, np.full_like(u, 7.0)))
            crowns = top * 0.12 * sample(noise, u / 1500.0 + 40.0, np.full_like(u, 19.0))
            block = np.floor(u / 14_000.0)
            roofs = top * (0.3 + 1.2 * hash_unit(block, seed)) * (hash_unit(block, seed + 1) < 0.6)
            if kind == "trees":
                return hills + crowns
            if kind == "city":
                return np.maximum(roofs, 0.25 * top + crowns * 0.3)
            return np.maximum(hills + crowns, roofs)

        def mask(u, v):
            return v <= height(u)

        def shader(hits, colour, object_id):
            u, v = hits.texcoord[:, 0], hits.texcoord[:, 1]
            block = np.floor(u / 14_000.0)
            roofs = top * (0.3 + 1.2 * hash_unit(block, seed)) * (hash_unit(block, seed + 1) < 0.6)
            is_town = (v <= roofs) if kind != "trees" else np.zeros(len(u), bool)
            f = 1.0 + 0.25 * sample(noise, u / 700.0, v / 700.0)
            town = town_rgbs[(hash_unit(block, seed + 2) * len(town_rgbs)).astype(int)]
            windows = (
                (np.mod(u, 3000.0) < 1400.0)
                & (np.mod(v, 3000.0) > 1200.0)
                & (hash_unit(block, seed + 3) < 0.7)
            )
            town = town * np.where(windows, 0.45, 1.0)[:, None]
            alb = np.where(is_town[:, None], town, tree_rgb[None, :] * f[:, None])
            return shade(hits, alb, self.light, None)

        for k in range(sides):
            a0 = 2 * math.pi * k / sides
            mid = np.array([math.cos(a0), math.sin(a0), 0.0]) * radius
            along = np.array([-math.sin(a0), math.cos(a0), 0.0])
            origin = mid - along * side / 2 + np.array([0, 0, self.ground_z - 2000])
            rect = Rect(origin, along, np.array([0, 0, 1.0]), side, 2.5 * top, oid, shader)
            rect.mask = lambda u, v, off=k * side: mask(u + off, v)

            def shifted(
                hits: Hits, c: np.ndarray, o: np.ndarray, off: float = k * side
            ) -> np.ndarray:
                return shader(_shift(hits, off), c, o)

            rect.shader = shifted
            self.rects.append(rect)

    def ground_hit(self, tries: int = 30) -> np.ndarray | None:
        """A visible point of the ground within 3-30 m, if the view shows the ground."""
        for _ in range(tries):
            x, y = self.random_pixel(0.05)
            d = self.pixel_ray(x, y)
            if d[2] >= -1e-3:
                continue
            t = self.ground_z / d[2]
            p = d * t
            if 3000 < np.linalg.norm(p) < 30000:
                return p
        return None

    def footprint(self, hits: Hits) -> np.ndarray:
        """Size of a pixel on the surface (mm): depth / f, stretched by the viewing angle."""
        cos = np.abs(np.einsum("ij,ij->i", hits.normal, hits.view))
        return hits.depth / self.K[0, 0] / np.maximum(cos, 0.15)

    def sun_lit(self, points: np.ndarray, object_id=None) -> np.ndarray:
        lit = (
            self.shadow.lit(points, object_id)
            if self.shadow is not None
            else np.ones(len(points), np.float32)
        )
        # illumination changes: slow cloud shadows drifting over the scene
        cs = sample(
            self.noise, points @ self.cloud_axes[0] / 4000.0, points @ self.cloud_axes[1] / 4000.0
        )
        return lit * np.clip(1.0 - self.cloud_shadow * np.clip(cs, 0, None), 0.25, 1.0)


def build_scene(rng: np.random.Generator, config: SceneConfig) -> Scene:
    """A random scene for ``config``; every random choice comes from ``rng``."""
    b = _Builder(rng, config)
    b.choose_view()
    lines = b.make_lines()
    # the ground lies a few metres below the lowest visible part of the lines
    lows = [s.points[:, 2].min() for s in lines if len(s.points)]
    low = min(lows) if lows else -3000.0
    b.ground_z = min(low - rng.uniform(3000, 6500), -rng.uniform(1500, 3000))
    # light: sun, sky, bounce; overcast days have a weak sun and a bright sky
    cover = float(rng.uniform(*config.cloud_cover))
    sun_el, sun_az = math.radians(rng.uniform(18, 70)), rng.uniform(0, 2 * math.pi)
    sun = np.array(
        [math.cos(sun_el) * math.cos(sun_az), math.cos(sun_el) * math.sin(sun_az), math.sin(sun_el)]
    )
    strength = 2.6 * (1.0 - 0.65 * max(cover - 0.45, 0) / 0.55)
    warm = rng.uniform(0.0, 0.12)
    sun_rgb = strength * np.array([1.0, 0.96 - warm * 0.5, 0.9 - warm])
    sky_rgb = np.array([0.3, 0.38, 0.5]) * (1.0 + 0.8 * cover)
    ground_rgb = np.array([0.2, 0.18, 0.15])
    b.haze = np.array([0.72, 0.78, 0.86]) * rng.uniform(0.9, 1.05)
    b.light = Light(
        sun=sun, up=np.array([0, 0, 1.0]), sun_rgb=sun_rgb, sky_rgb=sky_rgb, ground_rgb=ground_rgb
    )
    b.clouds = fractal_noise(rng, 512, 3.0)
    b.cloud_cover = cover
    b.cloud_shadow = float(rng.uniform(0.0, 0.6) * cover)
    ca = rng.uniform(0, math.pi)
    b.cloud_axes = (
        np.array([math.cos(ca), math.sin(ca), 0.0]),
        np.array([-math.sin(ca), math.cos(ca), 0.0]),
    )
    b.shadow = None
    # ground
    gid = b.new_id("ground", z=b.ground_z)
    gkind = str(rng.choice(["grass", "asphalt"]))
    noise = b.noise

    def ground_shader(hits: Hits, colour, object_id):
        alb = ground(hits.texcoord[:, 0], hits.texcoord[:, 1], noise, gkind)
        return shade(hits, alb, b.light, b.sun_lit(hits.point, object_id))

    span = 1_500_000.0
    b.rects.append(
        Rect(
            np.array([-span, -span, b.ground_z]),
            np.array([1.0, 0, 0]),
            np.array([0, 1.0, 0]),
            2 * span,
            2 * span,
            gid,
            ground_shader,
        )
    )
    b.skyline()
    # poles at the ends of each line bundle's span
    if lines:
        groups: dict[tuple, list[LineSpec]] = {}
        for s in lines:
            groups.setdefault(tuple(np.round(s.direction, 6)), []).append(s)
        for group in groups.values():
            for end in (0, 1):
                ends = np.array([_catenary_points(s, np.array([s.span[end]]))[0] for s in group])
                c = ends.mean(axis=0)
                base = (
                    np.array([c[0], c[1], b.ground_z])
                    + np.cross([0, 0, 1.0], group[0].direction) * 250
                )
                b.pole(
                    base, ends[:, 2].max() + 700, "wood", np.cross([0, 0, 1.0], group[0].direction)
                )
                for p in ends:
                    b.caps.append(
                        tube(
                            np.array([p, p - np.array([0, 0, 180])]),
                            40.0,
                            srgb_to_linear([200, 205, 200]),
                            b.objects[-1]["id"],
                            INSULATOR,
                        )
                    )
    ref_depth = [b.line_view_stats(s.points)[0] for s in lines] or [4000.0]
    # trees in front of, between and behind the lines
    for _ in range(int(rng.integers(config.trees[0], config.trees[1] + 1))):
        d = float(np.median(ref_depth))
        if d > 3500 and rng.random() < 0.5:
            depth = rng.uniform(0.4, 0.75) * d
        else:
            depth = rng.uniform(1.1, 2.5) * d + 2500
        depth = max(depth, 2500.0)
        x, y = b.random_pixel(0.0)
        b.tree(b.pixel_ray(x, y) * depth, b.ground_z)
    if rng.random() < config.wall_probability:
        x, y = b.random_pixel(0.05)
        depth = rng.uniform(max(6000, 1.2 * min(ref_depth)), 25000)
        b.building(b.pixel_ray(x, y) * depth, b.ground_z)
    if rng.random() < config.fence_probability:
        p = b.ground_hit()
        if p is not None:
            b.fence(p)
    if rng.random() < config.pole_probability * 0.6:
        p = b.ground_hit()
        if p is not None:
            b.pole(
                p,
                b.ground_z + rng.uniform(5000, 9000),
                "steel",
                _unit(np.array([rng.normal(), rng.normal(), 0.0])),
            )
    if config.clutter == "urban":
        b.urban_clutter(lines)
    caps = Capsules.concat(b.caps)
    # to the left camera's frame
    R = b.Rw
    to_cam = lambda p: np.asarray(p, np.float64) @ R.T  # noqa: E731 - the camera is at the world origin
    caps_c = Capsules(
        to_cam(caps.a), to_cam(caps.b), caps.r, caps.s0, caps.colour, caps.object_id, caps.material
    )
    rects_c = [
        Rect(
            to_cam(r.origin),
            to_cam(r.U),
            to_cam(r.V),
            r.width,
            r.height,
            r.object_id,
            r.shader,
            r.colour,
            r.mask,
        )
        for r in b.rects
    ]
    wires = []
    for s in lines:
        s.points = to_cam(s.points)
        wires.append(Wire(s.points, s.diameter / 2.0, s.instance, s.instance))
    light_c = Light(
        sun=R @ sun,
        up=R @ np.array([0, 0, 1.0]),
        sun_rgb=sun_rgb,
        sky_rgb=sky_rgb,
        ground_rgb=ground_rgb,
    )
    b.light = light_c
    b.cloud_axes = (R @ b.cloud_axes[0], R @ b.cloud_axes[1])
    baseline = config.baseline_mm
    left = Camera(b.K, config.image_size)
    right = Camera(b.K, config.image_size, np.eye(3), np.array([baseline, 0.0, 0.0]))
    if config.shadows:
        corners = np.array([[0, 0], [b.w, 0], [0, b.h], [b.w, b.h]], float)
        rays = np.stack([np.linalg.inv(b.K) @ [x, y, 1.0] for x, y in corners])
        region = np.concatenate([rays * 300.0, rays * 30000.0])
        b.shadow = ShadowMap(
            light_c.sun,
            region,
            caps_c,
            [r for r in rects_c if r.object_id != gid],
            wires,
            size=2048 if max(config.image_size) > 1000 else 1024,
        )
    shaders = capsule_shaders(b)
    wire_shaders = [wire_shader(b, rng) for _ in wires]
    description = {
        "view": b.kind,
        "camera": {
            "pitch_deg": math.degrees(b.pitch),
            "roll_deg": math.degrees(b.roll),
            "height_mm": -b.ground_z,
        },
        "gravity": (R @ np.array([0, 0, -1.0])).tolist(),
        "sun": light_c.sun.tolist(),
        "cloud_cover": cover,
        "lines": [
            {
                "id": s.instance,
                "diameter_mm": s.diameter,
                "catenary_a_mm": s.a,
                "vertex_mm": (R @ s.vertex).tolist(),
                "direction": (R @ s.direction).tolist(),
                "span_mm": list(s.span),
                **({} if s.twist is None else {"twist_mm": list(s.twist[:2])}),
            }
            for s in lines
        ],
        "objects": b.objects,
    }
    scene = Scene(
        left,
        right,
        light_c,
        caps_c,
        rects_c,
        wires,
        shaders,
        wire_shaders,
        b.clouds,
        cover,
        b.haze,
        b.shadow,
        description,
    )
    return scene
