"""Detections as truth: a detected line becomes one polyline stroke that scores as that line
(4.1)."""

from __future__ import annotations

import cv2
import numpy as np

from annotations.matching import Detection, score_stage
from annotations.preannotate import centre_stroke, with_detections
from annotations.truth import LineInstance, Stroke, Truth

SHAPE = (240, 320)


def sagging_line(width: int, sag: float, y0: float, tilt: float = 0.0) -> np.ndarray:
    """The pixels of a catenary-like parabola drawn ``width`` px thick across the image."""
    x = np.arange(10, 311, dtype=np.float64)
    y = y0 + tilt * (x - 160) + sag * ((x - 160) / 150) ** 2
    mask = np.zeros(SHAPE, np.uint8)
    cv2.polylines(
        mask, [np.round(np.stack([x, y], 1)).astype(np.int32).reshape(-1, 1, 2)], False, 1, width
    )
    return mask.astype(bool)


def test_a_detected_line_becomes_a_stroke_on_its_pixels():
    for width, sag, tilt in ((3, 40.0, 0.0), (7, 25.0, 0.3), (2, 0.0, -0.8), (12, 30.0, 0.5)):
        mask = sagging_line(width, sag, 100, tilt)
        stroke = centre_stroke(np.flatnonzero(mask), SHAPE)
        drawn = LineInstance(1, (stroke,)).mask(SHAPE)
        iou = (drawn & mask).sum() / (drawn | mask).sum()
        assert iou > 0.9, (width, sag, tilt, iou)
        assert abs(drawn.sum() / mask.sum() - 1) < 0.05  # the width is right
        assert len(stroke.points) < 40  # few vertices: editable by hand
        # scored against the accepted truth, the detection is correct and the line found
        accepted = Truth("p", (SHAPE[1], SHAPE[0]), (LineInstance(1, (stroke,)),))
        score = score_stage([Detection(1, np.flatnonzero(mask))], accepted)
        assert score.TP == 1 and score.FP == 0


def test_detections_already_on_the_truth_are_not_added_again():
    first, second = sagging_line(3, 30.0, 60), sagging_line(4, 10.0, 170)
    truth = Truth("p", (SHAPE[1], SHAPE[0]))
    x = np.arange(10, 311, 10.0)
    drawn = tuple(
        zip(x, 60 + 30.0 * ((x - 160) / 150) ** 2, strict=True)
    )  # the first line, drawn by hand
    truth = truth.with_line(LineInstance(1, (Stroke("brush", drawn, 5.0),)))
    detections = [Detection(5, np.flatnonzero(first)), Detection(6, np.flatnonzero(second))]
    on = score_stage(detections, truth)
    assert [m.correct for m in on.matches] == [True, False]  # the first is the drawn line
    new, added = with_detections(truth, detections)
    assert added == (6,)
    assert new.line_ids == truth.line_ids + tuple(range(2, 2 + len(added)))
    again, more = with_detections(new, detections)
    assert more == () and again == new
