#!/usr/bin/env bash
# Install the benchmark peer of bench_ivt.py into its own venv under bench/.venvs/ (git-ignored).
# It never goes into pacavatar's dependencies.
#
#   bench/.venvs/tobii-ivt-filter   tobii-ivt-filter 1.0.0 (a from-scratch Python/pandas
#                                   reconstruction of Tobii's I-VT filter)
#
# Usage: bash bench/setup_peers_gaze.sh
set -euo pipefail
here="$(cd "$(dirname "${BASH_SOURCE[0]}")" && pwd)"
py="${PYTHON:-python3.11}"
venv="$here/.venvs/tobii-ivt-filter"
mkdir -p "$here/.venvs"
[ -x "$venv/bin/python" ] || "$py" -m venv "$venv"
"$venv/bin/pip" install -q "tobii-ivt-filter==1.0.0"
