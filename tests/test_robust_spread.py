"""The robust spread of disparities about a fit (pipeline.line_disparity.robust_spread)."""

from __future__ import annotations

import numpy as np

from pipeline.line_disparity import robust_polyfit, robust_spread


def test_spread_of_normal_residuals_is_their_standard_deviation():
    rng = np.random.default_rng(7)
    residual = rng.normal(0.0, 2.0, 200_000)
    assert abs(robust_spread(residual) - 2.0) < 0.02


def test_spread_is_about_the_fit_not_about_the_residuals_median():
    """Residuals all 3 px off the fit spread 3 / Phi^-1(3/4) about it, not 0 about themselves."""
    residual = np.full(101, 3.0)
    assert np.isclose(robust_spread(residual), 3.0 / 0.6744897501960817)
    assert np.isclose(robust_spread(-residual), 3.0 / 0.6744897501960817)


def test_a_fit_ignores_wrong_matches_and_reports_the_noise_of_the_rest():
    rng = np.random.default_rng(3)
    u = np.linspace(-200.0, 200.0, 400)
    d = 5.0 + 0.01 * u + rng.normal(0.0, 0.2, u.size)
    d[::10] += 8.0  # an occluder's disparity on a tenth of the points
    fit = robust_polyfit(u, d, 1, 0.1)
    assert fit is not None
    assert np.allclose(fit.coef, [0.01, 5.0], atol=[1e-3, 0.05])
    # the spread over every point: the tenth off the line widens it only a little
    assert 0.2 < fit.sigma < 0.3
