"""What the Review pane draws and picks (annotations.review_view), on a scene with exact truth."""

from __future__ import annotations

import numpy as np
import pytest
from scoring_scene import SHAPE, fake_result, two_line_truth

from annotations.explanations import pair_items
from annotations.metrics import evaluate_pair, summarise
from annotations.review_view import (
    FN_RGB,
    FP_RGB,
    PAPER_TABLE6,
    TP_RGB,
    error_overlay,
    pick_at,
    score_pairs,
    selection_outline,
    table6_rows,
    truth_view,
)
from annotations.run_records import pair_run_from_result
from pipeline.errors import Cancelled
from pipeline.progress import CancelToken


@pytest.fixture()
def scene():
    """Growing keeps candidate 1 on true line 1 (row 10) and false candidate 2 (row 45, x 10..40);
    true line 2 (row 30) is missed."""
    truth = two_line_truth()
    run = pair_run_from_result("p", fake_result())
    evaluation = evaluate_pair(run, truth)
    view = truth_view(truth)
    items = [i for i in pair_items(evaluation, run, view.masks) if i.stage == "growing"]
    detections = {d.id: d for r in run.stages if r.stage == "growing" for d in r.detections}
    return truth, run, evaluation, view, items, detections


def test_the_truth_view_boxes_each_line_and_widens_the_band_by_the_tolerance(scene):
    _, _, _, view, _, _ = scene
    assert set(view.boxes) == {1, 2}
    for line_id, row in ((1, 10), (2, 30)):
        y0, y1, x0, x1 = view.boxes[line_id]
        assert y0 <= row < y1 and y1 - y0 <= 3 and x0 <= 5 and x1 >= 115
        ys, xs = np.nonzero(view.masks[line_id])
        assert (ys.min(), ys.max() + 1, xs.min(), xs.max() + 1) == view.boxes[line_id]
    assert view.band[15, 60] and view.band[25, 60] and not view.band[20, 60]  # 5 px each side


def test_the_overlay_colours_each_kind_and_a_click_picks_the_nearest_listed_one(scene):
    _, run, _, view, items, detections = scene
    kinds = {(i.kind, i.ident) for i in items}
    assert {("TP", 1), ("FP", 2), ("FN", 2)} <= kinds
    rgba, pick = error_overlay(SHAPE, items, detections, view)
    assert tuple(rgba[45, 25]) == (*FP_RGB, 200) and tuple(rgba[30, 60]) == (*FN_RGB, 200)
    assert tuple(rgba[10, 60][:3]) == TP_RGB
    assert tuple(rgba[14, 60]) == (255, 255, 255, 60) and not rgba[20, 60].any()  # the band
    fp = items[pick_at(pick, 25.0, 49.0)]
    assert (fp.kind, fp.ident) == ("FP", 2)  # 4 px below the false line
    fn = items[pick_at(pick, 60.0, 32.6)]
    assert (fn.kind, fn.ident) == ("FN", 2)
    assert pick_at(pick, 60.0, 20.0) is None  # 9 px from anything listed
    outline = selection_outline(SHAPE, fp, run, view)
    ring = outline[..., 3] > 0
    assert ring.any() and not ring[45, 25] and ring[43:48, 25].any()  # around it, not on it


def test_table6_rows_and_rescoring_are_the_metrics_ones(scene):
    truth, run, evaluation, _, _, _ = scene
    summaries = summarise([evaluation])
    rows = table6_rows(summaries)
    assert [r[0] for r in rows] == [s.stage for s in summaries] + [
        "dissertation 2D",
        "dissertation 3D",
    ]
    assert [r[1] for r in rows[:-2]] == [s.FPPI for s in summaries]
    assert rows[-1][1:] == (
        PAPER_TABLE6["FPPI"][1],
        PAPER_TABLE6["FPPEL"][1],
        PAPER_TABLE6["FPPI"][2],
        PAPER_TABLE6["FPPEL"][2],
    )
    seen = []
    out = score_pairs({"p": (run, truth)}, progress=lambda f, m: seen.append(m))
    assert out["p"].counts == evaluation.counts and seen == ["scoring p"]
    token = CancelToken()
    token.cancel()
    with pytest.raises(Cancelled):
        score_pairs({"p": (run, truth)}, cancel=token)
