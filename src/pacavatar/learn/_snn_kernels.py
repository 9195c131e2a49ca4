"""Numba kernels of the spike response network (see ``snn.py`` for the model).

Both kernels run ``T`` steps of equations (15)-(19) in one call. The synaptic input of eq. (18),
``h_syn_i(t) = sum_{j != i} w_ji psp_j(t-1)``, is carried in ``S`` (``S_i = sum_j w_ji psp_j`` for
the current traces and weights) and updated per step by the exact identity

    psp_j(t) = gamma_psp psp_j(t-1) + p_j(t) (1 - gamma_psp psp_j(t-1))            (eq. 17)
    =>  S_i(t) = gamma_psp S_i(t-1) + sum_{j fired at t} w_ji (1 - gamma_psp psp_j(t-1))

so a step costs O(N + spikes x fan-out) instead of O(N^2) (or O(nnz)). The weights are stored
presynaptic-major (``W[j, i] = w_ji``; CSR rows are presynaptic neurons), so the fired neurons'
rows are contiguous. The diagonal must be zero (eq. 18 excludes j = i); ``snn.py`` enforces it.

Hebbian learning (``hebbian.py``, the outstar rule) is applied in the same loop over the fired
neurons' rows: for a fired presynaptic ``j`` and each postsynaptic ``i`` of a plastic group pair,
``dw_ji = eta (w_max psp_i(t) - w_ji)``, and ``S_i += dw_ji psp_j(t)`` keeps ``S`` exact.

Every state value below ``flush`` in magnitude is set to zero: the traces decay geometrically and
would otherwise become subnormal floats, which are >10x slower on x86.
"""

# mypy: allow-untyped-defs
# (numba compiles each kernel for the argument types of its first call and ignores annotations;
# the typed interface mypy checks is the calling module's wrapper, strict like the rest of the layer.)

from __future__ import annotations

import numpy as np
from numba import njit

P_GAMMA = 0  # eq. (15) discount rate of the internal state
P_GAMMA_PSP = 1  # eq. (17) discount rate of the PSP trace
P_GAMMA_REF = 2  # eq. (19) discount rate of the refractory term
P_Q = 3  # eq. (16) firing threshold
P_REF_MAGNITUDE = 4  # eq. (19) the refractory term set by a spike is -P_REF_MAGNITUDE
P_FLUSH = 5  # magnitudes below this are flushed to zero
P_ETA = 6  # Hebbian learning rate
P_W_MAX = 7  # Hebbian weight bound
N_PARAMS = 8


@njit(cache=True, inline="always")
def _flush(x, eps):
    return 0.0 if -eps < x < eps else x


@njit(cache=True, inline="always")
def _neurons(ext, h, psp, ref, fired, S, dpsp, fired_idx, p, out):
    """Equations (15)-(17) and (19) for every neuron; returns the number of spikes.

    On return ``fired`` holds this step's spikes, ``fired_idx[:n_fired]`` their indices,
    ``dpsp[j] = 1 - gamma_psp psp_j(t-1)`` (used for the fired neurons), and ``S`` has been
    decayed by gamma_psp (the part of eq. 18's update that does not depend on the spikes).
    """
    gamma = p[P_GAMMA]
    gamma_psp = p[P_GAMMA_PSP]
    gamma_ref = p[P_GAMMA_REF]
    q = p[P_Q]
    eps = p[P_FLUSH]
    ref_set = -p[P_REF_MAGNITUDE]
    # one branch-free pass (selects only, so the compiler can vectorise it) ...
    for i in range(h.shape[0]):
        was_fired = fired[i]
        # eq. (19), read causally: the refractory term entering h_i(t) was set by p_i(t-1)
        r = ref_set if was_fired else _flush(gamma_ref * ref[i], eps)
        ref[i] = r
        # eq. (18): h_syn_i(t) = sum_{j != i} w_ji psp_j(t-1), carried in S_i
        syn = S[i]
        # eq. (15): h_i(t) = gamma h_i(t-1) + h_syn_i(t) + h_ext_i(t) + h_ref_i(t)
        hi = _flush(gamma * h[i] + syn + ext[i] + r, eps)
        h[i] = hi
        # eq. (16): p_i(t) = 1 if h_i(t) >= q
        spike = hi >= q
        out[i] = spike
        fired[i] = spike
        # eq. (17): psp_i(t) = 1 if fired else gamma_psp psp_i(t-1)
        decayed = gamma_psp * psp[i]
        dpsp[i] = 1.0 - decayed
        psp[i] = 1.0 if spike else _flush(decayed, eps)
        # the spike-independent part of S_i(t) = gamma_psp S_i(t-1) + ...
        S[i] = _flush(gamma_psp * syn, eps)
    # ... then the indices of this step's spikes
    n_fired = 0
    for i in range(h.shape[0]):
        if out[i]:
            fired_idx[n_fired] = i
            n_fired += 1
    return n_fired


@njit(cache=True, inline="always")
def _dense_step(ext, h, psp, ref, fired, S, W, groups, plastic, learn, p, out, dpsp, fired_idx):
    """One step of ``run_dense`` (external input ``ext``, spikes into ``out``); returns the
    number of spikes. ``dpsp`` and ``fired_idx`` are (N,) scratch."""
    n = h.shape[0]
    eta = p[P_ETA]
    w_max = p[P_W_MAX]
    eps = p[P_FLUSH]
    n_fired = _neurons(ext, h, psp, ref, fired, S, dpsp, fired_idx, p, out)
    for f in range(n_fired):
        j = fired_idx[f]
        # the spike-dependent part of eq. (18)'s update: S_i += w_ji (1 - gamma_psp psp_j)
        c = dpsp[j]
        row = W[j]
        if learn:
            gj = groups[j]
            for i in range(n):
                w = row[i]
                if i != j and plastic[gj, groups[i]]:
                    # outstar rule: dw_ji = eta (w_max psp_i(t) - w_ji); psp_j(t) = 1
                    dw = eta * (w_max * psp[i] - w)
                    w_new = _flush(w + dw, eps)
                    row[i] = w_new
                    S[i] += c * w + (w_new - w)
                else:
                    S[i] += c * w
        else:
            for i in range(n):
                S[i] += c * row[i]
    return n_fired


@njit(cache=True)
def run_dense(H_ext, h, psp, ref, fired, S, W, groups, plastic, learn, p, spikes_out):
    """``T = H_ext.shape[0]`` steps with dense presynaptic-major weights ``W`` (N x N)."""
    n = h.shape[0]
    dpsp = np.zeros(n)
    fired_idx = np.zeros(n, dtype=np.int64)
    for t in range(H_ext.shape[0]):
        _dense_step(H_ext[t], h, psp, ref, fired, S, W, groups, plastic, learn, p, spikes_out[t], dpsp, fired_idx)


@njit(cache=True)
def run_csr(H_ext, h, psp, ref, fired, S, indptr, indices, data, groups, plastic, learn, p, spikes_out):
    """``T`` steps with CSR presynaptic-major weights (row j = synapses out of neuron j)."""
    n = h.shape[0]
    dpsp = np.zeros(n)
    fired_idx = np.zeros(n, dtype=np.int64)
    eta = p[P_ETA]
    w_max = p[P_W_MAX]
    eps = p[P_FLUSH]
    for t in range(H_ext.shape[0]):
        n_fired = _neurons(H_ext[t], h, psp, ref, fired, S, dpsp, fired_idx, p, spikes_out[t])
        for f in range(n_fired):
            j = fired_idx[f]
            c = dpsp[j]
            if learn:
                gj = groups[j]
                for k in range(indptr[j], indptr[j + 1]):
                    i = indices[k]
                    w = data[k]
                    if plastic[gj, groups[i]]:
                        dw = eta * (w_max * psp[i] - w)
                        w_new = _flush(w + dw, eps)
                        data[k] = w_new
                        S[i] += c * w + (w_new - w)
                    else:
                        S[i] += c * w
            else:
                for k in range(indptr[j], indptr[j + 1]):
                    S[indices[k]] += c * data[k]
