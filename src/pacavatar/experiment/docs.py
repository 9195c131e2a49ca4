"""``docs/experiment.md`` and the measured-ablations section of ``docs/cognition.md``, written from
a run by ``pacavatar experiment ... --write-docs docs`` (or from an earlier run's folder with
``--from-run DIR --write-docs docs``). Everything in the two texts that depends on the numbers is
generated from them, so the files never describe a run other than the one they show."""

from __future__ import annotations

import math
import os
from pathlib import Path
from typing import Any

from pacavatar.experiment.chain import MODES
from pacavatar.experiment.summary import ablation_table, compare, goal_verdicts, group, prediction_table

__all__ = ["BEGIN", "END", "ablations_section", "experiment_md", "write_docs"]

BEGIN = "<!-- BEGIN measured ablations: written by `pacavatar experiment --write-docs`, do not edit by hand -->"
END = "<!-- END measured ablations -->"

MODE_TEXT = {
    "off": 'plain equation (1): the lean drives the robot as measured (`SensitivityConfig(mode="off")`)',
    "filter": (
        'the adaptive tremor filter with no prediction (`mode="on"`, `use_prediction`, `anticipation`, '
        "`gaze_attention` all off)"
    ),
    "full": (
        "everything: the filter gated by the place-specific prediction, anticipation, gaze as attention "
        '(`mode="on"`, all three on)'
    ),
    "lowpass": (
        "a fixed first-order low-pass whose mean added lag equals `full`'s measured mean lag for that profile "
        "and session"
    ),
    "no_gate": "`full` without gating intended vs involuntary movement by the prediction (`use_prediction=False`)",
    "no_anticipation": (
        "`full` without the shared control: no feedforward of the turn earlier sessions made at the place "
        "reached after the reaction time (`anticipation=False`)"
    ),
    "no_gaze": (
        "`full` without gaze attention: the feedforward is read straight ahead, not on the way to the attentional "
        "point (`gaze_attention=False`)"
    ),
    "assoc_prior": (
        "`full` with the feedforward's prior read from the association's weights, not from the (place, lean) "
        "samples earlier sessions left (`prior_from_samples=False`)"
    ),
    "lean_prior": (
        "`full` with the samples' prior of the operator's leans alone, not adding back what the feedforward "
        "turned, and confident by the count of passes, not by the agreement of the sessions "
        "(`prior_effective=False`, `prior_agreement=False`)"
    ),
}


def _commit_line(meta: dict[str, Any]) -> str:
    dirty = meta.get("dirty") or []
    sha = meta.get("diff_sha256", "")
    kept = f" (the diff is kept beside the results as `uncommitted.diff`, SHA-256 `{sha[:16]}`)" if sha else ""
    changed = ", ".join(f"`{d}`" for d in dirty)
    extra = f", plus uncommitted changes to {changed}{kept}" if dirty else " (no uncommitted changes under `src/`)"
    return f"commit `{meta['commit']}`{extra}"


def _by_goal(verdicts: list[dict[str, Any]]) -> list[str]:
    """'goal: profile (sessions), ...' for a list of verdicts."""
    out: dict[str, dict[str, list[str]]] = {}
    for x in verdicts:
        out.setdefault(x["goal"], {}).setdefault(x["profile"], []).append(str(x["session"]))
    return [
        f"{goal}: " + ", ".join(f"{p} (session {', '.join(ks)})" for p, ks in profs.items())
        for goal, profs in out.items()
    ]


def _reading(rows: list[dict[str, Any]], meta: dict[str, Any]) -> list[str]:
    """Sentences generated from the numbers: the goals met and missed, and where a plain RMS gain
    over `filter` or `off` disappears at matched speed (driving slower, not steering better)."""
    v = goal_verdicts(rows, meta["profiles"])
    met = _by_goal([x for x in v if x["met"] is True])
    missed = [f"{x['goal']} ({x['profile']}, session {x['session']}: {x['measured']})" for x in v if x["met"] is False]
    other = [x for x in v if x["met"] is None]
    n_met = sum(1 for x in v if x["met"] is True)
    out = [
        f"* Goals met: {n_met} of {len(v)} (goal x profile x session)" + (": " + "; ".join(met) if met else "") + ".",
        f"* Goals **not met**: {len(missed)}" + (": " + "; ".join(missed) if missed else "") + ".",
        f"* Not tested or not established in this run: {len(other)}"
        + (" (" + "; ".join(sorted({f"{x['goal']}: {x['verdict']}" for x in other})) + ")" if other else "")
        + ".",
    ]
    g = group(rows)
    slower = []
    for p in meta["profiles"]:
        for k in sorted({int(r["session"]) for r in rows}):
            for m in MODES:
                for ref in ("filter", "off"):
                    if m == ref:
                        continue
                    c = compare(g, p, k, m, ref)
                    if (
                        c
                        and math.isfinite(c.rms_change)
                        and math.isfinite(c.matched_change)
                        and c.rms_change < 0 <= c.matched_change
                    ):
                        slower.append(
                            f"{p} session {k} {m} vs {ref} ({100 * c.rms_change:+.1f} % plain, "
                            f"{100 * c.matched_change:+.1f} % matched)"
                        )
    out.append(
        "* Lower deviation that is only slower driving (better in plain RMS, not at matched speed): "
        + ("; ".join(slower) if slower else "none")
        + "."
    )
    if meta.get("failures"):
        n_run = sum(1 for f in meta["failures"] if f["attempts"] > 0)
        out.append(
            f"* **{len(meta['failures'])} chain(s) are missing from the tables** ({n_run} failed twice, "
            f"{len(meta['failures']) - n_run} did not run): see the last table of the results."
        )
    return out


_DESIGN = """\
**Consecutive sessions.** One chain of sessions per profile x seed x mode is one task: session 1 starts with no
model, each later session loads the model folder the previous session of the same chain saved
(`Session(..., model_dir=...)`: both GNGs, the network and its weights, the association, the calibration, the
SLAM map) and keeps learning on top of it. Every session of a chain has the same seed, so the person (their drawn
parameters, their mattress) and the course are the same. With `--session-noise new` (the default) session k draws
new noise of the moment (sway, tremor, decisions, sensors: `SessionConfig.repeat = k - 1`), as a person coming
back does not repeat themselves; with `same` the noise is replayed too, the only thing that differs between
sessions is what was learnt before, and `off` (the model learnt but not used) drives identically in every
session (a check that nothing else carries over). Each mode learns from its own driving. The low-pass
cutoff of session k is the equal-lag one for `full`'s mean added lag over the seeds at session k
(`equivalent_lowpass_cutoff_hz`).

**Deviation at matched speed.** A mode that lowers the gain drives slower, and slower driving lowers the
deviation by itself. The steering law (Accot and Zhai 1997: steering through a path of length A within a band of
width W takes `a + b A / W`) says the speed a person holds is proportional to the band they allow themselves: at
a fixed skill the deviation grows in proportion to the speed. So each comparison is also made at the
reference's speed, seed by seed, `mean_s(rms_m,s * v_ref,s / v_m,s) / mean_s(rms_ref,s) - 1`, with `v` the
progress speed along the line (laps x lap length / driving time: wandering is not speed). Equivalently, the
steering throughput `v / (4.133 rms)` (`throughput_per_s`; 4.133 sigma is the effective width of ISO 9241-9's
Fitts throughput) is compared. A negative change "at matched speed" is better steering whatever the speed; a
plain RMS gain that turns positive at matched speed is listed below as slower driving, not better steering. The
proportionality is the law's long-path limit; if in this simulation the deviation grows less than in proportion
to speed, the matched comparison favours the faster mode, which is why the goals also check the literal "at a
mean speed no lower than filter's".

**Prediction scores** (`prediction_rmse`, `constant_rmse`, `knn_rmse`: `CognitionNode.prediction_scores()`,
defined in `docs/cognition.md`) are causal and held out: each lean is predicted before it is seen, by the model,
by the session-mean lean so far, and by a k-nearest-neighbour regression from place to lean over the same
samples."""

_RUNNING = """\
## Running it

```
pacavatar experiment --profiles healthy,essential_tremor --seeds 5 --sessions 3 --duration 120 --jobs 2
pacavatar experiment --modes off,filter,full --sessions 2 ...        # a subset of the modes (lowpass needs full)
pacavatar experiment --ablation-seeds 2 ...                          # no_gate/no_anticipation/no_gaze on 2 seeds
pacavatar experiment --seeds 5 --first-seed 5 ...                    # seeds 5..9 (develop off the reported 0..4)
pacavatar experiment --time-budget 30 ...                            # start no chain after 30 min; say what did not run
pacavatar experiment --backend ray ...                               # a local Ray with --jobs CPUs, started and stopped
pacavatar experiment --backend ray --ray-address auto ...            # the Ray cluster this machine belongs to
pacavatar experiment --backend ray --ray-address ray://HEAD:10001    # a remote cluster, through Ray Client
pacavatar experiment --from-run runs/experiment --write-docs docs    # re-render the docs from a finished run
```

The process backend needs nothing beyond the package; Ray is the optional extra `pip install 'pacavatar[ray]'`.
Each chain is one task (one CPU), at most one per worker in flight, in order of need (`full` first, since the
low-pass waits for its lag; then the modes the goals compare, seed by seed; the ablations last). A chain's model
folder is a temporary folder on the worker that runs it, so no shared disk is needed and only the rows travel
back. The same arguments give the same `results.csv` on both backends, byte for byte apart from `wall_s` and
`cpu_s` (`tests/test_experiment.py`). A failed chain is retried once from its first session; if it fails again it
is listed in `summary.md` and on stderr, its rows are missing, and the exit code is 1. Ctrl-C cancels the queued
chains, stops the running ones, writes nothing and exits 130.
Before the first chain every worker is made ready, the same way on both backends: it imports the session code
and loads the numba kernels from their cache (the process backend does it once in the parent and forks its
workers from it; Ray runs one warm-up task per CPU, and the workers that ran them then take the chains).
`run.json` keeps that start-up (`startup_s`) apart from the chains' time, first chain submitted to last one back
(`chains_s`: the part that scales with workers, `bench/bench_experiment.py`), and the whole run (`wall_s`).
The workers run at the same priority on both backends, the niceness of the command: Ray's own default adds 15 to
its workers' niceness, so that any other process of the run or of the same session (Ray's daemons, the driver)
takes a core from a worker whenever it wakes; a local Ray is therefore started with `worker_niceness` 0, and
`run.json` keeps what the workers ran at (`worker_niceness`). A session makes its camera frames on a second thread
(`SessionConfig.threads` 2, as the demo); with `--session-threads auto` (the default) each session runs on one
thread when the workers fill the machine's CPUs or join a Ray cluster (each frame made when it is handed out:
the same `results.csv`), so that two workers on two cores do not share them with two more threads;
`run.json` keeps what the sessions ran with (`session_threads`).

**On an existing Ray cluster.** Install the same commit of the project on every node, into the Python the
cluster runs (`pip install '.[ray]'`; the numba kernels compile once per node on first use, about a minute),
start the cluster as usual (`ray start --head` on one machine, `ray start --address HEAD:6379` on the others),
and run the experiment on any node with `--ray-address auto`, or from outside the cluster with
`--ray-address ray://HEAD:10001` (the head's Ray Client port). `--jobs` then has no effect: the cluster's CPUs
decide how many chains run at once, and the workers keep the cluster's niceness (Ray's 15 unless the nodes were
started with `RAY_worker_niceness=0 ray start ...`). The results are written on the machine that ran the command.
A cluster whose workers cannot import the project stops the run before any chain, with one line; an address where
nothing answers gives one line and exit code 2 within seconds."""


def experiment_md(rows: list[dict[str, Any]], meta: dict[str, Any], summary_text: str) -> str:
    a = meta["args"]
    modes = meta["modes"]
    course = f"course `{a['scenario']}`" if a["scenario"] else "packaged course"
    abl = a.get("ablation_seeds")
    k = int(a.get("first_seed", 0))
    abl_text = (
        f" The ablations (`no_gate`, `no_anticipation`, `no_gaze`, `assoc_prior`, `lean_prior`) ran on seeds"
        f" {k}..{k + abl - 1} only."
        if abl
        else ""
    )
    budget = f" The run had a time budget of {a['time_budget']:g} min." if a.get("time_budget") else ""
    lines = [
        "# The experiment: does the cognitive model earn its place?",
        "",
        f"This file is generated: `{meta['command']}` ran the experiment it reports, at {_commit_line(meta)},"
        + (f" and `{meta['rendered_by']}` wrote this file from that run's folder" if meta.get("rendered_by") else ""),
        (
            f"started {meta['started_utc']}, {meta['wall_s'] / 60:.1f} min wall on {meta['workers']} workers "
            f"(backend `{a['backend']}`). Regenerate it with the same command (or from an existing run folder with"
        ),
        "`pacavatar experiment --from-run RUN_DIR --write-docs docs`); do not edit it by hand.",
        "",
        "## What is compared",
        "",
        f"Each simulated person (a profile drawn with a seed: {', '.join(meta['profiles'])};",
        f"seeds {k}..{k + a['seeds'] - 1})",
        f"drives the {course} in {a['sessions']} consecutive session(s) of {a['duration']:g} s (16 s of calibration,",
        f"then driving), in each mode.{abl_text}{budget}",
        "",
        "| mode | what drives the robot |",
        "|---|---|",
        *[f"| `{m}` | {MODE_TEXT[m]} |" for m in modes],
        "",
        _DESIGN,
        "",
        "## Results",
        "",
        summary_text.rstrip(),
        "",
        "## What the numbers say (generated from them)",
        "",
        *_reading(rows, meta),
        "",
        "`results.csv` (one row per profile x seed x session x mode) has, besides the tables' columns, the departures,",
        "lap time, mean gain, added lag, low-pass cutoff, samples scored, the perceptual nodes the session started",
        "with (0 in session 1, the loaded model's in later ones) and the timing columns `wall_s` and `cpu_s`, the only",
        "columns that differ between two runs with the same arguments, on either backend.",
        "",
        _RUNNING,
        "",
    ]
    return "\n".join(lines)


def ablations_section(rows: list[dict[str, Any]], meta: dict[str, Any]) -> str:
    abl = ablation_table(rows, meta["profiles"])
    body = [
        BEGIN,
        "## Measured ablations",
        "",
        (
            f"From `{meta['command']}` at {_commit_line(meta)} ({meta['started_utc']}; all tables and the reading in "
            "`docs/experiment.md`). Each cell is the mode that removes one use of the prediction against `full`, "
            "same person, world "
            "and session index, mean over the seeds both finished: plain RMS change, then the change at `full`'s "
            "speed (the "
            "steering-law correction of `docs/experiment.md`). Positive = worse without it, i.e. the switch helps."
        ),
        "",
        abl
        if abl
        else "This run did not include the ablation modes (`no_gate`, `no_anticipation`, `no_gaze`, `assoc_prior`, "
        "`lean_prior`).",
        "",
        "The prediction against its two baselines in the same run (mode `full`):",
        "",
        prediction_table(rows, meta["profiles"]),
        END,
    ]
    return "\n".join(body) + "\n"


def _replace_section(text: str, section: str) -> str:
    i, j = text.find(BEGIN), text.find(END)
    if i >= 0 and j > i:
        return text[:i] + section.rstrip("\n") + text[j + len(END) :]
    return text.rstrip("\n") + "\n\n" + section


def _write(path: Path, text: str) -> None:
    tmp = path.with_name(path.name + ".tmp")
    tmp.write_text(text, encoding="utf-8")
    os.replace(tmp, path)


def write_docs(docs_dir: Path, rows: list[dict[str, Any]], meta: dict[str, Any], summary_text: str) -> list[str]:
    """Write ``experiment.md`` and the ablations section of ``cognition.md`` (the rest of that file
    is left as it is); returns what was written, one line each."""
    exp = docs_dir / "experiment.md"
    _write(exp, experiment_md(rows, meta, summary_text))
    cog = docs_dir / "cognition.md"
    old = cog.read_text(encoding="utf-8") if cog.exists() else "# The cognitive platform\n"
    _write(cog, _replace_section(old, ablations_section(rows, meta)))
    return [f"docs:    {exp}", f"docs:    {cog} (section: measured ablations)"]
