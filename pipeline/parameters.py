"""The method's parameters: TABLE 7 of the dissertation, with the few the text fixes elsewhere.

Every field carries its symbol, unit, the section or equation it comes from,
a one-line description and its allowed range in ``dataclasses.field``
metadata, so the GUI generates its editor (and tooltips) from this class and
the CLI loads the same file. Values are validated once, in ``__post_init__``.
The defaults mirror TABLE 7; presets for other data (for example thin lines
in small aerial photographs) are separate files, never changed defaults.
"""

from __future__ import annotations

import dataclasses
import math
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

from .errors import FileFormatError, ParameterError
from .fileio import atomic_write_json, read_json
from .stages import Stage

PARAMETERS_FORMAT = "catenary.parameters"
PARAMETERS_VERSION = 1

MATCHERS = ("variable_window_sad", "census_sgm", "sgbm")
SUBPIXEL_FITS = ("equiangular", "parabola", "none")
EXPOSURE_COMPENSATIONS = ("gain", "none")
THICKNESS_STEPS = ("pair", "horizontal")
VERIFICATION_MODES = ("on", "off")
GROWTH_DISPARITY_REFERENCES = ("line", "window")
CATHETER_ORDERS = ("straightest", "widest")
GAP_EXPECTATIONS = ("in front", "any")
RETIRED_PARAMETERS = {
    "verification_max_widening": "growing refuses widening steps itself: growth_max_widening",
}
"""Parameters earlier versions wrote that no longer exist, and what replaced them."""


def _p(
    default: Any,
    symbol: str,
    unit: str,
    source: str,
    description: str,
    minimum: float | None = None,
    maximum: float | None = None,
    choices: tuple[str, ...] | None = None,
    stage: str = "",
) -> Any:
    meta = {
        "symbol": symbol,
        "unit": unit,
        "source": source,
        "description": description,
        "minimum": minimum,
        "maximum": maximum,
        "choices": choices,
        "stage": stage,
    }
    return field(default=default, metadata=meta)


PRE = Stage.PREPROCESSING
FEAT = Stage.FEATURE_EXTRACTION
DET = Stage.DETECTION_2D
DEPTH = Stage.DEPTH
FILT = Stage.FILTERING_3D
MERGE = Stage.MERGING
GROW = Stage.GROWING
VERIFY = "verification"


@dataclass(frozen=True)
class Parameters:
    """The TABLE 7 parameter set (defaults as published) plus values fixed in the text."""

    # 3.2.1.6 image enhancement (Yang 2013)
    enhancement_gain_a: float = _p(
        35.0,
        "A",
        "-",
        "eq. 29",
        "Gain of the brightness-distribution mask L-bar",
        0.0,
        1000.0,
        stage=PRE,
    )
    enhancement_gain_b: float = _p(
        12.0,
        "B",
        "-",
        "eq. 28",
        "Gain of the sharpness mask (Laplacian-like)",
        0.0,
        1000.0,
        stage=PRE,
    )

    # 3.2.2 feature extraction
    canny_nonedge_fraction: float = _p(
        0.7,
        "x",
        "fraction",
        "eq. 31, TABLE 7",
        "Fraction of pixels below Canny's high threshold (p-tile)",
        0.0,
        0.9999,
        stage=FEAT,
    )
    canny_low_ratio: float = _p(
        0.4,
        "w",
        "fraction",
        "eq. 32, TABLE 7",
        "Canny low threshold as a fraction of the high threshold",
        0.01,
        1.0,
        stage=FEAT,
    )
    canny_histogram_bins: int = _p(
        64,
        "k (bins)",
        "bins",
        "eq. 31",
        "Bins of the gradient-magnitude histogram for the p-tile threshold",
        2,
        65536,
        stage=FEAT,
    )
    min_cc_size: int = _p(
        20,
        "MinCCSize",
        "px",
        "3.2.2, TABLE 7",
        "Smallest connected component kept, before and after the direction cut",
        1,
        10_000_000,
        stage=FEAT,
    )
    max_direction_change: float = _p(
        math.pi / 9,
        "MaxDirectionChange",
        "rad",
        "3.2.2 Fig. 77, TABLE 7",
        "Largest change of direction along a component before it is cut",
        0.0,
        math.pi,
        stage=FEAT,
    )
    tree_step: int = _p(
        7,
        "k",
        "vertices",
        "3.2.2 Fig. 76, TABLE 7",
        "Keep every k-th vertex of the pruned tree (discretised tree)",
        2,
        1000,
        stage=FEAT,
    )
    canny_gaussian_sigma: float = _p(
        math.sqrt(2.0),
        "sigma",
        "px",
        "3.2.2 (MATLAB 2015a edge 'canny' default)",
        "Standard deviation of the Gaussian that smooths G "
        "before the Sobel gradient and Canny; 0 = no smoothing",
        0.0,
        20.0,
        stage=FEAT,
    )
    ridge_sigma: float = _p(
        1.0,
        "sigma_r",
        "px",
        "3.2.2-3.2.3 (not in the dissertation: thin-wire ridges)",
        "Scale of the Hessian ridge detector whose centre lines become candidates of wires too "
        "thin for two Canny borders; 0 = off (the method as published)",
        0.0,
        20.0,
        stage=FEAT,
    )
    ridge_nonridge_fraction: float = _p(
        0.97,
        "x_r",
        "fraction",
        "3.2.2 (p-tile as eq. 31, on the ridge strength)",
        "Fraction of pixels below the ridge detector's high threshold (its low one is w times it)",
        0.0,
        0.9999,
        stage=FEAT,
    )

    # 3.2.3 2D energy line detection
    ridge_link_gap: float = _p(
        4.0,
        "-",
        "px",
        "3.2.3 (not in the dissertation: thin-wire ridges)",
        "Largest gap between the ends of two ridge pieces joined into one line when their union "
        "fits as a border (3.2.3.3); 0 = never joined",
        0.0,
        1000.0,
        stage=DET,
    )
    parabola_angle_step: float = _p(
        math.pi / 180,
        "delta-alpha",
        "rad",
        "3.2.3.1",
        "Step of the rotations tried by the rotated parabola fit, over [0, pi)",
        1e-4,
        math.pi / 2,
        stage=DET,
    )
    max_fit_mse: float = _p(
        1.0,
        "-",
        "px^2",
        "3.2.3.3",
        "Largest mean squared error of a border fit",
        0.0,
        1e6,
        stage=DET,
    )
    max_border_slope: float = _p(
        1.5,
        "|dy/dx|",
        "-",
        "3.2.3.3",
        "Largest first derivative of a border fit over its interval",
        0.0,
        1e6,
        stage=DET,
    )
    min_offset: int = _p(
        2,
        "offSet (min)",
        "px",
        "3.2.3.2 eq. 47",
        "First normal offset tried when searching the parallel border",
        1,
        1000,
        stage=DET,
    )
    max_offset: int = _p(
        20,
        "maximum offSet",
        "px",
        "3.2.3.2, TABLE 7",
        "Last normal offset tried (MaxThickness in pixels)",
        1,
        1000,
        stage=DET,
    )
    min_parallel_fraction: float = _p(
        0.5,
        "|B2|/|B1|",
        "fraction",
        "3.2.3.2",
        "Smallest size of B2 relative to B1 for a parallel border",
        0.0,
        1.0,
        stage=DET,
    )
    max_centre_edge_fraction: float = _p(
        0.05,
        "-",
        "fraction",
        "3.2.3.3",
        "Largest fraction of centre-curve pixels that are edge pixels",
        0.0,
        1.0,
        stage=DET,
    )
    max_diff_curvature: float = _p(
        0.2,
        "MaxDiffCurvature",
        "-",
        "eq. 48, TABLE 7",
        "Largest mean absolute difference of the borders' first derivatives",
        0.0,
        1e6,
        stage=DET,
    )

    # 3.2.4 depth estimation
    matcher: str = _p(
        "variable_window_sad",
        "-",
        "-",
        "3.2.4",
        "Stereo matcher: the method's variable-window SAD; semi-global matching on census "
        "costs (pipeline/sgm.py); or OpenCV StereoSGBM for comparison",
        choices=MATCHERS,
        stage=DEPTH,
    )
    dense_matcher: str = _p(
        "census_sgm",
        "-",
        "-",
        "3.2.4 (addition)",
        "Stereo matcher of the dense disparity map shown (disparity overlay) and exported "
        "(PFM, 16-bit PNG), computed only when asked; the line stages read the matcher's "
        "map along the lines either way. census_sgm meets tuned StereoSGBM on the "
        "Middlebury pairs (catenary bench --only stereo)",
        choices=MATCHERS,
        stage=DEPTH,
    )
    window_sizes: tuple[int, ...] = _p(
        (3, 5, 7, 9),
        "window",
        "px",
        "3.2.4 eq. 50",
        "SAD window sizes, smallest first; pixels failing the left-right check move to the next",
        stage=DEPTH,
    )
    median_passes: int = _p(
        5,
        "-",
        "passes",
        "3.2.4",
        "Times the 3x3 median filter is applied to the disparity map",
        0,
        100,
        stage=DEPTH,
    )
    min_working_distance: float = _p(
        50.0,
        "Z_near",
        "cm",
        "3.2.4",
        "Nearest working distance; sets the maximum disparity f*B/Z_near",
        0.1,
        1e6,
        stage=DEPTH,
    )
    sgbm_block_size: int = _p(
        5,
        "blockSize",
        "px",
        "3.2.4 (comparison matcher)",
        "Block size of OpenCV StereoSGBM when it is the matcher (odd)",
        1,
        11,
        stage=DEPTH,
    )
    sgm_small_penalty: int = _p(
        8,
        "P1",
        "census bits",
        "3.2.4 (addition: census_sgm; Hirschmüller 2008 eq. 13)",
        "Semi-global matcher's penalty for a disparity change of one pixel between neighbours",
        0,
        1000,
        stage=DEPTH,
    )
    sgm_large_penalty: int = _p(
        24,
        "P2",
        "census bits",
        "3.2.4 (addition: census_sgm; Hirschmüller 2008 eq. 13)",
        "Semi-global matcher's penalty for a larger disparity change between neighbours",
        0,
        1000,
        stage=DEPTH,
    )
    exposure_compensation: str = _p(
        "gain",
        "-",
        "-",
        "3.2.4 (addition)",
        "Before matching, scale each colour channel of the right view so "
        "its mean over the overlap equals the left's (for cameras that "
        "expose on their own); 'none' matches the views as they are",
        choices=EXPOSURE_COMPENSATIONS,
        stage=DEPTH,
    )
    subpixel: str = _p(
        "equiangular",
        "-",
        "-",
        "3.2.4 (addition)",
        "Sub-pixel refinement of the SAD winner from its neighbours' costs: equiangular "
        "(V-shaped, suits SAD), parabola, or none (whole pixels, the literal method); "
        "StereoSGBM refines on its own",
        choices=SUBPIXEL_FITS,
        stage=DEPTH,
    )

    # 3.2.5 3D energy line filtering
    w_min: float = _p(
        0.75,
        "Wmin",
        "cm",
        "eq. 56, TABLE 7",
        "Smallest real diameter of an energy line",
        0.0,
        1000.0,
        stage=FILT,
    )
    w_max: float = _p(
        2.0,
        "Wmax",
        "cm",
        "eq. 57, TABLE 7",
        "Largest real diameter of an energy line",
        0.0,
        1000.0,
        stage=FILT,
    )
    pixel_size: float = _p(
        1.0,
        "r",
        "px",
        "eq. 19, 60-61",
        "Disparity resolution used to widen the depth bounds",
        0.0,
        100.0,
        stage=FILT,
    )
    min_depth_agreement: float = _p(
        0.75,
        "-",
        "fraction",
        "3.2.5.1",
        "Fraction of stereo depths that must lie within [Zlower, Zupper]",
        0.0,
        1.0,
        stage=FILT,
    )
    min_thickness_agreement: float = _p(
        0.75,
        "-",
        "fraction",
        "3.2.5.2",
        "Fraction of border pairs whose 3D thickness must lie within [Wmin, Thd_upper]",
        0.0,
        1.0,
        stage=FILT,
    )
    centre_median_size: int = _p(
        5,
        "-",
        "points",
        "3.2.5.2",
        "Length of the 1D median filter over the centre-curve disparities (odd)",
        1,
        101,
        stage=FILT,
    )
    thickness_step: str = _p(
        "pair",
        "-",
        "-",
        "eq. 63 (reading)",
        "Pixel step of eq. 63's minimum perceivable distance: the grid step "
        "along each border pair's direction (sqrt 2 px at 45 degrees, the step "
        "its length moves by) or eq. 63's literal horizontal neighbour",
        choices=THICKNESS_STEPS,
        stage=FILT,
    )
    border_offset: float = _p(
        1.25,
        "delta_w",
        "px",
        "eq. 54-57, 64-65 (reading)",
        "Pixels by which the distance between a pair's edge pixels may exceed the line's real "
        "width: Canny marks the pixels on both boundaries of a dark line (about w + 1 px) and "
        "each border rounds to the grid; Zmax (eq. 57) uses w - delta_w px and Thd_upper (eq. "
        "64) is at least Wmax + delta_w pixel distances. 0 is the literal reading",
        0.0,
        10.0,
        stage=FILT,
    )
    epipolar_angle_limit: float = _p(
        math.radians(5.0),
        "-",
        "rad",
        "3.2.5 (addition: ill-posed depth)",
        "A line whose direction stays within this angle of the epipolar (image "
        "horizontal) direction over most of its length is flagged 'depth "
        "unreliable'",
        0.0,
        math.pi / 2,
        stage=FILT,
    )
    min_disparity_support: float = _p(
        0.5,
        "-",
        "fraction",
        "3.2.5 (addition: ill-posed depth)",
        "Smallest fraction of a line's centre points whose disparity "
        "passed the left-right check (eq. 52) before its depth is trusted",
        0.0,
        1.0,
        stage=FILT,
    )

    # 3.2.6 merging
    max_extreme_diff: float = _p(
        math.pi / 18,
        "MaxExtremeDiff",
        "rad",
        "3.2.6 eq. 66, TABLE 7",
        "Largest difference between end directions (and the linking line) of two segments",
        0.0,
        math.pi,
        stage=MERGE,
    )
    merge_inner_distance: int = _p(
        40,
        "M",
        "px",
        "3.2.6 eq. 66",
        "Distance from an end to the inner point that gives the end's direction",
        2,
        10000,
        stage=MERGE,
    )
    merge_min_link_length: float = _p(
        3.0,
        "-",
        "px",
        "3.2.6 Fig. 91",
        "Links between extremes shorter than this have no "
        "reliable direction and skip the link-direction test",
        0.0,
        1000.0,
        stage=MERGE,
    )
    merge_gap_disparity_tol: float = _p(
        1.0,
        "-",
        "px",
        "3.2.6",
        "How much farther (smaller disparity) than expected the gap may be and still merge",
        0.0,
        1000.0,
        stage=MERGE,
    )
    merge_gap_expectation: str = _p(
        "in front",
        "-",
        "-",
        "3.2.6",
        "'in front': the second-degree fit of both segments' disparities must predict a "
        "positive disparity (a point in front of the cameras) all across the gap, else the "
        "segments are not one line; 'any': every prediction is used (as published)",
        choices=GAP_EXPECTATIONS,
        stage=MERGE,
    )
    merge_min_gap_evidence: float = _p(
        0.5,
        "-",
        "-",
        "3.2.6 (beyond the dissertation)",
        "Share of the gap where Canny edges lie on both predicted borders or the disparity is "
        "nearer than expected (an occluder); less and the pair does not merge (0: off)",
        0.0,
        1.0,
        stage=MERGE,
    )

    # 3.2.7 growing
    growth_window: int = _p(
        40,
        "M",
        "px",
        "3.2.7, TABLE 7",
        "Centre points used to predict growth: M = min(this, n/2)",
        2,
        10000,
        stage=GROW,
    )
    growth_window_step: int = _p(
        5, "-", "px", "3.2.7.1", "Reduction of M when an end is blocked", 1, 1000, stage=GROW
    )
    catheter_max_offset: int = _p(
        3,
        "-",
        "px",
        "3.2.7.1 Fig. 93",
        "Largest lateral offset of the predicted centre curve",
        0,
        100,
        stage=GROW,
    )
    catheter_order: str = _p(
        "straightest",
        "-",
        "-",
        "3.2.7.1 Fig. 93",
        "Which valid catheter prediction a step takes: 'straightest' = the smallest offset "
        "that passes (the fan only bends the line where a wall blocks it), 'widest' = the "
        "largest (+-3 first, as implemented from the text; on an open sky every step then "
        "bends by the most allowed and the borders, kept to their side, drift with it)",
        choices=CATHETER_ORDERS,
        stage=GROW,
    )
    growth_disparity_tol: float = _p(
        1.0,
        "tol",
        "px",
        "eq. 68",
        "Tolerance on the predicted disparity of an extension",
        0.0,
        1000.0,
        stage=GROW,
    )
    growth_min_disparity_tol: float = _p(
        0.5,
        "tol",
        "px",
        "eq. 68",
        "Smallest eq. 68 tolerance with the 'line' reference: tol is 3 sigma of the line's own "
        "disparities about its plane, between this and growth_disparity_tol (equal: a fixed tol)",
        0.0,
        1000.0,
        stage=GROW,
    )
    knn_neighbours: int = _p(
        10,
        "k",
        "-",
        "3.2.7.1",
        "Neighbours of the KNN classifier that scores two valid offsets",
        1,
        1000,
        stage=GROW,
    )
    border_max_offset: int = _p(
        2,
        "-",
        "px",
        "3.2.7.2 Fig. 96",
        "Largest offset tried when extending a border (-1/0/+1 then -2/0/+2)",
        0,
        100,
        stage=GROW,
    )
    max_growth_iterations: int = _p(
        200, "-", "-", "3.2.7", "Safety bound on growth rounds per line end", 1, 100000, stage=GROW
    )
    knn_outside_offset: int = _p(
        2,
        "-",
        "px",
        "3.2.7.1 Fig. 95",
        "Extra offset beyond each border of the 'other' "
        "training points of the KNN (fuzzy border region)",
        0,
        100,
        stage=GROW,
    )
    catheter_parallel_angle: float = _p(
        math.pi / 9,
        "-",
        "rad",
        "3.2.7.1",
        "Edges on the catheter's path running within this angle of it (along the line, "
        "e.g. a round conductor's shading) do not block it; 0 = every edge pixel blocks",
        0.0,
        math.pi / 2,
        stage=GROW,
    )
    growth_min_border_magnitude: float = _p(
        0.3,
        "-",
        "fraction",
        "3.2.7.2",
        "Extended borders need a mean gradient magnitude of at least this fraction "
        "of the median on the line's own borders (no borders, no line); 0 = off",
        0.0,
        10.0,
        stage=GROW,
    )
    growth_disparity_reference: str = _p(
        "line",
        "d_n, d_n-1",
        "-",
        "eq. 67-68",
        "Where the previous disparities of eq. 67 come from: 'line' = the line's own last M "
        "pairs before growing (the range cannot drift with accepted steps), 'window' = the "
        "last M pairs at each step, accepted steps included (as published)",
        choices=GROWTH_DISPARITY_REFERENCES,
        stage=GROW,
    )
    growth_max_widening: float = _p(
        1.5,
        "-",
        "ratio",
        "3.2.7.2, eq. 70",
        "A step whose border pair is wider than this times the line's own width at that "
        "extreme before growing spans the line and another edge: it is refused; 0 = off",
        0.0,
        100.0,
        stage=GROW,
    )
    growth_min_length: float = _p(
        40.0,
        "-",
        "px",
        "3.2.7",
        "Lines shorter than this do not grow: too few "
        "centre points to predict from (M = min(40, n/2))",
        0.0,
        100000.0,
        stage=GROW,
    )

    # verification (an addition: pipeline/verification.py)
    verification: str = _p(
        "on",
        "-",
        "-",
        "verification (addition)",
        "Score every candidate after 2D detection and after 3D filtering "
        "with a classifier trained on ground truth (catenary train) and "
        "remove those under the threshold; 'off' is the method as published",
        choices=VERIFICATION_MODES,
        stage=VERIFY,
    )
    verification_model: str = _p(
        "",
        "-",
        "path",
        "verification (addition)",
        "The .skops model file (its .card.json beside it); "
        "empty = the model shipped in resources/models",
        stage=VERIFY,
    )
    verification_min_score_2d: float = _p(
        -1.0,
        "-",
        "probability",
        "verification (addition)",
        "Candidates scoring under this after 2D detection are "
        "removed; -1 = the threshold in the model's card",
        -1.0,
        1.0,
        stage=VERIFY,
    )
    verification_min_score_3d: float = _p(
        -1.0,
        "-",
        "probability",
        "verification (addition)",
        "Candidates scoring under this after 3D filtering are "
        "removed; -1 = the threshold in the model's card",
        -1.0,
        1.0,
        stage=VERIFY,
    )

    def __post_init__(self) -> None:
        for f in dataclasses.fields(self):
            value = getattr(self, f.name)
            meta = f.metadata
            if f.name == "window_sizes":
                if isinstance(value, list):
                    object.__setattr__(self, f.name, tuple(value))
                    value = self.window_sizes
                if (
                    not isinstance(value, tuple)
                    or not value
                    or not all(
                        isinstance(v, int) and not isinstance(v, bool) and v >= 1 and v % 2 == 1
                        for v in value
                    )
                ):
                    raise ParameterError(
                        "window_sizes must be a non-empty list of "
                        f"odd positive integers, got {value!r}"
                    )
                if list(value) != sorted(set(value)):
                    raise ParameterError(f"window_sizes must be strictly increasing, got {value!r}")
                continue
            if f.type in ("str", str) and not meta.get("choices"):
                if not isinstance(value, str):
                    raise ParameterError(f"{f.name} must be text, got {value!r}")
                continue
            if meta.get("choices"):
                if value not in meta["choices"]:
                    raise ParameterError(
                        f"{f.name} must be one of {', '.join(meta['choices'])}, got {value!r}"
                    )
                continue
            expected = int if f.type in ("int", int) else float
            if isinstance(value, bool) or not isinstance(value, (int, float)):
                raise ParameterError(f"{f.name} must be a number, got {value!r}")
            if expected is int:
                if isinstance(value, float):
                    if not value.is_integer():
                        raise ParameterError(f"{f.name} must be a whole number, got {value!r}")
                    object.__setattr__(self, f.name, int(value))
                    value = int(value)
            else:
                if not math.isfinite(value):
                    raise ParameterError(f"{f.name} must be finite, got {value!r}")
                object.__setattr__(self, f.name, float(value))
            lo, hi = meta.get("minimum"), meta.get("maximum")
            if lo is not None and value < lo or hi is not None and value > hi:
                raise ParameterError(
                    f"{f.name} ({meta['symbol']}) must lie in "
                    f"[{lo}, {hi}] {meta['unit']}, got {value!r}"
                )
        for name in ("sgbm_block_size", "centre_median_size"):
            if getattr(self, name) % 2 != 1:
                raise ParameterError(f"{name} must be odd, got {getattr(self, name)!r}")
        if self.sgm_small_penalty > self.sgm_large_penalty:
            raise ParameterError(
                f"sgm_small_penalty ({self.sgm_small_penalty}) must not exceed "
                f"sgm_large_penalty ({self.sgm_large_penalty})"
            )
        if 0 < self.growth_max_widening < 1:
            raise ParameterError(
                "growth_max_widening must be 0 (off) or at least 1 (a ratio of widths), "
                f"got {self.growth_max_widening!r}"
            )
        if self.w_min >= self.w_max:
            raise ParameterError(
                f"w_min ({self.w_min} cm) must be smaller than w_max ({self.w_max} cm)"
            )
        if self.min_offset >= self.max_offset:
            raise ParameterError(
                f"min_offset ({self.min_offset}) must be "
                f"smaller than max_offset ({self.max_offset})"
            )

    # ------------------------------------------------------------------ files
    def to_dict(self) -> dict[str, Any]:
        data = dataclasses.asdict(self)
        data["window_sizes"] = list(self.window_sizes)
        return data

    @classmethod
    def from_dict(cls, data: dict[str, Any], source: str | Path = "<parameters>") -> Parameters:
        """Build from a mapping; unknown names are an error that names them (retired ones are
        skipped: files written by earlier versions still load)."""
        data = {k: v for k, v in data.items() if k not in RETIRED_PARAMETERS}
        names = {f.name for f in dataclasses.fields(cls)}
        unknown = sorted(set(data) - names)
        if unknown:
            raise FileFormatError(
                source, f"unknown parameter(s): {', '.join(unknown)}", "parameters"
            )
        try:
            return cls(**data)
        except ParameterError as exc:
            raise FileFormatError(source, str(exc), "parameters") from None

    def save(self, path: str | Path) -> Path:
        """Write a versioned parameters file atomically."""
        return atomic_write_json(
            path,
            {
                "format": PARAMETERS_FORMAT,
                "version": PARAMETERS_VERSION,
                "parameters": self.to_dict(),
            },
        )

    @classmethod
    def load(cls, path: str | Path) -> Parameters:
        """Read a parameters file; missing keys take their TABLE 7 defaults."""
        doc = read_json(path, "parameters")
        if not isinstance(doc, dict) or doc.get("format") != PARAMETERS_FORMAT:
            raise FileFormatError(
                path, f'not a parameters file ("format" must be "{PARAMETERS_FORMAT}")'
            )
        version = doc.get("version")
        if version != PARAMETERS_VERSION:
            raise FileFormatError(
                path,
                f"unsupported version {version!r} (this build reads {PARAMETERS_VERSION})",
                "version",
            )
        body = doc.get("parameters")
        if not isinstance(body, dict):
            raise FileFormatError(path, "must be an object", "parameters")
        return cls.from_dict(body, path)

    def replace(self, **changes: Any) -> Parameters:
        return dataclasses.replace(self, **changes)


def parameter_fields() -> list[dataclasses.Field]:
    """The fields in TABLE 7 order, with their metadata (symbol, unit, source, description,
    range)."""
    return list(dataclasses.fields(Parameters))
