#!/usr/bin/env bash
# Create or reuse the project's virtual environment (.venv) and the system libraries that
# off-screen MuJoCo rendering needs. Safe to run again: it only does what is missing.
set -euo pipefail
cd "$(dirname "$0")/.."

VENV=${VENV:-.venv}
PYTHON=${PYTHON:-python3}
STAMP="$VENV/.installed"

# --- system libraries for MUJOCO_GL=egl (Mesa, CPU) ---------------------------------------
need=()
for pkg in libegl1 libegl-mesa0 libgl1-mesa-dri libopengl0; do
    dpkg-query -W -f='${Status}' "$pkg" 2>/dev/null | grep -q "install ok installed" || need+=("$pkg")
done
if [ ${#need[@]} -gt 0 ]; then
    if [ "$(id -u)" = 0 ] && command -v apt-get >/dev/null; then
        echo "setup: installing ${need[*]} (off-screen rendering)"
        apt-get update -qq && DEBIAN_FRONTEND=noninteractive apt-get install -y -qq "${need[@]}"
    else
        echo "setup: off-screen rendering needs the Debian packages: ${need[*]}" >&2
        echo "setup: install them as root (apt-get install ${need[*]}) and run again" >&2
        exit 1
    fi
fi

# --- the virtual environment ------------------------------------------------------------
if [ -f "$STAMP" ] && [ "$STAMP" -nt pyproject.toml ] && [ "$STAMP" -nt constraints.txt ]; then
    exit 0
fi
[ -x "$VENV/bin/python" ] || "$PYTHON" -m venv "$VENV"
export PIP_DISABLE_PIP_VERSION_CHECK=1
# torch first, pinned, so no other package can resolve it to a CUDA build.
"$VENV/bin/python" -m pip install -q -c constraints.txt torch
"$VENV/bin/python" -m pip install -q -c constraints.txt -e '.[dev]'
touch "$STAMP"
echo "setup: $VENV ready"
