"""Ability estimates of one session, each with a 95 % confidence interval.

Everything here is computed from what the mattress measured (the centre of gravity, CoG, of the
16 FSR loads, metres, x to the operator's right, y forward) and from the calibration's cue times
(the ``operator.phase`` events: the display tells the operator "lean forward", "lean back"...).
It never looks at the simulated patient's parameters; ``validate.py`` compares against those.

Estimators (``docs/assessment.md`` has the definitions and the validation):

* **Reaction time and range of motion** from the calibration's cued leans, which the session
  already runs (no extra step): for each cue (forward, back, left, right, back to neutral) the CoG
  along the cued axis is fitted by a dead time then a first-order approach,
  ``x(t) = c`` before ``t_cue + d``, ``c + A (1 - exp(-(t - t_cue - d) / tau))`` after
  (least squares; ``c`` and ``A`` linear, ``d`` and ``tau`` on a grid), from the cue until the
  operator reacts to what is asked next (the lean is held until then: the next movement's fitted
  dead time after the phase's end, less 50 ms). ``d`` is the reaction
  time (cue to movement onset), ``c + A`` the position reached (or, when the approach is not over
  three time constants before the window ends, the fit at its end); the range of motion in a direction
  is the reached position minus the neutral posture (the mean CoG of the neutral phase). CIs:
  a moving-block bootstrap of each fit's residuals (and, for the reaction time, over the cues);
  for the range, plus the sway's offset of both positions (parametric, from the measured sway).
* **Tremor** (the test is ``record/tremor.py``'s, which the session report uses too): Welch-like
  averaged periodograms of the CoG (per axis, 2.56 s Hann windows, linear detrend) over the neutral
  phase and the driving, i.e. over the voluntary-movement spectrum. Background: a quadratic in
  log-power vs log-frequency fitted over 1.5-25 Hz by iteratively excluding bins that lie above it
  (a 1/f-like aperiodic spectrum). **Test**: a tremor is reported only when, in 3-12 Hz, the
  summed-axis power at a bin exceeds the background by a ratio above both ``chi2.ppf(1 - 0.01 /
  n_bins, 2K) / 2K`` (the periodogram average of ``K`` windows is a chi-square variable with ``2K``
  degrees of freedom under "no peak"; Bonferroni over the band's bins) and a minimum effect of 4x (6
  dB), and is the band's local maximum. Frequency: the excess-power centroid within +-0.6 Hz of the
  peak. Amplitude: ``sqrt(2 * excess power within +-1 Hz)`` per axis, the peak amplitude of the
  equivalent sinusoid, combined over the axes as ``sqrt(ax^2 + ay^2)``. CIs: bootstrap over windows.
* **Postural sway**: the per-axis RMS of the CoG about its mean in the neutral phase (all but its
  first 0.5 s), low-passed below 2 Hz so a tremor does not count as sway; CI by a
  block bootstrap.
* **Steering consistency**: a growing neural gas (the same action GNG the cognitive platform
  uses) fitted on the first half of the driving leans ``(nx, ny)``; consistency is
  ``1 - RMS quantisation error / RMS spread`` of the second half (1: the later leans are the
  repertoire learnt earlier; 0: no better than their mean). CI by bootstrap over windows.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field
from typing import Any

import numpy as np

from pacavatar.record.tremor import TremorResult, phase_span, phases_from_events, seated, tremor_test

__all__ = ["ESTIMATE_KEYS", "UNITS", "Estimate", "SessionData", "TremorResult", "assess"]

# The keys of ``assess --json`` (issue 12), then the extra ones stored beside them.
ESTIMATE_KEYS = (
    "tremor_hz",
    "tremor_amplitude_m",
    "rom_forward_m",
    "rom_back_m",
    "rom_left_m",
    "rom_right_m",
    "sway_rms_m",
    "reaction_time_s",
)
EXTRA_KEYS = ("tremor_amplitude_x_m", "tremor_amplitude_y_m", "movement_time_constant_s", "steering_consistency")
UNITS = {
    "tremor_hz": "Hz",
    "tremor_amplitude_m": "m",
    "tremor_amplitude_x_m": "m",
    "tremor_amplitude_y_m": "m",
    "rom_forward_m": "m",
    "rom_back_m": "m",
    "rom_left_m": "m",
    "rom_right_m": "m",
    "sway_rms_m": "m",
    "reaction_time_s": "s",
    "movement_time_constant_s": "s",
    "steering_consistency": "1",
}
CUE_AXIS = {"forward": (1, +1.0), "back": (1, -1.0), "left": (0, -1.0), "right": (0, +1.0)}
N_BOOT = 200


@dataclass(frozen=True)
class Estimate:
    """One estimate: a value (None when it cannot be estimated), its 95 % CI and unit; ``note``
    says why a value is missing ("no tremor")."""

    value: float | None
    ci95: tuple[float | None, float | None]
    unit: str
    note: str = ""

    def as_dict(self) -> dict[str, Any]:
        d: dict[str, Any] = {"value": _r(self.value), "ci95": [_r(self.ci95[0]), _r(self.ci95[1])], "unit": self.unit}
        if self.note:
            d["note"] = self.note
        return d

    @staticmethod
    def from_dict(d: dict[str, Any]) -> Estimate:
        lo, hi = d.get("ci95") or (None, None)
        return Estimate(d.get("value"), (lo, hi), d.get("unit", ""), d.get("note", ""))


def _r(v: float | None) -> float | None:
    if v is None or not math.isfinite(v):
        return None
    return float(f"{v:.6g}")


def _missing(key: str, note: str) -> Estimate:
    return Estimate(None, (None, None), UNITS[key], note)


def _ci(samples: np.ndarray) -> tuple[float | None, float | None]:
    s = np.asarray(samples, dtype=float)
    s = s[np.isfinite(s)]
    if len(s) < 10:
        return None, None
    lo, hi = np.percentile(s, [2.5, 97.5])
    return float(lo), float(hi)


@dataclass
class SessionData:
    """What the estimators need of a session: the CoG stream and the phase cues."""

    cog: np.ndarray  # (n, 6): t, x, y, nx, ny, valid
    phases: list[tuple[float, str, float]]  # (t_s, phase, duration_s) from operator.phase events
    mat_rate_hz: float = 100.0
    end_s: float = field(default=math.nan)
    calibration: dict[str, Any] = field(default_factory=dict)  # the operator.calibrated event's data

    @staticmethod
    def from_metrics(metrics: Any, mat_rate_hz: float = 100.0) -> SessionData:
        phases = phases_from_events(metrics.events)
        cal = [dict(e.data or {}) for e in metrics.events if e.kind == "operator.calibrated"]
        return SessionData(
            cog=metrics.cog_array(), phases=phases, mat_rate_hz=mat_rate_hz, calibration=cal[-1] if cal else {}
        )

    @staticmethod
    def from_mcap(path: Any, mat_rate_hz: float = 100.0) -> SessionData:
        from pacavatar.bus import keys
        from pacavatar.record.reader import read_messages

        cog: list[tuple[float, ...]] = []
        cues: list[Any] = []
        cal: dict[str, Any] = {}
        for topic, msg in read_messages(path, topics=[keys.OPERATOR_COG, keys.EVENTS]):
            if topic == keys.OPERATOR_COG:
                cog.append((msg.t_s, msg.x_m, msg.y_m, msg.nx, msg.ny, float(msg.valid)))
            elif getattr(msg, "kind", "") == "operator.phase":
                cues.append(msg)
            elif getattr(msg, "kind", "") == "operator.calibrated":
                cal = dict(msg.data or {})
        return SessionData(
            cog=np.asarray(cog, dtype=float).reshape(-1, 6),
            phases=phases_from_events(cues),
            mat_rate_hz=mat_rate_hz,
            calibration=cal,
        )

    def end(self) -> float:
        if math.isfinite(self.end_s):
            return self.end_s
        return float(self.cog[-1, 0]) if len(self.cog) else 0.0

    def phase_span(self, name: str) -> tuple[float, float] | None:
        return phase_span(self.phases, name, self.end())

    def seated(self, t0: float, t1: float) -> np.ndarray:
        return seated(self.cog, t0, t1)

    def tremor(self, rng: np.random.Generator | None = None) -> TremorResult | None:
        """The tremor test (``record/tremor.py``) on this session."""
        return tremor_test(self.cog, self.phases, self.mat_rate_hz, self.end(), rng, N_BOOT)


# -- cued responses: reaction time and range of motion ----------------------------------------------
_D_GRID = np.arange(0.04, 1.2001, 0.02)  # coarse; refined to 1 ms around the optimum
_TAU_GRID = np.geomspace(0.03, 2.0, 24)


def _step_fit_many(t: np.ndarray, X: np.ndarray, d_grid: np.ndarray, tau_grid: np.ndarray) -> np.ndarray:
    """Least-squares dead time + first-order approach for each row of ``X`` (same times ``t``);
    (rows, 4): d, tau, c, A. The basis depends only on ``t`` and the grid, so it is built once and
    every row (a bootstrap replicate) costs one matrix product."""
    dd, tt = np.meshgrid(d_grid, tau_grid, indexing="ij")
    dd, tt = dd.ravel(), tt.ravel()
    s = t[None, :] - dd[:, None]
    g = np.where(s > 0, 1.0 - np.exp(-np.maximum(s, 0.0) / tt[:, None]), 0.0)  # (m, n)
    n = len(t)
    sg, sgg = g.sum(1), (g * g).sum(1)
    det = n * sgg - sg * sg
    det = np.where(np.abs(det) < 1e-12, np.nan, det)
    X = np.atleast_2d(X)
    sx = X.sum(1)  # (r,)
    sxx = (X * X).sum(1)
    sgx = g @ X.T  # (m, r)
    a = (n * sgx - sg[:, None] * sx[None, :]) / det[:, None]
    c = (sx[None, :] - a * sg[:, None]) / n
    sse = sxx[None, :] - 2 * c * sx[None, :] - 2 * a * sgx + n * c * c + 2 * c * a * sg[:, None] + a * a * sgg[:, None]
    sse = np.where(np.isfinite(sse), sse, np.inf)
    i = np.argmin(sse, axis=0)
    r = np.arange(X.shape[0])
    return np.column_stack([dd[i], tt[i], c[i, r], a[i, r]])


def _step_fit(
    t: np.ndarray, x: np.ndarray, d_grid: np.ndarray, tau_grid: np.ndarray
) -> tuple[float, float, float, float]:
    """Least-squares dead time + first-order approach of one trace; (d, tau, c, A)."""
    d, tau, c, a = _step_fit_many(t, x[None, :], d_grid, tau_grid)[0]
    return float(d), float(tau), float(c), float(a)


def _model(t: np.ndarray, d: float, tau: float, c: float, a: float) -> np.ndarray:
    s = t - d
    return c + a * np.where(s > 0, 1.0 - np.exp(-np.maximum(s, 0.0) / tau), 0.0)


def _block_resample(r: np.ndarray, block: int, rng: np.random.Generator) -> np.ndarray:
    """A circular moving-block bootstrap resample of ``r`` (along its first axis)."""
    n = len(r)
    nb = math.ceil(n / block)
    starts = rng.integers(0, n, nb)
    idx = (starts[:, None] + np.arange(block)[None, :]).ravel()[:n] % n
    return r[idx]


@dataclass
class CueFit:
    phase: str
    t_cue: float  # when the cue was shown (s)
    d_s: float
    tau_s: float
    reached: float  # CoG along the cued axis where the movement goes (c + A), m
    boot_d: np.ndarray
    boot_reached: np.ndarray
    completed: bool = True  # False: still approaching at the phase's end (reached = the fit there)


_COMPLETED_AFTER_TAU = 3.0
"""The asymptote is the range only when the approach is essentially over within the phase (this
many time constants after the onset); otherwise extrapolating it would guess, so the range is
where the fit is at the phase's end (what was reached), flagged."""


REACTION_MARGIN_S = 0.05
"""How much before the fitted onset of the next movement a lean's fit window stops (the onset is
fitted to 1 ms, but the 100 Hz samples and the sway blur it by a few tens of ms)."""


def _held_after_cue(data: SessionData) -> dict[float, float]:
    """For each cued lean (keyed by its cue time): how long after the lean's phase ends the
    posture still heads for the lean. The operator keeps the lean until they react to what is
    asked next (the next cue, or neutral when the last lean's phase is over and the script settles),
    its dead time later: fitted on the next movement along the lean's axis, less a margin. A slow
    side needs that data: its approach is still going on when the phase ends."""
    out: dict[float, float] = {}
    for i, (t_cue, phase, dur) in enumerate(data.phases[:-1]):
        if phase not in CUE_AXIS:
            continue
        t_next, _nxt, ndur = data.phases[i + 1]
        t_end = min(t_next, t_cue + dur) if math.isfinite(dur) else t_next
        if t_end < t_next:  # the settling after the last lean: neutral is asked at the phase's end
            t_stop = t_next
        else:
            t_stop = t_next + (ndur if math.isfinite(ndur) else 3.0)
            if i + 2 < len(data.phases):
                t_stop = min(t_stop, data.phases[i + 2][0])
        S = data.seated(t_end - 0.3, t_stop)
        if len(S) < 20:
            continue
        d = _step_fit(S[:, 0] - t_end, S[:, 1 + CUE_AXIS[phase][0]], _D_GRID, _TAU_GRID)[0]
        if math.isfinite(d):
            out[t_cue] = max(0.0, d - REACTION_MARGIN_S)
    return out


def _fit_cues(data: SessionData, rng: np.random.Generator) -> list[CueFit]:
    fits: list[CueFit] = []
    block = max(3, int(0.3 * data.mat_rate_hz))
    held = _held_after_cue(data)
    for i, (t_cue, phase, dur) in enumerate(data.phases):
        if phase not in CUE_AXIS:
            continue
        axis = CUE_AXIS[phase][0]
        # The phase ends at its duration (the session asks for neutral right after the last lean),
        # but the lean is held until the operator reacts to the next cue.
        t_next = data.phases[i + 1][0] if i + 1 < len(data.phases) else math.inf
        t_end = min(t_next, t_cue + dur) if math.isfinite(dur) else t_next
        S = data.seated(t_cue - 0.3, t_end + held.get(t_cue, 0.0))
        if len(S) < 20:
            continue
        t = S[:, 0] - t_cue
        x = S[:, 1 + axis]
        d, tau, c, a = _step_fit(t, x, _D_GRID, _TAU_GRID)
        # refine to 1 ms around the coarse optimum
        d, tau, c, a = _step_fit(
            t, x, np.arange(max(0.0, d - 0.025), d + 0.0251, 0.001), tau * np.geomspace(1 / 1.33, 1.33, 11)
        )
        fitted = _model(t, d, tau, c, a)
        resid = x - fitted
        t_len = float(t[-1])
        completed = tau <= (t_len - d) / _COMPLETED_AFTER_TAU
        dg = np.arange(max(0.0, d - 0.06), d + 0.0601, 0.002)
        tg = tau * np.geomspace(1 / 1.6, 1.6, 9)  # odd and symmetric: tau itself is on it
        Xb = np.stack([fitted + _block_resample(resid, block, rng) for _ in range(N_BOOT // 2)])
        fb = _step_fit_many(t, Xb, dg, tg)
        bd = fb[:, 0]
        if completed:
            br = fb[:, 2] + fb[:, 3]
        else:
            br = np.array([_model(np.array([t_len]), *row)[0] for row in fb])
        reached = c + a if completed else float(_model(np.array([t_len]), d, tau, c, a)[0])
        fits.append(CueFit(phase, t_cue, d, tau, reached, bd, br, completed))
    return fits


# Where each cue puts the posture on each axis (x, y); the session asks for neutral once the last
# lean is over (its settle step), until driving.
_CUE_TARGET = {
    "neutral": (0, 0),
    "settle": (0, 0),
    "forward": (0, 1),
    "back": (0, -1),
    "left": (-1, 0),
    "right": (1, 0),
}
_SETTLED_AFTER_TAU = 3.0  # a movement on an axis is over (95 %) three time constants after its onset
STRICT_NEUTRAL = True
"""The neutral reference of an axis: only the stretches at neutral on both axes (False: also the
leans along the other axis, the reference before the lateral crosstalk was found; tests compare)."""


def _neutral_stretches(data: SessionData, fits: list[CueFit], axis: int) -> list[np.ndarray]:
    """The CoG on ``axis`` over every stretch of the calibration in which the cue holds the
    posture at neutral: each neutral phase (the first but its first 0.5 s), the settling after the
    last lean, each from where the movement out of the lean before has ended (the lean's dead time
    plus three of its time constants); one array per stretch.

    Only stretches at neutral on both axes: the mattress is not separable, a full lean along one
    axis moves the measured centre along the other too (by 1-4 mm for a lateral lean on the
    simulated seat), which biased the forward range low and the backward one high while the leans
    along the other axis counted as neutral on this one."""
    by_cue = {cf.t_cue: cf for cf in fits}
    stretches: list[np.ndarray] = []
    prev: tuple[float, str] | None = None
    for i, (t_cue, phase, dur) in enumerate(data.phases):
        if phase not in _CUE_TARGET:
            continue
        t_next = data.phases[i + 1][0] if i + 1 < len(data.phases) else data.end()
        t_end = min(t_next, t_cue + dur) if math.isfinite(dur) else t_next
        target = _CUE_TARGET[phase]

        def settled(t0: float, lean: tuple[float, str] | None, t_stop: float) -> float:
            """When the movement out of ``lean`` (toward neutral from ``t0``) is over."""
            if lean is None or not _off_neutral(_CUE_TARGET[lean[1]], axis):
                return t0
            return t0 + _return_time(data, lean, by_cue.get(lean[0]), t0, t_stop)

        windows = []
        if not _off_neutral(target, axis):
            start = t_cue + 0.5 if prev is None else settled(t_cue, prev, t_end)
            windows.append((start, t_end))
        elif t_end < t_next:  # a gap after a lean (the timed script's settling): back to neutral
            windows.append((settled(t_end, (t_cue, phase), t_next), t_next))
        for w0, w1 in windows:
            S = data.seated(w0, w1)
            if len(S) >= 10:
                stretches.append(S[:, 1 + axis])
        prev = (t_cue, phase)
    return stretches


def _return_time(data: SessionData, lean: tuple[float, str], fit: CueFit | None, t0: float, t_stop: float) -> float:
    """How long after ``t0`` (the cue back to neutral) the movement out of ``lean`` is over: its
    dead time plus three time constants, fitted on the return itself along the lean's axis (a
    return can be slower than the lean: toward a hemiparetic side), else the lean's own fit."""
    fallback = (fit.d_s if fit is not None else 0.3) + _SETTLED_AFTER_TAU * (fit.tau_s if fit is not None else 0.5)
    axis, sign = CUE_AXIS[lean[1]]
    S = data.seated(t0 - 0.3, t_stop)
    if len(S) < 20:
        return fallback
    d, tau, _c, a = _step_fit(S[:, 0] - t0, S[:, 1 + axis], _D_GRID, _TAU_GRID)
    if not (sign * a < 0 and math.isfinite(d) and math.isfinite(tau)):
        return fallback  # no movement back toward neutral seen
    return d + _SETTLED_AFTER_TAU * tau


def _off_neutral(target: tuple[int, int], axis: int) -> bool:
    """Whether a cue's target is away from neutral, for the reference on ``axis``."""
    return target != (0, 0) if STRICT_NEUTRAL else target[axis] != 0


# -- sway, steering consistency -----------------------------------------------------------------------
def _sway(data: SessionData, rng: np.random.Generator) -> Estimate:
    from scipy.signal import butter, sosfiltfilt

    sp = data.phase_span("neutral")
    if sp is None:
        return _missing("sway_rms_m", "no neutral phase")
    # Nobody moves in the neutral phase (seated from its start): all of it but the first 0.5 s.
    S = data.seated(sp[0] + 0.5, sp[1])
    if len(S) < 50:
        return _missing("sway_rms_m", "too short a neutral phase")
    sos = butter(2, 2.0, fs=data.mat_rate_hz, output="sos")
    xy = sosfiltfilt(sos, S[:, 1:3], axis=0)
    dev = xy - xy.mean(0)
    val = float(np.sqrt(np.mean(dev**2)))
    block = max(5, int(0.5 * data.mat_rate_hz))
    boot = np.array([math.sqrt(np.mean(_block_resample(dev, block, rng) ** 2)) for _ in range(N_BOOT)])
    return Estimate(val, _ci(boot), "m")


def _steering_consistency(data: SessionData, rng: np.random.Generator) -> Estimate:
    sp = data.phase_span("drive")
    if sp is None:
        return _missing("steering_consistency", "no driving")
    S = data.seated(sp[0] + 2.0, sp[1])
    if len(S) < 400:
        return _missing("steering_consistency", "too little driving")
    from pacavatar.learn.gng import GNGConfig, GrowingNeuralGas

    L = S[:, 3:5]
    half = len(L) // 2
    gng = GrowingNeuralGas(GNGConfig.fritzke(max_nodes=20, lambda_steps=50), seed=0)
    gng.fit(L[:half], epochs=3)
    test = L[half:]
    _, dist = gng.nearest(test, k=1)
    q2 = np.asarray(dist, dtype=float).reshape(len(test), -1)[:, 0] ** 2
    s2 = np.sum((test - test.mean(0)) ** 2, axis=1)
    val = 1.0 - math.sqrt(q2.mean() / max(s2.mean(), 1e-12))
    block = max(5, int(1.0 * data.mat_rate_hz))
    nb = len(test) // block
    if nb < 3:
        return Estimate(val, (None, None), "1")
    qb, sb = q2[: nb * block].reshape(nb, block).mean(1), s2[: nb * block].reshape(nb, block).mean(1)
    boot = []
    for _ in range(N_BOOT):
        i = rng.integers(0, nb, nb)
        boot.append(1.0 - math.sqrt(qb[i].mean() / max(sb[i].mean(), 1e-12)))
    return Estimate(val, _ci(np.asarray(boot)), "1")


# -- range of motion --------------------------------------------------------------------------------
def _ranges(
    data: SessionData, fits: list[CueFit], neutral: np.ndarray | None, sway: Estimate, rng: np.random.Generator
) -> dict[str, Estimate]:
    """The range of motion in each direction: the mean over the lean's holds of the position
    reached, minus the neutral posture (the mean over the neutral stretches, ``_neutral_stretches``).

    CI: each hold's residual bootstrap (averaged over the holds), plus what a residual bootstrap
    cannot see, the slow postural sway: every hold and every neutral stretch is one moment of it,
    offset by about its RMS. The holds' offset is taken as the larger of the measured sway and the
    spread between the holds of a lean (pooled over the directions held more than once), over
    sqrt(holds); the neutral reference's as the measured sway over sqrt(neutral stretches)."""
    out: dict[str, Estimate] = {}
    keys = {"forward": "rom_forward_m", "back": "rom_back_m", "left": "rom_left_m", "right": "rom_right_m"}
    if neutral is None:
        return {k: _missing(k, "no cued lean") for k in keys.values()}
    sway_sd = float(sway.value) if sway.value is not None else 0.0
    holds = {p: [cf for cf in fits if cf.phase == p] for p in keys}
    ss, df = 0.0, 0
    for hs in holds.values():
        if len(hs) >= 2:
            r = np.array([cf.reached for cf in hs])
            ss += float(np.sum((r - r.mean()) ** 2))
            df += len(hs) - 1
    hold_sd = max(sway_sd, math.sqrt(ss / df) if df else 0.0)
    refs: list[tuple[float, int]] = []
    for ax in (0, 1):
        st = _neutral_stretches(data, fits, ax)
        refs.append((float(np.mean(np.concatenate(st))), len(st)) if st else (float(neutral[ax]), 1))
    for phase, key in keys.items():
        hs = holds[phase]
        if not hs:
            out[key] = _missing(key, "no cued lean")
            continue
        axis, sign = CUE_AXIS[phase]
        ref, n_ref = refs[axis]
        reached = float(np.mean([cf.reached for cf in hs]))
        n = min(len(cf.boot_reached) for cf in hs)
        boot_reached = np.mean([cf.boot_reached[:n] for cf in hs], axis=0)
        sd = math.sqrt(hold_sd**2 / len(hs) + sway_sd**2 / n_ref)
        boot = sign * (boot_reached - ref) + rng.normal(0.0, sd, n)
        still = [cf for cf in hs if not cf.completed]
        note = (
            f"still moving at the end of {len(still)} of {len(hs)} hold(s): the position reached, not the asymptote"
            if still
            else ""
        )
        out[key] = Estimate(sign * (reached - ref), _ci(boot), "m", note)
    return out


# -- all of it ----------------------------------------------------------------------------------------
def assess(data: SessionData, settle_fraction: float = 0.45, seed: int = 0) -> dict[str, Estimate]:
    """Every estimate of one session (keys: ``ESTIMATE_KEYS`` + ``EXTRA_KEYS``)."""
    rng = np.random.default_rng(np.random.SeedSequence([seed, 0xA55E55]))
    est: dict[str, Estimate] = {}
    # Neutral posture: the mean CoG over the neutral phase (all of it but its first 0.5 s: nobody
    # moves in it), the same window as the sway.
    sp = data.phase_span("neutral")
    neutral = None
    sway = _sway(data, rng)
    if sp is not None:
        S = data.seated(sp[0] + 0.5, sp[1])
        if len(S) >= 20:
            neutral = np.mean(S[:, 1:3], axis=0)
    fits = _fit_cues(data, rng) if neutral is not None else []
    est.update(_ranges(data, fits, neutral, sway, rng))
    if fits:
        d = np.array([cf.d_s for cf in fits])
        B = np.stack([cf.boot_d for cf in fits])  # (cues, boot)
        nb = B.shape[1]
        pick = rng.integers(0, len(fits), (nb, len(fits)))
        boot = B[pick, np.arange(nb)[:, None]].mean(1)
        est["reaction_time_s"] = Estimate(float(np.mean(d)), _ci(boot), "s")
        taus = np.array([cf.tau_s for cf in fits])
        tb = taus[rng.integers(0, len(taus), (N_BOOT, len(taus)))].mean(1)
        est["movement_time_constant_s"] = Estimate(float(np.mean(taus)), _ci(tb), "s")
    else:
        est["reaction_time_s"] = _missing("reaction_time_s", "no cued lean")
        est["movement_time_constant_s"] = _missing("movement_time_constant_s", "no cued lean")
    tr = data.tremor(rng)
    if tr is None:
        for k in ("tremor_hz", "tremor_amplitude_m", "tremor_amplitude_x_m", "tremor_amplitude_y_m"):
            est[k] = _missing(k, "too little data for the tremor test")
    elif not tr.present:
        for k in ("tremor_hz", "tremor_amplitude_m", "tremor_amplitude_x_m", "tremor_amplitude_y_m"):
            est[k] = _missing(
                k, f"no tremor (largest 3-12 Hz peak x{tr.ratio:.1f} the background, needs x{tr.threshold:.1f})"
            )
    else:
        est["tremor_hz"] = Estimate(tr.freq_hz, _ci(tr.boot_freq), "Hz")
        est["tremor_amplitude_m"] = Estimate(math.hypot(*tr.amp_xy_m), _ci(tr.boot_amp), "m")
        est["tremor_amplitude_x_m"] = Estimate(tr.amp_xy_m[0], _ci(tr.boot_amp_xy[:, 0]), "m")
        est["tremor_amplitude_y_m"] = Estimate(tr.amp_xy_m[1], _ci(tr.boot_amp_xy[:, 1]), "m")
    est["sway_rms_m"] = sway
    est["steering_consistency"] = _steering_consistency(data, rng)
    return est
