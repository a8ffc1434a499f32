"""Depth error of correct detections against stereo truth (issue 21).

For each pair whose truth marks lines in both views (:mod:`annotations.stereo_truth`)
and whose run holds the detector's ``<run>/<pair>/lines.json``, every final-stage
detection that chapter 4 counts correct (it lies on truth line ``k``) is compared
point by point: each detected centre point with a finite depth takes the true
depth of the nearest *measurable* centre-line point of line ``k`` within the
tolerance band (5 px). Per line: median and 90th percentile of ``|error|`` (m)
and the median relative error ``|error| / true depth``; per pair the same over
all its points.
"""

from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path

import numpy as np

from pipeline.calibration import length_in_cm
from pipeline.depth import max_disparity_for
from pipeline.errors import CatenaryError
from pipeline.fileio import atomic_write_text

from .depth_errors import line_depth_errors, line_fields
from .stereo_truth import stereo_line

LINES_FILE = "lines.json"


@dataclass(frozen=True)
class LineDepthError:
    """One correct detection's depth error against its truth line's depth, point by point.

    ``truth``: ``"stereo"`` (strokes in both views) or ``"exact"`` (a
    generated pair's depth map, :mod:`annotations.depth_errors`); ``flags``:
    why the detector flagged the line's depth unreliable (empty: trusted).
    """

    pair_id: str
    detection_id: int
    line_id: int
    true_depth_m: np.ndarray  # (n,) per compared point
    error_m: np.ndarray  # (n,) detected minus true
    flags: tuple[str, ...] = ()
    truth: str = "stereo"

    @property
    def points(self) -> int:
        return len(self.error_m)

    @property
    def flagged(self) -> bool:
        return bool(self.flags)

    def stats(self) -> dict:
        return depth_stats(self.error_m, self.true_depth_m)


def depth_stats(error: np.ndarray, true: np.ndarray) -> dict:
    """Points, median and p90 of |error| (m), median relative error and median true depth."""
    a = np.abs(error)
    if not len(a):
        return {
            "points": 0,
            "median_m": None,
            "p90_m": None,
            "relative": None,
            "p90_relative": None,
            "distance_m": None,
        }
    return {
        "points": len(a),
        "median_m": float(np.median(a)),
        "p90_m": float(np.percentile(a, 90)),
        "relative": float(np.median(a / true)),
        "p90_relative": float(np.percentile(a / true, 90)),
        "distance_m": float(np.median(true)),
    }


def write_pair_lines(pair_id: str, result, run_folder) -> Path:
    """``on_pair`` hook of :func:`annotations.runs.run_project`: the pair's lines JSON (with
    depth)."""
    from pipeline.outputs import write_lines_json

    pre = result.preprocessing
    h, w = pre.left_rgb.shape[:2]
    return write_lines_json(
        Path(run_folder) / pair_id / LINES_FILE,
        result.lines,
        (w, h),
        stereo=True,
        crop_offset=pre.crop_offset,
        source={"pair": pair_id},
    )


def stereo_pair_errors(
    pair_id: str,
    truth,
    lines,
    matches,
    Q,
    max_disparity: float,
    to_m: float,
    tolerance_px: float = 5.0,
) -> list[LineDepthError]:
    """Depth errors of a pair's correct detections (``matches``: the final stage's, chapter 4)
    against the
    stereo truth of the lines they lie on; ``lines``: the run's lines JSON lines."""
    truths = {
        line.id: stereo_line(line, Q, max_disparity) for line in truth.lines if line.right_strokes
    }
    detected = {line_fields(line)[0]: line for line in lines}
    out = []
    for match in matches:
        sl = truths.get(match.line_id) if match.correct else None
        if sl is None or match.id not in detected or not sl.measurable.any():
            continue
        _, centre, depth, _, _, flags = line_fields(detected[match.id])
        ref, ref_z = sl.points_left[sl.measurable], sl.depth[sl.measurable] * to_m
        dist = np.linalg.norm(centre[:, None, :] - ref[None], axis=2)
        nearest = np.argmin(dist, axis=1)
        use = np.isfinite(depth) & (dist[np.arange(len(centre)), nearest] <= tolerance_px)
        true = ref_z[nearest[use]]
        out.append(LineDepthError(pair_id, match.id, match.line_id, true, depth[use] - true, flags))
    return out


def stereo_truth_points(truth, Q, max_disparity: float, to_m: float) -> np.ndarray:
    """3D points (m) of the measurable points of every line marked in both views (eq. 53)."""
    parts = []
    for line in truth.lines:
        sl = stereo_line(line, Q, max_disparity) if line.right_strokes else None
        if sl is not None:
            xyz = sl.xyz[sl.measurable] * to_m
            parts.append(xyz[np.all(np.isfinite(xyz), axis=1)])
    return np.concatenate(parts) if parts else np.zeros((0, 3))


def exact_pair_errors(
    pair_id: str, exact: tuple[np.ndarray, np.ndarray], lines, Q
) -> list[LineDepthError]:
    """Depth errors of a generated pair's lines against its exact depth
    (:func:`depth_errors.line_depth_errors`)."""
    return [
        LineDepthError(
            pair_id, e.line_id, e.truth_line, e.true_depth_m, e.error_m, e.flags, "exact"
        )
        for e in line_depth_errors(lines, *exact, Q)
    ]


def pair_depth_errors(
    pair_id: str,
    lines,
    Q,
    exact: tuple[np.ndarray, np.ndarray] | None = None,
    truth=None,
    matches=(),
    max_disparity: float = 0.0,
    to_m: float = 1e-3,
) -> list[LineDepthError]:
    """A pair's depth errors against the best truth it has: the generator's exact depth (``exact``),
    else stereo truth (``truth`` with right-view strokes, ``matches`` the final stage's); []
    without."""
    if exact is not None:
        return exact_pair_errors(pair_id, exact, lines, Q)
    if truth is not None and truth.has_stereo:
        return stereo_pair_errors(pair_id, truth, lines, matches, Q, max_disparity, to_m)
    return []


def depth_errors(
    project, run_name: str, evaluation, tolerance_px: float = 5.0
) -> tuple[list, list]:
    """``(errors, skipped)``: a :class:`LineDepthError` per correct final-stage detection on pairs
    with stereo truth, and ``(pair id, why)`` for pairs with stereo truth that could not be
    compared.
    The truth ``evaluation`` was scored against is reused
    (:attr:`annotations.run_scoring.Evaluation.truths`)."""
    from pipeline.outputs import read_lines_json

    from .run_records import run_folder

    calibration = project.calibration()
    Q = calibration.cropped_Q()  # what the detector used on the stored, rectified pairs
    to_m = length_in_cm(1.0, calibration.unit) / 100.0
    errors, skipped = [], []
    for e in evaluation.evaluations:
        truth = evaluation.truths.get(e.pair_id) or project.load_truth(e.pair_id)
        if truth is None or not truth.has_stereo:
            continue
        path = run_folder(project, run_name) / e.pair_id / LINES_FILE
        try:
            doc = read_lines_json(path)
        except CatenaryError as exc:
            skipped.append((e.pair_id, f"no readable {LINES_FILE} in the run ({exc})"))
            continue
        if not project.pair(e.pair_id).rectified:
            skipped.append(
                (e.pair_id, "the pair is not a rectified pair as stored (depth truth needs one)")
            )
            continue
        dmax = max_disparity_for(Q, calibration.unit, 1.0, truth.image_size[0])
        errors += stereo_pair_errors(
            e.pair_id, truth, doc["lines"], e.scores[-1].matches, Q, dmax, to_m, tolerance_px
        )
    return errors, skipped


def line_rows(errors) -> list[list]:
    """The per-line table: pair, detection, truth line, points, median, p90 (m), relative, distance
    (m)."""
    rows = [
        [
            "Image pair",
            "detection",
            "truth line",
            "points",
            "median |error| m",
            "p90 |error| m",
            "median relative",
            "median distance m",
        ]
    ]
    for err in errors:
        s = err.stats()
        rows.append(
            [
                err.pair_id,
                err.detection_id,
                err.line_id,
                s["points"],
                _f(s["median_m"]),
                _f(s["p90_m"]),
                _f(s["relative"]),
                _f(s["distance_m"]),
            ]
        )
    return rows


def pair_rows(errors) -> list[list]:
    """The per-pair table: every compared point of the pair's correct detections together."""
    rows: list[list] = [
        ["Image pair", "lines", "points", "median |error| m", "p90 |error| m", "median relative"]
    ]
    for pair_id in dict.fromkeys(err.pair_id for err in errors):
        mine = [err for err in errors if err.pair_id == pair_id]
        s = depth_stats(
            np.concatenate([m.error_m for m in mine]),
            np.concatenate([m.true_depth_m for m in mine]),
        )
        rows.append(
            [pair_id, len(mine), s["points"], _f(s["median_m"]), _f(s["p90_m"]), _f(s["relative"])]
        )
    return rows


def _f(value) -> str:
    return "" if value is None else f"{value:.4f}"


def _csv(rows) -> str:
    return "".join(",".join(str(v) for v in row) + "\n" for row in rows)


def report_extras(errors) -> list[tuple[str, object]]:
    """The depth scoring's report files: ``(name, write(target))`` pairs for ``write_report``."""
    if not errors:
        return []
    return [
        ("depth_lines.csv", lambda t: atomic_write_text(t, _csv(line_rows(errors)))),
        ("depth_pairs.csv", lambda t: atomic_write_text(t, _csv(pair_rows(errors)))),
    ]


def format_depth_summary(errors, skipped) -> str:
    """A few lines for the terminal: per line median / p90 / relative depth error."""
    out = (
        [f"depth error against stereo truth ({len(errors)} correct detection(s)):"]
        if errors
        else []
    )
    for row in line_rows(errors)[1:]:
        out.append(
            f"  {row[0]} detection {row[1]} on line {row[2]}: {row[3]} points, median {row[4]} m, "
            f"p90 {row[5]} m, relative {row[6]}"
        )
    out += [f"  {pid}: depth not scored: {why}" for pid, why in skipped]
    return "\n".join(out)
