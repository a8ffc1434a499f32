"""Monocular runs: a folder of images, its .mat or mask truth and the lines found in it.

:func:`evaluate_mono` scores ``catenary detect --mono`` outputs or saved run
records of a folder (or runs the 2D pipeline first) with :func:`annotations.run_scoring.score`.
"""

from __future__ import annotations

from collections.abc import Sequence
from pathlib import Path

import cv2
import numpy as np
from scipy import ndimage

from pipeline.errors import FileFormatError, InputError
from pipeline.fileio import read_image
from pipeline.parameters import Parameters
from pipeline.progress import report, sub_progress

from .matching import (
    BSDS_MAX_DIST,
    DEFAULT_MIN_ON_TRUTH,
    detections_from_instance_mask,
    truth_line_masks,
)
from .metrics import PairRun, StageRecord
from .project import check_name
from .records import saving
from .run_records import load_pair_run, pair_run_from_result, save_pair_run
from .run_scoring import Evaluation, PairSource, score
from .runs import Detector
from .truth import DEFAULT_TOLERANCE_PX

IMAGE_SUFFIXES = (".jpg", ".jpeg", ".png", ".bmp", ".tif", ".tiff")


MONO_OUTPUT_SUFFIXES = ("_lines", "_overlay")
"""``catenary detect --mono`` writes ``<name>_lines.png`` and ``<name>_overlay.png`` beside
``<name>_lines.json``."""


def is_mono_output(path: Path) -> bool:
    """Whether ``path`` is an image ``catenary detect --mono`` wrote (its ``<name>_lines.json`` is
    beside it)."""
    for suffix in MONO_OUTPUT_SUFFIXES:
        if path.suffix.lower() == ".png" and path.stem.endswith(suffix):
            return (path.parent / f"{path.stem[: -len(suffix)]}_lines.json").is_file()
    return False


def mono_images(folder: str | Path) -> dict[str, Path]:
    """Images of a folder by name (file stem), sorted; ``catenary detect --mono`` outputs are not
    images."""
    folder = Path(folder)
    if not folder.is_dir():
        raise InputError(f"{folder}: no such image folder")
    files = [
        p for p in sorted(folder.iterdir()) if p.suffix.lower() in IMAGE_SUFFIXES and p.is_file()
    ]
    images: dict[str, Path] = {}
    outputs = 0
    for path in files:
        if is_mono_output(path):
            outputs += 1
        elif path.stem in images:
            raise InputError(
                f"{folder}: {images[path.stem].name} and {path.name} have the same name; "
                "results and ground truth are matched by name, keep one of them"
            )
        else:
            images[path.stem] = path
    if not images:
        if outputs:
            raise InputError(
                f"{folder} holds `catenary detect --mono` results but no images: give the "
                "photographs' folder as --images and this one as --pred"
            )
        raise InputError(f"{folder}: no images ({', '.join(IMAGE_SUFFIXES)})")
    return images


def _names(names: Sequence[str], limit: int = 8) -> str:
    """A list of names for a message: the first ``limit`` and how many more."""
    shown = ", ".join(names[:limit])
    return shown + (f" and {len(names) - limit} more" if len(names) > limit else "")


def mono_truth_path(gt_folder: Path, name: str, fmt: str) -> Path:
    return gt_folder / (f"{name}.mat" if fmt == "bsds" else f"{name}.png")


WIRE_MAX_HALF_WIDTH = 0.012
"""Widest interior :func:`wire_regions` fills, as the largest distance to the boundaries / the image
diagonal (7.8 px at 540x360: PLD-UAV's thickest cables are about 13 px wide, the closest separate
wires about 20 px apart)."""
WIRE_MIN_ENCLOSED = 0.8
"""Share of an interior's outline that must touch the boundaries (the rest is the image frame where
the wire leaves it); a strip between one wire and the frame touches them on one side only."""


def wire_regions(boundaries: np.ndarray) -> np.ndarray:
    """16-bit instance ids of the wires drawn by their boundaries (BSDS/PLD-UAV truth), 8-connected.

    PLD-UAV draws a wire as its region's outline: a thick cable is two curves
    up to 13 px apart, and a wire the frame cuts is two curves that never meet.
    Chapter 4's band lies around the painted line (4.1), so the region between
    the two sides belongs to the line: every 4-connected gap between boundary
    pixels that is narrow (:data:`WIRE_MAX_HALF_WIDTH`) and enclosed by them
    (:data:`WIRE_MIN_ENCLOSED`) is filled, and the lines are the 8-connected
    components of boundaries plus fillings (the two sides of one wire are one line).
    """
    drawn = np.asarray(boundaries) != 0
    free = (~drawn).astype(np.uint8)
    n, gaps = cv2.connectedComponents(free, connectivity=4)
    distance = cv2.distanceTransform(free, cv2.DIST_L2, 3)
    index = np.arange(1, n)
    widest = np.asarray(ndimage.maximum(distance, gaps, index)).reshape(-1)
    cross = np.array([[0, 1, 0], [1, 1, 1], [0, 1, 0]], np.uint8)
    outline = free > cv2.erode(free, cross, borderType=cv2.BORDER_CONSTANT, borderValue=0)
    touching = outline & cv2.dilate(drawn.astype(np.uint8), cross).astype(bool)
    perimeter = np.bincount(gaps[outline], minlength=n)[1:]
    enclosed = np.bincount(gaps[touching], minlength=n)[1:] / np.maximum(perimeter, 1)
    limit = WIRE_MAX_HALF_WIDTH * float(np.hypot(*drawn.shape))
    fill = index[(widest <= limit) & (enclosed >= WIRE_MIN_ENCLOSED)]
    region = drawn | np.isin(gaps, fill)
    _, ids = cv2.connectedComponents(region.astype(np.uint8), connectivity=8)
    return ids.astype(np.uint16)


def load_mono_truth(path: Path, fmt: str) -> np.ndarray:
    """16-bit instance ids of a monocular truth file: a BSDS .mat's wires (:func:`wire_regions` of
    its boundaries) or a mask PNG (binary: by components)."""
    from .formats import import_bsds_mat, import_mask_png

    if fmt == "bsds":
        return wire_regions(import_bsds_mat(path).instance_mask())
    return import_mask_png(path).instance_mask()


def mono_prediction(pred_folder: Path, name: str) -> PairRun:
    """A monocular run's lines of one image: ``<name>_lines.png`` (16-bit ids, one detection per
    id)."""
    path = pred_folder / f"{name}_lines.png"
    image = read_image(path, "unchanged")
    if image.ndim != 2:
        raise FileFormatError(
            path, f"must be a one-channel instance image, has {image.shape[2]} channels"
        )
    return PairRun(
        name, image.shape, (StageRecord("2D detection", detections_from_instance_mask(image)),)
    )


def mono_pair_source(
    images_folder: str | Path, gt_folder: str | Path, fmt: str, pred_folder: str | Path
) -> PairSource:
    """The pair source of a monocular run folder (``<name>_lines.png`` or saved run records)."""
    images = mono_images(images_folder)
    pred, gt = Path(pred_folder), Path(gt_folder)

    def source(name: str):
        truth = truth_line_masks(load_mono_truth(mono_truth_path(gt, name, fmt), fmt))
        return read_image(images[name]), truth, _mono_run(pred, name)

    return source


def _check_truth_size(path: Path, truth: np.ndarray, shape: tuple[int, int], what: str) -> None:
    if tuple(truth.shape[:2]) != tuple(shape[:2]):
        raise InputError(
            f"{path}: the ground truth is {truth.shape[1]}x{truth.shape[0]} px, {what} "
            f"{shape[1]}x{shape[0]} px (the ground truth of another image?)"
        )


def _mono_run(pred: Path, name: str) -> PairRun:
    record = pred / "pairs" / f"{name}.json"
    return load_pair_run(record) if record.is_file() else mono_prediction(pred, name)


def evaluate_mono(
    images_folder: str | Path,
    gt_folder: str | Path,
    fmt: str = "bsds",
    pred_folder: str | Path | None = None,
    out_folder: str | Path | None = None,
    params: Parameters | None = None,
    tolerance_px: int = DEFAULT_TOLERANCE_PX,
    min_on_truth: float = DEFAULT_MIN_ON_TRUTH,
    max_dist: float = BSDS_MAX_DIST,
    pixel_method: str = "bipartite",
    skip_missing: bool = False,
    progress=None,
    cancel=None,
) -> Evaluation:
    """Score monocular detections of the images in ``images_folder`` against ``gt_folder``.

    ``fmt``: ``"bsds"`` (``<name>.mat``, PLD-UAV) or ``"mask"`` (``<name>.png``).
    With ``pred_folder`` the lines are read from there: ``pairs/<name>.json``
    run records when present, else ``<name>_lines.png`` (16-bit ids, as
    ``catenary detect --mono`` writes). Without it the 2D pipeline
    (``pipeline.run.run_mono``) runs on each image and its records are saved
    under ``out_folder/pairs/`` (which then serves as the prediction folder),
    with feature maps and rejections, so attribution works.
    """
    if fmt not in ("bsds", "mask"):
        raise InputError(f"truth format must be bsds or mask, got {fmt!r}")
    images = mono_images(images_folder)
    gt_folder = Path(gt_folder)
    if not gt_folder.is_dir():
        raise InputError(f"{gt_folder}: no such ground-truth folder")
    if pred_folder is None and out_folder is None:
        raise InputError(
            "evaluate_mono needs a prediction folder or an output folder to run the detector into"
        )
    pred = Path(pred_folder) if pred_folder is not None else None
    if pred is not None and not pred.is_dir():
        raise InputError(f"{pred}: no such prediction folder")
    no_truth = [n for n in images if not mono_truth_path(gt_folder, n, fmt).is_file()]
    no_pred = [
        n
        for n in images
        if pred is not None
        and not (pred / f"{n}_lines.png").is_file()
        and not (pred / "pairs" / f"{n}.json").is_file()
    ]
    if (no_truth or no_pred) and not skip_missing:
        parts = []
        if no_truth:
            wanted = mono_truth_path(gt_folder, "NAME", fmt).name
            parts.append(
                f"images without ground truth in {gt_folder} (expected {wanted} for image NAME): "
                f"{_names(no_truth)}"
            )
            if len(no_truth) == len(images):
                found = sorted(p.name for p in gt_folder.iterdir() if p.is_file())
                parts[-1] += (
                    f"; the folder holds {_names(found, 4)}" if found else "; the folder is empty"
                )
        if no_pred:
            parts.append(f"images without <name>_lines.png in {pred}: {_names(no_pred)}")
        raise InputError("; ".join(parts) + " (or pass --skip-missing)")
    names = [n for n in images if n not in no_truth and n not in no_pred]
    detect: Detector | None = None
    if pred is None:
        from pipeline.run import run_mono

        detect = run_mono
        params = params or Parameters()
        assert out_folder is not None  # checked above
        pred = Path(out_folder)
        saving(
            "parameters", pred / "parameters.json", lambda: params.save(pred / "parameters.json")
        )
    items = []
    for i, name in enumerate(names):
        report(progress, i / max(len(names), 1), name, cancel)
        truth_path = mono_truth_path(gt_folder, name, fmt)
        truth = load_mono_truth(truth_path, fmt)
        if detect is not None:
            check_name(name, "image name")
            rgb = read_image(images[name])
            _check_truth_size(truth_path, truth, rgb.shape[:2], images[name].name)
            result = detect(
                rgb,
                params,
                progress=sub_progress(progress, i / len(names), (i + 1) / len(names)),
                cancel=cancel,
            )
            save_pair_run(
                pair_run_from_result(name, result),
                pred / "pairs",
                {k: float(v) for k, v in getattr(result, "timings", {}).items()},
            )
        run = _mono_run(pred, name)
        _check_truth_size(truth_path, truth, run.shape, f"the lines of {name} in {pred}")
        items.append((run, truth))
    skipped = [(n, "no ground truth") for n in no_truth] + [
        (n, "no prediction") for n in no_pred if n not in no_truth
    ]
    evaluation = score(
        f"monocular {Path(images_folder).name}",
        items,
        tolerance_px,
        min_on_truth,
        max_dist,
        pixel_method,
        fmt,
        skipped,
    )
    report(progress, 1.0, "scored", cancel)
    return evaluation


def cross_validated_kept(
    examples: Sequence,
    folds: int = 5,
    seed: int = 0,
    min_line_recall: float | None = None,
    candidates: Sequence[Sequence] | None = None,
) -> list[np.ndarray]:
    """Per image, which of its 2D candidates a verifier trained on the other folds keeps.

    ``examples`` are :class:`annotations.training.ImageExamples` of the
    images (2D); the images are split into ``folds`` shuffled folds by
    ``seed`` (never one image across two), a model is trained on each
    fold's complement (``annotations.training.train``) and scores the fold at
    its single-image threshold: held-out figures (issue 13's PLDM targets).
    With each image's ``candidates`` (the rows of its examples), the kept
    ones that duplicate longer ones are dropped as ``pipeline.run.run_mono``
    drops them (:func:`pipeline.duplicates.covered_by_longer`).
    """
    from sklearn.model_selection import KFold

    from pipeline.duplicates import covered_by_longer

    from .training import train

    examples = list(examples)
    kept: list[np.ndarray] = [np.zeros(0, bool)] * len(examples)
    for rest, held in KFold(folds, shuffle=True, random_state=seed).split(examples):
        model, _ = train([examples[i] for i in rest], min_line_recall=min_line_recall)
        for i in held:
            e = examples[i]
            scores = model.score(model.single_image_kind, e.features["2D"])
            threshold = model.single_image_threshold(float(np.hypot(*e.size)))
            kept[i] = np.asarray(scores >= threshold, bool)
            if candidates is not None:
                chosen = np.nonzero(kept[i])[0]
                lines = [candidates[i][k] for k in chosen.tolist()]
                duplicate = covered_by_longer(lines, scores[chosen], e.size[::-1])[1]
                kept[i][chosen[duplicate]] = False
    return kept


LSD_MIN_LENGTH = 40.0
LSD_WIDTH = 3


def lsd_baseline(rgb: np.ndarray) -> tuple:
    """Issue 13's plain baseline: OpenCV's LSD segments of at least :data:`LSD_MIN_LENGTH` px, each
    drawn :data:`LSD_WIDTH` px wide as one detection."""
    from .matching import detections_from_masks

    grey = cv2.cvtColor(np.asarray(rgb, np.uint8), cv2.COLOR_RGB2GRAY)
    segments = cv2.createLineSegmentDetector().detect(grey)[0]
    masks = []
    for k, (x1, y1, x2, y2) in enumerate(
        np.zeros((0, 4)) if segments is None else segments.reshape(-1, 4)
    ):
        if np.hypot(x2 - x1, y2 - y1) < LSD_MIN_LENGTH:
            continue
        mask = np.zeros(grey.shape, np.uint8)
        ends = (int(round(x1)), int(round(y1))), (int(round(x2)), int(round(y2)))
        cv2.line(mask, *ends, 1, LSD_WIDTH)
        masks.append((k + 1, mask.astype(bool)))
    return detections_from_masks(masks)
