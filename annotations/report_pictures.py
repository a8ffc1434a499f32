"""The report's pictures: TABLE 4's confusion matrix of a stage and the thumbnails of a pair (the
left image with correct detections green, false ones red and missed truth lines blue)."""

from __future__ import annotations

import cv2
import numpy as np

from .metrics import PairEvaluation, PairRun, StageSummary

TP_COLOUR = (0, 200, 0)
FP_COLOUR = (230, 0, 0)
FN_COLOUR = (0, 90, 255)
THUMBNAIL_WIDTH = 480


def confusion_image(summary: StageSummary, size: int = 320) -> np.ndarray:
    """TABLE 4's confusion matrix of one stage (RGB): real class in columns, classification in
    rows."""
    cell = size // 2
    top, left = 56, 120
    img = np.full((top + 2 * cell + 10, left + 2 * cell + 10, 3), 255, np.uint8)
    values: list[list[int | None]] = [[summary.TP, summary.FP], [summary.FN, summary.TN]]
    finite = [v for row in values for v in row if v is not None]
    peak = max(finite + [1])
    font = cv2.FONT_HERSHEY_SIMPLEX
    cv2.putText(img, summary.stage, (8, 20), font, 0.55, (0, 0, 0), 1, cv2.LINE_AA)
    for j, text in enumerate(("line present", "line absent")):
        cv2.putText(
            img, text, (left + j * cell + 8, top - 10), font, 0.45, (0, 0, 0), 1, cv2.LINE_AA
        )
    for i, text in enumerate(("detected", "not detected")):
        cv2.putText(
            img, text, (6, top + i * cell + cell // 2 + 5), font, 0.45, (0, 0, 0), 1, cv2.LINE_AA
        )
    names = [["TP", "FP"], ["FN", "TN"]]
    for i in range(2):
        for j in range(2):
            v = values[i][j]
            good = i == j
            shade = 0.15 + 0.85 * (v / peak if v is not None else 0.0)
            base = np.array((40, 160, 40) if good else (200, 50, 50), float)
            colour = (
                tuple(int(c) for c in 255 - shade * (255 - base))
                if v is not None
                else (225, 225, 225)
            )
            y0, x0 = top + i * cell, left + j * cell
            cv2.rectangle(img, (x0, y0), (x0 + cell - 2, y0 + cell - 2), colour, -1)
            ink = (255, 255, 255) if shade > 0.6 and v is not None else (0, 0, 0)
            cv2.putText(img, names[i][j], (x0 + 8, y0 + 22), font, 0.5, ink, 1, cv2.LINE_AA)
            cv2.putText(
                img,
                "-" if v is None else str(v),
                (x0 + 10, y0 + cell // 2 + 12),
                font,
                0.9,
                ink,
                2,
                cv2.LINE_AA,
            )
    return img


def overlay_image(
    rgb: np.ndarray, evaluation: PairEvaluation, stage_index: int, truth_masks: dict, run: PairRun
) -> np.ndarray:
    """``rgb`` with this stage's correct detections green, false ones red and missed truth lines
    blue.

    Images wider than THUMBNAIL_WIDTH are reduced to it; the marks are widened
    by the reduction factor first so that thin lines stay visible.
    """
    out = rgb.copy() if rgb.ndim == 3 else np.repeat(rgb[..., None], 3, axis=2)
    h, w = out.shape[:2]
    score = evaluation.scores[stage_index]
    kind = np.zeros(
        h * w, np.uint8
    )  # 0 nothing, 1 missed truth, 2 false, 3 correct (drawn in this order)
    for k in score.missed_line_ids:
        kind[truth_masks[k].ravel()] = 1
    for match, detection in zip(score.matches, run.stages[stage_index].detections, strict=True):
        kind[detection.pixels] = np.maximum(kind[detection.pixels], 3 if match.correct else 2)
    kind = kind.reshape(h, w)
    scale = w / THUMBNAIL_WIDTH
    if scale > 1:
        size = int(np.ceil(scale))
        kind = cv2.dilate(kind, np.ones((size, size), np.uint8))  # max keeps the drawing order
    for value, colour in ((1, FN_COLOUR), (2, FP_COLOUR), (3, TP_COLOUR)):
        m = kind == value
        out[m] = (0.35 * out[m] + 0.65 * np.array(colour)).astype(np.uint8)
    if scale > 1:
        out = cv2.resize(
            out, (THUMBNAIL_WIDTH, max(1, round(h / scale))), interpolation=cv2.INTER_AREA
        )
    return out
