"""The whole method on one pair (3.2.1-3.2.7), and its monocular 2D part.

:func:`run_pipeline` chains the stages, times each one and returns every
stage result in a frozen :class:`PipelineResult`, so a review can follow a
line from the stage that found it to the stage that removed it
(:meth:`PipelineResult.stage_lines`). :func:`run_mono` runs the 2D part on
one image without rectification.
"""

from __future__ import annotations

import contextlib
import ctypes
import ctypes.util
import functools
import platform
import threading
import time
from dataclasses import dataclass, field

import numpy as np

from .calibration import StereoCalibration
from .depth import DepthEstimate, estimate_depth
from .detection_2d import Detection2D, detect_2d
from .duplicates import verify_single_image
from .errors import CatenaryError
from .feature_extraction import FeatureExtraction, extract_features
from .filtering_3d import Filtering3D, filter_3d
from .growing import Growing, grow_lines
from .lines import LineCandidate
from .merging import Merging, merge_lines
from .outputs import EnergyLine, energy_lines
from .parameters import Parameters
from .preprocessing import (
    PreprocessedImage,
    PreprocessedPair,
    Rectifier,
    preprocess_image,
    preprocess_pair,
)
from .progress import report
from .verification import (
    SHIPPED_MODEL,
    Verification,
    guard_growth,
    load_model,
    replace_candidates,
    verify_2d,
    verify_3d,
)
from .verification_features import beside_points

STAGES = (
    "pre-processing",
    "feature extraction",
    "2D detection",
    "2D verification",
    "depth",
    "3D filtering",
    "3D verification",
    "merging",
    "growing",
    "growth guard",
)
"""The method's stages in order (3.2.1-3.2.7; verification stages after 3.2.3 and 3.2.5)."""

LINE_STAGES = (
    "2D detection",
    "2D verification",
    "3D filtering",
    "3D verification",
    "merging",
    "growing",
)
"""The stages whose output is a set of lines."""

MONO_STAGES = ("pre-processing", "feature extraction", "2D detection", "2D verification")

# share of the progress bar per stage (measured at 1080p, roughly)
_WEIGHTS = {
    "pre-processing": 0.08,
    "feature extraction": 0.12,
    "2D detection": 0.2,
    "2D verification": 0.02,
    "depth": 0.4,
    "3D filtering": 0.04,
    "3D verification": 0.01,
    "merging": 0.06,
    "growing": 0.08,
    "growth guard": 0.01,
    "outputs": 0.02,
}


@dataclass(frozen=True)
class PipelineResult:
    """Every stage's result for one pair, the final lines and the seconds each stage took.

    ``timings`` maps each of :data:`STAGES` (and ``"outputs"``, ``"total"``) to seconds;
    ``cpu_seconds`` the same keys to this process's CPU seconds (all threads).
    """

    preprocessing: PreprocessedPair
    features: FeatureExtraction
    detection_2d: Detection2D
    verification_2d: Verification
    depth: DepthEstimate
    filtering_3d: Filtering3D
    verification_3d: Verification
    merging: Merging
    growing: Growing
    lines: tuple[EnergyLine, ...]
    timings: dict[str, float] = field(default_factory=dict)
    params: Parameters = field(default_factory=Parameters)
    cpu_seconds: dict[str, float] = field(default_factory=dict)

    def stage_lines(self) -> dict[str, tuple[LineCandidate, ...]]:
        """The lines after each line stage, keyed by :data:`LINE_STAGES` in order."""
        return {
            "2D detection": tuple(self.detection_2d.candidates),
            "2D verification": tuple(self.verification_2d.kept),
            "3D filtering": tuple(self.filtering_3d.kept),
            "3D verification": tuple(self.verification_3d.kept),
            "merging": tuple(self.merging.lines),
            "growing": tuple(self.growing.lines),
        }


@dataclass(frozen=True)
class MonoResult:
    """The 2D part of the method on one image: pre-processing, features, 2D detection,
    verification."""

    preprocessing: PreprocessedImage
    features: FeatureExtraction
    detection_2d: Detection2D
    verification_2d: Verification
    timings: dict[str, float] = field(default_factory=dict)
    params: Parameters = field(default_factory=Parameters)

    @property
    def lines(self) -> tuple[LineCandidate, ...]:
        return tuple(self.verification_2d.kept)

    @property
    def last_stage(self) -> str:
        """The stage :attr:`lines` come from: 2D verification, or 2D detection when it is off."""
        return "2D verification" if self.verification_2d.enabled else "2D detection"

    def stage_lines(self) -> dict[str, tuple[LineCandidate, ...]]:
        return {"2D detection": tuple(self.detection_2d.candidates), "2D verification": self.lines}


_M_ARENA_MAX = -8  # glibc's mallopt parameter (malloc.h)


@functools.cache
def _one_heap_arena() -> None:
    """Let every thread allocate from one glibc heap arena (``M_ARENA_MAX`` 1).

    Depth's tile pool and the model-load thread would each get an arena of
    their own, whose freed image-sized temporaries stay resident (peak RSS of
    a 1080p run ~330 MiB); with one arena it is ~290 MiB. glibc's own dynamic
    mmap threshold stays: a fixed 128 KiB one served every temporary over it
    as a fresh mapping, page-faulted and zeroed by the kernel, ~40 % of the
    pipeline's CPU. Once a process, glibc only: elsewhere (or when the C
    library cannot be loaded) nothing changes.
    """
    if platform.libc_ver()[0] != "glibc":
        return
    try:
        libc = ctypes.CDLL(ctypes.util.find_library("c"))
        libc.mallopt(_M_ARENA_MAX, 1)
    except (OSError, AttributeError):
        return


def _load_model_meanwhile(params: Parameters) -> threading.Thread | None:
    """Read the verification model on a thread while 2D detection runs.

    A process's first run loads it (scikit-learn, skops and the file: ~1 s CPU,
    half of a one-pair ``catenary detect``'s start-up); 2D detection spends
    much of its time in OpenCV and numpy, which release the GIL, so a second
    core takes part of the load. It starts after feature extraction, whose
    temporaries are the run's peak memory (the libraries add ~50 MiB). Later
    runs find it cached (:func:`pipeline.verification.load_model`). A model
    that cannot be read is left for 2D verification to report.
    """
    if params.verification != "on":
        return None

    def load() -> None:
        with contextlib.suppress(CatenaryError):
            load_model(params.verification_model or SHIPPED_MODEL)

    thread = threading.Thread(target=load, name="catenary-model-load", daemon=True)
    thread.start()
    return thread


def _joined(thread: threading.Thread | None, fn):
    """``fn`` called once ``thread`` (:func:`_load_model_meanwhile`) has ended."""

    def call(*args):
        if thread is not None:
            thread.join()
        return fn(*args)

    return call


class _Stages:
    """Runs stages, timing each and adding its progress, weighted by its share, to one monotone bar.

    Progress may come from a stage's worker threads (depth's tile pool): the bar is locked.
    """

    def __init__(self, names, progress, cancel):
        total = sum(_WEIGHTS[n] for n in names)
        self.weights = {n: _WEIGHTS[n] / total for n in names}
        self.done = dict.fromkeys(names, 0.0)
        self.progress, self.cancel = progress, cancel
        self.timings: dict[str, float] = {}
        self.cpu: dict[str, float] = {}
        self.lock = threading.Lock()
        self.began, self.began_cpu = time.perf_counter(), time.process_time()

    def _report(self, name, fraction, message):
        with self.lock:
            self.done[name] = max(self.done[name], min(max(float(fraction), 0.0), 1.0))
            overall = sum(self.weights[n] * f for n, f in self.done.items())
            if all(f >= 1.0 for f in self.done.values()):
                overall = 1.0  # the weighted sum can round to just under 1
        report(self.progress, overall, message, self.cancel)

    def run(self, name, fn, *args, with_progress=False):
        self._report(name, 0.0, name)
        began, began_cpu = time.perf_counter(), time.process_time()
        if with_progress:
            out = fn(*args, progress=lambda f, msg: self._report(name, f, msg), cancel=self.cancel)
        else:
            out = fn(*args)
        self.timings[name] = time.perf_counter() - began
        self.cpu[name] = time.process_time() - began_cpu
        self._report(name, 1.0, f"{name} done")
        return out

    def finish(self) -> dict[str, float]:
        """Seconds per stage in stage order, then ``"total"`` (wall time)."""
        ordered = {name: self.timings[name] for name in self.weights if name in self.timings}
        ordered["total"] = time.perf_counter() - self.began
        return ordered

    def finish_cpu(self) -> dict[str, float]:
        """CPU seconds per stage (this process, all threads) in stage order, then ``"total"``."""
        ordered = {name: self.cpu[name] for name in self.weights if name in self.cpu}
        ordered["total"] = time.process_time() - self.began_cpu
        return ordered


def run_pipeline(
    left_rgb: np.ndarray,
    right_rgb: np.ndarray,
    calibration: StereoCalibration,
    params: Parameters,
    rectified: bool = False,
    progress=None,
    cancel=None,
    rectifier: Rectifier | None = None,
) -> PipelineResult:
    """Pre-processing to growing on one pair, then the final lines' 3D measurements.

    ``rectified=True`` for pairs already rectified and cropped (a project's);
    ``rectifier`` reuses the maps of an earlier call with the same calibration.
    Depth runs after 2D verification and matches the tiles of the candidates
    left; later stages compute the tiles they read beyond them, and the whole
    map is computed only when read (:class:`pipeline.depth_tiles.DepthMaps`).
    ``timings`` holds each stage's seconds; ``"total"`` is the wall time.
    """
    _one_heap_arena()
    stages = _Stages(STAGES + ("outputs",), progress, cancel)
    pre = stages.run(
        "pre-processing",
        preprocess_pair,
        left_rgb,
        right_rgb,
        calibration,
        params,
        rectifier,
        rectified,
    )
    features = stages.run("feature extraction", extract_features, pre.left_enhanced, params)
    model_load = _load_model_meanwhile(params)
    detection = stages.run("2D detection", detect_2d, features, params, with_progress=True)
    verified_2d = stages.run(
        "2D verification",
        _joined(model_load, verify_2d),
        detection.candidates,
        features,
        pre.left_rgb,
        params,
    )
    # the tiles 3D verification reads beside each candidate, planned with the candidates' own
    beside = (
        np.concatenate(beside_points(verified_2d.kept, verified_2d.cues.scale)[1:])
        if verified_2d.cues is not None and verified_2d.kept
        else None
    )
    depth = stages.run(
        "depth",
        functools.partial(estimate_depth, around=beside),
        pre,
        params,
        verified_2d.kept,
        with_progress=True,
    )
    filtering = stages.run(
        "3D filtering",
        filter_3d,
        replace_candidates(detection, verified_2d.kept),
        depth,
        pre,
        params,
    )
    verified_3d = stages.run("3D verification", verify_3d, filtering, depth, verified_2d, params)
    merging = stages.run(
        "merging", merge_lines, verified_3d.kept, depth, features, pre, params, with_progress=True
    )
    growing = stages.run(
        "growing", grow_lines, merging.lines, depth, features, pre, params, with_progress=True
    )
    growing = stages.run("growth guard", guard_growth, merging, growing, verified_2d, params)
    lines = stages.run("outputs", energy_lines, growing.lines, depth, pre, params)
    return PipelineResult(
        preprocessing=pre,
        features=features,
        detection_2d=detection,
        verification_2d=verified_2d,
        depth=depth,
        filtering_3d=filtering,
        verification_3d=verified_3d,
        merging=merging,
        growing=growing,
        lines=lines,
        timings=stages.finish(),
        params=params,
        cpu_seconds=stages.finish_cpu(),
    )


def run_mono(rgb: np.ndarray, params: Parameters, progress=None, cancel=None) -> MonoResult:
    """The 2D part of the method on one image (no rectification, no depth)."""
    stages = _Stages(MONO_STAGES, progress, cancel)
    pre = stages.run("pre-processing", preprocess_image, rgb, params)
    features = stages.run("feature extraction", extract_features, pre.enhanced, params)
    model_load = _load_model_meanwhile(params)
    detection = stages.run("2D detection", detect_2d, features, params, with_progress=True)
    verified = stages.run(  # a single image's last stage: without duplicates (no merging)
        "2D verification",
        _joined(model_load, verify_single_image),
        detection.candidates,
        features,
        pre.rgb,
        params,
    )
    return MonoResult(
        preprocessing=pre,
        features=features,
        detection_2d=detection,
        verification_2d=verified,
        timings=stages.finish(),
        params=params,
    )
