"""A small vectorised ray caster: capsules, energy lines and rectangles into depth buffers.

Every pixel's colour comes from the first surface its centre ray meets, so
both views of a pair see the same 3D scene with occlusion decided by depth
(a z-buffer). Tubes (branches, poles, bars, energy lines) are chains of
capsules, cylinders with round ends, intersected exactly. Capsules outside
the view frustum are culled; for the others, the pixels inside a bound of
their image (a 2D stadium, enumerated row by row) form (pixel, capsule)
pairs that are intersected at once, and ``numpy.minimum.at`` keeps the
nearest hit. Rectangles (walls, ground, pickets with holes) are
intersected over the bounds of their near-clipped image. Energy
lines are composited last with their exact pixel coverage, so a line
thinner than a pixel still shows as a faint curve, as in real photographs.

Coordinates: a world frame in mm (the left camera's frame for a rectified
pair: x right, y down, z forward); a camera has intrinsics ``K``, rotation
``R`` (world to camera) and centre ``C``.
"""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass, field

import numpy as np

NEAR_MM = 20.0
_RAY_CACHE: dict = {}
_PAIR_BUDGET = 1_500_000


@dataclass
class Camera:
    """A pinhole camera: ``x_cam = R (X - C)``, pixel = ``K x_cam`` (x right, y down, z forward)."""

    K: np.ndarray
    size: tuple[int, int]  # (width, height)
    R: np.ndarray = field(default_factory=lambda: np.eye(3))
    C: np.ndarray = field(default_factory=lambda: np.zeros(3))

    def __post_init__(self) -> None:
        self.K = np.asarray(self.K, np.float64)
        self.R = np.asarray(self.R, np.float64)
        self.C = np.asarray(self.C, np.float64).reshape(3)

    @property
    def focal(self) -> float:
        return float(self.K[0, 0])

    def to_camera(self, X: np.ndarray) -> np.ndarray:
        return (np.asarray(X, np.float64).reshape(-1, 3) - self.C) @ self.R.T

    def project(self, X: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """Pixel ``(x, y)`` (N, 2) and camera depth z (N,) of world points."""
        Xc = self.to_camera(X)
        z = Xc[:, 2]
        with np.errstate(divide="ignore", invalid="ignore"):
            uv = (Xc[:, :2] / z[:, None]) * np.diag(self.K)[:2] + self.K[:2, 2]
        return uv, z

    def pixel_rays(self) -> tuple[tuple[np.ndarray, np.ndarray, np.ndarray], np.ndarray]:
        """Unit world directions of every pixel centre (x, y, z components, flat float32) and their
        camera z.

        Cameras with the same intrinsics and rotation (both views of a rectified pair) share them.
        """
        key = (self.K.tobytes(), self.R.tobytes(), tuple(self.size))
        cached = _RAY_CACHE.get(key)
        if cached is None:
            w, h = self.size
            k = self.K.astype(np.float32)
            x = ((np.arange(w, dtype=np.float32) - k[0, 2]) / k[0, 0])[None, :]
            y = ((np.arange(h, dtype=np.float32) - k[1, 2]) / k[1, 1])[:, None]
            inv = 1.0 / np.sqrt(x * x + y * y + 1.0)
            cam = (np.broadcast_to(x, (h, w)) * inv, np.broadcast_to(y, (h, w)) * inv, inv)
            r = self.R.astype(np.float32)
            wx, wy, wz = (
                np.ascontiguousarray(
                    (cam[0] * r[0, j] + cam[1] * r[1, j] + cam[2] * r[2, j]).reshape(-1)
                )
                for j in range(3)
            )
            cached = ((wx, wy, wz), np.ascontiguousarray(inv.reshape(-1)))
            if len(_RAY_CACHE) > 8:
                _RAY_CACHE.clear()
            _RAY_CACHE[key] = cached
        return cached

    def rays(self, px: np.ndarray, py: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """Unit world directions (N, 3) of pixel centres and the camera-z of each unit ray (N,)."""
        k = self.K
        x = (px - k[0, 2]) / k[0, 0]
        y = (py - k[1, 2]) / k[1, 1]
        inv = 1.0 / np.sqrt(x * x + y * y + 1.0)
        dc = np.stack([x * inv, y * inv, inv], axis=1)
        return dc @ self.R, inv


@dataclass
class Frame:
    """Buffers of one view: linear radiance, depth (camera z, mm; inf = sky), object id, line id."""

    colour: np.ndarray
    depth: np.ndarray
    object_id: np.ndarray
    instance: np.ndarray

    @classmethod
    def empty(cls, size: tuple[int, int]) -> Frame:
        w, h = size
        return cls(
            colour=np.zeros((h, w, 3), np.float32),
            depth=np.full((h, w), np.inf, np.float32),
            object_id=np.zeros((h, w), np.int32),
            instance=np.zeros((h, w), np.uint16),
        )


@dataclass
class Hits:
    """Surface points seen at pixels (flat indices), with what a material needs to colour them."""

    pixel: np.ndarray  # flat pixel index
    point: np.ndarray  # (N, 3) world
    normal: np.ndarray  # (N, 3) unit, facing the camera
    view: np.ndarray  # (N, 3) unit direction from the point towards the camera
    depth: np.ndarray  # camera z
    item: np.ndarray  # index of the capsule / rectangle within its batch
    texcoord: np.ndarray  # (N, 2) surface coordinates in mm


# -- capsules ------------------------------------------------------------------------------


@dataclass
class Capsules:
    """Chains of capsules: segment ``a -> b`` with radius ``r``; ``s0`` the distance along the tube
    at ``a``."""

    a: np.ndarray
    b: np.ndarray
    r: np.ndarray
    s0: np.ndarray
    colour: np.ndarray  # (M, 3) linear albedo
    object_id: np.ndarray  # (M,) int
    material: np.ndarray  # (M,) int index into the shader table

    @classmethod
    def concat(cls, parts: list[Capsules]) -> Capsules:
        parts = [p for p in parts if len(p.r)]
        if not parts:
            z3 = np.zeros((0, 3))
            return cls(
                z3, z3, np.zeros(0), np.zeros(0), z3, np.zeros(0, np.int32), np.zeros(0, np.int32)
            )
        return cls(
            *(
                np.concatenate([getattr(p, n) for p in parts])
                for n in ("a", "b", "r", "s0", "colour", "object_id", "material")
            )
        )

    def __len__(self) -> int:
        return len(self.r)


def tube(points: np.ndarray, radius, colour, object_id: int, material: int) -> Capsules:
    """A tube through ``points`` (N, 3) with per-point (tapering) or constant radius."""
    points = np.asarray(points, np.float64)
    radius = np.broadcast_to(np.asarray(radius, np.float64), (len(points),))
    a, b = points[:-1], points[1:]
    seg = np.linalg.norm(b - a, axis=1)
    s0 = np.concatenate([[0.0], np.cumsum(seg)[:-1]])
    m = len(a)
    return Capsules(
        a,
        b,
        0.5 * (radius[:-1] + radius[1:]),
        s0,
        np.broadcast_to(np.asarray(colour, np.float64), (m, 3)).copy(),
        np.full(m, object_id, np.int32),
        np.full(m, material, np.int32),
    )


def spheres(centres: np.ndarray, radius, colour, object_id: int, material: int) -> Capsules:
    centres = np.asarray(centres, np.float64).reshape(-1, 3)
    m = len(centres)
    return Capsules(
        centres,
        centres.copy(),
        np.broadcast_to(np.asarray(radius, np.float64), (m,)).copy(),
        np.zeros(m),
        np.broadcast_to(np.asarray(colour, np.float64), (m, 3)).copy(),
        np.full(m, object_id, np.int32),
        np.full(m, material, np.int32),
    )


def _clip_to_near(cam: Camera, a: np.ndarray, b: np.ndarray, r: np.ndarray):
    """Camera-frame endpoints with the part whose end sphere reaches behind the near plane cut off.

    Only what lies within a radius of the camera's plane is lost: nothing
    the scenes place there could be seen.
    """
    ac, bc = cam.to_camera(a), cam.to_camera(b)
    za, zb = ac[:, 2], bc[:, 2]
    limit = NEAR_MM + r
    keep = np.maximum(za, zb) > limit
    with np.errstate(divide="ignore", invalid="ignore"):
        f = np.clip((limit - za) / (zb - za), 0.0, 1.0)
    f = np.where(np.isfinite(f), f, 0.0)
    cut = ac + f[:, None] * (bc - ac)
    ac = np.where((za < limit)[:, None], cut, ac)
    bc = np.where((zb < limit)[:, None], cut, bc)
    return ac, bc, keep


def _footprints(cam: Camera, a: np.ndarray, b: np.ndarray, r: np.ndarray, pad: float):
    """Each capsule's image as a 2D stadium: projected end points and a radius bound (px).

    A capsule is the convex hull of its two end spheres, so its image lies in
    the convex hull of theirs; a sphere of radius r at depth z moves a pixel by
    at most ``r / (z - r) * sqrt(f^2 + (x - cx)^2 + (y - cy)^2)``.
    """
    w, h = cam.size
    ac, bc, keep = _clip_to_near(cam, a, b, r)
    k = cam.K
    ends, rho = [], np.zeros(len(r))
    for p in (ac, bc):
        z = np.maximum(p[:, 2], NEAR_MM)
        uv = p[:, :2] / z[:, None] * np.diag(k)[:2] + k[:2, 2]
        off = uv - k[:2, 2]
        near = z - r
        spread = np.sqrt(cam.focal**2 + np.sum(off * off, axis=1))
        rho = np.maximum(
            rho,
            np.where(
                near >= NEAR_MM * 0.999, 1.1 * r / np.maximum(near, 1e-9) * spread, 4.0 * (w + h)
            ),
        )
        ends.append(uv)
    rho = rho + pad
    p, q = ends
    # cull what lies wholly outside a side plane of the view frustum (both end spheres beyond it)
    kinv = np.linalg.inv(k)
    corners = (
        np.array([[-0.5, -0.5, 1], [w - 0.5, -0.5, 1], [w - 0.5, h - 0.5, 1], [-0.5, h - 0.5, 1]])
        @ kinv.T
    )
    for i in range(4):
        n = np.cross(corners[i], corners[(i + 1) % 4])
        n /= np.linalg.norm(n)
        if n @ np.array([0.0, 0.0, 1.0]) > 0:
            n = -n  # outward
        keep &= ~((ac @ n > r) & (bc @ n > r))
    big = 1e6
    ok = (
        keep
        & np.isfinite(p).all(axis=1)
        & np.isfinite(q).all(axis=1)
        & (np.abs(p).max(axis=1) < big)
        & (np.abs(q).max(axis=1) < big)
    )
    return p, q, np.minimum(rho, 4.0 * (w + h)), ok


def _stadium_pairs(p, q, rho, ok, size, budget: int = _PAIR_BUDGET):
    """Yield (item, flat pixel) for the pixels inside each 2D stadium (segment p-q widened by rho).

    The stadium is convex, so each image row meets it in one interval: the
    union of the rows of its two end discs and of its middle band.
    """
    w, h = size
    ymin = np.clip(np.floor(np.minimum(p[:, 1], q[:, 1]) - rho), 0, h).astype(np.int64)
    ymax = np.clip(np.ceil(np.maximum(p[:, 1], q[:, 1]) + rho) + 1, 0, h).astype(np.int64)
    xmin = np.floor(np.minimum(p[:, 0], q[:, 0]) - rho)
    xmax = np.ceil(np.maximum(p[:, 0], q[:, 0]) + rho)
    nrows = np.where(ok & (xmax >= 0) & (xmin < w), np.maximum(ymax - ymin, 0), 0)
    items = np.flatnonzero(nrows)
    if not len(items):
        return
    counts = nrows[items]
    it = np.repeat(items, counts)
    row = ymin[it] + np.arange(int(counts.sum())) - np.repeat(np.cumsum(counts) - counts, counts)
    y = row + 0.0
    px, py, qx, qy, rr = p[it, 0], p[it, 1], q[it, 0], q[it, 1], rho[it]
    lo = np.full(len(it), np.inf)
    hi = np.full(len(it), -np.inf)
    for cx, cy in ((px, py), (qx, qy)):
        dy = y - cy
        inside = np.abs(dy) <= rr
        half = np.sqrt(np.maximum(rr * rr - dy * dy, 0.0))
        lo = np.where(inside, np.minimum(lo, cx - half), lo)
        hi = np.where(inside, np.maximum(hi, cx + half), hi)
    # the band: a parallelogram with corners p +- rho n, q +- rho n
    ex, ey = qx - px, qy - py
    length = np.hypot(ex, ey)
    nx = np.where(length > 0, -ey / np.maximum(length, 1e-12), 0.0) * rr
    ny = np.where(length > 0, ex / np.maximum(length, 1e-12), 0.0) * rr
    corners = ((px + nx, py + ny), (qx + nx, qy + ny), (qx - nx, qy - ny), (px - nx, py - ny))
    for k in range(4):
        (x0, y0), (x1, y1) = corners[k], corners[(k + 1) % 4]
        span = (y >= np.minimum(y0, y1)) & (y <= np.maximum(y0, y1)) & (y0 != y1)
        with np.errstate(divide="ignore", invalid="ignore"):
            x = x0 + (y - y0) * (x1 - x0) / np.where(y1 != y0, y1 - y0, 1.0)
        lo = np.where(span, np.minimum(lo, x), lo)
        hi = np.where(span, np.maximum(hi, x), hi)
    c0 = np.clip(np.floor(lo), 0, w).astype(np.int64)
    c1 = np.clip(np.ceil(hi) + 1, 0, w).astype(np.int64)
    c1 = np.where(np.isfinite(lo), c1, c0)
    n = np.maximum(c1 - c0, 0)
    keep = np.flatnonzero(n)
    it, row, c0, n = it[keep], row[keep], c0[keep], n[keep]
    cum = np.cumsum(n)
    start = 0
    while start < len(n):
        base = cum[start - 1] if start else 0
        stop = max(int(np.searchsorted(cum, base + budget, side="right")), start + 1)
        cnt = n[start:stop]
        rep = np.repeat(np.arange(start, stop), cnt)
        col = c0[rep] + np.arange(int(cnt.sum())) - np.repeat(np.cumsum(cnt) - cnt, cnt)
        yield it[rep], row[rep] * w + col
        start = stop


def _intersect(cam: Camera, pix: np.ndarray, geo: _CapsuleGeometry, item: np.ndarray):
    """Exact first hit of the rays of pixels ``pix`` with capsules ``item`` (float32, NaN = miss).

    Returns ray directions, ``t``, the axial coordinate ``s`` of the hit (0
    on the round end at a, the length on the one at b), and the ray parameter
    and distance of the closest approach between ray and segment.
    """
    dirs, _ = cam.pixel_rays()
    dx, dy, dz = dirs[0][pix], dirs[1][pix], dirs[2][pix]
    ux, uy, uz = geo.u[0][item], geo.u[1][item], geo.u[2][item]
    wx, wy, wz = geo.w[0][item], geo.w[1][item], geo.w[2][item]
    uw, length, r = geo.uw[item], geo.length[item], geo.r[item]
    bu = dx * ux + dy * uy + dz * uz
    dw = dx * wx + dy * wy + dz * wz
    denom = 1.0 - bu * bu
    ok = (denom > 1e-7) & (length > 0)
    safe = np.where(ok, denom, np.float32(1.0))
    tc = np.where(ok, (bu * uw - dw) / safe, -dw)
    sc = np.where(ok, (uw - bu * dw) / safe, uw)
    gx = wx + tc * dx - sc * ux
    gy = wy + tc * dy - sc * uy
    gz = wz + tc * dz - sc * uz
    d2_line = gx * gx + gy * gy + gz * gz
    r2 = r * r
    t_body = tc - np.sqrt(np.maximum(r2 - d2_line, 0.0) / safe)
    s_body = uw + t_body * bu
    body = ok & (d2_line <= r2) & (s_body >= 0) & (s_body <= length)
    at_b = np.where(ok, s_body > length, bu < 0) & (length > 0)
    s_end = np.where(at_b, length, np.float32(0.0))
    ox, oy, oz = wx - s_end * ux, wy - s_end * uy, wz - s_end * uz
    tce = -(dx * ox + dy * oy + dz * oz)
    ex, ey, ez = ox + tce * dx, oy + tce * dy, oz + tce * dz
    d2_end = ex * ex + ey * ey + ez * ez
    t_cap = tce - np.sqrt(np.maximum(r2 - d2_end, 0.0))
    t = np.where(body, t_body, np.where(d2_end <= r2, t_cap, np.float32(np.nan)))
    t = np.where(t > 0, t, np.float32(np.nan))
    s = np.where(body, s_body, s_end)
    # closest approach to the segment (s clamped), for the coverage of thin lines
    sk = np.clip(sc, 0.0, length)
    kx, ky, kz = wx - sk * ux, wy - sk * uy, wz - sk * uz  # camera centre minus axis point
    t_close = -(dx * kx + dy * ky + dz * kz)
    cx, cy, cz = kx + t_close * dx, ky + t_close * dy, kz + t_close * dz
    dist = np.sqrt(cx * cx + cy * cy + cz * cz)
    return (dx, dy, dz), t, s, t_close, dist, sk


@dataclass
class _CapsuleGeometry:
    """Per-capsule quantities relative to one camera centre, as float32 component arrays."""

    u: tuple
    w: tuple
    uw: np.ndarray
    length: np.ndarray
    r: np.ndarray

    @classmethod
    def of(cls, cam: Camera, a: np.ndarray, b: np.ndarray, r: np.ndarray) -> _CapsuleGeometry:
        ab = b - a
        length = np.linalg.norm(ab, axis=1)
        u = np.where(
            (length > 0)[:, None], ab / np.maximum(length, 1e-12)[:, None], [0.0, -1.0, 0.0]
        )
        w = cam.C[None, :] - a
        f = np.float32
        return cls(
            tuple(u[:, k].astype(f) for k in range(3)),
            tuple(w[:, k].astype(f) for k in range(3)),
            np.einsum("ij,ij->i", u, w).astype(f),
            length.astype(f),
            np.asarray(r, f),
        )


Shader = Callable[[Hits, np.ndarray, np.ndarray], np.ndarray]
"""``shader(hits, colour, object_id) -> linear RGB (N, 3)``; ``colour`` is the item's albedo."""


def _hit_frame(cam: Camera, a, u, s, t, d):
    """World hit points and unit normals (from the axis point at ``s``) from hit parameters."""
    point = cam.C + t[:, None] * d
    axis = a + s[:, None] * u
    normal = point - axis
    normal /= np.maximum(np.linalg.norm(normal, axis=1), 1e-12)[:, None]
    return point, normal


def render_capsules(frame: Frame, cam: Camera, caps: Capsules, shaders: dict[int, Shader]) -> None:
    """Ray-cast capsules into ``frame`` with a z-buffer; colour the winners with their material's
    shader."""
    if not len(caps):
        return
    depth = frame.depth.reshape(-1)
    colour = frame.colour.reshape(-1, 3)
    objects = frame.object_id.reshape(-1)
    geo = _CapsuleGeometry.of(cam, caps.a, caps.b, caps.r)
    _, zf = cam.pixel_rays()
    p, q, rho, ok = _footprints(cam, caps.a, caps.b, caps.r, 1.0)
    for item, pix in _stadium_pairs(p, q, rho, ok, cam.size):
        d, t, s, _, _, _ = _intersect(cam, pix, geo, item)
        hit = np.flatnonzero(np.isfinite(t))
        if not len(hit):
            continue
        hp = pix[hit]
        z = t[hit] * zf[hp]
        np.minimum.at(depth, hp, z)
        win = depth[hp] == z
        if not win.any():
            continue
        sel = hit[win]
        it = item[sel]
        dd = np.stack([d[0][sel], d[1][sel], d[2][sel]], axis=1).astype(np.float64)
        ab = caps.b[it] - caps.a[it]
        ln = np.linalg.norm(ab, axis=1)
        uu = np.where((ln > 0)[:, None], ab / np.maximum(ln, 1e-12)[:, None], [0.0, -1.0, 0.0])
        ss = s[sel].astype(np.float64)
        point, normal = _hit_frame(cam, caps.a[it], uu, ss, t[sel].astype(np.float64), dd)
        # surface coordinates: along the tube, and around it (arc length on the surface)
        ref = np.cross(uu, np.array([0.31, 0.79, 0.53]))
        ref /= np.maximum(np.linalg.norm(ref, axis=1), 1e-12)[:, None]
        ang = np.arctan2(
            np.einsum("ij,ij->i", np.cross(ref, normal), uu), np.einsum("ij,ij->i", ref, normal)
        )
        tex = np.stack([caps.s0[it] + ss, ang * caps.r[it]], axis=1)
        hits = Hits(
            pixel=hp[win], point=point, normal=normal, view=-dd, depth=z[win], item=it, texcoord=tex
        )
        out = np.empty((len(it), 3), np.float32)
        mats = caps.material[it]
        for m in np.unique(mats):
            k = mats == m
            out[k] = shaders[int(m)](_subset(hits, k), caps.colour[it[k]], caps.object_id[it[k]])
        colour[hits.pixel] = out
        objects[hits.pixel] = caps.object_id[it]


def _subset(h: Hits, k: np.ndarray) -> Hits:
    return Hits(
        h.pixel[k], h.point[k], h.normal[k], h.view[k], h.depth[k], h.item[k], h.texcoord[k]
    )


# -- energy lines ----------------------------------------------------------------------------


@dataclass
class Wire:
    """One energy line: polyline (N, 3) world mm, radius mm, instance id (1-based)."""

    points: np.ndarray
    radius: float
    instance: int
    object_id: int


def render_wire(frame: Frame, cam: Camera, wire: Wire, shader: Shader) -> None:
    """Composite an energy line with its exact pixel coverage over what lies behind it.

    A pixel is the line's (instance mask, depth, disparity) when the line is
    the nearest surface there and its centre ray passes within
    ``max(radius, half a pixel)`` of the axis: a line thinner than a pixel
    keeps a one-pixel-wide truth. The colour mixes the shaded line with the
    background by the fraction of the pixel footprint the line covers.
    """
    w, h = cam.size
    a, b = wire.points[:-1], wire.points[1:]
    r = np.full(len(a), wire.radius)
    geo = _CapsuleGeometry.of(cam, a, b, r)
    _, zf = cam.pixel_rays()
    p, q, rho, ok = _footprints(cam, a, b, r, 2.0)
    npx = w * h
    cover = np.zeros(npx, np.float32)
    zbest = np.full(npx, np.inf, np.float32)
    records = []
    for item, pix in _stadium_pairs(p, q, rho, ok, cam.size):
        d, t, s, t_close, dist, sk = _intersect(cam, pix, geo, item)
        fp = np.maximum(t_close * zf[pix], NEAR_MM) / cam.focal  # footprint of a pixel, mm
        dp = dist / fp
        rp = wire.radius / fp
        cov = np.clip(np.minimum(dp + 0.5, rp) - np.maximum(dp - 0.5, -rp), 0.0, 1.0)
        keep = np.flatnonzero((cov > 0) & (t_close > 0))
        if not len(keep):
            continue
        hitk = np.isfinite(t[keep])
        z = np.where(hitk, t[keep], t_close[keep]) * zf[pix[keep]]
        core = dp[keep] <= np.maximum(rp[keep], 0.5)
        kp = pix[keep]
        np.maximum.at(cover, kp, cov[keep])
        np.minimum.at(zbest, kp, z)
        records.append(
            (
                kp,
                z,
                core,
                hitk,
                np.where(hitk, t[keep], t_close[keep]),
                s[keep],
                sk[keep],
                item[keep],
                np.stack([d[0][keep], d[1][keep], d[2][keep]], axis=1),
            )
        )
    if not records:
        return
    pix, z, core, hitk, tt, s, sk, item, d = (np.concatenate(v) for v in zip(*records, strict=True))
    win = zbest[pix] == z
    pix, first = np.unique(pix[win], return_index=True)
    z, core, hitk, tt, s, sk, item, d = (v[win][first] for v in (z, core, hitk, tt, s, sk, item, d))
    depth = frame.depth.reshape(-1)
    front = z < depth[pix]
    pix, z, core, hitk, tt, s, sk, item, d = (
        v[front] for v in (pix, z, core, hitk, tt, s, sk, item, d)
    )
    if not len(pix):
        return
    d = d.astype(np.float64)
    ab = b[item] - a[item]
    uu = ab / np.maximum(np.linalg.norm(ab, axis=1), 1e-12)[:, None]
    # on the surface where the centre ray hits; beyond the silhouette the closest approach gives the
    # edge
    point, normal = _hit_frame(
        cam, a[item], uu, np.where(hitk, s, sk).astype(np.float64), tt.astype(np.float64), d
    )
    hits = Hits(
        pixel=pix,
        point=point,
        normal=normal,
        view=-d,
        depth=z,
        item=item,
        texcoord=np.stack([s, np.zeros_like(s)], axis=1),
    )
    shaded = shader(hits, np.zeros((len(pix), 3)), np.full(len(pix), wire.object_id))
    colour = frame.colour.reshape(-1, 3)
    c = cover[pix][:, None]
    colour[pix] = colour[pix] * (1.0 - c) + shaded * c
    cp = pix[core]
    depth[cp] = z[core]
    frame.object_id.reshape(-1)[cp] = wire.object_id
    frame.instance.reshape(-1)[cp] = wire.instance


# -- rectangles ------------------------------------------------------------------------------


@dataclass
class Rect:
    """A rectangle ``origin + u*U + v*V`` with ``0 <= u <= width``, ``0 <= v <= height`` (mm)."""

    origin: np.ndarray
    U: np.ndarray
    V: np.ndarray
    width: float
    height: float
    object_id: int
    shader: Shader
    colour: tuple[float, float, float] = (0.5, 0.5, 0.5)
    mask: Callable[[np.ndarray, np.ndarray], np.ndarray] | None = (
        None  # (u, v) -> bool, False = a hole
    )

    @property
    def normal(self) -> np.ndarray:
        n = np.cross(self.U, self.V)
        return n / np.linalg.norm(n)

    def corners(self) -> np.ndarray:
        o, U, V = (
            np.asarray(self.origin, float),
            np.asarray(self.U, float),
            np.asarray(self.V, float),
        )
        return np.array(
            [o, o + self.width * U, o + self.width * U + self.height * V, o + self.height * V]
        )


def render_rect(frame: Frame, cam: Camera, rect: Rect) -> None:
    w, h = cam.size
    # clip the rectangle to the near plane, then bound its image
    poly = cam.to_camera(rect.corners())
    clipped = []
    for i in range(4):
        p, q = poly[i], poly[(i + 1) % 4]
        if p[2] > NEAR_MM:
            clipped.append(p)
        if (p[2] > NEAR_MM) != (q[2] > NEAR_MM):
            clipped.append(p + (NEAR_MM - p[2]) / (q[2] - p[2]) * (q - p))
    if len(clipped) < 3:
        return
    near = np.array(clipped)
    uv = near[:, :2] / near[:, 2:3] * np.diag(cam.K)[:2] + cam.K[:2, 2]
    lo = np.floor(uv.min(axis=0)) - 1
    hi = np.ceil(uv.max(axis=0)) + 2
    x0, y0 = int(np.clip(lo[0], 0, w)), int(np.clip(lo[1], 0, h))
    x1, y1 = int(np.clip(hi[0], 0, w)), int(np.clip(hi[1], 0, h))
    if x1 <= x0 or y1 <= y0:
        return
    dirs, zf = cam.pixel_rays()
    box = (slice(y0, y1), slice(x0, x1))
    dx, dy, dz = (c.reshape(h, w)[box] for c in dirs)
    n = rect.normal
    U, V = np.asarray(rect.U, float), np.asarray(rect.V, float)
    rel0 = cam.C - np.asarray(
        rect.origin, np.float64
    )  # camera centre relative to the rectangle's origin
    U32, V32 = U.astype(np.float32), V.astype(np.float32)
    dn = dx * np.float32(n[0]) + dy * np.float32(n[1]) + dz * np.float32(n[2])
    with np.errstate(divide="ignore", invalid="ignore"):
        t = np.float32(-(rel0 @ n)) / dn
        # in front, and nearer than what is drawn already (most pixels of a panel behind others go
        # at once)
        front = (t > 0) & (t * zf.reshape(h, w)[box] < frame.depth[box])
    rows, cols = np.nonzero(front)
    if not len(rows):
        return
    pix = (rows + y0) * w + (cols + x0)
    dx, dy, dz, dn, t = (
        dx[rows, cols],
        dy[rows, cols],
        dz[rows, cols],
        dn[rows, cols],
        t[rows, cols],
    )
    depth = frame.depth.reshape(-1)
    u = np.float32(rel0 @ U) + t * (dx * U32[0] + dy * U32[1] + dz * U32[2])
    v = np.float32(rel0 @ V) + t * (dx * V32[0] + dy * V32[1] + dz * V32[2])
    ok = (u >= 0) & (u <= rect.width) & (v >= 0) & (v <= rect.height)
    if rect.mask is not None:
        cand = np.flatnonzero(ok)
        ok[cand] = rect.mask(u[cand].astype(np.float64), v[cand].astype(np.float64))
    zc = t * zf[pix]
    if not ok.any():
        return
    sel = np.flatnonzero(ok)
    d = np.stack([dx[sel], dy[sel], dz[sel]], axis=1).astype(np.float64)
    point = cam.C + t[sel, None].astype(np.float64) * d
    normal = np.where((dn[sel] > 0)[:, None], -n, n)
    hits = Hits(
        pixel=pix[sel],
        point=point,
        normal=normal,
        view=-d,
        depth=zc[sel],
        item=np.zeros(len(sel), np.int32),
        texcoord=np.stack([u[sel], v[sel]], axis=1).astype(np.float64),
    )
    out = rect.shader(
        hits,
        np.broadcast_to(np.asarray(rect.colour, float), (len(sel), 3)),
        np.full(len(sel), rect.object_id),
    )
    depth[hits.pixel] = hits.depth
    frame.colour.reshape(-1, 3)[hits.pixel] = out
    frame.object_id.reshape(-1)[hits.pixel] = rect.object_id
