"""Procedural textures and lighting for synthetic scenes (all functions of surface coordinates).

Every texture is a function of a surface point (or of a direction for the
sky), never of the pixel, so the two views of a pair see the same surface.
Colours are linear RGB reflectances; :func:`shade` lights them by a sun with
shadows, the sky and light bounced from the ground.
"""

from __future__ import annotations

from dataclasses import dataclass

import cv2
import numpy as np

from .render import Hits


def fractal_noise(rng: np.random.Generator, size: int = 256, beta: float = 2.0) -> np.ndarray:
    """Tileable 1/f^beta noise (float32, mean 0, standard deviation 1) made in the Fourier
    domain."""
    fy = np.fft.fftfreq(size)[:, None]
    fx = np.fft.fftfreq(size)[None, :]
    f = np.sqrt(fx * fx + fy * fy)
    f[0, 0] = 1.0
    spectrum = (rng.standard_normal((size, size)) + 1j * rng.standard_normal((size, size))) / f ** (
        beta / 2
    )
    spectrum[0, 0] = 0
    out = np.real(np.fft.ifft2(spectrum))
    out = (out - out.mean()) / max(out.std(), 1e-12)
    return out.astype(np.float32)


def sample(texture: np.ndarray, x: np.ndarray, y: np.ndarray) -> np.ndarray:
    """Bilinear lookup of a tileable texture at texel coordinates ``(x, y)`` (wrapping)."""
    n = len(x)
    if n == 0:
        return np.zeros((0,) + texture.shape[2:], np.float32)
    width = 4096
    rows = -(-n // width)
    pad = rows * width - n
    mx = np.concatenate(
        [np.asarray(x, np.float32) % texture.shape[1], np.zeros(pad, np.float32)]
    ).reshape(rows, width)
    my = np.concatenate(
        [np.asarray(y, np.float32) % texture.shape[0], np.zeros(pad, np.float32)]
    ).reshape(rows, width)
    out = cv2.remap(texture, mx, my, cv2.INTER_LINEAR, borderMode=cv2.BORDER_WRAP)
    return out.reshape((rows * width,) + texture.shape[2:])[:n]


def hash_unit(*ints: np.ndarray | int, seed: int = 0) -> np.ndarray:
    """Deterministic pseudo-random value in [0, 1) per integer tuple (for bricks, planks, tiles)."""
    h = np.full(np.shape(ints[0]), (seed * 0x9E3779B1 + 0x85EBCA6B) & 0xFFFFFFFF, np.uint64)
    for v in ints:
        h = (
            h ^ (np.asarray(v).astype(np.int64).astype(np.uint64) & np.uint64(0xFFFFFFFF))
        ) * np.uint64(0x27D4EB2F)
        h = (h ^ (h >> np.uint64(15))) & np.uint64(0xFFFFFFFF)
    return (h % np.uint64(1 << 24)).astype(np.float64) / float(1 << 24)


@dataclass
class Light:
    """Sun and sky in world coordinates; ``up`` opposes gravity."""

    sun: np.ndarray  # unit, towards the sun
    up: np.ndarray  # unit
    sun_rgb: np.ndarray
    sky_rgb: np.ndarray
    ground_rgb: np.ndarray


def shade(
    hits: Hits,
    albedo: np.ndarray,
    light: Light,
    shadow: np.ndarray | None = None,
    specular: float = 0.0,
    shininess: float = 20.0,
    occlusion: np.ndarray | None = None,
) -> np.ndarray:
    """Lambert + Blinn-Phong under the sun (``shadow`` 1 = lit), sky and ground light; linear
    RGB."""
    n = hits.normal
    ndl = np.clip(n @ light.sun, 0.0, None)
    lit = ndl if shadow is None else ndl * shadow
    up = n @ light.up
    ambient = (0.5 + 0.5 * up)[:, None] * light.sky_rgb + (0.5 - 0.5 * up)[
        :, None
    ] * light.ground_rgb
    if occlusion is not None:
        ambient = ambient * occlusion[:, None]
    out = albedo * (lit[:, None] * light.sun_rgb + ambient)
    if specular > 0:
        half = hits.view + light.sun
        half /= np.maximum(np.linalg.norm(half, axis=1), 1e-12)[:, None]
        spec = np.clip(np.einsum("ij,ij->i", n, half), 0.0, 1.0) ** shininess * (ndl > 0)
        if shadow is not None:
            spec = spec * shadow
        out = out + specular * spec[:, None] * light.sun_rgb
    return out.astype(np.float32)


def srgb_to_linear(rgb) -> np.ndarray:
    c = np.asarray(rgb, np.float64) / 255.0
    return np.where(c <= 0.04045, c / 12.92, ((c + 0.055) / 1.055) ** 2.4)


# -- surface patterns (inputs in mm on the surface) -------------------------------------------


def pulse_cover(x: np.ndarray, period: float, width: float, footprint: np.ndarray) -> np.ndarray:
    """Fraction of the interval ``x +- footprint / 2`` covered by pulses ``[k period, k period +
    width)``.

    The box-filtered pattern: joints narrower than a pixel fade to their
    average instead of aliasing into moire.
    """

    def integral(t):
        return np.floor(t / period) * width + np.minimum(np.mod(t, period), width)

    fw = np.maximum(footprint, 1e-3)
    return (integral(x + fw / 2) - integral(x - fw / 2)) / fw


def brick(
    u: np.ndarray,
    v: np.ndarray,
    noise: np.ndarray,
    seed: int,
    footprint: np.ndarray,
    brick_w: float = 215.0,
    brick_h: float = 65.0,
    mortar: float = 10.0,
    base=(150, 70, 50),
    mortar_rgb=(175, 170, 160),
) -> np.ndarray:
    """Running-bond brickwork with mortar joints; every brick its own shade; filtered by the pixel
    ``footprint`` (mm)."""
    pu, pv = brick_w + mortar, brick_h + mortar
    row = np.floor(v / pv)
    shift = (row % 2) * 0.5 * pu
    col = np.floor((u + shift) / pu)
    joint_v = pulse_cover(v, pv, mortar, footprint)
    joint_u = pulse_cover(u + shift, pu, mortar, footprint)
    joint = 1.0 - (1.0 - joint_u) * (1.0 - joint_v)
    fade = np.clip((footprint - 15.0) / 60.0, 0.0, 1.0)
    tone = hash_unit(row, col, seed=seed) * (1 - fade) + 0.5 * fade
    grain = sample(noise, u / 9.0, v / 9.0)
    base = srgb_to_linear(base)
    brick_rgb = base[None, :] * (0.65 + 0.7 * tone)[:, None] * (1.0 + 0.12 * grain)[:, None]
    brick_rgb[:, 0] *= 1.0 + 0.15 * (hash_unit(row, col, seed=seed + 1) - 0.5) * (1 - fade)
    m = srgb_to_linear(mortar_rgb)[None, :] * (1.0 + 0.1 * grain)[:, None]
    return m * joint[:, None] + brick_rgb * (1.0 - joint[:, None])


def plaster(
    u: np.ndarray, v: np.ndarray, noise: np.ndarray, rgb, stains: float = 0.25
) -> np.ndarray:
    """Rendered wall: fine grain, large blotches and vertical streaks of dirt."""
    fine = sample(noise, u / 3.0, v / 3.0)
    blotch = sample(noise, u / 90.0 + 37.0, v / 90.0 + 11.0)
    streak = sample(noise, u / 25.0 + 71.0, v / 400.0)
    f = 1.0 + 0.05 * fine + stains * 0.35 * blotch - stains * 0.25 * np.clip(streak, 0, None)
    return srgb_to_linear(rgb)[None, :] * np.clip(f, 0.3, 1.6)[:, None]


def ground(u: np.ndarray, v: np.ndarray, noise: np.ndarray, kind: str) -> np.ndarray:
    """Grass (mottled greens, dry patches and earth) or asphalt (grey grain, patches, cracks).

    Octaves are sampled along rotated axes at unrelated scales, so the tiling of the noise never
    shows.
    """
    r1 = 0.8 * u + 0.6 * v
    r2 = -0.6 * u + 0.8 * v
    blades = sample(noise, u / 3.1, v / 3.1)
    fine = sample(noise, r1 / 17.0 + 3.0, r2 / 17.0 + 8.0)
    mid = sample(noise, r2 / 130.0 + 51.0, r1 / 130.0 + 23.0)
    coarse = sample(noise, u / 1100.0 + 5.0, v / 1100.0 + 9.0)
    if kind == "grass":
        g = srgb_to_linear((78, 100, 52))[None, :]
        dry = srgb_to_linear((130, 125, 80))[None, :]
        e = srgb_to_linear((105, 90, 70))[None, :]
        wet = np.clip(0.55 + 0.3 * coarse + 0.2 * mid, 0, 1)[:, None]
        bare = np.clip((mid + 0.6 * fine - 1.4) / 0.6, 0, 1)[:, None]
        col = g * wet + dry * (1 - wet)
        col = col * (1 - bare) + e * bare
        return col * np.clip(1.0 + 0.28 * blades + 0.12 * fine, 0.4, 1.7)[:, None]
    a = srgb_to_linear((92, 92, 95))[None, :]
    patch = np.where(mid > 0.9, 0.82, 1.0)
    crack = np.exp(-np.abs(sample(noise, r1 / 400.0 + 7.0, r2 / 400.0) * 40.0))
    f = (1.0 + 0.16 * blades + 0.08 * fine + 0.1 * coarse) * patch * (1.0 - 0.45 * crack)
    return a * np.clip(f, 0.3, 1.6)[:, None]


def sky(directions: np.ndarray, light: Light, clouds: np.ndarray, cover: float, haze) -> np.ndarray:
    """Sky radiance per world direction: zenith-to-horizon gradient, sun glow and clouds.

    Clouds are a noise layer on a plane above the rig, looked up by direction
    only, so the sky has zero disparity like a real one.
    """
    up = directions @ light.up
    elev = np.clip(up, -1.0, 1.0)
    zenith = np.array([0.16, 0.32, 0.72])
    horizon = np.asarray(haze, np.float64)
    t = np.clip(elev, 0.0, 1.0) ** 0.5
    base = horizon[None, :] * (1 - t[:, None]) + zenith[None, :] * t[:, None]
    cos_sun = np.clip(directions @ light.sun, -1.0, 1.0)
    glow = 0.6 * np.exp((cos_sun - 1.0) * 18.0) + 0.15 * np.exp((cos_sun - 1.0) * 3.0)
    base = base + glow[:, None] * light.sun_rgb[None, :] * 0.25
    if cover > 0:
        # project on a cloud plane: horizontal coordinates ~ direction / elevation
        side = np.cross(light.up, np.array([0.3, 0.1, 0.95]))
        side /= np.linalg.norm(side)
        fwd = np.cross(light.up, side)
        e = np.maximum(up, 0.03) + 0.15
        cu = (directions @ side) / e
        cv = (directions @ fwd) / e
        big = sample(clouds, cu * 45.0, cv * 45.0)
        detail = sample(clouds, cu * 160.0 + 91.0, cv * 160.0 + 17.0)
        density = big + 0.3 * detail
        threshold = 1.4 - 2.4 * cover
        c = np.clip((density - threshold) / 0.7, 0.0, 1.0) ** 0.8
        c *= np.clip(up / 0.08, 0.0, 1.0)
        # thick cores are grey underneath, edges and the side facing the sun are bright
        core = np.clip((density - threshold - 0.5) / 1.2, 0.0, 1.0)
        shade_ = 1.0 - (0.18 + 0.25 * cover) * core
        cloud_rgb = (
            np.array([0.95, 0.95, 0.96])[None, :] * shade_[:, None]
            + 0.25 * glow[:, None] * light.sun_rgb[None, :]
        )
        overcast = np.clip((cover - 0.65) / 0.35, 0.0, 1.0)
        c = np.maximum(c, overcast * 0.85)
        base = base * (1 - c[:, None]) + cloud_rgb * c[:, None]
    return base.astype(np.float32)
