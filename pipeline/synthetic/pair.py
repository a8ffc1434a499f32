"""One rectified synthetic stereo pair with exact ground truth (the unit the detector is scored
on)."""

from __future__ import annotations

import dataclasses
import time
from concurrent.futures import ThreadPoolExecutor
from dataclasses import dataclass

import numpy as np

from ..calibration import StereoCalibration
from ..lines import frozen_array
from ..progress import report
from .config import SceneConfig
from .scene import build_scene
from .sensor import CameraResponse, photograph, rgb

FORMAT = "catenary.synthetic-scene"
VERSION = 1


@dataclass(frozen=True)
class SyntheticLine:
    """One energy line: its 3D polyline in the left camera's frame (mm) and where the views see it.

    ``visibility`` / ``visibility_right`` flag the vertices seen unoccluded
    inside the left / right image; ``points_left`` are their projections
    (x, y) and ``diameter_px`` the projected diameter ``f * diameter / Z``.
    """

    id: int
    polyline: np.ndarray  # (N, 3) mm, left camera: x right, y down, z forward
    diameter: float  # mm
    visibility: np.ndarray  # (N,) bool, left view
    visibility_right: np.ndarray  # (N,) bool
    points_left: np.ndarray  # (N, 2) px
    diameter_px: np.ndarray  # (N,) px, left view

    def __post_init__(self) -> None:
        object.__setattr__(self, "polyline", frozen_array(self.polyline, np.float64).reshape(-1, 3))
        for name in ("visibility", "visibility_right"):
            object.__setattr__(self, name, frozen_array(getattr(self, name), bool).reshape(-1))
        object.__setattr__(
            self, "points_left", frozen_array(self.points_left, np.float64).reshape(-1, 2)
        )
        object.__setattr__(
            self, "diameter_px", frozen_array(self.diameter_px, np.float64).reshape(-1)
        )

    def visible_runs(self) -> list[np.ndarray]:
        """Index arrays of the maximal runs of consecutive vertices visible in the left view."""
        idx = np.flatnonzero(self.visibility)
        if not len(idx):
            return []
        breaks = np.flatnonzero(np.diff(idx) > 1) + 1
        return [run for run in np.split(idx, breaks) if len(run) >= 2]


@dataclass(frozen=True)
class SyntheticPair:
    """A rectified pair (left reference) and its truth; depth in mm, inf where the sky is seen."""

    left_rgb: np.ndarray
    right_rgb: np.ndarray
    calibration: StereoCalibration
    instance_mask_left: np.ndarray  # uint16, 0 background, k = energy line k
    instance_mask_right: np.ndarray
    disparity_left: np.ndarray  # float32 px, f * B / Z, 0 for the sky
    depth_left: np.ndarray  # float32 mm, inf for the sky
    depth_right: np.ndarray
    lines: tuple[SyntheticLine, ...]
    scene: dict  # JSON-able description
    render_seconds: float = 0.0

    def __post_init__(self) -> None:
        for name in (
            "left_rgb",
            "right_rgb",
            "instance_mask_left",
            "instance_mask_right",
            "disparity_left",
            "depth_left",
            "depth_right",
        ):
            object.__setattr__(self, name, frozen_array(getattr(self, name)))

    @property
    def disparity_right(self) -> np.ndarray:
        """Disparity of the right view's pixels (its match is at x + d in the left)."""
        with np.errstate(divide="ignore"):
            return (
                self.calibration.focal_px * self.calibration.baseline / self.depth_right
            ).astype(np.float32)


def _responses(
    rng: np.random.Generator, config: SceneConfig, radiance: np.ndarray
) -> tuple[CameraResponse, CameraResponse]:
    """Auto exposure on the left view, then the right camera's own exposure and white balance."""
    lum = radiance[::4, ::4] @ np.array([0.2126, 0.7152, 0.0722], np.float32)
    key = float(np.percentile(lum, 96)) if lum.size else 1.0
    exposure = 0.85 / max(key, 1e-3) * rng.uniform(0.85, 1.12)
    wb = 1.0 + rng.uniform(-0.03, 0.03, 3)
    ed, wd = config.exposure_difference, config.white_balance_difference
    left = CameraResponse(
        exposure=float(exposure),
        white_balance=rgb(wb),
        blur_sigma=config.blur_sigma,
        noise_sigma=config.noise_sigma,
        jpeg_quality=config.jpeg_quality,
    )
    right = dataclasses.replace(
        left,
        exposure=float(exposure * (1.0 + rng.uniform(-ed, ed))),
        white_balance=rgb(v * (1.0 + rng.uniform(-wd, wd)) for v in wb),
    )
    return left, right


def _visibility(
    points: np.ndarray, radius: float, cam, depth: np.ndarray, instance: np.ndarray, k: int
):
    uv, z = cam.project(points)
    h, w = depth.shape
    x = np.rint(uv[:, 0])
    y = np.rint(uv[:, 1])
    inside = (z > 0) & np.isfinite(x) & (x >= 0) & (x < w) & (y >= 0) & (y < h)
    xi, yi = np.where(inside, x, 0).astype(int), np.where(inside, y, 0).astype(int)
    tol = 2 * radius + 2 * np.maximum(z, 1) / cam.focal
    seen = (instance[yi, xi] == k) | (depth[yi, xi] >= z - tol)
    return inside & seen, uv, z


def generate_pair(
    seed: int, config: SceneConfig = SceneConfig(), progress=None, cancel=None
) -> SyntheticPair:
    """Render one random rectified pair of an outdoor scene with energy lines, and its exact truth.

    The same ``seed`` and ``config`` give the same pair, bit for bit.
    """
    if not isinstance(seed, (int, np.integer)) or seed < 0:
        from ..errors import ParameterError

        raise ParameterError(f"seed = {seed!r}: must be a non-negative whole number")
    start = time.perf_counter()
    scene_seq, photo_seq, left_seq, right_seq = np.random.SeedSequence([int(seed), 0xCA7E]).spawn(4)
    scene_rng = np.random.default_rng(scene_seq)
    report(progress, 0.0, "building the scene", cancel)
    scene = build_scene(scene_rng, config)
    report(progress, 0.2, "rendering both views", cancel)
    # the views are independent: render them on two threads (numpy and OpenCV release the GIL)
    with ThreadPoolExecutor(max_workers=2) as pool:
        left, right = pool.map(scene.render, (scene.left, scene.right))
    report(progress, 0.9, "photographing", cancel)
    resp_l, resp_r = _responses(np.random.default_rng(photo_seq), config, left.colour)
    with ThreadPoolExecutor(max_workers=2) as pool:
        left_rgb, right_rgb = pool.map(
            photograph,
            (left.colour, right.colour),
            (resp_l, resp_r),
            (np.random.default_rng(left_seq), np.random.default_rng(right_seq)),
        )
    f, b = config.focal, config.baseline_mm
    cx, cy = config.principal_point
    calib = StereoCalibration.ideal(config.image_size, f, b, cx, cy, unit="mm")
    with np.errstate(divide="ignore"):
        disparity = np.where(np.isfinite(left.depth), f * b / left.depth, 0.0).astype(np.float32)
    lines = []
    for wire in scene.wires:
        vis_l, uv, z = _visibility(
            wire.points, wire.radius, scene.left, left.depth, left.instance, wire.instance
        )
        vis_r, _, _ = _visibility(
            wire.points, wire.radius, scene.right, right.depth, right.instance, wire.instance
        )
        with np.errstate(divide="ignore", invalid="ignore"):
            dpx = np.where(z > 0, f * 2 * wire.radius / z, 0.0)
        lines.append(
            SyntheticLine(wire.instance, wire.points, 2 * wire.radius, vis_l, vis_r, uv, dpx)
        )
    description = {
        "format": FORMAT,
        "version": VERSION,
        "seed": int(seed),
        "config": config.to_dict(),
        "rig": {
            "image_size": list(config.image_size),
            "focal_px": f,
            "baseline_mm": b,
            "cx": cx,
            "cy": cy,
            "unit": "mm",
            "rectified": True,
        },
        **_jsonable(scene.description),
        "wires": [
            {"id": w.instance, "material": s.kind}
            for w, s in zip(scene.wires, scene.wire_shaders, strict=True)
        ],
        "cameras": {"left": resp_l.to_dict(), "right": resp_r.to_dict()},
        "truth": {
            "depth": "camera z in mm of the surface seen at each pixel centre, inf for the sky",
            "disparity": "f * B / depth in px (0 for the sky); left x = right x + disparity",
            "instance": "k where energy line k is the nearest surface and passes within "
            "max(radius, 0.5 px) of the pixel centre",
        },
    }
    report(progress, 1.0, "pair rendered", cancel)
    return SyntheticPair(
        left_rgb=left_rgb,
        right_rgb=right_rgb,
        calibration=calib,
        instance_mask_left=left.instance,
        instance_mask_right=right.instance,
        disparity_left=disparity,
        depth_left=left.depth,
        depth_right=right.depth,
        lines=tuple(lines),
        scene=description,
        render_seconds=time.perf_counter() - start,
    )


def _jsonable(value):
    if isinstance(value, dict):
        return {str(k): _jsonable(v) for k, v in value.items()}
    if isinstance(value, (list, tuple)):
        return [_jsonable(v) for v in value]
    if isinstance(value, np.ndarray):
        return _jsonable(value.tolist())
    if isinstance(value, (np.floating, float)):
        return float(value)
    if isinstance(value, (np.integer,)):
        return int(value)
    if isinstance(value, (np.bool_,)):
        return bool(value)
    return value
