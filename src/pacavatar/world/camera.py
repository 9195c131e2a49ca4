"""First-person camera renderer (numba), exactly consistent with ``perceive.camera_model``.

Per frame:

1. The pixel rays are fixed to the robot, so everything per pixel that depends only on the camera
   model is precomputed once: the floor point each pixel sees (robot frame), its horizontal
   distance from the camera, the ray's azimuth (as an index into a table of azimuths), its slope
   (height change per metre of horizontal travel) and its footprint on the floor (for
   anti-aliasing).
2. Walls and obstacles: one ray is cast per table azimuth (``2 W`` of them spanning the image)
   from the camera's floor position; a pixel whose floor point lies beyond the first wall along
   its azimuth sees the wall at height ``z = h + d * slope``, shaded by the incidence angle,
   distance and a darkening near the floor. (A hit lower than the ray, i.e. ``z`` above the
   obstacle's height, shows the far wall colour: there is no second hit.)
3. The floor: a procedural texture in world coordinates (wooden boards, tiles or plain) so
   motion is visible, the red line from a precomputed 1-cm distance field to its polyline
   (bilinear) with an anti-aliased edge (coverage over the pixel's floor footprint), cliff spots
   dark, and light falling off softly with distance; a 5-cm coarse grid flags the cells near the
   line, so only those pixels read the fine field (speed: it avoids cache misses). Each row's
   world points and floor tones are computed first, in a branch-free loop of their own (the
   boards' gaps and the grout are too frequent for a branch).
4. Vignetting (radial gain) and seeded sensor noise: a counter-based hash of the pixel index and
   a per-frame seed drawn from the world's camera Generator gives two uniforms per pixel, whose
   sum is scaled to ``noise_sigma_dn`` grey levels; this last pass (noise, clamp, round to
   uint8) is branch-free so the compiler vectorises it.

A floor point rendered at pixel ``(u, v)`` is exactly the point ``CameraModel.pixel_to_ground``
gives for the pixel centre, so ``ground_to_pixel`` tells where anything on the floor appears.
"""

from __future__ import annotations

import math
import os
import queue
import threading
from collections.abc import Callable
from typing import Any

import numpy as np
from numba import njit

from pacavatar.perceive.camera_model import CameraModel
from pacavatar.world.geometry import cast_rays, distance_field_to_polyline
from pacavatar.world.scenario import Scenario

__all__ = ["CameraRenderer"]

FIELD_RESOLUTION_M = 0.01
FIELD_BAND_M = 0.12
COARSE_FACTOR = 5
COARSE_RESOLUTION_M = FIELD_RESOLUTION_M * COARSE_FACTOR
NEAR_LINE_M = 0.055
"""Coarse cells whose fine-cell centres come this close to the line's centre get the fine
lookup: any point of the cell is then within this + 0.7 cm (half a fine cell's diagonal), and a
pixel is tinted only within half the tape width (2.5 cm) + half its footprint (<= 1.5 cm at the
top of the image) of the centre."""
TEXTURE_CODES = {"plain": 0, "boards": 1, "tiles": 2}
RENDER_SPLIT = 0.5  # the fraction of the rows (from the top) the calling thread renders


@njit(cache=True, fastmath=True)
def _hash01(a, b, seed):
    """A deterministic pseudo-random value in [0, 1) for integer lattice cell (a, b)."""
    h = (a * 73856093) ^ (b * 19349663) ^ (seed * 83492791)
    h = (h ^ (h >> 13)) * 1274126177
    return ((h >> 16) & 0xFFFF) * (1.0 / 65536.0)


@njit(cache=True, fastmath=True)
def _floor_tone(wx, wy, texture, tone_tab):
    """Brightness factor of the floor texture at world point (wx, wy) (metres; the room is at
    x, y > -100 m, which lets ``int()`` stand for ``floor()``); ``tone_tab`` (64, 64) holds the
    seeded brightness of each board / tile."""
    if texture == 1:  # boards 0.14 m wide running along x, 1.1 m long, staggered per row
        fy = wy * (1.0 / 0.14) + 1000.0
        row = int(fy)
        ry = fy - row
        off = row * 0.618034  # golden-ratio stagger of the board ends
        off = (off - int(off)) * 1.1
        fx = (wx + off) * (1.0 / 1.1) + 1000.0
        col = int(fx)
        rx = fx - col
        tone = tone_tab[row & 63, col & 63] * (0.94 + 0.08 * rx)  # each board a little lighter towards one end
        return 0.5 if (ry < 0.035) | (rx < 0.006) else tone  # 0.5: the gap between boards (branch-free)
    if texture == 2:  # 0.3 m tiles with grout
        fx = wx * (1.0 / 0.3) + 1000.0
        fy = wy * (1.0 / 0.3) + 1000.0
        ix = int(fx)
        iy = int(fy)
        tone = 0.9 + 0.5 * (tone_tab[iy & 63, ix & 63] - 0.82)
        return 0.6 if (fx - ix < 0.03) | (fy - iy < 0.03) else tone
    return 1.0


@njit(cache=True, fastmath=True, nogil=True)
def _row_tone(gx, gy, x, y, c, s, texture, tone_tab, wx_out, wy_out, tone_out):
    """World point and floor tone of each pixel of a row (branch-free, so it vectorises)."""
    for i in range(gx.shape[0]):
        wx = x + gx[i] * c - gy[i] * s
        wy = y + gx[i] * s + gy[i] * c
        wx_out[i] = wx
        wy_out[i] = wy
        tone_out[i] = _floor_tone(wx, wy, texture, tone_tab)


# Not nogil: it takes 70 us. On the camera's thread, giving the GIL up for that long cost more than
# it saved: taking it back meant waiting for the session's thread to yield it (up to the 0.5-ms switch
# interval). Holding it, that thread waits at most 70 us, while the frame is made sooner. Measured with
# the frame's array kept without a copy (devices/camera/sim.py): the camera's wall time per 180-s
# session 6.1-6.3 s against 7.0-7.5 s, the loop's waits for frames 1.0 s against 1.4-1.55 s.
@njit(cache=True, fastmath=True)
def _ray_table(x, y, th, cam_fwd_m, table_az, segments, circles, d_tab, hit_tab, cos_tab):
    """Step 2: the first wall along each table azimuth from the camera's floor position."""
    ox = x + cam_fwd_m * math.cos(th)
    oy = y + cam_fwd_m * math.sin(th)
    K = table_az.shape[0]
    ang = np.empty(K)
    for k in range(K):
        ang[k] = th + table_az[k]
    cast_rays(ox, oy, ang, segments, circles, 50.0, d_tab, hit_tab, cos_tab)


@njit(cache=True, fastmath=True, nogil=True)  # nogil: the rows render on two threads (and the live robot's own)
def _render(
    out,
    buf,
    j0,
    j1,
    d_tab,
    hit_tab,
    cos_tab,
    x,
    y,
    th,
    cam_fwd_m,
    cam_h_m,
    gx,
    gy,
    hdist,
    az_idx,
    slope,
    footprint,
    gain,
    floor_gain,
    table_az,
    segments,
    circles,
    prim_mat,
    mat_rgb,
    mat_h,
    field,
    f_x0,
    f_y0,
    f_res,
    coarse,
    c_res,
    line_half_w,
    line_rgb,
    spots,
    floor_rgb,
    wall_far_rgb,
    texture,
    tone_tab,
    noise_sigma,
    noise_seed,
):
    W = out.shape[1]
    c = math.cos(th)
    s = math.sin(th)
    fny = field.shape[0]
    fnx = field.shape[1]
    cny = coarse.shape[0]
    cnx = coarse.shape[1]
    f_inv = 1.0 / f_res
    c_inv = 1.0 / c_res
    n_spots = spots.shape[0]
    # the constants in locals: the stores into buf would otherwise make every one a reload per pixel
    fl_r = floor_rgb[0]
    fl_g = floor_rgb[1]
    fl_b = floor_rgb[2]
    ln_r = line_rgb[0]
    ln_g = line_rgb[1]
    ln_b = line_rgb[2]
    far_r = wall_far_rgb[0]
    far_g = wall_far_rgb[1]
    far_b = wall_far_rgb[2]
    wx_row = np.empty(W)
    wy_row = np.empty(W)
    tone_row = np.empty(W)
    for j in range(j0, j1):
        _row_tone(gx[j], gy[j], x, y, c, s, texture, tone_tab, wx_row, wy_row, tone_row)
        for i in range(W):
            k = az_idx[j, i]
            d_w = d_tab[k]
            hd = hdist[j, i]
            if hd < d_w:
                # 3. floor point in the world frame
                wx = wx_row[i]
                wy = wy_row[i]
                tone = tone_row[i]
                r = fl_r * tone
                g = fl_g * tone
                b = fl_b * tone
                # coarse cell: is the line near? (then the fine field is read; near cells lie
                # well inside the field, which extends 0.1 m beyond the walls)
                cxi = int((wx - f_x0) * c_inv)
                cyi = int((wy - f_y0) * c_inv)
                if 0 <= cxi < cnx and 0 <= cyi < cny and coarse[cyi, cxi] != 0:
                    # the red line: bilinear distance field, anti-aliased edge
                    fx = (wx - f_x0) * f_inv - 0.5
                    fy = (wy - f_y0) * f_inv - 0.5
                    ix = min(max(int(fx + 1.0) - 1, 0), fnx - 2)
                    iy = min(max(int(fy + 1.0) - 1, 0), fny - 2)
                    ax = fx - ix
                    ay = fy - iy
                    dl = (1.0 - ay) * ((1.0 - ax) * field[iy, ix] + ax * field[iy, ix + 1]) + ay * (
                        (1.0 - ax) * field[iy + 1, ix] + ax * field[iy + 1, ix + 1]
                    )
                    cov = 0.5 + (line_half_w - dl) / footprint[j, i]
                    if cov > 0.0:
                        if cov > 1.0:
                            cov = 1.0
                        # the tape covers the texture (boards' gaps, grout) completely
                        r += (ln_r - r) * cov
                        g += (ln_g - g) * cov
                        b += (ln_b - b) * cov
                # cliff spots: dark holes with a soft rim
                for q in range(n_spots):  # (only the cliff spots in view are passed)
                    ex = wx - spots[q, 0]
                    ey = wy - spots[q, 1]
                    rr = spots[q, 2] + 0.02
                    if ex * ex + ey * ey < rr * rr:
                        ds = math.sqrt(ex * ex + ey * ey) - spots[q, 2]
                        dark = 0.12 if ds < -0.02 else 0.12 + 0.88 * (ds + 0.02) / 0.04
                        r *= dark
                        g *= dark
                        b *= dark
            elif d_w < 1e9:
                z = cam_h_m + d_w * slope[j, i]
                hit = hit_tab[k]
                m = prim_mat[hit]
                if z > mat_h[m] or z < 0.0:
                    r = far_r
                    g = far_g
                    b = far_b
                else:
                    shade = (0.5 + 0.5 * cos_tab[k]) / (1.0 + 0.03 * d_w * d_w)
                    if z < 0.08:
                        shade *= 0.65 + 0.35 * z / 0.08  # darker where it meets the floor
                    r = mat_rgb[m, 0] * shade
                    g = mat_rgb[m, 1] * shade
                    b = mat_rgb[m, 2] * shade
            else:
                r = far_r
                g = far_g
                b = far_b
            gn = floor_gain[j, i] if hd < d_w else gain[j, i]
            buf[j, i, 0] = r * gn
            buf[j, i, 1] = g * gn
            buf[j, i, 2] = b * gn
    a = j0 * W * 3
    b = j1 * W * 3
    _finish(
        buf.reshape(-1)[a:b], out.reshape(-1)[a:b], j0 * W, np.float32(noise_sigma), np.uint64(noise_seed & 0xFFFFFFFF)
    )


@njit(cache=True, fastmath=True, nogil=True)
def _finish(buf, out, p0, sigma, seed):
    """Sensor noise (a counter-based uint32 hash of the pixel index, from ``p0``: sum of two 16-bit
    uniforms), clamp and round to uint8 - a branch-free loop the compiler can vectorise."""
    n = buf.shape[0] // 3
    k = np.float32(2.449489742783178 / 65536.0) * sigma
    m32 = np.uint64(0xFFFFFFFF)
    for p in range(n):
        # (numba widens integer arithmetic to 64 bits: keep the hash to 32 bits explicitly)
        h = (np.uint64(p0 + p) * np.uint64(2654435761) + seed) & m32
        h ^= h >> np.uint64(16)
        h = (h * np.uint64(0x85EBCA6B)) & m32
        h ^= h >> np.uint64(13)
        nz = (np.float32(h & np.uint64(0xFFFF)) + np.float32(h >> np.uint64(16)) - np.float32(65536.0)) * k
        for ch in range(3):
            v = buf[3 * p + ch] + nz + np.float32(0.5)
            v = min(max(v, np.float32(0.0)), np.float32(255.0))
            out[3 * p + ch] = np.uint8(v)


class CameraRenderer:
    """Renders ``(H, W, 3)`` uint8 frames of a scenario through a ``CameraModel``."""

    def __init__(self, scenario: Scenario, model: CameraModel) -> None:
        self.scenario = scenario
        self.model = model
        W, H = model.width_px, model.height_px
        u, v = np.meshgrid(np.arange(W, dtype=np.float64), np.arange(H, dtype=np.float64))
        dx, dy, dz = model.ray_robot(u, v)
        gxf, gyf = model.pixel_to_ground(u, v)
        dh = np.hypot(dx, dy)
        ground = np.isfinite(gxf)
        # 1. per-pixel constants (robot frame)
        self._gx = np.where(ground, gxf, 0.0)
        self._gy = np.where(ground, gyf, 0.0)
        self._hdist = np.where(ground, np.hypot(gxf - model.forward_offset_m, gyf), np.inf)
        self._slope = dz / dh
        norm = np.sqrt(dx * dx + dy * dy + dz * dz)
        with np.errstate(divide="ignore", invalid="ignore"):
            elev = np.maximum(-dz / norm, 0.05)
            dist3 = np.where(ground, self._hdist / (dh / norm), 1.0)
            self._footprint = np.maximum(dist3 / (model.f_px * np.sqrt(elev)), 1e-4)
        az = np.arctan2(dy, dx)
        n_az = 2 * W
        lo, hi = float(az.min()), float(az.max())
        self._table_az = np.linspace(lo, hi, n_az)
        self._az_idx = np.clip(np.rint((az - lo) / (hi - lo) * (n_az - 1)), 0, n_az - 1).astype(np.int32)
        cam = scenario.camera
        rr = np.hypot((u - model.cx_px) / (W / 2), (v - model.cy_px) / (H / 2)) / math.sqrt(2)
        self._gain = 1.0 - cam.vignetting * rr * rr
        # the floor's light falls off with distance from the camera (a soft inverse square:
        # the robot's surroundings are lit, the far floor a little darker)
        self._floor_gain = self._gain * np.where(ground, 1.1 / (1.0 + (self._hdist / 3.0) ** 2), 1.0)
        self._noise_sigma = cam.noise_sigma_dn
        # float32 per-pixel tables: half the memory traffic per frame
        for name in ("_gx", "_gy", "_hdist", "_slope", "_footprint", "_gain", "_floor_gain"):
            setattr(self, name, np.ascontiguousarray(getattr(self, name), dtype=np.float32))
        # the red line's distance field over the room
        walls = scenario.walls
        res = FIELD_RESOLUTION_M
        self._f_x0 = float(walls[:, 0].min()) - 0.1
        self._f_y0 = float(walls[:, 1].min()) - 0.1
        fnx = int(math.ceil((walls[:, 0].max() + 0.1 - self._f_x0) / res))
        fny = int(math.ceil((walls[:, 1].max() + 0.1 - self._f_y0) / res))
        fnx += -fnx % COARSE_FACTOR
        fny += -fny % COARSE_FACTOR
        field = distance_field_to_polyline(
            scenario.line.points, True, self._f_x0, self._f_y0, res, fnx, fny, FIELD_BAND_M
        )
        self._field = field.astype(np.float32)
        # the coarse grid flags the cells near the line (most floor pixels skip the fine field)
        k = COARSE_FACTOR
        block_min = field.reshape(fny // k, k, fnx // k, k).min(axis=(1, 3))
        self._coarse = (block_min < NEAR_LINE_M).astype(np.uint8)
        self._line_half_w = 0.5 * scenario.line.width_m
        self._line_rgb = np.array(scenario.line_rgb, dtype=np.float64)
        self._floor_rgb = np.array(scenario.floor_rgb, dtype=np.float64)
        self._wall_far_rgb = np.array(scenario.wall_rgb, dtype=np.float64) * 0.55
        self._texture = TEXTURE_CODES[scenario.floor_texture]
        # brightness of board (row, col) / tile (iy, ix), both taken modulo 64: 0.82..1.12
        ij = np.arange(64)
        self._tone_tab = np.array(
            [[0.82 + 0.3 * _hash01(int(a), int(b), scenario.texture_seed) for b in ij] for a in ij]
        )
        sp = scenario.spot_array
        self._cliff_spots = np.ascontiguousarray(sp[sp[:, 3] == 0.0]) if len(sp) else sp
        self._max_floor_m = float(np.max(np.where(ground, self._hdist, 0.0))) + 0.05
        # the floor rows cost more than the wall rows: the helper thread's share starts lower down
        self._split_row = int(round(H * RENDER_SPLIT))

    def render(self, x_m: float, y_m: float, theta_rad: float, rng: np.random.Generator | None = None) -> np.ndarray:
        """The frame seen from robot pose ``(x_m, y_m, theta_rad)``; ``rng`` seeds the sensor
        noise (``None``: no noise). On a machine with a second core the lower rows render on a
        helper thread meanwhile (the kernel releases the GIL; every pixel is independent of the
        others, so the frame is the same bytes either way)."""
        return self.prepare(x_m, y_m, theta_rad, rng)()

    def prepare(
        self, x_m: float, y_m: float, theta_rad: float, rng: np.random.Generator | None = None, rows_helper: bool = True
    ) -> Callable[[], np.ndarray]:
        """What ``render`` does, in two steps: the pose and the noise seed (the one draw from
        ``rng``) are taken now, the frame is made when the returned function is called, on any
        thread, at any later time, the same bytes as ``render`` gives now. ``rows_helper``
        False: all rows on the calling thread (a caller already off the main thread)."""
        noise = rng is not None
        seed = int(rng.integers(1, 2**62)) if rng is not None else 1
        x, y, th = float(x_m), float(y_m), float(theta_rad)
        return lambda: self._make(x, y, th, noise, seed, rows_helper)

    def _make(self, x: float, y: float, th: float, noise: bool, seed: int, rows_helper: bool) -> np.ndarray:
        m = self.model
        H = m.height_px
        out = np.empty((H, m.width_px, 3), dtype=np.uint8)
        sigma = self._noise_sigma if noise else 0.0
        sc = self.scenario
        # only the cliff spots the camera can see (within its farthest floor point) are drawn
        spots = self._cliff_spots
        if len(spots):
            cx = x + m.forward_offset_m * math.cos(th)
            cy = y + m.forward_offset_m * math.sin(th)
            d = np.hypot(spots[:, 0] - cx, spots[:, 1] - cy) - spots[:, 2]
            spots = spots[d < self._max_floor_m]
        n_az = self._table_az.shape[0]
        d_tab, hit_tab, cos_tab = np.empty(n_az), np.empty(n_az, dtype=np.int64), np.empty(n_az)
        _ray_table(x, y, th, m.forward_offset_m, self._table_az, sc.segments, sc.circles, d_tab, hit_tab, cos_tab)
        args = (
            d_tab,
            hit_tab,
            cos_tab,
            x,
            y,
            th,
            m.forward_offset_m,
            m.height_m,
            self._gx,
            self._gy,
            self._hdist,
            self._az_idx,
            self._slope,
            self._footprint,
            self._gain,
            self._floor_gain,
            self._table_az,
            sc.segments,
            sc.circles,
            sc.materials,
            sc.material_rgb,
            sc.material_height_m,
            self._field,
            self._f_x0,
            self._f_y0,
            FIELD_RESOLUTION_M,
            self._coarse,
            COARSE_RESOLUTION_M,
            self._line_half_w,
            self._line_rgb,
            spots,
            self._floor_rgb,
            self._wall_far_rgb,
            self._texture,
            self._tone_tab,
            sigma,
            seed,
        )
        buf = np.empty((H, m.width_px, 3), dtype=np.float32)  # the rows before noise and rounding
        helper = _helper() if rows_helper else None
        if helper is None or not helper.lock.acquire(blocking=False):  # one core, or in use by another render
            _render(out, buf, 0, H, *args)
            return out
        try:
            split = self._split_row
            helper.start(_render, (out, buf, split, H, *args))
            try:
                _render(out, buf, 0, split, *args)
            finally:
                helper.wait()
        finally:
            helper.lock.release()
        return out


class _RowHelper:
    """A daemon thread that runs one kernel call at a time for the renderers (daemon: a process
    may still fork, as the report's figure worker does, and never waits for it at exit)."""

    def __init__(self) -> None:
        self.lock = threading.Lock()  # held by the render using the helper
        self._jobs: queue.SimpleQueue = queue.SimpleQueue()
        self._done: queue.SimpleQueue = queue.SimpleQueue()
        threading.Thread(target=self._run, name="camera-rows", daemon=True).start()

    def _run(self) -> None:
        while True:
            fn, args = self._jobs.get()
            try:
                fn(*args)
                self._done.put(None)
            except BaseException as exc:  # noqa: BLE001 - handed to the caller
                self._done.put(exc)

    def start(self, fn: Any, args: tuple) -> None:
        self._jobs.put((fn, args))

    def wait(self) -> None:
        exc = self._done.get()
        if exc is not None:
            raise exc


_HELPER: _RowHelper | None = None
_HELPER_PID = -1


def _helper() -> _RowHelper | None:
    """The process's row helper (None on a single core)."""
    global _HELPER, _HELPER_PID
    if os.getpid() != _HELPER_PID:  # (a forked child has no threads of its parent)
        cores = len(os.sched_getaffinity(0)) if hasattr(os, "sched_getaffinity") else (os.cpu_count() or 1)
        _HELPER = _RowHelper() if cores > 1 else None
        _HELPER_PID = os.getpid()
    return _HELPER
