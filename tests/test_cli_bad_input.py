"""Bad input anywhere on the command line: one line on stderr naming the thing, exit 2, nothing left.

Each row is a command line run in a fresh folder holding a few prepared files (a binary file, a
folder, a plain file, a broken calibration); after the run the folder must hold exactly what it
held before, and no program may still be running (a timeout fails the row: startup errors that
used to hang the live programs).

Every row runs in this process through ``pacavatar.cli.main`` (what ``python -m pacavatar.cli``
calls), with the real interpreter's surroundings: its own working folder, ``sys.argv``, the root
logger bare so ``main``'s ``logging.basicConfig`` writes to the captured stderr (file descriptors
captured too), SystemExit turned into the exit code as the interpreter does; and it must leave no
thread running. One row of each sub-command also runs as a real ``python -m pacavatar.cli``
process, which proves the entry point itself (the exit code of the process, its stderr from a
cold import of that sub-command). In-process the suite pays for the imports once instead of
~1.4 s of CPU per row.
"""

from __future__ import annotations

import logging
import os
import signal
import subprocess
import sys
import threading
import time
from pathlib import Path

import pytest

import pacavatar.cli

SRC = str(Path(__file__).resolve().parents[1] / "src")

BIN = "bin.toml"  # random bytes, not UTF-8
ROWS: list[tuple[str, list[str], str]] = [
    # -- demo ------------------------------------------------------------------------------------
    ("demo binary scenario", ["demo", "--scenario", BIN], BIN),
    ("demo binary config", ["demo", "--config", BIN], BIN),
    ("demo binary profile", ["demo", "--profile", BIN], BIN),
    ("demo duration 1e12", ["demo", "--duration", "1e12"], "3600"),
    ("demo duration nan", ["demo", "--duration", "nan"], "duration_s"),
    ("demo duration negative", ["demo", "--duration", "-5"], "duration_s"),
    ("demo negative seed", ["demo", "--seed", "-1"], "seed"),
    ("demo seed beyond 64 bits", ["demo", "--seed", str(2**64)], "seed"),
    ("demo unknown profile", ["demo", "--profile", "nobody"], "nobody"),
    ("demo scenario folder", ["demo", "--scenario", "adir"], "adir"),
    ("demo config folder", ["demo", "--config", "adir"], "adir"),
    ("demo missing scenario", ["demo", "--scenario", "missing.toml"], "missing.toml"),
    ("demo config wrong type", ["demo", "--config", "wrongtype.toml"], "duration_s"),
    ("demo config section not a table", ["demo", "--config", "notable.toml"], "session"),
    ("demo config negative repeat", ["demo", "--config", "badrepeat.toml"], "session.repeat"),
    ("demo out is a file", ["demo", "--out", "afile"], "afile"),
    ("demo out unwritable", ["demo", "--out", "/proc/pacavatar-nope"], "--out"),
    # -- robot -----------------------------------------------------------------------------------
    ("robot listen garbage", ["robot", "--listen", "garbage"], "link.listen"),
    ("robot listen port 99999", ["robot", "--listen", "tcp/127.0.0.1:99999"], "port"),
    ("robot connect without port", ["robot", "--connect", "tcp/localhost"], "link.connect"),
    ("robot avatar id wildcard", ["robot", "--avatar-id", "**"], "avatar_id"),
    ("robot avatar id slash", ["robot", "--avatar-id", "a/b"], "avatar_id"),
    ("robot missing credentials", ["robot", "--credentials", "/nonexistent"], "credentials_file"),
    ("robot missing password file", ["robot", "--password-file", "/nonexistent"], "password_file"),
    ("robot missing tls folder", ["robot", "--tls", "/nonexistent"], "tls_dir"),
    ("robot duration -1", ["robot", "--duration", "-1"], "duration_s"),
    ("robot duration 1e12", ["robot", "--duration", "1e12"], "duration_s"),
    ("robot duration nan", ["robot", "--duration", "nan"], "duration_s"),
    ("robot binary config", ["robot", "--config", BIN], BIN),
    ("robot binary scenario", ["robot", "--scenario", BIN], BIN),
    ("robot negative seed", ["robot", "--seed", "-1"], "seed"),
    ("robot foxglove port 99999", ["robot", "--foxglove", "99999"], "foxglove_port"),
    ("robot unknown base", ["robot", "--base", "bogus"], "robot.base"),
    ("robot record into a folder", ["robot", "--record", "adir"], "record_path"),
    ("robot record unwritable", ["robot", "--record", "/proc/pacavatar-nope/x.mcap"], "record_path"),
    ("robot summary under a file", ["robot", "--summary", "afile/x.json"], "summary_path"),
    # -- operator --------------------------------------------------------------------------------
    ("operator http garbage", ["operator", "--http", "garbage"], "operator.http"),
    ("operator http port 99999", ["operator", "--http", "127.0.0.1:99999"], "operator.http"),
    ("operator display garbage", ["operator", "--display", "garbage"], "operator.display"),
    ("operator display bad host", ["operator", "--display", "a b:8080"], "operator.display"),
    ("operator binary calibration", ["operator", "--calibration", "bin.json"], "calibration_file"),
    ("operator missing calibration", ["operator", "--calibration", "missing.json"], "calibration_file"),
    ("operator calibration folder", ["operator", "--calibration", "adir"], "calibration_file"),
    ("operator calibration not one", ["operator", "--calibration", "notcalib.json"], "calibration_file"),
    ("operator unknown profile", ["operator", "--profile", "nobody"], "nobody"),
    ("operator binary profile", ["operator", "--profile", BIN], BIN),
    (
        "operator save calibration unwritable",
        ["operator", "--save-calibration", "/proc/pacavatar-nope/c.json"],
        "save_calibration",
    ),
    ("operator binary config", ["operator", "--config", BIN], BIN),
    ("operator duration -1", ["operator", "--duration", "-1"], "duration_s"),
    ("operator mattress zero not one", ["operator", "--mattress-zero", "notcalib.json"], "mattress_zero"),
    ("operator binary mattress zero", ["operator", "--mattress-zero", "bin.json"], "mattress_zero"),
    ("operator mattress zero folder", ["operator", "--mattress-zero", "adir"], "mattress_zero"),
    (
        "operator mattress zero unwritable",
        ["operator", "--mattress-zero", "/proc/pacavatar-nope/z.json"],
        "mattress_zero",
    ),
    ("operator zero redo without a file", ["operator", "--mattress-zero-redo"], "mattress_zero_redo"),
    ("operator gaze mouse without display", ["operator", "--gaze", "mouse"], "operator.display"),
    ("operator gaze websocket without url", ["operator", "--gaze", "websocket:localhost:8887"], "operator.gaze"),
    ("operator unknown gaze", ["operator", "--gaze", "eyes"], "operator.gaze"),
    ("operator speech bogus", ["operator", "--speech", "loud"], "--speech"),
    ("operator calibration script bogus", ["operator", "--calibration-script", "fast"], "--calibration-script"),
    # -- certs -----------------------------------------------------------------------------------
    ("certs out /etc/passwd", ["certs", "--out", "/etc/passwd"], "/etc/passwd"),
    ("certs days 100000000", ["certs", "--out", "c", "--days", "100000000"], "days"),
    ("certs days 0", ["certs", "--out", "c", "--days", "0"], "days"),
    ("certs out unwritable", ["certs", "--out", "/proc/pacavatar-nope"], "--out"),
    ("certs avatar id wildcard", ["certs", "--out", "c", "--avatar-id", "**"], "avatar_id"),
    # -- slam ------------------------------------------------------------------------------------
    ("slam resolution 0", ["slam", "log.mcap", "--out", "s", "--resolution", "0"], "resolution_m"),
    ("slam resolution nan", ["slam", "log.mcap", "--out", "s", "--resolution", "nan"], "resolution_m"),
    ("slam negative range", ["slam", "log.mcap", "--out", "s", "--max-range", "-1"], "max_range_m"),
    ("slam out is a file", ["slam", "log.mcap", "--out", "afile"], "afile"),
    ("slam binary log", ["slam", BIN, "--out", "s"], BIN),
    ("slam binary mcap", ["slam", "bin.mcap", "--out", "s"], "bin.mcap"),
    ("slam unfinished recording", ["slam", "x.mcap.part", "--out", "s"], "recover"),
    ("slam missing log", ["slam", "missing.mcap", "--out", "s"], "missing.mcap"),
    # -- recover ---------------------------------------------------------------------------------
    ("recover not a part", ["recover", BIN], BIN),
    ("recover not an mcap", ["recover", "x.mcap.part"], "not an MCAP"),
    ("recover a folder", ["recover", "adir", "--out", "x.mcap"], "adir"),
    ("recover onto a folder", ["recover", "x.mcap.part", "--out", "adir"], "adir"),
    # -- watch -----------------------------------------------------------------------------------
    ("watch binary profile", ["watch", "--profile", BIN], BIN),
    ("watch port 99999", ["watch", "--port", "99999"], "port"),
    ("watch duration 1e12", ["watch", "--duration", "1e12"], "3600"),
    # -- experiment ------------------------------------------------------------------------------
    ("experiment duration 1e12", ["experiment", "--duration", "1e12", "--out", "e"], "3600"),
    ("experiment binary scenario", ["experiment", "--scenario", BIN, "--out", "e"], BIN),
    ("experiment jobs 0", ["experiment", "--jobs", "0", "--out", "e"], "--jobs"),
    ("experiment out is a file", ["experiment", "--out", "afile"], "afile"),
    ("experiment session noise", ["experiment", "--session-noise", "fresh", "--out", "e"], "--session-noise"),
    ("experiment session threads", ["experiment", "--session-threads", "4", "--out", "e"], "--session-threads"),
    # -- demo --live -----------------------------------------------------------------------------
    ("live demo duration 1e12", ["demo", "--live", "--duration", "1e12"], "3600"),
    ("live demo unknown profile", ["demo", "--live", "--profile", "nobody"], "nobody"),
    ("live demo negative seed", ["demo", "--live", "--seed", "-1"], "seed"),
    ("live demo out is a file", ["demo", "--live", "--out", "afile"], "afile"),
]


def _prepare(d: Path) -> None:
    rng = __import__("random").Random(10)
    data = bytes([0x8B]) + bytes(rng.randrange(256) for _ in range(2047))
    for name in (BIN, "bin.json", "bin.mcap"):
        (d / name).write_bytes(data)
    (d / "adir").mkdir()
    (d / "afile").write_text("a plain file\n")
    (d / "wrongtype.toml").write_text('[session]\nduration_s = "long"\n')
    (d / "notable.toml").write_text("session = 3\n")
    (d / "badrepeat.toml").write_text("[session]\nrepeat = -1\n")
    (d / "notcalib.json").write_text('{"mat": 1}\n')
    (d / "x.mcap.part").write_bytes(b"\x00" * 64)


def _listing(d: Path) -> set[tuple[str, int]]:
    return {(str(p.relative_to(d)), p.stat().st_size if p.is_file() else -1) for p in d.rglob("*")}


@pytest.fixture(scope="module")
def env() -> dict[str, str]:
    return {**os.environ, "PYTHONPATH": SRC + os.pathsep + os.environ.get("PYTHONPATH", "")}


# One row per sub-command (each has its own entry module and imports) that also runs as a process;
# each is the row of its command whose check comes last, so the cold import covers the most.
PROCESS_ROWS = (
    "demo out unwritable",
    "robot summary under a file",
    "operator calibration not one",
    "certs avatar id wildcard",
    "slam binary mcap",
    "recover not an mcap",
    "watch duration 1e12",
    "experiment out is a file",
    "live demo out is a file",
)


def _check(name: str, rc: int, stdout: str, stderr: str, needle: str) -> None:
    err = stderr.strip().splitlines()
    assert rc == 2, f"{name}: exit {rc}\n{stderr[-2000:]}"
    assert len(err) == 1, f"{name}: {len(err)} lines on stderr:\n{stderr[-2000:]}"
    assert err[0].startswith("pacavatar"), err[0]
    assert needle in err[0], f"{name}: {needle!r} not named in {err[0]!r}"
    assert "Traceback" not in stderr and stdout == ""


def _exit_code(code: object) -> int:
    """What the interpreter makes of ``SystemExit(code)``: None is 0, an int itself, anything else
    printed to stderr and 1."""
    if code is None:
        return 0
    if isinstance(code, int):
        return code
    print(code, file=sys.stderr)
    return 1


def _run_in_process(args: list[str]) -> int:
    """``main(args)`` as ``python -m pacavatar.cli`` would run it; the interpreter's state it may touch
    (root logger, SIGINT/SIGTERM handlers, ``sys.argv``) is put back afterwards, and a thread it
    started and left running fails the row (a process would not have exited)."""
    root = logging.getLogger()
    saved_handlers, saved_level = root.handlers[:], root.level
    saved_signals = {s: signal.getsignal(s) for s in (signal.SIGINT, signal.SIGTERM)}
    saved_argv = sys.argv
    threads = set(threading.enumerate())
    root.handlers = []  # a fresh interpreter's: main's basicConfig then logs to this (captured) stderr
    sys.argv = [pacavatar.cli.__file__, *args]
    try:
        try:
            rc = pacavatar.cli.main(args)
        except SystemExit as exc:
            rc = _exit_code(exc.code)
    finally:
        for h in root.handlers:
            if h not in saved_handlers:
                h.flush()
                root.removeHandler(h)
        root.handlers, root.level = saved_handlers, saved_level
        for s, h in saved_signals.items():
            signal.signal(s, h)
        sys.argv = saved_argv
    deadline = time.monotonic() + 5.0
    while (left := [t for t in threading.enumerate() if t not in threads and t.is_alive()]) and (
        time.monotonic() < deadline
    ):
        time.sleep(0.05)
    assert not left, f"{args}: threads still running: {[t.name for t in left]}"
    return rc


@pytest.mark.timeout(60)  # as the process rows' timeout: a row that hangs fails
@pytest.mark.parametrize("name,args,needle", ROWS, ids=[r[0] for r in ROWS])
def test_bad_input_one_line_exit_2_nothing_left(
    tmp_path: Path,
    monkeypatch: pytest.MonkeyPatch,
    capfd: pytest.CaptureFixture[str],
    name: str,
    args: list[str],
    needle: str,
) -> None:
    _prepare(tmp_path)
    before = _listing(tmp_path)
    monkeypatch.chdir(tmp_path)
    capfd.readouterr()
    rc = _run_in_process(args)
    out, err = capfd.readouterr()
    _check(name, rc, out, err, needle)
    assert _listing(tmp_path) == before, f"{name}: left {sorted(_listing(tmp_path) - before)}"


def test_every_sub_command_has_a_process_row() -> None:
    names = {r[0] for r in ROWS}
    assert set(PROCESS_ROWS) <= names
    commands = {" ".join(r[1][:2]) if r[1][1:2] == ["--live"] else r[1][0] for r in ROWS}
    covered = {" ".join(r[1][:2]) if r[1][1:2] == ["--live"] else r[1][0] for r in ROWS if r[0] in PROCESS_ROWS}
    assert covered == commands


PROCESS = [r for r in ROWS if r[0] in PROCESS_ROWS]


@pytest.mark.slow  # ~1.4 s of CPU a row (an interpreter each)
@pytest.mark.parametrize("name,args,needle", PROCESS, ids=[r[0] for r in PROCESS])
def test_bad_input_through_the_real_entry_point(
    tmp_path: Path, env: dict[str, str], name: str, args: list[str], needle: str
) -> None:
    _prepare(tmp_path)
    before = _listing(tmp_path)
    r = subprocess.run(
        [sys.executable, "-m", "pacavatar.cli", *args],
        check=False,
        cwd=tmp_path,
        env=env,
        capture_output=True,
        text=True,
        timeout=60,
    )
    _check(name, r.returncode, r.stdout, r.stderr, needle)
    assert _listing(tmp_path) == before, f"{name}: left {sorted(_listing(tmp_path) - before)}"


@pytest.mark.slow
def test_a_start_up_failure_is_one_line_and_does_not_hang(tmp_path: Path, env: dict[str, str]) -> None:
    """A port in use is not bad input but the environment: exit 1, one line, the bus closed, no recording."""
    import socket

    with socket.socket() as busy:
        busy.bind(("127.0.0.1", 0))
        busy.listen(1)
        port = busy.getsockname()[1]
        cmd = [
            sys.executable,
            "-m",
            "pacavatar.cli",
            "operator",
            "--http",
            f"127.0.0.1:{port}",
            "--record",
            "op.mcap",
            "--summary",
            "op.json",
        ]
        r = subprocess.run(cmd, check=False, cwd=tmp_path, env=env, capture_output=True, text=True, timeout=60)
    err = r.stderr.strip().splitlines()
    assert r.returncode == 1, r.stderr[-2000:]
    assert len(err) == 1 and err[0].startswith("pacavatar operator: error: cannot start"), r.stderr[-2000:]
    assert sorted(p.name for p in tmp_path.iterdir()) == []
