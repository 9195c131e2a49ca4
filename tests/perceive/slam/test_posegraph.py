"""Pose-graph optimisation on toy problems with known answers."""

from __future__ import annotations

import math

import numpy as np

from pacavatar.perceive.slam.geometry import compose, relative
from pacavatar.perceive.slam.posegraph import Constraint, PoseGraph


def _square(n_side: int = 5, side_m: float = 4.0) -> np.ndarray:
    """True poses driving around a square, heading along the path."""
    out = []
    for k in range(4):
        th = k * math.pi / 2
        start = np.array([[0, 0], [side_m, 0], [side_m, side_m], [0, side_m]][k], dtype=float)
        for j in range(n_side):
            p = start + (j * side_m / n_side) * np.array([math.cos(th), math.sin(th)])
            out.append([p[0], p[1], th])
    return np.array(out)


def test_loop_constraint_removes_odometry_drift() -> None:
    truth = _square()
    rng = np.random.default_rng(0)
    g = PoseGraph()
    est = truth[0].copy()
    g.add_pose(est)
    for k in range(1, len(truth)):
        z = relative(truth[k - 1], truth[k])
        z_noisy = z + np.array([0.02 * z[0], 0.0, 0.03]) + rng.normal(0, [0.01, 0.01, 0.002])
        est = compose(est, z_noisy)
        g.add_pose(est)
        g.add(Constraint(k - 1, k, z_noisy, 0.05, 0.02))
    drift_before = np.hypot(*(g.pose(len(truth) - 1)[:2] - truth[-1][:2]))
    # loop closure: the last pose seen from the first, exactly
    g.add(Constraint(0, len(truth) - 1, relative(truth[0], truth[-1]), 0.01, 0.005))
    cost0 = g.cost()
    g.optimize(20)
    assert g.cost() < 0.01 * cost0
    err = np.hypot(*(g.poses()[:, :2] - truth[:, :2]).T)
    assert drift_before > 0.5
    assert err.max() < 0.15
    assert np.allclose(g.pose(0), truth[0])  # gauge held


def test_exact_constraints_are_satisfied_from_a_bad_start() -> None:
    truth = np.array([[0, 0, 0], [1, 0, math.pi / 2], [1, 1, math.pi], [0, 1, -math.pi / 2]], dtype=float)
    g = PoseGraph()
    for k, p in enumerate(truth):
        g.add_pose(p + (np.array([0.3, -0.2, 0.4]) if k else 0))
    for i in range(4):
        j = (i + 1) % 4
        g.add(Constraint(i, j, relative(truth[i], truth[j]), 0.1, 0.05))
    g.optimize(30)
    assert np.allclose(g.poses()[:, :2], truth[:, :2], atol=1e-6)
    d = np.remainder(g.poses()[:, 2] - truth[:, 2] + math.pi, 2 * math.pi) - math.pi
    assert np.abs(d).max() < 1e-6


def test_huber_loss_limits_a_false_loop_closure() -> None:
    truth = _square(4, 3.0)
    results = {}
    for huber in (0.0, 1.0):
        g = PoseGraph()
        for p in truth:
            g.add_pose(p)
        for k in range(1, len(truth)):
            g.add(Constraint(k - 1, k, relative(truth[k - 1], truth[k]), 0.02, 0.01))
        bad = relative(truth[0], truth[8]) + np.array([1.5, -1.0, 0.3])  # wrong by 1.8 m
        g.add(Constraint(0, 8, bad, 0.02, 0.01, huber_scale=huber))
        g.optimize(30)
        results[huber] = np.hypot(*(g.poses()[:, :2] - truth[:, :2]).T).max()
    assert results[1.0] < 0.5 * results[0.0]
