#!/usr/bin/env bash
# Install the world benchmark peer (IR-SIM, a lightweight Python 2-D robot simulator with a
# differential-drive robot, lidar ray casting and collision checks) into its own venv
# (bench/.venvs/irsim, git-ignored). Peers never go into the project's dependencies;
# bench/bench_world.py runs it side by side with pacavatar's world.
set -euo pipefail
here="$(cd "$(dirname "$0")" && pwd)"
venv="$here/.venvs/irsim"
py="${PYTHON:-python3}"
if [ ! -x "$venv/bin/python" ]; then
    "$py" -m venv "$venv"
fi
"$venv/bin/python" -m pip install --quiet --upgrade pip
"$venv/bin/python" -m pip install --quiet "ir-sim==2.12.0"
"$venv/bin/python" -c "import irsim, sys; print('ir-sim', getattr(irsim, '__version__', '?'), 'in', sys.prefix)"
