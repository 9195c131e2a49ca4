"""The cognition node: the cognitive platform fed from the bus, used by the operator node.

* **Perceptual system** (Fig. 10): free-space samples of the *current* map — the SLAM map as it is
  built (``slam/map``), so the perceptual GNG grows with the explored map — or, with
  ``map_source="world"``, the simulated world's true map. The robot's place is the SLAM pose
  (``slam/pose``) or the world's ground truth, in the same frame as the map.
* **Action system** (Fig. 11): the operator's normalised centre of gravity while driving.
* ``step``/``prediction`` have the shape the operator node expects of its ``cognition``.
* ``snapshots`` keeps the platform's state at several moments for the report.
* **Prediction scores** (``learn/scoring.py``): in every session the platform's prediction is
  scored, causally and held out, against the session-mean lean and a k-NN regression from place
  to lean over the same samples; ``prediction_scores()``.
* **The three uses** get what they need in the prediction it returns (``msgs.LeanPrediction``):
  the lean usually made here; the one at the place the robot will reach after the operator's
  response time (measured in the session's calibration: ``learn/reaction.py``, from the
  instructions the display showed and the centre of gravity); and the one on the way to the operator's attentional
  point (gaze
  fixations, I-VT, projected through the camera model onto the floor and into the map:
  ``perceive/attention.py``), which also primes the perceptual neurons there.
"""

from __future__ import annotations

import bisect
import itertools
import math
from collections import deque
from typing import Any

import numpy as np

from pacavatar.bus import keys
from pacavatar.learn.platform import CognitionConfig, CognitionState, CognitivePlatform, lean_prediction
from pacavatar.learn.reaction import ReactionTimeEstimator
from pacavatar.learn.scoring import PredictionScorer
from pacavatar.msgs import (
    CenterOfGravity,
    Event,
    EventKind,
    GazeSample,
    LeanPrediction,
    PerceptualGraph,
    Phase,
    Pose2D,
    SlamMap,
)
from pacavatar.perceive.attention import fixation_to_map
from pacavatar.perceive.camera_model import CameraModel
from pacavatar.perceive.freespace import FreeSpaceConfig, free_space, sample_free
from pacavatar.perceive.gaze import IVTFilter

__all__ = ["CognitionNode"]

_NO_PREDICTION = LeanPrediction(0.0, 0.0, 0.0)  # (immutable: one object for every "nothing known")
_SESSION_JUMP_M = 0.5  # consecutive samples farther apart than this (0.1 s of driving) belong to two sessions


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
        platform: CognitivePlatform | None = None,
        camera: CameraModel | None = None,
        attention_hold_s: float = 1.5,
        prior_from_samples: bool = False,
        prior_effective: bool = False,
        prior_agreement: bool = False,
    ) -> None:
        if map_source not in ("slam", "world"):
            raise ValueError(f"map_source must be 'slam' or 'world', got {map_source!r}")
        if map_source == "world" and world is None:
            raise ValueError("map_source='world' needs the world")
        self.platform = platform if platform is not None else CognitivePlatform(config or CognitionConfig(), seed=seed)
        self.scorer = PredictionScorer(history=self.platform.association_samples)
        self.reaction = ReactionTimeEstimator()
        self.camera = camera if camera is not None else CameraModel()
        self.attention_hold_s = attention_hold_s
        self.attention: tuple[float, np.ndarray] | None = None  # (t_s of the fixation's end, map xy)
        self.n_attentional_points = 0
        self._ivt = IVTFilter()
        self._gaze_buf: list[GazeSample] = []
        self._poses: deque[tuple[float, float, float, float]] = deque(maxlen=100)  # t, x, y, theta
        self._poses_sorted = True  # their times ascending (a session's clock): _pose_near bisects them
        self._next_ahead_t = -math.inf
        self._ahead: LeanPrediction | None = None  # the last predictions ahead (10 Hz)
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
        self._mask_of: tuple[np.ndarray, float, Any, np.ndarray] | None = None  # grid data, res, origin -> mask
        # the perceptual GNG on the bus for the display and the waypoint planner (mapnav)
        self._graph_t = -math.inf
        self._recent_attention: deque[np.ndarray] = deque(maxlen=self.graph_attention_points)
        self._calibrating = False  # an instruction other than drive is showing (operator.phase events)
        self.new_frames = 0  # how often the places were dropped for a new map frame (new_map_frame)
        self._prior: CognitivePlatform | None = None  # the model as this session started (see _prior_at)
        self._prior_taken = False
        # (samples, mass per pass, sigma, each sample's session or None): see _take_prior_samples
        self._prior_samples: tuple[np.ndarray, float, float, np.ndarray | None] | None = None
        # (b)'s prior from the (place, lean) samples earlier sessions left (SensitivityConfig.prior_from_samples,
        # passed by nodes/assembly.py) instead of the association's weights; see _prior_at
        self.prior_from_samples = prior_from_samples
        # ... with the turn lean (b) fed forward added back to each sample's lean, and a confidence from
        # the agreement of the sessions (SensitivityConfig.prior_effective / prior_agreement); see _take_prior_samples
        self.prior_effective = prior_effective
        self.prior_agreement = prior_agreement
        self._feedforward: Any = None  # what reports the turn lean (b) fed forward (follow_feedforward)
        # that turn lean at each of the platform's (place, lean) samples, the newest last (saved: state_dict)
        self._fed: deque[float] = deque(maxlen=self.platform.association_samples.maxlen)

    graph_period_s = 1.0
    """How often (session clock) the perceptual GNG goes out on ``cognition/graph``."""
    graph_attention_points = 20
    """How many of the latest attentional points go with it."""

    @property
    def topics(self) -> tuple[str, ...]:
        """What the node listens to on the bus: the map and place of its ``map_source`` (not the
        other one's 50 Hz poses, which it would only drop), gaze, the centre of gravity, events."""
        place = (keys.SLAM_MAP, keys.SLAM_POSE) if self.map_source == "slam" else (keys.WORLD_POSE,)
        return (*place, keys.OPERATOR_GAZE, keys.OPERATOR_COG, keys.EVENTS)

    # -- bus inputs -------------------------------------------------------------------------------
    def _pose(self, msg: Pose2D) -> None:
        self.place = np.array([msg.x_m, msg.y_m])
        if self._poses and not msg.t_s >= self._poses[-1][0]:
            self._poses_sorted = False  # (until the poses are cleared: _pose_near searches them all)
        self._poses.append((msg.t_s, msg.x_m, msg.y_m, msg.theta_rad))

    def on_message(self, topic: str, msg: Any) -> None:
        if topic == keys.OPERATOR_GAZE and isinstance(msg, GazeSample):
            self._gaze_buf.append(msg)
            return
        if topic == keys.OPERATOR_COG:
            # the response time is measured in the calibration only (nodes/assembly.py CogGate holds the
            # 100 Hz samples back while driving)
            if self._calibrating and isinstance(msg, CenterOfGravity) and msg.valid:
                self.reaction.cog(msg.t_s, msg.x_m, msg.y_m)
            return
        if topic == keys.EVENTS and isinstance(msg, Event) and msg.kind == "operator.phase":
            self.reaction.phase(msg.t_s, msg.detail, float(msg.data.get("duration_s", math.inf)))
            self._calibrating = msg.detail != Phase.DRIVE  # when ReactionTimeEstimator.cog listens
            return
        if topic == keys.EVENTS and isinstance(msg, Event) and msg.kind == EventKind.SLAM_RELOCALISATION_FAILED:
            self.new_map_frame(msg.t_s, msg.detail)
            return
        if topic == keys.SLAM_MAP and isinstance(msg, SlamMap) and self.map_source == "slam":
            self._last_map = msg
            mask = self._free_mask(msg.grid)
            if mask.any():
                self.platform.observe_free_space(sample_free(msg.grid, self.samples_per_map, self.rng, mask=mask))
        elif topic == keys.SLAM_POSE and isinstance(msg, Pose2D) and self.map_source == "slam":
            self._pose(msg)
            self._publish_graph(msg.t_s)
        elif topic == keys.WORLD_POSE and isinstance(msg, Pose2D) and self.map_source == "world":
            self._pose(msg)
            self._publish_graph(msg.t_s)
            if msg.t_s - self._world_fed >= 2.0:
                self._world_fed = msg.t_s
                self.platform.observe_free_space(self.world.free_points(self.samples_per_map, self.rng))

    def _free_mask(self, grid: Any) -> np.ndarray:
        """``free_space`` of the grid, the last mask again for a grid equal to the last one (about a
        third of SLAM's maps in a default session: the robot stands while the operator calibrates)."""
        m = self._mask_of
        if m is None or m[1] != grid.resolution_m or m[2] != grid.origin_xy or not np.array_equal(m[0], grid.data):
            m = self._mask_of = (grid.data.copy(), grid.resolution_m, grid.origin_xy, free_space(grid, self._fs))
        return m[3]

    def new_map_frame(self, t_s: float, why: str) -> int:
        """The robot was not localised in the saved map (``slam.relocalisation_failed``): its SLAM
        goes on in a frame of its own, so the places learnt in the saved map's frame would sit at
        the wrong places. They are dropped and a fresh perceptual GNG learns the new map
        (``CognitivePlatform.new_perception``); the operator's leans (the action GNG) and the
        response time stay; ``cognition.new_perception`` on ``events`` says why. Each call is a new
        frame (the live operator also calls it for a restarted robot); returns how many places went."""
        self.new_frames += 1
        dropped = self.platform.new_perception(seed=int(self.rng.integers(1 << 32)))
        self.place = None
        self._poses.clear()
        self._poses_sorted = True
        self.attention = None
        self._recent_attention.clear()
        self._last_map = None
        self._graph_t = -math.inf
        # the frozen copy of the loaded model (anticipation's prior) holds the same places in the old frame
        self._prior = None
        self._prior_samples = None
        self._prior_taken = True
        self._fed.clear()  # (with the platform's samples)
        if self.publish is not None:
            detail = f"{dropped} places learnt in the saved map's frame dropped: a fresh perceptual GNG ({why})"
            data = {"places_dropped": dropped, "action_nodes": self.platform.action.n_nodes}
            self.publish(
                keys.EVENTS,
                Event(t_s=t_s, kind=EventKind.COGNITION_NEW_PERCEPTION, detail=detail, source="cognition", data=data),
            )
        return dropped

    # -- the operator node's cognition -------------------------------------------------------------
    def step(self, t_s: float, robot_xy: Any, cog_nxy: np.ndarray) -> Any:
        g = self._gaze_buf
        if g and g[-1].t_s - g[0].t_s >= 0.5:  # (the batch _take_gaze waits for, checked here: 50 Hz)
            self._take_gaze()
        attention = (
            self.attention[1]
            if self.attention is not None and t_s - self.attention[0] <= self.attention_hold_s
            else None
        )
        if not self._prior_taken:
            self._take_prior()
        reread = t_s >= self._next_ahead_t  # the places ahead move slowly: re-read them at 10 Hz
        # between re-reads the platform builds the prediction with the last ones in (one LeanPrediction
        # and one CognitionState a step, not two of each); a re-read needs the stepped platform, which
        # reads the prediction at the places ahead right after the step, in the same kernel call
        if reread:
            tau = self.reaction.reaction_s
            places = self._places_ahead(tau, attention)
            state = self.platform.step(t_s, self.place, cog_nxy, attention, read_at=places, observe_lean=True)
        else:
            state = self.platform.step(t_s, self.place, cog_nxy, attention, carry=self._ahead, observe_lean=True)
        p = state.prediction
        samples = self.platform.association_samples
        last = samples[-1] if samples else None
        self.scorer.record(t_s, self.place, cog_nxy, (p.nx, p.ny))  # (it takes the lean's two values as floats)
        if samples and samples[-1] is not last:  # a new (place, lean) sample: what (b) fed forward with it
            ff = self._feedforward
            self._fed.append(0.0 if ff is None else float(ff.fed_forward_nx))
        if reread:
            self._next_ahead_t = t_s + 0.1
            self._ahead = a = self._anticipate(p, tau, places, self.platform.read_out)
            if a is not None and a.nx is p.nx and a.ny is p.ny and a.confidence is p.confidence:
                p = a  # (the anticipation already holds this step's prediction in front: it is the merge)
                state = CognitionState(state.t_s, state.neuron_ids, state.spikes, state.active_perceptual,
                                       state.active_action, p)  # fmt: skip
            elif a is not None:
                p = lean_prediction(p.nx, p.ny, p.confidence, a.ahead_nx, a.ahead_ny, a.ahead_confidence,
                                   a.target_nx, a.target_ny, a.target_confidence, a.reaction_s,
                                   a.prior_ahead_nx, a.prior_ahead_ny, a.prior_ahead_confidence,
                                   a.prior_target_nx, a.prior_target_ny, a.prior_target_confidence)  # fmt: skip
                # (the state's fields by position: dataclasses.replace costs more than the platform's step)
                state = CognitionState(state.t_s, state.neuron_ids, state.spikes, state.active_perceptual,
                                       state.active_action, p)  # fmt: skip
        if not self.trace or t_s - self.trace[-1][0] >= 0.1:
            pf = self.platform
            self.trace.append((t_s, p.nx, p.ny, p.confidence, pf.perceptual.n_nodes, pf.action.n_nodes))
        while self.snapshot_times_s and t_s >= self.snapshot_times_s[0]:
            self.snapshot_times_s.pop(0)
            self.take_snapshot(t_s)
        return state

    def _take_gaze(self) -> None:
        """Gaze samples -> I-VT fixations -> attentional points on the floor, in the map."""
        if not self._gaze_buf or not self._poses:
            return
        if self._gaze_buf[-1].t_s - self._gaze_buf[0].t_s < 0.5:
            return  # the filter runs on batches of about 0.5 s
        fixations = self._ivt.push(self._gaze_buf)
        self._gaze_buf = []
        if not fixations:
            return
        for f in fixations:
            pose = self._pose_near(0.5 * (f.start_s + f.end_s))  # the robot when it was seen
            xy = fixation_to_map(f.x, f.y, self.camera, pose[1:])
            if xy is not None:
                self.attention = (f.end_s, xy)
                self.n_attentional_points += 1
                self._recent_attention.append(xy)

    def _pose_near(self, tm: float) -> tuple[float, float, float, float]:
        """The kept pose nearest in time to ``tm``, the first of equally near ones (``argmin`` of
        ``|t - tm|``): with ascending times the nearest is beside the bisection point, found without
        converting the 100 poses to an array per gaze batch."""
        q = self._poses
        if not (self._poses_sorted and math.isfinite(tm)):
            poses = np.array(q)  # (n, 4) t, x, y, theta
            return tuple(poses[int(np.argmin(np.abs(poses[:, 0] - tm)))].tolist())
        ts = [p[0] for p in q]
        i = bisect.bisect_left(ts, tm)  # ts[i - 1] < tm <= ts[i]
        if i == len(ts):
            i = bisect.bisect_left(ts, ts[-1])
        elif i > 0 and abs(ts[i - 1] - tm) <= abs(ts[i] - tm):
            i = bisect.bisect_left(ts, ts[i - 1])  # (the first of equal times)
        d = abs(ts[i] - tm)
        while i > 0 and abs(ts[i - 1] - tm) == d:  # (earlier times as near once rounded: argmin's first)
            i -= 1
        return q[i]

    # -- the perceptual GNG on the bus (mapnav: the display's map, the waypoint planner's roadmap) --
    def _publish_graph(self, t_s: float) -> None:
        """``cognition/graph`` every ``graph_period_s``: the GNG's nodes and edges and the latest
        attentional points, in the frame the GNG learns in (``map``: SLAM's; ``world``: the true map)."""
        if self.publish is None or t_s - self._graph_t < self.graph_period_s:
            return
        self._graph_t = t_s
        gng = self.platform.perceptual
        nodes = gng.nodes.reshape(-1, 2) if gng.n_nodes else np.zeros((0, 2))
        att = np.array(self._recent_attention, dtype=np.float64).reshape(-1, 2)
        frame = "map" if self.map_source == "slam" else "world"
        self.publish(keys.COGNITION_GRAPH, PerceptualGraph(t_s, frame, nodes, gng.edges, att))

    def _motion(self) -> tuple[float, float, float]:
        """Heading, speed (m/s) and turn rate (rad/s) of the robot over the last ~0.5 s of poses."""
        t1, x1, y1, th1 = self._poses[-1]
        # the oldest pose within 0.5 s (the newest one always is), from the newest back: a few poses, not 100
        t0, x0, y0, th0 = t1, x1, y1, th1
        for q in reversed(self._poses):
            if t1 - q[0] > 0.5:
                break
            t0, x0, y0, th0 = q
        dt = t1 - t0
        if dt <= 0.0:
            return th1, 0.0, 0.0
        v = (math.cos(th1) * (x1 - x0) + math.sin(th1) * (y1 - y0)) / dt
        dth = math.atan2(math.sin(th1 - th0), math.cos(th1 - th0))
        return th1, v, dth / dt

    def _places_ahead(self, tau: float, attention: np.ndarray | None) -> tuple[tuple[float, float], ...]:
        """Where the robot will be after the response time ``tau``: straight on along its current
        motion (ahead), then, with an attentional point in front, at the same path length along the
        pure-pursuit arc toward it (target); nothing without a response time or a place."""
        if not (math.isfinite(tau) and self._poses and self.place is not None):
            return ()
        th, v, w = self._motion()
        s = max(0.0, v) * tau  # path length the robot covers within the reaction time
        x, y = self.place
        # (the places as tuples: at 10 Hz two small arrays cost more than the arithmetic)
        if abs(w * tau) > 1e-6:
            r = v / w
            ahead = (x + r * (math.sin(th + w * tau) - math.sin(th)), y - r * (math.cos(th + w * tau) - math.cos(th)))
        else:
            ahead = (x + s * math.cos(th), y + s * math.sin(th))
        if attention is not None:
            c, sn = math.cos(th), math.sin(th)
            dx, dy = attention[0] - x, attention[1] - y
            fx, fy = c * dx + sn * dy, -sn * dx + c * dy  # attended point in the robot frame
            d2 = fx * fx + fy * fy
            if d2 > 1e-4 and fx > 0.0:
                k = 2.0 * fy / d2
                phi = k * s
                if abs(phi) > 1e-6:
                    lx, ly = math.sin(phi) / k, (1.0 - math.cos(phi)) / k
                else:
                    lx, ly = s, 0.0
                return ahead, (x + c * lx - sn * ly, y + sn * lx + c * ly)
        return (ahead,)

    def _anticipate(self, p: LeanPrediction, tau: float, places: tuple[tuple[float, float], ...],
                    read: tuple[LeanPrediction, ...]) -> LeanPrediction | None:  # fmt: skip
        """The predictions after the response time at ``_places_ahead``'s places (``read``: the
        platform's at them, read after this step), with the loaded model's there (``_prior_at``),
        built once (``lean_prediction``); None without a place ahead."""
        if not places:
            return None
        a = read[0]
        pa = self._prior_at(places[0])
        if len(places) > 1:
            g = read[1]
            pg = self._prior_at(places[1])
            return lean_prediction(p.nx, p.ny, p.confidence, a.nx, a.ny, a.confidence, g.nx, g.ny, g.confidence,
                                   tau, pa.nx, pa.ny, pa.confidence, pg.nx, pg.ny, pg.confidence)  # fmt: skip
        return lean_prediction(p.nx, p.ny, p.confidence, a.nx, a.ny, a.confidence, 0.0, 0.0, 0.0, tau, pa.nx, pa.ny,
                               pa.confidence)  # fmt: skip

    # -- the model as the session started (cogbenefit: the anticipation's feedforward) -------------
    def _take_prior(self) -> None:
        """At the first driving step: freeze a copy of the platform if it carries earlier sessions."""
        self._prior_taken = True
        pf = self.platform
        if len(pf.association_samples):
            meta, arrays = pf.state_dict()
            arrays = {k: np.array(v, copy=True) for k, v in arrays.items()}
            self._prior = CognitivePlatform.from_state(meta, arrays, pf.config)
            if self.prior_from_samples:
                self._take_prior_samples(arrays["association_samples"])

    def _take_prior_samples(self, samples: np.ndarray) -> None:
        """The earlier sessions' (x, y, nx, ny) samples (every 0.1 s of driving) and the kernel mass
        one pass over a place leaves: ``sqrt(2 pi) sigma`` over the mean path length between samples.
        With ``prior_effective`` each sample's turn lean gets back what (b) fed forward with it (``_fed``,
        aligned from the newest sample; 0 for samples a model from before kept without it): the steering
        the place took, not only the operator's share of it, which shrinks where the feedforward already
        turns. The sessions are told apart by the jump from one's end to the next one's start."""
        s = np.array(samples, dtype=np.float64).reshape(-1, 4)
        if self.prior_effective and self._fed and len(s):
            m = min(len(self._fed), len(s))
            s[len(s) - m :, 2] += np.fromiter(itertools.islice(reversed(self._fed), m), np.float64, m)[::-1]
        s = s[np.all(np.isfinite(s), axis=1)]
        if not len(s):
            return
        step = np.hypot(np.diff(s[:, 0]), np.diff(s[:, 1]))
        session = np.concatenate([[0], np.cumsum(step >= _SESSION_JUMP_M)]).astype(np.intp)
        step = step[step < _SESSION_JUMP_M]  # (not the jump from one session's end to the next one's start)
        mean_step = float(step.sum()) / len(s) if len(s) > 1 else 0.0
        if mean_step <= 0.0:
            return
        sigma = self.platform.config.place_sigma_m
        sessions = session if self.prior_agreement and session[-1] > 0 else None
        self._prior_samples = (s, math.sqrt(2.0 * math.pi) * sigma / mean_step, sigma, sessions)

    def _prior_at(self, xy: np.ndarray | tuple[float, float]) -> LeanPrediction:
        """The association alone at ``xy`` in a frozen copy of the platform as it was loaded: the
        lean earlier sessions made there. The live association keeps a place's last few spikes
        (about a second of driving over it), so by the time the robot is there it holds this
        session's lean; the copy keeps what was learnt before. Nothing (confidence 0) in a first
        session, i.e. when the platform starts with no (place, lean) samples. With
        ``prior_from_samples``: the (place, lean) samples earlier sessions left (``_prior_from_samples``)."""
        if self._prior is None:
            return _NO_PREDICTION
        if self._prior_samples is not None:
            return self._prior_from_samples(xy, *self._prior_samples)
        return self._prior.predict(xy, activity=False)

    @staticmethod
    def _prior_from_samples(xy: np.ndarray | tuple[float, float], s: np.ndarray, mass_per_pass: float, sigma: float,
                            sessions: np.ndarray | None = None) -> LeanPrediction:  # fmt: skip
        """The lean earlier sessions made around ``xy``: the mean of their samples weighted by the
        place code's own kernel, ``exp(-d^2 / (2 place_sigma_m^2))``; its confidence from how often
        they drove there, ``n / (n + 1)`` with ``n`` the kernel mass over one pass's: 1/2 after one
        pass, 2/3 after two (the habit of a place from n passes shrunk toward no feedforward, each
        pass counted as uncertain as the habit is large). Cost: one pass over the samples per read
        (about 440 per minute of driving kept).

        With ``sessions`` (each sample's session, ``prior_agreement``): the same shrinkage,
        ``m^2 / (m^2 + SE^2)`` with ``SE^2 = var / n``, but the pass-to-pass variance ``var`` of the turn
        lean ``m`` is measured where two or more sessions drove: ``var = (m^2 + k s^2) / k``, ``s^2`` the
        kernel-mass-weighted spread of the sessions' own means about ``m`` and ``k = (sum M_j)^2 / sum
        M_j^2`` the effective number of sessions there (``M_j`` session j's kernel mass); the count
        rule's guess ``m^2`` is one pseudo-pass. One session (``k = 1``, ``s = 0``): ``n / (n + 1)``
        again; sessions that agree: toward 1; sessions that disagree: toward 0."""
        d2 = (s[:, 0] - xy[0]) ** 2 + (s[:, 1] - xy[1]) ** 2
        w = np.exp(-d2 / (2.0 * sigma * sigma))
        mass = float(w.sum())
        if mass <= 1e-12:
            return LeanPrediction(0.0, 0.0, 0.0)
        n = mass / mass_per_pass
        mx = float(w @ s[:, 2]) / mass
        conf = n / (n + 1.0)
        if sessions is not None:
            mj = np.bincount(sessions, weights=w)
            used = mj > 1e-12 * mass
            k = mass * mass / float(mj @ mj)
            means = np.bincount(sessions, weights=w * s[:, 2])[used] / mj[used]
            s2 = float(mj[used] @ (means - mx) ** 2) / mass
            m2 = mx * mx
            se2 = (m2 + k * s2) / (k * n)
            conf = m2 / (m2 + se2) if m2 + se2 > 0.0 else 0.0
        return LeanPrediction(mx, float(w @ s[:, 3]) / mass, conf)

    def follow_feedforward(self, source: Any) -> None:
        """``source.fed_forward_nx``: the turn lean (b) added at the last control step
        (``SensitivityControl``); each (place, lean) sample keeps it (``prior_effective``)."""
        self._feedforward = source

    def state_dict(self) -> dict[str, Any]:
        """The node's own part of the model folder (``cognition.json``): the turn lean (b) fed
        forward with each of the platform's (place, lean) samples, the newest last."""
        return {"fed_forward_nx": [float(v) for v in self._fed]}

    def load_state_dict(self, state: dict[str, Any]) -> None:
        """Takes what ``state_dict`` gave; a value that is not a list of finite numbers is dropped."""
        fed = state.get("fed_forward_nx", []) if isinstance(state, dict) else []
        ok = isinstance(fed, list) and all(isinstance(v, (int, float)) and math.isfinite(v) for v in fed)
        self._fed.clear()
        if ok:
            self._fed.extend(float(v) for v in fed)

    def prediction_scores(self) -> dict[str, float]:
        """The session's causal, held-out prediction scores (``learn/scoring.py``): keys
        ``prediction_rmse``, ``constant_rmse``, ``knn_rmse`` (NaN when nothing was scored) and
        ``n_scored``."""
        return self.scorer.scores()

    @staticmethod
    def prediction(state: Any) -> Any:
        return CognitivePlatform.prediction(state)

    def take_snapshot(self, t_s: float) -> None:
        self.snapshots.append(
            (t_s, self.platform.snapshot(), None if self.place is None else self.place.copy(), self._last_map)
        )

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
            "reaction_s": float(self.reaction.reaction_s),
            "attentional_points": float(self.n_attentional_points),
            **{k: float(v) for k, v in self.platform.activity().items()},
            **{k: float(v) for k, v in self.prediction_scores().items()},
        }
