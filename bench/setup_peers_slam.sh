#!/usr/bin/env bash
# Peers of bench/bench_slam.py, each in its own venv (git-ignored), never in the project's deps.
# BreezySLAM (PyPI "BreezySLAM"): CoreSLAM/tinySLAM in C, no loop closure.
# KISS-ICP (PyPI "kiss-icp"): LiDAR odometry (scan-to-local-map ICP, C++ core, no loop closure),
# fed the 2-D scans as points with z = 0; the fallback peer when BreezySLAM cannot be installed.
set -uo pipefail
here="$(cd "$(dirname "$0")" && pwd)"
for peer in breezyslam kissicp; do
    venv="$here/.venvs/$peer"
    [ -x "$venv/bin/python" ] || python3 -m venv "$venv"
done
if "$here/.venvs/breezyslam/bin/pip" install --quiet numpy BreezySLAM; then
    echo "breezyslam: installed"
else
    echo "breezyslam: NOT installable here (no such package on the reachable index)"
fi
if "$here/.venvs/kissicp/bin/pip" install --quiet numpy kiss-icp; then
    echo "kiss-icp: installed"
else
    echo "kiss-icp: NOT installable here"
fi
