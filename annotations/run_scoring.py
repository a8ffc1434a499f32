"""Scoring of detection runs against ground truth (chapter 4): per image, per stage, TABLE 6.

:func:`evaluate_run` scores a project run against the project's truth (or the
generator's); :func:`score` any (run record, truth) pairs, as the monocular
evaluation (:mod:`annotations.run_mono`) and the benchmarks do.
"""

from __future__ import annotations

import dataclasses
from collections.abc import Callable, Iterable, Mapping, Sequence
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from pipeline.errors import FileFormatError, InputError
from pipeline.progress import report

from .matching import BSDS_MAX_DIST, DEFAULT_MIN_ON_TRUTH, truth_line_masks
from .metrics import (
    Comparison,
    PairEvaluation,
    PairRun,
    StageSummary,
    compare_stages,
    evaluate_pair,
    summarise,
)
from .project import Project
from .run_records import DEFAULT_RUN, NPZ_ERRORS, open_project_run
from .truth import DEFAULT_TOLERANCE_PX, Truth

TRUTH_SOURCES = ("project", "synthetic")


@dataclass(frozen=True)
class Evaluation:
    """A scored run: per-image evaluations, per-stage summaries, TABLE 6 and the settings used."""

    title: str
    evaluations: tuple[PairEvaluation, ...]
    summaries: tuple[StageSummary, ...]
    comparisons: tuple[Comparison, ...]
    settings: dict
    skipped: tuple[tuple[str, str], ...] = ()  # (pair id, why)
    truths: dict = field(default_factory=dict, compare=False, repr=False)
    """The project truth each pair was scored against, by pair id (depth scoring reuses it)."""


def score(
    title: str,
    items: Iterable[tuple[PairRun, Truth | np.ndarray | Mapping[int, np.ndarray]]],
    tolerance_px: int = DEFAULT_TOLERANCE_PX,
    min_on_truth: float = DEFAULT_MIN_ON_TRUTH,
    max_dist: float = BSDS_MAX_DIST,
    pixel_method: str = "bipartite",
    truth_source: str = "project",
    skipped: Sequence[tuple[str, str]] = (),
) -> Evaluation:
    """Evaluate (run, truth) pairs and summarise them."""
    evaluations = tuple(
        evaluate_pair(run, truth, tolerance_px, min_on_truth, max_dist, pixel_method)
        for run, truth in items
    )
    if not evaluations:
        raise InputError(f"{title}: no pair to score")
    stages = evaluations[0].stages
    odd = [e.pair_id for e in evaluations if e.stages != stages]
    if odd:
        raise InputError(
            f"{title}: pairs {', '.join(odd)} have other stages than {', '.join(stages)}"
        )
    summaries = summarise(evaluations)
    settings = {
        "tolerance_px": int(tolerance_px),
        "min_on_truth": float(min_on_truth),
        "max_dist": float(max_dist),
        "pixel_method": pixel_method,
        "truth": truth_source,
    }
    return Evaluation(
        title, evaluations, summaries, compare_stages(summaries), settings, tuple(skipped)
    )


def read_truth_arrays(path: Path, keys: Sequence[str]) -> tuple[np.ndarray, ...]:
    """Arrays ``keys`` of a generator truth file (``synthetic/<id>_truth.npz``), read strictly."""
    try:
        with np.load(path, allow_pickle=False) as data:
            for key in keys:
                if key not in data.files:
                    raise FileFormatError(path, "missing", key)
            return tuple(np.asarray(data[key]) for key in keys)
    except NPZ_ERRORS as exc:
        raise FileFormatError(path, f"not a readable .npz file ({exc})") from None


def synthetic_truth(project: Project, pair_id: str) -> np.ndarray:
    """The generator's exact left instance mask of a synthetic pair
    (``synthetic/<id>_truth.npz``)."""
    path = project.path(f"synthetic/{pair_id}_truth.npz")
    if not path.is_file():
        raise InputError(f"{path}: no generator truth for pair {pair_id} (not a synthetic pair)")
    return read_truth_arrays(path, ("instance_left",))[0].astype(np.uint16)


PairSource = Callable[[str], tuple[np.ndarray, dict, PairRun]]
"""``source(pair_id) -> (left RGB, {line id: bool mask}, PairRun)``: what a report draws for a
pair."""


def _project_truth(
    project: Project, pair_id: str, truth_source: str, loaded: dict | None = None
) -> dict[int, np.ndarray]:
    """The pair's true line masks; the project truth read is kept in ``loaded`` when given."""
    if truth_source == "synthetic":
        return truth_line_masks(synthetic_truth(project, pair_id))
    truth = project.load_truth(pair_id)
    if truth is None:
        raise InputError(f"pair {pair_id} has no ground truth")
    if loaded is not None:
        loaded[pair_id] = truth
    return truth.line_masks()


def project_pair_source(
    project: Project, name: str = DEFAULT_RUN, truth_source: str = "project"
) -> PairSource:
    """The pair source of a project run, for :func:`annotations.report.write_report`."""
    record = open_project_run(project, name)
    if record is None:
        raise InputError(f"project {project.name!r} has no run {name!r}")
    return lambda pid: (
        project.load_pair(pid)[0],
        _project_truth(project, pid, truth_source),
        record.load_pair(pid),
    )


def evaluate_run(
    project: Project,
    name: str = DEFAULT_RUN,
    pair_ids: Sequence[str] | None = None,
    tolerance_px: int = DEFAULT_TOLERANCE_PX,
    min_on_truth: float = DEFAULT_MIN_ON_TRUTH,
    max_dist: float = BSDS_MAX_DIST,
    pixel_method: str = "bipartite",
    truth_source: str = "project",
    skip_missing: bool = False,
    progress=None,
    cancel=None,
) -> Evaluation:
    """Score run ``name`` of ``project`` against the project's truth (or the generator's,
    ``truth_source="synthetic"``).

    Pairs without truth, or without a result in the run, are an error that
    lists them, unless ``skip_missing`` (then they are listed in ``skipped``).
    """
    if truth_source not in TRUTH_SOURCES:
        raise InputError(
            f"truth source must be one of {', '.join(TRUTH_SOURCES)}, got {truth_source!r}"
        )
    record = open_project_run(project, name)
    if record is None:
        raise InputError(
            f"project {project.name!r} has no run {name!r} yet (run the detector first)"
        )
    wanted = list(pair_ids) if pair_ids is not None else list(project.pair_ids)
    if truth_source == "project":
        without = set(project.pairs_without_truth())
        no_truth = [p for p in wanted if p in without]
    else:
        no_truth = [p for p in wanted if not project.path(f"synthetic/{p}_truth.npz").is_file()]
    no_result = [p for p in wanted if p not in record.done()]
    if (no_truth or no_result) and not skip_missing:
        parts = []
        if no_truth:
            parts.append(f"pairs without ground truth: {', '.join(no_truth)}")
        if no_result:
            failed = [f"{p} ({status.error})" for p in no_result if (status := record.status(p))]
            missing = [p for p in no_result if not record.status(p)]
            if failed:
                parts.append(f"pairs the run failed on: {', '.join(failed)}")
            if missing:
                parts.append(f"pairs not run yet: {', '.join(missing)}")
        raise InputError(f"cannot score run {name!r} of {project.folder}: " + "; ".join(parts))
    skipped = [(p, "no ground truth") for p in no_truth] + [
        (p, "no result in the run") for p in no_result if p not in no_truth
    ]
    usable = [p for p in wanted if p not in no_truth and p not in no_result]
    items: list[tuple[PairRun, dict[int, np.ndarray]]] = []
    truths: dict[str, Truth] = {}
    for i, pid in enumerate(usable):
        report(progress, i / max(len(usable), 1), f"{pid}: scoring", cancel)
        items.append((record.load_pair(pid), _project_truth(project, pid, truth_source, truths)))
    evaluation = dataclasses.replace(
        score(
            f"{project.name} / run {name}",
            items,
            tolerance_px,
            min_on_truth,
            max_dist,
            pixel_method,
            truth_source,
            skipped,
        ),
        truths=truths,
    )
    report(progress, 1.0, "scored", cancel)
    return evaluation
