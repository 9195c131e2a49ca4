"""Run KISS-ICP (PyPI ``kiss-icp``) on 2-D scans for bench/bench_slam.py, in its own venv.

Input: an .npz with ``pts`` (object array of (n_k, 2) float64 points in metres, sensor frame),
``deltas`` ((K, 3) odometry increments dx, dy, dtheta in the previous pose's frame; row 0 is
zero), ``max_range_m`` and ``voxel_m``. Each scan becomes 3-D points with z = 0; before each
frame the odometry increment is given to KISS-ICP as its motion prediction (``last_delta``), so
it starts from the same odometry as pacavatar. One registration thread. Output (stdout, JSON):
``poses`` ((K, 3) x, y, theta) and ``times_ms`` (thread CPU time of ``register_frame``).
"""

from __future__ import annotations

import json
import math
import sys
import time

import numpy as np
from kiss_icp.config import load_config
from kiss_icp.kiss_icp import KissICP


def _se3(d: np.ndarray) -> np.ndarray:
    c, s = math.cos(d[2]), math.sin(d[2])
    t = np.eye(4)
    t[:2, :2] = [[c, -s], [s, c]]
    t[0, 3], t[1, 3] = d[0], d[1]
    return t


def main(path: str) -> int:
    z = np.load(path, allow_pickle=True)
    cfg = load_config(None)
    cfg.data.max_range = float(z["max_range_m"])
    cfg.data.min_range = 0.05
    cfg.data.deskew = False
    cfg.mapping.voxel_size = float(z["voxel_m"])
    cfg.registration.max_num_threads = 1
    icp = KissICP(cfg)
    poses, times = [], []
    for pts, d in zip(z["pts"], z["deltas"]):
        p3 = np.zeros((len(pts), 3))
        p3[:, :2] = pts
        icp.last_delta = _se3(d)
        t0 = time.thread_time()
        icp.register_frame(p3, np.zeros(len(p3)))
        times.append((time.thread_time() - t0) * 1e3)
        T = icp.last_pose
        poses.append([T[0, 3], T[1, 3], math.atan2(T[1, 0], T[0, 0])])
    print(json.dumps({"poses": poses, "times_ms": times}))
    return 0


if __name__ == "__main__":
    raise SystemExit(main(sys.argv[1]))
