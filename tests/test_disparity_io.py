"""Disparity map files: PFM (Middlebury) and KITTI's 16-bit PNG round trips, conventions and bad
files."""

from __future__ import annotations

import numpy as np
import pytest

from pipeline.disparity_io import read_kitti_png, read_pfm, write_kitti_png, write_pfm
from pipeline.errors import FileFormatError, InputError
from pipeline.fileio import read_image


def disparity_map():
    rng = np.random.default_rng(2)
    d = rng.uniform(0.5, 60.0, (37, 51)).astype(np.float32)
    d[3, 4] = np.nan
    d[10, :5] = np.nan
    return d


def test_pfm_round_trip_keeps_floats_rows_and_missing(tmp_path):
    d = disparity_map()
    path = write_pfm(tmp_path / "disparity.pfm", d)
    raw = path.read_bytes()
    assert raw.startswith(b"Pf\n51 37\n-1")  # one channel, width height, little endian
    # PFM stores the bottom row first
    header_end = raw.index(b"\n", raw.index(b"\n", 3) + 1) + 1
    first_stored = np.frombuffer(raw[header_end : header_end + 4 * 51], "<f4")
    assert np.array_equal(first_stored, d[-1])
    back = read_pfm(path)
    assert back.dtype == np.float32 and back.shape == d.shape
    assert np.array_equal(np.isnan(back), np.isnan(d))
    assert np.array_equal(back[np.isfinite(d)], d[np.isfinite(d)])


def test_kitti_png_is_disparity_times_256_and_zero_for_none(tmp_path):
    d = disparity_map()
    path = write_kitti_png(tmp_path / "disparity.png", d)
    stored = read_image(path, "unchanged")
    assert stored.dtype == np.uint16 and stored[3, 4] == 0
    assert stored[0, 0] == int(np.rint(d[0, 0] * 256))
    back = read_kitti_png(path)
    assert np.array_equal(np.isnan(back), np.isnan(d))
    assert np.nanmax(np.abs(back - d)) <= 0.5 / 256 + 1e-6
    with pytest.raises(InputError, match="exceeds"):
        write_kitti_png(tmp_path / "big.png", np.full((4, 4), 300.0))


def test_bad_disparity_files_say_what_is_wrong(tmp_path):
    (tmp_path / "text.pfm").write_text("hello")
    with pytest.raises(FileFormatError, match="not a PFM"):
        read_pfm(tmp_path / "text.pfm")
    with pytest.raises(InputError, match="no such"):
        read_pfm(tmp_path / "missing.pfm")
    from pipeline.fileio import atomic_write_image

    atomic_write_image(tmp_path / "grey8.png", np.zeros((5, 5), np.uint8))
    with pytest.raises(FileFormatError, match="16-bit"):
        read_kitti_png(tmp_path / "grey8.png")
    with pytest.raises(InputError, match="2D"):
        write_pfm(tmp_path / "x.pfm", np.zeros((2, 2, 3)))
