"""The sync model: each left frame's right frame from the images' alignment, through the anchors
(3.1).

:func:`fit_sync` aligns the two streams (:mod:`annotations.sync_alignment`) through
the anchors a person confirmed, and reads from the path:

- each left frame's match with its margin: "matched" when the margin is clear,
  "unsure" when not (add an anchor there), "dropped" when the path gives it no
  right frame inside the right stream, "outside" before or after it;
- the drops: steps of the path that skip frames of one stream;
- offset and clock drift, ``c_R = offset + drift * c_L`` on drop-corrected clocks
  (``c(k) = k + frames dropped before k``), a straight-line summary fitted to the
  sure matches; the matches themselves come from the path, not from this line.
  Whole-frame matches put a drift's slips among the drops, so the line's slope stays
  near 1 (a drift of 1/1000 slips one frame in 1000: only long footage shows it); the
  summary says so, with ``drift_resolution``, one over the matches' span in frames;
- anchors the images contradict: the images alone (no anchors) clearly give that
  left frame another right frame. They are kept (a person may know better) and named
  in the warnings.
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass
from typing import Literal

import numpy as np

from pipeline.errors import InputError
from pipeline.progress import CancelToken, ProgressCallback, sub_progress

from .footage_index import StreamIndex
from .sync_alignment import Alignment, AlignSettings, align_streams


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
    source: str  # "images" or "anchors" (the path had to step there to meet an anchor)
    measured: float  # margin of the frames around the step
    detail: str = ""


MatchStatus = Literal["matched", "unsure", "dropped", "outside"]
"""What the model says of a left frame's match (see :class:`Match`)."""


@dataclass(frozen=True)
class Match:
    """The model's right frame for a left frame.

    ``status``: "matched" (the images say so clearly), "unsure" (the best guess, not
    clear: check it), "dropped" (its right frame is missing) or "outside".
    ``margin`` is how much better this is than the next candidate (log-likelihood).
    """

    left: int
    right: int
    residual: float  # right clock minus the straight-line summary, frames
    status: MatchStatus
    margin: float = float("nan")

    @property
    def matched(self) -> bool:
        """The pair can be trusted: a clear match."""
        return self.status == "matched"

    @property
    def proposed(self) -> bool:
        """There is a right frame, sure or not."""
        return self.status in ("matched", "unsure")


def clock(frame_count: int, drops: Sequence[Drop], stream: str) -> np.ndarray:
    """Drop-corrected clock of a stream: ``c(k) = k + frames dropped before k`` (float64)."""
    c = np.arange(frame_count, dtype=np.float64)
    for d in drops:
        if d.stream == stream and 0 <= d.after < frame_count - 1:
            c[d.after + 1 :] += d.size
    return c


@dataclass(frozen=True)
class SyncModel:
    """The alignment through the anchors, its drops and its straight-line summary."""

    alignment: Alignment
    anchors: tuple[Anchor, ...]
    drops: tuple[Drop, ...]
    offset: float
    drift: float
    left_clock: np.ndarray
    right_clock: np.ndarray
    residuals: np.ndarray  # of the anchors, against the straight line
    warnings: tuple[str, ...] = ()
    contradicted: tuple[Anchor, ...] = ()  # anchors the images alone clearly place elsewhere
    drift_resolution: float = float("nan")  # smallest drift the whole-frame matches can show

    @property
    def left_count(self) -> int:
        return int(self.left_clock.size)

    @property
    def right_count(self) -> int:
        return int(self.right_clock.size)

    @property
    def rms(self) -> float:
        return (
            float(np.sqrt(np.mean(np.square(self.residuals))))
            if self.residuals.size
            else float("nan")
        )

    def predicted_right(self, left: int) -> float:
        """The right clock position of left frame ``left`` by the straight line."""
        return self.offset + self.drift * float(self.left_clock[left])

    def propose(self, left: int) -> Match:
        """Left frame ``left``'s right frame from the alignment, with its margin and status."""
        if not 0 <= left < self.left_count:
            raise InputError(f"left frame {left} is outside 0..{self.left_count - 1}")
        a = self.alignment
        j = int(a.right[left])
        margin = float(a.margin[left])
        if j >= 0:
            residual = float(self.right_clock[j] - self.predicted_right(left))
            return Match(left, j, residual, "matched" if a.sure[left] else "unsure", margin)
        c = self.predicted_right(left)
        rc = self.right_clock
        nearest = int(np.clip(np.searchsorted(rc, c), 0, rc.size - 1))
        status: MatchStatus = "outside" if (c < rc[0] - 0.5 or c > rc[-1] + 0.5) else "dropped"
        return Match(left, nearest, float(rc[nearest] - c), status, margin)

    def propose_all(self) -> list[Match]:
        return [self.propose(i) for i in range(self.left_count)]

    def left_for_right(self, right: int) -> int:
        """The left frame matched to right frame ``right`` (or the nearest one that is)."""
        matched = np.flatnonzero(self.alignment.right >= 0)
        if not matched.size:
            return 0
        rights = self.alignment.right[matched]
        return int(matched[int(np.argmin(np.abs(rights - int(right))))])

    def synchronised(self, step: int = 1, start: int = 0, stop: int | None = None) -> list[Match]:
        """Every ``step``-th left frame in ``start..stop`` (inclusive) with a clear match."""
        if step < 1:
            raise InputError(f"the export step must be at least 1 frame, got {step}")
        stop = self.left_count - 1 if stop is None else min(int(stop), self.left_count - 1)
        frames = range(max(0, int(start)), stop + 1, int(step))
        return [m for m in (self.propose(i) for i in frames) if m.matched]

    def dropped_left_frames(self) -> list[int]:
        """Left frames whose right frame was dropped."""
        return [m.left for m in self.propose_all() if m.status == "dropped"]

    def unsure_stretches(self) -> list[tuple[int, int]]:
        """Runs (first, last) of left frames inside the right stream whose match is not clear."""
        inside = {m.left for m in self.propose_all() if m.status != "outside"}
        return [
            (a, b)
            for a, b in self.alignment.unsure_stretches()
            if any(i in inside for i in range(a, b + 1))
        ]

    def matches_json(self) -> list[dict]:
        """Every left frame's proposal, for files and the CLI."""
        return [
            {
                "left": m.left,
                "right": m.right if m.proposed else None,
                "status": m.status,
                "margin": round(m.margin, 3) if np.isfinite(m.margin) and m.margin < 1e5 else None,
                "sure": m.matched,
            }
            for m in self.propose_all()
        ]

    def _drift_note(self) -> str:
        """A drift under one frame over the matches' span leaves no whole-frame trace."""
        if not np.isfinite(self.drift_resolution):
            return ""
        return f"; drift unresolved within +-{self.drift_resolution:.4f}, its slips count as drops"

    def summary(self) -> str:
        frames = sum(d.size for d in self.drops)
        sure = int(np.count_nonzero(self.alignment.sure & (self.alignment.right >= 0)))
        text = (
            f"right = {self.offset:+.2f} + {self.drift:.5f} x left "
            f"(drop-corrected clocks{self._drift_note()}); "
            f"{len(self.drops)} drops ({frames} frames); {sure} of {self.left_count} left frames "
            f"clearly matched"
        )
        stretches = self.unsure_stretches()
        if stretches:
            text += f"; {len(stretches)} unsure stretch{'es' if len(stretches) > 1 else ''}"
        return text


def _drops(alignment: Alignment, anchors: Sequence[Anchor]) -> list[Drop]:
    """The path's steps that skip frames, as drops."""
    path = alignment.right
    matched = np.flatnonzero(path >= 0)
    out = []
    anchored = {a.left for a in anchors}
    for i0, i1 in zip(matched[:-1], matched[1:], strict=True):
        skip_left, skip_right = int(i1 - i0 - 1), int(path[i1] - path[i0] - 1)
        if not (skip_left or skip_right):
            continue
        margin = float(min(alignment.margin[i0], alignment.margin[i1]))
        near_anchor = any(abs(a - i0) <= 1 or abs(a - i1) <= 1 for a in anchored)
        source = "anchors" if near_anchor else "images"
        sure = (
            "clear" if margin >= alignment.settings.sure_margin else "unsure: add an anchor nearby"
        )
        if skip_left:
            out.append(
                Drop(
                    "right",
                    int(path[i0]),
                    skip_left,
                    source,
                    margin,
                    f"left frames {i0 + 1}..{i1 - 1} have no right frame ({sure})",
                )
            )
        if skip_right:
            out.append(
                Drop(
                    "left",
                    int(i0),
                    skip_right,
                    source,
                    margin,
                    f"right frames {path[i0] + 1}..{path[i1] - 1} have no left frame ({sure})",
                )
            )
    return out


def _check_anchors(
    anchors: Sequence[Anchor], left: StreamIndex, right: StreamIndex
) -> tuple[Anchor, ...]:
    anchors = tuple(
        sorted((Anchor(int(a.left), int(a.right)) for a in anchors), key=lambda a: a.left)
    )
    for a in anchors:
        if not (0 <= a.left < left.frame_count and 0 <= a.right < right.frame_count):
            raise InputError(
                f"anchor (left {a.left}, right {a.right}) is outside the footage "
                f"({left.frame_count} left, {right.frame_count} right frames)"
            )
    if len({a.left for a in anchors}) < len(anchors):
        raise InputError("two anchors share a left frame: delete one of them")
    if len({a.right for a in anchors}) < len(anchors):
        raise InputError("two anchors share a right frame: delete one of them")
    if any(b.right <= a.right for a, b in zip(anchors[:-1], anchors[1:], strict=True)):
        raise InputError(
            "the anchors cross: a later left frame is matched to an earlier right frame"
        )
    return anchors


def contradicted_anchors(anchors: Sequence[Anchor], free: Alignment) -> tuple[Anchor, ...]:
    """Anchors whose left frame the images alone (``free``: no anchors) clearly match elsewhere."""
    out = []
    for a in anchors:
        if a.left >= free.left_count:
            continue
        if free.sure[a.left] and free.right[a.left] not in (-1, a.right):
            out.append(a)
    return tuple(out)


def fit_sync(
    anchors: Sequence[Anchor],
    left: StreamIndex,
    right: StreamIndex,
    settings: AlignSettings = AlignSettings(),
    progress: ProgressCallback | None = None,
    cancel: CancelToken | None = None,
    free: Alignment | None = None,
) -> SyncModel:
    """Align the streams through ``anchors`` (none: the images alone) and build the model.

    ``free`` is the images' alignment without anchors (computed when needed and not
    given): anchors it clearly contradicts are flagged.
    """
    anchors = _check_anchors(anchors, left, right)
    split = 0.5 if anchors and free is None else 1.0
    alignment = align_streams(
        left,
        right,
        [(a.left, a.right) for a in anchors],
        settings,
        sub_progress(progress, 0.0, split),
        cancel,
    )
    if not anchors:
        free = alignment
    elif free is None:
        free = align_streams(left, right, [], settings, sub_progress(progress, split, 1.0), cancel)
    drops = _drops(alignment, anchors)
    cl, cr = clock(left.frame_count, drops, "left"), clock(right.frame_count, drops, "right")
    sure = np.flatnonzero((alignment.right >= 0) & alignment.sure)
    use = sure if sure.size >= 2 else np.flatnonzero(alignment.right >= 0)
    warnings = []
    resolution = float("nan")
    if use.size >= 2 and np.ptp(cl[use]) > 0:
        drift, offset = np.polyfit(cl[use], cr[alignment.right[use]], 1)
        # a drift d accumulates d * span frames over the matches: under one frame, nothing
        resolution = 1.0 / float(np.ptp(cl[use]))
    elif use.size:
        drift, offset = 1.0, float(cr[alignment.right[use[0]]] - cl[use[0]])
    else:
        drift, offset = 1.0, 0.0
        warnings.append("no left frame has a right frame: check the footage and anchors")
    offset, drift = float(offset), float(drift)
    residuals = np.array(
        [cr[a.right] - (offset + drift * cl[a.left]) for a in anchors], dtype=float
    )
    for a, r in zip(anchors, residuals, strict=True):
        if abs(r) > 1.5:
            warnings.append(
                f"anchor (left {a.left}, right {a.right}) is {r:+.1f} frames off the rest of the "
                "alignment: check it"
            )
    synthetic = [
        name for name, index in (("left", left), ("right", right)) if index.timestamps_synthetic
    ]
    measured = [
        name
        for name, index in (("left", left), ("right", right))
        if index.timestamps is not None and not index.timestamps_synthetic
    ]
    if synthetic:
        noun = "files'" if len(synthetic) > 1 else "file's"
        warnings.append(
            f"the {' and '.join(synthetic)} {noun} timestamps are "
            "synthetic (frame / fps): drops are found from the images alone"
        )
    if measured:
        noun = "files'" if len(measured) > 1 else "file's"
        warnings.append(
            f"the {' and '.join(measured)} {noun} measured timestamps fix the drops they show"
        )
    if sure.size < 0.5 * left.frame_count:
        warnings.append(
            f"only {sure.size} of {left.frame_count} left frames are clearly matched: the images "
            "carry little timing here (still scene?); add anchors in the unsure stretches"
        )
    contradicted = contradicted_anchors(anchors, free)
    for a in contradicted:
        warnings.insert(
            0,
            f"anchor (left {a.left}, right {a.right}) contradicts the images: alone "
            f"they clearly match left {a.left} with right {int(free.right[a.left])} "
            f"(margin {free.margin[a.left]:.1f}): check it",
        )
    return SyncModel(
        alignment,
        anchors,
        tuple(sorted(drops, key=lambda d: (d.stream, d.after))),
        offset,
        drift,
        cl,
        cr,
        residuals,
        tuple(warnings),
        contradicted,
        resolution,
    )
