"""The camera renderer agrees with the camera model: floor points land at ground_to_pixel."""

from __future__ import annotations

import math
from pathlib import Path

import numpy as np
import pytest

from pacavatar.perceive.camera_model import CameraModel
from pacavatar.world.camera import CameraRenderer
from pacavatar.world.scenario import load_scenario
from pacavatar.world.world import World, WorldConfig

from .conftest import base_table, make_scenario


def is_red(px: np.ndarray) -> np.ndarray:
    px = px.astype(int)
    return (px[..., 0] > 120) & (px[..., 0] > 2.2 * px[..., 1]) & (px[..., 0] > 2.2 * px[..., 2])


def straight_line_world(**camera) -> World:
    """A red line along y = 10 from x = 2 to 18 (a long thin loop) in a 20 m room."""
    t = base_table(20.0)
    t["line"] = {"points": [[2.0, 10.0], [18.0, 10.0], [18.0, 14.0], [2.0, 14.0]], "width_m": 0.05}
    t["start"] = {"x_m": 5.0, "y_m": 10.0, "theta_deg": 0.0}
    t["room"]["floor_texture"] = "boards"
    t["camera"] = {"noise_sigma_dn": 0.0, "vignetting": 0.0, **camera}
    return World(make_scenario(t), WorldConfig(camera_noise=False))


def test_frame_shape_and_type():
    w = World(load_scenario(None))
    img = w.render_camera()
    assert img.shape == (240, 320, 3) and img.dtype == np.uint8


@pytest.mark.parametrize("lateral_m, yaw_deg", [(0.0, 0.0), (0.08, 0.0), (-0.05, 12.0)])
def test_red_line_lands_where_ground_to_pixel_says(lateral_m, yaw_deg):
    w = straight_line_world()
    th = math.radians(yaw_deg)
    # put the robot beside the line: line at lateral -lateral_m in the robot's frame
    w.body.reset(5.0, 10.0 + lateral_m, th)
    img = w.render_camera()
    m: CameraModel = w.camera_model
    red = is_red(img)
    checked = 0
    for v in range(100, 240, 10):
        xf, _ = m.pixel_to_ground(160.0, float(v))
        # the line y = 10 in the robot frame: points (X, Y) with world y = 10
        # world = robot + R(th) [X, Y]  =>  Y = (-lateral - X sin th) / cos th along the row
        cols = np.flatnonzero(red[v])
        if len(cols) == 0:
            continue
        # where the model puts the line's centre on this row: solve on the row's floor points
        us = np.arange(320, dtype=np.float64)
        gx, gy = m.pixel_to_ground(us, np.full(320, float(v)))
        wy = 10.0 + lateral_m + gx * math.sin(th) + gy * math.cos(th)
        u_centre = np.interp(0.0, (wy - 10.0)[::-1], us[::-1])
        # and the model's own forward map agrees with that pixel
        xg = np.interp(u_centre, us, gx)
        yg = np.interp(u_centre, us, gy)
        u2, v2 = m.ground_to_pixel(xg, yg)
        assert float(u2) == pytest.approx(u_centre, abs=1e-6)
        assert float(v2) == pytest.approx(v, abs=1e-6)
        # the rendered red run is centred there, within a pixel
        centre = 0.5 * (cols.min() + cols.max())
        assert centre == pytest.approx(u_centre, abs=1.0), (v, cols)
        # and its width is the tape's width seen at that distance (+-1 px of anti-aliasing)
        width_px = 0.05 / np.abs(np.interp(u_centre, us, np.gradient(wy)))
        assert cols.max() - cols.min() + 1 == pytest.approx(width_px, abs=1.6)
        checked += 1
    assert checked >= 10


def test_line_edges_are_anti_aliased():
    w = straight_line_world()
    w.body.reset(5.0, 10.013, 0.0)  # line centre between pixel centres on most rows
    img = w.render_camera().astype(int)
    row = img[200]
    g = row[:, 1]
    cols = np.flatnonzero(is_red(row[None])[0])
    # pixels just outside the solid run are mixtures: between the floor's and the tape's green
    left, right = g[cols.min() - 1], g[cols.max() + 1]
    inner = g[cols[len(cols) // 2]]
    assert inner < min(left, right)
    mixed = [
        c
        for c in (cols.min() - 1, cols.min(), cols.max(), cols.max() + 1)
        if inner + 10 < g[c] < max(g[cols.min() - 4], g[cols.max() + 4]) - 10
    ]
    assert mixed


def test_wall_ahead_starts_where_the_floor_ends():
    t = base_table(20.0)
    t["start"] = {"x_m": 18.5, "y_m": 12.0, "theta_deg": 0.0}  # the east wall 1.5 m ahead
    t["camera"] = {"noise_sigma_dn": 0.0, "vignetting": 0.0}
    t["room"]["floor_texture"] = "plain"
    t["room"]["wall_rgb"] = [40, 60, 220]
    w = World(make_scenario(t), WorldConfig(camera_noise=False))
    img = w.render_camera().astype(int)
    m = w.camera_model
    # the wall base is at 1.5 m from the robot's centre, straight ahead
    _u, v_base = m.ground_to_pixel(1.5, 0.0)
    v_base = float(v_base)
    assert 0 < v_base < 239
    col = img[:, 160]
    blue = col[:, 2] > 1.5 * col[:, 0]
    assert blue[: int(v_base) - 1].all()
    assert not blue[int(v_base) + 2 :].any()


def test_cliff_spot_is_dark():
    t = base_table(20.0)
    t["start"] = {"x_m": 5.0, "y_m": 12.0, "theta_deg": 0.0}
    t["spots"] = [{"kind": "cliff", "x_m": 6.0, "y_m": 12.0, "radius_m": 0.15}]
    t["camera"] = {"noise_sigma_dn": 0.0}
    w = World(make_scenario(t), WorldConfig(camera_noise=False))
    img = w.render_camera().astype(int)
    u, v = w.camera_model.ground_to_pixel(1.0, 0.0)
    assert img[int(round(float(v))), int(round(float(u)))].max() < 40
    u, v = w.camera_model.ground_to_pixel(0.6, 0.0)
    assert img[int(round(float(v))), int(round(float(u)))].max() > 80


def test_noise_is_seeded_and_motion_changes_the_image():
    sc = load_scenario(None)
    a, b, c = World(sc, seed=1), World(sc, seed=1), World(sc, seed=2)
    fa, fb, fc = a.render_camera(), b.render_camera(), c.render_camera()
    np.testing.assert_array_equal(fa, fb)
    diff = fa.astype(int) - fc.astype(int)
    assert 1.5 < diff.std() < 6.0  # ~sqrt(2) x 3 grey levels of sensor noise
    quiet = World(sc, WorldConfig(camera_noise=False))
    f0 = quiet.render_camera()
    np.testing.assert_array_equal(f0, quiet.render_camera())
    quiet.body.drive_pwm(200, 200)
    quiet.step(1.0)  # ~0.3 m along the boards
    assert np.mean(np.abs(quiet.render_camera().astype(int) - f0.astype(int))) > 5


def test_renderer_is_usable_without_a_world():
    sc = load_scenario(None)
    r = CameraRenderer(sc, CameraModel(sc.camera.model_config()))
    x, y, th = sc.start_xy_theta
    img = r.render(x, y, th)
    assert is_red(img[200:, 140:180]).any()


def test_save_a_frame_to_look_at(tmp_path: Path):
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    w = World(load_scenario(None), seed=0)
    frames = []
    for pose in [(2.0, 0.7, 0.0), (4.7, 1.2, -1.0), (3.3, 3.3, math.pi / 2)]:
        w.body.reset(*pose)
        frames.append(w.render_camera())
    path = tmp_path / "camera.png"
    plt.imsave(path, np.concatenate(frames, axis=1))
    assert path.stat().st_size > 10_000


def test_a_prepared_frame_is_the_frame_of_its_moment():
    """``prepare_camera`` takes the pose and the noise now; made later (after the robot moved, on
    another thread's schedule), it is the same bytes ``render_camera`` gave at that moment."""
    sc = load_scenario(None)
    a, b = World(sc, seed=3), World(sc, seed=3)
    now = a.render_camera()
    later = b.prepare_camera()
    b.body.drive_pwm(200, 150)
    b.step(0.5)
    np.testing.assert_array_equal(later(), now)
    # the noise seed was drawn at prepare time: the next frames agree as well
    a.body.drive_pwm(200, 150)
    a.step(0.5)
    np.testing.assert_array_equal(a.render_camera(), b.render_camera())
