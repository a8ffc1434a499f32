"""2D energy line detection (3.2.3): rotated parabola fit, parallel borders, validation, and the
rate on scenes."""

from __future__ import annotations

import math

import cv2
import numpy as np
import pytest

from pipeline import detection_2d as d2
from pipeline.curve_fit import fit_groups, fit_rotated_parabola
from pipeline.detection_2d import detect_2d
from pipeline.errors import Cancelled, ParameterError
from pipeline.feature_extraction import extract_features, features_from_edge_map, remap_points
from pipeline.lines import BorderFit
from pipeline.parameters import Parameters
from pipeline.progress import CancelToken

P = Parameters()
SHAPE = (200, 360)


def curve_edges(points, shape=SHAPE):
    img = np.zeros(shape, np.uint8)
    cv2.polylines(img, [np.round(np.asarray(points)).astype(np.int32)], False, 1, 1)
    return img > 0


def parallel_curves(gap, shape=SHAPE, slope=0.0):
    """A gently curved border and its copy ``gap`` px below (along y), as edge maps."""
    x = np.arange(30, 330, 0.5)
    y = 70 + 0.0015 * (x - 180) ** 2 + slope * (x - 30)
    top = np.stack([x, y], 1)
    bottom = np.stack([x, 70 + 0.0015 * (x - 180) ** 2 + gap], 1)
    return curve_edges(top, shape), curve_edges(bottom, shape)


# --------------------------------------------------------------------------- curve fit
@pytest.mark.parametrize("seed", range(8))
def test_parabola_fit_recovers_a_rotated_shifted_parabola(seed):
    rng = np.random.default_rng(seed)
    step = P.parabola_angle_step
    angle = rng.uniform(0, math.pi)
    half = rng.uniform(100, 250)
    a2 = rng.uniform(40, 80) * rng.choice([-1, 1]) / half**2  # 40-80 px of sag over the half length
    vertex_u = rng.uniform(-0.5, 0.5) * half  # vertex inside the arc, anywhere along it
    truth = BorderFit(angle, (rng.uniform(-50, 50), -2 * a2 * vertex_u, a2), 0.0, (-half, half))
    u = rng.uniform(-half, half, 1000)
    noise = 0.3
    uv = np.stack([u, truth.v(u) + rng.normal(0, noise, len(u))], 1)
    shift = rng.uniform(200, 800, 2)
    xy = truth.from_rotated(uv) + shift
    fit = fit_rotated_parabola(xy, step)
    # v = a0 + a1 u + a2 u^2 at alpha is the same family as at alpha + pi: compare mod pi
    assert abs((fit.angle - angle + math.pi / 2) % math.pi - math.pi / 2) <= step + 1e-9
    # the fitted curve lies within 0.5 px of the true one over the fitted interval
    back = truth.to_rotated(fit.points(1.0) - shift)
    inside = np.abs(back[:, 0]) < half
    assert inside.sum() > half
    assert np.abs(back[inside, 1] - truth.v(back[inside, 0])).max() < 0.5
    assert fit.mse == pytest.approx(noise**2, rel=0.3)


def _arc(curvature, angle, length, noise, seed):
    rng = np.random.default_rng(seed)
    t = np.linspace(-length / 2, length / 2, int(length * 1.3))
    pts = np.stack([t, curvature * t**2], 1) @ np.array(
        [[math.cos(angle), math.sin(angle)], [-math.sin(angle), math.cos(angle)]]
    )
    return pts + rng.normal(0, noise, pts.shape) + 1000


@pytest.mark.parametrize(
    "curvature, angle, length, noise",
    [
        (0.0004, 0.93, 300, 0.5),  # weakly curved: the best rotation is not the true one
        (0.0, math.pi / 4, 700, 0.3),  # long and straight, diagonal
        (0.0, 1.55, 900, 0.3),  # long and straight, near vertical
        (0.002, 2.8, 400, 0.3),
        (0.0, 0.2, 60, 2.0),  # short and rough
    ],
)
def test_fit_keeps_the_rotation_with_the_smallest_least_squares_residual(
    curvature, angle, length, noise
):
    """Against a plain lstsq at every rotation (eq. 40-45)."""
    pts = _arc(curvature, angle, length, noise, 245)
    residuals = []
    for a in np.arange(180) * P.parabola_angle_step:
        c, s = math.cos(a), math.sin(a)
        u, v = pts[:, 0] * c + pts[:, 1] * s, -pts[:, 0] * s + pts[:, 1] * c
        residuals.append(
            np.linalg.lstsq(np.stack([np.ones_like(u), u, u * u], 1), v, rcond=None)[1][0]
        )
    fit = fit_rotated_parabola(pts, P.parabola_angle_step)
    assert fit.mse == pytest.approx(min(residuals) / len(pts), rel=1e-6)
    k = round(fit.angle / P.parabola_angle_step)
    assert residuals[k] == pytest.approx(min(residuals), rel=1e-6)


def test_fit_of_many_sets_at_once_matches_one_by_one():
    rng = np.random.default_rng(3)
    sets = [rng.normal(size=(40, 2)) * [30, 3] + rng.uniform(0, 500, 2) for _ in range(5)]
    xy = np.concatenate(sets)
    group = np.repeat(np.arange(5), 40)
    many = fit_groups(xy, group, 5, P.parabola_angle_step)
    for g, pts in enumerate(sets):
        one = fit_rotated_parabola(pts, P.parabola_angle_step)
        assert many.angle[g] == pytest.approx(one.angle)
        assert many.mse[g] == pytest.approx(one.mse, rel=1e-6)


def test_a_long_straight_staircase_is_fitted_along_itself():
    t = np.arange(0, 1500)
    for angle in (0.3, math.pi / 4, 1.0, 1.5, 2.4):
        xy = np.stack([np.round(t * math.cos(angle)), np.round(t * math.sin(angle))], 1)
        fit = fit_rotated_parabola(xy, P.parabola_angle_step)
        assert abs((fit.angle - angle + math.pi / 2) % math.pi - math.pi / 2) < math.radians(2)
        assert fit.mse < 0.2


# --------------------------------------------------------------------------- parallel borders
def test_parallel_border_search_finds_two_curves_6px_apart():
    top, bottom = parallel_curves(6)
    det = detect_2d(features_from_edge_map(top | bottom, P), P)
    assert len(det.candidates) == 1
    line = det.candidates[0]
    assert np.median(line.thickness_px) == pytest.approx(6, abs=0.6)
    assert len(line.pairs) >= 0.9 * min(len(line.border1), len(line.border2))
    # the centre curve runs midway
    c = line.centre
    expected = 70 + 0.0015 * (c[:, 0] - 180) ** 2 + 3
    assert np.abs(c[:, 1] - expected).max() <= 1.5
    # the other border is not reported again as its own candidate
    assert any(r.test == d2.TEST_DUPLICATE for r in det.rejections)
    assert det.candidate_components and det.border_fit(det.candidate_components[0]).mse <= 1


def test_parallel_border_search_on_an_image_of_a_dark_band():
    img = np.full(SHAPE, 210, np.float32)
    x = np.arange(20, 340)
    pts = np.stack([x, 90 + 0.001 * (x - 180) ** 2], 1)
    cv2.polylines(img, [np.round(pts).astype(np.int32)], False, 50, 5)
    img += np.random.default_rng(0).normal(0, 1.5, img.shape).astype(np.float32)
    det = detect_2d(extract_features(img, P), P)
    assert len(det.candidates) == 1
    assert 4 <= np.median(det.candidates[0].thickness_px) <= 8


def test_curves_with_edges_between_them_are_rejected():
    top, bottom = parallel_curves(6)
    specks = np.zeros(SHAPE, bool)
    xs = np.arange(40, 320, 6)
    ys = np.round(70 + 0.0015 * (xs - 180) ** 2 + 3).astype(int)
    specks[ys, xs] = True  # too small for E_filtered, but edges of Canny's map
    features = features_from_edge_map(top | bottom | specks, P)
    assert not np.asarray(features.edge_map)[ys, xs].any()
    det = detect_2d(features, P)
    assert det.candidates == ()
    centre = [r for r in det.rejections if r.test == d2.TEST_CENTRE_EDGES]
    assert centre and all(r.measured > P.max_centre_edge_fraction for r in centre)
    # without the specks the same pair is a candidate
    assert len(detect_2d(features_from_edge_map(top | bottom, P), P).candidates) == 1


def test_a_dashed_edge_between_the_curves_breaks_the_pair():
    top, bottom = parallel_curves(8)
    dashes = np.zeros(SHAPE, bool)
    for x0 in range(40, 320, 60):
        x = np.arange(x0, x0 + 28, 0.5)
        dashes |= curve_edges(np.stack([x, 70 + 0.0015 * (x - 180) ** 2 + 4], 1))
    det = detect_2d(features_from_edge_map(top | bottom | dashes, P), P)
    assert not any(np.median(c.thickness_px) > 6 for c in det.candidates)


def test_borders_whose_slopes_differ_fail_eq_48():
    x = np.arange(30, 92, 0.5)
    b1 = curve_edges(np.stack([x, np.full_like(x, 100.0)], 1))
    b2 = curve_edges(np.stack([x, 102 + 0.28 * (x - 30)], 1))
    det = detect_2d(features_from_edge_map(b1 | b2, P), P)
    assert det.candidates == ()
    diff = [r for r in det.rejections if r.test == d2.TEST_DIFF]
    assert diff and diff[0].measured == pytest.approx(0.28, abs=0.04)
    lenient = P.replace(max_diff_curvature=0.35)
    assert len(detect_2d(features_from_edge_map(b1 | b2, lenient), lenient).candidates) == 1


def test_border_validation_rejects_rough_and_steep_components():
    rough = np.zeros(SHAPE, bool)
    x = np.arange(20, 200)
    rough[np.round(60 + 4 * np.sign(np.sin(x / 3.0))).astype(int), x] = True
    rough = cv2.dilate(rough.astype(np.uint8), np.ones((1, 2), np.uint8)) > 0
    t = np.linspace(-1, 1, 200)
    steep = curve_edges(np.stack([250 + 60 * t, 120 + 70 * t**2], 1))
    labels = np.zeros(SHAPE, np.int32)
    labels[rough] = 1
    labels[steep] = 2
    features = features_from_edge_map(rough | steep, P)
    # feed the components as they are (no direction cut) to test the border validation alone
    features = type(features)(**{**features.__dict__, "labels": labels})
    det = detect_2d(features, P)
    tests = {r.subject_id: r for r in det.rejections}
    assert tests[1].test == d2.TEST_B1_MSE and tests[1].measured > P.max_fit_mse
    assert tests[2].test == d2.TEST_B1_SLOPE and tests[2].measured >= P.max_border_slope


def test_every_component_is_a_candidate_or_a_rejection_with_a_reason():
    img = np.full((240, 320), 200, np.float32)
    rng = np.random.default_rng(2)
    for _ in range(25):
        p = rng.uniform(0, 320, (2, 2)).astype(np.int32)
        cv2.line(
            img,
            tuple(map(int, p[0])),
            tuple(map(int, p[1])),
            float(rng.uniform(0, 255)),
            int(rng.integers(1, 7)),
        )
    features = extract_features(img, P)
    det = detect_2d(features, P)
    edges = [r.subject_id for r in det.rejections if r.subject == "component"]
    edges += [c for c in det.candidate_components if c > 0]
    assert sorted(edges) == list(range(1, features.n_components + 1))
    ridges = [r.subject_id for r in det.rejections if r.subject == "ridge"]
    ridges += [-c for c in det.candidate_components if c < 0]
    assert len(set(ridges)) == len(ridges) and set(ridges) <= set(np.unique(features.ridge_labels))
    for r in det.rejections:
        assert r.stage == "2D detection" and r.subject in ("component", "ridge")
        assert len(r.pixels) > 0 and np.isfinite(r.measured) and r.describe()


def test_progress_and_cancel():
    top, bottom = parallel_curves(6)
    features = features_from_edge_map(top | bottom, P)
    seen = []
    detect_2d(features, P, progress=lambda f, m: seen.append(f))
    assert seen[0] == 0.0 and seen[-1] == 1.0 and seen == sorted(seen)
    token = CancelToken()
    token.cancel()
    with pytest.raises(Cancelled):
        detect_2d(features, P, cancel=token)


def test_empty_edge_map():
    det = detect_2d(features_from_edge_map(np.zeros(SHAPE, bool), P), P)
    assert det.candidates == () and det.rejections == ()


# --------------------------------------------------------------------------- generated scenes
def true_positive_rate(candidates, instances, tolerance_px=5, min_on_truth=0.9):
    """Chapter 4: a detection is correct when >= 90 % of its pixels lie on the truth dilated 5 px;
    several detections on one true line count once. Returns (lines found, lines, false
    positives)."""
    disc = cv2.getStructuringElement(
        cv2.MORPH_ELLIPSE, (2 * tolerance_px + 1, 2 * tolerance_px + 1)
    )
    ids = [int(i) for i in np.unique(instances) if i]
    bands = {i: cv2.dilate((instances == i).astype(np.uint8), disc) > 0 for i in ids}
    union = np.zeros(instances.shape, bool)
    for band in bands.values():
        union |= band
    found, false_positives = set(), 0
    for line in candidates:
        mask = line.mask(instances.shape)
        if union[mask].mean() < min_on_truth:
            false_positives += 1
            continue
        found.add(max(ids, key=lambda i: np.count_nonzero(bands[i] & mask)))
    return len(found), len(ids), false_positives


@pytest.mark.slow
def test_2d_true_positive_rate_on_generated_scenes():
    from pipeline.preprocessing import preprocess_image
    from pipeline.synthetic import SceneConfig, generate_pair

    config = SceneConfig(image_size=(960, 540))
    found = total = 0
    for seed in range(10):
        pair = generate_pair(100 + seed, config)
        pre = preprocess_image(np.asarray(pair.left_rgb), P)
        det = detect_2d(extract_features(pre.enhanced, P), P)
        f, t, _ = true_positive_rate(det.candidates, np.asarray(pair.instance_mask_left))
        found += f
        total += t
    assert total >= 10
    assert found / total >= 0.95, f"2D TPR {found}/{total}"


@pytest.mark.parametrize("angle_deg", [45, 135, 30])
@pytest.mark.parametrize("width", [5, 7])
def test_diagonal_dark_lines_are_found(angle_deg, width):
    """At 45 degrees the normal search reaches only diagonal pixels: offsets 3 and 5 are one step
    apart."""
    h, w = 360, 540
    img = np.full((h, w), 150, np.float32) + np.random.default_rng(1).normal(0, 6, (h, w)).astype(
        np.float32
    )
    c, s = math.cos(math.radians(angle_deg)), math.sin(math.radians(angle_deg))
    p0 = (int(w / 2 - 400 * c), int(h / 2 - 400 * s))
    p1 = (int(w / 2 + 400 * c), int(h / 2 + 400 * s))
    cv2.line(img, p0, p1, 60, width)
    truth = np.zeros((h, w), np.uint8)
    cv2.line(truth, p0, p1, 1, width + 10)
    det = detect_2d(extract_features(img, P), P)
    on_truth = [cand for cand in det.candidates if truth[cand.mask((h, w))].mean() >= 0.9]
    assert on_truth, [r.describe() for r in det.rejections if len(r.pixels) > 300]


# --------------------------------------------------------------------------- thin-wire ridges
def thin_wire_scene(seed, wire, shape=(240, 480)):
    """A 1 px anti-aliased wire (a sagging parabola across the image) over foliage-like texture;
    returns G, the 5 px tolerance band around the wire and the wire's length."""
    rng = np.random.default_rng(seed)
    texture = cv2.GaussianBlur(rng.normal(0, 1, shape).astype(np.float32), (0, 0), 3.0)
    g = 90 + 25 * texture / texture.std()
    x = np.arange(0, shape[1], 0.25)
    y = 60 + 0.0008 * (x - 0.6 * shape[1]) ** 2 + 0.12 * x
    points = np.round(np.stack([x, y], 1) * 16).astype(np.int32)
    cv2.polylines(g, [points], False, float(wire), 1, cv2.LINE_AA, shift=4)
    band = np.zeros(shape, np.uint8)
    cv2.polylines(band, [points], False, 1, 6, shift=4)
    return np.clip(g, 0, 255), band > 0, float(np.sum(np.hypot(np.diff(x), np.diff(y))))


def _correct_shares(g, band, length, params):
    det = detect_2d(extract_features(g, params), params)
    return det, [
        c.length_px / length for c in det.candidates if band[c.mask(g.shape)].mean() >= 0.9
    ]


WIRE_SCENES = [(seed, wire) for wire in (200, 0) for seed in range(6)]


@pytest.mark.parametrize("seed, wire", WIRE_SCENES)
def test_a_one_pixel_wire_over_texture_is_found_long_only_with_ridges(seed, wire):
    g, band, length = thin_wire_scene(seed, wire)
    _, shares = _correct_shares(g, band, length, P)
    assert max(shares) >= 0.6  # measured: 0.64 (dark, seed 1), 0.92, else the whole wire
    # the method as published (Canny border pairs only) finds short pieces of it at best
    _, published = _correct_shares(g, band, length, Parameters(ridge_sigma=0))
    assert max(published, default=0.0) < 0.4  # measured: at most 0.26


def test_a_one_pixel_wire_over_texture_becomes_one_whole_candidate():
    whole = 0
    for seed, wire in WIRE_SCENES:
        g, band, length = thin_wire_scene(seed, wire)
        det = detect_2d(extract_features(g, P), P)
        spans = [
            c
            for c in det.candidates
            if c.length_px >= 0.95 * length and band[c.mask(g.shape)].mean() >= 0.9
        ]
        assert len(spans) <= 1
        if spans:
            assert np.median(spans[0].thickness_px) <= 4
        whole += len(spans)
    # measured with ridge_link_gap = 4 px: 10 of 12 (two dark wires stay in two pieces, whose ends
    # the direction cut left 4.5 px apart)
    assert whole >= 10


def test_ridge_candidates_are_off_in_the_dissertation_preset_and_traceable():
    preset = Parameters.load("resources/presets/dissertation.json")
    assert preset.ridge_sigma == 0
    g, band, length = thin_wire_scene(0, 200)
    features = extract_features(g, preset)
    assert not features.ridge_labels.any()
    assert all(c > 0 for c in detect_2d(features, preset).candidate_components)
    det = detect_2d(extract_features(g, P), P)
    ridge = [
        c for c, label in zip(det.candidates, det.candidate_components, strict=True) if label < 0
    ]
    assert ridge and [c.id for c in det.candidates] == list(range(1, len(det.candidates) + 1))
    for r in det.rejections:
        if r.subject == "ridge":
            assert r.test.startswith("ridge") and len(r.pixels) and r.describe()


@pytest.mark.parametrize("name, value", [("ridge_sigma", -1.0), ("ridge_link_gap", -2.0)])
def test_ridge_parameters_are_validated(name, value):
    with pytest.raises(ParameterError, match=name):
        Parameters(**{name: value})


def test_ridge_border_samples_have_no_remap_size_limit():
    """Borders of ridges are sampled at (pixels x steps) points: more than remap's 32767 rows on a
    1080p image with many ridges; the samples equal remap's on small maps."""
    rng = np.random.default_rng(0)
    image = rng.uniform(0, 255, (120, 200)).astype(np.float32)
    xy = rng.uniform(-5, 205, (50_000, 2))
    got = remap_points(image, xy)
    want = [
        cv2.remap(
            image,
            part[:, None, 0].astype(np.float32),
            part[:, None, 1].astype(np.float32),
            cv2.INTER_LINEAR,
            borderMode=cv2.BORDER_REPLICATE,
        ).ravel()
        for part in np.array_split(xy, 10)
    ]
    assert np.array_equal(got, np.concatenate(want))
