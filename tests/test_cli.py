import subprocess
import sys

from gui.cli.commands import COMMAND_NAMES


def _catenary(*args):
    return subprocess.run(
        [sys.executable, "-m", "gui.cli.main", *args], capture_output=True, text=True
    )


def test_help_lists_every_subcommand():
    done = _catenary("--help")
    assert done.returncode == 0
    for name in COMMAND_NAMES:
        assert name in done.stdout


def test_every_subcommand_has_help():
    for name in COMMAND_NAMES:
        done = _catenary(name, "--help")
        assert done.returncode == 0, (name, done.stderr)
        assert "usage: catenary " + name in done.stdout
