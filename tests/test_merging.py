"""Merging (3.2.6) on hand-built scenes with exact truth (tests/line_scene.py)."""

from __future__ import annotations

import dataclasses

import numpy as np
import pytest
from line_scene import Curve, candidate, render

from pipeline.merging import Merging, merge_lines
from pipeline.parameters import Parameters

PARAMS = Parameters()


def sag(x):
    return 100 + 0.0005 * (x - 240) ** 2


LINE = Curve(y=sag, x0=-10, x1=490, width=8, disparity=20.0)
BRANCH = np.array(
    [[222, -1], [246, -1], [262, 241], [238, 241]], dtype=np.float64
)  # crosses x ~ 232-256 at y 100


def run(scene, lines, params=PARAMS) -> Merging:
    return merge_lines(lines, scene.depth, scene.features, scene.preprocessed, params)


def truth_band(scene, k=0):
    import cv2

    return cv2.dilate(scene.masks[k].astype(np.uint8), np.ones((11, 11), np.uint8)).astype(bool)


def test_merges_a_line_split_by_an_occluding_branch():
    scene = render([LINE], [(BRANCH, 40.0)])
    a, b = candidate(LINE, 20, 226, 1), candidate(LINE, 262, 460, 2, flip=True)
    result = run(scene, [a, b])

    assert len(result.lines) == 1
    merged = result.lines[0]
    assert merged.id not in (1, 2)
    assert sorted(merged.source_ids) == [1, 2]
    assert result.merges == ((1, 2),)
    record = result.records[0]
    assert (record.first_id, record.second_id, record.new_id) == (1, 2, merged.id)
    # the gap was seen nearer than the line (the branch) and accepted as an occluder
    assert record.gap_disparity > record.expected_disparity + 10
    assert abs(record.expected_disparity - LINE.disparity) < 0.5
    assert 30 <= record.gap_length_px <= 40
    # the merged line covers the true line across the gap, and only it
    mask = merged.mask(scene.disparity.shape)
    cols = np.arange(mask.shape[1])
    span = (cols >= 20) & (cols <= 460)
    true_line = scene.masks[0] & span[None, :]
    assert mask[true_line].mean() > 0.9
    assert (
        truth_band(render([LINE]))[mask].mean() > 0.99
    )  # the line as if the branch were not there
    assert merged.fit1.mse <= PARAMS.max_fit_mse and merged.fit2.mse <= PARAMS.max_fit_mse
    assert result.rejections == ()


def test_does_not_merge_when_the_gap_is_farther_than_the_line():
    left = Curve(y=sag, x0=-10, x1=226, width=8)
    right = Curve(y=sag, x0=262, x1=490, width=8)
    scene = render([left, right])  # sky (disparity 4) seen through the gap
    a, b = candidate(left, 20, 226, 1), candidate(right, 262, 460, 2)
    result = run(scene, [a, b])

    assert [line.id for line in result.lines] == [1, 2]
    assert result.merges == ()
    (rejection,) = result.rejections
    assert rejection.test == "gap disparity minus expected"
    assert rejection.subject == "pair" and rejection.subject_id == 1
    assert rejection.measured == pytest.approx(4.0 - 20.0, abs=0.5)
    assert rejection.limit == -PARAMS.merge_gap_disparity_tol
    assert len(rejection.pixels) >= 30


def test_merges_when_the_gap_shows_the_expected_disparity():
    scene = render([LINE])  # the line is visible, 2D just missed it
    result = run(scene, [candidate(LINE, 20, 226, 1), candidate(LINE, 262, 460, 2)])
    assert len(result.lines) == 1
    assert result.records[0].gap_disparity == pytest.approx(LINE.disparity)


def test_wrong_matches_on_a_segment_do_not_move_the_expected_gap_disparity():
    """A third of one segment, next to the gap, matched 15 px too near (a branch's texture leaking
    into the line's windows): the expected gap disparity is still the line's (robust fit from the
    median, pipeline.line_disparity). Measured on main (one least-squares start, one refit): the
    gap looked 6.3 px farther than expected and the pair was refused."""
    scene = render([LINE])
    cols = np.broadcast_to(np.arange(scene.disparity.shape[1]), scene.disparity.shape)
    scene.disparity[scene.masks[0] & (cols >= 150) & (cols <= 226)] = LINE.disparity + 15
    result = run(scene, [candidate(LINE, 20, 226, 1), candidate(LINE, 262, 460, 2)])
    assert len(result.lines) == 1 and result.rejections == ()
    record = result.records[0]
    assert record.expected_disparity == pytest.approx(LINE.disparity, abs=0.05)
    assert record.gap_disparity == pytest.approx(LINE.disparity)


def test_does_not_merge_lines_with_different_directions():
    steep = Curve(y=lambda x: 100 + 0.45 * (x - 236), x0=236, x1=470, width=8)
    scene = render([LINE, steep])
    a, c = candidate(LINE, 20, 226, 1), candidate(steep, 240, 400, 3)
    result = run(scene, [a, c])

    assert [line.id for line in result.lines] == [1, 3]
    (rejection,) = result.rejections
    assert rejection.test == "end direction difference"
    assert rejection.measured > PARAMS.max_extreme_diff
    assert rejection.measured == pytest.approx(
        np.arctan(0.45) - np.arctan(0.0005 * 2 * (205 - 240)), abs=0.06
    )


def test_does_not_merge_parallel_lines_beside_each_other():
    other = Curve(y=lambda x: sag(x) + 30, x0=-10, x1=490, width=8)
    scene = render([LINE, other])
    result = run(scene, [candidate(LINE, 20, 226, 1), candidate(other, 250, 460, 2)])
    assert len(result.lines) == 2
    assert result.rejections[0].test == "link direction difference"


def test_does_not_merge_aligned_segments_that_one_curve_cannot_fit():
    # same direction, link within 7.4 deg of it, but an 8 px step no parabola can fit (MSE about 2)
    straight = Curve(y=lambda x: 100 + 0.02 * x, x0=-10, x1=490, width=8)
    shifted = Curve(y=lambda x: 108 + 0.02 * x, x0=-10, x1=490, width=8)
    scene = render([straight, shifted])
    result = run(scene, [candidate(straight, 20, 200, 1), candidate(shifted, 262, 460, 2)])
    assert len(result.lines) == 2
    (rejection,) = result.rejections
    assert rejection.test in ("joint border 1 fit MSE", "joint border 2 fit MSE")
    assert rejection.measured > PARAMS.max_fit_mse


def test_repeats_until_no_pair_merges():
    scene = render([LINE], [(BRANCH, 40.0)])
    pieces = [
        candidate(LINE, 20, 120, 7),
        candidate(LINE, 262, 460, 3),
        candidate(LINE, 135, 226, 5, flip=True),
    ]
    result = run(scene, pieces)
    assert len(result.lines) == 1
    assert sorted(result.lines[0].source_ids) == [3, 5, 7]
    assert len(result.records) == 2
    assert sorted(result.merges[0]) == [3, 5, 7]
    # every id is new and traceable: the second merge consumed the first one's line
    first, second = result.records
    assert first.new_id in (second.first_id, second.second_id)
    assert result.lines[0].id == second.new_id


def test_pairs_are_tested_once_and_every_failure_is_recorded():
    steep = Curve(y=lambda x: 60 + 0.8 * (x - 100), x0=100, x1=300, width=8)
    scene = render([LINE, steep], [(BRANCH, 40.0)])
    lines = [
        candidate(LINE, 20, 226, 1),
        candidate(LINE, 262, 460, 2),
        candidate(steep, 110, 200, 4),
    ]
    result = run(scene, lines)
    assert len(result.lines) == 2
    merged_id = result.records[0].new_id
    tested = [
        frozenset((r.subject_id, int(r.detail.split(";")[0].split()[-1])))
        for r in result.rejections
    ]
    # line 4 failed against both segments and then against their merged line, each pair once
    assert sorted(map(sorted, tested)) == sorted(map(sorted, [{1, 4}, {2, 4}, {4, merged_id}]))
    assert all(r.stage == "merging" and r.measured > r.limit for r in result.rejections)


# ---------------------------------------------------------------- generated scenes
# lines of 15-20 mm at 3-6 m seen with f = 1500 px among many trees: often split by trunks,
# branches, leaves
SPLIT_SCENES = dict(
    image_size=(640, 360),
    focal_px=1500.0,
    line_count=(1, 1),
    line_diameter_mm=(15.0, 20.0),
    line_distance_mm=(3000.0, 6000.0),
    view="oblique",
    trees=(3, 6),
    pole_probability=0.9,
)


def split_pieces(seed, config, min_length=60, trim=3):
    """Candidates made from the visible runs of each generated line, trimmed by ``trim`` px at both
    ends."""
    from line_scene import candidate_from_polyline, generated_scene, visible_runs

    from pipeline.synthetic import SceneConfig

    pair, pre, features, depths, lines = generated_scene(seed, SceneConfig(**config), stereo=True)
    pieces = []
    for line in lines:
        runs = [(a + trim, b - trim) for a, b in visible_runs(line.seen, min_length)]
        pieces.append(
            [
                candidate_from_polyline(line.polyline[a : b + 1], line.diameter_px[a : b + 1], 0)
                for a, b in runs
            ]
        )
    return pre, features, depths, pieces


@pytest.mark.slow
def test_merges_lines_split_by_occluders_in_generated_scenes():
    """Every pair of neighbouring visible pieces of a generated line merges (measured 24/24 on 40
    scenes, exact and stereo)."""
    joined = {"exact": [], "stereo": []}
    for seed in (0, 3, 9, 10):
        pre, features, depths, pieces = split_pieces(seed, SPLIT_SCENES)
        runs = pieces[0]
        for first, second in zip(runs[:-1], runs[1:], strict=True):
            a = dataclasses.replace(first, id=1, source_ids=(1,))
            b = dataclasses.replace(second, id=2, source_ids=(2,))
            for name, depth in depths.items():
                result = merge_lines([a, b], depth, features, pre, PARAMS)
                joined[name].append(len(result.lines) == 1)
    assert len(joined["exact"]) >= 3
    assert all(joined["exact"]), joined
    assert np.mean(joined["stereo"]) >= 0.75, joined


@pytest.mark.slow
def test_does_not_merge_pieces_of_different_generated_lines():
    """Two wires of one span run side by side: their pieces never merge with each other."""
    config = dict(SPLIT_SCENES, line_count=(2, 2), trees=(0, 2))
    tested = 0
    for seed in range(4):
        pre, features, depths, pieces = split_pieces(seed, config, min_length=80)
        if not (pieces[0] and pieces[1]):
            continue
        a = dataclasses.replace(max(pieces[0], key=lambda c: len(c.pairs)), id=1, source_ids=(1,))
        b = dataclasses.replace(max(pieces[1], key=lambda c: len(c.pairs)), id=2, source_ids=(2,))
        for depth in depths.values():
            result = merge_lines([a, b], depth, features, pre, PARAMS)
            assert len(result.lines) == 2 and len(result.rejections) == 1
            tested += 1
    assert tested >= 4


def test_no_lines_and_cancel():
    from pipeline.errors import Cancelled
    from pipeline.progress import CancelToken

    scene = render([LINE])
    empty = run(scene, [])
    assert empty.lines == () and empty.merges == () and empty.rejections == ()
    seen = []
    run_lines = [candidate(LINE, x, x + 45, k) for k, x in enumerate(range(20, 420, 52), start=1)]
    result = merge_lines(
        run_lines,
        scene.depth,
        scene.features,
        scene.preprocessed,
        PARAMS,
        progress=lambda f, m: seen.append(f),
    )
    assert len(result.lines) == 1 and len(result.records) == 7  # eight rounds of tests
    assert seen[0] == 0.0 and seen[-1] == 1.0 and seen == sorted(seen)
    token = CancelToken()
    token.cancel()
    with pytest.raises(Cancelled):
        merge_lines(
            run_lines, scene.depth, scene.features, scene.preprocessed, PARAMS, cancel=token
        )
