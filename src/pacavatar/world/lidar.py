"""The simulated YDLIDAR G4: ray casting against the room with the sensor's failure modes.

Per ray (world bearing = scanner heading + requested bearing):

1. exact first hit against every wall/obstacle segment and circle (``geometry.cast_rays``);
2. no surface within ``range_max_m`` -> no return (``+inf``);
3. incidence angle (ray vs surface normal) above ``glancing_incidence_deg`` -> the return fails
   (``nan``: the triangulation spot smears out at grazing incidence);
4. a surface darker than ``dark_reflectivity`` -> fails with ``dark_dropout_probability``;
5. any ray -> fails with ``invalid_probability`` (the G4's random zero samples);
6. Gaussian range noise of ``noise_sigma_m``;
7. a (noisy) range below ``range_min_m`` -> ``nan`` (the G4 reports 0 there), above
   ``range_max_m`` -> ``+inf``.

The scanner's pose at ``t_s`` is the robot's pose at that time, linearly interpolated between the
last two physics steps (the world keeps both), composed with the mounting offset.
"""

from __future__ import annotations

import math
from collections.abc import Callable

import numpy as np
from numba import njit

from pacavatar.msgs import LaserScan
from pacavatar.world.geometry import cast_rays
from pacavatar.world.scenario import LidarSettings, Scenario

__all__ = ["WorldLidar"]


class WorldLidar:
    """The world's ``LidarBody``: ``measure(t_s, angles_rad)`` and ``scan(t_s)``.

    ``pose_at(t_s) -> (x_m, y_m, theta_rad)`` gives the robot's pose; ``rng`` the noise source.
    """

    def __init__(
        self, scenario: Scenario, pose_at: Callable[[float], tuple[float, float, float]], rng: np.random.Generator
    ) -> None:
        self.settings: LidarSettings = scenario.lidar
        self._segments = scenario.segments
        self._circles = scenario.circles
        mat = scenario.materials
        self._prim_reflectivity = scenario.material_reflectivity[mat] if len(mat) else np.zeros(0)
        self._pose_at = pose_at
        self.rng = rng
        st = self.settings
        self._cos_glancing = math.cos(math.radians(st.glancing_incidence_deg))
        self.n_per_scan = int(round(st.sample_rate_hz / st.scan_frequency_hz))
        self.angle_increment_rad = 2.0 * math.pi / self.n_per_scan
        self.angle_min_rad = -math.pi
        self.scan_angles_rad = self.angle_min_rad + self.angle_increment_rad * np.arange(self.n_per_scan)

    def scanner_pose(self, t_s: float) -> tuple[float, float, float]:
        """World pose of the scanner (robot pose composed with the mount) at ``t_s``."""
        x, y, th = self._pose_at(t_s)
        st = self.settings
        c, s = math.cos(th), math.sin(th)
        return (
            x + st.mount_x_m * c - st.mount_y_m * s,
            y + st.mount_x_m * s + st.mount_y_m * c,
            th + math.radians(st.mount_yaw_deg),
        )

    def true_ranges(self, t_s: float, angles_rad: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """Noise-free ``(range_m (inf = nothing), hit index, cos incidence)`` per bearing."""
        ox, oy, oth = self.scanner_pose(t_s)
        ang = np.ascontiguousarray(angles_rad, dtype=np.float64) + oth
        n = ang.shape[0]
        r = np.empty(n)
        hit = np.empty(n, dtype=np.int64)
        cos_inc = np.empty(n)
        cast_rays(ox, oy, ang, self._segments, self._circles, self.settings.range_max_m * 1.5, r, hit, cos_inc)
        return r, hit, cos_inc

    def measure_rep117(self, t_s: float, angles_rad: np.ndarray) -> np.ndarray:
        """Ranges (m) with ROS REP 117 codes: ``nan`` = failed return, ``+inf`` = no return."""
        return self._measure(t_s, angles_rad, False)

    def measure(self, t_s: float, angles_rad: np.ndarray) -> np.ndarray:
        """``LidarBody``: ranges (m) for scanner bearings ``angles_rad`` (CCW from the scanner's
        forward axis) at ``t_s``; ``nan`` for an invalid sample or no return."""
        return self._measure(t_s, angles_rad, True)

    def _measure(self, t_s: float, angles_rad: np.ndarray, inf_as_nan: bool) -> np.ndarray:
        """Steps 1-7 in one kernel call; the random draws stay those of the Generator, in the
        same order (uniforms, then normals), so a seed gives the same ranges bit for bit."""
        st = self.settings
        ox, oy, oth = self.scanner_pose(t_s)
        ang = np.ascontiguousarray(angles_rad, dtype=np.float64) + oth
        n = ang.shape[0]
        rng = self.rng
        u = rng.random((2, n))
        noise = rng.standard_normal(n) * st.noise_sigma_m
        out = np.empty(n)
        _rep117(
            ox,
            oy,
            ang,
            self._segments,
            self._circles,
            st.range_max_m * 1.5,
            u,
            noise,
            self._prim_reflectivity,
            self._cos_glancing,
            st.dark_reflectivity,
            st.dark_dropout_probability,
            st.invalid_probability,
            st.range_min_m,
            st.range_max_m,
            inf_as_nan,
            out,
        )
        return out

    def scan(self, t_s: float) -> LaserScan:
        """One revolution on the uniform CCW grid ``-pi + i * 2 pi / n``
        (``n = sample_rate / scan_frequency``), all rays from the pose at ``t_s``."""
        st = self.settings
        ranges = self.measure_rep117(t_s, self.scan_angles_rad).astype(np.float32)
        return LaserScan(
            t_s=t_s,
            angle_min_rad=self.angle_min_rad,
            angle_increment_rad=self.angle_increment_rad,
            ranges_m=ranges,
            range_min_m=st.range_min_m,
            range_max_m=st.range_max_m,
            scan_time_s=1.0 / st.scan_frequency_hz,
            time_increment_s=1.0 / st.sample_rate_hz,
        )


@njit(cache=True)
def _rep117(
    ox,
    oy,
    ang,
    segments,
    circles,
    max_cast_m,
    u,
    noise,
    refl,
    cos_glancing,
    dark_reflectivity,
    dark_p,
    invalid_p,
    range_min_m,
    range_max_m,
    inf_as_nan,
    out,
):  # pragma: no cover - numba
    """Steps 1-7 of the module docstring for rays at world bearings ``ang``: ``u`` (2, n)
    uniforms (dark dropout, random invalid), ``noise`` (n,) range noise in metres."""
    n = ang.shape[0]
    r = np.empty(n)
    hit = np.empty(n, dtype=np.int64)
    cos_inc = np.empty(n)
    cast_rays(ox, oy, ang, segments, circles, max_cast_m, r, hit, cos_inc)
    for k in range(n):
        o = r[k] + noise[k]  # 6. range noise (inf stays inf)
        h = hit[k]
        failed = u[1, k] < invalid_p  # 5. random invalid samples
        if h >= 0:
            if cos_inc[k] < cos_glancing:  # 3. glancing incidence
                failed = True
            if refl[h] < dark_reflectivity and u[0, k] < dark_p:  # 4. dark surface
                failed = True
        if o > range_max_m:  # 2./7. nothing within range
            o = np.inf
        if failed or o < range_min_m:  # 7. too close: the G4 reports 0
            o = np.nan
        if inf_as_nan and math.isinf(o):
            o = np.nan
        out[k] = o
