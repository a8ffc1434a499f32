"""Synthetic stereo power-line scenes with exact ground truth (issue: synthetic scenes).

:func:`generate_pair` renders one rectified pair of a random outdoor scene
(energy lines as catenaries among trees, buildings, fences, poles and sky)
with its truth: instance masks, dense disparity and depth, and the 3D
polyline of every line.
"""

from .config import MAX_LINES, SceneConfig
from .pair import SyntheticLine, SyntheticPair, generate_pair

GENERATOR_VERSION = 2
"""Bumped whenever the same seed renders differently, so cached sample projects are regenerated."""

__all__ = [
    "GENERATOR_VERSION",
    "MAX_LINES",
    "SceneConfig",
    "SyntheticLine",
    "SyntheticPair",
    "generate_pair",
]
