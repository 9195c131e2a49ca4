from _fakes import base_state
from pacavatar.act.safety import SafetyConfig, SafetyLayer
from pacavatar.msgs import BaseMode, WheelCommand


def cmd(t, seq, r=100, l=100):
    return WheelCommand(t_s=t, seq=seq, right_pwm=r, left_pwm=l)


def test_disarmed_sends_zero():
    s = SafetyLayer()
    s.command(cmd(0.0, 1), 0.0)
    out = s.output(0.0)
    assert (out.right_pwm, out.left_pwm) == (0, 0)


def test_armed_passes_and_clamps():
    s = SafetyLayer(SafetyConfig(max_pwm=80))
    s.arm(0.0)
    s.command(cmd(0.0, 1, 100, -300), 0.0)
    out = s.output(0.01)
    assert (out.right_pwm, out.left_pwm) == (80, -80)


def test_watchdog_stops_and_stays_stopped():
    s = SafetyLayer(SafetyConfig(watchdog_timeout_ms=300))
    s.arm(0.0)
    s.command(cmd(0.0, 1), 0.0)
    assert s.output(0.29).right_pwm == 100
    assert s.output(0.31).right_pwm == 0
    assert not s.state.armed
    # a fresh command after the stop does not resume motion by itself
    s.command(cmd(0.4, 2), 0.4)
    assert s.output(0.41).right_pwm == 0
    s.arm(0.5)
    s.command(cmd(0.5, 3), 0.5)
    assert s.output(0.51).right_pwm == 100
    assert any(e.kind == "safety.stop" for e in s.events())


def test_stale_and_out_of_sequence_dropped():
    s = SafetyLayer(SafetyConfig(max_command_age_ms=200))
    s.arm(0.0)
    assert s.command(cmd(1.0, 5), 1.0)
    assert not s.command(cmd(1.0, 5), 1.01)  # same seq
    assert not s.command(cmd(1.0, 4), 1.01)  # older seq
    assert not s.command(cmd(0.7, 9), 1.0)  # 300 ms old
    assert s.state.counters["out_of_sequence"] == 2
    assert s.state.counters["stale"] == 1


def test_bump_latches_until_neutral():
    s = SafetyLayer(SafetyConfig(bump_release_ms=400))
    s.arm(0.0)
    s.command(cmd(0.0, 1), 0.0)
    s.base_state(base_state(0.01, bump_left=True))
    assert s.output(0.02).right_pwm == 0
    s.command(cmd(0.1, 2), 0.1)
    assert s.output(0.11).right_pwm == 0  # still leaning: stays stopped
    s.command(cmd(0.2, 3, 0, 0), 0.2)
    s.command(cmd(0.5, 4, 0, 0), 0.5)
    s.command(cmd(0.61, 5, 0, 0), 0.61)
    assert s.output(0.62).right_pwm == 0
    s.command(cmd(0.7, 6, 50, 50), 0.7)
    assert s.output(0.71).right_pwm == 50


def test_cliff_blocks_forward_only():
    s = SafetyLayer()
    s.arm(0.0)
    s.base_state(base_state(0.0, cliffs=(False, True, False, False)))
    s.command(cmd(0.0, 1, 100, 100), 0.0)
    assert s.output(0.01).right_pwm == 0
    s.command(cmd(0.02, 2, -100, -100), 0.02)
    assert s.output(0.03).right_pwm == -100


def test_wheel_drop_and_mode_fall_disarm():
    s = SafetyLayer()
    s.arm(0.0)
    s.base_state(base_state(0.0, wheel_drop_right=True))
    assert not s.state.armed
    s2 = SafetyLayer()
    s2.arm(0.0)
    s2.base_state(base_state(0.1, mode=BaseMode.PASSIVE), prev_mode=BaseMode.SAFE)
    assert not s2.state.armed and "Passive" in s2.state.reason
