"""The 2D feature that places a candidate among its image's lines (issue 13, PLDM): length_share
is its length over the longest 2D candidate's, measured on a real photograph."""

from __future__ import annotations

import numpy as np

from pipeline.fileio import read_image
from pipeline.parameters import Parameters
from pipeline.run import run_mono
from pipeline.verification_features import NAMES_2D, ImageCues, features_2d


def test_length_share_is_length_over_the_longest_candidate_of_the_image(test_data):
    rgb = read_image(test_data / "pldm" / "images" / "104.jpg")
    result = run_mono(rgb, Parameters(verification="off"))
    candidates = tuple(result.detection_2d.candidates)
    lengths = np.array([c.length_px for c in candidates])
    assert len(candidates) >= 5 and lengths.max() > 3 * np.median(lengths)  # the wire and clutter
    column = NAMES_2D.index("length_share")
    share = features_2d(candidates, ImageCues(rgb, result.features))[:, column]
    assert np.allclose(share, lengths / lengths.max())
    # lines scored later on the image (grown, merged) are measured against its 2D candidates
    cues = ImageCues(rgb, result.features, candidates)
    short = [c for c in candidates if c.length_px < lengths.max()]
    later = features_2d(short, cues)[:, column]
    assert np.allclose(later, [c.length_px / lengths.max() for c in short]) and later.max() < 1
    alone = features_2d(short, ImageCues(rgb, result.features))[:, column]
    assert alone.max() == 1.0  # without them, the longest line scored is the reference
