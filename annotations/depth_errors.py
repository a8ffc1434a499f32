"""Depth error per detected line where the true depth is known (generated projects), chapter 4 style.

A generated project keeps, per pair, ``synthetic/<pair>_truth.npz`` with the
left view's instance mask and true depth (mm, inf for the sky). Each final
line's centre points are matched to the nearest true-line pixel within
``match_px`` (the 5 px scoring band's half); a line with fewer than half its
points matched is not a detection of a true line and gets no error. Its true
nearest distance is that of the matched pixels' true 3D points (from the
rig's Q), compared with the line's model (:mod:`pipeline.line_model`).
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from pipeline.errors import FileFormatError

MATCH_PX = 3.0


@dataclass(frozen=True)
class LineDepthError:
    """One line's depth against the truth: distances in m, relative errors as fractions.

    ``point_error`` is the median |error| / true depth over its matched
    centre points; ``inside`` whether the 95 % interval holds the true
    nearest distance; ``flagged`` whether the depth was flagged unreliable.
    """

    line_id: int
    true_nearest_m: float
    nearest_m: float
    interval_m: tuple[float, float]
    point_error: float
    flagged: bool

    @property
    def error_m(self) -> float:
        return self.nearest_m - self.true_nearest_m

    @property
    def relative_error(self) -> float:
        return self.error_m / self.true_nearest_m

    @property
    def inside(self) -> bool:
        return self.interval_m[0] <= self.true_nearest_m <= self.interval_m[1]

    def describe(self) -> str:
        """``"truth 2.29 m, error +0.9 %"`` (with "outside its interval" when it is)."""
        text = f"truth {self.true_nearest_m:.2f} m, error {self.relative_error:+.1%}"
        return text if self.inside else text + ", outside its interval"


def truth_depth(folder: str | Path, pair_id: str) -> tuple[np.ndarray, np.ndarray] | None:
    """``(instance_left, depth_left mm)`` of a generated project's pair, or None when it has no true depth."""
    path = Path(folder) / "synthetic" / f"{pair_id}_truth.npz"
    if not path.is_file():
        return None
    try:
        with np.load(path, allow_pickle=False) as data:
            return np.asarray(data["instance_left"]), np.asarray(data["depth_left"], np.float64)
    except (KeyError, ValueError, OSError) as exc:
        raise FileFormatError(path, f"not a synthetic truth file ({exc})") from None


def line_depth_errors(lines, instance_left: np.ndarray, depth_left_mm: np.ndarray, Q,
                      match_px: float = MATCH_PX) -> tuple[LineDepthError, ...]:
    """:class:`LineDepthError` of each :class:`pipeline.outputs.EnergyLine` that lies on a true line."""
    from scipy.spatial import cKDTree

    ys, xs = np.nonzero(instance_left > 0)
    if not len(xs):
        return ()
    tree = cKDTree(np.column_stack([xs, ys]))
    Q = np.asarray(Q, np.float64)
    f, cx, cy = Q[2, 3], -Q[0, 3], -Q[1, 3]
    out = []
    for line in lines:
        centre = np.asarray(line.centre, np.float64)
        if not len(centre) or not math.isfinite(line.nearest_distance_m):
            continue
        dist, idx = tree.query(centre, distance_upper_bound=match_px)
        near = np.isfinite(dist)
        if near.sum() < 0.5 * len(centre):
            continue
        hit = np.asarray(idx)[near]
        px, py = xs[hit], ys[hit]
        z = depth_left_mm[py, px] / 1000.0
        xyz = np.column_stack([(px - cx) * z / f, (py - cy) * z / f, z])
        finite = np.isfinite(z)
        if not finite.any():
            continue
        estimate = np.asarray(line.depth_m, np.float64)[near]
        lo_m, hi_m = line.nearest_interval_m
        with np.errstate(invalid="ignore"):
            point_error = float(np.nanmedian(np.abs(estimate[finite] - z[finite]) / z[finite]))
        out.append(LineDepthError(line_id=int(line.id),
                                  true_nearest_m=float(np.linalg.norm(xyz[finite], axis=1).min()),
                                  nearest_m=float(line.nearest_distance_m),
                                  interval_m=(float(lo_m), float(hi_m)),
                                  point_error=point_error, flagged=bool(line.flags)))
    return tuple(out)


def depth_error_note(folder: str | Path | None, pair_id: str, result) -> str:
    """One sentence for the Review pane: each final line's depth error, or "" without true depth or result."""
    pre = getattr(result, "preprocessing", None)
    lines = [line for line in getattr(result, "lines", ()) if hasattr(line, "nearest_interval_m")]
    if folder is None or pre is None or not lines:
        return ""
    try:
        truth = truth_depth(folder, pair_id)
    except FileFormatError as exc:
        return f" Depth errors unavailable: {exc}."
    if truth is None:
        return ""
    errors = line_depth_errors(lines, *truth, pre.Q)
    if not errors:
        return " No final line lies on a true line."
    parts = [f"line {e.line_id} {e.relative_error:+.1%}" + ("" if e.inside else " (outside its interval)")
             for e in errors]
    return " Nearest distance vs true depth: " + ", ".join(parts) + "."
