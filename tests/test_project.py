import json
import os

import numpy as np
import pytest

import pipeline.calibration as calibration_module
from annotations.project import PROJECT_FILE, ProjectStore, RunEntry, create_project, open_project
from annotations.truth import Stroke, Truth
from pipeline.errors import FileFormatError, InputError


def _images(seed=0):
    rng = np.random.default_rng(seed)
    return rng.integers(0, 255, (12, 16, 3), dtype=np.uint8), rng.integers(
        0, 255, (12, 16, 3), dtype=np.uint8
    )


def _truth(pair="pair_000"):
    return (
        Truth(pair, (16, 12))
        .with_new_line()
        .with_stroke(1, Stroke("polyline", ((1, 3), (14, 5)), 2.0))
    )


def _project(tmp_path):
    store = ProjectStore(create_project(tmp_path / "proj", "test"))
    left, right = _images()
    store.add_pair(
        "pair_000",
        left,
        right,
        source={"left_frame": 12, "right_frame": 19, "left_time": 0.48, "right_time": 0.76},
        truth=_truth(),
    )
    project = store.add_pair("pair_001", *_images(1))
    return project, left, right


def test_create_add_reopen(tmp_path):
    project, left, right = _project(tmp_path)
    back = open_project(tmp_path / "proj")
    assert back == project and back.pair_ids == ("pair_000", "pair_001")
    l2, r2 = back.load_pair("pair_000")
    assert np.array_equal(l2, left) and np.array_equal(r2, right)
    assert back.load_truth("pair_000") == _truth() and back.load_truth("pair_001") is None
    assert back.pairs_without_truth() == ("pair_001",)
    assert back.pair("pair_000").source["right_time"] == 0.76
    assert (tmp_path / "proj" / "truth" / "pair_000_mask.png").is_file()
    doc = json.loads((tmp_path / "proj" / PROJECT_FILE).read_text())
    assert doc["pairs"][0] == {
        "id": "pair_000",
        "left": "pairs/pair_000_left.png",
        "right": "pairs/pair_000_right.png",
        "rectified": True,
        "source": {"left_frame": 12, "right_frame": 19, "left_time": 0.48, "right_time": 0.76},
        "truth": "truth/pair_000.json",
    }
    store = ProjectStore(back)
    saved = store.set_truth("pair_001", _truth("pair_001"))
    assert open_project(back.folder).pairs_without_truth() == () == saved.pairs_without_truth()
    assert back.pair("pair_001").truth is None, "a Project is a value: the store does not change it"
    store.add_run(RunEntry("default", "runs/default", "runs/default/parameters.json"))
    assert open_project(back.folder).run("default").folder == "runs/default"
    assert store.project.run("default").folder == "runs/default" and store.project.pair_ids == (
        "pair_000",
        "pair_001",
    )


def test_refuses_bad_changes(tmp_path):
    project, left, right = _project(tmp_path)
    store = ProjectStore(project)
    with pytest.raises(InputError, match="already has a pair"):
        store.add_pair("pair_000", left, right)
    with pytest.raises(InputError, match="must start with a letter"):
        store.add_pair("../x", left, right)
    with pytest.raises(InputError, match="differ in size"):
        store.add_pair("pair_009", left, right[:5])
    with pytest.raises(InputError, match="not 'pair_001'"):
        store.set_truth("pair_001", _truth("pair_000"))
    with pytest.raises(InputError, match="already holds a project"):
        create_project(project.folder, "again")
    with pytest.raises(InputError, match="has no calibration"):
        project.calibration()


def test_unknown_fields_survive_a_save(tmp_path):
    project, _, _ = _project(tmp_path)
    doc = json.loads(project.file.read_text())
    doc["owner"] = "team"
    doc["pairs"][0]["weather"] = "fog"
    doc["runs"] = [{"name": "r1", "folder": "runs/r1", "parameters": None, "machine": "x"}]
    project.file.write_text(json.dumps(doc))
    ProjectStore.open(project.folder).save()
    again = json.loads(project.file.read_text())
    assert again["owner"] == "team" and again["pairs"][0]["weather"] == "fog"
    assert again["runs"][0]["machine"] == "x"


def test_failed_save_keeps_previous_project_file(tmp_path, monkeypatch):
    project, left, right = _project(tmp_path)
    before = project.file.read_bytes()

    def boom(src, dst):
        raise OSError(13, "Permission denied")

    store = ProjectStore(project)
    monkeypatch.setattr(os, "replace", boom)
    with pytest.raises(InputError, match="could not save the pair image"):
        store.add_pair("pair_002", left, right)
    with pytest.raises(
        InputError, match=r"catenary-project\.json: could not save the project file"
    ):
        store.save()
    monkeypatch.undo()
    assert project.file.read_bytes() == before
    assert open_project(project.folder).pair_ids == ("pair_000", "pair_001")


@pytest.mark.parametrize(
    "change, where, problem",
    [
        (lambda d: d.update(version=7), "version", "newer"),
        (lambda d: d.pop("name"), "name", "missing"),
        (lambda d: d.update(pairs={}), "pairs", "must be a list"),
        (lambda d: d["pairs"][1].pop("left"), r"pairs\[1\]\.left", "missing"),
        (
            lambda d: d["pairs"][0].update(rectified="yes"),
            r"pairs\[0\]\.rectified",
            "true or false",
        ),
        (
            lambda d: d["pairs"][0]["source"].update(left_frame="12"),
            r"pairs\[0\]\.source\.left_frame",
            "number",
        ),
        (lambda d: d["pairs"][1].update(id="pair_000"), r"pairs\[1\]\.id", "used twice"),
        (lambda d: d["pairs"][1].update(id="a/b"), r"pairs\[1\]\.id", "only letters"),
        (lambda d: d.update(runs=[{"folder": "runs/x"}]), r"runs\[0\]\.name", "missing"),
    ],
)
def test_strict_reading(tmp_path, change, where, problem):
    project, _, _ = _project(tmp_path)
    doc = json.loads(project.file.read_text())
    change(doc)
    project.file.write_text(json.dumps(doc))
    with pytest.raises(FileFormatError, match=rf"catenary-project\.json: {where}: .*{problem}"):
        open_project(project.folder)


def test_missing_project(tmp_path):
    with pytest.raises(InputError, match="no such project folder"):
        open_project(tmp_path / "nothing")
    with pytest.raises(InputError, match="is not a catenary project"):
        open_project(tmp_path)


def test_calibration_is_saved_and_loaded(tmp_path):
    calib = calibration_module.StereoCalibration.ideal((16, 12), 20.0, 30.0)
    project = create_project(tmp_path / "p", "c", calib)
    back = open_project(project.folder).calibration()
    assert np.allclose(back.Q, calib.Q) and back.unit == "mm"


def test_threads_sharing_one_store_keep_every_change(tmp_path):
    """The app's saver and an export worker change the project through one store at once."""
    from concurrent.futures import ThreadPoolExecutor

    store = ProjectStore(create_project(tmp_path / "proj", "threads"))
    left, right = _images()
    ids = [f"pair_{k:03d}" for k in range(12)]
    with ThreadPoolExecutor(4) as pool:
        list(pool.map(lambda pair_id: store.add_pair(pair_id, left, right, truth=None), ids))
    with ThreadPoolExecutor(4) as pool:
        list(pool.map(lambda pair_id: store.set_truth(pair_id, _truth(pair_id)), ids[::2]))
    on_disk = open_project(store.folder)
    assert sorted(store.project.pair_ids) == ids == sorted(on_disk.pair_ids)
    assert store.project.pairs_without_truth() == on_disk.pairs_without_truth()
    assert sorted(on_disk.pairs_without_truth()) == ids[1::2]
    assert not store.changed()
