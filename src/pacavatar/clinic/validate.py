"""Validation of the ability estimates against known truth.

    python -m pacavatar.clinic.validate [--seeds N] [--duration S] [--jobs J] [--write-docs]

runs simulated sessions of the fixed-parameter profiles in ``clinic/validation/*.toml`` (every
value a single number), estimates everything from what the mattress measured (never from the
patient's parameters), and compares with the truth, like with like:

* **tremor frequency**: the profile's ``tremor_freq_hz`` (centre of the narrow band);
* **tremor amplitude**: the profile's ``tremor_amp_m``, the peak amplitude of the simulated
  centre-of-pressure oscillation at full strength (``world/patient.py``: ``amp * sin(phase)``
  along one direction; an action tremor runs at 0.6-1.0 of it depending on the lean, a rest tremor
  at 0.4-1.0 depending on movement, both with a +-30 % slow fluctuation). The estimate is the
  peak amplitude of the sinusoid with the measured tremor-band power over the neutral phase and
  the driving, so it reads the session's average strength against the full-strength parameter;
* **range of motion**: what the mattress measures when the person holds the profile's full
  lean. The profile gives the lean of the true centre of pressure; the seat's pressure spreads
  past the 4 x 4 sensor grid near its front edge, so the mattress measures a forward lean of
  10 cm as about 8.5 cm. The "instrument truth" is that lean pushed through the person's own
  mattress model without noise (same sensors, same calibration, no sway or tremor); the table
  also shows the profile's value and the instrument's compression;
* **reaction time**: the profile's ``reaction_delay_s`` (cue to the start of the movement);
* **sway**: the profile's ``sway_rms_m`` (per axis, stationary RMS of an Ornstein-Uhlenbeck
  process with time constant ``sway_time_constant_s``). Reported for information: over the 3.5 s
  neutral phase the RMS about the phase's mean is expected to read about 0.7 of the stationary
  value (a short window of a slow process), and no goal is set for it.

Goals (issue 12): tremor frequency within 0.5 Hz, amplitude within 30 %, each range of motion
within 10 %, reaction time within 25 %, and the profiles without tremor reported as "no tremor".
"""

from __future__ import annotations

import argparse
import dataclasses
import subprocess
import sys
import time
from concurrent.futures import ProcessPoolExecutor
from importlib import resources
from pathlib import Path
from typing import Any

import numpy as np

__all__ = ["check", "instrument_rom", "main", "profiles", "run_one", "table"]

GOALS = {
    "tremor_hz": ("abs", 0.5),
    "tremor_amplitude_m": ("rel", 0.30),
    "rom": ("rel", 0.10),
    "reaction_time_s": ("rel", 0.25),
}
ROM_KEYS = ("rom_forward_m", "rom_back_m", "rom_left_m", "rom_right_m")
ROM_PHASES = ("forward", "back", "left", "right")


def profiles() -> list[Path]:
    d = resources.files("pacavatar.clinic").joinpath("validation")
    return sorted(Path(str(p)) for p in d.iterdir() if p.name.endswith(".toml"))


def instrument_rom(profile: Any, seed: int, t_s: float = 10.0) -> dict[str, float]:
    """The range of motion the mattress would measure for this person holding each full lean:
    the person's own sensors and seat model (same seed), no ADC noise, no sway, no tremor."""
    from pacavatar.perceive.pressure import CogEstimator, MatCalibration
    from pacavatar.world.patient import Patient

    p = Patient(profile, seed=seed)
    p.physics = dataclasses.replace(p.physics, adc_noise_counts=0.0)
    p.phase = "neutral"
    est = CogEstimator(MatCalibration(offsets=tuple(float(v) + 3.0 for v in p._offset)))  # noqa: SLF001 (the truth: the simulated person's own sensor offsets)

    def measured(posture: tuple[float, float]) -> np.ndarray:
        # The truth is the simulator's own state: hold the person still at a posture (validation only).
        p._posture = np.asarray(posture, dtype=float)  # noqa: SLF001
        p._sway = np.zeros(2)  # noqa: SLF001
        p._tremor_offset = np.zeros(2)  # noqa: SLF001
        x, y, _ = est.raw_cog(p.counts(p.t_s))
        return np.array([x, y])

    fwd, back, left, right = p._rom(t_s)  # noqa: SLF001 (the truth)
    m0 = measured((0.0, 0.0))
    return {
        "rom_forward_m": float(measured((0.0, fwd))[1] - m0[1]),
        "rom_back_m": float(m0[1] - measured((0.0, -back))[1]),
        "rom_left_m": float(m0[0] - measured((-left, 0.0))[0]),
        "rom_right_m": float(measured((right, 0.0))[0] - m0[0]),
    }


def run_one(profile_path: str, seed: int, duration_s: float) -> dict[str, Any]:
    """One session of a profile; the estimates and the truth."""
    from pacavatar.clinic.assessment import SessionData, assess
    from pacavatar.config import SessionConfig, SystemConfig
    from pacavatar.nodes.session import Session
    from pacavatar.world.patient import load_profile

    cfg = SystemConfig(
        session=SessionConfig(
            duration_s=duration_s,
            seed=seed,
            profile=str(profile_path),
            devices="sim",
            run_slam=False,
            run_cognition=False,
            gaze="none",
            record_camera=False,
        )
    )
    sess = Session(cfg)
    res = sess.run()
    est = assess(
        SessionData.from_metrics(res.metrics, cfg.session.mat_rate_hz),
        settle_fraction=cfg.session.calib_settle_fraction,
        seed=seed,
    )
    prm = sess.patient.params
    prof = load_profile(str(profile_path))
    from pacavatar.nodes.assembly import CalibrationScript

    leans = [st.t_s for st in CalibrationScript.for_session(cfg.session).steps if st.phase in ROM_PHASES]
    cal_t = float(np.mean(leans))  # the middle of the leans (the fixed profiles have no fatigue)
    fwd, back, left, right = sess.patient._rom(cal_t)  # noqa: SLF001 (the truth)
    truth: dict[str, Any] = {
        "tremor_hz": prm.tremor_freq_hz if prm.tremor_amp_m > 0 else None,
        "tremor_amplitude_m": prm.tremor_amp_m if prm.tremor_amp_m > 0 else None,
        "reaction_time_s": prm.reaction_delay_s,
        "sway_rms_m": prm.sway_rms_m,
        "nominal": {"rom_forward_m": fwd, "rom_back_m": back, "rom_left_m": left, "rom_right_m": right},
    }
    truth.update(instrument_rom(prof, seed, cal_t))
    return {
        "profile": prof.name,
        "seed": seed,
        "estimates": {k: v.as_dict() for k, v in est.items()},
        "truth": truth,
    }


def _err(key: str, est: float | None, true: float | None) -> tuple[float | None, bool]:
    """(error, within goal): absolute for the frequency, relative otherwise."""
    if est is None or true is None:
        return None, False
    kind, tol = GOALS["rom" if key.startswith("rom_") else key]
    e = est - true if kind == "abs" else (est - true) / true
    return e, abs(e) <= tol


def check(result: dict[str, Any]) -> list[tuple[str, Any, Any, Any, bool]]:
    """(estimate, value, truth, error, pass) rows of one session."""
    est, tru = result["estimates"], result["truth"]
    rows: list[tuple[str, Any, Any, Any, bool]] = []
    if tru["tremor_hz"] is None:
        v = est["tremor_hz"]["value"]
        rows.append(("tremor", "no tremor" if v is None else f"{v:.2f} Hz", "no tremor", None, v is None))
    else:
        for k in ("tremor_hz", "tremor_amplitude_m"):
            e, ok = _err(k, est[k]["value"], tru[k])
            rows.append((k, est[k]["value"], tru[k], e, ok))
    for k in (*ROM_KEYS, "reaction_time_s"):
        e, ok = _err(k, est[k]["value"], tru[k])
        rows.append((k, est[k]["value"], tru[k], e, ok))
    return rows


def _f(v: Any, key: str) -> str:
    if v is None:
        return "—"
    if isinstance(v, str):
        return v
    if key.endswith("_m"):
        return f"{v * 100:.2f} cm"
    if key.endswith("_hz"):
        return f"{v:.2f} Hz"
    if key.endswith("_s"):
        return f"{v * 1000:.0f} ms"
    return f"{v:.3g}"


def _ci(est: dict[str, Any], key: str) -> str:
    e = est.get(key, {})
    lo, hi = (e.get("ci95") or [None, None])[:2]
    if lo is None or hi is None:
        return ""
    return f" [{_f(lo, key)}, {_f(hi, key)}]".replace(" cm,", ",").replace(" Hz,", ",").replace(" ms,", ",")


def table(results: list[dict[str, Any]]) -> tuple[str, int, int]:
    """The markdown table, and (checks passed, checks)."""
    lines = [
        "| profile | seed | estimate | estimated [95 % CI] | truth | error | goal |",
        "|---|---|---|---|---|---|---|",
    ]
    n_ok = n = 0
    for r in results:
        for key, val, tru, err, ok in check(r):
            n += 1
            n_ok += ok
            goal = (
                "no tremor"
                if key == "tremor"
                else (
                    "±0.5 Hz"
                    if key == "tremor_hz"
                    else "±30 %"
                    if key == "tremor_amplitude_m"
                    else "±10 %"
                    if key.startswith("rom")
                    else "±25 %"
                )
            )
            es = f"{_f(val, key)}{_ci(r['estimates'], key) if key != 'tremor' else ''}"
            if key == "tremor" and val == "no tremor":
                es = "no tremor"
            er = "—" if err is None else (f"{err:+.2f} Hz" if key == "tremor_hz" else f"{err * 100:+.1f} %")
            tr = _f(tru, key)
            if key.startswith("rom_"):
                nom = r["truth"]["nominal"][key]
                tr += f" (profile {nom * 100:.1f} cm)"
            lines.append(f"| {r['profile']} | {r['seed']} | {key} | {es} | {tr} | {er} | {goal} {'✓' if ok else '✗'} |")
    lines.append("")
    lines.append(
        "Sway, for information (no goal; a 3.5 s window of a slow process reads about 0.7 of the stationary RMS):"
    )
    lines.append("")
    lines.append(
        "| profile | seed | sway_rms_m estimated [95 % CI] | profile sway_rms_m | steering consistency [95 % CI] |"
    )
    lines.append("|---|---|---|---|---|")
    for r in results:
        e = r["estimates"]
        sc = e.get("steering_consistency", {})
        scs = (
            "—"
            if sc.get("value") is None
            else f"{sc['value']:.2f}"
            + (f" [{sc['ci95'][0]:.2f}, {sc['ci95'][1]:.2f}]" if sc.get("ci95") and sc["ci95"][0] is not None else "")
        )
        lines.append(
            f"| {r['profile']} | {r['seed']} | {_f(e['sway_rms_m']['value'], 'sway_rms_m')}{_ci(e, 'sway_rms_m')} | "
            f"{_f(r['truth']['sway_rms_m'], 'sway_rms_m')} | {scs} |"
        )
    return "\n".join(lines), n_ok, n


def _commit() -> str:
    try:
        here = Path(__file__).resolve().parent
        sha = subprocess.run(
            ["git", "rev-parse", "--short", "HEAD"], cwd=here, capture_output=True, text=True, timeout=10, check=False
        ).stdout.strip()
        dirty = subprocess.run(
            ["git", "status", "--porcelain", "--untracked-files=no"],
            cwd=here,
            capture_output=True,
            text=True,
            timeout=10,
            check=False,
        ).stdout.strip()
        return (sha or "unknown") + (" (with uncommitted changes)" if dirty else "")
    except (OSError, subprocess.SubprocessError):
        return "unknown"


DOC_HEAD = """# Ability estimates: what they are and how well they recover known truth

Each recorded session (`pacavatar demo|watch --patient ID`, `operator --patient ID --record FILE`,
`experiment --patient ID`, one patient per profile) gets these estimates, computed once when it is
recorded and stored with it in the clinic database (`pacavatar patients assess ID [--json]`).
All come from what the mattress measured (the centre of gravity of the 16 FSR loads, metres; x to
the operator's right, y forward) and the calibration's cue times; `src/pacavatar/clinic/assessment.py`
has the code, `src/pacavatar/record/tremor.py` the tremor test (the session report uses it too).

| key | unit | estimator | 95 % CI |
|---|---|---|---|
| `reaction_time_s` | s | from the calibration the session already runs (no extra step, no change to its script): the display cues each lean (forward, back, left, right); per cue the CoG along the cued axis is fitted by least squares with a dead time `d` then a first-order approach, `c + A (1 - exp(-(t - t_cue - d)/tau))`. The reaction time is the mean `d` over the cues (cue to movement onset) | moving-block bootstrap of each fit's residuals, resampled over the cues |
| `rom_forward_m`, `rom_back_m`, `rom_left_m`, `rom_right_m` | m | the same fits (each lean is held twice, `session.calib_lean_holds`), each over its phase and on until the operator reacts to what is asked next (the lean is held until then: the next movement's fitted dead time, less 50 ms), so a slow side's approach is seen to its end: the mean over a lean's holds of the position reached (`c + A`) minus the neutral posture on that axis: the mean CoG over every stretch of the calibration the cues hold the posture at neutral on both axes (the two neutral phases but the first 0.5 s, the settling after the last lean), each from the end of the movement back to neutral (its dead time + 3 time constants, fitted on the return itself) | the residual bootstrap averaged over the holds, plus the sway: the larger of the measured sway and the spread between a lean's holds over √holds, and the measured sway over √(neutral stretches) |
| `tremor_hz`, `tremor_amplitude_m` (and per axis `tremor_amplitude_x_m`, `tremor_amplitude_y_m`) | Hz, m | averaged Hann periodograms (2.56 s windows, linear detrend) per axis over the neutral phase and the driving — the voluntary-movement spectrum. Frequency: the excess-power centroid within ±0.6 Hz of the peak; amplitude: `sqrt(2 · excess power within ±1 Hz)` per axis (the peak amplitude of the equivalent sinusoid), combined as `sqrt(ax² + ay²)` | bootstrap over the windows |
| `sway_rms_m` | m | per-axis RMS of the CoG about its mean over the neutral phase (all but its first 0.5 s), low-passed at 2 Hz so a tremor is not counted as sway | moving-block bootstrap |
| `steering_consistency` | 1 | a growing neural gas (the action GNG of the cognitive platform, 20 units) learns the first half of the driving leans `(nx, ny)`; consistency is `1 − RMS quantisation error / RMS spread` of the second half: 1 when the later leans are the repertoire learnt earlier, 0 when no better than their mean | bootstrap over 1 s blocks |

## The no-tremor test

A tremor is reported only when there is a significant narrow-band peak above the
voluntary-movement spectrum. The background is a 1/f-like aperiodic fit: a quadratic in
log-power against log-frequency over 1.5-25 Hz of the summed-axis spectrum, refitted while
excluding bins more than 2.5 robust standard deviations above it (peaks). In 3-12 Hz the largest
ratio of power to background must be a local maximum and exceed both
`chi2.ppf(1 − 0.01/n_bins, 2K) / 2K` — under "no peak" an average of `K` periodograms is a
chi-square variable with `2K` degrees of freedom about the background; Bonferroni over the
band's `n_bins` bins, so a false alarm has probability ≤ 1 % per session — and a minimum effect of
4× (6 dB). Otherwise every tremor estimate is `null` with the note "no tremor (largest 3-12 Hz peak
×r the background, needs ×t)". The old report's "largest CoG spectral peak 2.5 Hz (×12 the band
median)" on a healthy operator was the lower edge of a falling spectrum compared with the band's
median; against a fitted background it is ×1-2 and not called a tremor.

## Validation against known truth

"""  # noqa: E501 (markdown table rows cannot wrap)


DOC_TAIL = """
## What limits each estimate

* **Range of motion: the postural sway.** A hold of a lean (2.5 s) is one moment of a sway
  with a time constant of 1.5-2 s, longer than the plateau: it displaces the position reached by
  about 0.8 σ, 3.2 mm for the 4 mm sway of the pathological profiles, 10 % of a 3 cm range. The
  calibration now holds each lean twice, in two rounds with the neutral posture held again
  between them (30 s instead of 16 s), and the estimate averages the holds. Measured on unseen
  seeds (10-15, every profile, the calibration alone, 144 ranges per variant): one hold, RMS
  error 7.0 % and 16 ranges off by more than 10 %; two holds 5.9 % and 10; two holds with the
  second neutral hold 4.9 % and 5 (the script now). The 95 % CI covers the truth in 94-97 % of
  them. The misses left are mostly the hemiparetic weak side (a 3 cm range, reached slowly, with
  4 mm of sway: RMS 8 %); a third round would cut them further at 14 s more. Counting the
  leans along the other axis as neutral (the reference before, biased by the crosstalk below)
  gives a slightly smaller RMS on these seeds (4.5 %, 3 misses): more neutral data outweighs
  a bias of about 1 % here, but the bias grows with the crosstalk of a real seat and mattress.
* **Range of motion: the slow side.** Toward a hemiparetic side the posture moves with a time
  constant of 0.7 s (0.33 s / 0.45), so 0.36 s of reaction and three time constants (2.6 s) do not
  fit in a 2.5-s hold; the simulated person's other leans slow down too while the posture still
  settles toward that side. Such a hold was cut at the phase's end and read where the approach was
  then, about 5 % of the movement short (a lean starting from the opposite lean moves 13 cm: 8 mm
  short of a 5.7 cm back range). But the operator keeps the lean until they react to the next cue:
  the fit now runs until the next movement's fitted onset (less 50 ms), which completes most slow
  approaches. Measured on unseen seeds (hemiparesis 10-17 and every profile 10-13, the calibration
  alone, 128 ranges): RMS error 4.85 → 4.69 %, mean −0.87 → −0.34 %, ranges off by more than 10 %
  9 → 7; without sway (the hemiparesis profile with `sway_rms_m = 0`, seeds 0-1) RMS 2.35 → 1.28 %,
  mean −1.66 → +0.33 %. Tried and dropped: one time constant shared by a lean's holds (the holds
  differ: 0.30 and 0.71 s for the same back lean), a lower completion threshold (extrapolating
  from two time constants: RMS 6.2 → 7.6 % on the hemiparesis seeds), and adding back the fitted
  tail of a slow return to the neutral stretch after it (it removes a +1.5 % bias without sway but
  adds as much noise with it). What is left is the sway: 4 mm on a 3 cm weak-side range.
* **Range of motion: the crosstalk (the -2.7 % forward bias).** The mattress is not separable:
  a full lateral lean moves the measured centre forward by 1-4 mm on the simulated seat (the
  seat's pressure runs past the grid's side edge). The neutral reference counted the lateral
  leans as neutral on y, so forward came out low and back high by about 1 %; it now uses only
  the stretches at neutral on both axes. A return to neutral can be slower than the lean (the
  hemiparetic side): the reference waits for the return's own fitted end (the left range of the
  hemiparesis profile was +6 % without sway before). What is left with the sway and tremor off:
  forward -0.8 %, back +0.7 % on average (the exponential approach fitted to the mattress's
  compressed forward response).
* **Range of motion: the mattress.** Near the grid's front edge the measured centre of gravity is
  compressed (the pressure of the thighs runs past the last row of sensors): the instrument truth
  column is what this mattress can report; a clinic comparing with a goniometer should calibrate
  the forward direction separately.
* **Tremor amplitude: its own modulation.** The simulated tremor runs at 0.6-1.0 (action) or 0.4-1.0
  (rest) of its full strength during the driving, so the session-average amplitude reads below the
  full-strength parameter; the frequency is not affected.
* **Reaction time**: the mattress's 100 Hz sampling (±5 ms) and the 10 ms steps of the simulated
  decision; the CI is dominated by the differences between the four cues.
* **Sway**: a 3.5 s window of a process with a 1.5-2 s time constant underestimates its stationary
  RMS (expected ratio about 0.7); a longer quiet-sitting phase would fix it.
"""


def write_docs(path: Path, results: list[dict[str, Any]], args: argparse.Namespace, wall_s: float) -> tuple[int, int]:
    tab, ok, n = table(results)
    text = DOC_HEAD + (
        "Produced by `python -m pacavatar.clinic.validate "
        f"--seeds {args.seeds} --duration {args.duration:g} --write-docs` "
        f"at commit {_commit()} ({wall_s:.0f} s wall on {args.jobs} process(es)). Profiles: "
        "`src/pacavatar/clinic/validation/*.toml`, every value a single number (not the packaged profiles, "
        "which draw each person from ranges); sessions of "
        f'{args.duration:g} s simulated with the packaged course, `devices="sim"`. '
        "What each truth means is in the module docstring of `clinic/validate.py`; in short, the range of "
        "motion is compared with what the mattress measures for the profile's full lean (the seat's pressure "
        "spreads past the sensor grid's front edge, so a 10 cm forward lean reads about 8.5 cm; the profile's "
        "own value is shown beside it), the tremor amplitude with the profile's full-strength peak amplitude.\n\n"
        f"**{ok} of {n} checks within their goals.**\n\n{tab}\n" + DOC_TAIL
    )
    path.parent.mkdir(parents=True, exist_ok=True)
    tmp = path.with_suffix(".md.part")
    tmp.write_text(text, encoding="utf-8")
    tmp.replace(path)
    return ok, n


def main(argv: list[str] | None = None) -> int:
    p = argparse.ArgumentParser(prog="python -m pacavatar.clinic.validate", description=__doc__.split("\n\n")[0])
    p.add_argument("--seeds", type=int, default=2, help="seeds per profile (default 2)")
    p.add_argument("--duration", type=float, default=90.0, help="simulated seconds per session (default 90)")
    p.add_argument("--jobs", type=int, default=2, help="processes (default 2)")
    p.add_argument("--profiles", default=None, help="comma-separated profile names (default: all)")
    p.add_argument("--write-docs", action="store_true", help="write docs/assessment.md")
    p.add_argument("--docs", default=None, help="where to write it (default: docs/assessment.md of this checkout)")
    args = p.parse_args(argv)
    if args.seeds < 1 or args.jobs < 1 or not args.duration >= 30:
        print("pacavatar: error: need --seeds >= 1, --jobs >= 1 and --duration >= 30", file=sys.stderr)
        return 2
    profs = profiles()
    if args.profiles:
        want = set(args.profiles.split(","))
        profs = [q for q in profs if q.stem in want]
    jobs = [(str(q), s, args.duration) for q in profs for s in range(args.seeds)]
    t0 = time.perf_counter()
    with ProcessPoolExecutor(max_workers=args.jobs) as ex:
        results = list(ex.map(run_one, *zip(*jobs)))
    wall = time.perf_counter() - t0
    tab, ok, n = table(results)
    print(tab)
    print(f"\n{ok} of {n} checks within their goals ({wall:.0f} s)")
    if args.write_docs:
        path = Path(args.docs) if args.docs else Path(__file__).resolve().parents[3] / "docs" / "assessment.md"
        write_docs(path, results, args, wall)
        print(f"wrote {path}")
    return 0 if ok == n else 1


if __name__ == "__main__":
    raise SystemExit(main())
