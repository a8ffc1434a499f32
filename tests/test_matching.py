"""Chapter 4 scoring on hand-made cases with known answers."""

import math

import numpy as np
import pytest

from annotations.matching import Detection, pixel_score, score_stage
from annotations.metrics import (
    EdgeEvidence,
    PairRun,
    StageCounts,
    StageRecord,
    compare_stages,
    evaluate_pair,
    summarise,
    summarise_counts,
)
from annotations.truth import Stroke, Truth
from pipeline.lines import BorderFit, LineCandidate, Rejection

SHAPE = (50, 120)  # (H, W)


def _truth_two_lines() -> Truth:
    """Line 1 along row 10, line 2 along row 30, both 1 px wide, x 5..114."""
    t = Truth("p", (SHAPE[1], SHAPE[0])).with_new_line().with_new_line()
    t = t.with_stroke(1, Stroke("polyline", ((5, 10), (114, 10)), 1.0))
    return t.with_stroke(2, Stroke("polyline", ((5, 30), (114, 30)), 1.0))


def _flat(rows, cols) -> np.ndarray:
    r, c = np.meshgrid(np.atleast_1d(rows), np.atleast_1d(cols), indexing="ij")
    return (r * SHAPE[1] + c).ravel()


def _candidate(cid, row, x0, x1, sources=()) -> LineCandidate:
    """A 3 px thick horizontal candidate: borders on rows row-1 and row+1 over x0..x1."""
    xs = np.arange(x0, x1 + 1)
    b1 = np.stack([xs, np.full_like(xs, row - 1)], 1)
    b2 = np.stack([xs, np.full_like(xs, row + 1)], 1)
    fit = BorderFit(0.0, (float(row), 0.0, 0.0), 0.0, (float(x0), float(x1)))
    pairs = np.concatenate([b1, b2], 1).astype(float)
    return LineCandidate(
        cid, b1, b2, fit, fit, pairs, (b1 + b2) / 2.0, np.full(len(xs), 2.0), tuple(sources)
    )


def test_two_true_lines_three_detections_two_on_line_one():
    dets = [_candidate(1, 11, 10, 50), _candidate(2, 9, 60, 100), _candidate(3, 45, 10, 100)]
    s = score_stage(dets, _truth_two_lines())
    assert (s.P, s.TP, s.FN, s.FP) == (2, 1, 1, 1)
    assert (
        s.detected_line_ids == (1,) and s.missed_line_ids == (2,) and s.false_positive_ids == (3,)
    )
    assert [m.line_id for m in s.matches] == [1, 1, None]
    assert s.matches[0].n_pixels == 41 * 3


@pytest.mark.parametrize("on, expected_tp", [(89, 0), (90, 1), (91, 1)])
def test_ninety_percent_rule(on, expected_tp):
    # 100 pixels: `on` on row 14 (4 px from line 1: inside its 5 px band), the rest on row 21
    # (outside both bands)
    pixels = np.concatenate(
        [_flat(14, np.arange(5, 5 + on)), _flat(21, np.arange(5, 5 + 100 - on))]
    )
    s = score_stage([Detection(7, pixels)], _truth_two_lines())
    assert s.matches[0].n_pixels == 100 and s.matches[0].on_truth == pytest.approx(on / 100)
    assert (expected_tp, 1 - expected_tp) == (s.TP, s.FP)


def test_band_radius_is_a_parameter():
    d = Detection(1, _flat(16, np.arange(10, 60)))  # 6 px from line 1
    assert score_stage([d], _truth_two_lines()).TP == 0
    assert score_stage([d], _truth_two_lines(), tolerance_px=6).TP == 1


def test_a_detection_between_two_lines_goes_to_the_line_holding_most_of_it():
    pixels = np.concatenate([_flat(13, np.arange(10, 80)), _flat(27, np.arange(10, 30))])
    s = score_stage([Detection(1, pixels)], _truth_two_lines())
    assert s.matches[0].line_id == 1 and s.TP == 1


def test_instance_image_detections():
    inst = np.zeros(SHAPE, np.uint16)
    inst[10, 20:40] = 4
    inst[40, 20:40] = 9
    s = score_stage(inst, _truth_two_lines())
    assert [m.id for m in s.matches] == [4, 9] and (s.TP, s.FP) == (1, 1)


def _three_stage_run(evidence=None, extra_2d_rejections=()):
    """2D: candidates 1 (on line 1), 2..5 false. 3D keeps 1 and 2. Merging joins them into line
    10."""
    c = {
        1: _candidate(1, 10, 10, 60),
        2: _candidate(2, 45, 10, 40),
        3: _candidate(3, 45, 60, 90),
        4: _candidate(4, 20, 10, 40),
        5: _candidate(5, 20, 60, 100),
    }
    shape = SHAPE
    d2 = tuple(Detection(k, np.flatnonzero(v.mask(shape))) for k, v in c.items())
    rej3d = tuple(
        Rejection("3D filtering", "candidate", k, "depth agreement", 0.2, 0.75) for k in (3, 4, 5)
    )
    d3 = (d2[0], d2[1])
    merged = Detection(10, np.union1d(d2[0].pixels, d2[1].pixels), (1, 2))
    return PairRun(
        "p",
        shape,
        (
            StageRecord("2D detection", d2, tuple(extra_2d_rejections)),
            StageRecord("3D filtering", d3, rej3d),
            StageRecord("merging", (merged,), ()),
        ),
        evidence,
    )


def test_tn_fpr_and_accuracy_after_removal():
    ev = evaluate_pair(_three_stage_run(), _truth_two_lines())
    two, three, merging = ev.counts
    assert (two.P, two.TP, two.FP, two.N, two.TN) == (2, 1, 4, None, None)
    assert (three.P, three.TP, three.FP, three.TN, three.N) == (2, 1, 1, 3, 4)
    assert three.removed_correct == 0
    s = summarise([ev])
    assert pytest.approx(1 / 4) == s[1].FPR and s[1].accuracy == pytest.approx((1 + 3) / (2 + 4))
    assert math.isnan(s[0].FPR) and s[0].FPPI == 4 and s[0].FPPEL == 4 and s[0].TPR == 0.5
    # merging joined the true segment with a false one: the merged line is no longer >= 90 % on the
    # truth
    assert (merging.TP, merging.FP, merging.TN) == (0, 1, 3)
    fates = {f.line_id: f for f in ev.line_fates}
    assert fates[1].lost_at == "merging" and fates[1].detected_in == (
        "2D detection",
        "3D filtering",
    )
    assert "merging changed its segments" in fates[1].reason
    assert [(m.stage, m.line_id, m.source_ids) for m in ev.made_false] == [("merging", 10, (1, 2))]
    traces = {t.candidate_id: t for t in ev.false_positives}
    assert traces[3].survived == ("2D detection",) and traces[3].removed_at == "3D filtering"
    assert traces[3].removed_by == ("depth agreement",)
    assert (
        traces[2].survived == ("2D detection", "3D filtering", "merging")
        and traces[2].removed_at is None
    )
    table6 = compare_stages(s)
    assert table6[0].stage == "3D filtering" and table6[0].fppi_ratio == pytest.approx(4.0)


def test_a_true_line_removed_by_a_3d_test_is_attributed_to_it():
    run = _three_stage_run()
    d2 = run.stages[0].detections
    rej = (Rejection("3D filtering", "candidate", 1, "thickness agreement", 0.1, 0.75),)
    run = PairRun("p", SHAPE, (run.stages[0], StageRecord("3D filtering", (d2[1],), rej)))
    ev = evaluate_pair(run, _truth_two_lines())
    three = ev.counts[1]
    assert (three.TP, three.FN, three.removed_correct, three.TN, three.FP) == (0, 2, 1, 3, 1)
    fate = {f.line_id: f for f in ev.line_fates}[1]
    assert fate.lost_at == "3D filtering" and fate.tests == ("thickness agreement",)


def _evidence(edges=(), initial=(), final=()):
    e = np.zeros(SHAPE, bool)
    li = np.zeros(SHAPE, np.int32)
    lf = np.zeros(SHAPE, np.int32)
    for r, c0, c1 in edges:
        e[r, c0:c1] = True
    for k, (r, c0, c1) in enumerate(initial, 1):
        li[r, c0:c1] = k
    for k, (r, c0, c1) in enumerate(final, 1):
        lf[r, c0:c1] = k
    return EdgeEvidence(e, li, lf)


def test_attribution_of_lines_never_detected_in_2d():
    ev = _evidence(edges=[(29, 10, 14), (31, 40, 90)], initial=[(31, 40, 90)])
    fates = {
        f.line_id: f for f in evaluate_pair(_three_stage_run(ev), _truth_two_lines()).line_fates
    }
    assert fates[2].lost_at == "feature extraction" and "cut apart" in fates[2].reason
    ev = _evidence(edges=[(29, 10, 14)])
    fates = {
        f.line_id: f for f in evaluate_pair(_three_stage_run(ev), _truth_two_lines()).line_fates
    }
    assert "never an edge component (4 edge px" in fates[2].reason
    fates = {
        f.line_id: f
        for f in evaluate_pair(_three_stage_run(_evidence()), _truth_two_lines()).line_fates
    }
    assert fates[2].reason == "feature extraction: no edge pixels on it"
    rejected = Rejection(
        "2D detection",
        "component",
        3,
        "fit mse",
        4.0,
        1.0,
        pixels=np.stack([np.arange(20, 70), np.full(50, 31)], 1),
    )
    run = _three_stage_run(_evidence(final=[(31, 20, 70)]), [rejected])
    fates = {f.line_id: f for f in evaluate_pair(run, _truth_two_lines()).line_fates}
    assert fates[2].lost_at == "2D detection" and fates[2].tests == ("fit mse",)
    assert fates[2].reason == "rejected by 2D detection test(s): fit mse (50 px)"


def test_table_3_and_table_5_figures_of_the_dissertation():
    t3 = [
        (3, 3, 121),
        (3, 3, 135),
        (3, 3, 135),
        (2, 2, 279),
        (3, 3, 79),
        (3, 3, 99),
        (2, 2, 237),
        (2, 2, 236),
        (3, 3, 28),
        (3, 3, 54),
        (2, 2, 190),
        (3, 3, 99),
        (3, 3, 124),
        (3, 2, 155),
        (3, 3, 84),
        (3, 2, 132),
        (3, 3, 126),
        (3, 3, 186),
        (3, 3, 216),
        (3, 3, 181),
        (3, 3, 160),
        (3, 3, 162),
        (3, 3, 150),
        (3, 3, 212),
        (2, 1, 236),
    ]
    s2 = summarise_counts(
        [StageCounts(str(i), "2D detection", p, tp, p - tp, fp) for i, (p, tp, fp) in enumerate(t3)]
    )
    assert (
        pytest.approx(67 / 70) == s2.TPR
        and round(s2.FPPI, 1) == 152.6
        and round(s2.FPPEL, 1) == 57.0
    )
    t5 = [
        (3, 121, 3, 4, 118),
        (3, 135, 3, 18, 132),
        (3, 135, 3, 19, 132),
        (2, 279, 1, 5, 278),
        (3, 79, 3, 5, 76),
        (3, 99, 3, 16, 96),
        (2, 237, 2, 11, 235),
        (2, 236, 2, 5, 234),
        (3, 28, 3, 8, 25),
        (3, 54, 3, 7, 51),
        (2, 190, 2, 16, 188),
        (3, 99, 3, 41, 96),
        (3, 124, 2, 23, 122),
        (3, 155, 2, 30, 153),
        (3, 84, 3, 42, 81),
        (3, 132, 2, 23, 130),
        (3, 126, 3, 18, 123),
        (3, 186, 3, 52, 183),
        (3, 216, 3, 42, 213),
        (3, 181, 3, 53, 178),
        (3, 160, 3, 33, 157),
        (3, 162, 3, 14, 159),
        (3, 150, 2, 15, 148),
        (3, 212, 3, 30, 209),
        (2, 236, 1, 32, 235),
    ]
    s3 = summarise_counts(
        [
            StageCounts(str(i), "3D filtering", p, tp, p - tp, fp, n, tn)
            for i, (p, n, tp, fp, tn) in enumerate(t5)
        ]
    )
    assert round(s3.FPR, 3) == 0.147 and round(s3.TPR, 3) == 0.914 and round(s3.accuracy, 2) == 0.98
    assert round(s2.FPPI / s3.FPPI, 1) == 6.8


def test_pixel_score_bipartite_and_distance():
    truth = np.zeros((100, 100), bool)
    truth[50, 10:90] = True
    near = np.roll(truth, 1, axis=0)
    far = np.roll(truth, 3, axis=0)
    md = 1.5 / np.hypot(100, 100)
    for method in ("bipartite", "distance"):
        assert pixel_score(near, truth, md, method).f_measure == pytest.approx(1.0)
        assert pixel_score(far, truth, md, method).f_measure == 0.0
    thick = truth | near | np.roll(truth, -1, axis=0)
    b = pixel_score(thick, truth, md, "bipartite")
    assert b.precision == pytest.approx(1 / 3) and b.recall == pytest.approx(1.0)
    d = pixel_score(thick, truth, md, "distance")
    assert d.precision == pytest.approx(1.0) and d.recall == pytest.approx(1.0)
    empty = pixel_score(np.zeros_like(truth), truth)
    assert math.isnan(empty.precision) and empty.recall == 0 and empty.f_measure == 0.0


def test_bipartite_pixel_matching_equals_a_full_maximum_matching():
    from scipy.sparse import csr_matrix
    from scipy.sparse.csgraph import maximum_bipartite_matching
    from scipy.spatial import cKDTree

    rng = np.random.default_rng(7)
    truth = np.zeros((60, 80), bool)
    truth[18:25, 5:75] = (
        True  # thick truth, thin and sparse detections: not every true pixel can match
    )
    truth[40, 10:70] = True
    detected = rng.random((60, 80)) > 0.93
    detected[27, 5:75] = True
    md = 3.0 / np.hypot(60, 80)
    got = pixel_score(detected, truth, md)
    d = np.argwhere(detected)[:, ::-1]
    t = np.argwhere(truth)[:, ::-1]
    pairs = cKDTree(d).sparse_distance_matrix(cKDTree(t), 3.0, output_type="coo_matrix")
    full = csr_matrix((np.ones(pairs.nnz), (pairs.row, pairs.col)), shape=(len(d), len(t)))
    expected = int((maximum_bipartite_matching(full, perm_type="column") >= 0).sum())
    assert got.matched_detected == got.matched_truth == expected and 0 < expected < len(t)
