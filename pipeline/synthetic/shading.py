"""The synthetic scenes' lighting for the renderer: the sun's shadow map and the surface shaders
of each material (capsules: bark, leaves, wood, metal, paint, insulators; conductors).

:mod:`pipeline.synthetic.scene` places the objects; :mod:`pipeline.synthetic.render` draws them
with these shaders.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import TYPE_CHECKING, Any

import cv2
import numpy as np

from .render import Capsules, Hits, Rect, Shader, Wire
from .textures import sample, shade

if TYPE_CHECKING:
    from .scene import _Builder

BARK, LEAF, WOOD, METAL, PAINT, INSULATOR = 1, 2, 3, 4, 5, 6


class ShadowMap:
    """Depth of the first occluder seen from the sun (orthographic), for cast shadows.

    Occluders are drawn far to near (painter's order) at their farthest depth
    along the sun with their object id; a surface is shadowed by another
    object in front of it, and by its own object only well in front (a
    branch on the trunk, not a line's own next segment). A lookup averages
    five taps for a soft edge, like the sun's penumbra.
    """

    SELF_BIAS_MM = 400.0

    def __init__(
        self,
        sun: np.ndarray,
        region: np.ndarray,
        caps: Capsules,
        rects: list[Rect],
        wires: list[Wire],
        size: int = 2048,
    ):
        self.sun = sun / np.linalg.norm(sun)
        e1 = np.cross(self.sun, [0.0, 0.0, 1.0])
        if np.linalg.norm(e1) < 1e-6:
            e1 = np.cross(self.sun, [1.0, 0.0, 0.0])
        self.e1 = e1 / np.linalg.norm(e1)
        self.e2 = np.cross(self.sun, self.e1)
        uv = self._uv(region)
        self.lo = uv.min(axis=0)
        extent = max(float((uv.max(axis=0) - self.lo).max()), 1.0)
        self.texel = extent / (size - 1)
        self.map = np.full((size, size), np.inf, np.float32)
        self.ids = np.zeros((size, size), np.int32)
        items: list[tuple[float, int, int, Any]] = []  # (depth, object id, kind, footprint)
        if len(caps):
            da, db = -caps.a @ self.sun, -caps.b @ self.sun
            far = np.maximum(da, db) + caps.r
            pa, pb = self._tex(caps.a), self._tex(caps.b)
            thick = np.maximum(1, np.rint(2 * caps.r / self.texel)).astype(int)
            for k in range(len(caps)):
                items.append((far[k], int(caps.object_id[k]), 0, (pa[k], pb[k], thick[k])))
        for wire in wires:
            p = self._tex(wire.points)
            d = -wire.points @ self.sun
            for k in range(len(p) - 1):
                items.append(
                    (max(d[k], d[k + 1]) + wire.radius, wire.object_id, 0, (p[k], p[k + 1], 1))
                )
        for rect in rects:
            c = rect.corners()
            items.append((float((-c @ self.sun).max()), rect.object_id, 1, self._tex(c)))
        items.sort(key=lambda it: -it[0])
        lim = 1 << 20
        for depth, oid, kind, geo in items:
            if kind == 0:
                a, b, t = geo
                if np.abs(a).max() > lim or np.abs(b).max() > lim:
                    continue
                a, b = tuple(int(v) for v in a), tuple(int(v) for v in b)
                cv2.line(self.map, a, b, float(depth), int(t), cv2.LINE_8)
                cv2.line(self.ids, a, b, int(oid), int(t), cv2.LINE_8)
            else:
                poly = np.clip(geo, -lim, lim).astype(np.int32)
                cv2.fillConvexPoly(self.map, poly, float(depth))
                cv2.fillConvexPoly(self.ids, poly, int(oid))
        self.ids_f = self.ids.astype(np.float32)  # object ids are small: exact in float32

    def _uv(self, p: np.ndarray) -> np.ndarray:
        p = np.asarray(p, np.float64).reshape(-1, 3)
        return np.stack([p @ self.e1, p @ self.e2], axis=1)

    def _tex(self, p: np.ndarray) -> np.ndarray:
        return np.rint((self._uv(p) - self.lo) / self.texel)

    def lit(self, points: np.ndarray, object_id: np.ndarray | None = None) -> np.ndarray:
        """Fraction of the sun each point sees (1 = fully lit)."""
        n = len(points)
        if not n:
            return np.zeros(0, np.float32)
        t = ((self._uv(points) - self.lo) / self.texel).astype(np.float32)
        d = (-points @ self.sun).astype(np.float32)
        bias = np.float32(3.0 * self.texel + 15.0)
        width = 4096
        rows = -(-n // width)
        pad = rows * width - n

        def grid(v):
            return np.concatenate([v, np.zeros(pad, np.float32)]).reshape(rows, width)

        x, y = grid(t[:, 0]), grid(t[:, 1])
        same_id = None if object_id is None else np.asarray(object_id, np.float32)
        total = np.zeros(n, np.float32)
        for dx, dy in ((0, 0), (0.9, 0.4), (-0.4, 0.9), (-0.9, -0.4), (0.4, -0.9)):
            mx, my = x + np.float32(dx), y + np.float32(dy)
            occ = cv2.remap(
                self.map,
                mx,
                my,
                cv2.INTER_NEAREST,
                borderMode=cv2.BORDER_CONSTANT,
                borderValue=float("inf"),
            ).reshape(-1)[:n]
            limit = np.full(n, bias, np.float32)
            if same_id is not None:
                ids = cv2.remap(
                    self.ids_f,
                    mx,
                    my,
                    cv2.INTER_NEAREST,
                    borderMode=cv2.BORDER_CONSTANT,
                    borderValue=-1.0,
                ).reshape(-1)[:n]
                limit[ids == same_id] = np.float32(self.SELF_BIAS_MM)
            total += occ >= d - limit
        return total / np.float32(5.0)


@dataclass(frozen=True)
class WireShader:
    """A conductor's shader and its material (``kind``, written into the truth file)."""

    kind: str
    shader: Shader

    def __call__(self, hits: Hits, colour: np.ndarray, object_id: np.ndarray) -> np.ndarray:
        return self.shader(hits, colour, object_id)


def capsule_shaders(b: _Builder) -> dict:
    """The shader of each capsule material (bark, leaf, wood, metal, paint, insulator), lit
    through the scene's shadow map."""
    noise, fine = b.noise, b.noise_fine

    def bark_shader(hits, colour, object_id):
        f = 1.0 + 0.35 * sample(noise, hits.texcoord[:, 1] / 4.0 + 13.0, hits.texcoord[:, 0] / 30.0)
        return shade(
            hits, colour * np.clip(f, 0.25, 1.7)[:, None], b.light, b.sun_lit(hits.point, object_id)
        )

    def leaf_shader(hits, colour, object_id):
        f = 1.0 + 0.25 * sample(
            fine, hits.point[:, 0] / 6.0, hits.point[:, 1] / 6.0 + hits.point[:, 2] / 9.0
        )
        return shade(
            hits,
            colour * np.clip(f, 0.4, 1.5)[:, None],
            b.light,
            b.sun_lit(hits.point, object_id),
            specular=0.08,
            shininess=12,
        )

    def wood_shader(hits, colour, object_id):
        f = 1.0 + 0.22 * sample(noise, hits.texcoord[:, 1] / 2.0, hits.texcoord[:, 0] / 40.0)
        return shade(
            hits, colour * np.clip(f, 0.3, 1.6)[:, None], b.light, b.sun_lit(hits.point, object_id)
        )

    def metal_shader(hits, colour, object_id):
        f = 1.0 + 0.08 * sample(fine, hits.texcoord[:, 0] / 20.0, hits.texcoord[:, 1] / 5.0)
        return shade(
            hits,
            colour * f[:, None],
            b.light,
            b.sun_lit(hits.point, object_id),
            specular=0.5,
            shininess=40,
        )

    def paint_shader(hits, colour, object_id):
        return shade(
            hits, colour, b.light, b.sun_lit(hits.point, object_id), specular=0.2, shininess=25
        )

    def insulator_shader(hits, colour, object_id):
        return shade(
            hits, colour, b.light, b.sun_lit(hits.point, object_id), specular=0.8, shininess=60
        )

    return {
        BARK: bark_shader,
        LEAF: leaf_shader,
        WOOD: wood_shader,
        METAL: metal_shader,
        PAINT: paint_shader,
        INSULATOR: insulator_shader,
    }


def wire_shader(b: _Builder, rng: np.random.Generator) -> WireShader:
    """Bare aluminium (bright, glinting) or insulated black conductor."""
    kind = str(rng.choice(["aluminium", "black", "weathered"], p=[0.45, 0.35, 0.2]))
    albedo, spec, shine = {
        "aluminium": (0.42, 0.7, 35.0),
        "black": (0.035, 0.3, 18.0),
        "weathered": (0.16, 0.25, 12.0),
    }[kind]
    tint = np.array([1.0, 1.0, 1.0]) if kind != "weathered" else np.array([0.95, 0.97, 1.0])

    def wire_shader(hits, colour, object_id):
        return shade(
            hits,
            np.broadcast_to(albedo * tint, (len(hits.pixel), 3)),
            b.light,
            b.sun_lit(hits.point, object_id),
            specular=spec,
            shininess=shine,
        )

    return WireShader(kind, wire_shader)
