"""``pacavatar demo --live``: two processes on loopback, one merged recording and report."""

from __future__ import annotations

from pathlib import Path

import pytest

from pacavatar.bus import keys
from pacavatar.nodes.live import run_live_demo


@pytest.mark.slow
def test_live_demo_runs_both_programs_and_merges_their_recordings(tmp_path: Path) -> None:
    cfg = tmp_path / "short.toml"
    # a short timed calibration (the live operator is adaptive by default: phases end on a steady hold)
    cfg.write_text(
        '[operator.session]\ncalib_script = "timed"\ncalib_empty_s = 0.5\ncalib_neutral_s = 1.5\ncalib_lean_s = 1.0\n'
        "calib_lean_holds = 1\n"
    )
    out = tmp_path / "run"
    res = run_live_demo(out, duration_s=9.0, extra_operator=("--config", str(cfg)), extra_robot=("--lidar", "none"))
    assert res["ok"], (out / "operator.log").read_text()[-2000:] + (out / "robot.log").read_text()[-2000:]
    counts = res["counts"]
    # each side recorded what it published and what it received
    assert counts["operator"]["/" + keys.MAT_PRESSURE] > 500  # 100 Hz for ~8 s (~900 in a 9 s run)
    assert counts["robot"]["/" + keys.BASE_CMD] > 100  # the commands the robot received
    assert counts["robot"]["/" + keys.CAMERA_IMAGE] > 50
    assert counts["operator"]["/" + keys.CAMERA_IMAGE] > 50
    op, rb = res["summaries"]["operator"], res["summaries"]["robot"]
    assert op["calibrated"] is True
    assert (
        rb["safety_counters"]["stale"] + rb["safety_counters"]["out_of_sequence"] < 0.05 * rb["counters"]["commands_rx"]
    )
    assert op["rtt_ms"]["p50"] < 50.0
    # the robot was armed and driven: PWM got through the safety layer and the odometry moved
    from pacavatar.record.reader import read_messages

    sent = [m for _, m in read_messages(out / "robot.mcap", topics=[keys.BASE_CMD_SENT])]
    assert sum(1 for m in sent if (m.right_pwm, m.left_pwm) != (0, 0)) > 50
    odom = [m for _, m in read_messages(out / "robot.mcap", topics=[keys.BASE_ODOM])]
    moved = (
        abs(odom[-1].theta_rad - odom[0].theta_rad) + abs(odom[-1].x_m - odom[0].x_m) + abs(odom[-1].y_m - odom[0].y_m)
    )
    assert moved > 0.05
    from mcap.reader import make_reader

    with open(res["mcap"], "rb") as f:
        topics = {c.topic for c in make_reader(f).get_summary().channels.values()}
    assert "/robot/base/cmd_sent" in topics and "/operator/mat/pressure" in topics
    html = res["report"].read_text()
    assert "round trip" in html and "safety.armed" in html
