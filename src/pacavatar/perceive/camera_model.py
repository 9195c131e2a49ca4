"""Pinhole geometry of the robot's forward camera over a flat floor (pure; no rendering, no I/O).

Used by the simulated renderer and by real sessions alike (line detection maps pixels of the red
line to the floor with it).

Frames:

* robot frame: x forward, y left, z up, origin on the floor under the wheel axle (REP 103);
* camera: at ``(forward_offset_m, 0, height_m)`` in the robot frame, looking forward, pitched
  DOWN by ``tilt_down_deg``, no roll;
* image: ``u`` to the right, ``v`` down, in pixels; the centre of pixel column ``i`` is ``u = i``
  and of row ``j`` is ``v = j`` (OpenCV convention), principal point at the image centre
  ``((W - 1)/2, (H - 1)/2)``, square pixels, focal length ``f = (W/2) / tan(hfov/2)``.

With ``a = (u - cx)/f`` and ``b = (v - cy)/f`` and tilt ``tau``, the viewing ray in the robot
frame is ``D = (cos tau - b sin tau, -a, -sin tau - b cos tau)``; it meets the floor (z = 0) at
``t = h / -D_z`` when ``D_z < 0``. The horizon is the row where ``D_z = 0``:
``v_h = cy - f tan tau``.

Normalised image coordinates (the display's camera view, ``ui``): ``(u_n, v_n)`` in 0..1 from the
image's top-left corner, pixel ``(u_n * W, v_n * H)``, the convention of
``perceive/attention.display_to_floor``; :meth:`CameraModel.image_to_ground` and
:meth:`CameraModel.ground_to_image` go between them and floor points in the robot frame (the gaze
waypoints, ``act/waypoint.py``).
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np
import numpy.typing as npt

__all__ = ["CameraModel", "CameraModelConfig"]


@dataclass(frozen=True)
class CameraModelConfig:
    """Intrinsics and mounting of the forward camera (defaults: the simulated webcam)."""

    width_px: int = 320
    height_px: int = 240
    hfov_deg: float = 70.0
    height_m: float = 0.30
    tilt_down_deg: float = 35.0
    forward_offset_m: float = 0.10


class CameraModel:
    """``pixel_to_ground`` and ``ground_to_pixel`` between image pixels and floor points in the
    robot frame (metres), vectorised over numpy arrays."""

    def __init__(self, config: CameraModelConfig = CameraModelConfig()) -> None:
        self.config = config
        self.width_px = int(config.width_px)
        self.height_px = int(config.height_px)
        self.f_px = (config.width_px / 2.0) / math.tan(math.radians(config.hfov_deg) / 2.0)
        self.cx_px = (config.width_px - 1) / 2.0
        self.cy_px = (config.height_px - 1) / 2.0
        self.tilt_rad = math.radians(config.tilt_down_deg)
        self.height_m = float(config.height_m)
        self.forward_offset_m = float(config.forward_offset_m)

    @property
    def horizon_v(self) -> float:
        """Image row of the horizon (may be negative: above the top of the image)."""
        return self.cy_px - self.f_px * math.tan(self.tilt_rad)

    def ray_robot(self, u: npt.ArrayLike, v: npt.ArrayLike) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """Viewing-ray direction ``(Dx, Dy, Dz)`` in the robot frame (not normalised)."""
        a = (np.asarray(u, dtype=np.float64) - self.cx_px) / self.f_px
        b = (np.asarray(v, dtype=np.float64) - self.cy_px) / self.f_px
        ct = math.cos(self.tilt_rad)
        st = math.sin(self.tilt_rad)
        return ct - b * st, -a, -st - b * ct

    def ground_rows(self, v: npt.ArrayLike) -> tuple[np.ndarray, np.ndarray]:
        """What the floor seen at image row ``v`` depends on the row alone: its forward distance
        ``x_forward_m`` and the viewing ray's scale ``t`` (``nan`` at or above the horizon), so that
        ``pixel_to_ground(u, v) == (x, t * -(u - cx_px) / f_px)``. A caller projecting many pixels
        of the same rows (the line detector, every frame) tabulates this once per row."""
        b = (np.asarray(v, dtype=np.float64) - self.cy_px) / self.f_px
        ct = math.cos(self.tilt_rad)
        st = math.sin(self.tilt_rad)
        dx, dz = ct - b * st, -st - b * ct  # ray_robot's forward and up components
        with np.errstate(divide="ignore", invalid="ignore"):
            t = np.where(dz < 0.0, self.height_m / -dz, np.nan)
        return self.forward_offset_m + t * dx, t

    def pixel_to_ground(self, u: npt.ArrayLike, v: npt.ArrayLike) -> tuple[np.ndarray, np.ndarray]:
        """Floor point ``(x_forward_m, y_left_m)`` in the robot frame seen at pixel ``(u, v)``;
        ``nan`` for pixels at or above the horizon."""
        x, t = self.ground_rows(v)
        return x, t * -((np.asarray(u, dtype=np.float64) - self.cx_px) / self.f_px)

    def ground_to_pixel(self, x_fwd_m: npt.ArrayLike, y_left_m: npt.ArrayLike) -> tuple[np.ndarray, np.ndarray]:
        """Pixel ``(u, v)`` where floor point ``(x_fwd_m, y_left_m)`` (robot frame) appears;
        ``nan`` for points behind the camera's image plane."""
        px = np.asarray(x_fwd_m, dtype=np.float64) - self.forward_offset_m
        py = np.asarray(y_left_m, dtype=np.float64)
        pz = -self.height_m
        ct = math.cos(self.tilt_rad)
        st = math.sin(self.tilt_rad)
        # camera axes in the robot frame: right (0, -1, 0), down (-st, 0, -ct), forward (ct, 0, -st)
        xc = -py
        yc = -px * st - pz * ct
        zc = px * ct - pz * st
        with np.errstate(divide="ignore", invalid="ignore"):
            ok = zc > 1e-9
            u = np.where(ok, self.cx_px + self.f_px * xc / zc, np.nan)
            v = np.where(ok, self.cy_px + self.f_px * yc / zc, np.nan)
        return u, v

    def image_to_ground(self, u_n: npt.ArrayLike, v_n: npt.ArrayLike) -> tuple[np.ndarray, np.ndarray]:
        """Floor point ``(x_forward_m, y_left_m)`` (robot frame) shown at normalised image point
        ``(u_n, v_n)`` (0..1 from the top-left); ``nan`` at or above the horizon."""
        u = np.asarray(u_n, dtype=np.float64) * self.width_px
        v = np.asarray(v_n, dtype=np.float64) * self.height_px
        return self.pixel_to_ground(u, v)

    def ground_to_image(self, x_fwd_m: npt.ArrayLike, y_left_m: npt.ArrayLike) -> tuple[np.ndarray, np.ndarray]:
        """Normalised image point ``(u_n, v_n)`` of floor point ``(x_fwd_m, y_left_m)`` (robot
        frame), the inverse of :meth:`image_to_ground`; ``nan`` behind the image plane (the
        result may fall outside 0..1: off the image)."""
        u, v = self.ground_to_pixel(x_fwd_m, y_left_m)
        return u / self.width_px, v / self.height_px
