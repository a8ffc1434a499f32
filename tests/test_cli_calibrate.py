"""`catenary calibrate` and `catenary rectify`: outputs on real boards, and one-line errors (exit 2)
on bad input."""

from __future__ import annotations

import subprocess
import sys
from pathlib import Path

import cv2
import numpy as np
import pytest

from gui.cli.main import main
from pipeline.calibration_io import load_calibration
from pipeline.fileio import read_image

IDS = ("02", "05", "08", "11", "14", "17", "20", "23")


@pytest.fixture(scope="module")
def boards(test_data) -> Path:
    return test_data / "stereo-calibration"


@pytest.fixture(scope="module")
def calib_file(boards, tmp_path_factory) -> Path:
    out = tmp_path_factory.mktemp("calib") / "calib.yml"
    assert (
        main(
            [
                "calibrate",
                str(boards / "left*.jpg"),
                str(boards / "right*.jpg"),
                "--board",
                "9x6",
                "--square",
                "1.0",
                "--out",
                str(out),
            ]
        )
        == 0
    )
    return out


def _error_line(capsys) -> str:
    """The one error line on stderr; lines before it may only be progress milestones ("calibrating:
    40% ...")."""
    err = capsys.readouterr().err.strip().splitlines()
    assert err and all(line.startswith("calibrating: ") for line in err[:-1]), err
    assert "Traceback" not in "\n".join(err)
    return err[-1]


def test_calibrate_prints_the_quality_table_and_writes_the_file(boards, tmp_path, capsys):
    out = tmp_path / "sub" / "calib.yml"
    code = main(
        [
            "calibrate",
            str(boards / "left*.jpg"),
            str(boards / "right*.jpg"),
            "--board",
            "9x6",
            "--square",
            "24",
            "--unit",
            "mm",
            "--out",
            str(out),
        ]
    )
    captured = capsys.readouterr()
    assert code == 0
    for words in (
        "RMS reprojection, left camera",
        "RMS reprojection, right camera",
        "RMS reprojection, stereo",
        "rectified epipolar error",
        "pairs used",
        "pairs skipped",
        "left02.jpg + right02.jpg",
        f"wrote {out}",
    ):
        assert words in captured.out
    used = next(line for line in captured.out.splitlines() if line.startswith("pairs used"))
    assert used.split()[-1] == str(len(IDS))
    assert "calibrating" in captured.err and "100%" in captured.err  # progress on stderr
    calib = load_calibration(out)
    assert calib.unit == "mm" and calib.square_size == 24.0 and calib.rms_stereo < 0.3
    assert 60 < calib.baseline < 130  # the rig's baseline is about 3.9 squares
    assert not list(out.parent.glob(".*.tmp"))


def test_rectify_writes_the_cropped_pair_and_the_check_image(boards, calib_file, tmp_path, capsys):
    calib = load_calibration(calib_file)
    out = tmp_path / "rect"
    assert (
        main(
            [
                "rectify",
                str(boards / "left05.jpg"),
                str(boards / "right05.jpg"),
                "--calib",
                str(calib_file),
                "--out",
                str(out),
            ]
        )
        == 0
    )
    assert "wrote" in capsys.readouterr().out
    left, right = (
        read_image(out / "left05_rectified.png"),
        read_image(out / "right05_rectified.png"),
    )
    w, h = calib.rectified_size
    assert left.shape == right.shape == (h, w, 3)
    check = read_image(out / "left05_right05_side_by_side.png")
    assert check.shape == (h, 2 * w, 3)
    green = np.all(check == (0, 255, 0), axis=2).all(axis=1)
    assert np.array_equal(np.flatnonzero(green), np.arange(0, h, 32))
    # The rows line up: the board's corners lie on the same rows in both rectified views.
    corners = [
        cv2.findChessboardCorners(cv2.cvtColor(v, cv2.COLOR_RGB2GRAY), (9, 6))[1]
        for v in (left, right)
    ]
    assert np.abs(corners[0].reshape(-1, 2)[:, 1] - corners[1].reshape(-1, 2)[:, 1]).mean() < 1.0


def test_rectify_with_the_author_files(boards, tmp_path, capsys):
    out = tmp_path / "author"
    assert (
        main(
            [
                "rectify",
                str(boards / "left08.jpg"),
                str(boards / "right08.jpg"),
                "--calib",
                str(boards / "intrinsics.yml"),
                "--extrinsics",
                str(boards / "extrinsics.yml"),
                "--out",
                str(out),
            ]
        )
        == 0
    )
    assert "544x396" in capsys.readouterr().out  # the author's alpha = 1 common ROI
    assert read_image(out / "left08_rectified.png").shape == (396, 544, 3)


def _calibrate_args(left, right, out):
    return ["calibrate", str(left), str(right), "--board", "9x6", "--out", str(out)]


def test_calibrate_errors(boards, tmp_path, capsys):
    blank = tmp_path / "blank01.png"
    cv2.imwrite(str(blank), np.full((512, 640), 100, np.uint8))
    broken = tmp_path / "broken01.jpg"
    broken.write_bytes(b"garbage")
    out = tmp_path / "c.yml"
    cases = [
        (
            _calibrate_args(tmp_path / "nothing*.jpg", boards / "right*.jpg", out),
            ["nothing*.jpg", "no files match"],
        ),
        (_calibrate_args(blank, blank, out), ["found in none of the 1 pairs", str(tmp_path)]),
        (
            _calibrate_args(broken, boards / "right02.jpg", out),
            ["broken01.jpg", "not a readable image"],
        ),
        (
            _calibrate_args(boards / "left*.jpg", boards / "right0*.jpg", out),
            ["8 left images but 3 right"],
        ),
        (
            [
                "calibrate",
                str(boards / "left*.jpg"),
                str(boards / "right*.jpg"),
                "--board",
                "nine",
                "--out",
                str(out),
            ],
            ["board must be inner corners"],
        ),
    ]
    for args, words in cases:
        assert main(args) == 2, args
        line = _error_line(capsys)
        assert line.startswith("catenary calibrate: error:")
        for word in words:
            assert word in line, (word, line)
    assert not out.exists()


def test_rectify_errors(boards, calib_file, tmp_path, capsys):
    left, right = boards / "left05.jpg", boards / "right05.jpg"
    small = tmp_path / "small.png"
    cv2.imwrite(str(small), np.zeros((256, 320, 3), np.uint8))
    other = tmp_path / "other.png"
    cv2.imwrite(str(other), np.zeros((480, 640, 3), np.uint8))
    text = calib_file.read_text()
    no_q = tmp_path / "no_q.yml"
    lines, skipping = [], False
    for line in text.splitlines():  # drop the Q block properly
        if line.startswith("Q:"):
            skipping = True
            continue
        if skipping and line.startswith(" "):
            continue
        skipping = False
        lines.append(line)
    no_q.write_text("\n".join(lines) + "\n")
    bad_p1 = tmp_path / "bad_p1.yml"
    bad_p1.write_text(
        text.replace(
            "P1: !!opencv-matrix\n   rows: 3\n   cols: 4",
            "P1: !!opencv-matrix\n   rows: 4\n   cols: 3",
        )
    )
    cases = [
        ([tmp_path / "absent.jpg", right, calib_file], ["absent.jpg", "no such image file"]),
        ([left, small, calib_file], ["small.png", "320x256", "640x512", "same size"]),
        (
            [other, other, calib_file],
            ["other.png", "640x480", "calibration's image size", "640x512"],
        ),
        ([left, right, no_q], ["no_q.yml", "missing key 'Q'"]),
        ([left, right, bad_p1], ["bad_p1.yml", "P1", "3x4"]),
        ([left, right, tmp_path / "none.yml"], ["none.yml", "no such calibration file"]),
    ]
    for (l_img, r_img, cal), words in cases:
        code = main(
            ["rectify", str(l_img), str(r_img), "--calib", str(cal), "--out", str(tmp_path / "o")]
        )
        assert code == 2, words
        line = _error_line(capsys)
        assert line.startswith("catenary rectify: error:")
        for word in words:
            assert word in line, (word, line)
    assert not (tmp_path / "o").exists()


def test_errors_through_the_real_command_have_no_traceback(boards, tmp_path):
    done = subprocess.run(
        [
            sys.executable,
            "-m",
            "gui.cli.main",
            "rectify",
            str(boards / "left05.jpg"),
            str(boards / "right05.jpg"),
            "--calib",
            str(boards / "intrinsics.yml"),
            "--out",
            str(tmp_path),
        ],
        capture_output=True,
        text=True,
    )
    assert done.returncode == 2
    err = done.stderr.strip().splitlines()
    assert len(err) == 1 and "Traceback" not in done.stderr
    assert "missing key 'R'" in err[0] and "intrinsics.yml" in err[0]
