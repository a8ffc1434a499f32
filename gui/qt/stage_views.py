"""What the Pipeline pane shows for each stage: the shared stage pictures plus legends and hover
texts.

The pictures are :mod:`pipeline.overlays`' (the same the CLI writes and the
report embeds), drawn from the stage result objects; here they become one
overlay layer over the pair (the opacity slider blends them with the
photo), with a legend, a colour bar where the picture has one, and a hover
text read from the same result objects: the test a candidate failed with
its measured value and limit, the disparity and window under the cursor, a
line's depth. Hover lookups use an index image (:class:`HoverIndex`).
"""

from __future__ import annotations

import html
import math
import types
from collections.abc import Callable
from dataclasses import dataclass, field

import numpy as np

from pipeline import overlays
from pipeline.depth import world_points
from pipeline.lines import LineCandidate, Rejection, lines_to_instance_mask

from .image_view import ImagePanel

STAGE_LAYER = "stage"
GROWN_LAYER = "grown"


@dataclass
class Shown:
    """What a stage view put on the panels."""

    legend: str
    colour_bar: tuple[np.ndarray, float, float, str] | None = (
        None  # colours (N, 3) low to high, lo, hi, title
    )
    hover: Callable[[str, float, float], str] = field(default=lambda view, x, y: "")


class HoverIndex:
    """An int32 image of 1-based indices into ``texts``; a lookup takes the nearest entry within a
    radius."""

    def __init__(self, shape: tuple[int, int]):
        self.index = np.zeros(shape, np.int32)
        self.texts: list[str] = []

    def add_pixels(self, pixels_xy: np.ndarray, text: str) -> None:
        pixels_xy = np.asarray(pixels_xy).reshape(-1, 2)
        if not len(pixels_xy):
            return
        self.texts.append(text)
        h, w = self.index.shape
        xs, ys = pixels_xy[:, 0].astype(int), pixels_xy[:, 1].astype(int)
        inside = (xs >= 0) & (xs < w) & (ys >= 0) & (ys < h)
        self.index[ys[inside], xs[inside]] = len(self.texts)

    def add_mask(self, mask: np.ndarray, text: str) -> None:
        self.texts.append(text)
        self.index[mask] = len(self.texts)

    def lookup(self, x: float, y: float, radius: int = 3) -> str:
        h, w = self.index.shape
        xi, yi = int(round(x)), int(round(y))
        if not (0 <= xi < w and 0 <= yi < h):
            return ""
        y0, x0 = max(yi - radius, 0), max(xi - radius, 0)
        crop = self.index[y0 : yi + radius + 1, x0 : xi + radius + 1]
        ys, xs = np.nonzero(crop)
        if not len(ys):
            return ""
        k = np.argmin((ys + y0 - yi) ** 2 + (xs + x0 - xi) ** 2)
        return self.texts[int(crop[ys[k], xs[k]]) - 1]


def _fmt(value) -> str:
    return (
        "n/a"
        if value is None or (isinstance(value, float) and math.isnan(value))
        else f"{value:.4g}"
    )


def rejection_text(r: Rejection) -> str:
    detail = f"<br>{html.escape(r.detail)}" if r.detail else ""
    return (
        f"<b>Removed: {html.escape(r.subject)} {r.subject_id}</b> by {html.escape(r.stage)}<br>"
        f"test: {html.escape(r.test)}<br>measured {_fmt(r.measured)}, limit {_fmt(r.limit)}{detail}"
    )


def candidate_text(line: LineCandidate, title: str = "Candidate") -> str:
    thick = float(np.median(line.thickness_px)) if len(line.thickness_px) else float("nan")
    sources = (
        ""
        if tuple(line.source_ids) == (line.id,)
        else f"<br>made of 2D candidates {', '.join(map(str, line.source_ids))}"
    )
    return (
        f"<b>{title} {line.id}</b>: length {line.length_px:.0f} px, "
        f"median thickness {_fmt(thick)} px, border fit MSE "
        f"{_fmt(line.fit1.mse)} / {_fmt(line.fit2.mse)} px²{sources}"
    )


def _layer(panel: ImagePanel, picture: np.ndarray) -> None:
    """A stage picture (RGB, maybe wider than the image because of a colour bar) as the stage
    layer."""
    h, w = panel.shape
    rgb = np.asarray(picture, np.uint8)[:h, :w]
    rgba = np.concatenate([rgb, np.full((h, w, 1), 255, np.uint8)], axis=2)
    panel.set_raster(STAGE_LAYER, rgba, z=10, tiled=False)


def _bar(lo: float, hi: float, reverse: bool = False) -> np.ndarray:
    return overlays.colormap(np.linspace(lo, hi, 256), lo, hi, reverse)


def _pixel(image: np.ndarray, x: float, y: float):
    xi, yi = int(round(x)), int(round(y))
    if 0 <= yi < image.shape[0] and 0 <= xi < image.shape[1]:
        return yi, xi
    return None


# ---------------------------------------------------------------------- the views
class StageView:
    """One entry of the stage selector; :meth:`show` draws it on the panels from the result."""

    title = ""
    short = ""  # its name in the stage selector
    stage = ""  # its key in PipelineResult.timings

    def show(self, left: ImagePanel, right: ImagePanel, result) -> Shown:
        raise NotImplementedError

    def show_record(self, left: ImagePanel, rgb: np.ndarray, record) -> Shown | None:
        """Draw from a stored run record (:class:`annotations.metrics.PairRun`); None: not stored
        there."""
        return None


class PreprocessingView(StageView):
    title, short, stage = (
        "Pre-processing: enhanced lightness G",
        "Pre-processing: enhanced G",
        "pre-processing",
    )

    def show(self, left, right, result):
        pre = result.preprocessing
        _layer(left, overlays.preprocessing_overlay(pre))
        g = np.asarray(pre.left_enhanced)

        def hover(view, x, y):
            at = _pixel(g, x, y) if view == "left" else None
            return (
                f"G = {float(g[at]):.1f} (L* = {float(pre.left_lightness[at]):.1f})"
                if (at and pre.left_lightness is not None)
                else (f"G = {float(g[at]):.1f}" if at else "")
            )

        return Shown(
            "The enhanced lightness G of the left view (eq. 28-30, gains A and B), "
            "stretched for display: energy lines should stand out from the sky.",
            hover=hover,
        )


class EdgesView(StageView):
    title, short, stage = (
        "Feature extraction: edges and thresholds",
        "Features: edges, thresholds",
        "feature extraction",
    )

    def show(self, left, right, result):
        f = result.features
        _layer(left, overlays.edges_overlay(result.preprocessing.left_rgb, f))
        magnitude = np.asarray(f.gradient_magnitude)

        def hover(view, x, y):
            at = _pixel(magnitude, x, y) if view == "left" else None
            if not at:
                return ""
            m = float(magnitude[at])
            where = (
                "above the high threshold"
                if m >= f.threshold_high
                else "between the thresholds"
                if m >= f.threshold_low
                else "below the low threshold"
            )
            state = (
                "an edge kept in E_filtered"
                if f.edge_map[at]
                else "an edge in a component below MinCCSize"
                if f.removed_small_initial[at]
                else "an edge removed by the direction cut"
                if f.edge_map_initial[at]
                else "not an edge"
            )
            return f"gradient magnitude {m:.4g}, {where}: {state}"

        n = int(np.count_nonzero(f.edge_map))
        return Shown(
            f"Canny with p-tile thresholds (eq. 31-32): high {f.threshold_high:.4g}, low "
            f"{f.threshold_low:.4g}. <span style='color:#ffe628'>■</span> E_filtered ({n} px), "
            f"<span style='color:#f03c3c'>■</span> components below MinCCSize, "
            f"<span style='color:#968c3c'>■</span> other Canny edges.",
            hover=hover,
        )


class ComponentsView(StageView):
    stage = "feature extraction"

    def __init__(self, after_cut: bool):
        self.after_cut = after_cut
        self.title = (
            "Feature extraction: components after the direction cut"
            if after_cut
            else "Feature extraction: components before the direction cut"
        )
        self.short = (
            "Features: components after cut" if after_cut else "Features: components before cut"
        )

    def show(self, left, right, result):
        f = result.features
        labels = np.asarray(f.labels if self.after_cut else f.labels_initial)
        cut = np.asarray(f.cut_points).reshape(-1, 2)
        shown = (
            f
            if self.after_cut
            else types.SimpleNamespace(labels=labels, cut_points=np.zeros((0, 2)))
        )
        _layer(left, overlays.components_overlay(result.preprocessing.left_rgb, shown))
        sizes = np.bincount(labels.ravel().astype(np.int64))
        index = HoverIndex(labels.shape)
        if self.after_cut:
            changes = np.asarray(f.cut_changes).ravel()
            for k, point in enumerate(cut):
                change = changes[k] if k < len(changes) else float("nan")
                rule = (
                    "at a bifurcation"
                    if k < len(f.cut_at_bifurcation) and f.cut_at_bifurcation[k]
                    else "on a chain"
                )
                degrees = math.degrees(change) if np.isfinite(change) else float("nan")
                index.add_pixels(
                    point[None],
                    f"<b>Cut point</b> {rule}: direction change "
                    f"{_fmt(degrees)}° (MaxDirectionChange "
                    f"{_fmt(math.degrees(result.params.max_direction_change))}°)",
                )

        def hover(view, x, y):
            if view != "left":
                return ""
            text = index.lookup(x, y, radius=4)
            at = _pixel(labels, x, y)
            if not text and at and labels[at]:
                text = f"component {int(labels[at])}: {int(sizes[int(labels[at])])} px"
            return text

        return Shown(self._legend(f, labels, cut), hover=hover)

    def show_record(self, left, rgb, record):
        """The stored components (the record keeps labels before and after the cut, not the cut
        points)."""
        if record.evidence is None:
            return None
        labels = np.asarray(
            record.evidence.labels if self.after_cut else record.evidence.labels_initial
        )
        shown = types.SimpleNamespace(labels=labels, cut_points=np.zeros((0, 2)))
        _layer(left, overlays.components_overlay(rgb, shown))
        sizes = np.bincount(labels.ravel().astype(np.int64))

        def hover(view, x, y):
            at = _pixel(labels, x, y) if view == "left" else None
            if not at or not labels[at]:
                return ""
            return f"component {int(labels[at])}: {int(sizes[int(labels[at])])} px"

        when = "after" if self.after_cut else "before"
        return Shown(
            f"{int(labels.max(initial=0))} components of at least MinCCSize "
            f"px {when} the direction cut, from the stored run record.",
            hover=hover,
        )

    def _legend(self, f, labels, cut) -> str:
        n = int(labels.max(initial=0))
        if self.after_cut:
            legend = (
                f"{n} components after cutting at {len(cut)} cut points (<span "
                "style='color:#ff40ff'>○</span>, hover for the direction change); pieces "
                f"below MinCCSize removed ({int(np.count_nonzero(f.removed_small_cut))} px)."
            )
        else:
            legend = (
                f"{n} components of at least MinCCSize px, before the direction cut (Fig. 74-77)."
            )
        return legend


class LinesView(StageView):
    """A line stage's picture (kept green or one colour per line, removed red) with reasons on
    hover."""

    def __init__(
        self,
        title,
        short,
        stage,
        kept_of,
        removed_of=None,
        rejections_of=None,
        explain="",
        distinct=False,
        previous_of=None,
        noun="line",
    ):
        self.title, self.short, self.stage, self.noun = title, short, stage, noun
        self._kept_of, self._removed_of, self._rejections_of = kept_of, removed_of, rejections_of
        self._previous_of = (
            previous_of  # the lines before this stage: pixels it added are highlighted
        )
        self.explain, self.distinct = explain, distinct

    def show(self, left, right, result):
        shape = left.shape
        kept = tuple(self._kept_of(result))
        removed = tuple(self._removed_of(result)) if self._removed_of else ()
        rejections = tuple(self._rejections_of(result)) if self._rejections_of else ()
        _layer(
            left,
            overlays.lines_overlay(
                result.preprocessing.left_rgb,
                kept,
                removed,
                [r for r in rejections if r.subject != "candidate"],
                title=self.title,
                distinct=self.distinct,
            ),
        )
        index = HoverIndex(shape)
        by_candidate = {r.subject_id: r for r in rejections if r.subject == "candidate"}
        for r in rejections:
            if r.subject != "candidate":
                index.add_pixels(r.pixels, rejection_text(r))
        instance = lines_to_instance_mask(removed, shape)
        for k, line in enumerate(removed, start=1):
            reason = by_candidate.get(line.id)
            head = (
                rejection_text(reason)
                if reason is not None
                else f"<b>Removed: candidate {line.id}</b>"
            )
            index.add_mask(instance == k, head + "<br>" + candidate_text(line))
        instance = lines_to_instance_mask(kept, shape)
        for k, line in enumerate(kept, start=1):
            index.add_mask(instance == k, candidate_text(line, "Kept: line" if removed else "Line"))
        added = ""
        if self._previous_of is not None:
            before = lines_to_instance_mask(tuple(self._previous_of(result)), shape) > 0
            new = (instance > 0) & ~before
            rgba = np.zeros(shape + (4,), np.uint8)
            rgba[new] = (255, 255, 255, 255)
            left.set_raster(GROWN_LAYER, rgba, z=11, tiled=False)
            added = f", <span style='color:#ffffff'>■</span> {int(new.sum())} px added by growing"
        others = len([r for r in rejections if r.subject != "candidate"])
        parts = [
            f"{len(kept)} {self.noun}(s)"
            + (" kept <span style='color:#3cdc5a'>■</span>" if not self.distinct else "")
            + added
        ]
        if removed:
            parts.append(f"{len(removed)} removed <span style='color:#f03c3c'>■</span>")
        if others:
            parts.append(f"{others} components rejected <span style='color:#963232'>■</span>")
        legend = (
            ", ".join(parts)
            + ". "
            + (self.explain + " " if self.explain else "")
            + "Hover for the test and values."
        )
        return Shown(legend, hover=lambda view, x, y: index.lookup(x, y) if view == "left" else "")

    def show_record(self, left, rgb, record):
        """The stage's stored lines (pixels) and what it removed (Rejection records with pixels)."""
        stage = next((r for r in record.stages if r.stage == self.stage), None)
        if stage is None:
            return None
        shape = left.shape
        out = overlays.dimmed(rgb)
        index = HoverIndex(shape)
        for r in stage.rejections:
            px = np.asarray(r.pixels).reshape(-1, 2)
            inside = (
                (px[:, 0] >= 0) & (px[:, 0] < shape[1]) & (px[:, 1] >= 0) & (px[:, 1] < shape[0])
            )
            out[px[inside, 1], px[inside, 0]] = (150, 50, 50)
            index.add_pixels(px[inside], rejection_text(r))
        colours = overlays.label_colours(len(stage.detections))
        for k, d in enumerate(stage.detections, start=1):
            mask = d.mask(shape)
            out[mask] = tuple(int(c) for c in colours[k]) if self.distinct else overlays.KEPT_RGB
            sources = (
                ""
                if d.source_ids == (d.id,)
                else f", made of 2D candidates {', '.join(map(str, d.source_ids))}"
            )
            index.add_mask(
                mask, f"<b>{self.noun.capitalize()} {d.id}</b>: {d.pixels.size} px{sources}"
            )
        _layer(left, out)
        removed = len(stage.rejections)
        legend = (
            f"{len(stage.detections)} {self.noun}(s)"
            + (", " if removed else "")
            + (
                f"{removed} removed or rejected <span style='color:#963232'>■</span>"
                if removed
                else ""
            )
            + ". From the stored run record (pixels and rejections); run this pair "
            "(F5) for borders and measurements. Hover for the test and values."
        )
        return Shown(legend, hover=lambda view, x, y: index.lookup(x, y) if view == "left" else "")


class DisparityView(StageView):
    title, short, stage = "Depth: disparity map", "Depth: disparity", "depth"

    def show(self, left, right, result):
        d = result.depth
        dense = d.dense  # the map exported as PFM / 16-bit PNG (Parameters.dense_matcher)
        _layer(left, overlays.disparity_overlay(d))
        disparity = np.asarray(dense.disparity)
        depth = world_points(disparity, d.Q)[..., 2]
        sad_window = dense.matcher == "variable_window_sad"

        def hover(view, x, y):
            at = _pixel(disparity, x, y) if view == "left" else None
            if not at:
                return ""
            state = (
                "valid (passed the left-right check)"
                if dense.valid[at]
                else "invalid (failed the left-right check)"
            )
            source = f" from the {int(dense.window[at])} px window" if sad_window else ""
            text = (
                f"{dense.matcher}: disparity {_fmt(float(disparity[at]))} px{source}, {state}; "
                f"Z = {_fmt(float(depth[at]))} {d.unit}"
            )
            read = float(d.maps.disparity[at])  # the lines' matcher, where the stages read it
            if dense.matcher != d.matcher and np.isfinite(read):
                text += f" · the line stages read {_fmt(read)} px ({d.matcher})"
            return text

        passed = np.asarray(dense.window)[np.asarray(dense.valid)]
        if sad_window:
            sizes, counts = np.unique(passed, return_counts=True)
            valid = ", ".join(
                f"{w} px: {n / disparity.size:.0%}" for w, n in zip(sizes, counts, strict=True)
            )
        else:
            valid = f"{passed.size / disparity.size:.0%}"
        return Shown(
            f"Dense disparity of the left view ({dense.matcher}, 0 to {d.max_disparity} px; "
            f"what catenary detect --disparity writes as disparity.pfm / disparity_kitti.png). "
            f"The lines' depth comes from "
            f"{d.matcher} along the lines. "
            f"<span style='color:#5a5a5a'>■</span> pixels that failed the left-right check. "
            f"Valid: {valid}.",
            colour_bar=(
                _bar(0.0, float(d.max_disparity)),
                0.0,
                float(d.max_disparity),
                "disparity (px)",
            ),
            hover=hover,
        )


class FinalLinesView(StageView):
    """Figure 100: the final energy lines coloured by depth (nearest red), with the colour bar."""

    title, short, stage = "Final lines: depth", "Final lines: depth", "outputs"

    def show(self, left, right, result):
        lines = tuple(result.lines)
        lo, hi = overlays.depth_range_m(lines)
        _layer(left, overlays.depth_overlay(result.preprocessing.left_rgb, lines, (lo, hi)))
        index = HoverIndex(left.shape)
        instance = lines_to_instance_mask([line.line for line in lines], left.shape)
        for k, line in enumerate(lines, start=1):
            depth = np.asarray(line.depth_m, np.float64)
            med = float(np.nanmedian(depth)) if np.isfinite(depth).any() else float("nan")
            index.add_mask(
                instance == k,
                f"<b>Energy line {line.id}</b>: median depth {_fmt(med)} m, nearest "
                f"{_fmt(line.nearest_distance_m)} m, diameter ≈ {_fmt(line.diameter_cm)} cm, "
                f"{len(depth)} centre points",
            )
        return Shown(
            f"{len(lines)} energy line(s) coloured by depth, nearest red (Figure 100); their "
            f"disparities come from {result.depth.matcher} along the lines. "
            "Hover a line for its depth and diameter.",
            colour_bar=(_bar(lo, hi, reverse=True), lo, hi, "depth (m)"),
            hover=lambda view, x, y: index.lookup(x, y, 4) if view == "left" else "",
        )


def stage_views() -> list[StageView]:
    """The stage selector's entries in pipeline order."""
    return [
        PreprocessingView(),
        EdgesView(),
        ComponentsView(after_cut=False),
        ComponentsView(after_cut=True),
        LinesView(
            "2D detection: candidates and rejections",
            "2D detection: candidates",
            "2D detection",
            lambda r: r.detection_2d.candidates,
            None,
            lambda r: r.detection_2d.rejections,
            "Components that failed a 3.2.3 test are dark red.",
            noun="candidate",
        ),
        DisparityView(),
        LinesView(
            "3D filtering: kept and removed",
            "3D filtering: kept, removed",
            "3D filtering",
            lambda r: r.filtering_3d.kept,
            lambda r: r.filtering_3d.removed,
            lambda r: r.filtering_3d.rejections,
            "Tests of 3.2.5: expected depth and 3D thickness.",
            noun="candidate",
        ),
        LinesView(
            "Merging: merged lines",
            "Merging: merged lines",
            "merging",
            lambda r: r.merging.lines,
            None,
            lambda r: r.merging.rejections,
            "One colour per line (3.2.6).",
            distinct=True,
        ),
        LinesView(
            "Growing: grown lines",
            "Growing: grown lines",
            "growing",
            lambda r: r.growing.lines,
            None,
            lambda r: r.growing.rejections,
            "One colour per line (3.2.7).",
            distinct=True,
            previous_of=lambda r: r.merging.lines,
        ),
        FinalLinesView(),
    ]
