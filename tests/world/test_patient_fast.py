"""The patient's step with the sway's two products on Python floats gives the bits of 3c207df's step
(copied here as the reference), for every packaged profile, seated and leaning."""

from __future__ import annotations

import math

import numpy as np
import pytest

from pacavatar.world.patient import _NO_OFFSET, Patient, load_profile, profile_names


class OldStepPatient(Patient):
    def _step(self) -> None:
        p = self.params
        dt = self._dt
        self.t_s += dt
        while self._decisions and self._decisions[0][0] <= self.t_s:
            self._intent = self._decisions.popleft()[1]
        fwd, back, left, right = self._rom(self.t_s)
        nx, ny = self._intent.tolist()
        tx = nx * (right if nx >= 0 else left)
        ty = ny * (fwd if ny >= 0 else back)
        tau = p.posture_time_constant_s
        px, py = prev = self._posture.tolist()
        if (p.weak_side == "left" and tx < px) or (p.weak_side == "right" and tx > px):
            tau /= max(0.2, p.weak_side_factor)
        k = 1.0 - math.exp(-dt / tau)
        px += (tx - px) * k
        py += (ty - py) * k
        self._posture = np.array((px, py))
        ts = p.sway_time_constant_s
        a = math.exp(-dt / ts)
        sx, sy = self._sway.tolist()
        nsx, nsy = (p.sway_rms_m * math.sqrt(1 - a * a) * self.rng.standard_normal(2)).tolist()
        self._sway = np.array((a * sx + nsx, a * sy + nsy))
        if p.tremor_amp_m > 0 and p.tremor_freq_hz > 0:
            self._tremor_phase += (
                2 * math.pi * p.tremor_freq_hz * dt
                + math.sqrt(2 * math.pi * p.tremor_bandwidth_hz * dt) * self.rng.standard_normal()
            )
            am = math.exp(-dt / 2.0)
            self._tremor_amp_mod = am * self._tremor_amp_mod + 0.3 * math.sqrt(1 - am * am) * self.rng.standard_normal()
            speed = float(np.hypot(px - prev[0], py - prev[1])) / dt
            move = min(1.0, speed / 0.05)
            if p.tremor_type == "rest":
                mod = 1.0 - 0.6 * move
            else:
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


@pytest.mark.parametrize("profile", profile_names())
def test_patient_counts_and_posture_are_the_old_bits(profile):
    old, new = (cls(load_profile(profile), seed=7) for cls in (OldStepPatient, Patient))
    t = 0.0
    for phase in ("empty", "neutral", "forward", "left", "back", "right", "neutral"):
        for who in (old, new):
            who.instruct(phase)
        for _ in range(60):
            t += 0.01
            a, b = old.counts(t), new.counts(t)
            assert a.tobytes() == b.tobytes(), (profile, phase, t)
        assert old.centre_of_pressure().tobytes() == new.centre_of_pressure().tobytes()
        assert old._sway.tobytes() == new._sway.tobytes()
