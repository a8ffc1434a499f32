"""Where catenary reads the files it ships and writes its cache and crash log.

The repository's ``resources/`` folder (sample recipe, parameter presets,
shipped models) is installed as the package ``catenary_resources`` (see
``[tool.setuptools.package-dir]`` in ``pyproject.toml``), so an installed
copy reads it through :mod:`importlib.resources` without the checkout.
"""

from __future__ import annotations

import importlib.resources
import os
import traceback
from pathlib import Path

import platformdirs

RESOURCES_PACKAGE = "catenary_resources"
_CHECKOUT_RESOURCES = Path(__file__).resolve().parent.parent / "resources"


def resource(*parts: str) -> Path:
    """The shipped file ``resources/<parts...>``, e.g. ``resource("presets",
    "pldm-thin-lines.json")``.

    Catenary is always installed as files (its Qt and Open3D dependencies cannot
    run from a zip), so the package data is a plain path. A checkout used
    without installing it (its root on ``sys.path``, or an editable install
    made before the mapping) reads its own ``resources/`` folder.
    """
    try:
        root = importlib.resources.files(RESOURCES_PACKAGE)
    except ModuleNotFoundError:
        root = _CHECKOUT_RESOURCES
    if not isinstance(root, Path):  # a zip import, which the paragraph above rules out
        raise RuntimeError(f"{RESOURCES_PACKAGE} is not installed as files ({root})")
    return Path(root, *parts)


def cache_dir() -> Path:
    """``$CATENARY_CACHE`` if set, else the user cache folder (``~/.cache/catenary`` on Linux)."""
    base = os.environ.get("CATENARY_CACHE")
    return Path(base) if base else Path(platformdirs.user_cache_dir("catenary", appauthor=False))


def crash_log() -> Path:
    """The file unexpected failures append their traceback to: ``crash.log`` in
    :func:`cache_dir`."""
    return cache_dir() / "crash.log"


def append_crash_log(exc: BaseException) -> Path:
    """Append ``exc``'s traceback to :func:`crash_log` (a failure to write is ignored) and return
    its path."""
    log = crash_log()
    try:
        log.parent.mkdir(parents=True, exist_ok=True)
        with log.open("a", encoding="utf-8") as handle:
            handle.write("".join(traceback.format_exception(exc)) + "\n")
    except OSError:
        pass
    return log
