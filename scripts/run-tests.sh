#!/usr/bin/env bash
# Install everything (Debian packages, .venv, splatr[all]) and run the whole test suite on the CPU.
set -euo pipefail
cd "$(dirname "$0")/.."
bash scripts/_setup.sh "sim,gpu,ai2thor,dev"
export HF_HUB_OFFLINE=1 TRANSFORMERS_OFFLINE=1 PYTHONHASHSEED=0
exec .venv/bin/python -m pytest -p no:dash -q --durations=15 "$@"
