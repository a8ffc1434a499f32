"""One natural sort order: image sequences (annotations.footage) and calibrate's globs."""

from __future__ import annotations

import random

import numpy as np

from annotations.footage_index import image_sequence_files
from gui.cli.commands.calibrate import expand
from pipeline.fileio import atomic_write_image, natural_key

NAMES = [
    "frame1.png",
    "Frame2.png",
    "frame9.png",
    "frame10.png",
    "frame11b.png",
    "frame11c.png",
    "frame100.png",
    "take2_frame3.png",
    "take10_frame1.png",
]


def test_numbers_sort_as_numbers_and_case_is_ignored():
    shuffled = random.Random(5).sample(NAMES, len(NAMES))
    assert sorted(shuffled, key=natural_key) == NAMES


def test_image_sequences_and_calibration_globs_share_the_order(tmp_path):
    for name in random.Random(2).sample(NAMES, len(NAMES)):
        atomic_write_image(tmp_path / name, np.zeros((4, 4, 3), np.uint8))
    assert [p.name for p in image_sequence_files(tmp_path)] == NAMES
    assert [p.name for p in expand(str(tmp_path / "*.png"), "LEFT_GLOB")] == NAMES
