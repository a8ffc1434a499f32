"""Training the verification stage on a project's ground truth (``catenary train``).

Each candidate of each image is labelled by chapter 4's rule (4.1): positive
when at least 90 % of its pixels lie on the 5 px tolerance band of the
truth (:func:`annotations.matching.score_stage`). The pipeline runs with
verification off, so every 2D candidate is an example for the 2D classifier
and, with 3D filtering's measurements of it, for the 3D classifier.

Figures are cross-validated by image (``GroupKFold``: one image's
candidates never sit in two folds). The classifier is scikit-learn's
``HistGradientBoostingClassifier``; its out-of-fold decision values are
calibrated by a sigmoid (Platt scaling, a logistic regression), so a score
is a probability. The threshold of each stage is the highest one whose
out-of-fold scores keep ``min_line_recall`` of the true lines that had a
correct candidate (each keeps at least one) and ``min_length_recall`` of the
correct candidates' length (so merging still has the pieces): the model's
thresholds when it has no per-size ones. Each size of the stereo pairs with
:data:`MIN_SIZE_PAIRS` or more gets its own thresholds by a budget of false
candidates per image (:func:`size_thresholds`): a rule set by hundreds of
false candidates rather than by the one or two weakest lines, and one that
means the same at any image size; images of other sizes, single images too,
get them interpolated by diagonal (:meth:`VerificationModel.threshold`).
Single images get, per size of :data:`MIN_SIZE_PAIRS` training images or more
(stereo or single), the 2D threshold of the last stage's budget
(:func:`single_image_thresholds`): their 2D verification is their output.
Trained on stereo pairs and single images together, the stereo pairs' 2D
classifier learns from the stereo pairs alone (the gate before 3D
verification on the same rig: real photographs of other cameras in its
training cost generated scenes' lines) and single images get their own
classifier (``"mono"``) of every image.
"""

from __future__ import annotations

import datetime as _dt
import time
from collections.abc import Sequence
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np

from pipeline.errors import Cancelled, InputError
from pipeline.parameters import Parameters
from pipeline.progress import report, sub_progress
from pipeline.verification import KINDS, VerificationModel, library_versions
from pipeline.verification_features import (
    FEATURES_2D,
    FEATURES_3D,
    ImageCues,
    features_2d,
    features_3d,
)

from .matching import score_stage

MIN_LINE_RECALL = {"2D": 0.99, "3D": 0.97}
"""Share of the true lines each stage's threshold keeps out of fold (2D passes what 3D decides on);
chosen on validation seeds 2000-2019 (960x540) and 2500-2511 (1920x1080), never on the bench's."""
MIN_LENGTH_RECALL = 0.0
FALSE_PER_IMAGE = {"2D": 5.0, "3D": 0.75}
"""Per image size of the stereo pairs: the false candidates per image that 2D verification, then
3D verification after it, let through out of fold. Chosen on validation seeds 2000-2019,
2100-2219 (960x540) and 2500-2511, 2600-2707 (1920x1080): 94.4 % of their lines at 0.93 false
candidates per image after 3D verification, against 93.1 % at 1.12 by the line shares alone
(candidates before the thin-wire ridge ones)."""
MIN_SIZE_PAIRS = 10
"""Stereo pairs (or, without stereo pairs, single images) of one image size needed for that size's
own thresholds."""
FOLDS = 5
_HGB = {
    "max_iter": 60,
    "learning_rate": 0.15,
    "max_leaf_nodes": 15,
    "min_samples_leaf": 20,
    "l2_regularization": 1.0,
    "random_state": 0,
}


@dataclass(frozen=True)
class ImageExamples:
    """The labelled candidates of one image, for one stage each (2D, and 3D when stereo)."""

    image_id: str
    source: str
    size: tuple[int, int]  # width, height
    true_lines: int
    features: dict = field(default_factory=dict)  # kind -> (n, F) array
    labels: dict = field(default_factory=dict)  # kind -> (n,) bool
    line_ids: dict = field(
        default_factory=dict
    )  # kind -> (n,) true line id, 0 for a false candidate
    lengths: dict = field(default_factory=dict)  # kind -> (n,) centre-curve length px


def _labelled(kind, candidates, matrix, truth, out):
    score = score_stage(candidates, truth)
    out.features[kind] = np.asarray(matrix, np.float64)
    out.labels[kind] = np.array([m.correct for m in score.matches], bool)
    out.line_ids[kind] = np.array([m.line_id or 0 for m in score.matches], np.int64)
    out.lengths[kind] = np.array([c.length_px for c in candidates], np.float64)


def examples_from_result(
    image_id: str, source: str, result, truth: np.ndarray, params: Parameters
) -> ImageExamples:
    """Labelled examples of one ``run_pipeline`` / ``run_mono`` result against an instance mask
    ``truth``."""
    features = result.features
    pre = result.preprocessing
    rgb = getattr(pre, "left_rgb", None)
    rgb = pre.rgb if rgb is None else rgb
    truth = np.asarray(truth)
    if truth.shape[:2] != features.labels.shape[:2]:
        raise InputError(
            f"{image_id}: the truth is {truth.shape[1]}x{truth.shape[0]} px, the image "
            f"{features.labels.shape[1]}x{features.labels.shape[0]} px"
        )
    height, width = truth.shape[:2]
    out = ImageExamples(image_id, source, (width, height), int(len(np.unique(truth[truth > 0]))))
    cues = ImageCues(rgb, features)
    candidates = tuple(result.detection_2d.candidates)
    x2 = features_2d(candidates, cues)
    _labelled("2D", candidates, x2, truth, out)
    filtering = getattr(result, "filtering_3d", None)
    if filtering is not None:  # 3D verification decides on every candidate 3D filtering measured
        measurements = [filtering.measurement(c.id) for c in candidates]
        x3 = features_3d(candidates, measurements, result.depth, cues, params, x2)
        _labelled("3D", candidates, x3, truth, out)
    return out


def training_parameters(params: Parameters | None) -> Parameters:
    """The parameters examples are collected with: the given ones with verification off."""
    return (params or Parameters()).replace(verification="off")


def collect_project(
    project,
    params: Parameters | None = None,
    pair_ids: Sequence[str] | None = None,
    truth_source: str = "project",
    progress=None,
    cancel=None,
    executor=None,
) -> list[ImageExamples]:
    """Run the pipeline (verification off) on every pair of ``project`` with truth and label its
    candidates; with an ``executor`` (annotations.executor) the pairs run on its workers.
    """
    params = training_parameters(params)
    wanted = list(pair_ids) if pair_ids is not None else list(project.pair_ids)
    if truth_source == "project":
        wanted = [p for p in wanted if project.load_truth(p) is not None]
    if not wanted:
        raise InputError(f"project {project.name!r} has no pair with ground truth to train on")
    if executor is not None:
        from .executor import map_ordered

        executor.require_folder(str(project.folder))
        tasks = {pid: (str(project.folder), pid, params, truth_source) for pid in wanted}
        return list(map_ordered(executor, _pair_task, tasks, progress, cancel).values())
    calibration = project.calibration()
    out = []
    for i, pid in enumerate(wanted):
        report(progress, i / len(wanted), f"{project.name}/{pid}: running the detector", cancel)
        pair_progress = sub_progress(progress, i / len(wanted), (i + 1) / len(wanted))
        out.append(
            _pair_examples(project, pid, params, truth_source, calibration, pair_progress, cancel)
        )
    return out


def _pair_examples(project, pid, params, truth_source, calibration, progress=None, cancel=None):
    from pipeline.run import run_pipeline

    from .run_scoring import synthetic_truth

    left, right = project.load_pair(pid)
    result = run_pipeline(
        left,
        right,
        calibration,
        params,
        rectified=project.pair(pid).rectified,
        progress=progress,
        cancel=cancel,
    )
    truth = (
        synthetic_truth(project, pid)
        if truth_source == "synthetic"
        else project.load_truth(pid).instance_mask()
    )
    return examples_from_result(f"{project.name}/{pid}", str(project.folder), result, truth, params)


def _pair_task(
    folder: str, pid: str, params: Parameters, truth_source: str, cancel=None
) -> ImageExamples:
    """A worker's task: one pair's labelled candidates (the worker opens the project itself)."""
    from .executor import task_cancel
    from .project import open_project

    project = open_project(folder)
    with task_cancel(cancel) as token:
        return _pair_examples(
            project, pid, params, truth_source, project.calibration(), cancel=token
        )


def collect_mono(
    images_folder,
    gt_folder,
    fmt: str = "bsds",
    params: Parameters | None = None,
    progress=None,
    cancel=None,
) -> list[ImageExamples]:
    """Run the 2D pipeline on every image with truth in ``gt_folder`` and label its candidates (2D
    only)."""
    from pipeline.fileio import read_image
    from pipeline.run import run_mono

    from .run_mono import load_mono_truth, mono_images, mono_truth_path

    params = training_parameters(params)
    images = mono_images(images_folder)
    gt = Path(gt_folder)
    names = [n for n in images if mono_truth_path(gt, n, fmt).is_file()]
    if not names:
        raise InputError(f"{gt}: no ground truth for any image of {images_folder}")
    out = []
    for i, name in enumerate(names):
        report(progress, i / len(names), f"{name}: running the 2D detector", cancel)
        result = run_mono(read_image(images[name]), params, cancel=cancel)
        truth = load_mono_truth(mono_truth_path(gt, name, fmt), fmt)
        out.append(examples_from_result(name, str(images_folder), result, truth, params))
    return out


# ---------------------------------------------------------------------------------- training
@dataclass(frozen=True)
class StageFigures:
    """Cross-validated figures of one classifier at its chosen threshold (out-of-fold scores)."""

    kind: str
    images: int
    candidates: int
    positives: int
    threshold: float
    line_recall: float  # true lines with a correct candidate that keep one
    length_recall: float  # share of the correct candidates' length kept
    false_kept: float  # false candidates kept per image
    false_before: float  # false candidates per image before verification
    auc: float
    log_loss: float

    def line(self) -> str:
        return (
            f"{self.kind}: {self.images} images, {self.candidates} candidates ({self.positives} "
            f"correct); threshold {self.threshold:.3f}: keeps {100 * self.line_recall:.1f} % of "
            f"the lines, {100 * self.length_recall:.1f} % of the correct length; false candidates "
            f"per image {self.false_before:.1f} -> {self.false_kept:.2f}; ROC AUC {self.auc:.3f}"
        )


def _stack(examples, kind):
    rows = [(k, e) for k, e in enumerate(examples) if kind in e.features and len(e.labels[kind])]
    if not rows:
        return None
    x = np.concatenate([e.features[kind] for _, e in rows])
    y = np.concatenate([e.labels[kind] for _, e in rows])
    groups = np.concatenate([np.full(len(e.labels[kind]), k) for k, e in rows])
    lines = np.concatenate([e.line_ids[kind] for _, e in rows])
    lengths = np.concatenate([e.lengths[kind] for _, e in rows])
    return x, y, groups, lines, lengths, len(rows)


def _classifier():
    from sklearn.ensemble import HistGradientBoostingClassifier

    return HistGradientBoostingClassifier(**_HGB)


def _splits(y, groups, folds):
    from sklearn.model_selection import GroupKFold

    n = min(folds, len(np.unique(groups)))
    if n < 2:
        raise InputError("training needs at least two images with candidates (folds are by image)")
    return list(GroupKFold(n_splits=n).split(np.zeros(len(y)), y, groups))


def choose_threshold(
    scores,
    y,
    groups,
    lines,
    lengths,
    min_line_recall=MIN_LINE_RECALL["2D"],
    min_length_recall=MIN_LENGTH_RECALL,
) -> float:
    """The highest threshold keeping ``min_line_recall`` of the true lines and ``min_length_recall``
    of the correct length (out-of-fold ``scores``); 0 when no positive exists."""
    pos = np.nonzero(y)[0]
    if not len(pos):
        return 0.0
    # a line is kept at threshold t when its best candidate scores >= t
    key = groups[pos] * (int(lines.max()) + 1) + lines[pos]
    _, inverse = np.unique(key, return_inverse=True)
    best = np.full(inverse.max() + 1, -np.inf)
    np.maximum.at(best, inverse, scores[pos])
    line_t = np.quantile(best, 1.0 - min_line_recall, method="lower")
    order = np.argsort(-scores[pos])
    cum = np.cumsum(lengths[pos][order]) / max(lengths[pos].sum(), 1e-9)
    length_t = scores[pos][order][min(np.searchsorted(cum, min_length_recall), len(pos) - 1)]
    return float(min(line_t, length_t))


def _figures(kind, scores, threshold, y, groups, lines, lengths, n_images) -> StageFigures:
    from sklearn.metrics import log_loss, roc_auc_score

    keep = scores >= threshold
    pos = y.astype(bool)
    key = groups * (int(lines.max(initial=0)) + 1) + lines
    true_lines = np.unique(key[pos])
    kept_lines = np.unique(key[pos & keep])
    auc = float(roc_auc_score(y, scores)) if 0 < pos.sum() < len(y) else float("nan")
    return StageFigures(
        kind,
        n_images,
        len(y),
        int(pos.sum()),
        float(threshold),
        len(kept_lines) / max(len(true_lines), 1),
        float(lengths[pos & keep].sum() / max(lengths[pos].sum(), 1e-9)),
        float(np.count_nonzero(~pos & keep) / n_images),
        float(np.count_nonzero(~pos) / n_images),
        auc,
        float(log_loss(y, np.clip(scores, 1e-6, 1 - 1e-6), labels=[0, 1])),
    )


def _budget_threshold(false_scores: np.ndarray, n_images: int, per_image: float) -> float:
    """The lowest threshold letting through at most ``per_image`` false candidates per image."""
    ranked = np.sort(false_scores)[::-1]
    allowed = int(per_image * n_images)
    return float(np.nextafter(ranked[allowed], np.inf)) if allowed < len(ranked) else 0.0


def _scores_by_example(examples: Sequence[ImageExamples], oof: np.ndarray, kind: str) -> dict:
    """Example index -> its candidates' out-of-fold ``kind`` scores, cut from :func:`_stack`'s
    order (examples without ``kind`` candidates have none)."""
    rows = [k for k, e in enumerate(examples) if kind in e.features and len(e.labels[kind])]
    bounds = np.cumsum([0] + [len(examples[k].labels[kind]) for k in rows])
    return {k: oof[a:b] for k, a, b in zip(rows, bounds[:-1], bounds[1:], strict=True)}


def _kept_lines(
    examples: Sequence[ImageExamples], ks: Sequence[int], kind: str, keep: dict
) -> tuple[float, float]:
    """Over examples ``ks``: the share of their true lines with a ``kind`` candidate in ``keep``
    (example -> kept mask) and the false candidates kept per image."""
    lines = kept = false = 0
    for k in ks:
        ids, y = examples[k].line_ids[kind], examples[k].labels[kind]
        lines += len(np.unique(ids[y]))
        kept += len(np.unique(ids[y & keep[k]]))
        false += int(np.count_nonzero(keep[k] & ~y))
    return kept / max(lines, 1), false / len(ks)


def size_thresholds(
    examples: Sequence[ImageExamples],
    oof: dict,
    false_per_image: dict | None = None,
    min_pairs: int = MIN_SIZE_PAIRS,
) -> tuple[dict, ...]:
    """Per image size with ``min_pairs`` stereo pairs or more: the 2D threshold letting
    ``false_per_image["2D"]`` false candidates per image through out of fold, then the 3D threshold
    letting ``false_per_image["3D"]`` through of those 2D keeps; with the out-of-fold share of the
    lines both keep. ``oof``: kind -> out-of-fold scores in :func:`_stack`'s order.
    """
    budget = dict(FALSE_PER_IMAGE if false_per_image is None else false_per_image)
    scores = {kind: _scores_by_example(examples, oof[kind], kind) for kind in ("2D", "3D")}
    by_size: dict = {}
    for k in scores["3D"]:
        width, height = examples[k].size
        by_size.setdefault(float(np.hypot(width, height)), []).append(k)
    out = []
    for diagonal, ks in sorted(by_size.items()):
        if len(ks) < min_pairs:
            continue
        false_2d = np.concatenate([scores["2D"][k][~examples[k].labels["2D"]] for k in ks])
        t2 = _budget_threshold(false_2d, len(ks), budget["2D"])
        passed = {k: scores["2D"][k] >= t2 for k in ks}
        false_3d = np.concatenate(
            [scores["3D"][k][passed[k] & ~examples[k].labels["3D"]] for k in ks]
        )
        t3 = _budget_threshold(false_3d, len(ks), budget["3D"])
        keep = {k: passed[k] & (scores["3D"][k] >= t3) for k in ks}
        line_recall, false_per = _kept_lines(examples, ks, "3D", keep)
        width, height = examples[ks[0]].size
        out.append(
            {
                "diagonal": diagonal,
                "size": f"{width}x{height}",
                "pairs": len(ks),
                "2D": t2,
                "3D": t3,
                "line_recall": line_recall,
                "false_per_image": false_per,
            }
        )
    return tuple(out)


def single_image_thresholds(
    examples: Sequence[ImageExamples],
    oof_2d: np.ndarray,
    false_per_image: float = FALSE_PER_IMAGE["3D"],
    min_images: int = MIN_SIZE_PAIRS,
) -> tuple[dict, ...]:
    """Per image size with ``min_images`` training images or more (single images, stereo pairs'
    left images): the 2D threshold of a single image of that size, letting ``false_per_image``
    false candidates per image through out of fold, with the share of the lines it keeps.

    A single image's 2D verification is its last stage, so it gets the last stage's budget
    (:data:`FALSE_PER_IMAGE` "3D") by the rule :func:`size_thresholds` uses for stereo pairs, set
    by the false candidates of every image rather than by the one weakest line that the line
    share decides on. ``oof_2d``: out-of-fold 2D scores in :func:`_stack`'s order.
    """
    scores = _scores_by_example(examples, oof_2d, "2D")
    by_size: dict = {}
    for k in scores:
        by_size.setdefault(float(np.hypot(*examples[k].size)), []).append(k)
    out = []
    for diagonal, ks in sorted(by_size.items()):
        if len(ks) < min_images:
            continue
        false = np.concatenate([scores[k][~examples[k].labels["2D"]] for k in ks])
        t2 = _budget_threshold(false, len(ks), false_per_image)
        keep = {k: scores[k] >= t2 for k in ks}
        line_recall, false_per = _kept_lines(examples, ks, "2D", keep)
        width, height = examples[ks[0]].size
        out.append(
            {
                "diagonal": diagonal,
                "size": f"{width}x{height}",
                "images": len(ks),
                "2D": t2,
                "line_recall": line_recall,
                "false_per_image": false_per,
            }
        )
    return tuple(out)


def _calibrator():
    from sklearn.linear_model import LogisticRegression

    return LogisticRegression(C=1e4)


def train_stage(
    kind,
    examples,
    folds=FOLDS,
    min_line_recall=None,
    min_length_recall=MIN_LENGTH_RECALL,
    progress=None,
    cancel=None,
):
    """Cross-validate, choose the threshold, fit a stage's calibrated classifier; (model, figures,
    out-of-fold scores in :func:`_stack`'s order). ``"mono"`` (single images) trains on the
    examples' 2D candidates.

    One classifier per image fold gives every candidate an out-of-fold
    decision value; a logistic regression on those (Platt's sigmoid) is the
    calibration, and the same out-of-fold values through it are the scores
    the threshold is chosen on. The classifier kept is fitted on all images.
    """
    stacked = _stack(examples, "3D" if kind == "3D" else "2D")
    if stacked is None:
        raise InputError(f"no {kind} candidates to train on")
    x, y, groups, lines, lengths, n_images = stacked
    if y.all() or not y.any():
        raise InputError(
            f"{kind}: the candidates are all {'correct' if y.all() else 'false'}; "
            "training needs both (paint the truth of more pairs)"
        )
    splits = _splits(y, groups, folds)
    raw = np.zeros(len(y))
    for k, (train, test) in enumerate(splits):
        report(
            progress,
            k / (len(splits) + 1),
            f"{kind}: cross-validation fold {k + 1} of {len(splits)}",
            cancel,
        )
        if y[train].all() or not y[train].any():
            raw[test] = 0.0
            continue
        raw[test] = _classifier().fit(x[train], y[train]).decision_function(x[test])
    calibrator = _calibrator().fit(raw[:, None], y)
    oof = calibrator.predict_proba(raw[:, None])[:, 1]
    report(
        progress,
        len(splits) / (len(splits) + 1),
        f"{kind}: fitting on {len(y)} candidates of {n_images} images",
        cancel,
    )
    model = {"classifier": _classifier().fit(x, y), "calibrator": calibrator}
    if min_line_recall is None:
        min_line_recall = MIN_LINE_RECALL["3D" if kind == "3D" else "2D"]
    threshold = choose_threshold(oof, y, groups, lines, lengths, min_line_recall, min_length_recall)
    report(progress, 1.0, f"{kind}: done", cancel)
    return model, _figures(kind, oof, threshold, y, groups, lines, lengths, n_images), oof


def train(
    examples: Sequence[ImageExamples],
    folds: int = FOLDS,
    min_line_recall: float | dict | None = None,
    min_length_recall: float = MIN_LENGTH_RECALL,
    sources: Sequence[str] = (),
    progress=None,
    cancel=None,
    min_size_pairs: int = MIN_SIZE_PAIRS,
    false_per_image: dict | None = None,
) -> tuple[VerificationModel, list[StageFigures]]:
    """Both stages' classifiers from labelled ``examples`` (only the 2D one without stereo pairs);
    with stereo pairs and single images both, the 2D classifier learns from the stereo pairs and a
    ``"mono"`` one, for single images, from every image.

    ``min_line_recall``: one share for both stages, or one per stage ({"2D": .., "3D": ..});
    :data:`MIN_LINE_RECALL` when None. Image sizes with ``min_size_pairs`` stereo pairs get their
    own thresholds (:func:`size_thresholds`; budgets ``false_per_image``, else
    :data:`FALSE_PER_IMAGE`); single images' thresholds are per size of ``min_size_pairs``
    images (:func:`single_image_thresholds`).
    """
    from threadpoolctl import threadpool_limits

    examples = list(examples)
    started = time.perf_counter()
    classifiers, thresholds, figures, oof = {}, {}, [], {}
    stereo = [e for e in examples if "3D" in e.features]
    mixed = bool(stereo) and len(stereo) < len(examples)
    # stereo pairs' 2D verification learns from stereo pairs (its gate before 3D verification on
    # the same rig); with single images as well, they get their own classifier of every image
    data = {"2D": stereo if mixed else examples, "3D": stereo, "mono": examples}
    kinds = ["2D"] + (["3D"] if stereo else []) + (["mono"] if mixed else [])
    if min_line_recall is None:
        recall = dict(MIN_LINE_RECALL)
    elif isinstance(min_line_recall, dict):
        recall = dict(min_line_recall)
    else:
        recall = dict.fromkeys(KINDS, min_line_recall)
    recall.setdefault("mono", recall["2D"])
    for i, kind in enumerate(kinds):
        if cancel is not None and cancel.cancelled:
            raise Cancelled()
        with threadpool_limits(
            1, user_api="openmp"
        ):  # OpenMP threads spin on a busy machine (10x slower)
            clf, fig, oof[kind] = train_stage(
                kind,
                data[kind],
                folds,
                recall[kind],
                min_length_recall,
                sub_progress(progress, i / len(kinds), (i + 1) / len(kinds)),
                cancel,
            )
        classifiers[kind], thresholds[kind] = clf, fig.threshold
        figures.append(fig)
    budget = dict(FALSE_PER_IMAGE if false_per_image is None else false_per_image)
    sizes = size_thresholds(data["2D"], oof, budget, min_size_pairs) if stereo else ()
    single = "mono" if mixed else "2D"
    singles = single_image_thresholds(data[single], oof[single], budget["3D"], min_size_pairs)
    shares = ", ".join(f"{k} {100 * recall[k]:g} %" for k in kinds)
    card: dict[str, Any] = {
        "created": _dt.datetime.now(_dt.UTC).isoformat(timespec="seconds"),
        "model": {
            "classifier": "sklearn HistGradientBoostingClassifier",
            "settings": dict(_HGB),
            "calibration": "sigmoid (logistic regression) on out-of-fold decision values, "
            "folds by image",
        },
        "training": {
            "images": len(examples),
            "stereo_pairs": len(stereo),
            "sources": sorted(set(sources)),
            "sizes": sorted({f"{e.size[0]}x{e.size[1]}" for e in examples}),
            "image_ids": [e.image_id for e in examples],
            "labels": "chapter 4: correct when >= 90 % of its "
            "pixels lie on the 5 px band of the truth",
            "seconds": None,
        },
        "feature_definitions": {"2D": dict(FEATURES_2D), "3D": dict(FEATURES_3D)},
        "threshold_rule": (
            f"each stage: the highest threshold at which out-of-fold scores keep a share of "
            f"the true lines with a correct candidate ({shares})"
            f" and {100 * min_length_recall:g} % of the "
            f"correct candidates' length ({folds}-fold cross-validation grouped by image); "
            f"stereo pairs of a size with {min_size_pairs} pairs or more: per size, the lowest "
            f"thresholds letting through {budget['2D']:g} (2D) and then "
            f"{budget['3D']:g} (3D) false candidates per image out of fold; single images "
            f"(2D verification their last stage), per size of {min_size_pairs} images or more: "
            f"the lowest 2D threshold letting through {budget['3D']:g}; between "
            "sizes interpolated in log(diagonal)"
            + (
                "; the stereo pairs' 2D classifier learnt from the stereo pairs alone, single "
                "images' (mono) from every image"
                if mixed
                else ""
            )
        ),
        "cross_validation": {
            f.kind: {k: v for k, v in f.__dict__.items() if k != "kind"} for f in figures
        },
        "library_versions": library_versions(),
    }
    card["training"]["seconds"] = round(time.perf_counter() - started, 2)
    model = VerificationModel(
        classifiers, thresholds, card, size_thresholds=sizes, single_image_thresholds=singles
    )
    return model, figures
