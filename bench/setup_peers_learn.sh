#!/usr/bin/env bash
# Install the benchmark peers of bench_gng.py and bench_snn.py into their own venvs under
# bench/.venvs/ (git-ignored). They never go into pacavatar's dependencies.
#
#   bench/.venvs/mdp     MDP 3.6 (GrowingNeuralGasNode), numpy 1.23.5 (MDP 3.6 uses numpy
#                        aliases removed in 1.24; 1.23.5 has cp311 wheels)
#   bench/.venvs/minigng minigng (its own venv: it cannot share numpy 1.23.5 with MDP)
#   bench/.venvs/brian2  Brian2 2.9.0 with numpy < 2 (runtime and C++ standalone modes; needs g++)
#
# Usage: bash bench/setup_peers_learn.sh [mdp|minigng|brian2 ...]   (default: both)
set -euo pipefail
here="$(cd "$(dirname "${BASH_SOURCE[0]}")" && pwd)"
py="${PYTHON:-python3.11}"
venvs="$here/.venvs"
mkdir -p "$venvs"
targets=("$@")
[ ${#targets[@]} -eq 0 ] && targets=(mdp minigng brian2)

for t in "${targets[@]}"; do
  case "$t" in
    mdp)
      [ -x "$venvs/mdp/bin/python" ] || "$py" -m venv "$venvs/mdp"
      "$venvs/mdp/bin/pip" install -q "numpy==1.23.5" "MDP==3.6"
      ;;
    minigng)
      [ -x "$venvs/minigng/bin/python" ] || "$py" -m venv "$venvs/minigng"
      "$venvs/minigng/bin/pip" install -q "minigng"
      ;;
    brian2)
      [ -x "$venvs/brian2/bin/python" ] || "$py" -m venv "$venvs/brian2"
      "$venvs/brian2/bin/pip" install -q "numpy<2" "brian2==2.9.0"
      ;;
    *) echo "unknown peer set: $t" >&2; exit 2 ;;
  esac
done
