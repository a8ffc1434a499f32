"""The truth saver's queue: typed save and project-change tasks, newest truth per pair, in order."""

from __future__ import annotations

import os

os.environ.setdefault("QT_QPA_PLATFORM", "offscreen")

from gui_support import small_project  # noqa: E402

from annotations.project import ProjectStore, open_project  # noqa: E402
from annotations.truth import Stroke, Truth  # noqa: E402
from gui.qt.document import ProjectChange, TruthSave, TruthSaver  # noqa: E402


def _truth(pair_id: str, row: int) -> Truth:
    t = Truth(pair_id, (160, 120)).with_new_line()
    return t.with_stroke(1, Stroke("polyline", ((5, row), (150, row)), 3.0))


def test_a_newer_truth_replaces_the_queued_one_and_changes_run_in_their_turn(qtbot, tmp_path):
    project = small_project(tmp_path / "p")
    first, second = project.pair_ids
    store = ProjectStore(project)
    saver = TruthSaver(store)
    seen = []

    def change(current):
        seen.append(current.project.load_truth(first))

    saver.request(first, _truth(first, 20))
    saver.update_project(change)
    saver.request(second, _truth(second, 40))
    saver.request(first, _truth(first, 60))  # replaces row 20 and goes behind the change
    kinds = [type(task) for task in saver._pending.values()]
    assert kinds == [ProjectChange, TruthSave, TruthSave]
    saver.start()
    assert saver.flush(10)
    saver.stop()
    assert seen == [None]  # the change ran before any truth was saved
    reopened = open_project(project.folder)
    assert reopened.load_truth(first) == _truth(first, 60)
    assert reopened.load_truth(second) == _truth(second, 40)
    assert store.project.load_truth(first) == _truth(first, 60) and not saver.errors
    assert store.project.pair(second).truth == "truth/pair_001.json"
