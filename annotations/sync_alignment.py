"""Frame-to-frame alignment of two streams from their images: a monotonic path with drops (3.1).

The scores of every left/right frame pair (image shifts, motion energy and row
profiles, calibrated) are :mod:`annotations.sync_scoring`'s.

The alignment is the monotonic path through the (i, j) grid of the highest total
score (dynamic programming): consecutive left frames match consecutive right
frames, and a step may skip up to ``max_drop`` frames of either stream (a drop,
or a clock drift crossing half a frame), at a cost ``drop_penalty`` less the evidence of a
drop at that frame in the stream's own motion energy (bounded to ``+-own_drop_evidence``,
:func:`annotations.sync_scoring._own_drops`): where the rig moves smoothly, frames one apart
look alike in both streams and their comparison hardly says where a drop lies, but the stream
that dropped shows a doubled interval there. The offset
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
``sure_evidence``. The margin is taken on scores bounded to ``+-frame_evidence``
per frame: the two cameras share errors (on a moving rig each sees the other's
viewpoint a fraction of a frame apart), so one frame's large score is not that
much independent evidence, and moving a drop by a few frames costs no prior but what the
streams' own energy says of a drop at either place (each stream's alone: not an error the
cameras share). Those
scores weigh each pair against the neighbouring moment rather than an unrelated one
(:func:`annotations.sync_scoring._local_change`): where the rig moves smoothly the
frames beside the true match look nearly alike, and a stretch one frame off must not
look clear on evidence that cannot tell them apart.
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from dataclasses import dataclass

import numpy as np

from pipeline.errors import InputError
from pipeline.progress import CancelToken, ProgressCallback, report

from .footage_index import StreamIndex
from .sync_scoring import (
    NEG,
    AlignSettings,
    _calibrated,
    _first_guess,
    _image_llr,
    _image_trust,
    _jolted,
    _Scorer,
    _spread,
    image_distance,
    stream_signal,
)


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

    The scores of steps that skip frames come from the scorer, which keeps them whole unless
    the footage is too long (:attr:`_Scorer.CACHE_BYTES`); then they are computed for
    ``BLOCK`` rows at a time, so the memory of long footage is a few (frames x offsets)
    arrays, not one per kind of step.
    """

    BLOCK = 256

    def __init__(
        self,
        scorer: _Scorer,
        n_right: int,
        anchors: Sequence[tuple[int, int]],
        gaps: dict[str, np.ndarray],
        settings: AlignSettings,
        bound: float | None = None,
    ):
        self.scorer, self.offsets, self.settings = scorer, scorer.offsets, settings
        self.bound = bound
        # a drop's cost at each frame of the stream that dropped: the prior, less that
        # stream's own evidence of a drop just before the frame (bounded)
        b = settings.own_drop_evidence
        self.drop_cost = tuple(
            settings.drop_penalty - np.clip(signal.drops, -b, b)
            for signal in (scorer.left, scorer.right)
        )
        self.normal = self._bounded(scorer.plain)
        self._block: tuple[int, dict[tuple[int, int], np.ndarray]] = (-self.BLOCK - 1, {})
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

    def _bounded(self, scores: np.ndarray) -> np.ndarray:
        """Each cell's score clipped to ``+-bound`` (NEG kept; no bound: as it is)."""
        if self.bound is None:
            return scores
        clipped = np.clip(scores, -self.bound, self.bound)
        return np.where(scores > NEG / 2, clipped, NEG).astype(scores.dtype)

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
            block[skips] = self._bounded(self.scorer.entered(*skips, lo, lo + self.BLOCK))
        return block[skips][i - lo]

    def edge(self, i_to: int, rows_back: int, skip_left: int, skip_right: int) -> np.ndarray:
        """Cost plus score of entering each column of row ``i_to`` by this step (target's
        columns)."""
        i_from = i_to - rows_back
        penalty: float | np.ndarray = 0.0
        if skip_right:  # the left stream missed right frames before frame i_to
            penalty = -self.drop_cost[0][i_to]
        elif skip_left:  # the right stream missed left frames before each column's frame
            penalty = -self.drop_cost[1][np.clip(self.j(i_to), 0, self.m - 1)]
        if self.gap_left[0] < 0 and self.gap_right[0] < 0:
            return penalty + self.entered((skip_left, skip_right), i_to)
        cost = np.full(self.offsets.size, 0.0) + penalty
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


def _best_end(F: np.ndarray, g: _Grid) -> tuple[int, int, float]:
    """The left frame, band column and total of the best path's last match."""
    best_col = np.empty(g.n, dtype=np.int64)
    best_end = np.empty(g.n)
    for r in range(g.n):
        ends = F[r] + g.end(r)
        best_col[r] = int(np.argmax(ends))
        best_end[r] = ends[best_col[r]]
    i = int(np.argmax(best_end))
    return i, int(best_col[i]), float(best_end[i])


def _path(F: np.ndarray, back: np.ndarray, g: _Grid) -> tuple[np.ndarray, float]:
    right = np.full(g.n, -1, dtype=np.int64)
    i, k, total = _best_end(F, g)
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
    result: tuple[_Scorer, _Grid, np.ndarray, float] | None = None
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
        sure = _margin(g, F, B, path, total) >= settings.sure_margin
        result = (scorer, g, path, total)
        matched = np.flatnonzero((path >= 0) & sure)
        if attempt == 0 and matched.size >= 20:
            diff = base_l[matched] - base_r[path[matched]]
            factor = (sl.factor(matched, 1) + sr.factor(path[matched], 1)) / 2
            diff[:, :3] /= np.sqrt(factor)  # a frame whose halves both peak at 1 (_view_shifts)
            estimate = np.sqrt(np.nanmedian(diff**2, axis=0) / 0.4549)  # median of chi2(1) = 0.4549
            if np.all(np.isfinite(estimate)):
                noise = np.maximum(estimate, 1e-3 * spread)
            # the shifts that count, jumping in one stream only, are left out; a view knocked
            # (whatever its peaks: a knocked camera's halves peak low) keeps its energy out
            jl, jr = _jolted(sl.shifts, sr.shifts, offsets, settings.jolt, noise[:3])
            kl, kr = _jolted(sl.measured, sr.measured, offsets, settings.jolt, noise[:3])
            sl = stream_signal(left, settings, jl, kl)
            sr = stream_signal(right, settings, jr, kr)
            if distance is not None:
                e = distance[matched, path[matched] - matched - offsets[0]]
                e = e[np.isfinite(e)]
                if e.size >= 20:
                    e0 = float(np.median(e))
                    same = (e0, max(float(1.4826 * np.median(np.abs(e - e0))), 0.05 * e0, 1e-3))
                trust = _image_trust(distance, matched, path[matched] - matched - offsets[0])
        else:
            break
    assert result is not None  # the first attempt sets it
    scorer, g, path, total = result
    # the margin shown comes from scores bounded per frame and against the neighbouring moment:
    # errors the two cameras share (the scene seen from nearly the same viewpoint a frame apart,
    # a moving rig's parallax) are not independent evidence, one frame must not make a stretch
    # one frame off look clear, and nor must frames that look like their neighbours
    near = _Scorer(sl, sr, offsets, noise, settings, scorer.image, neighbour=True)
    bounded = _Grid(near, right.frame_count, anchors, gaps, settings, settings.frame_evidence)
    F, _ = _forward(bounded, cancel, progress, (0.9, 1.0))
    B = _backward(bounded)
    margin = _margin(bounded, F, B, path, _best_end(F, bounded)[2])
    report(progress, 1.0, "aligned", cancel)
    return Alignment(
        path,
        margin,
        margin >= settings.sure_margin,
        total,
        offsets,
        g.normal,
        right.frame_count,
        settings,
    )


def _margin(g: _Grid, F: np.ndarray, B: np.ndarray, path: np.ndarray, total: float) -> np.ndarray:
    """Each left frame's max-marginal margin: the best total through its proposed right frame
    (or, unmatched, of the best path) minus the best of any path that does not give it that."""
    skip = _skip_best(g, F, B)
    margin = np.zeros(g.n)
    for i in range(g.n):
        T = np.where((F[i] > NEG / 2) & (B[i] > NEG / 2), F[i] + B[i], NEG)
        if path[i] >= 0:
            k = int(path[i] - i - g.offsets[0])
            others = np.delete(T, k)
            alt = max(float(others.max()) if others.size else NEG, float(skip[i]))
            margin[i] = T[k] - alt
        else:
            margin[i] = total - float(T.max())
    return np.minimum(margin, 1e6)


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
