#!/usr/bin/env bash
# Creates the venv and installs the project. Called by `make setup` only when pyproject.toml changed.
set -euo pipefail
venv=${1:-.venv}
if ! ldconfig -p 2>/dev/null | grep -q libusb-1.0; then
  if [ "$(id -u)" = 0 ] && command -v apt-get >/dev/null; then
    echo "setup: installing libusb-1.0-0 (needed by open3d)"
    (apt-get install -y -qq libusb-1.0-0 >/dev/null 2>&1 || (apt-get update -qq && apt-get install -y -qq libusb-1.0-0 >/dev/null))
  else
    echo "setup: warning: libusb-1.0-0 is missing and we are not root; open3d may fail to import" >&2
  fi
fi
[ -x "$venv/bin/python" ] || python3 -m venv "$venv"
pip="$venv/bin/python -m pip"
# The CPU build first: a bare `torch` requirement would pull a multi-GB CUDA build.
$venv/bin/python -c "import torch" 2>/dev/null || $pip install -q torch==2.13.0
$pip install -q -e ".[dev]"
# Compile the Numba kernels now (they are cached), not in the middle of the first SLAM run.
$venv/bin/python scripts/warm_kernels.py || echo "setup: warning: could not pre-compile the Numba kernels" >&2
echo "setup: done ($venv)"
