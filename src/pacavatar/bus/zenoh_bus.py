"""The Zenoh bus: the same ``publish``/``subscribe`` shape as ``bus/local.py``, across machines.

::

    bus = ZenohBus(ZenohBusConfig(avatar_id="a1", listen=("tcp/0.0.0.0:7447",)))
    bus.connect()                                   # opens the Zenoh session (peer mode)
    bus.subscribe(keys.BASE_CMD, handler)           # handler(topic, msg) on a Zenoh thread
    bus.publish(keys.BASE_STATE, state)             # encoded by bus/codec.py
    bus.declare_alive("robot")                      # liveliness token pacavatar/a1/alive/robot
    bus.watch_alive("operator", on_change)          # on_change(alive: bool)
    bus.close()

Every key is ``pacavatar/<avatar-id>/<topic>`` (``keys.key_expr``), so several avatars share one
network. Payloads are wire frames (``bus/codec.py``); a payload that does not decode is counted in
``stats()["rejected"]`` and dropped before any handler sees it. Handlers run on Zenoh's callback
threads, not the caller's: a node that is not thread-safe hands messages to its own loop (the live
runners use a queue). A handler that raises is logged and counted, as on the local bus.

Peer mode, multicast scouting off unless asked for; the link lease (``lease_ms``, about 1 s) is
what makes a vanished peer's liveliness token disappear. Authentication: Zenoh user/password
(``usrpwd``) and/or mutual TLS (``tls/`` endpoints with certificates from ``pacavatar certs``);
see ``docs/deployment.md``.
"""

from __future__ import annotations

import json
import logging
import threading
import time
from collections.abc import Callable
from dataclasses import dataclass
from typing import Any

from pacavatar.bus import keys
from pacavatar.bus.codec import MAX_BODY_BYTES, WireCodec

__all__ = ["ZenohBus", "ZenohBusConfig", "ALIVE", "LINK_STATUS", "TIME_PING", "TIME_PONG"]

log = logging.getLogger(__name__)

Handler = Callable[[str, Any], None]

# Topics the live runners add to bus/keys.py's (relative, under the avatar prefix).
ALIVE, LINK_STATUS, TIME_PING, TIME_PONG = keys.ALIVE, keys.LINK_STATUS, keys.TIME_PING, keys.TIME_PONG  # re-exported

_REALTIME_TOPICS = frozenset({keys.BASE_CMD, keys.CONTROL, TIME_PING, TIME_PONG, LINK_STATUS})
_DROPPABLE_TOPICS = frozenset({keys.CAMERA_IMAGE, keys.LIDAR_SCAN, keys.SLAM_MAP})

PAYLOAD_LIMITS: tuple[tuple[str, int], ...] = (
    (keys.BASE_CMD, 1024),  # a WheelCommand frame is ~110 bytes
    (keys.CONTROL, 4096),
    (TIME_PING, 1024),
    (TIME_PONG, 1024),
    (LINK_STATUS, 65536),
)
"""Largest payload (bytes) accepted per topic, checked on the payload's length before it is copied
or decoded; other topics are bounded by ``default_max_payload_bytes`` (the codec's body limit)."""
OVERSIZE_LOG_INTERVAL_S = 5.0


@dataclass(frozen=True, slots=True)
class ZenohBusConfig:
    """Where to listen/connect and how to authenticate. Defaults: one machine, no auth."""

    avatar_id: str = "avatar"
    listen: tuple[str, ...] = ()  # e.g. ("tcp/0.0.0.0:7447",) or ("tls/0.0.0.0:7447",)
    connect: tuple[str, ...] = ()  # e.g. ("tcp/robot.local:7447",)
    multicast_scouting: bool = False
    lease_ms: int = 1000  # a silent peer is declared gone after this (liveliness, links)
    keep_alive_per_lease: int = 4
    express: bool = True  # no batching: each sample leaves at once (latency over throughput)
    # mutual TLS (PEM files; see security.py / `pacavatar certs`)
    tls_root_ca_path: str = ""
    tls_cert_path: str = ""
    tls_key_path: str = ""
    tls_mutual: bool = True
    tls_verify_name: bool = True
    # Zenoh user/password authentication
    user: str = ""
    password: str = ""
    credentials_path: str = ""  # "user:password" lines a listener accepts
    # payload size limits (bytes), per topic, checked before any copy or decode
    max_payload_bytes: tuple[tuple[str, int], ...] = PAYLOAD_LIMITS
    default_max_payload_bytes: int = MAX_BODY_BYTES + 1024

    def payload_limit(self, topic: str) -> int:
        """The largest payload accepted on ``topic``."""
        for t, n in self.max_payload_bytes:
            if t == topic:
                return n
        return self.default_max_payload_bytes

    access_control: str = ""  # Zenoh's access_control block as JSON (security.acl_config); "" = none

    def zenoh_config(self) -> Any:
        """The ``zenoh.Config`` of these settings."""
        import zenoh

        c = zenoh.Config()

        def put(key: str, value: object) -> None:
            c.insert_json5(key, json.dumps(value))

        put("mode", "peer")
        put("listen/endpoints", list(self.listen))
        put("connect/endpoints", list(self.connect))
        put("scouting/multicast/enabled", bool(self.multicast_scouting))
        put("scouting/gossip/enabled", bool(self.multicast_scouting))
        put("transport/link/tx/lease", int(self.lease_ms))
        put("transport/link/tx/keep_alive", int(self.keep_alive_per_lease))
        if self.tls_root_ca_path:
            put("transport/link/tls/root_ca_certificate", self.tls_root_ca_path)
            put("transport/link/tls/enable_mtls", bool(self.tls_mutual))
            put("transport/link/tls/verify_name_on_connect", bool(self.tls_verify_name))
            if self.tls_cert_path and self.tls_key_path:
                put("transport/link/tls/listen_certificate", self.tls_cert_path)
                put("transport/link/tls/listen_private_key", self.tls_key_path)
                put("transport/link/tls/connect_certificate", self.tls_cert_path)
                put("transport/link/tls/connect_private_key", self.tls_key_path)
        if self.user:
            put("transport/auth/usrpwd/user", self.user)
            put("transport/auth/usrpwd/password", self.password)
        if self.credentials_path:
            put("transport/auth/usrpwd/dictionary_file", self.credentials_path)
        if self.access_control:
            c.insert_json5("access_control", self.access_control)
        return c


class ZenohBus:
    """Publish/subscribe of pacavatar messages over a Zenoh session (see the module docstring)."""

    def __init__(self, config: ZenohBusConfig = ZenohBusConfig()) -> None:
        keys.key_expr(config.avatar_id, "x")  # validates the avatar id
        self.config = config
        self.codec = WireCodec()
        self.prefix = f"pacavatar/{config.avatar_id}/"
        self._session: Any = None
        self._publishers: dict[str, Any] = {}
        self._subscribers: list[Any] = []
        self._tokens: dict[str, Any] = {}
        self._lock = threading.Lock()
        self.published = 0
        self.handler_errors = 0
        self.received = 0
        self.oversize: dict[str, int] = {}  # payloads refused for their size, per topic
        self._oversize_logged: dict[str, tuple[float, int]] = {}  # topic -> (last log time, count then)

    # -- lifecycle ------------------------------------------------------------------------------
    def connect(self) -> None:
        import zenoh

        if self._session is not None:
            return
        self._session = zenoh.open(self.config.zenoh_config())
        log.info(
            "zenoh session %s for %s (listen %s, connect %s)",
            self._session.zid(),
            self.prefix,
            self.config.listen,
            self.config.connect,
        )

    def close(self) -> None:
        s, self._session = self._session, None
        if s is None:
            return
        self._publishers.clear()
        self._subscribers.clear()
        self._tokens.clear()
        try:
            s.close()
        except Exception as exc:  # noqa: BLE001 - closing must never raise out of a shutdown path
            log.warning("zenoh close: %s", exc)

    def __enter__(self) -> ZenohBus:
        self.connect()
        return self

    def __exit__(self, *exc: object) -> None:
        self.close()

    @property
    def session(self) -> Any:
        if self._session is None:
            raise RuntimeError("ZenohBus is not connected (call connect() first)")
        return self._session

    def key(self, topic: str) -> str:
        return keys.key_expr(self.config.avatar_id, topic)

    # -- publish --------------------------------------------------------------------------------
    def _publisher(self, topic: str) -> Any:
        pub = self._publishers.get(topic)
        if pub is None:
            import zenoh

            with self._lock:
                pub = self._publishers.get(topic)
                if pub is None:
                    realtime = topic in _REALTIME_TOPICS
                    pub = self.session.declare_publisher(
                        self.key(topic),
                        express=self.config.express,
                        priority=zenoh.Priority.REAL_TIME if realtime else zenoh.Priority.DATA,
                        congestion_control=zenoh.CongestionControl.DROP
                        if topic in _DROPPABLE_TOPICS
                        else zenoh.CongestionControl.BLOCK,
                    )
                    self._publishers[topic] = pub
        return pub

    def publish(self, topic: str, msg: Any) -> None:
        """Encode and send ``msg`` on ``topic`` (a relative topic)."""
        self.publish_raw(topic, self.codec.encode(topic, msg))

    def publish_raw(self, topic: str, payload: bytes) -> None:
        """Send bytes as they are (tests inject garbage this way)."""
        self._publisher(topic).put(payload)
        self.published += 1

    # -- subscribe ------------------------------------------------------------------------------
    def subscribe(self, topic: str, handler: Handler, remote_only: bool = False) -> None:
        """``handler(topic, msg)`` for every decodable message on ``topic`` (on a Zenoh thread).

        A Zenoh session hears its own publications too; ``remote_only`` keeps those out (a program
        that both publishes and listens on a topic, e.g. ``events``, already has its own)."""
        import zenoh

        origin = zenoh.Locality.REMOTE if remote_only else zenoh.Locality.ANY
        self._subscribers.append(
            self.session.declare_subscriber(
                self.key(topic), lambda s: self._deliver(topic, s, handler), allowed_origin=origin
            )
        )

    def subscribe_all(self, handler: Handler) -> None:
        """``handler(topic, msg)`` for every message of this avatar (liveliness excluded)."""
        n = len(self.prefix)

        def cb(sample: Any) -> None:
            topic = str(sample.key_expr)[n:]
            self._deliver(topic, sample, handler)

        self._subscribers.append(self.session.declare_subscriber(self.prefix + "**", cb))

    def _deliver(self, topic: str, sample: Any, handler: Handler) -> None:
        self.received += 1
        size = len(sample.payload)  # the length only: no copy of a payload that may be refused
        limit = self.config.payload_limit(topic)
        if size > limit:
            self._refuse_oversize(topic, size, limit)
            return
        msg = self.codec.decode(sample.payload.to_bytes())
        if msg is None:
            log.debug("rejected a malformed payload on %s", topic)
            return
        try:
            handler(topic, msg)
        except Exception:
            self.handler_errors += 1
            log.exception("bus subscriber %r failed on %s", handler, topic)

    def _refuse_oversize(self, topic: str, size: int, limit: int) -> None:
        """Count a payload refused for its size (``rejected.oversize``); log once per interval per topic."""
        self.codec.rejected["oversize"] += 1
        n = self.oversize[topic] = self.oversize.get(topic, 0) + 1
        now = time.monotonic()
        last_t, last_n = self._oversize_logged.get(topic, (-float("inf"), 0))
        if now - last_t >= OVERSIZE_LOG_INTERVAL_S:
            self._oversize_logged[topic] = (now, n)
            log.warning("refused %d payload(s) over %d bytes on %s (latest %d bytes)", n - last_n, limit, topic, size)

    # -- liveliness -----------------------------------------------------------------------------
    def declare_alive(self, name: str) -> None:
        """Hold the liveliness token ``alive/<name>`` while this session lives."""
        if name not in self._tokens:
            self._tokens[name] = self.session.liveliness().declare_token(self.key(f"{ALIVE}/{name}"))

    def watch_alive(self, name: str, on_change: Callable[[bool], None]) -> None:
        """``on_change(True)`` when ``alive/<name>`` appears (also if it already exists), False when it goes."""
        import zenoh

        def cb(sample: Any) -> None:
            try:
                on_change(sample.kind == zenoh.SampleKind.PUT)
            except Exception:
                self.handler_errors += 1
                log.exception("liveliness handler failed for %s", name)

        self._subscribers.append(
            self.session.liveliness().declare_subscriber(self.key(f"{ALIVE}/{name}"), cb, history=True)
        )

    def stats(self) -> dict[str, int]:
        return {
            "published": self.published,
            "received": self.received,
            "handler_errors": self.handler_errors,
            **self.codec.stats(),
        }
