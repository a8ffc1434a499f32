import json
import os

import numpy as np
import pytest

from annotations.truth import (
    LineInstance,
    Stroke,
    Truth,
    load_truth,
    mask_path,
    read_mask,
    run_strokes,
    save_truth,
    tolerance_band,
    truth_from_masks,
)
from pipeline.errors import FileFormatError, InputError


def _two_lines() -> Truth:
    t = Truth("pair_000", (40, 30))
    t = t.with_new_line().with_stroke(1, Stroke("polyline", ((5, 10), (30, 10)), 1.0))
    t = t.with_new_line().with_stroke(2, Stroke("brush", ((15, 2), (15, 25)), 3.0))
    return t


def test_polyline_width_one_is_exactly_its_pixels():
    t = _two_lines()
    m = t.line(1).mask(t.shape)
    assert m.sum() == 26 and m[10, 5:31].all()


def test_width_three_is_three_pixels_wide_with_round_caps():
    m = _two_lines().line(2).mask((30, 40))
    assert m[:, 13].sum() == 0 and m[:, 17].sum() == 0
    # the caps reach one row beyond the end points (distance 1 and sqrt 2 <= 1.5), not two
    assert m[1:27, 14:17].all() and m.sum() == 26 * 3


@pytest.mark.parametrize("width", [1.0, 2.0, 4.0, 6.5])
def test_a_stroke_is_the_pixels_within_half_its_width(width):
    p, q = np.array([3.2, 4.7]), np.array([41.0, 29.3])
    t = (
        Truth("p", (50, 40))
        .with_new_line()
        .with_stroke(1, Stroke("polyline", (tuple(p), tuple(q)), width))
    )
    ys, xs = np.mgrid[0:40, 0:50]
    d = q - p
    s = np.clip(((xs - p[0]) * d[0] + (ys - p[1]) * d[1]) / (d @ d), 0, 1)
    expected = np.hypot(xs - p[0] - s * d[0], ys - p[1] - s * d[1]) <= width / 2
    assert np.array_equal(t.line(1).mask(t.shape), expected)


def test_erase_clears_only_its_own_line():
    t = _two_lines().with_stroke(2, Stroke("erase", ((15, 10),), 5.0))
    masks = t.line_masks()
    assert not masks[2][10, 15] and masks[1][10, 15]
    inst = t.instance_mask()
    assert inst.dtype == np.uint16 and inst[10, 15] == 1 and inst[20, 15] == 2 and inst[0, 0] == 0


def test_edits_are_pure():
    t = _two_lines()
    t2 = t.with_stroke(1, Stroke("erase", ((5, 10),), 1.0))
    assert len(t.line(1).strokes) == 1 and len(t2.line(1).strokes) == 2
    assert t2.without_last_stroke(1) == t
    assert t.without_line(2).line_ids == (1,)
    assert t.with_new_line().line_ids == (1, 2, 3)
    assert t.line(2).color == "#3cb44b"
    with pytest.raises(InputError):
        t.line(9)


def test_bad_objects_are_refused():
    with pytest.raises(InputError, match="kind"):
        Stroke("spray", ((0, 0),), 1)
    with pytest.raises(InputError, match="width"):
        Stroke("brush", ((0, 0),), 0)
    with pytest.raises(InputError, match="unique"):
        Truth("p", (4, 4), (LineInstance(1), LineInstance(1)))


def test_tolerance_band_is_a_euclidean_disc_of_the_radius():
    m = np.zeros((21, 21), bool)
    m[10, 10] = True
    band = tolerance_band(m, 5)
    assert band[10, 15] and not band[10, 16]
    assert band[13, 14] and not band[14, 14]  # distance 5 inside, 5.66 outside
    assert band.sum() == sum(
        1 for dx in range(-5, 6) for dy in range(-5, 6) if dx * dx + dy * dy <= 25
    )
    assert np.array_equal(tolerance_band(m, 0), m)


def test_save_load_round_trip_keeps_unknown_fields_and_writes_the_mask(tmp_path):
    t = _two_lines()
    path = save_truth(t, tmp_path / "truth" / "pair_000.json")
    doc = json.loads(path.read_text())
    doc["reviewer"] = "ann"
    doc["lines"][0]["note"] = {"a": 1}
    doc["lines"][0]["strokes"][0]["pressure"] = 0.5
    path.write_text(json.dumps(doc))
    back = load_truth(path)
    assert back == t
    save_truth(back, path)
    again = json.loads(path.read_text())
    assert again["reviewer"] == "ann" and again["lines"][0]["note"] == {"a": 1}
    assert again["lines"][0]["strokes"][0]["pressure"] == 0.5
    mask = read_mask(mask_path(path))
    assert mask.dtype == np.uint16 and np.array_equal(mask, t.instance_mask())


def test_failed_save_keeps_previous_files_and_reports(tmp_path, monkeypatch):
    path = tmp_path / "p.json"
    save_truth(_two_lines(), path)
    before, before_mask = path.read_bytes(), mask_path(path).read_bytes()

    def boom(src, dst):
        raise OSError(28, "No space left on device")

    monkeypatch.setattr(os, "replace", boom)
    with pytest.raises(InputError, match=r"p\.json: could not save the truth \(No space left"):
        save_truth(_two_lines().without_line(2), path)
    monkeypatch.undo()
    assert path.read_bytes() == before and mask_path(path).read_bytes() == before_mask
    assert sorted(p.name for p in tmp_path.iterdir()) == ["p.json", "p_mask.png"]


GOOD = {
    "format": "catenary.truth",
    "version": 1,
    "pair": "p",
    "view": "left",
    "image_size": [10, 8],
    "lines": [
        {
            "id": 1,
            "label": "energy line",
            "color": "#e6194b",
            "strokes": [{"kind": "polyline", "points": [[1, 1], [5, 1]], "width": 2.0}],
        }
    ],
}


@pytest.mark.parametrize(
    "change, where, problem",
    [
        (lambda d: d.update(format="catenary.project"), "format", "not a catenary.truth file"),
        (lambda d: d.update(version=3), "version", "newer than this build"),
        (lambda d: d.pop("pair"), "pair", "missing"),
        (lambda d: d.update(image_size=[10]), "image_size", r"\[width, height\]"),
        (lambda d: d["lines"][0].update(id="one"), r"lines\[0\]\.id", "whole number"),
        (lambda d: d["lines"][0].update(color="red"), r"lines\[0\]\.color", "#rrggbb"),
        (
            lambda d: d["lines"][0]["strokes"][0].update(kind="spray"),
            r"lines\[0\]\.strokes\[0\]\.kind",
            "one of",
        ),
        (
            lambda d: d["lines"][0]["strokes"][0].update(width=-1),
            r"lines\[0\]\.strokes\[0\]\.width",
            "positive",
        ),
        (
            lambda d: d["lines"][0]["strokes"][0].update(points=[[1, 2, 3]]),
            r"lines\[0\]\.strokes\[0\]\.points\[0\]",
            r"\[x, y\]",
        ),
        (
            lambda d: d["lines"][0]["strokes"][0].update(points=[]),
            r"lines\[0\]\.strokes\[0\]\.points",
            "at least one",
        ),
        (lambda d: d["lines"].append(dict(d["lines"][0])), r"lines\[1\]\.id", "used twice"),
    ],
)
def test_strict_reading_names_file_field_and_problem(tmp_path, change, where, problem):
    doc = json.loads(json.dumps(GOOD))
    change(doc)
    path = tmp_path / "t.json"
    path.write_text(json.dumps(doc))
    with pytest.raises(FileFormatError, match=rf"t\.json: {where}: .*{problem}"):
        load_truth(path)


def test_not_json_and_missing_file(tmp_path):
    bad = tmp_path / "bad.json"
    bad.write_text("{nope")
    with pytest.raises(FileFormatError, match="bad.json.*not valid JSON"):
        load_truth(bad)
    with pytest.raises(InputError, match="no such truth file"):
        load_truth(tmp_path / "none.json")


def test_masks_become_strokes_pixel_for_pixel():
    rng = np.random.default_rng(3)
    a = rng.random((25, 33)) > 0.7
    b = np.zeros((25, 33), bool)
    b[3:20, 7] = True  # a vertical line: column runs are fewer
    t = truth_from_masks("p", [(1, a), (4, b)])
    assert t.image_size == (33, 25) and t.line_ids == (1, 4)
    assert np.array_equal(t.line(1).mask(t.shape), a) and np.array_equal(t.line(4).mask(t.shape), b)
    assert len(run_strokes(b)) == 1
