"""The runs a project holds, side by side: name, date, parameters and how many pairs each has done.

A project keeps every detection run in its own folder (``runs/<name>/``,
see :mod:`annotations.run_records`). This module lists them (the project file's
entries and any run folder on disk), says how a run's parameters differ from
TABLE 7's defaults, and decides where a new run goes: a run is one parameter
set, so running with other parameters than the current run's makes a new
named run and never replaces another run's results (:func:`run_for`).
"""

from __future__ import annotations

import math
import re
from collections.abc import Sequence
from dataclasses import dataclass
from pathlib import Path

from pipeline.errors import CatenaryError, InputError
from pipeline.parameters import Parameters, parameter_fields
from pipeline.progress import report

from .metrics import PairEvaluation, PairRun, evaluate_pair
from .project import Project, check_name
from .run_records import DEFAULT_RUN, RUN_FILE, RunRecord, open_project_run, open_run, run_folder
from .truth import Truth


@dataclass(frozen=True)
class RunInfo:
    """One run of a project as a run selector lists it; ``error`` says why it cannot be read."""

    name: str
    folder: Path
    created: str = ""
    parameters: Parameters | None = None
    done: int = 0
    failed: int = 0
    record: RunRecord | None = None
    error: str | None = None

    @property
    def summary(self) -> str:
        return (
            parameters_summary(self.parameters)
            if self.parameters is not None
            else "parameters unreadable"
        )

    def label(self, pairs: int | None = None) -> str:
        """``name · date · N/M pairs · parameters`` for a selector."""
        if self.error:
            return f"{self.name} · unreadable: {self.error}"
        date = self.created.replace("T", " ")[:16] if self.created else "no date"
        of = f"/{pairs}" if pairs is not None else ""
        failed = f", {self.failed} failed" if self.failed else ""
        return f"{self.name} · {date} · {self.done}{of} pairs{failed} · {self.summary}"


def _value(value) -> str:
    if isinstance(value, float):
        return f"{value:.4g}" if math.isfinite(value) else str(value)
    return str(value)


def parameters_summary(params: Parameters, base: Parameters | None = None, limit: int = 4) -> str:
    """The fields of ``params`` that differ from ``base`` (TABLE 7 defaults), by symbol: ``x=0.8,
    w=0.3``."""
    base = base or Parameters()
    changed = [
        f"{f.metadata.get('symbol') or f.name}={_value(getattr(params, f.name))}"
        for f in parameter_fields()
        if getattr(params, f.name) != getattr(base, f.name)
    ]
    if not changed:
        return "TABLE 7 defaults"
    more = f" and {len(changed) - limit} more" if len(changed) > limit else ""
    return ", ".join(changed[:limit]) + more


def parameter_changes(a: Parameters, b: Parameters) -> list[tuple[str, str, str]]:
    """(field name, value in ``a``, value in ``b``) of every field the two sets differ in."""
    return [
        (f.name, _value(getattr(a, f.name)), _value(getattr(b, f.name)))
        for f in parameter_fields()
        if getattr(a, f.name) != getattr(b, f.name)
    ]


def _info(name: str, folder: Path) -> RunInfo:
    try:
        record = open_run(folder)
        params = record.load_parameters()
    except CatenaryError as exc:
        return RunInfo(name, folder, error=str(exc))
    failed = sum(1 for p in record.pairs if p.status == "failed")
    return RunInfo(record.name, folder, record.created, params, len(record.done()), failed, record)


def project_runs(project: Project) -> tuple[RunInfo, ...]:
    """Every run of ``project``: its project-file entries and run folders on disk, oldest first."""
    seen: dict[Path, str] = {}
    for entry in project.runs:
        seen.setdefault(project.path(entry.folder).resolve(), entry.name)
    runs_dir = project.path("runs")
    if runs_dir.is_dir():
        for folder in sorted(runs_dir.iterdir()):
            if (folder / RUN_FILE).is_file():
                seen.setdefault(folder.resolve(), folder.name)
    infos = [_info(name, folder) for folder, name in seen.items() if (folder / RUN_FILE).is_file()]
    return tuple(sorted(infos, key=lambda r: (r.created or "~", r.name)))


def latest_run(project: Project) -> RunInfo | None:
    """The run to show when a project opens: the newest readable run with a pair done."""
    usable = [r for r in project_runs(project) if r.error is None and r.done]
    return usable[-1] if usable else None


def run_with_parameters(runs: Sequence[RunInfo], params: Parameters) -> str | None:
    """The name of the newest of ``runs`` (:func:`project_runs`) made with exactly ``params``, or
    None."""
    for info in reversed(runs):
        if info.error is None and info.parameters == params:
            return info.name
    return None


def suggest_run_name(project: Project, runs: Sequence[RunInfo]) -> str:
    """A free run name: ``run-<n>`` after the highest number in use (``runs`` from
    :func:`project_runs`)."""
    names = {r.name for r in runs} | {r.name for r in project.runs}
    numbers = [int(m.group(1)) for n in names if (m := re.fullmatch(r"run-(\d+)", n))]
    k = max(numbers, default=1) + 1
    while f"run-{k}" in names:
        k += 1
    return f"run-{k}"


@dataclass(frozen=True)
class RunChoice:
    """Where a run with given parameters goes: ``name``, and whether that needs asking (a new
    run)."""

    name: str
    new: bool
    reason: str = ""


def run_for(project: Project, current: str | None, params: Parameters) -> RunChoice:
    """Keep adding to ``current`` while its parameters are ``params``; otherwise a run made with
    them, or a new one (``new``: ask the user for its name, :func:`suggest_run_name` suggested)."""
    current = current or DEFAULT_RUN
    folder = run_folder(project, current)
    if not (folder / RUN_FILE).is_file():
        return RunChoice(current, False)
    info = _info(current, folder)
    if info.error is None and info.parameters == params:
        return RunChoice(current, False)
    runs = project_runs(project)
    other = run_with_parameters(runs, params)
    if other is not None:
        return RunChoice(other, False, f"run {other!r} was made with these parameters")
    why = (
        f"run {current!r} cannot be read ({info.error})"
        if info.error
        else f"run {current!r} was made with other parameters ({info.summary})"
    )
    return RunChoice(suggest_run_name(project, runs), True, why)


def check_new_run(project: Project, name: str, params: Parameters) -> None:
    """Refuse a name whose run holds results of other parameters (they would be lost)."""
    check_name(name, "run name")
    folder = run_folder(project, name)
    if (folder / RUN_FILE).is_file():
        info = _info(name, folder)
        if info.error is not None or info.parameters != params:
            raise InputError(
                f"run {name!r} already holds results of other parameters; pick another name"
            )


@dataclass(frozen=True)
class LoadedRun:
    """A run's stored results: records and scores of the pairs it has done, and why others
    failed."""

    name: str
    record: RunRecord
    parameters: Parameters
    records: dict[str, PairRun]
    evaluations: dict[str, PairEvaluation]
    errors: dict[str, str]


def load_run_results(
    project: Project,
    name: str,
    truths: dict[str, Truth] | None = None,
    first: Sequence[str] = (),
    on_pair=None,
    pixel_method: str = "bipartite",
    pair_ids: Sequence[str] | None = None,
    progress=None,
    cancel=None,
) -> LoadedRun:
    """Read run ``name``'s pair records and score them (chapter 4) against ``truths`` or the truth
    files.

    Only ``pair_ids`` when given (all done pairs otherwise); pairs in ``first`` are read first;
    ``on_pair(pair_id, record, evaluation, error)`` hears each pair as it is done (record None
    with the error when it cannot be read; evaluation None without truth). ``pixel_method``: that of
    :func:`annotations.metrics.evaluate_pair` (``"distance"`` is ten times faster
    than the BSDS matching when the pixel figures are not shown).
    """
    record = open_project_run(project, name)
    if record is None:
        raise InputError(f"project {project.name!r} has no run {name!r}")
    params = record.load_parameters()
    errors = {
        p.id: p.error or "failed"
        for p in record.pairs
        if p.status == "failed" and p.id in project.pair_ids
    }
    done = [
        p for p in project.pair_ids if p in record.done() and (pair_ids is None or p in pair_ids)
    ]
    done = [p for p in first if p in done] + [p for p in done if p not in first]
    records, evaluations = {}, {}
    for i, pid in enumerate(done):
        report(progress, i / max(len(done), 1), f"{pid}: reading run {name}", cancel)
        try:
            run = record.load_pair(pid)
        except CatenaryError as exc:
            errors[pid] = f"its stored result cannot be read: {exc}"
            if on_pair is not None:
                on_pair(pid, None, None, errors[pid])
            continue
        records[pid] = run
        try:
            truth = truths[pid] if truths is not None and pid in truths else project.load_truth(pid)
        except CatenaryError:
            truth = None  # an unreadable truth file: the Annotate pane reports it; no score
        if truth is not None and truth.lines:
            evaluations[pid] = evaluate_pair(run, truth, pixel_method=pixel_method)
        if on_pair is not None:
            on_pair(pid, run, evaluations.get(pid), None)
    report(progress, 1.0, f"run {name}: {len(records)} pair(s) read", cancel)
    return LoadedRun(name, record, params, records, evaluations, errors)
