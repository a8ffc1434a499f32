"""Verification (an addition to 3.2.3 and 3.2.5): a learned classifier scores every candidate.

After 2D detection every candidate is scored from its 2D features, and after
3D filtering every kept candidate again from its 2D and stereo features
(:mod:`pipeline.verification_features`). A candidate whose score (the
classifier's calibrated probability that it is an energy line) is under the
stage's threshold is removed with a :class:`~pipeline.lines.Rejection`
(test ``"verification"``, the score, the threshold). The classifiers are
trained on ground truth by :mod:`annotations.training` (``catenary train``).

A model is two files: ``NAME.skops`` (the classifiers, written with
``skops.io``, which loads only allow-listed types: never a pickle) and
``NAME.card.json``, its model card: format and version, the library
versions and feature list it was trained with, the SHA-256 of the
``.skops`` file, the thresholds and how they were chosen, the training data
and the cross-validated figures. :func:`load_model` refuses a model whose
card does not match this build or whose ``.skops`` file is not the one the
card describes.
"""

from __future__ import annotations

import dataclasses
import hashlib
import json
import threading
from collections.abc import Sequence
from dataclasses import dataclass, field
from pathlib import Path
from typing import TYPE_CHECKING

import numpy as np

from .errors import FileFormatError
from .fileio import atomic_write_bytes, atomic_write_json
from .lines import LineCandidate, Rejection, frozen_array
from .locations import resource
from .stages import Stage
from .verification_features import (
    FEATURES_VERSION,
    NAMES_2D,
    NAMES_3D,
    ImageCues,
    features_2d,
    features_3d,
)

if TYPE_CHECKING:
    from .depth import DepthEstimate
    from .detection_2d import Detection2D
    from .feature_extraction import FeatureExtraction
    from .filtering_3d import Filtering3D
    from .growing import Growing
    from .merging import Merging
    from .parameters import Parameters

STAGE_2D = Stage.VERIFICATION_2D
STAGE_3D = Stage.VERIFICATION_3D
TEST = "verification"
MODEL_FORMAT = "catenary.verification-model"
MODEL_VERSION = 2
SHIPPED_MODEL = resource("models", "verification.skops")
"""The default model, trained by the command in the README (section "Verification")."""
KINDS = ("2D", "3D", "mono")
"""The classifiers a model may hold: 2D and 3D verification of stereo pairs, and (optional) 2D
verification of single images, on the 2D features; without ``"mono"`` single images use ``"2D"``."""
_TRUSTED_PREFIXES = ("sklearn.", "numpy.", "builtins.", "scipy.")
_FORBIDDEN = (
    "builtins.eval",
    "builtins.exec",
    "builtins.open",
    "builtins.getattr",
    "builtins.__import__",
    "builtins.compile",
)


@dataclass(frozen=True)
class VerificationModel:
    """The classifiers (``"2D"``, ``"3D"``, optionally ``"mono"``, :data:`KINDS`) with their
    thresholds and model card.

    Each is ``{"classifier": HistGradientBoostingClassifier, "calibrator": LogisticRegression}``:
    the calibrator maps the classifier's decision value to a probability (Platt scaling).
    """

    classifiers: dict
    thresholds: dict
    card: dict = field(default_factory=dict)
    path: Path | None = None
    size_thresholds: tuple = ()
    """Per image size of the stereo training pairs, ``{"diagonal": px, "2D": t, "3D": t}`` by
    diagonal; an image's thresholds are interpolated between them (:meth:`threshold`)."""
    single_image_thresholds: tuple = ()
    """Per image size of the training images, ``{"diagonal": px, "2D": t}``: the 2D threshold when
    2D verification is the last stage (a single image; :meth:`single_image_threshold`)."""

    def threshold(self, kind: str, diagonal: float) -> float:
        """The model's threshold of stage ``kind`` for an image of ``diagonal`` px.

        Interpolated linearly in log(diagonal) between the trained sizes' (held
        at the end values outside them): the same threshold gives several times
        the false candidates per image at 1920x1080 as at 960x540. A single
        image is scored at its size's 2D threshold; a model without sizes uses
        ``thresholds`` (annotations.training).
        """
        rows = [r for r in self.size_thresholds if kind in r]
        if not rows:
            return float(self.thresholds[kind])
        log_diagonal = np.log([r["diagonal"] for r in rows])
        return float(np.interp(np.log(diagonal), log_diagonal, [r[kind] for r in rows]))

    def single_image_threshold(self, diagonal: float) -> float:
        """The 2D threshold of a single image of ``diagonal`` px, whose 2D verification is its
        output: interpolated in log(diagonal) between :attr:`single_image_thresholds` (held at
        the end values), else :meth:`threshold` of 2D (annotations.training)."""
        rows = self.single_image_thresholds
        if not rows:
            return self.threshold("2D", diagonal)
        log_diagonal = np.log([r["diagonal"] for r in rows])
        return float(np.interp(np.log(diagonal), log_diagonal, [r["2D"] for r in rows]))

    @property
    def single_image_kind(self) -> str:
        """The classifier that scores single images: ``"mono"`` when the model has one (trained
        on every image, single ones too), else ``"2D"``."""
        return "mono" if "mono" in self.classifiers else "2D"

    def score(self, kind: str, features: np.ndarray) -> np.ndarray:
        """Calibrated probability of being an energy line for each row of ``features``."""
        from threadpoolctl import threadpool_limits

        features = np.asarray(features, np.float64)
        if not len(features):
            return np.zeros(0)
        stage = self.classifiers[kind]
        with threadpool_limits(
            1, user_api="openmp"
        ):  # a few hundred rows: threads cost more than they save
            raw = stage["classifier"].decision_function(features)
        return stage["calibrator"].predict_proba(raw[:, None])[:, 1]


@dataclass(frozen=True)
class Verification:
    """One verification stage's result: kept and removed candidates, every candidate's score and
    features.

    ``ids``, ``scores`` and the rows of ``features`` follow the input
    candidates' order; ``threshold`` is the score a candidate needed.
    :meth:`kept_at` re-partitions at another threshold without scoring again.
    ``enabled`` is False when verification is off (everything kept, scores 1).
    """

    stage: str
    kept: tuple[LineCandidate, ...]
    removed: tuple[LineCandidate, ...]
    rejections: tuple[Rejection, ...]
    ids: np.ndarray
    scores: np.ndarray
    features: np.ndarray
    threshold: float
    enabled: bool = True
    cues: ImageCues | None = field(default=None, compare=False, repr=False)
    """The image's maps the features sampled, for the later stages (built once a pair)."""

    def __post_init__(self) -> None:
        object.__setattr__(self, "ids", frozen_array(self.ids, np.int64).reshape(-1))
        object.__setattr__(self, "scores", frozen_array(self.scores, np.float64).reshape(-1))
        object.__setattr__(self, "features", frozen_array(self.features, np.float64))

    @property
    def lines(self) -> tuple[LineCandidate, ...]:
        """The kept candidates (pipeline.stages.LineStageResult)."""
        return self.kept

    def score_of(self, candidate_id: int) -> float:
        hit = np.nonzero(self.ids == candidate_id)[0]
        return float(self.scores[hit[0]]) if len(hit) else float("nan")

    def kept_at(self, threshold: float) -> np.ndarray:
        """Ids of the candidates that a threshold of ``threshold`` would keep."""
        return self.ids[self.scores >= threshold] if self.enabled else self.ids.copy()


# ---------------------------------------------------------------------------------- the stages
def verify_2d(
    candidates: Sequence[LineCandidate],
    features: FeatureExtraction,
    rgb: np.ndarray,
    params: Parameters,
    model: VerificationModel | None = None,
    single_image: bool = False,
) -> Verification:
    """Score 2D detection's candidates from their 2D features and remove those under the
    threshold; a ``single_image`` is scored by the model's single-image classifier
    (:attr:`VerificationModel.single_image_kind`)."""
    candidates = tuple(candidates)
    if params.verification != "on":
        return _decide(STAGE_2D, "2D", candidates, np.zeros((len(candidates), 0)), params, model)
    kind = _model(params, model).single_image_kind if single_image else "2D"
    cues = ImageCues(rgb, features, candidates)
    matrix = features_2d(candidates, cues)
    verified = _decide(STAGE_2D, kind, candidates, matrix, params, model, cues.diagonal)
    return dataclasses.replace(verified, cues=cues)


def verify_3d(
    filtering: Filtering3D,
    depth: DepthEstimate,
    verification_2d: Verification,
    params: Parameters,
    model: VerificationModel | None = None,
) -> Verification:
    """Score the candidates 2D verification kept from their 2D features and 3D filtering's
    measurements (3.2.5).

    With verification on, 3D filtering's two tests are features here rather than
    a verdict: a candidate it removed is kept when the 3D classifier scores it
    over the threshold (a line whose stereo depth is off in a few places),
    and one it kept is removed when the score is under. Off, this stage
    passes 3D filtering's kept candidates through.
    """
    if params.verification != "on":
        kept = tuple(filtering.kept)
        return _decide(STAGE_3D, "3D", kept, np.zeros((len(kept), 0)), params, model)
    measured = {m.candidate_id: m for m in filtering.measurements}
    candidates = tuple(c for c in verification_2d.kept if c.id in measured)
    row = {int(i): k for k, i in enumerate(verification_2d.ids)}
    cues = verification_2d.cues
    assert cues is not None  # verify_2d keeps them whenever verification is on
    base = verification_2d.features[np.array([row[c.id] for c in candidates], np.int64)]
    measurements = [measured[c.id] for c in candidates]
    matrix = features_3d(candidates, measurements, depth, cues, params, base)
    return _decide(STAGE_3D, "3D", candidates, matrix, params, model, cues.diagonal)


def _model(params, model: VerificationModel | None) -> VerificationModel:
    """The model given, else the parameters' ``verification_model``, else the shipped one."""
    return model if model is not None else load_model(params.verification_model or SHIPPED_MODEL)


def _threshold(model: VerificationModel, params, kind: str, diagonal: float) -> float:
    """The parameters' minimum score for ``kind`` ("2D", "mono": the 2D one; "3D"), or the model's
    own for an image of ``diagonal`` px when that is negative."""
    limit = params.verification_min_score_3d if kind == "3D" else params.verification_min_score_2d
    return model.threshold(kind, diagonal) if limit < 0 else float(limit)


def _decide(stage, kind, candidates, matrix, params, model, diagonal=0.0) -> Verification:
    ids = np.array([c.id for c in candidates], np.int64)
    if params.verification != "on":
        return Verification(
            stage, candidates, (), (), ids, np.ones(len(ids)), matrix, 0.0, enabled=False
        )
    model = _model(params, model)
    if (
        kind not in model.classifiers
    ):  # a model trained on monocular images only has no 3D classifier
        return Verification(
            stage, candidates, (), (), ids, np.ones(len(ids)), matrix, 0.0, enabled=False
        )
    threshold = _threshold(model, params, kind, diagonal)
    scores = model.score(kind, matrix)
    kept, removed, rejections = [], [], []
    for candidate, s in zip(candidates, scores.tolist(), strict=True):
        if s >= threshold:
            kept.append(candidate)
            continue
        removed.append(candidate)
        rejections.append(
            Rejection(
                stage,
                "candidate",
                candidate.id,
                TEST,
                s,
                threshold,
                np.rint(candidate.centre).astype(np.int32),
                f"removed by verification, score {s:.2f} < {threshold:.2f}",
            )
        )
    return Verification(
        stage, tuple(kept), tuple(removed), tuple(rejections), ids, scores, matrix, threshold
    )


GUARD_TEST = "verification of the grown line"


def guard_growth(
    merging: Merging,
    growing: Growing,
    verification_2d: Verification,
    params: Parameters,
    model: VerificationModel | None = None,
) -> Growing:
    """Undo growing (3.2.7) where it made a line the 2D classifier no longer believes.

    A grown line is scored with the 2D features of its whole new extent; when
    its score is under the 2D threshold and under the score of the line it
    grew from, the growth (usually into clutter or along another object's
    edge, which makes a correct line a false one) is undone and recorded as a
    rejection of the line's growth. Returns ``growing`` with those lines
    replaced by the merged ones.
    """
    if params.verification != "on" or not growing.records or verification_2d.cues is None:
        return growing
    model = _model(params, model)
    before = {line.id: line for line in merging.lines}
    grown = [
        (k, r)
        for k, r in enumerate(growing.records)
        if r.new_id != r.line_id and r.line_id in before
    ]
    if not grown:
        return growing
    cues = verification_2d.cues
    old_lines = [before[r.line_id] for _, r in grown]
    lines, grown_px, rejections = (
        list(growing.lines),
        dict(growing.grown_px),
        list(growing.rejections),
    )
    new_lines = [lines[k] for k, _ in grown]
    scores = model.score("2D", features_2d(new_lines + old_lines, cues))
    threshold = verification_2d.threshold
    for j, (k, record) in enumerate(grown):
        new, old = float(scores[j]), float(scores[len(grown) + j])
        if new < min(threshold, old):
            lines[k] = old_lines[j]
            grown_px.pop(record.new_id, None)
            grown_px[record.line_id] = 0.0
            rejections.append(
                Rejection(
                    "growing",
                    "line",
                    record.line_id,
                    GUARD_TEST,
                    new,
                    min(threshold, old),
                    np.rint(new_lines[j].centre).astype(np.int32),
                    f"growth undone: the grown line scores {new:.2f}, the line before "
                    f"growing {old:.2f} (threshold {threshold:.2f})",
                )
            )
    order = [line.id for line in lines]
    return dataclasses.replace(
        growing,
        lines=tuple(lines),
        grown_px=tuple((i, grown_px.get(i, 0.0)) for i in order),
        rejections=tuple(rejections),
    )


# ---------------------------------------------------------------------------------- model files
def card_path(path: str | Path) -> Path:
    """The model card beside a ``.skops`` model file."""
    path = Path(path)
    return path.with_name(path.name.removesuffix(".skops") + ".card.json")


def library_versions() -> dict:
    import sklearn
    import skops

    return {
        "scikit-learn": sklearn.__version__,
        "skops": skops.__version__,
        "numpy": np.__version__,
        "features": FEATURES_VERSION,
    }


def save_model(model: VerificationModel, path: str | Path) -> Path:
    """Write ``path`` (``.skops``) and its card; the card records the file's SHA-256 and this
    build's versions."""
    sio = _skops_io()

    path = Path(path)
    if path.suffix != ".skops":
        raise FileFormatError(path, "a verification model file must end in .skops")
    blob = sio.dumps({kind: model.classifiers[kind] for kind in KINDS if kind in model.classifiers})
    card = dict(model.card)
    card.update(
        {
            "format": MODEL_FORMAT,
            "version": MODEL_VERSION,
            "versions": library_versions(),
            "features": {"2D": list(NAMES_2D), "3D": list(NAMES_3D)},
            "thresholds": {k: float(model.thresholds[k]) for k in KINDS if k in model.classifiers},
            "size_thresholds": [dict(row) for row in model.size_thresholds],
            "single_image_thresholds": [dict(row) for row in model.single_image_thresholds],
            "sha256": hashlib.sha256(blob).hexdigest(),
            "model_file": path.name,
        }
    )
    atomic_write_bytes(path, blob)
    atomic_write_json(card_path(path), card)
    return path


_cache: dict = {}
_cache_lock = threading.Lock()


def load_model(path: str | Path) -> VerificationModel:
    """Read a model and its card, refusing one that does not match this build or its card (cached by
    mtime)."""
    path = Path(path)
    try:
        stamp = (path.stat().st_mtime_ns, card_path(path).stat().st_mtime_ns)
    except OSError:
        missing = path if not path.is_file() else card_path(path)
        raise FileFormatError(
            missing,
            "verification model file not found (train one with catenary train, "
            "or set verification to off)",
        ) from None
    key = str(path.resolve())
    with _cache_lock:
        if key in _cache and _cache[key][0] == stamp:
            return _cache[key][1]
    model = _read_model(path)
    with _cache_lock:
        _cache[key] = (stamp, model)
    return model


def _skops_io():
    """``skops.io``, imported without building its default trust list of every scikit-learn
    estimator.

    That list (``sklearn.utils.all_estimators``) imports all of scikit-learn, ~0.8 s CPU of
    each process that loads a model (every batch worker); :func:`_read_model` never uses it,
    it trusts exactly the types the file holds that pass :data:`_TRUSTED_PREFIXES` and
    :data:`_FORBIDDEN`. Without the list skops trusts less by default, never more.
    """
    import sys

    if "skops.io" not in sys.modules:
        import sklearn.utils

        everything = sklearn.utils.all_estimators
        sklearn.utils.all_estimators = lambda *args, **kwargs: []
        try:
            import skops.io  # noqa: F401
        finally:
            sklearn.utils.all_estimators = everything
    import skops.io as sio

    return sio


def _read_model(path: Path) -> VerificationModel:
    sio = _skops_io()

    card_file = card_path(path)
    try:
        card = json.loads(card_file.read_text(encoding="utf-8"))
    except (OSError, UnicodeDecodeError, json.JSONDecodeError) as exc:
        raise FileFormatError(card_file, f"unreadable model card: {exc}") from None
    if not isinstance(card, dict) or card.get("format") != MODEL_FORMAT:
        raise FileFormatError(
            card_file, f'not a verification model card ("format" must be "{MODEL_FORMAT}")'
        )
    if card.get("version") != MODEL_VERSION:
        raise FileFormatError(
            card_file,
            f"unsupported model version {card.get('version')!r} "
            f"(this build reads {MODEL_VERSION}); retrain with catenary train",
            "version",
        )
    here = library_versions()
    versions = card.get("versions")
    if not isinstance(versions, dict):
        versions = {}
    if versions.get("features") != here["features"] or card.get("features") != {
        "2D": list(NAMES_2D),
        "3D": list(NAMES_3D),
    }:
        raise FileFormatError(
            card_file,
            f"trained on features version {versions.get('features')!r}, this build "
            f"computes version {here['features']}; retrain with catenary train",
            "features",
        )
    if _minor(versions.get("scikit-learn")) != _minor(here["scikit-learn"]):
        raise FileFormatError(
            card_file,
            f"trained with scikit-learn {versions.get('scikit-learn')}, this build "
            f"has {here['scikit-learn']}; retrain with catenary train",
            "versions",
        )
    blob = path.read_bytes()
    if hashlib.sha256(blob).hexdigest() != card.get("sha256"):
        raise FileFormatError(
            path,
            "does not match its model card (SHA-256 differs): the file was changed "
            "or belongs to another card; refusing to load it",
        )
    thresholds = card.get("thresholds")
    if (
        not isinstance(thresholds, dict)
        or "2D" not in thresholds
        or not set(thresholds) <= set(KINDS)
        or not all(isinstance(v, (int, float)) and 0.0 <= v <= 1.0 for v in thresholds.values())
    ):
        raise FileFormatError(
            card_file, "thresholds must give a number in [0, 1] for 2D (and 3D, mono)", "thresholds"
        )
    sizes = _size_thresholds(
        card_file, card.get("size_thresholds", []), set(thresholds) & {"2D", "3D"}
    )
    singles = _size_thresholds(
        card_file, card.get("single_image_thresholds", []), {"2D"}, "single_image_thresholds"
    )
    try:
        untrusted = sio.get_untrusted_types(data=blob)
        bad = [t for t in untrusted if not t.startswith(_TRUSTED_PREFIXES) or t in _FORBIDDEN]
        if bad:
            raise FileFormatError(
                path, f"holds types a verification model never needs: {', '.join(bad[:5])}"
            )
        classifiers = sio.loads(blob, trusted=untrusted)
    except FileFormatError:
        raise
    except Exception as exc:  # skops raises many kinds on a damaged file
        raise FileFormatError(path, f"unreadable verification model: {exc}") from None
    parts = {"classifier", "calibrator"}
    if (
        not isinstance(classifiers, dict)
        or set(classifiers) != set(thresholds)
        or not all(isinstance(c, dict) and set(c) == parts for c in classifiers.values())
    ):
        raise FileFormatError(
            path, f"must hold the classifiers its card lists ({', '.join(sorted(thresholds))})"
        )
    thresholds = {k: float(v) for k, v in thresholds.items()}
    return VerificationModel(classifiers, thresholds, card, path, sizes, singles)


def _size_thresholds(card_file: Path, rows, kinds: set, key: str = "size_thresholds") -> tuple:
    """The card's per-size thresholds (field ``key``), checked: by increasing diagonal, each in
    [0, 1]."""
    good = isinstance(rows, list) and all(
        isinstance(r, dict)
        and isinstance(r.get("diagonal"), (int, float))
        and r["diagonal"] > 0
        and all(isinstance(r.get(k), (int, float)) and 0.0 <= r[k] <= 1.0 for k in kinds)
        for r in rows
    )
    if not good or [r["diagonal"] for r in rows] != sorted({r["diagonal"] for r in rows}):
        raise FileFormatError(
            card_file,
            f"{key} must list, by increasing diagonal, a diagonal (px) and a number "
            f"in [0, 1] for each of {', '.join(sorted(kinds))}",
            key,
        )
    return tuple(
        {"diagonal": float(r["diagonal"]), **{k: float(r[k]) for k in kinds}} for r in rows
    )


def _minor(version) -> tuple:
    parts = str(version).split(".")
    return tuple(parts[:2])


def replace_candidates(detection: Detection2D, candidates: Sequence[LineCandidate]) -> Detection2D:
    """``detection`` (a Detection2D) with only ``candidates`` kept, for the stages after
    verification."""
    keep = {c.id for c in candidates}
    components = tuple(
        label
        for c, label in zip(detection.candidates, detection.candidate_components, strict=True)
        if c.id in keep
    )
    return dataclasses.replace(
        detection,
        candidates=tuple(c for c in detection.candidates if c.id in keep),
        candidate_components=components,
    )
