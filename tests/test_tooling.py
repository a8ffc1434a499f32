"""The lint and type gates of the test command (bootstrap.sh test) read pyproject.toml and fail.

Each gate runs on a small file in ``tmp_path`` with the repository's configuration, so
these tests show that a finding fails the gate and that the settings are the project's
(100 columns, not ruff's 88; mypy's check_untyped_defs), not the tools' defaults.
"""

from __future__ import annotations

import subprocess
import sys
import tomllib
from pathlib import Path

REPO = Path(__file__).resolve().parent.parent
CONFIG = REPO / "pyproject.toml"


def _run(*args: str | Path, cwd: Path) -> subprocess.CompletedProcess:
    return subprocess.run(
        [sys.executable, "-m", *map(str, args)],
        cwd=cwd,
        capture_output=True,
        text=True,
        timeout=300,
    )


def _ruff(tmp_path: Path, source: str, *command: str) -> subprocess.CompletedProcess:
    (tmp_path / "sample.py").write_text(source)
    return _run("ruff", *command, "--config", CONFIG, "--no-cache", "sample.py", cwd=tmp_path)


def test_ruff_check_allows_100_columns_and_fails_on_101_and_on_a_bug(tmp_path):
    line_95 = "TEXT = '" + "x" * 86 + "'\n"  # over ruff's default 88, within the project's 100
    line_101 = "TEXT = '" + "x" * 92 + "'\n"
    assert len(line_95) == 96 and len(line_101) == 102
    ok = _ruff(tmp_path, line_95, "check")
    assert ok.returncode == 0, ok.stdout + ok.stderr
    too_long = _ruff(tmp_path, line_101, "check")
    assert too_long.returncode == 1 and "E501" in too_long.stdout
    bug = _ruff(tmp_path, "def f(x=[]):\n    return zip(x, x)\n", "check")
    assert bug.returncode == 1
    assert "B006" in bug.stdout and "B905" in bug.stdout  # bugbear is selected


def test_ruff_format_check_fails_on_unformatted_code(tmp_path):
    assert _ruff(tmp_path, "x = 1\n", "format", "--check").returncode == 0
    unformatted = _ruff(tmp_path, "x = {  'a':1 }\n", "format", "--check")
    assert unformatted.returncode == 1
    assert "sample.py" in unformatted.stdout + unformatted.stderr


def test_mypy_fails_on_a_type_error_inside_an_unannotated_function(tmp_path):
    # mypy's default skips unannotated bodies; the project's check_untyped_defs does not
    (tmp_path / "sample.py").write_text("def f():\n    x: int = 'text'\n    return x\n")
    result = _run(
        "mypy",
        "--config-file",
        CONFIG,
        "--cache-dir",
        tmp_path / "cache",
        "sample.py",
        cwd=tmp_path,
    )
    assert result.returncode == 1, result.stdout + result.stderr
    assert "sample.py:2: error" in result.stdout and "[assignment]" in result.stdout


def test_the_test_command_runs_every_gate_on_the_headless_layers():
    config = tomllib.loads(CONFIG.read_text())
    assert config["tool"]["ruff"]["line-length"] == 100
    assert set(config["tool"]["mypy"]["files"]) == {"pipeline", "annotations", "gui/cli"}
    (qt,) = [o for o in config["tool"]["mypy"]["overrides"] if "gui.qt.*" in o["module"]]
    assert qt["follow_imports"] == "skip"  # the Qt app is ruff's only
    script = (REPO / "bootstrap.sh").read_text()
    test_job = script[script.index("  test)") : script.index(";;", script.index("  test)"))]
    for gate in ("ruff check .", "ruff format --check .", "mypy", "pytest"):
        assert gate in test_job
