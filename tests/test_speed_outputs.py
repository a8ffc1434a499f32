"""A line's pixels drawn in its bounding box equal them drawn on the whole image (issue 15).

Run records, overlays and scoring draw each line in the smallest box holding
it (pipeline.lines.line_region) instead of an image-sized canvas per line;
these tests compare against whole-image drawing on real 2D candidates of a
generated scene and on lines that leave the image.
"""

from __future__ import annotations

import numpy as np
import pytest
from line_scene import Curve, candidate, generated_scene

from pipeline.detection_2d import detect_2d
from pipeline.lines import draw_line_region, line_region
from pipeline.overlays import KEPT_RGB, REMOVED_RGB, dimmed, label_colours, lines_overlay, paint
from pipeline.parameters import Parameters
from pipeline.synthetic import SceneConfig

SCENE = SceneConfig(image_size=(960, 540))


def _whole_image_mask(line, shape):
    canvas = np.zeros(shape, np.uint8)
    draw_line_region(canvas, line, 1)
    return canvas.astype(bool)


@pytest.fixture(scope="module")
def scene_lines():
    """Real 2D candidates of a generated scene and curves reaching past every side of it."""
    _, pre, features, _, _ = generated_scene(2000, SCENE)
    shape = features.labels.shape[:2]
    found = list(detect_2d(features, Parameters()).candidates)
    h, w = shape
    past = [
        candidate(Curve(y=lambda x: 0.3 * x - 20, x0=-30, x1=w + 30, width=7), -30, w + 30, 9001),
        candidate(Curve(y=lambda x: h - 2 + 0.0 * x, x0=10, x1=200, width=9), 10, 200, 9002),
        candidate(Curve(y=lambda x: 3 + 0.01 * x, x0=0, x1=w - 1, width=5), 0, w - 1, 9003),
    ]
    return pre.left_rgb, shape, found, past


def test_line_pixels_in_their_box_equal_the_whole_image_drawing(scene_lines):
    _, shape, found, past = scene_lines
    assert len(found) > 50
    boxed = 0
    for line in found + past:
        top, left, region = line_region(line, shape)
        boxed += region.size < shape[0] * shape[1]
        whole = _whole_image_mask(line, shape)
        assert whole.any()
        assert np.array_equal(line.mask(shape), whole), line.id
        assert np.array_equal(line.pixel_indices(shape), np.flatnonzero(whole)), line.id
        inside = np.zeros(shape, bool)
        inside[top : top + region.shape[0], left : left + region.shape[1]] = True
        assert not whole[~inside].any()
    assert boxed >= len(found)  # every real candidate lies inside the image: drawn in its box


def test_lines_overlay_equals_painting_whole_image_masks(scene_lines):
    rgb, shape, found, past = scene_lines
    kept, removed = found[::2] + past, found[1::2]
    for distinct in (False, True):
        expected = dimmed(rgb)
        region = np.zeros(shape, np.uint16)
        for k, line in enumerate(removed, start=1):
            draw_line_region(region, line, k)
        paint(expected, region > 0, REMOVED_RGB)
        colours = label_colours(len(kept))
        for k, line in enumerate(kept, start=1):
            colour = tuple(int(c) for c in colours[k]) if distinct else KEPT_RGB
            paint(expected, _whole_image_mask(line, shape), colour)
        out = lines_overlay(rgb, kept, removed, title="t", distinct=distinct)
        title_rows = 40  # the title box is drawn the same way on both
        assert np.array_equal(out[title_rows:], expected[title_rows:])


def test_pair_outputs_match_the_whole_disparity_map_only_when_asked(tmp_path):
    """`catenary detect` without --disparity leaves the tiles the stages read (3.2.4)."""
    from gui.cli.commands.detect import write_pair_outputs
    from pipeline.run import run_pipeline
    from pipeline.synthetic import generate_pair

    pair = generate_pair(5, SceneConfig(image_size=(480, 270), focal_px=491.25))
    result = run_pipeline(
        pair.left_rgb, pair.right_rgb, pair.calibration, Parameters(), rectified=True
    )
    written = {p.name for p in write_pair_outputs(result, tmp_path / "plain")}
    assert "lines.json" in written and "disparity.pfm" not in written
    assert not result.depth.maps.complete and not result.depth.dense.computed
    written = {p.name for p in write_pair_outputs(result, tmp_path / "dense", disparity=True)}
    assert {"04_disparity.png", "disparity.pfm", "disparity_kitti.png"} <= written
    assert result.depth.dense.computed  # the map exported, by Parameters.dense_matcher


def test_run_record_arrays_read_back_as_numpys_own_npz():
    """Records' arrays are written at a faster zlib level; np.load reads the same arrays."""
    import io
    import zipfile

    from annotations.run_records import _savez_fast

    rng = np.random.default_rng(2)
    arrays = {
        "labels": rng.integers(0, 300, (270, 480)).astype(np.int32),
        "edges": rng.random((270, 480)) < 0.1,
        "pixels": np.arange(5000, dtype=np.int64) * 7,
        "empty": np.zeros(0, np.int32),
    }
    ours, numpys = io.BytesIO(), io.BytesIO()
    _savez_fast(ours, arrays)
    np.savez_compressed(numpys, **arrays)
    with np.load(io.BytesIO(ours.getvalue())) as a, np.load(io.BytesIO(numpys.getvalue())) as b:
        assert a.files == b.files == list(arrays)
        for name, value in arrays.items():
            assert a[name].dtype == value.dtype and np.array_equal(a[name], value)
            assert np.array_equal(a[name], b[name])
    with zipfile.ZipFile(io.BytesIO(ours.getvalue())) as archive:
        assert all(i.compress_type == zipfile.ZIP_DEFLATED for i in archive.infolist())
