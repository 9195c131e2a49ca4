"""The live operator's calibration the patient does alone (issue 11 items 4 and 6): the prompts
on a headless terminal, the mattress zero measured once and reused, "next" from the display, and
each gaze source the program builds, on the wall clock with the simulated patient."""

from __future__ import annotations

import json
import math
import os
import signal
import subprocess
import sys
import threading
import time
import types
import urllib.request
from collections.abc import Callable
from dataclasses import replace
from pathlib import Path

import numpy as np
import pytest

from _live import wait_for
from pacavatar.bus import keys
from pacavatar.config import ConfigError, SessionConfig
from pacavatar.msgs import GazeSample, Phase
from pacavatar.nodes.live import OperatorRunner
from pacavatar.nodes.live_config import OperatorLiveConfig, check_files, read_mattress_zero, write_mattress_zero
from pacavatar.perceive.pressure import MatCalibration
from pacavatar.perceive.steady import SteadyHoldConfig
from pacavatar.ui.prompts import PHASE_PROMPTS, prompt_line

SRC = str(Path(__file__).resolve().parents[2] / "src")
QUICK = SessionConfig(run_cognition=False, calib_script="adaptive")


def run_for(
    cfg: OperatorLiveConfig,
    seconds: float,
    during: Callable[[OperatorRunner], None] | None = None,
    stop_after_during: bool = False,
):
    """Build and run the operator program for ``seconds`` (its own thread); the runner and what
    it published or received (``_seen``). ``stop_after_during``: stop it (as Ctrl-C does) once
    ``during`` has returned, ``seconds`` being then only the longest it may take."""
    op = OperatorRunner(replace(cfg, duration_s=seconds))
    op.build()
    seen: list[tuple[str, object]] = []
    inner = op._seen
    op._seen = lambda topic, msg: (seen.append((topic, msg)), inner(topic, msg))[-1]  # type: ignore[method-assign]
    stop = threading.Event()
    t = threading.Thread(target=op.run, args=(stop,), daemon=True)
    t.start()
    if during is not None:
        during(op)
        if stop_after_during:
            stop.set()
    t.join(timeout=seconds + 120)  # start-up and shut-down are slow on a loaded machine
    assert not t.is_alive(), "the operator program did not finish"
    return op, seen


@pytest.mark.slow  # the whole calibration on the wall clock, ~15 s
def test_headless_operator_prints_and_speaks_each_prompt_and_saves_the_zero(tmp_path: Path) -> None:
    bin_dir = tmp_path / "bin"  # an espeak-ng that writes down what it is asked to say
    bin_dir.mkdir()
    said = tmp_path / "said.txt"
    (bin_dir / "espeak-ng").write_text(f'#!/bin/sh\nfor a; do last="$a"; done\nprintf "%s\\n" "$last" >> "{said}"\n')
    (bin_dir / "espeak-ng").chmod(0o755)
    env = {**os.environ, "PYTHONPATH": SRC + os.pathsep + os.environ.get("PYTHONPATH", "")}
    env["PATH"] = f"{bin_dir}{os.pathsep}{env.get('PATH', '')}"
    cmd = [sys.executable, "-m", "pacavatar.cli", "operator", "--http", "", "--no-cognition"]  # --speech auto
    cmd += ["--mattress-zero", "zero.json", "--summary", "s.json"]
    p = subprocess.Popen(cmd, cwd=tmp_path, env=env, stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)
    lines: list[str] = []
    timer = threading.Timer(150.0, p.kill)  # a hung program fails the test, it does not hang it
    timer.start()
    try:
        assert p.stdout is not None
        for line in p.stdout:
            lines.append(line.rstrip("\n"))
            if line.startswith("Calibration done"):
                p.send_signal(signal.SIGINT)  # as Ctrl-C: the program stops and writes its summary
        rc = p.wait(60)
    finally:
        timer.cancel()
    err = p.stderr.read() if p.stderr else ""
    assert rc == 0, err[-2000:]
    # the default script holds each posture twice (session.calib_lean_holds = 2): 11 postures, numbered across rounds
    postures = [*Phase.CALIBRATION, Phase.NEUTRAL, *Phase.LEANS]
    assert len(postures) == 11
    assert lines == [prompt_line(ph, step=k + 1, total=11) for k, ph in enumerate(postures)] + [
        prompt_line(Phase.DRIVE)
    ], lines
    assert lines[2] == "calibration 3/11: Lean forward as far as is comfortable and hold it"
    assert lines[7] == "calibration 8/11: Lean forward as far as is comfortable and hold it"  # the second hold
    spoken = [PHASE_PROMPTS[ph] for ph in (*postures, Phase.DRIVE)]
    wait_for(lambda: said.exists() and len(said.read_text().splitlines()) >= len(spoken), 10.0, "the spoken prompts")
    assert said.read_text().splitlines() == spoken
    zero = read_mattress_zero(tmp_path / "zero.json")
    assert len(zero.offsets) == 16 and max(zero.offsets) < 200  # the empty mattress reads little
    summary = json.loads((tmp_path / "s.json").read_text())
    assert summary["calibrated"] and summary["calibration"]["mattress_zero"] == "measured"
    # the simulated patient holds each posture: no phase waited for its timeout
    assert [h for _, h in summary["calibration"]["ended_by"]] == ["hold"] * 10


@pytest.mark.slow  # three short runs of the program, each stopped once the neutral phase starts, ~4 s
def test_a_saved_zero_is_reused_and_redo_measures_it_again(tmp_path: Path, capsys) -> None:
    path = tmp_path / "zero.json"
    cfg = OperatorLiveConfig(http="", speech="off", session=QUICK, mattress_zero=str(path))
    printed: list[str] = []

    def until(cond: Callable[[], object], what: str) -> Callable[[OperatorRunner], None]:
        """A ``during`` for ``run_for``: until ``cond()`` (the program's stdout so far in ``printed``)."""

        def during(op: OperatorRunner) -> None:
            wait_for(lambda: (printed.append(capsys.readouterr().out), cond())[1], 20.0, what)

        return during

    def out() -> str:
        text = "".join(printed) + capsys.readouterr().out
        printed.clear()
        return text

    # the empty phase (1 s), then it is saved as the neutral phase starts (after its prompt)
    op, _ = run_for(cfg, 30.0, until(path.exists, "the zero saved"), stop_after_during=True)
    first = read_mattress_zero(path)
    assert first.offsets == op.node.cog.mat.offsets and op.side.script.steps[0].phase == Phase.EMPTY
    assert "calibration 1/11: Keep the mattress empty" in out()
    saved = path.read_bytes()
    # the second run: no empty phase, the same zero (nothing written when its neutral phase starts)
    prompted = until(lambda: "Sit relaxed" in "".join(printed), "the neutral prompt")
    op, _ = run_for(cfg, 30.0, prompted, stop_after_during=True)
    assert op.side.script.steps[0].phase == Phase.NEUTRAL and op.node.cog.mat.offsets == first.offsets
    assert path.read_bytes() == saved
    text = out()
    assert "mattress empty" not in text and "calibration 1/10: Sit relaxed" in text  # only the postures it asks for
    write_mattress_zero(path, MatCalibration(offsets=(100.0,) * 16))  # another mattress's zero
    measured = until(lambda: read_mattress_zero(path).offsets != (100.0,) * 16, "the zero measured again")
    op, _ = run_for(replace(cfg, mattress_zero_redo=True), 30.0, measured, stop_after_during=True)
    again = read_mattress_zero(path)
    assert op.side.script.steps[0].phase == Phase.EMPTY
    assert again.offsets != (100.0,) * 16 and np.allclose(again.offsets, first.offsets, atol=30)


def test_a_bad_zero_file_is_refused_before_anything_starts(tmp_path: Path) -> None:
    path = tmp_path / "zero.json"
    write_mattress_zero(path, MatCalibration())
    good = json.loads(path.read_text())
    for change, needle in (
        ({"channels": 8}, "8 channels"),
        ({"version": 9}, "version 9"),
        ({"offsets": [1.0] * 15}, "offsets"),
        ({"offsets": [float("nan")] * 16}, "offsets"),
        ({"gains": [0.0] * 16}, "gains"),
        ({"curve": "cubic"}, "curve"),
        ({"kind": "something else"}, "kind"),
    ):
        path.write_text(json.dumps({**good, **change}))
        with pytest.raises(ConfigError, match=f"operator.mattress_zero.*{needle}"):
            check_files(OperatorLiveConfig(http="", mattress_zero=str(path)))
    path.write_text(json.dumps(good))
    check_files(OperatorLiveConfig(http="", mattress_zero=str(path)))
    check_files(OperatorLiveConfig(http="", mattress_zero=str(tmp_path / "new.json")))  # to be measured
    with pytest.raises(ConfigError, match="mattress_zero_redo needs"):
        check_files(OperatorLiveConfig(http="", mattress_zero_redo=True))


@pytest.mark.slow  # the calibration advanced by "next" on the wall clock, ~4 s
def test_next_from_the_display_ends_each_phase(tmp_path: Path) -> None:
    token = tmp_path / "token"
    cfg = OperatorLiveConfig(
        http="127.0.0.1:0",
        http_token_file=str(token),
        speech="off",
        session=replace(QUICK, calib_timeout_s=600.0, calib_lean_holds=1),  # one round: five "next"s
        steady=SteadyHoldConfig(hold_s=60.0),  # no hold ends a phase: only "next" does
    )

    def press_next(op: OperatorRunner) -> None:
        wait_for(lambda: op.node.phase == Phase.NEUTRAL, 60.0, "the neutral phase")
        wait_for(token.exists, 10.0, "the token file")
        time.sleep(1.0)  # the patient sits down: some of the posture seen
        ph = op.hub.status()["phase"]  # the bar is the steady hold (60 s here), not the 600 s timeout
        assert ph["hold"] is not None and ph["progress"] == ph["hold"] < 0.1, ph
        req = urllib.request.Request(
            f"http://127.0.0.1:{op.http_port}/next",
            method="POST",
            headers={"X-Pacavatar-Token": token.read_text().strip()},
        )
        with urllib.request.urlopen(req, timeout=10) as r:  # curl's way: POST /next with the token
            assert r.status == 202
        for phase in Phase.LEANS:
            wait_for(lambda p=phase: op.node.phase == p, 10.0, f"the {phase} phase")
            time.sleep(0.3)  # some of the posture seen
            assert op.hub.request_next("test")  # the display's "ready/next" (the hub's on_next)
        wait_for(lambda: op.node.calibration is not None, 10.0, "the calibration")

    op, _ = run_for(cfg, 30.0, during=press_next, stop_after_during=True)  # ~4 s: stopped once calibrated
    assert op.side.script.ended_by == [(p, "next") for p in ("neutral", "forward", "back", "left", "right")]
    assert op.next_requests["accepted"] == 5


# -- gaze sources ---------------------------------------------------------------------------------
class FakeTobiiSdk(types.ModuleType):
    """A stand-in for the Tobii Pro SDK module: one tracker streaming gaze at 90 Hz on its thread."""

    def __init__(self) -> None:
        super().__init__("tobii_research")
        self.EYETRACKER_GAZE_DATA = "gaze"
        self._stop = threading.Event()
        sdk = self

        class Tracker:
            model, address, device_name, serial_number, firmware_version = "Fake Pro", "tet-tcp://x", "f", "1", "1"

            def subscribe_to(self, stream, callback, as_dictionary=False):
                def stream_gaze():
                    while not sdk._stop.wait(1 / 90):
                        p = (0.25, 0.75)
                        callback(
                            {
                                "system_time_stamp": sdk.get_system_time_stamp(),
                                "left_gaze_point_on_display_area": p,
                                "left_gaze_point_validity": 1,
                                "right_gaze_point_on_display_area": p,
                                "right_gaze_point_validity": 1,
                            }
                        )

                threading.Thread(target=stream_gaze, daemon=True).start()

            def unsubscribe_from(self, stream, callback=None):
                sdk._stop.set()

        self._tracker = Tracker()

    def find_all_eyetrackers(self):
        return (self._tracker,)

    def get_system_time_stamp(self) -> int:
        return int(time.monotonic() * 1e6)


@pytest.mark.slow  # a short run of the program per source, ~2 s each (~150 samples of the 20 asked)
@pytest.mark.parametrize("kind", ["sim", "mouse", "websocket", "tobii"])
def test_each_gaze_source_reaches_the_bus(kind: str, monkeypatch) -> None:
    display = "127.0.0.1:0" if kind == "mouse" else ""  # the pointer is on the display's page
    spec = "websocket:ws://127.0.0.1:1" if kind == "websocket" else kind  # the bridge's port comes below
    cfg = OperatorLiveConfig(http="", display=display, speech="off", session=QUICK, gaze=spec)
    during = None
    expect: tuple[float, float] | None = None
    server = None
    if kind == "mouse":
        expect = (0.4, 0.6)

        def during(op: OperatorRunner) -> None:  # the pointer over the display page
            wait_for(lambda: op.keeper is not None and op.keeper("gaze"), 60.0, "the pointer connected")
            for _ in range(100):
                op.hub.push_gaze(0.4, 0.6)
                time.sleep(0.01)

    elif kind == "websocket":
        from websockets.sync.server import serve

        def bridge(ws):  # a Tobii Stream Engine bridge on loopback (shared/protocols/gaze.md)
            json.loads(ws.recv(timeout=5.0))  # set_screen_size
            while True:
                ws.send(json.dumps({"type": "gaze", "x": 480, "y": 810}))
                time.sleep(1 / 60)

        server = serve(bridge, "127.0.0.1", 0)
        threading.Thread(target=server.serve_forever, daemon=True).start()
        cfg = replace(cfg, gaze=f"websocket:ws://127.0.0.1:{server.socket.getsockname()[1]}")
        expect = (480 / 1920, 810 / 1080)
    elif kind == "tobii":
        monkeypatch.setitem(sys.modules, "tobii_research", FakeTobiiSdk())
        expect = (0.25, 0.75)
    try:
        op, seen = run_for(cfg, 2.0, during)
    finally:
        if server is not None:
            server.shutdown()
    gaze = [m for topic, m in seen if topic == keys.OPERATOR_GAZE]
    assert len(gaze) >= 20 and all(isinstance(g, GazeSample) for g in gaze)
    events = [m.kind for topic, m in seen if topic == keys.EVENTS]
    assert "gaze.connected" in events and "gaze.connect_failed" not in events
    said = [(m.kind, m.source, m.detail, m.t_s) for topic, m in seen if topic == keys.EVENTS]
    assert len(set(said)) == len(said)  # each recorded once, as published, not again as the bus echoes it
    valid = [g for g in gaze if g.valid]
    if expect is not None:
        assert all(math.isclose(g.x, expect[0]) and math.isclose(g.y, expect[1]) for g in valid)
    else:  # the simulated eyes look around the display
        assert valid and all(-1.0 <= g.x <= 2.0 for g in valid)
