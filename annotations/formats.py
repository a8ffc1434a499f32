"""Import and export of ground truth: LabelMe JSON, mask PNGs, BSDS / PLD-UAV ``.mat``, COCO JSON.

- LabelMe JSON (version 5 layout): ``linestrip``/``line``/``point`` shapes are
  strokes whose width is the shape's ``"width"`` key (LabelMe keeps unknown
  keys; ``default_width`` when absent); ``polygon``, ``rectangle`` and
  ``mask`` shapes are filled regions. Shapes of one ``group_id`` form one line
  instance; a shape without a group is its own line. Points are pixel centres.
- Mask PNGs: 16-bit (or 8-bit multi-valued) images are instance ids; a binary
  image (one non-zero value) is split into instances by 8-connected components.
- BSDS ``.mat`` (PLD-UAV's ground truth): ``groundTruth{annotator}.Boundaries``,
  a 0/1 uint8 mask, split into instances by 8-connected components.

- COCO instance JSON (export of a whole project; import too): one annotation per line, its
  segmentation the outline polygons of the line's band (uncompressed RLE where it has a hole).

Regions import as exact 1-px run strokes (:func:`annotations.truth.truth_from_masks`),
so every import keeps its pixels exactly. Writers are atomic.
"""

from __future__ import annotations

import base64
import io
from pathlib import Path
from typing import Any

import cv2
import numpy as np
import scipy.io

from pipeline.errors import FileFormatError, InputError
from pipeline.fileio import (
    atomic_write_bytes,
    atomic_write_image,
    atomic_write_json,
    read_image,
    read_json,
)

from .records import StrictReader, saving
from .truth import DEFAULT_LABEL, LineInstance, Stroke, Truth, run_strokes, truth_from_masks

LABELME_VERSION = "5.5.0"
LABELME_STROKE_SHAPES = ("linestrip", "line", "point")
LABELME_REGION_SHAPES = ("polygon", "rectangle", "mask")
EXPORT_MODES = ("auto", "polygon")


def split_components(mask: np.ndarray) -> list[tuple[int, np.ndarray]]:
    """8-connected components of a binary mask as ``(id, bool mask)``, ids 1.. in label order."""
    n, labels = cv2.connectedComponents((np.asarray(mask) != 0).astype(np.uint8), connectivity=8)
    return [(k, labels == k) for k in range(1, n)]


# ---------------------------------------------------------------------- LabelMe
def import_labelme(
    path: str | Path, pair_id: str | None = None, default_width: float = 1.0
) -> Truth:
    """Read a LabelMe JSON file as truth (see the module notes); errors name the shape and field."""
    path = Path(path)
    doc = read_json(path, "LabelMe")
    reader = StrictReader(path)
    reader.obj(doc, "")
    width = reader.get(doc, "imageWidth", "", reader.integer)
    height = reader.get(doc, "imageHeight", "", reader.integer)
    if width < 1 or height < 1:
        raise reader.fail("imageWidth", f"the image size must be positive, got {width}x{height}")
    shape = (height, width)
    groups: dict[Any, list[tuple[str, Any]]] = {}
    labels: dict[Any, str] = {}
    for i, item in enumerate(reader.get(doc, "shapes", "", reader.array)):
        at = f"shapes[{i}]"
        item = reader.obj(item, at)
        label = (
            reader.get(item, "label", at, reader.string, optional=True, default=DEFAULT_LABEL)
            or DEFAULT_LABEL
        )
        kind = reader.get(item, "shape_type", at, reader.string, optional=True, default="polygon")
        group = reader.get(item, "group_id", at, reader.integer, optional=True)
        key = ("group", group) if group is not None else ("shape", i)
        groups.setdefault(key, []).append(
            _labelme_shape(reader, item, at, kind, shape, default_width)
        )
        labels.setdefault(key, label)
    explicit = [k[1] for k in groups if k[0] == "group"]
    keep_ids = all(1 <= g <= 65535 for g in explicit)
    next_id = max([g for g in explicit if keep_ids] + [0]) + 1
    lines = []
    for key, parts in groups.items():
        if key[0] == "group" and keep_ids:
            line_id = key[1]
        else:
            line_id, next_id = next_id, next_id + 1
        strokes: list[Stroke] = []
        for kind, value in parts:
            strokes.extend([value] if kind == "stroke" else run_strokes(value))
        lines.append(LineInstance(line_id, tuple(strokes), labels[key]))
    return Truth(
        pair_id or _stem_pair_id(doc.get("imagePath"), path), (width, height), tuple(lines)
    )


def _stem_pair_id(image_path: Any, path: Path) -> str:
    stem = Path(image_path).stem if isinstance(image_path, str) and image_path else path.stem
    return stem[:-5] if stem.endswith("_left") else stem


def _labelme_shape(
    reader: StrictReader,
    item: dict,
    at: str,
    kind: str,
    shape: tuple[int, int],
    default_width: float,
) -> tuple[str, Any]:
    known = LABELME_STROKE_SHAPES + LABELME_REGION_SHAPES
    if kind not in known:
        raise reader.fail(
            f"{at}.shape_type", f"{kind!r} is not supported (use one of {', '.join(known)})"
        )
    points = [
        reader.point(p, f"{at}.points[{k}]")
        for k, p in enumerate(reader.get(item, "points", at, reader.array))
    ]
    need = {"point": 1, "line": 2, "linestrip": 2, "polygon": 3, "rectangle": 2, "mask": 2}[kind]
    if len(points) < need or (kind in ("line", "rectangle", "mask") and len(points) != need):
        raise reader.fail(
            f"{at}.points",
            f"a {kind} needs {'exactly' if kind in ('line', 'rectangle', 'mask') else 'at least'} "
            f"{need} point(s), got {len(points)}",
        )
    if kind in LABELME_STROKE_SHAPES:
        width = reader.get(item, "width", at, reader.number, optional=True, default=default_width)
        if width <= 0:
            raise reader.fail(f"{at}.width", f"must be a positive number of pixels, got {width!r}")
        return "stroke", Stroke("polyline", tuple(points), width)
    region = np.zeros(shape, np.uint8)
    pts = np.round(np.array(points)).astype(np.int32)
    if kind == "polygon":
        cv2.fillPoly(region, [pts], 1)
        cv2.polylines(region, [pts], True, 1, 1)
    elif kind == "rectangle":
        cv2.rectangle(region, tuple(int(v) for v in pts[0]), tuple(int(v) for v in pts[1]), 1, -1)
    else:
        crop = _decode_mask(reader, reader.get(item, "mask", at, reader.string), f"{at}.mask")
        (x1, y1), (x2, y2) = (int(v) for v in pts[0]), (int(v) for v in pts[1])
        if not (0 <= x1 <= x2 < shape[1] and 0 <= y1 <= y2 < shape[0]):
            raise reader.fail(
                f"{at}.points",
                f"the mask box ({x1}, {y1})-({x2}, {y2}) must lie inside the "
                f"{shape[1]}x{shape[0]} image",
            )
        if crop.shape != (y2 - y1 + 1, x2 - x1 + 1):
            raise reader.fail(
                f"{at}.mask",
                f"the mask is {crop.shape[1]}x{crop.shape[0]} px, its box "
                f"{x2 - x1 + 1}x{y2 - y1 + 1} px",
            )
        region[y1 : y2 + 1, x1 : x2 + 1] = crop
    return "region", region.astype(bool)


def _decode_mask(reader: StrictReader, text: str, where: str) -> np.ndarray:
    try:
        data = np.frombuffer(base64.b64decode(text, validate=True), np.uint8)
    except ValueError:
        raise reader.fail(where, "is not base64 data") from None
    image = cv2.imdecode(data, cv2.IMREAD_UNCHANGED) if data.size else None
    if image is None:
        raise reader.fail(where, "is not an encoded PNG image")
    return (image if image.ndim == 2 else image[..., 0]) != 0


def _encode_mask(mask: np.ndarray) -> str:
    ok, buf = cv2.imencode(".png", mask.astype(np.uint8))
    if not ok:
        raise InputError("cannot encode a mask shape as PNG")
    return base64.b64encode(buf.tobytes()).decode("ascii")


def truth_to_labelme(truth: Truth, image_path: str | None = None, shapes: str = "auto") -> dict:
    """A LabelMe document of ``truth``.

    ``shapes="auto"``: a line drawn with brush/polyline strokes is written as
    its strokes (``linestrip`` or ``point`` shapes with a ``"width"``); a line
    with erase strokes or made of imported regions (only 1-px run strokes), and
    every line with ``shapes="polygon"``, as the outline polygons of its mask's
    8-connected components (a ``mask`` shape for a component with holes), so
    the pixels survive exactly.
    """
    if shapes not in EXPORT_MODES:
        raise InputError(
            f"LabelMe export mode must be one of {', '.join(EXPORT_MODES)}, got {shapes!r}"
        )
    out = []
    for line in truth.lines:
        if shapes == "auto" and _drawn_as_strokes(line):
            for s in line.strokes:
                out.append(
                    _shape(
                        line,
                        "point" if len(s.points) == 1 else "linestrip",
                        [[x, y] for x, y in s.points],
                        width=s.width,
                    )
                )
        else:
            out.extend(_region_shapes(line, line.mask(truth.shape)))
    return {
        "version": LABELME_VERSION,
        "flags": {},
        "shapes": out,
        "imagePath": image_path or f"{truth.pair_id}_left.png",
        "imageData": None,
        "imageHeight": truth.image_size[1],
        "imageWidth": truth.image_size[0],
    }


def _drawn_as_strokes(line: LineInstance) -> bool:
    if not line.strokes or any(s.kind == "erase" for s in line.strokes):
        return False
    return not all(s.width == 1.0 and len(s.points) <= 2 for s in line.strokes)


def _shape(line: LineInstance, kind: str, points: list, **extra) -> dict:
    return {
        "label": line.label,
        "points": points,
        "group_id": line.id,
        "description": "",
        "shape_type": kind,
        "flags": {},
        **extra,
    }


def _region_shapes(line: LineInstance, mask: np.ndarray) -> list[dict]:
    shapes = []
    for _, comp in split_components(mask):
        comp8 = comp.astype(np.uint8)
        polygon = None
        for approx in (cv2.CHAIN_APPROX_SIMPLE, cv2.CHAIN_APPROX_NONE):
            contours, _ = cv2.findContours(comp8, cv2.RETR_CCOMP, approx)
            if len(contours) != 1 or len(contours[0]) < 3:
                break
            check = np.zeros_like(comp8)
            cv2.fillPoly(check, [contours[0]], 1)
            cv2.polylines(check, [contours[0]], True, 1, 1)
            if np.array_equal(check, comp8):
                polygon = contours[0].reshape(-1, 2)
                break
        if polygon is not None:
            shapes.append(_shape(line, "polygon", polygon.astype(float).tolist()))
            continue
        ys, xs = np.nonzero(comp)
        x1, x2, y1, y2 = int(xs.min()), int(xs.max()), int(ys.min()), int(ys.max())
        shapes.append(
            _shape(
                line,
                "mask",
                [[float(x1), float(y1)], [float(x2), float(y2)]],
                mask=_encode_mask(comp[y1 : y2 + 1, x1 : x2 + 1]),
            )
        )
    return shapes


def export_labelme(
    truth: Truth, path: str | Path, image_path: str | None = None, shapes: str = "auto"
) -> Path:
    """Write :func:`truth_to_labelme` atomically."""
    path = Path(path)
    doc = truth_to_labelme(truth, image_path, shapes)
    return saving("LabelMe file", path, lambda: atomic_write_json(path, doc))


# ---------------------------------------------------------------------- mask PNGs
def masks_from_image(mask: np.ndarray, binary: bool | None = None) -> list[tuple[int, np.ndarray]]:
    """Instances of a mask image: ids, or 8-connected components when it is binary (auto when
    None)."""
    mask = np.asarray(mask)
    values = np.unique(mask[mask != 0])
    if binary is None:
        binary = len(values) <= 1 and mask.dtype == np.uint8
    if binary:
        return split_components(mask)
    return [(int(k), mask == k) for k in values]


def import_mask_png(
    path: str | Path, pair_id: str | None = None, binary: bool | None = None
) -> Truth:
    """Truth from a mask PNG: ids as instances; a binary PNG split by 8-connected components.

    ``binary=None`` decides from the image: 8-bit with a single non-zero value is binary.
    """
    path = Path(path)
    image = read_image(path, "unchanged")
    if image.ndim == 3:
        image = image[..., :3].max(axis=2)
    if image.dtype not in (np.uint8, np.uint16):
        raise FileFormatError(path, f"a mask must be an 8-bit or 16-bit image, got {image.dtype}")
    return _truth_from(pair_id or _mask_pair_id(path), masks_from_image(image, binary), image.shape)


def _mask_pair_id(path: Path) -> str:
    stem = path.stem
    for suffix in ("_mask", "_lines", "_truth"):
        if stem.endswith(suffix):
            return stem[: -len(suffix)]
    return stem


def _truth_from(pair_id: str, masks: list[tuple[int, np.ndarray]], shape: tuple[int, ...]) -> Truth:
    too_big = [k for k, _ in masks if k > 65535]
    if too_big:
        raise InputError(f"instance ids must be at most 65535, got {too_big[0]}")
    return truth_from_masks(pair_id, masks, (shape[1], shape[0]))


def export_mask_png(truth: Truth, path: str | Path, binary: bool = False) -> Path:
    """Write the instance mask (16-bit ids) or, with ``binary``, an 8-bit 0/255 mask, atomically."""
    path = Path(path)
    inst = truth.instance_mask()
    image = (inst != 0).astype(np.uint8) * 255 if binary else inst
    return saving("mask", path, lambda: atomic_write_image(path, image))


# ---------------------------------------------------------------------- BSDS / PLD-UAV .mat
def read_bsds_mat(path: str | Path, annotator: int = 0) -> np.ndarray:
    """The ``Boundaries`` mask (bool) of one annotator of a BSDS ground-truth ``.mat`` file."""
    path = Path(path)
    if not path.is_file():
        raise InputError(f"{path}: no such .mat file")
    try:
        doc = scipy.io.loadmat(str(path))
    except (
        ValueError,
        TypeError,
        OSError,
        IndexError,
        NotImplementedError,
        scipy.io.matlab.MatReadError,
    ) as exc:  # a text file named .mat, a short or damaged one
        raise FileFormatError(path, f"not a readable MATLAB .mat file ({exc})") from None
    if "groundTruth" not in doc:
        raise FileFormatError(
            path, "no groundTruth variable (not a BSDS ground-truth file)", "groundTruth"
        )
    cells = doc["groundTruth"]
    if cells.dtype != object or cells.size == 0:
        raise FileFormatError(path, "must be a cell array of structs", "groundTruth")
    if not 0 <= annotator < cells.size:
        raise FileFormatError(
            path, f"has {cells.size} annotator(s), asked for number {annotator + 1}", "groundTruth"
        )
    entry = cells.ravel()[annotator]
    if entry.dtype.names is None or "Boundaries" not in entry.dtype.names:
        raise FileFormatError(path, "has no Boundaries field", f"groundTruth{{{annotator + 1}}}")
    boundaries = np.asarray(entry["Boundaries"].ravel()[0])
    if boundaries.ndim != 2 or boundaries.size == 0 or boundaries.dtype.kind not in "uib":
        raise FileFormatError(
            path,
            f"must be a 2D 0/1 mask, got {boundaries.dtype} {boundaries.shape}",
            f"groundTruth{{{annotator + 1}}}.Boundaries",
        )
    return boundaries != 0


def import_bsds_mat(path: str | Path, pair_id: str | None = None, annotator: int = 0) -> Truth:
    """Truth from a BSDS/PLD-UAV ``.mat``: its boundary pixels, instances by 8-connected
    components."""
    path = Path(path)
    mask = read_bsds_mat(path, annotator)
    return _truth_from(pair_id or path.stem, split_components(mask), mask.shape)


def export_bsds_mat(truth: Truth, path: str | Path) -> Path:
    """Write the truth as a BSDS ground-truth ``.mat`` (one annotator, 0/1 uint8 Boundaries),
    atomically."""
    path = Path(path)
    cells = np.empty((1, 1), dtype=object)
    cells[0, 0] = {"Boundaries": (truth.instance_mask() != 0).astype(np.uint8)}
    buffer = io.BytesIO()
    scipy.io.savemat(buffer, {"groundTruth": cells})  # type: ignore[arg-type]  # file objects: see its docs
    return saving(".mat file", path, lambda: atomic_write_bytes(path, buffer.getvalue()))


def import_truth(path: str | Path, pair_id: str | None = None, default_width: float = 1.0) -> Truth:
    """Import by extension: ``.json`` (LabelMe), ``.png`` (mask), ``.mat`` (BSDS)."""
    suffix = Path(path).suffix.lower()
    if suffix == ".json":
        return import_labelme(path, pair_id, default_width)
    if suffix == ".png":
        return import_mask_png(path, pair_id)
    if suffix == ".mat":
        return import_bsds_mat(path, pair_id)
    raise InputError(
        f"{path}: cannot import truth from {suffix or 'a file without extension'} "
        "(use LabelMe .json, mask .png or BSDS .mat)"
    )


# ---------------------------------------------------------------------- COCO instance JSON
COCO_UPSAMPLE = 4
"""Outlines are traced on the mask enlarged this much, so a polygon runs 1 / (2 * COCO_UPSAMPLE) px
inside the pixel edges of its band: every point-in-polygon rasteriser gives back exactly the band's
pixels."""


def _coco_polygons(component: np.ndarray) -> list[list[float]] | None:
    """Outline polygons (COCO's pixel-edge coordinates) of one 8-connected component; None if it has
    holes."""
    s = COCO_UPSAMPLE
    big = cv2.resize(component.astype(np.uint8), None, fx=s, fy=s, interpolation=cv2.INTER_NEAREST)
    contours, hierarchy = cv2.findContours(big, cv2.RETR_CCOMP, cv2.CHAIN_APPROX_SIMPLE)
    if len(contours) != 1 or (hierarchy is not None and (hierarchy[0][:, 3] >= 0).any()):
        return None
    points = (contours[0].reshape(-1, 2).astype(np.float64) + 0.5) / s
    if len(points) < 3:
        return None
    return [[round(float(v), 4) for v in points.ravel()]]


def _rle_counts(mask: np.ndarray) -> list[int]:
    """COCO's uncompressed RLE: run lengths in column-major order, starting with a run of zeros."""
    flat = np.asarray(mask, bool).ravel(order="F").astype(np.int8)
    edges = np.concatenate([[0], np.flatnonzero(np.diff(flat)) + 1, [flat.size]])
    counts = np.diff(edges).tolist()
    return ([0] if flat.size and flat[0] else []) + [int(c) for c in counts]


def truths_to_coco(items, categories: tuple[str, ...] | None = None) -> dict:
    """A COCO instance-segmentation document of ``items`` (``(Truth, image file name)`` pairs).

    Each line is one annotation whose segmentation is the outline polygons of its band (its mask:
    the strokes drawn with their widths), or uncompressed RLE where a component has a hole;
    ``attributes.line_id`` keeps the line's id. Categories are the lines' labels.
    """
    items = list(items)
    labels = list(categories or sorted({line.label for truth, _ in items for line in truth.lines}))
    category = {label: k + 1 for k, label in enumerate(labels)}
    images: list[dict[str, Any]] = []
    annotations: list[dict[str, Any]] = []
    for image_id, (truth, file_name) in enumerate(items, start=1):
        w, h = truth.image_size
        images.append({"id": image_id, "file_name": file_name, "width": w, "height": h})
        for line in truth.lines:
            mask = line.mask(truth.shape)
            if not mask.any():
                continue
            polygons: list | None = None
            outlines: list = []
            for _, comp in split_components(mask):
                outline = _coco_polygons(comp)
                if outline is None:
                    break
                outlines.extend(outline)
            else:
                polygons = outlines
            ys, xs = np.nonzero(mask)
            x0, y0 = int(xs.min()), int(ys.min())
            annotations.append(
                {
                    "id": len(annotations) + 1,
                    "image_id": image_id,
                    "category_id": category[line.label],
                    "segmentation": polygons
                    if polygons is not None
                    else {"size": [h, w], "counts": _rle_counts(mask)},
                    "area": int(mask.sum()),
                    "bbox": [x0, y0, int(xs.max()) - x0 + 1, int(ys.max()) - y0 + 1],
                    "iscrowd": 0,
                    "attributes": {"line_id": line.id, "color": line.color},
                }
            )
    return {
        "info": {"description": "Catenary energy line truth", "version": "1.0"},
        "licenses": [],
        "images": images,
        "annotations": annotations,
        "categories": [
            {"id": k, "name": label, "supercategory": "energy line"}
            for label, k in category.items()
        ],
    }


def export_coco(items, path: str | Path) -> Path:
    """Write :func:`truths_to_coco` atomically."""
    path = Path(path)
    doc = truths_to_coco(items)
    return saving("COCO file", path, lambda: atomic_write_json(path, doc))


def _polygon_mask(polygon: list[float], shape: tuple[int, int]) -> np.ndarray:
    """Pixels whose centres lie inside ``polygon`` (pixel-edge coordinates; even-odd rule)."""
    pts = np.asarray(polygon, np.float64).reshape(-1, 2)
    h, w = shape
    x0, y0 = max(int(np.floor(pts[:, 0].min())), 0), max(int(np.floor(pts[:, 1].min())), 0)
    x1, y1 = min(int(np.ceil(pts[:, 0].max())), w), min(int(np.ceil(pts[:, 1].max())), h)
    out = np.zeros(shape, bool)
    if x1 <= x0 or y1 <= y0:
        return out
    cx, cy = np.meshgrid(np.arange(x0, x1) + 0.5, np.arange(y0, y1) + 0.5)
    inside = np.zeros(cx.shape, bool)
    a, b = pts, np.roll(pts, -1, axis=0)
    for (ax, ay), (bx, by) in zip(a, b, strict=True):
        crosses = (ay > cy) != (by > cy)
        with np.errstate(divide="ignore", invalid="ignore"):
            x_at = ax + (cy - ay) * (bx - ax) / (by - ay)
        inside ^= crosses & (cx < x_at)
    out[y0:y1, x0:x1] = inside
    return out


def _rle_mask(counts: list[int], shape: tuple[int, int]) -> np.ndarray:
    values = np.zeros(len(counts), bool)
    values[1::2] = True
    flat = np.repeat(values, np.asarray(counts, np.int64))
    if flat.size != shape[0] * shape[1]:
        raise InputError(
            f"the RLE counts cover {flat.size} pixels, the image has {shape[0] * shape[1]}"
        )
    return flat.reshape(shape, order="F")


def import_coco(path: str | Path) -> dict[str, Truth]:
    """Truth per image of a COCO instance JSON (polygons or uncompressed RLE), keyed by pair id
    (the file name's stem without ``_left``); lines keep ``attributes.line_id`` when it is
    unique."""
    path = Path(path)
    doc = read_json(path, "COCO")
    reader = StrictReader(path)
    reader.obj(doc, "")
    names = {}
    for c in reader.get(doc, "categories", "", reader.array, optional=True, default=[]):
        c = reader.obj(c, "categories[]")
        names[reader.get(c, "id", "categories[]", reader.integer)] = reader.get(
            c, "name", "categories[]", reader.string
        )
    images = {}
    for i, item in enumerate(reader.get(doc, "images", "", reader.array)):
        at = f"images[{i}]"
        item = reader.obj(item, at)
        images[reader.get(item, "id", at, reader.integer)] = (
            reader.get(item, "file_name", at, reader.nonempty_string),
            (
                reader.get(item, "height", at, reader.integer),
                reader.get(item, "width", at, reader.integer),
            ),
        )
    lines: dict[int, list[tuple[int | None, str, np.ndarray]]] = {k: [] for k in images}
    for i, item in enumerate(reader.get(doc, "annotations", "", reader.array)):
        at = f"annotations[{i}]"
        item = reader.obj(item, at)
        image_id = reader.get(item, "image_id", at, reader.integer)
        if image_id not in images:
            raise reader.fail(f"{at}.image_id", f"no image has id {image_id}")
        shape = images[image_id][1]
        seg = item.get("segmentation")
        if isinstance(seg, list):
            mask = np.zeros(shape, bool)
            for k, polygon in enumerate(seg):
                if not isinstance(polygon, list) or len(polygon) < 6 or len(polygon) % 2:
                    raise reader.fail(
                        f"{at}.segmentation[{k}]", "a polygon needs x, y pairs of at least 3 points"
                    )
                mask |= _polygon_mask(
                    [reader.number(v, f"{at}.segmentation[{k}]") for v in polygon], shape
                )
        elif isinstance(seg, dict) and isinstance(seg.get("counts"), list):
            mask = _rle_mask(
                [reader.integer(v, f"{at}.segmentation.counts") for v in seg["counts"]], shape
            )
        else:
            raise reader.fail(
                f"{at}.segmentation", "must be polygons or uncompressed RLE ({'counts': [...]})"
            )
        attributes = item.get("attributes")
        if not isinstance(attributes, dict):
            attributes = {}
        line_id = attributes.get("line_id")
        category = names.get(item.get("category_id"), DEFAULT_LABEL)
        lines[image_id].append((line_id if isinstance(line_id, int) else None, category, mask))
    out = {}
    for image_id, (file_name, shape) in images.items():
        found = lines[image_id]
        ids = [k for k, _, _ in found if isinstance(k, int)]
        keep = (
            len(ids) == len(found)
            and all(1 <= k <= 65535 for k in ids)
            and len(set(ids)) == len(ids)
        )
        instances = [
            LineInstance(ids[n] if keep else n + 1, tuple(run_strokes(mask)), label)
            for n, (_, label, mask) in enumerate(found)
            if mask.any()
        ]
        pair_id = _stem_pair_id(file_name, path)
        out[pair_id] = Truth(pair_id, (shape[1], shape[0]), tuple(instances))
    return out
