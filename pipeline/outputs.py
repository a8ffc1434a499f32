"""The method's outputs: final energy lines in 3D, the point cloud (Figure 101) and the lines JSON.

An :class:`EnergyLine` is a line of the last stage (growing) with, per centre
point, its disparity, its 3D point from Q (eq. 53) and depth, and for the
whole line its estimated real diameter (median 3D thickness, eq. 62), its
3D model (:mod:`pipeline.line_model`: the cable's plane and parabola, the
nearest distance to the left camera with its 95 % interval, and flags when
the depth is unreliable). The measured disparity along the centre curve
takes the pixels that passed the left-right check (eq. 52), bridges the
others by interpolating along the curve (where no pixel passed it keeps the
matcher's values) and is 1D median-filtered as in 3.2.5.2; where the model
exists, the line's disparity is the model's (gaps filled, noise smoothed).
Lengths are converted from the calibration's unit: 3D points and depths in
metres, diameters in centimetres. The depth colour map over the left view
(Figure 100) is :func:`pipeline.overlays.depth_overlay`.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np

from .calibration import length_in_cm
from .errors import FileFormatError, InputError
from .fileio import atomic_write_bytes, atomic_write_json, read_json
from .filtering_3d import (
    centre_pixels,
    expected_depth,
    pair_thickness_cm,
    reproject,
    running_nanmedian,
)
from .line_model import LineModel, fit_line_model, twin_ratio
from .lines import LineCandidate, frozen_array
from .overlays import colormap, depth_range_m
from .parameters import Parameters
from .preprocessing import lab_lightness

LINES_FORMAT = "catenary.lines"
LINES_VERSION = 2
READABLE_VERSIONS = (1, 2)


@dataclass(frozen=True)
class EnergyLine:
    """A final energy line: its 2D geometry (``line``), its 3D measurements and its 3D model.

    ``measured_disparity`` (px) is sampled along the centre curve;
    ``disparity`` (px), ``xyz_m`` (left-camera coordinates, m) and
    ``depth_m`` follow the ``model`` where there is one (else the measured
    values), one value per centre point (NaN where there is no point);
    ``diameter_cm`` is the median 3D thickness of the border pairs and
    ``nearest_distance_m`` the smallest distance of the model (or of a
    centre point) to the left camera.
    """

    line: LineCandidate
    disparity: np.ndarray
    xyz_m: np.ndarray
    diameter_cm: float
    nearest_distance_m: float
    model: LineModel | None = None
    measured_disparity: np.ndarray | None = None

    def __post_init__(self) -> None:
        object.__setattr__(self, "disparity", frozen_array(self.disparity, np.float64).reshape(-1))
        object.__setattr__(self, "xyz_m", frozen_array(self.xyz_m, np.float64).reshape(-1, 3))
        measured = self.disparity if self.measured_disparity is None else self.measured_disparity
        object.__setattr__(
            self, "measured_disparity", frozen_array(measured, np.float64).reshape(-1)
        )

    id = property(lambda self: self.line.id)
    border1 = property(lambda self: self.line.border1)
    border2 = property(lambda self: self.line.border2)
    pairs = property(lambda self: self.line.pairs)
    centre = property(lambda self: self.line.centre)
    thickness_px = property(lambda self: self.line.thickness_px)
    source_ids = property(lambda self: self.line.source_ids)

    @property
    def depth_m(self) -> np.ndarray:
        return self.xyz_m[:, 2]

    @property
    def flags(self) -> tuple[str, ...]:
        """Why the depth is unreliable (empty when it is trusted; a line without model says so)."""
        if self.model is None:
            return ("no 3D model: too few points with a disparity",)
        return self.model.flags

    @property
    def nearest_interval_m(self) -> tuple[float, float]:
        """95 % interval of the nearest distance (m); unbounded without a model."""
        return self.model.nearest_interval_m if self.model is not None else (0.0, math.inf)

    def label(self) -> str:
        """The depth overlay's text: ``"2.31 m +- 0.08"``, or a range for a flagged line."""
        if self.model is not None:
            return self.model.label()
        return (
            f"{self.nearest_distance_m:.2f} m ?"
            if math.isfinite(self.nearest_distance_m)
            else "no depth"
        )


def energy_lines(lines, depth, preprocessed, params: Parameters) -> tuple[EnergyLine, ...]:
    """The 3D measurements and models of the last stage's lines (see :class:`EnergyLine`)."""
    cm = length_in_cm(1.0, depth.unit)
    Q = np.asarray(preprocessed.Q, dtype=np.float64)
    f = float(preprocessed.focal_px)
    out = []
    right_lightness = _RowsMade(preprocessed.right_rgb)
    for line in lines:
        measured = line_disparity(line, depth, params.centre_median_size)
        centre = centre_pixels(line, depth.shape)
        rows, cols = centre[:, 1], centre[:, 0]
        trusted = depth.valid_map[rows, cols] & np.isfinite(depth.disparity_map[rows, cols])
        top, bands = _row_band(line.centre, preprocessed.left_lightness.shape[0])
        twin = twin_ratio(
            preprocessed.left_lightness[bands],
            right_lightness.rows(bands),
            np.asarray(line.centre, np.float64) - (0.0, float(top)),
            measured,
            _nan_median(line.thickness_px),
        )
        model = fit_line_model(
            line.centre,
            measured,
            trusted,
            Q,
            cm / 100.0,
            params,
            depth.matcher,
            expected_range_m(line, f, params),
            twin,
        )
        d = model.fitted_disparity if model is not None else measured
        xyz_m = reproject(Q, line.centre, d) * cm / 100.0
        thickness = pair_thickness_cm(line.pairs, d, Q, cm)
        nearest = model.nearest_m if model is not None else _nan_min(np.linalg.norm(xyz_m, axis=1))
        out.append(
            EnergyLine(
                line=line,
                disparity=d,
                xyz_m=xyz_m,
                diameter_cm=_nan_median(thickness),
                nearest_distance_m=nearest,
                model=model,
                measured_disparity=measured,
            )
        )
    return tuple(out)


def _row_band(centre, height: int) -> tuple[int, slice]:
    """The first row and the rows of the views that :func:`twin_ratio` samples at ``centre``.

    Its profiles run along the rows (eq. 52) and interpolate between the rows
    either side of each point, so the band from the top point's row to one
    below the bottom one gives it the values the whole views would: the right
    view's lightness is made on those rows only, once for all lines
    (:class:`_RowsMade`), and both bands stay float32 (the twin test samples
    them in float64).
    """
    v = np.asarray(centre, np.float64).reshape(-1, 2)[:, 1]
    top = int(min(max(np.floor(v.min()), 0), height - 1)) if len(v) else 0
    bottom = int(min(max(np.floor(v.max()) + 2, top + 1), height)) if len(v) else height
    return top, slice(top, bottom)


class _RowsMade:
    """The right view's lightness (:func:`lab_lightness`, per pixel) made on the rows read, once
    for all the lines of a pair (their row bands overlap)."""

    def __init__(self, rgb: np.ndarray):
        self.rgb = rgb
        self.values = np.empty(rgb.shape[:2], np.float32)
        self.made = np.zeros(rgb.shape[0], bool)

    def rows(self, band: slice) -> np.ndarray:
        todo = np.flatnonzero(~self.made[band]) + band.start
        for run in np.split(todo, np.flatnonzero(np.diff(todo) != 1) + 1):
            if len(run):
                made = slice(int(run[0]), int(run[-1]) + 1)
                self.values[made] = lab_lightness(self.rgb[made])
                self.made[made] = True
        return self.values[band]


def expected_range_m(
    line: LineCandidate, focal_px: float, params: Parameters
) -> tuple[float, float]:
    """Eq. 54-57's depth range (m) from the median width w (px): f Wmin / w to f Wmax / (w - dw)."""
    w = _nan_median(line.thickness_px)
    if not w > 0:
        return 0.0, math.inf
    near_cm, far_cm = expected_depth(w, focal_px, params)
    return float(near_cm) / 100.0, float(far_cm) / 100.0


def line_disparity(line: LineCandidate, depth, size: int) -> np.ndarray:
    """Disparity along the centre curve from pixels that passed eq. 52, gaps interpolated,
    filtered."""
    centre = centre_pixels(line, depth.shape)
    d = depth.disparity_map[centre[:, 1], centre[:, 0]].astype(np.float64)
    trusted = depth.valid_map[centre[:, 1], centre[:, 0]] & np.isfinite(d)
    if trusted.any() and not trusted.all():
        index = np.arange(len(d))
        d = np.interp(index, index[trusted], d[trusted])
    return running_nanmedian(d, [len(d)], size)


# --------------------------------------------------------------------------- point cloud
def line_points(lines, preprocessed, depth_range: tuple[float, float] | None = None):
    """Figure 101's cloud: every pixel between each pair of border pixels at its centre disparity.

    Returns ``(points (N, 3) in m, colours (N, 3) in 0..1)``, coloured by
    depth like :func:`pipeline.overlays.depth_overlay` (nearest red).
    """
    Q = np.asarray(preprocessed.Q, dtype=np.float64)
    lo, hi = depth_range or depth_range_m(lines)
    points, colours = [], []
    for line in lines:
        pairs = np.asarray(line.pairs, np.float64)
        ok = np.isfinite(line.disparity) & np.isfinite(line.depth_m)
        if not ok.any():
            continue
        pairs, d = pairs[ok], line.disparity[ok]
        steps = (
            int(
                np.ceil(
                    np.max(
                        np.hypot(pairs[:, 2] - pairs[:, 0], pairs[:, 3] - pairs[:, 1]), initial=0
                    )
                )
            )
            + 1
        )
        t = np.linspace(0.0, 1.0, max(steps, 2))
        xy = pairs[:, None, 0:2] + t[None, :, None] * (pairs[:, None, 2:4] - pairs[:, None, 0:2])
        xyz = reproject(Q, xy.reshape(-1, 2), np.repeat(d, len(t)))
        points.append(xyz)
        colours.append(np.repeat(colormap(line.depth_m[ok], lo, hi, reverse=True), len(t), axis=0))
    if not points:
        return np.zeros((0, 3)), np.zeros((0, 3))
    unit_to_m = length_in_cm(1.0, preprocessed.unit) / 100.0
    xyz = np.concatenate(points) * unit_to_m
    rgb = np.concatenate(colours).astype(np.float64) / 255.0
    keep = np.isfinite(xyz).all(axis=1)
    return xyz[keep], rgb[keep]


def curve_points(lines, spacing_m: float = 0.01):
    """The lines' fitted 3D models as points every ``spacing_m`` (PLY): ``(points, colours 0..1)``.

    Trusted curves are white, flagged ones (depth unreliable) magenta.
    """
    points, colours = [], []
    for line in lines:
        model = getattr(line, "model", None)
        if model is None:
            continue
        count = int(
            np.clip(np.ceil((model.s_range_m[1] - model.s_range_m[0]) / spacing_m), 2, 100_000)
        )
        xyz = model.points(count)
        points.append(xyz)
        colours.append(np.tile(CURVE_FLAGGED if model.flags else CURVE_TRUSTED, (len(xyz), 1)))
    if not points:
        return np.zeros((0, 3)), np.zeros((0, 3))
    return np.concatenate(points), np.concatenate(colours)


CURVE_TRUSTED = (1.0, 1.0, 1.0)
CURVE_FLAGGED = (1.0, 0.0, 1.0)


_PLY_TYPES = {
    "char": "i1",
    "int8": "i1",
    "uchar": "u1",
    "uint8": "u1",
    "short": "i2",
    "int16": "i2",
    "ushort": "u2",
    "uint16": "u2",
    "int": "i4",
    "int32": "i4",
    "uint": "u4",
    "uint32": "u4",
    "float": "f4",
    "float32": "f4",
    "double": "f8",
    "float64": "f8",
}
_PLY_FORMATS = {"binary_little_endian": "<", "binary_big_endian": ">", "ascii": ""}


def write_point_cloud(path: str | Path, points: np.ndarray, colours: np.ndarray) -> Path:
    """Write a binary PLY (x, y, z double; red, green, blue uchar from colours in 0..1), atomically.

    The layout open3d writes and reads, built with numpy (no open3d import).
    """
    points = np.asarray(points, np.float64).reshape(-1, 3)
    colours = np.asarray(colours, np.float64).reshape(-1, 3)
    if len(colours) != len(points):
        raise InputError(f"{path}: {len(points)} points but {len(colours)} colours")
    vertex = np.empty(
        len(points),
        dtype=[
            ("x", "<f8"),
            ("y", "<f8"),
            ("z", "<f8"),
            ("red", "u1"),
            ("green", "u1"),
            ("blue", "u1"),
        ],
    )
    for k, name in enumerate("xyz"):
        vertex[name] = points[:, k]
    for k, name in enumerate(("red", "green", "blue")):
        vertex[name] = np.clip(np.rint(colours[:, k] * 255.0), 0, 255)
    header = (
        "ply\nformat binary_little_endian 1.0\ncomment Created by catenary\n"
        f"element vertex {len(points)}\nproperty double x\nproperty double y\nproperty double z\n"
        "property uchar red\nproperty uchar green\nproperty uchar blue\nend_header\n"
    )
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    return atomic_write_bytes(path, header.encode("ascii") + vertex.tobytes())


def read_point_cloud(path: str | Path) -> tuple[np.ndarray, np.ndarray]:
    """Read a PLY point cloud (ours, open3d's, ascii or binary): ``(points, colours in 0..1)``.

    One ``vertex`` element with scalar ``x``, ``y``, ``z`` and, optionally,
    ``red``, ``green``, ``blue`` properties (uchar 0..255, or float 0..1).
    """
    path = Path(path)
    if not path.is_file():
        raise InputError(f"{path}: no such point cloud file")
    data = path.read_bytes()
    if not data.startswith(b"ply"):
        raise FileFormatError(path, "not a PLY file")
    end = data.find(b"end_header")
    if end < 0:
        raise FileFormatError(path, "the PLY header has no end_header")
    body_start = data.index(b"\n", end) + 1 if b"\n" in data[end:] else len(data)
    order, count, fields = None, None, []
    for number, line in enumerate(data[:end].decode("ascii", "replace").splitlines()[1:], start=2):
        words = line.split()
        if not words or words[0] in ("comment", "obj_info"):
            continue
        if words[0] == "format" and len(words) == 3 and words[1] in _PLY_FORMATS:
            order = _PLY_FORMATS[words[1]]
        elif words[0] == "element" and len(words) == 3 and words[1] == "vertex" and count is None:
            count = int(words[2]) if words[2].isdigit() else None
        elif (
            words[0] == "property"
            and len(words) == 3
            and words[1] in _PLY_TYPES
            and count is not None
        ):
            fields.append((words[2], words[1]))
        else:
            raise FileFormatError(path, f"header line {number} is not supported: {line.strip()!r}")
    names = [name for name, _ in fields]
    if order is None or count is None or not {"x", "y", "z"} <= set(names):
        raise FileFormatError(
            path, "the PLY header needs a format and a vertex element with x, y, z"
        )
    body = data[body_start:]
    if order:
        dtype = np.dtype([(name, order + _PLY_TYPES[kind]) for name, kind in fields])
        if len(body) < count * dtype.itemsize:
            raise FileFormatError(
                path, f"{count} vertices announced, the file holds {len(body) // dtype.itemsize}"
            )
        vertex = np.frombuffer(body, dtype, count)
        columns = {name: vertex[name].astype(np.float64) for name in names}
    else:
        rows = [row.split() for row in body.decode("ascii", "replace").splitlines() if row.strip()][
            :count
        ]
        if len(rows) < count or any(len(row) != len(names) for row in rows):
            raise FileFormatError(path, f"{count} vertices of {len(names)} values each announced")
        table = np.asarray(rows, np.float64).reshape(count, len(names))
        columns = {name: table[:, k] for k, name in enumerate(names)}
    points = np.column_stack([columns[c] for c in "xyz"]) if count else np.zeros((0, 3))
    if {"red", "green", "blue"} <= set(names) and count:
        colours = np.column_stack([columns[c] for c in ("red", "green", "blue")])
        if dict(fields)["red"] in ("uchar", "uint8"):
            colours = colours / 255.0
    else:
        colours = np.zeros((count, 3))
    return points, colours


# --------------------------------------------------------------------------- lines JSON
def _list(values) -> Any:
    """Nested lists with NaN/inf as null (JSON has no NaN)."""
    array = np.asarray(values, dtype=np.float64)
    return (
        [None if not math.isfinite(v) else round(float(v), 6) for v in array]
        if array.ndim == 1
        else [_list(row) for row in array]
    )


def _number(value) -> float | None:
    return round(float(value), 6) if value is not None and math.isfinite(value) else None


def line_record(line) -> dict:
    """One line of the lines JSON (an :class:`EnergyLine`, or a 2D :class:`LineCandidate`: no
    3D)."""
    geometry = line.line if isinstance(line, EnergyLine) else line
    record = {
        "id": int(geometry.id),
        "source_ids": [int(i) for i in geometry.source_ids],
        "length_px": _number(geometry.length_px),
        "border1": geometry.border1.tolist(),
        "border2": geometry.border2.tolist(),
        "pairs": _list(geometry.pairs),
        "centre": _list(geometry.centre),
        "thickness_px": _list(geometry.thickness_px),
    }
    if isinstance(line, EnergyLine):
        lo, hi = line.nearest_interval_m
        model = line.model
        sigma = model.point_sigma_m if model else np.full(len(line.disparity), np.nan)
        record.update(
            {
                "disparity_px": _list(line.disparity),
                "measured_disparity_px": _list(line.measured_disparity),
                "xyz_m": _list(line.xyz_m),
                "depth_m": _list(line.depth_m),
                "depth_sigma_m": _list(sigma),
                "diameter_cm": _number(line.diameter_cm),
                "nearest_distance_m": _number(line.nearest_distance_m),
                "nearest_interval_m": [_number(lo), _number(hi)],
                "depth_reliable": not line.flags,
                "flags": list(line.flags),
                "model": None if model is None else model_record(model),
            }
        )
    return record


def model_record(model: LineModel) -> dict:
    """A :class:`pipeline.line_model.LineModel` for the lines JSON (version 2)."""
    return {
        "plane_disparity_px": _list(model.plane),
        "plane_frame_px": _list(model.frame),
        "origin_m": _list(model.origin_m),
        "axis_m": _list(model.axis_m),
        "across_m": _list(model.across_m),
        "curve_m": _list(model.curve),
        "s_range_m": _list(model.s_range_m),
        "sag_m": _number(model.sag_m),
        "disparity_residual_px": _number(model.disparity_residual_px),
        "curve_residual_m": _number(model.curve_residual_m),
        "support": _number(model.support),
        "nearest_sigma_px": _number(model.nearest_sigma_px),
    }


def lines_document(
    lines, image_size: tuple[int, int], stereo: bool, crop_offset=(0, 0), source: dict | None = None
) -> dict:
    """The versioned lines JSON (README): image size ``(W, H)`` of the left (or only) view."""
    return {
        "format": LINES_FORMAT,
        "version": LINES_VERSION,
        "stereo": bool(stereo),
        "image_size": [int(image_size[0]), int(image_size[1])],
        "crop_offset": [int(crop_offset[0]), int(crop_offset[1])],
        "units": {
            "image": "px",
            "disparity": "px",
            "xyz": "m",
            "depth": "m",
            "diameter": "cm",
            "nearest_distance": "m",
            "depth_sigma": "m",
            "model": "m (plane: px)",
        },
        "source": source or {},
        "lines": [line_record(line) for line in lines],
    }


def write_lines_json(
    path: str | Path,
    lines,
    image_size,
    stereo: bool,
    crop_offset=(0, 0),
    source: dict | None = None,
) -> Path:
    return atomic_write_json(path, lines_document(lines, image_size, stereo, crop_offset, source))


def read_lines_json(path: str | Path) -> dict:
    """Read a lines JSON strictly: format, version, each line's required fields (unknown ones
    kept)."""
    doc = read_json(path, "lines")
    if not isinstance(doc, dict) or doc.get("format") != LINES_FORMAT:
        raise FileFormatError(path, f'not a lines file ("format" must be "{LINES_FORMAT}")')
    if doc.get("version") not in READABLE_VERSIONS:
        raise FileFormatError(
            path,
            f"unsupported version {doc.get('version')!r} (this build reads "
            f"{', '.join(map(str, READABLE_VERSIONS))})",
            "version",
        )
    size = doc.get("image_size")
    if not (
        isinstance(size, list)
        and len(size) == 2
        and all(isinstance(v, int) and v > 0 for v in size)
    ):
        raise FileFormatError(path, "must be [width, height] in pixels", "image_size")
    lines = doc.get("lines")
    if not isinstance(lines, list):
        raise FileFormatError(path, "must be a list", "lines")
    required = ["id", "border1", "border2", "pairs", "centre", "thickness_px"]
    if doc.get("stereo"):
        required += ["disparity_px", "xyz_m", "depth_m", "diameter_cm", "nearest_distance_m"]
        if doc["version"] >= 2:
            required += ["nearest_interval_m", "depth_reliable", "flags", "model", "depth_sigma_m"]
    for k, line in enumerate(lines):
        if not isinstance(line, dict):
            raise FileFormatError(path, "must be an object", f"lines[{k}]")
        missing = [name for name in required if name not in line]
        if missing:
            raise FileFormatError(path, f"missing field(s) {', '.join(missing)}", f"lines[{k}]")
        for name in ("border1", "border2", "centre"):
            value = line[name]
            if not (
                isinstance(value, list) and all(isinstance(p, list) and len(p) == 2 for p in value)
            ):
                raise FileFormatError(path, "must be a list of [x, y] points", f"lines[{k}].{name}")
    return doc


@dataclass(frozen=True)
class StoredLine:
    """A final line read back from a lines JSON: what the pane draws of an
    :class:`EnergyLine` (its centre pairs, disparities, depths and model)."""

    id: int
    pairs: np.ndarray
    centre: np.ndarray
    disparity: np.ndarray
    depth_m: np.ndarray
    nearest_distance_m: float
    nearest_interval_m: tuple[float, float]
    flags: tuple[str, ...]
    model: LineModel | None


def _floats(values, shape: tuple[int, ...]) -> np.ndarray:
    """JSON numbers (null = NaN) as a float array of ``shape`` (-1 allowed)."""
    return np.array(values, dtype=np.float64).reshape(shape)


def _float(value, missing: float = math.nan) -> float:
    return missing if value is None else float(value)


def stored_lines(doc: dict, path: Path) -> tuple[StoredLine, ...]:
    """The lines of a stereo lines JSON (:func:`read_lines_json`, version 2 with
    the 3D models of :mod:`pipeline.line_model`); FileFormatError for a value of the wrong shape."""
    out = []
    for k, line in enumerate(doc["lines"]):
        try:
            pairs = _floats(line["pairs"], (-1, 4))
            disparity = _floats(line["disparity_px"], (-1,))
            lo, hi = line.get("nearest_interval_m") or (None, None)
            interval = (_float(lo, 0.0), _float(hi, math.inf))
            nearest = _float(line["nearest_distance_m"])
            flags = tuple(str(f) for f in line.get("flags", ()))
            m = line.get("model")
            model = None
            if m is not None:
                model = LineModel(
                    plane=tuple(_floats(m["plane_disparity_px"], (3,))),
                    frame=tuple(_floats(m["plane_frame_px"], (4,))),
                    origin_m=_floats(m["origin_m"], (3,)),
                    axis_m=_floats(m["axis_m"], (3,)),
                    across_m=_floats(m["across_m"], (3,)),
                    curve=tuple(_floats(m["curve_m"], (3,))),
                    s_range_m=tuple(_floats(m["s_range_m"], (2,))),
                    disparity_residual_px=_float(m["disparity_residual_px"]),
                    curve_residual_m=_float(m["curve_residual_m"]),
                    support=_float(m["support"]),
                    sag_m=_float(m["sag_m"]),
                    fitted_disparity=disparity,
                    point_sigma_m=_floats(line["depth_sigma_m"], (-1,)),
                    nearest_m=nearest,
                    nearest_interval_m=interval,
                    nearest_sigma_px=_float(m["nearest_sigma_px"]),
                    flags=flags,
                )
            out.append(
                StoredLine(
                    id=int(line["id"]),
                    pairs=pairs,
                    centre=_floats(line["centre"], (-1, 2)),
                    disparity=disparity,
                    depth_m=_floats(line["depth_m"], (-1,)),
                    nearest_distance_m=nearest,
                    nearest_interval_m=interval,
                    flags=flags,
                    model=model,
                )
            )
        except (KeyError, TypeError, ValueError) as exc:
            raise FileFormatError(path, f"not a line with depth ({exc})", f"lines[{k}]") from exc
        if not len(out[-1].pairs) == len(disparity) == len(out[-1].depth_m):
            raise FileFormatError(
                path, "pairs, disparity_px and depth_m differ in length", f"lines[{k}]"
            )
    return tuple(out)


def _nan_median(values) -> float:
    values = np.asarray(values, np.float64)
    values = values[np.isfinite(values)]
    return float(np.median(values)) if values.size else math.nan


def _nan_min(values) -> float:
    values = np.asarray(values, np.float64)
    values = values[np.isfinite(values)]
    return float(values.min()) if values.size else math.nan
