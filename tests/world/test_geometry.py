"""Geometry kernels against closed forms: ray casting, nearest obstacle, the line helper."""

from __future__ import annotations

import math

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from pacavatar.world.geometry import (
    Line,
    cast_rays,
    distance_field_to_polyline,
    nearest_obstacle,
    points_in_polygon,
)

SQUARE = np.array([[0, 0, 4, 0], [4, 0, 4, 4], [4, 4, 0, 4], [0, 4, 0, 0]], dtype=np.float64)
NO_CIRCLES = np.zeros((0, 3))


def cast(ox, oy, angles, segs=SQUARE, circles=NO_CIRCLES, max_range=50.0):
    a = np.asarray(angles, dtype=np.float64)
    r = np.empty(len(a))
    hit = np.empty(len(a), dtype=np.int64)
    c = np.empty(len(a))
    cast_rays(ox, oy, a, segs, circles, max_range, r, hit, c)
    return r, hit, c


def test_square_room_from_its_centre():
    a = np.linspace(-math.pi, math.pi, 721)
    r, hit, c = cast(2.0, 2.0, a)
    # distance to the walls of a square of half-side 2: 2 / max(|cos a|, |sin a|)
    expected = 2.0 / np.maximum(np.abs(np.cos(a)), np.abs(np.sin(a)))
    np.testing.assert_allclose(r, expected, rtol=1e-12)
    assert np.all(hit >= 0)
    np.testing.assert_allclose(c, np.maximum(np.abs(np.cos(a)), np.abs(np.sin(a))), rtol=1e-9)


def test_circle_obstacle_analytic():
    circles = np.array([[3.0, 2.0, 0.5]])
    # straight at the centre: d - r; tangent ray offset by b: sqrt(d^2 - b^2) - sqrt(r^2 - b^2)
    r, hit, c = cast(1.0, 2.0, [0.0], circles=circles)
    assert r[0] == pytest.approx(1.5) and hit[0] == 4 and c[0] == pytest.approx(1.0)
    for b in (0.1, 0.3, 0.49):
        ang = math.asin(b / 2.0)  # perpendicular offset b of the ray from the centre at d = 2
        r, hit, c = cast(1.0, 2.0, [ang], circles=circles)
        exp = math.sqrt(4.0 - b * b) - math.sqrt(0.25 - b * b)
        assert r[0] == pytest.approx(exp, rel=1e-9)
        assert c[0] == pytest.approx(math.sqrt(0.25 - b * b) / 0.5, rel=1e-6)
    r, hit, _ = cast(1.0, 2.0, [math.asin(0.51 / 2.0)], circles=circles)
    assert hit[0] < 4  # misses the circle, hits a wall


def test_glancing_incidence_cosine():
    # a ray at angle a to a wall meets it with cos(incidence) = sin(a)
    for a_deg in (5.0, 20.0, 60.0):
        a = math.radians(a_deg)
        r, hit, c = cast(0.1, 0.3, [-a])
        assert hit[0] == 0  # the south wall
        assert r[0] == pytest.approx(0.3 / math.sin(a))
        assert c[0] == pytest.approx(math.sin(a))


def test_max_range_gives_no_hit():
    r, hit, _ = cast(2.0, 2.0, [0.0], max_range=1.0)
    assert math.isinf(r[0]) and hit[0] == -1


def test_nearest_obstacle_direction_and_distance():
    d, nx, ny, i = nearest_obstacle(0.3, 2.0, SQUARE, np.array([[3.0, 3.0, 0.2]]))
    assert d == pytest.approx(0.3) and (nx, ny) == pytest.approx((1.0, 0.0)) and i == 3
    d, nx, ny, i = nearest_obstacle(3.0, 2.5, SQUARE, np.array([[3.0, 3.0, 0.2]]))
    assert d == pytest.approx(0.3) and (nx, ny) == pytest.approx((0.0, -1.0)) and i == 4


def test_points_in_polygon():
    poly = np.array([[0, 0], [2, 0], [2, 2], [1, 1], [0, 2]], dtype=np.float64)  # a notch
    xs = np.array([0.5, 1.0, 1.5, 1.0, 3.0])
    ys = np.array([0.5, 1.5, 1.2, 0.5, 0.5])
    out = np.empty(5, dtype=np.bool_)
    points_in_polygon(xs, ys, poly, out)
    assert out.tolist() == [True, False, True, True, False]


def circle_line(r=1.5, n=2000, ccw=True):
    t = np.linspace(0, 2 * math.pi, n, endpoint=False)
    if not ccw:
        t = -t
    return Line(np.c_[r * np.cos(t), r * np.sin(t)]), r


def test_line_project_on_a_circle():
    line, r = circle_line()
    assert line.length_m == pytest.approx(2 * math.pi * r, rel=1e-5)
    for ang, rho in [(0.3, 1.2), (2.0, 1.9), (-2.5, 0.5)]:
        s, lat, tan = line.project(rho * math.cos(ang), rho * math.sin(ang))
        # CCW circle: inside is on the left => positive lateral offset
        assert lat == pytest.approx(r - rho, abs=1e-5)
        assert s == pytest.approx((ang % (2 * math.pi)) * r, abs=3e-3)
        assert math.remainder(tan - (ang + math.pi / 2), 2 * math.pi) == pytest.approx(0, abs=4e-3)
    line_cw, _ = circle_line(ccw=False)
    _s, lat, _t = line_cw.project(0.0, 1.2)
    assert lat == pytest.approx(-(r - 1.2), abs=1e-5)  # clockwise: inside is on the right


@settings(max_examples=60, deadline=None)
@given(st.floats(0, 100), st.floats(-0.3, 0.3))
def test_point_at_and_project_are_inverse(s, offset):
    line = Line(np.array([[0, 0], [3, 0], [3, 2], [0, 2]], dtype=np.float64))
    x, y, tan = line.point_at(s)
    # step sideways (left normal) and project back
    px, py = x - offset * math.sin(tan), y + offset * math.cos(tan)
    s2, lat, _t = line.project(px, py)
    s_w = s % line.length_m
    corner_near = min(abs(s_w - c) for c in (0, 3, 5, 8, 10)) < 0.31
    if not corner_near:
        assert lat == pytest.approx(offset, abs=1e-9)
        assert s2 == pytest.approx(s_w, abs=1e-9)


def test_distance_field_matches_brute_force():
    pts = np.array([[0.5, 0.5], [1.5, 0.7], [1.0, 1.5]])
    f = distance_field_to_polyline(pts, True, 0.0, 0.0, 0.05, 40, 40, 0.3)
    rng = np.random.default_rng(0)
    for _ in range(50):
        ix, iy = rng.integers(0, 40, 2)
        cx, cy = (ix + 0.5) * 0.05, (iy + 0.5) * 0.05
        d = min(_seg_dist(cx, cy, pts[i], pts[(i + 1) % 3]) for i in range(3))
        assert f[iy, ix] == pytest.approx(min(d, 0.3), abs=1e-12)


def _seg_dist(px, py, a, b):
    ab = b - a
    t = np.clip(np.dot([px - a[0], py - a[1]], ab) / np.dot(ab, ab), 0, 1)
    q = a + t * ab
    return math.hypot(px - q[0], py - q[1])
