"""Issue 17, safety: every path a project file names stays inside the project folder."""

from __future__ import annotations

import json
import os

import numpy as np
import pytest

from annotations.project import PROJECT_FILE, ProjectStore, create_project, open_project
from annotations.truth import Stroke, Truth
from pipeline.errors import FileFormatError, InputError


def _project(tmp_path):
    rng = np.random.default_rng(0)
    store = ProjectStore(create_project(tmp_path / "proj", "paths"))
    store.add_pair("p1", *(rng.integers(0, 255, (12, 16, 3), dtype=np.uint8) for _ in range(2)))
    truth = Truth("p1", (16, 12)).with_new_line().with_stroke(1, Stroke("brush", ((2, 2),), 3))
    store.set_truth("p1", truth)
    victim = tmp_path / "victim"
    victim.mkdir()
    (victim / "notes.json").write_text("precious\n")
    (victim / "parameters.json").write_text("precious\n")
    return tmp_path / "proj", victim


def _edit(folder, change):
    doc = json.loads((folder / PROJECT_FILE).read_text())
    change(doc)
    (folder / PROJECT_FILE).write_text(json.dumps(doc))


def _set(doc, field, value):
    """Set a dotted field (``pairs.0.left``, ``footage.right``) of a project document."""
    *parents, last = field.split(".")
    target = doc
    for key in parents:
        if key == "footage" and doc.get("footage") is None:
            doc["footage"] = {}
        if key == "runs" and not doc.get("runs"):
            doc["runs"] = [
                {"name": "r1", "folder": "runs/r1", "parameters": "runs/r1/parameters.json"}
            ]
        target = target[int(key)] if key.isdigit() else target[key]
    target[last] = value


FIELDS = [
    ("pairs.0.left", "pairs[0].left"),
    ("pairs.0.right", "pairs[0].right"),
    ("pairs.0.truth", "pairs[0].truth"),
    ("runs.0.folder", "runs[0].folder"),
    ("runs.0.parameters", "runs[0].parameters"),
    ("calibration", "calibration"),
    ("footage.left", "footage.left"),
    ("footage.right", "footage.right"),
    ("footage.calibration", "footage.calibration"),
]


@pytest.mark.parametrize("field,where", FIELDS)
@pytest.mark.parametrize("kind", ["dotdot", "absolute", "symlink"])
def test_each_path_field_refuses_to_leave(tmp_path, cli, field, where, kind):
    folder, victim = _project(tmp_path)
    if kind == "symlink":
        (folder / "escape").symlink_to(victim, target_is_directory=True)
        value = "escape/notes.json"
    else:
        value = "../victim/notes.json" if kind == "dotdot" else str(victim / "notes.json")
    _edit(folder, lambda doc: _set(doc, field, value))
    with pytest.raises(FileFormatError, match="leaves the project folder") as caught:
        open_project(folder)
    assert caught.value.where == where
    result = cli("detect", "--project", folder, "--all", "--run", "r1")
    assert result.returncode == 2
    assert f"{where}: '{value}' leaves the project folder" in result.stderr, result.stderr
    assert (victim / "notes.json").read_text() == "precious\n"


def test_run_folder_escape_does_not_touch_victim(tmp_path, cli):
    """The issue's case: runs[].folder '../victim' made `detect --project` overwrite victim's
    parameters"""
    folder, victim = _project(tmp_path)
    _edit(
        folder,
        lambda doc: doc.update(runs=[{"name": "r1", "folder": "../victim", "parameters": None}]),
    )
    result = cli("detect", "--project", folder, "--all", "--run", "r1")
    assert (
        result.returncode == 2
        and "runs[0].folder: '../victim' leaves the project folder" in result.stderr
    )
    assert sorted(p.name for p in victim.iterdir()) == ["notes.json", "parameters.json"]
    assert (victim / "parameters.json").read_text() == "precious\n"


def test_runs_folder_linked_out_is_refused_at_write(tmp_path):
    """A `runs` link out of the folder: a new run (not in the project file yet) is refused before
    writing."""
    from annotations.runs import run_project

    folder, victim = _project(tmp_path)
    (folder / "runs").symlink_to(victim, target_is_directory=True)
    with pytest.raises(InputError, match="leaves the project folder"):
        run_project(open_project(folder), "r1")
    assert sorted(p.name for p in victim.iterdir()) == ["notes.json", "parameters.json"]


def test_truth_file_linked_out_is_never_written(tmp_path):
    folder, victim = _project(tmp_path)
    os.replace(folder / "truth" / "p1.json", tmp_path / "moved.json")
    (folder / "truth" / "p1.json").symlink_to(victim / "notes.json")
    with pytest.raises(FileFormatError, match=r"pairs\[0\].truth"):
        open_project(folder)
    assert (victim / "notes.json").read_text() == "precious\n"


def test_inside_paths_with_links_inside_still_work(tmp_path):
    folder, _ = _project(tmp_path)
    (folder / "pictures").symlink_to(folder / "pairs", target_is_directory=True)
    _edit(folder, lambda doc: doc["pairs"][0].update(left="pictures/p1_left.png"))
    assert open_project(folder).load_pair("p1")[0].shape == (12, 16, 3)


def test_external_pair_is_explicit_and_read_only(tmp_path):
    folder, victim = _project(tmp_path)
    rng = np.random.default_rng(1)
    import cv2

    for side in ("l", "r"):
        cv2.imwrite(str(victim / f"{side}.png"), rng.integers(0, 255, (10, 14, 3), dtype=np.uint8))
    before = {p.name: p.read_bytes() for p in victim.iterdir()}
    project = ProjectStore.open(folder).add_external_pair("ext", victim / "l.png", victim / "r.png")
    back = open_project(folder)
    assert back.pair("ext").external and back.load_pair("ext")[0].shape == (10, 14, 3)
    truth = Truth("ext", (14, 10)).with_new_line().with_stroke(1, Stroke("brush", ((3, 3),), 2))
    ProjectStore(back).set_truth("ext", truth)
    assert (folder / "truth" / "ext.json").is_file() and project.pair("ext").truth is None
    assert {p.name: p.read_bytes() for p in victim.iterdir()} == before
    # without the explicit flag the same paths are refused
    _edit(folder, lambda doc: doc["pairs"][1].pop("external"))
    with pytest.raises(FileFormatError, match=r"pairs\[1\].left"):
        open_project(folder)
