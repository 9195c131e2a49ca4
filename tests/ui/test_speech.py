"""Speaking the calibration's prompts (ui/speech.py, ui/prompts.py), with a stand-in espeak-ng."""

from __future__ import annotations

import io
import time
from pathlib import Path

import pytest

from pacavatar.msgs import Phase
from pacavatar.ui.prompts import PHASE_PROMPTS, Prompter, prompt_line
from pacavatar.ui.speech import EspeakSpeaker, NullSpeaker, SpeechUnavailable, make_speaker


def fake_espeak(d: Path) -> tuple[Path, Path]:
    """An ``espeak-ng`` that writes what it was asked to say, one line per call."""
    log = d / "said.txt"
    exe = d / "espeak-ng"
    exe.write_text(f'#!/bin/sh\nfor a; do last="$a"; done\nprintf "%s\\n" "$last" >> "{log}"\n')
    exe.chmod(0o755)
    return exe, log


def wait_lines(log: Path, n: int, timeout_s: float = 20.0) -> list[str]:
    end = time.monotonic() + timeout_s
    while time.monotonic() < end:
        lines = log.read_text().splitlines() if log.exists() else []
        if len(lines) >= n:
            return lines
        time.sleep(0.02)
    raise AssertionError(f"espeak-ng said {log.read_text() if log.exists() else 'nothing'!r}")


def test_auto_speaks_with_espeak_ng_where_it_is_and_is_silent_where_it_is_not(tmp_path: Path) -> None:
    exe, log = fake_espeak(tmp_path)
    sp = make_speaker("auto", which=lambda name: str(exe) if name == "espeak-ng" else None)
    assert isinstance(sp, EspeakSpeaker)
    t0 = time.monotonic()
    sp.say("Lean forward as far as is comfortable and hold it")
    assert time.monotonic() - t0 < 0.5  # handed to the worker: never waits for the engine
    assert wait_lines(log, 1) == ["Lean forward as far as is comfortable and hold it"]
    sp.say("Lean back as far as is comfortable and hold it")  # (one still speaking would be cut short)
    assert wait_lines(log, 2)[1] == "Lean back as far as is comfortable and hold it"
    assert sp.spoken == 2 and sp.failures == 0
    sp.close()
    assert isinstance(make_speaker("auto", which=lambda name: None), NullSpeaker)
    assert isinstance(make_speaker("off", which=lambda name: str(exe)), NullSpeaker)
    with pytest.raises(SpeechUnavailable, match="espeak-ng"):
        make_speaker("on", which=lambda name: None)
    with pytest.raises(ValueError):
        make_speaker("loud")


def test_a_speaker_that_cannot_start_fails_nothing(tmp_path: Path) -> None:
    sp = EspeakSpeaker(str(tmp_path / "no-such-espeak"))
    sp.say("hello")
    sp.close()
    assert sp.failures == 1 and sp.spoken == 0


def test_the_prompter_prints_one_line_per_phase_and_speaks_it() -> None:
    out = io.StringIO()
    spoken = NullSpeaker()
    pr = Prompter(out, spoken)
    for phase in (*Phase.CALIBRATION, Phase.SETTLE, Phase.DRIVE):
        pr.phase(phase)
    pr.phase(Phase.DRIVE)
    lines = out.getvalue().splitlines()
    assert lines[0] == "calibration 1/6: Keep the mattress empty for a moment: measuring its zero"
    assert lines[5] == "calibration 6/6: Lean to your right as far as is comfortable and hold it"
    assert len(lines) == 8 and lines[6] == lines[7] == PHASE_PROMPTS[Phase.DRIVE]  # settling says nothing
    assert spoken.said[:6] == [PHASE_PROMPTS[p] for p in Phase.CALIBRATION]
    assert (
        prompt_line(Phase.NEUTRAL, again=True)
        == "calibration 2/6: again: Sit relaxed in your usual position and keep still"
    )
    silent = Prompter(None, NullSpeaker())
    assert silent.phase(Phase.FORWARD) == prompt_line(Phase.FORWARD)  # not printed, still spoken


def test_speech_on_without_espeak_ng_is_bad_input(monkeypatch) -> None:
    from pacavatar.config import ConfigError
    from pacavatar.nodes.live_config import OperatorLiveConfig, check_files

    monkeypatch.setattr("pacavatar.ui.speech.shutil.which", lambda name: None)
    with pytest.raises(ConfigError, match="operator.speech = 'on'.*espeak-ng is not installed"):
        check_files(OperatorLiveConfig(http="", speech="on"))
    check_files(OperatorLiveConfig(http="", speech="auto"))  # auto: silent where it is absent


def test_the_prompts_number_the_postures_across_the_rounds() -> None:
    """Two holds of each lean (``session.calib_lean_holds = 2``): the second round goes on counting,
    and a repeated phase keeps its number."""
    out = io.StringIO()
    pr = Prompter(out, NullSpeaker(), total=11)
    for phase in (*Phase.CALIBRATION, Phase.NEUTRAL, Phase.FORWARD, Phase.FORWARD, *Phase.LEANS[1:], Phase.DRIVE):
        pr.phase(phase)
    lines = out.getvalue().splitlines()
    assert lines[2] == "calibration 3/11: Lean forward as far as is comfortable and hold it"
    assert lines[6] == "calibration 7/11: Sit relaxed in your usual position and keep still"
    assert lines[7] == "calibration 8/11: Lean forward as far as is comfortable and hold it"
    assert lines[8] == "calibration 8/11: again: Lean forward as far as is comfortable and hold it"
    assert lines[11] == "calibration 11/11: Lean to your right as far as is comfortable and hold it"
    assert lines[12] == PHASE_PROMPTS[Phase.DRIVE]
