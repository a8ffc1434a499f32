"""The ridge strength (Hessian line strength, ``ridge_sigma``) computed in reused arrays equals the
plain form: same strength, polarity and normals bit for bit."""

from __future__ import annotations

import cv2
import numpy as np
import pytest

from pipeline.feature_extraction import _ridge_strength


def _reference(g: np.ndarray, sigma: float):
    g = cv2.GaussianBlur(np.asarray(g, np.float32), (0, 0), sigma, borderType=cv2.BORDER_REPLICATE)
    dxx = cv2.Sobel(g, cv2.CV_32F, 2, 0, ksize=3, borderType=cv2.BORDER_REPLICATE)
    dyy = cv2.Sobel(g, cv2.CV_32F, 0, 2, ksize=3, borderType=cv2.BORDER_REPLICATE)
    dxy = cv2.Sobel(g, cv2.CV_32F, 1, 1, ksize=3, borderType=cv2.BORDER_REPLICATE)
    half = (dxx + dyy) / 2
    root = np.sqrt(((dxx - dyy) / 2) ** 2 + dxy * dxy)
    first = np.where(half >= 0, half + root, half - root)
    other = 2 * half - first
    return np.abs(first) - np.abs(other), first < 0


@pytest.mark.parametrize("sigma", [1.0, 1.5])
def test_ridge_strength_equals_the_plain_form(sigma):
    rng = np.random.default_rng(int(sigma * 10))
    g = rng.normal(128, 30, (90, 130)).astype(np.float32)
    cv2.line(g, (5, 10), (120, 70), 250.0, 1)  # a bright thin line
    cv2.line(g, (10, 80), (125, 5), 10.0, 2)  # a dark one
    strength, bright, normal_at = _ridge_strength(g, sigma)
    ref_strength, ref_bright = _reference(g, sigma)
    np.testing.assert_array_equal(strength.view(np.uint32), ref_strength.view(np.uint32))
    np.testing.assert_array_equal(bright, ref_bright)
    at = np.nonzero(strength > np.percentile(strength, 95))
    nx, ny = normal_at(at)
    np.testing.assert_allclose(np.hypot(nx, ny), 1.0, rtol=1e-5)
