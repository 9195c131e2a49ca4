"""pacavatar experiment: modes, consecutive sessions through the model folder, the columns, the
matched-speed measure, the goal verdicts, the two backends (same bytes, retry, Ctrl-C) and bad
input."""

import csv
import io
import json
import math
import os
import shutil
import signal
import subprocess
import sys
import tempfile
import time
import uuid
from pathlib import Path
from types import SimpleNamespace

import pytest

from pacavatar.act.sensitivity import equivalent_lowpass_cutoff_hz
from pacavatar.experiment import COLUMNS, MODES, TIMING_COLUMNS, Chain, main, run_chain
from pacavatar.experiment.backends import ChainFailure, ProcessBackend, RayBackend, run_chains
from pacavatar.experiment.chain import ExperimentError, sensitivity_kwargs, steering_throughput
from pacavatar.experiment.cli import Plan, read_results, session_threads, write_results
from pacavatar.experiment.docs import BEGIN, END, write_docs
from pacavatar.experiment.summary import compare, goal_verdicts, group, summarise

SRC = str(Path(__file__).resolve().parents[1] / "src")
NEEDED = [
    "profile",
    "seed",
    "session",
    "mode",
    "rms_m",
    "p95_m",
    "mean_speed_mps",
    "progress_laps",
    "collisions",
    "prediction_rmse",
    "constant_rmse",
    "knn_rmse",
]


# -- modes --------------------------------------------------------------------------------------
def test_each_mode_is_the_sensitivity_config_of_interface_2():
    sw = ("use_prediction", "anticipation", "gaze_attention")
    assert sensitivity_kwargs("off") == {"mode": "off"}
    assert sensitivity_kwargs("filter") == {"mode": "on", **dict.fromkeys(sw, False)}
    assert sensitivity_kwargs("full") == {"mode": "on", **dict.fromkeys(sw, True)}
    assert sensitivity_kwargs("lowpass", 2.5) == {"mode": "lowpass", "lowpass_cutoff_hz": 2.5}
    for mode, off in (
        ("no_gate", "use_prediction"),
        ("no_anticipation", "anticipation"),
        ("no_gaze", "gaze_attention"),
    ):
        kw = sensitivity_kwargs(mode)
        assert kw["mode"] == "on" and [s for s in sw if not kw[s]] == [off]
    # full with (b)'s prior from the association instead of the samples
    assert sensitivity_kwargs("assoc_prior") == {"mode": "on", **dict.fromkeys(sw, True), "prior_from_samples": False}
    # full with the samples' prior of the leans alone, confident by count (the behaviour at 544faeb)
    lean = {"mode": "on", **dict.fromkeys(sw, True), "prior_effective": False, "prior_agreement": False}
    assert sensitivity_kwargs("lean_prior") == lean
    assert MODES == ("off", "filter", "full", "lowpass", "no_gate", "no_anticipation", "no_gaze", "assoc_prior",
                     "lean_prior")  # fmt: skip


# -- bad input ----------------------------------------------------------------------------------
@pytest.mark.parametrize(
    "args, word",
    [
        (["--modes", "off,bogus"], "bogus"),
        (["--sessions", "0"], "--sessions"),
        (["--sessions", "two"], "--sessions"),
        (["--seeds", "0"], "--seeds"),
        (["--duration", "-1"], "--duration"),
        (["--modes", "lowpass"], "full"),
        (["--backend", "spark"], "spark"),
        (["--ray-address", "auto"], "--backend ray"),
        (["--profiles", "nobody"], "nobody"),
        (["--seeds", "2", "--ablation-seeds", "3"], "--ablation-seeds"),
        (["--time-budget", "0"], "--time-budget"),
        (["--session-noise", "fresh"], "--session-noise"),
        (["--first-seed", "-1"], "--first-seed"),
        (["--session-threads", "3"], "--session-threads"),
    ],
)
def test_bad_input_is_one_line_and_exit_2_and_writes_nothing(tmp_path, capsys, args, word):
    out = tmp_path / "x"
    assert main([*args, "--out", str(out), "--no-progress"]) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and err[0].startswith("pacavatar experiment: error:") and word in err[0], err
    assert not out.exists()


def test_bad_input_through_the_installed_command_line(tmp_path):
    p = subprocess.run(
        [sys.executable, "-m", "pacavatar.cli", "experiment", "--sessions", "0", "--out", str(tmp_path / "x")],
        capture_output=True,
        text=True,
        env={**os.environ, "PYTHONPATH": SRC},
        timeout=120,
    )
    assert p.returncode == 2 and len(p.stderr.strip().splitlines()) == 1 and "--sessions" in p.stderr


def test_the_options_are_there():
    p = subprocess.run(
        [sys.executable, "-m", "pacavatar.experiment", "--help"],
        capture_output=True,
        text=True,
        env={**os.environ, "PYTHONPATH": SRC},
        timeout=120,
    )
    assert p.returncode == 0
    for opt in (
        "--sessions",
        "--modes",
        "--backend",
        "--ray-address",
        "--profiles",
        "--seeds",
        "--duration",
        "--jobs",
        "--scenario",
        "--out",
        "--no-progress",
        "--write-docs",
        "--session-noise",
        "--session-threads",
    ):
        assert opt in p.stdout, opt


# -- the plan: low-pass after full, at full's lag per session ------------------------------------
def _fake_rows(chain, lags_ms):
    return [{"added_lag_ms": lag, "session": k + 1} for k, lag in enumerate(lags_ms)]


def test_the_lowpass_chains_wait_for_full_and_match_its_lag_per_session():
    plan = Plan(["p"], 2, ["off", "full", "lowpass"], 2, 30.0)
    first = plan.initial()
    assert [(c.mode, c.seed) for c in first] == [("full", 0), ("off", 0), ("full", 1), ("off", 1)]  # no lowpass yet
    assert all(c.sessions == 2 for c in first)
    plan.on_success(first[0], _fake_rows(first[0], [100.0, 60.0]))
    assert plan.follow_up(first[0]) == ([], [])  # one of two full chains resolved: not yet
    assert plan.follow_up(first[1]) == ([], [])  # off does not release anything
    plan.on_success(first[2], _fake_rows(first[2], [140.0, 80.0]))
    more, failed = plan.follow_up(first[2])
    assert not failed and [(c.mode, c.seed) for c in more] == [("lowpass", 0), ("lowpass", 1)]
    assert more[0].lowpass_cutoffs_hz == pytest.approx(
        (equivalent_lowpass_cutoff_hz(0.12), equivalent_lowpass_cutoff_hz(0.07))
    )


def test_ablations_can_run_on_fewer_seeds_and_come_after_what_the_goals_need():
    plan = Plan(["a", "b"], 3, ["off", "filter", "full", "no_gate", "no_gaze"], 2, 30.0, ablation_seeds=1)
    order = [(c.mode, c.profile, c.seed) for c in plan.initial()]
    # seed by seed (a time budget then leaves whole seeds), full first within a seed
    assert order[:6] == [
        ("full", "a", 0),
        ("off", "a", 0),
        ("filter", "a", 0),
        ("full", "b", 0),
        ("off", "b", 0),
        ("filter", "b", 0),
    ]
    assert order[6] == ("full", "a", 1) and len(order) == 3 * 3 * 2 + 2 * 2
    assert order[-4:] == [("no_gate", "a", 0), ("no_gaze", "a", 0), ("no_gate", "b", 0), ("no_gaze", "b", 0)]
    assert plan.total_sessions == len(order) * 2


def test_first_seed_shifts_every_chain_and_the_ablations_take_the_first_of_those_seeds():
    plan = Plan(["a"], 2, ["full", "no_gate", "lowpass"], 1, 30.0, ablation_seeds=1, first_seed=5)
    assert [(c.mode, c.seed) for c in plan.initial()] == [("full", 5), ("full", 6), ("no_gate", 5)]
    rows = {5: [{"added_lag_ms": 100.0}], 6: [{"added_lag_ms": 100.0}]}
    more = []
    for c in plan.initial()[:2]:
        plan.on_success(c, rows[c.seed])
        more += plan.follow_up(c)[0]
    assert [(c.mode, c.seed) for c in more] == [("lowpass", 5), ("lowpass", 6)]


def test_without_any_finished_full_chain_the_lowpass_chains_are_reported_not_dropped():
    plan = Plan(["p"], 1, ["full", "lowpass"], 1, 30.0)
    (full,) = plan.initial()
    more, failed = plan.follow_up(full)  # resolved by failing: no rows
    assert more == [] and [f.chain.mode for f in failed] == ["lowpass"] and "no full chain" in failed[0].error


# -- the chain: session k+1 starts from session k's model ----------------------------------------
class _FakeSession:
    """Stands in for nodes.session.Session: 'loads' a count of nodes from model_dir at build and
    'saves' it grown at the end of run(), as interface 4 does with the real model."""

    calls: list = []
    repeats: list = []

    def __init__(self, config, mcap_path=None, cognition=None, sensitivity=None, model_dir=None):
        self.model_dir = Path(model_dir)
        f = self.model_dir / "nodes"
        n = int(f.read_text()) if f.exists() else 0
        self.cognition = SimpleNamespace(
            platform=SimpleNamespace(perceptual=SimpleNamespace(n_nodes=n)),
            prediction_scores=lambda: {"prediction_rmse": 0.05, "constant_rmse": 0.1, "knn_rmse": 0.06, "n_scored": 10},
        )
        self.config = config
        self.world = SimpleNamespace(line=SimpleNamespace(length_m=12.0))  # the real Session's world (the lap)
        _FakeSession.calls.append((str(self.model_dir), n, config.sensitivity.mode))
        _FakeSession.repeats.append((config.session.seed, config.session.repeat))

    def run(self):
        self.model_dir.mkdir(parents=True, exist_ok=True)
        n = self.cognition.platform.perceptual.n_nodes
        (self.model_dir / "nodes").write_text(str(n + 40))
        score = SimpleNamespace(
            rms_m=0.04,
            p95_m=0.08,
            mean_abs_m=0.03,
            max_m=0.1,
            within_10cm_pct=99.0,
            departures=0,
            mean_speed_mps=0.2,
            progress_laps=0.5,
            drive_s=30.0,
            completion_time_s=None,
            collisions=0,
        )
        metrics = SimpleNamespace(score=score, sensitivity=[(20.0, 0.9, 0.0, 0.0)], drive_t0=16.0)
        return SimpleNamespace(metrics=metrics, cognition=self.cognition)


def test_each_session_of_a_chain_starts_from_the_model_the_previous_one_saved(monkeypatch, tmp_path):
    import pacavatar.nodes.session as session_mod

    monkeypatch.setattr(session_mod, "Session", _FakeSession)
    _FakeSession.calls = []
    rows = run_chain(Chain("healthy", 3, "off", 3, 30.0, model_root=str(tmp_path)))
    dirs = {c[0] for c in _FakeSession.calls}
    assert len(dirs) == 1 and str(tmp_path) in dirs.pop()  # one model folder for the whole chain
    assert [c[1] for c in _FakeSession.calls] == [0, 40, 80]  # each starts from what the last one saved
    assert [r["start_perceptual_nodes"] for r in rows] == [0.0, 40.0, 80.0]
    assert [r["session"] for r in rows] == [1, 2, 3] and {r["mode"] for r in rows} == {"off"}
    assert tuple(rows[0]) == COLUMNS
    assert rows[0]["prediction_rmse"] == 0.05 and rows[0]["knn_rmse"] == 0.06
    assert rows[0]["progress_speed_mps"] == pytest.approx(0.5 * 12.0 / 30.0)
    assert rows[0]["throughput_per_s"] == pytest.approx(steering_throughput(0.2, 0.04))
    # another chain (another seed or mode) has its own model folder
    run_chain(Chain("healthy", 4, "off", 1, 30.0, model_root=str(tmp_path)))
    assert _FakeSession.calls[-1][0] != _FakeSession.calls[0][0] and _FakeSession.calls[-1][1] == 0


def test_session_noise_new_gives_session_k_repeat_k_minus_1_and_same_replays_session_1(monkeypatch, tmp_path):
    import pacavatar.nodes.session as session_mod

    monkeypatch.setattr(session_mod, "Session", _FakeSession)
    for noise, want in (("new", [0, 1, 2]), ("same", [0, 0, 0])):
        _FakeSession.repeats = []
        rows = run_chain(Chain("healthy", 3, "full", 3, 30.0, model_root=str(tmp_path / noise), session_noise=noise))
        assert _FakeSession.repeats == [(3, r) for r in want]  # the seed (the person) stays
        assert [r["session_noise"] for r in rows] == [noise] * 3
    assert Chain("p", 0, "off", 2, 1.0).session_noise == "new"  # the default
    with pytest.raises(ExperimentError, match="session noise"):
        run_chain(Chain("healthy", 3, "off", 1, 30.0, model_root=str(tmp_path / "bad"), session_noise="fresh"))
    plan = Plan(["healthy"], 2, ["off", "full"], 2, 30.0, session_noise="same")
    assert {c.session_noise for c in plan.initial()} == {"same"}


@pytest.mark.slow
def test_new_session_noise_changes_session_2_and_leaves_session_1_as_it_was():
    same = run_chain(Chain("essential_tremor", 0, "off", 1, 30.0, session_noise="same"))
    new = run_chain(Chain("essential_tremor", 0, "off", 2, 30.0, session_noise="new"))
    assert new[0]["mean_speed_mps"] > 0 and new[1]["mean_speed_mps"] > 0  # both sessions drove
    skip = {*TIMING_COLUMNS, "session_noise"}
    assert {c: v for c, v in same[0].items() if c not in skip} == {c: v for c, v in new[0].items() if c not in skip}
    # off drives without the model, so with replayed noise session 2 drives as session 1 did (the test
    # below); with new noise the same person drives the same course a little differently
    for c in ("mean_speed_mps", "progress_laps", "constant_rmse"):
        assert new[1][c] != new[0][c], c
    assert new[1]["mean_speed_mps"] == pytest.approx(new[0]["mean_speed_mps"], rel=0.5)  # but the same person


@pytest.mark.slow
def test_a_real_chain_carries_the_model_from_session_1_to_session_2():
    rows = run_chain(Chain("essential_tremor", 0, "full", 2, 20.0))
    assert rows[0]["start_perceptual_nodes"] == 0.0
    assert rows[1]["start_perceptual_nodes"] > 0.0  # session 2 loaded session 1's perceptual GNG


# -- matched speed and goals on hand-made rows ---------------------------------------------------
def _row(profile, seed, session, mode, rms, speed, pred=0.05, const=0.1, knn=0.05):
    return {
        "profile": profile,
        "seed": seed,
        "session": session,
        "mode": mode,
        "rms_m": rms,
        "p95_m": 2 * rms,
        "mean_speed_mps": speed,
        "progress_speed_mps": speed,
        "progress_laps": speed * 100 / 14.0,
        "throughput_per_s": steering_throughput(speed, rms),
        "added_lag_ms": 10.0,
        "collisions": 0,
        "prediction_rmse": pred,
        "constant_rmse": const,
        "knn_rmse": knn,
        "n_scored": 100,
    }


def test_driving_slower_is_not_counted_as_steering_better():
    rows = []
    for s in range(5):
        rows.append(_row("p", s, 1, "filter", 0.050, 0.20))
        rows.append(_row("p", s, 1, "full", 0.040, 0.16))  # 20 % lower RMS, but 20 % slower: same skill
        rows.append(_row("p", s, 1, "no_gaze", 0.040, 0.20))  # 20 % lower at the same speed: better
    g = group(rows)
    slow = compare(g, "p", 1, "full", "filter")
    assert slow.rms_change == pytest.approx(-0.20) and slow.matched_change == pytest.approx(0.0, abs=1e-12)
    same = compare(g, "p", 1, "no_gaze", "filter")
    assert same.rms_change == pytest.approx(-0.20) and same.matched_change == pytest.approx(-0.20)
    assert _row("p", 0, 1, "full", 0.04, 0.16)["throughput_per_s"] == pytest.approx(
        _row("p", 0, 1, "filter", 0.05, 0.2)["throughput_per_s"]
    )
    text = summarise(rows, ["p"])
    assert "at matched speed" in text and "-20.0 %" in text and "+0.0 %" in text


def test_matched_speed_is_paired_seed_by_seed():
    rows = [
        _row("p", 0, 1, "filter", 0.05, 0.2),
        _row("p", 0, 1, "full", 0.05, 0.1),
        _row("p", 1, 1, "filter", 0.05, 0.1),
        _row("p", 1, 1, "full", 0.05, 0.2),
        _row("p", 2, 1, "full", 0.01, 0.2),
    ]
    c = compare(group(rows), "p", 1, "full", "filter")
    assert c.n_seeds == 2  # seed 2 has no filter row to pair with
    assert c.rms_change == pytest.approx(0.0)
    assert c.matched_change == pytest.approx((0.05 * 2 + 0.05 * 0.5) / 2 / 0.05 - 1)


def _goal_rows(n_seeds=5, sessions=3, et_full=0.030, pd_full=0.044, h_full=0.0404, speed_full=0.2, pred=0.05):
    rows = []
    for s in range(n_seeds):
        for k in range(1, sessions + 1):
            for prof, full in (
                ("healthy", h_full),
                ("essential_tremor", et_full),
                ("parkinsonian", pd_full),
                ("slow_reaction", 0.03),
            ):
                off = 0.04 if prof == "healthy" else 0.06
                rows.append(_row(prof, s, k, "off", off, 0.2))
                rows.append(_row(prof, s, k, "filter", 0.05 if prof != "healthy" else 0.04, 0.2))
                rows.append(_row(prof, s, k, "full", full, speed_full, pred=pred))
    return rows


def _verdict(verdicts, goal_start, profile, session):
    (v,) = [
        v for v in verdicts if v["goal"].startswith(goal_start) and v["profile"] == profile and v["session"] == session
    ]
    return v["verdict"]


def test_goal_verdicts_say_met_and_not_met():
    v = goal_verdicts(_goal_rows())
    # essential tremor: 0.030 vs filter 0.05 (-40 %) and vs off 0.06 (-50 %): met
    assert _verdict(v, "full ≥ 10 % below filter", "essential_tremor", 3) == "met"
    assert _verdict(v, "full ≥ 25 % below off", "essential_tremor", 3) == "met"
    # parkinsonian: 0.044 vs filter 0.05 is -12 %, vs off 0.06 is -26.7 %: met
    assert _verdict(v, "full ≥ 10 % below filter", "parkinsonian", 3) == "met"
    # healthy: 0.0404 vs off 0.04 = +1 %: met (≤ 2 % worse)
    assert _verdict(v, "full ≤ 2 % worse", "healthy", 3) == "met"
    # the prediction: 0.05 / 0.1 = 0.5 ≤ 0.8, 0.05 / 0.05 = 1.0 ≤ 1.1, from session 2 on only
    assert _verdict(v, "prediction ≤ 0.8", "healthy", 2) == "met"
    assert not [x for x in v if x["goal"].startswith("prediction") and x["session"] == 1]
    assert "NOT MET" not in summarise(_goal_rows(), None)

    worse = goal_verdicts(_goal_rows(pd_full=0.048, h_full=0.042, pred=0.09))
    assert _verdict(worse, "full ≥ 10 % below filter", "parkinsonian", 3) == "NOT MET"
    assert _verdict(worse, "full ≥ 25 % below off", "parkinsonian", 3) == "NOT MET"
    assert _verdict(worse, "full ≤ 2 % worse", "healthy", 3) == "NOT MET"  # +5 %
    assert _verdict(worse, "prediction ≤ 0.8", "essential_tremor", 2) == "NOT MET"  # 0.9
    assert _verdict(worse, "prediction ≤ 1.1", "essential_tremor", 2) == "NOT MET"  # 0.09 / 0.05 = 1.8
    text = summarise(_goal_rows(pd_full=0.048, h_full=0.042, pred=0.09), None)
    assert "| NOT MET |" in text


def test_a_lower_deviation_at_a_lower_speed_does_not_meet_the_filter_goal():
    v = goal_verdicts(_goal_rows(speed_full=0.19))
    assert _verdict(v, "full ≥ 10 % below filter", "essential_tremor", 3) == "NOT MET"


def test_too_few_seeds_or_sessions_is_said_so():
    v = goal_verdicts(_goal_rows(n_seeds=3))
    assert _verdict(v, "full ≥ 25 % below off", "essential_tremor", 3).startswith("not established: 3 seeds")
    v = goal_verdicts(_goal_rows(sessions=2))
    assert _verdict(v, "full ≥ 25 % below off", "essential_tremor", "≥ 3").startswith("not tested: needs session ≥ 3")
    v = goal_verdicts([r for r in _goal_rows() if r["mode"] != "filter"])
    assert _verdict(v, "full ≥ 10 % below filter", "slow_reaction", "≥ 3").startswith("not tested: needs modes")


def test_summary_lists_failed_chains():
    f = ChainFailure(Chain("p", 1, "full", 2, 30.0), 2, "RuntimeError: boom")
    text = summarise([_row("p", 0, 1, "off", 0.05, 0.2)], ["p"], [f])
    assert "FAILED" in text and "| p | 1 | full | 2 | RuntimeError: boom |" in text
    late = [ChainFailure(Chain("p", s, "off", 2, 30.0), 0, "not run: the time budget ran out") for s in (3, 4)]
    text = summarise([_row("p", 0, 1, "off", 0.05, 0.2)], ["p"], [f, *late])
    assert "| p | 3, 4 | off | 0 | not run: the time budget ran out |" in text and "3 chain(s)" in text


# -- results.csv: stable bytes -------------------------------------------------------------------
def test_results_csv_has_a_fixed_column_order_and_round_trips(tmp_path):
    row = dict.fromkeys(COLUMNS, 0.1) | {
        "profile": "p",
        "mode": "full",
        "session_noise": "new",
        "seed": 1,
        "session": 2,
        "departures": 0,
        "collisions": 0,
        "n_scored": 5,
        "knn_rmse": math.nan,
    }
    text = write_results([row])
    assert text.splitlines()[0] == ",".join(COLUMNS) and all(c in COLUMNS for c in NEEDED)
    (tmp_path / "r.csv").write_text(text)
    back = read_results(tmp_path / "r.csv")[0]
    assert back["session"] == 2 and math.isnan(back["knn_rmse"]) and write_results([back]) == text
    assert back["session_noise"] == "new"
    # a results.csv from before --session-noise: its sessions replayed session 1's noise
    cols = text.splitlines()[0].split(",")
    i = cols.index("session_noise")
    old = "\n".join(",".join(f for j, f in enumerate(line.split(",")) if j != i) for line in text.splitlines())
    (tmp_path / "old.csv").write_text(old + "\n")
    assert read_results(tmp_path / "old.csv")[0]["session_noise"] == "same"


# -- the backends: retry, report, never drop ----------------------------------------------------
class _Handle:
    def __init__(self, ok, value):
        self.ok, self.value = ok, value


class _SyncBackend:
    name, workers = "sync", 1

    def __init__(self):
        self.cancelled = False

    def submit(self, fn, chain):
        try:
            return _Handle(True, fn(chain))
        except Exception as exc:  # noqa: BLE001 - the scheduler under test decides
            return _Handle(False, exc)

    def wait(self, handles, timeout_s):
        return handles[:1]

    def result(self, h):
        if not h.ok:
            raise h.value
        return h.value

    def cancel(self, handles):
        self.cancelled = True

    def close(self):
        pass


def test_a_failed_chain_is_retried_once_and_then_reported():
    attempts = {}

    def fn(chain):
        attempts[chain.seed] = attempts.get(chain.seed, 0) + 1
        if chain.seed == 1 and attempts[1] == 1:
            raise RuntimeError("flaky")
        if chain.seed == 2:
            raise ValueError("always broken\nsecond line")
        return [{"seed": chain.seed}]

    chains = [Chain("p", s, "off", 1, 10.0) for s in range(3)]
    results, failures = run_chains(_SyncBackend(), fn, chains)
    assert attempts == {0: 1, 1: 2, 2: 2}
    assert sorted(c.seed for c in results) == [0, 1]
    assert failures == [ChainFailure(chains[2], 2, "ValueError: always broken")]


def test_no_chain_starts_after_the_time_budget_and_the_rest_are_reported():
    def fn(chain):
        time.sleep(0.3)
        return [{"seed": chain.seed}]

    chains = [Chain("p", s, "off", 1, 10.0) for s in range(3)]
    results, failures = run_chains(_SyncBackend(), fn, chains, max_in_flight=1, deadline=time.monotonic() + 0.1)
    assert [c.seed for c in results] == [0]
    assert [(f.chain.seed, f.attempts, f.error) for f in failures] == [
        (1, 0, "not run: the time budget ran out"),
        (2, 0, "not run: the time budget ran out"),
    ]


def _crash_once(chain):
    flag = Path(chain.model_root) / f"crashed-{chain.seed}"
    if chain.seed == 0 and not flag.exists():
        flag.write_text("x")
        os._exit(3)  # the worker process dies: the pool breaks
    return [{"seed": chain.seed, "pid": os.getpid()}]


def test_the_process_backend_survives_a_dead_worker(tmp_path):
    chains = [Chain("p", s, "off", 1, 10.0, model_root=str(tmp_path)) for s in range(2)]
    results, failures = run_chains(ProcessBackend(2), _crash_once, chains, poll_s=0.1)
    assert failures == [] and sorted(c.seed for c in results) == [0, 1]


def test_ctrl_c_in_the_scheduler_cancels_what_is_pending():
    backend = _SyncBackend()

    def fn(chain):
        raise KeyboardInterrupt

    with pytest.raises(KeyboardInterrupt):
        run_chains(backend, lambda c: [], [Chain("p", 0, "off", 1, 1.0)], follow_up=lambda c: fn(c))
    assert backend.cancelled


def test_the_chains_time_runs_from_the_first_submit_to_the_last_chain_resolved():
    def fn(chain):
        time.sleep(0.2)
        return [{"seed": chain.seed}]

    timing = {}
    t0 = time.monotonic()
    run_chains(_SyncBackend(), fn, [Chain("p", s, "off", 1, 10.0) for s in range(2)], timing=timing)
    t1 = time.monotonic()
    # the sync backend runs each chain at submit: the second chain's 0.2 s is between the two marks
    assert t0 <= timing["first_submit"] < timing["last_resolved"] <= t1
    assert timing["last_resolved"] - timing["first_submit"] >= 0.2


def _bench():
    import importlib.util

    path = Path(SRC).parent / "bench" / "bench_experiment.py"
    spec = importlib.util.spec_from_file_location("bench_experiment", path)
    mod = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(mod)
    return mod


def test_the_bench_counts_each_process_over_the_chains_only():
    bench = _bench()
    name, ppid, cpu, wait = bench._proc(os.getpid())
    assert ppid == os.getppid() and cpu > 0 and wait >= 0
    s = bench._Sampler(os.getpid())
    # a worker and Ray's raylet sampled before, inside and after the chains (t 10..20); a second worker
    # appears inside them, and the raylet is gone before the end
    s.samples = [
        (9.0, {1: ("worker", 5.0, 1.0), 2: ("raylet", 1.0, 0.0)}),
        (9.9, {1: ("worker", 6.0, 1.5), 2: ("raylet", 1.5, 0.0)}),
        (15.0, {1: ("worker", 9.0, 2.0), 2: ("raylet", 1.7, 0.0), 3: ("worker", 2.0, 0.5)}),
        (20.05, {1: ("worker", 12.0, 2.5), 3: ("worker", 6.0, 1.0)}),
        (25.0, {1: ("worker", 20.0, 9.0), 3: ("worker", 9.0, 2.0)}),
    ]
    got = s.over(10.0, 20.0)
    assert got["worker"] == pytest.approx([6.0 + 6.0, 1.0 + 1.0, 2])
    assert got["raylet"] == pytest.approx([0.2, 0.0, 1])
    assert bench._role(os.getpid(), "python", os.getpid()) == "driver"
    assert bench._role(-1, "raylet", os.getpid()) == "raylet" and bench._role(-1, "ray::IDLE", 0) == "worker"
    # a Ray worker seen before it took a task has Python's name and Ray's worker script
    script = "ray/_private/workers/default_worker.py"
    worker = subprocess.Popen([sys.executable, "-c", "import time; time.sleep(30)", script])
    try:
        deadline = time.monotonic() + 10
        while b"default_worker" not in Path(f"/proc/{worker.pid}/cmdline").read_bytes() and time.monotonic() < deadline:
            time.sleep(0.05)
        assert bench._role(worker.pid, "python3", os.getpid()) == "worker"
    finally:
        worker.kill()
        worker.wait()


def _kernels_loaded(_chain: object = None) -> tuple[bool, bool]:
    """(every kernel of jit_kernels.json was in the cache, every one has a loaded signature), in
    a forked worker of a started process backend, with nothing of a session run."""
    from pacavatar import jit

    entries = jit.load_kernel_list()
    disps = [d for d in (jit._dispatcher(e) for e in entries) if d is not None]
    return bool(entries) and not jit.cold_kernels(entries), bool(disps) and all(d.signatures for d in disps)


@pytest.mark.slow  # a fresh interpreter imports and loads everything: ~3 s CPU
def test_the_process_backend_starts_its_workers_with_the_kernels_loaded():
    code = (
        "from pacavatar.experiment.backends import ProcessBackend\n"
        "import test_experiment as t\n"
        "import json\n"
        "b = ProcessBackend(1); b.start(); print(json.dumps(b.submit(t._kernels_loaded, None).result())); b.close()"
    )
    env = {**os.environ, "PYTHONPATH": SRC + os.pathsep + str(Path(__file__).parent)}
    p = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, env=env, timeout=300)
    assert p.returncode == 0, p.stderr[-2000:]
    all_cached, loaded = json.loads(p.stdout.strip().splitlines()[-1])
    # with a warm cache the worker holds every kernel before its first session; with a cold one the
    # parent compiles nothing (the session's own parallel warm-up does)
    assert loaded == all_cached


@pytest.mark.slow
def test_ray_warms_one_worker_per_cpu_reuses_them_and_retries_then_reports_a_failed_task(tmp_path, capsys):
    flag = str(tmp_path / "crashed")

    def fn(chain):  # a nested function: Ray ships it by value
        if chain.seed == 0 and not os.path.exists(flag):
            open(flag, "w").close()
            os._exit(3)  # the worker dies in the middle of its first attempt
        if chain.seed == 1:
            raise ValueError("always broken\nsecond line")
        return [{"seed": chain.seed, "pid": os.getpid()}]

    backend = RayBackend(2)
    backend.start()
    warm = set(backend.warm_pids)
    assert len(warm) == 2 and backend.workers == 2  # one warmed worker per CPU
    # the workers run at this process's niceness, as the process backend's do (Ray's default adds 15)
    assert backend.worker_niceness == [os.nice(0)]
    chains = [Chain("p", s, "off", 1, 1.0) for s in (2, 3, 0, 1)]
    results, failures = run_chains(backend, fn, chains, max_in_flight=backend.workers, poll_s=0.1)
    assert sorted(c.seed for c in results) == [0, 2, 3]
    # the first two chains ran on the warmed workers (Ray kept them for the job's later tasks)
    assert {results[c][0]["pid"] for c in chains[:2]} <= warm
    assert failures == [ChainFailure(chains[3], 2, "ValueError: always broken")]
    err = capsys.readouterr().err
    # one retry each for the chain whose worker died and the broken one, then the broken one is reported
    assert err.count("retrying") == 2 and "p seed 0 off failed" in err and "p seed 1 off failed (ValueError" in err
    assert not backend.ray.is_initialized()  # the local Ray stopped with the run


@pytest.mark.slow
def test_ray_address_joins_a_running_cluster_and_leaves_it_running():
    root = tempfile.mkdtemp(prefix="ray-", dir="/tmp")  # short: Ray's socket paths must fit 107 bytes
    head = subprocess.Popen(
        [
            sys.executable,
            "-c",
            "import logging, sys, ray\n"
            f"ray.init(num_cpus=1, include_dashboard=False, _temp_dir={root!r},"
            " logging_level=logging.WARNING)\n"
            "print(ray.get_runtime_context().gcs_address, flush=True)\n"
            "sys.stdin.read()\n"
            "ray.shutdown()\n",
        ],
        stdin=subprocess.PIPE,
        stdout=subprocess.PIPE,
        text=True,
        env={**os.environ, "PYTHONPATH": SRC},
    )
    try:
        address = head.stdout.readline().strip()
        assert ":" in address, "the head did not start"
        backend = RayBackend(2, address=address)
        assert backend.workers == 1  # the cluster's CPUs, not --jobs
        assert backend._temp_dir == ""  # joined: no private Ray root of our own
        backend.start()
        results, failures = run_chains(backend, lambda c: [{"seed": c.seed}], [Chain("p", 0, "off", 1, 1.0)])
        assert failures == [] and [c.seed for c in results] == [0]
        assert head.poll() is None  # we left the cluster; it still runs
        import ray

        ray.init(address=address, logging_level=40)  # and takes another driver
        assert ray.cluster_resources().get("CPU") == 1
        ray.shutdown()
    finally:
        head.stdin.close()
        try:
            head.wait(timeout=60)
        except subprocess.TimeoutExpired:
            head.kill()
        head.stdout.close()
        shutil.rmtree(root, ignore_errors=True)


def test_a_ray_worker_that_cannot_load_the_project_stops_the_run_before_any_chain_with_one_line():
    class TaskError(Exception):  # what ray.get raises for a task's exception (its first line is the cause)
        pass

    class FakeRay:
        shut = False

        def remote(self, **kw):
            return lambda fn: SimpleNamespace(remote=lambda: fn.__name__)

        def get(self, refs):
            raise TaskError("ModuleNotFoundError: No module named 'pacavatar'\n  traceback ...")

        def shutdown(self):
            self.shut = True

    backend = RayBackend.__new__(RayBackend)  # a started backend on a cluster whose workers lack the project
    backend.ray, backend.workers, backend._started, backend._temp_dir = FakeRay(), 3, True, ""
    with pytest.raises(ExperimentError, match="^the Ray workers cannot load the project: TaskError: ModuleNotFound"):
        backend.start()
    assert backend.ray.shut and not backend._started  # we left the cluster


def test_a_ray_address_nobody_listens_on_is_one_line_and_exit_2_at_once(tmp_path, capsys):
    import socket

    with socket.socket() as s:  # a loopback port with nobody behind it
        s.bind(("127.0.0.1", 0))
        port = s.getsockname()[1]
    out = tmp_path / "exp"
    t0 = time.monotonic()
    args = ["--backend", "ray", "--ray-address", f"127.0.0.1:{port}", "--seeds", "1", "--out", str(out)]
    assert main([*args, "--profiles", "healthy", "--no-progress"]) == 2
    assert time.monotonic() - t0 < 30  # not Ray's minutes of retries
    err = capsys.readouterr().err.strip()
    assert len(err.splitlines()) == 1 and f"cannot start or reach Ray at 127.0.0.1:{port}: nothing answers" in err
    assert not out.exists()


# -- end to end ---------------------------------------------------------------------------------
def _csv_without_timing(path: Path) -> str:
    with open(path, newline="") as f:
        rows = list(csv.DictReader(f))
    buf = io.StringIO()
    w = csv.writer(buf)
    for r in rows:
        w.writerow([("" if k in TIMING_COLUMNS else v) for k, v in r.items()])
    return buf.getvalue()


@pytest.mark.slow
def test_sessions_and_modes_give_one_row_each_with_the_named_columns(tmp_path):
    out = tmp_path / "exp"
    rc = main(
        [
            "--profiles",
            "healthy",
            "--seeds",
            "1",
            "--sessions",
            "2",
            "--modes",
            "off,full,lowpass",
            "--duration",
            "20",
            "--jobs",
            "2",
            "--session-noise",
            "same",
            "--out",
            str(out),
            "--no-progress",
        ]
    )
    assert rc == 0
    with open(out / "results.csv", newline="") as f:
        rows = list(csv.DictReader(f))
    assert {r["session_noise"] for r in rows} == {"same"}
    assert [(r["session"], r["mode"]) for r in rows] == [
        ("1", "off"),
        ("1", "full"),
        ("1", "lowpass"),
        ("2", "off"),
        ("2", "full"),
        ("2", "lowpass"),
    ]
    assert list(rows[0]) == list(COLUMNS) and all(c in rows[0] for c in NEEDED)
    by = {(r["session"], r["mode"]): r for r in rows}
    for k in ("1", "2"):  # the low-pass has full's measured lag of the same session
        lag_s = float(by[(k, "full")]["added_lag_ms"]) / 1000
        assert float(by[(k, "lowpass")]["lowpass_cutoff_hz"]) == pytest.approx(
            equivalent_lowpass_cutoff_hz(max(lag_s, 1e-4))
        )
        assert float(by[(k, "off")]["added_lag_ms"]) == 0.0
    # off does not use the model for driving: with the noise replayed its two sessions drive identically
    for c in ("rms_m", "p95_m", "mean_speed_mps", "progress_laps"):
        assert by[("1", "off")][c] == by[("2", "off")][c]
    assert float(by[("2", "full")]["start_perceptual_nodes"]) > 0 == float(by[("1", "full")]["start_perceptual_nodes"])
    text = (out / "summary.md").read_text()
    assert "at matched speed" in text and "Goals of issue 9" in text
    assert (out / "experiment.html").exists() and (out / "run.json").exists()


@pytest.mark.slow
def test_ray_gives_the_same_results_as_processes_apart_from_timing(tmp_path):
    common = [
        "--profiles",
        "essential_tremor",
        "--seeds",
        "1",
        "--sessions",
        "2",
        "--modes",
        "full,lowpass",
        "--duration",
        "20",
        "--jobs",
        "2",
    ]
    # the process run's sessions on 2 threads each, Ray's as auto gives them (1 when 2 workers fill the CPUs)
    p_args = [*common, "--no-progress", "--backend", "process", "--session-threads", "2", "--out", str(tmp_path / "p")]
    assert main(p_args) == 0
    env = {**os.environ, "PYTHONPATH": SRC}
    p = subprocess.run(  # with the progress bar (on stderr)
        [sys.executable, "-m", "pacavatar.experiment", *common, "--backend", "ray", "--out", str(tmp_path / "r")],
        capture_output=True,
        text=True,
        env=env,
        timeout=600,
    )
    assert p.returncode == 0, p.stderr[-2000:]
    assert "experiment (ray)" in p.stderr and "4/4" in p.stderr  # the bar counted every session
    for d in ("p", "r"):  # the start-up and the chains' time are apart, both inside the whole run
        m = json.loads((tmp_path / d / "run.json").read_text())
        assert m["startup_s"] > 0 and m["chains_s"] > 0 and m["startup_s"] + m["chains_s"] <= m["wall_s"]
        t0, t1 = m["chains_monotonic_s"]  # the same span on the machine's monotonic clock (the bench's window)
        assert t1 - t0 == pytest.approx(m["chains_s"]) and 0 < t0 < time.monotonic()
        assert m["worker_niceness"] == [os.nice(0)]  # both backends' workers at the same priority
        asked = "2" if d == "p" else "auto"
        assert m["args"]["session_threads"] == asked and m["session_threads"] == session_threads(asked, 2)
    a, b = _csv_without_timing(tmp_path / "p" / "results.csv"), _csv_without_timing(tmp_path / "r" / "results.csv")
    assert len(a.splitlines()) == 4 and a == b  # full and lowpass, sessions 1 and 2
    # and the timing columns are there and do differ (they are measured, not copied)
    with open(tmp_path / "p" / "results.csv") as fa, open(tmp_path / "r" / "results.csv") as fb:
        ta = [r["wall_s"] for r in csv.DictReader(fa)]
        tb = [r["wall_s"] for r in csv.DictReader(fb)]
    assert ta != tb


def _marked(marker: str, title: str = "") -> list[int]:
    """Live processes whose environment carries the marker (the run and every process it started),
    and whose command line contains ``title``."""
    pids = []
    for d in os.listdir("/proc"):
        if not d.isdigit():
            continue
        try:
            env = Path(f"/proc/{d}/environ").read_bytes()
            stat = Path(f"/proc/{d}/stat").read_text()
            cmd = Path(f"/proc/{d}/cmdline").read_bytes()
        except OSError:
            continue
        if marker.encode() in env and ") Z " not in stat and title.encode() in cmd:
            pids.append(int(d))
    return pids


# ``python -c _AS_FROM_A_TERMINAL MODULE ARGS``: runs ``python -m MODULE ARGS`` in the same process
# (exec) with SIGINT at its default and unblocked, as a terminal starts a program, whatever this
# test process inherited: a Python started with SIGINT ignored keeps it ignored and never raises
# KeyboardInterrupt. Seen once, in a full parallel run (both cases below on one xdist worker: the
# run finished with exit 0 after the SIGINT); which earlier test left that worker so was not found.
_AS_FROM_A_TERMINAL = (
    "import os, signal, sys; signal.signal(signal.SIGINT, signal.SIG_DFL); "
    "signal.pthread_sigmask(signal.SIG_UNBLOCK, {signal.SIGINT}); "
    "os.execv(sys.executable, [sys.executable, '-m', *sys.argv[1:]])"
)


@pytest.mark.slow
@pytest.mark.parametrize("backend", ["process", "ray"])
def test_ctrl_c_cancels_cleanly_and_writes_nothing(tmp_path, backend):
    marker = f"PACAVATAR_TEST_RUN={uuid.uuid4().hex}"
    env = {**os.environ, "PYTHONPATH": SRC, marker.split("=")[0]: marker.split("=")[1]}
    out = tmp_path / "exp"
    p = subprocess.Popen(
        [
            sys.executable,
            "-c",
            _AS_FROM_A_TERMINAL,
            "pacavatar.experiment",
            "--profiles",
            "healthy",
            "--seeds",
            "4",
            "--modes",
            "off",
            "--duration",
            "120",
            "--jobs",
            "2",
            "--backend",
            backend,
            "--out",
            str(out),
            "--no-progress",
        ],
        stdout=subprocess.PIPE,
        stderr=subprocess.PIPE,
        text=True,
        env=env,
    )
    try:
        # wait for two workers inside a chain: Ray names its worker processes after the task they run
        title, want = ("ray::run_chain", 2) if backend == "ray" else ("", 3)
        deadline = time.monotonic() + 120
        while len(_marked(marker, title)) < want and time.monotonic() < deadline:
            time.sleep(0.5)
        assert len(_marked(marker, title)) >= want, "the run did not start its workers"
        time.sleep(3.0)  # the workers are inside their sessions
        p.send_signal(signal.SIGINT)
        _, err = p.communicate(timeout=60)
    finally:
        if p.poll() is None:
            p.kill()
    assert p.returncode == 130, err[-2000:]
    assert "cancelled" in err and "Traceback" not in err, err[-2000:]
    assert not out.exists()
    deadline = time.monotonic() + 20
    while _marked(marker) and time.monotonic() < deadline:
        time.sleep(0.5)
    assert _marked(marker) == [], "processes left behind"


# -- the docs -----------------------------------------------------------------------------------
def test_docs_are_written_from_the_run_and_the_ablations_section_replaced_in_place(tmp_path):
    rows = _goal_rows(sessions=2)
    rows += [dict(r, mode="no_gaze", rms_m=r["rms_m"] * 1.1) for r in rows if r["mode"] == "full"]
    meta = {
        "command": "pacavatar experiment --seeds 5",
        "commit": "abc123",
        "dirty": [],
        "started_utc": "2026-12-17T20:30:00+00:00",
        "wall_s": 600.0,
        "workers": 2,
        "profiles": ["healthy", "essential_tremor", "parkinsonian", "slow_reaction"],
        "modes": ["off", "filter", "full", "no_gaze"],
        "failures": [],
        "args": {"seeds": 5, "sessions": 2, "duration": 90.0, "backend": "process", "scenario": "", "jobs": 2},
    }
    (tmp_path / "cognition.md").write_text("# The cognitive platform\n\nOther helpers' text.\n")
    write_docs(tmp_path, rows, meta, summarise(rows, meta["profiles"]))
    exp = (tmp_path / "experiment.md").read_text()
    assert "abc123" in exp and "pacavatar experiment --seeds 5" in exp and "ray-address" in exp
    assert "Goals **not met**" in exp and "at matched speed" in exp
    cog = (tmp_path / "cognition.md").read_text()
    assert (
        cog.startswith("# The cognitive platform\n\nOther helpers' text.\n")
        and "no_gaze vs full" in cog
        and "+10.0 %" in cog
    )
    write_docs(tmp_path, rows, meta | {"commit": "def456"}, "")
    cog2 = (tmp_path / "cognition.md").read_text()
    assert cog2.count(BEGIN) == 1 and cog2.count(END) == 1 and "def456" in cog2 and "abc123" not in cog2
    assert "Other helpers' text." in cog2


def test_the_docs_can_be_rendered_again_from_a_finished_run(tmp_path, capsys):
    run, docs = tmp_path / "run", tmp_path / "docs"
    run.mkdir()
    docs.mkdir()
    rows = _goal_rows(n_seeds=2, sessions=2)
    full_rows = [{c: r.get(c, 0.0) for c in COLUMNS} for r in rows]
    (run / "results.csv").write_text(write_results(full_rows))
    meta = {
        "command": "pacavatar experiment --seeds 2 --sessions 2",
        "commit": "0123abc",
        "dirty": ["src/x.py"],
        "started_utc": "2026-12-17T20:30:00+00:00",
        "wall_s": 60.0,
        "workers": 2,
        "modes": ["off", "filter", "full"],
        "profiles": ["healthy", "essential_tremor", "parkinsonian", "slow_reaction"],
        "args": {
            "seeds": 2,
            "sessions": 2,
            "duration": 90.0,
            "backend": "process",
            "scenario": "",
            "jobs": 2,
            "ablation_seeds": None,
            "time_budget": 30.0,
        },
        "failures": [
            {"profile": "healthy", "seed": 1, "mode": "off", "attempts": 0, "error": "not run: the time budget ran out"}
        ],
    }
    (run / "run.json").write_text(__import__("json").dumps(meta))
    assert main(["--from-run", str(run), "--write-docs", str(docs)]) == 1  # a chain is missing: not a clean run
    exp = (docs / "experiment.md").read_text()
    assert "0123abc" in exp and "`src/x.py`" in exp and "time budget of 30 min" in exp
    assert "`pacavatar experiment --seeds 2 --sessions 2` ran the experiment" in exp and "--from-run" in exp
    assert "| healthy | 1 | off | 0 | not run: the time budget ran out |" in exp and "missing from the tables" in exp
    assert "not tested: needs session ≥ 3, ran 2" in exp  # the benefit goals count from session 3
    assert (docs / "cognition.md").read_text().count(BEGIN) == 1
