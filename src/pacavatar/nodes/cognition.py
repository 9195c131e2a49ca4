"""The cognition node: the cognitive platform fed from the bus, used by the operator node.

* **Perceptual system** (Fig. 10): free-space samples of the *current* map — the SLAM map as it is
  built (``slam/map``), so the perceptual GNG grows with the explored map — or, with
  ``map_source="world"``, the simulated world's true map. The robot's place is the SLAM pose
  (``slam/pose``) or the world's ground truth, in the same frame as the map.
* **Action system** (Fig. 11): the operator's normalised centre of gravity while driving.
* ``step``/``prediction`` have the shape the operator node expects of its ``cognition``.
* ``snapshots`` keeps the platform's state at several moments for the report.
"""

from __future__ import annotations

import math
from typing import Any

import numpy as np

from pacavatar.bus import keys
from pacavatar.learn.platform import CognitionConfig, CognitivePlatform
from pacavatar.msgs import Pose2D, SlamMap
from pacavatar.perceive.freespace import FreeSpaceConfig, free_space, sample_free

__all__ = ["CognitionNode"]


class CognitionNode:
    def __init__(
        self,
        config: CognitionConfig | None = None,
        seed: int = 0,
        map_source: str = "slam",
        world: Any = None,
        samples_per_map: int = 400,
        snapshot_times_s: tuple[float, ...] = (),
        publish: Any = None,
    ) -> None:
        if map_source not in ("slam", "world"):
            raise ValueError(f"map_source must be 'slam' or 'world', got {map_source!r}")
        if map_source == "world" and world is None:
            raise ValueError("map_source='world' needs the world")
        self.platform = CognitivePlatform(config or CognitionConfig(), seed=seed)
        self.rng = np.random.default_rng(np.random.SeedSequence([seed, 0xC06]))
        self.map_source = map_source
        self.world = world
        self.samples_per_map = samples_per_map
        self.place: np.ndarray | None = None
        self.snapshot_times_s = sorted(snapshot_times_s)
        # (t_s, platform snapshot, robot place, the map it was learning from then)
        self.snapshots: list[tuple[float, dict[str, np.ndarray], np.ndarray | None, SlamMap | None]] = []
        self.publish = publish
        self.trace: list[tuple[float, float, float, float, int, int]] = []  # t, pred nx, ny, conf, n_perc, n_act
        self._world_fed = 0.0
        self._last_map: SlamMap | None = None
        self._fs = FreeSpaceConfig()

    # -- bus inputs -------------------------------------------------------------------------------
    def on_message(self, topic: str, msg: Any) -> None:
        if topic == keys.SLAM_MAP and isinstance(msg, SlamMap) and self.map_source == "slam":
            self._last_map = msg
            mask = free_space(msg.grid, self._fs)
            if mask.any():
                self.platform.observe_free_space(sample_free(msg.grid, self.samples_per_map, self.rng, mask=mask))
        elif topic == keys.SLAM_POSE and isinstance(msg, Pose2D) and self.map_source == "slam":
            self.place = np.array([msg.x_m, msg.y_m])
        elif topic == keys.WORLD_POSE and isinstance(msg, Pose2D) and self.map_source == "world":
            self.place = np.array([msg.x_m, msg.y_m])
            if msg.t_s - self._world_fed >= 2.0:
                self._world_fed = msg.t_s
                self.platform.observe_free_space(self.world.free_points(self.samples_per_map, self.rng))

    # -- the operator node's cognition -------------------------------------------------------------
    def step(self, t_s: float, robot_xy: Any, cog_nxy: np.ndarray) -> Any:
        self.platform.observe_action(cog_nxy)
        state = self.platform.step(t_s, self.place, cog_nxy)
        p = state.prediction
        perc, act = self.platform.perceptual.n_nodes, self.platform.action.n_nodes
        if not self.trace or t_s - self.trace[-1][0] >= 0.1:
            self.trace.append((t_s, p.nx, p.ny, p.confidence, perc, act))
        while self.snapshot_times_s and t_s >= self.snapshot_times_s[0]:
            self.snapshot_times_s.pop(0)
            self.take_snapshot(t_s)
        return state

    @staticmethod
    def prediction(state: Any) -> Any:
        return CognitivePlatform.prediction(state)

    def take_snapshot(self, t_s: float) -> None:
        self.snapshots.append((t_s, self.platform.snapshot(), None if self.place is None else self.place.copy(), self._last_map))

    @property
    def last_map(self) -> SlamMap | None:
        return self._last_map

    def summary(self) -> dict[str, float]:
        snap = self.platform.snapshot()
        w = snap["weights"]
        return {
            "perceptual_nodes": float(len(snap["perceptual_nodes"])),
            "action_nodes": float(len(snap["action_nodes"])),
            "spikes_kept": float(len(snap["raster_t_s"])),
            "max_weight": float(np.max(w)) if np.size(w) else math.nan,
        }
