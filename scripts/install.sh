#!/usr/bin/env bash
# Installs everything the cell needs on a fresh Debian/Ubuntu machine with Python >= 3.11:
# Debian's libusb (open3d imports only with it), the CPU build of torch, then this package.
set -euo pipefail
cd "$(dirname "$0")/.."

if ! ldconfig -p 2>/dev/null | grep -q 'libusb-1.0.so.0'; then
  if [ "$(id -u)" = "0" ]; then SUDO=""; else SUDO="sudo"; fi
  $SUDO apt-get update -qq
  $SUDO apt-get install -y -qq libusb-1.0-0 libgl1 libegl1 libgomp1 >/dev/null
fi

PY=${PYTHON:-python3}
# torch first, pinned: an unconstrained torch can pull a multi-GB CUDA build; 2.13.0 resolves to
# the CPU wheel here (and on PyPI set --index-url https://download.pytorch.org/whl/cpu elsewhere).
if ! "$PY" -c "import torch" >/dev/null 2>&1; then
  "$PY" -m pip install -q "torch==2.13.0"
fi
"$PY" -m pip install -q -e ".[dev]"
