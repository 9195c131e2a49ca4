"""One benchmark row in a fresh interpreter: the benchmarks' shared child-process runner.

``run_child(code, args, src=...)`` runs ``python -c code args...`` with ``src`` first on
``PYTHONPATH`` (another checkout's sources, for a peer row), and returns the JSON object the child
prints on its last line of stdout, or the tail of its stderr when it failed.
"""

from __future__ import annotations

import json
import os
import subprocess
import sys


def run_child(code: str, args: list[str], src: str | None = None, env: dict[str, str] | None = None) -> dict | str:
    full = dict(os.environ)
    if src is not None:
        full["PYTHONPATH"] = os.pathsep.join([src, full.get("PYTHONPATH", "")]).rstrip(os.pathsep)
    full.update(env or {})
    p = subprocess.run([sys.executable, "-c", code, *args], capture_output=True, text=True, env=full)
    if p.returncode != 0:
        return p.stderr[-2000:]
    return json.loads(p.stdout.strip().splitlines()[-1])
