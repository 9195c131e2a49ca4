"""Odometry: the robot's pose dead-reckoned from its wheel encoders, in one place.

:class:`EncoderOdometry` integrates the cumulative int16 encoder counts the Create 2 reports
(packets 43/44, Open Interface spec §6: 72 mm wheels, 508.8 counts per revolution, 235 mm wheel
base); :func:`compose_increment` moves a corrected pose by the odometry travelled since it (what
SLAM's motion filter predicts between matched scans). The robot node is the one integrator: the
drivers report counts (``BaseState``), never poses.
"""

from __future__ import annotations

import math
from collections import deque

from pacavatar.msgs import Odometry, Pose2D

__all__ = ["MM_PER_COUNT", "WHEEL_BASE_MM", "EncoderOdometry", "compose_increment", "wrap_int16"]

WHEEL_BASE_MM = 235.0  # Create 2, OI spec §6
MM_PER_COUNT = math.pi * 72.0 / 508.8  # 72 mm wheel, 508.8 counts per revolution: 0.44456 mm per count


def wrap_int16(v: int) -> int:
    """Wrap an integer to int16, as the cumulative encoder counts wrap."""
    return ((v + 32768) & 0xFFFF) - 32768


def compose_increment(pose: Pose2D, odom_then: Odometry, odom_now: Odometry, t_s: float) -> Pose2D:
    """``pose`` (taken when the odometry read ``odom_then``) moved by the odometry increment since,
    expressed in the old odometry frame and applied in the pose's frame."""
    c, s_ = math.cos(odom_then.theta_rad), math.sin(odom_then.theta_rad)
    dx, dy = odom_now.x_m - odom_then.x_m, odom_now.y_m - odom_then.y_m
    lx, ly = c * dx + s_ * dy, -s_ * dx + c * dy  # increment in the old odometry frame
    cp, sp = math.cos(pose.theta_rad), math.sin(pose.theta_rad)
    return Pose2D(
        t_s=t_s,
        x_m=pose.x_m + cp * lx - sp * ly,
        y_m=pose.y_m + sp * lx + cp * ly,
        theta_rad=pose.theta_rad + (odom_now.theta_rad - odom_then.theta_rad),
    )


class EncoderOdometry:
    """Dead reckoning from the cumulative int16 encoder counts of packets 43 (left) / 44 (right).

    Per update (§6):

    * Δcounts = wrap_int16(counts − previous counts), so a roll-over is handled both forwards
      (32767 → −32768) and backwards (−32768 → 32767), unlike libcreate #71;
    * d_wheel_mm = Δcounts · π · 72 / 508.8;
    * d_mm = (d_right + d_left) / 2, dθ_rad = (d_right − d_left) / 235 mm (CCW positive);
    * x += d cos(θ + dθ/2), y += d sin(θ + dθ/2), θ += dθ (midpoint rule).

    ``v_mps`` / ``omega_radps`` are differences over the last ``velocity_window_s`` seconds (one
    count per 15 ms frame is already 30 mm/s, so a single-frame difference is mostly
    quantisation). The first update only records the counts.
    """

    def __init__(
        self,
        wheel_base_mm: float = WHEEL_BASE_MM,
        mm_per_count: float = MM_PER_COUNT,
        velocity_window_s: float = 0.1,
    ) -> None:
        self.wheel_base_mm = wheel_base_mm
        self.mm_per_count = mm_per_count
        self.velocity_window_s = velocity_window_s
        self.x_m = 0.0
        self.y_m = 0.0
        self.theta_rad = 0.0
        self.v_mps = 0.0
        self.omega_radps = 0.0
        self.t_s: float | None = None
        self._left: int | None = None
        self._right: int | None = None
        self._path_m = 0.0  # signed path length and unwrapped heading, for the velocity window
        self._heading_rad = 0.0
        self._history: deque[tuple[float, float, float]] = deque()

    def reset(self) -> None:
        """Back to the origin; the next update re-seeds the counts."""
        self.__init__(self.wheel_base_mm, self.mm_per_count, self.velocity_window_s)  # type: ignore[misc]

    def reseed(self) -> None:
        """Keep the pose but forget the counts (after a reconnect or robot reset)."""
        self._left = self._right = None

    def update(self, left_counts: int, right_counts: int, t_s: float) -> Odometry:
        """Integrate one encoder reading taken at ``t_s`` seconds; returns the pose after it."""
        if self._left is None or self._right is None:
            self._left, self._right, self.t_s = left_counts, right_counts, t_s
            self._history.clear()
            self._history.append((t_s, self._path_m, self._heading_rad))
            return self.odometry()
        mm_per_count = self.mm_per_count
        d_left_mm = (((left_counts - self._left + 32768) & 0xFFFF) - 32768) * mm_per_count  # wrap_int16, inline
        d_right_mm = (((right_counts - self._right + 32768) & 0xFFFF) - 32768) * mm_per_count
        d_m = 0.5 * (d_right_mm + d_left_mm) / 1000.0
        d_theta = (d_right_mm - d_left_mm) / self.wheel_base_mm
        mid = self.theta_rad + 0.5 * d_theta
        self.x_m += d_m * math.cos(mid)
        self.y_m += d_m * math.sin(mid)
        theta = self.theta_rad + d_theta
        if theta > math.pi:  # keep θ in (-π, π]
            theta -= 2.0 * math.pi
        elif theta <= -math.pi:
            theta += 2.0 * math.pi
        self.theta_rad = theta
        self._path_m += d_m
        self._heading_rad += d_theta
        self._left, self._right, self.t_s = left_counts, right_counts, t_s
        hist = self._history
        hist.append((t_s, self._path_m, self._heading_rad))
        while len(hist) > 2 and hist[1][0] <= t_s - self.velocity_window_s:
            hist.popleft()
        t0, s0, h0 = hist[0]
        if t_s > t0:
            self.v_mps = (self._path_m - s0) / (t_s - t0)
            self.omega_radps = (self._heading_rad - h0) / (t_s - t0)
        return Odometry(t_s, self.x_m, self.y_m, theta, self.v_mps, self.omega_radps)  # odometry(), inline

    def odometry(self) -> Odometry:
        return Odometry(
            t_s=self.t_s if self.t_s is not None else 0.0,
            x_m=self.x_m,
            y_m=self.y_m,
            theta_rad=self.theta_rad,
            v_mps=self.v_mps,
            omega_radps=self.omega_radps,
        )
