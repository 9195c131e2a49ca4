"""The tremor test on a session's centre-of-gravity stream: is there a significant narrow-band peak
above the voluntary-movement spectrum, and if so at what frequency and amplitude.

Pure spectral analysis of recorded data (numpy/scipy), beside ``metrics.cog_spectrum``: the session
report's tremor row and the clinic's ability estimates (``clinic/assessment.py``) both use it.

Averaged Hann periodograms of the CoG (per axis, 2.56 s windows at 100 Hz, linear detrend) over the
neutral phase (from 1 s after its cue) and the driving (from 2 s after its cue), i.e. over the
voluntary-movement spectrum. Background: a quadratic in log-power vs log-frequency fitted over
1.5-25 Hz by iteratively excluding bins above it (a 1/f-like aperiodic spectrum). A tremor is
reported only when, in 3-12 Hz, the summed-axis power at a bin exceeds the background by a ratio
above both ``chi2.ppf(1 - 0.01 / n_bins, 2K) / 2K`` (the average of ``K`` periodograms is a
chi-square variable with ``2K`` degrees of freedom under "no peak"; Bonferroni over the band's bins)
and a minimum effect of 4x (6 dB), and is the band's local maximum. Frequency: the excess-power
centroid within +-0.6 Hz of the peak; amplitude: ``sqrt(2 * excess power within +-1 Hz)`` per axis
(the peak amplitude of the equivalent sinusoid). CIs: bootstrap over the windows.
"""

from __future__ import annotations

import math
from collections.abc import Iterable, Sequence
from dataclasses import dataclass
from typing import Any

import numpy as np

from pacavatar.record.metrics import detrend_linear

__all__ = [
    "ALPHA",
    "BAND_HZ",
    "FIT_HZ",
    "MIN_RATIO",
    "WIN",
    "Phase",
    "TremorResult",
    "phase_span",
    "phases_from_events",
    "seated",
    "session_tremor_line",
    "tremor_line",
    "tremor_test",
    "tremor_windows",
]

BAND_HZ = (3.0, 12.0)
FIT_HZ = (1.5, 25.0)
ALPHA = 0.01
MIN_RATIO = 4.0
WIN = 256

Phase = tuple[float, str, float]  # (t_s, phase name, duration_s) of an operator.phase event


def phases_from_events(events: Iterable[Any]) -> list[Phase]:
    """The calibration's and session's phase cues from ``operator.phase`` events (``msgs.Event``).
    A phase without an end (a live program drives until it is stopped: its duration is recorded
    as null) has duration NaN, like one with none. A cue seen twice (a live program records its
    own events as published and again as received on the bus) counts once."""
    out: list[Phase] = []
    for e in events:
        if e.kind == "operator.phase":
            d = (e.data or {}).get("duration_s")
            cue = (float(e.t_s), str(e.detail), math.nan if d is None else float(d))
            if not out or out[-1][:2] != cue[:2]:
                out.append(cue)
    return out


def phase_span(phases: Sequence[Phase], name: str, end_s: float) -> tuple[float, float] | None:
    """(start, end) of the first phase called ``name``: it ends at the next cue, else after its
    duration, else at ``end_s``."""
    for i, (t, p, dur) in enumerate(phases):
        if p == name:
            t1 = phases[i + 1][0] if i + 1 < len(phases) else (t + dur if math.isfinite(dur) else end_s)
            return t, t1
    return None


def seated(cog: np.ndarray, t0: float, t1: float) -> np.ndarray:
    """The rows of a (n, 6) CoG array (t, x, y, nx, ny, valid) in [t0, t1) with someone seated."""
    m = (cog[:, 0] >= t0) & (cog[:, 0] < t1) & (cog[:, 5] > 0)
    return cog[m]


@dataclass
class TremorResult:
    present: bool
    freq_hz: float
    ratio: float  # peak power / background at the peak bin
    threshold: float  # the ratio the test asked for
    amp_xy_m: tuple[float, float]
    n_windows: int
    boot_freq: np.ndarray
    boot_amp: np.ndarray
    boot_amp_xy: np.ndarray
    f: np.ndarray  # the averaged spectrum, for plots
    psd: np.ndarray
    background: np.ndarray


def tremor_windows(cog: np.ndarray, phases: Sequence[Phase], mat_rate_hz: float, end_s: float) -> np.ndarray:
    """(K, 2, WIN) linearly detrended CoG windows (x, y) from the neutral phase and the driving."""
    spans = []
    for name in ("neutral", "drive"):
        sp = phase_span(phases, name, end_s)
        if sp is not None:
            skip = 1.0 if name == "neutral" else 2.0  # the posture settling after the cue
            spans.append((sp[0] + skip, sp[1]))
    out = []
    for t0, t1 in spans:
        S = seated(cog, t0, t1)
        if len(S) < WIN:
            continue
        # contiguous runs only (a gap in the stream splits it)
        gaps = np.nonzero(np.diff(S[:, 0]) > 1.5 / mat_rate_hz)[0]
        for run in np.split(S, gaps + 1):
            for k in range(len(run) // WIN):
                w = run[k * WIN : (k + 1) * WIN, 1:3].T
                out.append(detrend_linear(w, axis=1))
    return np.asarray(out, dtype=float).reshape(-1, 2, WIN)


def _periodograms(W: np.ndarray, fs: float) -> tuple[np.ndarray, np.ndarray]:
    """One-sided Hann periodograms (K, 2, nf), PSD scaling (integral = variance)."""
    win = np.hanning(WIN + 2)[1:-1]
    X = np.fft.rfft(W * win, axis=-1)
    P = (np.abs(X) ** 2) / (fs * np.sum(win**2))
    P[..., 1:-1] *= 2.0
    f = np.fft.rfftfreq(WIN, 1.0 / fs)
    return f, P


def _background(f: np.ndarray, p: np.ndarray) -> np.ndarray:
    """A 1/f-like aperiodic background: quadratic in log-log, fitted over FIT_HZ, excluding bins
    above it iteratively (peaks), evaluated at every f > 0."""
    sel = (f >= FIT_HZ[0]) & (f <= FIT_HZ[1]) & (p > 0)
    lf, lp = np.log10(f[sel]), np.log10(p[sel])
    keep = np.ones(len(lf), bool)
    coef = np.polyfit(lf, lp, 2)
    for _ in range(10):
        coef = np.polyfit(lf[keep], lp[keep], 2)
        r = lp - np.polyval(coef, lf)
        scale = 1.4826 * np.median(np.abs(r[keep] - np.median(r[keep]))) + 1e-9
        new = r < 2.5 * scale
        if np.array_equal(new, keep) or new.sum() < 8:
            break
        keep = new
    out = np.full_like(p, np.nan)
    pos = f > 0
    out[pos] = 10 ** np.polyval(coef, np.log10(f[pos]))
    return out


def _peak_in(f: np.ndarray, ratio: np.ndarray) -> int | None:
    band = np.nonzero((f >= BAND_HZ[0]) & (f <= BAND_HZ[1]))[0]
    if len(band) == 0:
        return None
    return int(band[np.argmax(ratio[band])])


def _centroid(f: np.ndarray, excess: np.ndarray, i: int, half_hz: float = 0.6) -> float:
    m = np.abs(f - f[i]) <= half_hz
    e = np.maximum(excess[m], 0.0)
    return float(np.sum(f[m] * e) / np.sum(e)) if e.sum() > 0 else float(f[i])


def _amp(f: np.ndarray, P_axes: np.ndarray, B_axes: np.ndarray, f0: float) -> np.ndarray:
    """Per-axis sinusoid amplitude sqrt(2 * excess power within f0 +- 1 Hz)."""
    df = f[1] - f[0]
    m = np.abs(f - f0) <= 1.0
    ex = np.clip(np.sum(P_axes[..., m] - B_axes[..., m], axis=-1) * df, 0.0, None)
    return np.asarray(np.sqrt(2.0 * ex))


def tremor_test(
    cog: np.ndarray,
    phases: Sequence[Phase],
    mat_rate_hz: float = 100.0,
    end_s: float = math.nan,
    rng: np.random.Generator | None = None,
    n_boot: int = 200,
) -> TremorResult | None:
    """The test on a (n, 6) CoG array and the phase cues; None when there are fewer than two windows.
    ``end_s`` (NaN: the last CoG sample) closes a last phase without a duration."""
    from scipy.special import chdtri  # chi2.ppf(1 - a, k) = chdtri(k, a), without importing scipy.stats

    rng = rng if rng is not None else np.random.default_rng(0)
    if not math.isfinite(end_s):
        end_s = float(cog[-1, 0]) if len(cog) else 0.0
    W = tremor_windows(cog, phases, mat_rate_hz, end_s)
    K = len(W)
    if K < 2:
        return None
    f, P = _periodograms(W, mat_rate_hz)
    Pm = P.mean(axis=0)  # (2, nf)
    Bx, By = _background(f, Pm[0]), _background(f, Pm[1])
    B_axes = np.stack([Bx, By])
    psd, bg = Pm.sum(0), _background(f, Pm.sum(0))
    with np.errstate(invalid="ignore", divide="ignore"):
        ratio = psd / bg
    i = _peak_in(f, ratio)
    nbins = int(np.sum((f >= BAND_HZ[0]) & (f <= BAND_HZ[1])))
    thr = max(MIN_RATIO, float(chdtri(2 * K, ALPHA / max(1, nbins)) / (2 * K)))
    if i is None:
        return None
    local_max = ratio[i] >= ratio[max(0, i - 1)] and ratio[i] >= ratio[min(len(f) - 1, i + 1)]
    present = bool(ratio[i] > thr and local_max)
    f0 = _centroid(f, psd - bg, i)
    amp_xy = _amp(f, Pm, B_axes, f0)
    bf, ba, bxy = np.empty(n_boot), np.empty(n_boot), np.empty((n_boot, 2))
    for b in range(n_boot):
        idx = rng.integers(0, K, K)
        Pb = P[idx].mean(axis=0)
        ex = Pb.sum(0) - bg
        lo = np.nonzero(np.abs(f - f0) <= 1.0)[0]
        ib = int(lo[np.argmax(ex[lo])])
        bf[b] = _centroid(f, ex, ib)
        bxy[b] = _amp(f, Pb, B_axes, f0)
        ba[b] = math.hypot(*bxy[b])
    return TremorResult(
        present, f0, float(ratio[i]), thr, (float(amp_xy[0]), float(amp_xy[1])), K, bf, ba, bxy, f, psd, bg
    )


def tremor_line(tr: TremorResult | None) -> str:
    """One line for a session report: the test's verdict."""
    if tr is None:
        return "— (too little data for the test)"
    if not tr.present:
        return f"no tremor (largest peak ×{tr.ratio:.1f} the fitted background, the test needs ×{tr.threshold:.1f})"
    amp = math.hypot(*tr.amp_xy_m)
    return f"{tr.freq_hz:.2f} Hz, amplitude {amp * 1000:.1f} mm (peak ×{tr.ratio:.0f} the fitted background)"


def session_tremor_line(metrics: Any, mat_rate_hz: float = 100.0) -> str:
    """``tremor_line`` of a ``SessionMetrics`` (its CoG stream and its phase events)."""
    return tremor_line(tremor_test(metrics.cog_array(), phases_from_events(metrics.events), mat_rate_hz))
