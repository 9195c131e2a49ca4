"""The simulated iRobot Create 2: motors, battery, differential drive, encoders, bumper, cliffs.

Model, per physics step of ``h`` seconds (one numba call advances many steps):

1. Wheel command. Drive PWM: the PWM (-255..255) itself. Drive Direct: a velocity loop (the
   robot's firmware) turns the requested wheel speed into PWM:
   ``pwm = ff(v_ref) + kp (v_ref - v) + ki * integral(v_ref - v)``, with the feed-forward
   ``ff`` the PWM that gives ``v_ref`` at the nominal voltage (integral clamped against windup).
2. Motor: steady-state wheel speed ``v_ss = sign(pwm) * (|pwm| - db)/(255 - db) * v_max *
   V_batt / V_nominal`` (0 inside the dead band ``|pwm| <= db``, static friction), clamped to
   +-v_max (0.5 m/s). First-order lag with time constant ``tau``, integrated exactly:
   ``v(h) = v_ss + (v0 - v_ss) e^(-h/tau)``; the wheel's travel over the step is the exact
   integral ``h v_ss + (v0 - v_ss) tau (1 - e^(-h/tau))``.
3. Body: the unicycle with ``ds = (d_r + d_l)/2`` and ``dtheta = (d_r - d_l)/b`` (wheel base
   ``b = 0.235 m``, Create 2 spec p.27), integrated exactly as a circular arc:
   ``x += R (sin(th + dth) - sin th)``, ``y -= R (cos(th + dth) - cos th)``, ``R = ds/dth``.
4. Collisions: the robot is a disc of radius 0.17 m; any penetration of a wall or obstacle is
   undone by pushing the centre out along the contact normal (so the robot slides along walls).
   The bumper (front half, +-90 deg, left/right halves with both pressed within +-10 deg of
   straight ahead) reports the contact bearing. Each new contact counts as one collision.
5. Encoders: wheel travel x 508.8 / (pi x 0.072 m) counts, times a multiplicative slip factor
   ``1 + e`` where ``e`` is a seeded Ornstein-Uhlenbeck process per wheel (sigma
   ``encoder_slip_sigma``, correlation time ``encoder_slip_correlation_s``). The Create 2
   encoders are not quadrature: they count in the COMMANDED direction (and up under a zero
   command), whatever the wheel really does (Create 2 OI spec, packets 43/44).
6. Cliffs and wheel drops from the scenario's scripted spots: cliff sensors at the front rim
   (left, front-left, front-right, right), wheel drop when a wheel contact point is over a spot.
7. Battery: current ``I = I_idle + sum(I_motor_full |duty|)``; charge integrates ``-I``; the
   terminal voltage is ``V_oc(soc) - I R_internal`` with ``V_oc`` linear in the state of charge.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np
from numba import njit

from pacavatar.devices.mobile_base.body import Create2Physical
from pacavatar.world.geometry import cast_rays, nearest_obstacle

__all__ = ["Create2Robot", "RobotConfig"]

COUNTS_PER_REV = 508.8
"""Create 2 encoder counts per wheel revolution (OI spec p.31)."""

CLIFF_SENSOR_BEARINGS_DEG = (65.0, 20.0, -20.0, -65.0)
"""Cliff sensors (left, front-left, front-right, right) on the front rim."""
LIGHT_BUMP_BEARINGS_DEG = (72.0, 42.0, 12.0, -12.0, -42.0, -72.0)
"""Light-bump IR sensors L, FL, CL, CR, FR, R (packets 46-51), looking radially out."""
_CLIFF_BEARINGS_RAD = np.radians(np.array(CLIFF_SENSOR_BEARINGS_DEG))  # a constant to numba


@dataclass(frozen=True)
class RobotConfig:
    """Physical parameters of the simulated Create 2 (defaults from the OI spec / libcreate)."""

    radius_m: float = 0.17
    wheel_base_m: float = 0.235
    wheel_diameter_m: float = 0.072
    counts_per_rev: float = COUNTS_PER_REV
    max_wheel_speed_mps: float = 0.5
    motor_time_constant_s: float = 0.12
    motor_deadband_pwm: float = 12.0
    nominal_voltage_v: float = 16.0  # PWM 255 gives max_wheel_speed_mps at this voltage
    velocity_kp_pwm_per_mps: float = 200.0
    velocity_ki_pwm_per_m: float = 2000.0
    encoder_slip_sigma: float | None = None  # None: the scenario's robot.encoder_slip_sigma
    encoder_slip_correlation_s: float = 0.5
    battery_capacity_mah: float = 2696.0
    battery_full_v: float = 16.8
    battery_empty_v: float = 13.2
    battery_internal_resistance_ohm: float = 0.12
    idle_current_a: float = 0.35
    motor_current_full_a: float = 0.6  # per motor at |PWM| = 255
    cliff_sensor_radius_m: float = 0.155
    light_bump_range_m: float = 0.15
    contact_tolerance_m: float = 1e-4


# state vector layout (float64)
X, Y, TH, VL, VR, INT_L, INT_R, ENC_L, ENC_R, SLIP_L, SLIP_R = range(11)
CHARGE_AH, V_TERM, I_TOTAL, IM_L, IM_R, CONTACT, BEARING, FWD_M, COLLISIONS = range(11, 20)
CLIFF_BITS, DROP_BITS, PWM_L, PWM_R = range(20, 24)
N_STATE = 24

# parameter vector layout
(
    P_R,
    P_B,
    P_MPC,
    P_VMAX,
    P_TAU,
    P_DB,
    P_VNOM,
    P_KP,
    P_KI,
    P_SLIP,
    P_SLIP_T,
    P_CAP_AH,
    P_VFULL,
    P_VEMPTY,
    P_RINT,
    P_IIDLE,
    P_IMOT,
    P_CLIFF_R,
    P_CONTACT_TOL,
) = range(19)
N_PARAM = 19

# flag bits per physics step
FLAG_COLLISION = 1
FLAG_CLIFF = 2
FLAG_WHEEL_DROP = 4

MODE_PWM = 0
MODE_DIRECT = 1


@njit(cache=True)
def _steady_speed(pwm, v_batt, p):
    """Eq. of step 2: steady wheel speed (m/s) for a PWM at battery voltage ``v_batt``."""
    a = abs(pwm)
    db = p[P_DB]
    if a <= db:
        return 0.0
    v = (a - db) / (255.0 - db) * p[P_VMAX] * v_batt / p[P_VNOM]
    if v > p[P_VMAX]:
        v = p[P_VMAX]
    return v if pwm > 0 else -v


@njit(cache=True)
def _wheel_pwm(mode, cmd, v, integ_idx, h, s, p):
    """The PWM applied to one wheel: the command itself, or the Drive Direct velocity loop."""
    if mode == MODE_PWM:
        return cmd
    v_ref = cmd
    err = v_ref - v
    ff = 0.0
    if v_ref != 0.0:
        ff = abs(v_ref) / p[P_VMAX] * (255.0 - p[P_DB]) + p[P_DB]
        if v_ref < 0.0:
            ff = -ff
    u = ff + p[P_KP] * err + p[P_KI] * s[integ_idx]
    if abs(u) < 255.0 or (u > 0.0) != (err > 0.0):  # anti-windup: integrate unless saturated
        s[integ_idx] += err * h
    if v_ref == 0.0 and abs(v) < 1e-3:
        s[integ_idx] = 0.0
        u = 0.0
    if u > 255.0:
        u = 255.0
    elif u < -255.0:
        u = -255.0
    return u


@njit(cache=True)
def _spot_bits(x, y, th, spots, p):
    """Cliff bits (0..3 = L, FL, FR, R) and wheel-drop bits (0 = left, 1 = right)."""
    cliff = 0
    drop = 0
    c = math.cos(th)
    sn = math.sin(th)
    for k in range(4):
        b = _CLIFF_BEARINGS_RAD[k] + th
        sx = x + p[P_CLIFF_R] * math.cos(b)
        sy = y + p[P_CLIFF_R] * math.sin(b)
        for j in range(spots.shape[0]):
            if spots[j, 3] == 0.0 and math.hypot(sx - spots[j, 0], sy - spots[j, 1]) < spots[j, 2]:
                cliff |= 1 << k
    half = 0.5 * p[P_B]
    for k in range(2):
        side = 1.0 if k == 0 else -1.0  # left wheel at +y, right wheel at -y
        wx = x - side * half * sn
        wy = y + side * half * c
        for j in range(spots.shape[0]):
            if math.hypot(wx - spots[j, 0], wy - spots[j, 1]) < spots[j, 2]:
                drop |= 1 << k
    return cliff, drop


@njit(cache=True)
def advance(s, p, mode, cmd_r, cmd_l, steps_h, noise, segments, circles, spots, out_pose, out_flags):
    """Advance the robot over ``len(steps_h)`` physics steps of the given durations (s).

    ``s`` is the state vector (modified in place), ``p`` the parameters, ``cmd_r``/``cmd_l`` the
    PWM (MODE_PWM) or the wheel speeds in m/s (MODE_DIRECT), ``noise`` (n, 2) standard normals for
    the slip processes. Writes the pose after each step to ``out_pose`` (n, 3) and the new-event
    bits (FLAG_*) to ``out_flags`` (n,); returns the OR of all flags.
    """
    r_robot = p[P_R]
    any_flags = 0
    for k in range(steps_h.shape[0]):
        h = steps_h[k]
        v_batt = s[V_TERM]
        # 1-2. wheel commands -> PWM -> lagged wheel speed and exact travel over the step
        # (the integrator slots as int64, not the constants: one compilation of _wheel_pwm, not two)
        pwm_l = _wheel_pwm(mode, cmd_l, s[VL], np.int64(INT_L), h, s, p)
        pwm_r = _wheel_pwm(mode, cmd_r, s[VR], np.int64(INT_R), h, s, p)
        a = math.exp(-h / p[P_TAU])
        vss_l = _steady_speed(pwm_l, v_batt, p)
        vss_r = _steady_speed(pwm_r, v_batt, p)
        d_l = h * vss_l + (s[VL] - vss_l) * p[P_TAU] * (1.0 - a)
        d_r = h * vss_r + (s[VR] - vss_r) * p[P_TAU] * (1.0 - a)
        s[VL] = vss_l + (s[VL] - vss_l) * a
        s[VR] = vss_r + (s[VR] - vss_r) * a
        s[PWM_L] = pwm_l
        s[PWM_R] = pwm_r
        # 5. encoders: |travel| in the commanded direction, with multiplicative slip
        rho = math.exp(-h / p[P_SLIP_T])
        q = math.sqrt(1.0 - rho * rho) * p[P_SLIP]
        s[SLIP_L] = rho * s[SLIP_L] + q * noise[k, 0]
        s[SLIP_R] = rho * s[SLIP_R] + q * noise[k, 1]
        dir_l = -1.0 if cmd_l < 0.0 else 1.0
        dir_r = -1.0 if cmd_r < 0.0 else 1.0
        s[ENC_L] += dir_l * abs(d_l) * p[P_MPC] * max(0.0, 1.0 + s[SLIP_L])
        s[ENC_R] += dir_r * abs(d_r) * p[P_MPC] * max(0.0, 1.0 + s[SLIP_R])
        # 3. exact arc of the unicycle
        ds = 0.5 * (d_r + d_l)
        dth = (d_r - d_l) / p[P_B]
        th = s[TH]
        if abs(dth) < 1e-12:
            nx = s[X] + ds * math.cos(th + 0.5 * dth)
            ny = s[Y] + ds * math.sin(th + 0.5 * dth)
        else:
            rad = ds / dth
            nx = s[X] + rad * (math.sin(th + dth) - math.sin(th))
            ny = s[Y] - rad * (math.cos(th + dth) - math.cos(th))
        th = math.atan2(math.sin(th + dth), math.cos(th + dth))
        if ds > 0.0:
            s[FWD_M] += ds
        # 4. collisions: push out of penetrations along the contact normal (slide along)
        contact = False
        bearing = 0.0
        for _it in range(4):
            dist, cnx, cny, idx = nearest_obstacle(nx, ny, segments, circles)
            if idx < 0 or dist > r_robot + p[P_CONTACT_TOL]:
                break
            if not contact:
                contact = True
                bearing = math.atan2(-cny, -cnx) - th
                bearing = math.atan2(math.sin(bearing), math.cos(bearing))
            if dist < r_robot:
                nx += cnx * (r_robot - dist)
                ny += cny * (r_robot - dist)
            else:
                break
        flags = 0
        if contact and s[CONTACT] == 0.0:
            flags |= FLAG_COLLISION
            s[COLLISIONS] += 1.0
        s[CONTACT] = 1.0 if contact else 0.0
        if contact:
            s[BEARING] = bearing
        s[X] = nx
        s[Y] = ny
        s[TH] = th
        # 6. cliffs and wheel drops (rising edges are events)
        cliff, drop = _spot_bits(nx, ny, th, spots, p)
        if cliff & ~int(s[CLIFF_BITS]):
            flags |= FLAG_CLIFF
        if drop & ~int(s[DROP_BITS]):
            flags |= FLAG_WHEEL_DROP
        s[CLIFF_BITS] = cliff
        s[DROP_BITS] = drop
        # 7. battery
        s[IM_L] = p[P_IMOT] * abs(pwm_l) / 255.0
        s[IM_R] = p[P_IMOT] * abs(pwm_r) / 255.0
        s[I_TOTAL] = p[P_IIDLE] + s[IM_L] + s[IM_R]
        s[CHARGE_AH] = max(0.0, s[CHARGE_AH] - s[I_TOTAL] * h / 3600.0)
        soc = s[CHARGE_AH] / p[P_CAP_AH]
        v_oc = p[P_VEMPTY] + (p[P_VFULL] - p[P_VEMPTY]) * soc
        s[V_TERM] = v_oc - s[I_TOTAL] * p[P_RINT]
        out_pose[k, 0] = nx
        out_pose[k, 1] = ny
        out_pose[k, 2] = th
        out_flags[k] = flags
        any_flags |= flags
    return any_flags


_LIGHT_BEARINGS_RAD = np.radians(np.array(LIGHT_BUMP_BEARINGS_DEG))


@njit(cache=True)
def _light_bump_kernel(x, y, th, rim, range_m, bearings, segments, circles, out):
    """Light-bump signals: one ray per sensor from its rim point, radially outwards."""
    r = np.empty(1)
    hit = np.empty(1, dtype=np.int64)
    cs = np.empty(1)
    ang = np.empty(1)
    for k in range(bearings.shape[0]):
        b = th + bearings[k]
        ang[0] = b
        cast_rays(x + rim * math.cos(b), y + rim * math.sin(b), ang, segments, circles, range_m, r, hit, cs)
        if hit[0] < 0:
            out[k] = 0
        else:
            q = 1.0 - r[0] / range_m
            out[k] = int(3000.0 * q * q + 0.5)


class Create2Robot:
    """The simulated Create 2 body (implements ``devices.mobile_base.body.Create2Body``).

    Built by ``World``; ``advance(steps_h, rng)`` is the world's physics step. The map arrays
    (``segments``, ``circles``) and ``spots`` are those of ``Scenario``.
    """

    def __init__(
        self,
        config: RobotConfig,
        segments: np.ndarray,
        circles: np.ndarray,
        spots: np.ndarray,
        encoder_slip_sigma: float,
        battery_start_voltage_v: float,
    ) -> None:
        self.config = config
        self._segments = np.ascontiguousarray(segments, dtype=np.float64)
        self._circles = np.ascontiguousarray(circles, dtype=np.float64)
        self._spots = np.ascontiguousarray(spots, dtype=np.float64).reshape(-1, 4)
        slip = config.encoder_slip_sigma
        slip = encoder_slip_sigma if slip is None else slip
        c = config
        self._p = np.array(
            [
                c.radius_m,
                c.wheel_base_m,
                c.counts_per_rev / (math.pi * c.wheel_diameter_m),
                c.max_wheel_speed_mps,
                c.motor_time_constant_s,
                c.motor_deadband_pwm,
                c.nominal_voltage_v,
                c.velocity_kp_pwm_per_mps,
                c.velocity_ki_pwm_per_m,
                slip,
                c.encoder_slip_correlation_s,
                c.battery_capacity_mah / 1000.0,
                c.battery_full_v,
                c.battery_empty_v,
                c.battery_internal_resistance_ohm,
                c.idle_current_a,
                c.motor_current_full_a,
                c.cliff_sensor_radius_m,
                c.contact_tolerance_m,
            ],
            dtype=np.float64,
        )
        assert self._p.shape[0] == N_PARAM
        self._battery_start_v = float(battery_start_voltage_v)
        self.s = np.zeros(N_STATE)
        self._mode = MODE_PWM
        self._cmd_r = 0.0
        self._cmd_l = 0.0
        self._cache: Create2Physical | None = None
        self._light_buf = np.zeros(len(LIGHT_BUMP_BEARINGS_DEG), dtype=np.int64)
        self.reset(0.0, 0.0, 0.0)

    # --- lifecycle -----------------------------------------------------------------------

    def reset(self, x_m: float, y_m: float, theta_rad: float) -> None:
        """Put the robot at rest at a pose, encoders at 0, battery at the start voltage."""
        c = self.config
        self.s[:] = 0.0
        self.s[X], self.s[Y], self.s[TH] = x_m, y_m, theta_rad
        soc = (self._battery_start_v - c.battery_empty_v) / (c.battery_full_v - c.battery_empty_v)
        soc = min(max(soc, 0.0), 1.0)
        self.s[CHARGE_AH] = soc * c.battery_capacity_mah / 1000.0
        self.s[I_TOTAL] = c.idle_current_a
        self.s[V_TERM] = self._battery_start_v - c.idle_current_a * c.battery_internal_resistance_ohm
        self._mode = MODE_PWM
        self._cmd_r = self._cmd_l = 0.0
        self._cache = None

    # --- Create2Body ---------------------------------------------------------------------

    def drive_pwm(self, right_pwm: int, left_pwm: int) -> None:
        """Motor PWM per wheel, -255..255 (clamped here too)."""
        self._mode = MODE_PWM
        self._cmd_r = float(min(max(int(right_pwm), -255), 255))
        self._cmd_l = float(min(max(int(left_pwm), -255), 255))

    def drive_direct(self, right_mmps: int, left_mmps: int) -> None:
        """Wheel speed per wheel, -500..500 mm/s, tracked by the firmware's velocity loop."""
        if self._mode != MODE_DIRECT:
            self.s[INT_L] = self.s[INT_R] = 0.0
        self._mode = MODE_DIRECT
        vmax_mm = self.config.max_wheel_speed_mps * 1000.0
        self._cmd_r = min(max(float(right_mmps), -vmax_mm), vmax_mm) / 1000.0
        self._cmd_l = min(max(float(left_mmps), -vmax_mm), vmax_mm) / 1000.0

    def physical(self) -> Create2Physical:
        """The hardware's readings now (encoder counts unwrapped)."""
        if self._cache is None:
            self._cache = self._make_physical()
        return self._cache

    # --- physics -------------------------------------------------------------------------

    def advance(self, steps_h: np.ndarray, noise: np.ndarray, out_pose: np.ndarray, out_flags: np.ndarray) -> int:
        """Run the physics kernel over steps of durations ``steps_h`` (s); returns the OR of
        the FLAG_* bits raised."""
        self._cache = None
        return advance(
            self.s,
            self._p,
            self._mode,
            self._cmd_r,
            self._cmd_l,
            steps_h,
            noise,
            self._segments,
            self._circles,
            self._spots,
            out_pose,
            out_flags,
        )

    @property
    def pose(self) -> tuple[float, float, float]:
        x, y, th = self.s[:3].tolist()
        return x, y, th

    @property
    def wheel_speeds_mps(self) -> tuple[float, float]:
        """(left, right) true wheel surface speeds."""
        return float(self.s[VL]), float(self.s[VR])

    @property
    def encoder_counts(self) -> tuple[int, int]:
        """(left, right) cumulative counts, unwrapped."""
        return _trunc(self.s[ENC_L]), _trunc(self.s[ENC_R])

    @property
    def collisions(self) -> int:
        return int(self.s[COLLISIONS])

    @property
    def in_contact(self) -> bool:
        return bool(self.s[CONTACT])

    @property
    def voltage_v(self) -> float:
        return float(self.s[V_TERM])

    def _bumps(self) -> tuple[bool, bool]:
        if self.s[CONTACT] == 0.0:
            return False, False
        b = float(self.s[BEARING])
        if abs(b) > math.radians(90.0):
            return False, False  # the bumper covers the front half only
        centre = math.radians(10.0)
        return b > -centre, b < centre

    def _make_physical(self) -> Create2Physical:
        st = self.s.tolist()  # Python floats: much cheaper to convert than numpy scalars
        bump_l, bump_r = self._bumps()
        cliff_bits = int(st[CLIFF_BITS])
        drop_bits = int(st[DROP_BITS])
        cliff_sig = tuple(30 if cliff_bits & (1 << k) else 2800 for k in range(4))
        light_sig = self._light_bump_signals()
        light_bits = 0
        for k, sig in enumerate(light_sig):
            if sig > 100:
                light_bits |= 1 << k
        return Create2Physical(
            bump_left=bump_l,
            bump_right=bump_r,
            wheel_drop_left=bool(drop_bits & 1),
            wheel_drop_right=bool(drop_bits & 2),
            cliff_left=bool(cliff_bits & 1),
            cliff_front_left=bool(cliff_bits & 2),
            cliff_front_right=bool(cliff_bits & 4),
            cliff_right=bool(cliff_bits & 8),
            cliff_signals=cliff_sig,  # type: ignore[arg-type]
            left_encoder_counts=_trunc(st[ENC_L]),
            right_encoder_counts=_trunc(st[ENC_R]),
            voltage_mv=round(st[V_TERM] * 1000.0),
            current_ma=-round(st[I_TOTAL] * 1000.0),
            battery_charge_mah=round(st[CHARGE_AH] * 1000.0),
            battery_capacity_mah=round(self.config.battery_capacity_mah),
            left_motor_current_ma=round(st[IM_L] * 1000.0),
            right_motor_current_ma=round(st[IM_R] * 1000.0),
            light_bumper=light_bits,
            light_bump_signals=light_sig,  # type: ignore[arg-type]
            wall=bool(light_bits & 32),
            wall_signal=light_sig[5],
            stasis=int(st[FWD_M] / 0.02) % 2,
        )

    def _light_bump_signals(self) -> tuple[int, ...]:
        """IR proximity: signal rises from 0 at ``light_bump_range_m`` beyond the rim to ~3000
        at the rim (quadratic in the remaining distance)."""
        x, y, th = self.pose
        _light_bump_kernel(
            x,
            y,
            th,
            self.config.radius_m,
            self.config.light_bump_range_m,
            _LIGHT_BEARINGS_RAD,
            self._segments,
            self._circles,
            self._light_buf,
        )
        return tuple(self._light_buf.tolist())


def _trunc(v: float) -> int:
    return int(math.floor(v)) if v >= 0 else -int(math.floor(-v))
