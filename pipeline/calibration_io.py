"""Calibration files: :func:`save_calibration` / :func:`load_calibration` (3.2.1.1-3.2.1.4).

OpenCV FileStorage YAML with the key names of OpenCV's ``stereo_calib``
sample (M1 D1 M2 D2 R T R1 R2 P1 P2 Q), plus the image size, ROIs, unit and
quality figures of a :class:`~pipeline.calibration.StereoCalibration`;
the sample's own intrinsics/extrinsics pair of files reads too.
"""

from __future__ import annotations

import re
from pathlib import Path
from typing import Any

import cv2
import numpy as np

from .calibration import (
    LENGTH_UNITS_IN_CM,
    StereoCalibration,
    essential_fundamental,
    intersect_rois,
    valid_roi,
)
from .errors import FileFormatError, InputError
from .fileio import atomic_write_text, check_image_size

CALIBRATION_FORMAT = "catenary.calibration"
CALIBRATION_VERSION = 1

# --------------------------------------------------------------------------- files
# key in the file -> (field, shape or None for a distortion vector, what it is, stereo_calib file)
_MATRIX_KEYS = {
    "M1": ("K1", (3, 3), "camera matrix of the left camera", "intrinsics"),
    "D1": ("D1", None, "distortion coefficients of the left camera", "intrinsics"),
    "M2": ("K2", (3, 3), "camera matrix of the right camera", "intrinsics"),
    "D2": ("D2", None, "distortion coefficients of the right camera", "intrinsics"),
    "R": ("R", (3, 3), "rotation from the left to the right camera", "extrinsics"),
    "T": ("T", (3, 1), "translation from the left to the right camera", "extrinsics"),
    "R1": ("R1", (3, 3), "rectification rotation of the left camera", "extrinsics"),
    "R2": ("R2", (3, 3), "rectification rotation of the right camera", "extrinsics"),
    "P1": ("P1", (3, 4), "rectified projection matrix of the left camera", "extrinsics"),
    "P2": ("P2", (3, 4), "rectified projection matrix of the right camera", "extrinsics"),
    "Q": ("Q", (4, 4), "disparity-to-depth matrix", "extrinsics"),
}
_OPTIONAL_MATRIX_KEYS = {"E": ("E", (3, 3)), "F": ("F", (3, 3))}
_DISTORTION_LENGTHS = (4, 5, 8, 12, 14)
_QUALITY_SCALARS = ("rms_left", "rms_right", "rms_stereo", "epipolar_error")
_QUALITY_LISTS = ("pair_errors", "left_view_errors", "right_view_errors", "pair_epipolar_errors")
_KNOWN_KEYS = (
    set(_MATRIX_KEYS)
    | set(_OPTIONAL_MATRIX_KEYS)
    | {
        "format",
        "version",
        "image_size",
        "unit",
        "roi1",
        "roi2",
        "common_roi",
        "board_corners",
        "square_size",
        "distortion_model",
        "rectify_alpha",
        "quality",
        "used_pairs",
        "skipped_pairs",
    }
)


def _write_value(fs: cv2.FileStorage, name: str, value: Any) -> None:
    if isinstance(value, np.ndarray):
        fs.write(name, np.asarray(value, np.float64))
    elif isinstance(value, dict):
        fs.startWriteStruct(name, cv2.FileNode_MAP)
        for key, item in value.items():
            _write_value(fs, str(key), item)
        fs.endWriteStruct()
    elif isinstance(value, (list, tuple)):
        flow = all(isinstance(v, (int, float)) and not isinstance(v, bool) for v in value)
        fs.startWriteStruct(name, cv2.FileNode_SEQ | (cv2.FileNode_FLOW if flow else 0))
        for item in value:
            _write_value(fs, "", item)
        fs.endWriteStruct()
    elif isinstance(value, (bool, int, np.integer)):
        fs.write(name, int(value))
    elif isinstance(value, (float, np.floating)):
        fs.write(name, float(value))
    else:
        fs.write(name, str(value))


def calibration_yaml(calib: StereoCalibration) -> str:
    """The calibration as OpenCV FileStorage YAML text (the format :func:`save_calibration`
    writes)."""
    fs = cv2.FileStorage("calibration.yml", cv2.FILE_STORAGE_WRITE | cv2.FILE_STORAGE_MEMORY)
    _write_value(fs, "format", CALIBRATION_FORMAT)
    _write_value(fs, "version", CALIBRATION_VERSION)
    _write_value(fs, "image_size", list(calib.image_size))
    _write_value(fs, "unit", calib.unit)
    for key, (name, _, _, _) in _MATRIX_KEYS.items():
        _write_value(fs, key, getattr(calib, name))
    for key, (name, _) in _OPTIONAL_MATRIX_KEYS.items():
        _write_value(fs, key, getattr(calib, name))
    for key in ("roi1", "roi2", "common_roi", "board_corners"):
        _write_value(fs, key, list(getattr(calib, key)))
    _write_value(fs, "square_size", calib.square_size)
    _write_value(fs, "distortion_model", calib.distortion_model)
    _write_value(fs, "rectify_alpha", calib.rectify_alpha)
    quality = {key: getattr(calib, key) for key in _QUALITY_SCALARS}
    quality.update({key: list(getattr(calib, key)) for key in _QUALITY_LISTS})
    _write_value(fs, "quality", quality)
    _write_value(fs, "used_pairs", list(calib.used_pairs))
    _write_value(fs, "skipped_pairs", list(calib.skipped_pairs))
    for key, value in calib.extra.items():
        if key not in _KNOWN_KEYS:
            _write_value(fs, key, value)
    return fs.releaseAndGetString()


def save_calibration(calib: StereoCalibration, path: str | Path) -> Path:
    """Write ``calib`` atomically as one FileStorage YAML file.

    It holds the keys of OpenCV's ``stereo_calib`` sample (``M1 D1 M2 D2`` of its
    intrinsics file and ``R T R1 R2 P1 P2 Q`` of its extrinsics file) in one file,
    so that sample's readers load it, plus ours: ``format``, ``version``,
    ``image_size``, ``unit``, ``E``, ``F``, the ROIs, the board, ``quality`` and the
    used/skipped pairs.
    """
    return atomic_write_text(path, calibration_yaml(calib))


def _parse_error(exc: BaseException) -> str:
    """OpenCV's FileStorage parse errors carry "(line): message" in ``func``; make it readable."""
    cause = exc.__cause__ if isinstance(exc, SystemError) and exc.__cause__ is not None else exc
    func, err = str(getattr(cause, "func", "") or ""), str(getattr(cause, "err", "") or "")
    match = re.match(r"^[^(]*\((\d+)\):\s*(.*)$", func)
    if match:
        return f"line {match.group(1)}: {match.group(2)}"
    return err or str(cause).strip().splitlines()[-1]


class _File:
    """One FileStorage file read strictly: every error names the file and the key."""

    def __init__(self, path: Path):
        self.path = path
        if not path.is_file():
            raise InputError(f"{path}: no such calibration file")
        try:
            text = path.read_text(encoding="utf-8")
        except UnicodeDecodeError:
            raise FileFormatError(
                path, "not a text file (expected OpenCV FileStorage YAML)"
            ) from None
        if not text.strip():
            raise FileFormatError(path, "empty file (expected OpenCV FileStorage YAML)")
        try:
            self.fs = cv2.FileStorage(text, cv2.FILE_STORAGE_READ | cv2.FILE_STORAGE_MEMORY)
            root = self.fs.root()
            ok = self.fs.isOpened() and root.isMap()
        except (cv2.error, SystemError) as exc:
            raise FileFormatError(
                path, f"not valid OpenCV FileStorage YAML ({_parse_error(exc)})"
            ) from None
        if not ok:
            raise FileFormatError(path, "not an OpenCV FileStorage YAML mapping of keys")
        self.keys = list(root.keys())

    def has(self, key: str) -> bool:
        return key in self.keys

    def node(self, key: str) -> cv2.FileNode:
        return self.fs.getNode(key)

    def matrix(self, key: str, shape: tuple[int, int] | None, what: str) -> np.ndarray:
        if not self.has(key):
            raise FileFormatError(self.path, f"missing key '{key}' ({what})", key)
        node = self.node(key)
        value = None
        if node.isMap():
            try:
                value = node.mat()
            except cv2.error as exc:
                raise FileFormatError(self.path, f"malformed matrix ({exc.err})", key) from None
        if value is None:
            raise FileFormatError(self.path, f"must be an !!opencv-matrix ({what})", key)
        value = np.asarray(value, np.float64)
        if value.ndim == 1:
            value = value.reshape(-1, 1)
        if shape is None:
            if 1 not in value.shape or value.size not in _DISTORTION_LENGTHS:
                raise FileFormatError(
                    self.path,
                    f"must be a vector of 4, 5, 8, 12 or 14 distortion coefficients, "
                    f"got {value.shape[0]}x{value.shape[1]}",
                    key,
                )
            value = value.reshape(1, -1)
        elif value.shape != shape and not (shape == (3, 1) and value.size == 3):
            raise FileFormatError(
                self.path,
                f"must be a {shape[0]}x{shape[1]} matrix ({what}), "
                f"got {value.shape[0]}x{value.shape[1]}",
                key,
            )
        if not np.all(np.isfinite(value)):
            raise FileFormatError(self.path, f"holds non-finite values ({what})", key)
        return value.reshape(shape) if shape is not None else value

    def numbers(self, key: str, count: int | None, where: str | None = None) -> list[float]:
        node = self.node(key) if where is None else self.node(where).getNode(key)
        label = key if where is None else f"{where}.{key}"
        if not node.isSeq():
            raise FileFormatError(self.path, "must be a sequence of numbers", label)
        values = []
        for i in range(node.size()):
            item = node.at(i)
            if not (item.isInt() or item.isReal()):
                raise FileFormatError(self.path, f"item {i} is not a number", label)
            values.append(item.real())
        if count is not None and len(values) != count:
            raise FileFormatError(self.path, f"must hold {count} numbers, got {len(values)}", label)
        return values

    def integers(self, key: str, count: int, minimum: int) -> tuple[int, ...]:
        values = self.numbers(key, count)
        if any(not float(v).is_integer() or v < minimum for v in values):
            raise FileFormatError(
                self.path, f"must hold whole numbers >= {minimum}, got {values}", key
            )
        return tuple(int(v) for v in values)

    def number(self, key: str, where: str | None = None) -> float:
        node = self.node(key) if where is None else self.node(where).getNode(key)
        if not (node.isInt() or node.isReal()):
            raise FileFormatError(
                self.path, "must be a number", key if where is None else f"{where}.{key}"
            )
        return node.real()

    def string(self, key: str) -> str:
        node = self.node(key)
        if not node.isString():
            raise FileFormatError(self.path, "must be a string", key)
        return node.string()

    def strings(self, key: str) -> tuple[str, ...]:
        node = self.node(key)
        if not node.isSeq():
            raise FileFormatError(self.path, "must be a sequence of strings", key)
        items = [node.at(i) for i in range(node.size())]
        if not all(item.isString() for item in items):
            raise FileFormatError(self.path, "must be a sequence of strings", key)
        return tuple(item.string() for item in items)

    def python(self, key: str) -> Any:
        return _node_to_python(self.node(key))


def _node_to_python(node: cv2.FileNode) -> Any:
    if node.isMap():
        try:
            matrix = node.mat()
        except cv2.error:
            matrix = None
        if matrix is not None:
            return np.asarray(matrix)
        # a cv2.FileNode is not a mapping: keys() is its only way to list them
        return {key: _node_to_python(node.getNode(key)) for key in node.keys()}  # noqa: SIM118
    if node.isSeq():
        return [_node_to_python(node.at(i)) for i in range(node.size())]
    if node.isInt():
        return int(node.real())
    if node.isReal():
        return node.real()
    if node.isString():
        return node.string()
    return None


def load_calibration(
    path: str | Path,
    extrinsics_path: str | Path | None = None,
    image_size: tuple[int, int] | None = None,
) -> StereoCalibration:
    """Read a calibration written by :func:`save_calibration` or by OpenCV's ``stereo_calib``
    sample.

    With ``extrinsics_path``, ``path`` is the sample's ``intrinsics.yml`` (M1 D1 M2 D2)
    and ``extrinsics_path`` its ``extrinsics.yml`` (R T R1 R2 P1 P2 Q). Those files
    store no image size: pass ``image_size`` (width, height) of the raw images; the
    ROIs are then computed from the maps (:func:`valid_roi`) and E, F from R, T.
    A missing or malformed key raises :class:`FileFormatError` naming file and key.
    """
    main = _File(Path(path))
    extrinsics = _File(Path(extrinsics_path)) if extrinsics_path is not None else None
    if main.has("format"):
        if main.string("format") != CALIBRATION_FORMAT:
            raise FileFormatError(
                main.path,
                f'not a calibration file ("format" must be "{CALIBRATION_FORMAT}")',
                "format",
            )
        if not main.has("version"):
            raise FileFormatError(main.path, "missing key 'version'", "version")
        version = main.number("version")
        if version != CALIBRATION_VERSION:
            raise FileFormatError(
                main.path,
                f"unsupported version {version:g} (this build reads {CALIBRATION_VERSION})",
                "version",
            )

    values: dict[str, Any] = {}
    for key, (name, shape, what, kind) in _MATRIX_KEYS.items():
        source = extrinsics if (extrinsics is not None and kind == "extrinsics") else main
        if (
            not source.has(key)
            and extrinsics is None
            and kind == "extrinsics"
            and not main.has("format")
        ):
            raise FileFormatError(
                main.path,
                f"missing key '{key}' ({what}); if this is the intrinsics file of "
                "OpenCV's stereo_calib sample, give its extrinsics file too",
                key,
            )
        values[name] = source.matrix(key, shape, what)
    for key, (name, shape) in _OPTIONAL_MATRIX_KEYS.items():
        if main.has(key):
            values[name] = main.matrix(
                key, shape, f"{'essential' if key == 'E' else 'fundamental'} matrix"
            )
    if "E" not in values or "F" not in values:
        values["E"], values["F"] = essential_fundamental(
            values["K1"], values["K2"], values["R"], values["T"]
        )

    if main.has("image_size"):
        width, height = main.integers("image_size", 2, 1)
        size = (width, height)
    elif image_size is not None:
        size = (int(image_size[0]), int(image_size[1]))
    else:
        raise FileFormatError(
            main.path,
            "missing key 'image_size' (width, height of the raw images); files of "
            "OpenCV's stereo_calib sample do not store it: give the image size",
            "image_size",
        )
    try:
        check_image_size(size[0], size[1], "the calibrated images")
    except InputError as exc:  # the rectification maps would be this large
        raise FileFormatError(main.path, str(exc), "image_size") from None
    values["image_size"] = size

    rois = {}
    for key, (K, D, Rr, P) in {
        "roi1": ("K1", "D1", "R1", "P1"),
        "roi2": ("K2", "D2", "R2", "P2"),
    }.items():
        rois[key] = (
            main.integers(key, 4, 0)
            if main.has(key)
            else valid_roi(values[K], values[D], values[Rr], values[P], size)
        )
    common = (
        main.integers("common_roi", 4, 0)
        if main.has("common_roi")
        else intersect_rois(rois["roi1"], rois["roi2"])
    )
    if common[2] == 0 or common[3] == 0:
        raise FileFormatError(
            main.path,
            f"the common ROI {tuple(common)} is empty for images of {size[0]}x{size[1]}",
            "common_roi",
        )
    if common[0] + common[2] > size[0] or common[1] + common[3] > size[1]:
        raise FileFormatError(
            main.path,
            f"the common ROI {tuple(common)} lies outside the {size[0]}x{size[1]} image",
            "common_roi",
        )
    values.update(rois)
    values["common_roi"] = common

    if main.has("unit"):
        unit = main.string("unit")
        if unit not in LENGTH_UNITS_IN_CM and unit != "unit":
            raise FileFormatError(main.path, f"must be mm, cm, m or unit, got {unit!r}", "unit")
        values["unit"] = unit
    if main.has("board_corners"):
        values["board_corners"] = main.integers("board_corners", 2, 0)
    for key in ("square_size", "rectify_alpha"):
        if main.has(key):
            values[key] = main.number(key)
    if main.has("distortion_model"):
        values["distortion_model"] = main.string("distortion_model")
    if main.has("quality"):
        if not main.node("quality").isMap():
            raise FileFormatError(main.path, "must be a mapping", "quality")
        quality_keys = main.node("quality").keys()
        for key in _QUALITY_SCALARS:
            if key in quality_keys:
                values[key] = main.number(key, "quality")
        for key in _QUALITY_LISTS:
            if key in quality_keys:
                values[key] = tuple(main.numbers(key, None, "quality"))
    for key in ("used_pairs", "skipped_pairs"):
        if main.has(key):
            values[key] = main.strings(key)
    values["extra"] = {key: main.python(key) for key in main.keys if key not in _KNOWN_KEYS}
    _check_consistent(values, main.path, extrinsics.path if extrinsics is not None else main.path)
    return StereoCalibration(**values)


CONSISTENCY_TOLERANCE = 0.01
"""Relative disagreement allowed between matrices that state the same focal length or baseline."""


def _check_consistent(values: dict, path: Path, extrinsics: Path) -> None:
    """Refuse matrices that cannot describe one rig: depth (3.2.4, Z = f B / d) would be silently
    wrong.

    Focal lengths of M1, M2, P1, P2 must be positive; P1, P2 and Q[2, 3] must
    state one rectified focal length; |T|, 1/|Q[3, 2]| and P2's f*B one baseline.
    ``extrinsics``: the file holding R T R1 R2 P1 P2 Q (``path`` itself for catenary's files).
    """
    for key, name in (("M1", "K1"), ("M2", "K2"), ("P1", "P1"), ("P2", "P2")):
        m, where = values[name], path if key.startswith("M") else extrinsics
        if not np.all(np.isfinite(m)):
            raise FileFormatError(where, "must hold finite numbers", key)
        if not (m[0, 0] > 0 and m[1, 1] > 0):
            raise FileFormatError(
                where, f"the focal lengths fx={m[0, 0]:g}, fy={m[1, 1]:g} must be positive", key
            )
    for key in ("T", "Q", "R", "R1", "R2"):
        if not np.all(np.isfinite(values[key])):
            raise FileFormatError(extrinsics, "must hold finite numbers", key)
    path = extrinsics

    def differ(a: float, b: float) -> bool:
        return abs(a - b) > CONSISTENCY_TOLERANCE * max(abs(a), abs(b))

    f1, f2, q = values["P1"], values["P2"], values["Q"]
    if differ(f1[0, 0], f2[0, 0]):
        raise FileFormatError(
            path,
            f"P1's focal length {f1[0, 0]:g} px and P2's {f2[0, 0]:g} px differ "
            "(a rectified pair shares one)",
            "P2",
        )
    if differ(f1[0, 0], q[2, 3]):
        raise FileFormatError(
            path, f"Q[2, 3] = {q[2, 3]:g} px contradicts P1's focal length {f1[0, 0]:g} px", "Q"
        )
    if q[3, 2] == 0:
        raise FileFormatError(path, "Q[3, 2] (-1 / baseline) is 0: no depth can be computed", "Q")
    baseline_q, baseline_t = 1.0 / abs(q[3, 2]), float(np.linalg.norm(values["T"]))
    if differ(baseline_q, baseline_t):
        raise FileFormatError(
            path,
            f"T (baseline {baseline_t:g}) contradicts Q (baseline 1/|Q[3, 2]| = "
            f"{baseline_q:g}): the two files of a calibration mixed up?",
            "T",
        )
    baseline_p = max(abs(f2[0, 3]), abs(f2[1, 3])) / f2[0, 0]
    if differ(baseline_p, baseline_t):
        raise FileFormatError(
            path,
            f"P2's translation (baseline {baseline_p:g}) contradicts T (baseline {baseline_t:g})",
            "P2",
        )
