"""The belt pattern: the robot's speed and direction of movement felt around the waist.

Motor ``k`` sits at ``45 * k`` degrees clockwise from the front (motor 0 at the navel, 2 on the
right, 4 at the back, 6 on the left; ``boards.md``). The direction of movement is that of a point
``lookahead_m`` ahead of the robot's centre: its velocity in the robot frame is
``(v, omega * lookahead_m)`` (x forward, y left), so driving straight is felt at the front,
reversing at the back, and turning on the spot on the side it turns to. The two motors either side
of that direction share the intensity in proportion to how close each is (so directions between
motors are felt too); intensity rises with speed from a perceptible floor to a ceiling.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from pacavatar.msgs import N_BELT, BeltPattern

__all__ = ["BeltConfig", "BeltController", "belt_intensities", "obstacle_motor"]


@dataclass(frozen=True, slots=True)
class BeltConfig:
    lookahead_m: float = 0.3
    speed_threshold_mps: float = 0.02  # below this: belt off
    full_speed_mps: float = 0.3  # at or above this: ceiling intensity
    min_intensity: int = 70  # vibration motors need a minimum duty to spin at all
    max_intensity: int = 230
    ttl_ms: int = 300
    resend_period_ms: int = 100  # well inside the TTL, also when unchanged
    # A near obstacle (the robot's obstacle assistance) pulses the motor toward it, on top of the
    # speed pattern: on/off at ``obstacle_pulse_hz``, faster the closer it is (up to twice).
    obstacle_near_m: float = 0.6  # pulse when the clearance in the direction of travel is below this
    obstacle_pulse_hz: float = 3.0
    obstacle_intensity: int = 255
    obstacle_ttl_ms: int = 500  # an obstacle report older than this is forgotten


def belt_intensities(v_mps: float, omega_radps: float, cfg: BeltConfig = BeltConfig()) -> np.ndarray:
    """(8,) uint8 intensities for a robot moving at ``v`` (forward) and ``omega`` (CCW)."""
    vy = omega_radps * cfg.lookahead_m
    speed = math.hypot(v_mps, vy)
    out = np.zeros(N_BELT, dtype=np.uint8)
    if speed < cfg.speed_threshold_mps:
        return out
    # Direction clockwise from the front, degrees in [0, 360): vy>0 (left) is counter-clockwise.
    bearing_cw = math.degrees(math.atan2(-vy, v_mps)) % 360.0
    frac = min(1.0, (speed - cfg.speed_threshold_mps) / (cfg.full_speed_mps - cfg.speed_threshold_mps))
    level = cfg.min_intensity + frac * (cfg.max_intensity - cfg.min_intensity)
    k0 = int(bearing_cw // 45.0) % N_BELT
    k1 = (k0 + 1) % N_BELT
    w1 = (bearing_cw - 45.0 * int(bearing_cw // 45.0)) / 45.0
    w0 = 1.0 - w1
    # Each of the two motors gets the level scaled by its share; a share too small to feel is off.
    for k, w in ((k0, w0), (k1, w1)):
        if w >= 0.15:
            out[k] = max(
                out[k], int(round(cfg.min_intensity + (level - cfg.min_intensity) * w)) if w < 1 else int(round(level))
            )
    return out


def obstacle_motor(bearing_ccw_deg: float) -> int:
    """The motor nearest an obstacle at ``bearing_ccw_deg`` (robot frame, CCW from forward)."""
    return int(round((-bearing_ccw_deg % 360.0) / 45.0)) % N_BELT


class BeltController:
    """Decides when to send a pattern: on change, and every ``resend_period_ms`` regardless."""

    def __init__(self, config: BeltConfig = BeltConfig()) -> None:
        self.config = config
        self._last: np.ndarray | None = None
        self._last_sent_t = -math.inf
        self._obstacle: tuple[float, float, float] | None = None  # (bearing ccw deg, clearance m, t_s)

    def obstacle(self, bearing_ccw_deg: float | None, clearance_m: float | None, t_s: float) -> None:
        """The robot's latest view of the obstacle in its way (None: nothing in the way)."""
        if bearing_ccw_deg is None or clearance_m is None:
            self._obstacle = None
        else:
            self._obstacle = (float(bearing_ccw_deg), float(clearance_m), t_s)

    def update(self, t_s: float, v_mps: float, omega_radps: float) -> BeltPattern | None:
        inten = belt_intensities(v_mps, omega_radps, self.config)
        ob, c = self._obstacle, self.config
        if ob is not None and (t_s - ob[2]) * 1000.0 <= c.obstacle_ttl_ms and ob[1] < c.obstacle_near_m:
            closeness = 1.0 - max(0.0, ob[1]) / c.obstacle_near_m
            phase = (t_s * c.obstacle_pulse_hz * (1.0 + closeness)) % 1.0
            if phase < 0.5:
                inten = inten.copy()
                inten[obstacle_motor(ob[0])] = c.obstacle_intensity
        # (8,) uint8 both: comparing their lists is np.array_equal's answer without its overhead
        changed = self._last is None or inten.tolist() != self._last.tolist()
        due = (t_s - self._last_sent_t) * 1000.0 >= self.config.resend_period_ms - 1e-6  # float tick jitter
        if not (changed or due):
            return None
        self._last = inten
        self._last_sent_t = t_s
        return BeltPattern(t_s=t_s, intensities=inten, ttl_ms=self.config.ttl_ms)
