"""Small stereo test footage with known offset, clock drift and dropped frames (for the sync tests).

A smooth colour texture pans at a varying speed (so motion energy has structure)
with a bright disc and the stream's frame number drawn on it. The right view is
the same scene shifted by a disparity. Right "slot" ``s`` is exposed at left time
``(s - offset) / clock_ratio`` (in left frame periods); dropped slots are left
out of the right file, so the truth is the left frame nearest in time to each
right frame.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from pathlib import Path

import cv2
import numpy as np


@dataclass(frozen=True)
class FootageTruth:
    left: Path
    right: Path
    left_count: int
    right_to_left: (
        np.ndarray
    )  # (N_R,) matching left frame of every right frame (may be outside 0..N_L-1)
    right_drops: tuple[tuple[int, int], ...]  # (right frame after which the gap is, frames missing)
    left_drops: tuple[tuple[int, int], ...]
    offset: int
    clock_ratio: float

    def left_to_right(self) -> dict[int, int]:
        """True right match of each left frame that has one."""
        out: dict[int, int] = {}
        for j, i in enumerate(self.right_to_left):
            if 0 <= i < self.left_count:
                out.setdefault(int(i), j)
        return out


def _texture(width: int, height: int, seed: int) -> np.ndarray:
    rng = np.random.default_rng(seed)
    noise = rng.normal(0.0, 1.0, (height, width, 3)).astype(np.float32)
    smooth = cv2.GaussianBlur(noise, (0, 0), 5.0)
    smooth = (smooth - smooth.min()) / (smooth.max() - smooth.min())
    return (smooth * 220 + 20).astype(np.uint8)


_PERIODS = (41.3, 23.7, 13.1, 67.9, 9.3)
_AMPLITUDES = (1.6, 1.1, 0.8, 1.4, 0.5)
_PHASES = (0.3, 2.1, 4.0, 1.2, 5.5)


def pan_position(t: float) -> float:
    """Horizontal pan in pixels at time t (left frame periods); speed 5 px/frame +- incommensurate
    sines."""
    x = 5.0 * t
    for period, amplitude, phase in zip(_PERIODS, _AMPLITUDES, _PHASES, strict=True):
        w = 2 * math.pi / period
        x -= amplitude / w * math.cos(w * t + phase)
    return x


def render(
    texture: np.ndarray,
    t: float,
    size: tuple[int, int],
    disparity: float,
    label: int,
    gain: float = 1.0,
) -> np.ndarray:
    """The scene at time ``t`` as seen by one camera (BGR for the video writer)."""
    w, h = size
    x = pan_position(t) + 32 + disparity
    m = np.float32([[1, 0, -x], [0, 1, 0]])
    img = cv2.warpAffine(texture, m, (w, h), flags=cv2.INTER_LINEAR, borderMode=cv2.BORDER_WRAP)
    cx = int(w / 2 + 0.35 * w * math.sin(t / 9.0)) - int(disparity)
    cy = int(h / 2 + 0.3 * h * math.sin(t / 5.0))
    cv2.circle(img, (cx, cy), max(4, h // 10), (255, 255, 255), -1)
    cv2.putText(img, str(label), (6, 22), cv2.FONT_HERSHEY_SIMPLEX, 0.6, (0, 0, 0), 2)
    if gain != 1.0:
        img = np.clip(img.astype(np.float32) * gain, 0, 255).astype(np.uint8)
    return img


def write_test_footage(
    folder: Path,
    left_count: int = 250,
    offset: int = 7,
    clock_ratio: float = 1.0008,
    right_drops: tuple[tuple[int, int], ...] = ((60, 1), (131, 2), (197, 1)),
    left_drops: tuple[tuple[int, int], ...] = (),
    left_jolted: tuple[int, int] = (0, 0),
    right_jolted: tuple[int, int] = (0, 0),
    size: tuple[int, int] = (320, 180),
    fourcc: str = "MJPG",
    ext: str = "avi",
    fps: float = 25.0,
    seed: int = 0,
) -> FootageTruth:
    """Write ``left.<ext>`` and ``right.<ext>`` into ``folder`` and return the truth.

    ``right_drops`` are ``(slot, n)``: ``n`` slots starting at ``slot`` of the right camera are
    not recorded; likewise ``left_drops`` for the left camera (left slot = left time).
    ``left_jolted`` is ``(slot, n)``: in ``n`` left slots from ``slot`` the left camera alone is
    jolted (its mount knocked: the view moves 8 % of the height up and down, alternately), so
    its image shifts there are unlike the right stream's at any moment. ``right_jolted`` likewise
    for the right camera (right slots).
    """
    folder.mkdir(parents=True, exist_ok=True)
    texture = _texture(int(6 * left_count) + size[0], size[1], seed)
    dropped_right = {s for start, n in right_drops for s in range(start, start + n)}
    dropped_left = {s for start, n in left_drops for s in range(start, start + n)}
    right_count = left_count + offset
    left_path, right_path = folder / f"left.{ext}", folder / f"right.{ext}"
    code = cv2.VideoWriter_fourcc(*fourcc)
    lw = cv2.VideoWriter(str(left_path), code, fps, size)
    rw = cv2.VideoWriter(str(right_path), code, fps, size)
    assert lw.isOpened() and rw.isOpened(), "this OpenCV cannot write the test footage"
    left_slots = [s for s in range(left_count + len(dropped_left)) if s not in dropped_left][
        :left_count
    ]

    def jolt(img: np.ndarray, slot: int, jolted: tuple[int, int]) -> np.ndarray:
        if not jolted[0] <= slot < jolted[0] + jolted[1]:
            return img
        dy = 0.08 * size[1] * (1 if (slot - jolted[0]) % 2 else -1)
        m = np.float32([[1, 0, 0], [0, 1, dy]])
        return cv2.warpAffine(img, m, size, borderMode=cv2.BORDER_REFLECT)

    for i, slot in enumerate(left_slots):
        lw.write(jolt(render(texture, float(slot), size, 0.0, i), slot, left_jolted))
    right_slots = [s for s in range(right_count + len(dropped_right)) if s not in dropped_right]
    right_slots = right_slots[:right_count]
    slot_to_left_index = {slot: i for i, slot in enumerate(left_slots)}
    right_to_left = []
    for j, slot in enumerate(right_slots):
        t = (slot - offset) / clock_ratio
        rw.write(jolt(render(texture, t, size, 8.0, j, gain=0.93), slot, right_jolted))
        nearest = int(round(t))
        # the left frame exposed nearest in time (left drops shift left indices)
        right_to_left.append(slot_to_left_index.get(nearest, -(10**6)))
    lw.release()
    rw.release()

    def gaps(slots: list[int]) -> tuple[tuple[int, int], ...]:
        return tuple(
            (k, slots[k + 1] - slots[k] - 1)
            for k in range(len(slots) - 1)
            if slots[k + 1] - slots[k] > 1
        )

    return FootageTruth(
        left=left_path,
        right=right_path,
        left_count=left_count,
        right_to_left=np.asarray(right_to_left),
        right_drops=gaps(right_slots),
        left_drops=gaps(left_slots),
        offset=offset,
        clock_ratio=clock_ratio,
    )


def generator_truth(doc: dict) -> dict[int, int]:
    """Left frame -> its true right frame, from the generator's ``sync_truth.json``."""
    out: dict[int, int] = {}
    for item in doc["right"]:
        if item["left_frame"] is not None:
            out.setdefault(int(item["left_frame"]), int(item["frame"]))
    return out


def generated_case(
    seed: int, size: tuple[int, int] = (320, 180), frames: int = 300, moving: bool | None = None
):
    """A random case of the generator (pipeline/synthetic/footage.py) within the sync targets.

    Offset -30..+30 frames, clock drift up to 1 part in 1000 either way, 0-5 drops of
    1-3 frames in each stream; a still scene (the rig only shakes) for even seeds and
    a moving one (1.5 m/s along the lines) for odd ones unless ``moving`` says. The
    shake is 0.1 degrees at 1920 px wide, scaled so that it moves small test frames
    by as many pixels per frame as it moves 1080p ones by 1920 / width.
    """
    from pipeline.synthetic.footage import FootageConfig

    rng = np.random.default_rng(np.random.SeedSequence([int(seed), 0x5EC]))
    moving = bool(seed % 2) if moving is None else moving
    return FootageConfig(
        image_size=size,
        duration_s=frames / 25.0,
        offset_frames=int(rng.integers(-30, 31)),
        clock_ratio=float(1.0 + rng.uniform(-1e-3, 1e-3)),
        drops=int(rng.integers(0, 6)),
        left_drops=int(rng.integers(0, 6)),
        drop_length=(1, 3),
        speed_mm_s=1500.0 if moving else 0.0,
        shake_deg=0.1 * 1920 / size[0],
        trees=(0, 2),
    )


def write_generated(folder: Path, seed: int, **kwargs) -> dict:
    """Render :func:`generated_case` ``seed`` into ``folder``; returns the truth document."""
    from pipeline.synthetic.footage import write_footage
    from pipeline.synthetic.rig import RawRig

    config = generated_case(seed, **kwargs)
    return write_footage(folder, RawRig.default(config.image_size), config, seed=seed)
