"""Random outdoor scenes around energy lines: catenaries, trees, buildings, fences, poles, sky.

A scene is built in a gravity-aligned world frame (Z up, the left camera at
the origin looking along +Y, pitched and rolled by the view) and stored in
the left camera's frame (x right, y down, z forward, mm), so every output
of :func:`pipeline.synthetic.generate_pair` is in that frame. Each energy
line is a catenary ``z = a (cosh(s / a) - 1)`` in its vertical plane
(3.2.5's model of a hanging cable) between two poles
(:mod:`pipeline.synthetic.energy_lines`); trees and the urban clutter come from
:mod:`pipeline.synthetic.vegetation`, buildings, fences, poles and the skyline
from :mod:`pipeline.synthetic.structures`.
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from dataclasses import dataclass, field, replace

import cv2
import numpy as np

from .config import SceneConfig
from .energy_lines import LineSpec, catenary_points, line_view_stats, make_lines, unit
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
    tube,
)
from .shading import INSULATOR, ShadowMap, WireShader, capsule_shaders, wire_shader
from .structures import building, fence, pole, skyline
from .textures import Light, fractal_noise, ground, sample, shade, sky, srgb_to_linear
from .vegetation import tree, urban_clutter

FIRST_OBJECT_ID = 100
VIEW_KINDS = ("below", "oblique", "horizontal", "sloped")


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


def _world_to_camera(pitch: float, roll: float) -> np.ndarray:
    """Rotation whose rows are the camera axes (x right, y down, z forward) in world coordinates."""
    f = np.array([0.0, math.cos(pitch), math.sin(pitch)])
    x0 = np.array([1.0, 0.0, 0.0])
    y0 = np.cross(f, x0)
    x = math.cos(roll) * x0 + math.sin(roll) * y0
    y = -math.sin(roll) * x0 + math.cos(roll) * y0
    return np.stack([x, y, f])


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

    # the ground and the light on surfaces ---------------------------------------------------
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


def _daylight(b: _Builder) -> None:
    """The sun, sky and ground bounce, haze and drifting cloud shadows; overcast days have a weak
    sun and a bright sky."""
    rng = b.rng
    cover = float(rng.uniform(*b.config.cloud_cover))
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


def _ground(b: _Builder) -> int:
    """The ground plane (grass or asphalt); its object id."""
    rng = b.rng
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
    return gid


def _line_poles(b: _Builder, lines: list[LineSpec]) -> None:
    """Wooden poles with insulators at both ends of each line bundle's span."""
    groups: dict[tuple, list[LineSpec]] = {}
    for s in lines:
        groups.setdefault(tuple(np.round(s.direction, 6)), []).append(s)
    for group in groups.values():
        for end in (0, 1):
            ends = np.array([catenary_points(s, np.array([s.span[end]]))[0] for s in group])
            c = ends.mean(axis=0)
            base = (
                np.array([c[0], c[1], b.ground_z]) + np.cross([0, 0, 1.0], group[0].direction) * 250
            )
            pole(
                b,
                base,
                ends[:, 2].max() + 700,
                "wood",
                np.cross([0, 0, 1.0], group[0].direction),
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


def _distractors(b: _Builder, lines: list[LineSpec]) -> None:
    """Trees in front of, between and behind the lines, maybe a building, a fence and a steel pole;
    urban scenes add their clutter (:func:`pipeline.synthetic.vegetation.urban_clutter`)."""
    rng, config = b.rng, b.config
    ref_depth = [line_view_stats(b.cam_w, s.points)[0] for s in lines] or [4000.0]
    for _ in range(int(rng.integers(config.trees[0], config.trees[1] + 1))):
        d = float(np.median(ref_depth))
        if d > 3500 and rng.random() < 0.5:
            depth = rng.uniform(0.4, 0.75) * d
        else:
            depth = rng.uniform(1.1, 2.5) * d + 2500
        depth = max(depth, 2500.0)
        x, y = b.random_pixel(0.0)
        tree(b, b.pixel_ray(x, y) * depth, b.ground_z)
    if rng.random() < config.wall_probability:
        x, y = b.random_pixel(0.05)
        depth = rng.uniform(max(6000, 1.2 * min(ref_depth)), 25000)
        building(b, b.pixel_ray(x, y) * depth, b.ground_z)
    if rng.random() < config.fence_probability:
        p = b.ground_hit()
        if p is not None:
            fence(b, p)
    if rng.random() < config.pole_probability * 0.6:
        p = b.ground_hit()
        if p is not None:
            pole(
                b,
                p,
                b.ground_z + rng.uniform(5000, 9000),
                "steel",
                unit(np.array([rng.normal(), rng.normal(), 0.0])),
            )
    if config.clutter == "urban":
        urban_clutter(b, lines)


def build_scene(rng: np.random.Generator, config: SceneConfig) -> Scene:
    """A random scene for ``config``; every random choice comes from ``rng``."""
    b = _Builder(rng, config)
    b.choose_view()
    lines = make_lines(b)
    # the ground lies a few metres below the lowest visible part of the lines
    lows = [s.points[:, 2].min() for s in lines if len(s.points)]
    low = min(lows) if lows else -3000.0
    b.ground_z = min(low - rng.uniform(3000, 6500), -rng.uniform(1500, 3000))
    _daylight(b)
    gid = _ground(b)
    skyline(b)
    _line_poles(b, lines)
    _distractors(b, lines)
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
    light_c = replace(b.light, sun=R @ b.light.sun, up=R @ b.light.up)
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
        "cloud_cover": b.cloud_cover,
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
        b.cloud_cover,
        b.haze,
        b.shadow,
        description,
    )
    return scene
