"""Recordings survive a crash: ``.part`` while written, a chunk out every second, ``pacavatar recover``."""

from __future__ import annotations

import io
import os
import random
import re
import shutil
import signal
import subprocess
import sys
import time
from pathlib import Path

import pytest
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st
from mcap.data_stream import ReadDataStream
from mcap.reader import make_reader
from mcap.records import Chunk, Message
from mcap.stream_reader import breakup_chunk

from pacavatar import msgs
from pacavatar.bus import keys
from pacavatar.cli import main
from pacavatar.record.reader import PartialRecordingError, read_messages
from pacavatar.record.recorder import BATCH, McapRecorder, part_path
from pacavatar.record.recover import RecoverError, recover

SRC = str(Path(__file__).resolve().parents[2] / "src")


def _odom(t: float) -> msgs.Odometry:
    return msgs.Odometry(t, t, 0.0, 0.0, 0.0, 0.0)


def _seek_read(path: Path) -> list:
    """Messages through the mcap seeking reader (summary and chunk indexes), in log-time order."""
    with open(path, "rb") as fh:
        r = make_reader(fh)
        summary = r.get_summary()
        assert summary is not None and summary.statistics is not None
        got = [m for _s, _c, m in r.iter_messages(log_time_order=True)]
        assert summary.statistics.message_count == len(got)
        assert sum(ci.message_end_time >= ci.message_start_time for ci in summary.chunk_indexes) == len(
            summary.chunk_indexes
        )
        return got


def test_a_recording_is_a_part_until_closed(tmp_path: Path) -> None:
    path = tmp_path / "s.mcap"
    rec = McapRecorder(path, config={"x": 1})
    rec.on_message(keys.BASE_ODOM, _odom(0.0))
    assert part_path(path).is_file() and not path.exists()
    rec.close()
    assert path.is_file() and not part_path(path).exists()
    assert len(list(read_messages(path))) == 1


def test_a_chunk_goes_out_every_second_of_log_time(tmp_path: Path) -> None:
    rec = McapRecorder(tmp_path / "s.mcap", batch=1)  # each message encoded as heard: the chunk rule alone
    for k in range(501):  # 5 s at 100 Hz
        rec.on_message(keys.BASE_ODOM, _odom(0.01 * k))
    snap = tmp_path / "snap.mcap.part"
    shutil.copy(rec.part_path, snap)  # what a SIGKILL now would leave
    rec.close()
    rep = recover(snap)
    assert rep.chunks >= 4 and not rep.complete
    assert rep.t_last_s is not None and rep.t_last_s >= 5.0 - 1.0 - 0.011
    got = list(read_messages(rep.out))
    assert len(got) == rep.messages and [round(m.t_s, 2) for _t, m in got] == [
        round(0.01 * k, 2) for k in range(rep.messages)
    ]


@pytest.mark.parametrize("batch", [BATCH, 100])
def test_a_killed_recording_loses_at_most_its_chunk_and_a_batch(tmp_path: Path, batch: int) -> None:
    """Queued messages are encoded every ``batch`` of them: a SIGKILL loses the chunk in progress
    (under ``flush_interval_s`` of log time) and at most one batch not yet encoded. (Log time in
    steps of 1 s and chunks of 10 s: the watchdog, which drains the queue every 5 s of wall time
    here, never runs within the test.)"""
    rec = McapRecorder(tmp_path / "s.mcap", batch=batch, flush_interval_s=10.0)
    n = 1001  # 1000 s of log time at 1 Hz
    for k in range(n):
        rec.on_message(keys.BASE_ODOM, _odom(float(k)))
    snap = tmp_path / "snap.mcap.part"
    shutil.copy(rec.part_path, snap)
    rec.close()
    rep = recover(snap)
    assert rep.t_last_s is not None and rep.t_last_s >= (n - 1) - 10.0 - batch - 1.0
    assert rep.t_last_s <= n - 1 - n % batch  # nothing of the batch still queued reached the file
    assert [m.t_s for _t, m in read_messages(rep.out)] == [float(k) for k in range(rep.messages)]


def test_a_quiet_recorder_still_writes_its_chunk_out_within_2_s(tmp_path: Path) -> None:
    rec = McapRecorder(tmp_path / "s.mcap")
    rec.on_message(keys.BASE_ODOM, _odom(0.0))  # then nothing: only the watchdog can write it out
    time.sleep(2.6)
    snap = tmp_path / "snap.mcap.part"
    shutil.copy(rec.part_path, snap)
    rec.close()
    assert recover(snap).messages == 1


def _small_recording(tmp_path: Path) -> tuple[bytes, list[tuple[int, int]]]:
    """A finished recording of many small chunks and, per chunk, (end offset, messages)."""
    path = tmp_path / "small.mcap"
    rec = McapRecorder(path, config={"a": 1}, config_toml="a = 1", flush_interval_s=0.05)
    for k in range(60):
        rec.on_message(keys.BASE_ODOM, _odom(0.02 * k))
        if k % 7 == 0:
            rec.on_message(keys.EVENTS, msgs.Event(t_s=0.02 * k, kind="test.tick", detail=str(k), source="test"))
    rec.close()
    with open(path, "rb") as fh:
        summary = make_reader(fh).get_summary()
    data = path.read_bytes()
    ends = []
    for ci in summary.chunk_indexes:
        body = io.BytesIO(data[ci.chunk_start_offset + 9 : ci.chunk_start_offset + ci.chunk_length])
        records = breakup_chunk(Chunk.read(ReadDataStream(body)), validate_crc=True)
        ends.append((ci.chunk_start_offset + ci.chunk_length, sum(isinstance(r, Message) for r in records)))
    return data, ends


@pytest.fixture(scope="module")
def small(tmp_path_factory: pytest.TempPathFactory) -> tuple[bytes, list[tuple[int, int]]]:
    return _small_recording(tmp_path_factory.mktemp("small"))


def _check_cut(data: bytes, ends: list[tuple[int, int]], cut: int, d: Path) -> None:
    part = d / f"cut{cut}.mcap.part"
    part.write_bytes(data[:cut])
    if cut < 8:
        with pytest.raises(RecoverError, match="not an MCAP"):
            recover(part)
        return
    rep = recover(part, force=True)
    expected = sum(n for end, n in ends if end <= cut)
    assert rep.messages == expected, f"cut at {cut}: kept {rep.messages}, {expected} complete"
    assert len(_seek_read(rep.out)) == expected
    assert len(list(read_messages(rep.out))) == expected


def test_recover_of_a_cut_at_each_record_boundary(small, tmp_path: Path) -> None:
    data, ends = small
    assert len(ends) >= 10 and sum(n for _e, n in ends) == 60 + 9 + 9  # odometry, events and their /log copies
    cuts = {0, 7, 8, 9, len(data)}
    for end, _n in ends:
        cuts.update({end - 1, end, end + 1})
    for cut in sorted(c for c in cuts if 0 <= c <= len(data)):
        _check_cut(data, ends, cut, tmp_path)


@settings(max_examples=150, deadline=None, suppress_health_check=[HealthCheck.function_scoped_fixture])
@given(frac=st.floats(0.0, 1.0))
def test_recover_never_crashes_on_a_cut_anywhere(small, tmp_path: Path, frac: float) -> None:
    data, ends = small
    _check_cut(data, ends, int(frac * len(data)), tmp_path)


def test_recover_command_line(tmp_path: Path, capsys) -> None:
    path = tmp_path / "s.mcap"
    rec = McapRecorder(path)
    for k in range(300):
        rec.on_message(keys.BASE_ODOM, _odom(0.01 * k))
    part = tmp_path / "crash.mcap.part"
    shutil.copy(rec.part_path, part)
    rec.close()
    assert main(["recover", str(part)]) == 0
    out = capsys.readouterr().out
    assert "kept:" in out and "dropped:" in out and str(tmp_path / "crash.mcap") in out
    before = (tmp_path / "crash.mcap").read_bytes()
    assert main(["recover", str(part)]) == 2  # no overwrite without --force
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and err[0].startswith("pacavatar recover") and "--force" in err[0]
    assert (tmp_path / "crash.mcap").read_bytes() == before
    assert main(["recover", str(part), "--out", str(tmp_path / "other.mcap")]) == 0
    assert main(["recover", str(part), "--force"]) == 0
    capsys.readouterr()
    (tmp_path / "junk.part").write_bytes(b"\x00" * 100)
    assert main(["recover", str(tmp_path / "junk.part")]) == 2
    assert "not an MCAP" in capsys.readouterr().err
    assert main(["recover", str(tmp_path)]) == 2  # a folder
    assert main(["recover", str(tmp_path / "missing.part")]) == 2
    assert sorted(p.name for p in tmp_path.iterdir() if p.name.startswith(".")) == []  # no temporary left


def test_finish_unfinished_only_touches_a_killed_recording(tmp_path: Path) -> None:
    from pacavatar.record.recover import finish_unfinished

    path = tmp_path / "robot.mcap"
    assert finish_unfinished(path) is None  # nothing there
    rec = McapRecorder(path, flush_interval_s=0.01, batch=1)  # each message encoded as heard
    for k in range(5):
        rec.on_message(keys.BASE_ODOM, _odom(0.02 * k))
    rep = finish_unfinished(path)
    assert rep is not None and rep.messages >= 3 and path.is_file()
    assert finish_unfinished(path) is None  # a finished file is left alone
    rec.close()


def test_readers_and_slam_refuse_a_part(tmp_path: Path, capsys) -> None:
    path = tmp_path / "s.mcap"
    rec = McapRecorder(path)
    rec.on_message(keys.BASE_ODOM, _odom(0.0))
    with pytest.raises(PartialRecordingError, match="pacavatar recover"):
        read_messages(rec.part_path)
    assert main(["slam", str(rec.part_path), "--out", str(tmp_path / "o"), "--no-progress"]) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and "recover" in err[0]
    assert not (tmp_path / "o").exists()
    rec.close()


def _env() -> dict[str, str]:
    return {**os.environ, "PYTHONPATH": SRC + os.pathsep + os.environ.get("PYTHONPATH", "")}


class _Growth:
    """Polls a file's size: when did it last grow?"""

    def __init__(self, path: Path) -> None:
        self.path = path
        self.size = -1
        self.last_growth = 0.0

    def poll(self) -> int:
        try:
            s = self.path.stat().st_size
        except FileNotFoundError:
            return -1
        if s > self.size:
            self.size = s
            self.last_growth = time.monotonic()
        return s


@pytest.mark.slow
def test_a_demo_killed_at_a_random_moment_is_recovered(tmp_path: Path) -> None:
    seed = random.randrange(1 << 30)
    rng = random.Random(seed)
    out = tmp_path / "run"
    cfg = tmp_path / "no_camera.toml"  # without camera frames a 1 MiB chunk takes a minute: only time flushes
    cfg.write_text("[session]\nrecord_camera = false\n")
    cmd = [
        sys.executable,
        "-m",
        "pacavatar.cli",
        "demo",
        "--duration",
        "120",
        "--devices",
        "sim",
        "--out",
        str(out),
        "--config",
        str(cfg),
    ]
    p = subprocess.Popen(cmd, stdout=subprocess.DEVNULL, stderr=subprocess.PIPE, env=_env(), cwd=tmp_path)
    part = out / "session.mcap.part"
    g = _Growth(part)
    try:
        deadline = time.monotonic() + 120
        while g.poll() < 5_000:  # the session is recording
            assert p.poll() is None and time.monotonic() < deadline, "the demo did not start recording"
            time.sleep(0.02)
        wait = rng.uniform(2.0, 5.0)
        t_end = time.monotonic() + wait
        while time.monotonic() < t_end:
            g.poll()
            time.sleep(0.02)
        assert p.poll() is None
        p.send_signal(signal.SIGKILL)
        t_kill = time.monotonic()
        err = p.communicate(timeout=10)[1].decode(errors="replace")
    finally:
        if p.poll() is None:
            p.kill()
            p.wait()
    g.poll()
    assert t_kill - g.last_growth <= 2.2, (
        f"seed {seed}: nothing written for {t_kill - g.last_growth:.2f} s before the kill"
    )
    shown = [int(a) for a in re.findall(r"(\d+)/120 \[", err)]
    assert shown, err[-500:]
    rep = recover(part)
    got = _seek_read(rep.out)
    assert len(got) == rep.messages > 1000
    topics = {t for t, _m in read_messages(rep.out)}
    assert {keys.BASE_ODOM, keys.MAT_PRESSURE, keys.LIDAR_SCAN} <= topics
    # the progress bar showed whole simulated seconds up to the kill: at most ~2 s of them are lost
    assert rep.t_last_s >= shown[-1] - 2.0, (
        f"seed {seed}: kept up to {rep.t_last_s:.2f} s, the session was at {shown[-1]} s"
    )


@pytest.mark.slow
def test_live_recordings_killed_at_6_s_keep_their_messages(tmp_path: Path) -> None:
    from pacavatar.nodes.live.demo import _free_port

    port = _free_port()
    exe = [sys.executable, "-m", "pacavatar.nodes.live"]
    robot = exe + ["robot", "--listen", f"tcp/127.0.0.1:{port}", "--record", str(tmp_path / "robot.mcap")]
    operator = exe + [
        "operator",
        "--connect",
        f"tcp/127.0.0.1:{port}",
        "--arm-on-start",
        "--no-cognition",  # its warm-up before the loop takes minutes on a loaded machine; not what is tested here
        "--http",
        "127.0.0.1:0",
        "--record",
        str(tmp_path / "operator.mcap"),
    ]
    procs = [
        subprocess.Popen(c, stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL, env=_env(), cwd=tmp_path)
        for c in (robot, operator)
    ]
    growth = [_Growth(tmp_path / "robot.mcap.part"), _Growth(tmp_path / "operator.mcap.part")]
    try:
        deadline = time.monotonic() + 90  # a loaded machine takes a while to import and open Zenoh
        while min(g.poll() for g in growth) < 0:
            assert all(p.poll() is None for p in procs) and time.monotonic() < deadline, "no recording started"
            time.sleep(0.02)
        t_end = time.monotonic() + 6.0  # 6 s of recording, then SIGKILL
        while time.monotonic() < t_end:
            for g in growth:
                g.poll()
            time.sleep(0.02)
        for p in procs:
            assert p.poll() is None
            p.send_signal(signal.SIGKILL)
        t_kill = time.monotonic()
        for p in procs:
            p.wait(timeout=10)
    finally:
        for p in procs:
            if p.poll() is None:
                p.kill()
                p.wait()
    for g, must in zip(growth, ({keys.EVENTS, keys.BASE_ODOM}, {keys.EVENTS, keys.MAT_PRESSURE, keys.OPERATOR_COG})):
        g.poll()
        assert t_kill - g.last_growth <= 2.2, f"{g.path.name}: nothing written for {t_kill - g.last_growth:.2f} s"
        rep = recover(g.path)
        assert rep.messages > 50, rep.lines()
        assert rep.t_last_s - rep.t_first_s >= 2.0, rep.lines()
        assert must <= {t for t, _m in read_messages(rep.out)}
        assert len(_seek_read(rep.out)) == rep.messages
