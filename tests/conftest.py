"""Suite-wide test settings.

Hypothesis explores new examples on every developer run; in CI (``CI`` set) it is derandomised so
that a red CI always points at a reproducible example and a green one is not luck, and it has no
per-example deadline (CI machines are shared and slow).

Parallel runs (``pytest -n 2``, the README's test command, with pytest-xdist): a test marked
``realtime`` (wall-clock deadlines: the live programs and the guardian, whose 100-300 ms stops
need the CPU; the devices' conformance checks, which measure frame rates over pseudo-terminals)
runs alone: no other test runs beside it on another worker. Every test of a ``test_live*.py``,
``test_guardian*.py``, ``test_check_*.py`` or ``test_*_check.py`` file is ``realtime`` unmarked. The workers
share a readers-writer lock (two ``flock`` files in the run's temporary folder): an ordinary test
holds it shared, a realtime one exclusively, and a waiting realtime test holds the turnstile so
that no new ordinary test starts before it; a worker whose next test is realtime too keeps the lock
(a block of them runs as one, without the other worker's tests each slipping in between and this
worker idling while they run). The tests run in file order, realtime ones among the rest: collected
last as one block, the live programs' tests ran back to back and a fresh clone's run twice had the
live demo's robot program not end within 15 s of its SIGTERM (its loop still running; CI never saw
it in file order; alone under a CPU hog, 3 times in ~110 runs), so the block is not worth its ~12 s.

On a cold numba cache (a fresh clone) each worker would compile the same kernels on first use
(~35 s of CPU each, and a live test's programs too if they come first, alone). So the controller
of a parallel run starts two ``python -m pacavatar.jit --helper`` processes sharing one claims
folder (the session's kernel list, ``pacavatar/jit.py``, as a two-worker queue) before the workers
exist, and each worker waits for them before its first test: both cores compile each kernel once
while the workers collect. The helpers only check the cache when it is warm; a kernel they fail to
compile is skipped, so the test that needs it compiles it and fails as before.
``PACAVATAR_JIT_WARM=0`` turns this off as it does the session's helper.
"""

from __future__ import annotations

import contextlib
import fcntl
import os
import shutil
import subprocess
import sys
import tempfile
import time
from collections.abc import Iterator
from pathlib import Path
from typing import IO

import pytest
from hypothesis import settings

settings.register_profile("ci", derandomize=True, deadline=None, print_blob=True)
settings.register_profile("dev", deadline=None, print_blob=True)
settings.load_profile("ci" if os.environ.get("CI") else "dev")

REALTIME_FILES = ("test_live", "test_guardian")  # file-name prefixes whose tests are all realtime


def _realtime_file(name: str) -> bool:
    # and the devices' conformance checks (test_check_*.py, test_*_check.py): frame rates over ptys
    return name.startswith(REALTIME_FILES) or name.startswith("test_check_") or name.endswith("_check.py")


JIT_WARMUP_ENV = "PACAVATAR_TEST_JIT_WARMUP"  # the lock file the warm-up's helpers hold, for the workers
JIT_WARMUP_WAIT_S = 300.0  # then a worker goes on (its tests compile what they need)
_warmup: list[subprocess.Popen] = []
_warmup_folder: list[str] = []


def pytest_configure(config: pytest.Config) -> None:
    if "PYTEST_XDIST_WORKER" in os.environ or not getattr(config.option, "numprocesses", None):
        return  # a worker, or one process: the session's own helper (pacavatar/jit.py) as before
    if config.option.collectonly or getattr(config.option, "dist", "no") == "no":
        return
    if os.environ.get("PACAVATAR_JIT_WARM", "1") == "0" or os.environ.get("NUMBA_DISABLE_JIT", "0") == "1":
        return
    folder = tempfile.mkdtemp(prefix="pacavatar-jit-warmup-")
    (Path(folder) / "claims").mkdir()
    lock = Path(folder) / "warmup.lock"
    fd = os.open(lock, os.O_CREAT | os.O_RDWR)
    try:
        fcntl.flock(fd, fcntl.LOCK_EX)  # held by the helpers (they inherit it) until both have ended
        env = dict(os.environ, PACAVATAR_JIT_WARM="0", PACAVATAR_JIT_CLAIMS=str(Path(folder) / "claims"))
        for _ in range(2):
            _warmup.append(
                subprocess.Popen(
                    [sys.executable, "-m", "pacavatar.jit", "--helper"],
                    stdin=subprocess.DEVNULL,
                    stdout=subprocess.DEVNULL,
                    stderr=subprocess.DEVNULL,
                    env=env,
                    pass_fds=(fd,),
                )
            )
    except OSError:
        pass  # no warm-up: the workers compile as they go
    finally:
        os.close(fd)
    _warmup_folder.append(folder)
    if _warmup:
        os.environ[JIT_WARMUP_ENV] = str(lock)  # the workers, started after this, inherit it


def pytest_unconfigure(config: pytest.Config) -> None:
    for p in _warmup:  # an interrupted run: its helpers do not outlive it
        if p.poll() is None:
            p.terminate()
        with contextlib.suppress(subprocess.TimeoutExpired):
            p.wait(timeout=5)
    for folder in _warmup_folder:
        shutil.rmtree(folder, ignore_errors=True)


_warmup_waited = False


def _wait_for_warmup() -> None:
    """Once per worker: until the controller's compile helpers have ended (their lock is free)."""
    global _warmup_waited
    if _warmup_waited:
        return
    _warmup_waited = True
    lock = os.environ.get(JIT_WARMUP_ENV)
    if not lock:
        return
    deadline = time.monotonic() + JIT_WARMUP_WAIT_S
    with contextlib.suppress(OSError), open(lock) as f:
        while True:
            try:
                fcntl.flock(f, fcntl.LOCK_SH | fcntl.LOCK_NB)
                return
            except BlockingIOError:
                if time.monotonic() > deadline:
                    return
                time.sleep(0.05)


def pytest_collection_modifyitems(config: pytest.Config, items: list[pytest.Item]) -> None:
    for item in items:
        if _realtime_file(item.path.name):
            item.add_marker(pytest.mark.realtime)


class _RunLock:
    """This worker's side of the run lock: held shared by an ordinary test, exclusively by a realtime
    one, and kept from a realtime test to the next when the worker's next test is realtime too, so
    that a block of them (a live test file) runs as one and no ordinary test of the other worker
    gets in between, each one leaving this worker waiting for it to end."""

    def __init__(self) -> None:
        self.files: tuple[IO[str], IO[str]] | None = None  # (turnstile, run) while held
        self.alone = False

    def acquire(self, folder: Path, alone: bool) -> None:
        if self.files is not None:
            if alone and self.alone:
                return  # kept from the previous test
            self.release()
        turn = open(folder / "pacavatar-turnstile.lock", "a")  # noqa: SIM115 - held across tests
        run = open(folder / "pacavatar-run.lock", "a")  # noqa: SIM115
        fcntl.flock(turn, fcntl.LOCK_EX)  # behind a realtime test that is waiting or running
        fcntl.flock(run, fcntl.LOCK_EX if alone else fcntl.LOCK_SH)
        if not alone:
            fcntl.flock(turn, fcntl.LOCK_UN)
        self.files, self.alone = (turn, run), alone

    def release(self) -> None:
        if self.files is None:
            return
        turn, run = self.files
        self.files = None
        fcntl.flock(run, fcntl.LOCK_UN)
        if self.alone:
            fcntl.flock(turn, fcntl.LOCK_UN)
        run.close()
        turn.close()


_lock = _RunLock()


def _is_realtime(item: pytest.Item | None) -> bool:
    return item is not None and item.get_closest_marker("realtime") is not None


@pytest.hookimpl(hookwrapper=True, tryfirst=True)  # outermost: waiting for the lock is not the test's timeout
def pytest_runtest_protocol(item: pytest.Item, nextitem: pytest.Item | None) -> Iterator[None]:
    if "PYTEST_XDIST_WORKER" not in os.environ:
        yield
        return
    _wait_for_warmup()  # before the run lock: a realtime test waits with the rest
    # xdist gives each worker <the run's basetemp>/popen-gwN: the parent is the run's, shared
    base = item.config.option.basetemp
    if base:
        folder = Path(base).parent
    else:  # a run with --basetemp of its own: a folder of this run's id
        folder = Path(tempfile.gettempdir()) / f"pacavatar-pytest-{os.environ.get('PYTEST_XDIST_TESTRUNUID', 'run')}"
        folder.mkdir(exist_ok=True)
    alone = _is_realtime(item)
    _lock.acquire(folder, alone)
    yield
    if not (alone and _is_realtime(nextitem)):  # xdist's nextitem: this worker's next test
        _lock.release()
