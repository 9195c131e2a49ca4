"""What a program above ``nodes`` adds to a session program that ``nodes`` runs (``watch``, the live
``operator``): its own options, a check before anything runs, and a step after the session.

``nodes`` may not import the clinic (the layers in ``pyproject.toml``), so the clinic hands the
program a :class:`SessionHook` instead (``clinic/hooks.py``: ``--patient ID --db URL`` record the
session through ``clinic.store.record_session``). ``cli.py`` wires it.
"""

from __future__ import annotations

import argparse
from dataclasses import dataclass
from typing import Any, Protocol

__all__ = ["ProgramResult", "SessionHook"]


class SessionHook(Protocol):
    """Options, a check before the session and a step after it, added by a program above ``nodes``."""

    def add_arguments(self, p: argparse.ArgumentParser) -> None: ...

    def check(self, args: argparse.Namespace) -> str | None:
        """Before anything runs: the one-line error that stops the program, or None."""

    def finished(self, args: argparse.Namespace, result: Any) -> str | None:
        """After a session that ran to its end: a line to print, or None. ``result`` has
        ``metrics`` (None when there are none in memory), ``mcap_path``, ``config`` and ``wall_s``
        (a ``SessionResult``, or a :class:`ProgramResult` from a live program)."""


@dataclass(frozen=True)
class ProgramResult:
    """What a live program leaves at its end for a hook: its recording and its configuration (no
    metrics in memory: the estimates come from the recording)."""

    mcap_path: str
    config: Any
    wall_s: float
    metrics: Any = None
