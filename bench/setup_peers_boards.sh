#!/usr/bin/env bash
# Install the boards benchmark peers into their own venv (bench/.venvs/boards, git-ignored):
#   cobs    - COBS encode/decode (C extension) from PyPI
#   crcmod  - CRC generator; its predefined "crc-ccitt-false" is CRC-16/CCITT-FALSE
#   crc     - pure-Python CRC library, second CRC peer
# Peers never go into the project's dependencies. bench/bench_boards.py runs them side by side.
set -euo pipefail
here="$(cd "$(dirname "$0")" && pwd)"
venv="$here/.venvs/boards"
py="${PYTHON:-python3}"
if [ ! -x "$venv/bin/python" ]; then
    "$py" -m venv "$venv"
fi
"$venv/bin/python" -m pip install --quiet --upgrade pip
"$venv/bin/python" -m pip install --quiet "cobs==1.2.2" "crcmod==1.7" "crc==8.0.0"
"$venv/bin/python" -c "import cobs, crcmod, crc, sys; print('cobs, crcmod, crc installed in', sys.prefix)"
