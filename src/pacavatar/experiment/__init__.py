"""``pacavatar experiment``: does the cognitive model earn its place?

For each patient profile x seed x mode, a chain of ``--sessions`` consecutive sessions of the same
simulated person on the same course, each session starting from the model the previous one saved
and, with ``--session-noise new`` (the default), drawing new noise of the moment (``chain.py``).
Modes (COORDINATION.md, interface 2): ``off`` (plain equation (1)), ``filter`` (the
adaptive tremor filter with no prediction), ``full`` (everything), ``lowpass`` (a first-order
low-pass whose mean added lag equals ``full``'s measured lag for that profile and session: any
smoothing helps against tremor, the question is whether the model helps more for the same lag),
and ``no_gate``, ``no_anticipation``, ``no_gaze`` (``full`` with one use of the prediction
switched off).

Chains run on worker processes or as Ray tasks (``backends.py``), on the direct simulated devices
with no recording (the byte protocols do not change the outcome: the emulated path is
bit-compatible and exercised by every demo). The run writes ``results.csv`` (one row per profile
x seed x session x mode), ``summary.md`` (``summary.py``: the deviation also at matched speed, the
prediction against its baselines, the ablations, the goal verdicts, the failures),
``experiment.html`` with plots, ``run.json`` (command, commit), and prints the summary;
``--write-docs DIR`` writes ``DIR/experiment.md`` and the measured-ablations section of
``DIR/cognition.md`` from the run (``docs.py``).
"""

from __future__ import annotations

from pacavatar.experiment.chain import COLUMNS, MODES, TIMING_COLUMNS, Chain, ExperimentError, run_chain
from pacavatar.experiment.cli import main
from pacavatar.experiment.summary import goal_verdicts, summarise

__all__ = [
    "COLUMNS",
    "MODES",
    "TIMING_COLUMNS",
    "Chain",
    "ExperimentError",
    "goal_verdicts",
    "main",
    "run_chain",
    "summarise",
]
