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
that no new ordinary test starts before it. In one process (no ``-n``) nothing changes.
"""

from __future__ import annotations

import contextlib
import fcntl
import os
import tempfile
from collections.abc import Iterator
from pathlib import Path

import pytest
from hypothesis import settings

settings.register_profile("ci", derandomize=True, deadline=None, print_blob=True)
settings.register_profile("dev", deadline=None, print_blob=True)
settings.load_profile("ci" if os.environ.get("CI") else "dev")

REALTIME_FILES = ("test_live", "test_guardian")  # file-name prefixes whose tests are all realtime


def _realtime_file(name: str) -> bool:
    # and the devices' conformance checks (test_check_*.py, test_*_check.py): frame rates over ptys
    return name.startswith(REALTIME_FILES) or name.startswith("test_check_") or name.endswith("_check.py")


def pytest_collection_modifyitems(config: pytest.Config, items: list[pytest.Item]) -> None:
    for item in items:
        if _realtime_file(item.path.name):
            item.add_marker(pytest.mark.realtime)


@contextlib.contextmanager
def _run_lock(folder: Path, alone: bool) -> Iterator[None]:
    with open(folder / "pacavatar-turnstile.lock", "a") as turn, open(folder / "pacavatar-run.lock", "a") as run:
        fcntl.flock(turn, fcntl.LOCK_EX)  # behind a realtime test that is waiting or running
        fcntl.flock(run, fcntl.LOCK_EX if alone else fcntl.LOCK_SH)
        if not alone:
            fcntl.flock(turn, fcntl.LOCK_UN)
        try:
            yield
        finally:
            fcntl.flock(run, fcntl.LOCK_UN)
            if alone:
                fcntl.flock(turn, fcntl.LOCK_UN)


@pytest.hookimpl(hookwrapper=True, tryfirst=True)  # outermost: waiting for the lock is not the test's timeout
def pytest_runtest_protocol(item: pytest.Item, nextitem: pytest.Item | None) -> Iterator[None]:
    if "PYTEST_XDIST_WORKER" not in os.environ:
        yield
        return
    # xdist gives each worker <the run's basetemp>/popen-gwN: the parent is the run's, shared
    base = item.config.option.basetemp
    if base:
        folder = Path(base).parent
    else:  # a run with --basetemp of its own: a folder of this run's id
        folder = Path(tempfile.gettempdir()) / f"pacavatar-pytest-{os.environ.get('PYTEST_XDIST_TESTRUNUID', 'run')}"
        folder.mkdir(exist_ok=True)
    with _run_lock(folder, alone=item.get_closest_marker("realtime") is not None):
        yield
