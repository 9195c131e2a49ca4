"""DeviceKeeper, the live programs' one (re)connect mechanism: a real device's connect() runs on the
connector's thread, so step() never waits for it; devices emulated on the loop's world connect in
step(); a lost port is handed back and reconnected; one connect_failed event per outage."""

from __future__ import annotations

import threading
import time
from typing import Any

import pytest

from _fakes import SlowDevice
from pacavatar.bus import keys
from pacavatar.nodes.live.link import DeviceKeeper


def _run(keeper: DeviceKeeper, until: Any, timeout_s: float = 5.0) -> float:
    """Step like a 50 Hz loop until ``until()``; the longest step in seconds."""
    worst, t0 = 0.0, time.monotonic()
    while not until() and time.monotonic() - t0 < timeout_s:
        t = time.monotonic()
        keeper.step(t - t0)
        worst = max(worst, time.monotonic() - t)
        time.sleep(0.02)
    return worst


@pytest.mark.realtime  # a 0.2 s bound on a loop step: alone under pytest -n
def test_real_devices_connect_off_the_loop_inline_ones_in_it() -> None:
    events: list[Any] = []
    lidar, base = SlowDevice(0.4, fails=2), SlowDevice(0.0)
    keeper = DeviceKeeper(
        {"lidar": lidar, "base": base, "camera": None},
        lambda topic, msg: events.append((topic, msg)),
        "robot",
        retry_ms=50,
        inline=["base"],
    )
    try:
        worst = _run(keeper, lambda: keeper("lidar"))
    finally:
        keeper.close()
    assert keeper("lidar") and keeper("base") and keeper.all_ok()
    assert worst < 0.2, f"a step waited {worst:.3f} s for a device"  # each lidar connect() takes 0.4 s
    assert lidar.connects == 3 and lidar.threads == {"device-connector"}
    assert base.threads == {threading.current_thread().name}
    kinds = [m.kind for t, m in events if t == keys.EVENTS]
    assert kinds.count("lidar.connect_failed") == 1  # once per outage, not per attempt
    assert kinds.count("lidar.connected") == 1 and kinds.count("base.connected") == 1


@pytest.mark.realtime
def test_a_lost_port_is_reconnected_off_the_loop() -> None:
    lidar = SlowDevice(0.3)
    keeper = DeviceKeeper({"lidar": lidar}, lambda topic, msg: None, "robot", retry_ms=50)
    try:
        _run(keeper, lambda: keeper("lidar"))
        assert lidar.connects == 1
        keeper.lost("lidar")
        assert not keeper("lidar")  # the loop stops using it at once
        worst = _run(keeper, lambda: keeper("lidar"))
    finally:
        keeper.close()
    assert keeper("lidar") and lidar.connects == 2 and worst < 0.2
