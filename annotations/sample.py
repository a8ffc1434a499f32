"""Synthetic projects: generated pairs with exact truth, and the built-in sample project.

:func:`write_synthetic_project` writes a complete project folder (the
layout of ``annotations/project.py``): the ideal rectified calibration,
the pairs, truth strokes drawn from the exact masks' lines, the exact truth
(``synthetic/<pair>_truth.npz``) and scene descriptions, optionally raw
footage with its sync truth and calibration boards. The same seeds and
settings give the same bytes.

:func:`ensure_sample_project` generates the sample project described by
``resources/sample_project.json`` into a cache folder on first use.
"""

from __future__ import annotations

import dataclasses
import hashlib
import io
import json
import os
import shutil
import tempfile
import zipfile
from collections.abc import Sequence
from pathlib import Path

import numpy as np

from pipeline.calibration import StereoCalibration
from pipeline.errors import FileFormatError, InputError, ParameterError
from pipeline.fileio import atomic_write_bytes, atomic_write_json, read_json
from pipeline.locations import cache_dir, resource
from pipeline.progress import report, sub_progress
from pipeline.synthetic import GENERATOR_VERSION, SceneConfig, SyntheticPair, generate_pair
from pipeline.synthetic.boards import BoardConfig, write_boards
from pipeline.synthetic.footage import FootageConfig, write_footage
from pipeline.synthetic.rig import RawRig

from .project import ProjectStore, create_project
from .truth import LineInstance, Stroke, Truth

RECIPE_FORMAT = "catenary.sample-recipe"
RECIPE_PATH = resource("sample_project.json")
PIECE_PX = 16.0  # truth strokes are cut into pieces of about this length, each with its own width
_COMPLETE = ".complete"


def truth_strokes(pair: SyntheticPair, pair_id: str) -> Truth:
    """Truth of a synthetic pair as annotations would draw it: every visible run of each line as
    polyline pieces of about 16 px, each as wide as the line's projected diameter there (at least 1
    px).

    Each line's runs visible in the right view are its ``right_strokes`` (stereo truth): the same
    vertices at ``x - f B / Z`` (the rectified rig's exact projection, eq. 53).
    """
    h, w = pair.instance_mask_left.shape
    fb = pair.calibration.focal_px * pair.calibration.baseline
    lines = []
    for line in pair.lines:
        widths = np.maximum(line.diameter_px, 1.0)
        with np.errstate(divide="ignore"):
            right = line.points_left - np.column_stack(
                [fb / line.polyline[:, 2], np.zeros(len(widths))]
            )
        strokes = [
            s for run in line.visible_runs() for s in _pieces(line.points_left[run], widths[run])
        ]
        right_strokes = [
            s
            for run in _runs_of(line.visibility_right & (line.polyline[:, 2] > 0))
            for s in _pieces(right[run], widths[run])
        ]
        if strokes:
            lines.append(LineInstance(line.id, tuple(strokes), right_strokes=tuple(right_strokes)))
    return Truth(pair_id, (w, h), tuple(lines))


def _runs_of(flags: np.ndarray) -> list[np.ndarray]:
    """Index arrays of the maximal runs (>= 2 long) of True in ``flags``."""
    idx = np.flatnonzero(flags)
    return [run for run in np.split(idx, np.flatnonzero(np.diff(idx) > 1) + 1) if len(run) >= 2]


def _pieces(pts: np.ndarray, widths: np.ndarray) -> list[Stroke]:
    """A run of vertices as polyline pieces of about :data:`PIECE_PX`, each ending where the next
    begins."""
    arc = np.concatenate([[0.0], np.cumsum(np.linalg.norm(np.diff(pts, axis=0), axis=1))])
    piece = np.floor(arc / PIECE_PX).astype(int)
    starts = np.concatenate([[0], np.flatnonzero(np.diff(piece)) + 1])
    ends = np.concatenate([starts[1:], [len(pts)]])
    strokes = []
    for start, end in zip(starts, ends, strict=True):
        seg = slice(start, min(end + 1, len(pts)))
        if seg.stop - seg.start < 2:
            continue
        points = tuple((round(float(x), 3), round(float(y), 3)) for x, y in pts[seg])
        strokes.append(Stroke("polyline", points, round(float(widths[seg].mean()), 3)))
    return strokes


def _npz_bytes(arrays: dict[str, np.ndarray]) -> bytes:
    """An ``.npz`` archive with fixed member dates, so equal arrays give equal bytes."""
    buffer = io.BytesIO()
    with zipfile.ZipFile(buffer, "w", compression=zipfile.ZIP_DEFLATED) as archive:
        for name, array in arrays.items():
            member = io.BytesIO()
            np.lib.format.write_array(member, np.ascontiguousarray(array), allow_pickle=False)
            info = zipfile.ZipInfo(f"{name}.npy", date_time=(1980, 1, 1, 0, 0, 0))
            info.compress_type = zipfile.ZIP_DEFLATED
            archive.writestr(info, member.getvalue())
    return buffer.getvalue()


def _check_output(folder: Path) -> None:
    """Refuse a folder that cannot be written or already holds files (a project must start
    empty)."""
    try:
        folder.mkdir(parents=True, exist_ok=True)
        with tempfile.NamedTemporaryFile(dir=folder, prefix=".write-test-", delete=True):
            pass
    except OSError as exc:
        raise InputError(
            f"output folder {folder}: cannot write there ({exc.strerror or exc})"
        ) from None
    if any(folder.iterdir()):
        raise InputError(
            f"output folder {folder}: not empty; a synthetic "
            "project is written into an empty folder"
        )


def write_synthetic_project(
    folder: str | Path,
    seeds: Sequence[int],
    config: SceneConfig = SceneConfig(),
    footage: bool = False,
    boards: bool = False,
    progress=None,
    cancel=None,
    *,
    name: str = "synthetic",
    footage_config: FootageConfig = FootageConfig(),
    board_config: BoardConfig = BoardConfig(),
    rig_seed: int | None = None,
) -> Path:
    """Write a project of synthetic pairs (pair ``k`` from ``seeds[k]``) into the empty ``folder``.

    Per pair: ``pairs/pair_NNN_left/right.png``, ``truth/pair_NNN.json`` (+ mask),
    ``synthetic/pair_NNN_truth.npz`` (instance_left, instance_right uint16;
    disparity_left float32 px, 0 for the sky; depth_left, depth_right float32 mm,
    inf for the sky) and ``synthetic/pair_NNN_scene.json``. With ``footage``:
    ``footage/left.avi``, ``right.avi``, ``sync_truth.json`` and ``calibration.yml`` (the raw
    rig's calibration at the footage's size, recorded as the footage's ``calibration``); with
    ``boards``:
    ``boards/leftNN.png``, ``rightNN.png`` and ``boards.json`` (the raw rig's truth).
    """
    folder = Path(folder)
    seeds = [int(s) for s in seeds]
    if not seeds:
        raise ParameterError("pairs = 0: a synthetic project needs at least one pair")
    if any(s < 0 for s in seeds):
        raise ParameterError(f"seed = {min(seeds)}: seeds must be non-negative")
    _check_output(folder)
    rig_seed = seeds[0] if rig_seed is None else int(rig_seed)
    f = config.focal
    cx, cy = config.principal_point
    calibration = StereoCalibration.ideal(
        config.image_size, f, config.baseline_mm, cx, cy, unit="mm"
    )
    weights = {
        "pairs": len(seeds) * 1.0,
        "boards": board_config.pairs * 0.4 if boards else 0.0,
        "footage": footage_config.frame_count * 0.35 if footage else 0.0,
    }
    total = sum(weights.values())
    spans, at = {}, 0.0
    for key, weight in weights.items():
        spans[key] = (at / total, (at + weight) / total)
        at += weight
    store = ProjectStore(create_project(folder, name, calibration))
    lo, hi = spans["pairs"]
    for k, seed in enumerate(seeds):
        pair_id = f"pair_{k:03d}"
        span = (lo + (hi - lo) * k / len(seeds), lo + (hi - lo) * (k + 1) / len(seeds))
        report(progress, span[0], f"pair {k + 1}/{len(seeds)} (seed {seed})", cancel)
        pair = generate_pair(seed, config, sub_progress(progress, *span), cancel)
        store.add_pair(
            pair_id, pair.left_rgb, pair.right_rgb, source=None, truth=truth_strokes(pair, pair_id)
        )
        atomic_write_bytes(
            folder / "synthetic" / f"{pair_id}_truth.npz",
            _npz_bytes(
                {
                    "instance_left": pair.instance_mask_left,
                    "instance_right": pair.instance_mask_right,
                    "disparity_left": pair.disparity_left,
                    "depth_left": pair.depth_left,
                    "depth_right": pair.depth_right,
                }
            ),
        )
        atomic_write_json(folder / "synthetic" / f"{pair_id}_scene.json", pair.scene)
    rig = RawRig.default(baseline_mm=config.baseline_mm)
    if boards:
        write_boards(
            folder / "boards",
            rig,
            board_config,
            rig_seed,
            sub_progress(progress, *spans["boards"]),
            cancel,
        )
    if footage:
        doc = write_footage(
            folder / "footage",
            rig,
            footage_config,
            rig_seed,
            sub_progress(progress, *spans["footage"]),
            cancel,
        )
        files = {
            "left": f"footage/{doc['files']['left']}",
            "right": f"footage/{doc['files']['right']}",
            "calibration": f"footage/{doc['files']['calibration']}",
        }
        store.update(lambda project: dataclasses.replace(project, footage=files))
    report(progress, 1.0, "project written", cancel)
    return folder


# -- the built-in sample ---------------------------------------------------------------------


def _recipe_fields(cls, values: dict | None, where: str, path: Path):
    if values is None:
        return cls()
    if not isinstance(values, dict):
        raise FileFormatError(path, "must be an object", where)
    known = {f.name for f in dataclasses.fields(cls)}
    unknown = sorted(set(values) - known)
    if unknown:
        raise FileFormatError(path, f"unknown field(s) {', '.join(unknown)}", where)
    try:
        return cls(**{k: tuple(v) if isinstance(v, list) else v for k, v in values.items()})
    except (ParameterError, TypeError) as exc:
        raise FileFormatError(path, str(exc), where) from None


def load_recipe(path: str | Path = RECIPE_PATH) -> dict:
    """Read a sample recipe strictly: seeds, scene, boards and footage settings."""
    path = Path(path)
    doc = read_json(path, "sample recipe")
    if not isinstance(doc, dict) or doc.get("format") != RECIPE_FORMAT:
        raise FileFormatError(
            path, f"not a sample recipe (format must be {RECIPE_FORMAT!r})", "format"
        )
    if doc.get("version") != 1:
        raise FileFormatError(
            path, f"unsupported version {doc.get('version')!r} (this build reads 1)", "version"
        )
    seeds = doc.get("seeds")
    if (
        not isinstance(seeds, list)
        or not seeds
        or not all(isinstance(s, int) and s >= 0 for s in seeds)
    ):
        raise FileFormatError(
            path, "must be a non-empty list of non-negative whole numbers", "seeds"
        )
    name = doc.get("name", "sample")
    if not isinstance(name, str) or not name:
        raise FileFormatError(path, "must be a non-empty string", "name")
    return {
        "name": name,
        "seeds": seeds,
        "scene": _recipe_fields(SceneConfig, doc.get("scene"), "scene", path),
        "boards": None
        if doc.get("boards") is None
        else _recipe_fields(BoardConfig, doc["boards"], "boards", path),
        "footage": None
        if doc.get("footage") is None
        else _recipe_fields(FootageConfig, doc["footage"], "footage", path),
    }


def sample_folder(recipe_path: str | Path = RECIPE_PATH) -> Path:
    """:func:`pipeline.locations.cache_dir` ``/sample-<hash of recipe and generator>``."""
    digest = hashlib.sha256(
        Path(recipe_path).read_bytes() + f"generator {GENERATOR_VERSION}".encode()
    ).hexdigest()
    return cache_dir() / f"sample-{digest[:12]}"


def ensure_sample_project(
    progress=None, cancel=None, recipe_path: str | Path = RECIPE_PATH
) -> Path:
    """The sample project's folder, generated from the recipe on first use (later calls return at
    once).

    It is written into a temporary sibling folder and renamed when complete,
    so an interrupted generation never leaves a half project under the name.
    """
    target = sample_folder(recipe_path)
    if (target / _COMPLETE).is_file():
        return target
    recipe = load_recipe(recipe_path)
    try:
        target.parent.mkdir(parents=True, exist_ok=True)
        work = Path(tempfile.mkdtemp(prefix=f".{target.name}.", dir=target.parent))
    except OSError as exc:
        raise InputError(
            f"sample cache {target.parent}: cannot write there ({exc.strerror or exc}); "
            "set CATENARY_CACHE to a writable folder"
        ) from None
    try:
        write_synthetic_project(
            work / "project",
            recipe["seeds"],
            recipe["scene"],
            footage=recipe["footage"] is not None,
            boards=recipe["boards"] is not None,
            progress=progress,
            cancel=cancel,
            name=recipe["name"],
            footage_config=recipe["footage"] or FootageConfig(),
            board_config=recipe["boards"] or BoardConfig(),
        )
        (work / "project" / _COMPLETE).write_text(json.dumps({"recipe": str(recipe_path)}) + "\n")
        if target.exists() and not (target / _COMPLETE).is_file():
            shutil.rmtree(target)  # a leftover of an older, interrupted layout
        try:
            os.replace(work / "project", target)
        except OSError:
            if not (target / _COMPLETE).is_file():
                raise
    finally:
        shutil.rmtree(work, ignore_errors=True)
    return target
