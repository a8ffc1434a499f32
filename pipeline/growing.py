"""Energy line growing (3.2.7). PLACEHOLDER: passes lines through until the growing issue lands."""

from __future__ import annotations

from dataclasses import dataclass

from .lines import LineCandidate, Rejection
from .parameters import Parameters


@dataclass(frozen=True)
class Growing:
    """Lines after growing; ``grown_px`` is how far each line grew (by line id)."""

    lines: tuple[LineCandidate, ...]
    grown_px: tuple[tuple[int, float], ...] = ()
    rejections: tuple[Rejection, ...] = ()


def grow_lines(lines, depth, features, preprocessed, params: Parameters, progress=None, cancel=None) -> Growing:
    return Growing(lines=tuple(lines))
