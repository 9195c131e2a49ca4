"""Global relocalisation in a saved map: where is the robot, with no idea where it started?

A returning session starts the robot anywhere (and with any heading) in a map saved by an earlier
session (``mapfile.SavedMap``). ``GlobalLocaliser`` finds its pose from the first scans by a
branch-and-bound correlative search over the *whole* map, every cell and every heading, in the
manner of the global localisation of Hess et al. 2016 (Cartographer, sec. V), written here:

1. the saved map's likelihood field (``SavedMap.matching_grid``, 0..255) is max-pooled into cells of
   ``search_resolution_m`` (10 cm: each coarse cell the maximum of its ``f x f`` fine cells, so it
   bounds them), zero-padded by ``2^top - 1`` cells on its low sides and max-pooled again into
   ``top + 1`` levels once (``_kernels.max_pool_levels``): level ``L`` at a cell holds the maximum
   of the ``2^L x 2^L`` block whose lower-left corner it is. The padding keeps the level-``L``
   bound exact for blocks that reach past the map's low edges;
2. the scan (base frame, the first ``scans`` scans merged by odometry, voxel-filtered) is rotated
   to each of ``n_a = ceil(2 pi / step)`` headings, ``step`` the angle at which the farthest point
   (capped at 10 m) moves one coarse cell (Hess et al. eq. 7), and discretised to cell offsets
   (``_kernels.discretise_scan``);
3. candidates are (heading, block of ``2^L x 2^L`` robot cells); a candidate's bound is the sum,
   over the scan points, of the level-``L`` maxima under them: no pose in the block can score
   more. Depth-first from the top level (every heading, every block of the map), best child first,
   pruning every candidate whose bound is not above the best leaf found so far (initially the
   threshold ``min_score``). The leaf score is the mean coarse field value at the points (0..1).
   The search is ``_kernels.branch_and_bound_search``, the one the SLAM's windowed matcher runs;
4. the best leaf is searched again at the map's resolution (exhaustive, a few cells and one coarse
   angle step around it, ``matcher.correlative_match``), refined by Gauss-Newton on the
   interpolated field (``matcher.refine``) and scored there (mean field value at the points);
5. it is accepted when that score reaches ``min_score`` and no *distinct* pose (farther than
   ``ambiguity_distance_m`` or turned more than ``ambiguity_angle_deg``) scores at least
   ``ambiguity_ratio`` times as much at the coarse level (a second search with the best pose's
   neighbourhood excluded): a symmetric room is "not localised", not a coin toss.

``RelocalisingSlam`` puts it in front of ``Slam``: it keeps the first scans, localises, and then
runs ``Slam.continue_map`` at the found pose (the saved map's frame is kept) or, when not
localised, an ordinary ``Slam`` that starts a new map; either way it says so in an ``Event``
(``slam.relocalised`` / ``slam.relocalisation_failed``).
"""

from __future__ import annotations

import math
import time
from collections.abc import Callable
from dataclasses import dataclass
from typing import Any

import numpy as np

from pacavatar import msgs
from pacavatar.perceive.slam import _kernels, matcher
from pacavatar.perceive.slam.geometry import relative, transform_points, wrap_angle
from pacavatar.perceive.slam.grid import OccupancyGrid
from pacavatar.perceive.slam.mapfile import SavedMap
from pacavatar.perceive.slam.slam import Slam, SlamConfig

__all__ = [
    "RelocaliseConfig",
    "Relocalisation",
    "GlobalLocaliser",
    "RelocalisingSlam",
    "relocalisation_event",
    "relocalise_from_scans",
]


@dataclass(frozen=True)
class RelocaliseConfig:
    """Parameters of the global search (``GlobalLocaliser``) and of ``RelocalisingSlam``."""

    min_score: float = 0.55  # mean likelihood-field value at the scan points (0..1) to accept
    ambiguity_ratio: float = 0.9  # a distinct pose scoring >= ratio x best: ambiguous (0: no check)
    ambiguity_distance_m: float = 1.0  # poses farther than this from the best are "distinct"...
    ambiguity_angle_deg: float = 30.0  # ... and so are poses turned more than this
    max_levels: int = 8  # pyramid levels (top block 2^(levels-1) cells)
    search_resolution_m: float = 0.1  # the global search runs on the field max-pooled to this cell size
    fine_window_cells: int = 2  # then an exhaustive search at the map's resolution, +-this many cells
    scans: int = 3  # scans merged by odometry into the one that is localised
    voxel_m: float = 0.05  # one point per voxel of the merged scan
    max_points: int = 500
    refine_iterations: int = 20
    field_sigma_cells: float = 1.0  # the saved map's likelihood field (as the submaps' one)

    def __post_init__(self) -> None:
        if not 0.0 < self.min_score < 1.0:
            raise ValueError("min_score must be in (0, 1)")
        if not 0.0 <= self.ambiguity_ratio <= 1.0:
            raise ValueError("ambiguity_ratio must be in [0, 1]")
        if self.max_levels < 1 or self.scans < 1 or self.max_points < 10:
            raise ValueError("max_levels and scans must be >= 1, max_points >= 10")


@dataclass(frozen=True)
class Relocalisation:
    """The outcome: ``ok``, the pose (x_m, y_m, theta_rad) in the saved map's frame, its score
    (0..1; nan when no pose reached ``min_score``), the best distinct alternative's score (0 if
    none reached the ambiguity level; nan if not searched), why it failed (``reason``, empty when
    ok), the CPU time (s) and the number of scan points used."""

    ok: bool
    pose: np.ndarray
    score: float
    second_score: float
    reason: str
    cpu_s: float
    n_points: int


class GlobalLocaliser:
    """Branch-and-bound global localisation in one saved map (module docstring); the pyramid is
    built once here, each ``localise`` call searches the whole map."""

    def __init__(self, saved: SavedMap, config: RelocaliseConfig | None = None) -> None:
        self.config = config or RelocaliseConfig()
        c = self.config
        self.saved = saved
        self.u8, self.origin_xy = saved.matching_grid(c.field_sigma_cells)
        self.resolution_m = saved.resolution_m
        self._field = self.u8.astype(np.float32) / np.float32(255.0)
        # the coarse grid: f x f blocks of the field, each its maximum (so it bounds the fine one)
        f = self.factor = max(1, int(round(c.search_resolution_m / saved.resolution_m)))
        hf, wf = -(-self.u8.shape[0] // f), -(-self.u8.shape[1] // f)
        blocks = np.zeros((hf * f, wf * f), dtype=np.uint8)
        blocks[: self.u8.shape[0], : self.u8.shape[1]] = self.u8
        self.coarse = np.ascontiguousarray(blocks.reshape(hf, f, wf, f).max(axis=(1, 3)))
        self.coarse_res_m = saved.resolution_m * f
        self.h, self.w = self.coarse.shape
        n_levels = max(1, min(c.max_levels, int(math.ceil(math.log2(max(self.h, self.w, 2)))) + 1))
        self.pad = (1 << (n_levels - 1)) - 1
        padded = np.zeros((self.h + self.pad, self.w + self.pad), dtype=np.uint8)
        padded[self.pad :, self.pad :] = self.coarse
        self.levels = _kernels.max_pool_levels(padded, n_levels)

    def localise(self, pts_base_m: np.ndarray) -> Relocalisation:
        """The base pose in the saved map from scan points (n, 2) m in the base frame."""
        t0 = time.thread_time()
        c = self.config
        res = self.coarse_res_m
        pts = matcher.voxel_filter(np.asarray(pts_base_m, dtype=np.float64).reshape(-1, 2), c.voxel_m)
        if len(pts) > c.max_points:
            pts = pts[:: int(math.ceil(len(pts) / c.max_points))]
        if len(pts) < 10:
            return Relocalisation(
                False, np.zeros(3), 0.0, math.nan, f"only {len(pts)} scan points", time.thread_time() - t0, len(pts)
            )
        step = matcher._angle_step(pts, res)  # noqa: SLF001 - the matcher's own angular step, shared in perceive/slam
        n_a = int(math.ceil(2.0 * math.pi / step))
        step = 2.0 * math.pi / n_a
        cells = _kernels.discretise_scan(np.ascontiguousarray(pts / res), 0.0, 0.0, 0.0, step, n_a, 0, 0)
        n = len(pts)
        min_sum = int(c.min_score * 255.0 * n)
        j, tx, ty, s = _kernels.branch_and_bound_search(
            self.levels, cells, self.pad, self.w, self.h, min_sum, 0, 0, 0, -1, 0
        )
        if s < 0:  # (the best score below the threshold is not searched for: that search prunes nothing)
            return Relocalisation(
                False,
                np.zeros(3),
                math.nan,
                math.nan,
                f"no pose scores {c.min_score:.2f} or more",
                time.thread_time() - t0,
                n,
            )
        coarse_score = s / (255.0 * n)
        # the coarse cell's centre, then the map's resolution: exhaustive +-fine_window_cells and
        # +-one coarse angle step, then Gauss-Newton; the score is the fine one
        coarse = np.array(
            [self.origin_xy[0] + (tx + 0.5) * res, self.origin_xy[1] + (ty + 0.5) * res, wrap_angle(j * step)]
        )
        fine_res = self.resolution_m
        window_m = max(self.config.fine_window_cells, (self.factor + 1) // 2 + 1) * fine_res
        fine = matcher.correlative_match(self._field, self.origin_xy, fine_res, pts, coarse, window_m, step)
        ref = matcher.refine(self._field, self.origin_xy, fine_res, pts, fine.pose, c.refine_iterations)
        pose = ref.pose.copy()
        pose[2] = wrap_angle(pose[2])
        score = float(
            _kernels.score_pose(
                self._field,
                np.ascontiguousarray(pts / fine_res),
                (pose[0] - self.origin_xy[0]) / fine_res,
                (pose[1] - self.origin_xy[1]) / fine_res,
                pose[2],
            )
        )
        if score < c.min_score:
            return Relocalisation(
                False,
                pose,
                score,
                math.nan,
                f"best pose scores {score:.2f} at the map's resolution, below {c.min_score:.2f}",
                time.thread_time() - t0,
                n,
            )
        second = 0.0
        reason = ""
        if c.ambiguity_ratio > 0:
            r_cells = c.ambiguity_distance_m / res
            ex_dj = int(math.floor(math.radians(c.ambiguity_angle_deg) / step))
            alt_min = int(c.ambiguity_ratio * s)  # compared at the coarse resolution, like with like
            _, _, _, s2 = _kernels.branch_and_bound_search(
                self.levels, cells, self.pad, self.w, self.h, alt_min - 1, tx, ty, j, int(r_cells * r_cells), ex_dj
            )
            if s2 >= 0:
                second = s2 / (255.0 * n) * score / coarse_score  # on the fine score's scale
                reason = f"ambiguous: a distinct pose scores {s2 / (255.0 * n):.2f} against {coarse_score:.2f} (coarse)"
        return Relocalisation(not reason, pose, score, second, reason, time.thread_time() - t0, n)


def _finite_or_none(v: float) -> float | None:
    return float(v) if math.isfinite(v) else None


def relocalise_from_scans(
    saved: SavedMap,
    kept: list[tuple[msgs.Odometry, np.ndarray]],
    config: SlamConfig | None = None,
    reloc: RelocaliseConfig | None = None,
    localiser: GlobalLocaliser | None = None,
) -> tuple[Relocalisation, Slam]:
    """Localise in ``saved`` from scans kept with their odometry (``(odometry, base-frame hit
    points)``, oldest first; merged into the last one's frame by odometry) and return the outcome
    with a new ``Slam``: localised, it continues the saved map from the pose found at the last
    kept scan's odometry (``Slam.continue_map``); not localised, it is a new, empty one.
    ``localiser``: one already built on ``saved`` (its pyramid), else one is built here."""
    last = kept[-1][0]
    o = np.array([last.x_m, last.y_m, last.theta_rad])
    merged = np.concatenate(
        [transform_points(relative(o, np.array([od.x_m, od.y_m, od.theta_rad])), p) for od, p in kept]
    )
    r = (localiser if localiser is not None else GlobalLocaliser(saved, reloc)).localise(merged)
    slam = Slam(config)
    if r.ok:
        slam.continue_map(saved, r.pose, last)
    return r, slam


def relocalisation_event(t_s: float, r: Relocalisation, source: str = "slam") -> msgs.Event:
    """``slam.relocalised`` (with the pose, its score and the CPU time) or
    ``slam.relocalisation_failed`` (with the reason)."""
    if r.ok:
        x, y, th = (float(v) for v in r.pose)
        return msgs.Event(
            t_s=t_s,
            kind=msgs.EventKind.SLAM_RELOCALISED,
            source=source,
            detail=f"in the saved map at ({x:.2f}, {y:.2f}) m, {math.degrees(th):.1f} deg; "
            f"score {r.score:.2f}, "
            f"{r.cpu_s * 1e3:.0f} ms",
            data={
                "x_m": x,
                "y_m": y,
                "theta_rad": th,
                "score": r.score,
                "second_score": _finite_or_none(r.second_score),
                "cpu_s": r.cpu_s,
            },
        )
    return msgs.Event(
        t_s=t_s,
        kind=msgs.EventKind.SLAM_RELOCALISATION_FAILED,
        source=source,
        detail=f"not localised in the saved map ({r.reason}); starting a new map",
        data={
            "score": _finite_or_none(r.score),
            "second_score": _finite_or_none(r.second_score),
            "cpu_s": r.cpu_s,
            "reason": r.reason,
        },
    )


class RelocalisingSlam:
    """``Slam`` for a returning session: the first ``config.scans`` scans are kept, the robot is
    localised in ``saved`` with them, then SLAM continues the saved map from the found pose (or,
    not localised, starts a new map). Same ``update``/``occupancy`` as ``Slam``; anything else
    is the inner ``Slam``'s once it exists (``slam``). ``on_event`` hears the outcome."""

    def __init__(
        self,
        saved: SavedMap,
        config: SlamConfig | None = None,
        reloc: RelocaliseConfig | None = None,
        on_event: Callable[[msgs.Event], None] | None = None,
    ) -> None:
        self.config = config or SlamConfig()
        self.reloc_config = reloc or RelocaliseConfig()
        self.saved = saved
        self.on_event = on_event
        self.slam: Slam | None = None
        self.result: Relocalisation | None = None
        self._points = Slam(self.config)._scan_points  # noqa: SLF001 - the SLAM's own reading of a scan
        self._kept: list[tuple[msgs.LaserScan, msgs.Odometry, np.ndarray]] = []
        self._saved_grid: OccupancyGrid | None = None

    @property
    def localised(self) -> bool:
        return self.result is not None and self.result.ok

    def update(self, scan: msgs.LaserScan, odom: msgs.Odometry) -> msgs.Pose2D:
        if self.slam is not None:
            return self.slam.update(scan, odom)
        pts, hit = self._points(scan)
        o = np.array([odom.x_m, odom.y_m, odom.theta_rad])
        self._kept.append((scan, odom, pts[hit]))
        if len(self._kept) < self.reloc_config.scans:
            # not placed yet: the odometry's pose in a provisional frame
            return msgs.Pose2D(scan.t_s, float(o[0]), float(o[1]), float(o[2]))
        self.result, self.slam = r, slam = relocalise_from_scans(
            self.saved, [(od, p) for _, od, p in self._kept], self.config, self.reloc_config
        )
        self._emit(relocalisation_event(scan.t_s, r))
        kept, self._kept = self._kept, []
        if r.ok:  # the pose found is the last kept scan's: continue from it
            return slam.update(scan, odom)
        pose = None
        for s, od, _ in kept:  # a new map from the first scan on
            pose = slam.update(s, od)
        assert pose is not None
        return pose

    def occupancy(self) -> OccupancyGrid:
        if self.slam is not None:
            return self.slam.occupancy()
        if self._saved_grid is None:
            self._saved_grid = self.saved.occupancy()
        return self._saved_grid

    def saved_map(self) -> SavedMap:
        """The map to keep: the inner SLAM's, or the saved one untouched if SLAM never started
        (or mapped nothing)."""
        m = self.slam.saved_map() if self.slam is not None else None
        return m if m is not None else self.saved

    def _emit(self, ev: msgs.Event) -> None:
        if self.on_event is not None:
            self.on_event(ev)

    def __getattr__(self, name: str) -> Any:
        slam = self.__dict__.get("slam")
        if slam is None:
            raise AttributeError(f"{name} (SLAM has not started: the robot is not localised yet)")
        return getattr(slam, name)
