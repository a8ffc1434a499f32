"""Depth error per detected line where the true depth is known (generated projects), chapter 4
style.

A generated project keeps, per pair, ``synthetic/<pair>_truth.npz`` with the
left view's instance mask and true depth (mm, inf for the sky). Each final
line's centre points are matched to the nearest true-line pixel within
``match_px`` (the 5 px scoring band's half); a line with fewer than half its
points matched is not a detection of a true line and gets no error. Its true
nearest distance is that of the matched pixels' true 3D points (from the
rig's Q) on the true line most of them lie on (where lines cross, a point's
nearest true pixel can be the other line's: such points are not compared),
compared with the line's model (:mod:`pipeline.line_model`).
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

MATCH_PX = 3.0


@dataclass(frozen=True)
class LineDepthError:
    """One line's depth against the truth: distances in m, relative errors as fractions.

    ``point_error`` is the median |error| / true depth over its matched
    centre points, whose true depths and errors (detected minus true, m)
    are ``true_depth_m`` and ``error_m``; ``inside`` whether the 95 %
    interval holds the true nearest distance; ``flagged`` whether the depth
    was flagged unreliable (``flags``: why); ``truth_line`` the true line its
    points lie on most.
    """

    line_id: int
    true_nearest_m: float
    nearest_m: float
    interval_m: tuple[float, float]
    point_error: float
    flagged: bool
    true_depth_m: np.ndarray = field(default_factory=lambda: np.zeros(0), compare=False)
    error_m: np.ndarray = field(default_factory=lambda: np.zeros(0), compare=False)
    flags: tuple[str, ...] = ()
    truth_line: int = 0

    @property
    def error_m_nearest(self) -> float:
        return self.nearest_m - self.true_nearest_m

    @property
    def relative_error(self) -> float:
        return self.error_m_nearest / self.true_nearest_m

    @property
    def inside(self) -> bool:
        return self.interval_m[0] <= self.true_nearest_m <= self.interval_m[1]

    def describe(self) -> str:
        """``"truth 2.29 m, error +0.9 %"`` (with "outside its interval" when it is)."""
        text = f"truth {self.true_nearest_m:.2f} m, error {self.relative_error:+.1%}"
        return text if self.inside else text + ", outside its interval"


def truth_depth(folder: str | Path, pair_id: str) -> tuple[np.ndarray, np.ndarray] | None:
    """``(instance_left, depth_left mm)`` of a generated project's pair, or None when it has no true
    depth."""
    from .run_scoring import read_truth_arrays

    path = Path(folder) / "synthetic" / f"{pair_id}_truth.npz"
    if not path.is_file():
        return None
    instance, depth = read_truth_arrays(path, ("instance_left", "depth_left"))
    return instance, depth.astype(np.float64)


def line_fields(
    line,
) -> tuple[int, np.ndarray, np.ndarray, float, tuple[float, float], tuple[str, ...]]:
    """``(id, centre (n, 2) px, depth (n,) m, nearest m, interval m, flags)`` of an
    :class:`pipeline.outputs.EnergyLine` or of a line of a lines JSON (``read_lines_json``)."""
    if isinstance(line, dict):
        depth = np.array([math.nan if v is None else v for v in line["depth_m"]], np.float64)
        nearest = line["nearest_distance_m"]
        lo, hi = (
            math.inf if v is None else float(v)
            for v in line.get("nearest_interval_m") or (nearest, nearest)
        )
        return (
            int(line["id"]),
            np.asarray(line["centre"], np.float64).reshape(-1, 2),
            depth,
            math.nan if nearest is None else float(nearest),
            (lo, hi),
            tuple(line.get("flags", ())),
        )
    return (
        int(line.id),
        np.asarray(line.centre, np.float64).reshape(-1, 2),
        np.asarray(line.depth_m, np.float64),
        float(line.nearest_distance_m),
        (float(line.nearest_interval_m[0]), float(line.nearest_interval_m[1])),
        tuple(line.flags),
    )


def line_depth_errors(
    lines, instance_left: np.ndarray, depth_left_mm: np.ndarray, Q, match_px: float = MATCH_PX
) -> tuple[LineDepthError, ...]:
    """:class:`LineDepthError` of each line (EnergyLine or lines-JSON line) that lies on a true
    line."""
    from scipy.spatial import cKDTree

    ys, xs = np.nonzero(instance_left > 0)
    if not len(xs):
        return ()
    tree = cKDTree(np.column_stack([xs, ys]))
    Q = np.asarray(Q, np.float64)
    f, cx, cy = Q[2, 3], -Q[0, 3], -Q[1, 3]
    out = []
    for line in lines:
        line_id, centre, depth, nearest, interval, flags = line_fields(line)
        if not len(centre) or not math.isfinite(nearest):
            continue
        dist, idx = tree.query(centre, distance_upper_bound=match_px)
        near = np.isfinite(dist)
        if near.sum() < 0.5 * len(centre):
            continue
        hit = np.asarray(idx)[near]
        px, py = xs[hit], ys[hit]
        ids = np.asarray(instance_left)[py, px]
        truth_line = int(np.bincount(ids).argmax())
        z = depth_left_mm[py, px] / 1000.0
        xyz = np.column_stack([(px - cx) * z / f, (py - cy) * z / f, z])
        finite = np.isfinite(z) & (ids == truth_line)  # not another true line where two cross
        if not finite.any():
            continue
        estimate = depth[near]
        compared = finite & np.isfinite(estimate)
        error = estimate[compared] - z[compared]
        point_error = float(np.median(np.abs(error) / z[compared])) if compared.any() else math.nan
        out.append(
            LineDepthError(
                line_id=line_id,
                true_nearest_m=float(np.linalg.norm(xyz[finite], axis=1).min()),
                nearest_m=nearest,
                interval_m=(float(interval[0]), float(interval[1])),
                point_error=point_error,
                flagged=bool(flags),
                true_depth_m=z[compared],
                error_m=error,
                flags=flags,
                truth_line=truth_line,
            )
        )
    return tuple(out)


def exact_truth_points(
    instance_left: np.ndarray, depth_left_mm: np.ndarray, Q, limit: int = 20000
) -> np.ndarray:
    """3D points (m, left-camera coordinates) of a generated pair's true line pixels, from its
    exact depth
    through eq. 53's back-projection; at most ``limit`` of them, evenly taken."""
    ys, xs = np.nonzero(np.asarray(instance_left) > 0)
    z = np.asarray(depth_left_mm, np.float64)[ys, xs] / 1000.0
    ok = np.isfinite(z) & (z > 0)
    xs, ys, z = xs[ok], ys[ok], z[ok]
    if len(z) > limit:
        keep = np.linspace(0, len(z) - 1, limit).astype(np.int64)
        xs, ys, z = xs[keep], ys[keep], z[keep]
    Q = np.asarray(Q, np.float64)
    f, cx, cy = Q[2, 3], -Q[0, 3], -Q[1, 3]
    return np.column_stack([(xs - cx) * z / f, (ys - cy) * z / f, z])
