"""Hebbian association between the perceptual and the action neurons of the SNN.

The paper says the perceptual and action feature points "were associated ... by Hebbian
learning" but does not write the rule. This project uses the *outstar* form of Hebb's rule
(Grossberg): a synapse learns when its presynaptic neuron fires, and moves toward the current
PSP trace of its postsynaptic neuron,

    dw_ji = eta * p_j(t) * (w_max * psp_i(t) - w_ji)                                  (H1)

for every synapse j -> i whose group pair is plastic (perceptual -> action and action ->
perceptual, so the association runs in both directions). Why this rule:

* bounded without clipping: with 0 < eta <= 1 and 0 <= psp <= 1, w stays in [0, w_max];
* it decays by itself: when j fires while i is silent (psp_i = 0), w_ji shrinks by the factor
  (1 - eta); a place revisited with a different lean forgets the old lean, while a place not
  visited keeps its memory (a global passive decay would erase the operator's habits at every
  place the robot has not seen for a while);
* its fixed point is ``w_ji = w_max * E[psp_i(t) | p_j(t) = 1]``: the mean activity of action
  node i while place node j fires. That is the quantity the lean prediction needs ("the lean the
  operator usually makes at this place", ``platform.py``), read out directly;
* it costs O(spikes x fan-out) per step and runs inside the SNN step kernel
  (``_snn_kernels.run_dense``/``run_csr``), in the same loop as the synaptic input update.

The same rule is written in plain numpy in ``tests/learn/test_snn.py`` (reference model).
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

__all__ = ["HebbianConfig", "PERCEPTUAL", "ACTION"]

PERCEPTUAL = 0
"""Group id of the perceptual neurons (one per perceptual GNG node)."""
ACTION = 1
"""Group id of the action neurons (one per action GNG node)."""


@dataclass(frozen=True)
class HebbianConfig:
    """The outstar Hebbian rule (H1) and which group pairs it applies to.

    ``plastic_pairs`` lists (presynaptic group, postsynaptic group) pairs whose synapses learn;
    the default is both directions between the perceptual (0) and action (1) groups.
    """

    eta: float = 0.05  # learning rate per presynaptic spike (dimensionless, 0 < eta <= 1)
    w_max: float = 1.0  # weight bound (units of h per unit PSP)
    plastic_pairs: tuple[tuple[int, int], ...] = ((PERCEPTUAL, ACTION), (ACTION, PERCEPTUAL))

    def __post_init__(self) -> None:
        if not 0.0 < self.eta <= 1.0:
            raise ValueError("eta must be in (0, 1] for the rule to stay bounded")
        if self.w_max <= 0.0:
            raise ValueError("w_max must be positive")

    def plastic_matrix(self, n_groups: int) -> np.ndarray:
        """(n_groups, n_groups) uint8 matrix: 1 where synapses from group a to group b learn."""
        m = np.zeros((n_groups, n_groups), dtype=np.uint8)
        for a, b in self.plastic_pairs:
            if a < n_groups and b < n_groups:
                m[a, b] = 1
        return m
