#!/usr/bin/env bash
# Install the Create 2 benchmark peer (pycreate2 from PyPI) into its own venv.
# Peers never go into the project's dependencies; bench/.venvs/ is git-ignored.
set -euo pipefail
here="$(cd "$(dirname "$0")" && pwd)"
venv="$here/.venvs/pycreate2"
py="${PYTHON:-python3}"
if [ ! -x "$venv/bin/python" ]; then
    "$py" -m venv "$venv"
fi
"$venv/bin/python" -m pip install --quiet --upgrade pip
"$venv/bin/python" -m pip install --quiet "pycreate2==0.8.0"
"$venv/bin/python" -c "import pycreate2, sys; print('pycreate2', pycreate2.__version__ if hasattr(pycreate2, '__version__') else '?', 'in', sys.prefix)"
