"""The cognitive platform of the paper (section III, Figs. 6-7 and 10-11): a perceptual GNG over
the map's free space, an action GNG over the operator's lean, one spike response neuron per GNG
node, and the Hebbian association between the two populations.

Quick use (at the control rate, 50 Hz)::

    cog = CognitivePlatform(CognitionConfig(), seed=0)
    cog.observe_free_space(points_xy_m)        # (k, 2) samples of the current map's free space
    cog.observe_action(np.array([nx, ny]))     # the operator's normalised lean, while driving
    state = cog.step(t_s, robot_xy_m, cog_nxy)  # -> CognitionState, with state.prediction

Each ``step``:

1. feeds the buffered samples to the two GNGs in batches (one kernel call per batch);
2. creates/removes one SNN neuron per inserted/removed GNG node (``drain_events``);
3. encodes the external input (eq. 15's ``h_ext``): the ``place_k`` perceptual nodes nearest to
   the robot get ``place_gain * exp(-d^2 / (2 place_sigma_m^2))`` (``d`` in metres); the
   ``lean_k`` action nodes nearest to the current lean get ``lean_gain * exp(-d^2 / (2
   lean_sigma^2))`` (``d`` in normalised lean units); the nodes at the operator's attentional
   point, if any, get a subthreshold ``attention_gain`` (they are primed, never fired by it);
4. reads the lean prediction out of the network *before* the step, so it never contains the
   lean it is later compared with: with ``a_j`` the place activation of step 3 and ``w_ji`` the
   weight from place neuron j to action neuron i, ``u_i = sum_j a_j w_ji / sum_j a_j`` is what
   the association expects of action neuron i here (at H1's fixed point ``u_i / w_max =
   E[psp_i | place]``, in PSP units); ``z_i`` is the action population's recent activity, its PSP
   traces (eq. 17) averaged over ``activity_tau_s`` up to the previous step. The predicted lean
   is the population vector of both, ``sum_i v_i r_i / sum_i v_i`` with ``v_i = u_i / w_max +
   activity_weight * z_i`` (``r_i`` the action node's position): the lean the network expects
   from where the robot is and what the operator is doing. The confidence is that of the place
   alone, ``mass / (mass + mass_half) * 1 / (1 + spread^2 / lean_sigma^2)`` with ``mass = sum_i
   u_i / w_max`` (how strongly this place is associated at all) and ``spread`` the u-weighted
   standard deviation of the action nodes around the association's own mean (how concentrated
   the association is);
5. steps the SNN, with Hebbian learning (``hebbian.py``) only while a lean is given
   (teleoperating), then folds the action neurons' new PSP traces into ``z`` (reset after a gap
   of more than ``activity_gap_s``, e.g. between two sessions: the operator's earlier activity
   says nothing about now).

The coding regime: the association is bounded so that it can never fire a neuron by itself
(``CognitionConfig`` refuses ``w_max * max(place_k, lean_k) >= (1 - gamma) q``); only the
place- and lean-coded neurons fire, and ``activity()`` measures it (``docs/cognition.md``).
"""

from __future__ import annotations

import dataclasses
import math
from collections import deque
from dataclasses import dataclass, field
from typing import Any, NamedTuple

import numpy as np
from numba import njit

from pacavatar.learn._snn_kernels import _dense_step
from pacavatar.learn.gng import GNGConfig, GrowingNeuralGas
from pacavatar.learn.hebbian import ACTION, PERCEPTUAL, HebbianConfig
from pacavatar.learn.snn import SNNConfig, SpikeResponseNetwork
from pacavatar.msgs import (
    LeanPrediction,  # defined in msgs (it crosses into act/); re-exported here
)

__all__ = ["CognitionConfig", "CognitionState", "CognitivePlatform", "LeanPrediction", "lean_prediction"]


def _perceptual_default() -> GNGConfig:
    # world metres: the map grows as the robot explores (Fig. 10); 200 nodes over a 6 m x 5 m room
    # put neighbouring nodes about 0.3 m apart, finer than the course's gentle curves
    return GNGConfig(max_nodes=200, eta1=0.05, eta2=0.006, a_max=50, lambda_steps=100)


def _action_default() -> GNGConfig:
    # normalised lean (-1..1): a few tens of behavioural feature points (Fig. 11)
    return GNGConfig(max_nodes=30, eta1=0.05, eta2=0.006, a_max=50, lambda_steps=100)


@dataclass(frozen=True)
class CognitionConfig:
    """Configuration of the cognitive platform (see the module docstring for the equations).

    The coding regime (``docs/cognition.md``): only the ``place_k`` / ``lean_k`` neurons nearest
    the robot's place / the lean get external input, and the recurrent (associative) input any
    neuron can receive stays below threshold, ``w_max * max(place_k, lean_k) < recall_margin *
    (1 - gamma) * q``, so the association modulates and is read out but never ignites neurons by
    itself (with it above threshold the two populations excite each other until nearly every
    neuron fires at every step; ``__post_init__`` refuses such a configuration).
    """

    perceptual_gng: GNGConfig = field(default_factory=_perceptual_default)
    action_gng: GNGConfig = field(default_factory=_action_default)
    snn: SNNConfig = field(default_factory=SNNConfig)
    hebbian: HebbianConfig = field(default_factory=lambda: HebbianConfig(eta=0.2, w_max=0.03))
    place_k: int = 3  # perceptual nodes driven by the robot's place
    place_sigma_m: float = 0.3  # width of the place encoding, metres (about the node spacing)
    place_gain: float = 1.0  # peak external input of a place neuron (units of the threshold q)
    lean_k: int = 3  # action nodes driven by the current lean
    lean_sigma: float = 0.15  # width of the lean encoding, normalised lean units
    lean_gain: float = 1.0  # peak external input of an action neuron (units of q)
    attention_gain: float = 0.1  # input of the perceptual nodes at the attended point (subthreshold)
    recall_margin: float = 1.0  # recurrent input bound, as a fraction of the threshold drive
    batch_size: int = 25  # buffered samples per GNG kernel call
    mass_half: float = 0.2  # association mass (in units of w_max) at which confidence halves
    activity_weight: float = 1.0  # weight of the action population's recent activity in the readout (0: place only)
    activity_tau_s: float = 0.2  # averaging time of that activity (the action neurons' PSP traces)
    activity_gap_s: float = 1.0  # a longer gap between steps forgets the activity
    # the standing code (``docs/cognition.md``, "Prediction at a standing start"): a robot that has
    # moved less than stance_speed_mps * stance_window_s over the last stance_window_s stands
    stance_speed_mps: float = 0.02  # a fifth of the slowest cruise measured (0.07-0.14 m/s)
    stance_window_s: float = 0.5  # the time over which standing is judged
    stance_horizon_s: float = 1.0  # a standing moment learns the mean lean of the next stance_horizon_s
    stance_memory: float = 100.0  # place activation a standing entry averages over (2 s of standing steps)
    raster_capacity: int = 50_000  # most recent spikes kept for snapshot()

    def __post_init__(self) -> None:
        if self.place_k < 1 or self.lean_k < 1 or self.batch_size < 1:
            raise ValueError("place_k, lean_k and batch_size must be >= 1")
        if self.place_sigma_m <= 0 or self.lean_sigma <= 0 or self.mass_half <= 0:
            raise ValueError("place_sigma_m, lean_sigma and mass_half must be positive")
        if self.activity_weight < 0 or self.activity_tau_s <= 0 or self.activity_gap_s <= 0:
            raise ValueError("activity_weight must be >= 0, activity_tau_s and activity_gap_s positive")
        if min(self.stance_window_s, self.stance_horizon_s) <= 0 or self.stance_speed_mps < 0 or self.stance_memory < 1:
            raise ValueError(
                "stance_window_s, stance_horizon_s must be positive, stance_speed_mps >= 0, stance_memory >= 1"
            )
        drive = (1.0 - self.snn.gamma) * self.snn.q  # constant input that holds h at q
        loop = self.hebbian.w_max * max(self.place_k, self.lean_k)
        if not 0.0 < self.recall_margin <= 1.0 or loop >= self.recall_margin * drive:
            raise ValueError(
                f"hebbian.w_max * max(place_k, lean_k) = {loop:.3g} must stay below "
                f"recall_margin * (1 - gamma) * q = {self.recall_margin * drive:.3g}: above it the "
                "association ignites neurons by itself and the network saturates"
            )
        if not 0.0 <= self.attention_gain < drive:
            raise ValueError(f"attention_gain must be in [0, {drive:.3g}) (subthreshold priming)")


class CognitionState(NamedTuple):
    """What one ``CognitivePlatform.step`` produced (immutable; a named tuple, not a frozen
    dataclass: built at the control rate, where a frozen dataclass's field-by-field ``__init__``
    costs several times a tuple's)."""

    t_s: float
    neuron_ids: np.ndarray  # (N,) int64, SNN neuron ids in array order
    spikes: np.ndarray  # (N,) bool, this step's spikes (eq. 16)
    active_perceptual: np.ndarray  # (<= place_k,) int64 perceptual GNG node ids driven now
    active_action: np.ndarray  # (<= lean_k,) int64 action GNG node ids driven now
    prediction: LeanPrediction


_NO_PREDICTION = LeanPrediction(0.0, 0.0, 0.0)
_TUPLE_NEW = tuple.__new__  # (a CognitionState from its fields' tuple: CognitivePlatform.step)

# the slots' own setters of LeanPrediction's 16 fields, in order (see lean_prediction)
_LP_NEW = object.__new__
(_S0, _S1, _S2, _S3, _S4, _S5, _S6, _S7, _S8, _S9, _S10, _S11, _S12, _S13, _S14, _S15) = (
    LeanPrediction.__dict__[f.name].__set__ for f in dataclasses.fields(LeanPrediction)
)


def lean_prediction(nx: float, ny: float, confidence: float, ahead_nx: float = 0.0, ahead_ny: float = 0.0,
                    ahead_confidence: float = 0.0, target_nx: float = 0.0, target_ny: float = 0.0,
                    target_confidence: float = 0.0, reaction_s: float = 0.0, prior_ahead_nx: float = 0.0,
                    prior_ahead_ny: float = 0.0, prior_ahead_confidence: float = 0.0, prior_target_nx: float = 0.0,
                    prior_target_ny: float = 0.0, prior_target_confidence: float = 0.0) -> LeanPrediction:  # fmt: skip
    """``LeanPrediction(...)`` with the same arguments, built at the control rate: the frozen
    dataclass's ``__init__`` sets each of the 16 fields through ``object.__setattr__`` (measured
    3-4 us a prediction), the slots' own setters do it in about a third of that. The same object
    (equal, every field; LeanPrediction has no ``__post_init__`` to skip: tests/learn/test_platform.py)."""
    p = _LP_NEW(LeanPrediction)
    _S0(p, nx)
    _S1(p, ny)
    _S2(p, confidence)
    _S3(p, ahead_nx)
    _S4(p, ahead_ny)
    _S5(p, ahead_confidence)
    _S6(p, target_nx)
    _S7(p, target_ny)
    _S8(p, target_confidence)
    _S9(p, reaction_s)
    _S10(p, prior_ahead_nx)
    _S11(p, prior_ahead_ny)
    _S12(p, prior_ahead_confidence)
    _S13(p, prior_target_nx)
    _S14(p, prior_target_ny)
    _S15(p, prior_target_confidence)
    return p


@njit(cache=True)
def _encode(nodes, x, k, sigma, rows, act):  # type: ignore[no-untyped-def]  # numba kernel: njit types it at compile time  # pragma: no cover
    """Rows of the k nodes nearest x (insertion into a small sorted list) and their Gaussian
    activations exp(-d^2 / (2 sigma^2)); returns how many were written (min(k, n))."""
    n = nodes.shape[0]
    k = min(k, n)
    best = np.full(k, np.inf)
    for r in range(n):
        d2 = 0.0
        for c in range(nodes.shape[1]):
            t = nodes[r, c] - x[c]
            d2 += t * t
        if d2 < best[k - 1]:
            s = k - 1
            while s > 0 and best[s - 1] > d2:
                best[s] = best[s - 1]
                rows[s] = rows[s - 1]
                s -= 1
            best[s] = d2
            rows[s] = r
    for s in range(k):
        act[s] = np.exp(-best[s] / (2.0 * sigma * sigma))
    return k


@njit(cache=True)
def _readout(W, pre, a, post, r, z, z_weight, w_max, out):  # type: ignore[no-untyped-def]  # numba kernel: njit types it at compile time  # pragma: no cover
    """u_i = sum_j a_j W[pre_j, post_i] / sum_j a_j; out = [mass, nx, ny, spread^2]: the mass and
    the spread^2 of u around its own mean (the place's association), and the population vector of
    v_i = u_i / w_max + z_weight z[post_i] (the association plus the action population's activity
    z, a trace per SNN neuron in array order, like ``W``'s rows)."""
    a_sum = 0.0
    for j in range(pre.shape[0]):
        a_sum += a[j]
    mass = 0.0
    ux = 0.0
    uy = 0.0
    vs = 0.0
    vx = 0.0
    vy = 0.0
    u = np.zeros(post.shape[0])
    for i in range(post.shape[0]):
        ui = 0.0
        if a_sum > 0.0:
            for j in range(pre.shape[0]):
                ui += a[j] * W[pre[j], post[i]]
            ui /= a_sum
        u[i] = ui
        mass += ui
        ux += ui * r[i, 0]
        uy += ui * r[i, 1]
        vi = ui / w_max + z_weight * z[post[i]]
        vs += vi
        vx += vi * r[i, 0]
        vy += vi * r[i, 1]
    out[0] = mass
    out[3] = 0.0
    if vs > 0.0:
        out[1] = vx / vs
        out[2] = vy / vs
    else:
        out[1] = 0.0
        out[2] = 0.0
    if mass <= 0.0:
        return
    ux /= mass
    uy /= mass
    spread2 = 0.0
    for i in range(post.shape[0]):
        spread2 += u[i] * ((r[i, 0] - ux) ** 2 + (r[i, 1] - uy) ** 2)
    out[3] = spread2 / mass


def _put_xy(v: np.ndarray | tuple[float, float] | None, x: np.ndarray, at: int) -> bool:
    """``v`` into ``x[at:at + 2]``; False (and nothing written) when it is None or not finite."""
    if v is None:
        return False
    a, b = float(v[0]), float(v[1])
    if not (math.isfinite(a) and math.isfinite(b)):
        return False
    x[at] = a
    x[at + 1] = b
    return True


@njit(cache=True)
def _count(spikes, groups, place_idx, lean_idx, acc):  # type: ignore[no-untyped-def]  # numba kernel: njit types it at compile time  # pragma: no cover
    """Per step while teleoperating: steps, the fraction of each population firing, the spikes of
    each, and how many of them the place- and lean-coded neurons fired (``activity()``), in one pass."""
    n_p = 0
    sp_p = 0
    sp_a = 0
    for i in range(spikes.shape[0]):
        if groups[i] == 0:
            n_p += 1
            if spikes[i]:
                sp_p += 1
        elif spikes[i]:
            sp_a += 1
    n_a = spikes.shape[0] - n_p
    on_p = 0
    for i in place_idx:
        if spikes[i]:
            on_p += 1
    on_a = 0
    for i in lean_idx:
        if spikes[i]:
            on_a += 1
    acc[0] += 1.0
    acc[1] += sp_p / n_p if n_p else 0.0
    acc[2] += sp_a / n_a if n_a else 0.0
    acc[3] += sp_p
    acc[4] += sp_a
    acc[5] += on_p
    acc[6] += on_a


# the fused step (``_cycle``): its scalar inputs, packed in one float64 array
_C_PLACE_K, _C_LEAN_K, _C_PLACE_SIGMA, _C_LEAN_SIGMA, _C_PLACE_GAIN, _C_LEAN_GAIN, _C_ATT_GAIN = range(7)
_C_ROBOT, _C_LEAN, _C_ATT, _C_LEARN = range(7, 11)
_C_Z_WEIGHT, _C_W_MAX, _C_Z_RATE = range(11, 14)  # activity_weight, w_max, this step's trace fold rate
_C_T = 14  # the step's time (the spike raster's stamp)
_C_PREDICT = 15  # nonzero: ``CognitivePlatform.predict``'s read-out at x[0:2] only (no step)
_C_READ = 16  # after the step: ``predict``'s read-out at this many (0-2) places x[6:8], x[8:10] (``read_at``)
_C_SIZE = 17
_MAX_READ = 2  # places a step reads the prediction at after it (``CognitivePlatform.step``'s ``read_at``)


@njit(cache=True)
def _cycle(  # type: ignore[no-untyped-def]  # numba kernel: njit types it at compile time  # pragma: no cover
    perc_nodes,
    perc_index,
    act_nodes,
    act_index,
    x,
    cp,
    h,
    psp,
    ref,
    fired,
    S,
    W,
    groups,
    plastic,
    p,
    z,
    h_ext,
    spikes,
    rows,
    act,
    out,
    acc,
    ids,
    raster_t,
    raster_id,
    raster_n,
):
    """Steps 3-5 of ``CognitivePlatform.step`` (and its activity count) in one call, with the same
    arithmetic in the same order as the separate kernels: the place, lean and attention encodings
    (``_encode``) into ``h_ext``, the read-out before the step (``_readout`` of the weights and the
    activity trace ``z`` as they were before this step; ``out[0] = 0`` when there is none), the SNN
    step with Hebbian learning (``_snn_kernels._dense_step``), ``_count``, and only then the fold
    of this step's PSP traces into ``z``: ``z += rate (psp - z)``; last, the spikes' neuron ``ids``
    (ascending) into the raster ring ``raster_t``/``raster_id`` from slot ``raster_n[0] % size``
    (``raster_n[0]``: spikes written so far). ``x`` = robot xy, lean xy, attention xy, then up to
    ``_MAX_READ`` places to read the prediction at after the step (``cp[_C_READ]`` of them:
    ``predict``'s read-out, into ``out[7 + 4q : 11 + 4q]``, the attention rows as scratch); ``cp`` the
    ``_C_*`` scalars; ``rows`` / ``act`` (>= 2 place_k + lean_k) hold the place rows, then the lean
    rows, then the attention rows. ``out[4:7]`` = rows of the place, rows of the lean, spikes. With
    ``cp[_C_PREDICT]`` set, only the place encoding at ``x[0:2]`` and the read-out into ``out[0:4]``
    (``CognitivePlatform.predict``: nothing else is read or written; one
    kernel for both, so a session loads one library from numba's cache, not two)."""
    kp = int(cp[_C_PLACE_K])
    kl = int(cp[_C_LEAN_K])
    if cp[_C_PREDICT] != 0.0:
        n_q = _encode(perc_nodes, x[0:2], kp, cp[_C_PLACE_SIGMA], rows[0:kp], act[0:kp])
        place_q = np.empty(n_q, dtype=np.int64)
        a_q = 0.0
        for s in range(n_q):
            place_q[s] = perc_index[rows[s]]
            a_q += act[s]
        out[0] = 0.0
        if n_q > 0 and a_q > 0.0:
            _readout(W, place_q, act[0:n_q], act_index, act_nodes, z, cp[_C_Z_WEIGHT], cp[_C_W_MAX], out)
        return
    n_p = 0
    if cp[_C_ROBOT] != 0.0 and perc_nodes.shape[0] > 0:
        n_p = _encode(perc_nodes, x[0:2], kp, cp[_C_PLACE_SIGMA], rows[0:kp], act[0:kp])
    n_a = 0
    if cp[_C_LEAN] != 0.0 and act_nodes.shape[0] > 0:
        n_a = _encode(act_nodes, x[2:4], kl, cp[_C_LEAN_SIGMA], rows[kp : kp + kl], act[kp : kp + kl])
    h_ext[:] = 0.0
    o = kp + kl
    if cp[_C_ATT] != 0.0 and cp[_C_ATT_GAIN] > 0.0 and perc_nodes.shape[0] > 0:
        n_g = _encode(perc_nodes, x[4:6], kp, cp[_C_PLACE_SIGMA], rows[o : o + kp], act[o : o + kp])
        for s in range(n_g):
            h_ext[perc_index[rows[o + s]]] = cp[_C_ATT_GAIN] * act[o + s]
    place_idx = np.empty(n_p, dtype=np.int64)
    for s in range(n_p):
        place_idx[s] = perc_index[rows[s]]
        h_ext[place_idx[s]] += cp[_C_PLACE_GAIN] * act[s]
    lean_idx = np.empty(n_a, dtype=np.int64)
    for s in range(n_a):
        lean_idx[s] = act_index[rows[kp + s]]
        h_ext[lean_idx[s]] = cp[_C_LEAN_GAIN] * act[kp + s]
    a_sum = 0.0
    for s in range(n_p):
        a_sum += act[s]
    out[0] = 0.0
    if n_p > 0 and act_nodes.shape[0] > 0 and a_sum > 0.0:
        _readout(W, place_idx, act[0:n_p], act_index, act_nodes, z, cp[_C_Z_WEIGHT], cp[_C_W_MAX], out)
    n = h.shape[0]
    n_sp = 0
    if n > 0:
        dpsp = np.empty(n)
        fired_idx = np.empty(n, dtype=np.int64)
        learn = cp[_C_LEARN] != 0.0
        n_sp = _dense_step(h_ext, h, psp, ref, fired, S, W, groups, plastic, learn, p, spikes, dpsp, fired_idx)
        if cp[_C_LEAN] != 0.0 and cp[_C_ROBOT] != 0.0:
            _count(spikes, groups, place_idx, lean_idx, acc)
        rate = cp[_C_Z_RATE]
        for i in range(n):
            z[i] += rate * (psp[i] - z[i])
        cap = raster_t.shape[0]
        if cap > 0 and n_sp > 0:
            t = cp[_C_T]
            pos = raster_n[0]
            for i in range(n):
                if spikes[i]:
                    s = pos % cap
                    raster_t[s] = t
                    raster_id[s] = ids[i]
                    pos += 1
            raster_n[0] = pos
    out[4] = n_p
    out[5] = n_a
    out[6] = n_sp
    # ``predict(x[6 + 2q : 8 + 2q])`` after the step (the weights and the trace as it left them), into
    # out[7 + 4q : 11 + 4q], with the attention's rows as scratch (the step's place and lean rows stay)
    for q in range(int(cp[_C_READ])):
        oq = out[7 + 4 * q : 11 + 4 * q]
        n_q = _encode(perc_nodes, x[6 + 2 * q : 8 + 2 * q], kp, cp[_C_PLACE_SIGMA], rows[o : o + kp], act[o : o + kp])
        place_q = np.empty(n_q, dtype=np.int64)
        a_q = 0.0
        for s in range(n_q):
            place_q[s] = perc_index[rows[o + s]]
            a_q += act[o + s]
        oq[0] = 0.0
        if n_q > 0 and a_q > 0.0:
            _readout(W, place_q, act[o : o + n_q], act_index, act_nodes, z, cp[_C_Z_WEIGHT], cp[_C_W_MAX], oq)


class _Population:
    """One GNG with the SNN neurons that follow its nodes."""

    def __init__(self, gng: GrowingNeuralGas, group: int) -> None:
        self.gng = gng
        self.group = group
        self.neuron_of: dict[int, int] = {}  # GNG node id -> SNN neuron id
        self.buffer: list[np.ndarray] = []
        self.n_buffered = 0
        self.nodes = np.zeros((0, 2))
        self.node_ids = np.zeros(0, dtype=np.int64)
        self.neuron_index = np.zeros(0, dtype=np.int64)  # SNN array index of each node row
        self._rows = np.zeros(64, dtype=np.int64)
        self._act = np.zeros(64)

    def feed(self, force: bool, batch_size: int) -> bool:
        if self.n_buffered == 0 or (not force and self.n_buffered < batch_size):
            return False
        X = np.concatenate(self.buffer, axis=0)
        self.buffer.clear()
        self.n_buffered = 0
        self.gng.partial_fit(X)
        return True

    def sync(self, snn: SpikeResponseNetwork) -> bool:
        """Follow the GNG's insertions and removals with SNN neurons; True if any.

        A perceptual unit inserted between two units (eq. 10) gets their association: its neuron
        inherits the mean synapses of the neurons of its GNG neighbours (``inherit_synapses``), as
        its reference vector is the mean of theirs. A unit born after the robot left a place would
        otherwise be silent there, and a place whose nearest units are all such has no prediction
        (measured: the start of a second session, whose nearest units were inserted in the first
        after the robot had left). Action units do not inherit: a lean between two others is not
        their mixture at every place, and the place-specificity test fails with it."""
        events = self.gng.drain_events()
        removed = []
        inserted: list[int] = []
        # the batch's new neurons in one call (ids in the inserts' order, as one call per insert gives
        # them; one reallocation of the weight matrix instead of one per insert)
        new_ids = snn.add_neurons(sum(kind == "insert" for kind, _ in events), self.group).tolist()
        for kind, node_id in events:
            if kind == "insert":
                self.neuron_of[node_id] = new_ids[len(inserted)]
                inserted.append(node_id)
            else:
                removed.append(self.neuron_of.pop(node_id))
        if removed:
            snn.remove_neurons(removed)
        if inserted and self.group == PERCEPTUAL and self.gng.n_nodes > 2:
            self._inherit(snn, inserted)
        return bool(events)

    def _inherit(self, snn: SpikeResponseNetwork, inserted: list[int]) -> None:
        """The neurons of the ``inserted`` units take the mean synapses of their GNG neighbours'
        (those that were there before this batch)."""
        ids = self.gng.node_ids.tolist()
        row_of = {node_id: r for r, node_id in enumerate(ids)}
        new = set(inserted)
        pairs = []
        for node_id in inserted:
            row = row_of.get(node_id)
            if row is None:
                continue  # inserted and removed within the same batch
            nb = self.gng.neighbour_rows(row)
            # (in the order of ``edges``' pairs, which the mean's sum follows: higher rows, then lower)
            nbr = np.concatenate([nb[nb > row], nb[nb < row]]).tolist()
            src = [self.neuron_of[ids[r]] for r in nbr if ids[r] not in new]
            if src:
                pairs.append((self.neuron_of[node_id], src))
        if pairs:  # in the same order, the synaptic input recomputed once
            snn.inherit_synapses_of(pairs)

    def refresh(self, snn: SpikeResponseNetwork, nodes_only: bool = False) -> None:
        """Follow the GNG's reference vectors and, unless ``nodes_only`` (no unit and no neuron
        came or went since the last refresh), which neuron each node row is."""
        self.nodes = self.gng.nodes if self.gng.n_nodes else np.zeros((0, 2))
        if nodes_only:
            return
        self.node_ids = self.gng.node_ids
        ids = snn.ids
        neuron_ids = np.array([self.neuron_of[int(i)] for i in self.node_ids], dtype=np.int64)
        self.neuron_index = np.searchsorted(ids, neuron_ids)

    def encode(self, x: np.ndarray | None, k: int, sigma: float) -> tuple[np.ndarray, np.ndarray]:
        """Rows of the ``k`` nodes nearest ``x`` and their activations exp(-d^2 / 2 sigma^2)."""
        if x is None or self.nodes.shape[0] == 0:
            return self._rows[:0], self._act[:0]
        if k > self._rows.shape[0]:
            self._rows = np.zeros(k, dtype=np.int64)
            self._act = np.zeros(k)
        m = _encode(self.nodes, x, k, sigma, self._rows, self._act)
        return self._rows[:m].copy(), self._act[:m].copy()


class CognitivePlatform:
    """Perceptual and action GNGs, their SNN neurons and the Hebbian association between them."""

    def __init__(self, config: CognitionConfig | None = None, seed: int | None = 0) -> None:
        self.config = config if config is not None else CognitionConfig()
        c = self.config
        seeds = np.random.SeedSequence(seed).spawn(2)
        self._perc = _Population(
            GrowingNeuralGas(c.perceptual_gng, seed=int(seeds[0].generate_state(1)[0])),
            PERCEPTUAL,
        )
        self._act = _Population(GrowingNeuralGas(c.action_gng, seed=int(seeds[1].generate_state(1)[0])), ACTION)
        self.snn = SpikeResponseNetwork(c.snn, hebbian=c.hebbian)
        # the most recent spikes (time, neuron id) in a ring of arrays: no Python objects per spike
        self._raster_t = np.zeros(c.raster_capacity)
        self._raster_id = np.zeros(c.raster_capacity, dtype=np.int64)
        self._raster_count = np.zeros(1, dtype=np.int64)  # spikes written so far (next slot: this modulo the size)
        self._n_steps = 0
        self._groups = np.zeros(0, dtype=np.int32)
        self._activity = np.zeros(7)  # see _count
        # the readout's trace z of the neurons' PSPs (eq. 17), in SNN array order (ids _z_ids),
        # folded in after each step at _z_t; only the action neurons' entries are read
        self._z = np.zeros(0)
        self._z_ids = np.zeros(0, dtype=np.int64)
        self._z_t: float | None = None
        # the fused step's buffers (``_cycle``)
        self._cyc_x = np.zeros(6 + 2 * _MAX_READ)
        self._cyc_lean_row = self._cyc_x[2:4].reshape(1, 2)  # (a view: the step's lean as a (1, 2) row)
        self._cyc_cp = np.zeros(_C_SIZE)
        self._cyc_cp[[_C_PLACE_K, _C_LEAN_K]] = c.place_k, c.lean_k
        self._cyc_cp[[_C_PLACE_SIGMA, _C_LEAN_SIGMA]] = c.place_sigma_m, c.lean_sigma
        self._cyc_cp[[_C_PLACE_GAIN, _C_LEAN_GAIN, _C_ATT_GAIN]] = c.place_gain, c.lean_gain, c.attention_gain
        self._cyc_cp[[_C_Z_WEIGHT, _C_W_MAX]] = c.activity_weight, c.hebbian.w_max
        self._cyc_rows = np.zeros(2 * c.place_k + c.lean_k, dtype=np.int64)
        self._cyc_act = np.zeros(2 * c.place_k + c.lean_k)
        self._cyc_out = np.zeros(7 + 4 * _MAX_READ)
        self._pred_cp = self._cyc_cp.copy()  # (predict's: the same constants, _C_PREDICT set)
        self._pred_cp[_C_PREDICT] = 1.0
        self.read_out: tuple[LeanPrediction, ...] = ()
        """``predict`` at the places of the last ``step``'s ``read_at``, read after that step."""
        self._cyc_h = np.zeros(0)
        self._cyc_spikes = np.zeros(0, dtype=np.bool_)  # (predict passes it; a step makes its own)
        # the standing code: recent places (t, x, y), the standing entries [x, y, n, lean before
        # (x, y), lean to come (x, y), their covariance (x, y), the lean's variance (x, y)] and the
        # standing moments waiting for their horizon (see _stance_*)
        self._stance_places: deque[tuple[float, float, float]] = deque()
        self._stance: list[list[float]] = []
        self._stance_pending: deque[tuple[Any, ...]] = deque()
        self._stance_sum = [0.0, 0.0, 0]  # the leans since the oldest pending moment (running sums)
        self._stance_lean: tuple[float, float, float] | None = None  # (t, nx, ny) of the last lean
        self.association_samples: deque[tuple[float, float, float, float]] = deque(maxlen=20_000)
        """(x_m, y_m, nx, ny) samples of place and lean (every 0.1 s while driving), for the k-NN
        peer the prediction is scored against (``learn/scoring.py``); kept with the model."""

    # --- inputs --------------------------------------------------------------------------
    @property
    def perceptual(self) -> GrowingNeuralGas:
        """The perceptual GNG (world metres)."""
        return self._perc.gng

    @property
    def action(self) -> GrowingNeuralGas:
        """The action GNG (normalised lean)."""
        return self._act.gng

    def observe_free_space(self, points_xy_m: np.ndarray) -> None:
        """Queue samples (k, 2) of the current map's free space, world metres."""
        pts = np.asarray(points_xy_m, dtype=np.float64).reshape(-1, 2)
        pts = pts[np.all(np.isfinite(pts), axis=1)]
        if pts.shape[0]:
            self._perc.buffer.append(pts)
            self._perc.n_buffered += pts.shape[0]

    def observe_action(self, cog_nxy: np.ndarray) -> None:
        """Queue one lean (2,) (or several, (k, 2)) of the operator, normalised -1..1."""
        v = cog_nxy
        if type(v) is np.ndarray and v.shape == (2,) and v.dtype == np.float64:  # one lean: the 50 Hz path
            if math.isfinite(v[0]) and math.isfinite(v[1]):
                self._act.buffer.append(v.reshape(1, 2))
                self._act.n_buffered += 1
            return
        x = np.asarray(cog_nxy, dtype=np.float64).reshape(-1, 2)
        if not np.isfinite(x).all():
            x = x[np.isfinite(x).all(axis=1)]
        if x.shape[0]:
            self._act.buffer.append(x)
            self._act.n_buffered += x.shape[0]

    # --- the cycle -----------------------------------------------------------------------
    def step(
        self,
        t_s: float,
        robot_xy_m: np.ndarray | tuple[float, float] | None,
        cog_nxy: np.ndarray | tuple[float, float] | None,
        attention_xy_m: np.ndarray | tuple[float, float] | None = None,
        carry: LeanPrediction | None = None,
        read_at: tuple[tuple[float, float], ...] = (),
        observe_lean: bool = False,
    ) -> CognitionState:
        """One control period: learn, follow the GNGs, predict the lean, drive the SNN.

        ``robot_xy_m`` is the robot's place (world metres) or None if unknown; ``cog_nxy`` the
        operator's current lean (normalised) or None when not teleoperating (no learning then);
        ``attention_xy_m`` the operator's attentional point on the floor (map frame) or None: it
        primes the perceptual nodes there with a subthreshold input (``attention_gain``).
        Non-finite values count as None. The prediction is read out *before* this step's lean
        is learned, so it never contains the lean it is compared with. ``carry``: a prediction
        whose fields after ``confidence`` (ahead, target, reaction time, prior) the returned one
        takes over, as the cognition node would copy them in (it saves building a second
        ``LeanPrediction`` and ``CognitionState`` at the control rate). ``read_at``: up to two places
        at which the prediction is read right after this step, in the same kernel call; ``read_out``
        then holds them, each what ``predict(xy)`` would return after the step. ``observe_lean``: the
        lean (one, finite) is also queued for the action GNG first, as ``observe_action(cog_nxy)``
        right before the step would (the cognition node's 50 Hz call, folded in).
        """
        c = self.config
        snn = self.snn
        perc, act = self._perc, self._act
        # 1. the GNGs learn from what was observed (in batches)
        x, cp = self._cyc_x, self._cyc_cp
        robot = _put_xy(robot_xy_m, x, 0)  # False: place unknown
        lean = _put_xy(cog_nxy, x, 2)  # False: not teleoperating
        if observe_lean and lean:  # (observe_action's one lean: a (1, 2) row of its float64 values)
            act.buffer.append(self._cyc_lean_row.copy())
            act.n_buffered += 1
        bs = c.batch_size  # (a batch is due at one step in batch_size: the call only then)
        first = self._n_steps == 0  # (and whatever a loaded or new platform has pending)
        changed = False
        if first or perc.n_buffered >= bs or act.n_buffered >= bs:
            fed_p = perc.n_buffered >= bs and perc.feed(False, bs)
            fed_a = act.n_buffered >= bs and act.feed(False, bs)
            # 2. one SNN neuron per GNG node (nodes come and go only while a GNG learns: after a feed)
            changed = (fed_p or first) and perc.sync(snn)
            changed = ((fed_a or first) and act.sync(snn)) or changed
            if fed_p or changed:
                perc.refresh(snn, nodes_only=not changed)  # (a batch that moved units only)
            if fed_a or changed:
                act.refresh(snn, nodes_only=not changed)
        h, psp, ref, fired, S, W, groups, plastic, params = snn.dense_kernel_state()
        n = h.shape[0]  # (the neurons: their arrays' length)
        if changed or self._groups.size != n:
            self._groups = snn.groups
        # 3.-5. in one kernel call (``_cycle``): the external input h_ext of eq. (15) from the
        # place, lean and attention encodings; the lean the operator usually makes here, read out
        # of what was learned up to now (the weights and the activity trace before this step's
        # Hebbian update and fold: the prediction never contains the current lean); the SNN step
        # (eqs. 15-19) with the Hebbian association while teleoperating; the activity count; the
        # fold of this step's PSP traces into the trace
        z_t = self._z_t
        if changed or self._z.shape[0] != n or (z_t is not None and not 0.0 <= t_s - z_t <= c.activity_gap_s):
            self._align_trace(t_s, ids_changed=changed)  # (otherwise it has nothing to do)
        cp[_C_ROBOT], cp[_C_LEAN], cp[_C_ATT] = robot, lean, _put_xy(attention_xy_m, x, 4)
        cp[_C_LEARN] = lean and snn.hebbian is not None
        snn.learning = lean
        if self._cyc_h.shape[0] != n:
            self._cyc_h = np.zeros(n)
        spikes = np.zeros(n, dtype=np.bool_)
        # the fold rate 1 - exp(-dt / activity_tau_s) (after ``_align_trace``, which may forget z_t)
        z_t = self._z_t
        dt = t_s - z_t if z_t is not None else 0.0
        if dt <= 0.0:
            dt = 0.02  # the first step, or a clock that did not advance: one control period
        cp[_C_Z_RATE] = 1.0 - math.exp(-dt / c.activity_tau_s)
        cp[_C_T] = t_s
        n_read = len(read_at)
        if n_read:
            if n_read > _MAX_READ:
                raise ValueError(f"read_at takes at most {_MAX_READ} places, got {n_read}")
            x[6:8] = read_at[0]
            if n_read > 1:
                x[8:10] = read_at[1]
        cp[_C_READ] = n_read
        out, rows = self._cyc_out, self._cyc_rows
        rx, ry, lx, ly = x[:4].tolist()  # (the inputs as floats: the standing code's arithmetic)
        standing = robot and self._standing(t_s, rx, ry)
        ids = snn.ids_view
        _cycle(perc.nodes, perc.neuron_index, act.nodes, act.neuron_index, x, cp, h, psp, ref, fired, S, W,
               groups, plastic, params, self._z, self._cyc_h, spikes, rows, self._cyc_act, out,
               self._activity, ids, self._raster_t, self._raster_id, self._raster_count)  # fmt: skip
        self._z_t = t_s
        if standing and self._stance:
            self._stance_read(out, x[0:2], self._last_lean(t_s))
        mass, pnx, pny, spread2, n_p, n_a = out[:6].tolist()
        if mass <= 0.0:
            conf = pnx = pny = 0.0
        else:
            conf = self._confidence(mass, spread2)
        if carry is None:
            prediction = _NO_PREDICTION if mass <= 0.0 else lean_prediction(pnx, pny, conf)
        else:
            a = carry
            prediction = lean_prediction(pnx, pny, conf, a.ahead_nx, a.ahead_ny, a.ahead_confidence, a.target_nx,
                                         a.target_ny, a.target_confidence, a.reaction_s, a.prior_ahead_nx,
                                         a.prior_ahead_ny, a.prior_ahead_confidence, a.prior_target_nx,
                                         a.prior_target_ny, a.prior_target_confidence)  # fmt: skip
        if n_read:  # (``_lean_prediction`` of each place's out[7 + 4q : 11 + 4q], from one list)
            r = out[7 : 7 + 4 * n_read].tolist()
            read = []
            for q in range(0, 4 * n_read, 4):
                rm = r[q]
                if rm <= 0.0:
                    read.append(_NO_PREDICTION)
                else:
                    read.append(lean_prediction(r[q + 1], r[q + 2], self._confidence(rm, r[q + 3])))
            self.read_out = tuple(read)
        else:
            self.read_out = ()
        if lean:
            if standing or self._stance_pending:
                self._stance_learn(t_s, x[2], x[3], x[0:2] if standing else None)
            else:
                self._stance_lean = (t_s, lx, ly)
        self._n_steps += 1
        kp = c.place_k
        n_p, n_a = int(n_p), int(n_a)
        # (t_s, neuron_ids, spikes, active_perceptual, active_action, prediction) by position, built as
        # the tuple it is (the named tuple's ``__new__`` is one more Python call): 50 Hz
        return _TUPLE_NEW(CognitionState, (t_s, ids, spikes, perc.node_ids[rows[:n_p]],
                                           act.node_ids[rows[kp : kp + n_a]], prediction))  # fmt: skip

    @property
    def _raster_n(self) -> int:
        """Spikes written into the raster ring so far (``_cycle`` writes them)."""
        return int(self._raster_count[0])

    def _raster(self) -> tuple[np.ndarray, np.ndarray]:
        """The kept spikes' times and neuron ids, oldest first (copies)."""
        cap = self._raster_t.shape[0]
        n = self._raster_n
        if n <= cap:
            return self._raster_t[:n].copy(), self._raster_id[:n].copy()
        i = n % cap
        return (
            np.concatenate([self._raster_t[i:], self._raster_t[:i]]),
            np.concatenate([self._raster_id[i:], self._raster_id[:i]]),
        )

    # --- the standing code (docs/cognition.md, "Prediction at a standing start") -------------
    # A place neuron's association holds the lean of its last few spikes, i.e. the lean made while
    # the robot *passed* it; at the start of a session the robot stands there while the operator
    # ramps up from rest, and what they do then is not what they did when the robot left. So a
    # place has a second memory, written only while the robot stands on it: for each standing
    # moment, the mean lean of the following ``stance_horizon_s`` (learnt once that time has passed:
    # causal) against the lean the operator held just before the moment, per perceptual node, as
    # running means with the place activation as weight (a regression of the lean to come on the
    # lean now, per axis). While the robot stands, the read-out blends it in.
    def _standing(self, t_s: float, x: float, y: float) -> bool:
        """Has the robot moved less than ``stance_speed_mps * stance_window_s`` over the last
        ``stance_window_s``? (Places are kept every 0.1 s; a clock that goes back starts over.)"""
        c = self.config
        q = self._stance_places
        if q and (t_s < q[-1][0] or t_s - q[-1][0] > c.activity_gap_s):
            q.clear()
        if not q or t_s - q[-1][0] >= 0.1:
            q.append((t_s, x, y))
        while len(q) > 1 and t_s - q[0][0] > c.stance_window_s:
            q.popleft()
        t0, x0, y0 = q[0]
        return (x - x0) ** 2 + (y - y0) ** 2 < (c.stance_speed_mps * c.stance_window_s) ** 2

    def _last_lean(self, t_s: float) -> tuple[float, float] | None:
        """The lean of the previous step (None after a gap: a new session has none yet)."""
        ll = self._stance_lean
        if ll is None or not 0.0 <= t_s - ll[0] <= self.config.activity_gap_s:
            return None
        return ll[1], ll[2]

    def _stance_read(self, out: np.ndarray, xy: np.ndarray, lean0: tuple[float, float] | None) -> None:
        """Standing at ``xy``: blend into ``out`` (mass, nx, ny, spread^2) the standing memory's lean
        to come, given the lean before this step, in proportion ``g = n / (n + 1)`` to how much
        standing was seen here (``n``: standing moments weighted by the place code)."""
        c = self.config
        s2 = c.lean_sigma**2  # leans closer than the lean code's width are not told apart
        wn = px = py = 0.0
        for e in self._stance:
            d2 = (e[0] - xy[0]) ** 2 + (e[1] - xy[1]) ** 2
            ai = math.exp(-d2 / (2.0 * c.place_sigma_m**2))
            if ai < 1e-3:
                continue
            n, lx, ly, tx, ty, cx, cy, vx, vy = e[2:]
            if lean0 is not None:
                tx += cx / (vx + s2) * (lean0[0] - lx)
                ty += cy / (vy + s2) * (lean0[1] - ly)
            wn += ai * n
            px += ai * n * tx
            py += ai * n * ty
        if wn <= 0.0:
            return
        g = wn / (wn + 1.0)
        if out[0] <= 0.0:  # no association here: the standing memory alone, with its weight as mass
            out[0] = g * c.hebbian.w_max * c.mass_half
            out[1], out[2], out[3] = px / wn, py / wn, 0.0
            return
        out[1] = (1.0 - g) * out[1] + g * px / wn
        out[2] = (1.0 - g) * out[2] + g * py / wn

    def _stance_learn(self, t_s: float, lx: float, ly: float, xy: np.ndarray | None) -> None:
        """Fold this step's lean into the pending standing moments' sums, write the moments whose
        horizon has passed into the standing memory, and (standing at ``xy``) add this moment with
        the lean before it."""
        c = self.config
        pend, acc = self._stance_pending, self._stance_sum
        lean0 = self._last_lean(t_s)
        self._stance_lean = (t_s, lx, ly)
        if pend and (t_s < pend[-1][0] or t_s - pend[-1][0] > c.activity_gap_s + c.stance_horizon_s):
            pend.clear()  # a new session: the old moments' horizons are gone
        if not pend:
            acc[0] = acc[1] = 0.0
            acc[2] = 0
        acc[0] += lx
        acc[1] += ly
        acc[2] += 1
        while pend and t_s >= pend[0][0] + c.stance_horizon_s:
            t0, px, py, l0x, l0y, sx0, sy0, n0 = pend.popleft()
            k = acc[2] - n0
            if k > 0:  # the mean lean of (t0, t0 + horizon]
                self._stance_fold(px, py, l0x, l0y, (acc[0] - sx0) / k, (acc[1] - sy0) / k)
        if xy is not None and lean0 is not None:
            pend.append((t_s, float(xy[0]), float(xy[1]), lean0[0], lean0[1], acc[0], acc[1], acc[2]))

    def _stance_fold(self, px: float, py: float, l0x: float, l0y: float, tx: float, ty: float) -> None:
        """One standing moment at (px, py) into the standing memory: the entry within ``place_sigma_m``
        (the place code's width) nearest it, or a new entry there; running means and (co)variances
        per axis of the lean before and the lean to come, weighted 1 per moment up to
        ``stance_memory`` (then the older moments fade)."""
        c = self.config
        best, e = c.place_sigma_m**2, None
        for f in self._stance:
            d2 = (f[0] - px) ** 2 + (f[1] - py) ** 2
            if d2 < best:
                best, e = d2, f
        if e is None:
            e = [px, py, 0.0, l0x, l0y, tx, ty, 0.0, 0.0, 0.0, 0.0]
            self._stance.append(e)
        e[2] = min(e[2] + 1.0, c.stance_memory)
        r = 1.0 / e[2]
        dlx, dly, dtx, dty = l0x - e[3], l0y - e[4], tx - e[5], ty - e[6]  # (West 1979's weighted update)
        e[3] += r * dlx
        e[4] += r * dly
        e[5] += r * dtx
        e[6] += r * dty
        e[7] = (1.0 - r) * (e[7] + r * dlx * dtx)
        e[8] = (1.0 - r) * (e[8] + r * dly * dty)
        e[9] = (1.0 - r) * (e[9] + r * dlx * dlx)
        e[10] = (1.0 - r) * (e[10] + r * dly * dly)

    def _align_trace(self, t_s: float, ids_changed: bool) -> None:
        """Forget the activity trace after a gap (or a clock that went back: a new session), and
        follow the SNN's neurons when they changed (new neurons start silent)."""
        c = self.config
        if self._z_t is not None and not 0.0 <= t_s - self._z_t <= c.activity_gap_s:
            self._z = np.zeros_like(self._z)
            self._z_t = None
        if ids_changed or self._z.shape[0] != self.snn.n_neurons:
            ids = self.snn.ids
            z = np.zeros(ids.shape[0])
            if self._z_ids.size and ids.size:
                pos = np.searchsorted(self._z_ids, ids)
                pos = np.minimum(pos, self._z_ids.size - 1)
                known = self._z_ids[pos] == ids
                z[known] = self._z[pos[known]]
            self._z, self._z_ids = z, ids.copy()

    def activity(self, dt_s: float = 0.02) -> dict[str, float]:
        """The coding regime while teleoperating, averaged over every step with a place and a lean.

        ``*_active_fraction``: mean fraction of the population firing per step;
        ``*_rate_hz``: mean firing rate of a neuron of the population (``dt_s`` per step);
        ``*_coded_share``: share of the population's spikes fired by the neurons the place (the
        ``place_k`` nearest nodes) or the lean (``lean_k``) drives at that step. A network that
        codes has a small active fraction and a coded share near 1; a saturated one neither.
        """
        a = self._activity
        n = a[0]
        nan = math.nan
        return {
            "steps": n,
            "perceptual_active_fraction": a[1] / n if n else nan,
            "action_active_fraction": a[2] / n if n else nan,
            "perceptual_rate_hz": a[1] / n / dt_s if n else nan,
            "action_rate_hz": a[2] / n / dt_s if n else nan,
            "perceptual_coded_share": a[5] / a[3] if a[3] else nan,
            "action_coded_share": a[6] / a[4] if a[4] else nan,
        }

    def _predict(self, p_rows: np.ndarray, p_act: np.ndarray, activity: bool = True) -> LeanPrediction:
        """The read-out at given place rows and activations, in separate calls (``predict`` and
        the fused step do the same in one kernel call)."""
        c = self.config
        a_sum = float(p_act.sum())
        if p_rows.size == 0 or self._act.nodes.shape[0] == 0 or a_sum <= 0.0:
            return _NO_PREDICTION
        post = self._act.neuron_index
        out = np.zeros(4)  # mass, predicted nx, ny, spread^2
        _readout(
            self.snn.weights_view,
            self._perc.neuron_index[p_rows],
            p_act,
            post,
            self._act.nodes,
            self._trace(),
            c.activity_weight if activity else 0.0,
            c.hebbian.w_max,
            out,
        )
        return self._lean_prediction(out)

    def _lean_prediction(self, out: np.ndarray) -> LeanPrediction:
        """The prediction from ``_readout``'s ``out`` (mass, nx, ny, spread^2)."""
        mass = float(out[0])
        if mass <= 0.0:
            return _NO_PREDICTION
        return lean_prediction(float(out[1]), float(out[2]), self._confidence(mass, float(out[3])))

    def _confidence(self, mass: float, spread2: float) -> float:
        """The read-out's confidence from its mass (> 0) and the leans' spread^2 (module docstring):
        ``m / (m + mass_half) / (1 + spread^2 / lean_sigma^2)``, ``m = mass / w_max``."""
        c = self.config
        m = mass / c.hebbian.w_max
        return m / (m + c.mass_half) / (1.0 + spread2 / (c.lean_sigma * c.lean_sigma))

    @staticmethod
    def prediction(state: CognitionState | None) -> LeanPrediction | None:
        """The lean prediction carried by a ``step`` result (None stays None)."""
        return None if state is None else state.prediction

    def _trace(self) -> np.ndarray:
        """The activity trace as the read-out takes it: silent while it does not follow the SNN's
        neurons (after a ``flush`` that changed them, until the next step aligns it)."""
        return self._z if self._z.shape[0] == self.snn.n_neurons else np.zeros(self.snn.n_neurons)

    def predict(self, robot_xy_m: np.ndarray | tuple[float, float], activity: bool = True) -> LeanPrediction:
        """The lean prediction at any place, without stepping the network: with ``activity``, the
        one a step there would read now (the association there and the action population's
        recent activity); without, the association's alone (the lean usually made there)."""
        x = self._cyc_x[:2]  # (a scratch copy: the fused step writes its inputs there each step)
        x[0], x[1] = robot_xy_m[0], robot_xy_m[1]
        perc, act, out = self._perc, self._act, self._cyc_out
        if perc.nodes.shape[0] == 0 or act.nodes.shape[0] == 0:
            return _NO_PREDICTION
        cp = self._pred_cp
        cp[_C_Z_WEIGHT] = self.config.activity_weight if activity else 0.0
        snn = self.snn
        h, psp, ref, fired, S, W, groups, plastic, params = snn.dense_kernel_state()  # (read-only here)
        _cycle(perc.nodes, perc.neuron_index, act.nodes, act.neuron_index, self._cyc_x, cp, h, psp, ref, fired, S, W,
               groups, plastic, params, self._trace(), self._cyc_h, self._cyc_spikes, self._cyc_rows, self._cyc_act,
               out, self._activity, snn.ids_view, self._raster_t, self._raster_id, self._raster_count)  # fmt: skip
        return self._lean_prediction(out)

    def flush(self) -> None:
        """Feed every buffered sample to the GNGs now and follow their changes."""
        fed_p = self._perc.feed(True, 1)
        fed_a = self._act.feed(True, 1)
        changed = self._perc.sync(self.snn)
        changed = self._act.sync(self.snn) or changed
        if fed_p or changed:
            self._perc.refresh(self.snn)
        if fed_a or changed:
            self._act.refresh(self.snn)

    def new_perception(self, seed: int | None = None) -> int:
        """Forget every place: a fresh perceptual GNG, the perceptual neurons removed from the SNN
        with their synapses (the place -> lean association), the place samples of the k-NN peer
        cleared. The action GNG (the operator's leans), its neurons and the weights among them stay.
        For a map whose frame changed under the platform (a failed relocalisation in a saved map:
        the places learnt in the old frame would sit at the wrong places of the new one). Returns
        how many place nodes were dropped."""
        perc = self._perc
        dropped = perc.gng.n_nodes
        self.snn.remove_neurons(sorted(perc.neuron_of.values()))
        perc.gng = GrowingNeuralGas(self.config.perceptual_gng, seed=seed)
        perc.neuron_of = {}
        perc.buffer.clear()
        perc.n_buffered = 0
        self._act.refresh(self.snn)  # its neurons' array positions moved
        perc.refresh(self.snn)
        self._groups = self.snn.groups
        self._align_trace(self._z_t if self._z_t is not None else 0.0, ids_changed=True)
        self.association_samples.clear()  # (in place: the scorer holds this deque)
        self._stance.clear()
        self._stance_pending.clear()
        return dropped

    # --- report --------------------------------------------------------------------------
    def snapshot(self) -> dict[str, np.ndarray]:
        """Plain arrays for the report: both GNGs, the SNN's neurons and weights, the raster.

        ``weights[j, i]`` is w_ji between the neurons ``neuron_ids[j]`` -> ``neuron_ids[i]``;
        ``perceptual_neurons[r]`` / ``action_neurons[r]`` is the neuron of node row ``r``;
        ``raster_t_s``/``raster_neuron_id`` list the most recent spikes.
        """
        perc, act = self._perc, self._act
        raster_t, raster_id = self._raster()
        return {
            "perceptual_nodes": perc.gng.nodes if perc.gng.n_nodes else np.zeros((0, 2)),
            "perceptual_edges": perc.gng.edges,
            "perceptual_node_ids": perc.gng.node_ids,
            "perceptual_neurons": np.array([perc.neuron_of[int(i)] for i in perc.gng.node_ids], dtype=np.int64),
            "action_nodes": act.gng.nodes if act.gng.n_nodes else np.zeros((0, 2)),
            "action_edges": act.gng.edges,
            "action_node_ids": act.gng.node_ids,
            "action_neurons": np.array([act.neuron_of[int(i)] for i in act.gng.node_ids], dtype=np.int64),
            "neuron_ids": self.snn.ids,
            "neuron_groups": self.snn.groups,
            "weights": self.snn.weights,
            "raster_t_s": raster_t,
            "raster_neuron_id": raster_id,
        }

    # --- state as plain data (the model folder, nodes/model_store.py) ---------------------
    # Kept in one block at the end of the class: both GNGs, the SNN, the neuron <-> node maps
    # and the samples still buffered. The spike raster (report only, in the old session's
    # clock) is not part of the state.
    def state_dict(self) -> tuple[dict[str, Any], dict[str, np.ndarray]]:
        """``(meta, arrays)``: JSON-able metadata and named arrays from which ``from_state``
        rebuilds a platform that continues bit for bit. ``meta["config"]`` is this platform's
        ``CognitionConfig`` as a plain dict (the caller rebuilds the dataclass)."""
        meta: dict[str, Any] = {"config": dataclasses.asdict(self.config), "n_steps": int(self._n_steps)}
        arrays: dict[str, np.ndarray] = {}
        for name, pop in (("perceptual", self._perc), ("action", self._act)):
            g_meta, g_arrays = pop.gng.state_dict()
            meta[name] = g_meta
            arrays.update({f"{name}.{k}": v for k, v in g_arrays.items()})
            arrays[f"{name}.neuron_of"] = np.array(sorted(pop.neuron_of.items()), dtype=np.int64).reshape(-1, 2)
            buf = np.concatenate(pop.buffer, axis=0) if pop.buffer else np.zeros((0, 2))
            arrays[f"{name}.buffer"] = np.ascontiguousarray(buf, dtype=np.float64)
        arrays["association_samples"] = np.array(self.association_samples, dtype=np.float64).reshape(-1, 4)
        arrays["readout.z"] = self._z.copy()
        arrays["readout.z_ids"] = self._z_ids.copy()
        meta["readout_t_s"] = self._z_t
        arrays["readout.stance"] = np.array(self._stance, dtype=np.float64).reshape(-1, 11)
        s_meta, s_arrays = self.snn.state_dict()
        meta["snn"] = s_meta
        arrays.update({f"snn.{k}": v for k, v in s_arrays.items()})
        return meta, arrays

    @classmethod
    def from_state(
        cls, meta: dict[str, Any], arrays: dict[str, np.ndarray], config: CognitionConfig
    ) -> CognitivePlatform:
        """The platform ``state_dict`` described, with ``config`` (the dataclass rebuilt from
        ``meta["config"]``). Raises ValueError/KeyError when the parts do not fit together."""
        cog = cls(config, seed=None)
        cog._n_steps = int(meta["n_steps"])
        snn_arrays = {k[4:]: v for k, v in arrays.items() if k.startswith("snn.")}
        cog.snn = SpikeResponseNetwork.from_state(meta["snn"], snn_arrays, config.snn, config.hebbian)
        neuron_ids = {int(i) for i in cog.snn.ids}
        samples = np.asarray(arrays.get("association_samples", np.zeros((0, 4))), dtype=np.float64).reshape(-1, 4)
        cog.association_samples.extend((float(r[0]), float(r[1]), float(r[2]), float(r[3])) for r in samples)
        if "readout.z" in arrays:  # folders saved before the activity readout have none: silent
            cog._z = np.asarray(arrays["readout.z"], dtype=np.float64).ravel().copy()
            cog._z_ids = np.asarray(arrays["readout.z_ids"], dtype=np.int64).ravel().copy()
            t = meta.get("readout_t_s")
            cog._z_t = None if t is None else float(t)
            if cog._z.shape != cog._z_ids.shape:
                raise ValueError("readout trace and its neuron ids do not match")
        if "readout.stance" in arrays:  # folders saved before the standing code have none
            st = np.asarray(arrays["readout.stance"], dtype=np.float64).reshape(-1, 11)
            cog._stance = [[float(v) for v in r] for r in st]
        for name, pop in (("perceptual", cog._perc), ("action", cog._act)):
            g_arrays = {k: arrays[f"{name}.{k}"] for k in ("F", "G", "I") if f"{name}.{k}" in arrays}
            pop.gng = GrowingNeuralGas.from_state(meta[name], g_arrays)
            pairs = np.asarray(arrays[f"{name}.neuron_of"], dtype=np.int64).reshape(-1, 2)
            pop.neuron_of = {int(a): int(b) for a, b in pairs}
            if {int(i) for i in pop.gng.node_ids} - set(pop.neuron_of) or set(pop.neuron_of.values()) - neuron_ids:
                raise ValueError(f"{name} GNG nodes and SNN neurons do not match")
            buf = np.asarray(arrays[f"{name}.buffer"], dtype=np.float64).reshape(-1, 2)
            pop.buffer = [buf.copy()] if buf.shape[0] else []
            pop.n_buffered = int(buf.shape[0])
            pop.refresh(cog.snn)
        return cog
