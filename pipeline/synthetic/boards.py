"""Chessboard pairs seen through the raw rig, for calibration (3.2.1.1).

Every raw pixel's ray (through the lens distortion, exactly: the inverse of
OpenCV's rational model) is intersected with the board's plane; the
checker is box-filtered by the pixel's footprint on the board, so corners
are sub-pixel exact before the sensor adds blur and noise.
"""

from __future__ import annotations

import math
from concurrent.futures import ThreadPoolExecutor
from dataclasses import dataclass
from pathlib import Path

import cv2
import numpy as np

from ..errors import ParameterError
from ..fileio import atomic_write_image, atomic_write_json
from ..progress import report
from .rig import DistortedView, RawRig
from .sensor import CameraResponse, photograph
from .textures import fractal_noise, pulse_cover, sample

BOARDS_FORMAT = "catenary.synthetic-boards"
MIN_SQUARE_PX = 24.0  # OpenCV's corner refiner looks 11 px either side of a corner


@dataclass(frozen=True)
class BoardConfig:
    """A printed chessboard and how the pairs show it; sizes in mm, angles in degrees."""

    image_size: tuple[int, int] = (1920, 1080)  # the raw rig's sensor read-out
    columns: int = 9  # inner corners per row
    rows: int = 6  # inner corners per column
    square_mm: float = 25.0
    pairs: int = 14
    board_fraction: tuple[float, float] = (0.35, 0.6)  # board width / image width
    max_tilt_deg: float = 35.0
    noise_sigma: float = 1.5
    blur_sigma: float = 0.8

    def __post_init__(self) -> None:
        w, h = self.image_size
        if not (
            isinstance(w, int) and isinstance(h, int) and 160 <= w <= 8192 and 120 <= h <= 8192
        ):
            raise ParameterError(
                f"image_size = {self.image_size!r}: width and height must be whole numbers "
                "within [160, 8192] x [120, 8192]"
            )
        for name in ("columns", "rows"):
            value = getattr(self, name)
            if not isinstance(value, int) or value < 3:
                raise ParameterError(
                    f"board {name} = {value!r}: inner corners must be a whole number >= 3"
                )
        if not (isinstance(self.square_mm, (int, float)) and self.square_mm > 0):
            raise ParameterError(
                f"square_mm = {self.square_mm!r}: a square's side must be positive (mm)"
            )
        if not (isinstance(self.pairs, int) and 1 <= self.pairs <= 200):
            raise ParameterError(f"pairs = {self.pairs!r}: must be a whole number within [1, 200]")
        lo, hi = self.board_fraction
        if not 0.05 <= lo <= hi <= 0.9:
            raise ParameterError(
                f"board_fraction = {self.board_fraction!r}: must satisfy 0.05 <= min <= max <= 0.9"
            )
        if not 0 <= self.max_tilt_deg <= 70:
            raise ParameterError(f"max_tilt_deg = {self.max_tilt_deg!r}: must lie within [0, 70]")
        if not 0 <= self.noise_sigma <= 50 or not 0 <= self.blur_sigma <= 10:
            raise ParameterError(
                f"noise_sigma = {self.noise_sigma!r} / blur_sigma "
                f"= {self.blur_sigma!r}: out of range"
            )

    @property
    def outline(self) -> np.ndarray:
        """Board corners (mm, board frame) of the printed area: squares plus a white margin."""
        s = self.square_mm
        m = 0.7 * s
        return np.array(
            [
                [-s - m, -s - m],
                [self.columns * s + m, -s - m],
                [self.columns * s + m, self.rows * s + m],
                [-s - m, self.rows * s + m],
            ]
        )


def _rotation(rx: float, ry: float, rz: float) -> np.ndarray:
    return cv2.Rodrigues(np.array([rx, ry, 0.0]))[0] @ cv2.Rodrigues(np.array([0.0, 0.0, rz]))[0]


def board_poses(
    rig: RawRig, config: BoardConfig, rng: np.random.Generator
) -> list[tuple[np.ndarray, np.ndarray]]:
    """Board rotations and origins (left camera frame, mm) with the whole board inside both images.

    Targets cycle over a 3x3 grid of image regions so corners and edges of
    the field, where distortion is strongest, are covered.
    """
    w, h = rig.image_size
    fx = rig.K1[0, 0]
    outline = config.outline
    board_w = outline[1, 0] - outline[0, 0]
    board_h = outline[2, 1] - outline[1, 1]
    centre = outline.mean(axis=0)
    inner = np.mgrid[0 : config.columns, 0 : config.rows].T.reshape(-1, 2) * config.square_mm
    poses = []
    for k in range(config.pairs):
        gx, gy = (k % 3), ((k // 3) % 3)
        for _ in range(400):
            frac = rng.uniform(*config.board_fraction)
            z = fx * board_w / (frac * w)
            # towards the cell's side of the image, as far as a board of this size allows
            tx = w / 2 + (gx - 1 + rng.uniform(-0.35, 0.35)) * (1 - frac) * w / 2
            hfrac = min(frac * board_h / board_w * w / h, 1.0)
            ty = h / 2 + (gy - 1 + rng.uniform(-0.35, 0.35)) * (1 - hfrac) * h / 2
            ray = np.linalg.inv(rig.K1) @ np.array([tx, ty, 1.0])
            tilt = math.radians(config.max_tilt_deg)
            # a board facing the camera (its z axis away from it), tilted and turned
            Rb = _rotation(
                rng.uniform(-tilt, tilt), rng.uniform(-tilt, tilt), rng.uniform(-0.45, 0.45)
            )
            origin = ray * z - Rb @ np.array([centre[0], centre[1], 0.0])
            # seen at most max_tilt obliquely: steeper boards foreshorten squares below the
            # corner refiner's window
            if abs(Rb[:, 2] @ ray) / np.linalg.norm(ray) < math.cos(tilt):
                continue
            corners = np.concatenate([outline, np.zeros((4, 1))], axis=1) @ Rb.T + origin
            grid = np.concatenate([inner, np.zeros((len(inner), 1))], axis=1) @ Rb.T + origin
            ok = True
            for view in ("left", "right"):
                K, D = rig.intrinsics(view)
                Rv, Cv = rig.camera_pose(view)
                pc = (corners - Cv) @ Rv.T
                if (pc[:, 2] < 50).any():
                    ok = False
                    break
                uv = cv2.projectPoints(pc, np.zeros(3), np.zeros(3), K, D)[0].reshape(-1, 2)
                if not (
                    (uv[:, 0] > 0.02 * w).all()
                    and (uv[:, 0] < 0.98 * w).all()
                    and (uv[:, 1] > 0.02 * h).all()
                    and (uv[:, 1] < 0.98 * h).all()
                ):
                    ok = False
                    break
                g = cv2.projectPoints((grid - Cv) @ Rv.T, np.zeros(3), np.zeros(3), K, D)[
                    0
                ].reshape(config.rows, config.columns, 2)
                step = min(
                    np.linalg.norm(np.diff(g, axis=0), axis=2).min(),
                    np.linalg.norm(np.diff(g, axis=1), axis=2).min(),
                )
                if step < MIN_SQUARE_PX:
                    ok = False
                    break
            if ok:
                poses.append((Rb, origin))
                break
        else:
            raise ParameterError(
                f"board_fraction = {config.board_fraction!r}: the board does not fit both images "
                "of this rig; use a smaller board fraction"
            )
    return poses


def render_board_view(
    view: DistortedView,
    Rv: np.ndarray,
    Cv: np.ndarray,
    Rb: np.ndarray,
    origin: np.ndarray,
    config: BoardConfig,
    backdrop: np.ndarray,
    light: tuple[float, float, float],
) -> np.ndarray:
    """Linear radiance (H, W, 3) of the board (and the wall behind it) seen by one raw camera."""
    h, w = view.normalised.shape[:2]
    rays = (
        np.concatenate([view.normalised, np.ones((h, w, 1))], axis=2) @ Rv
    )  # world directions (not unit)
    n = Rb[:, 2]
    t = ((origin - Cv) @ n) / (rays @ n)
    point = Cv + t[:, :, None] * rays
    rel = point - origin
    bx, by = rel @ Rb[:, 0], rel @ Rb[:, 1]
    # the pixel's footprint on the board, from the change of board coordinates between neighbours
    fx = np.abs(np.gradient(bx, axis=1)) + np.abs(np.gradient(bx, axis=0))
    fy = np.abs(np.gradient(by, axis=1)) + np.abs(np.gradient(by, axis=0))
    s = config.square_mm
    cu = pulse_cover(bx + s, 2 * s, s, fx)  # fraction in odd columns of squares
    cv = pulse_cover(by + s, 2 * s, s, fy)
    dark = cu * (1 - cv) + cv * (1 - cu)
    inside_sq = (bx > -s) & (bx < config.columns * s) & (by > -s) & (by < config.rows * s)
    lo, hi = config.outline[0], config.outline[2]
    on_board = (t > 0) & (bx > lo[0]) & (bx < hi[0]) & (by > lo[1]) & (by < hi[1])
    white, black = 0.82, 0.05
    albedo = np.where(inside_sq, white * (1 - dark) + black * dark, white)
    # light falls off across the board and the paper has a faint grain
    a, b, c = light
    shade = (1.0 + a * bx / (config.columns * s) + b * by / (config.rows * s)) * c
    grain = 1.0 + 0.015 * sample(backdrop, bx.ravel() / 2.0, by.ravel() / 2.0).reshape(h, w)
    board = (albedo * shade * grain).astype(np.float32)
    # behind the board: a plain wall, a function of direction (far away)
    dirs = rays / np.linalg.norm(rays, axis=2, keepdims=True)
    wall = 0.35 + 0.06 * sample(
        backdrop, dirs[:, :, 0].ravel() * 300.0, dirs[:, :, 1].ravel() * 300.0
    ).reshape(h, w)
    wall = wall * (1.0 - 0.15 * dirs[:, :, 1])
    grey = np.where(on_board, board, wall.astype(np.float32))
    return np.repeat(grey[:, :, None], 3, axis=2) * np.array([1.0, 0.97, 0.92], np.float32)


def render_boards(
    rig: RawRig, config: BoardConfig = BoardConfig(), seed: int = 0, progress=None, cancel=None
):
    """``config.pairs`` raw board pairs: list of (left_rgb, right_rgb, pose dict), at
    ``config.image_size``."""
    rig = rig.scaled(config.image_size)
    rng = np.random.default_rng(np.random.SeedSequence([int(seed), 0xB0A2D]))
    poses = board_poses(rig, config, rng)
    views = {v: DistortedView(rig, v) for v in ("left", "right")}
    backdrop = fractal_noise(rng, 256, 1.5)
    out = []
    for k, (Rb, origin) in enumerate(poses):
        report(progress, k / len(poses), f"board pair {k + 1}/{len(poses)}", cancel)
        light = (rng.uniform(-0.15, 0.15), rng.uniform(-0.15, 0.15), rng.uniform(0.85, 1.1))
        exposure = {"left": 1.0, "right": float(rng.uniform(0.93, 1.07))}

        def view_image(
            view: str, k=k, Rb=Rb, origin=origin, light=light, exposure=exposure
        ) -> np.ndarray:
            Rv, Cv = rig.camera_pose(view)
            radiance = render_board_view(views[view], Rv, Cv, Rb, origin, config, backdrop, light)
            resp = CameraResponse(
                exposure=exposure[view],
                blur_sigma=config.blur_sigma,
                noise_sigma=config.noise_sigma,
                jpeg_quality=0,
                vignetting=0.2,
            )
            noise = np.random.default_rng(
                np.random.SeedSequence([int(seed), 0xB0A2D, k, view == "right"])
            )
            return photograph(radiance, resp, noise)

        with ThreadPoolExecutor(max_workers=2) as pool:  # the views are independent
            left, right = pool.map(view_image, ("left", "right"))
        out.append((left, right, {"rotation": Rb.tolist(), "origin_mm": origin.tolist()}))
    report(progress, 1.0, "boards rendered", cancel)
    return out


def write_boards(
    folder: str | Path,
    rig: RawRig,
    config: BoardConfig = BoardConfig(),
    seed: int = 0,
    progress=None,
    cancel=None,
) -> list[tuple[Path, Path]]:
    """Write ``left01.png``/``right01.png``... and ``boards.json`` (board, rig truth, poses) into
    ``folder``."""
    folder = Path(folder)
    pairs = render_boards(rig, config, seed, progress, cancel)
    rig = rig.scaled(config.image_size)
    paths = []
    for k, (left, right, _) in enumerate(pairs, start=1):
        lp, rp = folder / f"left{k:02d}.png", folder / f"right{k:02d}.png"
        atomic_write_image(lp, left)
        atomic_write_image(rp, right)
        paths.append((lp, rp))
    atomic_write_json(
        folder / "boards.json",
        {
            "format": BOARDS_FORMAT,
            "version": 1,
            "seed": int(seed),
            "board": {
                "columns": config.columns,
                "rows": config.rows,
                "square_size": config.square_mm,
                "unit": "mm",
                "pattern": f"{config.columns}x{config.rows} inner corners",
            },
            "rig": rig.to_dict(),
            "pairs": [
                {"left": lp.name, "right": rp.name, **pose}
                for (lp, rp), (_, _, pose) in zip(paths, pairs, strict=True)
            ],
        },
    )
    return paths
