"""A non-editable install works without the checkout; cache and crash-log locations honour
$CATENARY_CACHE.

The slow tests build the wheel from a copy of the package folders, install it
into a fresh venv outside the checkout that reuses this venv's dependencies
(a ``.pth`` line), and run the installed ``catenary`` from a folder outside
the checkout.
"""

from __future__ import annotations

import json
import os
import shutil
import subprocess
import sys
import sysconfig
import zipfile
from pathlib import Path

import pytest

from pipeline import locations

REPO = Path(__file__).resolve().parent.parent
PACKAGES = {"annotations", "gui", "pipeline", "catenary_resources"}
"""The wheel's top-level import names (``resources/`` installs as ``catenary_resources``)."""

_CHECK = r"""
import json, sys
from pathlib import Path
import annotations, gui, pipeline
from annotations.sample import RECIPE_PATH, load_recipe, sample_folder
from pipeline.locations import resource
from pipeline.parameters import Parameters
recipe = load_recipe(RECIPE_PATH)
preset = Parameters.load(resource("presets", "pldm-thin-lines.json"))
print(json.dumps({
    "modules": [m.__file__ for m in (annotations, gui, pipeline)],
    "recipe_path": str(RECIPE_PATH),
    "seeds": recipe["seeds"],
    "sample_folder": str(sample_folder()),
    "preset_changes": sorted(k for k, v in preset.to_dict().items()
                             if v != Parameters().to_dict()[k]),
    "sys_path": sys.path,
}))
"""

_TOP_LEVEL = r"""
import importlib.metadata as md, json
names = {}
unreadable = []
for dist in md.distributions():
    files = dist.files
    if files is None:
        top = (dist.read_text("top_level.txt") or "").split()
        if not top:
            unreadable.append(dist.metadata["Name"])
    else:
        top = {f.parts[0] for f in files if f.parts and f.parts[0] != ".."
               and not f.parts[0].endswith((".dist-info", ".data", ".egg-info"))}
    for name in top:
        stem = name.split(".")[0]  # gui.py, gui.cpython-311-x86_64-linux-gnu.so -> gui
        names.setdefault(stem, set()).add((dist.metadata["Name"], str(dist.locate_file(""))))
print(json.dumps({"names": {k: sorted(v) for k, v in names.items()}, "unreadable": unreadable,
                  "count": len(list(md.distributions()))}))
"""


def _run(args, cwd, **kw):
    return subprocess.run(
        [str(a) for a in args], cwd=cwd, capture_output=True, text=True, timeout=600, **kw
    )


@pytest.fixture(scope="module")
def installed(tmp_path_factory):
    """(python, catenary, a folder outside the checkout, the wheel): the wheel installed in a fresh
    venv."""
    import setuptools

    if tuple(int(p) for p in setuptools.__version__.split(".")[:2]) < (70, 1):
        pytest.fail(
            f"setuptools {setuptools.__version__} cannot build the wheel offline: the test extra "
            "needs >= 70.1 (bash bootstrap.sh setup reinstalls)"
        )
    root = tmp_path_factory.mktemp("packaging")
    source = (
        root / "source"
    )  # a clean copy: no stale build/ folder, nothing written into the checkout
    source.mkdir()
    for name in ("pyproject.toml", "README.md"):
        shutil.copy2(REPO / name, source / name)
    for folder in ("annotations", "gui", "pipeline", "resources"):
        shutil.copytree(
            REPO / folder, source / folder, ignore=shutil.ignore_patterns("__pycache__", "*.pyc")
        )
    built = _run(
        [
            sys.executable,
            "-m",
            "pip",
            "wheel",
            "-q",
            "--no-deps",
            "--no-build-isolation",
            "-w",
            root / "wheel",
            source,
        ],
        cwd=root,
    )
    assert built.returncode == 0, built.stderr[-3000:]
    (wheel,) = (root / "wheel").glob("catenary-*.whl")
    venv = root / "venv"
    made = _run([sys.executable, "-m", "venv", "--without-pip", venv], cwd=root)
    assert made.returncode == 0, made.stderr
    python = venv / "bin" / "python"
    site = Path(
        _run(
            [python, "-c", "import sysconfig; print(sysconfig.get_paths()['purelib'])"], cwd=root
        ).stdout.strip()
    )
    deps = {sysconfig.get_paths()["purelib"], sysconfig.get_paths()["platlib"]}
    (site / "catenary-deps.pth").write_text("".join(f"{p}\n" for p in sorted(deps)))
    done = _run(
        [sys.executable, "-m", "pip", "--python", python, "install", "-q", "--no-deps", wheel],
        cwd=root,
    )
    assert done.returncode == 0, done.stderr[-3000:]
    elsewhere = root / "elsewhere"
    elsewhere.mkdir()
    return python, venv / "bin" / "catenary", elsewhere, wheel


@pytest.mark.slow
def test_installed_commands_help(installed):
    _, catenary, elsewhere, _ = installed
    top = _run([catenary, "--help"], cwd=elsewhere)
    assert top.returncode == 0, top.stderr
    assert "demo" in top.stdout and "detect" in top.stdout
    demo = _run([catenary, "demo", "--help"], cwd=elsewhere)
    assert demo.returncode == 0, demo.stderr
    assert demo.stdout.startswith("usage: catenary demo")


@pytest.mark.slow
def test_installed_copy_reads_recipe_and_preset_from_package_data(installed):
    python, _, elsewhere, _ = installed
    venv = python.parent.parent
    from annotations.sample import sample_folder

    env = {**os.environ, "CATENARY_CACHE": str(elsewhere / "cache")}
    done = _run([python, "-c", _CHECK], cwd=elsewhere, env=env)
    assert done.returncode == 0, done.stderr[-3000:]
    got = json.loads(done.stdout)
    # the same recipe bytes: an installed copy finds the sample project a checkout generated
    assert got["sample_folder"] == str(elsewhere / "cache" / sample_folder().name)
    assert all(Path(m).is_relative_to(venv) for m in got["modules"]), got["modules"]
    assert Path(got["recipe_path"]).is_relative_to(venv)
    assert Path(got["recipe_path"]).parent.name == "catenary_resources"
    assert (
        got["seeds"]
        == json.loads((REPO / "resources" / "sample_project.json").read_text())["seeds"]
    )
    preset = json.loads((REPO / "resources" / "presets" / "pldm-thin-lines.json").read_text())
    assert got["preset_changes"] == sorted(preset["parameters"])
    assert str(REPO) not in got["sys_path"] and "" not in got["sys_path"][1:]


@pytest.mark.slow
def test_installed_detect_with_the_installed_preset_gives_the_checkouts_lines(
    installed, cli, tmp_path
):
    python, catenary, elsewhere, _ = installed
    image = REPO / "tests" / "data" / "pldm" / "images" / "109.jpg"
    preset = _run(
        [
            python,
            "-c",
            "from pipeline.locations import resource; "
            "print(resource('presets', 'pldm-thin-lines.json'))",
        ],
        cwd=elsewhere,
    ).stdout.strip()
    assert Path(preset).is_relative_to(python.parent.parent)
    done = _run(
        [catenary, "detect", "--mono", image, "--params", preset, "--out", elsewhere / "out"],
        cwd=elsewhere,
    )
    assert done.returncode == 0, done.stderr[-3000:]
    here = cli(
        "detect",
        "--mono",
        image,
        "--params",
        REPO / "resources" / "presets" / "pldm-thin-lines.json",
        "--out",
        tmp_path,
    )
    assert here.returncode == 0, here.stderr
    installed_lines = json.loads((elsewhere / "out" / "109_lines.json").read_text())
    assert installed_lines == json.loads((tmp_path / "109_lines.json").read_text())
    assert installed_lines["lines"]


@pytest.mark.slow
def test_wheel_ships_every_file_of_resources(installed):
    *_, wheel = installed
    with zipfile.ZipFile(wheel) as archive:
        shipped = {n for n in archive.namelist() if n.startswith("catenary_resources/")}
    files = {
        p.relative_to(REPO / "resources").as_posix()
        for p in (REPO / "resources").rglob("*")
        if p.is_file() and "__pycache__" not in p.parts
    }
    assert len(files) >= 3 and shipped == {f"catenary_resources/{f}" for f in files}


@pytest.mark.slow
def test_wheel_ships_every_module_of_the_packages(installed):
    """A new sub-package (say gui/qt/) must be added to ``packages`` in pyproject.toml, or it is
    left out."""
    *_, wheel = installed
    with zipfile.ZipFile(wheel) as archive:
        shipped = {
            n
            for n in archive.namelist()
            if n.endswith(".py") and not n.startswith("catenary_resources/")
        }
    modules = {
        p.relative_to(REPO).as_posix()
        for folder in ("annotations", "gui", "pipeline")
        for p in (REPO / folder).rglob("*.py")
        if "__pycache__" not in p.parts
    }
    assert len(modules) > 50 and shipped == modules, sorted(shipped ^ modules)


@pytest.mark.slow
def test_installed_bench_says_it_needs_a_checkout(installed):
    _, catenary, elsewhere, _ = installed
    done = _run([catenary, "bench", "--list"], cwd=elsewhere)
    assert done.returncode == 2
    lines = done.stderr.strip().splitlines()
    assert len(lines) == 1 and "need a source checkout" in lines[0], done.stderr


def test_bench_lists_modules_in_the_checkout(cli):
    done = cli("bench", "--list")
    assert done.returncode == 0, done.stderr
    listed = set(done.stdout.split())
    modules = (REPO / "tests" / "benchmarks").glob("bench_*.py")
    assert listed == {p.stem.removeprefix("bench_") for p in modules}
    assert listed


@pytest.mark.slow
def test_top_level_names_do_not_clash_with_the_dependency_set(installed):
    """Every installed distribution's RECORD: only catenary provides its four top-level names."""
    python, _, elsewhere, wheel = installed
    with zipfile.ZipFile(wheel) as archive:
        shipped = set(archive.namelist())
    top = {n.split("/")[0] for n in shipped}
    assert {n for n in top if not n.endswith(".dist-info")} == PACKAGES
    done = _run([python, "-c", _TOP_LEVEL], cwd=elsewhere)
    assert done.returncode == 0, done.stderr[-3000:]
    got = json.loads(done.stdout)
    assert got["count"] > 50, "the dependency set is not visible in the fresh venv"
    assert not got["unreadable"], (
        f"distributions without RECORD or top_level.txt: {got['unreadable']}"
    )
    venv = str(python.parent.parent)
    for name in PACKAGES:
        providers = got["names"].get(name, [])
        assert [d for d, _ in providers if d != "catenary"] == [], (
            f"{name} also installed by {providers}"
        )
        assert any(d == "catenary" and where.startswith(venv) for d, where in providers), (
            name,
            providers,
        )


def test_resource_in_a_checkout_that_is_not_installed(monkeypatch):
    shipped = REPO / "resources" / "sample_project.json"
    assert locations.resource("sample_project.json").read_bytes() == shipped.read_bytes()
    monkeypatch.setattr(locations, "RESOURCES_PACKAGE", "catenary_resources_absent")
    assert locations.resource("presets", "x.json") == REPO / "resources" / "presets" / "x.json"


def test_cache_and_crash_log_follow_catenary_cache(monkeypatch, tmp_path, cli):
    from annotations.sample import sample_folder
    from gui.cli.commands import demo
    from gui.qt.sync_open import index_cache_dir

    monkeypatch.setenv("CATENARY_CACHE", str(tmp_path / "cache"))
    assert locations.cache_dir() == tmp_path / "cache"
    assert sample_folder().parent == tmp_path / "cache"
    assert index_cache_dir(None) == tmp_path / "cache" / "footage-index"

    def broken(args):
        raise RuntimeError("a bug for the crash log")

    monkeypatch.setattr(demo, "run", broken)
    done = cli("demo")
    assert done.returncode == 3
    log = tmp_path / "cache" / "crash.log"
    assert str(log) in done.stderr and "a bug for the crash log" in log.read_text()


@pytest.mark.skipif(
    not sys.platform.startswith("linux"), reason="XDG_CACHE_HOME is the Linux convention"
)
def test_cache_without_catenary_cache_is_the_platform_user_cache(monkeypatch, tmp_path):
    monkeypatch.delenv("CATENARY_CACHE", raising=False)
    monkeypatch.setenv("XDG_CACHE_HOME", str(tmp_path / "xdg"))
    assert locations.cache_dir() == tmp_path / "xdg" / "catenary"
    assert locations.crash_log() == locations.cache_dir() / "crash.log"
