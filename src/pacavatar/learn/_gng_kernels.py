"""Numba kernels of the growing neural gas (see ``gng.py`` for the algorithm and its options).

The whole state of a network lives in three flat buffers so that one call crosses the
Python/numba boundary with four arguments only (the per-sample path is dominated by that
crossing: ~0.35 us for 4 array arguments against ~0.9 us for 13, measured with numba 0.68):

``F`` (float64)
    ``[F_HEADER]`` scalars and parameters, then ``posT`` (d x M, reference vectors stored
    dimension-major so the distance loop runs over contiguous memory), ``err`` (M), ``util`` (M),
    ``dist`` (M, scratch).
``G`` (int32)
    ``age`` (M x M, -1 = no edge; symmetric), ``nbr`` (M x M, the first ``deg[i]`` entries of row
    ``i`` are the neighbours of unit ``i``), ``deg`` (M).
``I`` (int64)
    ``[I_HEADER]`` counters and integer parameters, then ``ids`` (M, stable node id of the unit in
    each slot, -1 = free slot) and ``events`` (EVENT_CAP x 2: kind, node id).

M is ``max_nodes``. Free slots keep +inf reference vectors, so the winner search needs no test
for liveness: their distance is +inf.

Edges are kept both as the dense age matrix (O(1) "is there an edge", O(1) age update) and as
adjacency lists (the neighbour loops of steps 5-7 visit ``deg`` entries instead of a row of M).

Errors and utilities are stored divided by a global scale factor that carries the decay of
equation (14): decaying every unit each step is then a single multiplication of the scale
(exact up to rounding), instead of an O(M) loop per sample.

Compile time (a fresh clone compiles these before its first session learns): numba compiles a
helper once per distinct argument types, and a unit index read from ``nbr`` (int32), a constant
(``Literal[int]``) or a ``-1`` start value each gave a helper another specialisation (21
compilations, 7.7 s of CPU for ``fit_batch``). Indices passed to helpers are therefore int64
(``np.int64(...)``, same values): 11 compilations, 4.1 s (``python -m pacavatar.jit --verbose``).
"""

# mypy: allow-untyped-defs
# (numba compiles each kernel for the argument types of its first call and ignores annotations;
# the typed interface mypy checks is the calling module's wrapper, strict like the rest of the layer.)

from __future__ import annotations

import numpy as np
from numba import njit

# --- F header -------------------------------------------------------------------------------
F_ERR_SCALE = 0  # true error = stored error * F[F_ERR_SCALE]
F_UTIL_SCALE = 1  # true utility = stored utility * F[F_UTIL_SCALE]
F_ETA1 = 2  # eq. (7) learning rate of the winner
F_ETA2 = 3  # eq. (8) learning rate of the winner's neighbours
F_ALPHA = 4  # eqs. (11)-(12) error decrease on insertion (the paper's gamma)
F_BETA = 5  # eq. (14) global error decay per step
F_ERR_THRESHOLD = 6  # step 8 insertion threshold on the winner's error (+inf = off)
F_UTILITY_K = 7  # GNG-U removal ratio E_max / U_min > k (+inf = off)
F_HEADER = 8

# --- I header -------------------------------------------------------------------------------
I_DIM = 0
I_MAX_NODES = 1
I_STEP = 2  # samples processed so far
I_NEXT_ID = 3
I_N_ALIVE = 4
I_HI = 5  # 1 + highest used slot
I_N_EVENTS = 6
I_EVENT_CAP = 7
I_A_MAX = 8
I_LAMBDA = 9  # insertion every LAMBDA samples (0 = off)
I_FLAGS = 10
I_STOP = 11  # why the last call stopped early: 0 none, 1 event buffer full, 2 non-finite sample
I_HEADER = 12

FLAG_SQUARED_ERROR = 1  # error variable accumulates d^2 (Fritzke) instead of d (paper eq. 6)
FLAG_PAPER_ORDER = 2  # steps in the paper's order (connect before ageing) instead of Fritzke's
FLAG_PRINTED_NEIGHBOUR_RULE = 4  # eq. (8) as printed: eta2 * (v - r_s1)
FLAG_NEW_ERROR_MEAN = 8  # eq. (13): E_n = (E_l + E_m) / 2 instead of Fritzke's E_n = E_l
FLAG_UTILITY = 16  # GNG-U (Fritzke 1997)

EVENT_INSERT = 0
EVENT_REMOVE = 1

STOP_NONE = 0
STOP_EVENTS_FULL = 1
STOP_NONFINITE = 2

_RESCALE_BELOW = 1e-100  # renormalise stored errors before the scale factor underflows


def layout(dim: int, max_nodes: int) -> tuple[int, int, int]:
    """Sizes of the F, G and I buffers for ``dim``-dimensional units and ``max_nodes`` slots."""
    m = max_nodes
    n_f = F_HEADER + dim * m + 3 * m
    n_g = 2 * m * m + m
    n_i = I_HEADER + m + 2 * event_capacity(max_nodes)
    return n_f, n_g, n_i


def event_capacity(max_nodes: int) -> int:
    """Events the kernel may buffer before handing back to Python."""
    return 4 * max_nodes + 64


@njit(cache=True, inline="always")
def _views(F, G, I):
    d = I[I_DIM]
    m = I[I_MAX_NODES]
    o = F_HEADER
    posT = F[o : o + d * m].reshape((d, m))
    o += d * m
    err = F[o : o + m]
    o += m
    util = F[o : o + m]
    o += m
    dist = F[o : o + m]
    age = G[0 : m * m].reshape((m, m))
    nbr = G[m * m : 2 * m * m].reshape((m, m))
    deg = G[2 * m * m : 2 * m * m + m]
    ids = I[I_HEADER : I_HEADER + m]
    cap = I[I_EVENT_CAP]
    events = I[I_HEADER + m : I_HEADER + m + 2 * cap].reshape((cap, 2))
    return posT, err, util, dist, age, nbr, deg, ids, events


@njit(cache=True)
def _log_event(I, events, kind, node_id):
    n = I[I_N_EVENTS]
    events[n, 0] = kind
    events[n, 1] = node_id
    I[I_N_EVENTS] = n + 1


@njit(cache=True)
def _add_edge(age, nbr, deg, a, b):
    """Step 3 / eq. (5): create the edge a-b if absent; its age becomes zero."""
    if age[a, b] < 0:
        nbr[a, deg[a]] = b
        deg[a] += 1
        nbr[b, deg[b]] = a
        deg[b] += 1
    age[a, b] = 0
    age[b, a] = 0


@njit(cache=True)
def _drop_from_list(nbr, deg, a, b):
    for k in range(deg[a]):
        if nbr[a, k] == b:
            deg[a] -= 1
            nbr[a, k] = nbr[a, deg[a]]
            return


@njit(cache=True)
def _remove_edge(age, nbr, deg, a, b):
    if age[a, b] >= 0:
        _drop_from_list(nbr, deg, a, b)
        _drop_from_list(nbr, deg, b, a)
        age[a, b] = -1
        age[b, a] = -1


@njit(cache=True)
def _free_slot(I, posT, err, util, ids, events, u):
    """Remove unit ``u`` (which has no edges left) and log the event."""
    _log_event(I, events, np.int64(EVENT_REMOVE), ids[u])
    ids[u] = -1
    for k in range(posT.shape[0]):
        posT[k, u] = np.inf
    err[u] = 0.0
    util[u] = 0.0
    I[I_N_ALIVE] -= 1
    hi = I[I_HI]
    while hi > 0 and ids[hi - 1] < 0:
        hi -= 1
    I[I_HI] = hi


@njit(cache=True)
def _remove_unit(I, posT, err, util, age, nbr, deg, ids, events, u):
    """GNG-U: remove unit ``u`` with its edges, then the units this leaves isolated (step 7)."""
    former = nbr[u, : deg[u]].copy()
    for v in former:
        _remove_edge(age, nbr, deg, u, np.int64(v))
    _free_slot(I, posT, err, util, ids, events, u)
    for v in former:
        if deg[v] == 0 and I[I_N_ALIVE] > 2:
            _free_slot(I, posT, err, util, ids, events, np.int64(v))


@njit(cache=True)
def _insert(F, I, posT, err, util, age, nbr, deg, ids, events, l):
    """Step 8: insert a unit between ``l`` and its neighbour of largest error (eqs. 10-13)."""
    m = I[I_MAX_NODES]
    if I[I_N_ALIVE] >= m or deg[l] == 0:
        return
    # 8.i: the neighbour m_ of l with the maximum accumulated error
    m_ = np.int64(nbr[l, 0])
    for k in range(1, deg[l]):
        j = np.int64(nbr[l, k])
        if err[j] > err[m_]:
            m_ = j
    # 8.ii: a new unit n in the first free slot, r_n = (r_l + r_m) / 2 (eq. 10)
    n = 0
    while ids[n] >= 0:
        n += 1
    for k in range(posT.shape[0]):
        posT[k, n] = 0.5 * (posT[k, l] + posT[k, m_])
    ids[n] = I[I_NEXT_ID]
    I[I_NEXT_ID] += 1
    I[I_N_ALIVE] += 1
    if n + 1 > I[I_HI]:
        I[I_HI] = n + 1
    # 8.iii: edges n-l and n-m replace the edge l-m
    _remove_edge(age, nbr, deg, l, m_)
    _add_edge(age, nbr, deg, n, l)
    _add_edge(age, nbr, deg, n, m_)
    # 8.iv: E_l <- alpha E_l, E_m <- alpha E_m (eqs. 11-12); the stored scale cancels out
    alpha = F[F_ALPHA]
    err[l] *= alpha
    err[m_] *= alpha
    # 8.v: E_n = (E_l + E_m) / 2 (eq. 13), or Fritzke's E_n = E_l
    if I[I_FLAGS] & FLAG_NEW_ERROR_MEAN:
        err[n] = 0.5 * (err[l] + err[m_])
    else:
        err[n] = err[l]
    # GNG-U: the new unit's utility is interpolated like its position
    util[n] = 0.5 * (util[l] + util[m_])
    _log_event(I, events, np.int64(EVENT_INSERT), ids[n])


@njit(cache=True)
def _utility_removal(F, I, posT, err, util, age, nbr, deg, ids, events):
    """GNG-U (Fritzke 1997): remove the unit of least utility if E_max / U_min > k."""
    if I[I_N_ALIVE] <= 2:
        return
    hi = I[I_HI]
    q = np.int64(-1)
    u_min = np.int64(-1)
    for i in range(hi):
        if ids[i] < 0:
            continue
        if q < 0 or err[i] > err[q]:
            q = np.int64(i)
        if u_min < 0 or util[i] < util[u_min]:
            u_min = np.int64(i)
    e_max = err[q] * F[F_ERR_SCALE]
    u_val = util[u_min] * F[F_UTIL_SCALE]
    if e_max > F[F_UTILITY_K] * u_val:
        _remove_unit(I, posT, err, util, age, nbr, deg, ids, events, u_min)


@njit(cache=True, inline="always")
def _keep_two_best(di, i, b1, b2, s1, s2):
    """Insert distance ``di`` of slot ``i`` into the two best (b1 <= b2, slots s1, s2)."""
    if di < b2:
        if di < b1:
            return di, b1, i, s1
        return b1, di, s1, i
    return b1, b2, s1, s2


@njit(cache=True)
def fit_batch(X, F, G, I, gng_u=None):
    """Steps 1-9 for each row of ``X`` (n x d) in order; returns how many rows were processed.

    Stops early (``I[I_STOP]`` says why) when the event buffer could overflow on the next
    sample, or at a non-finite sample (which is not processed). Parameters and the decay scale
    are held in locals for the loop and written back at the end.

    ``gng_u``: ``True`` when ``FLAG_UTILITY`` is set (GNG-U). Omitted (None), numba prunes the
    GNG-U removal at compile time (``if gng_u is not None``), so a plain GNG's kernel does not
    compile ``_utility_removal`` (~0.8 s of CPU on a fresh cache); FLAG_UTILITY without it raises.
    """
    posT, err, util, dist, age, nbr, deg, ids, events = _views(F, G, I)
    d = posT.shape[0]
    flags = I[I_FLAGS]
    squared = (flags & FLAG_SQUARED_ERROR) != 0
    paper_order = (flags & FLAG_PAPER_ORDER) != 0
    printed = (flags & FLAG_PRINTED_NEIGHBOUR_RULE) != 0
    utility = (flags & FLAG_UTILITY) != 0
    if gng_u is None and utility:
        raise ValueError("fit_batch: FLAG_UTILITY (GNG-U) needs gng_u=True")
    eta1 = F[F_ETA1]
    eta2 = F[F_ETA2]
    threshold = F[F_ERR_THRESHOLD]
    decay = 1.0 - F[F_BETA]
    inv_decay = 1.0 / decay
    a_max = I[I_A_MAX]
    lam = I[I_LAMBDA]
    cap = I[I_EVENT_CAP]
    reserve = 2 * I[I_MAX_NODES] + 4  # most events one sample can cause
    scale = F[F_ERR_SCALE]  # true error = stored error * scale (eq. 14 carried here)
    inv_scale = 1.0 / scale
    step = I[I_STEP]
    countdown = lam - step % lam if lam > 0 else -1  # samples until the next lambda insertion
    I[I_STOP] = STOP_NONE
    n_done = X.shape[0]
    for s in range(X.shape[0]):
        if I[I_N_EVENTS] + reserve > cap:
            I[I_STOP] = STOP_EVENTS_FULL
            n_done = s
            break
        x = X[s]
        finite = True
        for k in range(d):
            finite = finite and np.isfinite(x[k])
        if not finite:
            I[I_STOP] = STOP_NONFINITE
            n_done = s
            break
        hi = I[I_HI]
        # Step 2: squared distances d_i^2 = ||v - r_i||^2 (eq. 4); free slots give +inf.
        # (dimension-major, two dimensions per pass: each pass streams dist once)
        row = posT[0]
        x0 = x[0]
        for i in range(hi):
            t = row[i] - x0
            dist[i] = t * t
        k = 1
        while k + 1 < d:
            xa = x[k]
            xb = x[k + 1]
            ra = posT[k]
            rb = posT[k + 1]
            for i in range(hi):
                ta = ra[i] - xa
                tb = rb[i] - xb
                dist[i] += ta * ta + tb * tb
            k += 2
        if k < d:
            xk = x[k]
            row = posT[k]
            for i in range(hi):
                t = row[i] - xk
                dist[i] += t * t
        # eqs. (2)-(3): winner s1 and second winner s2 (blocks of 8 skipped when none can
        # beat the current second best)
        s1 = np.int64(-1)
        s2 = np.int64(-1)
        b1 = np.inf
        b2 = np.inf
        i = 0
        while i + 8 <= hi:
            m = min(
                min(min(dist[i], dist[i + 1]), min(dist[i + 2], dist[i + 3])),
                min(min(dist[i + 4], dist[i + 5]), min(dist[i + 6], dist[i + 7])),
            )
            if m < b2:
                for j in range(i, i + 8):
                    b1, b2, s1, s2 = _keep_two_best(dist[j], j, b1, b2, s1, s2)
            i += 8
        while i < hi:
            b1, b2, s1, s2 = _keep_two_best(dist[i], i, b1, b2, s1, s2)
            i += 1
        if squared:
            e1 = b1
            e2 = b2
        else:
            e1 = np.sqrt(b1)
            e2 = np.sqrt(b2)
        if paper_order:
            # Paper step 3: connect s1-s2 with age zero (eq. 5) before adapting
            _add_edge(age, nbr, deg, s1, s2)
        else:
            # Fritzke step 3: increment the age of all edges emanating from s1 (paper eq. 9)
            for kk in range(deg[s1]):
                j = nbr[s1, kk]
                age[s1, j] += 1
                age[j, s1] += 1
        # Step 4: E_s1 <- E_s1 + d_s1 (eq. 6), squared or plain distance
        err[s1] += e1 * inv_scale
        if utility:
            # GNG-U: U_s1 <- U_s1 + (E(s2) - E(s1)), the error saved by having s1
            util[s1] += (e2 - e1) * inv_scale
        # Step 5: move s1 by eta1 (eq. 7) and its neighbours by eta2 (eq. 8)
        for k in range(d):
            xk = x[k]
            delta_s1 = xk - posT[k, s1]
            posT[k, s1] += eta1 * delta_s1
            if printed:
                for kk in range(deg[s1]):
                    # eq. (8) as printed, eta2 * (v - r_s1): kept only to reproduce the text
                    posT[k, nbr[s1, kk]] += eta2 * delta_s1
            else:
                for kk in range(deg[s1]):
                    # Fritzke's rule eta2 * (v - r_j); the paper's (v - r_s1) is a typo
                    j = nbr[s1, kk]
                    posT[k, j] += eta2 * (xk - posT[k, j])
        if paper_order:
            # Paper step 6: increment the age of all edges emanating from s1 (eq. 9)
            for kk in range(deg[s1]):
                j = nbr[s1, kk]
                age[s1, j] += 1
                age[j, s1] += 1
        else:
            # Fritzke step 6: connect s1-s2 with age zero (eq. 5)
            _add_edge(age, nbr, deg, s1, s2)
        # Step 7: remove edges of s1 older than a_max, and the units this leaves isolated
        for kk in range(deg[s1] - 1, -1, -1):
            old = np.int64(nbr[s1, kk])
            if age[s1, old] > a_max:
                _remove_edge(age, nbr, deg, s1, old)
                if deg[old] == 0 and I[I_N_ALIVE] > 2:
                    _free_slot(I, posT, err, util, ids, events, old)
        # Step 8: insertion, every lambda samples (at the unit q of largest error, Fritzke) or
        # when the winner's error passes the threshold (at l = s1, the paper's step 8)
        step += 1
        countdown -= 1
        if countdown == 0:
            countdown = lam
            F[F_ERR_SCALE] = scale
            F[F_UTIL_SCALE] = scale
            if gng_u is not None and utility:  # (pruned at compile time when gng_u is None)
                _utility_removal(F, I, posT, err, util, age, nbr, deg, ids, events)
            q = np.int64(-1)
            for i in range(I[I_HI]):
                if ids[i] >= 0 and (q < 0 or err[i] > err[q]):
                    q = np.int64(i)
            _insert(F, I, posT, err, util, age, nbr, deg, ids, events, q)
        elif ids[s1] >= 0 and err[s1] * scale > threshold:
            F[F_ERR_SCALE] = scale
            F[F_UTIL_SCALE] = scale
            if gng_u is not None and utility:  # (pruned at compile time when gng_u is None)
                _utility_removal(F, I, posT, err, util, age, nbr, deg, ids, events)
            if ids[s1] >= 0:
                _insert(F, I, posT, err, util, age, nbr, deg, ids, events, s1)
        # Step 9: E_i <- E_i - beta E_i for all units (eq. 14), carried by the scale factor
        scale *= decay
        inv_scale *= inv_decay
        if scale < _RESCALE_BELOW:
            for i in range(err.shape[0]):
                err[i] *= scale
                util[i] *= scale
            scale = 1.0
            inv_scale = 1.0
    F[F_ERR_SCALE] = scale
    F[F_UTIL_SCALE] = scale  # utilities decay with the same beta
    I[I_STEP] = step
    return n_done


@njit(cache=True)
def fit_one(x, F, G, I, gng_u=None):
    """Process one sample ``x`` (d,). Returns 1 if processed, 0 if not (see ``I[I_STOP]``)."""
    return fit_batch(x.reshape((1, x.shape[0])), F, G, I, gng_u)


@njit(cache=True)
def nearest_two(X, F, G, I, out_idx, out_d2):
    """Slots of the two nearest units to each row of X, with squared distances."""
    posT, err, util, dist, age, nbr, deg, ids, events = _views(F, G, I)
    hi = I[I_HI]
    d = posT.shape[0]
    for s in range(X.shape[0]):
        b1 = np.inf
        b2 = np.inf
        s1 = -1
        s2 = -1
        for i in range(hi):
            di = 0.0
            for k in range(d):
                t = posT[k, i] - X[s, k]
                di += t * t
            if di < b2:
                if di < b1:
                    b2 = b1
                    s2 = s1
                    b1 = di
                    s1 = i
                else:
                    b2 = di
                    s2 = i
        out_idx[s, 0] = s1
        out_idx[s, 1] = s2
        out_d2[s, 0] = b1
        out_d2[s, 1] = b2
