#!/usr/bin/env bash
# Install the G4 benchmark peer (PyLidar3, PyPI) into its own venv, never into the project's.
# Usage: bench/setup_peers_g4.sh   (idempotent; bench/.venvs/ is git-ignored)
set -euo pipefail
here="$(cd "$(dirname "${BASH_SOURCE[0]}")" && pwd)"
venv="$here/.venvs/pylidar3"
python="${PYTHON:-python3}"
if [ ! -x "$venv/bin/python" ]; then
    "$python" -m venv "$venv"
fi
"$venv/bin/python" -m pip install --quiet --upgrade pip
# PyLidar3 imports pyserial at module level; numpy is not needed by it.
"$venv/bin/python" -m pip install --quiet "PyLidar3" "pyserial"
"$venv/bin/python" -c "import PyLidar3, sys; print('PyLidar3 installed in', sys.prefix)"
