"""Synthetic pairs: truth checked against the images themselves, determinism, refused parameters."""

from __future__ import annotations

import json
import time

import cv2
import numpy as np
import pytest

from pipeline.errors import ParameterError
from pipeline.synthetic import MAX_LINES, SceneConfig, generate_pair
from pipeline.synthetic.scene import build_scene

SMALL = dict(image_size=(640, 360))


def _warp_error(pair, scale: float) -> tuple[float, int]:
    """Mean |left - right warped by scale * disparity| on textured, non-occluded pixels away from
    depth edges."""
    h, w = pair.disparity_left.shape
    xs, ys = np.meshgrid(np.arange(w, dtype=np.float32), np.arange(h, dtype=np.float32))
    match = xs - pair.disparity_left
    warped = cv2.remap(
        pair.right_rgb.astype(np.float32), xs - scale * pair.disparity_left, ys, cv2.INTER_LINEAR
    )
    zl = pair.depth_left
    zr = cv2.remap(pair.depth_right, match, ys, cv2.INTER_NEAREST)
    with np.errstate(invalid="ignore"):
        same = np.isfinite(zl) & (np.abs(zr - zl) < 0.01 * zl)
    log_depth = np.log(np.where(np.isfinite(zl), zl, 1e9)).astype(np.float32)
    edges = (
        np.abs(cv2.Sobel(log_depth, cv2.CV_32F, 1, 0))
        + np.abs(cv2.Sobel(log_depth, cv2.CV_32F, 0, 1))
    ) > 0.05
    edges = cv2.dilate(edges.astype(np.uint8), np.ones((5, 5), np.uint8)) > 0
    grey = cv2.cvtColor(pair.left_rgb, cv2.COLOR_RGB2GRAY).astype(np.float32)
    textured = np.abs(cv2.Sobel(grey, cv2.CV_32F, 1, 0)) > 20
    ok = same & ~edges & textured & (match >= 1) & (match < w - 2) & (pair.disparity_left >= 1.0)
    diff = np.abs(warped - pair.left_rgb.astype(np.float32)).mean(axis=2)
    return float(diff[ok].sum()), int(ok.sum())


def test_pair_has_the_contract_fields():
    pair = generate_pair(3, SceneConfig(**SMALL))
    w, h = 640, 360
    assert (
        pair.left_rgb.shape == pair.right_rgb.shape == (h, w, 3) and pair.left_rgb.dtype == np.uint8
    )
    assert pair.instance_mask_left.dtype == np.uint16 and pair.instance_mask_left.shape == (h, w)
    assert pair.disparity_left.dtype == np.float32 and np.isfinite(pair.disparity_left).all()
    assert pair.depth_left.dtype == np.float32
    cal = pair.calibration
    assert cal.unit == "mm" and cal.image_size == (w, h)
    assert cal.focal_px == pytest.approx(491.25 * w / 1920)
    assert cal.baseline == pytest.approx(30.0)
    assert cal.Q[0, 3] == pytest.approx(-881.25 * w / 1920) and cal.Q[1, 3] == pytest.approx(
        -556.68 * h / 1080
    )
    # disparity is f B / Z wherever a surface is seen, 0 on the sky
    seen = np.isfinite(pair.depth_left)
    assert np.allclose(
        pair.disparity_left[seen], cal.focal_px * 30.0 / pair.depth_left[seen], rtol=1e-5
    )
    assert (pair.disparity_left[~seen] == 0).all()
    assert pair.lines, "a default scene has at least one energy line"
    for line in pair.lines:
        assert line.polyline.shape[1] == 3 and 7.5 <= line.diameter <= 20.0
        assert line.visibility.shape == (len(line.polyline),)
        assert (pair.instance_mask_left == line.id).any()
        # visible vertices lie at 0.5-8 m (the nearest visible one at least), in front of the camera
        z = line.polyline[line.visibility, 2]
        assert z.min() >= 500 * 0.99
    json.dumps(pair.scene)
    assert pair.scene["seed"] == 3 and len(pair.scene["lines"]) == len(pair.lines)


def test_disparity_truth_reproduces_the_left_view_photometrically():
    config = SceneConfig(
        **SMALL,
        exposure_difference=0.0,
        white_balance_difference=0.0,
        jpeg_quality=0,
        wall_probability=1.0,
        view="horizontal",
        trees=(2, 3),
    )
    totals = {1.0: [0.0, 0], 0.5: [0.0, 0], 2.0: [0.0, 0]}
    for seed in (3, 4):
        pair = generate_pair(seed, config)
        for scale in totals:
            s, n = _warp_error(pair, scale)
            totals[scale][0] += s
            totals[scale][1] += n
    err = {k: s / max(n, 1) for k, (s, n) in totals.items()}
    assert totals[1.0][1] > 1000, "too few textured pixels to judge"
    noise = config.noise_sigma
    # the right view warped by the true disparity matches the left within the two views' noise
    assert err[1.0] < 2.0 * noise, err
    assert err[0.5] > 1.8 * err[1.0] and err[2.0] > 2.5 * err[1.0], err


def test_wire_thickness_in_pixels_is_f_w_over_z():
    config = SceneConfig(
        **SMALL,
        line_distance_mm=(500.0, 1200.0),
        line_diameter_mm=(15.0, 20.0),
        trees=(0, 0),
        wall_probability=0.0,
        fence_probability=0.0,
        line_count=(1, 2),
    )
    ratios = []
    for seed in range(3):
        pair = generate_pair(seed, config)
        for line in pair.lines:
            mask = (pair.instance_mask_left == line.id).astype(np.uint8)
            radius = 6
            disk = np.zeros((2 * radius + 1, 2 * radius + 1), np.uint8)
            cv2.circle(disk, (radius, radius), radius, 1, -1)
            counts = cv2.filter2D(
                mask.astype(np.float32), -1, disk.astype(np.float32), borderType=cv2.BORDER_CONSTANT
            )
            for (x, y), seen, dpx in zip(
                line.points_left, line.visibility, line.diameter_px, strict=True
            ):
                xi, yi = int(round(x)), int(round(y))
                if (
                    not seen
                    or not (radius <= xi < 640 - radius and radius <= yi < 360 - radius)
                    or dpx < 1.5
                ):
                    continue
                # a straight stretch of width t through the disc covers about 2 r t pixels
                ratios.append(counts[yi, xi] / (2 * radius * dpx))
    assert len(ratios) > 50
    assert np.median(ratios) == pytest.approx(1.0, abs=0.15)


def test_same_seed_same_pair_other_seed_other_pair():
    config = SceneConfig(image_size=(320, 180))
    a, b, c = generate_pair(7, config), generate_pair(7, config), generate_pair(8, config)
    assert np.array_equal(a.left_rgb, b.left_rgb) and np.array_equal(a.right_rgb, b.right_rgb)
    assert np.array_equal(a.instance_mask_left, b.instance_mask_left)
    assert np.array_equal(a.depth_left, b.depth_left)
    assert json.dumps(a.scene) == json.dumps(b.scene)
    assert not np.array_equal(a.left_rgb, c.left_rgb)


def test_small_images_scale_the_rig():
    config = SceneConfig(image_size=(640, 360))
    assert config.focal == pytest.approx(163.75)
    assert config.principal_point == pytest.approx((293.75, 185.56))
    assert SceneConfig(image_size=(640, 360), focal_px=300.0).focal == 300.0


@pytest.mark.parametrize(
    "kwargs, words",
    [
        (dict(line_diameter_mm=(-5.0, 10.0)), ["line_diameter_mm", "-5"]),
        (dict(baseline_mm=0), ["baseline_mm", "0"]),
        (dict(line_count=(1, MAX_LINES + 3)), ["line_count", str(MAX_LINES + 3)]),
        (dict(image_size=(10, 10)), ["image_size", "10"]),
        (dict(view="sideways"), ["view", "sideways"]),
        (dict(noise_sigma=-1.0), ["noise_sigma", "-1"]),
    ],
)
def test_impossible_parameters_are_refused_by_name_and_value(kwargs, words):
    with pytest.raises(ParameterError) as info:
        SceneConfig(**kwargs)
    for word in words:
        assert word in str(info.value)


def test_lines_leave_the_image_and_hide_behind_branches():
    """Across scenes some lines run out of the frame and some are occluded by distractors in
    front."""
    config = SceneConfig(image_size=(320, 180), trees=(2, 3))
    leaves_image = occluded = 0
    for seed in range(6):
        pair = generate_pair(seed, config)
        for line in pair.lines:
            x, y = line.points_left[:, 0], line.points_left[:, 1]
            inside = (line.polyline[:, 2] > 0) & (x >= 0) & (x < 320) & (y >= 0) & (y < 180)
            leaves_image += bool(inside.any() and not inside.all())
            occluded += bool((inside & ~line.visibility).sum() > 2)
    assert leaves_image >= 3 and occluded >= 1


@pytest.mark.slow
def test_full_size_pair_renders_quickly():
    wall, cpu = time.perf_counter(), time.process_time()
    pair = generate_pair(11)
    wall, cpu = time.perf_counter() - wall, time.process_time() - cpu
    assert pair.left_rgb.shape == (1080, 1920, 3)
    assert pair.calibration.focal_px == pytest.approx(491.25)
    assert pair.calibration.baseline_cm == pytest.approx(3.0)
    # about 2 s of CPU on this 2-core machine (under 3 s wall when it is not shared); the wall clock
    # of a machine shared by other jobs says little, the CPU time spent does
    assert cpu < 8.0, f"a 1080p pair took {cpu:.1f} s of CPU ({wall:.1f} s wall)"


def _distractors_at_lines(config: SceneConfig, seeds) -> tuple[int, int]:
    """Lines with a tree or branch pixel within 3 px of their own pixels, and all lines seen."""
    near = seen = 0
    for seed in seeds:
        rng = np.random.default_rng(np.random.SeedSequence([seed, 0xCA7E]).spawn(4)[0])
        scene = build_scene(rng, config)
        frame = scene.render(scene.left)
        kinds = {o["id"]: o["kind"] for o in scene.description["objects"]}
        woody = np.isin(
            frame.object_id, [i for i, k in kinds.items() if k in ("tree", "branch")]
        ).astype(np.uint8)
        close = cv2.dilate(woody, np.ones((7, 7), np.uint8)) > 0
        for k in np.unique(frame.instance)[1:]:
            seen += 1
            near += bool((close & (frame.instance == k)).any())
    return near, seen


def test_urban_scenes_put_branches_and_close_conductors_at_the_lines():
    """clutter = urban grows trees through the lines and lays branches beside them (most lines
    touch wood), and twists some bundles; plain scenes rarely have wood at a line."""
    size = dict(image_size=(320, 180))
    seeds = range(5)
    urban_near, urban_seen = _distractors_at_lines(SceneConfig(**size, clutter="urban"), seeds)
    plain_near, plain_seen = _distractors_at_lines(SceneConfig(**size), seeds)
    assert urban_near >= 0.7 * urban_seen
    assert urban_near / urban_seen > plain_near / plain_seen + 0.3
    twisted = 0
    for seed in range(8, 16):
        pair = generate_pair(seed, SceneConfig(**size, clutter="urban"))
        twisted += sum("twist_mm" in line for line in pair.scene["lines"])
        # a twisted conductor is still exact truth: its pixels lie on its own projected helix
        for line in pair.lines:
            drawn = np.full((180, 320), 255, np.uint8)
            inside = line.polyline[:, 2] > 0
            cv2.polylines(drawn, [np.rint(line.points_left[inside]).astype(np.int32)], False, 0)
            distance = cv2.distanceTransform(drawn, cv2.DIST_L2, 5)
            off = distance[pair.instance_mask_left == line.id]
            assert off.max(initial=0) <= line.diameter_px.max() / 2 + 1.5
    assert twisted >= 2


def test_unknown_clutter_is_refused():
    with pytest.raises(ParameterError, match="clutter = 'jungle'"):
        SceneConfig(clutter="jungle")
