import math

import numpy as np
import pytest

from pacavatar.perceive.camera_model import CameraModel, CameraModelConfig
from pacavatar.perceive.line import LineDetector, red_mask


def draw_line(cam: CameraModel, lateral: float, heading: float, width_m: float = 0.05, curve: float = 0.0):
    """Rasterise a red tape on a grey floor: the line y = lateral + tan(heading) x + curve x^2."""
    h, w = cam.config.height_px, cam.config.width_px
    img = np.full((h, w, 3), (120, 110, 100), dtype=np.uint8)
    v, u = np.mgrid[0:h, 0:w]
    gx, gy = cam.pixel_to_ground(u.astype(float), v.astype(float))
    gx = np.asarray(gx)
    gy = np.asarray(gy)
    on = np.isfinite(gx) & (
        np.abs(gy - (lateral + math.tan(heading) * gx + curve * gx**2)) * math.cos(heading) < width_m / 2
    )
    img[on] = (210, 30, 35)
    return img


@pytest.mark.parametrize("lateral,heading", [(0.0, 0.0), (0.05, 0.0), (-0.08, 0.2), (0.03, -0.3)])
def test_line_pose_recovered(lateral, heading):
    cam = CameraModel(CameraModelConfig())
    det = LineDetector(cam)
    obs = det.detect(draw_line(cam, lateral, heading), t_s=1.0)
    assert obs.visible
    assert obs.lateral_m == pytest.approx(lateral, abs=0.01)
    assert obs.heading_rad == pytest.approx(heading, abs=0.04)
    # points are ordered near to far
    assert np.all(np.diff(obs.points_ground[:, 0]) > -1e-9)


def test_no_line_not_visible():
    cam = CameraModel(CameraModelConfig())
    img = np.full((cam.config.height_px, cam.config.width_px, 3), 120, dtype=np.uint8)
    obs = LineDetector(cam).detect(img)
    assert not obs.visible and obs.point_at_distance(0.4) is None


def test_tracking_follows_continuity_not_a_second_line():
    cam = CameraModel(CameraModelConfig())
    img = draw_line(cam, 0.0, 0.0)
    other = draw_line(cam, 0.25, 0.0)
    img[other[..., 1] == 30] = (210, 30, 35)
    obs = LineDetector(cam).detect(img)
    assert obs.lateral_m == pytest.approx(0.0, abs=0.01)


def test_red_mask_is_ratio_based():
    px = np.array([[[200, 40, 40], [100, 100, 100], [90, 20, 30], [250, 200, 200]]], dtype=np.uint8)
    assert red_mask(px).tolist() == [[True, False, True, False]]


def test_curve_lookahead_point_bends():
    cam = CameraModel(CameraModelConfig())
    obs = LineDetector(cam).detect(draw_line(cam, 0.0, 0.0, curve=0.8))
    x, y = obs.point_at_distance(0.6)
    assert y > 0.1  # the line bends left ahead


def _detect_reference(det: LineDetector, rgb: np.ndarray) -> tuple:
    """The line pose as detect() computed it before its per-frame shortcuts: the camera model's
    pixel_to_ground on every tracked pixel and np.polyfit (the fast path must give the same bits)."""
    from pacavatar.perceive.line import _track_rows

    cfg = det.config
    u, v = _track_rows(
        np.ascontiguousarray(rgb), det._v_stop, cfg.min_red, int(cfg.ratio * 100), cfg.row_step,
        cfg.min_run_px, cfg.max_jump_px, cfg.max_gap_rows,
    )  # fmt: skip
    if len(u) < cfg.min_points:
        return (False,)
    gx, gy = (np.asarray(a, dtype=np.float64) for a in det.camera.pixel_to_ground(u, v))
    ok = np.isfinite(gx) & np.isfinite(gy)
    if ok.sum() < cfg.min_points:
        return (False,)
    pts = np.stack([gx[ok], gy[ok]], axis=1)
    px = np.stack([u[ok], v[ok]], axis=1)
    near = pts[:, 0] <= pts[0, 0] + cfg.fit_length_m
    if near.sum() < 3:
        near[: min(3, len(pts))] = True
    x, y = pts[near, 0], pts[near, 1]
    span = float(np.ptp(x))
    quad = 0.0
    if span < 1e-3:
        slope, icpt = 0.0, float(y.mean())
    elif span >= cfg.min_quadratic_span_m and len(x) >= 6:
        quad, slope, icpt = np.polyfit(x, y, 2)
    else:
        slope, icpt = np.polyfit(x, y, 1)
    curv = float(2.0 * quad / (1.0 + slope * slope) ** 1.5)
    return True, pts.tobytes(), px.tobytes(), float(icpt), float(math.atan(slope)), curv


@pytest.mark.parametrize(
    "cam_cfg",
    [CameraModelConfig(), CameraModelConfig(width_px=640, height_px=480, tilt_down_deg=20.0, height_m=0.45)],
)
def test_fast_detect_equals_pixel_to_ground_and_polyfit_bit_for_bit(cam_cfg: CameraModelConfig) -> None:
    cam = CameraModel(cam_cfg)
    det = LineDetector(cam)
    rng = np.random.default_rng(7)
    seen, frames = 0, 30 if cam_cfg.width_px <= 320 else 10
    for _ in range(frames):
        lateral, heading, curve = rng.uniform(-0.15, 0.15), rng.uniform(-0.6, 0.6), rng.uniform(-1.5, 1.5)
        img = draw_line(cam, lateral, heading, width_m=rng.uniform(0.01, 0.06), curve=curve)
        if rng.random() < 0.3:  # a line cut short (the straight-line and tiny-span fits)
            img[: int(rng.uniform(0.5, 0.95) * img.shape[0])] = (120, 110, 100)
        obs = det.detect(img, t_s=1.0)
        want = _detect_reference(det, img)
        assert obs.visible == want[0]
        if obs.visible:
            seen += 1
            got = (True, obs.points_ground.tobytes(), obs.points_px.tobytes())
            assert got + (obs.lateral_m, obs.heading_rad, obs.curvature_1pm) == want
    assert seen > frames // 2


def test_polyfit_shortcut_equals_numpy_bit_for_bit() -> None:
    from pacavatar.perceive.line import _polyfit

    rng = np.random.default_rng(3)
    for _ in range(300):
        n = int(rng.integers(2, 60))
        x = np.sort(rng.uniform(0.2, 0.2 + rng.uniform(1e-3, 1.0), n))
        y = rng.normal(0.0, 0.1, n) + rng.uniform(-1, 1) * x + rng.uniform(-2, 2) * x * x
        for deg in (1, 2) if n >= 3 else (1,):
            assert _polyfit(x, y, deg) == np.polyfit(x, y, deg).tolist()
    with pytest.warns(np.exceptions.RankWarning):  # as np.polyfit warns: the same x three times
        _polyfit(np.array([0.5, 0.5, 0.5]), np.array([0.1, 0.2, 0.3]), 2)
