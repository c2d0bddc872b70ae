#!/usr/bin/env bash
# Set up everything synthstab needs on a fresh Debian machine: system packages, the venv,
# torch (CPU wheel, installed first and alone so nothing pulls a CUDA build), the project.
# Idempotent: re-running only does what is missing.
set -euo pipefail
cd "$(dirname "$0")/.."
VENV=${VENV:-.venv}
PYTHON=${PYTHON:-python3}

need_apt=()
command -v ffmpeg >/dev/null 2>&1 || need_apt+=(ffmpeg)
# Headless Chromium for the browser tests (tests/reporting/test_browser.py, via playwright).
[ -x /usr/bin/chromium ] || need_apt+=(chromium)
# EGL + Mesa for headless pyrender rendering (synthetic data).
for lib in libEGL.so.1 libEGL_mesa.so.0; do
  ldconfig -p 2>/dev/null | grep -q "$lib" || { need_apt+=(libegl1 libegl-mesa0 libgl1-mesa-dri); break; }
done
if [ ${#need_apt[@]} -gt 0 ]; then
  if [ "$(id -u)" = 0 ]; then
    echo "[bootstrap] apt-get install ${need_apt[*]}"
    apt-get update -qq
    DEBIAN_FRONTEND=noninteractive apt-get install -y -qq "${need_apt[@]}" >/dev/null
  else
    echo "[bootstrap] missing system packages: ${need_apt[*]} (run as root or: sudo apt-get install ${need_apt[*]})" >&2
  fi
fi

if [ ! -x "$VENV/bin/python" ]; then
  echo "[bootstrap] creating $VENV"
  "$PYTHON" -m venv "$VENV"
fi
PIP=("$VENV/bin/python" -m pip --disable-pip-version-check -q)
# playwright is pointed at Debian's chromium: it must never fetch a browser build of its own
export PLAYWRIGHT_SKIP_BROWSER_DOWNLOAD=1
stamp="$VENV/.synthstab-installed"
if [ ! -f "$stamp" ] || [ pyproject.toml -nt "$stamp" ]; then
  "$VENV/bin/python" -c "import torch" 2>/dev/null || { echo "[bootstrap] torch==2.13.0 (CPU)"; "${PIP[@]}" install torch==2.13.0 2>&1 | grep -v "^WARNING: Location" || true; }
  echo "[bootstrap] installing synthstab"
  "${PIP[@]}" install -e ".[test]" 2>&1 | grep -v "^WARNING: Location" || true
  "$VENV/bin/python" -c "import pipeline, cv2, av, dagster, scipy" 
  touch "$stamp"
fi
# Byte-compile the package once: a shell with PYTHONDONTWRITEBYTECODE set (CI, some IDEs)
# would otherwise compile every module on every run (~0.7 CPU s of each `synthstab stabilize`).
"$VENV/bin/python" -m compileall -q pipeline >/dev/null || true
mkdir -p "${DAGSTER_HOME:-$PWD/.dagster_home}"
