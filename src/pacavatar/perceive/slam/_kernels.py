"""Numba kernels of the SLAM front end and back end (all ``cache=True``).

Grid convention shared by every kernel: a grid is a 2-D array indexed ``[iy, ix]``; cell
``(ix, iy)`` covers world ``[ox + ix * res, ox + (ix + 1) * res) x [oy + iy * res, ...)`` and its
value is sampled at the cell centre. Kernels take points already expressed in *cell units*
(``(x - ox) / res``), so a point at ``u`` lies in cell ``floor(u)``.
"""

# mypy: allow-untyped-defs
# (numba compiles each kernel for the argument types of its first call and ignores annotations;
# the typed interface mypy checks is the calling module's wrapper, strict like the rest of the layer.)

from __future__ import annotations

import math

import numba
import numpy as np

__all__ = [
    "ray_update",
    "splat_field",
    "correlative_search",
    "gauss_newton_refine",
    "max_pool_levels",
    "discretise_scan",
    "branch_and_bound_search",
    "branch_and_bound",
    "argsort_int64",
    "score_pose",
]


@numba.njit(cache=True)
def _clamp(v: float, lo: float, hi: float) -> float:
    return lo if v < lo else (hi if v > hi else v)


@numba.njit(cache=True)
def _update_cell(logodds, prob, stamp, ix, iy, delta, l_min, l_max, scan_id):
    l = _clamp(logodds[iy, ix] + delta, l_min, l_max)
    logodds[iy, ix] = l
    prob[iy, ix] = 1.0 / (1.0 + math.exp(-l))
    stamp[iy, ix] = scan_id


@numba.njit(cache=True)
def ray_update(logodds, prob, stamp, scan_id, ox_c, oy_c, ends_c, is_hit, l_free, l_occ, l_min, l_max):
    """Inverse sensor model update of a log-odds grid for one scan (Thrun et al., ch. 9.2).

    ``ox_c, oy_c``: sensor origin in cell units; ``ends_c``: (n, 2) ray end points in cell units;
    ``is_hit``: the end cell is an obstacle (False: a no-return ray, only its cells are free).
    Each cell is updated at most once per scan (``stamp``): hit cells first, so a neighbouring
    ray passing through an obstacle cell does not erase it in the same scan.
    """
    h, w = logodds.shape
    n = ends_c.shape[0]
    # Pass 1: l(m_hit) += l_occ.
    for k in range(n):
        if not is_hit[k]:
            continue
        ix = int(math.floor(ends_c[k, 0]))
        iy = int(math.floor(ends_c[k, 1]))
        if 0 <= ix < w and 0 <= iy < h and stamp[iy, ix] != scan_id:
            _update_cell(logodds, prob, stamp, ix, iy, l_occ, l_min, l_max, scan_id)
    # Pass 2: l(m_free) += l_free along each ray (Amanatides & Woo voxel traversal), end excluded.
    x0i = int(math.floor(ox_c))
    y0i = int(math.floor(oy_c))
    for k in range(n):
        ex = ends_c[k, 0]
        ey = ends_c[k, 1]
        x1i = int(math.floor(ex))
        y1i = int(math.floor(ey))
        dx = ex - ox_c
        dy = ey - oy_c
        ix = x0i
        iy = y0i
        step_x = 1 if dx > 0 else -1
        step_y = 1 if dy > 0 else -1
        inv_dx = 1.0 / abs(dx) if dx != 0.0 else 1e30
        inv_dy = 1.0 / abs(dy) if dy != 0.0 else 1e30
        t_max_x = ((ix + 1 - ox_c) if dx > 0 else (ox_c - ix)) * inv_dx
        t_max_y = ((iy + 1 - oy_c) if dy > 0 else (oy_c - iy)) * inv_dy
        n_steps = abs(x1i - x0i) + abs(y1i - y0i)
        for _ in range(n_steps):
            if 0 <= ix < w and 0 <= iy < h and stamp[iy, ix] != scan_id:
                _update_cell(logodds, prob, stamp, ix, iy, l_free, l_min, l_max, scan_id)
            if t_max_x < t_max_y:
                t_max_x += inv_dx
                ix += step_x
            else:
                t_max_y += inv_dy
                iy += step_y
        if not is_hit[k] and 0 <= ix < w and 0 <= iy < h and stamp[iy, ix] != scan_id:
            _update_cell(logodds, prob, stamp, ix, iy, l_free, l_min, l_max, scan_id)


@numba.njit(cache=True)
def splat_field(field, prob, ends_c, is_hit, sigma_cells, radius):
    """Likelihood field update (Thrun et al. 2005, sec. 6.4): around every hit cell that is now
    occupied (p > 0.5), ``field = max(field, p * exp(-d^2 / (2 sigma^2)))`` for cells within
    ``radius`` cells (``d`` in cells). The field only grows (a cell that later turns free keeps
    its value: a moving person leaves a faint trail in the active submap)."""
    h, w = field.shape
    inv = 0.5 / (sigma_cells * sigma_cells)
    side = 2 * radius + 1
    kern = np.empty((side, side))
    for dy in range(-radius, radius + 1):
        for dx in range(-radius, radius + 1):
            kern[dy + radius, dx + radius] = math.exp(-(dx * dx + dy * dy) * inv)
    for k in range(ends_c.shape[0]):
        if not is_hit[k]:
            continue
        ix = int(math.floor(ends_c[k, 0]))
        iy = int(math.floor(ends_c[k, 1]))
        if ix < 0 or iy < 0 or ix >= w or iy >= h:
            continue
        p = prob[iy, ix]
        if p <= 0.5:
            continue
        for dy in range(-radius, radius + 1):
            yy = iy + dy
            if yy < 0 or yy >= h:
                continue
            for dx in range(-radius, radius + 1):
                xx = ix + dx
                if xx < 0 or xx >= w:
                    continue
                v = p * kern[dy + radius, dx + radius]
                if v > field[yy, xx]:
                    field[yy, xx] = v


@numba.njit(cache=True)
def _lookup(grid, u, v):
    h, w = grid.shape
    ix = int(math.floor(u))
    iy = int(math.floor(v))
    if ix < 0 or iy < 0 or ix >= w or iy >= h:
        return 0.0
    return grid[iy, ix]


@numba.njit(cache=True)
def score_pose(prob, pts, x_c, y_c, theta):
    """Mean grid probability at the scan points ``pts`` (m, sensor frame; already divided by the
    resolution, i.e. cell units) placed at pose (``x_c``, ``y_c`` in cells, ``theta`` rad)."""
    c = math.cos(theta)
    s = math.sin(theta)
    acc = 0.0
    for k in range(pts.shape[0]):
        u = x_c + c * pts[k, 0] - s * pts[k, 1]
        v = y_c + s * pts[k, 0] + c * pts[k, 1]
        acc += _lookup(prob, u, v)
    return acc / max(pts.shape[0], 1)


@numba.njit(cache=True)
def correlative_search(prob, pts, x_c, y_c, theta, lin_cells, ang_step, n_ang, w_lin, w_ang):
    """Exhaustive correlative scan matching (Olson 2009, sec. III) at the grid resolution.

    Scores every integer cell offset in ``[-lin_cells, lin_cells]^2`` and every angle
    ``theta + j * ang_step`` for ``j`` in ``[-n_ang, n_ang]``; the score is the mean probability
    at the points times ``exp(-(w_lin * d_m^2 + w_ang * d_theta^2))``, a prior that keeps the
    estimate near the prediction in self-similar corridors. ``pts`` in cell units.
    Returns ``(dx_cells, dy_cells, dtheta_rad, score)``.
    """
    n = pts.shape[0]
    best = -1.0
    best_dx = 0
    best_dy = 0
    best_da = 0.0
    side = 2 * lin_cells + 1
    acc = np.empty((side, side))  # (zeroed at each angle below before any read)
    h, w = prob.shape
    for j in range(-n_ang, n_ang + 1):
        a = theta + j * ang_step
        c = math.cos(a)
        s = math.sin(a)
        for dy in range(side):
            for dx in range(side):
                acc[dy, dx] = 0.0
        for k in range(n):
            u = x_c + c * pts[k, 0] - s * pts[k, 1]
            v = y_c + s * pts[k, 0] + c * pts[k, 1]
            iu = int(math.floor(u))
            iv = int(math.floor(v))
            for dy in range(-lin_cells, lin_cells + 1):
                yy = iv + dy
                if yy < 0 or yy >= h:
                    continue
                for dx in range(-lin_cells, lin_cells + 1):
                    xx = iu + dx
                    if xx < 0 or xx >= w:
                        continue
                    acc[dy + lin_cells, dx + lin_cells] += prob[yy, xx]
        da = j * ang_step
        for dy in range(-lin_cells, lin_cells + 1):
            for dx in range(-lin_cells, lin_cells + 1):
                sc = acc[dy + lin_cells, dx + lin_cells] / max(n, 1)
                sc *= math.exp(-(w_lin * (dx * dx + dy * dy) + w_ang * da * da))
                if sc > best:
                    best = sc
                    best_dx = dx
                    best_dy = dy
                    best_da = da
    return best_dx, best_dy, best_da, best


@numba.njit(cache=True)
def _bilinear(grid, u, v):
    """Bilinear interpolation of cell-centre samples and its gradient (d/du, d/dv)
    (Kohlbrecher et al. 2011, Hector SLAM, eq. 4-6)."""
    h, w = grid.shape
    x = u - 0.5
    y = v - 0.5
    x0 = int(math.floor(x))
    y0 = int(math.floor(y))
    if x0 < 0 or y0 < 0 or x0 + 1 >= w or y0 + 1 >= h:
        return 0.0, 0.0, 0.0
    fx = x - x0
    fy = y - y0
    m00 = grid[y0, x0]
    m10 = grid[y0, x0 + 1]
    m01 = grid[y0 + 1, x0]
    m11 = grid[y0 + 1, x0 + 1]
    val = (1 - fy) * ((1 - fx) * m00 + fx * m10) + fy * ((1 - fx) * m01 + fx * m11)
    du = (1 - fy) * (m10 - m00) + fy * (m11 - m01)
    dv = (1 - fx) * (m01 - m00) + fx * (m11 - m10)
    return val, du, dv


@numba.njit(cache=True)
def _gn_cost(prob, pts, x_c, y_c, theta, tx_c, ty_c, t_theta, w_lin, w_ang):
    c = math.cos(theta)
    s = math.sin(theta)
    n = pts.shape[0]
    acc = 0.0
    for k in range(n):
        u = x_c + c * pts[k, 0] - s * pts[k, 1]
        v = y_c + s * pts[k, 0] + c * pts[k, 1]
        m, _, _ = _bilinear(prob, u, v)
        acc += (1.0 - m) * (1.0 - m)
    acc /= max(n, 1)
    return acc + w_lin * ((x_c - tx_c) ** 2 + (y_c - ty_c) ** 2) + w_ang * (theta - t_theta) ** 2


@numba.njit(cache=True)
def _solve3(A, b):
    """``A x = b`` for a 3 x 3 ``A`` by Gaussian elimination with partial pivoting (what LAPACK's
    ``dgesv`` does; ``np.linalg.solve`` inside a kernel costs ~6 s of compilation for this size)."""
    a00, a01, a02 = A[0, 0], A[0, 1], A[0, 2]
    a10, a11, a12 = A[1, 0], A[1, 1], A[1, 2]
    a20, a21, a22 = A[2, 0], A[2, 1], A[2, 2]
    b0, b1, b2 = b[0], b[1], b[2]
    # pivot of column 0
    if abs(a10) > abs(a00) and abs(a10) >= abs(a20):
        a00, a01, a02, b0, a10, a11, a12, b1 = a10, a11, a12, b1, a00, a01, a02, b0
    elif abs(a20) > abs(a00):
        a00, a01, a02, b0, a20, a21, a22, b2 = a20, a21, a22, b2, a00, a01, a02, b0
    m1 = a10 / a00
    m2 = a20 / a00
    a11 -= m1 * a01
    a12 -= m1 * a02
    b1 -= m1 * b0
    a21 -= m2 * a01
    a22 -= m2 * a02
    b2 -= m2 * b0
    # pivot of column 1
    if abs(a21) > abs(a11):
        a11, a12, b1, a21, a22, b2 = a21, a22, b2, a11, a12, b1
    m = a21 / a11
    a22 -= m * a12
    b2 -= m * b1
    x2 = b2 / a22
    x1 = (b1 - a12 * x2) / a11
    x0 = (b0 - a01 * x1 - a02 * x2) / a00
    return x0, x1, x2


@numba.njit(cache=True)
def gauss_newton_refine(prob, pts, x_c, y_c, theta, tx_c, ty_c, t_theta, iters, w_lin, w_ang):
    """Gauss-Newton refinement of a pose on the bilinearly interpolated probability grid.

    Minimises ``(1/n) sum_i (1 - M(S_i(xi)))^2`` (Hector SLAM, eq. 7-13, normalised by the number
    of points) plus ``w_lin * |t - t_target|^2 + w_ang * (theta - theta_target)^2`` (t in cells),
    a prior toward the predicted pose as in Cartographer's Ceres scan matcher. Starts at
    ``(x_c, y_c, theta)``; a step is kept only if it lowers the cost (Levenberg-Marquardt
    damping otherwise), so the result never scores worse than the start.
    Returns ``(x_c, y_c, theta, mean_M)``.
    """
    n = pts.shape[0]
    inv_n = 1.0 / max(n, 1)
    H = np.empty((3, 3))  # (H and g are zeroed at each iteration, A and step written before any read)
    A = np.empty((3, 3))
    g = np.empty(3)
    step = np.empty(3)
    lam = 1e-3
    cost = _gn_cost(prob, pts, x_c, y_c, theta, tx_c, ty_c, t_theta, w_lin, w_ang)
    for _ in range(iters):
        for i in range(3):
            g[i] = 0.0
            for j in range(3):
                H[i, j] = 0.0
        c = math.cos(theta)
        s = math.sin(theta)
        for k in range(n):
            px = pts[k, 0]
            py = pts[k, 1]
            u = x_c + c * px - s * py
            v = y_c + s * px + c * py
            m, du, dv = _bilinear(prob, u, v)
            # dS/dtheta = (-s px - c py, c px - s py)
            dth = du * (-s * px - c * py) + dv * (c * px - s * py)
            r = 1.0 - m
            J0 = du
            J1 = dv
            J2 = dth
            H[0, 0] += J0 * J0 * inv_n
            H[0, 1] += J0 * J1 * inv_n
            H[0, 2] += J0 * J2 * inv_n
            H[1, 1] += J1 * J1 * inv_n
            H[1, 2] += J1 * J2 * inv_n
            H[2, 2] += J2 * J2 * inv_n
            g[0] += J0 * r * inv_n
            g[1] += J1 * r * inv_n
            g[2] += J2 * r * inv_n
        H[1, 0] = H[0, 1]
        H[2, 0] = H[0, 2]
        H[2, 1] = H[1, 2]
        # Prior residuals sqrt(w) (xi - xi_target).
        H[0, 0] += w_lin
        H[1, 1] += w_lin
        H[2, 2] += w_ang
        g[0] -= w_lin * (x_c - tx_c)
        g[1] -= w_lin * (y_c - ty_c)
        g[2] -= w_ang * (theta - t_theta)
        improved = False
        for _try in range(6):
            for i in range(3):
                for j in range(3):
                    A[i, j] = H[i, j]
                A[i, i] = H[i, i] * (1.0 + lam) + 1e-12
            s0, s1, s2 = _solve3(A, g)
            step[0] = s0
            step[1] = s1
            step[2] = s2
            nx = x_c + s0
            ny = y_c + s1
            nt = theta + s2
            new_cost = _gn_cost(prob, pts, nx, ny, nt, tx_c, ty_c, t_theta, w_lin, w_ang)
            if new_cost < cost:
                x_c = nx
                y_c = ny
                theta = nt
                cost = new_cost
                lam = max(lam / 3.0, 1e-6)
                improved = True
                break
            lam *= 4.0
        if not improved or (abs(step[0]) + abs(step[1]) < 1e-3 and abs(step[2]) < 1e-5):
            break
    c = math.cos(theta)
    s = math.sin(theta)
    mean_m = 0.0
    for k in range(n):
        m, _, _ = _bilinear(prob, x_c + c * pts[k, 0] - s * pts[k, 1], y_c + s * pts[k, 0] + c * pts[k, 1])
        mean_m += m
    return x_c, y_c, theta, mean_m * inv_n


@numba.njit(cache=True)
def max_pool_levels(prob_u8, n_levels):
    """Precomputation grids of branch-and-bound scan matching (Hess et al. 2016, sec. V-B):
    level ``L`` holds at ``[iy, ix]`` the maximum of the ``2^L x 2^L`` window of the finest grid
    whose lower-left cell is ``(ix, iy)``; cells past the edge count as 0."""
    h, w = prob_u8.shape
    out = np.zeros((n_levels, h, w), dtype=np.uint8)
    for iy in range(h):  # (a loop, not ``out[0] = prob_u8``: numba's slice assignment costs seconds to compile)
        for ix in range(w):
            out[0, iy, ix] = prob_u8[iy, ix]
    for L in range(1, n_levels):
        half = 1 << (L - 1)
        prev = out[L - 1]
        cur = out[L]
        for iy in range(h):
            for ix in range(w):
                m = prev[iy, ix]
                if ix + half < w and prev[iy, ix + half] > m:
                    m = prev[iy, ix + half]
                if iy + half < h:
                    if prev[iy + half, ix] > m:
                        m = prev[iy + half, ix]
                    if ix + half < w and prev[iy + half, ix + half] > m:
                        m = prev[iy + half, ix + half]
                cur[iy, ix] = m
    return out


@numba.njit(cache=True, nogil=True)
def discretise_scan(pts, x_c, y_c, theta, ang_step, n_a, j0, offset):
    """Discretised scans, one per angle (Hess et al. 2016, eq. 14): (n_a, n, 2) int64 cells
    ``floor(u) - offset`` of the points ``pts`` (cell units) placed at ``(x_c, y_c)`` (cells),
    heading ``theta + (j - j0) * ang_step`` for ``j`` in ``0 .. n_a - 1``."""
    n = pts.shape[0]
    cells = np.empty((n_a, n, 2), dtype=np.int64)
    for j in range(n_a):
        a = theta + (j - j0) * ang_step
        c = math.cos(a)
        s = math.sin(a)
        for k in range(n):
            u = x_c + c * pts[k, 0] - s * pts[k, 1]
            v = y_c + s * pts[k, 0] + c * pts[k, 1]
            cells[j, k, 0] = int(math.floor(u)) - offset
            cells[j, k, 1] = int(math.floor(v)) - offset
    return cells


@numba.njit(cache=True, nogil=True)
def _level_score(lvl, cells, a, ox, oy):
    """Sum over the scan points of one pyramid level's cells under them (eq. 15); 0 off the grid."""
    h, w = lvl.shape
    acc = 0
    for k in range(cells.shape[1]):
        ix = cells[a, k, 0] + ox
        iy = cells[a, k, 1] + oy
        if 0 <= ix < w and 0 <= iy < h:
            acc += lvl[iy, ix]
    return acc


_SMALL_SORT = 15  # under this many items a partition is insertion-sorted (as numba's quicksort)
_SORT_STACK = 100


@numba.njit(cache=True, nogil=True)
def argsort_int64(a):
    """``np.argsort(a)`` of a 1-D int64 array, the same permutation as numba's (ties included):
    numba's quicksort (median-of-three pivot, insertion sort under 15 items, the larger part kept
    on a stack) written out in one function of plain loops. ``np.argsort`` compiles numba's generic
    sort (~10 jitted helpers and a list of tuples, ~1.5 s of CPU on a fresh cache); this ~0.3 s."""
    n = a.shape[0]
    r = np.empty(n, dtype=np.int64)
    for i in range(n):
        r[i] = i
    if n < 2:
        return r
    st_lo = np.empty(_SORT_STACK, dtype=np.int64)
    st_hi = np.empty(_SORT_STACK, dtype=np.int64)
    st_lo[0] = 0
    st_hi[0] = n - 1
    ns = 1
    while ns > 0:
        ns -= 1
        low = st_lo[ns]
        high = st_hi[ns]
        while high - low >= _SMALL_SORT:
            # partition r[low..high] (numba.misc.quicksort.partition)
            mid = (low + high) >> 1
            if a[r[mid]] < a[r[low]]:
                t = r[low]
                r[low] = r[mid]
                r[mid] = t
            if a[r[high]] < a[r[mid]]:
                t = r[high]
                r[high] = r[mid]
                r[mid] = t
            if a[r[mid]] < a[r[low]]:
                t = r[low]
                r[low] = r[mid]
                r[mid] = t
            pivot = a[r[mid]]
            t = r[high]
            r[high] = r[mid]
            r[mid] = t
            i = low
            j = high - 1
            while True:
                while i < high and a[r[i]] < pivot:
                    i += 1
                while j >= low and pivot < a[r[j]]:
                    j -= 1
                if i >= j:
                    break
                t = r[i]
                r[i] = r[j]
                r[j] = t
                i += 1
                j -= 1
            t = r[i]
            r[i] = r[high]
            r[high] = t
            if high - i > i - low:  # keep the larger part on the stack
                if high > i:
                    st_lo[ns] = i + 1
                    st_hi[ns] = high
                    ns += 1
                high = i - 1
            else:
                if i > low:
                    st_lo[ns] = low
                    st_hi[ns] = i - 1
                    ns += 1
                low = i + 1
        for i in range(low + 1, high + 1):  # insertion sort of r[low..high]
            k = r[i]
            v = a[k]
            j = i
            while j > low and v < a[r[j - 1]]:
                r[j] = r[j - 1]
                j -= 1
            r[j] = k
    return r


@numba.njit(cache=True, nogil=True)  # the live robot relocalises on a thread beside its loop
def branch_and_bound_search(levels, cells, pad, w, h, min_sum, ex_tx, ex_ty, ex_j, ex_r2, ex_dj):
    """Branch-and-bound search over (heading, cell) candidates (Hess et al. 2016, Algorithm 3, DFS),
    shared by the windowed matcher (:func:`branch_and_bound`) and the global relocalisation
    (``relocalise.GlobalLocaliser``).

    ``levels``: (L, H, W) uint8 max-pyramid (:func:`max_pool_levels`) of a grid padded by ``pad``
    cells on its low sides; candidates are cells ``0 <= tx < w``, ``0 <= ty < h`` and every heading
    of ``cells``, the (n_a, n, 2) int64 scan from :func:`discretise_scan`. A candidate block's
    bound at level ``L`` is the sum of the level-``L`` maxima under its points, an upper bound of
    every leaf below it; depth-first from the top level, best child first, pruning what does not
    beat the best leaf so far (initially ``min_sum``, a sum over points of 0..255 each). Leaves
    within ``ex_r2`` (cells^2) of ``(ex_tx, ex_ty)`` and within ``ex_dj`` heading indices of
    ``ex_j`` (cyclic) are skipped (``ex_r2 < 0``: no exclusion). Returns ``(j, tx, ty, sum)``,
    ``sum = -1`` if no leaf scores more than ``min_sum``.
    """
    n_levels = levels.shape[0]
    n_a = cells.shape[0]
    top = n_levels - 1
    s_top = 1 << top
    nbx = (w + s_top - 1) // s_top
    nby = (h + s_top - 1) // s_top
    # top-level candidates, pushed in ascending order so that the best is on top of the stack
    m = n_a * nbx * nby
    sc = np.empty(m, dtype=np.int64)
    ca = np.empty(m, dtype=np.int64)
    cx = np.empty(m, dtype=np.int64)
    cy = np.empty(m, dtype=np.int64)
    q = 0
    for j in range(n_a):
        for by in range(nby):
            for bx in range(nbx):
                sc[q] = _level_score(levels[top], cells, j, bx * s_top + pad, by * s_top + pad)
                ca[q] = j
                cx[q] = bx * s_top
                cy[q] = by * s_top
                q += 1
    order = argsort_int64(sc)
    # stack of candidates (level, heading, tx, ty, bound): each expansion pops one and pushes <= 4
    cap = m + 4 * n_levels + 16
    st_l = np.empty(cap, dtype=np.int64)
    st_a = np.empty(cap, dtype=np.int64)
    st_x = np.empty(cap, dtype=np.int64)
    st_y = np.empty(cap, dtype=np.int64)
    st_s = np.empty(cap, dtype=np.int64)
    sp = 0
    for i in range(m):
        o = order[i]
        if sc[o] > min_sum:
            st_l[sp] = top
            st_a[sp] = ca[o]
            st_x[sp] = cx[o]
            st_y[sp] = cy[o]
            st_s[sp] = sc[o]
            sp += 1
    best = min_sum
    best_j = -1
    best_x = 0
    best_y = 0
    csc = np.empty(4, dtype=np.int64)
    cxx = np.empty(4, dtype=np.int64)
    cyy = np.empty(4, dtype=np.int64)
    while sp > 0:
        sp -= 1
        L = st_l[sp]
        j = st_a[sp]
        bx = st_x[sp]
        by = st_y[sp]
        if st_s[sp] <= best:
            continue
        if L == 0:
            if ex_r2 >= 0:
                dj = abs(j - ex_j)
                dj = min(dj, n_a - dj)
                if dj <= ex_dj and (bx - ex_tx) ** 2 + (by - ex_ty) ** 2 <= ex_r2:
                    continue
            best = st_s[sp]
            best_j = j
            best_x = bx
            best_y = by
            continue
        half = 1 << (L - 1)
        nc = 0
        for oy in range(2):
            for ox in range(2):
                xx = bx + ox * half
                yy = by + oy * half
                if xx >= w or yy >= h:
                    continue
                csc[nc] = _level_score(levels[L - 1], cells, j, xx + pad, yy + pad)
                cxx[nc] = xx
                cyy[nc] = yy
                nc += 1
        for i1 in range(1, nc):  # ascending insertion sort of <= 4 children
            k1 = i1
            while k1 > 0 and csc[k1 - 1] > csc[k1]:
                t = csc[k1 - 1]
                csc[k1 - 1] = csc[k1]
                csc[k1] = t
                t = cxx[k1 - 1]
                cxx[k1 - 1] = cxx[k1]
                cxx[k1] = t
                t = cyy[k1 - 1]
                cyy[k1 - 1] = cyy[k1]
                cyy[k1] = t
                k1 -= 1
        for i1 in range(nc):
            if csc[i1] > best:
                st_l[sp] = L - 1
                st_a[sp] = j
                st_x[sp] = cxx[i1]
                st_y[sp] = cyy[i1]
                st_s[sp] = csc[i1]
                sp += 1
    if best_j < 0:
        return 0, 0, 0, -1
    return best_j, best_x, best_y, best


@numba.njit(cache=True)
def branch_and_bound(levels, pts, x_c, y_c, theta, lin_cells, ang_step, n_ang, min_score_u8):
    """Branch-and-bound correlative scan matching (Hess et al. 2016, Algorithm 3, DFS) in a window.

    ``levels`` from :func:`max_pool_levels` (uint8 probabilities); ``pts`` in cell units;
    search window: offsets ``[-lin_cells, lin_cells]^2`` cells around ``(x_c, y_c)`` and angles
    ``theta + j * ang_step``, ``|j| <= n_ang`` (:func:`branch_and_bound_search` on the scan
    discretised relative to the window's lower-left corner). Returns
    ``(dx_cells, dy_cells, dtheta_rad, mean score 0..1)``; score -1 when nothing beats
    ``min_score_u8`` (mean, 0..255).
    """
    n = pts.shape[0]
    side = 2 * lin_cells + 1
    cells = discretise_scan(pts, x_c, y_c, theta, ang_step, 2 * n_ang + 1, n_ang, lin_cells)
    # int64 arguments (not the literals 0 and -1): the search compiles once for this caller and for
    # relocalise.GlobalLocaliser (which passes Python ints), instead of ~3 s of CPU for each
    zero = np.int64(0)
    j, bx, by, best = branch_and_bound_search(
        levels, cells, zero, side, side, min_score_u8 * n, zero, zero, zero, np.int64(-1), zero
    )
    if best < 0:
        return 0, 0, 0.0, -1.0
    return bx - lin_cells, by - lin_cells, (j - n_ang) * ang_step, best / (255.0 * n)
