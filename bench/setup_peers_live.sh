#!/usr/bin/env bash
# Install the live-latency benchmark's reference transport (plain pyzmq PUB/SUB) into its own venv,
# with pyserial and numpy so the minimal reference pipeline can use our (pure-Python) drivers.
# Peers never go into the project's dependencies; bench/.venvs/ is git-ignored.
set -euo pipefail
here="$(cd "$(dirname "$0")" && pwd)"
venv="$here/.venvs/pyzmq"
py="${PYTHON:-python3}"
if [ ! -x "$venv/bin/python" ]; then
    "$py" -m venv "$venv"
fi
"$venv/bin/python" -m pip install --quiet --upgrade pip
"$venv/bin/python" -m pip install --quiet "pyzmq==27.1.0" "pyserial>=3.5" "numpy>=2"
"$venv/bin/python" -c "import zmq, sys; print('pyzmq', zmq.__version__, 'libzmq', zmq.zmq_version(), 'in', sys.prefix)"
