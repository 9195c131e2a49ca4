#!/usr/bin/env bash
# Install the G4 benchmark peer (PyLidar3 and the pyserial it imports, from PyPI) into its own venv,
# bench/.venvs/pylidar3, never into the project's; bench/bench_g4.py then prints its row.
# Usage: bench/setup_peers_g4.sh   (idempotent: nothing is fetched when the peer already imports;
#        PYTHON=python3.X picks the interpreter; bench/.venvs/ is git-ignored)
# On a fresh machine whose Python has no ensurepip (Debian without python3-venv) the venv is made
# without pip and the packages are installed into it by another pip (the project's venv's, or any
# pip >= 22.3 on PATH, through --python).
set -euo pipefail
here="$(cd "$(dirname "${BASH_SOURCE[0]}")" && pwd)"
venv="$here/.venvs/pylidar3"
python="${PYTHON:-python3}"
check='import PyLidar3, serial, sys; from importlib.metadata import version; print("PyLidar3", version("PyLidar3"), "in", sys.prefix)'

if [ -x "$venv/bin/python" ] && "$venv/bin/python" -c "$check" 2>/dev/null; then
    exit 0
fi
command -v "$python" >/dev/null || { echo "setup_peers_g4: no $python (set PYTHON=...)" >&2; exit 2; }
if [ -e "$venv" ] && ! "$venv/bin/python" -c "" 2>/dev/null; then
    rm -rf "$venv"  # left by another interpreter or half made: start again
fi
pip=()
if [ ! -x "$venv/bin/python" ]; then
    if ! "$python" -m venv "$venv" 2>/dev/null; then
        rm -rf "$venv"
        "$python" -m venv --without-pip "$venv"
    fi
fi
if "$venv/bin/python" -m pip --version >/dev/null 2>&1; then
    pip=("$venv/bin/python" -m pip)
else
    for cand in "$here/../.venv/bin/pip" "$(command -v pip3 || true)" "$(command -v pip || true)"; do
        if [ -n "$cand" ] && [ -x "$cand" ] && "$cand" install --help 2>/dev/null | grep -q -- "--python "; then
            pip=("$cand" --python "$venv/bin/python")
            break
        fi
    done
    [ ${#pip[@]} -gt 0 ] || { echo "setup_peers_g4: the venv has no pip and no pip >= 22.3 was found" >&2; exit 2; }
fi
# PyLidar3 imports pyserial at module level; numpy is not needed by it.
"${pip[@]}" install --quiet --disable-pip-version-check "PyLidar3==1.6" "pyserial"
"$venv/bin/python" -c "$check"
