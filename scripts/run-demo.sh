#!/usr/bin/env bash
# Install splatr with the embedded world (Debian packages, .venv, splatr[sim,gpu]) and run the demo:
# one embedded episode end to end, ending in an HTML report.
set -euo pipefail
cd "$(dirname "$0")/.."
bash scripts/_setup.sh "sim,gpu"
export HF_HUB_OFFLINE=1
exec .venv/bin/splatr demo "$@"
