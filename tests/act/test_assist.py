"""Obstacle assistance: the clearance along the commanded arc and what each level lets through."""

from __future__ import annotations

import math

import numpy as np
import pytest

from pacavatar.act.assist import AssistConfig, ObstacleAssist, free_travel_m
from pacavatar.msgs import LaserScan, WheelCommand

R = 0.17


def scan_of(points: list[tuple[float, float]], t_s: float = 0.0, n: int = 720) -> LaserScan:
    """A scan (robot frame) that sees only ``points`` (each in its nearest beam)."""
    inc = 2 * math.pi / n
    ranges = np.full(n, np.inf, dtype=np.float32)
    for x, y in points:
        i = int(round((math.atan2(y, x) + math.pi) / inc)) % n
        ranges[i] = min(ranges[i], math.hypot(x, y))
    return LaserScan(
        t_s=t_s,
        angle_min_rad=-math.pi,
        angle_increment_rad=inc,
        ranges_m=ranges,
        range_min_m=0.12,
        range_max_m=16.0,
        scan_time_s=0.1,
    )


def wall_at_x(x: float, y0: float = -1.0, y1: float = 1.0) -> list[tuple[float, float]]:
    return [(x, y) for y in np.linspace(y0, y1, 201)]


def cmd(r: int, l: int, t: float = 0.0) -> WheelCommand:
    return WheelCommand(t_s=t, seq=1, right_pwm=r, left_pwm=l)


def test_free_travel_straight_forward_and_backward() -> None:
    xs, ys = np.array([1.0, -0.8]), np.array([0.0, 0.0])
    s, i = free_travel_m(xs, ys, 0.2, 0.0, R)
    assert s == pytest.approx(1.0 - R) and i == 0
    s, i = free_travel_m(xs, ys, -0.2, 0.0, R)
    assert s == pytest.approx(0.8 - R) and i == 1
    # a point beside the corridor is never hit
    s, _ = free_travel_m(np.array([1.0]), np.array([R + 0.01]), 0.2, 0.0, R)
    assert s == math.inf


def test_free_travel_on_an_arc_matches_a_stepped_simulation() -> None:
    rng = np.random.default_rng(3)
    xs, ys = rng.uniform(-1.5, 1.5, 300), rng.uniform(-1.5, 1.5, 300)
    keep = np.hypot(xs, ys) > R + 0.02
    xs, ys = xs[keep], ys[keep]
    for v, w in ((0.2, 0.5), (0.2, -0.8), (-0.15, 0.4), (0.1, 1.5)):
        s, _ = free_travel_m(xs, ys, v, w, R)
        # step the disc along the arc until it touches a point
        ds, travelled, x, y, th = 0.001, 0.0, 0.0, 0.0, 0.0
        while travelled < 6.0 and np.min(np.hypot(xs - x, ys - y)) >= R:
            th += w / abs(v) * ds * (1 if v > 0 else 1)
            x += math.copysign(ds, v) * math.cos(th)
            y += math.copysign(ds, v) * math.sin(th)
            travelled += ds
        assert s == pytest.approx(travelled, abs=0.01), (v, w)


def test_turn_in_place_is_never_limited() -> None:
    a = ObstacleAssist(AssistConfig(level="stop"))
    a.scan(scan_of(wall_at_x(0.2)))  # 3 cm from the footprint
    out = a.filter(cmd(60, -60), 0.05)
    assert (out.right_pwm, out.left_pwm) == (60, -60)


def test_stop_passes_far_and_stops_near_with_margin() -> None:
    a = ObstacleAssist(AssistConfig(level="stop"))
    a.scan(scan_of(wall_at_x(1.5)))
    assert a.filter(cmd(120, 120), 0.05).right_pwm == 120
    a.scan(scan_of(wall_at_x(R + 0.13), t_s=0.1))  # needs 10 + 0.235 m/s * 0.2 s = 14.7 cm
    out = a.filter(cmd(120, 120), 0.15)
    assert (out.right_pwm, out.left_pwm) == (0, 0)
    assert a.last is not None and a.last.state == "stop"
    assert a.min_clearance_m == pytest.approx(0.13, abs=0.01)
    kinds = [e.kind for e in a.events()]
    assert kinds == ["assist.stop_start"]


def test_stop_distance_grows_with_speed() -> None:
    cfg = AssistConfig(level="stop")
    a = ObstacleAssist(cfg)
    a.scan(scan_of(wall_at_x(R + 0.145)))
    assert a.filter(cmd(30, 30), 0.0).right_pwm == 30  # 6 cm/s: stops at 10 + 1 cm
    assert a.filter(cmd(200, 200), 0.0).right_pwm == 0  # 39 cm/s: needs 10 + 6 cm


def test_slow_scales_linearly_then_stops() -> None:
    cfg = AssistConfig(level="slow", latency_s=0.0)
    a = ObstacleAssist(cfg)
    mid = (cfg.slow_distance_m + cfg.stop_distance_m) / 2
    a.scan(scan_of(wall_at_x(R + mid)))
    out = a.filter(cmd(100, 100), 0.0)
    assert out.right_pwm == pytest.approx(50, abs=2) and out.right_pwm == out.left_pwm
    a.scan(scan_of(wall_at_x(R + cfg.stop_distance_m - 0.01)))
    assert a.filter(cmd(100, 100), 0.0).right_pwm == 0
    a.scan(scan_of(wall_at_x(R + 1.0)))
    assert a.filter(cmd(100, 100), 0.0).right_pwm == 100


def test_off_passes_everything() -> None:
    a = ObstacleAssist(AssistConfig(level="off"))
    a.scan(scan_of(wall_at_x(R + 0.02)))
    assert a.filter(cmd(100, 100), 0.0).right_pwm == 100


def test_reversing_and_turning_away_stay_possible() -> None:
    a = ObstacleAssist(AssistConfig(level="stop"))
    a.scan(scan_of(wall_at_x(R + 0.06)))
    assert a.filter(cmd(100, 100), 0.0).right_pwm == 0  # into it: stopped
    out = a.filter(cmd(-100, -100), 0.0)
    assert (out.right_pwm, out.left_pwm) == (-100, -100)  # backing away
    # an obstacle front-left: a right turn away is allowed, a left turn into it is not
    a.scan(scan_of([(0.1 + 0.03 * k, 0.19) for k in range(12)]))  # a ledge front-left, beside the path
    ahead = a.filter(cmd(100, 100), 0.0)
    assert (ahead.right_pwm, ahead.left_pwm) == (100, 100)  # straight on, it passes 2 cm beside
    away = a.filter(cmd(20, 100), 0.0)  # the right wheel slower: a right turn
    assert (away.right_pwm, away.left_pwm) == (20, 100)
    into = a.filter(cmd(100, 20), 0.0)
    assert (into.right_pwm, into.left_pwm) == (0, 0)


def test_reversing_into_an_obstacle_stops() -> None:
    a = ObstacleAssist(AssistConfig(level="stop"))
    a.scan(scan_of(wall_at_x(-(R + 0.08))))
    assert a.filter(cmd(-100, -100), 0.0).right_pwm == 0
    assert a.filter(cmd(100, 100), 0.0).right_pwm == 100


def test_stale_or_missing_scan_caps_the_speed() -> None:
    cfg = AssistConfig(level="stop", unknown_speed_mps=0.08)
    a = ObstacleAssist(cfg)
    cap_pwm = 0.08 / cfg.speed_at_pwm_255_mps * 255
    out = a.filter(cmd(200, 200), 0.0)  # no scan yet
    assert out.right_pwm == pytest.approx(cap_pwm, abs=1)
    a.scan(scan_of(wall_at_x(2.0), t_s=1.0))
    assert a.filter(cmd(200, 200), 1.1).right_pwm == 200
    assert a.filter(cmd(200, 200), 1.0 + cfg.stale_scan_s + 0.1).right_pwm == pytest.approx(cap_pwm, abs=1)
    assert a.last is not None and a.last.state == "unknown"


def test_too_close_for_the_scanner_counts_as_near() -> None:
    a = ObstacleAssist(AssistConfig(level="stop"))
    s = scan_of([])
    s.ranges_m[len(s.ranges_m) // 2] = -np.inf  # straight ahead, closer than range_min_m
    a.scan(s)
    assert a.filter(cmd(100, 100), 0.0).right_pwm == 0


def test_events_end_after_the_hold() -> None:
    a = ObstacleAssist(AssistConfig(level="stop", event_hold_s=0.3))
    a.scan(scan_of(wall_at_x(R + 0.08)))
    a.filter(cmd(100, 100), 0.0)
    a.filter(cmd(-100, -100), 0.1)
    a.filter(cmd(-100, -100), 0.3)
    assert [e.kind for e in a.events()] == ["assist.stop_start"]
    a.filter(cmd(-100, -100), 0.45)
    ev = a.events()
    assert [e.kind for e in ev] == ["assist.stop_end"]
    assert a.counts["stop"] == 1


def test_bad_config_is_rejected() -> None:
    with pytest.raises(ValueError, match="level"):
        AssistConfig(level="brake")
    with pytest.raises(ValueError, match="stop_distance_m"):
        AssistConfig(stop_distance_m=0.03)


def _free_travel_whole_scan(xs: np.ndarray, ys: np.ndarray, v: float, omega: float, r: float) -> tuple[float, int]:
    """The closed forms over every point of the scan (free_travel_m before it skipped the points the
    disc cannot touch): the reference the fast version must equal bit for bit."""
    if len(xs) == 0 or abs(v) < 1e-4:
        return math.inf, -1
    if v < 0:
        xs, v, omega = -xs, -v, -omega
    k = omega / v
    if k < 0:
        ys, k = -ys, -k
    if k < 1e-3:
        with np.errstate(invalid="ignore"):
            s = xs - np.sqrt(r * r - ys * ys)
        s = np.where((np.abs(ys) < r) & (xs > -r), np.maximum(s, 0.0), np.inf)
    else:
        big_r = 1.0 / k
        qx, qy = xs, ys - big_r
        d = np.hypot(qx, qy)
        alpha = np.mod(np.arctan2(qy, qx) + math.pi / 2.0, 2.0 * math.pi)
        hit = np.abs(d - big_r) < r
        with np.errstate(invalid="ignore", divide="ignore"):
            cos_d = np.clip((big_r * big_r + d * d - r * r) / (2.0 * big_r * np.maximum(d, 1e-9)), -1.0, 1.0)
        first = np.mod(alpha - np.arccos(cos_d), 2.0 * math.pi)
        s = np.where(hit, big_r * first, np.inf)
        s = np.where(np.hypot(xs, ys) < r, 0.0, s)
    if not np.any(np.isfinite(s)):
        return math.inf, -1
    i = int(np.argmin(s))
    return float(s[i]), i


def _random_scan(rng: np.random.Generator, n: int) -> tuple[np.ndarray, np.ndarray]:
    """Walls, clutter, points inside the footprint, ties (repeated points), and the odd nan/inf."""
    a = rng.uniform(-math.pi, math.pi, n)
    rr = rng.choice([rng.uniform(0.0, 0.4), 2.0, 6.0]) * rng.uniform(0.02, 1.0, n)
    xs, ys = rr * np.cos(a), rr * np.sin(a)
    if n > 4 and rng.random() < 0.3:
        xs[: n // 4], ys[: n // 4] = xs[0], ys[0]  # the same point many times: the first index wins
    if n > 2 and rng.random() < 0.2:
        xs[rng.integers(n)] = rng.choice([math.nan, math.inf, -math.inf])
        ys[rng.integers(n)] = math.nan
    return xs, ys


def test_fast_free_travel_equals_the_whole_scan_closed_form_bit_for_bit() -> None:
    rng = np.random.default_rng(13)
    speeds = [0.0, 5e-5, 0.01, 0.25, -0.25, 0.5, -0.5]
    for _ in range(600):
        xs, ys = _random_scan(rng, int(rng.choice([0, 1, 3, 40, 720])))
        v = float(rng.choice(speeds)) * rng.uniform(0.5, 1.0)
        omega = float(rng.choice([0.0, -0.0, 1e-5, rng.normal(0.0, 1.5), rng.normal(0.0, 0.05)]))
        want = _free_travel_whole_scan(xs, ys, v, omega, R)
        got = free_travel_m(xs, ys, v, omega, R)
        assert got[1] == want[1] and (got[0] == want[0] or (math.isinf(got[0]) and math.isinf(want[0])))


def test_clearance_is_reused_only_for_the_same_command_on_the_same_scan() -> None:
    a = ObstacleAssist(AssistConfig(level="stop"))
    a.scan(scan_of(wall_at_x(1.0)))
    first = a._clearance(0.25, 0.0)
    assert a._clearance(0.25, 0.0) == first and len(a._clearances) == 1
    assert a._clearance(0.25, 0.5) != first  # another command: computed, not the cached one
    a.scan(scan_of(wall_at_x(0.5), t_s=0.1))  # a new scan: nothing cached from the old one is used
    assert len(a._clearances) == 0
    assert a._clearance(0.25, 0.0)[0] == pytest.approx(first[0] - 0.5)


def test_clearances_kept_for_one_scan_stay_few_when_no_scan_comes() -> None:
    a = ObstacleAssist(AssistConfig(level="stop"))
    a.scan(scan_of(wall_at_x(1.0)))
    for pwm in range(1, 255):
        for turn in range(-3, 4):
            a.filter(cmd(pwm + turn, pwm - turn), now_s=0.01)
    assert 0 < len(a._clearances) <= 256
    assert a._clearance(0.25, 0.0) == pytest.approx((1.0 - R, 0.0), abs=0.02)
