"""``SessionConfig.threads`` / ``experiment --session-threads``: a one-core session gives the same
session, and the threads a session runs on are what the option says."""

from __future__ import annotations

import hashlib
import json
import threading
from typing import Any

import pytest

from pacavatar.bus import keys
from pacavatar.config import ConfigError, SessionConfig, SystemConfig, from_dict
from pacavatar.experiment import cli as experiment_cli
from pacavatar.experiment.chain import Chain, run_chain


def _session(threads: int, duration_s: float = 12.0, **kw: Any) -> tuple[str, dict[str, Any], set[str]]:
    """A short lockstep session: a digest of every camera frame and pose it published, its score, and
    the names of the threads alive while it ran (sampled at each step)."""
    from pacavatar.nodes.session import Session

    sc = SessionConfig(duration_s=duration_s, seed=7, devices="sim", run_cognition=False, threads=threads, **kw)
    session = Session(SystemConfig(session=sc), mcap_path=None)
    digest = hashlib.sha256()

    frames = []

    def frame(topic: str, msg: Any) -> None:
        frames.append(msg.seq)
        digest.update(repr((session.clock.now_us, msg.t_s, msg.seq)).encode())  # when handed out, too
        digest.update(msg.jpeg)

    session.bus.subscribe(keys.CAMERA_IMAGE, frame)
    seen: set[str] = set()

    def pace(now_s: float, next_s: float) -> None:
        seen.update(t.name for t in threading.enumerate())

    before = {t.name for t in threading.enumerate()}
    result = session.run(pace=pace)
    assert len(frames) >= 10 * duration_s and session.bus.handler_errors == 0
    score = result.metrics.score
    return digest.hexdigest(), {"rms_m": score.rms_m, "laps": score.progress_laps}, seen - before


@pytest.mark.slow
def test_one_thread_makes_the_same_frames_and_score_on_the_session_thread_alone():
    one, score_one, new_one = _session(1)
    two, score_two, new_two = _session(2)
    assert one == two  # every frame byte for byte, at the same time and number
    assert score_one == score_two
    assert _session(2, camera_pipeline=False)[0] != two  # the digest sees when a frame is handed out
    assert any(name.endswith("-pipeline") for name in new_two)  # the camera's worker ran with 2
    assert not new_one  # with 1: no thread started for the session (neither the pipeline nor camera-rows)


def test_threads_must_be_1_or_2_and_the_config_names_the_field():
    assert SessionConfig().threads == 2
    for bad in (0, 3, True):
        with pytest.raises(ConfigError, match="session.threads"):
            SessionConfig(threads=bad)
    with pytest.raises(ConfigError, match="session.threads"):
        from_dict(SystemConfig, {"session": {"threads": 4}})


def test_auto_takes_one_thread_when_the_workers_fill_the_cpus(monkeypatch):
    monkeypatch.setattr(experiment_cli.os, "sched_getaffinity", lambda pid: {0, 1}, raising=False)
    assert experiment_cli.session_threads("auto", 2) == 1
    assert experiment_cli.session_threads("auto", 3) == 1
    assert experiment_cli.session_threads("auto", 1) == 2
    assert experiment_cli.session_threads("auto", 1, cluster=True) == 1  # a cluster's tasks take a CPU each
    assert experiment_cli.session_threads("2", 2) == 2
    assert experiment_cli.session_threads("1", 1) == 1


def test_a_bad_session_threads_is_one_line_and_exit_2(tmp_path, capsys):
    assert experiment_cli.main(["--session-threads", "3", "--out", str(tmp_path / "e")]) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and "--session-threads" in err[0]
    assert not (tmp_path / "e").exists()


def _chain_threads(chain: Chain) -> list[dict[str, Any]]:
    """run_chain in a worker, with the names of the threads alive during each session in its rows."""
    from pacavatar.nodes.session import Session

    real = Session.run
    seen: set[str] = set()

    def run(self: Session, progress: bool = False, pace: Any = None) -> Any:
        return real(self, progress, lambda a, b: seen.update(t.name for t in threading.enumerate()))

    Session.run = run  # type: ignore[method-assign]  # in the worker process only
    try:
        rows = run_chain(chain)
    finally:
        Session.run = real  # type: ignore[method-assign]
    return [{**r, "threads_seen": sorted(seen)} for r in rows]


@pytest.mark.slow
def test_a_worker_runs_its_sessions_on_the_threads_the_option_says():
    from pacavatar.experiment.backends import ProcessBackend, run_chains

    chains = [Chain("healthy", 5, "off", 1, 24.0, session_threads=n) for n in (1, 2)]
    backend = ProcessBackend(1)
    try:
        backend.start()
        results, failures = run_chains(backend, _chain_threads, chains)
    finally:
        backend.close()
    assert not failures
    by = {c.session_threads: results[c][0] for c in chains}
    assert not any(name.endswith("-pipeline") for name in by[1]["threads_seen"])
    assert any(name.endswith("-pipeline") for name in by[2]["threads_seen"])
    timing = {"wall_s", "cpu_s", "threads_seen"}
    assert json.dumps({k: v for k, v in by[1].items() if k not in timing}, sort_keys=True, default=str) == json.dumps(
        {k: v for k, v in by[2].items() if k not in timing}, sort_keys=True, default=str
    )
