"""Merging energy line segments (3.2.6). PLACEHOLDER: passes lines through until the merging issue lands."""

from __future__ import annotations

from dataclasses import dataclass

from .lines import LineCandidate, Rejection
from .parameters import Parameters


@dataclass(frozen=True)
class Merging:
    """Lines after merging; ``merges`` lists the ids joined into each new line."""

    lines: tuple[LineCandidate, ...]
    merges: tuple[tuple[int, ...], ...] = ()
    rejections: tuple[Rejection, ...] = ()


def merge_lines(lines, depth, features, preprocessed, params: Parameters, progress=None, cancel=None) -> Merging:
    return Merging(lines=tuple(lines))
