"""Frame-to-frame alignment of two streams from their images: a monotonic path with drops (3.1).

Simultaneous frames of the rig's two cameras (30 mm apart) see the same shake and
the same motion: the image shifts from one frame to the next (pan, tilt and roll
from the two image halves' phase correlation, :mod:`annotations.footage`) are the
same time signal in both streams,
whatever the disparity and the exposure. Left frame ``i`` and right frame ``j``
are scored by how much likelier their shifts are under "same moment" than under
"unrelated moments" (a Gaussian log-likelihood ratio, each component clipped), with the log
motion energy (its deviation from the running median) as a third component.
A frame of either stream unlike every candidate in its band (a near object in one
view, one camera's jolt) is recalibrated to carry no timing rather than evidence
against every match (:func:`_row_calibration`, by left frame and then by right frame;
the row profiles' term likewise, :func:`_calibrated`), so the path does not skip it
through needless drops. A stretch of frames whose measured view jumps off its neighbours'
in one stream only (one camera knocked, a phase correlation failed) is *jolted*
(:func:`_jolted`, found after the first pass, when the shifts' noise is known): its shifts
are left out, as they are not the rig's, and its motion energy is kept out of the trend.

The alignment is the monotonic path through the (i, j) grid of the highest total
score (dynamic programming): consecutive left frames match consecutive right
frames, and a step may skip up to ``max_drop`` frames of either stream (a drop,
or a clock drift crossing half a frame), at a cost ``drop_penalty``. The offset
``j - i`` thus varies slowly. The path may start or end away from the streams'
first and last frames at a cost. Anchors (matches a person confirmed) are
frames the path must pass through. Container timestamps that are measured (not
index / fps) fix the drops they show: a step must skip exactly the frames a
timestamp gap says are missing.

Each left frame's *margin* is the best total score minus the best total of any
path that does not give it the same right frame (max-marginals, from a forward
and a backward pass): how much better the proposal is than the next candidate,
in log-likelihood units. An alternative one frame off needs two extra steps,
so the margin counts ``2 * drop_penalty`` of prior belief on top of the
images' evidence; a match is *sure* only when its margin exceeds that by
``sure_evidence``.
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from dataclasses import dataclass

import numpy as np

from pipeline.errors import InputError
from pipeline.progress import CancelToken, ProgressCallback, report

from .footage import StreamIndex

NEG = -1e18
JOLT_RUN = 3  # consecutive frames off their neighbours' that make a jolt (a drop makes two)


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
        ):
            if not getattr(self, name) > 0:
                raise InputError(f"{name} = {getattr(self, name)!r}: must be positive")

    @property
    def sure_margin(self) -> float:
        return 2.0 * self.drop_penalty + self.sure_evidence


@dataclass(frozen=True)
class Alignment:
    """The best path and each left frame's margin.

    ``right[i]`` is left frame i's right frame on the path (-1: none, its right frame
    is missing or outside the right stream); ``margin[i]`` the max-marginal margin of
    that choice; ``sure[i]`` whether it is clear. ``offsets`` are the band's
    ``j - i`` values and ``scores[i, k]`` the per-frame score of ``(i, i + offsets[k])``
    (``NEG`` outside the right stream), kept for plots.
    """

    right: np.ndarray  # (N_L,) int
    margin: np.ndarray  # (N_L,) float
    sure: np.ndarray  # (N_L,) bool
    total: float
    offsets: np.ndarray
    scores: np.ndarray
    right_count: int
    settings: AlignSettings

    @property
    def left_count(self) -> int:
        return int(self.right.size)

    def unsure_stretches(self) -> list[tuple[int, int]]:
        """Runs ``(first, last)`` of left frames whose proposal is not sure (matched or not)."""
        out: list[tuple[int, int]] = []
        for i in np.flatnonzero(~self.sure):
            if out and out[-1][1] == i - 1:
                out[-1] = (out[-1][0], int(i))
            else:
                out.append((int(i), int(i)))
        return out


# ----------------------------------------------------------------------------------- signals
@dataclass(frozen=True)
class StreamSignal:
    """One stream's per-frame signal: image shifts, their running sum, log motion energy at each
    lag and its trends.

    ``energy[k, m - 1]`` is the log motion energy between frames k - m and k (NaN where
    unknown); ``trends[h, k]`` the median of the lag-1 one over frames k - h..k + h, and
    ``reach[k]`` the largest h whose window lies inside the stream (at most half the
    running-median window). The energy minus a trend cancels the two cameras' exposure and
    noise levels. Shifts over an interval that starts or ends at a ``jolted`` frame are NaN
    (no evidence).
    """

    shifts: np.ndarray  # (N, 3): pan, tilt and roll shift (px) from the frame before
    cumulative: (
        np.ndarray
    )  # (N + 1, 3): cumulative[k + 1] = sum of shifts[0..k] (frame 0's counted as 0)
    energy: np.ndarray  # (N, MOTION_LAGS)
    trends: np.ndarray  # (H + 1, N)
    reach: np.ndarray  # (N,) int
    jolted: np.ndarray  # (N,) bool: the frame's view is off its neighbours' (:func:`_jolted`)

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

    def over(self, frames: np.ndarray, steps: int) -> np.ndarray:
        """``(len(frames), 4)``: shifts from frame k - steps to k, and the detrended log energy at
        that lag."""
        k = np.asarray(frames)
        out = np.full((k.size, 4), np.nan)
        ok = k - steps >= 0
        out[ok, :3] = self.cumulative[k[ok] + 1] - self.cumulative[k[ok] + 1 - steps]
        out[ok & (self.jolted[k] | self.jolted[np.maximum(k - steps, 0)]), :3] = np.nan
        out[ok, 3] = self.detrended(k[ok], steps)
        return out


def stream_signal(
    index: StreamIndex, settings: AlignSettings = AlignSettings(), jolted: np.ndarray | None = None
) -> StreamSignal:
    """The shifts and detrended log motion energies of an indexed stream; the shifts of
    ``jolted`` frames (:func:`_jolted`) are left out and their energy is not in the trend."""
    halves = np.asarray(index.shifts, dtype=np.float64).reshape(-1, 4)
    shifts = np.column_stack(
        [
            (halves[:, 0] + halves[:, 2]) / 2,
            (halves[:, 1] + halves[:, 3]) / 2,
            halves[:, 3] - halves[:, 1],
        ]
    )
    energy = np.log(index.motion.astype(np.float64) + settings.noise_floor)
    cumulative = np.vstack([np.zeros((1, 3)), np.cumsum(np.nan_to_num(shifts), axis=0)])
    if jolted is None:
        jolted = np.zeros(shifts.shape[0], dtype=bool)
    n, half = energy.shape[0], max(settings.energy_window // 2, 0)
    lag1 = energy[:, 0]
    valid = np.isfinite(lag1) & ~jolted  # the trend of the rig's motion, not of a jolt
    if valid.sum() >= 3:
        filled = np.interp(np.arange(n), np.flatnonzero(valid), lag1[valid])
        trends = np.stack([_running_median(filled, 2 * h + 1) for h in range(half + 1)])
    else:
        trends = np.zeros((half + 1, n))
    k = np.arange(n)
    reach = np.minimum(half, np.minimum(k, n - 1 - k)).astype(np.int64)
    return StreamSignal(shifts, cumulative, energy, trends, reach, jolted)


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
        run = np.convolve(out.astype(int), np.ones(JOLT_RUN, dtype=int), mode="valid")
        keep = np.zeros_like(out)
        for k in np.flatnonzero(run == JOLT_RUN):
            keep[k : k + JOLT_RUN] = True
        return keep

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


def _band(
    n_left: int, n_right: int, anchors: Sequence[tuple[int, int]], settings: AlignSettings
) -> np.ndarray:
    """The offsets ``j - i`` searched: around the anchors (spread, drops, drift), else
    +-max_offset."""
    if anchors:
        d = [b - a for a, b in anchors]
        extent = max(n_left, n_right)
        slack = settings.max_drop * 4 + int(math.ceil(0.0015 * extent)) + 2
        lo, hi = min(d) - slack, max(d) + slack
    else:
        lo, hi = -settings.max_offset, settings.max_offset
    lo, hi = max(lo, -(n_left - 1)), min(hi, n_right - 1)
    return np.arange(lo, hi + 1)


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

    def __init__(
        self,
        left: StreamSignal,
        right: StreamSignal,
        offsets: np.ndarray,
        noise: np.ndarray,
        settings: AlignSettings,
        image: np.ndarray | None = None,
    ):
        self.left, self.right, self.offsets, self.settings = left, right, offsets, settings
        self.image = image
        base_l = left.over(np.arange(left.frame_count), 1)
        base_r = right.over(np.arange(right.frame_count), 1)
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
        for skips in [(a, 0) for a in range(1, settings.max_drop + 1)] + [
            (0, b) for b in range(1, settings.max_drop + 1)
        ]:
            for lo in range(0, left.frame_count, 1024):
                hi = min(left.frame_count, lo + 1024)
                best[lo:hi] = np.maximum(best[lo:hi], self.matrix(*skips, lo=lo, hi=hi))
        self.lift_right = _column_calibration(best, offsets, right.frame_count)
        j = np.clip(
            np.arange(left.frame_count)[:, None] + offsets[None, :], 0, right.frame_count - 1
        )
        self.plain = np.where(self.plain > NEG / 2, self.plain - self.lift_right[j], NEG).astype(
            np.float32
        )

    def matrix(
        self, skip_left: int = 0, skip_right: int = 0, lo: int = 0, hi: int | None = None
    ) -> np.ndarray:
        """Scores ``(hi - lo, len(offsets))`` of left frames ``lo..hi - 1`` against each band
        column, entered by a step with these skips (NEG outside the right stream), float32."""
        n, m = self.left.frame_count, self.right.frame_count
        hi = n if hi is None else min(int(hi), n)
        b = self.right.over(np.arange(m), 1 + skip_right)
        out = np.full((hi - lo, self.offsets.size), NEG, dtype=np.float32)
        clip = self.settings.clip
        half_log = 0.5 * np.log(self.r2 / self.m2)
        weight = 0.5 / self.r2 - 0.5 / self.m2
        for start in range(lo, hi, 1024):  # chunks of rows bound the memory of long footage
            rows = np.arange(start, min(hi, start + 1024))
            a = self.left.over(rows, 1 + skip_left)
            j = rows[:, None] + self.offsets[None, :]
            ok = (j >= 0) & (j < m)
            jc = np.clip(j, 0, m - 1)
            diff = a[:, None, :] - b[jc]
            # both energies detrended over the same span of time: the window both streams
            # have whole around this pair (a one-sided one near an end is biased)
            h = np.minimum(self.left.reach[rows][:, None], self.right.reach[jc])
            diff[:, :, 3] = self.left.detrended(
                np.broadcast_to(rows[:, None], h.shape), 1 + skip_left, h
            ) - self.right.detrended(jc, 1 + skip_right, h)
            diff[:, :, 3] = np.where(
                np.isnan(a[:, None, 3]) | np.isnan(b[jc, 3]), np.nan, diff[:, :, 3]
            )
            llr = np.clip(np.nan_to_num(diff**2 * weight + half_log, nan=0.0), -clip, clip).sum(
                axis=2
            )
            if self.image is not None:
                llr = llr + self.image[rows]
            llr = llr - self.lift[rows][:, None] - self.lift_right[jc]
            out[rows - lo] = np.where(ok, llr, NEG)
        return out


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


def _shifted(a: np.ndarray, s: int) -> np.ndarray:
    """``out[k] = a[k + s]`` (NEG where that is outside)."""
    out = np.full_like(a, NEG)
    if s >= 0:
        if s < a.size:
            out[: a.size - s] = a[s:]
    elif -s < a.size:
        out[-s:] = a[: a.size + s]
    return out


class _Grid:
    """The band, its scorer and the constraints shared by the forward and backward passes.

    Only the plain-step scores are kept whole (float32, for the plots); the scores of
    steps that skip frames are computed for ``BLOCK`` rows at a time, so the memory of
    long footage is a few (frames x offsets) arrays, not one per kind of step.
    """

    BLOCK = 256

    def __init__(
        self,
        scorer: _Scorer,
        n_right: int,
        anchors: Sequence[tuple[int, int]],
        gaps: dict[str, np.ndarray],
        settings: AlignSettings,
    ):
        self.scorer, self.offsets, self.settings = scorer, scorer.offsets, settings
        self.normal = scorer.plain
        self._block: tuple[int, dict[tuple[int, int], np.ndarray]] = (-1, {})
        n = self.normal.shape[0]
        self.n, self.m = n, n_right
        rows = np.arange(n)[:, None]
        j = rows + self.offsets[None, :]
        self.allowed = (j >= 0) & (j < n_right)
        self.anchor_rows = sorted(a for a, _ in anchors)
        for a, b in anchors:
            self.allowed[a] &= j[a] == b
        self.first = self.anchor_rows[0] if anchors else n - 1
        self.last = self.anchor_rows[-1] if anchors else 0
        self.first_j = min(b for _, b in anchors) if anchors else n_right - 1
        self.last_j = max(b for _, b in anchors) if anchors else 0
        # measured timestamps: gap[k] frames missing after frame k (-1 everywhere: no timestamps)
        self.gap_left, self.gap_right = gaps["left"], gaps["right"]
        self.prev_anchor = np.full(n, -1)
        self.next_anchor = np.full(n, n)
        for a in self.anchor_rows:
            self.prev_anchor[a + 1 :] = np.maximum(self.prev_anchor[a + 1 :], a)
            self.next_anchor[:a] = np.minimum(self.next_anchor[:a], a)
        K = settings.max_drop
        self.steps_in = (
            [(1, 0, 0)]
            + [(1 + a, a, 0) for a in range(1, K + 1)]
            + [(1, 0, b) for b in range(1, K + 1)]
        )

    def j(self, i: int) -> np.ndarray:
        """The right frame of each band column in row ``i``."""
        return i + self.offsets

    def start(self, i: int) -> np.ndarray:
        """Score of a path starting at each column of row ``i`` (NEG: it cannot start there)."""
        j = self.j(i)
        out = np.where((i == 0) | (j == 0), 0.0, -self.settings.end_penalty)
        out[(i > self.first) | (j > self.first_j) | ~self.allowed[i]] = NEG
        return out

    def end(self, i: int) -> np.ndarray:
        """Score of a path ending at each column of row ``i``."""
        j = self.j(i)
        out = np.where((i == self.n - 1) | (j == self.m - 1), 0.0, -self.settings.end_penalty)
        out[(i < self.last) | (j < self.last_j) | ~self.allowed[i]] = NEG
        return out

    def entered(self, skips: tuple[int, int], i: int) -> np.ndarray:
        """Row ``i`` of the scores entered by a step with these skips (blocks computed lazily)."""
        if skips == (0, 0):
            return self.normal[i]
        lo, block = self._block
        if not lo <= i < lo + self.BLOCK:
            lo = (i // self.BLOCK) * self.BLOCK
            block = {}
            self._block = (lo, block)
        if skips not in block:
            block[skips] = self.scorer.matrix(*skips, lo=lo, hi=lo + self.BLOCK)
        return block[skips][i - lo]

    def edge(self, i_to: int, rows_back: int, skip_left: int, skip_right: int) -> np.ndarray:
        """Cost plus score of entering each column of row ``i_to`` by this step (target's
        columns)."""
        i_from = i_to - rows_back
        penalty = -self.settings.drop_penalty if (skip_left or skip_right) else 0.0
        if self.gap_left[0] < 0 and self.gap_right[0] < 0:
            return penalty + self.entered((skip_left, skip_right), i_to)
        cost = np.full(self.offsets.size, penalty)
        if self.gap_left[0] >= 0 and self.gap_left[i_from] != skip_right:
            cost[:] = NEG  # the left timestamps say how many left frames are missing here
        if self.gap_right[0] >= 0:
            j_from = self.j(i_to) - 1 - skip_right
            ok = (j_from >= 0) & (j_from < self.m)
            want = np.full(self.offsets.size, -2)
            want[ok] = self.gap_right[j_from[ok]]
            cost[want != skip_left] = NEG
        return cost + self.entered((skip_left, skip_right), i_to)

    def step_allowed(self, i_to: int, rows_back: int) -> bool:
        """A step must not skip an anchor's left frame."""
        return i_to - rows_back >= 0 and self.prev_anchor[i_to] < i_to - rows_back + 1


def _forward(g: _Grid, cancel: CancelToken | None, progress, span: tuple[float, float]):
    """Best score of a path ending at each (i, k), and its back-pointer: the index of the step in
    ``g.steps_in`` that entered it (-1: the path starts there), int8."""
    n, width = g.n, g.offsets.size
    F = np.full((n, width), NEG)
    back = np.full((n, width), -1, dtype=np.int8)
    for i in range(n):
        if i % 200 == 0:
            report(
                progress,
                span[0] + (span[1] - span[0]) * i / max(1, n),
                "aligning the streams",
                cancel,
            )
        best = g.start(i) + g.normal[i]
        arg = np.full(width, -1, dtype=np.int8)
        for s, (rows_back, sl, sr) in enumerate(g.steps_in):
            if not g.step_allowed(i, rows_back):
                continue
            value = _shifted(F[i - rows_back], sl - sr) + g.edge(i, rows_back, sl, sr)
            better = value > best
            best = np.where(better, value, best)
            arg[better] = s
        F[i] = np.where(g.allowed[i] & (best > NEG / 2), best, NEG)
        back[i] = arg
    return F, back


def _backward(g: _Grid) -> np.ndarray:
    """Best score of the rest of a path from each (i, k) to its end, not counting (i, k) itself."""
    n = g.n
    B = np.full((n, g.offsets.size), NEG)
    for i in range(n - 1, -1, -1):
        best = g.end(i)
        for rows_back, sl, sr in g.steps_in:
            nxt = i + rows_back
            if nxt >= n or not g.step_allowed(nxt, rows_back):
                continue
            value = _shifted(B[nxt] + g.edge(nxt, rows_back, sl, sr), sr - sl)
            best = np.maximum(best, value)
        B[i] = np.where(g.allowed[i] & (best > NEG / 2), best, NEG)
    return B


def _skip_best(g: _Grid, F: np.ndarray, B: np.ndarray) -> np.ndarray:
    """For each left row, the best total of a path that leaves it unmatched."""
    n, K = g.n, g.settings.max_drop
    ends = np.array([np.max(F[i] + g.end(i)) for i in range(n)])
    starts = np.array([np.max(B[i] + g.start(i) + g.normal[i]) for i in range(n)])
    prefix = np.maximum.accumulate(np.concatenate([[NEG], ends[:-1]]))  # a path ending before row i
    suffix = np.maximum.accumulate(np.concatenate([starts[1:], [NEG]])[::-1])[
        ::-1
    ]  # one starting after it
    out = np.maximum(prefix, suffix)
    for a in range(1, K + 1):
        for i1 in range(1 + a, n):
            if not g.step_allowed(i1, 1 + a):
                continue
            value = float(np.max(F[i1 - 1 - a] + _shifted(B[i1] + g.edge(i1, 1 + a, a, 0), -a)))
            out[i1 - a : i1] = np.maximum(out[i1 - a : i1], value)
    return out


def _path(F: np.ndarray, back: np.ndarray, g: _Grid) -> tuple[np.ndarray, float]:
    right = np.full(g.n, -1, dtype=np.int64)
    best_col = np.empty(g.n, dtype=np.int64)
    best_end = np.empty(g.n)
    for r in range(g.n):
        ends = F[r] + g.end(r)
        best_col[r] = int(np.argmax(ends))
        best_end[r] = ends[best_col[r]]
    i = int(np.argmax(best_end))
    total, k = float(best_end[i]), int(best_col[i])
    if total <= NEG / 2:
        raise InputError(
            "the anchors cannot all lie on one alignment (too far apart for the drops and "
            "drift allowed, or crossing): check them"
        )
    while True:
        right[i] = int(g.j(i)[k])
        s = int(back[i, k])
        if s < 0:
            break
        rows_back, sl, sr = g.steps_in[s]
        i, k = i - rows_back, k + sl - sr
    return right, total


def align_streams(
    left: StreamIndex,
    right: StreamIndex,
    anchors: Sequence[tuple[int, int]] = (),
    settings: AlignSettings = AlignSettings(),
    progress: ProgressCallback | None = None,
    cancel: CancelToken | None = None,
) -> Alignment:
    """The best monotonic alignment of the streams through ``anchors``, with each left frame's
    margin.

    The same-moment noise is unknown at first: a first pass on the image shifts and
    motion energy alone assumes ``noise_fraction`` of the signal's spread; the second
    uses the spread of the differences along the first pass's sure matches and adds the
    row profiles' evidence, weighted by how often those matches are the profiles' nearest
    frame (:func:`_image_trust`): profiles that favour other frames (a featureless view, a
    rig moving along its baseline) are not believed.
    """
    anchors = sorted((int(a), int(b)) for a, b in anchors)
    sl, sr = stream_signal(left, settings), stream_signal(right, settings)
    offsets = _band(left.frame_count, right.frame_count, anchors, settings)
    gaps = {"left": _timestamp_gaps(left), "right": _timestamp_gaps(right)}
    base_l, base_r = sl.over(np.arange(sl.frame_count), 1), sr.over(np.arange(sr.frame_count), 1)
    spread = np.sqrt((_spread(base_l) ** 2 + _spread(base_r) ** 2) / 2.0)
    spread = np.where(np.isfinite(spread), spread, 1.0)
    noise = spread * settings.noise_fraction * math.sqrt(2.0)
    distance = image_distance(left, right, offsets)
    same = _first_guess(distance) if distance is not None else (0.0, 1.0)
    trust = 0.0  # how far the profiles are believed: not before the shifts' pass checked them
    result = None
    for attempt in range(2):
        span = (0.5 * attempt, 0.5 * attempt + 0.4)
        image = None
        if distance is not None and trust:
            image = _calibrated(_image_llr(distance, same, settings), offsets, right.frame_count)
            image = image * trust
        scorer = _Scorer(sl, sr, offsets, noise, settings, image)
        g = _Grid(scorer, right.frame_count, anchors, gaps, settings)
        F, back = _forward(g, cancel, progress, span)
        B = _backward(g)
        path, total = _path(F, back, g)
        skip = _skip_best(g, F, B)
        margin = np.zeros(g.n)
        for i in range(g.n):
            T = np.where((F[i] > NEG / 2) & (B[i] > NEG / 2), F[i] + B[i], NEG)
            if path[i] >= 0:
                k = int(path[i] - i - offsets[0])
                others = np.delete(T, k)
                alt = max(float(others.max()) if others.size else NEG, float(skip[i]))
                margin[i] = T[k] - alt
            else:
                margin[i] = total - float(T.max())
        margin = np.minimum(margin, 1e6)
        sure = margin >= settings.sure_margin
        result = Alignment(
            path, margin, sure, total, offsets, g.normal, right.frame_count, settings
        )
        matched = np.flatnonzero((path >= 0) & sure)
        if attempt == 0 and matched.size >= 20:
            diff = base_l[matched] - base_r[path[matched]]
            estimate = np.sqrt(np.nanmedian(diff**2, axis=0) / 0.4549)  # median of chi2(1) = 0.4549
            if np.all(np.isfinite(estimate)):
                noise = np.maximum(estimate, 1e-3 * spread)
            jl, jr = _jolted(sl.shifts, sr.shifts, offsets, settings.jolt, noise[:3])
            sl, sr = stream_signal(left, settings, jl), stream_signal(right, settings, jr)
            if distance is not None:
                e = distance[matched, path[matched] - matched - offsets[0]]
                e = e[np.isfinite(e)]
                if e.size >= 20:
                    e0 = float(np.median(e))
                    same = (e0, max(float(1.4826 * np.median(np.abs(e - e0))), 0.05 * e0, 1e-3))
                trust = _image_trust(distance, matched, path[matched] - matched - offsets[0])
        else:
            break
    report(progress, 1.0, "aligned", cancel)
    assert result is not None  # the first attempt sets it
    return result


def _timestamp_gaps(index: StreamIndex) -> np.ndarray:
    """Frames missing after each frame by the container's measured timestamps; all -1 when there are
    none."""
    n = index.frame_count
    if index.timestamps is None or index.timestamps_synthetic or n < 3:
        return np.full(n, -1)
    dt = np.diff(index.timestamps)
    nominal = float(np.median(dt))
    if nominal <= 0:
        return np.full(n, -1)
    gaps = np.zeros(n, dtype=np.int64)
    gaps[:-1] = np.maximum(0, np.rint(dt / nominal).astype(np.int64) - 1)
    return gaps
