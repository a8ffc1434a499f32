"""Parameters of a synthetic stereo scene, checked once in ``__post_init__``.

The rig defaults are TABLE 7's Q matrix: f = 491.25 px, 1/B = 0.3342 cm^-1
(B = 30 mm), cx = 881.25, cy = 556.68 for 1920x1080 images. A smaller
``image_size`` scales f, cx and cy with the width and height unless they are
given, so tests can render 640x360 pairs of the same rig quickly.
"""

from __future__ import annotations

import dataclasses
import math
from dataclasses import dataclass
from typing import Any

from ..errors import ParameterError

DEFAULT_SIZE = (1920, 1080)
DEFAULT_FOCAL_PX = 491.25
DEFAULT_CX = 881.25
DEFAULT_CY = 556.68
DEFAULT_BASELINE_MM = 30.0
MAX_LINES = 8
VIEWS = ("any", "below", "oblique", "horizontal", "sloped")
CLUTTERS = ("plain", "urban")


def _range(
    name: str, value: Any, low: float, high: float, positive: bool = False
) -> tuple[float, float]:
    try:
        lo, hi = (float(v) for v in value)
    except (TypeError, ValueError):
        raise ParameterError(
            f"{name} = {value!r}: expected a (minimum, maximum) pair of numbers"
        ) from None
    if not (math.isfinite(lo) and math.isfinite(hi)):
        raise ParameterError(f"{name} = {value!r}: values must be finite")
    if positive and lo <= 0:
        raise ParameterError(f"{name} = {value!r}: the minimum must be positive")
    if lo > hi:
        raise ParameterError(f"{name} = {value!r}: minimum is larger than maximum")
    if lo < low or hi > high:
        raise ParameterError(f"{name} = {value!r}: must lie within [{low:g}, {high:g}]")
    return lo, hi


@dataclass(frozen=True)
class SceneConfig:
    """What a generated pair may contain and how the rig and sensor behave.

    Lengths are in mm, angles in degrees. Ranges are ``(minimum, maximum)``
    and each scene draws its values uniformly (distances log-uniformly).
    """

    image_size: tuple[int, int] = DEFAULT_SIZE  # (width, height) px
    focal_px: float | None = None  # default 491.25 * width / 1920
    cx: float | None = None  # default 881.25 * width / 1920
    cy: float | None = None  # default 556.68 * height / 1080
    baseline_mm: float = DEFAULT_BASELINE_MM
    line_count: tuple[int, int] = (1, 4)  # energy lines per scene
    line_diameter_mm: tuple[float, float] = (7.5, 20.0)  # TABLE 7's Wmin..Wmax
    line_distance_mm: tuple[float, float] = (
        500.0,
        8000.0,
    )  # depth of each line's nearest visible point
    view: str = "any"  # any, below, oblique, horizontal, sloped
    trees: tuple[int, int] = (0, 3)
    # plain: the distractors above only; urban adds what streets put at the lines themselves:
    # trees grown through them, loose branches beside them, close and twisted parallel conductors
    clutter: str = "plain"
    wall_probability: float = 0.6
    fence_probability: float = 0.5
    pole_probability: float = 0.6
    cloud_cover: tuple[float, float] = (0.0, 0.8)
    shadows: bool = True
    exposure_difference: float = 0.08  # largest relative gain difference between the cameras
    white_balance_difference: float = 0.04  # largest relative per-channel gain difference
    noise_sigma: float = 2.0  # sensor noise, grey levels (0..255)
    blur_sigma: float = 0.6  # optical blur, px
    jpeg_quality: int = 92  # 0 = no compression artefacts

    def __post_init__(self) -> None:
        try:
            w, h = (int(v) for v in self.image_size)
        except (TypeError, ValueError):
            raise ParameterError(
                f"image_size = {self.image_size!r}: expected (width, height)"
            ) from None
        if not (32 <= w <= 8192 and 32 <= h <= 8192):
            raise ParameterError(
                f"image_size = {self.image_size!r}: width and height must lie within [32, 8192] px"
            )
        object.__setattr__(self, "image_size", (w, h))
        for name in ("focal_px", "cx", "cy"):
            value = getattr(self, name)
            if value is not None and not (isinstance(value, (int, float)) and math.isfinite(value)):
                raise ParameterError(f"{name} = {value!r}: must be a finite number")
        if self.focal_px is not None and self.focal_px <= 0:
            raise ParameterError(f"focal_px = {self.focal_px!r}: must be positive")
        if not (
            isinstance(self.baseline_mm, (int, float))
            and math.isfinite(self.baseline_mm)
            and self.baseline_mm > 0
        ):
            raise ParameterError(
                f"baseline_mm = {self.baseline_mm!r}: must be a positive length in mm"
            )
        lo, hi = _range("line_count", self.line_count, 0, MAX_LINES)
        if lo != int(lo) or hi != int(hi):
            raise ParameterError(f"line_count = {self.line_count!r}: must be whole numbers")
        if hi > MAX_LINES:
            raise ParameterError(f"line_count = {self.line_count!r}: at most {MAX_LINES} lines")
        object.__setattr__(self, "line_count", (int(lo), int(hi)))
        d = self.line_diameter_mm
        try:
            bad = any(float(v) <= 0 for v in d)
        except (TypeError, ValueError):
            bad = False
        if bad:
            raise ParameterError(f"line_diameter_mm = {d!r}: a diameter must be positive")
        object.__setattr__(
            self, "line_diameter_mm", _range("line_diameter_mm", d, 0.1, 500.0, True)
        )
        object.__setattr__(
            self,
            "line_distance_mm",
            _range("line_distance_mm", self.line_distance_mm, 100.0, 100000.0, True),
        )
        if self.view not in VIEWS:
            raise ParameterError(f"view = {self.view!r}: must be one of {', '.join(VIEWS)}")
        if self.clutter not in CLUTTERS:
            raise ParameterError(
                f"clutter = {self.clutter!r}: must be one of {', '.join(CLUTTERS)}"
            )
        lo, hi = _range("trees", self.trees, 0, 12)
        object.__setattr__(self, "trees", (int(lo), int(hi)))
        for name in (
            "wall_probability",
            "fence_probability",
            "pole_probability",
            "exposure_difference",
            "white_balance_difference",
        ):
            value = getattr(self, name)
            if not (isinstance(value, (int, float)) and 0.0 <= value <= 1.0):
                raise ParameterError(f"{name} = {value!r}: must lie within [0, 1]")
        object.__setattr__(self, "cloud_cover", _range("cloud_cover", self.cloud_cover, 0.0, 1.0))
        if not (isinstance(self.noise_sigma, (int, float)) and 0.0 <= self.noise_sigma <= 50.0):
            raise ParameterError(
                f"noise_sigma = {self.noise_sigma!r}: must lie within [0, 50] grey levels"
            )
        if not (isinstance(self.blur_sigma, (int, float)) and 0.0 <= self.blur_sigma <= 10.0):
            raise ParameterError(f"blur_sigma = {self.blur_sigma!r}: must lie within [0, 10] px")
        if not (
            isinstance(self.jpeg_quality, int)
            and (self.jpeg_quality == 0 or 10 <= self.jpeg_quality <= 100)
        ):
            raise ParameterError(
                f"jpeg_quality = {self.jpeg_quality!r}: 0 (off) or within [10, 100]"
            )

    # -- the rig -----------------------------------------------------------------------
    @property
    def focal(self) -> float:
        """Focal length in px (TABLE 7's 491.25 scaled to the width unless given)."""
        return (
            float(self.focal_px)
            if self.focal_px is not None
            else DEFAULT_FOCAL_PX * self.image_size[0] / DEFAULT_SIZE[0]
        )

    @property
    def principal_point(self) -> tuple[float, float]:
        w, h = self.image_size
        cx = float(self.cx) if self.cx is not None else DEFAULT_CX * w / DEFAULT_SIZE[0]
        cy = float(self.cy) if self.cy is not None else DEFAULT_CY * h / DEFAULT_SIZE[1]
        return cx, cy

    def to_dict(self) -> dict:
        """JSON-able form (tuples as lists)."""
        return {
            f.name: (list(v) if isinstance(v, tuple) else v)
            for f in dataclasses.fields(self)
            for v in [getattr(self, f.name)]
        }
