"""Peer side of bench/bench_world.py, run inside bench/.venvs/irsim (IR-SIM from PyPI).

Reads a JSON description of the scenario's geometry (walls as a closed polyline, obstacles as
polygons and circles, the start pose, the lidar's beam count and ranges) from the file named on
the command line, builds the same room as an IR-SIM YAML world (a differential-drive circle
robot of radius 0.17 m), and times, in CPU seconds:

* ``step_no_lidar``: ``env.step([v, w])`` of a robot without sensors (kinematics + collision
  checks) at the same 5 ms step;
* ``step_with_lidar``: the same robot carrying a 360-degree ``lidar2d`` with the same number of
  beams (IR-SIM casts a full scan on every step); the scan's cost is the difference.

Prints one JSON object.
"""

from __future__ import annotations

import json
import os
import sys
import tempfile
import time

import numpy as np


def world_yaml(d: dict, with_lidar: bool) -> str:
    walls = d["walls"] + [d["walls"][0]]
    lines = [
        "world:",
        f"  height: {d['height']}",
        f"  width: {d['width']}",
        "  step_time: 0.005",
        "  sample_time: 0.005",
        f"  offset: [{d['x0']}, {d['y0']}]",
        "  collision_mode: 'stop'",
        "  control_mode: 'auto'",
        "robot:",
        "  - kinematics: {name: 'diff'}",
        "    shape: {name: 'circle', radius: 0.17}",
        f"    state: [{d['start'][0]}, {d['start'][1]}, {d['start'][2]}]",
        "    vel_max: [0.5, 4.3]",
    ]
    if with_lidar:
        lines += [
            "    sensors:",
            "      - name: 'lidar2d'",
            f"        range_min: {d['range_min']}",
            f"        range_max: {d['range_max']}",
            "        angle_range: 6.283185307",
            f"        number: {d['beams']}",
            "        noise: True",
            "        std: 0.01",
        ]
    lines.append("obstacle:")
    lines.append(f"  - shape: {{name: 'linestring', vertices: {json.dumps(walls)}}}")
    lines.append("    state: [0, 0, 0]")
    for poly in d["polygons"]:
        lines.append(f"  - shape: {{name: 'polygon', vertices: {json.dumps(poly)}}}")
        lines.append("    state: [0, 0, 0]")
    for cx, cy, r in d["circles"]:
        lines.append(f"  - shape: {{name: 'circle', radius: {r}}}")
        lines.append(f"    state: [{cx}, {cy}, 0]")
    return "\n".join(lines) + "\n"


def time_steps(path: str, n: int) -> tuple[float, list[float]]:
    import irsim

    env = irsim.make(path, display=False, disable_all_plot=True, seed=0)
    env.step([0.2, 0.0])  # warm-up
    best = float("inf")
    for _ in range(3):
        t0 = time.process_time()
        for k in range(n):
            env.step([0.2, 0.3 if (k // 100) % 2 else -0.3])
        best = min(best, (time.process_time() - t0) / n)
    state = [float(v) for v in np.asarray(env.robot.state).ravel()[:3]]
    env.end(0) if hasattr(env, "end") else None
    return best, state


def main() -> None:
    with open(sys.argv[1]) as f:
        d = json.load(f)
    n = int(sys.argv[2]) if len(sys.argv) > 2 else 200
    out: dict = {}
    with tempfile.TemporaryDirectory() as tmp:
        for key, lidar in (("step_no_lidar", False), ("step_with_lidar", True)):
            p = os.path.join(tmp, f"{key}.yaml")
            with open(p, "w") as f:
                f.write(world_yaml(d, lidar))
            out[key], out[key + "_state"] = time_steps(p, n)
    import irsim

    out["version"] = getattr(irsim, "__version__", "?")
    print(json.dumps(out))


if __name__ == "__main__":
    main()
