"""Scores of "same moment" for every left/right frame pair, and their calibration (3.1).

Simultaneous frames of the rig's two cameras (30 mm apart) see the same shake and
the same motion: the image shifts from one frame to the next (pan, tilt and roll
from the two image halves' phase correlation, :mod:`annotations.footage_index`) are the
same time signal in both streams,
whatever the disparity and the exposure. Left frame ``i`` and right frame ``j``
are scored by how much likelier their shifts are under "same moment" than under
"unrelated moments" (a Gaussian log-likelihood ratio, each component clipped), with the log
motion energy (its deviation from the running median) as a third component. A half's shift
is as noisy as its phase correlation's peak is low (:func:`_view_shifts`): each pair's
same-moment spread grows with its frames' noise factors, so a featureless half (sky)
carries little evidence instead of noise against the true match.
A frame of either stream unlike every candidate in its band (a near object in one
view, one camera's jolt) is recalibrated to carry no timing rather than evidence
against every match (:func:`_row_calibration`, by left frame and then by right frame;
the row profiles' term likewise, :func:`_calibrated`), so the path does not skip it
through needless drops. A stretch of frames whose measured view jumps off its neighbours'
in one stream only (one camera knocked, a phase correlation failed) is *jolted*
(:func:`_jolted`, found after the first pass, when the shifts' noise is known): its shifts
are left out, as they are not the rig's, and its motion energy is kept out of the trend.
The path through these scores is :mod:`annotations.sync_alignment`'s.
"""

from __future__ import annotations

import math
import warnings
from dataclasses import dataclass

import numpy as np
from scipy import ndimage

from pipeline.errors import InputError

from .footage_index import StreamIndex

NEG = -1e18
JOLT_RUN = 3  # consecutive frames off their neighbours' that make a jolt (a drop makes two)
CLEAR_DROP = 2.0  # log odds of a stream's own drop evidence that move its trends' moments on


@dataclass(frozen=True)
class AlignSettings:
    """Search range, drop prior and confidence of the alignment (tool settings, not TABLE 7
    parameters)."""

    max_offset: int = 60  # |right - left| searched where no anchor bounds it, frames
    max_drop: int = 5  # most frames one step may skip in one stream
    drop_penalty: float = 4.0  # score cost of a drop (log prior odds of a drop at a given frame)
    end_penalty: float = 4.0  # cost of the path starting or ending away from the streams' ends
    clip: float = (
        1.5  # each component's log-likelihood ratio is clipped to +-clip (robust to outliers)
    )
    sure_evidence: float = 3.0  # margin beyond 2 * drop_penalty that makes a match sure
    noise_fraction: float = (
        0.3  # first guess of the same-moment spread, as a fraction of the signal's
    )
    energy_window: int = 25  # running median removed from the log motion energy, frames
    noise_floor: float = 0.05  # grey levels added before taking logs
    image_clip: float = 3.0  # the row profiles' log-likelihood ratio is clipped to +-image_clip
    jolt: float = 4.0  # a frame's view this many spreads of shifts off its neighbours' is jolted
    frame_evidence: float = 4.0  # most one frame's score counts for or against a match's margin
    min_response: float = 0.25  # a half's phase correlation peaking lower carries no shift
    own_drop_evidence: float = 3.0  # most a stream's own energy counts for or against a drop

    def __post_init__(self) -> None:
        for name in ("max_offset", "max_drop"):
            if int(getattr(self, name)) < 1:
                raise InputError(f"{name} = {getattr(self, name)!r}: must be at least 1")
        for name in (
            "drop_penalty",
            "end_penalty",
            "clip",
            "sure_evidence",
            "noise_fraction",
            "image_clip",
            "jolt",
            "frame_evidence",
            "min_response",
            "own_drop_evidence",
        ):
            if not getattr(self, name) > 0:
                raise InputError(f"{name} = {getattr(self, name)!r}: must be positive")

    @property
    def sure_margin(self) -> float:
        return 2.0 * self.drop_penalty + self.sure_evidence


@dataclass(frozen=True)
class StreamSignal:
    """One stream's per-frame signal: image shifts, their running sum, log motion energy at each
    lag and its trends.

    ``energy[k, m - 1]`` is the log motion energy between frames k - m and k (NaN where
    unknown); ``trends[h, k]`` the median of the lag-1 one over frames k - h..k + h, and
    ``reach[k]`` the largest h whose window lies inside the stream (at most half the
    running-median window). The energy minus a trend cancels the two cameras' exposure and
    noise levels. Shifts over an interval that starts or ends at a ``jolted`` frame are NaN
    (no evidence). ``drops`` is the stream's own evidence of a drop before each frame
    (:func:`_own_drops`); the trends are taken over moments, frames moved on by the drops it
    makes clear.
    """

    shifts: np.ndarray  # (N, 3): pan, tilt and roll shift (px) from the frame before
    cumulative: (
        np.ndarray
    )  # (N + 1, 3): cumulative[k + 1] = sum of shifts[0..k] (frame 0's counted as 0)
    unknown: np.ndarray  # (N + 1, 3): how many of shifts[0..k] are unknown (NaN), likewise
    variance: (
        np.ndarray
    )  # (N + 1, 3): running sum of the shifts' noise factors (:func:`_view_shifts`)
    energy: np.ndarray  # (N, MOTION_LAGS)
    trends: np.ndarray  # (H + 1, N)
    reach: np.ndarray  # (N,) int
    jolted: np.ndarray  # (N,) bool: the frame's view is off its neighbours' (:func:`_jolted`)
    measured: np.ndarray  # (N, 3): the shifts as measured, whatever the peaks (for the jolts)
    drops: np.ndarray  # (N,): log odds of frames missing just before each frame (_own_drops)

    @property
    def frame_count(self) -> int:
        return int(self.shifts.shape[0])

    def detrended(self, frames: np.ndarray, steps: int, h: np.ndarray | None = None) -> np.ndarray:
        """Log energy of ``frames`` at lag ``steps`` minus its trend over ``+-h`` frames (default:
        each frame's reach); NaN where unknown."""
        k = np.asarray(frames)
        if steps > self.energy.shape[1]:
            return np.full(k.shape, np.nan)
        h = self.reach[k] if h is None else h
        return self.energy[k, steps - 1] - self.trends[h, k]

    def factor(self, frames: np.ndarray, steps: int) -> np.ndarray:
        """``(len(frames), 3)``: the mean noise factor of the shifts from frame k - steps to k
        (1 where a frame's halves both peak at 1; NaN where unknown)."""
        k = np.asarray(frames)
        out = np.full((k.size, 3), np.nan)
        ok = k - steps >= 0
        out[ok] = (self.variance[k[ok] + 1] - self.variance[k[ok] + 1 - steps]) / steps
        return out

    def over(self, frames: np.ndarray, steps: int) -> np.ndarray:
        """``(len(frames), 4)``: shifts from frame k - steps to k, and the detrended log energy at
        that lag."""
        k = np.asarray(frames)
        out = np.full((k.size, 4), np.nan)
        ok = k - steps >= 0
        out[ok, :3] = self.cumulative[k[ok] + 1] - self.cumulative[k[ok] + 1 - steps]
        gaps = self.unknown[k[ok] + 1] - self.unknown[k[ok] + 1 - steps] > 0
        out[ok, :3] = np.where(gaps, np.nan, out[ok, :3])
        out[ok & (self.jolted[k] | self.jolted[np.maximum(k - steps, 0)]), :3] = np.nan
        out[ok, 3] = self.detrended(k[ok], steps)
        return out


def stream_signal(
    index: StreamIndex,
    settings: AlignSettings = AlignSettings(),
    jolted: np.ndarray | None = None,
    knocked: np.ndarray | None = None,
) -> StreamSignal:
    """The shifts and detrended log motion energies of an indexed stream; the shifts of
    ``jolted`` frames (:func:`_jolted` on the shifts that count) are left out and their energy
    is not in the trend; ``knocked`` frames (jolted by the shifts as measured, whatever their
    peaks; default ``jolted``) whose whole view moved (both halves alike) are jolted too, and
    their energy is left out.

    The trends are running medians over moments: each frame's index plus the frames its
    stream clearly missed before it (its own energy's odds of a drop over ``CLEAR_DROP``),
    the missing moments interpolated, so that the two streams' windows around a simultaneous
    pair span the same time; over frames, a window beside a drop reaches further in time,
    which biases the trend where the energy varies, exactly where the drop must be placed.
    A drop this misses is one the energy hardly shows, and then it hardly biases the trend
    either."""
    shifts, factors = _view_shifts(index, settings.min_response)
    measured = _view_shifts(index, -np.inf)[0]  # a jolt's phase correlation may peak low too
    energy = np.log(index.motion.astype(np.float64) + settings.noise_floor)
    cumulative = np.vstack([np.zeros((1, 3)), np.cumsum(np.nan_to_num(shifts), axis=0)])
    unknown = np.vstack([np.zeros((1, 3)), np.cumsum(np.isnan(shifts), axis=0)])
    variance = np.vstack([np.zeros((1, 3)), np.cumsum(np.nan_to_num(factors), axis=0)])
    if jolted is None:
        jolted = np.zeros(shifts.shape[0], dtype=bool)
    # a knock moves the whole view (both halves alike: little roll), and its image change is
    # not the rig's; a phase correlation that failed in one half leaves the energy true
    d = np.nan_to_num(np.abs(_deviation(measured)), nan=0.0)
    knocked = jolted if knocked is None else knocked
    moved = knocked & (d[:, 2] <= 0.5 * np.maximum(d[:, 0], d[:, 1]))
    jolted = jolted | moved  # a knocked view's shifts are not the rig's either, whatever peaks
    for m in range(1, energy.shape[1] + 1):
        energy[moved, m - 1] = np.nan
        energy[m:, m - 1][moved[:-m]] = np.nan
    n, half = energy.shape[0], max(settings.energy_window // 2, 0)
    lag1 = energy[:, 0]
    valid = np.isfinite(lag1) & ~jolted  # the trend of the rig's motion, not of a jolt
    drops, sizes = _own_drops(energy, settings.max_drop, settings.energy_window)
    clear = drops > CLEAR_DROP
    k = np.arange(n) + np.cumsum(np.where(clear, sizes, 0))  # moments
    valid &= ~clear  # the energy into a frame after a drop spans more than one frame time
    if valid.sum() >= 3:
        # the missing moments filled in between their neighbours, as a whole stream has them
        filled = np.interp(np.arange(int(k[-1]) + 1), k[valid], lag1[valid])
        trends = np.stack([_running_median(filled, 2 * h + 1)[k] for h in range(half + 1)])
    else:
        trends = np.zeros((half + 1, n))
    reach = np.minimum(half, np.minimum(k - k[0], k[-1] - k)).astype(np.int64)
    return StreamSignal(
        shifts, cumulative, unknown, variance, energy, trends, reach, jolted, measured, drops
    )


def _view_shifts(index: StreamIndex, min_response: float) -> tuple[np.ndarray, np.ndarray]:
    """``(N, 3)`` pan, tilt and roll shifts from the frame before (NaN where unknown), and the
    noise factor of each: its variance relative to a frame whose halves both peak at 1.

    A half's phase correlation peaks lower the less texture it locks on (sky, a blank
    wall), and its shift is noisier: on the generated seeds the error of a true pair's
    shift grows as 1 / peak^2 (median 0.13 px at a peak over 0.9, 0.22 at 0.7-0.8, 0.39 at
    0.5-0.6), so a half's variance factor is 1 / peak^4, and a half peaking under
    ``min_response`` has no shift. Weak halves then carry little evidence rather than
    evidence against the true match. Pan is the mean of the halves' horizontal shifts (one
    half's alone when the other has none); tilt and roll need both halves.
    """
    halves = np.asarray(index.shifts, dtype=np.float64).reshape(-1, 4).copy()
    peaks = np.asarray(index.responses, dtype=np.float64).reshape(-1, 2).copy()
    with np.errstate(invalid="ignore"):
        weak = ~(peaks >= min_response)
    halves[:, 0:2][weak[:, 0]] = np.nan
    halves[:, 2:4][weak[:, 1]] = np.nan
    peaks[weak] = np.nan
    u = 1.0 / peaks**4  # each half's variance factor (NaN: no shift)
    with warnings.catch_warnings():
        warnings.simplefilter("ignore", RuntimeWarning)  # both halves weak: NaN, as meant
        pan = np.nanmean(halves[:, [0, 2]], axis=1)
    pan_factor = np.where(np.isnan(u).any(axis=1), np.fmax(u[:, 0], u[:, 1]), u.sum(axis=1) / 2)
    shifts = np.column_stack([pan, (halves[:, 1] + halves[:, 3]) / 2, halves[:, 3] - halves[:, 1]])
    # the variance of a mean of two halves is a quarter of their sum, of a difference the
    # sum: relative to halves peaking at 1, the pan's and tilt's factor is their mean, the
    # roll's too
    factors = np.column_stack([pan_factor, u.sum(axis=1) / 2, u.sum(axis=1) / 2])
    return shifts, factors


def _deviation(shifts: np.ndarray) -> np.ndarray:
    """Each frame's view (the running sum of the shifts) minus the mean of its neighbours' views
    (NaN at the ends and where a shift is unknown)."""
    out = np.full(shifts.shape, np.nan)
    out[1:-1] = (shifts[1:-1] - shifts[2:]) / 2.0
    return out


def _jolted(
    a: np.ndarray, b: np.ndarray, offsets: np.ndarray, limit: float, noise: np.ndarray
) -> tuple[np.ndarray, np.ndarray]:
    """Frames of each stream (shifts ``a``, ``b``) jolted: the view lies off its neighbours' by
    more than ``limit`` times the stream's spread of shifts (at least the same-moment
    ``noise``), no frame of the other stream within the band deviates alike, and at least
    JOLT_RUN such frames follow each other.

    One camera knocked, or a phase correlation that failed on a featureless view, moves one
    stream's measured view and not the other's; a drop changes one frame's speed (two
    frames deviate), and the rig's own sudden motion is seen by both cameras.
    """
    da, db = _deviation(a), _deviation(b)

    def flags(d: np.ndarray, other: np.ndarray, shifts: np.ndarray, band: np.ndarray):
        spread = np.maximum(_spread(shifts), noise)
        with np.errstate(invalid="ignore"):
            z = np.nan_to_num(np.abs(d - np.nanmedian(d, axis=0)) / spread, nan=0.0)
        out = np.max(z, axis=1) > limit
        for k in np.flatnonzero(out):
            j = k + band
            j = j[(j >= 0) & (j < other.shape[0])]
            tolerance = np.maximum(limit * noise, 0.25 * np.abs(d[k]))
            alike = np.all(np.abs(other[j] - d[k]) <= tolerance, axis=1)
            out[k] = not alike.any()
        return ndimage.binary_opening(out, np.ones(JOLT_RUN, bool))  # runs of JOLT_RUN or more

    return flags(da, db, a, offsets), flags(db, da, b, -offsets)


def _running_median(x: np.ndarray, size: int) -> np.ndarray:
    """Median of the frames within ``size // 2`` of each frame that exist.

    Near a stream's first and last frames the window is cut short rather than padded
    with the edge frame's value: padding weighs that one frame up to half the window,
    which biases the detrended energy there, and the two streams' ends are at different
    moments, so their energies then disagree exactly at the ends of the overlap.
    """
    half = max(int(size) // 2, 0)
    padded = np.concatenate([np.full(half, np.nan), x, np.full(half, np.nan)])
    windows = np.lib.stride_tricks.sliding_window_view(padded, 2 * half + 1)
    return np.nanmedian(windows, axis=1)


def _spread(x: np.ndarray) -> np.ndarray:
    """Robust standard deviation of each column (MAD), ignoring NaN."""
    med = np.nanmedian(x, axis=0)
    return 1.4826 * np.nanmedian(np.abs(x - med), axis=0)


class _Scorer:
    """Log-likelihood ratio "same moment" vs "unrelated moments" of (left i, right i + offset),
    clipped.

    A step that skips ``a`` left frames (right frames missing) compares right frame
    j's shift and energy with the left stream's over ``a + 1`` frames, which the
    right camera's interval spanned; one that skips ``b`` right frames the other
    way round. ``noise`` is the per-component spread of the difference of two
    simultaneous frames' signals; unrelated frames differ by both streams' spreads.

    Each row is calibrated (:func:`_row_calibration`): ``lift[i]`` is subtracted from
    every score of left frame i, whatever the step, and ``plain`` holds the
    calibrated scores of plain steps. Each right frame is then calibrated likewise
    (:func:`_column_calibration`, ``lift_right[j]`` off every score entering right frame
    j) on the best score of any step entering each cell: a right frame that follows a
    drop fits only the step that skips, and is not unlike every candidate.
    """

    CACHE_BYTES = 64 * 1024 * 1024

    def __init__(
        self,
        left: StreamSignal,
        right: StreamSignal,
        offsets: np.ndarray,
        noise: np.ndarray,
        settings: AlignSettings,
        image: np.ndarray | None = None,
        neighbour: bool = False,
    ):
        self.left, self.right, self.offsets, self.settings = left, right, offsets, settings
        self.image = image
        base_l = left.over(np.arange(left.frame_count), 1)
        base_r = right.over(np.arange(right.frame_count), 1)
        self.change = (
            (_local_change(base_l).astype(np.float32), _local_change(base_r).astype(np.float32))
            if neighbour
            else None
        )
        spread_r = np.sqrt(_spread(base_l) ** 2 + _spread(base_r) ** 2)
        spread_r = np.where(np.isfinite(spread_r), spread_r, 1.0)
        self.m2 = np.maximum(noise, 1e-6) ** 2
        self.r2 = np.maximum(spread_r, np.maximum(noise, 1e-6) * 1.01) ** 2
        self.lift = np.zeros(left.frame_count, dtype=np.float32)
        self.lift_right = np.zeros(right.frame_count, dtype=np.float32)
        self.plain = self.matrix()
        self.lift = _row_calibration(self.plain)
        self.plain = np.where(self.plain > NEG / 2, self.plain - self.lift[:, None], NEG).astype(
            np.float32
        )
        best = self.plain.copy()
        # the scores of steps that skip frames are kept whole when they fit in CACHE_BYTES (the
        # alignment's passes read them again), else computed again by blocks of rows
        keep = 2 * settings.max_drop * self.plain.nbytes <= self.CACHE_BYTES
        self.cache: dict[tuple[int, int], np.ndarray] = {}
        for skips in [(a, 0) for a in range(1, settings.max_drop + 1)] + [
            (0, b) for b in range(1, settings.max_drop + 1)
        ]:
            for lo in range(0, left.frame_count, 1024):
                hi = min(left.frame_count, lo + 1024)
                scores = self.matrix(*skips, lo=lo, hi=hi)
                best[lo:hi] = np.maximum(best[lo:hi], scores)
                if keep:
                    self.cache.setdefault(skips, np.empty_like(self.plain))[lo:hi] = scores
        self.lift_right = _column_calibration(best, offsets, right.frame_count)
        j = np.clip(
            np.arange(left.frame_count)[:, None] + offsets[None, :], 0, right.frame_count - 1
        )
        for scores in [self.plain, *self.cache.values()]:
            scores[:] = np.where(scores > NEG / 2, scores - self.lift_right[j], NEG)

    def entered(self, skip_left: int, skip_right: int, lo: int, hi: int) -> np.ndarray:
        """:meth:`matrix` of a step with these skips, from the cache when it is kept."""
        if (skip_left, skip_right) in self.cache:
            return self.cache[(skip_left, skip_right)][lo:hi]
        return self.matrix(skip_left, skip_right, lo, hi)

    def matrix(
        self, skip_left: int = 0, skip_right: int = 0, lo: int = 0, hi: int | None = None
    ) -> np.ndarray:
        """Scores ``(hi - lo, len(offsets))`` of left frames ``lo..hi - 1`` against each band
        column, entered by a step with these skips (NEG outside the right stream), float32."""
        n, m = self.left.frame_count, self.right.frame_count
        hi = n if hi is None else min(int(hi), n)
        b = self.right.over(np.arange(m), 1 + skip_right).astype(np.float32)
        fb = self.right.factor(np.arange(m), 1 + skip_right).astype(np.float32)
        out = np.full((hi - lo, self.offsets.size), NEG, dtype=np.float32)
        clip = self.settings.clip
        m2_plain = self.m2.astype(np.float32)
        r2 = self.r2.astype(np.float32)
        for start in range(lo, hi, 1024):  # chunks of rows bound the memory of long footage
            rows = np.arange(start, min(hi, start + 1024))
            a = self.left.over(rows, 1 + skip_left).astype(np.float32)
            j = rows[:, None] + self.offsets[None, :]
            ok = (j >= 0) & (j < m)
            jc = np.clip(j, 0, m - 1)
            diff = a[:, None, :] - b[jc]
            # both energies detrended over the same span of time: the window both streams
            # have whole around this pair (a one-sided one near an end is biased)
            h = np.minimum(self.left.reach[rows][:, None], self.right.reach[jc])
            energy = self.left.detrended(
                np.broadcast_to(rows[:, None], h.shape), 1 + skip_left, h
            ) - self.right.detrended(jc, 1 + skip_right, h)
            diff[:, :, 3] = np.where(np.isnan(a[:, None, 3]) | np.isnan(b[jc, 3]), np.nan, energy)
            # each pair's same-moment variance of the shifts: the two frames' noise factors'
            # mean (:func:`_view_shifts`; 0 or NaN where a shift is unknown, and then the
            # difference is NaN too), at most the unrelated moments' (no evidence)
            m2 = np.empty_like(diff)
            m2[:, :, :3] = self.left.factor(rows, 1 + skip_left).astype(np.float32)[:, None, :]
            m2[:, :, :3] += fb[jc]
            m2[:, :, :3] *= 0.5
            m2[:, :, :3][~(m2[:, :, :3] > 0)] = 1.0
            m2[:, :, :3] *= m2_plain[:3]
            np.minimum(m2[:, :, :3], r2[:3] / 1.01, out=m2[:, :, :3])
            m2[:, :, 3] = m2_plain[3]
            if self.change is None:
                alt = np.broadcast_to(r2, diff.shape)
            else:  # the alternative is the neighbouring moment (:func:`_local_change`)
                alt = self.change[0][rows][:, None, :] + self.change[1][jc]
                alt *= 0.5
                np.nan_to_num(alt, copy=False, nan=np.inf)
                alt = np.clip(alt, 1.01 * m2, r2)
            llr = 0.5 * np.log(alt / m2) - 0.5 * diff**2 * (1.0 / m2 - 1.0 / alt)
            np.nan_to_num(llr, copy=False, nan=0.0)
            llr = np.clip(llr, -clip, clip).sum(axis=2)
            if self.image is not None:
                llr += self.image[rows]
            llr -= self.lift[rows][:, None]
            llr -= self.lift_right[jc]
            out[rows - lo] = np.where(ok, llr, NEG)
        return out


def _local_change(signal: np.ndarray) -> np.ndarray:
    """``(N, 4)``: each frame's mean squared change of its signal (``over(k, 1)``) to the frames
    before and after it, averaged over +-2 frames (NaN where unknown).

    Against the neighbouring moment rather than an unrelated one, a pair's difference
    spreads by the same-moment noise plus this change: where the rig's motion is smooth
    (a steady pan, an even motion energy) the frames next to the true match look nearly
    the same, and their evidence against it is small.
    """
    step = np.diff(signal, axis=0) ** 2
    pad = np.full((1, signal.shape[1]), np.nan)
    both = np.stack([np.vstack([pad, step]), np.vstack([step, pad])])
    with warnings.catch_warnings():
        warnings.simplefilter("ignore", RuntimeWarning)  # all NaN: unknown, as meant
        change = np.nanmean(both, axis=0)
        padded = np.vstack(
            [np.full((2, signal.shape[1]), np.nan), change, np.full((2, signal.shape[1]), np.nan)]
        )
        windows = np.lib.stride_tricks.sliding_window_view(padded, 5, axis=0)
        return np.nanmean(windows, axis=2)


def _column_calibration(scores: np.ndarray, offsets: np.ndarray, n_right: int) -> np.ndarray:
    """:func:`_row_calibration` for the right frames: right frame j's candidates are the cells
    ``(i, k)`` of ``scores`` with ``i + offsets[k] = j`` (a right frame unlike all of them: the
    right camera's jolt, a near object in its view alone)."""
    j = np.arange(scores.shape[0])[:, None] + offsets[None, :]
    inside = (j >= 0) & (j < n_right)
    columns = np.full((n_right, offsets.size), NEG, dtype=np.float64)
    columns[j[inside], np.nonzero(inside)[1]] = scores[inside]
    return _row_calibration(columns)


def _row_calibration(scores: np.ndarray) -> np.ndarray:
    """What to subtract from each row's scores so that its candidates' mean likelihood ratio is
    at least 1.

    Nearly every candidate in a row is an unrelated moment, and the likelihood ratio of
    unrelated moments averages 1 when the model fits (its mean under the denominator), so
    the log of the band's mean ratio is about 0, or above where the true match or look-alike
    moments stand out. A row where it is below 0 is unlike every candidate (a near object
    in one view, a failed phase correlation): the model does not fit that frame, and
    uncorrected it would count as evidence against every match, so that leaving the frame
    unmatched through a pair of needless drops would pay. Such a row is shifted up to a
    mean ratio of 1: it carries no timing, for or against.
    """
    valid = scores > NEG / 2
    top = np.max(np.where(valid, scores, -np.inf), axis=1)
    top = np.where(np.isfinite(top), top, 0.0)
    total = np.sum(np.where(valid, np.exp(scores - top[:, None]), 0.0), axis=1)
    count = valid.sum(axis=1)
    with np.errstate(divide="ignore"):
        mean = top + np.log(np.where(count > 0, total / np.maximum(count, 1), 1.0))
    return np.minimum(np.where(count > 0, mean, 0.0), 0.0).astype(np.float32)


def image_distance(left: StreamIndex, right: StreamIndex, offsets: np.ndarray) -> np.ndarray | None:
    """``1 - NCC`` of the row profiles of left i and right i + offsets[k] (NaN outside); None
    without profiles. Float32, ``(N_L, len(offsets))``; in chunks of rows to bound the memory."""
    pl, pr = left.profiles, right.profiles
    n, m = left.frame_count, right.frame_count
    if pl.shape[0] != n or pr.shape[0] != m or n == 0 or m == 0:
        return None
    out = np.full((n, offsets.size), np.nan, dtype=np.float32)
    for k, o in enumerate(offsets):
        lo, hi = max(0, -int(o)), min(n, m - int(o))
        for start in range(lo, hi, 4096):
            stop = min(hi, start + 4096)
            a = pl[start:stop].astype(np.float32)
            b = pr[start + o : stop + o].astype(np.float32)
            out[start:stop, k] = 1.0 - np.einsum("ij,ij->i", a, b)
    return out


def _image_llr(
    distance: np.ndarray, same: tuple[float, float], settings: AlignSettings
) -> np.ndarray:
    """Log-likelihood ratio "same moment" vs "unrelated moments" of the profiles' distance, clipped.

    ``same`` is the typical distance of simultaneous frames and its spread; excess over it
    is half-normal with that spread at the same moment, with the band's spread otherwise.
    """
    e0, s0 = same
    valid = distance[np.isfinite(distance)]
    s1 = max(
        float(1.4826 * np.median(np.abs(valid - np.median(valid)))) if valid.size else 1.0, 2.0 * s0
    )
    excess = np.maximum(np.nan_to_num(distance, nan=e0) - e0, 0.0)
    llr = math.log(s1 / s0) - 0.5 * excess**2 * (1.0 / s0**2 - 1.0 / s1**2)
    return np.clip(llr, -settings.image_clip, settings.image_clip).astype(np.float32)


def _image_trust(distance: np.ndarray, rows: np.ndarray, cols: np.ndarray) -> float:
    """Weight of the profiles' evidence: 1 when, along the first pass's sure matches, the matched
    right frame is nearly always closer than both its neighbours (90 % or more), 0 at 50 %.

    When the rig moves along its baseline, the right camera reaches the left camera's
    viewpoint a few frames later and the profiles favour that frame over the simultaneous
    one: they then carry no timing at the one-frame scale and the image shifts decide.
    """
    inside = (cols >= 1) & (cols < distance.shape[1] - 1)
    rows, cols = rows[inside], cols[inside]
    if rows.size < 20:
        return 1.0
    here = distance[rows, cols]
    nearest = np.minimum(distance[rows, cols - 1], distance[rows, cols + 1])
    ok = np.isfinite(here) & np.isfinite(nearest)
    hit = float(np.mean(here[ok] < nearest[ok])) if ok.any() else 1.0
    return float(np.clip((hit - 0.5) / 0.4, 0.0, 1.0))


def _calibrated(image: np.ndarray, offsets: np.ndarray, n_right: int) -> np.ndarray:
    """The profiles' log-likelihood ratios with each left frame's row, then each right frame's
    candidates, raised to a mean likelihood ratio of at least 1 (:func:`_row_calibration`).

    A frame whose profile is unlike every candidate's (a near tree in one view, a jolt of one
    camera) does not fit the same-moment model: its distances are evidence against every
    match alike, so they carry no timing and would only pay for needless drops.
    """
    j = np.arange(image.shape[0])[:, None] + offsets[None, :]
    inside = (j >= 0) & (j < n_right)
    rows = np.where(inside, image, NEG)
    rows = np.where(inside, rows - _row_calibration(rows)[:, None], NEG)
    lift = _column_calibration(rows, offsets, n_right)
    return np.where(inside, rows - lift[np.clip(j, 0, n_right - 1)], 0.0).astype(np.float32)


def _first_guess(distance: np.ndarray) -> tuple[float, float]:
    """Same-moment distance before any match is known: the rows' smallest, and a fifth of it."""
    with np.errstate(all="ignore"):
        best = np.nanmin(np.where(np.isfinite(distance), distance, np.inf), axis=1)
    best = best[np.isfinite(best)]
    e0 = float(np.median(best)) if best.size else 0.1
    return e0, max(0.2 * e0, 0.005)


def _own_drops(energy: np.ndarray, max_drop: int, window: int) -> tuple[np.ndarray, np.ndarray]:
    """``(N,)`` log-likelihood ratio, from one stream's own log motion energy ``(N, lags)`` (3.1),
    that frames are missing between frame k - 1 and k (1..``max_drop`` of them, alike a
    priori) rather than none (0 where unknown), and ``(N,)`` the likeliest number missing.

    A drop of ``d`` frames makes the time between two consecutive frames ``d + 1`` frame
    times: the lag-1 energy into frame k is then like the neighbours' lag ``d + 1`` energies
    (frames k - 2 - d..k - 1 and k..k + 1 + d), not like their lag-1 ones (into k - 1 and
    k + 1). Each hypothesis is Gaussian in the log energy about the mean of its two
    references, with the stream's local spread (the running median over ``window`` frames of
    the lag-1 energy's distance to its neighbours', at least 0.02: 2 % of the energy) plus the
    references' own disagreement. Where the rig moves
    smoothly a drop stands out; where the motion is shake the lags differ little or the
    references disagree: little evidence either way.
    """
    e = energy
    n, lags = e.shape
    if n < 5 or lags < 2:
        return np.zeros(n), np.ones(n, dtype=np.int64)
    e1 = e[:, 0]
    before, after = np.full(n, np.nan), np.full(n, np.nan)
    before[1:], after[:-1] = e1[:-1], e1[1:]
    k = np.arange(n)
    with warnings.catch_warnings():
        warnings.simplefilter("ignore", RuntimeWarning)  # all NaN: unknown, as meant
        pad = np.full(max(window // 2, 0), np.nan)
        distance = np.concatenate([pad, np.abs(e1 - 0.5 * (before + after)), pad])
        windows = np.lib.stride_tricks.sliding_window_view(distance, 2 * pad.size + 1)
        local = np.maximum(1.4826 * np.nanmedian(windows, axis=1), 0.02) ** 2

        def log_density(a: np.ndarray, b: np.ndarray) -> np.ndarray:
            var = local + 0.25 * (a - b) ** 2
            return -0.5 * (e1 - 0.5 * (a + b)) ** 2 / var - 0.5 * np.log(var)

        none = log_density(before, after)
        sizes = []
        for d in range(1, min(max_drop, lags - 1) + 1):
            a = np.where(k - 2 - d >= 0, e[np.maximum(k - 1, 0), d], np.nan)
            b = np.full(n, np.nan)
            b[: n - 1 - d] = e[1 + d :, d]
            sizes.append(log_density(a, b))
        stack = np.stack(sizes)
        top = np.nanmax(stack, axis=0)
        some = top + np.log(np.nanmean(np.exp(stack - top), axis=0))
        size = 1 + np.argmax(np.nan_to_num(stack, nan=-np.inf), axis=0)
    return np.nan_to_num(some - none, nan=0.0), size
