"""Overlay images of every stage, drawn only from the stage result objects (pure numpy/cv2, RGB
uint8).

The CLI writes them as PNGs, the report embeds them and the GUI can show the
same pictures, so all three draw the same things. Colours: kept is green,
removed red, edges yellow, cut points magenta; depth uses the TURBO colour
map with the nearest points red (Figure 100).
"""

from __future__ import annotations

import cv2
import numpy as np

from .lines import draw_line_region, line_region

KEPT_RGB = (60, 220, 90)
REMOVED_RGB = (240, 60, 60)
EDGE_RGB = (255, 230, 40)
CUT_RGB = (255, 64, 255)
INVALID_RGB = (90, 90, 90)
TEXT_RGB = (255, 255, 255)
FLAGGED_RGB = (255, 165, 0)
COLOUR_BAR_WIDTH = 110


def dimmed(rgb: np.ndarray, amount: float = 0.55) -> np.ndarray:
    """A darker grey copy of the image, so coloured overlays stand out."""
    grey = cv2.cvtColor(np.asarray(rgb, np.uint8), cv2.COLOR_RGB2GRAY)
    return cv2.cvtColor((grey * amount).astype(np.uint8), cv2.COLOR_GRAY2RGB)


def label_colours(n: int, seed: int = 7) -> np.ndarray:
    """``n + 1`` distinct bright colours (row 0 black, for the background)."""
    rng = np.random.default_rng(seed)
    hsv = np.stack(
        [rng.integers(0, 180, n + 1), np.full(n + 1, 220), rng.integers(170, 256, n + 1)], axis=1
    )
    colours = cv2.cvtColor(hsv.astype(np.uint8)[None], cv2.COLOR_HSV2RGB)[0]
    colours[0] = 0
    return colours


def paint(canvas: np.ndarray, mask: np.ndarray, colour, alpha: float = 1.0) -> np.ndarray:
    """Blend ``colour`` into ``canvas`` where ``mask`` (in place; returns it)."""
    if alpha >= 1.0:
        canvas[mask] = colour
    else:
        canvas[mask] = (canvas[mask] * (1 - alpha) + np.asarray(colour) * alpha).astype(np.uint8)
    return canvas


def put_text(
    canvas: np.ndarray, text: str, origin=(8, 22), scale: float = 0.55, colour=TEXT_RGB
) -> np.ndarray:
    """Text on a dark box, readable on any background (in place)."""
    (w, h), baseline = cv2.getTextSize(text, cv2.FONT_HERSHEY_SIMPLEX, scale, 1)
    x, y = origin
    y0, y1 = max(y - h - 3, 0), min(y + baseline + 1, canvas.shape[0])
    x0, x1 = max(x - 3, 0), min(x + w + 3, canvas.shape[1])
    canvas[y0:y1, x0:x1] = (canvas[y0:y1, x0:x1] * 0.35).astype(np.uint8)
    cv2.putText(canvas, text, origin, cv2.FONT_HERSHEY_SIMPLEX, scale, colour, 1, cv2.LINE_AA)
    return canvas


def colormap(values: np.ndarray, lo: float, hi: float, reverse: bool = False) -> np.ndarray:
    """TURBO colours (RGB uint8, shape ``values.shape + (3,)``) for ``values`` scaled from ``lo`` to
    ``hi``."""
    values = np.asarray(values, np.float64)
    span = hi - lo if hi > lo else 1.0
    t = np.clip((values - lo) / span, 0.0, 1.0)
    if reverse:
        t = 1.0 - t
    index = np.nan_to_num(t * 255.0, nan=0.0).astype(np.uint8)
    lut = cv2.applyColorMap(np.arange(256, dtype=np.uint8)[:, None], cv2.COLORMAP_TURBO)[:, 0, ::-1]
    return lut[index]


def with_colour_bar(
    image: np.ndarray,
    lo: float,
    hi: float,
    title: str,
    reverse: bool = False,
    ticks: int = 5,
    fmt: str = "{:.3g}",
) -> np.ndarray:
    """``image`` with a vertical colour bar on its right: ``lo`` at the top, ``hi`` at the
    bottom."""
    h = image.shape[0]
    bar = np.full((h, COLOUR_BAR_WIDTH, 3), 30, np.uint8)
    top, bottom = 34, max(h - 12, 40)
    values = np.linspace(lo, hi, max(bottom - top, 2))
    bar[top : top + len(values), 10:34] = colormap(values, lo, hi, reverse)[:, None, :]
    scale = 0.45 if h >= 200 else 0.35
    put_text(bar, title, (4, 20), scale)
    for k in range(ticks):
        y = int(round(top + k * (len(values) - 1) / max(ticks - 1, 1)))
        value = lo + (hi - lo) * k / max(ticks - 1, 1)
        cv2.line(bar, (34, y), (40, y), TEXT_RGB, 1)
        put_text(bar, fmt.format(value), (43, y + 5), scale)
    return np.hstack([np.asarray(image, np.uint8), bar])


# --------------------------------------------------------------------------- stages
def preprocessing_overlay(preprocessed) -> np.ndarray:
    """The enhanced lightness G of the left view (3.2.1.6), stretched to 0..255."""
    g = np.asarray(preprocessed.left_enhanced, np.float32)
    lo, hi = np.percentile(g, [0.5, 99.5]) if g.size else (0.0, 1.0)
    grey = np.clip((g - lo) / max(hi - lo, 1e-6) * 255.0, 0, 255).astype(np.uint8)
    return put_text(cv2.cvtColor(grey, cv2.COLOR_GRAY2RGB), "pre-processing: enhanced lightness G")


def edges_overlay(rgb: np.ndarray, features) -> np.ndarray:
    """Canny's edges (3.2.2): kept in yellow, components under MinCCSize in red."""
    out = dimmed(rgb)
    paint(out, np.asarray(features.edge_map_initial, bool), (150, 140, 60))
    paint(out, np.asarray(features.removed_small_initial, bool), REMOVED_RGB)
    paint(out, np.asarray(features.edge_map, bool), EDGE_RGB)
    return put_text(
        out,
        f"edges: thresholds {features.threshold_low:.3g}/{features.threshold_high:.3g}, "
        f"yellow kept, red under MinCCSize",
    )


def components_overlay(rgb: np.ndarray, features) -> np.ndarray:
    """The final components in distinct colours and the direction-cut points (magenta)."""
    out = dimmed(rgb)
    labels = np.asarray(features.labels)
    colours = label_colours(int(labels.max(initial=0)))
    mask = labels > 0
    out[mask] = colours[labels[mask]]
    cuts = np.zeros_like(labels, np.uint8)
    xy = np.asarray(features.cut_points, np.int64).reshape(-1, 2)
    inside = (
        (xy[:, 0] >= 0) & (xy[:, 0] < cuts.shape[1]) & (xy[:, 1] >= 0) & (xy[:, 1] < cuts.shape[0])
    )
    cuts[xy[inside, 1], xy[inside, 0]] = 1
    paint(out, cv2.dilate(cuts, np.ones((3, 3), np.uint8)) > 0, CUT_RGB)
    return put_text(
        out, f"components: {int(labels.max(initial=0))}, cut points: {len(features.cut_points)}"
    )


def lines_overlay(
    rgb: np.ndarray, kept, removed=(), rejections=(), title: str = "", distinct: bool = False
) -> np.ndarray:
    """Lines filled between their borders: ``kept`` green (or one colour each), ``removed`` red.

    ``rejections`` with pixels (components that never became candidates) are drawn red too.
    """
    out = dimmed(rgb)
    shape = out.shape[:2]
    for r in rejections:
        px = np.asarray(r.pixels).reshape(-1, 2)
        inside = (px[:, 0] >= 0) & (px[:, 0] < shape[1]) & (px[:, 1] >= 0) & (px[:, 1] < shape[0])
        out[px[inside, 1], px[inside, 0]] = (150, 50, 50)
    region = np.zeros(shape, np.uint16)
    for k, line in enumerate(removed, start=1):
        draw_line_region(region, line, k)
    paint(out, region > 0, REMOVED_RGB)
    colours = label_colours(len(kept))
    for k, line in enumerate(kept, start=1):
        top, left, mask = line_region(line, shape)  # the line's box, not the whole image
        box = out[top : top + mask.shape[0], left : left + mask.shape[1]]
        paint(box, mask, tuple(int(c) for c in colours[k]) if distinct else KEPT_RGB)
    return put_text(out, title or f"{len(kept)} kept, {len(removed)} removed")


LINK_RGB = (255, 230, 40)
GAP_NEARER_RGB = (40, 220, 255)
CATHETER_RGB = (255, 150, 30)


def _points(out: np.ndarray, xy: np.ndarray, colour, radius: int = 1) -> None:
    for x, y in np.round(np.asarray(xy, np.float64).reshape(-1, 2)).astype(int):
        cv2.circle(out, (int(x), int(y)), radius, colour, -1)


def merging_overlay(rgb: np.ndarray, merging) -> np.ndarray:
    """3.2.6: merged lines one colour each, the links between joined ends yellow (Figure 91).

    Gap centre points are green where the gap's disparity was as expected, cyan
    where it was nearer (an occluder in front of the line).
    """
    out = lines_overlay(rgb, merging.lines, distinct=True)
    for record in getattr(merging, "records", ()):
        for x1, y1, x2, y2 in record.links:
            cv2.line(
                out, (int(round(x1)), int(round(y1))), (int(round(x2)), int(round(y2))), LINK_RGB, 2
            )
        nearer = record.gap_disparity > record.expected_disparity + 0.5
        _points(out, record.gap_points, GAP_NEARER_RGB if nearer else KEPT_RGB)
    return put_text(
        out,
        f"merging: {len(merging.lines)} lines, {len(merging.merges)} merges "
        "(links yellow, gap cyan where an occluder is nearer)",
    )


def growing_overlay(rgb: np.ndarray, growing) -> np.ndarray:
    """3.2.7: lines one colour each, the grown parts white, the accepted catheter predictions
    orange."""
    out = lines_overlay(rgb, growing.lines, distinct=True)
    for record in getattr(growing, "records", ()):
        for x1, y1, x2, y2 in record.added_pairs:
            cv2.line(
                out, (int(round(x1)), int(round(y1))), (int(round(x2)), int(round(y2))), TEXT_RGB, 1
            )
        _points(out, record.catheter_points, CATHETER_RGB)
    total = sum(px for _, px in growing.grown_px)
    return put_text(
        out,
        f"growing: {len(growing.lines)} lines, {total:.0f} px grown "
        "(grown parts white, catheter orange)",
    )


def disparity_overlay(depth) -> np.ndarray:
    """The dense disparity map (3.2.4; ``depth.dense``, what is exported) in colour (0..max
    disparity), pixels failing the left-right check grey; the title names its matcher and the
    one the lines' depth comes from."""
    dense = depth.dense
    d = np.asarray(dense.disparity, np.float64)
    out = colormap(d, 0.0, float(max(depth.max_disparity, 1)))
    invalid = ~np.asarray(dense.valid) | ~np.isfinite(d)
    paint(out, invalid, INVALID_RGB, 0.7)
    put_text(
        out,
        f"dense disparity ({dense.matcher}; lines' depth: {depth.matcher}), "
        f"grey: failed the left-right check ({invalid.mean():.0%})",
    )
    return with_colour_bar(out, 0.0, float(depth.max_disparity), "px")


def filtering_overlay(rgb: np.ndarray, filtering_3d) -> np.ndarray:
    """3.2.5: kept candidates green, removed red."""
    return lines_overlay(
        rgb,
        filtering_3d.kept,
        filtering_3d.removed,
        title=f"3D filtering: {len(filtering_3d.kept)} kept, {len(filtering_3d.removed)} removed",
    )


def depth_range_m(lines) -> tuple[float, float]:
    """The colour range of depths (m): 2nd to 98th percentile of the lines' points, (0, 1) when
    there is none.

    Percentiles keep a few wrong disparities from flattening every colour.
    """
    values = [np.asarray(line.depth_m, np.float64) for line in lines]
    finite = np.concatenate([v[np.isfinite(v)] for v in values]) if values else np.zeros(0)
    if not finite.size:
        return 0.0, 1.0
    lo, hi = (float(v) for v in np.percentile(finite, [2.0, 98.0]))
    if hi - lo < 0.01:
        lo, hi = lo - 0.05, hi + 0.05
    return lo, hi


def _depth_label(canvas: np.ndarray, line, placed: list) -> None:
    """Write ``line.label()`` beside the line's centre point nearest to the camera (in place).

    ``placed`` holds the boxes of earlier labels: a label that would cover
    one moves down below it.
    """
    if not len(line.centre):
        return
    distance = np.linalg.norm(np.asarray(line.xyz_m, np.float64), axis=1)
    k = int(np.nanargmin(distance)) if np.isfinite(distance).any() else len(line.centre) // 2
    x, y = np.asarray(line.centre[k], np.float64)
    h, w = canvas.shape[:2]
    text = line.label()
    (tw, th), _ = cv2.getTextSize(text, cv2.FONT_HERSHEY_SIMPLEX, 0.5, 1)
    x0, y0 = int(np.clip(x + 8, 4, max(w - tw - 6, 4))), int(np.clip(y - 8, th + 4, h - 6))
    for _ in range(len(placed)):
        hit = [
            b for b in placed if x0 < b[2] and b[0] < x0 + tw and y0 - th < b[3] and b[1] < y0 + 4
        ]
        if not hit:
            break
        y0 = min(max(b[3] for b in hit) + th + 6, h - 6)
    placed.append((x0, y0 - th, x0 + tw, y0 + 4))
    put_text(canvas, text, (x0, y0), 0.5, FLAGGED_RGB if line.flags else TEXT_RGB)


def depth_overlay(
    rgb: np.ndarray, lines, depth_range: tuple[float, float] | None = None
) -> np.ndarray:
    """Figure 100: each final line coloured by the depth of its points over the left view, colour
    bar in metres.

    ``lines`` are :class:`pipeline.outputs.EnergyLine`; each pair of border
    pixels is drawn in the colour of its centre point's depth (nearest red).
    Each line is labelled at its nearest point with its nearest distance and
    95 % half-width (``"2.31 m +- 0.08"``), or its range with a "?" in
    orange when its depth is flagged unreliable (:mod:`pipeline.line_model`).
    """
    out = dimmed(rgb, 0.7)
    lo, hi = depth_range or depth_range_m(lines)
    for line in lines:
        colours = colormap(line.depth_m, lo, hi, reverse=True)
        missing = ~np.isfinite(np.asarray(line.depth_m, np.float64))
        for (x1, y1, x2, y2), colour, gap in zip(line.pairs, colours, missing, strict=True):
            c = INVALID_RGB if gap else tuple(int(v) for v in colour)
            cv2.line(out, (int(round(x1)), int(round(y1))), (int(round(x2)), int(round(y2))), c, 2)
    placed: list[tuple[int, int, int, int]] = []
    for line in lines:
        _depth_label(out, line, placed)
    text = (
        f"{len(lines)} energy line(s), depth {lo:.2f}..{hi:.2f} m" if lines else "no energy lines"
    )
    put_text(out, text)
    return with_colour_bar(out, lo, hi, "depth (m)", reverse=True, fmt="{:.2f}")


def verification_overlay(
    rgb: np.ndarray, verification, threshold: float | None = None
) -> np.ndarray:
    """Verification: every candidate coloured by its score (0 blue .. 1 red), removed ones (under
    ``threshold``, the stage's own by default) thin, kept ones thick, with the colour bar."""
    out = dimmed(rgb)
    threshold = verification.threshold if threshold is None else threshold
    candidates = tuple(verification.kept) + tuple(verification.removed)
    score = dict(zip(verification.ids.tolist(), verification.scores.tolist(), strict=True))
    for line in sorted(candidates, key=lambda c: score.get(c.id, 0.0)):
        s = score.get(line.id, 1.0)
        colour = tuple(int(v) for v in colormap(np.array([s]), 0.0, 1.0)[0])
        width = 3 if s >= threshold or not verification.enabled else 1
        cv2.polylines(out, [np.round(line.centre).astype(np.int32)], False, colour, width)
    kept = (
        int(np.count_nonzero(verification.scores >= threshold))
        if verification.enabled
        else len(candidates)
    )
    put_text(
        out, f"{verification.stage}: {kept} of {len(candidates)} kept at score >= {threshold:.2f}"
    )
    return with_colour_bar(out, 0.0, 1.0, "score")
