"""A line's disparity along it, fitted robustly: merging's expected gap disparity (3.2.6) and
growing's eq. 67 reference (3.2.7.1) come from the same fit."""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from scipy.stats import median_abs_deviation


@dataclass(frozen=True)
class RobustFit:
    """``d(u) = polyval(coef, u)`` and the spread of the line's disparities about it."""

    coef: np.ndarray  # highest power first (np.polyfit)
    sigma: float  # robust spread of the finite disparities about the fit (robust_spread), px

    def __call__(self, u) -> np.ndarray:
        return np.polyval(self.coef, np.asarray(u, dtype=np.float64))


def robust_polyfit(
    u: np.ndarray, d: np.ndarray, degree: int, floor: float, rounds: int = 3
) -> RobustFit | None:
    """Least-squares polynomial ``d(u)`` on the points within ``max(3 sigma, floor)`` of the fit
    before, started from the median (None: fewer than 3 points left).

    A few wrong matches on a line (an occluder's or the background's
    disparity) neither tilt nor bend the fit, and the start from the median
    does not let them choose the first inliers. NaN disparities are skipped.
    """
    u, d = np.asarray(u, dtype=np.float64), np.asarray(d, dtype=np.float64)
    ok = np.isfinite(d)
    if np.count_nonzero(ok) < 3:
        return None
    u, d = u[ok], d[ok]
    coef = np.array([float(np.median(d))])
    for _ in range(rounds):
        residual = np.abs(np.polyval(coef, u) - d)
        spread = max(3.0 * robust_spread(residual), floor)
        keep = residual <= spread
        if np.count_nonzero(keep) < 3:
            return None
        coef = np.polyfit(u[keep], d[keep], degree)
    return RobustFit(coef, robust_spread(np.polyval(coef, u) - d))


def robust_spread(residual: np.ndarray) -> float:
    """The standard deviation a normal distribution of residuals from a fit would have, from their
    median absolute deviation about the fit (zero), not about the residuals' own median."""
    return float(median_abs_deviation(residual, center=_about_fit, scale="normal"))


def _about_fit(residual: np.ndarray, /, *, axis: int | None) -> float:
    """The centre of residuals from a fit: the fit itself."""
    return 0.0


@dataclass(frozen=True)
class LineDisparity:
    """A line's disparity as a function of ``u``, the position along its principal axis."""

    mean: np.ndarray  # (2,) the axis' origin
    axis: np.ndarray  # (2,) unit direction
    fit: RobustFit

    @property
    def sigma(self) -> float:
        return self.fit.sigma

    def at(self, xy: np.ndarray) -> np.ndarray:
        """The disparity the fit predicts at the image points ``(..., 2)``."""
        return self.fit((np.asarray(xy, dtype=np.float64) - self.mean) @ self.axis)


def line_disparity(centres: np.ndarray, disparity: np.ndarray) -> LineDisparity | None:
    """The disparity along a line's centre points, or None (too few disparities): eq. 67's
    reference when growing (3.2.7.1).

    A wire hangs in a vertical plane and ``1/z`` is affine in the image over
    a plane, so its disparity ``f B / z`` is affine along it (exact for a
    catenary). Fitted as ``d = c + g u`` over ``u``, the position along the
    points' principal axis (a plane in ``x, y`` would fit the noise across a
    nearly straight line; a second degree, as merging interpolates a gap
    with, bends away when extrapolated beyond the line), by
    :func:`robust_polyfit` with inliers within ``max(3 sigma, 1 px)``.
    """
    ok = np.isfinite(disparity)
    if np.count_nonzero(ok) < 3:
        return None
    mean = centres[ok].mean(axis=0)
    _, _, vt = np.linalg.svd(centres[ok] - mean, full_matrices=False)
    fit = robust_polyfit((centres - mean) @ vt[0], disparity, 1, 1.0)
    return None if fit is None else LineDisparity(mean, vt[0], fit)
