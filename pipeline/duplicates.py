"""Duplicates among a single image's kept lines (after 2D verification; not in the dissertation).

On a stereo pair, merging (3.2.6) joins the candidates that are one energy
line; a single image has no merging, so its output is 2D verification's kept
candidates, and several candidates often lie on one object: the two borders of
a wide line give a pair each, a thin-wire ridge lies on a border pair, a dark
stem gives three overlapping pairs. Each of them counts as a line in review
and in chapter 4's scores, while only the most complete says something the
others do not. Kept candidates are taken longest first (then by score: every
one passed verification, and a piece may score higher than the whole wire); one
of which at least :data:`COVERED_SHARE` of the pixels lie within
:data:`COVER_RADIUS_PX` of the candidates taken before it is removed as their
duplicate. Both limits are in
pixels of the line's own region (the 5 px chapter-4 band is wider), so the rule
means the same on any camera. With verification off (the dissertation's preset)
nothing is dropped: the literal method stays as published.
"""

from __future__ import annotations

import dataclasses
from collections.abc import Sequence
from typing import TYPE_CHECKING

import cv2
import numpy as np

from .lines import LineCandidate, Rejection, line_region
from .verification import SHIPPED_MODEL, Verification, load_model, verify_2d

if TYPE_CHECKING:
    from .feature_extraction import FeatureExtraction
    from .parameters import Parameters

COVER_RADIUS_PX = 2
"""How near (px, a square neighbourhood) an earlier kept line must be to cover a pixel."""
COVERED_SHARE = 0.5
"""Share of a line's pixels covered by longer kept lines that makes it their duplicate."""
TEST_COVERED = f"pixels within {COVER_RADIUS_PX} px of longer kept lines (fraction)"


def covered_by_longer(
    candidates: Sequence[LineCandidate], scores: np.ndarray, shape: tuple[int, int]
) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """For each candidate (taken longest first, then by ``scores``): the share of its pixels
    within :data:`COVER_RADIUS_PX` of the ones taken before it that were not duplicates, whether it
    is a duplicate (share >= :data:`COVERED_SHARE`) and the index of the candidate covering most of
    it (-1: none)."""
    n = len(candidates)
    share, duplicate = np.zeros(n), np.zeros(n, bool)
    covering = np.full(n, -1, np.int64)
    owner = np.full(shape[:2], -1, np.int32)  # the first taken line within the radius of a pixel
    grow = np.ones((2 * COVER_RADIUS_PX + 1,) * 2, np.uint8)
    lengths = np.array([c.length_px for c in candidates], np.float64)
    for k in np.lexsort((-np.asarray(scores, np.float64), -lengths)).tolist():
        top, left, region = line_region(candidates[k], shape)
        if not region.any():
            continue
        window = owner[top : top + region.shape[0], left : left + region.shape[1]]
        under = window[region]
        share[k] = float(np.mean(under >= 0))
        if under.max() >= 0:
            covering[k] = int(np.bincount(under[under >= 0]).argmax())
        if share[k] >= COVERED_SHARE:
            duplicate[k] = True
            continue
        _paint_grown(owner, top, left, region, grow, k)
    return share, duplicate, covering


def _paint_grown(owner, top, left, region, grow, k) -> None:
    """Give the pixels within the radius of ``region`` that no line owns yet to line ``k``."""
    r = COVER_RADIUS_PX
    height, width = owner.shape
    padded = np.pad(region, r).astype(np.uint8)
    grown = cv2.dilate(padded, grow).astype(bool)
    y0, x0 = top - r, left - r
    ys, xs = max(y0, 0), max(x0, 0)
    ye, xe = min(y0 + grown.shape[0], height), min(x0 + grown.shape[1], width)
    grown = grown[ys - y0 : ye - y0, xs - x0 : xe - x0]
    window = owner[ys:ye, xs:xe]
    window[grown & (window < 0)] = k


def drop_duplicates(verification: Verification, shape: tuple[int, int]) -> Verification:
    """2D verification's result without the kept lines that duplicate longer ones (module text);
    each removal is a :class:`~pipeline.lines.Rejection` of the verification stage naming the line
    that covers it."""
    kept = tuple(verification.kept)
    if len(kept) < 2 or not verification.enabled:
        return verification
    scores = np.array([verification.score_of(c.id) for c in kept])
    share, duplicate, covering = covered_by_longer(kept, scores, shape)
    if not duplicate.any():
        return verification
    rejections = [
        Rejection(
            verification.stage,
            "candidate",
            c.id,
            TEST_COVERED,
            float(share[k]),
            COVERED_SHARE,
            np.rint(c.centre).astype(np.int32),
            f"duplicate of candidate {kept[covering[k]].id} ({kept[covering[k]].length_px:.0f} "
            f"px long, score {scores[covering[k]]:.2f}; this one {c.length_px:.0f} px, "
            f"{scores[k]:.2f})",
        )
        for k, c in enumerate(kept)
        if duplicate[k]
    ]
    copies = tuple(c for c, d in zip(kept, duplicate, strict=True) if d)
    return dataclasses.replace(
        verification,
        kept=tuple(c for c, d in zip(kept, duplicate, strict=True) if not d),
        removed=tuple(verification.removed) + copies,
        rejections=tuple(verification.rejections) + tuple(rejections),
    )


def verify_single_image(
    candidates: Sequence[LineCandidate],
    features: FeatureExtraction,
    rgb: np.ndarray,
    params: Parameters,
) -> Verification:
    """2D verification of a single image's candidates (:func:`pipeline.verification.verify_2d`,
    the model's single-image classifier) at its single-image threshold (its last stage's budget,
    :meth:`~pipeline.verification.VerificationModel.single_image_threshold`) unless the
    parameters set one, then :func:`drop_duplicates`: the lines ``pipeline.run.run_mono``
    outputs."""
    if params.verification == "on" and params.verification_min_score_2d < 0:
        model = load_model(params.verification_model or SHIPPED_MODEL)
        diagonal = float(np.hypot(*features.labels.shape[:2]))
        params = params.replace(verification_min_score_2d=model.single_image_threshold(diagonal))
    verified = verify_2d(candidates, features, rgb, params, single_image=True)
    return drop_duplicates(verified, features.labels.shape)
