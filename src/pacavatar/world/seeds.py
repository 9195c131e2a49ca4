"""The seeds of a repeated session: the same person in the same world, new noise of the moment.

A seed says who the simulated person is (their drawn parameters, their mattress's sensor spreads)
and, until now, also every draw of the moment (tremor phase, sway, decisions, ADC, encoder slip,
lidar and camera noise, gaze jitter). ``repeat`` says which session of that person this is: 0 is
the first, whose noise comes from the seed as it always has; session ``k > 0`` draws its noise
from ``SeedSequence([seed, k, REPEAT_SALT])``, so a person coming back does not replay their last
session to the millimetre.
"""

from __future__ import annotations

import numpy as np

__all__ = ["REPEAT_SALT", "check_repeat", "noise_seed", "repeat_sequence"]

REPEAT_SALT = 0x5E55  # the third word of a repeated session's noise seed


def check_repeat(repeat: int) -> int:
    if isinstance(repeat, bool) or not isinstance(repeat, int | np.integer) or repeat < 0:
        raise ValueError(f"repeat must be an integer >= 0, got {repeat!r}")
    return int(repeat)


def repeat_sequence(seed: int, repeat: int) -> np.random.SeedSequence:
    """The root of session ``repeat``'s moment-to-moment noise (``repeat`` > 0)."""
    return np.random.SeedSequence([seed, check_repeat(repeat), REPEAT_SALT])


def noise_seed(seed: int, repeat: int) -> int:
    """An integer seed for a noise source that takes one (``seed`` itself when ``repeat`` is 0)."""
    if check_repeat(repeat) == 0:
        return seed
    return int(repeat_sequence(seed, repeat).generate_state(1, np.uint64)[0] >> np.uint64(1))
