"""Pre-processing with reused buffers (3.2.1.5 lightness, 3.2.1.6 eq. 28-30) equals the plain form.

:func:`pipeline.preprocessing.enhance` computes each strip's neighbour terms into buffers it reuses
and copies the sign instead of multiplying by it; the reference is the plain vectorised form (one
temporary per operation, the same float32 operations in the same order). They must agree bit for
bit, over several strips, odd sizes and images thinner than a strip. :func:`lab_lightness` converts
each strip into reused buffers too, and must equal converting fresh copies.
"""

from __future__ import annotations

import cv2
import numpy as np
import pytest

from pipeline import preprocessing
from pipeline.preprocessing import _NEIGHBOUR_HALF, _strips, enhance, lab_lightness


def _reference_enhance(L: np.ndarray, gain_a: float, gain_b: float) -> np.ndarray:
    h, w = L.shape
    padded = np.pad(L, 2, mode="edge")
    out = np.empty((h, w), np.float32)
    for rows in _strips(h):
        a, b = rows.start, rows.stop
        inner = padded[1 + a : b + 2, 1 : w + 3]
        sharp = np.zeros((b - a, w), np.float32)
        bright = np.zeros((b - a, w), np.float32)
        for di, dj in _NEIGHBOUR_HALF:
            neighbour = padded[1 + a + di : b + 2 + di, 1 + dj : w + 3 + dj]
            x = (inner - neighbour) / np.float32(255.0)
            sharp_term = np.sign(x) * np.power(np.abs(x), np.float32(0.6), dtype=np.float32)
            bright_term = np.power(
                (inner + neighbour) / np.float32(510.0), np.float32(1.5), dtype=np.float32
            )
            here = (slice(1, b - a + 1), slice(1, w + 1))
            back = (slice(1 - di, b - a + 1 - di), slice(1 - dj, w + 1 - dj))
            sharp += sharp_term[here] - sharp_term[back]
            bright += bright_term[here] + bright_term[back]
        out[rows] = 2.0 * L[rows] - np.float32(gain_a) * bright + np.float32(gain_b) * sharp
    return out


@pytest.mark.parametrize("shape", [(1, 1), (2, 9), (63, 40), (64, 17), (65, 33), (200, 301)])
@pytest.mark.parametrize("gains", [(35.0, 12.0), (10.0, 3.0), (0.0, 0.0)])
def test_enhance_equals_the_plain_form_bit_for_bit(shape, gains):
    rng = np.random.default_rng(shape[0] * 1000 + shape[1])
    L = rng.uniform(0, 255, shape).astype(np.float32)
    L[rng.random(shape) < 0.3] = 100.0  # flat patches: zero differences (sign 0)
    G = enhance(L, *gains)
    ref = _reference_enhance(L, *gains)
    assert G.dtype == np.float32
    np.testing.assert_array_equal(G.view(np.uint32), ref.view(np.uint32))


def test_enhance_buffers_span_strips(monkeypatch):
    """A strip height that does not divide the image: the last, shorter strip uses the buffers'
    first rows."""
    monkeypatch.setattr(preprocessing, "STRIP_ROWS", 7)
    L = np.random.default_rng(3).uniform(0, 255, (30, 23)).astype(np.float32)
    np.testing.assert_array_equal(
        enhance(L).view(np.uint32), _reference_enhance(L, 35.0, 12.0).view(np.uint32)
    )


def _reference_lightness(image: np.ndarray) -> np.ndarray:
    if image.ndim == 2:
        image = np.repeat(image[:, :, None], 3, axis=2)
    out = np.empty(image.shape[:2], np.float32)
    for rows in _strips(image.shape[0]):
        part = image[rows]
        if part.dtype == np.uint8:
            part = part.astype(np.float32) / np.float32(255.0)
        else:
            part = np.clip(part, 0.0, 1.0).astype(np.float32)
        out[rows] = cv2.cvtColor(part, cv2.COLOR_RGB2Lab)[:, :, 0] * np.float32(255.0 / 100.0)
    return out


@pytest.mark.parametrize(
    "image",
    [
        np.random.default_rng(1).integers(0, 256, (70, 33, 3)).astype(np.uint8),
        np.random.default_rng(2).integers(0, 256, (130, 9)).astype(np.uint8),  # grey
        np.random.default_rng(3).uniform(-0.2, 1.2, (129, 17, 3)),  # float64, clipped
        np.random.default_rng(4).uniform(0, 1, (5, 4, 3)).astype(np.float32),
    ],
    ids=["uint8", "grey", "float64", "float32"],
)
def test_lab_lightness_with_buffers_equals_the_plain_form(image):
    L = lab_lightness(image)
    np.testing.assert_array_equal(L.view(np.uint32), _reference_lightness(image).view(np.uint32))
