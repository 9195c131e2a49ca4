#!/usr/bin/env bash
# Install the benchmark peers of bench_ivt.py and bench_camera_jpeg.py into their own venvs under
# bench/.venvs/ (git-ignored). They never go into pacavatar's dependencies.
#
#   bench/.venvs/tobii-ivt-filter   tobii-ivt-filter 1.0.0 (a from-scratch Python/pandas
#                                   reconstruction of Tobii's I-VT filter)     -> bench_ivt.py
#   bench/.venvs/jpeg               Pillow and opencv-python-headless (JPEG encoders)
#                                                                              -> bench_camera_jpeg.py
#
# Usage: bash bench/setup_peers_gaze.sh [ivt|jpeg ...]   (default: both)
set -euo pipefail
here="$(cd "$(dirname "${BASH_SOURCE[0]}")" && pwd)"
py="${PYTHON:-python3.11}"
venvs="$here/.venvs"
mkdir -p "$venvs"
targets=("$@")
[ ${#targets[@]} -eq 0 ] && targets=(ivt jpeg)

for t in "${targets[@]}"; do
  case "$t" in
    ivt)
      [ -x "$venvs/tobii-ivt-filter/bin/python" ] || "$py" -m venv "$venvs/tobii-ivt-filter"
      "$venvs/tobii-ivt-filter/bin/pip" install -q "tobii-ivt-filter==1.0.0"
      ;;
    jpeg)
      [ -x "$venvs/jpeg/bin/python" ] || "$py" -m venv "$venvs/jpeg"
      "$venvs/jpeg/bin/pip" install -q numpy pillow opencv-python-headless
      ;;
    *) echo "unknown peer set: $t" >&2; exit 2 ;;
  esac
done
