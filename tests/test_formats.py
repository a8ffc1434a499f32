import json
import os

import cv2
import numpy as np
import pytest
import scipy.io

from annotations.formats import (
    export_bsds_mat,
    export_labelme,
    export_mask_png,
    import_bsds_mat,
    import_labelme,
    import_mask_png,
    import_truth,
    masks_from_image,
    read_bsds_mat,
    truth_to_labelme,
)
from annotations.truth import Stroke, Truth, truth_from_masks
from pipeline.errors import FileFormatError, InputError


def _drawn_truth() -> Truth:
    t = Truth("pair_007", (80, 60)).with_new_line().with_new_line().with_new_line()
    t = t.with_stroke(1, Stroke("polyline", ((3.4, 5.2), (40.7, 20.1), (77, 22)), 3.0))
    t = t.with_stroke(2, Stroke("brush", ((10, 50), (30, 40), (60, 45)), 9.0))
    t = t.with_stroke(2, Stroke("erase", ((30, 41),), 3.0))  # a hole in the middle of the brush
    t = t.with_stroke(2, Stroke("erase", ((58, 30), (62, 58)), 2.0))  # cut into two components
    return t.with_stroke(3, Stroke("polyline", ((70, 2),), 1.0))  # a single pixel


def test_strokes_mask_labelme_strokes_gives_the_same_mask(tmp_path):
    truth = _drawn_truth()
    mask = truth.instance_mask()
    assert len(np.unique(mask)) == 4
    from_mask = truth_from_masks(truth.pair_id, masks_from_image(mask))
    path = export_labelme(from_mask, tmp_path / "x.json")
    doc = json.loads(path.read_text())
    kinds = sorted(s["shape_type"] for s in doc["shapes"])
    assert "mask" in kinds and "polygon" in kinds  # the holed component needs a mask shape
    back = import_labelme(path)
    assert back.pair_id == "pair_007" and back.image_size == (80, 60)
    assert np.array_equal(back.instance_mask(), mask)


def test_stroke_lines_export_as_linestrips_with_width(tmp_path):
    t = _drawn_truth()
    doc = truth_to_labelme(t)
    line1 = [s for s in doc["shapes"] if s["group_id"] == 1]
    assert [s["shape_type"] for s in line1] == ["linestrip"] and line1[0]["width"] == 3.0
    assert {s["shape_type"] for s in doc["shapes"] if s["group_id"] == 2} <= {"polygon", "mask"}
    back = import_labelme(export_labelme(t, tmp_path / "t.json"))
    assert back.line(1).strokes == t.line(1).strokes  # strokes themselves survive
    assert np.array_equal(back.instance_mask(), t.instance_mask())
    assert np.array_equal(
        import_labelme(export_labelme(t, tmp_path / "p.json", shapes="polygon")).instance_mask(),
        t.instance_mask(),
    )


def test_labelme_groups_and_defaults(tmp_path):
    doc = {
        "version": "5.2.1",
        "imageWidth": 30,
        "imageHeight": 20,
        "imagePath": "a_left.png",
        "shapes": [
            {
                "label": "energy line",
                "points": [[1, 1], [20, 1]],
                "shape_type": "linestrip",
                "group_id": None,
            },
            {
                "label": "wire",
                "points": [[1, 10], [20, 10]],
                "shape_type": "line",
                "group_id": 4,
                "width": 3,
            },
            {
                "label": "wire",
                "points": [[2, 15], [8, 15], [8, 18], [2, 18]],
                "shape_type": "polygon",
                "group_id": 4,
            },
            {
                "label": "x",
                "points": [[25, 5], [27, 7]],
                "shape_type": "rectangle",
                "group_id": None,
            },
        ],
    }
    path = tmp_path / "a.json"
    path.write_text(json.dumps(doc))
    t = import_labelme(path, default_width=1.0)
    assert t.pair_id == "a" and t.line_ids == (5, 4, 6)
    assert t.line(4).label == "wire" and t.line(4).mask(t.shape)[15:19, 2:9].all()
    assert t.line(5).mask(t.shape).sum() == 20 and t.line(6).mask(t.shape).sum() == 9
    assert t.line(4).mask(t.shape)[9:12, 1:21].all()


@pytest.mark.parametrize(
    "change, where, problem",
    [
        (
            lambda d: d["shapes"][0].update(shape_type="circle"),
            r"shapes\[0\]\.shape_type",
            "not supported",
        ),
        (lambda d: d["shapes"][0].update(width=0), r"shapes\[0\]\.width", "positive"),
        (lambda d: d["shapes"][0].update(points=[[1, 1]]), r"shapes\[0\]\.points", "at least 2"),
        (
            lambda d: d["shapes"][0].update(points=[[1, "a"], [3, 3]]),
            r"shapes\[0\]\.points\[0\]\[1\]",
            "number",
        ),
        (lambda d: d.pop("imageWidth"), "imageWidth", "missing"),
        (lambda d: d["shapes"][0].update(group_id="g"), r"shapes\[0\]\.group_id", "whole number"),
        (
            lambda d: d["shapes"].append(
                {"points": [[0, 0], [3, 3]], "shape_type": "mask", "mask": "%%"}
            ),
            r"shapes\[1\]\.mask",
            "base64",
        ),
    ],
)
def test_labelme_strict_errors(tmp_path, change, where, problem):
    doc = {
        "imageWidth": 30,
        "imageHeight": 20,
        "shapes": [{"label": "l", "points": [[1, 1], [20, 1]], "shape_type": "linestrip"}],
    }
    change(doc)
    path = tmp_path / "bad.json"
    path.write_text(json.dumps(doc))
    with pytest.raises(FileFormatError, match=rf"bad\.json: {where}: .*{problem}"):
        import_labelme(path)


def test_binary_png_splits_into_components_and_instance_png_keeps_ids(tmp_path):
    binary = np.zeros((20, 30), np.uint8)
    binary[2, 1:25] = 255
    binary[10:12, 3:20] = 255
    binary[15, 5] = 255
    cv2.imwrite(str(tmp_path / "b_mask.png"), binary)
    t = import_mask_png(tmp_path / "b_mask.png")
    assert t.pair_id == "b" and len(t.lines) == 3
    assert sorted(int(m.sum()) for m in t.line_masks().values()) == [1, 24, 34]
    inst = np.zeros((20, 30), np.uint16)
    inst[2, 1:25] = 7
    inst[10:12, 3:20] = 300
    cv2.imwrite(str(tmp_path / "i.png"), inst)
    t2 = import_truth(tmp_path / "i.png")
    assert t2.line_ids == (7, 300) and np.array_equal(t2.instance_mask(), inst)
    export_mask_png(t2, tmp_path / "back.png")
    assert np.array_equal(import_mask_png(tmp_path / "back.png").instance_mask(), inst)
    export_mask_png(t2, tmp_path / "bin.png", binary=True)
    assert len(import_mask_png(tmp_path / "bin.png").lines) == 2


@pytest.mark.parametrize(
    "name, shape, pixels, lines",
    [("104", (360, 540), 1082, 1), ("109", (540, 360), 1440, 2), ("12", (540, 360), 3987, 3)],
)
def test_pldm_mat_files_import_with_their_pixel_counts(
    test_data, tmp_path, name, shape, pixels, lines
):
    path = test_data / "pldm" / "gt" / f"{name}.mat"
    t = import_bsds_mat(path)
    mask = t.instance_mask()
    assert t.pair_id == name and mask.shape == shape
    assert int((mask != 0).sum()) == pixels and len(t.lines) == lines
    raw = scipy.io.loadmat(str(path))["groundTruth"][0, 0]["Boundaries"][0, 0]
    assert np.array_equal(mask != 0, raw != 0)
    export_bsds_mat(t, tmp_path / "out.mat")
    assert np.array_equal(read_bsds_mat(tmp_path / "out.mat"), raw != 0)


def test_mat_errors_name_the_file_and_field(tmp_path):
    scipy.io.savemat(str(tmp_path / "other.mat"), {"x": np.zeros((2, 2))})
    with pytest.raises(FileFormatError, match=r"other\.mat: groundTruth: no groundTruth variable"):
        read_bsds_mat(tmp_path / "other.mat")
    cells = np.empty((1, 1), dtype=object)
    cells[0, 0] = {"Segmentation": np.zeros((2, 2), np.uint8)}
    scipy.io.savemat(str(tmp_path / "seg.mat"), {"groundTruth": cells})
    with pytest.raises(FileFormatError, match=r"seg\.mat: groundTruth\{1\}: has no Boundaries"):
        read_bsds_mat(tmp_path / "seg.mat")
    (tmp_path / "junk.mat").write_bytes(b"not a mat file at all" * 10)
    with pytest.raises(FileFormatError, match=r"junk\.mat: not a readable MATLAB"):
        read_bsds_mat(tmp_path / "junk.mat")
    with pytest.raises(InputError, match="cannot import truth from .txt"):
        import_truth(tmp_path / "a.txt")


def test_failed_export_keeps_the_previous_file(tmp_path, monkeypatch):
    path = export_labelme(_drawn_truth(), tmp_path / "l.json")
    before = path.read_bytes()
    monkeypatch.setattr(os, "replace", lambda a, b: (_ for _ in ()).throw(OSError(5, "I/O error")))
    with pytest.raises(InputError, match=r"l\.json: could not save the LabelMe file \(I/O error\)"):
        export_labelme(_drawn_truth().without_line(1), path)
    monkeypatch.undo()
    assert path.read_bytes() == before
