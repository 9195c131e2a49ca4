"""Helpers of the tests that run things for real (threads, processes, sockets, a browser): wait for a
condition, find a free loopback port (``from _live import ...``)."""

from __future__ import annotations

import socket
import time
from collections.abc import Callable

__all__ = ["poll", "wait_for", "free_port"]


def poll(cond: Callable[[], object], timeout_s: float = 3.0, every_s: float = 0.005) -> bool:
    """True as soon as ``cond()`` holds (asked every ``every_s``); False if it still does not at
    ``timeout_s``, after one last look."""
    end = time.monotonic() + timeout_s
    while time.monotonic() < end:
        if cond():
            return True
        time.sleep(every_s)
    return bool(cond())


def wait_for(cond: Callable[[], object], timeout_s: float, what: str | Callable[[], str]) -> None:
    """Return as soon as ``cond()`` holds; at ``timeout_s``, AssertionError naming ``what`` was
    awaited (a callable: called then, to say how things stand)."""
    if not poll(cond, timeout_s, 0.01):
        raise AssertionError(f"timed out after {timeout_s} s waiting for {what() if callable(what) else what}")


def free_port() -> int:
    """A TCP port on 127.0.0.1 that nothing listens on now."""
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return s.getsockname()[1]
