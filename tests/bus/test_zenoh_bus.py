"""ZenohBus: two sessions in this process over tcp/127.0.0.1, multicast scouting off."""

from __future__ import annotations

import threading
import time

import numpy as np
import pytest

from _live import free_port, poll
from pacavatar import msgs
from pacavatar.bus import keys
from pacavatar.bus.zenoh_bus import ZenohBus, ZenohBusConfig


class Inbox:
    def __init__(self) -> None:
        self.items: list[tuple[str, object]] = []
        self.lock = threading.Lock()

    def __call__(self, topic: str, msg: object) -> None:
        with self.lock:
            self.items.append((topic, msg))


@pytest.fixture
def pair():
    port = free_port()
    a = ZenohBus(ZenohBusConfig(avatar_id="a1", listen=(f"tcp/127.0.0.1:{port}",)))
    b = ZenohBus(ZenohBusConfig(avatar_id="a1", connect=(f"tcp/127.0.0.1:{port}",)))
    a.connect()
    b.connect()
    try:
        yield a, b, port
    finally:
        b.close()
        a.close()


def _publish_until(bus: ZenohBus, topic: str, msg: object, inbox: Inbox, n: int = 1) -> bool:
    """Publish until ``n`` messages arrived (the first samples may precede route discovery)."""
    end = time.monotonic() + 3.0
    while time.monotonic() < end and len(inbox.items) < n:
        bus.publish(topic, msg)
        time.sleep(0.01)
    return len(inbox.items) >= n


def test_messages_cross_the_tcp_link(pair) -> None:
    a, b, _ = pair
    inbox = Inbox()
    a.subscribe(keys.BASE_CMD, inbox)
    cmd = msgs.WheelCommand(t_s=1.0, seq=5, right_pwm=10, left_pwm=-10)
    assert _publish_until(b, keys.BASE_CMD, cmd, inbox)
    topic, got = inbox.items[0]
    assert topic == keys.BASE_CMD and got == cmd
    assert a.stats()["decoded"] >= 1 and a.stats()["rejected"] == 0


def test_subscribe_all_names_topics_and_garbage_is_counted(pair) -> None:
    a, b, _ = pair
    inbox = Inbox()
    a.subscribe_all(inbox)
    frame = msgs.PressureFrame(t_s=0.5, seq=1, counts=np.full(16, 7, dtype=np.uint16))
    assert _publish_until(b, keys.MAT_PRESSURE, frame, inbox)
    n_before = len(inbox.items)
    for junk in (b"", b"garbage", b"PV\x01\x00\x00\xff\xff\xff\xff", b"\x00" * 1000):
        b.publish_raw(keys.BASE_CMD, junk)
    assert poll(lambda: a.stats()["rejected"] >= 4)
    time.sleep(0.05)
    assert len(inbox.items) == n_before  # nothing malformed reached a handler
    assert {t for t, _ in inbox.items} == {keys.MAT_PRESSURE}


def test_other_avatars_are_not_heard() -> None:
    port = free_port()
    a = ZenohBus(ZenohBusConfig(avatar_id="a1", listen=(f"tcp/127.0.0.1:{port}",)))
    other = ZenohBus(ZenohBusConfig(avatar_id="a2", connect=(f"tcp/127.0.0.1:{port}",)))
    same = ZenohBus(ZenohBusConfig(avatar_id="a1", connect=(f"tcp/127.0.0.1:{port}",)))
    for bus in (a, other, same):
        bus.connect()
    try:
        inbox = Inbox()
        a.subscribe_all(inbox)
        assert _publish_until(same, keys.CONTROL, {"t_s": 0.0, "request": "arm"}, inbox)
        for _ in range(20):
            other.publish(keys.CONTROL, {"t_s": 0.0, "request": "disarm"})
        time.sleep(0.2)
        assert all(m["request"] == "arm" for _, m in inbox.items)
    finally:
        for bus in (same, other, a):
            bus.close()


def test_liveliness_appears_and_goes_with_the_peer() -> None:
    port = free_port()
    a = ZenohBus(ZenohBusConfig(avatar_id="a1", listen=(f"tcp/127.0.0.1:{port}",)))
    b = ZenohBus(ZenohBusConfig(avatar_id="a1", connect=(f"tcp/127.0.0.1:{port}",)))
    a.connect()
    seen: list[bool] = []
    a.watch_alive("operator", seen.append)
    try:
        b.connect()
        b.declare_alive("operator")
        assert poll(lambda: seen[-1:] == [True])
        b.close()
        assert poll(lambda: seen[-1:] == [False], timeout_s=3.0)
    finally:
        b.close()
        a.close()


def test_a_raising_handler_is_counted_and_others_go_on(pair) -> None:
    a, b, _ = pair
    inbox = Inbox()

    def bad(topic: str, msg: object) -> None:
        raise RuntimeError("consumer bug")

    a.subscribe(keys.EVENTS, bad)
    a.subscribe(keys.EVENTS, inbox)
    assert _publish_until(b, keys.EVENTS, msgs.Event(t_s=0.0, kind="x"), inbox)
    assert a.handler_errors >= 1


def test_remote_only_keeps_a_sessions_own_publications_out(pair) -> None:
    a, b, _ = pair
    own, everything = Inbox(), Inbox()
    a.subscribe(keys.EVENTS, own, remote_only=True)
    a.subscribe(keys.EVENTS, everything)
    ev = msgs.Event(t_s=1.0, kind=msgs.EventKind.LINK_ROBOT_ALIVE, source="a")
    assert _publish_until(a, keys.EVENTS, ev, everything)  # a session hears itself by default ...
    time.sleep(0.1)
    assert own.items == []  # ... but not where it asked for remote publications only
    assert _publish_until(b, keys.EVENTS, ev, own)  # which still come
