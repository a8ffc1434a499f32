"""Two runs of a project side by side: per-stage chapter-4 figures and the true lines whose fate
changed.

Both runs are scored against the same truth on the pairs both have done
(:func:`compare_runs`); :func:`compare_evaluations` does the comparison on
evaluations already made. Per stage it gives run A's and run B's
:class:`annotations.metrics.StageSummary` (TP, FP, FN, TPR eq. 73, FPPI
eq. 76, FPR eq. 79); per true line (:class:`FateChange`) whether each run's
last stage found it and, where one lost it, at which stage and why
(:class:`annotations.metrics.LineFate`). False positives only one run has
are counted per pair (:class:`PairDelta`).
"""

from __future__ import annotations

from collections.abc import Mapping, Sequence
from dataclasses import dataclass, replace

from pipeline.errors import InputError
from pipeline.progress import report

from .metrics import PairEvaluation, StageSummary, evaluate_pair, summarise
from .project import Project
from .run_records import open_project_run


@dataclass(frozen=True)
class FateChange:
    """A true line one run's last stage found and the other's did not."""

    pair_id: str
    line_id: int
    found_in_a: bool
    found_in_b: bool
    lost_at: str | None  # the stage of the run that lost it
    reason: str

    @property
    def change(self) -> str:
        return "lost in B" if self.found_in_a else "found in B"


@dataclass(frozen=True)
class PairDelta:
    """One pair's last-stage counts in both runs."""

    pair_id: str
    tp_a: int
    tp_b: int
    fp_a: int
    fp_b: int
    fn_a: int
    fn_b: int


@dataclass(frozen=True)
class RunComparison:
    name_a: str
    name_b: str
    pairs: tuple[str, ...]
    summaries_a: tuple[StageSummary, ...]
    summaries_b: tuple[StageSummary, ...]
    changes: tuple[FateChange, ...]
    deltas: tuple[PairDelta, ...]
    skipped: tuple[tuple[str, str], ...] = ()

    @property
    def stages(self) -> tuple[str, ...]:
        """Stages both runs have, in run A's order."""
        b = {s.stage for s in self.summaries_b}
        return tuple(s.stage for s in self.summaries_a if s.stage in b)

    def summary(self, run: str, stage: str) -> StageSummary:
        summaries = self.summaries_a if run == "A" else self.summaries_b
        return next(s for s in summaries if s.stage == stage)

    @property
    def lost(self) -> tuple[FateChange, ...]:
        return tuple(c for c in self.changes if c.found_in_a)

    @property
    def gained(self) -> tuple[FateChange, ...]:
        return tuple(c for c in self.changes if c.found_in_b)


def _found_at_end(evaluation: PairEvaluation) -> set[int]:
    return set(evaluation.scores[-1].detected_line_ids)


def compare_evaluations(
    name_a: str, a: Mapping[str, PairEvaluation], name_b: str, b: Mapping[str, PairEvaluation]
) -> RunComparison:
    """Compare two runs' evaluations of the same truth on the pairs both have."""
    pairs = tuple(p for p in a if p in b)
    if not pairs:
        raise InputError(f"runs {name_a!r} and {name_b!r} have no scored pair in common")
    changes, deltas = [], []
    for pid in pairs:
        ea, eb = a[pid], b[pid]
        found_a, found_b = _found_at_end(ea), _found_at_end(eb)
        fates_a = {f.line_id: f for f in ea.line_fates}
        fates_b = {f.line_id: f for f in eb.line_fates}
        for line_id in sorted(found_a ^ found_b):
            fate = fates_b.get(line_id) if line_id in found_a else fates_a.get(line_id)
            changes.append(
                FateChange(
                    pid,
                    line_id,
                    line_id in found_a,
                    line_id in found_b,
                    fate.lost_at if fate else None,
                    fate.reason if fate else "not found",
                )
            )
        ca, cb = ea.counts[-1], eb.counts[-1]
        deltas.append(PairDelta(pid, ca.TP, cb.TP, ca.FP, cb.FP, ca.FN, cb.FN))
    skipped = tuple((p, f"only in run {name_a}") for p in a if p not in b) + tuple(
        (p, f"only in run {name_b}") for p in b if p not in a
    )
    return RunComparison(
        name_a,
        name_b,
        pairs,
        summarise([a[p] for p in pairs]),
        summarise([b[p] for p in pairs]),
        tuple(changes),
        tuple(deltas),
        skipped,
    )


def compare_runs(
    project: Project,
    name_a: str,
    name_b: str,
    pair_ids: Sequence[str] | None = None,
    progress=None,
    cancel=None,
) -> RunComparison:
    """Score runs ``name_a`` and ``name_b`` of ``project`` on the pairs both have done and with
    truth; compare them."""
    if name_a == name_b:
        raise InputError(f"compare two different runs (both are {name_a!r})")
    records = {}
    for name in (name_a, name_b):
        record = open_project_run(project, name)
        if record is None:
            raise InputError(f"project {project.name!r} has no run {name!r}")
        records[name] = record
    wanted = list(pair_ids) if pair_ids is not None else list(project.pair_ids)
    without_truth = set(project.pairs_without_truth())
    done = [set(r.done()) for r in records.values()]
    common = [p for p in wanted if p not in without_truth and all(p in d for d in done)]
    if not common:
        raise InputError(
            f"runs {name_a!r} and {name_b!r} have no pair with ground truth done by both"
        )
    evaluations: dict[str, dict[str, PairEvaluation]] = {name_a: {}, name_b: {}}
    steps = 2 * len(common)
    for i, pid in enumerate(common):
        truth = project.load_truth(pid)
        assert truth is not None  # common holds pairs with truth only
        for j, name in enumerate((name_a, name_b)):
            report(progress, (2 * i + j) / steps, f"{pid}: scoring run {name}", cancel)
            evaluations[name][pid] = evaluate_pair(records[name].load_pair(pid), truth)
    report(progress, 1.0, "compared", cancel)
    out = compare_evaluations(name_a, evaluations[name_a], name_b, evaluations[name_b])
    skipped = tuple(
        (p, "no ground truth" if p in without_truth else "not done by both runs")
        for p in wanted
        if p not in common
    )
    return replace(out, skipped=skipped)
