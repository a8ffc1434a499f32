"""Merging and growing overlays draw their diagnostics from the result records."""

import numpy as np

from pipeline import overlays
from pipeline.growing import Growing, GrowthRecord, GrowthStep
from pipeline.lines import BorderFit, LineCandidate
from pipeline.merging import MergeRecord, Merging


def _line(line_id, x0, x1, y=50):
    xs = np.arange(x0, x1)
    fit = BorderFit(0.0, (float(y), 0.0, 0.0), 0.0, (float(x0), float(x1)))
    pairs = np.stack([xs, np.full_like(xs, y - 3), xs, np.full_like(xs, y + 3)], axis=1)
    return LineCandidate(
        line_id,
        pairs[:, :2],
        pairs[:, 2:],
        fit,
        fit,
        pairs,
        np.stack([xs, np.full_like(xs, y)], axis=1),
        np.full(len(xs), 6.0),
    )


def _has(image, colour):
    return bool(np.all(image == np.array(colour, np.uint8), axis=-1).any())


def test_merging_overlay_draws_links_and_nearer_gaps():
    rgb = np.full((100, 200, 3), 120, np.uint8)
    record = MergeRecord(
        new_id=9,
        first_id=1,
        second_id=2,
        first_end="end",
        second_end="start",
        end_direction_diff=0.01,
        link_direction_diff=0.02,
        fit_mse=(0.2, 0.3),
        gap_length_px=40.0,
        gap_disparity=20.0,
        expected_disparity=10.0,
        links=[[80, 47, 120, 47], [80, 53, 120, 53]],
        gap_points=[[100, 50]],
    )
    merging = Merging(lines=(_line(9, 20, 180),), merges=((1, 2),), records=(record,))
    image = overlays.merging_overlay(rgb, merging)
    assert _has(image, overlays.GAP_NEARER_RGB)
    assert not _has(
        overlays.merging_overlay(rgb, Merging(lines=merging.lines)), overlays.GAP_NEARER_RGB
    )


def test_growing_overlay_draws_catheter_predictions():
    rgb = np.full((100, 200, 3), 120, np.uint8)
    step = GrowthStep(
        end="end",
        window=20,
        length_px=10.0,
        catheter_offset=0,
        knn_line_fraction=float("nan"),
        disparity=10.0,
        disparity_range=(9.0, 11.0),
        border_offsets=(0, 0),
        width_predicted=6.0,
        width_measured=6.0,
        score=1.0,
        catheter_path=[[150, 80], [160, 80]],
    )
    record = GrowthRecord(
        line_id=1,
        new_id=2,
        grown_px=(0.0, 10.0),
        real_world_thickness=1.0,
        steps=(step,),
        added_pairs=[[170, 47, 170, 53]],
    )
    growing = Growing(lines=(_line(2, 20, 171),), grown_px=((2, 10.0),), records=(record,))
    image = overlays.growing_overlay(rgb, growing)
    assert _has(image, overlays.CATHETER_RGB)
    assert not _has(
        overlays.growing_overlay(rgb, Growing(lines=growing.lines)), overlays.CATHETER_RGB
    )
