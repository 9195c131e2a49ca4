"""The host end of one FSR16/VIB8 board link: port, frame decoder, request/answer, and the one
connect / lose / reconnect state machine with its backoff.

Both board drivers (``pressure_mat/fsr16.py``, ``belt/vib8.py``) use one :class:`BoardLink` for the
frames and one :class:`BoardConnection` for its state: closed, up, lost (waiting out the backoff)
or in a reconnect handshake (sent, not yet answered). What differs between the boards (the
handshake's frames, what counts as silence) the driver passes in. A :class:`BoardLink`
never opens a port in its constructor. Ownership: a port given as a path or pyserial URL is opened
and closed here; a serial-like object given by the caller is used as it is, never closed (the
caller owns it), and re-opened with its own ``open()`` after a loss if it has one.

Blocking waits (only in :meth:`request`, used by ``connect``/``disconnect``/``ping``) are bounded by
the wall clock, so they also end when the session runs on a ``SimClock`` that does not move while
it waits; a ``MemoryPort`` answers at once, a pty or USB port within milliseconds.
"""

from __future__ import annotations

import logging
import time
from collections.abc import Callable

from pacavatar.devices.backoff import Backoff, check_backoff
from pacavatar.devices.base import DeviceError, DeviceTimeout
from pacavatar.devices.boards_codec import (
    BOARD_TO_HOST,
    Ack,
    ErrorCode,
    ErrorFrame,
    Frame,
    GetInfo,
    Info,
    StreamDecoder,
    encode_frame,
)
from pacavatar.devices.transport import MemoryPort, SerialLike, open_port

__all__ = ["Backoff", "BoardConnection", "BoardLink", "LinkState"]

log = logging.getLogger(__name__)


def _error_name(code: int) -> str:
    try:
        return ErrorCode(code).name.lower()
    except ValueError:
        return f"code {code}"


class BoardLink:
    """Frames to and from one board. ``what`` names the device in errors ("mattress (FSR16)")."""

    def __init__(
        self,
        port: str | SerialLike,
        *,
        baudrate: int,
        what: str,
        answer_timeout_ms: int,
        answer_retries: int,
    ) -> None:
        self.spec = port
        self.baudrate = baudrate
        self.what = what
        self.answer_timeout_s = answer_timeout_ms / 1000.0
        self.answer_retries = answer_retries
        self.port: SerialLike | None = None
        self.decoder = StreamDecoder(BOARD_TO_HOST)
        self.backlog: list[Frame] = []
        """Frames read while waiting for an answer that were not that answer (oldest first)."""
        self._seq = 0

    @property
    def port_name(self) -> str:
        return self.spec if isinstance(self.spec, str) else type(self.spec).__name__

    @property
    def is_open(self) -> bool:
        return self.port is not None

    # --- port ----------------------------------------------------------------------------------

    def open(self) -> None:
        """Open (or re-open) the port and resynchronise. Raises ``OSError`` if it is not there."""
        if isinstance(self.spec, str):
            self.port = open_port(self.spec, self.baudrate, timeout_s=0.0)
        else:
            port = self.spec
            if not getattr(port, "is_open", True) and hasattr(port, "open"):
                port.open()
            self.port = port
        self.decoder.resync()
        self.backlog.clear()
        self.port.reset_input_buffer()
        # a lone delimiter ends whatever partial frame the board may hold (boards.md: resync at 0x00)
        self.port.write(b"\x00")

    def close(self) -> None:
        """Forget the port; close it only if this link opened it."""
        port, self.port = self.port, None
        if port is not None and isinstance(self.spec, str):
            try:
                port.close()
            except OSError:
                pass

    # --- frames --------------------------------------------------------------------------------

    def send(self, cls: type[Frame], *fields) -> int:
        """Write one host frame with the next host seq; returns that seq. Raises ``OSError``."""
        if self.port is None:
            raise OSError(f"{self.what}: port is not open")
        seq = self._seq
        self._seq = (seq + 1) & 0xFF
        self.port.write(encode_frame(cls(seq, *fields)))
        return seq

    def read_frames(self) -> list[Frame]:
        """Frames received since the last call, backlog first (non-blocking). Raises ``OSError``."""
        out, self.backlog = self.backlog, []
        port = self.port
        if port is None:
            return out
        if type(port) is MemoryPort:  # the lockstep session's port: what in_waiting + read give, in one pump
            data = port.read_all()
        else:
            n = port.in_waiting
            data = port.read(n) if n else b""
        if data:
            if out:
                out += self.decoder.feed(data)
            else:
                out = self.decoder.feed(data)
        return out

    def request(self, cls: type[Frame], *fields, name: str | None = None) -> Frame:
        """Send one frame and wait for its answer (INFO for GET_INFO, else the ACK of its seq).

        Other frames read meanwhile go to :attr:`backlog`. Retries ``answer_retries`` times.
        Raises :class:`DeviceError` on an ERROR answer, :class:`DeviceTimeout` on no answer.
        """
        name = name or cls.__name__
        for attempt in range(self.answer_retries + 1):
            try:
                seq = self.send(cls, *fields)
                answer = self._wait_answer(cls, seq)
            except OSError as exc:
                raise DeviceError(f"{self.what} on {self.port_name}: port failed during {name}: {exc}") from exc
            if answer is None:
                log.debug("%s: no answer to %s (attempt %d)", self.what, name, attempt + 1)
                continue
            if isinstance(answer, ErrorFrame):
                raise DeviceError(
                    f"{self.what} on {self.port_name} refused {name}: ERROR {answer.code} ({_error_name(answer.code)})"
                )
            return answer
        raise DeviceTimeout(
            f"{self.what} on {self.port_name} did not answer {name} within "
            f"{self.answer_timeout_s * 1000:.0f} ms ({self.answer_retries + 1} tries)"
        )

    def _wait_answer(self, cls: type[Frame], seq: int) -> Frame | None:
        want_info = cls is GetInfo  # boards.md: GET_INFO is answered by INFO, the others by ACK/ERROR
        deadline = time.monotonic() + self.answer_timeout_s
        port = self.port
        assert port is not None
        while True:
            n = port.in_waiting
            data = port.read(n) if n else b""
            if data:
                for frame in self.decoder.feed(data):
                    if want_info and isinstance(frame, Info):
                        return frame
                    if isinstance(frame, Ack) and frame.acked_seq == seq and not want_info:
                        return frame
                    if isinstance(frame, ErrorFrame) and frame.offending_seq == seq:
                        return frame
                    self.backlog.append(frame)
                continue
            if time.monotonic() >= deadline:
                return None
            time.sleep(0.001)  # wait for the answer's bytes (bounded by the deadline above)

    def check_info(self, info: Info, board: str) -> dict:
        """The INFO JSON object; :class:`DeviceError` unless its ``board`` is ``board``."""
        try:
            fields = info.fields()
        except ValueError as exc:
            raise DeviceError(f"{self.what} on {self.port_name} sent invalid INFO {info.text!r}: {exc}") from None
        if fields.get("board") != board:
            raise DeviceError(
                f"{self.what} on {self.port_name}: expected board {board!r}, INFO says {fields.get('board')!r}"
            )
        return fields

    def counts(self) -> dict[str, int]:
        return self.decoder.counts()


def check_link_config(cfg, name: str, positive_ms: tuple[str, ...] = ()) -> None:
    """The checks both board drivers' configs share: timeouts and backoffs > 0 (the common ones
    plus ``positive_ms``), retries >= 0, and a backoff ceiling at least the initial backoff."""
    for field_name in (
        "answer_timeout_ms",
        "silence_timeout_ms",
        "reconnect_backoff_ms",
        "reconnect_backoff_max_ms",
        *positive_ms,
    ):
        if getattr(cfg, field_name) <= 0:
            raise ValueError(f"{name}.{field_name} must be > 0, got {getattr(cfg, field_name)}")
    if cfg.answer_retries < 0:
        raise ValueError(f"{name}.answer_retries must be >= 0")
    check_backoff(name, cfg.reconnect_backoff_ms, cfg.reconnect_backoff_max_ms)


def link_from_config(port, config, what: str) -> BoardLink:
    """The link both board drivers build from their config."""
    return BoardLink(
        port,
        baudrate=config.baudrate,
        what=what,
        answer_timeout_ms=config.answer_timeout_ms,
        answer_retries=config.answer_retries,
    )


class LinkState:
    """The states of a :class:`BoardConnection`."""

    CLOSED = "closed"  # not connected (before connect(), after disconnect())
    UP = "up"  # the board answers (the mattress streams, the belt takes patterns)
    LOST = "lost"  # the port or the board went away: retry when the backoff has passed
    HANDSHAKE = "handshake"  # re-opened, the handshake sent, its answers not all seen yet


Emit = Callable[..., None]  # Device._emit(t_s, kind, detail)


class BoardConnection:
    """The connect / lose / reconnect state machine of one board (both board drivers use it).

    ``connect`` opens the port and runs the driver's blocking handshake; ``lose`` closes it, emits
    ``<kind>.port_lost`` if the board was up and schedules a retry after the backoff; when
    ``due``, ``try_reconnect`` re-opens it and sends the driver's handshake without waiting (the
    driver checks the answers as they arrive and calls ``reconnected``, which emits
    ``<kind>.reconnected``), and ``handshake_overdue`` says when they did not come in time. The
    counters ``port_lost``, ``reconnect_attempts`` and ``reconnects`` only grow.
    """

    def __init__(self, link: BoardLink, config, *, kind: str, name: str, emit: Emit) -> None:
        self.link = link
        self.kind = kind  # the events' prefix: "mat", "belt"
        self.name = name  # in the log: "mattress", "belt"
        self._emit = emit
        self.backoff = Backoff(config.reconnect_backoff_ms, config.reconnect_backoff_max_ms)
        self.handshake_timeout_s = config.answer_timeout_ms / 1000.0
        self.state = LinkState.CLOSED
        self.retry_at_s = 0.0
        self.handshake_deadline_s = 0.0
        self.last_rx_s = 0.0
        self.port_lost = 0
        self.reconnect_attempts = 0
        self.reconnects = 0

    @property
    def up(self) -> bool:
        return self.state == LinkState.UP

    def connect(self, now: float, handshake: Callable[[BoardLink], object]) -> bool:
        """Open the port and run ``handshake(link)`` (blocking requests); False if already
        connected. Raises :class:`DeviceError` / :class:`DeviceTimeout` naming the board."""
        if self.state != LinkState.CLOSED:
            return False
        link = self.link
        try:
            link.open()
        except OSError as exc:
            raise DeviceError(f"{link.what}: cannot open {link.port_name}: {exc}") from exc
        try:
            handshake(link)
        except DeviceError:
            link.close()
            raise
        self.state = LinkState.UP
        self.last_rx_s = now
        return True

    def disconnect(self, goodbye: Callable[[BoardLink], object]) -> bool:
        """``goodbye(link)`` if the port is open (its failure is logged), then release the port.
        Idempotent; never raises; False if it was closed already."""
        if self.state == LinkState.CLOSED:
            return False
        if self.link.is_open and self.state in (LinkState.UP, LinkState.HANDSHAKE):
            try:
                goodbye(self.link)
            except (OSError, DeviceError) as exc:
                log.warning("%s: %s", self.name, exc)
        self.link.close()
        self.state = LinkState.CLOSED
        return True

    def received(self, now: float) -> None:
        """Bytes came from the board at ``now``."""
        self.last_rx_s = now

    def silent_ms(self, now: float) -> float:
        return (now - self.last_rx_s) * 1000.0

    def due(self, now: float) -> bool:
        """Lost, and the backoff has passed (with a float tolerance on a ``SimClock``)."""
        return self.state == LinkState.LOST and now + 1e-9 >= self.retry_at_s

    def try_reconnect(self, now: float, send_handshake: Callable[[BoardLink], object]) -> bool:
        """Re-open the port and ``send_handshake(link)`` (sends only, never waits): True when it is
        in the handshake; after a failure the next attempt waits a longer backoff."""
        self.reconnect_attempts += 1
        link = self.link
        try:
            link.open()
            send_handshake(link)
        except OSError as exc:
            link.close()
            self.retry_at_s = now + self.backoff.next_delay_s()
            log.debug("%s reopen failed: %s", self.name, exc)
            return False
        self.state = LinkState.HANDSHAKE
        self.handshake_deadline_s = now + self.handshake_timeout_s
        self.last_rx_s = now
        return True

    def handshake_overdue(self, now: float) -> bool:
        return self.state == LinkState.HANDSHAKE and now > self.handshake_deadline_s

    def reconnected(self, now: float, detail: str) -> None:
        """The handshake was answered: up again (``<kind>.reconnected``), the backoff from the start."""
        self.state = LinkState.UP
        self.reconnects += 1
        self.backoff.reset()
        self._emit(now, f"{self.kind}.reconnected", detail)
        log.info("%s reconnected on %s", self.name, self.link.port_name)

    def lose(self, now: float, detail: str) -> None:
        """The port failed or the board went quiet: close, retry after the backoff."""
        was = self.state
        self.link.close()
        self.state = LinkState.LOST
        self.retry_at_s = now + self.backoff.next_delay_s()
        if was == LinkState.UP:
            self.port_lost += 1
            self._emit(now, f"{self.kind}.port_lost", detail)
            log.warning("%s on %s lost: %s", self.name, self.link.port_name, detail)
        else:
            log.debug("%s reconnect failed: %s", self.name, detail)

    def stats(self) -> dict[str, int]:
        return {
            "port_lost": self.port_lost,
            "reconnect_attempts": self.reconnect_attempts,
            "reconnects": self.reconnects,
        }
