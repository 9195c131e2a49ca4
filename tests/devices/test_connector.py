"""DeviceConnector: connect() runs on its thread; the caller's loop never waits for a device."""

from __future__ import annotations

import time

import pytest

from _fakes import SlowDevice
from pacavatar.devices.connector import DeviceConnector


@pytest.mark.realtime  # a 50 ms bound on the caller's wait: alone under pytest -n
def test_a_device_that_does_not_answer_is_retried_without_blocking_the_caller() -> None:
    slow, quick = SlowDevice(0.3, fails=2), SlowDevice(0.0, fails=0)
    conn = DeviceConnector({"lidar": slow, "base": quick}, retry_s=0.05)
    t0 = time.monotonic()
    conn.start()
    got: list[tuple[str, bool, str]] = []
    worst = 0.0
    while time.monotonic() - t0 < 3.0 and ("lidar", True, "") not in got:
        t = time.monotonic()
        got += conn.results()
        worst = max(worst, time.monotonic() - t)
        time.sleep(0.01)
    conn.close()
    assert worst < 0.05  # draining results never waited for a connect()
    assert ("base", True, "") in got and got.index(("base", True, "")) == 0  # not held up behind the lidar
    assert [r for r in got if r[0] == "lidar"] == [("lidar", False, "no answer")] * 2 + [("lidar", True, "")]
    assert slow.connects == 3 and conn.pending == frozenset()


def test_a_lost_device_is_handed_back_and_connected_again() -> None:
    dev = SlowDevice(0.0, fails=0)
    conn = DeviceConnector({"lidar": dev}, retry_s=0.05)
    conn.start()
    end = time.monotonic() + 2.0
    got: list = []
    while time.monotonic() < end and not got:
        got = conn.results()
        time.sleep(0.01)
    assert got == [("lidar", True, "")]
    dev.fails = 1
    conn.retry("lidar")  # its port was lost
    got = []
    while time.monotonic() < end + 2.0 and ("lidar", True, "") not in got:
        got += conn.results()
        time.sleep(0.01)
    conn.close()
    assert got == [("lidar", False, "no answer"), ("lidar", True, "")] and dev.connects == 3
