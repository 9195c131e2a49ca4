"""A conformance check for any ``MobileBase``, in the manner of Gymnasium's ``check_env``.

::

    clock = SimClock()
    base = Create2Base(MemoryPort(Create2Emulator(StandaloneBody(clock.now)), clock.now), clock=clock.now)
    report = check_mobile_base(base, clock.advance)

``advance(dt_s)`` moves time (and the world) forward by ``dt_s`` seconds between steps: a
``SimClock.advance`` in lockstep, ``time.sleep`` against a real-time emulator or robot. The check
drives the base, so run it only where the wheels may turn (an emulator, or a robot on blocks).
It raises :class:`ConformanceError` naming the first rule broken, and returns a summary.

Rules: ``connect()`` works; ``read()`` returns a list of ``BaseState`` with non-decreasing
``t_s`` (within and across calls) at the stream rate, in Safe or Full after connect;
``drive_pwm`` clamps to ±255, keeps ``t_s``/``seq`` and returns what it sent; the right wheel is
the first value (driving only the right wheel moves only the right encoder); ``stop()`` stops
the wheels; ``events()`` returns ``Event`` objects; ``stats()`` counters are ints that only grow;
``disconnect()`` is idempotent.
"""

from __future__ import annotations

from collections.abc import Callable

from pacavatar.devices._conformance import ConformanceError, check_events, check_stats
from pacavatar.devices._conformance import require as _require
from pacavatar.devices.mobile_base.base import MobileBase
from pacavatar.devices.mobile_base.create2_codec import wrap_int16
from pacavatar.msgs import BaseMode, BaseState, WheelCommand

__all__ = ["ConformanceError", "check_mobile_base"]


def check_mobile_base(
    base: MobileBase,
    advance: Callable[[float], None],
    step_s: float = 0.02,
    drive_s: float = 0.6,
    settle_s: float = 0.5,
) -> dict[str, object]:
    """Run the conformance rules on ``base`` (see the module docstring); returns a summary.

    ``step_s`` is the time between reads (seconds), ``drive_s`` how long each drive test runs,
    ``settle_s`` how long the wheels get to stop after ``stop()`` (motor lag).
    """
    _require(isinstance(base, MobileBase), f"{type(base).__name__} is not a MobileBase")
    summary: dict[str, object] = {"implementation": type(base).__name__}
    base.connect()
    try:
        stats0 = check_stats({}, base.stats())
        last_t = float("-inf")
        all_states: list[BaseState] = []

        def step(dt: float) -> list[BaseState]:
            nonlocal last_t
            advance(dt)
            got = base.read()
            _require(isinstance(got, list), f"read() returned {type(got).__name__}, not a list")
            for st in got:
                _require(isinstance(st, BaseState), f"read() returned a {type(st).__name__}, not a BaseState")
                _require(st.t_s >= last_t, f"BaseState.t_s went backwards: {st.t_s} after {last_t}")
                _require(st.mode in tuple(int(m) for m in BaseMode), f"BaseState.mode {st.mode} is not an OI mode")
                for enc in (st.left_encoder, st.right_encoder):
                    _require(-32768 <= enc <= 32767, f"encoder count {enc} is not int16 (packets 43/44)")
                last_t = st.t_s
            all_states.extend(got)
            return got

        def run(seconds: float) -> list[BaseState]:
            got: list[BaseState] = []
            for _ in range(max(1, round(seconds / step_s))):
                got.extend(step(step_s))
            return got

        # 1. states arrive at the stream rate, in Safe or Full
        first = run(0.3)
        _require(len(first) >= 5, f"read() gave {len(first)} states in 0.3 s; expected ~20 at 66.7 Hz")
        _require(
            first[-1].mode in (BaseMode.SAFE, BaseMode.FULL),
            f"after connect() the base reports mode {first[-1].mode}, not Safe (2) or Full (3)",
        )
        summary["rate_hz"] = len(first) / 0.3

        # 2. clamping: drive_pwm returns what it actually sent
        t = first[-1].t_s
        sent = base.drive_pwm(WheelCommand(t_s=t, seq=7, right_pwm=400, left_pwm=-999))
        _require(isinstance(sent, WheelCommand), f"drive_pwm returned {type(sent).__name__}, not a WheelCommand")
        _require(
            (sent.right_pwm, sent.left_pwm) == (255, -255),
            f"drive_pwm(400, -999) sent ({sent.right_pwm}, {sent.left_pwm}); expected (255, -255)",
        )
        _require(sent.seq == 7 and sent.t_s == t, "drive_pwm must keep the command's seq and t_s")
        ok = base.drive_pwm(WheelCommand(t_s=t, seq=8, right_pwm=-17, left_pwm=254))
        _require((ok.right_pwm, ok.left_pwm) == (-17, 254), "drive_pwm changed an in-range command")

        def assert_stopped(after: str) -> None:
            run(settle_s)
            before = all_states[-1]
            run(0.3)
            now = all_states[-1]
            moved = abs(wrap_int16(now.right_encoder - before.right_encoder)) + abs(
                wrap_int16(now.left_encoder - before.left_encoder)
            )
            _require(moved <= 4, f"{after} and {settle_s} s the encoders still moved {moved} counts in 0.3 s")

        base.stop()
        assert_stopped("after stop()")

        # 3. right wheel first: only the right encoder moves when only the right PWM is set
        before = all_states[-1]
        base.drive_pwm(WheelCommand(t_s=before.t_s, seq=9, right_pwm=150, left_pwm=0))
        run(drive_s)
        after = all_states[-1]
        d_right = wrap_int16(after.right_encoder - before.right_encoder)
        d_left = wrap_int16(after.left_encoder - before.left_encoder)
        _require(d_right > 20, f"right PWM 150 for {drive_s} s moved the right encoder by {d_right} counts")
        _require(abs(d_left) < max(5, d_right // 10), f"right-only PWM moved the left encoder by {d_left} counts")
        summary["right_only_counts"] = (d_right, d_left)

        # 4. both wheels forward: both encoders count up (the robot node integrates them)
        before = after
        base.drive_pwm(WheelCommand(t_s=before.t_s, seq=10, right_pwm=120, left_pwm=120))
        run(drive_s)
        after = all_states[-1]
        d_right = wrap_int16(after.right_encoder - before.right_encoder)
        d_left = wrap_int16(after.left_encoder - before.left_encoder)
        _require(d_right > 20 and d_left > 20, f"PWM (120, 120) moved the encoders by ({d_right}, {d_left}) counts")
        summary["forward_counts"] = (d_right, d_left)

        # 5. stop() stops the wheels (after the motor lag), also after a forward drive
        base.stop()
        assert_stopped("after driving forward, stop()")

        # 6. events are Events; stats only grow
        events = base.events()
        check_events(events)
        check_stats(stats0, base.stats())
        summary["states"] = len(all_states)
        summary["events"] = [ev.kind for ev in events]
    finally:
        base.disconnect()
    # 7. disconnect is idempotent
    base.disconnect()
    after_disconnect = base.read()
    _require(isinstance(after_disconnect, list), "read() after disconnect() must return a list")
    return summary
