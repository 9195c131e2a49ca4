"""The live runners' pieces that need no second process: clocks, link view, config, message handling."""

from __future__ import annotations

import time
from pathlib import Path

import pytest

from pacavatar.bus import keys
from pacavatar.config import ConfigError, SessionConfig
from pacavatar.msgs import WheelCommand
from pacavatar.nodes.live import LinkView as _LinkView
from pacavatar.nodes.live import OperatorRunner, RobotRunner, WallSimClock, operator_main, robot_main
from pacavatar.nodes.live_config import OperatorLiveConfig, RobotLiveConfig, load_live_config, parse_device


def test_wall_sim_clock_follows_the_wall_and_holds_between_syncs() -> None:
    c = WallSimClock()
    a = c.sync()
    time.sleep(0.02)
    assert c.now() == a  # one loop iteration sees one time
    b = c.sync()
    assert 0.015 <= b - a <= 0.5


def test_link_view_takes_the_offset_of_the_least_delayed_probe() -> None:
    lv = _LinkView()
    true_offset = 12.5  # robot clock = operator clock + 12.5 s
    # (send time, outbound delay, return delay): asymmetric delays bias the estimate by half their difference
    for t, up, down in ((0.0, 0.010, 0.002), (0.1, 0.0005, 0.0005), (0.2, 0.030, 0.001)):
        lv.pong({"t_op_s": t, "t_robot_s": t + up + true_offset, "boot_id": "b1"}, now=t + up + down)
    assert lv.offset_s == pytest.approx(true_offset, abs=1e-9)
    assert lv.rtts_ms == pytest.approx([12.0, 1.0, 31.0])
    assert lv.robot_restarts == 0
    lv.pong({"t_op_s": 1.0, "t_robot_s": 1.001 + 3.0, "boot_id": "b2"}, now=1.002)  # a new robot, a new clock
    assert lv.robot_restarts == 1 and lv.offset_s == pytest.approx(3.0, abs=1e-3)


def test_link_state() -> None:
    lv = _LinkView()
    assert lv.state(10.0) == "down"
    lv.robot_alive = True
    assert lv.state(10.0) == "degraded"
    lv.pong({"t_op_s": 9.9, "t_robot_s": 9.9, "boot_id": "x"}, now=9.91)
    assert lv.state(10.0) == "up"
    assert lv.state(11.5) == "degraded"  # no pong for more than a second


def test_toml_then_command_line(tmp_path: Path) -> None:
    f = tmp_path / "live.toml"
    f.write_text(
        '[link]\navatar_id = "a7"\nconnect = "tcp/10.0.0.2:7447"\ninsecure = true\n'
        '[operator]\nbelt = "none"\narm_on_start = true\n'
        '[robot]\nbase = "create2:/dev/ttyUSB0"\n'
    )
    op = load_live_config(OperatorLiveConfig, f, {"link.connect": "tcp/127.0.0.1:1", "mat": None}, "operator")
    assert op.link.avatar_id == "a7" and op.link.connect == "tcp/127.0.0.1:1" and op.arm_on_start and op.mat == "sim"
    rb = load_live_config(RobotLiveConfig, f, {}, "robot")
    assert rb.base == "create2:/dev/ttyUSB0" and rb.link.bus_config("robot").connect == ("tcp/10.0.0.2:7447",)
    with pytest.raises(ConfigError, match="unknown config field"):
        f.write_text("[robot]\nbse = 'sim'\n")
        load_live_config(RobotLiveConfig, f, {}, "robot")


def test_bad_devices_and_missing_certificates_are_config_errors(tmp_path: Path, capsys) -> None:
    with pytest.raises(ConfigError, match="needs a port"):
        parse_device("create2", ("create2", "sim"), "base")
    with pytest.raises(ConfigError, match="expected one of"):
        RobotLiveConfig(lidar="hokuyo:/dev/x")
    assert robot_main(["--base", "roomba:/dev/x"]) == 2
    assert "robot.base" in capsys.readouterr().err
    assert operator_main(["--tls", str(tmp_path)]) == 2
    assert "ca.pem is missing" in capsys.readouterr().err


def test_robot_refuses_arming_without_a_live_operator_and_counts_wrong_types() -> None:
    from pacavatar.act.lease import LeaseClaim

    r = RobotRunner(RobotLiveConfig(lidar="none", camera="none"))
    r.build()
    r._publish = lambda topic, msg: None  # no bus in this test
    node = r.node
    claim = LeaseClaim("op")
    r._handle(keys.CONTROL, claim.request(0.0), 0.0)  # the control lease (act/lease.py)
    assert not r._handle(keys.CONTROL, claim.arm(0.0), 0.0)
    assert r.counters["arm_refused"] == 1 and not node.safety.state.armed
    r.operator_alive = True
    r._handle(keys.CONTROL, claim.request(5.0), 5.0)
    r._handle(keys.CONTROL, claim.arm(5.0), 5.0)
    assert node.safety.state.armed
    assert r._last_cmd_rx_s == 5.0  # the loop's watchdog deadline starts at the arming (no busy wait)
    assert not r._handle(keys.BASE_CMD, {"t_s": 0.0}, 0.0)
    assert r.counters["wrong_type"] == 1
    assert r._handle(keys.BASE_CMD, WheelCommand(t_s=5.0, seq=claim.seq_base + 1, right_pwm=50, left_pwm=50), 5.01)
    r._handle("_alive", False, 5.02)  # liveliness lost: stop at once
    assert not node.safety.state.armed and node.safety.state.reason == "operator liveliness lost"


def test_operator_stamps_commands_in_the_robot_clock_and_holds_them_until_synced() -> None:
    op = OperatorRunner(OperatorLiveConfig(http=""))
    sent: list[tuple[str, object]] = []
    op.bus.publish = lambda topic, msg: sent.append((topic, msg))  # type: ignore[method-assign]
    op._publish(keys.BASE_CMD, WheelCommand(t_s=1.0, seq=3, right_pwm=10, left_pwm=10))
    assert sent == [] and op.counters["commands_unsynced"] == 1
    op.link.offset_s = 100.0
    op._publish(keys.BASE_CMD, WheelCommand(t_s=1.0, seq=3, right_pwm=10, left_pwm=10))
    assert sent == [] and op.counters["commands_not_holder"] == 1  # the robot has not granted control yet
    op.link.robot_status = {"lease": {"holder": "op", "tag": op.claim.tag}}
    op._publish(keys.BASE_CMD, WheelCommand(t_s=1.0, seq=3, right_pwm=10, left_pwm=10))
    ((topic, cmd),) = sent
    assert topic == keys.BASE_CMD and cmd.t_s == pytest.approx(101.0) and cmd.seq == op.seq_base + 3
    assert op.seq_base % 2**40 == 0  # the lease's own sequence space (act/lease.py)


def test_robot_records_and_serves_foxglove_live(tmp_path: Path) -> None:
    import socket
    import threading

    from pacavatar.nodes.live_config import LinkConfig
    from pacavatar.record.reader import ReadStats, read_messages

    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        fox_port = s.getsockname()[1]
    mcap = tmp_path / "robot.mcap"
    r = RobotRunner(
        RobotLiveConfig(
            link=LinkConfig(listen=""),
            lidar="none",
            camera="none",
            record_path=str(mcap),
            foxglove_port=fox_port,
            duration_s=1.5,
        )
    )
    t = threading.Thread(target=r.run, daemon=True)
    t.start()
    connected = False
    for _ in range(100):
        try:
            with socket.create_connection(("127.0.0.1", fox_port), timeout=0.2):
                connected = True
                break
        except OSError:
            time.sleep(0.02)
    t.join(timeout=120)  # a 1.5 s run; start-up and shutdown take long on a loaded machine
    assert not t.is_alive(), "the robot program did not finish"
    assert connected, "no Foxglove live server on the port"
    st = ReadStats()
    list(read_messages(mcap, stats=st))
    assert st.per_topic.get(keys.BASE_CMD_SENT, 0) > 30 and st.per_topic.get(keys.BASE_STATE, 0) > 30


def test_entry_points_reject_bad_input(capsys) -> None:
    from pacavatar.nodes.live import live_demo_main, main

    assert live_demo_main(["--live", "--duration", "0"]) == 2
    assert main(["fly"]) == 2
    assert "usage" in capsys.readouterr().err


def test_operator_program_runs_the_cognitive_platform_on_the_robots_slam_topics() -> None:
    import numpy as np

    from pacavatar.msgs import OccupancyGrid, Pose2D, SlamMap
    from pacavatar.nodes.live.operator import BackgroundCognition

    op = OperatorRunner(OperatorLiveConfig(http=""))
    op.build()
    cog = op.side.cognition
    try:
        handlers = dict(op.side.inputs())
        assert isinstance(cog, BackgroundCognition) and op.node.cognition is cog
        assert cog.node._feedforward is op.node.sensitivity  # (b)'s samples keep what was fed forward, live too
        assert keys.SLAM_MAP in handlers and keys.SLAM_POSE in handlers
        assert cog.node.summary()["perceptual_nodes"] <= 2  # nothing of the robot's map learned yet
        cells = np.zeros((40, 40), dtype=np.int8)
        cells[[0, -1], :] = 100
        cells[:, [0, -1]] = 100
        grid = OccupancyGrid(data=cells, resolution_m=0.05, origin_xy=(0.0, 0.0))
        op._handle(keys.SLAM_MAP, SlamMap(t_s=1.0, grid=grid), 1.0, handlers)  # as it arrives from the robot
        op._handle(keys.SLAM_POSE, Pose2D(t_s=1.0, x_m=1.0, y_m=1.0, theta_rad=0.0), 1.0, handlers)
        states = []
        for i in range(50):  # the operator node's control ticks hand it the lean; it never blocks them
            states.append(cog.step(1.0 + 0.02 * i, None, np.array([0.2, 0.4])))
            assert cog.flush()
        assert cog.node.summary()["perceptual_nodes"] > 2
        assert cog.steps == 50 and cog.errors == 0 and states[0] is None and states[-1] is not None
    finally:
        cog.close()
    off = OperatorRunner(OperatorLiveConfig(http=""))
    # the flag parses (then the TLS folder is refused)
    assert operator_main(["--no-cognition", "--tls", "/nonexistent"]) == 2
    off.cfg = OperatorLiveConfig(http="", session=SessionConfig(run_cognition=False))
    off.build()
    assert off.side.cognition is None
    assert dict(off.side.inputs()).get(keys.SLAM_MAP) == off.node.on_message  # the waypoint mode's map only


def test_operator_program_hands_the_cognition_the_centre_of_gravity_only_while_calibrating() -> None:
    """The operator program's own messages reach its cognition thread through the assembly's
    CogGate, as on the lockstep session's bus: operator/cog from a calibration phase up to drive,
    not the 100 Hz samples while driving (which the node would drop); everything else as it comes."""
    from pacavatar.msgs import CenterOfGravity, Event, Phase

    op = OperatorRunner(OperatorLiveConfig(http=""))
    op.build()
    op.bus.publish = lambda topic, msg: None  # type: ignore[method-assign]
    cog = op.side.cognition
    heard: list[str] = []
    inner = cog.node.on_message

    def counting(topic: str, msg: object) -> None:
        heard.append(topic)
        inner(topic, msg)

    cog.node.on_message = counting  # the worker thread calls the node's on_message
    try:

        def phase(t: float, name: str) -> None:
            op._publish(keys.EVENTS, Event(t_s=t, kind="operator.phase", detail=name, data={"duration_s": 2.0}))

        def cogs(t0: float, n: int) -> None:
            for i in range(n):
                op._publish(keys.OPERATOR_COG, CenterOfGravity(t_s=t0 + 0.01 * i, x_m=0.0, y_m=0.0, total_load=1.0))

        cogs(0.0, 10)  # before any instruction
        phase(1.0, Phase.NEUTRAL)
        cogs(1.0, 30)
        phase(2.0, Phase.DRIVE)
        cogs(2.0, 50)
        assert cog.flush()
        assert heard.count(keys.OPERATOR_COG) == 30 and heard.count(keys.EVENTS) == 2
        assert cog.node._calibrating is False
    finally:
        cog.close()


def test_operator_model_folder_goes_into_the_cognition_node_and_is_saved_back(tmp_path: Path, capsys) -> None:
    """``pacavatar operator --model DIR``: the cognition node is built on the saved platform, the
    calibration comes from the model with --model-calibration, and the model is saved on top."""
    import numpy as np

    from pacavatar.learn.platform import CognitionConfig, CognitivePlatform
    from pacavatar.msgs import EventKind, OperatorCalibration
    from pacavatar.nodes.model_store import OperatorModel, load_model, save_model

    d = tmp_path / "model"
    platform = CognitivePlatform(CognitionConfig(), seed=0)
    rng = np.random.default_rng(0)
    for _ in range(5):
        platform.observe_free_space(rng.uniform(-1, 1, (400, 2)))
        platform.flush()
    nodes = platform.perceptual.n_nodes
    assert nodes > 2  # a fresh platform has 2
    save_model(d, OperatorModel(platform=platform, operator_calibration=OperatorCalibration(), sessions=1))
    op = OperatorRunner(OperatorLiveConfig(http="", model_dir=str(d), model_calibration=True))
    op.build()
    try:
        assert op.side.cognition.node.platform.perceptual.n_nodes == nodes
        assert op.node.calibration is not None and op._calibrated_from_model()
        (ev,) = op._model_events
        assert ev.kind == EventKind.MODEL_LOADED and "session 2 of this model" in ev.detail
    finally:
        op.side.cognition.close()
    assert op.save_model()
    again = load_model(d)
    assert again is not None and again.sessions == 2 and again.platform.perceptual.n_nodes == nodes
    # a damaged folder is bad input: one line, exit 2, before anything starts
    (d / "platform.npz").write_bytes((d / "platform.npz").read_bytes()[:100])
    with pytest.raises(ConfigError, match="platform.npz"):
        OperatorRunner(OperatorLiveConfig(http="", model_dir=str(d))).build()
    capsys.readouterr()
    assert operator_main(["--model", str(d), "--http", ""]) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and "platform.npz" in err[0]
    from pacavatar.nodes.live_config import check_files

    with pytest.raises(ConfigError, match="model_dir"):
        check_files(OperatorLiveConfig(http="", model_calibration=True))
