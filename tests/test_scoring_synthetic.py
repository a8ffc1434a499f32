"""On generated scenes the report's numbers equal those recomputed from the generator's exact
truth."""

import csv
import io
import json

import cv2
import numpy as np
import pytest

from annotations.project import ProjectStore, create_project, open_project
from annotations.report import report_run
from annotations.run_scoring import evaluate_run
from annotations.runs import run_project
from annotations.truth import lines_from_instance_mask, truth_from_masks
from pipeline.fileio import atomic_write_bytes
from pipeline.outputs import read_lines_json
from pipeline.synthetic import SceneConfig, generate_pair

SEEDS = (3, 11)


def _recount(stage_lines: dict, instance: np.ndarray):
    """Chapter 4's counts written out again from scratch: Euclidean bands, >= 90 %, TN from source
    ids."""
    shape = instance.shape
    bands = {
        k: cv2.distanceTransform((~m).astype(np.uint8), cv2.DIST_L2, cv2.DIST_MASK_PRECISE) <= 5
        for k, m in lines_from_instance_mask(instance)
    }
    union = np.any(np.stack(list(bands.values())), axis=0)
    rows, false_2d = [], None
    for index, (stage, lines) in enumerate(stage_lines.items()):
        found, fp_ids = set(), []
        for line in lines:
            m = line.mask(shape)
            if m.sum() and union[m].mean() >= 0.9:
                found.add(max(bands, key=lambda k: bands[k][m].sum()))
            else:
                fp_ids.append(line.id)
        row = {"stage": stage, "P": len(bands), "TP": len(found), "FP": len(fp_ids)}
        if index == 0:
            false_2d = set(fp_ids)
        else:
            present = {s for line in lines for s in line.source_ids}
            row["TN"] = len(false_2d - present)
            row["N"] = row["TN"] + row["FP"]
        rows.append(row)
    return rows


def synthetic_project(folder, pairs):
    """A project of generated pairs: truth = the exact left instance masks, plus
    synthetic/<id>_truth.npz."""
    first = next(iter(pairs.values()))
    project = create_project(folder, "synthetic", first.calibration)
    store = ProjectStore(project)
    for pid, pair in pairs.items():
        truth = truth_from_masks(pid, lines_from_instance_mask(pair.instance_mask_left))
        project = store.add_pair(pid, pair.left_rgb, pair.right_rgb, truth=truth)
        buffer = io.BytesIO()
        np.savez_compressed(buffer, instance_left=pair.instance_mask_left)
        atomic_write_bytes(project.path(f"synthetic/{pid}_truth.npz"), buffer.getvalue())
    return project


@pytest.mark.slow
def test_report_numbers_equal_a_recount_from_the_generator_truth(tmp_path):
    pairs = {f"pair_{s:03d}": generate_pair(s, SceneConfig(image_size=(480, 360))) for s in SEEDS}
    project = synthetic_project(tmp_path / "synthetic", pairs)
    results = {}
    run_project(project, on_pair=lambda pid, result, folder: results.__setitem__(pid, result))
    project = open_project(project.folder)
    evaluation = evaluate_run(project)
    page = report_run(project, evaluation, "default")
    summary = json.loads((page.parent / "summary.json").read_text())
    table3 = {
        r["Image pair"]: r for r in csv.DictReader((page.parent / "table3_2d_detection.csv").open())
    }
    table5 = {
        r["Image pair"]: r for r in csv.DictReader((page.parent / "table5_3d_filtering.csv").open())
    }
    totals = {}
    for pid, pair in pairs.items():
        expected = _recount(results[pid].stage_lines(), pair.instance_mask_left)
        reported = next(p for p in summary["pairs"] if p["pair"] == pid)["stages"]
        for want, got in zip(expected, reported, strict=True):
            assert {k: got[k] for k in want} == want, (pid, want["stage"])
            for k, v in want.items():
                if k != "stage":
                    totals[(want["stage"], k)] = totals.get((want["stage"], k), 0) + v
        assert {k: int(table3[pid][k]) for k in ("P", "TP", "FP")} == {
            k: expected[0][k] for k in ("P", "TP", "FP")
        }
        assert {k: int(table5[pid][k]) for k in ("P", "N", "TP", "FP", "TN")} == {
            k: next(e for e in expected if e["stage"] == "3D filtering")[k]
            for k in ("P", "N", "TP", "FP", "TN")
        }
    for stage in summary["stages"]:
        tp, p, fp = (totals[(stage["stage"], k)] for k in ("TP", "P", "FP"))
        assert stage["TPR"] == pytest.approx(tp / p) and stage["FPPI"] == pytest.approx(
            fp / len(SEEDS)
        )
        if stage["N"] is not None:
            n, tn = totals[(stage["stage"], "N")], totals[(stage["stage"], "TN")]
            assert stage["N"] == n and stage["FPR"] == (pytest.approx(fp / n) if n else None)
            assert stage["accuracy"] == pytest.approx((tp + tn) / (p + n))
    # scoring against the generator's npz directly gives the same numbers as the project truth built
    # from it
    exact = evaluate_run(project, truth_source="synthetic")
    assert [e.counts for e in exact.evaluations] == [e.counts for e in evaluation.evaluations]


def test_demo_detects_scores_and_reports_the_sample_project(tmp_path, monkeypatch, capsys):
    """`catenary demo` on a stand-in sample project (the real one is built by
    annotations.sample)."""
    import sys
    from types import SimpleNamespace

    from gui.cli.main import main

    project = synthetic_project(
        tmp_path / "sample", {"pair_000": generate_pair(5, SceneConfig(image_size=(400, 300)))}
    )
    monkeypatch.setitem(
        sys.modules,
        "annotations.sample",
        SimpleNamespace(ensure_sample_project=lambda progress=None: project.folder),
    )
    assert main(["demo"]) == 0
    out = capsys.readouterr().out
    page = project.folder / "runs" / "default" / "report" / "index.html"
    assert f"report: {page}" in out and page.is_file()
    assert "2D detection" in out.splitlines()[3] and "growing" in out
    assert open_project(project.folder).run("default").folder == "runs/default"
    lines = read_lines_json(project.folder / "runs" / "default" / "pair_000" / "lines.json")
    assert lines["lines"] is not None  # what the 3D pane and the depth scoring read
