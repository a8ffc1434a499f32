"""Monocular detection and scoring on PLD-UAV data (issue 10): the .mat truth, its instances, the
chapter-4 and BSDS scores recomputed by hand on a real PLDM photograph, the thin-lines preset,
`detect --mono` outputs."""

from __future__ import annotations

import json
import math
import shutil
from pathlib import Path

import cv2
import numpy as np
import pytest
import scipy.io
from scipy.sparse import csr_matrix
from scipy.sparse.csgraph import maximum_bipartite_matching

from annotations.formats import import_bsds_mat
from annotations.matching import boundary_map, pixel_score, thin_mask
from annotations.run_mono import WIRE_MAX_HALF_WIDTH, load_mono_truth, wire_regions
from pipeline.duplicates import covered_by_longer
from pipeline.fileio import read_image
from pipeline.lines import BorderFit, LineCandidate
from pipeline.locations import resource
from pipeline.outputs import read_lines_json
from pipeline.parameters import Parameters

PRESET = resource("presets", "pldm-thin-lines.json")
PRESET_FIELDS = {"min_cc_size": 25, "max_diff_curvature": 0.1}
"""What the preset changes from TABLE 7 (the preset file documents why)."""


def _raw_boundaries(path: Path) -> np.ndarray:
    """The PLD-UAV truth read with scipy alone: groundTruth{1}.Boundaries."""
    return scipy.io.loadmat(str(path))["groundTruth"][0, 0]["Boundaries"][0, 0]


def _disc(radius: int) -> np.ndarray:
    y, x = np.mgrid[-radius : radius + 1, -radius : radius + 1]
    return (x * x + y * y <= radius * radius).astype(np.uint8)


# ---------------------------------------------------------------------- truth
@pytest.mark.parametrize(
    "name, shape, pixels",
    [("104", (360, 540), 1082), ("109", (540, 360), 1440), ("12", (540, 360), 3987)],
)
def test_mat_truth_reads_as_the_boundaries_mask(test_data, name, shape, pixels):
    path = test_data / "pldm" / "gt" / f"{name}.mat"
    raw = _raw_boundaries(path)
    outlined = import_bsds_mat(path).instance_mask()
    assert raw.dtype == np.uint8 and set(np.unique(raw)) == {0, 1}
    assert outlined.dtype == np.uint16 and outlined.shape == shape == raw.shape
    assert np.array_equal(outlined != 0, raw == 1) and int(raw.sum()) == pixels
    ids = load_mono_truth(path, "bsds")  # the wires: outlines and what lies between them
    assert ids.dtype == np.uint16 and ((ids != 0) >= (raw == 1)).all()
    gap = cv2.distanceTransform((raw == 0).astype(np.uint8), cv2.DIST_L2, 3)
    assert gap[(ids != 0) & (raw == 0)].max() <= WIRE_MAX_HALF_WIDTH * math.hypot(*shape)


def test_truth_instances_are_the_8_connected_components(test_data):
    """12.mat: three wires, two of which touch near the tower (one component of 1840 px)."""
    raw = _raw_boundaries(test_data / "pldm" / "gt" / "12.mat")
    ids = import_bsds_mat(test_data / "pldm" / "gt" / "12.mat").instance_mask()
    values = [int(v) for v in np.unique(ids) if v]
    assert values == [1, 2, 3]
    assert sorted(int((ids == v).sum()) for v in values) == [1073, 1074, 1840]
    for v in values:
        one = (ids == v).astype(np.uint8)
        assert cv2.connectedComponents(one, connectivity=8)[0] == 2  # background + one piece
        others = (ids != 0) & (ids != v)
        assert not (
            cv2.dilate(one, np.ones((3, 3), np.uint8)).astype(bool) & others
        ).any()  # not 8-adjacent
    n, _ = cv2.connectedComponents(raw, connectivity=8)
    assert n - 1 == len(values)
    wires = load_mono_truth(test_data / "pldm" / "gt" / "12.mat", "bsds")
    assert len(np.unique(wires)) == 4  # still three wires once filled
    assert (
        len(np.unique(load_mono_truth(test_data / "pldm" / "gt" / "109.mat", "bsds"))) == 3
    )  # two wires


def _outlined(region: np.ndarray) -> np.ndarray:
    """A region's outline as PLD-UAV draws it: pixels with a 4-neighbour outside the region, the
    image frame not counting (a wire the frame cuts is two open curves)."""
    inner = cv2.erode(
        region.astype(np.uint8), np.ones((3, 3), np.uint8), borderType=cv2.BORDER_REPLICATE
    )
    return region & ~inner.astype(bool)


def test_wire_regions_fill_outlined_wires_and_nothing_between_wires():
    """Exact scenes (540x360, the limit is 0.012 of the diagonal = 7.8 px): the inside of a 13 px
    cable and of a wire the frame corner cuts is filled; the 20 px between two wires, the 4 px
    between a wire and the frame and a wide closed outline are not."""
    shape = (360, 540)
    cable = np.zeros(shape, bool)
    cv2.line(cable.view(np.uint8), (0, 100), (539, 60), 1, 13)  # crosses the frame: 2 curves
    corner = np.zeros(shape, bool)
    cv2.line(corner.view(np.uint8), (0, 330), (60, 359), 1, 6)  # cut by the frame at a corner
    near_frame = np.zeros(shape, bool)
    near_frame[4:7, :] = True  # 3 px wire 4 px under the top edge
    pair = np.zeros(shape, bool)
    pair[200:203, :] = True
    pair[223:226, :] = True  # two wires 20 px apart
    loop = np.zeros(shape, bool)
    loop[250:290, 300:400] = True  # 40 px wide: a building, not a wire
    drawn = _outlined(cable) | _outlined(corner) | near_frame | pair | _outlined(loop)
    assert cv2.connectedComponents(_outlined(cable).view(np.uint8), connectivity=8)[0] - 1 == 2
    assert cv2.connectedComponents(_outlined(corner).view(np.uint8), connectivity=8)[0] - 1 == 2
    ids = wire_regions(drawn)
    expected = cable | corner | near_frame | pair | _outlined(loop)
    assert np.array_equal(ids != 0, expected)
    assert len(np.unique(ids)) - 1 == 6  # cable, corner wire, top wire, the pair, the outline
    for region in (cable, corner):
        assert len(np.unique(ids[region])) == 1  # both sides are one line


# ---------------------------------------------------------------------- BSDS pixel matching
def test_thinning_keeps_curves_and_their_connectivity():
    band = np.zeros((30, 60), bool)
    band[10:15, 5:55] = True  # a 5 px wide bar: one 1-px row remains
    thin = thin_mask(band)
    assert thin.sum() > 40 and np.unique(np.nonzero(thin)[0]).size == 1 and (thin <= band).all()
    curve = np.zeros((40, 40), bool)
    curve[np.arange(5, 35), np.arange(5, 35)] = True  # 1 px diagonal: nothing to remove
    assert np.array_equal(thin_mask(curve), curve)
    count = lambda m: cv2.connectedComponents(m.astype(np.uint8), connectivity=8)[0]  # noqa: E731
    stroke = np.zeros((80, 160), np.uint8)
    x = np.arange(10, 150)
    centre = np.stack([x, 40 + 20 * np.sin(x / 20)], 1).round().astype(np.int32)
    cv2.polylines(stroke, [centre], False, 1, thickness=5)  # a thick curved wire, no holes
    thin = thin_mask(stroke)
    windows = thin[:-1, :-1] & thin[1:, :-1] & thin[:-1, 1:] & thin[1:, 1:]
    assert (
        not windows.any() and count(thin) == 2 and thin.sum() > 120
    )  # 1 px wide, one piece, still long
    near = cv2.distanceTransform(
        (~cv2.polylines(np.zeros_like(stroke), [centre], False, 1).astype(bool)).astype(np.uint8),
        cv2.DIST_L2,
        3,
    )
    assert near[thin].max() <= 2.5  # along the middle of the stroke
    rng = np.random.default_rng(3)
    blobs = cv2.dilate((rng.random((80, 80)) > 0.985).astype(np.uint8), _disc(3)).astype(bool)
    thin = thin_mask(blobs)
    assert count(thin) == count(blobs) and (thin <= blobs).all() and thin.sum() < blobs.sum() / 3


def test_bsds_scores_a_filled_wire_by_its_borders_against_an_outlined_truth():
    """PLD-UAV outlines each wire; a detection covers it. 'bsds' compares borders with borders."""
    wire = np.zeros((120, 200), bool)
    wire[50:55, 10:190] = True  # a wire 5 px wide, as a detected line region
    outline = boundary_map(wire)  # its two borders and end caps, as PLD-UAV draws it
    assert outline.sum() == 2 * 180 + 2 * 3
    bsds = pixel_score(wire, outline, method="bsds")
    assert bsds.precision == pytest.approx(1.0) and bsds.recall == pytest.approx(1.0)
    filled = pixel_score(
        wire, outline, method="bipartite"
    )  # every pixel of the filled region counts
    assert filled.recall == pytest.approx(1.0) and filled.precision == pytest.approx(
        outline.sum() / wire.sum()
    )
    assert pixel_score(outline, outline, method="bsds").f_measure == 1.0


# ----------------------------------------------------------------- scores by hand on one photograph
def _by_hand(
    ids: np.ndarray,
    raw: np.ndarray,
    tolerance: int = 5,
    min_on: float = 0.9,
    max_dist: float = 0.0075,
):
    """Chapter 4 and BSDS pixel scores written out plainly, from the lines image and the raw .mat
    mask."""
    n, truth_labels = cv2.connectedComponents(raw.astype(np.uint8), connectivity=8)
    bands = [
        cv2.dilate((truth_labels == k).astype(np.uint8), _disc(tolerance)).astype(bool)
        for k in range(1, n)
    ]
    union = np.any(bands, axis=0)
    found, fp = set(), 0
    for d in np.unique(ids[ids > 0]):
        pixels = ids == d
        if union[pixels].mean() >= min_on:
            found.add(int(np.argmax([band[pixels].sum() for band in bands])))
        else:
            fp += 1

    # BSDS: boundary maps (pixels with a 4-neighbour outside), thinned, matched one to one within
    # the tolerance
    def outline(m):
        p = np.pad(m, 1)
        inner = p[1:-1, 1:-1] & p[:-2, 1:-1] & p[2:, 1:-1] & p[1:-1, :-2] & p[1:-1, 2:]
        return m & ~inner

    det = thin_mask(outline(ids > 0))
    tru = thin_mask(outline(raw > 0))
    radius = max_dist * math.hypot(*raw.shape)
    d_xy, t_xy = np.argwhere(det), np.argwhere(tru)
    close = np.hypot(*(d_xy[:, None, :] - t_xy[None, :, :]).transpose(2, 0, 1)) <= radius
    matched = int((maximum_bipartite_matching(csr_matrix(close), perm_type="column") >= 0).sum())
    return {
        "P": n - 1,
        "TP": len(found),
        "FP": fp,
        "pixel_precision": matched / len(d_xy),
        "pixel_recall": matched / len(t_xy),
    }


def test_evaluate_output_matches_scores_recomputed_by_hand(test_data, tmp_path, cli):
    images = tmp_path / "images"
    images.mkdir()
    shutil.copy(test_data / "pldm" / "images" / "104.jpg", images)
    pred = tmp_path / "pred"
    # verification off: the method's own false pieces beside the wire exercise the FP count
    params = Parameters(verification="off").save(tmp_path / "off.json")
    done = cli("detect", "--mono", "--images", images, "--out", pred, "--params", params)
    assert done.returncode == 0, done.stderr
    done = cli(
        "evaluate", "--mono", "--images", images, "--gt", test_data / "pldm" / "gt", "--pred", pred
    )
    assert done.returncode == 0, done.stderr
    summary = json.loads((pred / "report" / "summary.json").read_text())
    assert summary["settings"] == {
        "tolerance_px": 5,
        "min_on_truth": 0.9,
        "max_dist": 0.0075,
        "pixel_method": "bsds",
        "truth": "bsds",
    }
    stage = summary["stages"][0]
    ids = read_image(pred / "104_lines.png", "unchanged")
    hand = _by_hand(ids, load_mono_truth(test_data / "pldm" / "gt" / "104.mat", "bsds"))
    assert (stage["P"], stage["TP"], stage["FP"]) == (hand["P"], hand["TP"], hand["FP"])
    assert (
        hand["TP"] == 1 and hand["FP"] >= 1
    )  # the wire is found, with a few false pieces beside it
    assert stage["TPR"] == hand["TP"] / hand["P"] and stage["FPPI"] == hand["FP"]
    assert stage["pixel"]["precision"] == pytest.approx(hand["pixel_precision"])
    assert stage["pixel"]["recall"] == pytest.approx(hand["pixel_recall"])
    assert stage["pixel"]["max_dist_px"] == pytest.approx(0.0075 * math.hypot(540, 360))
    report = pred / "report"
    for name in (
        "index.html",
        "per_image.csv",
        "table3_2d_detection.csv",
        "confusion.png",
        "thumbnails/104_2d_detection.png",
    ):
        assert (report / name).is_file(), name
    assert "bsds matching" in (report / "index.html").read_text()


# ---------------------------------------------------------------------- the preset
def test_thin_lines_preset_loads_and_changes_only_its_documented_fields(cli, test_data, tmp_path):
    doc = json.loads(PRESET.read_text())
    preset = Parameters.load(PRESET)
    defaults = Parameters()
    changed = {k for k, v in preset.to_dict().items() if v != defaults.to_dict()[k]}
    assert changed == set(PRESET_FIELDS) == set(doc["parameters"]) == set(doc["changes"])
    assert {k: getattr(preset, k) for k in PRESET_FIELDS} == PRESET_FIELDS
    assert all(len(why) > 40 for why in doc["changes"].values())  # each change says why
    assert (defaults.min_cc_size, defaults.max_diff_curvature) == (
        20,
        0.2,
    )  # TABLE 7 stays the default
    done = cli(
        "detect",
        "--mono",
        test_data / "pldm" / "images" / "109.jpg",
        "--out",
        tmp_path,
        "--params",
        PRESET,
    )
    assert done.returncode == 0, done.stderr
    assert Parameters.load(tmp_path / "parameters.json") == preset  # the run records what it used


# ----------------------------------------------------------------- detect --mono outputs and errors
def test_detect_mono_writes_line_ids_lines_json_and_overlay(test_data, tmp_path, cli):
    done = cli("detect", "--mono", test_data / "pldm" / "images" / "12.jpg", "--out", tmp_path)
    assert done.returncode == 0, done.stderr
    ids = read_image(tmp_path / "12_lines.png", "unchanged")
    assert ids.dtype == np.uint16 and ids.shape == (540, 360)
    doc = read_lines_json(tmp_path / "12_lines.json")
    assert (
        not doc["stereo"]
        and doc["image_size"] == [360, 540]
        and len(doc["lines"]) == ids.max() >= 3
    )
    first = doc["lines"][0]
    assert len(first["centre"]) == len(first["thickness_px"]) >= 20 and len(first["border1"]) >= 20
    overlay = read_image(tmp_path / "12_overlay.png")
    assert overlay.shape == (540, 360, 3)
    assert "2D detection" in done.stdout


def _one_line_error(done, text):
    assert done.returncode == 2, done.stderr
    errors = [
        line for line in done.stderr.splitlines() if "error" in line
    ]  # progress lines may come first
    assert (
        len(errors) == 1
        and errors[0].startswith("catenary evaluate: error: ")
        and text in errors[0]
    ), done.stderr
    assert "Traceback" not in done.stderr


def test_evaluate_mono_errors_name_the_missing_or_mismatched_truth(test_data, tmp_path, cli):
    images, gt = tmp_path / "images", tmp_path / "gt"
    images.mkdir()
    gt.mkdir()
    for name in ("104", "109"):
        shutil.copy(test_data / "pldm" / "images" / f"{name}.jpg", images)
        shutil.copy(test_data / "pldm" / "gt" / f"{name}.mat", gt / f"gt_{name}.mat")  # other names
    args = ("evaluate", "--mono", "--images", images, "--out", tmp_path / "report")
    _one_line_error(
        cli(*args, "--gt", gt),
        "expected NAME.mat for image NAME): 104, 109; the folder holds gt_104.mat, gt_109.mat",
    )
    (gt / "gt_104.mat").rename(
        gt / "109.mat"
    )  # 104's truth (540x360) under 109's name (a 360x540 image)
    (gt / "gt_109.mat").rename(gt / "104.mat")
    _one_line_error(
        cli(*args, "--gt", gt),
        f"{gt / '104.mat'}: the ground truth is 360x540 px, 104.jpg 540x360 px",
    )
    pred = tmp_path / "pred"
    assert cli("detect", "--mono", "--images", images, "--out", pred).returncode == 0
    _one_line_error(
        cli("evaluate", "--mono", "--images", pred, "--gt", gt),
        "holds `catenary detect --mono` results but no images: give the photographs' folder as "
        "--images and this one as --pred",
    )


# ---------------------------------------------------- duplicates among a single image's lines
def _horizontal(cid: int, row: int, x0: int, x1: int) -> LineCandidate:
    """A 3 px thick horizontal line: borders on rows row-1 and row+1 over x0..x1."""
    xs = np.arange(x0, x1 + 1)
    b1 = np.stack([xs, np.full_like(xs, row - 1)], 1)
    b2 = np.stack([xs, np.full_like(xs, row + 1)], 1)
    fit = BorderFit(0.0, (float(row), 0.0, 0.0), 0.0, (float(x0), float(x1)))
    pairs = np.concatenate([b1, b2], 1).astype(float)
    return LineCandidate(cid, b1, b2, fit, fit, pairs, (b1 + b2) / 2.0, np.full(len(xs), 2.0))


def test_a_line_mostly_within_2px_of_a_longer_kept_one_is_its_duplicate():
    lines = [
        _horizontal(1, 20, 10, 100),  # rows 19-21, the longest (with line 3): taken first
        _horizontal(2, 22, 30, 80),  # rows 21-23: all within 2 px of line 1
        _horizontal(3, 40, 10, 100),  # rows 39-41: far from all
        _horizontal(4, 24, 90, 150),  # rows 23-25: row 23 over x 90..102 near line 1
        _horizontal(5, 21, 10, 60),  # a piece of line 1 scored higher than it: still its copy
    ]
    scores = np.array([0.9, 0.8, 0.7, 0.6, 0.95])
    share, duplicate, covering = covered_by_longer(lines, scores, (60, 160))
    # line 4: 13 of its 3 x 61 pixels lie near line 1 (lines 2 and 5, duplicates, cover nothing)
    assert np.allclose(share, [0.0, 1.0, 0.0, 13 / 183, 1.0])
    assert duplicate.tolist() == [False, True, False, False, True]
    assert covering.tolist() == [-1, 0, -1, 0, 0]


def test_single_image_run_reports_each_wire_once(test_data):
    """On a real PLDM photograph (one wire) the shipped model keeps several candidates along the
    same wire; the single-image output keeps the longest and removes the pieces within 2 px of it
    as duplicates, and chapter 4's score of the output loses no line."""
    from annotations.matching import score_stage
    from pipeline.duplicates import TEST_COVERED
    from pipeline.run import run_mono
    from pipeline.verification import verify_2d

    rgb = read_image(test_data / "pldm" / "images" / "104.jpg")
    truth = load_mono_truth(test_data / "pldm" / "gt" / "104.mat", "bsds")
    result = run_mono(rgb, Parameters())
    same = Parameters(verification_min_score_2d=result.verification_2d.threshold)
    plain = verify_2d(
        result.detection_2d.candidates,
        result.features,
        result.preprocessing.rgb,
        same,
        single_image=True,
    )
    kept = result.verification_2d.kept
    assert {c.id for c in kept} < {c.id for c in plain.kept} and len(kept) < len(plain.kept) - 2
    before, after = score_stage(plain.kept, truth), score_stage(kept, truth)
    assert after.TP == before.TP == after.P and after.FP <= before.FP
    # no kept line has half its pixels within 2 px of the kept lines longer than it
    grow = np.ones((5, 5), np.uint8)
    for line in kept:
        longer = np.zeros(truth.shape, np.uint8)
        for other in kept:
            if other.length_px > line.length_px:
                longer |= other.mask(truth.shape).astype(np.uint8)
        assert np.mean(cv2.dilate(longer, grow).astype(bool)[line.mask(truth.shape)]) < 0.5
    dropped = [r for r in result.verification_2d.rejections if r.test == TEST_COVERED]
    assert len(dropped) == len(plain.kept) - len(kept)
    assert all(
        r.measured >= r.limit == 0.5 and "duplicate of candidate" in r.detail for r in dropped
    )
    literal = run_mono(rgb, Parameters(verification="off"))  # the dissertation's 2D stages
    assert literal.verification_2d.kept == literal.detection_2d.candidates
