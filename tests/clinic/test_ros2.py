"""``pacavatar export SESSION.mcap --ros2 DIR``, read back with rosbags."""

import numpy as np
import pytest

from pacavatar.record import ros2


def test_pwm_to_twist_uses_the_create2_geometry():
    assert ros2.pwm_to_twist(255, 255) == pytest.approx((0.5, 0.0))
    v, w = ros2.pwm_to_twist(255, -255)
    assert v == pytest.approx(0.0) and w == pytest.approx(1.0 / 0.235)
    v, w = ros2.pwm_to_twist(51, 0)  # right wheel only: turning left (counter-clockwise)
    assert v == pytest.approx(0.05) and w == pytest.approx(0.1 / 0.235)


def test_the_exporters_geometry_is_the_drivers():
    # record/ may not import the driver, so the exporter carries the numbers: they must not drift.
    from pacavatar.devices.mobile_base import create2_codec as codec

    assert ros2.MAX_PWM == codec.MAX_PWM and pytest.approx(codec.WHEEL_BASE_MM) == ros2.WHEEL_BASE_M * 1000.0
    assert pytest.approx(codec.MAX_VELOCITY_MMPS) == ros2.MAX_WHEEL_MPS * 1000.0


def test_bad_input_is_one_line_and_exit_2(tmp_path, capsys):
    assert ros2.main([str(tmp_path / "missing.mcap"), "--ros2", str(tmp_path / "b")]) == 2
    junk = tmp_path / "junk.mcap"
    junk.write_bytes(b"not an mcap")
    assert ros2.main([str(junk), "--ros2", str(tmp_path / "b")]) == 2
    err = capsys.readouterr().err
    assert err.count("\n") == 2 and not (tmp_path / "b").exists()


@pytest.mark.slow
def test_a_recorded_session_exports_and_reads_back(tmp_path):
    from rosbags.rosbag2 import Reader
    from rosbags.typesys import Stores, get_typestore

    from pacavatar.bus import keys
    from pacavatar.config import SessionConfig, SystemConfig
    from pacavatar.nodes.session import Session
    from pacavatar.record.reader import read_messages

    mcap = tmp_path / "s.mcap"
    cfg = SystemConfig(
        session=SessionConfig(
            calib_lean_holds=1, duration_s=22, seed=1, devices="sim", run_cognition=False, gaze="none"
        )
    )
    Session(cfg, mcap_path=mcap).run()
    out = tmp_path / "bag"
    counts = ros2.export_ros2(mcap, out)
    assert ros2.main([str(mcap), "--ros2", str(out)]) == 2  # never overwrites
    src = dict.fromkeys(ros2.TOPICS, 0)
    first_scan = None
    cmds = []
    for topic, msg in read_messages(mcap, topics=list(ros2.TOPICS)):
        src[topic] += 1
        if topic == keys.LIDAR_SCAN and first_scan is None:
            first_scan = msg
        if topic == keys.BASE_CMD:
            cmds.append(msg)
    ts = get_typestore(Stores.ROS2_HUMBLE)
    want_types = dict(ros2.TOPICS.values())
    with Reader(out) as r:
        got = {c.topic: (c.msgtype, c.msgcount) for c in r.connections}
        for topic, (name, typ) in ros2.TOPICS.items():
            if src[topic]:
                assert got[name] == (typ, src[topic]) == (want_types[name], counts[name])
        assert {"/lidar/scan", "/odom", "/cmd_vel", "/camera/image/compressed", "/map"} <= set(got)
        seen_scan = seen_cmd = seen_map = False
        for conn, _t_ns, raw in r.messages():
            m = ts.deserialize_cdr(raw, conn.msgtype)
            if conn.topic == "/lidar/scan" and not seen_scan:
                seen_scan = True
                assert np.array_equal(np.asarray(m.ranges), first_scan.ranges_m, equal_nan=True)
                assert m.header.frame_id == "laser"
                assert abs(m.header.stamp.sec + m.header.stamp.nanosec * 1e-9 - first_scan.t_s) < 1e-6
            if conn.topic == "/cmd_vel" and not seen_cmd and cmds:
                seen_cmd = True
                v, w = ros2.pwm_to_twist(cmds[0].right_pwm, cmds[0].left_pwm)
                assert m.linear.x == pytest.approx(v) and m.angular.z == pytest.approx(w)
            if conn.topic == "/map" and not seen_map:
                seen_map = True
                assert len(m.data) == m.info.width * m.info.height > 0 and m.info.resolution > 0
                assert set(np.unique(m.data)) <= {-1, 0, 100} | set(range(101))
            if conn.topic == "/camera/image/compressed":
                assert m.format == "jpeg" and bytes(m.data[:2]) == b"\xff\xd8"
        assert seen_scan and seen_map
    assert counts["/odom"] > 0 and counts["/lidar/scan"] > 0
