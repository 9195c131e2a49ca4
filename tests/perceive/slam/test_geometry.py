"""SE(2) algebra: composition, inverse and relative poses agree."""

from __future__ import annotations

import math

import numpy as np
from hypothesis import given
from hypothesis import strategies as st

from pacavatar.perceive.slam.geometry import compose, inverse, relative, transform_points, wrap_angle

coord = st.floats(-50, 50, allow_nan=False)
angle = st.floats(-10, 10, allow_nan=False)
pose = st.tuples(coord, coord, angle).map(np.array)


@given(pose, pose)
def test_relative_is_inverse_compose(a: np.ndarray, b: np.ndarray) -> None:
    r = relative(a, b)
    back = compose(a, r)
    assert np.allclose(back[:2], b[:2], atol=1e-8)
    assert abs(wrap_angle(back[2] - b[2])) < 1e-8
    assert np.allclose(compose(inverse(a), b), r, atol=1e-8) or abs(abs(r[2]) - math.pi) < 1e-9


@given(pose)
def test_transform_points_matches_compose(a: np.ndarray) -> None:
    pts = np.array([[1.0, 0.0], [0.0, 2.0], [-3.0, 0.5]])
    out = transform_points(a, pts)
    for p, o in zip(pts, out):
        assert np.allclose(compose(a, np.array([p[0], p[1], 0.0]))[:2], o, atol=1e-9)


def test_wrap_angle_range() -> None:
    a = np.linspace(-20, 20, 101)
    w = wrap_angle(a)
    assert np.all(w >= -math.pi) and np.all(w < math.pi)
    assert np.allclose(np.cos(w), np.cos(a)) and np.allclose(np.sin(w), np.sin(a))
