"""COCO instance JSON export: polygons of each line's band that read back to the same pixels."""

from __future__ import annotations

import json

import numpy as np

from annotations.formats import export_coco, import_coco
from annotations.truth import Stroke, Truth


def _truth(pair_id: str, shift: float = 0.0) -> Truth:
    t = Truth(pair_id, (90, 70)).with_new_line().with_new_line().with_new_line()
    t = t.with_stroke(1, Stroke("polyline", ((3.4, 5.2 + shift), (40.7, 20.1), (87, 22)), 3.0))
    t = t.with_stroke(2, Stroke("brush", ((10, 50), (30, 40 + shift), (60, 45)), 9.0))
    t = t.with_stroke(2, Stroke("erase", ((30, 41),), 3.0))  # a hole: this line needs RLE
    t = t.with_stroke(3, Stroke("polyline", ((70, 60), (85, 66)), 5.0))
    return t.with_stroke(3, Stroke("erase", ((77, 56), (78, 69)), 2.0))  # two pieces, two polygons


def test_coco_export_reads_back_to_the_same_line_pixels(tmp_path):
    truths = [_truth("pair_000"), _truth("pair_001", 4.0)]
    path = export_coco(
        [(t, f"pairs/{t.pair_id}_left.png") for t in truths], tmp_path / "truth.json"
    )
    doc = json.loads(path.read_text())
    assert [c["name"] for c in doc["categories"]] == ["energy line"]
    assert len(doc["images"]) == 2 and len(doc["annotations"]) == 6
    first = [a for a in doc["annotations"] if a["image_id"] == 1]
    kinds = [type(a["segmentation"]).__name__ for a in first]
    assert kinds == ["list", "dict", "list"] and len(first[2]["segmentation"]) == 2
    for a, line in zip(first, truths[0].lines, strict=True):
        mask = line.mask(truths[0].shape)
        assert a["area"] == mask.sum()
        ys, xs = np.nonzero(mask)
        assert a["bbox"] == [xs.min(), ys.min(), xs.max() - xs.min() + 1, ys.max() - ys.min() + 1]
    back = import_coco(path)
    assert sorted(back) == ["pair_000", "pair_001"]
    for truth in truths:
        np.testing.assert_array_equal(back[truth.pair_id].instance_mask(), truth.instance_mask())
        assert back[truth.pair_id].line_ids == truth.line_ids


def test_polygons_lie_just_inside_the_pixel_edges(tmp_path):
    t = (
        Truth("p", (20, 10))
        .with_new_line()
        .with_stroke(1, Stroke("polyline", ((2, 3), (9, 3)), 1.0))
    )
    doc = json.loads(export_coco([(t, "p.png")], tmp_path / "c.json").read_text())
    xy = np.array(doc["annotations"][0]["segmentation"][0]).reshape(-1, 2)
    # pixels x 2..9, y 3 cover [2, 10) x [3, 4) in COCO's pixel-edge coordinates
    assert np.allclose(xy.min(axis=0), (2.125, 3.125)) and np.allclose(
        xy.max(axis=0), (9.875, 3.875)
    )
