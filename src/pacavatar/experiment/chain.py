"""One task of the experiment: a chain of consecutive sessions of one simulated person.

A chain is (profile, seed, mode): the same person (the profile drawn with the seed) in the same
world, ``sessions`` times in a row, each session starting from the model folder the previous one
saved (``Session(..., model_dir=...)``, ``nodes/model_store.py``). The seed is the same in every
session of a chain, so the person (their drawn parameters, their mattress) and the course are the
same every time. What happens from moment to moment is ``session_noise``:

* ``"new"`` (the default): session k runs with ``SessionConfig.repeat = k - 1``, so the person's
  sway, tremor phase, decisions and sensor noise, and the world's encoder slip, lidar and camera
  noise, are drawn afresh each session (``world/seeds.py``), as a real person coming back would not
  repeat themselves to the millimetre. A place->lean regression (the kNN baseline) can then no
  longer look up last session's lean at the same spot and second.
* ``"same"``: every session replays the first one's noise, and the only thing that differs from
  one session to the next is what the model learnt before it (in mode ``off`` the model is not
  used for driving, so its sessions drive identically and only the prediction scores change: a
  built-in check that nothing else carries over).

``run_chain`` is the task: it runs in a worker process or a Ray worker and returns one row (a
dict of the ``COLUMNS``) per session. Its model folder lives and dies with the task (a temporary
folder unless ``model_root`` names one), so a chain never needs a shared disk.
"""

from __future__ import annotations

import dataclasses
import inspect
import math
import tempfile
import time
from collections.abc import Callable
from contextlib import nullcontext
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np

__all__ = [
    "COLUMNS",
    "MODES",
    "SESSION_NOISE",
    "TIMING_COLUMNS",
    "Chain",
    "ExperimentError",
    "check_build",
    "run_chain",
    "sensitivity_kwargs",
    "steering_throughput",
]

# Experiment modes (COORDINATION.md interface 2), in table order.
MODES = ("off", "filter", "full", "lowpass", "no_gate", "no_anticipation", "no_gaze", "assoc_prior", "lean_prior")
SESSION_NOISE = ("new", "same")  # each session of a chain draws new noise of the moment / replays the first's
SWITCHES = ("use_prediction", "anticipation", "gaze_attention")
_ABLATED = {"no_gate": "use_prediction", "no_anticipation": "anticipation", "no_gaze": "gaze_attention"}

# Fitts/ISO 9241-9 effective width: the width holding 96 % of a normal scatter, sqrt(2 pi e) sigma.
EFFECTIVE_WIDTH_PER_SD = math.sqrt(2.0 * math.pi * math.e)  # 4.133

COLUMNS = (
    "profile",
    "seed",
    "session",
    "mode",
    "session_noise",
    "rms_m",
    "p95_m",
    "mean_abs_m",
    "max_m",
    "within_10cm_pct",
    "departures",
    "mean_speed_mps",
    "progress_laps",
    "progress_speed_mps",
    "throughput_per_s",
    "completion_s",
    "collisions",
    "mean_gain",
    "added_lag_ms",
    "lowpass_cutoff_hz",
    "prediction_rmse",
    "constant_rmse",
    "knn_rmse",
    "n_scored",
    "start_perceptual_nodes",
    "wall_s",
    "cpu_s",
)
# The only columns allowed to differ between two runs with the same arguments.
TIMING_COLUMNS = ("wall_s", "cpu_s")


class ExperimentError(Exception):
    """A bad request of the experiment (one line; the command exits 2)."""


def sensitivity_kwargs(mode: str, lowpass_cutoff_hz: float | None = None) -> dict[str, Any]:
    """The ``SensitivityConfig`` fields of an experiment mode (interface 2 of COORDINATION.md)."""
    if mode == "off":
        return {"mode": "off"}
    if mode == "filter":
        return {"mode": "on", **dict.fromkeys(SWITCHES, False)}
    if mode == "full":
        return {"mode": "on", **dict.fromkeys(SWITCHES, True)}
    if mode == "lowpass":
        if lowpass_cutoff_hz is None or not lowpass_cutoff_hz > 0:
            raise ExperimentError(f"mode lowpass needs a positive cutoff, got {lowpass_cutoff_hz}")
        return {"mode": "lowpass", "lowpass_cutoff_hz": float(lowpass_cutoff_hz)}
    if mode in _ABLATED:
        return {"mode": "on", **{s: s != _ABLATED[mode] for s in SWITCHES}}
    if mode == "assoc_prior":  # (b)'s prior from the association's weights, not the samples earlier sessions left
        return {"mode": "on", **dict.fromkeys(SWITCHES, True), "prior_from_samples": False}
    if mode == "lean_prior":  # the samples' prior as at 544faeb: the operator's leans alone, confident by count only
        return {"mode": "on", **dict.fromkeys(SWITCHES, True), "prior_effective": False, "prior_agreement": False}
    raise ExperimentError(f"unknown mode {mode!r} (choose from {', '.join(MODES)})")


def _session_takes_model_dir() -> bool:
    from pacavatar.nodes.session import Session

    return "model_dir" in inspect.signature(Session.__init__).parameters


def check_build(modes: list[str], sessions: int) -> None:
    """Refuse, in one line, a request this build of the project cannot carry out honestly."""
    from pacavatar.act.sensitivity import SensitivityConfig

    have = {f.name for f in dataclasses.fields(SensitivityConfig)}
    for m in modes:
        missing = [k for k in sensitivity_kwargs(m, 1.0) if k not in have]
        if missing:
            raise ExperimentError(f"mode {m} needs SensitivityConfig.{missing[0]}, which this build does not have")
    if sessions > 1 and not _session_takes_model_dir():
        raise ExperimentError("--sessions > 1 needs Session(model_dir=...), which this build does not have")


@dataclass(frozen=True)
class Chain:
    """``sessions`` consecutive sessions of one person (profile, seed) in one mode."""

    profile: str
    seed: int
    mode: str
    sessions: int
    duration_s: float
    scenario: str = ""
    lowpass_cutoffs_hz: tuple[float, ...] = ()  # mode "lowpass": the cutoff of each session
    model_root: str = ""  # keep the model folder under this folder ("" = a temporary folder)
    session_noise: str = "new"  # SESSION_NOISE: session k draws new noise (repeat = k - 1) or replays session 1's
    session_threads: int = 2  # SessionConfig.threads (1: one core per session; the same results)
    on_result: Callable[[Any], object] | None = field(default=None, compare=False)  # each SessionResult, in the worker

    @property
    def key(self) -> tuple[str, int, str]:
        return (self.profile, self.seed, self.mode)

    @property
    def label(self) -> str:
        return f"{self.profile} seed {self.seed} {self.mode}"

    def repeat(self, k: int) -> int:
        """``SessionConfig.repeat`` of session ``k`` (1-based) of the chain."""
        if self.session_noise not in SESSION_NOISE:
            raise ExperimentError(f"session noise {self.session_noise!r} must be one of {', '.join(SESSION_NOISE)}")
        return k - 1 if self.session_noise == "new" else 0


def steering_throughput(progress_speed_mps: float, rms_m: float) -> float:
    """Steering throughput (1/s): progress speed over the effective width 4.133 x RMS deviation.

    The steering law (Accot and Zhai) makes the time through a path of length A and width W
    ``a + b A / W``: the speed a person holds is proportional to the width of the band they
    allow themselves, so ``v / W`` is their rate and driving slower to stay narrower does not
    raise it. ``docs/experiment.md`` gives the argument.
    """
    if not (rms_m > 0 and math.isfinite(progress_speed_mps)):
        return math.nan
    return progress_speed_mps / (EFFECTIVE_WIDTH_PER_SD * rms_m)


def _model_nodes(session: Any) -> float:
    """Perceptual GNG nodes the session's cognition starts with (0 without a loaded model)."""
    cog = session.cognition
    platform = getattr(cog, "platform", None)
    if platform is None:
        return math.nan
    return float(platform.perceptual.n_nodes)


def _scores(cognition: Any) -> dict[str, float]:
    fn = getattr(cognition, "prediction_scores", None)
    sc = fn() if callable(fn) else {}
    return {
        "prediction_rmse": float(sc.get("prediction_rmse", math.nan)),
        "constant_rmse": float(sc.get("constant_rmse", math.nan)),
        "knn_rmse": float(sc.get("knn_rmse", math.nan)),
        "n_scored": int(sc.get("n_scored", 0)),
    }


def _row(
    chain: Chain, k: int, session: Any, result: Any, sens: Any, start_nodes: float, wall: float, cpu: float
) -> dict:
    s = result.metrics.score
    lap_m = float(session.world.line.length_m)
    v_prog = s.progress_laps * lap_m / s.drive_s if s.drive_s > 0 else math.nan
    gains = [
        g
        for t, g, _, _ in result.metrics.sensitivity
        if result.metrics.drive_t0 is not None and t >= result.metrics.drive_t0
    ]
    row = {
        "profile": chain.profile,
        "seed": chain.seed,
        "session": k,
        "mode": chain.mode,
        "session_noise": chain.session_noise,
        "rms_m": s.rms_m,
        "p95_m": s.p95_m,
        "mean_abs_m": s.mean_abs_m,
        "max_m": s.max_m,
        "within_10cm_pct": s.within_10cm_pct,
        "departures": s.departures,
        "mean_speed_mps": s.mean_speed_mps,
        "progress_laps": s.progress_laps,
        "progress_speed_mps": v_prog,
        "throughput_per_s": steering_throughput(v_prog, s.rms_m),
        "completion_s": s.completion_time_s if s.completion_time_s is not None else math.nan,
        "collisions": s.collisions,
        "mean_gain": float(np.mean(gains)) if gains else 1.0,
        "added_lag_ms": sens.mean_added_lag_s * 1000.0,
        "lowpass_cutoff_hz": chain.lowpass_cutoffs_hz[k - 1] if chain.mode == "lowpass" else math.nan,
        **_scores(result.cognition),
        "start_perceptual_nodes": start_nodes,
        "wall_s": wall,
        "cpu_s": cpu,
    }
    return row


def run_chain(chain: Chain) -> list[dict[str, Any]]:
    """Run the chain's sessions in order, each from the previous one's model; one row each."""
    from pacavatar.act.sensitivity import SensitivityConfig, SensitivityControl
    from pacavatar.config import SessionConfig, SystemConfig
    from pacavatar.nodes.session import Session

    if chain.mode == "lowpass" and len(chain.lowpass_cutoffs_hz) != chain.sessions:
        raise ExperimentError(f"{chain.label}: needs one low-pass cutoff per session")
    rows = []
    if chain.model_root:
        folder = Path(chain.model_root) / f"{Path(chain.profile).stem}-seed{chain.seed}-{chain.mode}"
        folder.mkdir(parents=True, exist_ok=True)
        ctx: Any = nullcontext(str(folder))
    else:
        ctx = tempfile.TemporaryDirectory(prefix="pacavatar-chain-")
    with ctx as root:
        model_dir = Path(root) / "model"
        for k in range(1, chain.sessions + 1):
            cutoff = chain.lowpass_cutoffs_hz[k - 1] if chain.mode == "lowpass" else None
            sc = SessionConfig(
                duration_s=chain.duration_s,
                seed=chain.seed,
                repeat=chain.repeat(k),
                profile=chain.profile,
                devices="sim",
                scenario=chain.scenario,
                calib_lean_holds=1,  # the paper's single round of leans (16 s): the experiment compares driving
                threads=chain.session_threads,
            )
            cfg = SystemConfig(session=sc, sensitivity=SensitivityConfig(**sensitivity_kwargs(chain.mode, cutoff)))
            sens = SensitivityControl(cfg.sensitivity)
            w0, c0 = time.perf_counter(), time.process_time()
            extra = {"model_dir": model_dir} if chain.sessions > 1 or _session_takes_model_dir() else {}
            session = Session(cfg, mcap_path=None, sensitivity=sens, **extra)
            start_nodes = _model_nodes(session)
            result = session.run()
            if chain.on_result is not None:  # the clinic's --patient: the session into its database
                chain.on_result(result)
            rows.append(
                _row(chain, k, session, result, sens, start_nodes, time.perf_counter() - w0, time.process_time() - c0)
            )
    return rows
