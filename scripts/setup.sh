#!/usr/bin/env bash
# Create (or update) the project environment in .venv. Idempotent: re-running
# only reinstalls when environment.txt or pyproject.toml changed.
set -euo pipefail
cd "$(dirname "$0")/.."

PY=${PYTHON:-python3}
VENV=${SAL_VENV:-.venv}

# Open3D's wheel needs the system library libusb-1.0-0.
if ! ldconfig -p 2>/dev/null | grep "libusb-1.0.so.0" >/dev/null; then
  if [ "$(id -u)" = "0" ] && command -v apt-get >/dev/null; then
    echo "[setup] installing system package libusb-1.0-0 (needed by open3d)"
    (apt-get install -y -q libusb-1.0-0 >/dev/null 2>&1 || { apt-get update -q >/dev/null && apt-get install -y -q libusb-1.0-0 >/dev/null; })
  else
    echo "[setup] ERROR: open3d needs the system library libusb-1.0-0; install it, e.g." >&2
    echo "        sudo apt-get install -y libusb-1.0-0" >&2
    exit 1
  fi
fi

if ! "$PY" -c 'import sys; sys.exit(sys.version_info < (3, 11))' 2>/dev/null; then
  echo "[setup] ERROR: Python >= 3.11 is needed (found: $("$PY" --version 2>&1)); set PYTHON=/path/to/python3.11" >&2
  exit 1
fi

if [ ! -x "$VENV/bin/python" ]; then
  echo "[setup] creating virtual environment $VENV"
  "$PY" -m venv "$VENV"
fi

stamp="$VENV/.sal_lite_installed"
want=$(cat environment.txt pyproject.toml | sha256sum | cut -d' ' -f1)
if [ ! -f "$stamp" ] || [ "$(cat "$stamp")" != "$want" ]; then
  echo "[setup] installing dependencies from environment.txt (first run: ~1-2 min)"
  "$VENV/bin/python" -m pip install -q --upgrade pip
  "$VENV/bin/python" -m pip install -q -r environment.txt
  "$VENV/bin/python" -m pip install -q --no-deps -e .
  # optional extra 'nuscenes' (convert nuscenes; its tests skip without it). --no-deps: the devkit pins numpy<2.
  "$VENV/bin/python" -m pip install -q --no-deps nuscenes-devkit==1.2.0 pyquaternion==0.9.9 cachetools==8.0.5 \
    || echo "[setup] note: optional nuscenes-devkit not installed; 'convert nuscenes' and its tests are skipped"
  echo "$want" > "$stamp"
fi
"$VENV/bin/python" -c "import sal_lite, open3d, torch" || { echo "[setup] ERROR: the environment is broken; delete $VENV and re-run" >&2; exit 1; }
echo "[setup] environment ready: $VENV (python $("$VENV/bin/python" -c 'import platform; print(platform.python_version())'))"
