"""The command line of ``pacavatar experiment`` (see the package docstring)."""

from __future__ import annotations

import argparse
import csv
import datetime as _dt
import functools
import hashlib
import io
import json
import math
import os
import shlex
import subprocess
import sys
import time
from collections.abc import Callable
from pathlib import Path
from typing import Any

import numpy as np

from pacavatar.cliargs import ArgumentParser
from pacavatar.experiment.backends import ChainFailure, make_backend, run_chains
from pacavatar.experiment.chain import (
    COLUMNS,
    MODES,
    SESSION_NOISE,
    Chain,
    ExperimentError,
    check_build,
    run_chain,
)
from pacavatar.experiment.summary import failure_groups, summarise

__all__ = ["Plan", "code_version", "main", "read_results", "write_results"]

ABLATIONS = ("no_gate", "no_anticipation", "no_gaze", "assoc_prior", "lean_prior")
DEFAULT_PROFILES = ("healthy", "essential_tremor", "parkinsonian", "reduced_rom", "hemiparesis", "slow_reaction")
PROG = "pacavatar experiment"
SESSION_THREADS = ("auto", "1", "2")


def session_threads(asked: str, workers: int, cluster: bool = False) -> int:
    """``--session-threads``: 1 or 2 as asked; ``auto``: 1 when the ``workers`` take every CPU of
    this machine (or run on a Ray ``cluster``, whose tasks take a CPU each), since a second thread
    per session then only competes with the other workers; else 2 (as the demo)."""
    if asked != "auto":
        return int(asked)
    cpus = len(os.sched_getaffinity(0)) if hasattr(os, "sched_getaffinity") else (os.cpu_count() or 1)
    return 1 if cluster or workers >= cpus else 2


def _parser() -> argparse.ArgumentParser:
    ap = ArgumentParser(
        prog=PROG,
        description="Sensitivity control and the cognitive model over profiles, seeds, modes and sessions.",
    )
    ap.add_argument(
        "--profiles", default=",".join(DEFAULT_PROFILES), help="comma-separated profile names or TOML files"
    )
    ap.add_argument("--seeds", type=int, default=5, help="seeds per profile (default 5): seeds 0..N-1")
    ap.add_argument(
        "--first-seed",
        type=int,
        default=0,
        metavar="K",
        help="run seeds K..K+N-1 instead of 0..N-1 (develop on other seeds than the reported ones)",
    )
    ap.add_argument(
        "--sessions",
        type=int,
        default=1,
        help="consecutive sessions per person and mode, each from the previous one's model (default 1)",
    )
    ap.add_argument(
        "--session-noise",
        choices=SESSION_NOISE,
        default="new",
        help="new (default): session k of a chain is the same person with new noise of the moment (sway, tremor, "
        "decisions, sensors; SessionConfig.repeat = k-1); same: every session replays session 1's noise",
    )
    ap.add_argument("--modes", default=",".join(MODES), help=f"comma-separated, from {', '.join(MODES)} (default: all)")
    ap.add_argument("--duration", type=float, default=180.0, help="simulated seconds per session")
    ap.add_argument(
        "--jobs",
        type=int,
        default=os.cpu_count() or 1,
        help="worker processes (process backend) or CPUs of the local Ray",
    )
    ap.add_argument(
        "--backend", choices=("process", "ray"), default="process", help="where the chains run (default: process)"
    )
    ap.add_argument(
        "--ray-address",
        default=None,
        metavar="ADDR",
        help="join this Ray cluster (e.g. auto, HOST:6379 or ray://HOST:10001) instead of starting a local Ray",
    )
    ap.add_argument(
        "--session-threads",
        choices=SESSION_THREADS,
        default="auto",
        help="threads per session (SessionConfig.threads; the same results): 2 = the camera's frames on a second "
        "thread, 1 = one core; auto (default): 1 when the workers fill the CPUs (or join a Ray cluster), else 2",
    )
    ap.add_argument("--scenario", default="", help="scenario TOML file (default: the packaged course)")
    ap.add_argument("--out", default="runs/experiment", help="output folder")
    ap.add_argument(
        "--models",
        default="",
        metavar="DIR",
        help="keep each chain's model folder under DIR (default: a temporary folder per chain)",
    )
    ap.add_argument(
        "--write-docs",
        default="",
        metavar="DIR",
        help="also write DIR/experiment.md and the measured ablations of DIR/cognition.md",
    )
    ap.add_argument(
        "--from-run",
        default="",
        metavar="DIR",
        help="run nothing: summarise (and --write-docs) the results.csv of an earlier run",
    )
    ap.add_argument(
        "--ablation-seeds",
        type=int,
        default=None,
        metavar="N",
        help="run no_gate, no_anticipation, no_gaze, assoc_prior and lean_prior on the first N seeds only "
        "(default: every seed)",
    )
    ap.add_argument(
        "--time-budget",
        type=float,
        default=None,
        metavar="MIN",
        help="start no chain after MIN minutes: the running ones finish, the others are reported as not run",
    )
    ap.add_argument("--no-progress", action="store_true")
    return ap


def _modes(text: str) -> list[str]:
    asked = [m.strip() for m in text.split(",") if m.strip()]
    bad = [m for m in asked if m not in MODES]
    if bad:
        raise ExperimentError(f"unknown mode {bad[0]!r} (choose from {', '.join(MODES)})")
    if not asked:
        raise ExperimentError("--modes is empty")
    if "lowpass" in asked and "full" not in asked:
        raise ExperimentError("mode lowpass needs mode full too (its cutoff comes from full's measured lag)")
    return [m for m in MODES if m in asked]


class Plan:
    """The chains of a run, and the low-pass chains released when a profile's ``full`` chains
    are all resolved (their cutoff per session is the equal-lag one for ``full``'s mean lag over
    the seeds that finished)."""

    def __init__(
        self,
        profiles: list[str],
        seeds: int,
        modes: list[str],
        sessions: int,
        duration_s: float,
        scenario: str = "",
        model_root: str = "",
        ablation_seeds: int | None = None,
        on_result: Callable[[Any], object] | None = None,
        session_noise: str = "new",
        first_seed: int = 0,
        session_threads: int = 2,
    ) -> None:
        self.session_noise = session_noise
        self.session_threads = session_threads  # SessionConfig.threads of every session
        self.first_seed = first_seed  # the chains run seeds first_seed .. first_seed + seeds - 1
        self.on_result = on_result  # called with each finished session, in its worker (the clinic's --patient)
        self.profiles, self.seeds, self.modes, self.sessions = profiles, seeds, modes, sessions
        self.duration_s, self.scenario, self.model_root = duration_s, scenario, model_root
        self.ablation_seeds = seeds if ablation_seeds is None else min(seeds, ablation_seeds)
        self._full_rows: dict[tuple[str, int], list[dict[str, Any]]] = {}
        self._full_resolved: dict[str, int] = dict.fromkeys(profiles, 0)

    def chain(self, profile: str, seed: int, mode: str, cutoffs: tuple[float, ...] = ()) -> Chain:
        return Chain(
            profile,
            seed,
            mode,
            self.sessions,
            self.duration_s,
            self.scenario,
            cutoffs,
            self.model_root,
            session_noise=self.session_noise,
            session_threads=self.session_threads,
            on_result=self.on_result,
        )

    def seeds_of(self, mode: str) -> int:
        return self.ablation_seeds if mode in ABLATIONS else self.seeds

    def seed_list(self, mode: str = "full") -> range:
        return range(self.first_seed, self.first_seed + self.seeds_of(mode))

    def initial(self) -> list[Chain]:
        """In order of need: the modes the goals compare (full first), seed by seed, so that a time
        budget leaves whole seeds rather than whole modes; then the ablations, seed by seed. The
        low-pass chains join at the front of the queue once ``full`` has finished for a profile."""
        core = sorted(
            (m for m in self.modes if m not in ABLATIONS + ("lowpass",)), key=lambda m: (m != "full", MODES.index(m))
        )
        ablations = [m for m in self.modes if m in ABLATIONS]
        chains = []
        for group in (core, ablations):
            chains += [
                self.chain(p, s, m)
                for s in self.seed_list()
                for p in self.profiles
                for m in group
                if s in self.seed_list(m)
            ]
        return chains

    @property
    def total_sessions(self) -> int:
        return len(self.profiles) * sum(self.seeds_of(m) for m in self.modes) * self.sessions

    def on_success(self, chain: Chain, rows: list[dict[str, Any]]) -> None:
        if chain.mode == "full":
            self._full_rows[(chain.profile, chain.seed)] = rows

    def follow_up(self, chain: Chain) -> tuple[list[Chain], list[ChainFailure]]:
        if chain.mode != "full" or "lowpass" not in self.modes:
            return [], []
        p = chain.profile
        self._full_resolved[p] += 1
        if self._full_resolved[p] < self.seeds:
            return [], []
        cutoffs = self.lowpass_cutoffs(p)
        if cutoffs is None:
            why = "not run: no full chain of this profile finished, so there is no lag to match"
            return [], [ChainFailure(self.chain(p, s, "lowpass"), 0, why) for s in self.seed_list()]
        return [self.chain(p, s, "lowpass", cutoffs) for s in self.seed_list()], []

    def lowpass_cutoffs(self, profile: str) -> tuple[float, ...] | None:
        from pacavatar.act.sensitivity import equivalent_lowpass_cutoff_hz

        runs = [self._full_rows[(profile, s)] for s in self.seed_list() if (profile, s) in self._full_rows]
        if not runs:
            return None
        lags = [float(np.mean([rows[k]["added_lag_ms"] for rows in runs])) / 1000.0 for k in range(self.sessions)]
        return tuple(equivalent_lowpass_cutoff_hz(max(lag, 1e-4)) for lag in lags)


def code_version() -> dict[str, Any]:
    """The commit the code runs at, the files under ``src/`` that differ from it, and the SHA-256
    of that difference (``git diff HEAD -- src``, kept beside the results as ``uncommitted.diff``).

    A source tree exported for a run (so that edits to the checkout cannot reach a running
    experiment) carries the same record as ``code_version.json`` beside its ``src/``."""
    here = Path(__file__).resolve().parent
    exported = here.parents[2] / "code_version.json"
    if exported.is_file():
        return json.loads(exported.read_text(encoding="utf-8"))

    def git(*a: str, cwd: Path = here) -> str:
        return subprocess.run(["git", *a], cwd=cwd, capture_output=True, text=True, timeout=30, check=True).stdout

    try:
        commit = git("rev-parse", "HEAD").strip()
        top = Path(git("rev-parse", "--show-toplevel").strip())
        st = git("status", "--porcelain", "--", "src", cwd=top)
        diff = git("diff", "HEAD", "--", "src", cwd=top)
    except (OSError, subprocess.SubprocessError):
        return {"commit": "unknown (not a git checkout)", "dirty": [], "diff": ""}
    dirty = sorted(line[3:] for line in st.splitlines() if line.strip() and "__pycache__" not in line)
    new = [top / line[3:] for line in st.splitlines() if line.startswith("?? ") and "__pycache__" not in line]
    for path in new:  # new files are not in git diff HEAD: add them as created from nothing
        for f in (
            sorted(p for p in path.rglob("*") if p.is_file() and "__pycache__" not in p.parts)
            if path.is_dir()
            else [path]
        ):
            cmd = ["git", "diff", "--no-index", "--", "/dev/null", str(f.relative_to(top))]
            diff += subprocess.run(cmd, cwd=top, capture_output=True, text=True, timeout=30).stdout  # exit 1: differs
    return {
        "commit": commit,
        "dirty": dirty,
        "diff": diff,
        "diff_sha256": hashlib.sha256(diff.encode()).hexdigest() if dirty else "",
    }


def _atomic_write(path: Path, text: str) -> None:
    tmp = path.with_name(path.name + ".tmp")
    tmp.write_text(text, encoding="utf-8")
    os.replace(tmp, path)


def _fmt(v: Any) -> str:
    return repr(float(v)) if isinstance(v, float | np.floating) else str(v)


def write_results(rows: list[dict[str, Any]]) -> str:
    """results.csv as text: a fixed column order, rows sorted by profile, seed, session, mode."""
    buf = io.StringIO()
    w = csv.writer(buf, lineterminator="\n")
    w.writerow(COLUMNS)
    for r in rows:
        w.writerow([_fmt(r[c]) for c in COLUMNS])
    return buf.getvalue()


def read_results(path: Path) -> list[dict[str, Any]]:
    with open(path, newline="", encoding="utf-8") as fh:
        rows = list(csv.DictReader(fh))
    for r in rows:
        r.setdefault("session_noise", "same")  # a run from before --session-noise replayed session 1's noise
        for k, v in r.items():
            if k in ("profile", "mode", "session_noise"):
                continue
            r[k] = int(float(v)) if k in ("seed", "session", "departures", "collisions", "n_scored") else float(v)
    return rows


def _sort(rows: list[dict[str, Any]], profiles: list[str]) -> list[dict[str, Any]]:
    return sorted(
        rows, key=lambda r: (profiles.index(r["profile"]), int(r["seed"]), int(r["session"]), MODES.index(r["mode"]))
    )


def _finite_mean(v: list[float]) -> float:
    a = np.asarray(v, dtype=float)
    a = a[np.isfinite(a)]
    return float(a.mean()) if len(a) else math.nan


def _plots(rows: list[dict[str, Any]], profiles: list[str]) -> str:
    import base64

    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    from pacavatar.experiment.summary import group

    g = group(rows)
    sessions = sorted({int(r["session"]) for r in rows})
    modes = [m for m in MODES if any(r["mode"] == m for r in rows)]
    html = []
    for key, label, scale in (
        ("rms_m", "RMS lateral deviation [cm]", 100.0),
        ("throughput_per_s", "steering throughput [1/s]", 1.0),
        ("mean_speed_mps", "mean speed [m/s]", 1.0),
    ):
        fig, axes = plt.subplots(1, len(profiles), figsize=(3.2 * len(profiles), 3.0), squeeze=False, sharey=True)
        for ax, p in zip(axes[0], profiles):
            for m in modes:
                mu = [_finite_mean([float(r[key]) * scale for r in g.get((p, k, m), [])]) for k in sessions]
                ax.plot(sessions, mu, marker="o", label=m)
            ax.set_title(p, fontsize=9)
            ax.set_xlabel("session")
            ax.set_xticks(sessions)
        axes[0][0].set_ylabel(label)
        axes[0][-1].legend(fontsize=7)
        buf = io.BytesIO()
        fig.savefig(buf, format="png", dpi=80, bbox_inches="tight")
        plt.close(fig)
        html.append(f'<h2>{label}</h2><img src="data:image/png;base64,{base64.b64encode(buf.getvalue()).decode()}">')
    return "".join(html)


def _head(meta: dict[str, Any]) -> str:
    a = meta["args"]
    k = int(a.get("first_seed", 0))
    return (
        f"{len(meta['profiles'])} profiles x {a['seeds']} seeds ({k}..{k + a['seeds'] - 1}) x {a['sessions']} sessions"
        f" x {len(meta['modes'])} "
        "modes "
        f"({', '.join(meta['modes'])}), {a['duration']:g} s sessions, session noise {a.get('session_noise', 'same')}, "
        f"backend {a['backend']}, commit "
        f"{meta['commit'][:10]}"
        + (f"; ablations on seeds {k}..{k + a['ablation_seeds'] - 1}" if a.get("ablation_seeds") else "")
        + "\n\n"
    )


def _validate(args: argparse.Namespace) -> tuple[list[str], list[str]]:
    from pacavatar.world.patient import ProfileError, load_profile

    modes = _modes(args.modes)
    if args.sessions < 1:
        raise ExperimentError(f"--sessions must be >= 1, got {args.sessions}")
    if args.seeds < 1:
        raise ExperimentError(f"--seeds must be >= 1, got {args.seeds}")
    from pacavatar.config import MAX_SEED

    if not 0 <= args.first_seed <= MAX_SEED - args.seeds + 1:
        raise ExperimentError(f"--first-seed must be in 0..{MAX_SEED - args.seeds + 1}, got {args.first_seed}")
    if not (args.duration > 0 and math.isfinite(args.duration)):
        raise ExperimentError(f"--duration must be > 0, got {args.duration}")
    if args.jobs < 1:
        raise ExperimentError(f"--jobs must be >= 1, got {args.jobs}")
    if args.ablation_seeds is not None and not 1 <= args.ablation_seeds <= args.seeds:
        raise ExperimentError(f"--ablation-seeds must be in 1..--seeds ({args.seeds}), got {args.ablation_seeds}")
    if args.time_budget is not None and not args.time_budget > 0:
        raise ExperimentError(f"--time-budget must be > 0 minutes, got {args.time_budget}")
    if args.ray_address and args.backend != "ray":
        raise ExperimentError("--ray-address needs --backend ray")
    profiles = [p.strip() for p in args.profiles.split(",") if p.strip()]
    if not profiles:
        raise ExperimentError("--profiles is empty")
    try:
        for p in profiles:
            load_profile(p)
    except ProfileError as exc:
        raise ExperimentError(str(exc)) from exc
    from pacavatar.config import ConfigError, SessionConfig, check_output_dir
    from pacavatar.world.scenario import ScenarioError, load_scenario

    try:
        load_scenario(args.scenario or None)  # bad input is found before any worker starts
        SessionConfig(duration_s=args.duration)
        check_output_dir(args.out, "--out")
    except (ScenarioError, ConfigError) as exc:
        raise ExperimentError(str(exc)) from exc
    except (OSError, ValueError) as exc:
        raise ExperimentError(f"scenario {args.scenario}: {exc}") from exc
    if args.write_docs and not Path(args.write_docs).is_dir():
        raise ExperimentError(f"--write-docs {args.write_docs} is not a folder")
    check_build(modes, args.sessions)
    return profiles, modes


def _from_run(args: argparse.Namespace, argv: list[str]) -> int:
    from pacavatar.experiment import docs

    d = Path(args.from_run)
    if not (d / "results.csv").is_file() or not (d / "run.json").is_file():
        print(f"{PROG}: error: {d} has no results.csv and run.json", file=sys.stderr)
        return 2
    meta = json.loads((d / "run.json").read_text(encoding="utf-8"))
    meta["rendered_by"] = (
        shlex.join(["pacavatar", "experiment", *argv]) + f" (at commit {code_version()['commit'][:10]})"
    )
    rows = read_results(d / "results.csv")
    a = meta["args"]
    failures = [
        ChainFailure(Chain(f["profile"], f["seed"], f["mode"], a["sessions"], a["duration"]), f["attempts"], f["error"])
        for f in meta.get("failures", [])
    ]
    text = _head(meta) + summarise(rows, meta["profiles"], failures)
    print(text)
    if args.write_docs:
        print("\n".join(docs.write_docs(Path(args.write_docs), rows, meta, text)))
    return 1 if meta.get("failures") else 0


def main(argv: list[str] | None = None, hook: Any = None) -> int:
    """``pacavatar experiment ...``; ``hook`` (a ``nodes.hooks.SessionHook``: the clinic's
    ``--patient``, issue 12) adds its options, checks them, and takes each finished session in
    the worker that ran it."""
    argv = list(sys.argv[1:] if argv is None else argv)
    parser = _parser()
    if hook is not None:
        hook.add_arguments(parser)
    try:
        args = parser.parse_args(argv)
    except SystemExit as exc:  # --help (0) or a bad option (2, one line from cliargs.ArgumentParser)
        return int(exc.code or 0)
    if args.from_run:
        return _from_run(args, argv)
    progress = {"done": 0, "total": 0}
    try:
        return _run(args, argv, progress, hook)
    except KeyboardInterrupt:
        print(
            f"{PROG}: cancelled after {progress['done']} of {progress['total']} sessions; nothing written",
            file=sys.stderr,
        )
        return 130


def _run(args: argparse.Namespace, argv: list[str], progress: dict[str, int], hook: Any = None) -> int:
    try:
        profiles, modes = _validate(args)
        if hook is not None and (err := hook.check(args)) is not None:
            raise ExperimentError(err)
        t_start = time.monotonic()
        backend = make_backend(args.backend, args.jobs, args.ray_address)
        backend.start()  # the workers import the session code and load the kernels before the first chain
        startup_s = time.monotonic() - t_start
    except ExperimentError as exc:
        print(f"{PROG}: error: {exc}", file=sys.stderr)
        return 2
    version = code_version()
    on_result = functools.partial(hook.finished, args) if hook is not None else None
    plan = Plan(
        profiles,
        args.seeds,
        modes,
        args.sessions,
        args.duration,
        args.scenario,
        args.models,
        args.ablation_seeds,
        on_result,
        args.session_noise,
        args.first_seed,
        session_threads(args.session_threads, backend.workers, cluster=bool(args.ray_address)),
    )
    progress["total"] = plan.total_sessions
    from tqdm import tqdm

    bar = tqdm(total=plan.total_sessions, unit="session", disable=args.no_progress, desc=f"experiment ({backend.name})")

    def done(chain: Chain, rows: list[dict[str, Any]]) -> None:
        plan.on_success(chain, rows)
        bar.update(len(rows))
        progress["done"] += len(rows)

    started = _dt.datetime.now(_dt.UTC)
    deadline = None if args.time_budget is None else time.monotonic() + 60.0 * args.time_budget
    timing: dict[str, float] = {}
    try:
        results, failures = run_chains(
            backend,
            run_chain,
            plan.initial(),
            plan.follow_up,
            retries=1,
            on_success=done,
            max_in_flight=backend.workers,
            deadline=deadline,
            timing=timing,
        )
    finally:
        bar.close()
    rows = _sort([r for rs in results.values() for r in rs], profiles)
    meta = {
        "command": shlex.join(["pacavatar", "experiment", *argv]),
        "commit": version["commit"],
        "dirty": version["dirty"],
        "diff_sha256": version.get("diff_sha256", ""),
        "started_utc": started.isoformat(timespec="seconds"),
        "wall_s": time.monotonic() - t_start,  # the whole run: start-up, chains, shut-down
        "startup_s": startup_s,  # the backend and its workers ready (Ray started, each worker preloaded)
        "chains_s": timing.get("last_resolved", 0.0) - timing.get("first_submit", 0.0),  # first chain in, last out
        # the same span on this machine's time.monotonic() (the bench's per-process CPU over the chains)
        "chains_monotonic_s": [timing.get("first_submit", 0.0), timing.get("last_resolved", 0.0)],
        "profiles": profiles,
        "modes": modes,
        "args": {
            k: getattr(args, k)
            for k in (
                "seeds",
                "sessions",
                "duration",
                "jobs",
                "backend",
                "ray_address",
                "scenario",
                "ablation_seeds",
                "time_budget",
                "session_noise",
                "first_seed",
                "session_threads",
            )
        },
        "session_threads": plan.session_threads,  # what --session-threads gave each session (SessionConfig.threads)
        "workers": backend.workers,
        "worker_niceness": backend.worker_niceness,  # what the workers ran at (Ray's own default is 15)
        "failures": [
            {
                "profile": f.chain.profile,
                "seed": f.chain.seed,
                "mode": f.chain.mode,
                "attempts": f.attempts,
                "error": f.error,
            }
            for f in failures
        ],
    }
    text = _head(meta) + summarise(rows, profiles, failures)
    out = Path(args.out)
    out.mkdir(parents=True, exist_ok=True)
    _atomic_write(out / "results.csv", write_results(rows))
    _atomic_write(out / "summary.md", text)
    _atomic_write(out / "run.json", json.dumps(meta, indent=1) + "\n")
    if version.get("diff"):
        _atomic_write(out / "uncommitted.diff", version["diff"])
    if rows:
        _atomic_write(
            out / "experiment.html",
            "<!doctype html><html><head><meta charset='utf-8'><title>pacavatar experiment</title></head>"
            "<body style='font-family:system-ui;max-width:1400px;margin:auto'><h1>Sensitivity control and the "
            "cognitive model</h1>"
            f"<pre>{text}</pre>{_plots(rows, profiles)}</body></html>",
        )
    print(text)
    print(f"results: {out / 'results.csv'}\nsummary: {out / 'summary.md'}\nplots:   {out / 'experiment.html'}")
    if args.write_docs:
        from pacavatar.experiment import docs

        print("\n".join(docs.write_docs(Path(args.write_docs), rows, meta, text)))
    if failures:
        groups = "; ".join(f"{p} {m} seed(s) {s}: {why}" for p, s, m, _, why in failure_groups(failures))
        print(f"{PROG}: {len(failures)} chain(s) failed or did not run: {groups}", file=sys.stderr)
        return 1
    return 0
