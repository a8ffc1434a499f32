"""Feature extraction (3.2.2): p-tile Canny thresholds, component size filter, direction cut."""

from __future__ import annotations

import math

import cv2
import numpy as np
import pytest

from pipeline.errors import InputError
from pipeline.feature_extraction import (
    canny_edges,
    extract_features,
    features_from_edge_map,
    p_tile_thresholds,
    ridge_centres,
    size_filtered_components,
)
from pipeline.parameters import Parameters

P = Parameters()


def textured_image(seed=0, shape=(240, 320)):
    rng = np.random.default_rng(seed)
    noise = rng.normal(128, 40, shape).astype(np.float32)
    return cv2.GaussianBlur(noise, (0, 0), 2.0) * 3


def polyline_edges(points, shape=(240, 320)):
    """A 1-px, 8-connected edge along a polyline."""
    img = np.zeros(shape, np.uint8)
    cv2.polylines(img, [np.round(np.asarray(points)).astype(np.int32)], False, 1, 1)
    return img > 0


@pytest.mark.parametrize("x", [0.7, 0.9])
def test_p_tile_leaves_one_minus_x_of_pixels_above_the_high_threshold(x):
    params = Parameters(canny_nonedge_fraction=x)
    fe = extract_features(textured_image(), params)
    mag = np.asarray(fe.gradient_magnitude)
    bin_width = mag.max() / params.canny_histogram_bins
    above = np.mean(mag > fe.threshold_high)
    # eq. 31: the first bin edge where the cumulative count reaches x
    assert above <= 1 - x + 1e-9
    assert np.mean(mag > fe.threshold_high - bin_width) > 1 - x
    assert above == pytest.approx(1 - x, abs=0.03)
    assert fe.threshold_low == pytest.approx(params.canny_low_ratio * fe.threshold_high)


def test_p_tile_thresholds_on_a_known_histogram():
    mag = np.repeat(np.arange(10, dtype=np.float32), 10)  # 10 values, 10 pixels each, max 9
    high, low = p_tile_thresholds(mag, 0.7, 0.4, 10)
    # bins of width 0.9: values 0..6 fill the first seven bins, 70 % of the pixels
    assert high == pytest.approx(7 / 10 * 9)
    assert low == pytest.approx(0.4 * high)
    assert p_tile_thresholds(np.zeros((4, 4), np.float32), 0.7, 0.4, 64) == (0.0, 0.0)


def test_canny_compares_the_same_magnitude_as_the_histogram():
    """Steps clearly above the high threshold are edges, steps below the low one are not."""
    h, w = 200, 600
    img = np.zeros((h, w), np.float32)
    img[:, :300] = textured_image(1, (h, 300))[:, :300] * 0.5
    heights = np.geomspace(2, 300, 12)
    columns = 310 + 24 * np.arange(len(heights))
    level = 0.0
    for c, step in zip(columns, heights, strict=True):
        level += step
        img[:, c:] = level
    img[:, 300:] -= level / 2
    fe = extract_features(img, P)
    mag = np.asarray(fe.gradient_magnitude)
    edges = np.asarray(fe.edge_map_initial)
    inner = slice(20, h - 20)
    strong = weak = 0
    for c in columns:
        peak = mag[inner, c - 3 : c + 3].max()
        found = edges[inner, c - 3 : c + 3].any(axis=1).mean()
        if peak > 1.05 * fe.threshold_high:
            strong += 1
            assert found > 0.95, (
                f"step at x={c} (|grad| {peak:.1f} > high {fe.threshold_high:.1f}) missed"
            )
        elif peak < 0.95 * fe.threshold_low:
            weak += 1
            assert found == 0, (
                f"step at x={c} (|grad| {peak:.1f} < low {fe.threshold_low:.1f}) detected"
            )
    assert strong >= 2 and weak >= 2


def test_gradient_magnitude_does_not_depend_on_where_the_heap_puts_arrays():
    """The same image gives the same bits whatever memory its temporaries land in.

    glibc hands out arrays at varying alignments once freed blocks are reused;
    cv2.magnitude's vector path rounded by alignment (22 differing pixels over
    12 runs on this image), which made a pair's features depend on the run.
    """
    rng = np.random.default_rng(0)
    img = cv2.GaussianBlur(rng.uniform(0, 255, (1080, 1920)).astype(np.float32), (0, 0), 3)
    reference = np.array(canny_edges(img, P)[0])
    held = []
    for _ in range(12):
        held.append(np.empty(int(rng.integers(1, 400_000)), np.uint8))
        assert np.array_equal(canny_edges(img, P)[0], reference)


def test_small_components_are_removed_before_and_after_the_cut():
    edges = np.zeros((100, 200), bool)
    edges[10, 10:25] = True  # 15 px: removed
    edges[50, 10:150] = True  # kept
    labels = size_filtered_components(edges, 20)
    removed = edges & (labels == 0)
    assert labels.max() == 1 and removed[10, 10:25].all() and not removed[50].any()
    fe = features_from_edge_map(edges, P)
    assert fe.n_components == 1
    assert np.array_equal(fe.edge_map, fe.labels > 0)
    assert np.asarray(fe.removed_small_initial)[10, 10:25].all()


def _v_points(vertex, arm1, arm2, angle1, angle2):
    vx, vy = vertex
    a = (vx + arm1 * math.cos(angle1), vy + arm1 * math.sin(angle1))
    b = (vx + arm2 * math.cos(angle2), vy + arm2 * math.sin(angle2))
    return [a, vertex, b]


@pytest.mark.parametrize("arm", [60, 61, 62, 63, 64, 65, 66])
@pytest.mark.parametrize("opening", [40, 90, 140])
def test_direction_cut_splits_a_v_at_its_vertex(arm, opening):
    vertex = (160, 170)
    half = math.radians(opening) / 2
    pts = _v_points(vertex, arm + 13, arm, -math.pi / 2 - half, -math.pi / 2 + half)
    fe = features_from_edge_map(polyline_edges(pts), P)
    assert fe.n_components == 2
    assert len(fe.cut_points) >= 1
    distance = np.linalg.norm(np.asarray(fe.cut_points, float) - vertex, axis=1).min()
    assert distance <= 2.0, f"cut {distance:.1f} px from the vertex"
    # each arm is one component
    labels = np.asarray(fe.labels)
    for end in (pts[0], pts[2]):
        probe = labels[
            int(round(end[1])) - 3 : int(round(end[1])) + 4,
            int(round(end[0])) - 3 : int(round(end[0])) + 4,
        ]
        assert probe.max() > 0


@pytest.mark.parametrize("radius", [60, 150, 400])
def test_direction_cut_leaves_a_smooth_arc_whole(radius):
    t = np.linspace(math.radians(200), math.radians(200) + 150 / radius * 1.5, 400)
    pts = np.stack([160 + radius * np.cos(t), 120 + radius * np.sin(t) + radius * 0.9], 1)
    pts[:, 1] -= pts[:, 1].min() - 20
    pts[:, 0] -= pts[:, 0].min() - 20
    edges = polyline_edges(pts, shape=(300, 400))
    fe = features_from_edge_map(edges, P)
    assert fe.n_components == 1
    assert len(fe.cut_points) == 0
    assert np.array_equal(fe.edge_map, edges)


def test_direction_cut_keeps_the_straight_through_pair_of_a_t_junction():
    edges = polyline_edges([(20, 60), (300, 60)])
    edges |= polyline_edges([(160, 61), (160, 200)])
    fe = features_from_edge_map(edges, P)
    labels = np.asarray(fe.labels)
    bar = labels[60, 25:295]
    assert (bar > 0).mean() > 0.97 and len(set(bar[bar > 0])) == 1, "the bar was split"
    stem = labels[70:195, 160]
    assert (stem > 0).all() and stem[0] != bar[bar > 0][0], "the stem is still joined to the bar"
    assert np.asarray(fe.cut_at_bifurcation).any()


def test_direction_cut_on_an_image_cuts_both_borders_of_a_bent_band():
    img = np.full((240, 320), 220, np.float32)
    cv2.polylines(img, [np.array([(20, 30), (160, 200), (300, 30)], np.int32)], False, 40, 6)
    fe = extract_features(img, P)
    # each border of the band bends at the vertex: no component crosses it
    labels = np.asarray(fe.labels)
    left = set(np.unique(labels[:, :140])) - {0}
    right = set(np.unique(labels[:, 180:])) - {0}
    assert left and right and not (left & right)


def test_bad_input_is_a_user_error():
    with pytest.raises(InputError):
        extract_features(np.zeros((10,)), P)
    bad = np.zeros((20, 20), np.float32)
    bad[3, 3] = np.nan
    with pytest.raises(InputError):
        extract_features(bad, P)


def test_result_is_read_only():
    fe = extract_features(textured_image(), P)
    with pytest.raises(ValueError):
        np.asarray(fe.labels)[0, 0] = 5


def test_a_flat_image_has_no_edges_and_no_smoothing_is_allowed():
    fe = extract_features(np.full((50, 60), 7.0, np.float32), P)
    assert (
        fe.threshold_high == 0
        and not np.asarray(fe.edge_map_initial).any()
        and fe.n_components == 0
    )
    sharp = Parameters(canny_gaussian_sigma=0.0)
    img = np.zeros((60, 80), np.float32)
    img[:, 40:] = 100
    fe = extract_features(img, sharp)
    assert fe.smoothing_sigma == 0 and np.asarray(fe.edge_map_initial)[:, 38:42].any(axis=1).all()


# --------------------------------------------------------------------------- thin-wire ridges
@pytest.mark.parametrize("wire", [20.0, 230.0])
@pytest.mark.parametrize("angle", [0.0, 0.35, math.pi / 4, 1.2])
def test_ridge_centres_follow_a_thin_line_once(wire, angle):
    """A 1-2 px line (anti-aliased) gives one ridge; the other-polarity lobes of wider lines lie
    beyond sqrt(3) sigma and stay (those lines have two Canny borders)."""
    shape = (200, 320)
    g = np.full(shape, 120.0, np.float32)
    t = np.linspace(-140, 140, 400)
    centre = np.stack([160 + t * math.cos(angle), 100 + t * math.sin(angle)], 1)
    centre = centre[(centre[:, 1] > 5) & (centre[:, 1] < shape[0] - 6)]
    cv2.polylines(g, [np.round(centre * 16).astype(np.int32)], False, wire, 1, cv2.LINE_AA, shift=4)
    labels = ridge_centres(g, P)
    ys, xs = np.nonzero(labels)
    assert len(np.unique(labels[ys, xs])) == 1  # one piece, no parallel lobe beside it
    # every ridge pixel lies on the line, and the ridge spans it
    normal = np.array([-math.sin(angle), math.cos(angle)])
    offset = (np.stack([xs, ys], 1) - [160, 100]) @ normal
    assert np.abs(offset).max() <= 1.0
    along = (np.stack([xs, ys], 1) - [160, 100]) @ np.array([math.cos(angle), math.sin(angle)])
    extent = (centre - [160, 100]) @ np.array([math.cos(angle), math.sin(angle)])
    assert along.max() - along.min() >= 0.95 * (extent.max() - extent.min())


@pytest.mark.parametrize("angle", [0.0, 0.35, math.pi / 4, 1.2, math.pi / 2])
def test_ridge_normal_at_a_thin_lines_centre_is_across_it(angle):
    """The unit normal computed only at the pixels that need it (the eigenvector of the Hessian's
    larger eigenvalue) points across the line, down (right when horizontal), and is a unit vector;
    l1 < 0 on a bright line."""
    from pipeline.feature_extraction import _ridge_strength

    shape = (200, 320)
    g = np.full(shape, 60.0, np.float32)
    t = np.linspace(-140, 140, 400)
    centre = np.stack([160 + t * math.cos(angle), 100 + t * math.sin(angle)], 1)
    cv2.polylines(
        g, [np.round(centre * 16).astype(np.int32)], False, 230.0, 1, cv2.LINE_AA, shift=4
    )
    strength, bright, normal_at = _ridge_strength(g, P.ridge_sigma)
    near = (
        np.abs(
            (np.indices(shape)[::-1].reshape(2, -1).T - [160, 100])
            @ [
                -math.sin(angle),
                math.cos(angle),
            ]
        ).reshape(shape)
        < 0.5
    )
    near[:20], near[-20:], near[:, :20], near[:, -20:] = False, False, False, False
    at = np.nonzero(near & (strength > 0.5 * strength[near].max()))
    assert len(at[0]) > 50
    nx, ny = normal_at(at)
    np.testing.assert_allclose(np.hypot(nx, ny), 1.0, atol=1e-5)
    across = np.round([-math.sin(angle), math.cos(angle)], 12)
    across = across if across[1] > 0 or (across[1] == 0 and across[0] > 0) else -across
    assert np.all(nx * across[0] + ny * across[1] > 0.95)  # within 18 degrees (pixel steps)
    assert np.all(ny >= 0) and bright[at].all()


def test_ridge_centres_are_off_at_sigma_zero_and_on_flat_images():
    g = textured_image()
    assert not ridge_centres(g, Parameters(ridge_sigma=0)).any()
    assert not extract_features(g, Parameters(ridge_sigma=0)).ridge_labels.any()
    assert not ridge_centres(np.full((50, 60), 7.0), P).any()
