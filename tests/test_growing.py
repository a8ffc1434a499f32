"""Growing (3.2.7) on hand-built scenes with exact truth (tests/line_scene.py)."""

from __future__ import annotations

import dataclasses
import functools

import numpy as np
import pytest
from line_scene import Curve, candidate, render, vertical_bar

from pipeline.growing import Growing, grow_lines
from pipeline.growth_geometry import width_weight
from pipeline.parameters import Parameters

PARAMS = Parameters()


def sag(x):
    return 100 + 0.0008 * (x - 240) ** 2


def run(scene, lines, params=PARAMS) -> Growing:
    return grow_lines(lines, scene.depth, scene.features, scene.preprocessed, params)


def x_extent(line):
    return float(line.centre[:, 0].min()), float(line.centre[:, 0].max())


IMAGE_BORDER = "leaves the image"


def stops(result):
    """The stop tests, the two ways of reaching the image border named alike."""
    return sorted(
        IMAGE_BORDER
        if r.test in ("catheter leaves the image", "borders leave the image")
        else r.test
        for r in result.rejections
    )


def test_width_weight_is_eq_71():
    np.testing.assert_allclose(
        width_weight(8.0, [8.0, 8.9, 7.0, 10.0, 4.0]), [1, 1, 1, 0.25, 1 / 16]
    )


def test_grows_a_truncated_line_to_an_occluder_and_the_image_border():
    curve = Curve(y=sag, x0=-10, x1=490, width=8)
    # a trunk with the line's grey level on its left side (no edge there): only the disparity stops
    # growth
    scene = render([curve], [(vertical_bar(330, 400, 240), 40.0)])
    result = run(scene, [candidate(curve, 120, 220, 1)])

    (line,) = result.lines
    lo, hi = x_extent(line)
    assert abs(lo - 0) <= 10  # true visible end: the image border
    assert abs(hi - 329) <= 10 and hi <= 333  # true visible end: the occluder, not entered
    assert stops(result) == ["catheter disparity", IMAGE_BORDER]
    # the grown part follows the true curve and width
    grown = (line.centre[:, 0] < 120) | (line.centre[:, 0] > 220)
    err = np.abs(line.centre[grown, 1] - sag(line.centre[grown, 0]))
    assert np.mean(err) < 0.75 and np.percentile(err, 95) < 2.0
    assert np.median(line.thickness_px[grown]) == pytest.approx(8.0, abs=1.0)
    # ids stay traceable
    assert line.id != 1 and line.source_ids == (1,)
    length = float(np.sum(np.linalg.norm(np.diff(line.centre, axis=0), axis=1)))
    assert result.grown_px == ((line.id, pytest.approx(length - 100.0, abs=3)),)
    (record,) = result.records
    assert (record.line_id, record.new_id) == (1, line.id)
    assert record.real_world_thickness == pytest.approx(8 * 30 / 20)  # B w / d, mm
    assert len(record.added_pairs) == len(line.pairs) - 101


def test_stops_at_an_edge_crossing_the_line():
    curve = Curve(y=sag, x0=-10, x1=490, width=8)
    # a bright pole at the line's own disparity: only its edges can stop the catheter
    scene = render([curve], [(vertical_bar(300, 305, 240), 20.0)])
    scene.rgb[:, 300:306] = 250
    import cv2

    gray = cv2.cvtColor(scene.rgb, cv2.COLOR_RGB2GRAY)
    scene.edge_map = cv2.Canny(gray, 40, 100) > 0
    result = run(scene, [candidate(curve, 120, 220, 1)])
    _, hi = x_extent(result.lines[0])
    assert 290 <= hi <= 300
    assert "catheter edge crossings" in stops(result)


def test_stops_at_the_true_end_of_a_line():
    curve = Curve(y=sag, x0=60, x1=380, width=8)
    scene = render([curve])
    result = run(scene, [candidate(curve, 150, 250, 1)])
    lo, hi = x_extent(result.lines[0])
    assert abs(lo - 60) <= 10 and abs(hi - 380) <= 10
    assert stops(result) == ["catheter edge crossings", "catheter edge crossings"]


def test_stops_where_the_disparity_jumps():
    # one dark line, but from x = 330 on it is 10 px nearer (another object): eq. 67-68 stops it
    near = Curve(y=sag, x0=330, x1=490, width=8, disparity=30.0)
    far = Curve(y=sag, x0=-10, x1=330, width=8)
    scene = render([far, near])
    result = run(scene, [candidate(far, 120, 220, 1)])
    _, hi = x_extent(result.lines[0])
    assert abs(hi - 330) <= 10 and hi <= 333
    assert "catheter disparity" in stops(result)


def bent_line_without_edges(bend):
    def y(x):
        return 120 + bend * 0.1 * np.maximum(x - 200, 0)

    curve = Curve(y=y, x0=40, x1=300, width=8)
    scene = render([curve])
    scene.edge_map = np.zeros_like(scene.edge_map)
    scene.disparity[:] = 20.0
    return scene, curve, y


@pytest.mark.parametrize("bend", [+1, -1])
def test_knn_picks_the_side_that_stays_on_the_line(bend):
    """Both +3 and -3 pass the catheter tests (no edges, one disparity); with the widest order
    taking them first, the KNN must follow the bend."""
    scene, curve, y = bent_line_without_edges(bend)
    widest = dataclasses.replace(PARAMS, catheter_order="widest")
    result = run(scene, [candidate(curve, 100, 200, 1)], widest)
    first = next(step for step in result.records[0].steps if step.catheter_path[:, 0].mean() > 200)
    assert abs(first.catheter_offset) == 3 and first.window == 40
    assert first.knn_line_fraction == pytest.approx(1.0)
    end_y = first.catheter_path[-1, 1]
    assert np.sign(end_y - 120) == bend
    # and the line follows the bend
    grown = result.lines[0]
    far = grown.centre[grown.centre[:, 0] > 220]
    assert len(far) > 40 and np.max(np.abs(far[:, 1] - y(far[:, 0]))) < 1.5


@pytest.mark.parametrize("bend", [+1, -1])
def test_the_straightest_prediction_follows_a_bend_by_its_borders(bend):
    """The default order takes the 0 offset where nothing blocks it; the border extension
    (3.2.7.2) then finds the bent borders and the next fit turns with them."""
    scene, curve, y = bent_line_without_edges(bend)
    result = run(scene, [candidate(curve, 100, 200, 1)])
    grown = result.lines[0]
    far = grown.centre[grown.centre[:, 0] > 220]
    assert len(far) > 40 and np.max(np.abs(far[:, 1] - y(far[:, 0]))) < 1.5


def test_a_line_that_cannot_grow_keeps_its_id():
    curve = Curve(y=sag, x0=-10, x1=490, width=8)
    scene = render([curve])
    line = candidate(curve, 0, 479, 4)  # already spans the image
    result = run(scene, [line])
    assert result.lines[0] is line
    assert result.grown_px == ((4, 0.0),)
    assert stops(result) == [IMAGE_BORDER] * 2
    assert all(r.subject == "line end" and r.subject_id == 4 for r in result.rejections)


def test_a_line_shorter_than_the_minimum_does_not_grow():
    curve = Curve(y=sag, x0=-10, x1=490, width=8)
    scene = render([curve])
    line = candidate(curve, 200, 230, 3)
    result = run(scene, [line])
    assert result.lines[0] is line
    assert stops(result) == ["line length"] * 2
    assert result.rejections[0].limit == PARAMS.growth_min_length
    assert len(run(scene, [line], PARAMS.replace(growth_min_length=20.0)).lines[0].pairs) > 300


def test_stops_where_the_borders_vanish():
    """No edges and one disparity everywhere: only the border magnitude (3.2.7.2) can tell where the
    line ends."""
    curve = Curve(y=sag, x0=60, x1=380, width=8)
    scene = render([curve])
    scene.edge_map = np.zeros_like(scene.edge_map)
    scene.disparity[:] = 20.0
    result = run(scene, [candidate(curve, 150, 250, 1)])
    lo, hi = x_extent(result.lines[0])
    assert abs(lo - 60) <= 10 and abs(hi - 380) <= 10
    assert stops(result) == ["border magnitude"] * 2
    unguarded = run(
        scene, [candidate(curve, 150, 250, 1)], PARAMS.replace(growth_min_border_magnitude=0.0)
    )
    assert x_extent(unguarded.lines[0])[1] > 400  # without it the line runs on into the sky


# ---------------------------------------------------------------- generated scenes
# lines of 15-20 mm at 1.5-3 m seen with f = 1000 px: 5-13 px thick, in front of trees, walls and
# poles
GROWTH_SCENES = dict(
    image_size=(640, 360),
    focal_px=1000.0,
    line_count=(1, 1),
    line_diameter_mm=(15.0, 20.0),
    line_distance_mm=(1500.0, 3000.0),
    view="oblique",
    trees=(2, 4),
    pole_probability=0.9,
)


@functools.cache
def grow_generated(seed):
    """Truncate the longest visible run of a generated line to its middle fifth and grow it back.

    Returns, per disparity (exact, stereo): the distances of the grown ends
    to the true visible ends, the share of the grown line on the truth's 5 px
    band and the length grown; None when the line has no long visible run.
    """
    import cv2
    from line_scene import candidate_from_polyline, generated_scene, visible_ends, visible_runs

    from pipeline.synthetic import SceneConfig

    pair, pre, features, depths, lines = generated_scene(
        seed, SceneConfig(**GROWTH_SCENES), stereo=True
    )
    line = lines[0]
    runs = visible_runs(line.seen, 100)
    if not runs:
        return None
    r0, r1 = max(runs, key=lambda r: r[1] - r[0])
    a, b = r0 + (r1 - r0) * 2 // 5, r0 + (r1 - r0) * 3 // 5
    cand = candidate_from_polyline(line.polyline[a : b + 1], line.diameter_px[a : b + 1], 1)
    band = (
        cv2.dilate(
            (pair.instance_mask_left == line.id).astype(np.uint8),
            cv2.getStructuringElement(cv2.MORPH_ELLIPSE, (11, 11)),
        )
        > 0
    )
    truth_ends = visible_ends(line.seen, line.polyline, a, b)
    out = {}
    for name, depth in depths.items():
        grown = grow_lines([cand], depth, features, pre, PARAMS).lines[0]
        ends = grown.centre[[0, -1]]
        reached = [float(np.min(np.linalg.norm(ends - e, axis=1))) for e in truth_ends]
        out[name] = (
            reached,
            float(band[grown.mask(band.shape)].mean()),
            grown.length_px - cand.length_px,
        )
    return out


@pytest.mark.slow
def test_growing_reaches_the_true_visible_ends_on_generated_scenes():
    """With exact disparity: >= 75 % of truncated ends grow back to within 10 px of the truth
    (measured 75 %, 9 of 12: seed 4's second end now stops 43 px short, where the range re-centred
    on the steps reached it within 6 px but left 3 % of the line off its band; 83 % then)."""
    reached, on_band = [], []
    for seed in range(6):
        case = grow_generated(seed)
        if case is not None:
            reached += case["exact"][0]
            on_band.append(case["exact"][1])
    assert len(reached) >= 8
    assert np.mean(np.array(reached) <= 10) >= 0.75, np.round(reached, 1)
    assert min(on_band) >= 0.95, on_band  # the grown lines stay on the true line (5 px band)


@pytest.mark.slow
def test_growing_on_generated_scenes_with_stereo_disparity_does_not_leave_the_line():
    """With the stereo matcher's disparity lines grow less far, but stay on the line (measured:
    median 447 px grown, at least 0.999 of each grown line on its band)."""
    on_band, grown = [], []
    for seed in range(6):
        case = grow_generated(seed)
        if case is not None:
            on_band.append(case["stereo"][1])
            grown.append(case["stereo"][2])
    assert np.median(grown) > 50, grown
    assert min(on_band) >= 0.85 and np.median(on_band) >= 0.97, on_band


def test_no_lines_and_cancel():
    from pipeline.errors import Cancelled
    from pipeline.progress import CancelToken

    curve = Curve(y=sag, x0=-10, x1=490, width=8)
    scene = render([curve])
    assert run(scene, []) == Growing(lines=())
    seen = []
    lines = [candidate(curve, 120, 220, 1), candidate(curve, 300, 400, 2)]
    grow_lines(
        lines,
        scene.depth,
        scene.features,
        scene.preprocessed,
        PARAMS,
        progress=lambda f, m: seen.append(f),
    )
    assert seen[0] == 0.0 and seen[-1] == 1.0 and seen == sorted(seen)
    token = CancelToken()
    token.cancel()
    with pytest.raises(Cancelled):
        grow_lines(lines, scene.depth, scene.features, scene.preprocessed, PARAMS, cancel=token)
