"""The simulated patient: a person on the 16-FSR mattress who watches the display and leans.

What it does, at each step, the way a person would:

* **Sees** the camera frame the display shows (the JPEG, decoded), finds the red line in it with
  ``perceive/line.py`` — never the world's ground truth — and **decides** where to go: a pursuit
  point on the line ``lookahead_m`` ahead, the curvature that reaches it, a speed that drops in
  sharp curves, and a search turn toward where the line was last seen if it is lost. By default
  the steering follows the line's bend, its heading and its offset as seen in the image
  (``STEERING = "lateral"``); pure pursuit is the alternative.
* Turns that wish into a **lean** through what they have learned of the interface (equation (1)
  inverted, with a personal ``steering_gain_error``), clipped to their own, possibly asymmetric,
  **range of motion**, which shrinks with **fatigue**.
* **Acts** after a **reaction delay**; the body follows the intended lean with a **posture lag**
  (first order), plus **postural sway** (an Ornstein-Uhlenbeck process) and, for tremor profiles,
  **tremor** in its frequency band (a narrow-band oscillation: random-walk phase, fluctuating
  amplitude; a rest tremor fades during voluntary movement, an action tremor grows with it).
* **Presses** on the 16 sensors: the seat's pressure (two ischial tuberosities and the thighs, as
  Gaussians) integrated over each sensor, through each FSR's divider curve (``c = 4095 F/(F+F½)``,
  ``F½`` varying from sensor to sensor), a zero offset and ADC noise -> raw 12-bit counts.

Profiles (``world/profiles/*.toml``, or any TOML file with the same fields) give each parameter
as a value or a ``[low, high]`` range with its source; ``Patient(profile, seed)`` draws one person.
Everything random comes from one seeded ``numpy.random.Generator``: first who the person is (their
parameters) and the mattress's sensor spreads, then the moment-to-moment noise (tremor phase, sway,
decisions, ADC noise). ``Patient(profile, seed, repeat=k)`` is the same person on the same mattress
coming back for another session: for ``k > 0`` the generator is re-seeded after those draws from
``world/seeds.py``'s ``repeat_sequence(seed, k)``, so the noise is new while who they are stays (``k = 0``
is the first session, byte for byte what ``Patient(profile, seed)`` always gave).
"""

from __future__ import annotations

import dataclasses
import math
import tomllib
from collections import deque
from dataclasses import dataclass
from importlib import resources
from pathlib import Path
from typing import Any

import numpy as np
from numba import njit

from pacavatar.msgs import N_FSR
from pacavatar.perceive.line import LineObservation
from pacavatar.perceive.pressure import MatGeometry, sensor_positions
from pacavatar.world.seeds import check_repeat, repeat_sequence

__all__ = ["PatientProfile", "PatientParams", "Patient", "ProfileError", "load_profile", "profile_names"]

G = 9.81
_NO_OFFSET = np.zeros(2)
_NO_OFFSET.flags.writeable = False


class ProfileError(ValueError):
    """A malformed or out-of-range patient profile; the message names the field."""


Range = tuple[float, float]

# field name -> (low bound, high bound) for validation; every field may be a value or a range.
_NUMERIC_BOUNDS: dict[str, tuple[float, float]] = {
    "weight_kg": (20.0, 200.0),
    "reaction_delay_s": (0.05, 2.0),
    "posture_time_constant_s": (0.02, 3.0),
    "rom_forward_m": (0.005, 0.25),
    "rom_back_m": (0.005, 0.25),
    "rom_left_m": (0.005, 0.25),
    "rom_right_m": (0.005, 0.25),
    "tremor_freq_hz": (0.0, 15.0),
    "tremor_amp_m": (0.0, 0.05),
    "tremor_bandwidth_hz": (0.0, 3.0),
    "sway_rms_m": (0.0, 0.03),
    "sway_time_constant_s": (0.05, 20.0),
    "fatigue_rom_loss_per_min": (0.0, 0.5),
    "fatigue_tremor_gain_per_min": (0.0, 1.0),
    "steering_gain_error": (-0.6, 0.6),
    "cruise_speed_mps": (0.02, 0.5),
    "lookahead_m": (0.15, 1.5),
    "weak_side_factor": (0.05, 1.0),
    "neutral_shift_m": (0.0, 0.08),
}


@dataclass(frozen=True)
class PatientProfile:
    """A named kind of operator, each field a value or a (low, high) range."""

    name: str
    description: str = ""
    weight_kg: Range = (70.0, 70.0)
    reaction_delay_s: Range = (0.25, 0.25)
    posture_time_constant_s: Range = (0.25, 0.25)
    rom_forward_m: Range = (0.1, 0.1)
    rom_back_m: Range = (0.07, 0.07)
    rom_left_m: Range = (0.085, 0.085)
    rom_right_m: Range = (0.085, 0.085)
    tremor_freq_hz: Range = (0.0, 0.0)
    tremor_amp_m: Range = (0.0, 0.0)
    tremor_bandwidth_hz: Range = (0.3, 0.3)
    tremor_type: str = "none"  # none | rest | action
    sway_rms_m: Range = (0.002, 0.002)
    sway_time_constant_s: Range = (1.5, 1.5)
    fatigue_rom_loss_per_min: Range = (0.0, 0.0)
    fatigue_tremor_gain_per_min: Range = (0.0, 0.0)
    steering_gain_error: Range = (0.0, 0.0)
    cruise_speed_mps: Range = (0.13, 0.13)
    lookahead_m: Range = (0.45, 0.45)
    weak_side: str = "none"  # none | left | right
    weak_side_factor: Range = (1.0, 1.0)
    neutral_shift_m: Range = (0.0, 0.0)

    def to_dict(self) -> dict[str, Any]:
        d = dataclasses.asdict(self)
        return {k: (list(v) if isinstance(v, tuple) else v) for k, v in d.items()}


def _parse_profile(data: dict, source: str) -> PatientProfile:
    known = {f.name for f in dataclasses.fields(PatientProfile)}
    for key in data:
        if key not in known:
            raise ProfileError(f"{source}: unknown field {key!r}")
    if "name" not in data or not isinstance(data["name"], str) or not data["name"]:
        raise ProfileError(f"{source}: name must be a non-empty string")
    kw: dict[str, Any] = {"name": data["name"]}
    for key, value in data.items():
        if key == "name":
            continue
        if key == "description":
            if not isinstance(value, str):
                raise ProfileError(f"{source}: description must be a string")
            kw[key] = value
        elif key == "tremor_type":
            if value not in ("none", "rest", "action"):
                raise ProfileError(f"{source}: tremor_type = {value!r} must be one of none, rest, action")
            kw[key] = value
        elif key == "weak_side":
            if value not in ("none", "left", "right"):
                raise ProfileError(f"{source}: weak_side = {value!r} must be one of none, left, right")
            kw[key] = value
        else:
            lo_b, hi_b = _NUMERIC_BOUNDS[key]
            if isinstance(value, bool) or not isinstance(value, (int, float, list)):
                raise ProfileError(f"{source}: {key} must be a number or a [low, high] range, got {value!r}")
            if isinstance(value, list):
                if len(value) != 2 or not all(isinstance(v, (int, float)) and not isinstance(v, bool) for v in value):
                    raise ProfileError(f"{source}: {key} must be a [low, high] pair of numbers, got {value!r}")
                lo, hi = float(value[0]), float(value[1])
                if lo > hi:
                    raise ProfileError(f"{source}: {key} = {value!r} has low > high")
            else:
                lo = hi = float(value)
            if not (lo_b <= lo and hi <= hi_b) or not (math.isfinite(lo) and math.isfinite(hi)):
                raise ProfileError(f"{source}: {key} = {value!r} is out of range {lo_b:g}..{hi_b:g}")
            kw[key] = (lo, hi)
    return PatientProfile(**kw)


def profile_names() -> list[str]:
    return sorted(
        p.name[:-5]
        for p in resources.files("pacavatar.world").joinpath("profiles").iterdir()
        if p.name.endswith(".toml")
    )


def load_profile(name_or_path: str | Path) -> PatientProfile:
    """A packaged profile by name (``healthy``, ``essential_tremor``...) or a TOML file path."""
    s = str(name_or_path)
    if s.endswith(".toml") or "/" in s or Path(s).exists():
        path = Path(s)
        try:
            text = path.read_text(encoding="utf-8")
        except OSError as exc:
            raise ProfileError(f"{path}: cannot read profile ({exc.strerror or exc})") from None
        except UnicodeDecodeError:
            raise ProfileError(f"{path}: not a text (TOML) profile file") from None
        source = str(path)
    else:
        names = profile_names()
        if s not in names:
            raise ProfileError(f"unknown profile {s!r} (known: {', '.join(names)})")
        text = resources.files("pacavatar.world").joinpath("profiles", f"{s}.toml").read_text(encoding="utf-8")
        source = f"{s}.toml"
    try:
        data = tomllib.loads(text)
    except tomllib.TOMLDecodeError as exc:
        raise ProfileError(f"{source}: not valid TOML ({exc})") from None
    return _parse_profile(data, source)


@dataclass(frozen=True)
class PatientParams:
    """One person drawn from a profile."""

    weight_kg: float
    reaction_delay_s: float
    posture_time_constant_s: float
    rom_forward_m: float
    rom_back_m: float
    rom_left_m: float
    rom_right_m: float
    tremor_freq_hz: float
    tremor_amp_m: float
    tremor_bandwidth_hz: float
    tremor_type: str
    tremor_direction_rad: float
    sway_rms_m: float
    sway_time_constant_s: float
    fatigue_rom_loss_per_min: float
    fatigue_tremor_gain_per_min: float
    steering_gain_error: float
    cruise_speed_mps: float
    lookahead_m: float
    weak_side: str
    weak_side_factor: float
    neutral_shift_m: float


@dataclass(frozen=True)
class MattressPhysics:
    """The FSRs and the seat's pressure shape."""

    sensor_area_m2: float = 0.038 * 0.038
    f_half_n: float = 12.0  # force at which an FSR divider reads half scale
    f_half_spread: float = 0.15  # sensor-to-sensor variation (fraction)
    offset_counts: tuple[float, float] = (6.0, 30.0)  # zero reading range
    adc_noise_counts: float = 2.5
    seat_fraction: float = 0.75  # of body weight on the seat (feet carry the rest)
    ischial_half_spacing_m: float = 0.055
    ischial_sigma_m: float = 0.065
    thigh_offset_m: float = 0.13
    thigh_sigma_x_m: float = 0.11
    thigh_sigma_y_m: float = 0.07
    thigh_weight: float = 0.3


class Patient:
    """The simulated operator. Implements ``PressureSource`` (``counts(t_s)``) for the mattress.

    ``see(obs)`` gives it what it just saw on the display (a ``LineObservation``);
    ``instruct(phase)`` tells it what the session asks of it (``empty`` — not yet seated,
    ``neutral``, ``forward``, ``back``, ``left``, ``right`` — the calibration's leans — or
    ``drive``).
    """

    # How a practised operator steers (per metre of lateral offset, per metre-second of its
    # integral, its leak time, and the slowing per unit of curvature): their corrections on top
    # of pure pursuit.
    LATERAL_GAIN = 1.5
    INTEGRAL_GAIN = 0.6
    INTEGRAL_LEAK_S = 4.0
    CURVE_SLOWING = 0.35
    STEERING = "lateral"  # "lateral" (line bend + heading + offset) or "pursuit" (pure pursuit)
    HEADING_GAIN = 10.0  # 1/m per rad
    OFFSET_GAIN = 22.0  # 1/m^2

    def __init__(
        self,
        profile: PatientProfile,
        seed: int = 0,
        repeat: int = 0,
        *,
        speed_per_lean_mps: float = 0.176,
        turn_per_lean_radps: float = 1.2,
        geom: MatGeometry = MatGeometry(),
        physics: MattressPhysics = MattressPhysics(),
        step_s: float = 0.01,
    ) -> None:
        self.profile = profile
        self.rng = np.random.default_rng(np.random.SeedSequence([seed, 0x5A71E]))
        self.params = self._draw(profile)
        self.physics = physics
        self._pos = sensor_positions(geom)
        self._pos_x = np.ascontiguousarray(self._pos[:, 0])
        self._pos_y = np.ascontiguousarray(self._pos[:, 1])
        self._seat_arg = np.empty((3, N_FSR))
        self._seat_physics: MattressPhysics | None = None
        self._seat_k: tuple[Any, ...] = ()
        ph = physics
        self._f_half = ph.f_half_n * (1.0 + ph.f_half_spread * self.rng.uniform(-1, 1, N_FSR))
        self._offset = self.rng.uniform(*ph.offset_counts, N_FSR)
        self.repeat = check_repeat(repeat)
        if self.repeat > 0:  # the same person and mattress, a new session's moment-to-moment noise
            self.rng = np.random.default_rng(repeat_sequence(seed, self.repeat))
        self._force_scale = self.params.weight_kg * G * ph.seat_fraction * ph.sensor_area_m2
        # What the person has learned of the interface (equation (1) as they feel it).
        err = 1.0 + self.params.steering_gain_error
        self._k_v = speed_per_lean_mps * err
        self._k_w = turn_per_lean_radps * err
        self._dt = step_s
        self.t_s = 0.0
        self.phase = "empty"
        # Body state: intended lean (normalised), posture (metres from neutral).
        self._intent = np.zeros(2)
        self._posture = np.zeros(2)
        self._sway = np.zeros(2)
        self._tremor_phase = self.rng.uniform(0, 2 * math.pi)
        self._tremor_amp_mod = 0.0
        self._decisions: deque[tuple[float, np.ndarray]] = deque()
        self._last_side = 1.0
        self._lost_since: float | None = None
        self._last_obs_t: float | None = None
        self._lat_integral = 0.0
        self._dead_zone = 0.0
        self.last_observation: LineObservation | None = None
        self.neutral = np.array(
            [
                self.params.neutral_shift_m
                * (1 if self.params.weak_side == "left" else -1 if self.params.weak_side == "right" else 0),
                0.0,
            ]
        )

    # -- drawing a person --------------------------------------------------------------------------
    def _draw(self, p: PatientProfile) -> PatientParams:
        """One value from each range, in the profile's field order (the tremor's direction right
        after its type), so a seed always gives the same person."""
        kw: dict[str, Any] = {}
        for f in dataclasses.fields(PatientProfile):
            v = getattr(p, f.name)
            if f.name in ("name", "description"):
                continue
            if isinstance(v, tuple):
                kw[f.name] = float(self.rng.uniform(v[0], v[1])) if v[1] > v[0] else float(v[0])
            else:
                kw[f.name] = v
            if f.name == "tremor_type":
                kw["tremor_direction_rad"] = float(self.rng.uniform(0, math.pi))
        return PatientParams(**kw)

    # -- what the session tells it --------------------------------------------------------------
    def instruct(self, phase: str) -> None:
        if phase not in ("empty", "neutral", "forward", "back", "left", "right", "drive"):
            raise ValueError(f"unknown instruction {phase!r}")
        self.phase = phase
        target = {"forward": (0.0, 1.0), "back": (0.0, -1.0), "left": (-1.0, 0.0), "right": (1.0, 0.0)}.get(
            phase, (0.0, 0.0)
        )
        # A calibration instruction is heard and acted on after the reaction delay, like a decision.
        self._decisions.append((self.t_s + self.params.reaction_delay_s, np.asarray(target, dtype=float)))

    def learn_interface(self, dead_zone: float) -> None:
        """What practice teaches the operator about the interface: how far the dead zone reaches."""
        self._dead_zone = float(dead_zone)

    def see(self, obs: LineObservation) -> None:
        """A frame seen on the display: decide, and act on it after the reaction delay."""
        self.last_observation = obs
        if self.phase != "drive":
            return
        v, w = self._decide(obs)
        lean = np.array([-w / self._k_w, v / self._k_v])
        # A practised operator knows small leans fall in the dead zone and leans past it.
        dz = self._dead_zone
        for i in (0, 1):
            if abs(lean[i]) > 0.02:
                lean[i] = math.copysign(dz + (1.0 - dz) * abs(lean[i]), lean[i])
        np.clip(lean, -1.0, 1.0, out=lean)
        self._decisions.append((obs.t_s + self.params.reaction_delay_s, lean))

    def _decide(self, obs: LineObservation) -> tuple[float, float]:
        p = self.params
        if not obs.visible:
            # Line lost: stop and turn toward the side it was last seen on.
            if self._lost_since is None:
                self._lost_since = obs.t_s
            return 0.0, 0.5 * self._last_side
        self._lost_since = None
        target = obs.point_at_distance(p.lookahead_m)
        assert target is not None
        x, y = target
        d2 = max(1e-4, x * x + y * y)
        dt = 0.0 if self._last_obs_t is None else min(0.2, obs.t_s - self._last_obs_t)
        self._last_obs_t = obs.t_s
        lat = obs.lateral_m if math.isfinite(obs.lateral_m) else 0.0
        self._lat_integral = self._lat_integral * math.exp(-dt / self.INTEGRAL_LEAK_S) + lat * dt
        if self.STEERING == "lateral" and math.isfinite(obs.heading_rad):
            # Follow the line's bend, turn toward its direction, and close the offset:
            # kappa = kappa_line + k_h * heading + k_y * lateral (critically damped over ~0.3 m).
            kappa = obs.curvature_1pm + self.HEADING_GAIN * obs.heading_rad + self.OFFSET_GAIN * lat
        else:
            kappa = 2.0 * y / d2  # pure pursuit curvature to the look-ahead point
            kappa += self.LATERAL_GAIN * lat
        # People also correct a standing offset from the line, slowly (a leaky integral).
        kappa += self.INTEGRAL_GAIN * self._lat_integral
        self._last_side = 1.0 if y >= 0 else -1.0
        # Slow down in sharp curves.
        slow = 1.0 / (1.0 + self.CURVE_SLOWING * abs(kappa))
        v = p.cruise_speed_mps * max(0.25, slow)
        if x < 0.15:  # the line is right under the camera's lower edge: creep
            v *= 0.5
        return v, v * kappa

    # -- body dynamics ----------------------------------------------------------------------------
    def _rom(self, t_s: float) -> tuple[float, float, float, float]:
        p = self.params
        f = math.exp(-p.fatigue_rom_loss_per_min * t_s / 60.0)
        r, l = p.rom_right_m * f, p.rom_left_m * f
        if p.weak_side == "left":
            l *= p.weak_side_factor
        elif p.weak_side == "right":
            r *= p.weak_side_factor
        return p.rom_forward_m * f, p.rom_back_m * f, l, r

    def _step(self) -> None:
        # (scalar float arithmetic in the order the vector form had: the same bits, a third of the time)
        p = self.params
        dt = self._dt
        self.t_s += dt
        while self._decisions and self._decisions[0][0] <= self.t_s:
            self._intent = self._decisions.popleft()[1]
        fwd, back, left, right = self._rom(self.t_s)
        nx, ny = self._intent.tolist()
        tx = nx * (right if nx >= 0 else left)
        ty = ny * (fwd if ny >= 0 else back)
        # Posture lag (first order); toward the weak side it is slower too.
        tau = p.posture_time_constant_s
        px, py = prev = self._posture.tolist()
        if (p.weak_side == "left" and tx < px) or (p.weak_side == "right" and tx > px):
            tau /= max(0.2, p.weak_side_factor)
        k = 1.0 - math.exp(-dt / tau)
        px += (tx - px) * k
        py += (ty - py) * k
        self._posture = np.array((px, py))
        # Postural sway: Ornstein-Uhlenbeck with stationary RMS sway_rms_m per axis.
        ts = p.sway_time_constant_s
        a = math.exp(-dt / ts)
        sx, sy = self._sway.tolist()
        # (the scale times each of the two normals, on Python floats: the same two products as the array's)
        scale = p.sway_rms_m * math.sqrt(1 - a * a)
        z0, z1 = self.rng.standard_normal(2).tolist()
        nsx, nsy = scale * z0, scale * z1
        self._sway = np.array((a * sx + nsx, a * sy + nsy))
        # Tremor: narrow-band oscillation in its frequency band.
        if p.tremor_amp_m > 0 and p.tremor_freq_hz > 0:
            self._tremor_phase += (
                2 * math.pi * p.tremor_freq_hz * dt
                + math.sqrt(2 * math.pi * p.tremor_bandwidth_hz * dt) * self.rng.standard_normal()
            )
            am = math.exp(-dt / 2.0)
            self._tremor_amp_mod = am * self._tremor_amp_mod + 0.3 * math.sqrt(1 - am * am) * self.rng.standard_normal()
            speed = float(np.hypot(px - prev[0], py - prev[1])) / dt  # voluntary movement, m/s
            move = min(1.0, speed / 0.05)
            if p.tremor_type == "rest":
                mod = 1.0 - 0.6 * move
            else:  # action tremor grows with posture holding and movement
                lean_frac = min(1.0, float(np.hypot(nx, ny)))
                mod = 0.6 + 0.4 * max(move, lean_frac)
            amp = (
                p.tremor_amp_m
                * (1 + p.fatigue_tremor_gain_per_min * self.t_s / 60.0)
                * max(0.0, 1 + self._tremor_amp_mod)
                * mod
            )
            s = amp * math.sin(self._tremor_phase)
            th = p.tremor_direction_rad
            self._tremor_offset = np.array([s * math.cos(th), s * math.sin(th)])
        else:
            self._tremor_offset = _NO_OFFSET

    def advance_to(self, t_s: float) -> None:
        while self.t_s + 1e-12 < t_s:
            self._step()

    def centre_of_pressure(self) -> np.ndarray:
        """Where the seat's pressure is centred now (metres, mattress frame)."""
        return self.neutral + self._posture + self._sway + getattr(self, "_tremor_offset", _NO_OFFSET)

    # -- the mattress -----------------------------------------------------------------------------
    def counts(self, t_s: float) -> np.ndarray:
        """PressureSource: the 16 raw counts the FSRs read at ``t_s``."""
        self.advance_to(t_s)
        ph = self.physics
        noise = self.rng.normal(0.0, ph.adc_noise_counts, N_FSR)
        out = np.empty(N_FSR, dtype=np.uint16)
        if self.phase == "empty":
            _counts_out(self._offset + noise, out)
            return out
        if self._seat_physics is not ph:  # constants of the seat model (the physics may be replaced)
            s = ph.ischial_sigma_m
            sx, sy = ph.thigh_sigma_x_m, ph.thigh_sigma_y_m
            self._seat_k = (
                (ph.ischial_half_spacing_m, -1.0 / (2 * s * s), 2 * sx * sx, 2 * sy * sy, ph.thigh_offset_m),
                (2 * math.pi * s * s, 2 * math.pi * sx * sy, (1 - ph.thigh_weight) * 0.5, ph.thigh_weight),
            )
            self._seat_physics = ph
        (hs, k_i, two_sx2, two_sy2, t_off), (norm_i, norm_t, w_i, w_t) = self._seat_k
        # the centre of pressure (centre_of_pressure()'s sum, on floats in its order)
        (nx, ny), (px, py), (sx_, sy_), (tx, ty) = (
            self.neutral.tolist(),
            self._posture.tolist(),
            self._sway.tolist(),
            getattr(self, "_tremor_offset", _NO_OFFSET).tolist(),
        )
        arg = self._seat_arg
        _seat_exponents(
            self._pos_x, self._pos_y, nx + px + sx_ + tx, ny + py + sy_ + ty, hs, k_i, two_sx2, two_sy2, t_off, arg
        )
        np.exp(arg, out=arg)  # (numpy's exp, as ever: the same bits on every machine numpy gives them)
        _seat_counts(arg, norm_i, norm_t, w_i, w_t, self._force_scale, self._f_half, self._offset, noise, out)
        return out


# The seat's pressure in two numba kernels around one np.exp: every operation is the one of the
# plain numpy formula, in its order, with no fast-math (IEEE results identical to numpy's):
#   dx = x - cx, dy = y - cy; isch = (exp(k_i ((dx - hs)^2 + dy^2)) + exp(k_i ((dx + hs)^2 + dy^2))) / (2 pi s^2)
#   thigh = exp(-dx^2 / (2 sx^2) - (dy - t_off)^2 / (2 sy^2)) / (2 pi sx sy)
#   force = scale ((1 - w_t) 0.5 isch + w_t thigh); c = 4095 force / (force + F_half) + offset + noise
@njit(cache=True)
def _seat_exponents(pos_x, pos_y, cx, cy, hs, k_i, two_sx2, two_sy2, t_off, arg):  # pragma: no cover - numba
    for i in range(pos_x.shape[0]):
        dx = pos_x[i] - cx
        dy = pos_y[i] - cy
        dy2 = dy * dy
        a = dx - hs
        b = dx + hs
        arg[0, i] = k_i * (a * a + dy2)
        arg[1, i] = k_i * (b * b + dy2)
        ty = dy - t_off
        arg[2, i] = -(dx * dx) / two_sx2 - (ty * ty) / two_sy2


@njit(cache=True)
def _seat_counts(e, norm_i, norm_t, w_i, w_t, force_scale, f_half, offset, noise, out):  # pragma: no cover - numba
    for i in range(out.shape[0]):
        isch = (e[0, i] + e[1, i]) / norm_i
        thigh = e[2, i] / norm_t
        force = force_scale * (w_i * isch + w_t * thigh)
        c = 4095.0 * force / (force + f_half[i]) + offset[i] + noise[i]
        out[i] = np.uint16(min(max(np.rint(c), 0.0), 4095.0))


@njit(cache=True)
def _counts_out(c, out):  # pragma: no cover - numba
    """np.clip(np.rint(c), 0, 4095).astype(np.uint16)"""
    for i in range(out.shape[0]):
        out[i] = np.uint16(min(max(np.rint(c[i]), 0.0), 4095.0))
