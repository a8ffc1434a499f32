"""Man-made distractors of a synthetic scene: building facades with windows, gutters and
downpipes; fences of bars or pickets; wooden and steel poles; the distant skyline.

Long straight edges a line detector must not take for energy lines; placed in the scene's world
frame (Z up, mm) by :func:`pipeline.synthetic.scene.build_scene`.
"""

from __future__ import annotations

import math
from typing import TYPE_CHECKING

import numpy as np

from .energy_lines import unit
from .render import Hits, Rect, spheres, tube
from .shading import INSULATOR, METAL, PAINT, WOOD
from .textures import brick, hash_unit, plaster, sample, shade, sky, srgb_to_linear

if TYPE_CHECKING:
    from .scene import _Builder


def _shift(hits: Hits, du: float) -> Hits:
    """``hits`` with their texture coordinate u moved by ``du``."""
    tex = hits.texcoord.copy()
    tex[:, 0] += du
    return Hits(hits.pixel, hits.point, hits.normal, hits.view, hits.depth, hits.item, tex)


def building(b: _Builder, centre: np.ndarray, ground_z: float) -> None:
    """A brick or plaster wall facing the camera near ``centre`` with rows of windows, a gutter
    and a downpipe, sometimes a side wall."""
    rng = b.rng
    horiz = unit(np.array([centre[0], centre[1], 0.0]))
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
    oid = b.new_id(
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
    noise = b.noise

    def facade(hits: Hits, colour, object_id, _seed=seed):
        u, v = hits.texcoord[:, 0], hits.texcoord[:, 1]
        if material == "brick":
            alb = brick(u, v, noise, _seed, b.footprint(hits))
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
            (fu > -60) & (fu < win_w + 60) & (fv > win_h) & (fv < win_h + 60) & (v < height - 600)
        )
        alb = np.where((in_win & ~glass)[:, None] | sill[:, None], frame_rgb[None, :], alb)
        out = shade(hits, alb, b.light, b.sun_lit(hits.point, object_id))
        if glass.any():
            refl = sky(
                hits.view[glass] * np.array([-1, -1, -1])
                + 2
                * hits.normal[glass]
                * np.einsum("ij,ij->i", hits.view[glass], hits.normal[glass])[:, None],
                b.light,
                b.clouds,
                b.cloud_cover,
                b.haze,
            )
            inside = srgb_to_linear([40, 42, 45]) * (
                0.6 + 0.4 * sample(noise, u[glass] / 200, v[glass] / 200)[:, None]
            )
            out[glass] = (0.35 * refl + inside).astype(np.float32)
        return out

    b.rects.append(Rect(origin, U, V, width, height, oid, facade))
    # gutter along the roof edge and a downpipe: long thin straight edges
    gutter = np.array(
        [origin + V * height + normal * 120, origin + U * width + V * height + normal * 120]
    )
    gid = b.new_id("gutter")
    b.caps.append(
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
    b.caps.append(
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
        sid = b.new_id("building side", material="plaster")
        noise2 = b.noise

        def side(hits: Hits, colour, object_id):
            alb = plaster(hits.texcoord[:, 0], hits.texcoord[:, 1], noise2, wall_rgb, 0.35)
            return shade(hits, alb * 0.95, b.light, b.sun_lit(hits.point, object_id))

        b.rects.append(Rect(side_origin, side_u, V, rng.uniform(6000, 15000), height, sid, side))


def fence(b: _Builder, centre: np.ndarray) -> None:
    """A fence of posts and rails with bars or pointed pickets, centred at ``centre`` on the
    ground."""
    rng = b.rng
    alpha = rng.uniform(-1.0, 1.0)
    along = np.array([math.cos(alpha), math.sin(alpha), 0.0])
    length = rng.uniform(8000, 20000)
    start = centre - along * length / 2
    height = rng.uniform(1100, 1800)
    kind = str(rng.choice(["bars", "pickets"]))
    oid = b.new_id("fence", style=kind, length=length, height=height, start=start.tolist())
    up = np.array([0, 0, 1.0])
    post_gap = rng.uniform(2000, 2800)
    posts = np.arange(0, length + 1, post_gap)
    wood_rgb = srgb_to_linear([125, 100, 75] if kind == "pickets" else [70, 72, 74])
    mat = WOOD if kind == "pickets" else PAINT
    for p in posts:
        base = start + along * p
        b.caps.append(tube(np.array([base, base + up * (height + 100)]), 45.0, wood_rgb, oid, mat))
    for rail_h in (0.2, 0.85) if kind == "pickets" else (0.1, 0.5, 0.95):
        pts = np.linspace(
            start + up * height * rail_h,
            start + along * length + up * height * rail_h,
            max(int(length / 1000), 2),
        )
        b.caps.append(tube(pts, 22.0 if kind == "bars" else 30.0, wood_rgb, oid, mat))
    if kind == "bars":
        xs = np.arange(60, length, rng.uniform(100, 160))
        for x in xs:
            base = start + along * x
            b.caps.append(
                tube(np.array([base + up * 60, base + up * height]), 9.0, wood_rgb, oid, PAINT)
            )
    else:
        normal = np.cross(up, along)
        gap = rng.uniform(120, 180)
        pw = gap * rng.uniform(0.55, 0.8)
        noise = b.noise
        pick_rgb = srgb_to_linear(rng.choice([[200, 195, 185], [130, 100, 70], [160, 140, 110]]))

        def picket(hits: Hits, colour, object_id):
            grain = sample(noise, hits.texcoord[:, 0] / 2.0, hits.texcoord[:, 1] / 40.0)
            alb = pick_rgb[None, :] * np.clip(1 + 0.2 * grain, 0.4, 1.5)[:, None]
            return shade(hits, alb, b.light, b.sun_lit(hits.point, object_id))

        def pickets(u, v):
            # the boards with pointed tops, the gaps between them cut out of one plane
            f = np.mod(u, gap)
            tip = height - 0.5 * pw * np.abs(2 * f / pw - 1)
            return (f < pw) & (v <= tip)

        b.rects.append(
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
    b: _Builder, base: np.ndarray, top_z: float, kind: str, arm_dir: np.ndarray | None = None
) -> None:
    """A wooden pole (with a cross-arm along ``arm_dir``) or a steel one with a lamp arm, from
    ``base`` up to ``top_z``."""
    up = np.array([0, 0, 1.0])
    top = np.array([base[0], base[1], top_z])
    if kind == "wood":
        oid = b.new_id("pole", material="wood", base=base.tolist(), height=top_z - base[2])
        b.caps.append(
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
            b.caps.append(tube(arm, 55.0, srgb_to_linear([100, 82, 64]), oid, WOOD))
    else:
        oid = b.new_id("pole", material="steel", base=base.tolist(), height=top_z - base[2])
        grey = srgb_to_linear([150, 152, 150])
        b.caps.append(tube(np.linspace(base, top, 8), np.linspace(95, 55, 8), grey, oid, PAINT))
        d = arm_dir if arm_dir is not None else np.array([1.0, 0, 0])
        arm = np.array([top, top + d * 1200 + up * 200, top + d * 1800 + up * 150])
        b.caps.append(tube(arm, 35.0, grey, oid, PAINT))
        b.caps.append(
            spheres(arm[-1:] - up * 80, 140.0, srgb_to_linear([200, 200, 195]), oid, INSULATOR)
        )


def skyline(b: _Builder) -> None:
    """A ring of distant tree lines and rooftops (150-400 m) so the ground does not end at the
    sky."""
    rng = b.rng
    radius = rng.uniform(150_000, 400_000)
    kind = str(rng.choice(["trees", "city", "mixed"]))
    oid = b.new_id("skyline", style=kind, distance=radius)
    sides = 12
    side = 2 * radius * math.tan(math.pi / sides)
    noise = b.noise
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
        return shade(hits, alb, b.light, None)

    for k in range(sides):
        a0 = 2 * math.pi * k / sides
        mid = np.array([math.cos(a0), math.sin(a0), 0.0]) * radius
        along = np.array([-math.sin(a0), math.cos(a0), 0.0])
        origin = mid - along * side / 2 + np.array([0, 0, b.ground_z - 2000])
        rect = Rect(origin, along, np.array([0, 0, 1.0]), side, 2.5 * top, oid, shader)
        rect.mask = lambda u, v, off=k * side: mask(u + off, v)

        def shifted(hits: Hits, c: np.ndarray, o: np.ndarray, off: float = k * side) -> np.ndarray:
            return shader(_shift(hits, off), c, o)

        rect.shader = shifted
        b.rects.append(rect)
