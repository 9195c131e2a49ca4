"""The live programs' signals (nodes/live/link.py ``_install_signals``): SIGTERM and SIGINT set the
stop event the loop watches; SIGUSR1 writes every thread's stack to stderr and the program goes on."""

from __future__ import annotations

import os
import signal
import subprocess
import sys
import time

import pytest

_PROGRAM = """
import sys, threading, time
from pacavatar.nodes.live.link import _install_signals
stop = threading.Event()
_install_signals(stop)
threading.Thread(target=stop.wait, name="waiter", daemon=True).start()
print("ready", flush=True)
t0 = time.monotonic()
while not stop.is_set() and time.monotonic() - t0 < 60:
    time.sleep(0.01)
print("stopped" if stop.is_set() else "timeout", flush=True)
"""


@pytest.mark.skipif(not hasattr(signal, "SIGUSR1"), reason="no SIGUSR1 on this OS")
def test_sigusr1_dumps_every_thread_and_sigterm_stops_the_loop() -> None:
    p = subprocess.Popen([sys.executable, "-c", _PROGRAM], stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)
    try:
        assert p.stdout is not None and p.stdout.readline().strip() == "ready"
        os.kill(p.pid, signal.SIGUSR1)
        time.sleep(0.5)
        assert p.poll() is None  # the dump does not end the program
        os.kill(p.pid, signal.SIGTERM)
        out, err = p.communicate(timeout=20)
    finally:
        if p.poll() is None:
            p.kill()
    assert out.strip() == "stopped" and p.returncode == 0
    assert err.count("Thread 0x") + err.count("Current thread 0x") >= 2  # the main thread and the waiter
    assert "<string>" in err  # the main thread's frame in the program


def test_install_signals_with_a_captured_stderr_does_not_fail(capsys) -> None:
    """In process with stderr captured (no file descriptor), installing the handlers still works."""
    import threading

    from pacavatar.nodes.live.link import _install_signals

    old = {s: signal.getsignal(s) for s in (signal.SIGTERM, signal.SIGINT)}
    try:
        stop = threading.Event()
        _install_signals(stop)
        signal.raise_signal(signal.SIGTERM)
        assert stop.is_set()
    finally:
        for s, h in old.items():
            signal.signal(s, h)
