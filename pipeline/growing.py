"""Energy line growing (3.2.7, Figure 92).

Each line grows at its two extremes in turn. One step at an extreme:

1. Catheter (3.2.7.1): a straight line fitted to the last ``M`` centre
   points (``M = min(growth_window, n/2)``) predicts ``M/2`` points; the
   prediction is fanned out by lateral offsets growing linearly to ``+-k``
   (Figure 93), ``k`` from ``catheter_max_offset`` down to 0. A prediction is
   valid when it stays in the image, crosses no edge pixel and its median
   disparity lies in the range of eq. 67-68. The previous disparities of
   eq. 67 are read off the line's own disparity plane, fitted to its pixels
   before growing (:func:`~pipeline.line_disparity.line_disparity`; ``growth_disparity_reference =
   "window"`` reads them from the last ``M`` pairs, accepted steps
   included, as published, and the range then follows whatever the steps
   ran onto); with the plane, eq. 68's ``tol`` is 3 sigma of the line's
   disparities about it, within ``growth_min_disparity_tol`` ..
   ``growth_disparity_tol``. Two readings of the text:
   edges running along the path (within ``catheter_parallel_angle``, e.g.
   the shading of a round conductor) do not block it ("or if it does, it
   does not block the path"); and the median of the prediction's far half
   must lie in the range too, so a step reaching into an occluder cannot
   widen the next range through eq. 67. When both ``+k`` and ``-k`` are
   valid, a KNN classifier trained on the line's own pixels near the
   extreme (Figure 95, TABLE 2) picks the one with more energy line pixels.
2. Border extension (3.2.7.2): each border is predicted the same way with
   offsets ``-1/0/+1`` and ``-2/0/+2`` (Figure 96); every pair of border
   predictions that keeps to its side of the catheter path is scored by its
   median-filtered gradient magnitude weighted by how well its width matches
   the width predicted from the line's real world thickness (eq. 69-72).
   Pairs whose mean magnitude is under ``growth_min_border_magnitude`` times
   the median on the line's own borders are not borders (the line ended).
   When the winning pair is wider than ``growth_max_widening`` times the
   line's own width at that extreme before growing, it spans the line and
   another edge (a second wire, the wire's end) and the step is refused:
   eq. 71 only weights the score, and has no width to compare with where
   the disparity is 0.

When no prediction passes, ``M`` is reduced by ``growth_window_step`` and
the step is retried; at ``M < 2`` the extreme stops growing. A line stops
when both extremes have stopped. Lines shorter than ``growth_min_length``
do not grow (too few centre points to predict from). Each stop is kept as a
:class:`~pipeline.lines.Rejection` with subject ``"line end"`` naming the
test that blocked it (growing removes no line).
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass, field
from typing import TYPE_CHECKING

import numpy as np

from .growth_geometry import bilinear, real_world_thickness
from .growth_tries import (
    BORDER_FAILURES,
    _Blocked,
    _disparity_ranges,
    _evaluate_tries,
    _knn_orders,
    _plane_ranges,
    _Scene,
    _Tries,
    catheter_offsets,
    catheter_preference,
)
from .line_disparity import LineDisparity, line_disparity
from .lines import LineCandidate, Rejection, frozen_array
from .merging import fit_borders, line_from_pairs, ordered_pairs, sample_map, unique_points
from .parameters import Parameters
from .progress import report
from .stages import Stage

if TYPE_CHECKING:
    from .depth import DepthEstimate
    from .feature_extraction import FeatureExtraction
    from .preprocessing import PreprocessedPair

STAGE = Stage.GROWING
END_NAMES = ("start", "end")


@dataclass(frozen=True)
class GrowthStep:
    """One accepted growth step at one extreme and what decided it."""

    end: str
    window: int  # M used by the catheter and the border fits
    length_px: float  # length added to the centre curve
    catheter_offset: int  # signed offset of the accepted catheter prediction
    knn_line_fraction: float  # share of its pixels the KNN called energy line (NaN: not scored)
    disparity: float  # median disparity of the prediction, d_{n+1}
    disparity_range: tuple[float, float]  # eq. 68 bounds
    border_offsets: tuple[int, int]
    width_predicted: float  # eq. 70, px
    width_measured: float  # mean width of the chosen border pair, px
    score: float  # eq. 72
    catheter_path: np.ndarray = field(
        default_factory=lambda: np.zeros((0, 2))
    )  # accepted prediction (x, y)

    def __post_init__(self) -> None:
        object.__setattr__(
            self, "catheter_path", frozen_array(self.catheter_path, np.float64).reshape(-1, 2)
        )


@dataclass(frozen=True)
class GrowthRecord:
    """What growing did to one line: new id, length grown per extreme, steps and added pairs."""

    line_id: int
    new_id: int
    grown_px: tuple[float, float]  # at the start and at the end of the line
    real_world_thickness: float  # RWT of eq. 69, in the calibration's unit (NaN: no disparity)
    steps: tuple[GrowthStep, ...] = ()
    added_pairs: np.ndarray = field(default_factory=lambda: np.zeros((0, 4)))

    def __post_init__(self) -> None:
        object.__setattr__(
            self, "added_pairs", frozen_array(self.added_pairs, np.float64).reshape(-1, 4)
        )

    @property
    def catheter_points(self) -> np.ndarray:
        """Every accepted catheter prediction's points, for drawing (N, 2)."""
        if not self.steps:
            return np.zeros((0, 2))
        return np.concatenate([step.catheter_path for step in self.steps])


@dataclass(frozen=True)
class Growing:
    """Lines after growing (3.2.7).

    A line that grew is a new :class:`LineCandidate` (new id, same
    ``source_ids``); ``grown_px`` is ``(output line id, px grown)`` for every
    line; ``records`` tell which input line each came from and how it grew;
    ``rejections`` why each extreme stopped.
    """

    lines: tuple[LineCandidate, ...]
    grown_px: tuple[tuple[int, float], ...] = ()
    rejections: tuple[Rejection, ...] = ()
    records: tuple[GrowthRecord, ...] = ()


@dataclass
class _LineGrowth:
    """One line while it grows: its ordered pairs, what each extreme did and whether it still
    grows."""

    line: LineCandidate
    pairs: np.ndarray
    rwt: float
    min_magnitude: float
    # from the line's own pairs before growing: its disparity plane (None: too little
    # disparity) and, per extreme, the median width of its last M pairs
    plane: LineDisparity | None = None
    own_width: list[float] = field(default_factory=lambda: [np.inf, np.inf])
    steps: list[GrowthStep] = field(default_factory=list)
    added: list[np.ndarray] = field(default_factory=list)
    stops: list[_Blocked | None] = field(default_factory=lambda: [None, None])
    iterations: list[int] = field(default_factory=lambda: [0, 0])
    active: list[bool] = field(default_factory=lambda: [True, True])

    def apply(self, end: int, outcome, params: Parameters) -> None:
        """Take one step's outcome at ``end``: a stop (``_Blocked``; None: too few centre points) or
        pairs."""
        if outcome is None:
            outcome = _Blocked("centre points", len(self.pairs), 4, self.pairs[:, 0:2], 0)
        if isinstance(outcome, _Blocked):
            self.stops[end], self.active[end] = outcome, False
            return
        step, new_pairs = outcome
        self.pairs = (
            np.concatenate([self.pairs, new_pairs])
            if end == 1
            else np.concatenate([new_pairs[::-1], self.pairs])
        )
        self.steps.append(step)
        self.added.append(new_pairs)
        self.iterations[end] += 1
        if self.iterations[end] >= params.max_growth_iterations:
            self.stops[end] = _Blocked(
                "growth iterations",
                self.iterations[end],
                params.max_growth_iterations,
                new_pairs[:, 0:2],
                step.window,
            )
            self.active[end] = False


def _ends_apart(state: _LineGrowth, params: Parameters) -> bool:
    """Whether a step at the line's start leaves the window of its end as it is: a line of at
    least ``2 growth_window`` pairs has ``M = growth_window`` at both extremes, disjoint, and a
    step only adds pairs."""
    return len(state.pairs) // 2 >= params.growth_window


def _start_growth(scene: _Scene, line: LineCandidate, params: Parameters) -> _LineGrowth:
    """A line's growth state: RWT (eq. 69), the border strength extensions need; short lines stop at
    once."""
    pairs = ordered_pairs(line)
    rwt = real_world_thickness(pairs, scene.disparity, scene.focal_px, scene.baseline)
    # the line's own borders set how strong an extended border must be
    own = bilinear(scene.magnitude, np.concatenate([pairs[:, 0:2], pairs[:, 2:4]]))
    min_magnitude = (
        params.growth_min_border_magnitude * float(np.nanmedian(own))
        if np.any(np.isfinite(own))
        else 0.0
    )
    state = _LineGrowth(line, pairs, rwt, min_magnitude)
    if line.length_px < params.growth_min_length:
        stop = _Blocked("line length", line.length_px, params.growth_min_length, pairs[:, 0:2], 0)
        state.stops, state.active = [stop, stop], [False, False]
    return state


def _start_growths(
    scene: _Scene, lines: Sequence[LineCandidate], params: Parameters
) -> list[_LineGrowth]:
    """Every line's growth state with the references its steps are compared with, read once from
    the lines before growing (:func:`_start_growth`, :func:`_own_ends`)."""
    states = [_start_growth(scene, line, params) for line in lines]
    _own_ends(scene, states, params)
    return states


def _own_ends(scene: _Scene, states: list[_LineGrowth], params: Parameters) -> None:
    """What steps are compared with, from the line's own pairs before growing (read once).

    Its disparity plane (:func:`~pipeline.line_disparity.line_disparity`, for eq. 67) and each
    extreme's median width over its last ``M`` pairs: a range re-centred on
    accepted steps follows whatever they ran onto (a nearer wire at a
    junction drifts it step by step), and a width from them widens with them.
    """
    growing = [state for state in states if any(state.active)]
    if not growing:
        return
    centres = [0.5 * (state.pairs[:, 0:2] + state.pairs[:, 2:4]) for state in growing]
    every = sample_map(scene.disparity, np.concatenate(centres))
    cuts = np.cumsum([0] + [len(c) for c in centres])
    for k, state in enumerate(growing):
        if params.growth_disparity_reference == "line":
            state.plane = line_disparity(centres[k], every[cuts[k] : cuts[k + 1]])
        size = min(params.growth_window, len(state.pairs) // 2)
        widths = np.linalg.norm(state.pairs[:, 0:2] - state.pairs[:, 2:4], axis=1)
        if size >= 2:
            state.own_width = [float(np.median(widths[:size])), float(np.median(widths[-size:]))]


def _grow_step(scene: _Scene, jobs: list[tuple[_LineGrowth, int]], params: Parameters) -> list:
    """One growth step at each job's extreme (3.2.7.1-3.2.7.2), every ``(line, end)`` job at once.

    A line tries ``M = min(growth_window, n/2)`` and, while blocked,
    ``M - growth_window_step`` and so on down to 2; the step is the first
    try that passes. Every line's first try is evaluated in one batch, then
    every remaining try of the lines it blocked in a second one (each try
    gives what it would alone); the KNN runs only where it decides the
    result. Returns per job the step and new pairs, a ``_Blocked`` (the
    last try's reason) or None (too few centre points).
    """
    lines = [state for state, _ in jobs]
    outcomes: list = [None] * len(jobs)
    first_tries: dict[int, list[tuple[int, int]]] = {}  # M -> [(line, reference size)]
    retries: dict[int, list[tuple[int, int]]] = {}
    by_size: dict[int, list[int]] = {}
    for n, state in enumerate(lines):
        reference_size = min(params.growth_window, len(state.pairs) // 2)
        if reference_size >= 2:
            by_size.setdefault(reference_size, []).append(n)

    def window(n: int, size: int) -> np.ndarray:
        """The last ``size`` pairs at job ``n``'s extreme, extreme last."""
        pairs = lines[n].pairs
        return pairs[-size:] if jobs[n][1] == 1 else pairs[:size][::-1]

    for size, members in by_size.items():
        if params.growth_disparity_reference == "line":
            ranges = _plane_ranges(
                [lines[n].plane for n in members],
                np.stack([window(n, size) for n in members]),
                params,
            )
        else:
            ranges = _disparity_ranges(scene, np.stack([window(n, size) for n in members]), params)
        for n, outcome in zip(members, ranges, strict=True):
            outcomes[n] = outcome
            if not isinstance(outcome, _Blocked):
                first_tries.setdefault(size, []).append((n, size))
    per_line: dict[
        int, list[tuple[_Tries, int, bool]]
    ] = {}  # line -> (tries, row, passed), M descending

    def evaluate(tries):
        order = sorted(tries, reverse=True)
        members = [m for size in order for m in tries[size]]
        stacks = [np.stack([window(n, size) for n, _ in tries[size]]) for size in order]
        batch = _evaluate_tries(
            scene,
            stacks,
            np.array([r for _, r in members]),
            np.array([outcomes[n] for n, _ in members], dtype=np.float64),
            np.array([lines[n].rwt for n, _ in members], dtype=np.float64),
            np.array([lines[n].min_magnitude for n, _ in members], dtype=np.float64),
            np.array([lines[n].own_width[jobs[n][1]] for n, _ in members], dtype=np.float64),
            params,
        )
        for b, (n, passed) in enumerate(
            zip([n for n, _ in members], np.any(batch.ok, axis=1).tolist(), strict=True)
        ):
            per_line.setdefault(n, []).append((batch, b, passed))

    if first_tries:
        evaluate(first_tries)
    for n, [(batch, b, passed)] in per_line.items():
        reference_size = int(batch.sizes[b])
        for size in range(
            reference_size - params.growth_window_step, 1, -params.growth_window_step
        ):
            if not passed:
                retries.setdefault(size, []).append((n, reference_size))
    if retries:
        evaluate(retries)
    offsets = catheter_offsets(params.catheter_max_offset)
    level = np.abs(offsets)
    preference = catheter_preference(offsets, params.catheter_order)
    decided = []  # (line, try, passed, predictions at its level)
    knn_jobs: list[tuple[_Tries, int, list[int]]] = []
    job_of: dict[int, int] = {}
    for n, candidates in per_line.items():
        batch, b, success = next((c for c in candidates if c[2]), candidates[-1])
        chosen = (batch.ok[b] if success else batch.valid[b])[preference]
        first = int(preference[np.argmax(chosen)])
        at_level = [c for c in np.nonzero(level == level[first])[0].tolist() if batch.valid[b, c]]
        needed = len(at_level) == 2 and (
            success or batch.code[b, at_level[0]] != batch.code[b, at_level[1]]
        )
        if needed:
            job_of[n] = len(knn_jobs)
            knn_jobs.append((batch, b, at_level))
        decided.append((n, batch, b, success, at_level))
    ranked = _knn_orders(scene, knn_jobs, params)
    for n, batch, b, success, at_level in decided:
        order, fractions = ([0, 1], [float("nan")] * 2) if n not in job_of else ranked[job_of[n]]
        visit = [at_level[o] for o in order] if len(at_level) == 2 else at_level
        if success:
            c = next(c for c in visit if batch.ok[b, c])
            fraction = fractions[at_level.index(c)] if n in job_of else float("nan")
            outcomes[n] = _accepted_step(batch, b, c, jobs[n][1], fraction, params)
        else:
            outcomes[n] = _blocked_try(batch, b, visit)
    return outcomes


def _accepted_step(batch: _Tries, b: int, c: int, end: int, fraction: float, params: Parameters):
    """The GrowthStep of catheter prediction ``c`` of try ``b`` and the pairs its border extension
    adds."""
    i, j = batch.pick[b, c]
    length = batch.lengths[b]
    new_pairs = np.concatenate(
        [batch.border_preds[0][b, i, :length], batch.border_preds[1][b, j, :length]], axis=1
    )
    new_centre = 0.5 * (new_pairs[:, 0:2] + new_pairs[:, 2:4])
    steps = np.diff(np.concatenate([batch.centre(b)[-1:], new_centre]), axis=0)
    grown = float(np.sum(np.linalg.norm(steps, axis=1)))
    b_offsets = np.arange(-params.border_max_offset, params.border_max_offset + 1)
    _, lo, hi = batch.ranges[b]
    step = GrowthStep(
        end=END_NAMES[end],
        window=int(batch.sizes[b]),
        length_px=grown,
        catheter_offset=int(catheter_offsets(params.catheter_max_offset)[c]),
        knn_line_fraction=fraction,
        disparity=float(batch.d_ext[b, c]),
        disparity_range=(float(lo), float(hi)),
        border_offsets=(int(b_offsets[i]), int(b_offsets[j])),
        width_predicted=float(batch.w_pred[b, c]),
        width_measured=float(batch.widths[b, i, j]),
        score=float(batch.score[b, c]),
        catheter_path=batch.paths[b, c, :length],
    )
    return step, new_pairs


def _blocked_try(batch: _Tries, b: int, visit: list[int]) -> _Blocked:
    """Why try ``b`` failed: the first border extension failure in the order tried, else the
    catheter's."""
    straight, size = batch.paths[b, -1, : batch.lengths[b]], int(batch.sizes[b])
    if visit:
        c = visit[0]
        if batch.code[b, c] == 4:
            measured, limit = float(batch.picked_width[b, c]), float(batch.width_limit[b, c])
            return _Blocked("border width", measured, limit, straight, size)
        return _Blocked(BORDER_FAILURES[int(batch.code[b, c])], 1, 0, straight, size)
    _, lo, hi = batch.ranges[b]
    if not batch.inside[b, -1]:
        return _Blocked("catheter leaves the image", 1, 0, straight, size)
    if batch.crossings[b, -1] > 0:
        return _Blocked("catheter edge crossings", float(batch.crossings[b, -1]), 0, straight, size)
    if not batch.has_far[b, -1]:
        return _Blocked("catheter disparity", float("nan"), lo, straight, size)
    d_ext, d_far = batch.d_ext[b, -1], batch.d_far[b, -1]
    worst = d_ext if not lo <= d_ext <= hi else d_far
    return _Blocked(
        "catheter disparity", float(worst), float(lo if worst < lo else hi), straight, size
    )


def grow_lines(
    lines: Sequence[LineCandidate],
    depth: DepthEstimate,
    features: FeatureExtraction,
    preprocessed: PreprocessedPair,
    params: Parameters,
    progress=None,
    cancel=None,
) -> Growing:
    """Grow every line at both extremes as far as the catheter allows (3.2.7).

    Needs ``depth.disparity`` (NaN invalid) and ``depth.max_disparity``,
    ``features.edge_map`` and ``features.gradient_magnitude``, and
    ``preprocessed.left_rgb``, ``focal_px`` and ``baseline``. Lines grow
    independently; each round takes one step at the start of every growing
    line, then one at the end (:func:`_grow_step`), as growing one line at a
    time would.
    """
    lines = tuple(lines)
    disparity = depth.disparity_map  # computed where read (pipeline.depth.LazyMap)
    max_d = (
        float(depth.max_disparity)
        if depth.max_disparity
        else float(np.nanmax(depth.disparity, initial=1.0))
    )
    scene = _Scene(
        disparity=disparity,
        edge_map=np.asarray(features.edge_map, dtype=bool),
        magnitude=np.asarray(features.gradient_magnitude, dtype=np.float32),
        rgb=np.asarray(preprocessed.left_rgb),
        focal_px=float(preprocessed.focal_px),
        baseline=float(preprocessed.baseline),
        max_disparity=max(max_d, 1e-6),
    )
    states = _start_growths(scene, lines, params)
    ends = max(2 * len(states), 1)
    while any(a for s in states for a in s.active):
        stopped = sum(not a for s in states for a in s.active)
        report(
            progress, stopped / ends, f"growing: {ends - stopped} line ends still growing", cancel
        )
        # a round: a step at every growing start, then at every growing end. An end whose window
        # the start's step cannot change (the line holds 2 M pairs already) steps in the same
        # batch; the others after the starts' steps, as in turn.
        early = [s for s in states if s.active[1] and (not s.active[0] or _ends_apart(s, params))]
        jobs = [(s, 0) for s in states if s.active[0]] + [(s, 1) for s in early]
        late = [(s, 1) for s in states if s.active[1] and not any(s is e for e in early)]
        for (state, end), outcome in zip(jobs, _grow_step(scene, jobs, params), strict=True):
            state.apply(end, outcome, params)
        if late:
            for (state, end), outcome in zip(late, _grow_step(scene, late, params), strict=True):
                state.apply(end, outcome, params)
    used = [line.id for line in lines] + [s for line in lines for s in line.source_ids]
    next_id = max(used, default=0) + 1
    out: list[LineCandidate] = []
    grown_px: list[tuple[int, float]] = []
    rejections: list[Rejection] = []
    records: list[GrowthRecord] = []
    for line, state in zip(lines, states, strict=True):
        steps, added = state.steps, state.added
        first, second = (
            float(sum(s.length_px for s in steps if s.end == END_NAMES[e])) for e in (0, 1)
        )
        per_end = (first, second)
        if steps:
            new_pts = np.concatenate(added)
            border1 = unique_points(
                np.concatenate([line.border1, np.rint(new_pts[:, 0:2])]).astype(np.int32)
            )
            border2 = unique_points(
                np.concatenate([line.border2, np.rint(new_pts[:, 2:4])]).astype(np.int32)
            )
            fit1, fit2 = fit_borders(border1, border2, params.parabola_angle_step)
            result = line_from_pairs(
                next_id, state.pairs, border1, border2, fit1, fit2, tuple(line.source_ids)
            )
            next_id += 1
        else:
            result = line
        out.append(result)
        grown_px.append((result.id, per_end[0] + per_end[1]))
        for e, stop in enumerate(state.stops):
            if stop is not None:
                tried = f" (smallest M tried {stop.window})" if stop.window else ""
                rejections.append(
                    Rejection(
                        STAGE,
                        "line end",
                        result.id,
                        stop.test,
                        float(stop.measured),
                        float(stop.limit),
                        np.rint(stop.pixels).astype(np.int32),
                        f"{END_NAMES[e]} of the line stopped{tried}",
                    )
                )
        records.append(
            GrowthRecord(
                line_id=line.id,
                new_id=result.id,
                grown_px=per_end,
                real_world_thickness=state.rwt,
                steps=tuple(steps),
                added_pairs=np.concatenate(added) if added else np.zeros((0, 4)),
            )
        )
    report(progress, 1.0, "growing done", cancel)
    return Growing(
        lines=tuple(out),
        grown_px=tuple(grown_px),
        rejections=tuple(rejections),
        records=tuple(records),
    )
