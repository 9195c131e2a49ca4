"""A SLAM map kept between sessions: the rendered log-odds grid and where the robot went.

A returning session (``nodes/model_store.py``) loads it, finds the robot in it
(``relocalise.py``) and continues mapping on top of it in the same frame
(``Slam.continue_map``), so everything placed in that frame before (the perceptual GNG's nodes)
stays where it was.

``SavedMap`` holds

* ``logodds`` (h, w) float32: ``l = log(p / (1 - p))`` per cell, 0 = never observed, row 0 at the
  smallest y (the convention of ``grid.LogOddsGrid``);
* ``origin_xy``: world (x, y) m of the lower-left corner of cell (0, 0); ``resolution_m``;
* ``node_xy`` (k, 2): the positions of the trajectory nodes that built the map (m), which tell the
  loop-closure search where the old map was seen from.

On disk it is one ``.npz`` (no pickles) written by ``save``; ``load`` checks shapes, types and
values and raises ``ValueError`` for anything that does not fit.
"""

from __future__ import annotations

import base64
import binascii
import hashlib
import math
import zlib
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from pacavatar import msgs
from pacavatar.perceive.slam import _kernels
from pacavatar.perceive.slam.grid import LogOddsGrid, OccupancyGrid

__all__ = ["SavedMap"]

MAX_CELLS = 64_000_000  # a saved grid larger than this (e.g. 400 m x 400 m at 5 cm) is refused


@dataclass(frozen=True, eq=False)
class SavedMap:
    logodds: np.ndarray
    origin_xy: tuple[float, float]
    resolution_m: float
    node_xy: np.ndarray

    def __post_init__(self) -> None:
        lo = self.logodds
        if not isinstance(lo, np.ndarray) or lo.ndim != 2 or lo.dtype != np.float32:
            raise ValueError("map logodds must be a 2-D float32 array")
        if lo.size > MAX_CELLS or not np.all(np.isfinite(lo)):
            raise ValueError("map logodds too large or not finite")
        if not (math.isfinite(self.resolution_m) and 0.005 <= self.resolution_m <= 1.0):
            raise ValueError(f"map resolution {self.resolution_m} m out of range")
        if len(self.origin_xy) != 2 or not all(math.isfinite(v) for v in self.origin_xy):
            raise ValueError("map origin must be two finite numbers")
        nx = self.node_xy
        if not isinstance(nx, np.ndarray) or nx.ndim != 2 or nx.shape[1] != 2 or not np.all(np.isfinite(nx)):
            raise ValueError("map node positions must be a finite (k, 2) array")

    # --- views ------------------------------------------------------------------------------
    @property
    def shape(self) -> tuple[int, int]:
        return self.logodds.shape

    def probability(self) -> np.ndarray:
        """p = 1 / (1 + exp(-l)) per cell (0.5 where never observed), float32."""
        return (1.0 / (1.0 + np.exp(-self.logodds.astype(np.float64)))).astype(np.float32)

    def occupancy(self) -> OccupancyGrid:
        """The map as the ROS-style grid the bus carries (same thresholds as ``Slam.occupancy``)."""
        return self.to_log_odds_grid().to_occupancy()

    def to_log_odds_grid(
        self, p_hit: float = 0.7, p_miss: float = 0.4, p_min: float = 0.12, p_max: float = 0.97
    ) -> LogOddsGrid:
        """A growable ``LogOddsGrid`` holding this map (new scans can be inserted into it)."""
        g = LogOddsGrid(self.resolution_m, p_hit, p_miss, p_min, p_max)
        g.logodds = self.logodds.copy()
        g.prob = self.probability()
        g.stamp = np.zeros(self.shape, dtype=np.int32)
        g.origin_xy = np.array(self.origin_xy, dtype=np.float64)
        return g

    def matching_grid(self, field_sigma_cells: float = 1.0, pad_low_cells: int = 0) -> tuple[np.ndarray, np.ndarray]:
        """``(u8, origin_xy)``: what scan matching reads, as the finished submaps keep it —
        the likelihood field (``_kernels.splat_field`` around every occupied cell, Thrun et al.
        2005 sec. 6.4; ``field_sigma_cells = 0``: the probability of occupied cells) quantised to
        0..255, cropped to its non-zero cells plus 2, then ``pad_low_cells`` zero cells added
        below and left. The padding keeps a branch-and-bound pyramid's bound admissible for
        windows that start past the low edges (``_kernels.branch_and_bound`` reads cells there
        as 0, which would prune true matches next to the map's edge)."""
        prob = self.probability()
        occ = prob > 0.5
        if field_sigma_cells > 0:
            field = np.zeros(self.shape, dtype=np.float32)
            iy, ix = np.nonzero(occ)
            ends = np.stack([ix + 0.5, iy + 0.5], axis=1).astype(np.float64)
            hit = np.ones(len(ends), dtype=np.bool_)
            _kernels.splat_field(field, prob, ends, hit, field_sigma_cells, int(math.ceil(2.0 * field_sigma_cells)))
        else:
            field = np.where(occ, prob, 0.0).astype(np.float32)
        nz_y, nz_x = np.nonzero(field > 0.0)
        if len(nz_x) == 0:
            nz_x = nz_y = np.zeros(1, dtype=np.int64)
        x0, y0 = max(int(nz_x.min()) - 2, 0), max(int(nz_y.min()) - 2, 0)
        x1, y1 = int(nz_x.max()) + 3, int(nz_y.max()) + 3
        u8 = np.clip(np.rint(field[y0:y1, x0:x1] * 255.0), 0, 255).astype(np.uint8)
        origin = np.asarray(self.origin_xy, dtype=np.float64) + np.array([x0, y0]) * self.resolution_m
        if pad_low_cells > 0:
            u8 = np.pad(u8, ((pad_low_cells, 0), (pad_low_cells, 0)))
            origin = origin - pad_low_cells * self.resolution_m
        return np.ascontiguousarray(u8), origin

    # --- on the bus (the live operator sends its model's map to the robot) -------------------
    def digest(self) -> str:
        """A name for this map: the first 16 hex digits of the sha256 of its arrays."""
        h = hashlib.sha256()
        origin = np.asarray(self.origin_xy, dtype=np.float64)
        for a in (self.logodds, origin, np.array(self.resolution_m, dtype=np.float64), self.node_xy):
            h.update(np.ascontiguousarray(a).tobytes())
        return h.hexdigest()[:16]

    def to_prior(self, t_s: float) -> msgs.SlamPrior:
        """The map as a bus message (``msgs.SlamPrior``): the log-odds compressed (zlib, base64)."""
        cells = np.ascontiguousarray(self.logodds, dtype="<f4").tobytes()
        h, w = self.shape
        return msgs.SlamPrior(
            t_s=t_s,
            map_id=self.digest(),
            resolution_m=float(self.resolution_m),
            origin_x_m=float(self.origin_xy[0]),
            origin_y_m=float(self.origin_xy[1]),
            width=int(w),
            height=int(h),
            logodds_zlib=base64.b64encode(zlib.compress(cells, 6)).decode("ascii"),
            node_xy_m=tuple(float(v) for v in np.asarray(self.node_xy, dtype=np.float64).ravel()),
        )

    @classmethod
    def from_prior(cls, msg: msgs.SlamPrior, max_cells: int = MAX_CELLS) -> SavedMap:
        """The map a ``to_prior`` message carries; ValueError when it does not decode, does not fit
        its size, is larger than ``max_cells`` or is not the map its ``map_id`` names."""
        h, w = int(msg.height), int(msg.width)
        if h <= 0 or w <= 0 or h * w > min(max_cells, MAX_CELLS):
            raise ValueError(f"map of {w} x {h} cells refused")
        if len(msg.node_xy_m) % 2:
            raise ValueError("map node positions must be (x, y) pairs")
        try:
            packed = base64.b64decode(msg.logodds_zlib.encode("ascii"), validate=True)
            d = zlib.decompressobj()
            cells = d.decompress(packed, 4 * h * w + 1)  # never more than the declared size (plus one to see it)
        except (binascii.Error, UnicodeEncodeError, zlib.error) as exc:
            raise ValueError(f"map cells do not decode: {exc}") from None
        if len(cells) != 4 * h * w or not d.eof:
            raise ValueError(f"map cells are not {w} x {h} float32 values")
        saved = cls(
            logodds=np.frombuffer(cells, dtype="<f4").astype(np.float32).reshape(h, w),
            origin_xy=(float(msg.origin_x_m), float(msg.origin_y_m)),
            resolution_m=float(msg.resolution_m),
            node_xy=np.asarray(msg.node_xy_m, dtype=np.float64).reshape(-1, 2),
        )
        if saved.digest() != msg.map_id:
            raise ValueError(f"map digest {saved.digest()} is not its map_id {msg.map_id!r}")
        return saved

    # --- files ------------------------------------------------------------------------------
    def to_arrays(self) -> dict[str, np.ndarray]:
        return {
            "logodds": self.logodds,
            "origin_xy": np.asarray(self.origin_xy, dtype=np.float64),
            "resolution_m": np.array(self.resolution_m, dtype=np.float64),
            "node_xy": np.asarray(self.node_xy, dtype=np.float64),
        }

    @classmethod
    def from_arrays(cls, arrays: dict[str, np.ndarray]) -> SavedMap:
        """Inverse of ``to_arrays`` (ValueError/KeyError when something is missing or wrong)."""
        origin = np.asarray(arrays["origin_xy"], dtype=np.float64).reshape(-1)
        if origin.shape != (2,):
            raise ValueError("map origin must be two numbers")
        return cls(
            logodds=np.array(arrays["logodds"]),
            origin_xy=(float(origin[0]), float(origin[1])),
            resolution_m=float(np.asarray(arrays["resolution_m"]).reshape(())),
            node_xy=np.array(arrays["node_xy"], dtype=np.float64).reshape(-1, 2)
            if np.size(arrays["node_xy"])
            else np.zeros((0, 2)),
        )

    def save(self, path: str | Path) -> None:
        """Write one ``.npz`` (the caller makes it atomic: ``nodes/model_store.py``)."""
        with open(path, "wb") as f:
            np.savez(f, **self.to_arrays())  # type: ignore[arg-type]  # numpy stubs: allow_pickle in **kwds

    @classmethod
    def load(cls, path: str | Path) -> SavedMap:
        with np.load(Path(path), allow_pickle=False) as z:
            return cls.from_arrays({k: z[k] for k in z.files})

    @classmethod
    def from_grid(cls, grid: LogOddsGrid, node_xy: np.ndarray, crop_margin_cells: int = 20) -> SavedMap:
        """The observed part of a rendered grid (plus a margin) and the node positions."""
        return cls._cropped(grid.logodds, grid.origin_xy, grid.resolution_m, node_xy, crop_margin_cells)

    @classmethod
    def from_occupancy(
        cls,
        grid: OccupancyGrid,
        node_xy: np.ndarray,
        p_min: float = 0.12,
        p_max: float = 0.97,
        crop_margin_cells: int = 20,
    ) -> SavedMap:
        """The map a bus grid shows (``slam/map``, the robot's SLAM as the live operator hears it)
        with the node positions: each occupancy percentage back to ``l = log(p / (1 - p))``,
        clipped to the grid's clamps ``[p_min, p_max]`` (``to_log_odds_grid``'s defaults), unknown
        (-1) as never observed. ``to_occupancy`` made 0 and 100 of the cells past its thresholds,
        so those come back at the clamps: the same cells free and occupied, each one's certainty
        lost (what relocalisation and ``Slam.continue_map`` read is which cells are occupied)."""
        d = np.asarray(grid.data)
        p = np.clip(d.astype(np.float64) / 100.0, p_min, p_max)
        lo = np.where(d < 0, 0.0, np.log(p / (1.0 - p)))
        return cls._cropped(lo, grid.origin_xy, grid.resolution_m, node_xy, crop_margin_cells)

    @classmethod
    def _cropped(
        cls, lo: np.ndarray, origin_xy: object, resolution_m: float, node_xy: np.ndarray, crop_margin_cells: int
    ) -> SavedMap:
        origin = np.asarray(origin_xy, dtype=np.float64)
        known = lo != 0.0
        if known.any():
            rows, cols = np.flatnonzero(known.any(axis=1)), np.flatnonzero(known.any(axis=0))
            y0, x0 = max(rows[0] - crop_margin_cells, 0), max(cols[0] - crop_margin_cells, 0)
            y1, x1 = rows[-1] + crop_margin_cells + 1, cols[-1] + crop_margin_cells + 1
            lo = lo[y0:y1, x0:x1]
            origin = origin + np.array([x0, y0]) * resolution_m
        return cls(
            logodds=np.ascontiguousarray(lo, dtype=np.float32),
            origin_xy=(float(origin[0]), float(origin[1])),
            resolution_m=float(resolution_m),
            node_xy=np.asarray(node_xy, dtype=np.float64).reshape(-1, 2),
        )
