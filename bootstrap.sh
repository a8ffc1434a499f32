#!/usr/bin/env bash
# Set up Catenary on a fresh Debian machine and run a job:
#   bash bootstrap.sh demo   -> the main job on the built-in sample project
#   bash bootstrap.sh test   -> ruff, mypy, then the whole test suite
#   bash bootstrap.sh setup  -> only set up
# Installs the system libraries it needs with apt-get when run as root, or
# prints the exact command to run; creates .venv and installs the project.
set -euo pipefail
cd "$(dirname "$0")"
job="${1:-setup}"; shift || true

# Shared libraries, by the Debian package that provides them.
declare -A LIBS=(
  [libusb-1.0.so.0]=libusb-1.0-0          # open3d
  [libEGL.so.1]=libegl1                   # Qt
  [libGL.so.1]=libgl1                     # Qt, pyqtgraph.opengl
  [libxkbcommon.so.0]=libxkbcommon0       # Qt
  [libxkbcommon-x11.so.0]=libxkbcommon-x11-0
  [libfontconfig.so.1]=libfontconfig1     # Qt
  [libdbus-1.so.3]=libdbus-1-3            # Qt
  [libxcb-cursor.so.0]=libxcb-cursor0     # Qt's xcb platform
  [libxcb-icccm.so.4]=libxcb-icccm4
  [libxcb-keysyms.so.1]=libxcb-keysyms1
  [libxcb-shape.so.0]=libxcb-shape0
  [libxcb-render-util.so.0]=libxcb-render-util0
  [libxcb-image.so.0]=libxcb-image0
)
missing=()
for lib in "${!LIBS[@]}"; do
  ldconfig -p 2>/dev/null | grep -q "$lib" || missing+=("${LIBS[$lib]}")
done
if [ "$job" = "gui" ] || [ "${CATENARY_XVFB:-0}" = 1 ]; then
  command -v xvfb-run >/dev/null || missing+=(xvfb xauth libgl1-mesa-dri)
fi
if [ ${#missing[@]} -gt 0 ]; then
  if [ "$(id -u)" = 0 ] && command -v apt-get >/dev/null; then
    echo "bootstrap: installing system packages: ${missing[*]}" >&2
    apt-get update -qq
    DEBIAN_FRONTEND=noninteractive apt-get install -y -qq "${missing[@]}" >/dev/null
  else
    echo "bootstrap: missing system packages. Run:" >&2
    echo "  sudo apt-get update && sudo apt-get install -y ${missing[*]}" >&2
    exit 1
  fi
fi

PY="${PYTHON:-python3}"
"$PY" -c 'import sys; sys.exit(0 if sys.version_info >= (3, 11) else 1)' || {
  echo "bootstrap: Python 3.11 or newer is needed ($PY is $("$PY" --version 2>&1))" >&2; exit 1; }
if [ ! -x .venv/bin/python ]; then
  echo "bootstrap: creating .venv" >&2
  "$PY" -m venv .venv
fi
stamp=.venv/.catenary-installed
want="$(cat pyproject.toml constraints.txt | sha256sum | cut -c1-16)"
if [ ! -f "$stamp" ] || [ "$(cat "$stamp")" != "$want" ]; then
  echo "bootstrap: installing Python packages into .venv" >&2
  .venv/bin/python -m pip install -q --upgrade pip >/dev/null
  .venv/bin/python -m pip install -q -c constraints.txt -e ".[test,cluster]"
  echo "$want" > "$stamp"
fi

case "$job" in
  setup) echo "bootstrap: ready; run .venv/bin/catenary --help" >&2 ;;
  demo)  exec .venv/bin/catenary demo "$@" ;;
  gui)   exec .venv/bin/catenary gui "$@" ;;
  test)
    # Lint, format and type gates first (configured in pyproject.toml [tool.ruff], [tool.mypy]);
    # the tests run either way, and the command fails if any gate or test failed.
    export QT_QPA_PLATFORM=offscreen
    failed=()
    set +e
    .venv/bin/ruff check . || failed+=("ruff check")
    .venv/bin/ruff format --check . || failed+=("ruff format --check")
    .venv/bin/mypy || failed+=(mypy)
    .venv/bin/python -m pytest "$@"
    rc=$?
    set -e
    if [ $rc -eq 5 ]; then echo "bootstrap: pytest collected no tests: failing" >&2; exit 1; fi
    if [ ${#failed[@]} -gt 0 ]; then
      printf -v names '%s, ' "${failed[@]}"
      echo "bootstrap: failed: ${names%, } (see above)" >&2
      exit 1
    fi
    exit $rc ;;
  *) echo "usage: bash bootstrap.sh [setup|demo|test|gui] [args...]" >&2; exit 2 ;;
esac
