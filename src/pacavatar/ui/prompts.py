"""The calibration's instructions as sentences: printed on the terminal, spoken aloud.

The display shows each phase's short headline (``PHASE_INSTRUCTIONS`` in ``ui/hub.py``); a patient
at a set-up without a display, or one who cannot read the screen, gets the same instruction as
one sentence per phase: printed (``pacavatar operator`` without ``--display``) and spoken where a
text-to-speech engine is (``ui/speech.py``). :class:`Prompter` does both for each phase begun.
"""

from __future__ import annotations

from typing import TextIO

from pacavatar.msgs import Phase
from pacavatar.ui.speech import NullSpeaker, Speaker

__all__ = ["PHASE_PROMPTS", "Prompter", "prompt_line"]

PHASE_PROMPTS: dict[str, str] = {
    Phase.EMPTY: "Keep the mattress empty for a moment: measuring its zero",
    Phase.NEUTRAL: "Sit relaxed in your usual position and keep still",
    Phase.FORWARD: "Lean forward as far as is comfortable and hold it",
    Phase.BACK: "Lean back as far as is comfortable and hold it",
    Phase.LEFT: "Lean to your left as far as is comfortable and hold it",
    Phase.RIGHT: "Lean to your right as far as is comfortable and hold it",
    Phase.DRIVE: "Calibration done: lean the way you want to go",
}
"""One sentence per phase: what the operator does now."""


def prompt_line(phase: str, again: bool = False, step: int | None = None, total: int | None = None) -> str:
    """The terminal's line for ``phase``: ``calibration 3/6: Lean forward ...``. ``again``: the
    phase is repeated (it saw too little of the posture). ``step``/``total``: where the phase is in
    a script that holds postures more than once (``session.calib_lean_holds``: ``7/11``); by default
    its place in one round of ``Phase.CALIBRATION``."""
    text = PHASE_PROMPTS.get(phase, phase)
    if phase in Phase.CALIBRATION:
        n = Phase.CALIBRATION.index(phase) + 1 if step is None else step
        of = len(Phase.CALIBRATION) if total is None else total
        return f"calibration {n}/{of}: {'again: ' if again else ''}{text}"
    return text


class Prompter:
    """Say each phase's instruction: a line on ``out`` (None: not printed) and aloud."""

    def __init__(self, out: TextIO | None = None, speaker: Speaker | None = None, total: int | None = None) -> None:
        """``total``: how many posture phases the script has (counted across its rounds, so the second
        hold of a lean reads ``8/11``, not ``3/6`` again); None numbers each phase within one round."""
        self.out = out
        self.speaker: Speaker = speaker if speaker is not None else NullSpeaker()
        self.total = total
        self._last: str | None = None
        self._step = 0

    def phase(self, phase: str) -> str | None:
        """The phase ``phase`` has begun: prompt for it; returns the printed line (None for a
        phase without an instruction, such as the settling)."""
        if phase not in PHASE_PROMPTS:
            return None
        again = phase == self._last
        if phase in Phase.CALIBRATION and not again:
            self._step += 1
        counted = self.total is not None and phase in Phase.CALIBRATION
        line = prompt_line(phase, again, self._step if counted else None, self.total)
        self._last = phase
        if self.out is not None:
            self.out.write(line + "\n")
            self.out.flush()
        self.speaker.say(PHASE_PROMPTS[phase])
        return line

    def close(self) -> None:
        self.speaker.close()
