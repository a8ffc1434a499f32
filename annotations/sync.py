"""Synchronising the two streams of a rig: anchors, sync model, dropped frames, export of pairs.

The rig's cameras are not synchronised, drift apart and skip frames (3.1:
"it presents a bug that makes it skips frames along the recordings"). The
sync model maps each stream's frames onto a *drop-corrected clock*: frame
``k`` sits at ``c(k) = k + (frames dropped before k)``. On those clocks the
two streams are related by an offset and a clock drift,

    c_R = offset + drift * c_L,

fitted (robust least squares) to the anchors, the (left i, right j) matches a
person confirmed. Dropped frames are found from

- timestamp gaps, where the container has timestamps;
- discontinuities of the frame-to-frame motion energy: a spike in one stream
  whose size, compared with the other stream's motion energy at lags 1..5 at
  the same moment, says how many frames are missing (a jerk of the rig shows
  in both streams and is not a drop);
- the anchors: between two anchors close enough in time that the clocks
  cannot drift half a frame apart, the number of frames missing is known, and
  farther apart a jump in the residuals shows it; either corrects the sizes the
  motion proposed, or adds a drop the motion did not reveal.

The model proposes the right frame of any left frame, with its residual in
frames; a left frame whose right frame was dropped gets none. An initial
offset is suggested by cross-correlating the two streams' motion energy.
Selected or every n-th synchronised frames are exported as rectified,
cropped pairs into a project. The anchors are kept in ``footage/sync.json``.
"""

from __future__ import annotations

import dataclasses
import math
from dataclasses import dataclass, field
from pathlib import Path
from typing import Optional, Sequence

import numpy as np
from scipy import ndimage, optimize, signal

from pipeline.errors import Cancelled, InputError
from pipeline.fileio import atomic_write_json
from pipeline.progress import CancelToken, ProgressCallback, report

from .footage import MOTION_LAGS, FootageStream, StreamIndex
from .records import extra_fields, read_document, saving

SYNC_FORMAT = "catenary.sync"
SYNC_VERSION = 1
SYNC_FILE = "footage/sync.json"
STREAMS = ("left", "right")


@dataclass(frozen=True)
class SyncSettings:
    """Thresholds of drop detection and fitting (tool settings, not TABLE 7 parameters)."""

    timestamp_gap_factor: float = 1.5  # a frame interval > this x the median one is a gap
    spike_ratio: float = 1.3  # motion energy / its local median that makes a drop candidate ...
    spike_z: float = 5.0  # ... or this many robust spreads above it, when the motion is steady ...
    min_spike_ratio: float = 1.08  # ... and at least this ratio
    spike_window: int = 2  # neighbours on each side whose median is the local motion energy
    min_motion: float = 0.3  # grey levels: below it the scene is too still to see drops
    align_window: int = 10  # frames of motion compared on each side of a candidate
    search_radius: int = 4  # extra frames searched around the coarse mapping
    straddle_lags: int = 1  # lags of the energies across a gap compared when sizing it
    straddle_weight: float = 2.0  # their weight against the alignment before and after the gap
    min_cost_gain: float = 0.01  # how much better (mean squared log energy) a drop must explain it
    max_clock_drift: float = 0.0015  # largest relative clock difference of the two cameras
    noise_floor: float = 0.05  # grey levels added before taking logs
    anchor_jump: float = 0.75  # residual step between consecutive anchors that means a drop, frames
    outlier_residual: float = 1.0  # an isolated anchor this far from both neighbours is an outlier
    min_overlap: int = 20  # frames two signals must share for a correlation value ...
    min_overlap_fraction: float = 0.5  # ... and at least this fraction of the shorter stream


# ----------------------------------------------------------------------------------- records
@dataclass(frozen=True)
class Anchor:
    """A (left frame, right frame) match a person confirmed."""

    left: int
    right: int


@dataclass(frozen=True)
class Drop:
    """``size`` frames missing from ``stream`` between its frames ``after`` and ``after + 1``."""

    stream: str
    after: int
    size: int
    source: str  # "timestamps", "motion" or "anchors"
    measured: float  # gap in frame periods / cost gain of the motion fit / residual jump
    detail: str = ""


@dataclass(frozen=True)
class MotionCandidate:
    """A motion-energy spike examined as a possible drop (kept for diagnostics and anchor jumps)."""

    stream: str
    frame: int  # the frame after the possible gap
    ratio: float  # motion energy / local median
    size: int  # frames missing that best explain it (0: not a drop)
    cost_gain: float  # cost of "no drop" minus cost of ``size``
    costs: tuple[float, ...] = ()  # cost of each size 0..MOTION_LAGS-1 (see drop_size_costs)


@dataclass(frozen=True)
class Match:
    """The model's right frame for a left frame; ``status`` is "matched", "dropped" or "outside"."""

    left: int
    right: int
    residual: float  # c_R(right) - predicted position, frames
    status: str

    @property
    def matched(self) -> bool:
        return self.status == "matched"


def clock(frame_count: int, drops: Sequence[Drop], stream: str) -> np.ndarray:
    """Drop-corrected clock of a stream: ``c(k) = k + frames dropped before k`` (float64)."""
    c = np.arange(frame_count, dtype=np.float64)
    for d in drops:
        if d.stream == stream and 0 <= d.after < frame_count - 1:
            c[d.after + 1:] += d.size
    return c


def timestamp_drops(index: StreamIndex, stream: str, settings: SyncSettings = SyncSettings()) -> list[Drop]:
    """Gaps in the container's timestamps: an interval of n periods means n - 1 frames missing."""
    if index.timestamps is None or index.frame_count < 3:
        return []
    dt = np.diff(index.timestamps)
    nominal = float(np.median(dt))
    if nominal <= 0:
        return []
    out = []
    for k in np.flatnonzero(dt > settings.timestamp_gap_factor * nominal):
        periods = float(dt[k] / nominal)
        size = max(1, int(round(periods)) - 1)
        out.append(Drop(stream, int(k), size, "timestamps", periods,
                        f"{dt[k] * 1000:.1f} ms between frames {k} and {k + 1} (usual {nominal * 1000:.1f} ms)"))
    return out


def _log_motion(index: StreamIndex, settings: SyncSettings) -> np.ndarray:
    return np.log(index.motion.astype(np.float64) + settings.noise_floor)


def spike_ratios(energy: np.ndarray, window: int = 2) -> np.ndarray:
    """Motion energy over the median of its ``window`` neighbours on each side (itself excluded)."""
    e = np.asarray(energy, dtype=np.float64)
    n = e.size
    out = np.full(n, np.nan)
    if n < 3:
        return out
    padded = np.concatenate([np.full(window, np.nan), e, np.full(window, np.nan)])
    offsets = [d for d in range(-window, window + 1) if d != 0]
    neighbours = np.stack([padded[window + d: window + d + n] for d in offsets], axis=1)
    with np.errstate(all="ignore"):
        import warnings
        with warnings.catch_warnings():
            warnings.simplefilter("ignore", RuntimeWarning)
            median = np.nanmedian(neighbours, axis=1)
        out = e / np.maximum(median, 1e-9)
    return out


def spike_scores(ratios: np.ndarray, window: int = 51) -> np.ndarray:
    """How unusual each spike ratio is: log ratio over its running robust spread (steady motion: large)."""
    dev = np.log(np.asarray(ratios, dtype=np.float64))
    valid = np.isfinite(dev)
    out = np.full(dev.size, np.nan)
    if valid.sum() < 5:
        return out
    filled = np.interp(np.arange(dev.size), np.flatnonzero(valid), dev[valid])
    spread = 1.4826 * ndimage.median_filter(np.abs(filled), size=window, mode="nearest")
    out[valid] = dev[valid] / np.maximum(spread[valid], 1e-3)
    return out


class _Mapping:
    """Coarse frame mapping between the streams (from anchors or an offset), used to size drops."""

    def __init__(self, left_frames: np.ndarray, right_frames: np.ndarray, radius: int):
        order = np.argsort(left_frames)
        self.lx = np.asarray(left_frames, dtype=np.float64)[order]
        self.ry = np.asarray(right_frames, dtype=np.float64)[order]
        self.radius = int(radius)

    @classmethod
    def from_offset(cls, offset: float, radius: int) -> "_Mapping":
        return cls(np.array([0.0, 1.0]), np.array([offset, offset + 1.0]), radius)

    @classmethod
    def from_anchors(cls, anchors: Sequence[Anchor], settings: SyncSettings) -> "_Mapping":
        left = np.array([a.left for a in anchors], dtype=np.float64)
        right = np.array([a.right for a in anchors], dtype=np.float64)
        spread = float(np.ptp(right - left)) if len(anchors) > 1 else 0.0
        return cls(left, right, settings.search_radius + int(math.ceil(spread)))

    def _offset(self, x: np.ndarray, xs: np.ndarray, ys: np.ndarray) -> np.ndarray:
        if xs.size == 1:
            return np.full_like(x, ys[0] - xs[0])
        d = ys - xs
        return np.interp(x, xs, d)  # constant beyond the ends

    def right_of(self, i: float) -> float:
        x = np.array([float(i)])
        return float(x[0] + self._offset(x, self.lx, self.ry)[0])

    def left_of(self, j: float) -> float:
        order = np.argsort(self.ry)
        x = np.array([float(j)])
        return float(x[0] + self._offset(x, self.ry[order], self.lx[order])[0])


def _straddle_pairs(size: int, max_lag: int) -> tuple[np.ndarray, np.ndarray]:
    """(a, b): the energies from frame k-1-a to k+b straddle the gap, at lag a+b+1 <= max_lag here."""
    pairs = [(a, b) for a in range(max_lag) for b in range(max_lag)
             if a + b + 1 <= max_lag and a + b + 1 + size <= MOTION_LAGS]
    arr = np.array(pairs, dtype=int).reshape(-1, 2)
    return arr[:, 0], arr[:, 1]


def drop_size_costs(lx: np.ndarray, ly: np.ndarray, k: int, p0: int, gain: float, radius: int,
                    settings: SyncSettings = SyncSettings()) -> np.ndarray:
    """How well ``s`` missing frames between this stream's frames k-1 and k explain its motion.

    ``lx``/``ly``: log motion energies ``(N, MOTION_LAGS)`` of this and the other stream;
    ``p0``: the other stream's frame coarsely matching this stream's ``k - 1``; ``gain``:
    this stream's log energy minus the other's at the same moment. For each size ``s`` and
    each shift ``p`` within ``radius`` of ``p0``, the motion just before and just after the
    gap is compared with the other stream's (the shift) and every energy that straddles the
    gap (lag m here) with the other stream's energy at lag ``m + s`` over the same moment
    (the size). Returns the cost (mean squared log difference) of each size 0..MOTION_LAGS-1.
    """
    n_x, n_y = lx.shape[0], ly.shape[0]
    w = settings.align_window
    costs = np.full(MOTION_LAGS, np.inf)
    q_pre, q_post = np.arange(w), np.arange(1, w + 1)
    for s in range(MOTION_LAGS):
        a, b = _straddle_pairs(s, settings.straddle_lags)
        m = a + b + 1
        for p in range(p0 - radius, p0 + radius + 1):
            if p < 1 or p + s + 1 >= n_y:
                continue
            xi, yi = k - 1 - q_pre, p - q_pre
            ok = (xi >= 1) & (yi >= 1)
            pre = lx[xi[ok], 0] - gain - ly[yi[ok], 0]
            xi, yi = k + q_post, p + s + 1 + q_post
            ok = (xi < n_x) & (yi < n_y)
            post = lx[xi[ok], 0] - gain - ly[yi[ok], 0]
            align = np.concatenate([pre, post])
            align = align[np.isfinite(align)]
            ex, ey = k + b, p + s + 1 + b
            ok = (ex < n_x) & (ey < n_y) & (k - 1 - a >= 0) & (p - a >= 0)
            straddle = lx[ex[ok], m[ok] - 1] - gain - ly[ey[ok], m[ok] + s - 1]
            straddle = straddle[np.isfinite(straddle)]
            if align.size < w or straddle.size == 0:
                continue
            cost = float(np.mean(align ** 2)) + settings.straddle_weight * float(np.mean(straddle ** 2))
            cost += 0.002 * (p - p0) ** 2 / max(1, radius) ** 2  # prefer the coarse mapping on ties
            costs[s] = min(costs[s], cost)
    return costs


@dataclass(frozen=True)
class DropDetection:
    """Drops found in both streams, and every motion spike examined."""

    drops: tuple[Drop, ...]
    candidates: tuple[MotionCandidate, ...]


def detect_drops(left: StreamIndex, right: StreamIndex, mapping: _Mapping,
                 settings: SyncSettings = SyncSettings()) -> DropDetection:
    """Timestamp gaps and motion-energy drops of both streams (see the module doc)."""
    drops: list[Drop] = timestamp_drops(left, "left", settings) + timestamp_drops(right, "right", settings)
    logs = {"left": _log_motion(left, settings), "right": _log_motion(right, settings)}
    indices = {"left": left, "right": right}
    # log gain right vs left at matching frames, for comparing the two streams' energies
    diffs = []
    for i in range(1, left.frame_count):
        j = int(round(mapping.right_of(i)))
        if 1 <= j < right.frame_count:
            diffs.append(logs["right"][j, 0] - logs["left"][i, 0])
    diffs = np.asarray(diffs)
    diffs = diffs[np.isfinite(diffs)]
    gain_rl = float(np.median(diffs)) if diffs.size else 0.0
    candidates: list[MotionCandidate] = []
    for stream in STREAMS:
        other = "right" if stream == "left" else "left"
        index = indices[stream]
        if index.frame_count < 2 * settings.align_window or indices[other].frame_count < 2 * settings.align_window:
            continue
        energy = index.motion_energy
        ratios = spike_ratios(energy, settings.spike_window)
        z = spike_scores(ratios)
        known = {d.after + 1 for d in drops if d.stream == stream}
        gain = gain_rl if stream == "right" else -gain_rl
        to_other = mapping.right_of if stream == "left" else mapping.left_of
        found: list[tuple[Drop, MotionCandidate]] = []
        spiky = (np.nan_to_num(ratios) >= settings.spike_ratio) | (
            (np.nan_to_num(z) >= settings.spike_z) & (np.nan_to_num(ratios) >= settings.min_spike_ratio))
        for k in np.flatnonzero(spiky):
            k = int(k)
            if energy[k] < settings.min_motion or any(abs(k - g) <= 1 for g in known):
                continue
            p0 = int(round(to_other(k - 1)))
            if p0 < 2 or p0 + MOTION_LAGS + 2 > indices[other].frame_count:
                continue  # the other stream does not cover this moment: cannot size it
            costs = drop_size_costs(logs[stream], logs[other], k, p0, gain, mapping.radius, settings)
            if not np.isfinite(costs[0]):
                continue
            size = int(np.argmin(costs))
            gain_cost = float(costs[0] - costs[size])
            if gain_cost < settings.min_cost_gain:
                size = 0
            cand = MotionCandidate(stream, k, float(ratios[k]), size, gain_cost, tuple(float(c) for c in costs))
            candidates.append(cand)
            if size >= 1:
                drop = Drop(stream, k - 1, int(size), "motion", float(gain_cost),
                            f"motion energy between frames {k - 1} and {k} is {ratios[k]:.1f}x its "
                            f"neighbours' and matches {size + 1} frame steps of the {other} stream")
                found.append((drop, cand))
        # one drop per gap: of neighbouring detections keep the better explained one
        found.sort(key=lambda dc: -dc[1].cost_gain)
        kept: list[Drop] = []
        for drop, _ in found:
            if all(abs(drop.after - other_drop.after) > 1 for other_drop in kept):
                kept.append(drop)
        drops.extend(kept)
    drops.sort(key=lambda d: (d.stream, d.after))
    return DropDetection(tuple(drops), tuple(candidates))


# ----------------------------------------------------------------------------------- offset
@dataclass(frozen=True)
class OffsetSuggestion:
    """Cross-correlation of the two streams' motion energy (on drop-corrected clocks).

    ``offset``: right frame = left frame + offset at the start of both streams.
    ``correlation[k]`` is the Pearson correlation at ``lags[k]`` (NaN where the
    signals overlap by fewer than ``min_overlap`` frames). ``left_signal`` and
    ``right_signal`` are the normalised motion energies on the streams' clocks
    (NaN in gaps), to plot; ``raw_offset`` is the peak before drop correction;
    ``runner_up`` is the highest other local maximum of the correlation.
    """

    offset: int
    lags: np.ndarray
    correlation: np.ndarray
    left_signal: np.ndarray
    right_signal: np.ndarray
    peak: float
    runner_up: float
    raw_offset: int
    drops: tuple[Drop, ...] = ()

    @property
    def confident(self) -> bool:
        """The peak stands out: a strong correlation, clearly above any more than 2 frames away.

        On footage whose motion is steady (nothing in the motion energy to align) the
        peak is weak (about 0.2-0.35 on the generator's footage) and this is False: set
        the offset by eye, e.g. on a chronometer filmed by both cameras.
        """
        return bool(np.isfinite(self.peak) and self.peak >= 0.5 and self.peak - self.runner_up >= 0.15)


def motion_signal(index: StreamIndex, drops: Sequence[Drop] = (), stream: str = "left",
                  settings: SyncSettings = SyncSettings()) -> np.ndarray:
    """Normalised motion energy on the stream's drop-corrected clock, NaN in gaps.

    log energy, minus its running median over 51 frames (removes slow trends),
    divided by its robust spread and clipped to +-4 (so that spikes of drops
    do not dominate the correlation).
    """
    x = np.log(index.motion_energy.astype(np.float64) + settings.noise_floor)
    c = clock(index.frame_count, drops, stream).astype(int)
    out = np.full(int(c[-1]) + 1 if c.size else 0, np.nan)
    out[c] = x
    for d in drops:  # the energy across a gap spans several frames: not comparable
        if d.stream == stream and d.after + 1 < c.size:
            out[c[d.after + 1]] = np.nan
    valid = np.isfinite(out)
    if valid.sum() < 3:
        return out
    filled = np.interp(np.arange(out.size), np.flatnonzero(valid), out[valid])
    trend = ndimage.median_filter(filled, size=51, mode="nearest")
    z = out - trend
    spread = 1.4826 * float(np.nanmedian(np.abs(z - np.nanmedian(z))))
    z = (z - np.nanmedian(z)) / max(spread, 1e-9)
    return np.clip(z, -4.0, 4.0)


def correlate_signals(left: np.ndarray, right: np.ndarray, max_lag: Optional[int] = None,
                      min_overlap: int = 20) -> tuple[np.ndarray, np.ndarray]:
    """Pearson correlation of ``left[i]`` with ``right[i + lag]`` for every lag, NaN-aware (FFT)."""
    wl, wr = np.isfinite(left).astype(float), np.isfinite(right).astype(float)
    xl, xr = np.nan_to_num(left), np.nan_to_num(right)

    def corr(a: np.ndarray, b: np.ndarray) -> np.ndarray:  # sum_i b[i + lag] * a[i]
        return signal.correlate(b, a, mode="full", method="auto")

    lags = signal.correlation_lags(right.size, left.size, mode="full")
    n = corr(wl, wr)
    sx, sy = corr(xl, wr), corr(wl, xr)
    sxx, syy = corr(xl * xl, wr), corr(wl, xr * xr)
    sxy = corr(xl, xr)
    with np.errstate(invalid="ignore", divide="ignore"):
        cov = n * sxy - sx * sy
        var = (n * sxx - sx ** 2) * (n * syy - sy ** 2)
        r = cov / np.sqrt(var)
    n = np.rint(n)
    r[(n < min_overlap) | ~np.isfinite(r)] = np.nan
    keep = np.ones(lags.size, dtype=bool) if max_lag is None else np.abs(lags) <= max_lag
    return lags[keep], r[keep]


def _peak(lags: np.ndarray, r: np.ndarray) -> tuple[int, float, float]:
    """The best lag, its correlation, and the best other local maximum (the runner-up peak)."""
    if not np.any(np.isfinite(r)):
        raise InputError("the two streams share too few frames with motion to correlate them "
                         "(streams too short or scenes without motion): set the offset by hand")
    k = int(np.nanargmax(r))
    filled = np.where(np.isfinite(r), r, -np.inf)
    inner = np.arange(1, r.size - 1)
    maxima = inner[(filled[inner] >= filled[inner - 1]) & (filled[inner] >= filled[inner + 1])
                   & np.isfinite(filled[inner])]
    others = maxima[maxima != k]
    runner = float(filled[others].max()) if others.size else -1.0
    return int(lags[k]), float(r[k]), runner


def suggest_offset(left: StreamIndex, right: StreamIndex, max_lag: Optional[int] = None,
                   settings: SyncSettings = SyncSettings()) -> OffsetSuggestion:
    """Suggest ``offset`` (right = left + offset at the start) from the motion energy.

    First correlates the raw signals; with that coarse offset it finds the
    dropped frames of both streams, and correlates again on the drop-corrected
    clocks, so the offset holds at the start even when later drops shift it.
    """
    raw_l, raw_r = motion_signal(left, settings=settings), motion_signal(right, stream="right", settings=settings)
    overlap = max(settings.min_overlap,
                  int(settings.min_overlap_fraction * min(left.frame_count, right.frame_count)))
    lags, r = correlate_signals(raw_l, raw_r, max_lag, overlap)
    _peak(lags, r)  # raises when nothing correlates
    radius = settings.search_radius + 4
    # drops shift the raw peak or split it: try the best few raw peaks as coarse offsets
    tries = []
    masked = r.copy()
    for _ in range(3):
        if not np.any(np.isfinite(masked)):
            break
        k = int(np.nanargmax(masked))
        tries.append(int(lags[k]))
        masked[np.abs(lags - lags[k]) <= 2 * radius] = np.nan
    best = None
    for raw_offset in tries:
        drops = detect_drops(left, right, _Mapping.from_offset(raw_offset, radius), settings).drops
        sig_l = motion_signal(left, drops, "left", settings)
        sig_r = motion_signal(right, drops, "right", settings)
        c_lags, c_r = correlate_signals(sig_l, sig_r, max_lag, overlap)
        offset, peak, runner = _peak(c_lags, c_r)
        if best is None or peak > best.peak:
            best = OffsetSuggestion(offset, c_lags, c_r, sig_l, sig_r, peak, runner, raw_offset, drops)
    return best



# ----------------------------------------------------------------------------------- model
@dataclass(frozen=True)
class SyncModel:
    """Offset + clock drift between the drop-corrected clocks, fitted to anchors.

    ``residuals[k]`` is anchor k's right clock minus the model's, in frames
    (anchors in the order given); ``outliers`` are the anchors left out of the
    fit. ``drops`` are all flagged dropped frames; ``warnings`` say what
    looks wrong in plain words.
    """

    offset: float
    drift: float
    anchors: tuple[Anchor, ...]
    residuals: np.ndarray
    outliers: tuple[int, ...]
    drops: tuple[Drop, ...]
    candidates: tuple[MotionCandidate, ...]
    left_clock: np.ndarray
    right_clock: np.ndarray
    warnings: tuple[str, ...] = ()

    @property
    def rms(self) -> float:
        used = [r for k, r in enumerate(self.residuals) if k not in self.outliers]
        return float(np.sqrt(np.mean(np.square(used)))) if used else float("nan")

    @property
    def left_count(self) -> int:
        return int(self.left_clock.size)

    @property
    def right_count(self) -> int:
        return int(self.right_clock.size)

    def predicted_right(self, left: int) -> float:
        """The right clock position of left frame ``left``."""
        return self.offset + self.drift * float(self.left_clock[left])

    def propose(self, left: int) -> Match:
        """The right frame nearest in time to left frame ``left``."""
        if not 0 <= left < self.left_count:
            raise InputError(f"left frame {left} is outside 0..{self.left_count - 1}")
        c = self.predicted_right(left)
        rc = self.right_clock
        j = int(np.searchsorted(rc, c))
        if j >= rc.size or (j > 0 and abs(rc[j - 1] - c) <= abs(rc[j] - c)):
            j -= 1
        j = max(0, j)
        residual = float(rc[j] - c)
        if c < rc[0] - 0.5 or c > rc[-1] + 0.5:
            status = "outside"
        elif abs(residual) <= 0.5 + 1e-9:
            status = "matched"
        else:
            status = "dropped"
        return Match(int(left), j, residual, status)

    def propose_all(self) -> list[Match]:
        return [self.propose(i) for i in range(self.left_count)]

    def left_for_right(self, right: int) -> int:
        """The left frame whose proposal is nearest to right frame ``right`` (for following the model)."""
        target = (float(self.right_clock[right]) - self.offset) / self.drift
        return int(np.clip(np.searchsorted(self.left_clock, target - 0.5), 0, self.left_count - 1))

    def synchronised(self, step: int = 1, start: int = 0, stop: Optional[int] = None) -> list[Match]:
        """Every ``step``-th left frame in ``start..stop`` (inclusive) that has a right frame."""
        if step < 1:
            raise InputError(f"the export step must be at least 1 frame, got {step}")
        stop = self.left_count - 1 if stop is None else min(int(stop), self.left_count - 1)
        out = []
        for i in range(max(0, int(start)), stop + 1, int(step)):
            m = self.propose(i)
            if m.matched:
                out.append(m)
        return out

    def dropped_left_frames(self) -> list[int]:
        """Left frames whose right frame was dropped."""
        return [m.left for m in self.propose_all() if m.status == "dropped"]

    def summary(self) -> str:
        drops = sum(d.size for d in self.drops)
        text = (f"right = {self.offset:+.2f} + {self.drift:.5f} x left (drop-corrected clocks); "
                f"{len(self.drops)} drops ({drops} frames) flagged")
        if len(self.anchors) > 2:
            text += f"; anchor RMS {self.rms:.2f} frames"
        return text


def _fit_line(x: np.ndarray, y: np.ndarray, nominal_drift: float) -> tuple[float, float]:
    if x.size == 1:
        return float(y[0] - nominal_drift * x[0]), nominal_drift
    if np.ptp(x) == 0:
        raise InputError("all anchors are on the same left frame: mark anchors at different times")
    slope, intercept = np.polyfit(x, y, 1)
    if x.size == 2:
        return float(intercept), float(slope)
    fit = optimize.least_squares(lambda p: p[0] + p[1] * x - y, x0=[intercept, slope],
                                 loss="soft_l1", f_scale=0.5)
    return float(fit.x[0]), float(fit.x[1])


def _isolated_outliers(order: np.ndarray, r: np.ndarray, limit: float) -> set[int]:
    out = set()
    for a, k, b in zip(order[:-2], order[1:-1], order[2:]):
        da, db = r[k] - r[a], r[k] - r[b]
        if abs(da) >= limit and abs(db) >= limit and np.sign(da) == np.sign(db) and abs(r[a] - r[b]) < 0.5:
            out.add(int(k))
    return out


def _adjust_between(drops: dict, candidates: Sequence[MotionCandidate], left_span: tuple[int, int],
                    right_span: tuple[int, int], excess: float, why: str) -> bool:
    """Resize drops between two anchors so that the right clock's ``excess`` there becomes round-off.

    ``excess`` > 0: the right clock runs long between the anchors (a right drop is
    overcounted or a left drop missed); < 0 the other way. The cheapest changes by
    the candidates' motion costs are made, one frame at a time; when no candidate is
    left, the missing frames are placed at the interval's largest motion spike, or its
    middle. Returns True if anything changed.
    """
    need = int(round(excess))
    if need == 0:
        return False
    spans = {"left": left_span, "right": right_span}
    inside = [c for c in candidates if c.costs and spans[c.stream][0] < c.frame <= spans[c.stream][1]]
    while need != 0:
        options = []
        for c in inside:
            key = (c.stream, c.frame - 1)
            if key in drops and drops[key].source == "timestamps":
                continue
            current = drops[key].size if key in drops else 0
            new = current + (-1 if c.stream == "right" else 1) * (1 if need > 0 else -1)
            if 0 <= new < len(c.costs) and math.isfinite(c.costs[new]):
                options.append((c.costs[new] - c.costs[current], c.frame, c, new))
        if not options:
            break
        _, _, c, new = min(options, key=lambda o: (o[0], o[1]))
        key = (c.stream, c.frame - 1)
        drops.pop(key, None)
        if new > 0:
            source = "motion" if new == c.size else "anchors"
            drops[key] = Drop(c.stream, c.frame - 1, new, source, c.cost_gain,
                              f"motion spike ({c.ratio:.1f}x) after {c.stream} frame {c.frame - 1}; "
                              f"{new} frame(s) missing" + ("" if source == "motion" else
                                                            f" (motion alone said {c.size}; {why})"))
        need -= 1 if need > 0 else -1
    if need != 0:
        stream = "right" if need < 0 else "left"
        lo, hi = spans[stream]
        spikes = [c for c in candidates if c.stream == stream and lo < c.frame <= hi]
        at = max(spikes, key=lambda c: c.ratio).frame - 1 if spikes else (lo + hi) // 2
        key = (stream, int(at))
        size = abs(need) + (drops[key].size if key in drops else 0)
        place = (f"at the motion spike after {stream} frame {at}" if spikes else
                 f"somewhere between {stream} frames {lo} and {hi}, placed at {at}: add an anchor in between")
        drops[key] = Drop(stream, int(at), size, "anchors", float(excess),
                          f"{why}: {abs(need)} {stream} frame(s) missing {place}")
    return True


def fit_sync(anchors: Sequence[Anchor], left: StreamIndex, right: StreamIndex,
             settings: SyncSettings = SyncSettings()) -> SyncModel:
    """Fit the sync model to ``anchors`` (at least one) and flag dropped frames.

    Drops come from timestamps and motion (:func:`detect_drops`, the anchors give the
    coarse mapping). Between two anchors close enough in time that the clocks cannot
    drift half a frame apart (``max_clock_drift``), the anchors fix the total number of
    frames missing; with three or more anchors a step in the residuals between
    consecutive anchors does. Either corrects the drop sizes motion proposed, or adds
    a drop the motion did not see.
    """
    anchors = tuple(Anchor(int(a.left), int(a.right)) for a in anchors)
    if not anchors:
        raise InputError("mark at least one anchor (a left and a right frame that show the same moment)")
    for a in anchors:
        if not (0 <= a.left < left.frame_count and 0 <= a.right < right.frame_count):
            raise InputError(f"anchor (left {a.left}, right {a.right}) is outside the footage "
                             f"({left.frame_count} left, {right.frame_count} right frames)")
    if len({a.left for a in anchors}) < len(anchors):
        raise InputError("two anchors share a left frame: delete one of them")
    if len({a.right for a in anchors}) < len(anchors):
        raise InputError("two anchors share a right frame: delete one of them")
    detection = detect_drops(left, right, _Mapping.from_anchors(anchors, settings), settings)
    drops = {(d.stream, d.after): d for d in detection.drops}
    nominal = 1.0
    if math.isfinite(left.fps) and math.isfinite(right.fps) and left.fps > 0:
        nominal = right.fps / left.fps
    warnings: list[str] = []
    outliers: set[int] = set()
    li = np.array([a.left for a in anchors])
    rj = np.array([a.right for a in anchors])
    order = np.argsort(li)
    if np.any(np.diff(rj[order]) <= 0):
        raise InputError("the anchors cross: a later left frame is matched to an earlier right frame")
    for _ in range(4 * len(anchors) + 8):
        listed = sorted(drops.values(), key=lambda d: (d.stream, d.after))
        cl, cr = clock(left.frame_count, listed, "left"), clock(right.frame_count, listed, "right")
        x, y = cl[li], cr[rj]
        used = np.array([k for k in range(len(anchors)) if k not in outliers])
        offset, drift = _fit_line(x[used], y[used], nominal)
        r = y - (offset + drift * x)
        if len(anchors) >= 3:
            found_outliers = _isolated_outliers(order, r, settings.outlier_residual)
            if found_outliers != outliers:
                outliers = found_outliers
                continue
        # between consecutive anchors: too many or too few frames dropped shows as an excess of the
        # right clock over the nominal drift (anchors close in time) or as a jump in the residuals
        kept = [k for k in order if k not in outliers]
        worst = None
        for a, b in zip(kept[:-1], kept[1:]):
            span = x[b] - x[a]
            if span * settings.max_clock_drift < 0.5:
                excess = (y[b] - y[a]) - nominal * span
                significant = abs(excess) >= 0.5
                why = (f"anchors at left {li[a]} and {li[b]} are {excess:+.2f} frames apart on the "
                       "drop-corrected clocks")
            else:
                excess = r[b] - r[a]
                significant = abs(excess) >= settings.anchor_jump
                why = f"the anchors' residuals jump by {excess:+.2f} frames between left {li[a]} and {li[b]}"
            if significant and (worst is None or abs(excess) > abs(worst[0])):
                worst = (excess, a, b, why)
        if worst is None:
            break
        excess, a, b, why = worst
        if not _adjust_between(drops, detection.candidates, (li[a], li[b]), (rj[a], rj[b]), excess, why):
            break
    for k in sorted(outliers):
        warnings.append(f"anchor (left {anchors[k].left}, right {anchors[k].right}) disagrees with its "
                        f"neighbours by {r[k]:+.1f} frames: check it")
    if abs(drift / nominal - 1.0) > 0.02:
        warnings.append(f"the anchors imply the clocks differ by {abs(drift / nominal - 1) * 100:.1f} %: "
                        "more than cameras drift, check the anchors")
    listed = tuple(sorted(drops.values(), key=lambda d: (d.stream, d.after)))
    return SyncModel(offset=offset, drift=drift, anchors=anchors, residuals=np.asarray(r, dtype=float),
                     outliers=tuple(sorted(outliers)), drops=listed, candidates=detection.candidates,
                     left_clock=cl, right_clock=cr, warnings=tuple(warnings))


# ----------------------------------------------------------------------------------- sync state file
@dataclass(frozen=True)
class SyncState:
    """What ``footage/sync.json`` keeps: the footage, the anchors and where the person was."""

    left: str
    right: str
    anchors: tuple[Anchor, ...] = ()
    left_frame: int = 0
    right_frame: int = 0
    extra: dict = field(default_factory=dict, compare=False, repr=False)

    def with_anchor(self, anchor: Anchor) -> "SyncState":
        """Add an anchor (replacing one on the same left frame), kept sorted by left frame."""
        kept = [a for a in self.anchors if a.left != anchor.left]
        return dataclasses.replace(self, anchors=tuple(sorted(kept + [anchor], key=lambda a: a.left)))

    def without_anchor(self, anchor: Anchor) -> "SyncState":
        return dataclasses.replace(self, anchors=tuple(a for a in self.anchors if a != anchor))

    def to_json(self, model: Optional[SyncModel] = None) -> dict:
        doc = {"format": SYNC_FORMAT, "version": SYNC_VERSION, "left": self.left, "right": self.right,
               "anchors": [{"left": a.left, "right": a.right} for a in self.anchors],
               "position": {"left": self.left_frame, "right": self.right_frame}}
        if model is not None:  # derived, for readers; rebuilt from the anchors on load
            doc["model"] = {"offset": model.offset, "drift": model.drift,
                            "rms": model.rms if math.isfinite(model.rms) else None,
                            "drops": [{"stream": d.stream, "after": d.after, "size": d.size, "source": d.source}
                                      for d in model.drops]}
        for key, value in self.extra.items():
            doc.setdefault(key, value)
        return doc


def save_sync(state: SyncState, path: str | Path, model: Optional[SyncModel] = None) -> Path:
    """Write the sync state atomically (a failure keeps the previous file and raises InputError)."""
    path = Path(path)
    return saving("sync state", path, lambda: atomic_write_json(path, state.to_json(model)))


def load_sync(path: str | Path) -> SyncState:
    """Read ``sync.json`` strictly: errors name the file, the field and the problem."""
    reader, doc = read_document(path, SYNC_FORMAT, SYNC_VERSION, "sync state")
    left = reader.get(doc, "left", "", reader.nonempty_string)
    right = reader.get(doc, "right", "", reader.nonempty_string)
    anchors = []
    for k, item in enumerate(reader.get(doc, "anchors", "", reader.array)):
        at = f"anchors[{k}]"
        item = reader.obj(item, at)
        a = Anchor(reader.get(item, "left", at, reader.integer), reader.get(item, "right", at, reader.integer))
        if a.left < 0 or a.right < 0:
            raise reader.fail(at, "frame numbers must not be negative")
        anchors.append(a)
    position = reader.get(doc, "position", "", reader.obj, optional=True, default={})
    lf = reader.get(position, "left", "position", reader.integer, optional=True, default=0)
    rf = reader.get(position, "right", "position", reader.integer, optional=True, default=0)
    extra = extra_fields(doc, ("format", "version", "left", "right", "anchors", "position", "model"))
    return SyncState(left, right, tuple(sorted(anchors, key=lambda a: a.left)), lf, rf, extra)


def footage_reference(path: str | Path, project_folder: Optional[str | Path]) -> str:
    """How sync.json names a footage file: relative to the project folder when inside it."""
    path = Path(path).resolve()
    if project_folder is not None:
        try:
            return path.relative_to(Path(project_folder).resolve()).as_posix()
        except ValueError:
            pass
    return str(path)


def resolve_footage(reference: str, project_folder: Optional[str | Path]) -> Path:
    p = Path(reference)
    if not p.is_absolute() and project_folder is not None:
        p = Path(project_folder) / p
    return p


# ----------------------------------------------------------------------------------- export
@dataclass(frozen=True)
class ExportResult:
    """Pairs written into the project, and the requested frames that were not (and why)."""

    project: object  # annotations.project.Project after the export
    added: tuple[str, ...]
    skipped: tuple[tuple[int, str], ...]  # (left frame, reason)
    cancelled: bool = False


def pair_id_for(match: Match, prefix: str = "frame_") -> str:
    return f"{prefix}{match.left:06d}"


def export_pairs(project, left: FootageStream, right: FootageStream, matches: Sequence[Match],
                 rectifier=None, prefix: str = "frame_", progress: Optional[ProgressCallback] = None,
                 cancel: Optional[CancelToken] = None) -> ExportResult:
    """Write each matched (left, right) frame pair rectified and cropped into ``project``.

    ``rectifier`` defaults to a :class:`pipeline.preprocessing.Rectifier` of the
    project's footage calibration (``Project.footage_calibration``: the footage's own
    when recorded, else the project's). Each pair's source records both frame indices and
    timestamps. Pairs already in the project are skipped, as are unmatched
    frames. Cancelling stops between pairs; the pairs written so far stay in
    the (saved) project and ``cancelled`` is True.
    """
    from pipeline.preprocessing import Rectifier

    if rectifier is None:
        rectifier = Rectifier(project.footage_calibration())
    w, h = rectifier.image_size
    for stream in (left, right):
        fw, fh = stream.index.frame_size
        if (fw, fh) != (w, h):
            raise InputError(f"{stream.index.name}: frames are {fw}x{fh} but the calibration is for "
                             f"{w}x{h} images: use the calibration of this rig and resolution")
    added: list[str] = []
    skipped: list[tuple[int, str]] = []
    total = max(1, len(matches))
    cancelled = False
    for n, match in enumerate(matches):
        try:
            report(progress, n / total, f"pair {n + 1}/{len(matches)}: left {match.left}, right {match.right}",
                   cancel)
        except Cancelled:
            cancelled = True
            break
        if not match.matched:
            skipped.append((match.left, f"no right frame ({match.status})"))
            continue
        pair_id = pair_id_for(match, prefix)
        if pair_id in project.pair_ids:
            skipped.append((match.left, f"pair {pair_id} is already in the project"))
            continue
        l_rect, r_rect = rectifier.rectify(np.asarray(left.frame(match.left)), np.asarray(right.frame(match.right)),
                                           left_name=f"{left.index.name} frame {match.left}",
                                           right_name=f"{right.index.name} frame {match.right}")
        source = {"left_frame": match.left, "right_frame": match.right,
                  "left_time": left.index.time_of(match.left), "right_time": right.index.time_of(match.right)}
        if math.isfinite(match.residual):
            source["sync_residual"] = round(match.residual, 4)
        project = project.add_pair(pair_id, l_rect, r_rect, source=source)
        added.append(pair_id)
    if not cancelled:
        report(progress, 1.0, f"exported {len(added)} pairs", None)
    return ExportResult(project, tuple(added), tuple(skipped), cancelled)
