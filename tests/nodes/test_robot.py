import math

import pytest

from pacavatar.msgs import Odometry, Pose2D
from pacavatar.nodes.robot import SlamGate


def odom(t, x, y, th):
    return Odometry(t_s=t, x_m=x, y_m=y, theta_rad=th, v_mps=0.0, omega_radps=0.0)


def test_gate_matches_first_then_after_motion_turn_or_time():
    g = SlamGate(min_travel_m=0.04, min_turn_deg=3.0, max_interval_s=1.0)
    assert g.due(0.0, odom(0.0, 0, 0, 0))
    g.matched(Pose2D(0.0, 1.0, 2.0, 0.5), odom(0.0, 0, 0, 0))
    assert not g.due(0.1, odom(0.1, 0.03, 0, 0))
    assert g.due(0.1, odom(0.1, 0.041, 0, 0))
    assert g.due(0.1, odom(0.1, 0, 0, math.radians(3.1)))
    assert g.due(1.01, odom(1.01, 0, 0, 0))


def test_gate_prediction_composes_the_odometry_increment():
    g = SlamGate()
    # odometry frame rotated against the map: map pose (1, 2, 90 deg) at odom (5, 5, 0)
    g.matched(Pose2D(0.0, 1.0, 2.0, math.pi / 2), odom(0.0, 5.0, 5.0, 0.0))
    p = g.predict(0.2, odom(0.2, 5.02, 5.0, 0.01))  # 2 cm forward in odometry
    assert p.x_m == pytest.approx(1.0, abs=1e-9)
    assert p.y_m == pytest.approx(2.02, abs=1e-9)
    assert p.theta_rad == pytest.approx(math.pi / 2 + 0.01)
