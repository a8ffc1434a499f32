"""From scene radiance to an 8-bit photograph: exposure, white balance, blur, noise, JPEG.

Each camera of the rig has its own exposure and white balance (the two
views of a real rig never match exactly), optics that blur slightly, a
sensor with shot and read noise, an sRGB tone curve and JPEG compression.
"""

from __future__ import annotations

import functools
from collections.abc import Iterable
from dataclasses import dataclass

import cv2
import numpy as np


def rgb(values: Iterable[float]) -> tuple[float, float, float]:
    """Three per-channel values (white balance gains) as a tuple of floats."""
    r, g, b = (float(v) for v in values)
    return r, g, b


@dataclass(frozen=True)
class CameraResponse:
    """One camera's photometric behaviour (gains multiply linear radiance)."""

    exposure: float = 1.0
    white_balance: tuple[float, float, float] = (1.0, 1.0, 1.0)
    vignetting: float = 0.25  # relative fall-off at the image corners
    blur_sigma: float = 0.6
    noise_sigma: float = 2.0  # grey levels at mid-grey
    jpeg_quality: int = 92

    def to_dict(self) -> dict:
        return {
            "exposure": self.exposure,
            "white_balance": list(self.white_balance),
            "vignetting": self.vignetting,
            "blur_sigma": self.blur_sigma,
            "noise_sigma": self.noise_sigma,
            "jpeg_quality": self.jpeg_quality,
        }


@functools.lru_cache(maxsize=8)
def _vignette(size: tuple[int, int], strength: float) -> np.ndarray:
    w, h = size
    y = (np.arange(h, dtype=np.float32) - (h - 1) / 2) / (0.5 * np.hypot(w, h))
    x = (np.arange(w, dtype=np.float32) - (w - 1) / 2) / (0.5 * np.hypot(w, h))
    r2 = y[:, None] ** 2 + x[None, :] ** 2
    return (1.0 - strength * r2).astype(np.float32)


def tone_curve(linear: np.ndarray) -> np.ndarray:
    """Soft highlight roll-off then the sRGB transfer curve; 0..1 in, 0..1 out."""
    x = np.maximum(linear, 0.0)
    x = np.where(x < 0.8, x, 0.8 + 0.2 * np.tanh((x - 0.8) / 0.2))
    return np.where(x <= 0.0031308, 12.92 * x, 1.055 * np.power(x, 1 / 2.4) - 0.055)


_LUT_SIZE = 16384
_LUT_TOP = 2.0
_TONE_LUT = (tone_curve(np.linspace(0.0, _LUT_TOP, _LUT_SIZE)) * 255.0).astype(np.float32)
# shot noise grows with the signal, read noise does not: relative sigma per output level
_NOISE_LUT = np.sqrt(0.35 + 0.65 * _TONE_LUT / 128.0).astype(np.float32)


def photograph(
    radiance: np.ndarray, response: CameraResponse, rng: np.random.Generator
) -> np.ndarray:
    """Expose, blur, add noise, tone-map, quantise and compress one view (RGB uint8)."""
    h, w = radiance.shape[:2]
    gains = np.asarray(response.white_balance, np.float32) * np.float32(response.exposure)
    img = radiance * gains[None, None, :]
    if response.vignetting:
        img *= _vignette((w, h), float(response.vignetting))[:, :, None]
    if response.blur_sigma > 0:
        img = cv2.GaussianBlur(img, (0, 0), response.blur_sigma)
    idx = np.clip(img * np.float32((_LUT_SIZE - 1) / _LUT_TOP), 0, _LUT_SIZE - 1).astype(np.uint16)
    out = _TONE_LUT[idx]
    if response.noise_sigma > 0:
        noise = rng.standard_normal(out.shape, dtype=np.float32)
        noise *= _NOISE_LUT[idx]
        out += np.float32(response.noise_sigma) * noise
    out = np.clip(np.rint(out), 0, 255).astype(np.uint8)
    if response.jpeg_quality:
        ok, buf = cv2.imencode(
            ".jpg",
            cv2.cvtColor(out, cv2.COLOR_RGB2BGR),
            [cv2.IMWRITE_JPEG_QUALITY, int(response.jpeg_quality)],
        )
        decoded = cv2.imdecode(buf, cv2.IMREAD_COLOR)
        assert decoded is not None  # the JPEG just encoded
        out = cv2.cvtColor(decoded, cv2.COLOR_BGR2RGB)
    return out
