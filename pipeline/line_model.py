"""A 3D model per energy line, its uncertainty and when its depth cannot be trusted (3.2.4, 3.2.5
additions).

A hanging cable lies in a plane, and the disparity of the points of a plane
is affine in the image, ``d = a + b u + c v`` (eq. 53 solved for ``d`` with
``n . X = rho``). The model therefore has two parts:

1. **the plane**: a robust least-squares fit (scipy ``least_squares``,
   soft-L1 loss at the matcher's noise) of the disparities sampled along the
   centre curve (eq. 58), in the curve's own frame ``(s, n)`` (along and
   across its chord). ``c`` is fitted only when the curve bends at least
   :data:`MIN_BEND_PX` across its chord; otherwise only the disparity along
   the line is determined, and that is all its points need. The fitted
   disparity fills gaps and replaces the noisy per-pixel values;
2. **the curve in its plane**: the centre curve re-projected at the fitted
   disparities (eq. 53), expressed along its 3D chord ``s`` and the
   in-plane direction ``h`` across it, fitted with the parabola
   ``h = h0 + h1 s + h2 s^2`` (a catenary to second order; robust loss at
   1 cm). Its sag is the largest distance of the parabola from its chord.

The nearest distance to the left camera comes from the model, sampled
densely. Its uncertainty combines the fit's parameter covariance (the
residual scale, or the matcher's measured noise :data:`MATCHER_SIGMA_PX`
if larger, inflated by the window's correlation length) with a floor per
line :data:`LINE_SIGMA_PX` (errors the whole line shares: a window that
straddles the background), propagated through ``Z = f B / d``; the 95 %
interval is ``f B / (d +- k sigma)``. ``k`` and the floor were calibrated
on generated scenes (seeds 501-530) and checked on others (see the README).

A line is flagged ill-posed ("depth unreliable") when its image direction
stays within ``Parameters.epipolar_angle_limit`` of the epipolar (image
horizontal) direction over most of its length (a horizontal line matches
equally well at every shift along itself), or when too few of its centre
points have a disparity that passed the left-right check (eq. 52), or when
the plane's disparity changes across the curve's bend by a large share of
the line's disparity (:data:`MAX_ACROSS_SHARE`: points at two distances), or when
the left view matches itself along the rows where the right view matched
the line (:func:`twin_ratio`: a parallel wire that far away, whose right
view the match may have found; a far line under a pixel of disparity was
measured at a tenth of its distance so). A flagged line's distance is a range: its interval widened
to include the range 3D filtering expects from its width in pixels (eq. 54-57).
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np
from scipy.optimize import least_squares
from scipy.stats import median_abs_deviation

from .filtering_3d import reproject
from .lines import frozen_array

MATCHER_SIGMA_PX = {"variable_window_sad": 0.25, "census_sgm": 0.27, "sgbm": 0.3}
"""Robust spread (normal-scaled MAD) of the disparity error at line centre points by matcher, px
(sub-pixel on). census_sgm's is the SAD's times its measured ratio at true centre points that
passed eq. 52 (1.01 on 1080p seeds 501-506, 1.11 on 640x360 seeds 501-515)."""
LINE_SIGMA_PX = 0.12
"""Disparity error a whole line shares (px), calibrated so that the 95 % interval covers 95 % of
lines."""
INTERVAL_K = 1.96
"""Standard deviations of the 95 % interval (normal)."""
CORRELATION_PX = 9.0
"""Centre points share their disparity errors over about this many points (calibrated with
LINE_SIGMA_PX): the fit counts one independent error per this many, and a shorter line has one error
in all."""
MAX_RESIDUAL_PX = 0.75
"""A robust disparity residual above this (3 matcher sigmas) flags the line: its points do not
agree."""
MIN_BEND_PX = 4.0
"""A curve must bend this far (px) across its chord before the plane's tilt across it is fitted."""
MIN_POINTS = 8
"""Fewer centre points with a disparity than this: no model."""
SAMPLES = 400
"""Points along the model used for the nearest distance and for drawing."""
TWIN_HALF_PX = 6
"""Half-length (px) of the row profile across the line compared by :func:`twin_ratio`."""
TWIN_RATIO = 1.5
"""A line whose left view matches itself at its disparity with less than this times the cost of the
right view (:func:`twin_ratio`) is flagged: the match may have jumped to a parallel wire."""
TWIN_MARGIN_PX = 2.0
"""The twin test applies to shifts that exceed the line's width by this much (else the shifted
profile overlaps the line itself)."""
MAX_ACROSS_SHARE = 0.75
"""A plane whose disparity changes across the curve's bend by more than this share of the line's
disparity flags the line: a cable's plane is near vertical, so its disparity hardly changes across
its sag (correct lines of 640x360 seeds 601-640 reached 0.46); more means points at two distances
(a spur or another line joined to it)."""
TWIN_MIN_CONTRAST = 5.0
"""Least contrast (lightness levels, 0-255) across the line's profiles for :func:`twin_ratio` to
judge."""
TWIN_SEARCH_PX = 3.0
"""The twin's own disparity (px) searched by :func:`twin_ratio`: a look-alike this close to the
match."""

EPIPOLAR = "within {angle:g} deg of the epipolar direction over {share:.0%} of its length"
WEAK = "only {share:.0%} of its points have a disparity that passed the left-right check"
NO_MODEL = "no 3D model: {count} points with a disparity"
SCATTERED = (
    "its disparities scatter by {residual:.2f} px "
    "around the model (a wrong match, or not one cable)"
)
UNBOUNDED = "its disparity interval reaches zero (no upper distance)"
TILTED = (
    "its disparity changes by {tilt:.1f} px across its {bend:.0f} px bend ({share:.0%} of its "
    "disparity): points at two distances (another line or a spur joined to it?), the line as far "
    "as {far}"
)
TWIN = (
    "its left view matches itself {shift:.1f} px along the rows almost as well as the right view "
    "(ratio {ratio:.2f}): the match may be a parallel wire's, and the line as far as {far}"
)


@dataclass(frozen=True)
class LineModel:
    """The 3D model of one line (all lengths in m, disparities in px).

    ``plane`` are ``(a, b, c)`` of ``d = a + b s + c n`` in the image frame
    ``frame`` = ``(u0, v0, cos, sin)``: ``s``/``n`` along and across the
    centre curve's chord from ``(u0, v0)``. ``origin_m``, ``axis_m`` and
    ``across_m`` span the plane of the curve; ``curve`` are ``(h0, h1, h2)``
    of ``h(s)`` over ``s_range_m``. ``disparity_residual_px`` and
    ``curve_residual_m`` are the robust RMS residuals of the two fits;
    ``point_sigma_m`` the depth sigma of each centre point;
    ``nearest_m`` / ``nearest_interval_m`` the nearest distance and its 95 %
    interval; ``flags`` the reasons its depth is unreliable (empty: trusted).
    """

    plane: tuple[float, float, float]
    frame: tuple[float, float, float, float]
    origin_m: np.ndarray
    axis_m: np.ndarray
    across_m: np.ndarray
    curve: tuple[float, float, float]
    s_range_m: tuple[float, float]
    disparity_residual_px: float
    curve_residual_m: float
    support: float
    sag_m: float
    fitted_disparity: np.ndarray
    point_sigma_m: np.ndarray
    nearest_m: float
    nearest_interval_m: tuple[float, float]
    nearest_sigma_px: float
    flags: tuple[str, ...] = ()

    def __post_init__(self) -> None:
        for name in ("origin_m", "axis_m", "across_m"):
            object.__setattr__(self, name, frozen_array(getattr(self, name), np.float64).reshape(3))
        for name in ("fitted_disparity", "point_sigma_m"):
            object.__setattr__(
                self, name, frozen_array(getattr(self, name), np.float64).reshape(-1)
            )

    @property
    def ill_posed(self) -> bool:
        return bool(self.flags)

    def points(self, count: int = SAMPLES) -> np.ndarray:
        """The fitted curve, ``count`` points in left-camera coordinates (m)."""
        s = np.linspace(*self.s_range_m, count)
        h0, h1, h2 = self.curve
        return (
            self.origin_m
            + s[:, None] * self.axis_m
            + (h0 + h1 * s + h2 * s * s)[:, None] * self.across_m
        )

    def label(self) -> str:
        """``"2.31 m +- 0.08"`` for a trusted line, ``"1.9-3.4 m ?"`` (its range) for a flagged
        one."""
        lo, hi = self.nearest_interval_m
        if self.flags:
            return f"{lo:.2g}-{hi:.2g} m ?" if math.isfinite(hi) else f">= {lo:.2g} m ?"
        return f"{self.nearest_m:.2f} m +- {max(hi - self.nearest_m, self.nearest_m - lo):.2f}"


def epipolar_share(centre: np.ndarray, limit_rad: float) -> float:
    """Fraction of the centre curve's length whose direction is within ``limit_rad`` of image
    horizontal."""
    centre = np.asarray(centre, np.float64).reshape(-1, 2)
    if len(centre) < 2:
        return 0.0
    step = np.diff(centre, axis=0)
    length = np.hypot(step[:, 0], step[:, 1])
    if length.sum() <= 0:
        return 0.0
    angle = np.arctan2(np.abs(step[:, 1]), np.abs(step[:, 0]))  # 0 = horizontal, pi/2 = vertical
    return float(length[angle <= limit_rad].sum() / length.sum())


def twin_ratio(
    left: np.ndarray, right: np.ndarray, centre, disparity, width_px: float
) -> tuple[float, float]:
    """``(ratio, remaining px)``: whether the left view matches itself where the right view matched
    the line.

    A parallel wire ``s`` px along the rows (the epipolar lines, eq. 52) in
    the left view can be what the right view's match found: the line's
    disparity ``d`` is then ``s`` plus the twin's own disparity, and the
    line may lie at the distance of ``d - s`` instead. For shifts
    ``s = d - r`` with ``r`` in ``0..`` :data:`TWIN_SEARCH_PX` a profile of
    ``2 TWIN_HALF_PX + 1`` px across each centre point is compared (mean
    absolute difference) with the left view shifted by ``s``; ``ratio`` is
    the best such self-match cost over the right view's cost at ``d``
    (medians over the points), ``remaining`` its ``r``. Near 1 the two
    explanations are alike. ``(NaN, NaN)`` when the shift would overlap the
    line itself (within :data:`TWIN_MARGIN_PX` of ``width_px``), the profiles
    show no line (:data:`TWIN_MIN_CONTRAST`) or too few points lie inside both views.
    """
    from scipy.ndimage import map_coordinates

    centre = np.asarray(centre, np.float64).reshape(-1, 2)
    d = np.asarray(disparity, np.float64).reshape(-1)
    ok = np.isfinite(d) & (d > 0)
    if np.count_nonzero(ok) < MIN_POINTS or not np.median(d[ok]) > width_px + TWIN_MARGIN_PX:
        return math.nan, math.nan
    u, v, d = centre[ok, 0], centre[ok, 1], d[ok]
    h, w = left.shape[:2]
    offsets = np.arange(-TWIN_HALF_PX, TWIN_HALF_PX + 1, dtype=np.float64)
    cols = u[:, None] + offsets[None, :]
    inside = (cols.min(axis=1) - d >= 0) & (cols.max(axis=1) <= w - 1) & (v >= 0) & (v <= h - 1)
    if np.count_nonzero(inside) < MIN_POINTS:
        return math.nan, math.nan
    cols, d = cols[inside], d[inside, None]
    rows = np.broadcast_to(v[inside, None], cols.shape)

    def sample(image, x):
        # float64 arithmetic on the image as given (a float32 view is not doubled in memory)
        return map_coordinates(
            np.asarray(image), [rows.ravel(), x.ravel()], order=1, output=np.float64
        ).reshape(x.shape)

    profile = sample(left, cols)
    if float(np.median(np.ptp(profile, axis=1))) < TWIN_MIN_CONTRAST:
        return math.nan, math.nan  # no line to see across the profile: no evidence either way
    to_right = max(float(np.median(np.abs(profile - sample(right, cols - d)).mean(axis=1))), 1e-6)
    remaining = np.arange(0.0, TWIN_SEARCH_PX + 1e-9, 0.25)
    costs = [
        float(np.median(np.abs(profile - sample(left, cols - (d - r))).mean(axis=1)))
        if float(np.median(d)) - r > width_px + TWIN_MARGIN_PX
        else math.inf
        for r in remaining
    ]
    best = int(np.argmin(costs))
    return costs[best] / to_right, float(remaining[best])


def fit_line_model(
    centre,
    disparity,
    trusted,
    Q,
    unit_to_m: float,
    params,
    matcher: str = "variable_window_sad",
    expected_range_m: tuple[float, float] | None = None,
    twin: tuple[float, float] = (math.nan, math.nan),
) -> LineModel | None:
    """Fit the model of one line from its centre points ``(N, 2)`` and their disparities (px).

    ``trusted`` marks the disparities that passed eq. 52; only they are
    fitted (untrusted ones count against the support). ``Q`` is the
    rectified rig's reprojection matrix in a length unit worth
    ``unit_to_m`` metres. ``expected_range_m`` (eq. 54-57's depth range from
    the width in pixels) is the range shown for a flagged line whose interval
    is unbounded. ``twin`` is :func:`twin_ratio` of the line (NaN: not
    measured); a flagged twin widens the interval to the distance of the
    twin's remaining disparity. None when fewer than :data:`MIN_POINTS` points have a
    disparity.
    """
    centre = np.asarray(centre, np.float64).reshape(-1, 2)
    d = np.asarray(disparity, np.float64).reshape(-1)
    ok = np.asarray(trusted, bool).reshape(-1) & np.isfinite(d) & (d > 0)
    if np.count_nonzero(ok) < MIN_POINTS:
        return None
    Q = np.asarray(Q, np.float64)
    sigma_px = MATCHER_SIGMA_PX.get(matcher, max(MATCHER_SIGMA_PX.values()))

    # 1. the plane: d affine in the chord frame of the image curve
    frame = _chord_frame(centre)
    s, n = _to_frame(centre, frame)
    bend = float(np.ptp(n[ok])) if ok.any() else 0.0
    columns = [np.ones_like(s), s, n] if bend >= MIN_BEND_PX else [np.ones_like(s), s]
    A = np.column_stack(columns)
    coeffs, residual_px, cov = _robust_linear(A[ok], d[ok], sigma_px)
    padded = [float(v) for v in coeffs] + [0.0] * (3 - len(coeffs))
    plane = (padded[0], padded[1], padded[2])
    fitted = A @ coeffs
    if not np.all(
        fitted > 0
    ):  # the plane passes behind the rig somewhere: keep the sampled values there
        fitted = np.where(fitted > 0, fitted, np.where(np.isfinite(d) & (d > 0), d, np.nan))

    # 2. the curve in its plane
    xyz = reproject(Q, centre, fitted) * unit_to_m
    good = np.isfinite(xyz).all(axis=1)
    if np.count_nonzero(good) < MIN_POINTS:
        return None
    origin, axis, across, curve, s_range, curve_residual = _plane_curve(xyz[good])
    h0, h1, h2 = curve
    span = s_range[1] - s_range[0]
    sag = abs(h2) * span * span / 4.0  # the parabola's largest distance from its chord

    # 3. the nearest point and the uncertainty (Z = f B / d: Z and the distance scale as 1/d)
    samples = np.linspace(s_range[0], s_range[1], SAMPLES)
    heights = h0 + h1 * samples + h2 * samples**2
    model_points = origin + samples[:, None] * axis + heights[:, None] * across
    distances = np.linalg.norm(model_points, axis=1)
    nearest = float(distances.min())
    # the disparity of the model's nearest point, from the centre point nearest to it
    nearest_index = int(
        np.nanargmin(np.linalg.norm(xyz - model_points[int(distances.argmin())], axis=1))
    )
    g = A[nearest_index]
    scale = max(residual_px, sigma_px)
    correlated = min(CORRELATION_PX, float(np.count_nonzero(ok)))  # points that share one error
    variance = scale * scale * correlated * float(g @ cov @ g)
    line_sigma = math.sqrt(variance + LINE_SIGMA_PX**2)
    d_near = float(fitted[nearest_index])
    lo = nearest * d_near / (d_near + INTERVAL_K * line_sigma)
    gap = d_near - INTERVAL_K * line_sigma
    hi = nearest * d_near / gap if gap > 0 else math.inf
    point_var = scale * scale * correlated * np.einsum("ij,jk,ik->i", A, cov, A) + LINE_SIGMA_PX**2
    with np.errstate(divide="ignore", invalid="ignore"):
        point_sigma = xyz[:, 2] / fitted * np.sqrt(point_var)

    # 4. flags
    flags = []
    share = epipolar_share(centre, params.epipolar_angle_limit)
    if share > 0.5:
        flags.append(
            EPIPOLAR.format(angle=round(math.degrees(params.epipolar_angle_limit), 1), share=share)
        )
    support = float(np.count_nonzero(ok) / len(d))
    if support < params.min_disparity_support:
        flags.append(WEAK.format(share=support))
    if residual_px > MAX_RESIDUAL_PX:
        flags.append(SCATTERED.format(residual=residual_px))
    typical = float(np.nanmedian(fitted[ok]))
    tilt = abs(plane[2]) * bend
    if tilt > MAX_ACROSS_SHARE * typical > 0:
        gap_typical = typical - INTERVAL_K * line_sigma
        far = nearest * d_near / gap_typical if gap_typical > 0 else math.inf
        hi = max(hi, far)
        flags.append(
            TILTED.format(
                tilt=tilt,
                bend=bend,
                share=tilt / typical,
                far=f"{far:.1f} m" if math.isfinite(far) else "any distance",
            )
        )
    if not math.isfinite(hi):
        flags.append(UNBOUNDED)
    ratio, remaining = twin
    if ratio < TWIN_RATIO:
        far = nearest * d_near / remaining if remaining > 0 else math.inf
        hi = max(hi, far)
        flags.append(
            TWIN.format(
                shift=d_near - remaining,
                ratio=ratio,
                far=f"{far:.1f} m" if math.isfinite(far) else "any distance",
            )
        )
    interval = (float(lo), float(hi))
    if flags and expected_range_m is not None:  # never narrower than what the width alone allows
        ray = nearest / float(
            model_points[int(distances.argmin()), 2]
        )  # depth to distance at that point
        interval = (
            float(min(lo, expected_range_m[0] * ray)),
            float(max(hi, expected_range_m[1] * ray)),
        )
    return LineModel(
        plane=plane,
        frame=frame,
        origin_m=origin,
        axis_m=axis,
        across_m=across,
        curve=(float(h0), float(h1), float(h2)),
        s_range_m=s_range,
        disparity_residual_px=float(residual_px),
        curve_residual_m=float(curve_residual),
        support=support,
        sag_m=float(sag),
        fitted_disparity=fitted,
        point_sigma_m=point_sigma,
        nearest_m=nearest,
        nearest_interval_m=interval,
        nearest_sigma_px=line_sigma,
        flags=tuple(flags),
    )


def _chord_frame(centre: np.ndarray) -> tuple[float, float, float, float]:
    """``(u0, v0, cos, sin)``: the first centre point and the direction of the chord to the last."""
    u0, v0 = centre[0]
    du, dv = centre[-1] - centre[0]
    length = math.hypot(du, dv)
    if length == 0:
        return float(u0), float(v0), 1.0, 0.0
    return float(u0), float(v0), float(du / length), float(dv / length)


def _to_frame(xy: np.ndarray, frame) -> tuple[np.ndarray, np.ndarray]:
    u0, v0, c, s = frame
    du, dv = xy[:, 0] - u0, xy[:, 1] - v0
    return du * c + dv * s, -du * s + dv * c


def _robust_linear(A: np.ndarray, y: np.ndarray, sigma: float):
    """Soft-L1 least squares of ``A x = y`` at scale ``sigma``: ``x``, robust RMS residual, ``(J^T W
    J)^-1``.

    Columns are scaled to unit RMS for the solver; the covariance is that
    of the unscaled parameters per unit residual variance, from the
    solution's robust weights.
    """
    scale = np.sqrt(np.mean(A * A, axis=0))
    scale[scale == 0] = 1.0
    As = A / scale
    start = np.linalg.lstsq(As, y, rcond=None)[0]

    def residuals(x: np.ndarray) -> np.ndarray:
        return As @ x - y

    fit = least_squares(residuals, start, loss="soft_l1", f_scale=sigma, method="trf")
    r = As @ fit.x - y
    weights = 1.0 / np.sqrt(1.0 + (r / sigma) ** 2)  # soft-L1's IRLS weight
    mad = float(median_abs_deviation(r, scale="normal"))
    JtWJ = (As * weights[:, None]).T @ As
    cov = np.linalg.pinv(JtWJ) / np.outer(scale, scale)
    return fit.x / scale, mad, cov


def _plane_curve(xyz: np.ndarray):
    """The curve's plane frame (origin, chord axis, across) and the robust parabola ``h(s)`` in
    it."""
    mean = xyz.mean(axis=0)
    _, _, vt = np.linalg.svd(xyz - mean, full_matrices=False)
    axis, across = vt[0], vt[1]
    if axis @ (xyz[-1] - xyz[0]) < 0:
        axis = -axis
    s = (xyz - mean) @ axis
    h = (xyz - mean) @ across
    start = np.polyfit(s, h, 2)[::-1] if len(s) >= 3 else np.array([0.0, 0.0, 0.0])

    def residuals(c: np.ndarray) -> np.ndarray:
        return c[0] + c[1] * s + c[2] * s * s - h

    fit = least_squares(residuals, start, loss="soft_l1", f_scale=0.01)
    r = fit.x[0] + fit.x[1] * s + fit.x[2] * s * s - h
    residual = float(median_abs_deviation(r, scale="normal"))
    return mean, axis, across, tuple(fit.x), (float(s.min()), float(s.max())), residual
