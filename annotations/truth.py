"""Ground truth of one pair: energy line instances drawn as strokes on the left view.

Since format version 2 a line may also hold ``right_strokes``: the same line
marked in the right rectified view (stereo truth, :mod:`annotations.stereo_truth`);
version 1 files, which have none, still read.

The strokes file (``truth/<pair_id>.json``) is the source; the 16-bit
instance mask (``truth/<pair_id>_mask.png``, 0 background, k = line k) is
derived from it and can be rebuilt. Strokes rasterise in order: a
``polyline`` or ``brush`` stroke covers every pixel whose centre lies within
``width / 2`` of its centre polyline, clipped to the image (a round pen: round caps and joins,
exactly ``width`` wide; ``cv2.polylines`` would draw ``2*floor(t/2)+1`` px for
thickness t); an ``erase`` stroke clears the same shape from its own line only.
Every editing method returns a new object, so the GUI's undo keeps old ones.
Chapter 4 scores detections against the truth dilated by 5 px, the
:func:`tolerance_band`.
"""

from __future__ import annotations

import dataclasses
from collections.abc import Iterable
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import cv2
import numpy as np

from pipeline.errors import InputError
from pipeline.fileio import atomic_write_image, atomic_write_json, check_image_size, read_image

from .records import StrictReader, extra_fields, read_document, saving

TRUTH_FORMAT = "catenary.truth"
TRUTH_VERSION = 2
"""2 added each line's optional ``right_strokes`` (stereo truth); version 1 files still read."""
STROKE_KINDS = ("brush", "polyline", "erase")
DEFAULT_LABEL = "energy line"
DEFAULT_TOLERANCE_PX = 5
MAX_TOLERANCE_PX = 100
"""Widest tolerance band (chapter 4 uses 5 px); the disc kernel grows with its square."""
MAX_LINE_ID = 65535  # ids are stored in a 16-bit mask

PALETTE = (
    "#e6194b",
    "#3cb44b",
    "#ffe119",
    "#4363d8",
    "#f58231",
    "#911eb4",
    "#46f0f0",
    "#f032e6",
    "#bcf60c",
    "#fabebe",
    "#008080",
    "#e6beff",
    "#9a6324",
    "#fffac8",
    "#800000",
    "#aaffc3",
    "#808000",
    "#ffd8b1",
    "#000075",
    "#808080",
)
"""Distinct line colours, cycled by line id (the first is line 1's)."""


_PIECE_PX = 64.0


def _draw_capsule(
    canvas: np.ndarray, p: np.ndarray, q: np.ndarray, radius: float, value: int
) -> None:
    """Pixels whose centre lies within ``radius`` of the segment p-q (a capsule), set to
    ``value``."""
    h, w = canvas.shape[:2]
    x0 = max(int(np.floor(min(p[0], q[0]) - radius)), 0)
    x1 = min(int(np.ceil(max(p[0], q[0]) + radius)), w - 1)
    y0 = max(int(np.floor(min(p[1], q[1]) - radius)), 0)
    y1 = min(int(np.ceil(max(p[1], q[1]) + radius)), h - 1)
    if x0 > x1 or y0 > y1:
        return
    x = np.arange(x0, x1 + 1, dtype=np.float64)[None, :] - p[0]
    y = np.arange(y0, y1 + 1, dtype=np.float64)[:, None] - p[1]
    d = q - p
    length2 = float(d @ d)
    t = np.clip((x * d[0] + y * d[1]) / length2, 0.0, 1.0) if length2 > 0 else 0.0
    inside = (x - t * d[0]) ** 2 + (y - t * d[1]) ** 2 <= radius * radius + 1e-9
    canvas[y0 : y1 + 1, x0 : x1 + 1][inside] = value


def _clip_segment(p: np.ndarray, q: np.ndarray, lo: np.ndarray, hi: np.ndarray):
    """The part of segment p-q inside the box lo..hi (Liang-Barsky), or None when it misses the
    box."""
    d = q - p
    t0, t1 = 0.0, 1.0
    for axis in range(2):
        if d[axis] == 0:
            if not lo[axis] <= p[axis] <= hi[axis]:
                return None
            continue
        a, b = (lo[axis] - p[axis]) / d[axis], (hi[axis] - p[axis]) / d[axis]
        t0, t1 = max(t0, min(a, b)), min(t1, max(a, b))
        if t0 > t1:
            return None
    return p + t0 * d, p + t1 * d


def line_color(line_id: int) -> str:
    return PALETTE[(line_id - 1) % len(PALETTE)]


def _valid_color(color: str) -> bool:
    return (
        isinstance(color, str)
        and len(color) == 7
        and color[0] == "#"
        and all(c in "0123456789abcdefABCDEF" for c in color[1:])
    )


@dataclass(frozen=True)
class Stroke:
    """One brush, polyline or erase mark with a width in pixels: the unit of undo."""

    kind: str
    points: tuple[tuple[float, float], ...]
    width: float
    extra: dict = field(default_factory=dict, compare=False, repr=False)

    def __post_init__(self) -> None:
        if self.kind not in STROKE_KINDS:
            raise InputError(
                f"stroke kind must be one of {', '.join(STROKE_KINDS)}, got {self.kind!r}"
            )
        points = (
            np.asarray(self.points, dtype=np.float64).reshape(-1, 2)
            if len(self.points)
            else np.zeros((0, 2))
        )
        if len(points) == 0:
            raise InputError("a stroke needs at least one point")
        if not np.all(np.isfinite(points)):
            raise InputError("stroke points must be finite numbers")
        object.__setattr__(self, "points", tuple((float(x), float(y)) for x, y in points))
        width = float(self.width)
        if not np.isfinite(width) or width <= 0:
            raise InputError(
                f"stroke width must be a positive number of pixels, got {self.width!r}"
            )
        object.__setattr__(self, "width", width)

    def points_array(self) -> np.ndarray:
        return np.array(self.points, dtype=np.float64).reshape(-1, 2)

    def draw(self, canvas: np.ndarray, value: int) -> None:
        """Set every pixel within ``width / 2`` of the centre polyline to ``value`` (in place)."""
        radius = self.width / 2.0
        pts = self.points_array()
        if len(pts) > 1:  # a point repeated (a brush held still) draws nothing new
            pts = pts[np.r_[True, np.any(np.diff(pts, axis=0) != 0, axis=1)]]
        starts, ends = (pts[:-1], pts[1:]) if len(pts) > 1 else (pts, pts)
        h, w = canvas.shape[:2]
        lo, hi = np.array([-radius - 1.0, -radius - 1.0]), np.array([w + radius, h + radius])
        for p, q in zip(starts, ends, strict=True):
            clipped = _clip_segment(p, q, lo, hi)  # a point far outside costs nothing
            if clipped is None:
                continue
            p, q = clipped
            n = max(1, int(np.ceil(np.hypot(*(q - p)) / _PIECE_PX)))
            for k in range(n):  # long segments in short pieces keep each window small
                _draw_capsule(
                    canvas, p + (q - p) * (k / n), p + (q - p) * ((k + 1) / n), radius, value
                )

    def to_json(self) -> dict:
        return {
            "kind": self.kind,
            "points": [[x, y] for x, y in self.points],
            "width": self.width,
            **self.extra,
        }


@dataclass(frozen=True)
class LineInstance:
    """One annotated energy line: an id (its value in the instance mask) and its strokes in order.

    ``right_strokes`` mark the same line in the right rectified view (empty: left view only).
    """

    id: int
    strokes: tuple[Stroke, ...] = ()
    label: str = DEFAULT_LABEL
    color: str = ""
    extra: dict = field(default_factory=dict, compare=False, repr=False)
    right_strokes: tuple[Stroke, ...] = ()

    def __post_init__(self) -> None:
        if (
            isinstance(self.id, bool)
            or not isinstance(self.id, (int, np.integer))
            or not 1 <= self.id <= MAX_LINE_ID
        ):
            raise InputError(
                f"a line id must be a whole number in 1..{MAX_LINE_ID}, got {self.id!r}"
            )
        object.__setattr__(self, "id", int(self.id))
        object.__setattr__(self, "strokes", tuple(self.strokes))
        object.__setattr__(self, "right_strokes", tuple(self.right_strokes))
        if not self.color:
            object.__setattr__(self, "color", line_color(self.id))
        elif not _valid_color(self.color):
            raise InputError(f"a line colour must look like #rrggbb, got {self.color!r}")

    def mask(self, shape: tuple[int, int]) -> np.ndarray:
        """The line's pixels (bool ``shape``): its strokes drawn in order, erase strokes
        clearing."""
        return _strokes_mask(self.strokes, shape)

    def right_mask(self, shape: tuple[int, int]) -> np.ndarray:
        """The line's pixels in the right view (bool ``shape``), from :attr:`right_strokes`."""
        return _strokes_mask(self.right_strokes, shape)

    def to_json(self) -> dict:
        out = {
            "id": self.id,
            "label": self.label,
            "color": self.color,
            "strokes": [s.to_json() for s in self.strokes],
            **self.extra,
        }
        if self.right_strokes:
            out["right_strokes"] = [s.to_json() for s in self.right_strokes]
        return out


def _strokes_mask(strokes: Iterable[Stroke], shape: tuple[int, int]) -> np.ndarray:
    """Strokes drawn in order on a blank ``shape`` canvas, erase strokes clearing (bool)."""
    canvas = np.zeros(shape[:2], dtype=np.uint8)
    for stroke in strokes:
        stroke.draw(canvas, 0 if stroke.kind == "erase" else 1)
    return canvas.astype(bool)


@dataclass(frozen=True)
class Truth:
    """The energy lines annotated on one pair's ``view`` (the left, reference view)."""

    pair_id: str
    image_size: tuple[int, int]  # (width, height)
    lines: tuple[LineInstance, ...] = ()
    view: str = "left"
    extra: dict = field(default_factory=dict, compare=False, repr=False)

    def __post_init__(self) -> None:
        w, h = (int(v) for v in self.image_size)
        check_image_size(w, h, f"truth of {self.pair_id}")
        object.__setattr__(self, "image_size", (w, h))
        object.__setattr__(self, "lines", tuple(self.lines))
        ids = [line.id for line in self.lines]
        if len(set(ids)) != len(ids):
            raise InputError(f"truth of {self.pair_id}: line ids must be unique, got {ids}")
        if self.view not in ("left", "right"):
            raise InputError(f"truth view must be 'left' or 'right', got {self.view!r}")

    # ------------------------------------------------------------------ queries
    @property
    def shape(self) -> tuple[int, int]:
        """``(height, width)`` of the masks."""
        return (self.image_size[1], self.image_size[0])

    @property
    def line_ids(self) -> tuple[int, ...]:
        return tuple(line.id for line in self.lines)

    def line(self, line_id: int) -> LineInstance:
        for line in self.lines:
            if line.id == line_id:
                return line
        raise InputError(f"truth of {self.pair_id} has no line {line_id}")

    def next_line_id(self) -> int:
        return max(self.line_ids, default=0) + 1

    def line_masks(self) -> dict[int, np.ndarray]:
        """Each line's own pixels (bool), overlaps kept: the exact truth for scoring."""
        return {line.id: line.mask(self.shape) for line in self.lines}

    def instance_mask(self) -> np.ndarray:
        """16-bit instance ids (0 background); where lines overlap the later line wins."""
        out = np.zeros(self.shape, dtype=np.uint16)
        for line in self.lines:
            out[line.mask(self.shape)] = line.id
        return out

    # ------------------------------------------------------------------ edits (pure)
    def with_new_line(self, label: str = DEFAULT_LABEL, color: str = "") -> Truth:
        """A copy with one more, empty line (id :meth:`next_line_id`, last in :attr:`lines`)."""
        new = LineInstance(self.next_line_id(), (), label, color)
        return dataclasses.replace(self, lines=self.lines + (new,))

    def with_line(self, line: LineInstance) -> Truth:
        """A copy with ``line`` replacing the line of the same id, or appended."""
        if line.id in self.line_ids:
            return dataclasses.replace(
                self, lines=tuple(line if old.id == line.id else old for old in self.lines)
            )
        return dataclasses.replace(self, lines=self.lines + (line,))

    def with_stroke(self, line_id: int, stroke: Stroke) -> Truth:
        line = self.line(line_id)
        return self.with_line(dataclasses.replace(line, strokes=line.strokes + (stroke,)))

    def without_last_stroke(self, line_id: int) -> Truth:
        line = self.line(line_id)
        return self.with_line(dataclasses.replace(line, strokes=line.strokes[:-1]))

    def with_right_stroke(self, line_id: int, stroke: Stroke) -> Truth:
        """A copy with ``stroke`` added to the line's right-view strokes (stereo truth)."""
        line = self.line(line_id)
        return self.with_line(
            dataclasses.replace(line, right_strokes=line.right_strokes + (stroke,))
        )

    def with_right_strokes(self, line_id: int, strokes: Iterable[Stroke]) -> Truth:
        """A copy whose line ``line_id`` has exactly ``strokes`` in the right view (empty clears
        them)."""
        line = self.line(line_id)
        return self.with_line(dataclasses.replace(line, right_strokes=tuple(strokes)))

    @property
    def has_stereo(self) -> bool:
        """Whether any line is marked in the right view too."""
        return any(line.right_strokes for line in self.lines)

    def without_line(self, line_id: int) -> Truth:
        self.line(line_id)
        return dataclasses.replace(
            self, lines=tuple(kept for kept in self.lines if kept.id != line_id)
        )

    def with_line_properties(
        self, line_id: int, label: str | None = None, color: str | None = None
    ) -> Truth:
        line = self.line(line_id)
        return self.with_line(
            dataclasses.replace(
                line,
                label=line.label if label is None else label,
                color=line.color if color is None else color,
            )
        )

    def to_json(self) -> dict:
        return {
            "format": TRUTH_FORMAT,
            "version": TRUTH_VERSION,
            "pair": self.pair_id,
            "view": self.view,
            "image_size": list(self.image_size),
            "lines": [line.to_json() for line in self.lines],
            **self.extra,
        }


def tolerance_band(mask: np.ndarray, radius_px: int = DEFAULT_TOLERANCE_PX) -> np.ndarray:
    """The truth dilated by ``radius_px`` with a Euclidean disc (chapter 4: 5 px), as bool.

    ``mask`` is any array whose non-zero pixels are truth (bool or instance ids).
    """
    mask = np.asarray(mask) != 0
    radius = int(radius_px)
    if not 0 <= radius <= MAX_TOLERANCE_PX:
        raise InputError(
            f"the tolerance radius must lie in 0..{MAX_TOLERANCE_PX} px, got {radius_px!r}"
        )
    if radius == 0:
        return mask.copy()
    return cv2.dilate(mask.astype(np.uint8), disc_kernel(radius)).astype(bool)


def disc_kernel(radius: int) -> np.ndarray:
    """A Euclidean disc: every offset with ``dx^2 + dy^2 <= radius^2`` (uint8, side 2r+1)."""
    d = np.arange(-radius, radius + 1)
    return ((d[:, None] ** 2 + d[None, :] ** 2) <= radius * radius).astype(np.uint8)


def lines_from_instance_mask(mask: np.ndarray) -> list[tuple[int, np.ndarray]]:
    """``(id, bool mask)`` of every non-zero id of an instance mask, ids ascending."""
    mask = np.asarray(mask)
    return [(int(k), mask == k) for k in np.unique(mask) if k != 0]


# ---------------------------------------------------------------------- files
def mask_path(truth_path: str | Path) -> Path:
    """Where the derived instance mask of a truth file lives: ``<stem>_mask.png`` beside it."""
    truth_path = Path(truth_path)
    return truth_path.with_name(f"{truth_path.stem}_mask.png")


def save_truth(truth: Truth, path: str | Path) -> Path:
    """Write the strokes file atomically, then the derived 16-bit mask PNG beside it.

    A failed write raises :class:`InputError` and leaves the previous files intact.
    """
    path = Path(path)
    saving("truth", path, lambda: atomic_write_json(path, truth.to_json()))
    rebuild_mask(truth, path)
    return path


def rebuild_mask(truth: Truth, truth_path: str | Path) -> Path:
    """(Re)write the derived instance mask of ``truth`` beside its strokes file."""
    target = mask_path(truth_path)
    return saving("truth mask", target, lambda: atomic_write_image(target, truth.instance_mask()))


def read_mask(path: str | Path) -> np.ndarray:
    """Read an instance (16-bit) or binary (8-bit, any non-zero is 1) mask PNG as uint16 (H, W)."""
    image = read_image(path, "unchanged")
    if image.ndim == 3:
        image = image[..., :3].max(axis=2) if image.shape[2] >= 3 else image[..., 0]
    if image.dtype == np.uint8:
        return (image != 0).astype(np.uint16)
    if image.dtype != np.uint16:
        raise InputError(f"{path}: a mask must be an 8-bit or 16-bit image, got {image.dtype}")
    return image


def load_truth(path: str | Path) -> Truth:
    """Read a strokes file strictly; errors name the file, the field and the problem."""
    reader, doc = read_document(path, TRUTH_FORMAT, TRUTH_VERSION, "truth")
    return truth_from_json(reader, doc)


def truth_from_json(reader: StrictReader, doc: dict) -> Truth:
    pair = reader.get(doc, "pair", "", reader.nonempty_string)
    view = reader.get(doc, "view", "", reader.string, optional=True, default="left")
    if view not in ("left", "right"):
        raise reader.fail("view", f'must be "left" or "right", got {view!r}')
    size = reader.get(doc, "image_size", "", reader.array)
    if len(size) != 2:
        raise reader.fail("image_size", "must be [width, height]")
    w = reader.integer(size[0], "image_size[0]")
    h = reader.integer(size[1], "image_size[1]")
    try:
        check_image_size(w, h, "the truth's image")
    except InputError as exc:
        raise reader.fail("image_size", str(exc)) from None
    lines = []
    seen: set[int] = set()
    for i, item in enumerate(reader.get(doc, "lines", "", reader.array)):
        at = f"lines[{i}]"
        lines.append(_line_from_json(reader, item, at))
        if lines[-1].id in seen:
            raise reader.fail(f"{at}.id", f"line id {lines[-1].id} is used twice")
        seen.add(lines[-1].id)
    extra = extra_fields(doc, ("format", "version", "pair", "view", "image_size", "lines"))
    return Truth(pair, (w, h), tuple(lines), view, extra)


def _line_from_json(reader: StrictReader, item: Any, at: str) -> LineInstance:
    item = reader.obj(item, at)
    line_id = reader.get(item, "id", at, reader.integer)
    if not 1 <= line_id <= MAX_LINE_ID:
        raise reader.fail(f"{at}.id", f"must lie in 1..{MAX_LINE_ID}, got {line_id}")
    label = reader.get(item, "label", at, reader.string, optional=True, default=DEFAULT_LABEL)
    color = reader.get(item, "color", at, reader.string, optional=True, default="")
    if color and not _valid_color(color):
        raise reader.fail(f"{at}.color", f"must look like #rrggbb, got {color!r}")
    strokes = tuple(
        _stroke_from_json(reader, s, f"{at}.strokes[{j}]")
        for j, s in enumerate(reader.get(item, "strokes", at, reader.array))
    )
    right = reader.get(item, "right_strokes", at, reader.array, optional=True, default=[])
    right_strokes = tuple(
        _stroke_from_json(reader, s, f"{at}.right_strokes[{j}]") for j, s in enumerate(right)
    )
    return LineInstance(
        line_id,
        strokes,
        label,
        color,
        extra_fields(item, ("id", "label", "color", "strokes", "right_strokes")),
        right_strokes,
    )


def _stroke_from_json(reader: StrictReader, item: Any, at: str) -> Stroke:
    item = reader.obj(item, at)
    kind = reader.get(item, "kind", at, reader.string)
    if kind not in STROKE_KINDS:
        raise reader.fail(f"{at}.kind", f"must be one of {', '.join(STROKE_KINDS)}, got {kind!r}")
    raw = reader.get(item, "points", at, reader.array)
    if not raw:
        raise reader.fail(f"{at}.points", "a stroke needs at least one point")
    points = tuple(reader.point(p, f"{at}.points[{k}]") for k, p in enumerate(raw))
    width = reader.get(item, "width", at, reader.number)
    if width <= 0:
        raise reader.fail(f"{at}.width", f"must be a positive number of pixels, got {width!r}")
    return Stroke(kind, points, width, extra_fields(item, ("kind", "points", "width")))


def truth_from_masks(
    pair_id: str,
    masks: Iterable[tuple[int, np.ndarray]],
    image_size: tuple[int, int] | None = None,
    label: str = DEFAULT_LABEL,
) -> Truth:
    """Truth whose lines reproduce the given ``(id, bool mask)`` pixels exactly.

    Each line becomes 1-px ``polyline`` strokes, one per run of pixels along
    rows or along columns (whichever needs fewer strokes), so imported masks
    (PNG, polygons, .mat files) are kept pixel for pixel and stay editable.
    """
    masks = list(masks)
    if image_size is None:
        if not masks:
            raise InputError("truth_from_masks needs image_size when there are no lines")
        h, w = masks[0][1].shape[:2]
        image_size = (w, h)
    lines = [LineInstance(int(k), tuple(run_strokes(m)), label) for k, m in masks if np.any(m)]
    return Truth(pair_id, image_size, tuple(lines))


def run_strokes(mask: np.ndarray) -> list[Stroke]:
    """1-px polyline strokes covering exactly the pixels of ``mask``: its runs along rows or
    columns."""
    mask = np.asarray(mask, dtype=bool)
    row_runs = _runs(mask)
    col_runs = _runs(mask.T)
    if len(col_runs) < len(row_runs):
        return [
            Stroke("polyline", ((r, a), (r, b)) if a != b else ((r, a),), 1.0)
            for r, a, b in col_runs
        ]
    return [
        Stroke("polyline", ((a, r), (b, r)) if a != b else ((a, r),), 1.0) for r, a, b in row_runs
    ]


def _runs(mask: np.ndarray) -> list[tuple[int, int, int]]:
    """(row, first column, last column) of each horizontal run of True pixels."""
    padded = np.zeros((mask.shape[0], mask.shape[1] + 2), dtype=np.int8)
    padded[:, 1:-1] = mask
    change = np.diff(padded, axis=1)
    starts = np.argwhere(change == 1)
    ends = np.argwhere(change == -1)
    return [(int(r), int(a), int(b) - 1) for (r, a), (_, b) in zip(starts, ends, strict=True)]
