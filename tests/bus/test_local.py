"""The in-process bus: delivery order, subscriptions changed between publications, failing subscribers."""

from __future__ import annotations

from typing import Any

from pacavatar.bus.local import LocalBus


def _recorder(log: list, name: str):
    def handler(topic: str, msg: Any) -> None:
        log.append((name, topic, msg))

    return handler


def test_subscribe_all_first_then_the_topic_in_subscription_order() -> None:
    bus, log = LocalBus(), []
    bus.subscribe("a", _recorder(log, "a1"))
    bus.subscribe_all(_recorder(log, "all1"))
    bus.subscribe("a", _recorder(log, "a2"))
    bus.subscribe("b", _recorder(log, "b1"))
    bus.subscribe_all(_recorder(log, "all2"))
    bus.publish("a", 1)
    bus.publish("b", 2)
    bus.publish("c", 3)
    assert [(n, t) for n, t, _ in log] == [
        ("all1", "a"), ("all2", "a"), ("a1", "a"), ("a2", "a"),
        ("all1", "b"), ("all2", "b"), ("b1", "b"),
        ("all1", "c"), ("all2", "c"),
    ]  # fmt: skip
    assert bus.published == 3


def test_subscriptions_changed_after_a_topic_was_published_take_effect() -> None:
    bus, log = LocalBus(), []
    a1 = _recorder(log, "a1")
    bus.subscribe("a", a1)
    bus.publish("a", 1)  # the topic's handlers are now cached
    bus.subscribe("a", _recorder(log, "a2"))
    bus.publish("a", 2)
    bus.subscribe_all(_recorder(log, "all"))
    bus.publish("a", 3)
    bus.unsubscribe("a", a1)
    bus.publish("a", 4)
    bus.unsubscribe("a", a1)  # not subscribed any more: nothing happens
    bus.unsubscribe("nobody", a1)
    bus.publish("a", 5)
    assert [(n, m) for n, _, m in log] == [
        ("a1", 1),
        ("a1", 2),
        ("a2", 2),
        ("all", 3),
        ("a1", 3),
        ("a2", 3),
        ("all", 4),
        ("a2", 4),
        ("all", 5),
        ("a2", 5),
    ]


def test_a_bound_method_unsubscribes_by_equality_and_twice_subscribed_is_heard_twice() -> None:
    class Node:
        def __init__(self) -> None:
            self.heard: list[Any] = []

        def on(self, topic: str, msg: Any) -> None:
            self.heard.append(msg)

    bus, n = LocalBus(), Node()
    bus.subscribe("t", n.on)
    bus.subscribe("t", n.on)
    bus.publish("t", 1)
    bus.unsubscribe("t", n.on)  # a new bound method object, equal to the subscribed ones
    bus.publish("t", 2)
    assert n.heard == [1, 1, 2]


def test_a_failing_subscriber_is_counted_and_the_others_still_hear(caplog) -> None:
    bus, log = LocalBus(), []

    def bad(topic: str, msg: Any) -> None:
        raise RuntimeError("boom")

    bus.subscribe_all(bad)
    bus.subscribe("a", _recorder(log, "a1"))
    bus.subscribe("a", bad)
    bus.subscribe("a", _recorder(log, "a2"))
    bus.publish("a", 1)
    bus.publish("b", 2)
    assert [(n, m) for n, _, m in log] == [("a1", 1), ("a2", 1)]
    assert bus.handler_errors == 3 and bus.published == 2
    assert "boom" in caplog.text and "failed on a" in caplog.text
