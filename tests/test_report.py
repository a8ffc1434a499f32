"""The HTML report: an autoescaped template, links to every table, depth tables as in the CSVs."""

from __future__ import annotations

import csv
import dataclasses
import json
from html.parser import HTMLParser

import numpy as np
import pytest
from markupsafe import escape
from scoring_scene import SHAPE, FakeDetector, two_line_truth

from annotations.depth_scoring import LineDepthError
from annotations.project import ProjectStore, create_project, open_project
from annotations.report import write_report
from annotations.run_scoring import evaluate_run, project_pair_source
from annotations.runs import run_project
from pipeline.calibration import StereoCalibration

HOSTILE = "<img src=x onerror=alert(1)>&\"'"


class _Page(HTMLParser):
    """The links, pictures and tables of a page; each table with the <h2> above it."""

    def __init__(self):
        super().__init__()
        self.links, self.pictures, self.tables = [], [], []
        self._heading, self._in_h2, self._cell = "", False, None

    def handle_starttag(self, tag, attrs):
        attrs = dict(attrs)
        if tag == "a":
            self.links.append(attrs["href"])
        elif tag == "img":
            self.pictures.append(attrs["src"])
        elif tag == "h2":
            self._in_h2, self._heading = True, ""
        elif tag == "table":
            self.tables.append((self._heading, []))
        elif tag == "tr":
            self.tables[-1][1].append([])
        elif tag in ("td", "th"):
            self._cell = ""

    def handle_endtag(self, tag):
        if tag == "h2":
            self._in_h2 = False
        elif tag in ("td", "th"):
            self.tables[-1][1][-1].append(self._cell)
            self._cell = None

    def handle_data(self, data):
        if self._in_h2:
            self._heading += data
        if self._cell is not None:
            self._cell += data

    def table(self, heading_start: str) -> list[list[str]]:
        return next(rows for heading, rows in self.tables if heading.startswith(heading_start))


@pytest.fixture(scope="module")
def scored(tmp_path_factory):
    """(project, evaluation, pair source): the stand-in detector run on two hand-made pairs."""
    folder = tmp_path_factory.mktemp("report") / "proj"
    calibration = StereoCalibration.ideal((SHAPE[1], SHAPE[0]), 100.0, 30.0)
    project = create_project(folder, "report", calibration)
    store = ProjectStore(project)
    for i in range(2):
        left = np.full(SHAPE + (3,), i, np.uint8)
        pair_id = f"pair_{i:03d}"
        project = store.add_pair(pair_id, left, left.copy(), truth=two_line_truth(pair_id))
    run_project(project, "r1", detector=FakeDetector())
    project = open_project(project.folder)
    return project, evaluate_run(project, "r1"), project_pair_source(project, "r1")


def _depth_errors() -> list[LineDepthError]:
    rng = np.random.default_rng(3)
    out = []
    lines = ((HOSTILE, 1, 1, 40), (HOSTILE, 4, 2, 25), ("pair_001", 1, 1, 31))
    for pair_id, detection, line, n in lines:
        true = rng.uniform(4.0, 12.0, n)
        out.append(LineDepthError(pair_id, detection, line, true, rng.normal(0.0, 0.05, n) * true))
    return out


def _hostile(evaluation):
    """The evaluation with pair_000 renamed to a name that is HTML, and a title that is too."""
    first = dataclasses.replace(evaluation.evaluations[0], pair_id=HOSTILE)
    return dataclasses.replace(
        evaluation, title=f"run {HOSTILE}", evaluations=(first,) + evaluation.evaluations[1:]
    )


def test_hostile_names_are_escaped_everywhere(scored, tmp_path):
    _, evaluation, source = scored
    depth = (_depth_errors(), [("pair_<b>9</b>", "no readable lines.json in the run (<gone>)")])
    page = write_report(
        _hostile(evaluation),
        tmp_path / "rep",
        lambda pid: source("pair_000" if pid == HOSTILE else pid),
        depth=depth,
    )
    text = page.read_text()
    assert "<img src=x" not in text and "<b>9</b>" not in text and "<gone>" not in text
    assert text.count(escape(HOSTILE)) >= 6  # title, tables, depth table, thumbnails
    assert (
        "pair_&lt;b&gt;9&lt;/b&gt;: depth not scored: no readable lines.json in the run "
        "(&lt;gone&gt;)"
    ) in text
    parsed = _Page()
    parsed.feed(text)
    assert f"thumbnails/{HOSTILE}_growing.png" in parsed.pictures  # the browser reads the name back
    assert all((page.parent / src).is_file() for src in parsed.pictures)


def test_every_table_is_linked_and_the_depth_tables_equal_their_csvs(scored, tmp_path):
    _, evaluation, source = scored
    errors = _depth_errors()
    page = write_report(evaluation, tmp_path / "rep", source, depth=(errors, []))
    folder = page.parent
    parsed = _Page()
    parsed.feed(page.read_text())
    tables = sorted(p.name for p in folder.iterdir() if p.suffix in (".csv", ".json"))
    assert {"depth_lines.csv", "depth_pairs.csv", "table3_2d_detection.csv"} <= set(tables)
    assert set(tables) <= set(parsed.links)
    assert all((folder / link).is_file() for link in parsed.links)
    shown = parsed.table("Depth error against stereo truth")
    written = list(csv.reader((folder / "depth_pairs.csv").open()))
    assert shown == written and [row[0] for row in written[1:]] == [HOSTILE, "pair_001"]
    summary = json.loads((folder / "summary.json").read_text())["depth"]
    assert summary["files"] == ["depth_lines.csv", "depth_pairs.csv"]
    for row, pair in zip(written[1:], summary["pairs"], strict=True):
        mine = [e for e in errors if e.pair_id == row[0]]
        error = np.abs(np.concatenate([e.error_m for e in mine]))
        true = np.concatenate([e.true_depth_m for e in mine])
        assert pair["pair"] == row[0] and pair["lines"] == int(row[1]) == len(mine)
        assert pair["points"] == int(row[2]) == len(error)
        recount = (np.median(error), np.percentile(error, 90), np.median(error / true))
        for key, value, cell in zip(
            ("median_m", "p90_m", "relative"), recount, row[3:6], strict=True
        ):
            assert pair[key] == pytest.approx(value) and f"{pair[key]:.4f}" == cell
    lines = list(csv.DictReader((folder / "depth_lines.csv").open()))
    assert (
        [(int(r["detection"]), int(r["points"])) for r in lines]
        == [(d["detection"], d["points"]) for d in summary["lines"]]
        == [(1, 40), (4, 25), (1, 31)]
    )


def test_the_page_explains_errors_in_the_review_panes_words(scored, tmp_path):
    """Line 2 of the scene is lost (its edges were cut apart); candidate 2 is false to the end."""
    _, evaluation, source = scored
    page = write_report(evaluation, tmp_path / "rep", source)
    parsed = _Page()
    parsed.feed(page.read_text())
    errors = parsed.table("Errors of the last stage (growing)")
    assert errors[0] == ["Image pair", "kind", "id", "why"]
    missed = [r for r in errors if r[0] == "pair_000" and r[1].startswith("false negative")]
    assert (
        [r[2] for r in missed] == ["2"]
        and "lost at feature extraction" in missed[0][3]
        and "cut apart" in missed[0][3]
    )
    false = [r for r in errors if r[0] == "pair_000" and r[1].startswith("false positive")]
    assert [r[2] for r in false] == ["2"]
    assert (
        "candidate 2: introduced by 2D detection, survived 2D detection, 3D filtering, "
        "merging, growing"
    ) in false[0][3]
    fates = parsed.table("What became of each true line")
    assert [r[:2] for r in fates[1:]] == [[p, k] for p in ("pair_000", "pair_001") for k in "12"]
    assert "summary.json" not in {row[0] for row in fates}
    assert "depth" not in json.loads((page.parent / "summary.json").read_text())
