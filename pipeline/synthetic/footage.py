"""Unsynchronised stereo footage through the raw rig, with a chronometer filmed in both views (3.1).

The rig moves along the lines (``speed_mm_s``; 0: a still scene) and shakes a
little (both cameras alike). The left camera is the reference clock: its slot
``i`` is exposed at ``i / fps``. The right camera starts ``offset`` frames
early (late when negative) and its clock runs ``clock_ratio`` times faster, so
its slots satisfy ``c_R = offset + clock_ratio * c_L`` on drop-corrected clocks
(``annotations/sync_model.py``); some slots of either camera are dropped, as the
method's camera did (``drops`` right, ``left_drops`` left). A chronometer held in front
of the rig shows each frame's exposure time in milliseconds, as the
authors filmed one to check their sync. The truth lists, for every right
frame, the left frame exposed nearest in time.
"""

from __future__ import annotations

import math
import threading
from concurrent.futures import ThreadPoolExecutor
from dataclasses import dataclass
from pathlib import Path

import cv2
import numpy as np
from scipy import ndimage

from ..calibration_io import save_calibration
from ..errors import InputError, ParameterError
from ..fileio import atomic_write_json
from ..progress import report
from .config import SceneConfig
from .render import Hits, Rect
from .rig import DistortedView, RawRig
from .scene import build_scene
from .sensor import CameraResponse, photograph, rgb
from .textures import shade

SYNC_TRUTH_FORMAT = "catenary.sync-truth"
CODECS = {"MJPG": ".avi", "FFV1": ".avi"}
FOOTAGE_CALIBRATION = "calibration.yml"


@dataclass(frozen=True)
class FootageConfig:
    """What the two streams show and how they go out of step."""

    image_size: tuple[int, int] = (960, 540)
    duration_s: float = 10.0
    fps: float = 25.0
    offset_frames: int = 7  # right slots before the left stream's first frame (negative: after it)
    clock_ratio: float = 1.0008  # right slots per left frame
    drops: int = 3  # dropped runs in the right stream
    drop_length: tuple[int, int] = (1, 2)
    left_drops: int = 0  # dropped runs in the left stream
    speed_mm_s: float = 350.0  # the rig's motion along the lines
    # the rig's random shake (rotation s.d. per axis, smoothed over ~3 frames), both cameras alike
    shake_deg: float = 0.1
    codec: str = (
        "MJPG"  # MJPG (small, lossy) or FFV1 (lossless); both .avi, read back frame-exactly
    )
    trees: tuple[int, int] = (0, 2)

    def __post_init__(self) -> None:
        w, h = self.image_size
        if not (64 <= w <= 4096 and 64 <= h <= 4096):
            raise ParameterError(
                f"image_size = {self.image_size!r}: width and height must lie within [64, 4096]"
            )
        if not (0.2 <= self.duration_s <= 600):
            raise ParameterError(f"duration_s = {self.duration_s!r}: must lie within [0.2, 600] s")
        if not (1 <= self.fps <= 240):
            raise ParameterError(f"fps = {self.fps!r}: must lie within [1, 240]")
        limit = self.frame_count // 2 - 1
        if not (isinstance(self.offset_frames, int) and abs(self.offset_frames) <= limit):
            raise ParameterError(
                f"offset_frames = {self.offset_frames!r}: must be a whole number within "
                f"[{-limit}, {limit}]"
            )
        if not (0.9 <= self.clock_ratio <= 1.1):
            raise ParameterError(f"clock_ratio = {self.clock_ratio!r}: must lie within [0.9, 1.1]")
        lo, hi = self.drop_length
        if not (isinstance(self.drops, int) and self.drops >= 0 and 1 <= lo <= hi <= 10):
            raise ParameterError(
                f"drops = {self.drops!r}, drop_length = {self.drop_length!r}: "
                "need drops >= 0 and 1 <= min <= max <= 10"
            )
        if not (isinstance(self.left_drops, int) and self.left_drops >= 0):
            raise ParameterError(f"left_drops = {self.left_drops!r}: must be a whole number >= 0")
        for name in ("drops", "left_drops"):
            if getattr(self, name) * (hi + 8) > self.frame_count:
                raise ParameterError(
                    f"{name} = {getattr(self, name)!r}: too many for {self.frame_count} frames"
                )
        if not (0.0 <= self.speed_mm_s <= 20000.0):
            raise ParameterError(
                f"speed_mm_s = {self.speed_mm_s!r}: must lie within [0, 20000] mm/s"
            )
        if not (0.0 <= self.shake_deg <= 5.0):
            raise ParameterError(f"shake_deg = {self.shake_deg!r}: must lie within [0, 5] degrees")
        if self.codec not in CODECS:
            raise ParameterError(f"codec = {self.codec!r}: must be one of {', '.join(CODECS)}")

    @property
    def frame_count(self) -> int:
        return int(round(self.duration_s * self.fps))


@dataclass(frozen=True)
class SyncTruth:
    """Slot of every frame, the left frame each right frame matches (None: outside the left stream
    or dropped) and the times."""

    right_slots: tuple[int, ...]
    right_to_left: tuple[int | None, ...]
    left_times: tuple[float, ...]  # s, what the chronometer shows
    right_times: tuple[float, ...]
    dropped_slots: tuple[int, ...]
    left_slots: tuple[int, ...] = ()
    left_dropped_slots: tuple[int, ...] = ()

    def to_dict(self, config: FootageConfig, chronometer_start: float) -> dict:
        def runs(dropped, slots, key):
            out: list[dict[str, int]] = []
            for s in dropped:
                if out and out[-1]["first_slot"] + out[-1]["length"] == s:
                    out[-1]["length"] += 1
                else:
                    out.append(
                        {key: int(np.searchsorted(slots, s)) - 1, "first_slot": int(s), "length": 1}
                    )
            return out

        drops = runs(self.dropped_slots, self.right_slots, "after_right_frame")
        left_drops = runs(self.left_dropped_slots, self.left_slots, "after_left_frame")
        return {
            "format": SYNC_TRUTH_FORMAT,
            "version": 1,
            "fps": config.fps,
            "model": "c_R = offset + clock_ratio * c_L on drop-corrected clocks; left frame i "
            "exposed at i / fps, right slot s at (s - offset) / (clock_ratio * fps)",
            "offset_frames": config.offset_frames,
            "clock_ratio": config.clock_ratio,
            "left_frames": len(self.left_times),
            "right_frames": len(self.right_slots),
            "chronometer_start_s": chronometer_start,
            "drops": drops,
            "left_drops": left_drops,
            "left": [{"frame": i, "time_s": t} for i, t in enumerate(self.left_times)],
            "right": [
                {"frame": j, "slot": int(s), "time_s": t, "left_frame": m}
                for j, (s, t, m) in enumerate(
                    zip(self.right_slots, self.right_times, self.right_to_left, strict=True)
                )
            ],
        }


def sync_schedule(
    config: FootageConfig, rng: np.random.Generator, chronometer_start: float
) -> SyncTruth:
    """Which right slots are written, what each frame's exposure time is and which left frame it
    matches."""
    n = config.frame_count

    def dropped_slots(count: int) -> list[int]:
        """Runs of dropped slots, well apart and away from the ends."""
        dropped: list[int] = []
        if count:
            cuts = np.sort(rng.choice(np.arange(1, count * 4 + 1), count, replace=False))
            starts = (10 + cuts * (n - 20) // (count * 4 + 1)).astype(int)
            for s in starts:
                length = int(rng.integers(config.drop_length[0], config.drop_length[1] + 1))
                dropped.extend(range(int(s), int(s) + length))
        return dropped

    dropped = dropped_slots(config.drops)
    left_dropped = dropped_slots(config.left_drops)
    kept = np.setdiff1d(np.arange(n), dropped)
    left_kept = np.setdiff1d(np.arange(n), left_dropped)
    left_index = {int(s): k for k, s in enumerate(left_kept)}
    left_times = chronometer_start + left_kept / config.fps
    right_exposure = (kept - config.offset_frames) / config.clock_ratio  # in left frame periods
    right_times = chronometer_start + right_exposure / config.fps
    match = np.rint(right_exposure).astype(int)
    right_to_left = tuple(left_index.get(int(m)) for m in match)
    ms = lambda v: tuple(round(float(x), 6) for x in v)  # noqa: E731
    return SyncTruth(
        tuple(int(s) for s in kept),
        right_to_left,
        ms(left_times),
        ms(right_times),
        tuple(int(s) for s in dropped),
        tuple(int(s) for s in left_kept),
        tuple(int(s) for s in left_dropped),
    )


def _chronometer_texture(seconds: float, size=(480, 150)) -> np.ndarray:
    """An LED stopwatch face showing ``seconds`` to the millisecond (linear RGB float32)."""
    w, h = size
    img = np.full((h, w, 3), 12, np.uint8)
    cv2.rectangle(img, (4, 4), (w - 5, h - 5), (70, 70, 75), 3)
    ms = int(round(seconds * 1000.0))
    text = f"{ms // 60000:02d}:{(ms // 1000) % 60:02d}.{ms % 1000:03d}"
    scale = 2.1 * w / 480
    (tw, th), _ = cv2.getTextSize(text, cv2.FONT_HERSHEY_DUPLEX, scale, 4)
    cv2.putText(
        img,
        text,
        ((w - tw) // 2, (h + th) // 2),
        cv2.FONT_HERSHEY_DUPLEX,
        scale,
        (255, 60, 40),
        4,
        cv2.LINE_AA,
    )
    return ((img.astype(np.float32) / 255.0) ** 2.2).astype(np.float32)


class _Chronometer:
    """A stopwatch display held by the rig 0.45 m ahead, in the lower middle of both views."""

    def __init__(self, light, width_mm: float = 120.0):
        self.light = light
        th, tw = _chronometer_texture(0.0).shape[:2]
        self.width = width_mm
        self.height = width_mm * th / tw

    def rect(self, R_rig: np.ndarray, C_rig: np.ndarray, baseline: float, shown: float) -> Rect:
        """The display showing ``shown`` seconds, for a rig pose (left camera rotation
        world->camera, centre)."""
        texture = _chronometer_texture(shown)
        th, tw = texture.shape[:2]

        def shader(hits: Hits, colour, object_id) -> np.ndarray:
            x = (hits.texcoord[:, 0] / self.width * tw).astype(np.float32).reshape(-1, 1)
            # v runs up the rectangle, the bitmap's rows run down
            y = ((1.0 - hits.texcoord[:, 1] / self.height) * th).astype(np.float32).reshape(-1, 1)
            emitted = cv2.remap(
                texture, x, y, cv2.INTER_LINEAR, borderMode=cv2.BORDER_REPLICATE
            ).reshape(-1, 3)
            return (emitted * 1.4 + shade(hits, np.full((len(x), 3), 0.05), self.light)).astype(
                np.float32
            )

        centre_rig = np.array(
            [baseline / 2.0, 95.0, 450.0]
        )  # between the cameras, below their axes
        origin_rig = centre_rig - np.array([self.width / 2, -self.height / 2, 0.0])
        to_world = R_rig.T
        return Rect(
            C_rig + to_world @ origin_rig,
            to_world @ np.array([1.0, 0, 0]),
            to_world @ np.array([0, -1.0, 0]),
            self.width,
            self.height,
            99,
            shader,
        )


class _Shake:
    """The rig's hand-held shake: seeded white noise per frame period, smoothed over a few frames.

    It is a function of time, so both cameras (and either stream's exposure
    times) see the same shake; its changing speed gives the streams' motion
    energy the structure that carries their timing (3.1), while a dropped
    frame still shows as about twice a frame's motion.
    """

    SMOOTHING_FRAMES = 3.0  # s.d. of the Gaussian that smooths the per-frame noise

    def __init__(self, rng: np.random.Generator, config: FootageConfig):
        period = 1.0 / config.fps
        self.times = np.arange(-2.0, config.duration_s + 2.0 + period, period)
        noise = ndimage.gaussian_filter1d(
            rng.normal(0.0, 1.0, (len(self.times), 3)), self.SMOOTHING_FRAMES, axis=0
        )
        noise /= max(float(noise.std()), 1e-12)
        self.angles = np.radians(config.shake_deg * noise)

    def __call__(self, t: float) -> np.ndarray:
        return np.array([np.interp(t, self.times, self.angles[:, k]) for k in range(3)])


def _rig_pose(t: float, direction: np.ndarray, speed: float, phase: np.ndarray, shake: _Shake):
    """Left camera rotation (world->camera) and centre at time t: steady motion, a slow sway and the
    shake."""
    C = direction * speed * t + 12.0 * np.array(
        [math.sin(0.9 * t + phase[0]), math.sin(1.3 * t + phase[1]), 0.0]
    )
    angles = np.radians(
        [
            0.4 * math.sin(0.7 * t + phase[2]),
            0.5 * math.sin(0.5 * t + phase[3]),
            0.3 * math.sin(0.8 * t + phase[4]),
        ]
    ) + shake(t)
    return cv2.Rodrigues(angles)[0], C


def _writer(path: Path, codec: str, fps: float, size: tuple[int, int]) -> cv2.VideoWriter:
    writer = cv2.VideoWriter(str(path), cv2.VideoWriter.fourcc(*codec), float(fps), tuple(size))
    if not writer.isOpened():
        raise InputError(
            f"{path}: cannot write {codec} video here (folder not writable or codec missing)"
        )
    return writer


def write_footage(
    folder: str | Path,
    rig: RawRig,
    config: FootageConfig = FootageConfig(),
    seed: int = 0,
    progress=None,
    cancel=None,
) -> dict:
    """Render and write ``left.avi``, ``right.avi``, ``sync_truth.json`` and ``calibration.yml``
    into ``folder``.

    ``calibration.yml`` is the raw rig's true calibration at the footage's size
    (:meth:`RawRig.calibration`): what rectifies these frames.

    Videos are written to temporary names and renamed when complete, so a
    cancelled or failed run leaves no half file under the final name.
    Returns the truth document.
    """
    folder = Path(folder)
    folder.mkdir(parents=True, exist_ok=True)
    rig = rig.scaled(config.image_size)
    rng = np.random.default_rng(np.random.SeedSequence([int(seed), 0xF007]))
    fx = rig.K1[0, 0]
    scene_config = SceneConfig(
        image_size=config.image_size,
        focal_px=fx,
        cx=rig.K1[0, 2],
        cy=rig.K1[1, 2],
        baseline_mm=rig.baseline,
        line_count=(2, 4),
        trees=config.trees,
        view=str(rng.choice(["oblique", "horizontal", "below"])),
        jpeg_quality=0,
        exposure_difference=0.0,
        white_balance_difference=0.0,
    )
    scene = build_scene(rng, scene_config)
    direction = (
        np.array(scene.description["lines"][0]["direction"])
        if scene.description["lines"]
        else np.array([1.0, 0, 0])
    )
    phase = rng.uniform(0, 2 * math.pi, 5)
    shake = _Shake(np.random.default_rng(np.random.SeedSequence([int(seed), 0xF007, 2])), config)
    chronometer = _Chronometer(scene.light)
    start = float(rng.uniform(5.0, 3000.0))
    truth = sync_schedule(config, rng, start)
    # an ideal canvas of about the raw image's pixel count: the barrel lens squeezes its margins
    # anyway
    views = {v: DistortedView(rig, v, scale=0.85) for v in ("left", "right")}
    ext = CODECS[config.codec]
    tmp = {v: folder / f".{v}.partial{ext}" for v in views}
    final = {v: folder / f"{v}{ext}" for v in views}
    times = {"left": truth.left_times, "right": truth.right_times}

    def radiance(view: str, shown: float) -> np.ndarray:
        """The raw camera's image of the scene at the moment the chronometer shows ``shown``."""
        R_rig, C_rig = _rig_pose(shown - start, direction, config.speed_mm_s, phase, shake)
        Rv, Cv = rig.camera_pose(view)
        camera = views[view].ideal_camera(Rv @ R_rig, C_rig + R_rig.T @ Cv)
        frame = scene.render(camera, extra=[chronometer.rect(R_rig, C_rig, rig.baseline, shown)])
        return views[view].distort(frame.colour)

    first = radiance("left", truth.left_times[0])
    lum = first[::4, ::4] @ np.array([0.2126, 0.7152, 0.0722], np.float32)
    exposure = 0.85 / max(float(np.percentile(lum, 96)), 1e-3)
    responses = {
        "left": CameraResponse(exposure=exposure, blur_sigma=0.5, noise_sigma=2.0, jpeg_quality=0),
        "right": CameraResponse(
            exposure=exposure * float(rng.uniform(0.92, 1.08)),
            white_balance=rgb(1 + rng.uniform(-0.04, 0.04, 3)),
            blur_sigma=0.6,
            noise_sigma=2.2,
            jpeg_quality=0,
        ),
    }
    total = len(times["left"]) + len(times["right"])
    done = [0]
    lock = threading.Lock()

    def stream(view: str) -> None:
        """Render and write one stream (the two run on their own threads)."""
        noise_rng = np.random.default_rng(
            np.random.SeedSequence([int(seed), 0xF007, 1 if view == "right" else 0])
        )
        writer = _writer(tmp[view], config.codec, config.fps, config.image_size)
        try:
            for shown in times[view]:
                with lock:
                    report(progress, done[0] / total, f"{view} frame {done[0] + 1}/{total}", cancel)
                rgb = photograph(radiance(view, shown), responses[view], noise_rng)
                writer.write(cv2.cvtColor(rgb, cv2.COLOR_RGB2BGR))
                with lock:
                    done[0] += 1
        finally:
            writer.release()

    try:
        with ThreadPoolExecutor(max_workers=2) as pool:
            for job in [pool.submit(stream, v) for v in views]:
                job.result()
        for v in views:
            tmp[v].replace(final[v])
    finally:
        for p in tmp.values():
            if p.exists():
                p.unlink()
    document = truth.to_dict(config, start)
    document["rig"] = rig.to_dict()
    document["codec"] = config.codec
    save_calibration(rig.calibration(), folder / FOOTAGE_CALIBRATION)
    document["files"] = {
        "left": final["left"].name,
        "right": final["right"].name,
        "calibration": FOOTAGE_CALIBRATION,
    }
    atomic_write_json(folder / "sync_truth.json", document)
    report(progress, 1.0, "footage written", cancel)
    return document


def read_frames(path: str | Path) -> list[np.ndarray]:
    """Every frame of a video, in order, as RGB (for checks and tests)."""
    capture = cv2.VideoCapture(str(path))
    if not capture.isOpened():
        raise InputError(f"{path}: not a readable video")
    frames = []
    while True:
        ok, frame = capture.read()
        if not ok:
            break
        frames.append(cv2.cvtColor(frame, cv2.COLOR_BGR2RGB))
    capture.release()
    return frames
