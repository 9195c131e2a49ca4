"""Submaps: small log-odds grids, each in its own local frame, that together make the map.

Following Hess et al. 2016 (Cartographer, sec. IV): a new submap is started every
``scans_per_submap`` inserted scans and each scan goes into the two newest submaps, so a submap
holds ``2 * scans_per_submap`` scans when it is finished; the front end matches against the older
of the two, which is always well filled. A submap's grid is expressed in its own frame, whose
world pose is a variable of the pose graph, so loop closure moves submaps rigidly.
"""

from __future__ import annotations

import numpy as np

from pacavatar.perceive.slam.geometry import transform_points
from pacavatar.perceive.slam.grid import LogOddsGrid
from pacavatar.perceive.slam.matcher import PrecomputedGrid

__all__ = ["Submap"]


class Submap:
    """One submap: a grid in the local frame anchored at ``graph_index`` in the pose graph."""

    def __init__(self, index: int, graph_index: int, grid: LogOddsGrid) -> None:
        self.index = index
        self.graph_index = graph_index
        self.grid = grid
        self.n_scans = 0
        self.finished = False
        self.node_ids: list[int] = []
        self._pre: PrecomputedGrid | None = None
        self._pre_levels = 0
        self.center_local = np.zeros(2)

    def insert(
        self, node_id: int, pose_in_submap: np.ndarray, pts: np.ndarray, is_hit: np.ndarray, sensor_xy: np.ndarray
    ) -> None:
        """Ray-cast a scan taken at base pose ``pose_in_submap`` (submap frame) into the grid:
        ``pts`` (n, 2) m and the lidar position ``sensor_xy`` in the base frame."""
        ends = transform_points(pose_in_submap, pts)
        origin = transform_points(pose_in_submap, np.asarray(sensor_xy, dtype=np.float64).reshape(1, 2))[0]
        self.grid.insert_rays(origin, ends, is_hit)
        self.center_local = (self.center_local * self.n_scans + pose_in_submap[:2]) / (self.n_scans + 1)
        self.n_scans += 1
        self.node_ids.append(node_id)

    def finish(self) -> None:
        """No more scans: drop the insertion-only arrays."""
        self.finished = True
        self.grid.stamp = np.zeros((0, 0), dtype=np.int32)

    def precomputed(self, n_levels: int) -> PrecomputedGrid:
        """The branch-and-bound pyramid (built on first use, kept until :meth:`release`)."""
        if self._pre is None or self._pre_levels != n_levels:
            self._pre = PrecomputedGrid(self.grid.prob, self.grid.origin_xy, self.grid.resolution_m, n_levels)
            self._pre_levels = n_levels
        return self._pre

    def release(self) -> None:
        self._pre = None

    @property
    def has_precomputed(self) -> bool:
        return self._pre is not None
