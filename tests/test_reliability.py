"""Issue 17: bad inputs against every command, as a hostile or careless user gives them.

Each row: what is wrong, the command line, the exit code and words the one-line
message must contain. Exit 2 is bad input; 1 a project run with failed pairs;
0 an input that is handled (clipped, renamed) rather than refused. Every
command runs in this process through the ``cli`` fixture (conftest).
"""

from __future__ import annotations

import dataclasses
import json
import shlex
import shutil
import struct
import time
import zlib
from pathlib import Path

import cv2
import numpy as np
import pytest
from scoring_scene import SHAPE, FakeDetector, two_line_truth

from annotations.project import PROJECT_FILE, ProjectStore, create_project, open_project
from annotations.runs import run_project
from pipeline.calibration import StereoCalibration
from pipeline.calibration_io import save_calibration
from pipeline.parameters import Parameters


def _png_header(width: int, height: int) -> bytes:
    """A PNG declaring ``width`` x ``height``: a few rows of pixel data, the header is what
    counts."""

    def chunk(kind: bytes, data: bytes) -> bytes:
        crc = struct.pack(">I", zlib.crc32(kind + data) & 0xFFFFFFFF)
        return struct.pack(">I", len(data)) + kind + data + crc

    ihdr = struct.pack(">IIBBBBB", width, height, 8, 0, 0, 0, 0)
    rows = zlib.compress(b"\x00" * (width + 1) * 4)
    return b"\x89PNG\r\n\x1a\n" + chunk(b"IHDR", ihdr) + chunk(b"IDAT", rows) + chunk(b"IEND", b"")


def _corrupt_jpeg(shape=SHAPE) -> bytes:
    """Ten flipped bytes half-way into the scan: libjpeg decodes it anyway, with a warning on
    stderr."""
    rng = np.random.default_rng(0)
    image = cv2.GaussianBlur(rng.integers(0, 255, shape + (3,), dtype=np.uint8), (9, 9), 3)
    data = bytearray(cv2.imencode(".jpg", image)[1].tobytes())
    for i in range(len(data) // 2, len(data) // 2 + 10):
        data[i] ^= 0xFF
    return bytes(data)


def _calibration(**changes) -> StereoCalibration:
    calib = StereoCalibration.ideal((SHAPE[1], SHAPE[0]), 100.0, 30.0)
    matrices = {}
    for key, (row, col, value) in changes.items():
        m = np.array(getattr(calib, key))
        m[row, col] = value
        matrices[key] = m
    return dataclasses.replace(calib, **matrices)


@pytest.fixture(scope="module")
def assets(tmp_path_factory) -> Path:
    """Files shared by the rows (read only): images, calibrations, parameters, a scored project."""
    a = tmp_path_factory.mktemp("assets")
    rng = np.random.default_rng(1)
    image = rng.integers(0, 255, SHAPE + (3,), dtype=np.uint8)
    cv2.imwrite(str(a / "left.png"), image)
    cv2.imwrite(str(a / "right.png"), image)
    cv2.imwrite(str(a / "small.png"), image[:20, :30])
    (a / "cam0").mkdir()
    (a / "cam1").mkdir()
    cv2.imwrite(str(a / "cam0" / "f01.png"), image)
    cv2.imwrite(str(a / "cam1" / "f01.png"), image)
    (a / "corrupt.jpg").write_bytes(_corrupt_jpeg())
    (a / "huge.png").write_bytes(_png_header(20000, 20000))
    (a / "wide.png").write_bytes(_png_header(100000, 10))
    (a / "text.png").write_text("not an image\n")
    (a / "empty.png").write_bytes(b"")
    (a / "text.mat").write_text("MATLAB? no, a text file\n")
    (a / "long_text.mat").write_text("MATLAB? no, a longer text file.\n" * 20)
    (a / "deep.json").write_text("[" * 100_000 + "]" * 100_000)
    (a / "broken.json").write_text('{"format": "catenary.parameters", ')
    (a / "binary.json").write_bytes(b"\xff\xfe\x00garbage")
    Parameters().save(a / "params.json")
    doc = json.loads((a / "params.json").read_text())
    doc["parameters"]["min_cc_size"] = -5
    (a / "bad_value.json").write_text(json.dumps(doc))
    doc["version"] = 99
    (a / "newer.json").write_text(json.dumps(doc))
    save_calibration(_calibration(), a / "calib.yml")
    save_calibration(_calibration(P1=(0, 0, 0.0)), a / "focal0.yml")
    save_calibration(_calibration(T=(0, 0, -60.0)), a / "t_vs_q.yml")
    save_calibration(_calibration(Q=(3, 2, 0.0)), a / "q_zero.yml")
    save_calibration(_calibration(P2=(0, 0, 150.0)), a / "p2_focal.yml")
    save_calibration(_calibration(Q=(2, 3, 50.0)), a / "q_focal.yml")
    save_calibration(_calibration(K1=(0, 0, float("nan"))), a / "nan.yml")
    save_calibration(
        dataclasses.replace(_calibration(), image_size=(100000, 100000)), a / "big_size.yml"
    )
    (a / "garbage.yml").write_text("%YAML:1.0\n---\nM1: [1, 2\n")
    text = (a / "calib.yml").read_text()
    (a / "no_q.yml").write_text(
        "\n".join(line for line in text.splitlines() if not line.startswith("Q:"))
    )
    project = create_project(a / "proj", "bad inputs", _calibration())
    store = ProjectStore(project)
    for i in range(2):
        left = np.full(SHAPE + (3,), i, np.uint8)
        project = store.add_pair(f"pair_{i:03d}", left, left, truth=two_line_truth(f"pair_{i:03d}"))
    run_project(project, "r1", detector=FakeDetector())
    (a / "proj" / "synthetic").mkdir()
    np.savez_compressed(
        a / "proj" / "synthetic" / "pair_000_truth.npz", instance_left=np.zeros(SHAPE, np.uint16)
    )
    np.savez_compressed(
        a / "proj" / "synthetic" / "pair_001_truth.npz", instance_left=np.zeros(SHAPE, np.uint16)
    )
    (a / "images").mkdir()
    cv2.imwrite(str(a / "images" / "img1.png"), image)
    (a / "gt").mkdir()
    shutil.copy(a / "text.mat", a / "gt" / "img1.mat")
    (a / "gt_long").mkdir()
    shutil.copy(a / "long_text.mat", a / "gt_long" / "img1.mat")
    (a / "empty_dir").mkdir()
    pictures = (
        ("gt_small", np.zeros((20, 20), np.uint8)),
        ("gt_mask", np.zeros(SHAPE, np.uint8)),
        ("pred_rgb", image),
    )
    for folder, picture in pictures:
        (a / folder).mkdir()
        cv2.imwrite(
            str(a / folder / ("img1_lines.png" if folder == "pred_rgb" else "img1.png")), picture
        )
    shutil.copy(
        Path(__file__).parent / "data/stereo-calibration/intrinsics.yml", a / "intrinsics.yml"
    )
    return a


class World:
    """One row's view: the shared assets, a fresh copy of the project, a scratch folder."""

    def __init__(self, assets: Path, tmp: Path):
        self.a = assets
        self.tmp = tmp
        self.proj = tmp / "proj"
        shutil.copytree(assets / "proj", self.proj, symlinks=True)

    def edit(self, relative: str, change) -> Path:
        """Change a JSON file of the project copy: ``change(doc)`` in place."""
        path = self.proj / relative
        doc = json.loads(path.read_text())
        change(doc)
        path.write_text(json.dumps(doc))
        return self.proj

    def truncate(self, relative: str, keep: int = 40) -> Path:
        path = self.proj / relative
        path.write_bytes(path.read_bytes()[:keep])
        return self.proj

    def write(self, relative: str, data: bytes | str) -> Path:
        path = self.proj / relative
        path.write_bytes(data if isinstance(data, bytes) else data.encode())
        return self.proj

    def out(self) -> Path:
        return self.tmp / "out"


def _truth_point(doc, point):
    """Append ``point`` to the first stroke of a truth document."""
    doc["lines"][0]["strokes"][0]["points"].append(point)


def _pair(doc, **fields):
    doc["pairs"][0].update(fields)


PAIR = "{a}/left.png {a}/right.png --calib {a}/calib.yml --out {out}"
CALIBRATE = "calibrate {a}/left.png {a}/right.png --board 9x6 --square 25 --out {out}/c.yml"
R1 = "--run r1 --no-detect"
MONO = "evaluate --mono --images {a}/images"
T0 = "truth/pair_000.json"
P0 = "runs/r1/pairs/pair_000"

# (what is wrong, setup of the project copy or None, command, exit code, words of the message)
ROWS = [
    # ---------------------------------------------------------------- calibrate
    (
        "calibrate: no files match",
        None,
        "calibrate '{t}/none*.png' '{t}/none*.png' --board 9x6 --square 25 --out {out}/c.yml",
        2,
        ["no files match"],
    ),
    ("calibrate: board not WxH", None, CALIBRATE.replace("9x6", "nine"), 2, ["board"]),
    ("calibrate: board 1x1", None, CALIBRATE.replace("9x6", "1x1"), 2, [">= 2"]),
    ("calibrate: square 0", None, CALIBRATE.replace("25", "0"), 2, ["square size"]),
    ("calibrate: square -3", None, CALIBRATE.replace("25", "-3"), 2, ["square size"]),
    (
        "calibrate: --alpha 5",
        None,
        CALIBRATE + " --alpha 5",
        2,
        ["alpha must be -1 or lie in [0, 1]"],
    ),
    (
        "calibrate: --unit furlong",
        None,
        CALIBRATE + " --unit furlong",
        2,
        ["invalid choice: 'furlong'"],
    ),
    (
        "calibrate: no board in the pictures",
        None,
        CALIBRATE,
        2,
        ["was found in none of the 1 pairs"],
    ),
    (
        "calibrate: text files as images",
        None,
        CALIBRATE.replace("left", "text").replace("right", "text"),
        2,
        ["text.png", "not a readable image"],
    ),
    (
        "calibrate: 20000x20000 board image",
        None,
        CALIBRATE.replace("left", "huge").replace("right", "huge"),
        2,
        ["20000x20000", "larger than"],
    ),
    # ---------------------------------------------------------------- rectify
    (
        "rectify: left missing",
        None,
        "rectify {t}/nope.png {a}/right.png --calib {a}/calib.yml --out {out}",
        2,
        ["nope.png", "no such image"],
    ),
    (
        "rectify: text named .png",
        None,
        "rectify " + PAIR.replace("left", "text"),
        2,
        ["not a readable image"],
    ),
    ("rectify: empty file", None, "rectify " + PAIR.replace("left", "empty"), 2, ["empty.png"]),
    (
        "rectify: corrupt JPEG",
        None,
        "rectify " + PAIR.replace("left.png", "corrupt.jpg"),
        2,
        ["corrupt JPEG data"],
    ),
    (
        "rectify: 20000x20000 PNG",
        None,
        "rectify " + PAIR.replace("left", "huge"),
        2,
        ["20000x20000", "40 MP"],
    ),
    (
        "rectify: 100000 px wide PNG",
        None,
        "rectify " + PAIR.replace("left", "wide"),
        2,
        ["16384 px a side"],
    ),
    ("rectify: sizes differ", None, "rectify " + PAIR.replace("right", "small"), 2, ["small.png"]),
    (
        "rectify: calibration missing",
        None,
        "rectify " + PAIR.replace("{a}/calib", "{t}/none"),
        2,
        ["none.yml"],
    ),
    (
        "rectify: calibration not YAML",
        None,
        "rectify " + PAIR.replace("calib.yml", "garbage.yml"),
        2,
        ["garbage.yml"],
    ),
    (
        "rectify: calibration without Q",
        None,
        "rectify " + PAIR.replace("calib.yml", "no_q.yml"),
        2,
        ["'Q'"],
    ),
    (
        "rectify: stereo_calib intrinsics without extrinsics",
        None,
        "rectify {a}/left.png {a}/right.png --calib {a}/intrinsics.yml --out {out}",
        2,
        ["missing key 'R'"],
    ),
    (
        "rectify: P1 focal 0",
        None,
        "rectify " + PAIR.replace("calib.yml", "focal0.yml"),
        2,
        ["P1", "must be positive"],
    ),
    (
        "rectify: T contradicts Q",
        None,
        "rectify " + PAIR.replace("calib.yml", "t_vs_q.yml"),
        2,
        ["T (baseline 60)", "contradicts Q"],
    ),
    (
        "rectify: Q[3,2] = 0",
        None,
        "rectify " + PAIR.replace("calib.yml", "q_zero.yml"),
        2,
        ["Q[3, 2]", "no depth"],
    ),
    (
        "rectify: P2 focal differs",
        None,
        "rectify " + PAIR.replace("calib.yml", "p2_focal.yml"),
        2,
        ["P2", "differ"],
    ),
    (
        "rectify: Q focal contradicts P1",
        None,
        "rectify " + PAIR.replace("calib.yml", "q_focal.yml"),
        2,
        ["Q[2, 3]"],
    ),
    (
        "rectify: calibrated images 100000^2",
        None,
        "rectify " + PAIR.replace("calib.yml", "big_size.yml"),
        2,
        ["image_size", "larger than"],
    ),
    (
        "rectify: --out is a file",
        lambda w: (w.tmp / "out").write_text("x"),
        "rectify " + PAIR,
        2,
        ["out"],
    ),
    (
        "rectify: NaN in M1",
        None,
        "rectify " + PAIR.replace("calib.yml", "nan.yml"),
        2,
        ["M1", "finite"],
    ),
    (
        "rectify: cam0/f01 cam1/f01 keep both",
        None,
        "rectify " + PAIR.replace("left", "cam0/f01").replace("right", "cam1/f01"),
        0,
        ["f01_left_rectified.png", "f01_right_rectified.png"],
    ),
    (
        "rectify: output over an input",
        lambda w: (_copy(w, "left.png", "in/b_rectified.png"), _copy(w, "right.png", "in/b.png")),
        "rectify {t}/in/b_rectified.png {t}/in/b.png --calib {a}/calib.yml --out {t}/in",
        2,
        ["b_rectified.png", "overwrite an input"],
    ),
    # ---------------------------------------------------------------- synth
    ("synth: --pairs 1e20", None, "synth --pairs 1e20 --out {out}", 2, ["invalid int"]),
    ("synth: --pairs 10^20", None, f"synth --pairs {10**20} --out {{out}}", 2, ["1..10000"]),
    ("synth: --pairs 0", None, "synth --pairs 0 --out {out}", 2, ["1..10000"]),
    (
        "synth: --size 100000x100000",
        None,
        "synth --size 100000x100000 --out {out}",
        2,
        ["larger than"],
    ),
    ("synth: --size 0x10", None, "synth --size 0x10 --out {out}", 2, ["must be positive"]),
    ("synth: --size abc", None, "synth --size abc --out {out}", 2, ["WIDTHxHEIGHT"]),
    ("synth: --view up", None, "synth --view up --out {out}", 2, ["invalid choice: 'up'"]),
    (
        "synth: --out is a file",
        lambda w: (w.tmp / "out").write_text("x"),
        "synth --pairs 1 --size 64x48 --out {out}",
        2,
        ["cannot write there"],
    ),
    ("synth: --seed -1", None, "synth --seed -1 --out {out}", 2, ["--seed"]),
    # ---------------------------------------------------------------- detect: one pair, monocular
    (
        "detect: one image",
        None,
        "detect {a}/left.png --calib {a}/calib.yml --out {out}",
        2,
        ["LEFT and RIGHT"],
    ),
    ("detect: no --calib", None, "detect {a}/left.png {a}/right.png --out {out}", 2, ["--calib"]),
    (
        "detect: corrupt JPEG",
        None,
        "detect " + PAIR.replace("left.png", "corrupt.jpg"),
        2,
        ["corrupt JPEG data"],
    ),
    ("detect: 20000x20000 PNG", None, "detect " + PAIR.replace("left", "huge"), 2, ["20000x20000"]),
    (
        "detect: P1 focal 0",
        None,
        "detect " + PAIR.replace("calib.yml", "focal0.yml"),
        2,
        ["focal lengths"],
    ),
    (
        "detect: T contradicts Q",
        None,
        "detect " + PAIR.replace("calib.yml", "t_vs_q.yml"),
        2,
        ["contradicts Q"],
    ),
    (
        "detect: pair not the calibration's size",
        None,
        "detect " + PAIR.replace("left", "small").replace("right", "small"),
        2,
        ["small.png"],
    ),
    (
        "detect: params 100000 deep",
        None,
        "detect " + PAIR + " --params {a}/deep.json",
        2,
        ["deep.json", "nested too deeply"],
    ),
    (
        "detect: params not JSON",
        None,
        "detect " + PAIR + " --params {a}/broken.json",
        2,
        ["broken.json", "not valid JSON"],
    ),
    (
        "detect: params binary",
        None,
        "detect " + PAIR + " --params {a}/binary.json",
        2,
        ["not a text file"],
    ),
    (
        "detect: params value out of range",
        None,
        "detect " + PAIR + " --params {a}/bad_value.json",
        2,
        ["min_cc_size"],
    ),
    (
        "detect: params newer version",
        None,
        "detect " + PAIR + " --params {a}/newer.json",
        2,
        ["version"],
    ),
    (
        "detect --mono: 20000x20000 PNG",
        None,
        "detect --mono {a}/huge.png --out {out}",
        2,
        ["20000x20000", "larger than"],
    ),
    (
        "detect --mono: text named .png",
        None,
        "detect --mono {a}/text.png --out {out}",
        2,
        ["not a readable image"],
    ),
    (
        "detect --mono: corrupt JPEG",
        None,
        "detect --mono {a}/corrupt.jpg --out {out}",
        2,
        ["corrupt JPEG data"],
    ),
    ("detect --mono: no --out", None, "detect --mono {a}/left.png", 2, ["--out"]),
    (
        "detect --mono: empty folder",
        None,
        "detect --mono --images {a}/empty_dir --out {out}",
        2,
        ["no images"],
    ),
    (
        "detect --mono: --workers 0",
        None,
        "detect --mono --images {a}/images --out {out} --workers 0",
        2,
        ["--workers", "1..64"],
    ),
    (
        "detect --mono: --workers 100000",
        None,
        "detect --mono --images {a}/images --out {out} --workers 100000",
        2,
        ["1..64"],
    ),
    # ---------------------------------------------------------------- detect --project
    (
        "detect --project: no folder",
        None,
        "detect --project {t}/none --all",
        2,
        ["no such project folder"],
    ),
    (
        "detect --project: not a project",
        None,
        "detect --project {a}/empty_dir --all",
        2,
        ["not a catenary project"],
    ),
    (
        "detect --project: project file 100000 deep",
        lambda w: w.write(PROJECT_FILE, "[" * 100_000 + "]" * 100_000),
        "detect --project {p} --all",
        2,
        ["nested too deeply"],
    ),
    (
        "detect --project: project file cut short",
        lambda w: w.truncate(PROJECT_FILE),
        "detect --project {p} --all",
        2,
        ["not valid JSON"],
    ),
    (
        "detect --project: project file newer",
        lambda w: w.edit(PROJECT_FILE, lambda d: d.update(version=7)),
        "detect --project {p} --all",
        2,
        ["newer than this build"],
    ),
    (
        "detect --project: runs[0].folder ../victim",
        lambda w: w.edit(PROJECT_FILE, lambda d: d["runs"][0].update(folder="../victim")),
        "detect --project {p} --all --run r1",
        2,
        ["runs[0].folder: '../victim' leaves the project folder"],
    ),
    (
        "detect --project: absolute pair image",
        lambda w: w.edit(PROJECT_FILE, lambda d: _pair(d, left="/etc/passwd")),
        "detect --project {p} --all",
        2,
        ["pairs[0].left", "absolute"],
    ),
    (
        "detect --project: truth ../",
        lambda w: w.edit(PROJECT_FILE, lambda d: _pair(d, truth="../victim/n.json")),
        "detect --project {p} --all",
        2,
        ["pairs[0].truth", ".."],
    ),
    (
        "detect --project: pair id twice",
        lambda w: w.edit(PROJECT_FILE, lambda d: d["pairs"].append(dict(d["pairs"][0]))),
        "detect --project {p} --all",
        2,
        ["used twice"],
    ),
    (
        "detect --project: unknown pair",
        None,
        "detect --project {p} --pair nope",
        2,
        ["no pair 'nope'"],
    ),
    ("detect --project: which pairs?", None, "detect --project {p}", 2, ["--all"]),
    (
        "detect --project: run name ../x",
        None,
        "detect --project {p} --all --run ../x",
        2,
        ["run name '../x'"],
    ),
    (
        "detect --project: run.json cut short",
        lambda w: w.truncate("runs/r1/run.json"),
        "detect --project {p} --all --run r1",
        2,
        ["run.json", "not valid JSON"],
    ),
    (
        "detect --project: pair image missing -> pair failed",
        lambda w: (w.proj / "pairs/pair_000_left.png").unlink(),
        "detect --project {p} --pair pair_000 --run new",
        1,
        ["pair_000", "no such image file"],
    ),
    (
        "detect --project: corrupt JPEG pair -> pair failed",
        lambda w: w.write("pairs/pair_000_left.png", _corrupt_jpeg()),
        "detect --project {p} --pair pair_000 --run new",
        1,
        ["pair_000", "corrupt JPEG data"],
    ),
    (
        "detect --project: with --calib",
        None,
        "detect --project {p} --all --calib {a}/calib.yml",
        2,
        ["do not give images, --mono or --calib"],
    ),
    ("detect --project: --workers 0", None, "detect --project {p} --all --workers 0", 2, ["1..64"]),
    # ---------------------------------------------------------------- evaluate
    (
        "evaluate: --tolerance 100000",
        None,
        "evaluate {p} --run r1 --tolerance 100000",
        2,
        ["--tolerance", "0..100"],
    ),
    ("evaluate: --tolerance -1", None, "evaluate {p} --run r1 --tolerance -1", 2, ["--tolerance"]),
    ("evaluate: --max-dist 5", None, "evaluate {p} --run r1 --max-dist 5", 2, ["--max-dist"]),
    ("evaluate: --max-dist 0", None, "evaluate {p} --run r1 --max-dist 0", 2, ["--max-dist"]),
    (
        "evaluate: --min-on-truth 2",
        None,
        "evaluate {p} --run r1 --min-on-truth 2",
        2,
        ["--min-on-truth"],
    ),
    (
        "evaluate: truth image_size 200000^2",
        lambda w: w.edit(T0, lambda d: d.update(image_size=[200000, 200000])),
        "evaluate {p} " + R1,
        2,
        ["image_size", "larger than"],
    ),
    (
        "evaluate: truth point at 1e12 is clipped",
        lambda w: w.edit(T0, lambda d: _truth_point(d, [1e12, 1e12])),
        "evaluate {p} " + R1,
        0,
        ["report:"],
    ),
    (
        "evaluate: truth 100000 deep",
        lambda w: w.write(T0, "[" * 100_000 + "]" * 100_000),
        "evaluate {p} " + R1,
        2,
        ["pair_000.json", "nested too deeply"],
    ),
    (
        "evaluate: truth number of 5000 digits",
        lambda w: w.write(
            T0, (w.proj / T0).read_text().replace('"width": 1.0', '"width": ' + "9" * 5000, 1)
        ),
        "evaluate {p} " + R1,
        2,
        ["pair_000.json", "4300 digits"],
    ),
    (
        "evaluate: truth of another size",
        lambda w: w.edit(T0, lambda d: d.update(image_size=[60, 25])),
        "evaluate {p} " + R1,
        2,
        ["60x25", "120x50"],
    ),
    (
        "evaluate: a brush held still 200000 points",
        lambda w: w.edit(
            T0, lambda d: d["lines"][0]["strokes"][0].update(points=[[5, 10]] * 200_000)
        ),
        "evaluate {p} " + R1,
        0,
        ["report:"],
    ),
    (
        "evaluate: truth stroke width 0",
        lambda w: w.edit(T0, lambda d: d["lines"][0]["strokes"][0].update(width=0)),
        "evaluate {p} " + R1,
        2,
        ["width", "positive"],
    ),
    (
        "evaluate: truth of another pair",
        lambda w: w.edit(T0, lambda d: d.update(pair="pair_001")),
        "evaluate {p} " + R1,
        2,
        ["for pair 'pair_001'"],
    ),
    (
        "evaluate: truncated .npz run record",
        lambda w: w.truncate(P0 + ".npz", 200),
        "evaluate {p} " + R1,
        2,
        ["not a readable .npz"],
    ),
    (
        "evaluate: .npz run record is text",
        lambda w: w.write(P0 + ".npz", "hello"),
        "evaluate {p} " + R1,
        2,
        ["pair_000.npz"],
    ),
    (
        "evaluate: run record pixels out of range",
        lambda w: w.edit(P0 + ".json", lambda d: d.update(image_size=[2, 2])),
        "evaluate {p} " + R1,
        2,
        ["outside the 2x2 image"],
    ),
    (
        "evaluate: run.json record leaves the run",
        lambda w: w.edit(
            "runs/r1/run.json", lambda d: d["pairs"][0].update(record="../../../../etc/passwd")
        ),
        "evaluate {p} " + R1,
        2,
        ["pairs[0].record", "leaves the run folder"],
    ),
    (
        "evaluate: run.json parameters leave the run",
        lambda w: w.edit("runs/r1/run.json", lambda d: d.update(parameters="/etc/passwd")),
        "evaluate {p} " + R1,
        2,
        ["parameters", "leaves the run folder"],
    ),
    (
        "evaluate: run record arrays elsewhere",
        lambda w: w.edit(P0 + ".json", lambda d: d.update(arrays="../../../../etc/passwd")),
        "evaluate {p} " + R1,
        2,
        ["arrays", "must be a file name"],
    ),
    (
        "evaluate: run.json status bogus",
        lambda w: w.edit("runs/r1/run.json", lambda d: d["pairs"][0].update(status="great")),
        "evaluate {p} " + R1,
        2,
        ["status", "great"],
    ),
    (
        "evaluate: truncated synthetic truth",
        lambda w: w.truncate("synthetic/pair_000_truth.npz", 100),
        "evaluate {p} --truth synthetic " + R1,
        2,
        ["pair_000_truth.npz", "not a readable .npz"],
    ),
    (
        "evaluate: synthetic truth missing",
        lambda w: (w.proj / "synthetic/pair_001_truth.npz").unlink(),
        "evaluate {p} --truth synthetic " + R1,
        2,
        ["pairs without ground truth: pair_001"],
    ),
    ("evaluate: no such run", None, "evaluate {p} --run nope --no-detect", 2, ["no run 'nope'"]),
    (
        "evaluate: run folder leaves",
        lambda w: w.edit(PROJECT_FILE, lambda d: d["runs"][0].update(folder="/tmp")),
        "evaluate {p} --run r1",
        2,
        ["runs[0].folder", "absolute"],
    ),
    (
        "evaluate: --out holding someone's index.html",
        lambda w: (
            w.out().mkdir(),
            (w.out() / "index.html").write_text("my page"),
            (w.out() / "thumbnails").mkdir(),
        ),
        "evaluate {p} --run r1 --no-detect --out {out}",
        2,
        ["index.html, thumbnails", "not a catenary report"],
    ),
    (
        "evaluate --mono: text file named .mat",
        None,
        MONO + " --gt {a}/gt --out {out}",
        2,
        ["img1.mat", "not a readable MATLAB .mat file"],
    ),
    (
        "evaluate --mono: long text file named .mat",
        None,
        MONO + " --gt {a}/gt_long --out {out}",
        2,
        ["img1.mat", "not a readable MATLAB .mat file"],
    ),
    (
        "evaluate --mono: mask truth of another size",
        None,
        "evaluate --mono --images {a}/images --gt {a}/gt_small --format mask --out {out}",
        2,
        ["20x20", "120x50"],
    ),
    (
        "evaluate --mono: RGB lines image",
        None,
        "evaluate --mono --images {a}/images --gt {a}/gt_mask --format mask --pred {a}/pred_rgb",
        2,
        ["img1_lines.png", "one-channel instance image"],
    ),
    ("evaluate --mono: no --gt", None, MONO, 2, ["--gt"]),
    (
        "evaluate --mono: gt folder missing",
        None,
        MONO + " --gt {t}/none --out {out}",
        2,
        ["ground-truth folder"],
    ),
    (
        "evaluate --mono: empty image folder",
        None,
        "evaluate --mono --images {a}/empty_dir --gt {a}/gt",
        2,
        ["no images"],
    ),
    # ---------------------------------------------------------------- gui, bench, usage
    ("gui: no such project", None, "gui {t}/none", 2, ["no such project folder"]),
    (
        "bench: unknown module",
        None,
        "bench --only nope --out {out}/b.json",
        2,
        ["no such benchmark: nope"],
    ),
    ("unknown command", None, "synchronise", 2, ["invalid choice"]),
    ("no command", None, "", 2, []),
]


def _copy(w: World, source: str, target: str) -> Path:
    path = w.tmp / target
    path.parent.mkdir(parents=True, exist_ok=True)
    shutil.copy(w.a / source, path)
    return path


def test_the_table_is_big_enough():
    assert len(ROWS) >= 60 and len({r[0] for r in ROWS}) == len(ROWS)


@pytest.mark.parametrize("name,setup,command,code,words", ROWS, ids=[r[0] for r in ROWS])
def test_bad_input(assets, tmp_path, cli, name, setup, command, code, words):
    w = World(assets, tmp_path)
    if setup is not None:
        setup(w)
    argv = shlex.split(command.format(a=assets, p=w.proj, t=tmp_path, out=w.out()))
    started = time.perf_counter()
    result = cli(*argv)
    seconds = time.perf_counter() - started
    message = result.stderr + result.stdout
    assert result.returncode == code, message
    assert seconds < 60, f"{name}: {seconds:.0f} s"
    for word in words:
        assert word in message, message
    if code == 2 and argv:
        lines = (
            result.stderr.strip().splitlines()
        )  # progress lines or argparse's usage may come first
        assert [line for line in lines if "error" in line] == [lines[-1]], result.stderr
    assert "Traceback" not in message and "internal error" not in message
    if name.startswith("detect --project: runs[0].folder"):
        assert not (tmp_path / "victim").exists()
    if name.startswith("evaluate: --out holding"):
        assert (w.out() / "index.html").read_text() == "my page" and (
            w.out() / "thumbnails"
        ).is_dir()
    if name.startswith("rectify: cam0"):
        assert all((w.out() / f"f01_{side}_rectified.png").is_file() for side in ("left", "right"))


def test_project_still_opens_after_the_refusals(assets):
    """The rows ran on copies; the shared project itself is unchanged and valid."""
    assert open_project(assets / "proj").pair_ids == ("pair_000", "pair_001")


def test_stale_temporary_files_go_and_nothing_else(tmp_path):
    """Temporaries of killed writes are removed at the next run; a user's look-alike files stay."""
    import os
    import subprocess
    import sys

    from pipeline.fileio import remove_stale_temps, temp_file_for

    code = (
        "from pathlib import Path; from pipeline.fileio import temp_file_for; "
        f"temp_file_for(Path({str(tmp_path)!r}) / 'a.json')"
    )
    subprocess.run([sys.executable, "-c", code], check=True)  # its writer has exited: stale
    live = Path(temp_file_for(tmp_path / "b.json"))  # this process is alive: kept
    hour_ago = time.time() - 7200
    # another machine's, a user's, an earlier version's, a user's (all an hour old): removed?
    names = {
        ".c.json.1-abcdef.x1.tmp": True,
        ".notes.tmp": False,
        ".d.json.k3j_x9aa.tmp": True,
        "e.tmp": False,
    }
    for name in names:
        (tmp_path / name).write_text("x")
        os.utime(tmp_path / name, (hour_ago, hour_ago))
    assert remove_stale_temps(tmp_path) == 1 + sum(names.values())
    assert sorted(p.name for p in tmp_path.iterdir()) == sorted([live.name, ".notes.tmp", "e.tmp"])
