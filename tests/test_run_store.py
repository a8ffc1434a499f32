"""Issue 19: a run record is a value that never writes; RunStore is the one writer of run.json."""

import json
from concurrent.futures import ThreadPoolExecutor

from annotations.run_records import RUN_FILE, PairStatus, RunRecord, RunStore, open_run


def _store(tmp_path) -> RunStore:
    store = RunStore(RunRecord(tmp_path / "run", "s", "parameters.json", (), (), "2026-12-17"))
    store.save()
    return store


def _done(pair_id: str) -> PairStatus:
    return PairStatus(pair_id, "done", f"pairs/{pair_id}.json", None, 1.5, {"depth": 0.5})


def test_a_record_changed_as_a_value_writes_nothing(tmp_path):
    store = _store(tmp_path)
    before = (store.folder / RUN_FILE).read_bytes()
    changed = store.record.with_pair(_done("p0"))
    assert changed.done() == ("p0",) and store.record.done() == ()
    assert (store.folder / RUN_FILE).read_bytes() == before
    assert store.save(changed).done() == ("p0",) == open_run(store.folder).done()


def test_each_store_keeps_the_pairs_other_writers_recorded(tmp_path):
    """Two runs of one run folder (two `catenary detect --run s`): neither holds a stale record."""
    a = _store(tmp_path)
    b = RunStore.open(a.folder)
    a.record_pair(_done("p0"), ("Detection 2D",))
    assert b.record_pair(_done("p1")).done() == ("p0", "p1")
    assert b.record.stages == ("Detection 2D",), "b took a's stages from disk, not its own base"
    failed = PairStatus("p0", "failed", None, "bad pair", 0.1)
    assert a.record_pair(failed).done() == ("p1",)
    assert a.record.status("p0") == failed
    on_disk = open_run(a.folder)
    assert on_disk.pairs == a.record.pairs and on_disk.done() == ("p1",)
    doc = json.loads((a.folder / RUN_FILE).read_text())
    assert [p["id"] for p in doc["pairs"]] == ["p0", "p1"] and doc["pairs"][1]["timings"] == {
        "depth": 0.5
    }


def test_threads_sharing_one_store_keep_every_pair(tmp_path):
    store = _store(tmp_path)
    ids = [f"pair_{k:03d}" for k in range(16)]
    with ThreadPoolExecutor(4) as pool:
        list(pool.map(lambda pair_id: store.record_pair(_done(pair_id)), ids))
    assert sorted(store.record.done()) == ids == sorted(open_run(store.folder).done())
