import os

import numpy as np
import pytest

from pipeline import fileio
from pipeline.errors import InputError


def test_atomic_write_replaces_and_failed_write_keeps_old(tmp_path, monkeypatch):
    target = tmp_path / "a.json"
    fileio.atomic_write_json(target, {"v": 1})

    def boom(src, dst):
        raise OSError("disk full")

    monkeypatch.setattr(os, "replace", boom)
    with pytest.raises(OSError):
        fileio.atomic_write_json(target, {"v": 2})
    monkeypatch.undo()
    assert fileio.read_json(target, "test") == {"v": 1}
    assert [p.name for p in tmp_path.iterdir()] == ["a.json"], "temporary file left behind"


def test_read_image_errors_name_the_file(tmp_path):
    with pytest.raises(InputError, match="missing.png: no such image"):
        fileio.read_image(tmp_path / "missing.png")
    bad = tmp_path / "bad.png"
    bad.write_bytes(b"\x89PNG garbage")
    with pytest.raises(InputError, match="bad.png: not a readable image"):
        fileio.read_image(bad)


def test_image_round_trip_keeps_rgb_order(tmp_path):
    img = np.zeros((4, 5, 3), np.uint8)
    img[..., 0] = 200
    fileio.atomic_write_image(tmp_path / "x.png", img)
    back = fileio.read_image(tmp_path / "x.png")
    assert back.shape == (4, 5, 3) and back[0, 0, 0] == 200 and back[0, 0, 2] == 0


def test_atomic_write_honours_the_umask(tmp_path):
    target = fileio.atomic_write_text(tmp_path / "t.txt", "x")
    assert target.stat().st_mode & 0o777 == 0o666 & ~fileio._UMASK
