"""The method's stages by name, and what every line stage returns (3.2.1-3.2.7).

:class:`Stage` members are ``str``: records, file names, dictionaries and
parameter groups that hold the plain names keep working, and a name read from a
file is checked with ``Stage(name)``. Every stage that outputs lines returns a
frozen result with the same two views (:class:`LineStageResult`): the lines it
passes on and the :class:`~pipeline.lines.Rejection` of everything it removed.
"""

from __future__ import annotations

from enum import StrEnum
from typing import TYPE_CHECKING, Protocol, runtime_checkable

if TYPE_CHECKING:
    from .lines import LineCandidate, Rejection


class Stage(StrEnum):
    """The stages in the order they run, with the verification stages after 3.2.3 and 3.2.5."""

    PREPROCESSING = "pre-processing"  # 3.2.1
    FEATURE_EXTRACTION = "feature extraction"  # 3.2.2
    DETECTION_2D = "2D detection"  # 3.2.3
    VERIFICATION_2D = "2D verification"
    DEPTH = "depth"  # 3.2.4
    FILTERING_3D = "3D filtering"  # 3.2.5
    VERIFICATION_3D = "3D verification"
    MERGING = "merging"  # 3.2.6
    GROWING = "growing"  # 3.2.7
    GROWTH_GUARD = "growth guard"


@runtime_checkable
class LineStageResult(Protocol):
    """What 2D detection, both verifications, 3D filtering, merging and growing return."""

    @property
    def lines(self) -> tuple[LineCandidate, ...]:
        """The lines the stage passes on to the next one."""
        ...

    @property
    def rejections(self) -> tuple[Rejection, ...]:
        """Why each removed component, candidate or line went."""
        ...
