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
   dark, and a soft ceiling-lamp light pool.
4. Vignetting (radial gain) and seeded sensor noise (a per-pixel xorshift stream seeded from the
   world's camera Generator: sum of three uniforms, scaled to ``noise_sigma_dn``).

A floor point rendered at pixel ``(u, v)`` is exactly the point ``CameraModel.pixel_to_ground``
gives for the pixel centre, so ``ground_to_pixel`` tells where anything on the floor appears.
"""

from __future__ import annotations

import math

import numpy as np
from numba import njit

from pacavatar.perceive.camera_model import CameraModel
from pacavatar.world.geometry import cast_rays, distance_field_to_polyline
from pacavatar.world.scenario import Scenario

__all__ = ["CameraRenderer"]

FIELD_RESOLUTION_M = 0.01
FIELD_BAND_M = 0.12
TEXTURE_CODES = {"plain": 0, "boards": 1, "tiles": 2}


@njit(cache=True)
def _hash01(a, b, seed):
    """A deterministic pseudo-random value in [0, 1) for integer lattice cell (a, b)."""
    h = (a * 73856093) ^ (b * 19349663) ^ (seed * 83492791)
    h = (h ^ (h >> 13)) * 1274126177
    h = h ^ (h >> 16)
    return (h & 0xFFFF) / 65536.0


@njit(cache=True)
def _floor_tone(wx, wy, texture, seed):
    """Brightness factor of the floor texture at world point (wx, wy)."""
    if texture == 1:  # boards 0.14 m wide running along x, 1.1 m long, staggered per row
        fy = wy / 0.14
        row = int(math.floor(fy))
        off = _hash01(row, 7, seed) * 1.1
        fx = (wx + off) / 1.1
        col = int(math.floor(fx))
        tone = 0.82 + 0.3 * _hash01(row, col, seed)
        ry = fy - row
        rx = fx - col
        if ry < 0.035 or rx < 0.006:
            return 0.5  # the gap between boards
        g = (wx * 9.0 + _hash01(col, row, seed + 1) * 5.0 + ry * 1.7) % 1.0
        return tone * (0.95 + 0.1 * abs(2.0 * g - 1.0))
    if texture == 2:  # 0.3 m tiles with grout
        fx = wx / 0.3
        fy = wy / 0.3
        ix = int(math.floor(fx))
        iy = int(math.floor(fy))
        if fx - ix < 0.03 or fy - iy < 0.03:
            return 0.6
        return 0.9 + 0.15 * _hash01(ix, iy, seed)
    return 1.0


@njit(cache=True)
def _render(out, x, y, th, cam_fwd_m, cam_h_m,
            gx, gy, hdist, az_idx, slope, footprint, gain,
            table_az, segments, circles, prim_mat, mat_rgb, mat_h,
            field, f_x0, f_y0, f_res, line_half_w, line_rgb,
            spots, floor_rgb, wall_far_rgb, texture, tex_seed, lamp_x, lamp_y,
            noise_sigma, noise_seed):
    H = out.shape[0]
    W = out.shape[1]
    c = math.cos(th)
    s = math.sin(th)
    ox = x + cam_fwd_m * c
    oy = y + cam_fwd_m * s
    # 2. one ray per table azimuth
    K = table_az.shape[0]
    ang = np.empty(K)
    for k in range(K):
        ang[k] = th + table_az[k]
    d_tab = np.empty(K)
    hit_tab = np.empty(K, dtype=np.int64)
    cos_tab = np.empty(K)
    cast_rays(ox, oy, ang, segments, circles, 50.0, d_tab, hit_tab, cos_tab)
    fny = field.shape[0]
    fnx = field.shape[1]
    n_spots = spots.shape[0]
    state = np.uint64(noise_seed) | np.uint64(1)
    for j in range(H):
        for i in range(W):
            k = az_idx[j, i]
            d_w = d_tab[k]
            hd = hdist[j, i]
            if hd < d_w:
                # 3. floor point in the world frame
                wx = x + gx[j, i] * c - gy[j, i] * s
                wy = y + gx[j, i] * s + gy[j, i] * c
                tone = _floor_tone(wx, wy, texture, tex_seed)
                r = floor_rgb[0] * tone
                g = floor_rgb[1] * tone
                b = floor_rgb[2] * tone
                # the red line: bilinear distance field, anti-aliased edge
                fx = (wx - f_x0) / f_res - 0.5
                fy = (wy - f_y0) / f_res - 0.5
                ix = int(math.floor(fx))
                iy = int(math.floor(fy))
                if 0 <= ix < fnx - 1 and 0 <= iy < fny - 1:
                    ax = fx - ix
                    ay = fy - iy
                    dl = ((1.0 - ay) * ((1.0 - ax) * field[iy, ix] + ax * field[iy, ix + 1])
                          + ay * ((1.0 - ax) * field[iy + 1, ix] + ax * field[iy + 1, ix + 1]))
                    cov = 0.5 + (line_half_w - dl) / footprint[j, i]
                    if cov > 0.0:
                        if cov > 1.0:
                            cov = 1.0
                        r += (line_rgb[0] * (0.7 + 0.3 * tone) - r) * cov
                        g += (line_rgb[1] * (0.7 + 0.3 * tone) - g) * cov
                        b += (line_rgb[2] * (0.7 + 0.3 * tone) - b) * cov
                # cliff spots: dark holes with a soft rim
                for q in range(n_spots):
                    if spots[q, 3] != 0.0:
                        continue
                    ds = math.hypot(wx - spots[q, 0], wy - spots[q, 1]) - spots[q, 2]
                    if ds < 0.02:
                        dark = 0.12 if ds < -0.02 else 0.12 + 0.88 * (ds + 0.02) / 0.04
                        r *= dark
                        g *= dark
                        b *= dark
                # a soft light pool under the ceiling lamp
                lx = wx - lamp_x
                ly = wy - lamp_y
                light = 0.78 + 0.32 / (1.0 + (lx * lx + ly * ly) / 6.0)
                r *= light
                g *= light
                b *= light
            elif d_w < 1e9:
                z = cam_h_m + d_w * slope[j, i]
                hit = hit_tab[k]
                m = prim_mat[hit]
                if z > mat_h[m] or z < 0.0:
                    r = wall_far_rgb[0]
                    g = wall_far_rgb[1]
                    b = wall_far_rgb[2]
                else:
                    shade = (0.5 + 0.5 * cos_tab[k]) / (1.0 + 0.03 * d_w * d_w)
                    if z < 0.08:
                        shade *= 0.65 + 0.35 * z / 0.08  # darker where it meets the floor
                    r = mat_rgb[m, 0] * shade
                    g = mat_rgb[m, 1] * shade
                    b = mat_rgb[m, 2] * shade
            else:
                r = wall_far_rgb[0]
                g = wall_far_rgb[1]
                b = wall_far_rgb[2]
            # 4. vignetting and sensor noise
            gn = gain[j, i]
            r *= gn
            g *= gn
            b *= gn
            if noise_sigma > 0.0:
                acc = 0.0
                for _t in range(3):
                    state ^= state << np.uint64(13)
                    state ^= state >> np.uint64(7)
                    state ^= state << np.uint64(17)
                    acc += (state >> np.uint64(40)) * (1.0 / 16777216.0)
                nz = (acc - 1.5) * 2.0 * noise_sigma
                r += nz
                g += nz
                b += nz
            if r < 0.0:
                r = 0.0
            elif r > 255.0:
                r = 255.0
            if g < 0.0:
                g = 0.0
            elif g > 255.0:
                g = 255.0
            if b < 0.0:
                b = 0.0
            elif b > 255.0:
                b = 255.0
            out[j, i, 0] = np.uint8(r + 0.5)
            out[j, i, 1] = np.uint8(g + 0.5)
            out[j, i, 2] = np.uint8(b + 0.5)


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
        self._az_idx = np.clip(np.rint((az - lo) / (hi - lo) * (n_az - 1)), 0, n_az - 1
                               ).astype(np.int64)
        cam = scenario.camera
        rr = np.hypot((u - model.cx_px) / (W / 2), (v - model.cy_px) / (H / 2)) / math.sqrt(2)
        self._gain = 1.0 - cam.vignetting * rr * rr
        self._noise_sigma = cam.noise_sigma_dn
        # the red line's distance field over the room
        walls = scenario.walls
        res = FIELD_RESOLUTION_M
        self._f_x0 = float(walls[:, 0].min()) - 0.1
        self._f_y0 = float(walls[:, 1].min()) - 0.1
        fnx = int(math.ceil((walls[:, 0].max() + 0.1 - self._f_x0) / res))
        fny = int(math.ceil((walls[:, 1].max() + 0.1 - self._f_y0) / res))
        self._field = distance_field_to_polyline(scenario.line.points, True, self._f_x0,
                                                 self._f_y0, res, fnx, fny, FIELD_BAND_M)
        self._line_half_w = 0.5 * scenario.line.width_m
        self._line_rgb = np.array(scenario.line_rgb, dtype=np.float64)
        self._floor_rgb = np.array(scenario.floor_rgb, dtype=np.float64)
        self._wall_far_rgb = np.array(scenario.wall_rgb, dtype=np.float64) * 0.55
        self._texture = TEXTURE_CODES[scenario.floor_texture]
        self._lamp = (float(walls[:, 0].mean()), float(walls[:, 1].mean()))
        self._spots = scenario.spot_array

    def render(self, x_m: float, y_m: float, theta_rad: float,
               rng: np.random.Generator | None = None) -> np.ndarray:
        """The frame seen from robot pose ``(x_m, y_m, theta_rad)``; ``rng`` seeds the sensor
        noise (``None``: no noise)."""
        m = self.model
        out = np.empty((m.height_px, m.width_px, 3), dtype=np.uint8)
        sigma = self._noise_sigma if rng is not None else 0.0
        seed = int(rng.integers(1, 2**62)) if rng is not None else 1
        sc = self.scenario
        _render(out, float(x_m), float(y_m), float(theta_rad), m.forward_offset_m, m.height_m,
                self._gx, self._gy, self._hdist, self._az_idx, self._slope, self._footprint,
                self._gain, self._table_az, sc.segments, sc.circles, sc.materials,
                sc.material_rgb, sc.material_height_m, self._field, self._f_x0, self._f_y0,
                FIELD_RESOLUTION_M, self._line_half_w, self._line_rgb, self._spots,
                self._floor_rgb, self._wall_far_rgb, self._texture, sc.texture_seed,
                self._lamp[0], self._lamp[1], sigma, seed)
        return out
