"""The batched growing and merging give what one line / one pair at a time gives (issue 15).

Growing evaluates every line's tries in one batch per round and merging fits
every pair of a round in one pass; these tests compare against the
unbatched computation on scenes with exact truth (tests/line_scene.py).
"""

from __future__ import annotations

from types import SimpleNamespace

import cv2
import numpy as np
from line_scene import Curve, candidate, render, vertical_bar

from pipeline.growing import _grow_step, _knn_orders, _Scene, _start_growths, grow_lines
from pipeline.merging import _joint_fits, fit_borders
from pipeline.parameters import Parameters

PARAMS = Parameters()


def _sag(x):
    return 70 + 0.0008 * (x - 240) ** 2


def _rise(x):
    return 190 - 0.12 * x


def _step_fields(step):
    return (
        step.end,
        step.window,
        step.length_px,
        step.catheter_offset,
        step.knn_line_fraction,
        step.disparity,
        step.disparity_range,
        step.border_offsets,
        step.width_predicted,
        step.width_measured,
        step.score,
    )


def test_growing_several_lines_at_once_equals_growing_each_alone():
    """Lines of different lengths (so different windows M) and stops, grown together and one by
    one."""
    sag = Curve(y=_sag, x0=-10, x1=490, width=8)
    rise = Curve(y=_rise, x0=-10, x1=490, width=6, disparity=26.0)
    scene = render([sag, rise], [(vertical_bar(330, 345, 240), 40.0)])
    lines = [
        candidate(sag, 120, 220, 1),
        candidate(rise, 60, 110, 2),
        candidate(rise, 380, 460, 3),
        candidate(sag, 400, 425, 4),
    ]  # the last one is too short to grow
    together = grow_lines(lines, scene.depth, scene.features, scene.preprocessed, PARAMS)
    assert sum(len(r.steps) for r in together.records) > 20
    assert len({step.window for r in together.records for step in r.steps}) >= 2
    for k, line in enumerate(lines):
        alone = grow_lines([line], scene.depth, scene.features, scene.preprocessed, PARAMS)
        mine, ref = together.records[k], alone.records[0]
        np.testing.assert_array_equal(together.lines[k].pairs, alone.lines[0].pairs)
        np.testing.assert_array_equal(mine.added_pairs, ref.added_pairs)
        np.testing.assert_equal(
            [_step_fields(s) for s in mine.steps], [_step_fields(s) for s in ref.steps]
        )
        stops = [
            (r.test, r.measured, r.limit, r.pixels.tolist(), r.detail)
            for r in together.rejections
            if r.subject_id == together.lines[k].id
        ]
        assert stops == [
            (r.test, r.measured, r.limit, r.pixels.tolist(), r.detail) for r in alone.rejections
        ]


def test_growing_both_ends_in_one_batch_equals_growing_them_in_turn():
    """Lines long enough for disjoint windows step at both extremes in one batch; a reference
    steps every start, then every end, one line at a time (the method's order)."""
    sag = Curve(y=_sag, x0=-10, x1=490, width=8)
    rise = Curve(y=_rise, x0=-10, x1=490, width=6, disparity=26.0)
    scene = render([sag, rise], [(vertical_bar(330, 345, 240), 40.0)])
    lines = [candidate(sag, 120, 220, 1), candidate(rise, 60, 110, 2), candidate(rise, 380, 460, 3)]
    grown = grow_lines(lines, scene.depth, scene.features, scene.preprocessed, PARAMS)
    state_scene = _Scene(
        disparity=scene.depth.disparity_map,
        edge_map=scene.edge_map,
        magnitude=scene.magnitude.astype(np.float32),
        rgb=scene.rgb,
        focal_px=1000.0,
        baseline=30.0,
        max_disparity=scene.depth.max_disparity,
    )
    states = _start_growths(state_scene, lines, PARAMS)  # the references grow_lines compares with
    assert all(s.plane is not None and np.all(np.isfinite(s.own_width)) for s in states)
    both_at_once = 0
    while any(a for s in states for a in s.active):
        both_at_once += sum(
            s.active[0] and s.active[1] and len(s.pairs) >= 2 * PARAMS.growth_window for s in states
        )
        for end in (0, 1):
            for state in [s for s in states if s.active[end]]:
                state.apply(end, _grow_step(state_scene, [(state, end)], PARAMS)[0], PARAMS)
    assert both_at_once >= 5  # the shared batch is exercised
    for record, line, state in zip(grown.records, grown.lines, states, strict=True):
        np.testing.assert_array_equal(line.pairs, state.pairs)
        np.testing.assert_equal(
            [_step_fields(s) for s in record.steps], [_step_fields(s) for s in state.steps]
        )
        stops = [
            (r.test, r.measured, r.limit, r.pixels.tolist())
            for r in grown.rejections
            if r.subject_id == line.id
        ]
        assert stops == [
            (s.test, s.measured, s.limit, np.rint(s.pixels).astype(np.int32).tolist())
            for s in state.stops
        ]
    assert sum(len(s.steps) for s in states) > 20


def test_joint_fits_of_a_round_equal_each_pair_fitted_alone():
    rng = np.random.default_rng(3)
    joints = []
    for _ in range(5):
        x = np.arange(rng.integers(40, 300))
        y1 = np.rint(50 + 0.2 * x + 0.001 * x * x + rng.normal(0, 0.4, len(x)))
        b1 = np.stack([x, y1], 1).astype(np.int32)
        b2 = np.stack([x, y1 + 7], 1).astype(np.int32)
        joints.append(SimpleNamespace(border1=b1, border2=b2))
    for joint, fits in zip(joints, _joint_fits(joints, PARAMS.parabola_angle_step), strict=True):
        assert fits == fit_borders(joint.border1, joint.border2, PARAMS.parabola_angle_step)


def test_batched_knn_ranks_as_scikit_learns_classifier():
    """The brute-force KNN of growing against KNeighborsClassifier(kd_tree) on tries across a
    bend."""
    from sklearn.neighbors import KNeighborsClassifier

    curve = Curve(y=lambda x: 120 + 0.15 * np.maximum(x - 200, 0), x0=40, x1=300, width=8)
    s = render([curve])
    scene = _Scene(
        disparity=s.disparity.astype(np.float32),
        edge_map=s.edge_map,
        magnitude=s.magnitude,
        rgb=s.rgb,
        focal_px=1000.0,
        baseline=30.0,
        max_disparity=float(np.nanmax(s.disparity)),
    )
    line = candidate(curve, 100, 215, 1)
    windows, paths, normals = [], [], []
    for stop in (150, 190, 205, 215):  # windows ending before, at and past the bend
        pairs = line.pairs[(line.centre[:, 0] <= stop)][-40:]
        centre = 0.5 * (pairs[:, 0:2] + pairs[:, 2:4])
        direction = centre[-1] - centre[0]
        direction /= np.linalg.norm(direction)
        normal = np.array([-direction[1], direction[0]])
        t = np.arange(1, 21)[:, None]
        windows.append(pairs)
        normals.append(normal)
        paths.append([centre[-1] + t * direction + k * (t / 20) * normal for k in (8, -8)])
    tries = SimpleNamespace(
        windows=windows,
        centre=lambda b: 0.5 * (windows[b][:, 0:2] + windows[b][:, 2:4]),
        normal=np.array(normals),
        paths=np.array(paths),
        lengths=np.full(4, 20),
        ranges=np.full((4, 3), 20.0),
    )
    ranked = _knn_orders(scene, [(tries, b, [0, 1]) for b in range(4)], PARAMS)
    for b in range(4):
        window, centre, normal = windows[b], tries.centre(b), normals[b]
        sides = (window[:, 0:2], window[:, 2:4])
        offset = PARAMS.knn_outside_offset
        outside = [
            side + offset * (side - centre) / np.linalg.norm(side - centre, axis=1)[:, None]
            for side in sides
        ]
        train = scene.features(
            np.concatenate([centre, centre + normal, centre - normal] + outside), np.nan
        )
        labels = np.repeat([1, 0], [3 * len(centre), 2 * len(centre)])
        knn = KNeighborsClassifier(PARAMS.knn_neighbours, algorithm="kd_tree").fit(train, labels)
        proba = [knn.predict_proba(scene.features(p, 20.0))[:, 1] for p in paths[b]]
        counts = [float(np.mean(p > 0.5)) for p in proba]
        order = sorted(range(2), key=lambda c: (-counts[c], -float(np.sum(proba[c]))))
        assert ranked[b] == (order, counts)
    assert (
        len({tuple(r[1]) for r in ranked}) == 4
    )  # the tries differ: the comparison is not trivial


def test_twin_ratio_on_the_row_band_equals_it_on_the_whole_views():
    """Outputs give twin_ratio only the rows it samples (pipeline.outputs._row_band): same values
    for lines inside, touching and leaving the image, with and without a look-alike wire."""
    from pipeline.line_model import twin_ratio
    from pipeline.outputs import _row_band

    diagonal = Curve(y=lambda x: 20.3 + 0.8 * x + 0.0008 * x * x, x0=-10, x1=150, width=5)
    steep = Curve(y=lambda x: 2.2 * x - 600, x0=200, x1=400, width=4)  # leaves at top and bottom
    low = Curve(y=lambda x: 239 - 1.5 * (x - 60), x0=60, x1=90, width=4)  # from the last row
    view = render([diagonal, steep, low]).rgb
    grey = cv2.cvtColor(view, cv2.COLOR_RGB2GRAY).astype(np.float32)
    # the right view: the left one 18 px along the rows; then with a look-alike 9 px beside it
    plain = np.roll(grey, -18, axis=1)
    twinned = np.minimum(plain, np.roll(grey, -9, axis=1))
    ratios = []
    for right in (plain, twinned):
        for curve in (diagonal, steep, low):
            centre = curve.points(curve.x0, curve.x1, 1.0)
            d = np.full(len(centre), 18.0)
            top, rows = _row_band(centre, grey.shape[0])
            band = twin_ratio(
                grey[rows].astype(np.float64),
                right[rows].astype(np.float64),
                centre - (0.0, float(top)),
                d,
                4.0,
            )
            whole = twin_ratio(grey, right, centre, d, 4.0)
            np.testing.assert_array_equal(band, whole)
            ratios.append(whole[0])
    assert np.all(np.isfinite(ratios))
    assert max(ratios[3:]) < min(
        ratios[:3]
    )  # the look-alike is seen: the comparison is not trivial


def _enhance_whole(L, gain_a, gain_b):
    """Eq. 28-30 on the whole image at once (what pipeline.preprocessing.enhance did before
    strips)."""
    h, w = L.shape
    padded = np.pad(L, 2, mode="edge")
    inner = padded[1 : h + 3, 1 : w + 3]
    sharp, bright = np.zeros((h, w), np.float32), np.zeros((h, w), np.float32)
    for di, dj in ((0, 1), (1, -1), (1, 0), (1, 1)):
        neighbour = padded[1 + di : h + 3 + di, 1 + dj : w + 3 + dj]
        x = (inner - neighbour) / np.float32(255.0)
        sharp_term = np.sign(x) * np.power(np.abs(x), np.float32(0.6), dtype=np.float32)
        bright_term = np.power(
            (inner + neighbour) / np.float32(510.0), np.float32(1.5), dtype=np.float32
        )
        here = (slice(1, h + 1), slice(1, w + 1))
        back = (slice(1 - di, h + 1 - di), slice(1 - dj, w + 1 - dj))
        sharp += sharp_term[here] - sharp_term[back]
        bright += bright_term[here] + bright_term[back]
    return (2.0 * L - np.float32(gain_a) * bright + np.float32(gain_b) * sharp).astype(np.float32)


def test_preprocessing_in_row_strips_equals_the_whole_image_at_once():
    """Lightness and enhancement run in strips of STRIP_ROWS rows: bit for bit the whole image's
    values, for heights below, at and across strip boundaries."""
    from pipeline.preprocessing import STRIP_ROWS, enhance, lab_lightness

    rng = np.random.default_rng(5)
    for height in (1, 7, STRIP_ROWS, STRIP_ROWS + 1, 3 * STRIP_ROWS - 2):
        rgb = rng.integers(0, 256, (height, 53, 3), dtype=np.uint8)
        rgb[:, 20:24] = (40, 40, 45)  # a dark wire: strong steps for the sharpness mask
        lab = cv2.cvtColor(rgb.astype(np.float32) / np.float32(255.0), cv2.COLOR_RGB2Lab)
        L = lab_lightness(rgb)
        np.testing.assert_array_equal(L, lab[:, :, 0] * np.float32(255.0 / 100.0))
        shade = rgb / 260.0 + 0.01  # float input, partly above 1
        lab = cv2.cvtColor(np.clip(shade, 0.0, 1.0).astype(np.float32), cv2.COLOR_RGB2Lab)
        np.testing.assert_array_equal(
            lab_lightness(shade), lab[:, :, 0] * np.float32(255.0 / 100.0)
        )
        for gains in ((35.0, 12.0), (10.0, 3.0)):
            np.testing.assert_array_equal(enhance(L, *gains), _enhance_whole(L, *gains))


def test_preprocessing_keeps_the_arrays_it_makes_and_copies_the_callers(monkeypatch):
    """No copy of L and G (one each per pair, not two), while the caller's writeable arrays are
    copied so the result stays frozen."""
    import pipeline.preprocessing as pre
    from pipeline.calibration import StereoCalibration

    made = {}
    originals = {name: getattr(pre, name) for name in ("lab_lightness", "enhance")}

    def recorder(name):
        def recorded(*args):
            made[name] = originals[name](*args)
            return made[name]

        return recorded

    for name in originals:
        monkeypatch.setattr(pre, name, recorder(name))
    rng = np.random.default_rng(2)
    left = rng.integers(0, 256, (40, 64, 3), dtype=np.uint8)
    right = np.roll(left, -3, axis=1)
    rig = StereoCalibration.ideal((64, 40), 80.0, 120.0, 32.0, 20.0, "mm")
    pair = pre.preprocess_pair(left, right, rig, PARAMS, rectified=True)
    assert pair.left_lightness is made["lab_lightness"] and pair.left_enhanced is made["enhance"]
    assert not pair.left_lightness.flags.writeable and not pair.left_enhanced.flags.writeable
    for given, kept in ((left, pair.left_rgb), (right, pair.right_rgb)):
        assert not np.shares_memory(given, kept) and not kept.flags.writeable
        np.testing.assert_array_equal(given, kept)


def _linked_one_at_a_time(xs, ys, piece, params):
    """:func:`pipeline.ridge_candidates._linked_pieces` as its text says: closest ends first, each
    join fitted alone on the lines as they stand (no batches, nothing remembered)."""
    from itertools import pairwise

    from scipy.spatial import cKDTree

    from pipeline.curve_fit import fit_groups

    n = int(piece.max()) + 1
    xy = np.stack([xs, ys], 1).astype(np.float64)
    fits = fit_groups(xy, piece, n, params.parabola_angle_step)
    u = xy[:, 0] * np.cos(fits.angle[piece]) + xy[:, 1] * np.sin(fits.angle[piece])
    order = np.lexsort((u, piece))
    start = np.searchsorted(piece[order], np.arange(n + 1))
    ends = xy[order[np.r_[start[:-1], start[1:] - 1]]]
    pairs = cKDTree(ends).query_pairs(params.ridge_link_gap, output_type="ndarray")
    pairs = pairs[(pairs[:, 0] % n) != (pairs[:, 1] % n)]
    gap = np.hypot(*(ends[pairs[:, 0]] - ends[pairs[:, 1]]).T)
    points = [xy[order[a:e]] for a, e in pairwise(start.tolist())]
    root = list(range(n))
    members = {k: [k] for k in range(n)}

    def find(k):
        while root[k] != k:
            k = root[k]
        return k

    for a, b in (pairs[np.argsort(gap, kind="stable")] % n).tolist():
        ra, rb = find(a), find(b)
        if ra == rb:
            continue
        union = np.concatenate([points[k] for k in members[ra] + members[rb]])
        fit = fit_groups(union, np.zeros(len(union), np.int64), 1, params.parabola_angle_step)
        if fit.valid(params.max_fit_mse, params.max_border_slope)[0]:
            root[rb] = ra
            members[ra] += members.pop(rb)
    roots = np.array([find(k) for k in range(n)])
    return np.unique(roots, return_inverse=True)[1][piece]


def test_linking_ridge_pieces_in_batches_equals_joining_them_one_at_a_time(monkeypatch):
    """The batched join of ridge pieces, which fits a union again only when one of its lines
    changed, joins exactly what joining the closest ends one at a time joins (3.2.3 addition;
    batches of 8 joins, so a few hundred pieces make many batches)."""
    import pipeline.ridge_candidates as ridge
    from pipeline.feature_extraction import extract_features
    from pipeline.preprocessing import preprocess_image
    from pipeline.ridge_candidates import _linked_pieces
    from pipeline.synthetic import SceneConfig, generate_pair

    # seed 12: a join there changes a line whose union with another was fitted before it changed
    pair = generate_pair(12, SceneConfig(image_size=(960, 540)))
    pre = preprocess_image(pair.left_rgb, PARAMS)
    labels = extract_features(pre.enhanced, PARAMS).ridge_labels
    ys, xs = np.nonzero(labels)
    piece = labels[ys, xs].astype(np.int64) - 1
    monkeypatch.setattr(ridge, "_LINK_BATCH", 8)
    linked = _linked_pieces(xs, ys, piece, PARAMS)
    assert piece.max() + 1 > 100
    assert linked.max() < piece.max()  # some were joined
    np.testing.assert_array_equal(linked, _linked_one_at_a_time(xs, ys, piece, PARAMS))


def test_dilation_read_at_pixels_equals_opencvs_whole_image_dilation():
    """Ridge pixels' owners (which border-pair candidate lies within 1 px) are read from the
    candidates' canvas dilated only at those pixels: what cv2.dilate of the whole canvas gives
    there, the image sides included."""
    from pipeline.lines import max_in_square

    rng = np.random.default_rng(5)
    canvas = np.zeros((60, 90), np.float32)
    for value in range(1, 30):
        y, x = rng.integers(0, 60), rng.integers(0, 90)
        canvas[y : y + rng.integers(1, 4), x : x + rng.integers(1, 6)] = value
    ys, xs = np.nonzero(np.ones_like(canvas, bool))  # every pixel, the sides and corners too
    whole = cv2.dilate(canvas, np.ones((3, 3), np.uint8))
    np.testing.assert_array_equal(max_in_square(canvas, xs, ys), whole[ys, xs])
