"""Held-out figures on the 50 real PLDM photographs (issue 13): 2D verification trained on 40
images decides on the other 10 (5-fold cross-validation by image), scored by chapter 4 and
BSDS pixel F against the same scoring of OpenCV's LSD. Needs ../shared/data/pldm (skips
without)."""

from __future__ import annotations

import numpy as np
import pytest

from annotations.matching import detections_from_lines
from annotations.metrics import PairRun, StageRecord
from annotations.run_mono import cross_validated_kept, load_mono_truth, lsd_baseline, mono_images
from annotations.run_scoring import score
from annotations.training import examples_from_result
from pipeline.fileio import read_image
from pipeline.parameters import Parameters
from pipeline.run import run_mono


def _summary(names, truths, detections):
    items = [
        (PairRun(n, t.shape, (StageRecord("s", d),)), t)
        for n, t, d in zip(names, truths, detections, strict=True)
    ]
    return score("PLDM", items, pixel_method="bsds", truth_source="bsds").summaries[0]


@pytest.mark.slow
def test_held_out_verification_beats_lsd_on_tpr_and_pixel_f(shared_data):
    root = shared_data / "pldm"
    if not (root / "gt").is_dir():
        pytest.skip(f"{root}: PLDM data absent")
    params = Parameters(verification="off")
    names, truths, candidates, examples, lsd = [], [], [], [], []
    for name, path in mono_images(root / "images").items():
        rgb = read_image(path)
        truth = load_mono_truth(root / "gt" / f"{name}.mat", "bsds")
        result = run_mono(rgb, params)
        names.append(name)
        truths.append(truth)
        candidates.append(tuple(result.detection_2d.candidates))
        examples.append(examples_from_result(name, "pldm", result, truth, params))
        lsd.append(lsd_baseline(rgb))
    assert len(names) == 50
    kept = cross_validated_kept(examples, seed=0, candidates=candidates)
    shapes = [t.shape for t in truths]
    detected = _summary(
        names,
        truths,
        [detections_from_lines(c, s) for c, s in zip(candidates, shapes, strict=True)],
    )
    verified = _summary(
        names,
        truths,
        [
            detections_from_lines([c for c, k in zip(cs, ks, strict=True) if k], s)
            for cs, ks, s in zip(candidates, kept, shapes, strict=True)
        ],
    )
    baseline = _summary(names, truths, lsd)
    assert detected.P == 99 and detected.TP >= 98  # all but a 30 px sliver in 46.jpg's corner
    # measured (shuffle 0): TPR 0.980, 0.58 FP/image, pixel F 0.937; LSD 0.949, 0.62, pixel F
    # 0.861 (by the 99 % line share and with duplicates: 0.980, 1.00, 0.939; without ridge
    # candidates too: 0.980, 1.84, 0.898)
    assert verified.TPR >= 0.97 and verified.TPR > baseline.TPR
    assert verified.pixel_f >= 0.92 and verified.pixel_f > baseline.pixel_f
    assert verified.FPPI <= 0.9 and verified.FPPI < detected.FPPI / 30
    assert np.isclose(baseline.FPPI, 0.62, atol=0.1)  # the baseline the targets compare with
