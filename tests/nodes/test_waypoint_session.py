"""The waypoint mode end to end in a lockstep session: the simulated patient stops leaning and
looks at a spot on the floor ahead; the robot drives there by itself and stops within the
tolerance; a lean beyond the dead zone cancels the next target and returns to leaning."""

from __future__ import annotations

import math
from pathlib import Path

import numpy as np
import pytest

from pacavatar.bus import keys
from pacavatar.config import SessionConfig, SystemConfig
from pacavatar.msgs import EventKind, PerceptualGraph
from pacavatar.nodes.session import Session
from pacavatar.record.reader import read_messages

DRIVE_T0 = 16.0  # the one-round calibration (calib_lean_holds=1): 1 + 4 + 4 x 2.5 + 1 s
TARGET_UV = (0.6, 0.35)  # a spot on the floor about 0.6 m ahead, a little right


def run_script(script: list[tuple[float, str]], duration_s: float, mcap: Path | None = None):
    """A session with a pace hook that, at the given times, tells the patient to sit still
    (``still``) or to drive by leaning again (``lean``), or sets the target (``target``)."""
    cfg = SystemConfig(
        session=SessionConfig(
            calib_lean_holds=1, duration_s=duration_s, devices="sim", gaze="none", record_camera=False
        )
    )
    s = Session(cfg, mcap_path=mcap)
    log: dict[str, list] = {"target_poses": []}
    todo = list(script)
    seen: list[tuple[str, object]] = []
    s.bus.subscribe(keys.EVENTS, lambda t, ev: seen.append((ev.kind, ev)))
    graphs: list[PerceptualGraph] = []
    s.bus.subscribe(keys.COGNITION_GRAPH, lambda t, g: graphs.append(g))
    cmds: list[tuple[float, int, int]] = []
    s.bus.subscribe(keys.BASE_CMD, lambda t, c: cmds.append((c.t_s, c.right_pwm, c.left_pwm)))

    def pace(now_s: float, next_s: float) -> None:
        while todo and now_s >= todo[0][0]:
            _t, what = todo.pop(0)
            if what == "still":
                s.patient.instruct("neutral")
            elif what == "lean":
                s.patient.instruct("drive")
            elif what == "target":
                log["target_poses"].append(s.world.pose())
                s.operator.set_waypoint(*TARGET_UV)

    r = s.run(pace=pace)
    return s, r, seen, graphs, np.array(cmds), log


@pytest.mark.slow
def test_the_robot_drives_to_the_gaze_target_and_a_lean_cancels_the_next(tmp_path: Path) -> None:
    t_target = DRIVE_T0 + 4.0
    script = [(DRIVE_T0 + 2.0, "still"), (t_target, "target"), (t_target + 12.0, "target"), (t_target + 13.0, "lean")]
    mcap = tmp_path / "s.mcap"
    s, r, seen, graphs, cmds, log = run_script(script, t_target + 17.0, mcap)
    kinds = [k for k, _ in seen if k.startswith("waypoint.")]
    assert kinds[:3] == [EventKind.WAYPOINT_MODE, EventKind.WAYPOINT_SET, EventKind.WAYPOINT_REACHED], kinds
    set_ev = next(ev for k, ev in seen if k == EventKind.WAYPOINT_SET)
    reached = next(ev for k, ev in seen if k == EventKind.WAYPOINT_REACHED)
    assert reached.t_s - set_ev.t_s < 12.0
    assert reached.data["error_m"] <= s.operator.waypoint.config.goal_tolerance_m
    # the robot really went there: in the world, it moved forward by about the projected distance
    cam = s.operator.camera_model
    fwd, left = (float(a) for a in cam.image_to_ground(*TARGET_UV))
    p0 = log["target_poses"][0]
    p1 = next(p for p in s.metrics.pose_array() if p[0] >= reached.t_s)
    moved = math.hypot(p1[1] - p0.x_m, p1[2] - p0.y_m)
    assert moved == pytest.approx(math.hypot(fwd, left), abs=0.2)
    assert r.metrics.collisions == 0
    p2 = next(p for p in s.metrics.pose_array() if p[0] >= reached.t_s + 2.0)
    assert math.hypot(p2[1] - p1[1], p2[2] - p1[2]) < 0.02  # and stays there
    # the second target, then the patient leans: cancelled, back to lean, and the leans drive again
    assert kinds[3:6] == [EventKind.WAYPOINT_SET, EventKind.WAYPOINT_CANCELLED, EventKind.WAYPOINT_MODE], kinds
    cancel = [ev for k, ev in seen if k == EventKind.WAYPOINT_CANCELLED][0]
    assert "leaned" in cancel.detail and cancel.t_s > t_target + 13.0
    assert s.operator.waypoint.mode == "lean"
    after = cmds[cmds[:, 0] > cancel.t_s + 1.0]
    assert np.abs(after[:, 1:]).max() > 20
    # the perceptual GNG went out on the bus at about 1 Hz, in the SLAM map's frame
    assert len(graphs) >= 0.8 * (t_target + 17.0) and graphs[-1].frame_id == "map"
    assert len(graphs[-1].nodes) > 10 and len(graphs[-1].edges) > 10
    # all of it is in the recording and reads back
    rec: dict[str, list] = {keys.EVENTS: [], keys.OPERATOR_WAYPOINT: [], keys.COGNITION_GRAPH: []}
    for topic, msg in read_messages(mcap, list(rec)):
        rec[topic].append(msg)
    assert [e.kind for e in rec[keys.EVENTS] if e.kind.startswith("waypoint.")] == kinds
    states = [m["state"] for m in rec[keys.OPERATOR_WAYPOINT]]
    assert states[:3] == ["idle", "following", "reached"] and "cancelled" in states
    following = next(m for m in rec[keys.OPERATOR_WAYPOINT] if m["state"] == "following")
    assert following["via"] == "direct" and len(following["path"]) == 2
    g = rec[keys.COGNITION_GRAPH][-1]
    assert isinstance(g, PerceptualGraph) and np.array_equal(g.nodes, graphs[-1].nodes)
    assert g.edges.dtype == np.int64 and g.edges.shape == graphs[-1].edges.shape


def test_watch_queues_the_pages_mode_and_target_to_the_session_thread() -> None:
    """The page's LEAN/WAYPOINT and a target on the floor reach the operator node on the session
    thread (the pace hook), not on the server's; a target before driving is refused with a reason."""
    from pacavatar.nodes.watch import PacedSession, WatchConfig
    from pacavatar.ui.hub import DisplayHub

    cfg = SystemConfig(
        session=SessionConfig(calib_lean_holds=1, duration_s=2.0, devices="sim", run_slam=False, run_cognition=False)
    )
    session = Session(cfg)
    hub = DisplayHub()
    p = PacedSession(session, hub, WatchConfig(speed=100.0))
    assert hub.request_mode("waypoint") and hub.request_waypoint(0.5, 0.7)
    assert session.operator.waypoint.mode == "lean"  # queued, not run on this thread
    seen: list = []
    session.bus.subscribe(keys.EVENTS, lambda t, ev: seen.append(ev))
    p.pace(0.0, 0.01)
    assert session.operator.waypoint.mode == "waypoint"
    kinds = [ev.kind for ev in seen]
    assert kinds == [EventKind.WAYPOINT_MODE, EventKind.WAYPOINT_NO_PATH]
    assert seen[-1].detail == "not driving yet"
    assert hub.status()["waypoint"]["mode"] == "waypoint"
    with pytest.raises(ValueError, match="mode must be one of"):
        hub.request_mode("hover")  # refused at the hub (the server answers 422): nothing is queued
    p.pace(0.01, 0.02)
    assert session.operator.waypoint.mode == "waypoint"


BOX_COURSE = str(Path(__file__).parent / "data" / "room_box.toml")  # a test course: a low box ahead


@pytest.mark.slow
def test_the_robot_goes_round_a_box_over_the_perceptual_gng() -> None:
    """A target beyond a box, a little to the side: the straight way grazes the box, so the path
    goes over the GNG the cognition node learnt from the SLAM map; the robot gets there without
    touching the box."""
    target = np.array([2.5, 2.0])  # world; the box spans x 1.85..2.15, y 1.35..1.65; the start (1.0, 1.5, 0)
    cfg = SystemConfig(
        session=SessionConfig(
            calib_lean_holds=1, duration_s=40.0, devices="sim", gaze="none", scenario=BOX_COURSE, record_camera=False
        )
    )
    s = Session(cfg)
    seen: list = []
    s.bus.subscribe(keys.EVENTS, lambda t, ev: seen.append(ev) if ev.kind.startswith("waypoint.") else None)
    done: set[str] = set()

    def pace(now_s: float, next_s: float) -> None:
        if now_s >= DRIVE_T0 + 0.05 and "still" not in done:
            done.add("still")
            s.patient.instruct("neutral")  # before the first lean: the robot stays at the start
        if now_s >= 24.0 and "target" not in done:
            done.add("target")
            p = s.world.pose()  # where the patient sees the floor from
            c, sn = math.cos(p.theta_rad), math.sin(p.theta_rad)
            d = target - (p.x_m, p.y_m)
            u, v = s.operator.camera_model.ground_to_image(c * d[0] + sn * d[1], -sn * d[0] + c * d[1])
            assert 0 < u < 1 and 0 < v < 1  # in the camera view
            s.operator.set_waypoint(float(u), float(v))

    r = s.run(pace=pace)
    kinds = [ev.kind for ev in seen]
    assert kinds == [EventKind.WAYPOINT_MODE, EventKind.WAYPOINT_SET, EventKind.WAYPOINT_REACHED], [
        (ev.kind, ev.detail) for ev in seen
    ]
    plan = seen[1]
    assert plan.data["via"] == "gng"
    assert plan.data["length_m"] > float(np.hypot(*(target - (1.0, 1.5))))  # a detour, not the straight line
    P = r.metrics.pose_array()
    end = P[P[:, 0] >= seen[2].t_s][0, 1:3]
    assert float(np.hypot(*(end - target))) < 0.15  # the SLAM map's frame and the world's agree this well
    assert r.metrics.collisions == 0
    # the footprint (radius 0.17 m) never came within 5 cm of the box
    box = np.array([[1.85, 1.35], [2.15, 1.65]])
    xy = P[:, 1:3]
    gap = np.hypot(np.clip(xy[:, 0], *box[:, 0]) - xy[:, 0], np.clip(xy[:, 1], *box[:, 1]) - xy[:, 1]) - 0.17
    assert gap.min() >= 0.05


def test_stop_cancels_the_waypoint_and_the_node_then_commands_zero() -> None:
    """A safety stop (STOP on the display, a bump...) cancels the target; the node stays in the
    waypoint mode with nothing to follow and commands zero; an unknown mode is refused."""
    from pacavatar.msgs import CenterOfGravity, Event, OccupancyGrid, Phase, Pose2D, SlamMap
    from pacavatar.nodes.operator import OperatorNode

    class Belt:  # the belt is not what this test is about
        def send(self, pattern: object) -> object:
            return pattern

        def events(self) -> list:
            return []

    out: list[tuple[str, object]] = []
    clock = [30.0]
    node = OperatorNode(None, Belt(), lambda t, m: out.append((t, m)), lambda: clock[0])  # type: ignore[arg-type]
    node.phase = Phase.DRIVE
    d = np.zeros((60, 80), dtype=np.int8)
    d[[0, -1], :] = 100
    d[:, [0, -1]] = 100
    node.on_message(keys.SLAM_MAP, SlamMap(29.0, OccupancyGrid(d, 0.05, (-1.0, -1.5))))
    node.on_message(keys.SLAM_POSE, Pose2D(30.0, 0.0, 0.0, 0.0))
    assert node.set_waypoint(0.5, 0.5)
    node.last_cog = CenterOfGravity(30.0, 0.0, 0.0, 900.0)  # sitting still: inside the dead zone
    node.tick_control()
    cmd = [m for t, m in out if t == keys.BASE_CMD][-1]
    assert cmd.right_pwm > 0 and cmd.left_pwm > 0  # driving to the target
    node.on_message(keys.EVENTS, Event(30.01, EventKind.SAFETY_STOP, "STOP pressed on the display", "safety"))
    ev = [m for t, m in out if t == keys.EVENTS][-1]
    assert ev.kind == EventKind.WAYPOINT_CANCELLED and "STOP" in ev.detail
    clock[0] = 30.04
    node.tick_control()
    cmd = [m for t, m in out if t == keys.BASE_CMD][-1]
    assert (cmd.right_pwm, cmd.left_pwm) == (0, 0) and node.waypoint.mode == "waypoint"
    assert [m["state"] for t, m in out if t == keys.OPERATOR_WAYPOINT] == ["idle", "following", "cancelled"]
    with pytest.raises(ValueError, match="mode"):
        node.set_mode("hover")


def test_the_live_operator_gets_the_gng_from_its_cognition_worker_through_the_inbox() -> None:
    """The live operator steps the cognition node on a worker thread; the graph it publishes goes
    to the loop's inbox, and from there to the operator node (the roadmap) and the display."""
    from pacavatar.msgs import OccupancyGrid, Pose2D, SlamMap
    from pacavatar.nodes.live import OperatorRunner
    from pacavatar.nodes.live_config import OperatorLiveConfig

    op = OperatorRunner(OperatorLiveConfig(http=""))
    op.build()
    cog = op.side.cognition
    try:
        handlers = dict(op.side.inputs())
        cells = np.zeros((40, 40), dtype=np.int8)
        cells[[0, -1], :] = 100
        cells[:, [0, -1]] = 100
        grid = OccupancyGrid(data=cells, resolution_m=0.05, origin_xy=(0.0, 0.0))
        op._handle(keys.SLAM_MAP, SlamMap(t_s=1.0, grid=grid), 1.0, handlers)
        for i in range(30):
            cog.step(1.0 + 0.05 * i, None, np.array([0.2, 0.4]))
            op._handle(keys.SLAM_POSE, Pose2D(t_s=1.0 + 0.05 * i, x_m=1.0, y_m=1.0, theta_rad=0.0), 1.0, handlers)
            assert cog.flush()
        items = op.inbox.wait(0.5)
        graphs = [m for t, m in items if t == keys.COGNITION_GRAPH]
        assert len(graphs) == 2 and all(isinstance(g, PerceptualGraph) and g.frame_id == "map" for g in graphs)
        for t, m in items:
            op._handle(t, m, 2.5, handlers)
        assert op.node.waypoint._graph is not None and op.node.waypoint._graph[0] == "map"
    finally:
        cog.close()


@pytest.mark.slow
def test_watch_a_target_on_the_page_while_the_simulated_person_leans() -> None:
    """In ``pacavatar watch`` the simulated person steers by leaning; a target clicked (or dwelt on)
    makes them sit still, the target is set once their lean has faded, and the robot gets there."""
    from pacavatar.nodes.watch import PacedSession, WatchConfig
    from pacavatar.ui.hub import DisplayHub

    cfg = SystemConfig(
        session=SessionConfig(calib_lean_holds=1, duration_s=36.0, devices="sim", gaze="none", record_camera=False)
    )
    session = Session(cfg)
    hub = DisplayHub()
    p = PacedSession(session, hub, WatchConfig(speed=100.0), wall=lambda: 0.0, wait=lambda dt: False)
    seen: list = []
    session.bus.subscribe(keys.EVENTS, lambda t, ev: seen.append(ev) if ev.kind.startswith("waypoint.") else None)
    asked: list[float] = []

    def click(topic: str, pose: object) -> None:  # the page's request, at 20 s of the session
        if not asked and session.clock.now() >= DRIVE_T0 + 4.0:
            asked.append(session.clock.now())
            hub.request_waypoint(*TARGET_UV)

    session.bus.subscribe(keys.WORLD_POSE, click)
    assert p.run() is not None and p.error is None
    kinds = [ev.kind for ev in seen]
    assert kinds == [EventKind.WAYPOINT_MODE, EventKind.WAYPOINT_SET, EventKind.WAYPOINT_REACHED], [
        (round(ev.t_s, 2), ev.kind, ev.detail) for ev in seen
    ]
    assert seen[1].t_s - asked[0] < PacedSession.PERSON_SETTLE_S + 0.1
    assert seen[1].data["length_m"] > 0.4
