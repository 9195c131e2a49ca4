"""The experiment's tables: deviation and speed per mode, deviation at matched speed, the
prediction against its two baselines, the ablations, and the verdict on each goal of issue 9.

**Matched speed.** Driving slower makes steering easier, so a mode that lowers the gain can
lower the deviation without steering any better. Every comparison is therefore also made at the
reference's speed, under the steering law (Accot and Zhai 1997: the time to steer along a path
of length A within a band of width W is ``a + b A / W``, so the speed a person holds is
proportional to the band they allow themselves, ``v ~ W / b``). At a fixed skill ``1 / b`` the
deviation is proportional to the speed, and the deviation mode m would have had at the
reference's speed is ``rms_m * v_ref / v_m``, paired seed by seed (same person, same world):

    matched change = mean_s(rms_m,s * v_ref,s / v_m,s) / mean_s(rms_ref,s) - 1

``v`` is the progress speed along the line (laps x lap length / driving time), not the speed over
the ground, so wandering does not count as speed. Equivalently the steering throughput
``v / (4.133 rms)`` (effective width as in ISO 9241-9's Fitts throughput) is the skill, and the
matched change is the inverse ratio of throughputs. A negative matched change is better steering
whatever the speed; the plain RMS change is reported beside it, and the goals also check the
literal condition "at a mean speed no lower than filter's".
"""

from __future__ import annotations

import math
from collections import defaultdict
from collections.abc import Iterable, Sequence
from dataclasses import dataclass
from typing import Any

import numpy as np

from pacavatar.experiment.chain import MODES

__all__ = [
    "GOALS",
    "Goal",
    "ablation_table",
    "compare",
    "failure_groups",
    "goal_verdicts",
    "goals_table",
    "group",
    "prediction_table",
    "summarise",
    "summary_table",
]

Rows = list[dict[str, Any]]


def _f(r: dict[str, Any], key: str) -> float:
    try:
        return float(r[key])
    except (KeyError, TypeError, ValueError):
        return math.nan


def group(rows: Rows) -> dict[tuple[str, int, str], Rows]:
    """Rows by (profile, session, mode), each list sorted by seed (so means do not depend on the
    order the chains finished in)."""
    g: dict[tuple[str, int, str], Rows] = defaultdict(list)
    for r in rows:
        g[(str(r["profile"]), int(r["session"]), str(r["mode"]))].append(r)
    return {k: sorted(v, key=lambda r: int(r["seed"])) for k, v in g.items()}


def _mean(rs: Rows, key: str) -> float:
    a = np.asarray([_f(r, key) for r in rs], dtype=float)
    a = a[np.isfinite(a)]
    return float(a.mean()) if len(a) else math.nan


def _ms(rs: Rows, key: str, scale: float = 1.0, digits: int = 2) -> str:
    a = np.asarray([_f(r, key) for r in rs], dtype=float) * scale
    a = a[np.isfinite(a)]
    if len(a) == 0:
        return "—"
    return f"{a.mean():.{digits}f} ± {a.std():.{digits}f}" if len(a) > 1 else f"{a.mean():.{digits}f}"


def _pct(x: float) -> str:
    return f"{100 * x:+.1f} %" if math.isfinite(x) else "—"


@dataclass(frozen=True)
class Comparison:
    """Mode vs a reference at one (profile, session), paired over their common seeds."""

    n_seeds: int
    rms_change: float  # mean RMS / reference mean RMS - 1
    matched_change: float  # the same at the reference's progress speed (module docstring)
    speed: float  # mean speed over the ground of the mode, m/s
    ref_speed: float


def compare(g: dict[tuple[str, int, str], Rows], profile: str, session: int, mode: str, ref: str) -> Comparison | None:
    a = {int(r["seed"]): r for r in g.get((profile, session, mode), [])}
    b = {int(r["seed"]): r for r in g.get((profile, session, ref), [])}
    seeds = sorted(set(a) & set(b))
    if not seeds:
        return None
    rms_a = np.array([_f(a[s], "rms_m") for s in seeds])
    rms_b = np.array([_f(b[s], "rms_m") for s in seeds])
    va = np.array([_f(a[s], "progress_speed_mps") for s in seeds])
    vb = np.array([_f(b[s], "progress_speed_mps") for s in seeds])
    base = float(np.mean(rms_b))
    with np.errstate(divide="ignore", invalid="ignore"):
        matched = rms_a * vb / va
    ok = np.isfinite(matched)
    return Comparison(
        n_seeds=len(seeds),
        rms_change=float(np.mean(rms_a)) / base - 1.0 if base > 0 else math.nan,
        matched_change=float(np.mean(matched[ok])) / float(np.mean(rms_b[ok])) - 1.0
        if ok.any() and base > 0
        else math.nan,
        speed=float(np.mean([_f(a[s], "mean_speed_mps") for s in seeds])),
        ref_speed=float(np.mean([_f(b[s], "mean_speed_mps") for s in seeds])),
    )


def _ratio(rs: Rows, num: str, den: str) -> float:
    n, d = _mean(rs, num), _mean(rs, den)
    return n / d if d > 0 else math.nan


def _order(rows: Rows, profiles: list[str] | None) -> tuple[list[str], list[int], list[str]]:
    profs = list(profiles) if profiles else sorted({str(r["profile"]) for r in rows})
    sessions = sorted({int(r["session"]) for r in rows})
    present = {str(r["mode"]) for r in rows}
    return profs, sessions, [m for m in MODES if m in present]


def summary_table(rows: Rows, profiles: list[str] | None = None) -> str:
    g = group(rows)
    profs, sessions, modes = _order(rows, profiles)
    lines = [
        (
            "| profile | session | mode | RMS dev [cm] | p95 dev [cm] | mean speed [m/s] | laps | throughput [1/s] | "
            "added lag [ms] "
            "| RMS vs filter | at matched speed | RMS vs off | at matched speed | prediction / constant | prediction "
            "/ kNN |"
        ),
        "|---|---|---|---|---|---|---|---|---|---|---|---|---|---|---|",
    ]
    for p in profs:
        for k in sessions:
            for m in modes:
                rs = g.get((p, k, m))
                if not rs:
                    continue
                cells = []
                for ref in ("filter", "off"):
                    c = compare(g, p, k, m, ref) if m != ref else None
                    cells += [_pct(c.rms_change), _pct(c.matched_change)] if c else ["", ""]
                lines.append(
                    f"| {p} | {k} | {m} | {_ms(rs, 'rms_m', 100)} | {_ms(rs, 'p95_m', 100)} | "
                    f"{_ms(rs, 'mean_speed_mps', 1, 3)} "
                    f"| {_ms(rs, 'progress_laps')} | {_ms(rs, 'throughput_per_s')} | {_ms(rs, 'added_lag_ms', 1, 1)} | "
                    + " | ".join(cells)
                    + f" | {_num(_ratio(rs, 'prediction_rmse', 'constant_rmse'))}"
                    + f" | {_num(_ratio(rs, 'prediction_rmse', 'knn_rmse'))} |"
                )
    return "\n".join(lines)


def _num(x: float, digits: int = 2) -> str:
    return f"{x:.{digits}f}" if math.isfinite(x) else "—"


def prediction_table(rows: Rows, profiles: list[str] | None = None, mode: str = "full") -> str:
    g = group(rows)
    profs, sessions, _ = _order(rows, profiles)
    lines = [
        (
            f"| profile | session | prediction RMSE ({mode}) | constant RMSE | kNN RMSE | prediction / constant | "
            "prediction / kNN | samples scored |"
        ),
        "|---|---|---|---|---|---|---|---|",
    ]
    for p in profs:
        for k in sessions:
            rs = g.get((p, k, mode))
            if not rs:
                continue
            lines.append(
                f"| {p} | {k} | {_ms(rs, 'prediction_rmse', 1, 4)} | {_ms(rs, 'constant_rmse', 1, 4)} | "
                f"{_ms(rs, 'knn_rmse', 1, 4)} "
                f"| {_num(_ratio(rs, 'prediction_rmse', 'constant_rmse'))} | "
                f"{_num(_ratio(rs, 'prediction_rmse', 'knn_rmse'))} "
                f"| {_ms(rs, 'n_scored', 1, 0)} |"
            )
    return "\n".join(lines)


def ablation_table(rows: Rows, profiles: list[str] | None = None) -> str:
    """What each switch of ``full`` is worth: each mode that removes something, against ``full``."""
    g = group(rows)
    profs, sessions, modes = _order(rows, profiles)
    others = [m for m in ("no_gate", "no_anticipation", "no_gaze", "assoc_prior", "lean_prior", "filter") if m in modes]
    if "full" not in modes or not others:
        return ""
    head = " | ".join(f"{m} vs full: RMS / at matched speed" for m in others)
    lines = [f"| profile | session | {head} |", "|---|---|" + "---|" * len(others)]
    for p in profs:
        for k in sessions:
            cells = []
            for m in others:
                c = compare(g, p, k, m, "full")
                cells.append(f"{_pct(c.rms_change)} / {_pct(c.matched_change)} (n={c.n_seeds})" if c else "—")
            if any(c != "—" for c in cells):
                lines.append(f"| {p} | {k} | " + " | ".join(cells) + " |")
    return "\n".join(lines)


# -- the goals of issue 9 ----------------------------------------------------------------------
@dataclass(frozen=True)
class Goal:
    name: str
    profiles: tuple[str, ...] | None  # None: every profile run
    from_session: int
    modes: tuple[str, ...]
    needed: str
    min_seeds: int = 0


TREMOR = ("essential_tremor", "parkinsonian")
GOALS = (
    Goal("prediction ≤ 0.8 × constant", None, 2, ("full",), "≤ 0.80"),
    Goal("prediction ≤ 1.1 × kNN", None, 2, ("full",), "≤ 1.10"),
    Goal(
        "full ≥ 10 % below filter, speed ≥ filter's",
        ("essential_tremor", "parkinsonian", "slow_reaction"),
        3,
        ("full", "filter"),
        "≤ -10.0 % and speed ≥",
        5,
    ),
    Goal("full ≥ 25 % below off", TREMOR, 3, ("full", "off"), "≤ -25.0 %", 5),
    Goal("full ≤ 2 % worse than off", ("healthy",), 3, ("full", "off"), "≤ +2.0 %", 5),
)


def _measure(goal: Goal, g: dict[tuple[str, int, str], Rows], p: str, k: int) -> tuple[str, bool | None, int]:
    """(measured as text, met?, seeds) for one goal at one profile and session."""
    rs = g.get((p, k, "full"), [])
    if goal.name.startswith("prediction"):
        base = "constant_rmse" if "constant" in goal.name else "knn_rmse"
        bound = 0.8 if base == "constant_rmse" else 1.1
        x = _ratio(rs, "prediction_rmse", base)
        return (_num(x), (x <= bound) if math.isfinite(x) else None, len(rs))
    ref = goal.modes[1]
    c = compare(g, p, k, "full", ref)
    if c is None or not math.isfinite(c.rms_change):
        return ("—", None, 0)
    if ref == "filter":
        ok = c.rms_change <= -0.10 and c.speed >= c.ref_speed
        text = f"{_pct(c.rms_change)} (matched {_pct(c.matched_change)}), speed {c.speed:.3f} vs {c.ref_speed:.3f} m/s"
    elif goal.profiles == ("healthy",):
        ok = c.rms_change <= 0.02
        text = f"{_pct(c.rms_change)} (matched {_pct(c.matched_change)})"
    else:
        ok = c.rms_change <= -0.25
        text = f"{_pct(c.rms_change)} (matched {_pct(c.matched_change)})"
    return (text, ok, c.n_seeds)


def goal_verdicts(rows: Rows, profiles: list[str] | None = None) -> list[dict[str, Any]]:
    """One verdict per goal x profile x session index it applies to: ``met``, ``NOT MET``,
    ``not established`` (met on fewer seeds than the goal asks), or ``not tested`` (the run did
    not include what the goal needs: the profile, the modes or the session index)."""
    g = group(rows)
    profs, sessions, modes = _order(rows, profiles)
    out: list[dict[str, Any]] = []
    for goal in GOALS:
        targets = list(goal.profiles) if goal.profiles is not None else profs
        for p in targets:
            ks = [k for k in sessions if k >= goal.from_session]
            if p not in profs or not ks or any(m not in modes for m in goal.modes):
                why = (
                    "profile not run"
                    if p not in profs
                    else f"needs modes {', '.join(goal.modes)}"
                    if any(m not in modes for m in goal.modes)
                    else f"needs session ≥ {goal.from_session}, ran {max(sessions) if sessions else 0}"
                )
                out.append(
                    {
                        "goal": goal.name,
                        "profile": p,
                        "session": f"≥ {goal.from_session}",
                        "measured": "—",
                        "needed": goal.needed,
                        "verdict": f"not tested: {why}",
                        "met": None,
                    }
                )
                continue
            for k in ks:
                text, ok, n = _measure(goal, g, p, k)
                if ok is None:
                    verdict = "not tested: no data"
                elif not ok:
                    verdict = "NOT MET"
                elif n < goal.min_seeds:
                    verdict = f"not established: {n} seeds (needs ≥ {goal.min_seeds})"
                    ok = None
                else:
                    verdict = "met"
                out.append(
                    {
                        "goal": goal.name,
                        "profile": p,
                        "session": k,
                        "measured": text,
                        "needed": goal.needed,
                        "verdict": verdict,
                        "met": ok,
                    }
                )
    return out


def goals_table(verdicts: list[dict[str, Any]]) -> str:
    lines = ["| goal (issue 9) | profile | session | measured | needed | verdict |", "|---|---|---|---|---|---|"]
    for v in verdicts:
        lines.append(
            f"| {v['goal']} | {v['profile']} | {v['session']} | {v['measured']} | {v['needed']} | {v['verdict']} |"
        )
    lines.append(
        "| cognitive platform ≤ 5 % of a session's CPU | all | all | — | ≤ 5 % | not counted above: measured by "
        "bench/bench_cognition.py, not by the experiment |"
    )
    return "\n".join(lines)


def failure_groups(failures: Iterable[Any]) -> list[tuple[str, str, str, int, str]]:
    """(profile, seeds, mode, attempts, error) per failed chain; chains that never started
    (attempts 0, e.g. the time budget) are grouped by profile, mode and reason, with their seeds."""
    out: list[tuple[str, str, str, int, str]] = []
    never: dict[tuple[str, str, str], list[int]] = defaultdict(list)
    for x in failures:
        if x.attempts == 0:
            never[(x.chain.profile, x.chain.mode, x.error)].append(x.chain.seed)
        else:
            out.append((x.chain.profile, str(x.chain.seed), x.chain.mode, x.attempts, x.error))
    for (prof, mode, why), seeds in never.items():
        out.append((prof, ", ".join(str(v) for v in sorted(seeds)), mode, 0, why))
    return out


def summarise(rows: Rows, profiles: list[str] | None = None, failures: Sequence[Any] = ()) -> str:
    """The summary as Markdown: the mode table, the prediction table, the ablations, the goals,
    and every chain that failed."""
    parts = [
        "## Deviation, speed and prediction, by profile, session and mode (mean ± std over seeds)",
        "",
        summary_table(rows, profiles),
        "",
        "## The prediction against its baselines (mode full)",
        "",
        prediction_table(rows, profiles),
    ]
    abl = ablation_table(rows, profiles)
    if abl:
        parts += ["", "## Ablations: each switch removed, against full (negative = better without it)", "", abl]
    verdicts = goal_verdicts(rows, profiles)
    met = sum(1 for v in verdicts if v["met"] is True)
    missed = sum(1 for v in verdicts if v["met"] is False)
    parts += [
        "",
        (
            f"## Goals of issue 9 the experiment measures: {met} met, {missed} not met, "
            f"{len(verdicts) - met - missed} not tested or not established (the CPU goal is bench/bench_cognition.py's)"
        ),
        "",
        goals_table(verdicts),
    ]
    if failures:
        parts += [
            "",
            f"## {len(failures)} chain(s) FAILED or NOT RUN (their rows are missing)",
            "",
            "| profile | seed | mode | attempts | error |",
            "|---|---|---|---|---|",
        ]
        for prof, seeds, mode, attempts, why in failure_groups(failures):
            parts.append(f"| {prof} | {seeds} | {mode} | {attempts} | {why} |")
    return "\n".join(parts) + "\n"
