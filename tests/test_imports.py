"""What a session's process imports: modules it never uses stay out of its start-up."""

from __future__ import annotations

import subprocess
import sys
from pathlib import Path

import pacavatar

SRC = str(Path(pacavatar.__file__).resolve().parents[1])


def _imported_after(code: str, modules: list[str]) -> list[str]:
    probe = f"{code}\nimport sys\nprint(' '.join(m for m in {modules!r} if m in sys.modules))"
    out = subprocess.run(
        [sys.executable, "-c", probe],
        env={"PYTHONPATH": SRC, "PACAVATAR_JIT_WARM": "0", "PATH": "/usr/bin:/bin"},
        capture_output=True,
        text=True,
        check=True,
        timeout=120,
    )
    return out.stdout.split()


def test_a_session_and_its_report_do_not_import_scipy_ndimage():
    """scipy.ndimage (~0.2 s) serves only the waypoint planner's clearance map, imported when it
    first runs; the default demo's imports leave it out."""
    code = "import pacavatar.config, pacavatar.nodes.session, pacavatar.record.report"
    assert _imported_after(code, ["scipy.ndimage", "pacavatar.nodes.session"]) == ["pacavatar.nodes.session"]


def test_the_clearance_map_still_finds_scipy_ndimage():
    code = (
        "import numpy as np\n"
        "from pacavatar.perceive.freespace import clearance_map\n"
        "from pacavatar.perceive.slam.grid import OccupancyGrid\n"
        "g = OccupancyGrid(data=np.zeros((8, 8), dtype=np.int8), resolution_m=0.05, origin_xy=(0.0, 0.0))\n"
        "assert clearance_map(g, fill_holes_cells=1).max() > 0"
    )
    assert _imported_after(code, ["scipy.ndimage"]) == ["scipy.ndimage"]
