#!/usr/bin/env bash
# Install everything the project needs into ./.venv (idempotent; a second run is quick).
#   - system: Mesa EGL for MuJoCo's headless rendering (Debian packages, only if missing)
#   - system: Chromium for the page's browser test (Debian's package; RHYME_SKIP_BROWSER=1 skips it)
#   - python: torch pinned to the 2.13.0 CPU build, then this package with its dev extras
set -euo pipefail
cd "$(dirname "$0")/.."

if ! ldconfig -p 2>/dev/null | grep -q 'libEGL.so.1' || ! ldconfig -p 2>/dev/null | grep -q 'libEGL_mesa'; then
  if command -v apt-get >/dev/null 2>&1 && [ "$(id -u)" = 0 ]; then
    echo "[setup] installing Mesa EGL (libegl1 libegl-mesa0 libgl1 libgbm1)"
    apt-get update -qq && DEBIAN_FRONTEND=noninteractive apt-get install -y -qq libegl1 libegl-mesa0 libgl1 libgbm1 >/dev/null
  else
    echo "[setup] warning: Mesa EGL not found; install libegl1 libegl-mesa0 for headless MuJoCo rendering" >&2
  fi
fi

# Chromium for the page's browser test (tests/test_page.py drives Debian's package through
# Playwright; Playwright's own browser download needs a network the CI does not have).
if ! command -v chromium >/dev/null 2>&1 && [ "${RHYME_SKIP_BROWSER:-0}" != 1 ]; then
  if command -v apt-get >/dev/null 2>&1 && [ "$(id -u)" = 0 ]; then
    echo "[setup] installing chromium (the page's browser test)"
    apt-get update -qq && DEBIAN_FRONTEND=noninteractive apt-get install -y -qq chromium >/dev/null
  else
    echo "[setup] note: no chromium; the page's browser test will be skipped (apt-get install chromium)" >&2
  fi
fi

PY=${PYTHON:-python3}
if [ ! -x .venv/bin/python ]; then
  echo "[setup] creating .venv"
  "$PY" -m venv .venv
fi
.venv/bin/python -m pip install -q --upgrade pip
# torch first and pinned: an unpinned torch would pull a multi-GB CUDA build.
.venv/bin/python -m pip install -q "torch==2.13.0"
.venv/bin/python -m pip install -q -e ".[dev]"
echo "[setup] ok: $(.venv/bin/python -c 'import torch, mujoco; print("torch", torch.__version__, "mujoco", mujoco.__version__)')"
