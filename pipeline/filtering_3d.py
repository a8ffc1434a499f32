"""3D energy line filtering (3.2.5): two tests that a 2D candidate really is an energy line.

1. Expected against stereo depth (3.2.5.1): a line of real diameter between
   Wmin and Wmax that is ``w`` pixels thick lies between ``Zmin = f Wmin / w``
   and ``Zmax = f Wmax / w`` (eq. 54-57); those bounds are widened by the
   depth resolution (eq. 19, 60-61) and the stereo depth read at the centre
   between each pair of matching border pixels (eq. 58-59) must lie within
   them for more than ``min_depth_agreement`` of the pairs.
2. 3D thickness (3.2.5.2): both border pixels of a pair are re-projected with
   the (1D median-filtered) disparity of the centre between them (eq. 62);
   their distance must lie between Wmin and a per-pair upper threshold, the
   smallest multiple of the distance between two neighbouring pixels at that
   disparity that reaches Wmax (eq. 63-65), for more than
   ``min_thickness_agreement`` of the pairs. The neighbours are taken along
   the pair's own direction by default (``Parameters.thickness_step``): a
   diagonal pair's length moves in steps of sqrt 2 px, so eq. 63's horizontal
   neighbour would make the threshold too tight for it.

Edge-pixel offset (``Parameters.border_offset``, delta_w px). Eq. 54-57 and
64 treat the distance between a pair's border pixels as the line's width,
but Canny marks the pixels on the boundary of a dark line, so that
distance is about the real width plus one pixel, and each border also
rounds to the grid (+-0.5 px). The measured distance of a 1-2 px line
therefore stops shrinking at about 3 px: at Z = 5 m (f = 491 px, one pixel
~1 cm) eq. 57 expects such a line nearer than 3.9 m and eq. 64-65 allow
2.1 cm while its borders measure 3.2 cm, and every line beyond ~3.3 m was
rejected. Both upper bounds are therefore formed for a real width of
``w - delta_w`` px: ``Zmax = f Wmax / (w - delta_w)`` (infinite when
``w <= delta_w``) and ``Thd_upper = max(K delta_dist, Wmax + delta_w
delta_dist)``, the borders of a real Wmax line measured delta_w grid steps
further apart (never below eq. 64-65's literal threshold). The lower
bounds stay as published: the offset only makes the measured width larger
than the real one, so ``Zmin = f Wmin / w`` and ``Wmin`` remain safe lower
limits (eq. 56, and 3.2.5.2's worst-case argument). ``delta_w = 0`` is the
literal reading. The default, 1.25 px (one pixel of offset and a quarter of
rounding), keeps 15 instead of 14 of the 19 lines of the generated 1080p
bench pairs (seeds 301-308): the near part of a 2 cm line at 1.8 m, 6.3 px
between its borders for 5.3 px of real width, was outside eq. 57's Zmax.
Four 1.8-2 cm lines at 5.1-5.9 m (2.3-2.7 px wide, borders 3.16 px apart,
stereo disparities of 3 and 2 px for a true 2.75) are still lost: thin clutter
at 5-7 m measures exactly the same, and the offsets that keep them (>= 1.5 px)
let through more than a fifth of the 2D false positives of tests/test_pipeline.py's
scenes; 2 px (both borders rounding outwards) lets through a third.

A candidate is kept when it passes both. Lengths are converted explicitly:
the calibration states its unit, the thresholds (TABLE 7) are in cm, and
every measurement kept here is in cm.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import TYPE_CHECKING

import numpy as np

from .calibration import length_in_cm
from .lines import LineCandidate, Rejection, frozen_array
from .parameters import Parameters
from .stages import Stage

if TYPE_CHECKING:
    from .depth import DepthEstimate
    from .detection_2d import Detection2D
    from .preprocessing import PreprocessedPair

STAGE = Stage.FILTERING_3D
DEPTH_TEST = "expected depth (eq. 54-61)"
THICKNESS_TEST = "3D thickness (eq. 62-65)"


@dataclass(frozen=True)
class LineMeasurement3D:
    """What 3D filtering measured on one candidate, per pair of matching border pixels (all lengths
    cm).

    ``centre_px`` are eq. 58's rounded centres, ``z_stereo_cm`` eq. 59's
    depth there, ``z_lower_cm``/``z_upper_cm`` eq. 60-61's bounds (the upper
    one for a real width ``border_offset`` px under the border distance);
    ``centre_disparity`` the median-filtered centre disparity (px) used by
    eq. 62, ``thickness_cm`` the 3D distance between the two borders,
    ``pixel_distance_cm`` eq. 63's minimum perceivable distance and
    ``upper_threshold_cm`` eq. 64-65's Thd_upper (at least Wmax plus
    ``border_offset`` pixel distances); ``depth_passed`` and
    ``thickness_passed`` say which pairs passed each test.
    """

    candidate_id: int
    centre_px: np.ndarray
    z_stereo_cm: np.ndarray
    z_lower_cm: np.ndarray
    z_upper_cm: np.ndarray
    depth_passed: np.ndarray
    depth_agreement: float
    centre_disparity: np.ndarray
    thickness_cm: np.ndarray
    pixel_distance_cm: np.ndarray
    upper_threshold_cm: np.ndarray
    thickness_passed: np.ndarray
    thickness_agreement: float
    median_thickness_cm: float
    kept: bool

    def __post_init__(self) -> None:
        object.__setattr__(self, "centre_px", frozen_array(self.centre_px, np.int32).reshape(-1, 2))
        for name in (
            "z_stereo_cm",
            "z_lower_cm",
            "z_upper_cm",
            "centre_disparity",
            "thickness_cm",
            "pixel_distance_cm",
            "upper_threshold_cm",
        ):
            object.__setattr__(
                self, name, frozen_array(getattr(self, name), np.float64).reshape(-1)
            )
        for name in ("depth_passed", "thickness_passed"):
            object.__setattr__(self, name, frozen_array(getattr(self, name), bool).reshape(-1))


@dataclass(frozen=True)
class Filtering3D:
    """The 3D filtering stage's result: the kept candidates, the removed ones and why, and all
    measurements."""

    kept: tuple[LineCandidate, ...]
    removed: tuple[LineCandidate, ...]
    rejections: tuple[Rejection, ...]
    measurements: tuple[LineMeasurement3D, ...]

    @property
    def lines(self) -> tuple[LineCandidate, ...]:
        """The kept candidates (pipeline.stages.LineStageResult)."""
        return self.kept

    def measurement(self, candidate_id: int) -> LineMeasurement3D:
        for m in self.measurements:
            if m.candidate_id == candidate_id:
                return m
        raise KeyError(candidate_id)


def filter_3d(
    detection_2d: Detection2D,
    depth: DepthEstimate,
    preprocessed: PreprocessedPair,
    params: Parameters,
) -> Filtering3D:
    """Apply 3.2.5.1 and 3.2.5.2 to every 2D candidate of ``detection_2d`` (a ``Detection2D``)."""
    candidates = tuple(detection_2d.candidates)
    measurements = measure_lines(candidates, depth, preprocessed, params)
    kept: list[LineCandidate] = []
    removed: list[LineCandidate] = []
    rejections: list[Rejection] = []
    for line, m in zip(candidates, measurements, strict=True):
        failures = []
        if not m.depth_agreement > params.min_depth_agreement:
            z = m.z_stereo_cm[np.isfinite(m.z_stereo_cm)]
            seen = (
                f"median stereo depth {np.median(z) / 100:.3g} m" if z.size else "no stereo depth"
            )
            failures.append(
                Rejection(
                    STAGE,
                    "candidate",
                    line.id,
                    DEPTH_TEST,
                    m.depth_agreement,
                    params.min_depth_agreement,
                    pixels=m.centre_px,
                    detail=f"{seen}; expected "
                    f"{_median(m.z_lower_cm) / 100:.3g}..{_median(m.z_upper_cm) / 100:.3g} "
                    f"m for a {params.w_min:g}-{params.w_max:g} cm "
                    f"line {_median(line.thickness_px):.3g} px thick",
                )
            )
        if not m.thickness_agreement > params.min_thickness_agreement:
            failures.append(
                Rejection(
                    STAGE,
                    "candidate",
                    line.id,
                    THICKNESS_TEST,
                    m.thickness_agreement,
                    params.min_thickness_agreement,
                    pixels=m.centre_px,
                    detail=f"median 3D thickness {m.median_thickness_cm:.3g} cm; allowed "
                    f"{params.w_min:g} cm..{_median(m.upper_threshold_cm):.3g} cm "
                    "(median Thd_upper)",
                )
            )
        (removed if failures else kept).append(line)
        rejections.extend(failures)
    return Filtering3D(
        kept=tuple(kept),
        removed=tuple(removed),
        rejections=tuple(rejections),
        measurements=measurements,
    )


def measure_line(line: LineCandidate, depth, preprocessed, params: Parameters) -> LineMeasurement3D:
    """Both tests' per-pair measurements of one candidate (eq. 54-65), in cm."""
    return measure_lines((line,), depth, preprocessed, params)[0]


def measure_lines(lines, depth, preprocessed, params: Parameters) -> tuple[LineMeasurement3D, ...]:
    """:func:`measure_line` for many candidates at once (their pairs are processed as one array)."""
    lines = tuple(lines)
    if not lines:
        return ()
    cm = length_in_cm(1.0, depth.unit)
    f = float(preprocessed.focal_px)
    fb = f * float(preprocessed.baseline) * cm  # px * cm
    r = params.pixel_size
    Q = np.asarray(preprocessed.Q, dtype=np.float64)
    counts = np.array([len(line.pairs) for line in lines])
    pairs = np.concatenate([line.pairs for line in lines]).reshape(-1, 4)
    centre = _centre_pixels(pairs, depth.shape)

    # 3.2.5.1: expected depth from the thickness in pixels (eq. 54, 56, 57), widened (eq. 60, 61)
    w_px = np.concatenate([line.thickness_px for line in lines]).astype(np.float64)
    z_min, z_max = expected_depth(w_px, f, params)
    z_stereo = depth.depth_at(centre[:, 1], centre[:, 0]).astype(np.float64) * cm  # eq. 59
    z_upper = z_max + depth_resolution(z_max, fb, r)
    z_lower = z_min - depth_resolution(z_stereo, fb, r)
    with np.errstate(invalid="ignore"):
        in_depth = (z_stereo >= z_lower) & (z_stereo <= z_upper)

    # 3.2.5.2: 3D thickness with the centre disparity (eq. 62) against eq. 63-65's thresholds
    d_raw = depth.disparity_map[centre[:, 1], centre[:, 0]].astype(np.float64)
    d_centre = running_nanmedian(d_raw, counts, params.centre_median_size)
    thickness = pair_thickness_cm(pairs, d_centre, Q, cm)
    grid = grid_steps(pairs) if params.thickness_step == "pair" else None
    step = pixel_distance_cm(pairs[:, 0:2], d_centre, Q, cm, grid)
    with np.errstate(divide="ignore", invalid="ignore"):
        # K = ceil(Wmax / delta_dist) (eq. 65, a ratio that is whole up to rounding stays whole),
        # Thd = K delta_dist the borders of a real Wmax line lie delta_w grid steps further apart
        # (never below eq. 64's K delta_dist)
        upper = np.maximum(
            np.ceil(params.w_max / step * (1.0 - 1e-9)) * step,
            params.w_max + params.border_offset * step,
        )
        # a length of exactly K grid steps is at the threshold: compare with a rounding margin
        in_thickness = (thickness >= params.w_min) & (thickness <= upper * (1.0 + 1e-9))

    out = []
    bounds = np.concatenate([[0], np.cumsum(counts)])
    for line, a, b in zip(lines, bounds[:-1], bounds[1:], strict=True):
        n = max(b - a, 1)
        depth_agreement = float(np.count_nonzero(in_depth[a:b]) / n)
        thickness_agreement = float(np.count_nonzero(in_thickness[a:b]) / n)
        out.append(
            LineMeasurement3D(
                candidate_id=line.id,
                centre_px=centre[a:b],
                z_stereo_cm=z_stereo[a:b],
                z_lower_cm=z_lower[a:b],
                z_upper_cm=z_upper[a:b],
                depth_passed=in_depth[a:b],
                depth_agreement=depth_agreement,
                centre_disparity=d_centre[a:b],
                thickness_cm=thickness[a:b],
                pixel_distance_cm=step[a:b],
                upper_threshold_cm=upper[a:b],
                thickness_passed=in_thickness[a:b],
                thickness_agreement=thickness_agreement,
                median_thickness_cm=_median(thickness[a:b]),
                kept=depth_agreement > params.min_depth_agreement
                and thickness_agreement > params.min_thickness_agreement,
            )
        )
    return tuple(out)


def expected_depth(w_px, focal_px: float, params: Parameters) -> tuple[np.ndarray, np.ndarray]:
    """Eq. 54, 56, 57: the depth range (in W's unit, cm) a line w_px px thick can lie at,
    f Wmin / w to f Wmax / (w - border_offset); inf where a width is not positive."""
    w_px = np.asarray(w_px, dtype=np.float64)
    with np.errstate(divide="ignore", invalid="ignore"):
        z_min = np.where(w_px > 0, focal_px * params.w_min / w_px, np.inf)
        w_real = (
            w_px - params.border_offset
        )  # the narrowest real width w_px px of border distance can come from
        z_max = np.where(w_real > 0, focal_px * params.w_max / w_real, np.inf)
    return z_min, z_max


def running_nanmedian(values: np.ndarray, counts, size: int) -> np.ndarray:
    """1D median over ``size`` points along each of consecutive curves of ``counts`` points.

    Missing values (NaN) are ignored; windows repeat a curve's first and last
    values at its ends; a window without any value gives NaN.
    """
    values = np.asarray(values, np.float64)
    if size <= 1 or values.size == 0:
        return values.copy()
    counts = np.asarray(counts, np.int64)
    ends = np.cumsum(counts)
    first = np.repeat(ends - counts, counts)
    last = np.repeat(ends - 1, counts)
    half = size // 2
    index = np.arange(values.size)[:, None] + np.arange(-half, half + 1)[None, :]
    windows = np.sort(
        values[np.clip(index, first[:, None], last[:, None])], axis=1
    )  # NaN sort last
    n = np.count_nonzero(~np.isnan(windows), axis=1)
    rows = np.arange(values.size)
    median = (windows[rows, np.maximum(n - 1, 0) // 2] + windows[rows, n // 2]) / 2.0
    median[n == 0] = np.nan
    return median


def depth_resolution(z, fb: float, r: float = 1.0):
    """Eq. 19: ``R = r Z^2 / (f b - r Z)``, the depth step of ``r`` px of disparity at depth ``Z``.

    ``fb`` is focal length times baseline in the unit of ``Z`` times px;
    infinite where ``r Z >= f b`` (beyond the farthest measurable depth) and
    NaN where ``Z`` is.
    """
    z = np.asarray(z, dtype=np.float64)
    with np.errstate(divide="ignore", invalid="ignore"):
        denominator = fb - r * z
        return np.where(
            denominator > 0, r * z * z / denominator, np.where(np.isnan(z), np.nan, np.inf)
        )


def centre_pixels(line: LineCandidate, shape) -> np.ndarray:
    """Eq. 58: the rounded midpoints of the matching border pixels, clipped to the image ``(x,
    y)``."""
    return _centre_pixels(line.pairs, shape)


def _centre_pixels(pairs: np.ndarray, shape) -> np.ndarray:
    mid = np.floor((pairs[:, 0:2] + pairs[:, 2:4]) / 2.0 + 0.5).astype(np.int32)
    mid[:, 0] = mid[:, 0].clip(0, shape[1] - 1)
    mid[:, 1] = mid[:, 1].clip(0, shape[0] - 1)
    return mid


def centre_disparity(line: LineCandidate, depth, size: int) -> np.ndarray:
    """Disparity at the centre points (eq. 58) along the line, 1D median-filtered over ``size``
    points (3.2.5.2).

    The filter ignores missing disparities; ends repeat the first and last values.
    """
    centre = centre_pixels(line, depth.shape)
    d = depth.disparity_map[centre[:, 1], centre[:, 0]].astype(np.float64)
    return running_nanmedian(d, [len(d)], size)


def reproject(Q: np.ndarray, xy: np.ndarray, disparity: np.ndarray) -> np.ndarray:
    """Eq. 53/62 for points: ``Q [u v d 1]^T`` in Cartesian coordinates (NaN at infinity or
    behind)."""
    xy = np.asarray(xy, dtype=np.float64).reshape(-1, 2)
    d = np.asarray(disparity, dtype=np.float64).reshape(-1)
    homogeneous = np.column_stack([xy, d, np.ones(len(d))]) @ np.asarray(Q, dtype=np.float64).T
    with np.errstate(divide="ignore", invalid="ignore"):
        points = homogeneous[:, :3] / homogeneous[:, 3:4]
    points[~(points[:, 2] > 0)] = np.nan
    return points


def pair_thickness_cm(
    pairs: np.ndarray, d_centre: np.ndarray, Q: np.ndarray, cm_per_unit: float
) -> np.ndarray:
    """Eq. 62: distance between the two border pixels of each pair re-projected at the centre
    disparity, cm."""
    p1 = reproject(Q, pairs[:, 0:2], d_centre)
    p2 = reproject(Q, pairs[:, 2:4], d_centre)
    with np.errstate(invalid="ignore"):
        return np.linalg.norm(p1 - p2, axis=1) * cm_per_unit


def pixel_distance_cm(
    xy: np.ndarray, d: np.ndarray, Q: np.ndarray, cm_per_unit: float, step: np.ndarray | None = None
) -> np.ndarray:
    """Eq. 63: distance between the points of pixels ``(u, v)`` and ``(u, v) + step`` at disparity
    ``d``, cm.

    ``step`` defaults to eq. 63's ``(1, 0)``; :func:`grid_steps` gives the
    step of the pixel grid along each pair's own direction.
    """
    xy = np.asarray(xy, dtype=np.float64).reshape(-1, 2)
    step = np.array([[1.0, 0.0]]) if step is None else np.asarray(step, np.float64).reshape(-1, 2)
    with np.errstate(invalid="ignore"):
        return (
            np.linalg.norm(reproject(Q, xy, d) - reproject(Q, xy + step, d), axis=1) * cm_per_unit
        )


def grid_steps(pairs: np.ndarray) -> np.ndarray:
    """Per pair, the pixel-grid step along the direction from its B1 to its B2 pixel.

    Matching pixels are found at rounded offsets along the normal (Fig. 87),
    so a pair's length moves in steps of this vector: ``(1, 0)`` or ``(0, 1)``
    for horizontal and vertical pairs (eq. 63's neighbour), ``(1, 1)`` (a
    step of sqrt 2 px) at 45 degrees.
    """
    pairs = np.asarray(pairs, np.float64).reshape(-1, 4)
    delta = np.abs(pairs[:, 2:4] - pairs[:, 0:2])
    longest = delta.max(axis=1, keepdims=True)
    return np.where(longest > 0, delta / np.where(longest > 0, longest, 1.0), [[1.0, 0.0]])


def _median(values) -> float:
    values = np.asarray(values, dtype=np.float64)
    values = values[np.isfinite(values)]
    return float(np.median(values)) if values.size else math.nan
