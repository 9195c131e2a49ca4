#!/usr/bin/env bash
# Peers of bench/bench_slam.py, each in its own venv (git-ignored), never in the project's deps.
# BreezySLAM (PyPI "BreezySLAM"): CoreSLAM/tinySLAM in C, no loop closure.
set -euo pipefail
here="$(cd "$(dirname "$0")" && pwd)"
venv="$here/.venvs/breezyslam"
if [ ! -x "$venv/bin/python" ]; then
    python3 -m venv "$venv"
fi
"$venv/bin/pip" install --quiet --upgrade pip setuptools wheel
"$venv/bin/pip" install --quiet numpy BreezySLAM
"$venv/bin/python" -c "import breezyslam.algorithms; print('breezyslam ok')"
