"""Speaking to the operator: the calibration prompts read aloud, where a text-to-speech engine is.

A patient who cannot use their hands may not see the screen well either, and a headless set-up
has no screen. ``make_speaker(mode)`` gives a :class:`Speaker`:

* ``"auto"`` (the default): :class:`EspeakSpeaker` if the ``espeak-ng`` binary is on the PATH
  (Debian: ``apt install espeak-ng``), else :class:`NullSpeaker` (silent);
* ``"on"``: espeak-ng, which must be there (``SpeechUnavailable`` otherwise);
* ``"off"``: silent.

Speaking never blocks the caller and never fails it: ``say`` hands the text to a worker thread,
which starts ``espeak-ng TEXT`` as a child process (a newer prompt stops one still speaking, so
prompts never queue up behind each other); a failure to start is logged once and counted.
"""

from __future__ import annotations

import logging
import queue
import shutil
import subprocess
import threading
from collections.abc import Callable
from typing import Protocol

__all__ = ["ESPEAK", "EspeakSpeaker", "NullSpeaker", "Speaker", "SpeechUnavailable", "make_speaker"]

log = logging.getLogger(__name__)

ESPEAK = "espeak-ng"


class SpeechUnavailable(RuntimeError):
    """Speech was asked for (``on``) and there is no engine."""


class Speaker(Protocol):
    def say(self, text: str) -> None: ...

    def close(self) -> None: ...


class NullSpeaker:
    """No engine: nothing is spoken. ``said`` keeps what would have been (for tests)."""

    def __init__(self) -> None:
        self.said: list[str] = []

    def say(self, text: str) -> None:
        self.said.append(text)

    def close(self) -> None:
        pass


class EspeakSpeaker:
    """``espeak-ng`` (``binary``) in a child process per utterance, started by a worker thread."""

    def __init__(self, binary: str, rate_wpm: int = 150, voice: str = "") -> None:
        self.binary = binary
        self.args = ["-s", str(int(rate_wpm))] + (["-v", voice] if voice else [])
        self.spoken = 0
        self.failures = 0
        self._q: queue.Queue[str | None] = queue.Queue()
        self._proc: subprocess.Popen[bytes] | None = None
        self._thread = threading.Thread(target=self._run, name="speech", daemon=True)
        self._thread.start()

    def say(self, text: str) -> None:
        self._q.put(str(text))

    def close(self, timeout_s: float = 2.0) -> None:
        """Start what is still queued (waiting up to ``timeout_s``), then stop the worker. The
        last utterance is left to finish on its own (a prompt cut off mid-sentence helps nobody)."""
        self._q.put(None)
        self._thread.join(timeout_s)

    def _run(self) -> None:
        while True:
            text = self._q.get()
            if text is None:
                return
            self._speak(text)

    def _speak(self, text: str) -> None:
        old = self._proc
        if old is not None and old.poll() is None:
            old.terminate()  # a newer prompt replaces an unfinished one
            try:
                old.wait(0.5)
            except subprocess.TimeoutExpired:
                old.kill()
        try:
            self._proc = subprocess.Popen(
                [self.binary, *self.args, "--", text],
                stdin=subprocess.DEVNULL,
                stdout=subprocess.DEVNULL,
                stderr=subprocess.DEVNULL,
                start_new_session=True,  # a Ctrl-C at the terminal is the program's, not the speaker's
            )
            self.spoken += 1
        except OSError as exc:
            self.failures += 1
            if self.failures == 1:
                log.warning("cannot speak with %s: %s (the prompts stay on the display and terminal)", self.binary, exc)


def make_speaker(mode: str = "auto", which: Callable[[str], str | None] | None = None) -> Speaker:
    """The speaker for ``mode`` (``on``, ``off``, ``auto``); see the module's text. ``which``
    finds the binary (default ``shutil.which``)."""
    if mode not in ("on", "off", "auto"):
        raise ValueError(f"speech must be on, off or auto, got {mode!r}")
    if mode == "off":
        return NullSpeaker()
    binary = (which or shutil.which)(ESPEAK)
    if binary is None:
        if mode == "on":
            raise SpeechUnavailable(f"{ESPEAK} is not installed (Debian: apt install {ESPEAK}); use speech auto or off")
        return NullSpeaker()
    return EspeakSpeaker(binary)
