#!/usr/bin/env bash
# Shared set-up for run-demo.sh and run-tests.sh: Debian packages, a virtual environment in .venv,
# and splatr with the extras the caller names (pinned to constraints/known-good.txt).
set -euo pipefail
cd "$(dirname "$0")/.."
EXTRAS="${1:-sim,gpu}"
PY="${PYTHON:-python3}"

# Headless GL for MuJoCo (EGL/Mesa, OSMesa fallback) and libusb for open3d.
DEBS="libegl1 libgl1-mesa-dri libegl-mesa0 libosmesa6 libusb-1.0-0"
missing=""
for p in $DEBS; do dpkg -s "$p" >/dev/null 2>&1 || missing="$missing $p"; done
if [ -n "$missing" ]; then
  echo "[setup] installing Debian packages:$missing"
  SUDO=""; [ "$(id -u)" -ne 0 ] && SUDO="sudo"
  $SUDO apt-get update -qq
  DEBIAN_FRONTEND=noninteractive $SUDO apt-get install -y -qq $missing >/dev/null
fi

if [ ! -x .venv/bin/python ]; then
  echo "[setup] creating .venv"
  "$PY" -m venv .venv
fi
.venv/bin/python -m pip install -q --upgrade pip
# torch/torchvision first and pinned: a CUDA build that also runs on CPU (see README).
echo "[setup] installing splatr[$EXTRAS] (first run: a few minutes)"
.venv/bin/python -m pip install -q -c constraints/known-good.txt torch torchvision
.venv/bin/python -m pip install -q -c constraints/known-good.txt -e ".[$EXTRAS]"
