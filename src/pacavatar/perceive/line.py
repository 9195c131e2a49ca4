"""Red-line detection in the camera image.

The simulated patient steers from this (it sees what a person at the display sees), and real
sessions reuse it to score line tracing from the real webcam. Steps:

1. **Red mask**: a pixel is line-red when ``R >= min_red`` and ``R >= ratio * G`` and
   ``R >= ratio * B`` (robust to brightness, unlike a fixed RGB box).
2. **Row tracking** (numba): from the bottom row upwards, find runs of red pixels in each row and
   follow the run nearest to the previous row's centre (continuity); the first row takes the run
   nearest to the image centre. Tracking ends after ``max_gap_rows`` rows without a run, or at a
   jump larger than ``max_jump_px``: a curve leaving the view does not get mixed with another
   part of the course further away.
3. **Ground points**: the tracked centres go through the camera model
   (``perceive/camera_model.py``) to the floor, in the robot frame (x forward, y left).
4. **Line pose**: a least-squares quadratic ``y = a + b x + c x^2`` through the nearest
   ``fit_length_m`` of ground points gives the line's lateral offset at the robot's centre
   (``lateral_m = a``, left positive), its heading relative to the robot (``heading_rad =
   atan(b)``, counter-clockwise positive) and its curvature (``curvature_1pm``). A straight-line
   fit is not enough: the camera sees the line only from ~0.25 m ahead, and on a 1 m curve a line
   fitted there and extrapolated back to the robot is ~5 cm off toward the outside of the curve —
   an operator steering by it drifts outward in every curve.
"""

from __future__ import annotations

import math
import warnings
from dataclasses import dataclass

import numba as nb
import numpy as np
import numpy.typing as npt

from pacavatar.perceive.camera_model import CameraModel

__all__ = ["LineDetectorConfig", "LineObservation", "LineDetector", "red_mask"]


@dataclass(frozen=True, slots=True)
class LineDetectorConfig:
    min_red: int = 90
    ratio: float = 1.45
    row_step: int = 2
    min_run_px: int = 2
    max_jump_px: int = 30
    max_gap_rows: int = 8
    fit_length_m: float = 0.45
    min_points: int = 4
    min_quadratic_span_m: float = 0.15  # shorter visible stretches get a straight-line fit


@dataclass(frozen=True, slots=True)
class LineObservation:
    t_s: float
    visible: bool
    points_ground: np.ndarray  # (k, 2) x forward, y left, metres, nearest first
    points_px: np.ndarray  # (k, 2) u, v pixels
    lateral_m: float = math.nan
    heading_rad: float = math.nan
    curvature_1pm: float = 0.0

    def point_at_distance(self, d_m: float) -> tuple[float, float] | None:
        """The tracked ground point whose distance from the robot is nearest ``d_m`` (or the
        farthest one if none is that far)."""
        if not self.visible:
            return None
        p = self.points_ground
        dist = np.hypot(p[:, 0], p[:, 1])
        i = int(np.argmin(np.abs(dist - d_m))) if dist.max() >= d_m else int(np.argmax(dist))
        return float(p[i, 0]), float(p[i, 1])


def red_mask(rgb: np.ndarray, cfg: LineDetectorConfig = LineDetectorConfig()) -> np.ndarray:
    r = rgb[..., 0].astype(np.int16)
    g = rgb[..., 1].astype(np.int16)
    b = rgb[..., 2].astype(np.int16)
    return (r >= cfg.min_red) & (r * 100 >= g * int(cfg.ratio * 100)) & (r * 100 >= b * int(cfg.ratio * 100))


@nb.njit(cache=True, nogil=True)  # nogil: the session may track a frame on the camera's thread
def _track_rows(  # pragma: no cover - numba
    rgb: npt.NDArray[np.uint8],
    v_stop: int,
    min_red: int,
    ratio100: int,
    row_step: int,
    min_run: int,
    max_jump: float,
    max_gap: int,
) -> tuple[npt.NDArray[np.float64], npt.NDArray[np.float64]]:
    h, w = rgb.shape[0], rgb.shape[1]
    out_u = np.empty(h, np.float64)
    out_v = np.empty(h, np.float64)
    n = 0
    prev = -1.0
    gap = 0
    v = h - 1
    while v >= v_stop:
        best_c = -1.0
        best_d = 1e9
        run_start = -1
        for u in range(w + 1):
            red = False
            if u < w:
                r = np.int32(rgb[v, u, 0])
                g = np.int32(rgb[v, u, 1])
                b = np.int32(rgb[v, u, 2])
                red = bool(r >= min_red and r * 100 >= g * ratio100 and r * 100 >= b * ratio100)
            if red:
                if run_start < 0:
                    run_start = u
            elif run_start >= 0:
                if u - run_start >= min_run:
                    c = 0.5 * (run_start + u - 1)
                    ref = prev if prev >= 0 else 0.5 * (w - 1)
                    d = abs(c - ref)
                    if d < best_d:
                        best_d = d
                        best_c = c
                run_start = -1
        if best_c >= 0 and (prev < 0 or best_d <= max_jump):
            out_u[n] = best_c
            out_v[n] = v
            n += 1
            prev = best_c
            gap = 0
        elif prev >= 0:
            gap += row_step
            if gap > max_gap:
                break
        v -= row_step
    return out_u[:n], out_v[:n]


class LineDetector:
    """``detect(rgb, t_s) -> LineObservation`` for one camera model."""

    def __init__(self, camera_model: CameraModel, config: LineDetectorConfig = LineDetectorConfig()) -> None:
        self.camera = camera_model
        self.config = config
        self._v_stop = int(math.ceil(max(0.0, float(camera_model.horizon_v)) + 3))
        # Step 3 per image row: the ground x and the ray's scale t depend on the row only
        # (CameraModel.ground_rows), tabulated once; per point only y = t * -(u - cx) / f is left.
        self._row_x, self._row_t = camera_model.ground_rows(np.arange(camera_model.height_px, dtype=np.float64))

    def _to_ground(self, u: np.ndarray, v: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """``camera.pixel_to_ground(u, v)`` for tracked pixels (integer rows ``v``), from the row tables."""
        rows = v.astype(np.intp)
        cam = self.camera
        return self._row_x[rows], self._row_t[rows] * -((u - cam.cx_px) / cam.f_px)

    def detect(self, rgb: np.ndarray, t_s: float = 0.0) -> LineObservation:
        return self.from_track(self.track(rgb), t_s)

    def track(self, rgb: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """Steps 1-2: the tracked line centres ``(u, v)`` in pixels, bottom row first. The numba
        kernel releases the GIL, so another thread (the camera's, where the frame is made) can do
        this while the session steps on."""
        cfg = self.config
        return _track_rows(
            np.ascontiguousarray(rgb),
            self._v_stop,
            cfg.min_red,
            int(cfg.ratio * 100),
            cfg.row_step,
            cfg.min_run_px,
            cfg.max_jump_px,
            cfg.max_gap_rows,
        )

    def from_track(self, tracked: tuple[np.ndarray, np.ndarray], t_s: float = 0.0) -> LineObservation:
        """Steps 3-4 on what :meth:`track` returned: ``detect(rgb, t) == from_track(track(rgb), t)``."""
        cfg = self.config
        u, v = tracked
        empty = np.zeros((0, 2))
        if len(u) < cfg.min_points:
            return LineObservation(t_s=t_s, visible=False, points_ground=empty, points_px=empty)
        gx, gy = self._to_ground(u, v)
        ok = np.isfinite(gx) & np.isfinite(gy)
        k = int(np.count_nonzero(ok))
        if k < cfg.min_points:
            return LineObservation(t_s=t_s, visible=False, points_ground=empty, points_px=empty)
        pts = np.empty((k, 2))
        px = np.empty((k, 2))
        if k == len(u):
            pts[:, 0], pts[:, 1], px[:, 0], px[:, 1] = gx, gy, u, v
        else:
            pts[:, 0], pts[:, 1], px[:, 0], px[:, 1] = gx[ok], gy[ok], u[ok], v[ok]
        # Line pose from the nearest stretch of the line (step 4).
        near = pts[:, 0] <= pts[0, 0] + cfg.fit_length_m
        if np.count_nonzero(near) < 3:
            near[: min(3, len(pts))] = True
        x, y = pts[near, 0], pts[near, 1]
        span = float(x.max() - x.min())
        quad = 0.0
        if span < 1e-3:
            slope, icpt = 0.0, float(y.mean())
        elif span >= cfg.min_quadratic_span_m and len(x) >= 6:
            quad, slope, icpt = _polyfit(x, y, 2)
        else:
            slope, icpt = _polyfit(x, y, 1)
        return LineObservation(
            t_s=t_s,
            visible=True,
            points_ground=pts,
            points_px=px,
            lateral_m=float(icpt),
            heading_rad=float(math.atan(slope)),
            curvature_1pm=float(2.0 * quad / (1.0 + slope * slope) ** 1.5),
        )


def _polyfit(x: np.ndarray, y: np.ndarray, deg: int) -> list[float]:
    """``np.polyfit(x, y, deg)`` for 1-D float64 ``x``, ``y`` without its checks and options (it
    runs for every camera frame): the same Vandermonde matrix, column scaling, ``rcond`` and
    ``lstsq``, so the same bits; the same warning on a rank-deficient fit."""
    order = deg + 1
    lhs = np.empty((len(x), order))
    lhs[:, deg] = 1.0
    lhs[:, deg - 1] = x
    if deg == 2:
        lhs[:, 0] = x * x  # np.vander's x**2, a running product
    scale = np.sqrt((lhs * lhs).sum(axis=0))
    lhs /= scale
    c, _, rank, _ = np.linalg.lstsq(lhs, y, len(x) * np.finfo(np.float64).eps)
    if rank != order:
        warnings.warn("Polyfit may be poorly conditioned", np.exceptions.RankWarning, stacklevel=2)
    coef: list[float] = (c / scale).tolist()
    return coef
