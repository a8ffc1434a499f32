"""Depth computed in tiles where it is read equals the dense matcher's map there (issue 15, 3.2.4).

:class:`pipeline.depth_tiles.DepthMaps` matches a tile with margins for the
median passes, the largest window and the disparity range; these tests
compare every tile with the dense map on generated pairs, at the image
sides and corners and with small tiles (many inner edges).
"""

from __future__ import annotations

import numpy as np
import pytest

from pipeline.depth import DepthMaps, estimate_depth
from pipeline.depth_tiles import plan_blocks
from pipeline.parameters import Parameters
from pipeline.sad_matcher import SadSolver, variable_window_sad
from pipeline.synthetic import SceneConfig, generate_pair


@pytest.fixture(scope="module")
def generated():
    return generate_pair(7, SceneConfig(image_size=(480, 270)))


def _dense(left, right, dmax, windows, passes, subpixel):
    return variable_window_sad(left, right, dmax, windows, passes, None, None, subpixel=subpixel)


@pytest.mark.parametrize(
    "subpixel,passes,windows",
    [
        ("equiangular", 5, (3, 5, 7, 9)),
        ("parabola", 2, (3, 7)),
        ("none", 0, (5,)),
        ("none", 5, (3, 5, 7, 9)),
    ],
)
def test_every_tile_equals_the_dense_map(generated, subpixel, passes, windows):
    left, right = generated.left_rgb, generated.right_rgb
    dmax = 23
    dense_d, dense_ok, dense_size, _ = _dense(left, right, dmax, windows, passes, subpixel)
    maps = DepthMaps(
        left.shape[:2], SadSolver(left, right, dmax, windows, passes, subpixel), tile=(20, 48)
    )
    ny, nx = maps.done.shape
    assert ny * nx > 60
    for ty in range(ny):  # one tile at a time, each from the views alone
        for tx in range(nx):
            maps.ensure(np.array([[ty, tx]]))
    assert maps.done.all()
    np.testing.assert_array_equal(maps.disparity, dense_d)
    np.testing.assert_array_equal(maps.valid, dense_ok)
    np.testing.assert_array_equal(maps.window, dense_size)
    assert 0.2 < dense_ok.mean() < 1.0
    fractional = np.count_nonzero(dense_d % 1)
    assert fractional == 0 if subpixel == "none" else fractional > 1000


def test_tiles_matched_as_joined_blocks_equal_the_dense_map(generated):
    """Scattered tiles asked for at once are joined into fewer blocks (across gaps and rows of
    tiles); every tile they cover has the dense map's values."""
    left, right = generated.left_rgb, generated.right_rgb
    dmax, windows = 23, (3, 5, 7, 9)
    dense_d, dense_ok, dense_size, _ = _dense(left, right, dmax, windows, 5, "equiangular")
    rng = np.random.default_rng(11)
    joined = 0
    for trial in range(6):
        solver = SadSolver(left, right, dmax, windows, 5, "equiangular")
        maps = DepthMaps(left.shape[:2], solver, tile=(20, 48))
        grid = maps.done.shape
        todo = np.argwhere(rng.random(grid) < 0.08 + 0.05 * trial)
        blocks = plan_blocks(todo, maps.tile, maps.shape, solver.margins)
        runs = plan_blocks(todo, maps.tile, maps.shape)  # without margins: the runs
        joined += len(runs) - len(blocks)
        cover = np.zeros(grid, int)
        for r0, r1, c0, c1 in blocks:
            cover[r0:r1, c0:c1] += 1
        assert (cover[todo[:, 0], todo[:, 1]] >= 1).all()
        maps.ensure(todo)
        assert maps.done[todo[:, 0], todo[:, 1]].all() and not maps.complete
        th, tw = maps.tile
        done = maps.done.repeat(th, 0).repeat(tw, 1)[: maps.shape[0], : maps.shape[1]]
        np.testing.assert_array_equal(maps.disparity[done], dense_d[done])
        np.testing.assert_array_equal(maps.valid[done], dense_ok[done])
        np.testing.assert_array_equal(maps.window[done], dense_size[done])
        assert np.isnan(maps.disparity[~done]).all()
    assert joined > 10


def test_reading_a_few_pixels_computes_their_tiles_only(generated):
    params = Parameters()
    from pipeline.preprocessing import PreprocessedPair

    c = generated.calibration
    zeros = np.zeros(generated.left_rgb.shape[:2], np.float32)
    pre = PreprocessedPair(
        left_rgb=generated.left_rgb,
        right_rgb=generated.right_rgb,
        left_enhanced=zeros,
        Q=c.Q,
        focal_px=c.focal_px,
        baseline=c.baseline,
        unit=c.unit,
        crop_offset=(0, 0),
    )
    lazy, dense = estimate_depth(pre, params), estimate_depth(pre, params)
    rows, cols = np.array([0, 5, 130, 269, 269]), np.array([0, 479, 240, 3, 479])
    values = lazy.disparity_map[rows, cols]
    assert lazy.maps.done.sum() == 5 and not lazy.maps.complete
    z = lazy.depth_at(rows, cols)
    strip = lazy.disparity_map[100:104, :]
    assert not lazy.maps.complete
    np.testing.assert_array_equal(values, dense.disparity[rows, cols])
    np.testing.assert_array_equal(z, dense.depth[rows, cols])
    np.testing.assert_array_equal(strip, dense.disparity[100:104, :])
    np.testing.assert_array_equal(lazy.valid_map[rows, cols], dense.valid[rows, cols])
    pts = np.array([[10.5, 200.25], [470.0, 3.0]])
    around = lazy.disparity_map.around(pts)
    np.testing.assert_array_equal(around[199:202, 9:12], dense.disparity[199:202, 9:12])
    th, tw = lazy.maps.tile
    assert np.isnan(
        lazy.maps.disparity[~lazy.maps.done.repeat(th, 0).repeat(tw, 1)[:270, :480]]
    ).all()
    assert lazy.valid_fraction == dense.valid_fraction and lazy.maps.complete


@pytest.mark.slow
def test_the_pipeline_reading_tiles_gives_what_it_gives_on_the_dense_map(monkeypatch, tmp_path):
    """Every stage's lines and the lines JSON equal those of a run whose depth is matched whole
    first."""
    import pipeline.run as run_module
    from pipeline.outputs import write_lines_json

    pair = generate_pair(3, SceneConfig(image_size=(640, 360)))

    def run(dense: bool):
        if dense:

            def whole(*args, **kwargs):
                depth = estimate_depth(*args, **kwargs)
                depth.maps.ensure_all()
                return depth

            monkeypatch.setattr(run_module, "estimate_depth", whole)
        result = run_module.run_pipeline(
            pair.left_rgb, pair.right_rgb, pair.calibration, Parameters(), rectified=True
        )
        path = write_lines_json(tmp_path / f"{dense}.json", result.lines, (640, 360), stereo=True)
        return result, path.read_bytes()

    tiled, tiled_json = run(False)
    assert not tiled.depth.maps.complete and tiled.depth.maps.done.any()
    dense, dense_json = run(True)
    assert dense.depth.maps.complete
    assert tiled_json == dense_json and len(tiled.lines) > 0
    for stage, lines in tiled.stage_lines().items():
        assert [c.pairs.tolist() for c in lines] == [
            c.pairs.tolist() for c in dense.stage_lines()[stage]
        ], stage
    assert len(tiled.merging.rejections) == len(dense.merging.rejections)
    assert len(tiled.growing.rejections) == len(dense.growing.rejections)
    for stage in ("verification_2d", "verification_3d"):
        tiled_v, dense_v = getattr(tiled, stage), getattr(dense, stage)
        assert tiled_v.features.size and np.array_equal(tiled_v.features, dense_v.features), stage


def test_3d_verification_reads_only_tiles_the_depth_stage_matched(monkeypatch):
    """The depth stage matches the tiles beside each candidate (disparity_beside) with the
    candidates' own, so 3D verification matches none (its time no longer grows with the tiles'
    cost, ~pixels^1.5); the tiles the depth stage matched hold the dense map's values."""
    import pipeline.run as run_module
    from pipeline.verification_features import beside_points

    pair = generate_pair(3, SceneConfig(image_size=(640, 360)))
    seen = {}

    def counted(filtering, depth, verified_2d, params):
        seen["before"] = depth.maps.done.copy()
        out = run_module.verify_3d.__wrapped__(filtering, depth, verified_2d, params)
        seen["after"] = depth.maps.done.copy()
        return out

    counted.__wrapped__ = run_module.verify_3d  # type: ignore[attr-defined]
    monkeypatch.setattr(run_module, "verify_3d", counted)
    result = run_module.run_pipeline(
        pair.left_rgb, pair.right_rgb, pair.calibration, Parameters(), rectified=True
    )
    assert len(result.verification_3d.ids) > 0
    np.testing.assert_array_equal(seen["after"], seen["before"])
    maps = result.depth.maps
    _, left_of, right_of = beside_points(
        result.verification_2d.kept, result.verification_2d.cues.scale
    )
    tiles = maps.tiles_around(np.concatenate([left_of, right_of]))
    assert seen["before"][tiles[:, 0], tiles[:, 1]].all()
    dense, _, _ = maps.solver.dense()
    done = maps.done.repeat(maps.tile[0], 0).repeat(maps.tile[1], 1)[:360, :640]
    np.testing.assert_array_equal(maps.disparity[done], dense[done])


def test_a_pickled_estimate_matches_the_tiles_it_reads_later(generated):
    """The app's workers send results by pickle: no whole map matched for it (3.2.4)."""
    import pickle

    c = generated.calibration
    zeros = np.zeros(generated.left_rgb.shape[:2], np.float32)
    from pipeline.preprocessing import PreprocessedPair

    pre = PreprocessedPair(
        left_rgb=generated.left_rgb,
        right_rgb=generated.right_rgb,
        left_enhanced=zeros,
        Q=c.Q,
        focal_px=c.focal_px,
        baseline=c.baseline,
        unit=c.unit,
        crop_offset=(0, 0),
    )
    params = Parameters()
    lazy, dense = estimate_depth(pre, params), estimate_depth(pre, params)
    lazy.disparity_map[[10, 200], [20, 400]]
    copy = pickle.loads(pickle.dumps(lazy))
    assert not lazy.maps.complete and not copy.maps.complete
    np.testing.assert_array_equal(copy.maps.done, lazy.maps.done)
    rows, cols = np.array([5, 130, 269]), np.array([479, 240, 3])
    np.testing.assert_array_equal(copy.disparity_map[rows, cols], dense.disparity[rows, cols])
    assert copy.maps.done.sum() > lazy.maps.done.sum() and not copy.maps.complete
    np.testing.assert_array_equal(copy.disparity, dense.disparity)
