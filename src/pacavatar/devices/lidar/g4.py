"""The YDLIDAR G4 driver: ``G4Lidar(Lidar)``.

Protocol facts from ``shared/protocols/g4.md`` (§ numbers below); bytes and values live in
``g4_codec.py``. Usage::

    lidar = G4Lidar("/dev/ttyUSB0")          # or any pyserial URL, or a serial-like object
    lidar.connect()                          # stop, identify, health, set frequency, start
    scans = lidar.read()                     # non-blocking: revolutions completed since last call
    lidar.disconnect()                       # A5 65, close (idempotent)

In the lockstep session: ``G4Lidar(MemoryPort(G4Emulator(body), clock.now), clock=clock.now)``.

Timestamps: a revolution is complete when its closing zero packet is decoded; ``t_s`` of the
``LaserScan`` is that read's clock time minus the revolution period (``scan_time_s`` = 1 / the
frequency the zero packet reports, §4), i.e. the time of its first sample, to within one read
period. ``time_increment_s`` is 0: the counter-clockwise bins of a clockwise scanner are not in
time order (the seam lies at the zero-packet angle), so no single increment describes them.
"""

from __future__ import annotations

import logging
import time
from collections.abc import Callable
from dataclasses import dataclass

import numpy as np

from pacavatar.clock import WallClock
from pacavatar.devices.backoff import Backoff, check_backoff
from pacavatar.devices.base import DeviceError, DeviceTimeout
from pacavatar.devices.lidar.base import Lidar
from pacavatar.devices.lidar.g4_codec import (
    MODE_CONTINUOUS,
    MODE_SINGLE,
    TYPE_HEALTH,
    TYPE_INFO,
    TYPE_MEASUREMENT,
    AnswerParser,
    DeviceInfo,
    G4Revolution,
    G4ScanDecoder,
    Health,
    command,
    decode_device_info,
    decode_frequency,
    decode_health,
    revolution_to_ranges,
    scan_grid,
)
from pacavatar.devices.transport import MemoryPort, SerialLike, open_port
from pacavatar.msgs import LaserScan

__all__ = ["G4Config", "G4Lidar"]

log = logging.getLogger(__name__)

G4_MODEL_CODE = 5  # §1 (SDK YDLIDAR_G4 = 5)


@dataclass(frozen=True, slots=True)
class G4Config:
    """Settings of the G4 driver (defaults: a G4 at 7 Hz, 0.5 deg bins; work in simulation).

    ``port`` is used when the driver is built from config alone; a ``port`` given to the
    constructor wins. ``health_cmd`` is 0x92 (YDLidar-SDK) or 0x91 (Manual / PyLidar3).
    ``range_min_m`` 0.28 is the 9 kHz minimum of ``Dataset.md`` (§1).
    """

    port: str = "/dev/ttyUSB0"
    baud: int = 230400
    scan_frequency_hz: float = 7.0
    angle_bins: int = 720
    range_min_m: float = 0.28
    range_max_m: float = 16.0
    sample_rate_hz: int = 9000
    answer_timeout_ms: int = 500
    scan_start_timeout_ms: int = 1000
    stop_settle_ms: int = 20
    health_cmd: int = 0x92
    max_frequency_steps: int = 40
    reconnect_backoff_ms: int = 250
    reconnect_backoff_max_ms: int = 8000
    wait_poll_ms: int = 2

    def __post_init__(self) -> None:
        if not 5.0 <= self.scan_frequency_hz <= 12.0:
            raise ValueError(f"G4 scan_frequency_hz must be within 5-12 Hz (§1), got {self.scan_frequency_hz}")
        if self.angle_bins < 4:
            raise ValueError(f"angle_bins must be >= 4, got {self.angle_bins}")
        if not 0.0 <= self.range_min_m < self.range_max_m:
            raise ValueError("need 0 <= range_min_m < range_max_m")
        if self.health_cmd not in (0x91, 0x92):
            raise ValueError("health_cmd must be 0x91 or 0x92")
        check_backoff("G4Config", self.reconnect_backoff_ms, self.reconnect_backoff_max_ms)


class G4Lidar(Lidar):
    """A YDLIDAR G4 on a serial port (see the module docstring).

    ``clock`` (seconds) stamps the scans and paces reconnect attempts; it defaults to a wall
    clock. Waits for answers during ``connect()`` use the monotonic wall clock, so a silent
    device times out even under a simulated clock that does not move while connecting.
    """

    def __init__(
        self,
        port: str | SerialLike | None = None,
        config: G4Config = G4Config(),
        clock: Callable[[], float] | None = None,
    ) -> None:
        super().__init__()
        self.config = config
        self._port_spec: str | SerialLike = config.port if port is None else port
        self._clock = clock if clock is not None else WallClock().now
        self._port: SerialLike | None = None
        self._parser = AnswerParser()
        self._decoder = G4ScanDecoder()
        self._state = "idle"  # idle | scanning | lost
        self._info: DeviceInfo | None = None
        self._health: Health | None = None
        self._angle_min, self._angle_inc = scan_grid(config.angle_bins)
        self._backoff = Backoff(config.reconnect_backoff_ms, config.reconnect_backoff_max_ms)
        self._next_attempt_s = 0.0
        self._pending: list[G4Revolution] = []
        self._last_t_s = -np.inf
        self._counters = {
            "scans": 0,
            "port_lost": 0,
            "reconnects": 0,
            "reconnect_failures": 0,
            "frequency_steps": 0,
        }
        self._points_per_scan = 0
        self._revolutions_per_s = 0.0

    # ---------------------------------------------------------------- identity
    @property
    def label(self) -> str:
        where = self._port_spec if isinstance(self._port_spec, str) else type(self._port_spec).__name__
        return f"YDLIDAR G4 on {where}"

    def identity(self) -> dict:
        """Device info read at connect (A5 90): model, firmware, hardware, serial; {} before."""
        if self._info is None:
            return {}
        i = self._info
        return {"model": i.model, "firmware": i.firmware, "hardware": i.hardware, "serial": i.serial}

    def health(self) -> dict:
        """Health read at connect (A5 91/92): status (0 ok, 1 warning, 2 error), name, code."""
        if self._health is None:
            return {}
        h = self._health
        return {"status": h.status, "status_name": h.status_name, "error_code": h.error_code}

    def stats(self) -> dict:
        """Counters (only grow) plus two gauges: ``revolutions_per_s`` (the frequency the last zero
        packet reported) and ``points_per_scan`` (samples in the last revolution)."""
        s: dict = dict(self._decoder.stats())
        s.update(self._counters)
        s["revolutions_per_s"] = self._revolutions_per_s
        s["points_per_scan"] = self._points_per_scan
        return s

    # ---------------------------------------------------------------- lifecycle
    def connect(self) -> None:
        """Open the port, stop any running scan, read device info and health, set the scan
        frequency, start scanning and wait for the scan header. Raises DeviceTimeout /
        DeviceError naming the lidar if it does not answer or reports a health error."""
        if self._state == "scanning":
            return
        self._open()
        try:
            self._initialise()
        except BaseException:
            self._close_port()
            self._state = "idle"
            raise
        self._state = "scanning"

    def disconnect(self) -> None:
        """Stop scanning (A5 65) and close the port; idempotent, never raises for a lost port."""
        if self._port is not None:
            try:
                self._port.write(command("stop"))
            except OSError as exc:
                log.debug("%s: stop on disconnect failed: %s", self.label, exc)
        self._close_port()
        self._state = "idle"

    def read(self) -> list[LaserScan]:
        """Revolutions completed since the last call (non-blocking; never raises for a lost port).

        If the port vanished, emits ``lidar.port_lost`` and retries with exponential backoff on
        later calls; on success emits ``lidar.reconnected``."""
        if self._state == "idle":
            return []
        if self._state == "lost":
            self._maybe_reconnect()
            if self._state != "scanning":
                return []
        try:
            data = self._read_available()
        except OSError as exc:
            self._lose_port(exc)
            return []
        revs = self._pending + self._decoder.feed(data) if data else self._pending
        self._pending = []
        if not revs:
            return []
        return self._to_scans(revs, self._clock())

    # ---------------------------------------------------------------- internals
    def _open(self) -> None:
        spec = self._port_spec
        if isinstance(spec, str):
            self._port = open_port(spec, self.config.baud, timeout_s=0.0)
        else:
            if not getattr(spec, "is_open", True) and hasattr(spec, "open"):
                spec.open()
            self._port = spec

    def _close_port(self) -> None:
        port, self._port = self._port, None
        if port is not None and isinstance(self._port_spec, str):
            try:
                port.close()
            except OSError:
                pass

    def _read_available(self) -> bytes:
        port = self._port
        assert port is not None
        if isinstance(port, MemoryPort):  # the same bytes with one poll of the emulator instead of two
            return port.read_all()
        n = port.in_waiting
        return port.read(n if n > 0 else 1)  # read(1) on an empty line: how pyserial notices a vanished port

    def _write(self, cmd: int | str) -> None:
        assert self._port is not None
        self._port.write(command(cmd))

    def _initialise(self) -> None:
        cfg = self.config
        # Stop any running scan (§2: only A5 65 may be sent while scanning), then let the line
        # go quiet so stale scan bytes do not precede the answers.
        self._write("stop")
        self._drain_until_quiet()
        self._parser.clear()
        self._info = decode_device_info(self._request(0x90, TYPE_INFO, 20, "device info"))
        if self._info.model != G4_MODEL_CODE:
            log.warning("%s: model code %d, expected %d (G4)", self.label, self._info.model, G4_MODEL_CODE)
        self._health = decode_health(self._request(cfg.health_cmd, TYPE_HEALTH, 3, "health"))
        if self._health.status == 2:
            raise DeviceError(
                f"{self.label}: health error (status 2, error code 0x{self._health.error_code:04X}); "
                "check the supply (5 V, 450-550 mA at start-up) and restart the lidar"
            )
        if self._health.status == 1:
            self._emit(self._clock(), "lidar.health_warning", f"error code 0x{self._health.error_code:04X}")
        self._set_frequency()
        self._decoder.reset()
        self._write("start_scan")
        rest = self._wait_scan_header()
        self._pending = self._decoder.feed(rest) if rest else []
        log.info("%s: scanning at %.1f Hz (%s)", self.label, cfg.scan_frequency_hz, self.identity())

    def _drain_until_quiet(self) -> None:
        cfg = self.config
        t_end = time.monotonic() + cfg.answer_timeout_ms / 1000.0
        quiet_since = time.monotonic()
        while time.monotonic() < t_end:
            if self._read_available():
                quiet_since = time.monotonic()
            elif time.monotonic() - quiet_since >= cfg.stop_settle_ms / 1000.0:
                return
            else:
                self._idle_wait()

    def _idle_wait(self) -> None:
        """Yield between polls of a port while waiting for an answer (bounded by a deadline)."""
        time.sleep(self.config.wait_poll_ms / 1000.0)

    def _request(self, cmd: int, type_: int, length: int, what: str) -> bytes:
        """Send ``A5 cmd`` and return the content of its single-mode answer (§3)."""
        self._write(cmd)
        timeout_s = self.config.answer_timeout_ms / 1000.0
        deadline = time.monotonic() + timeout_s
        while True:
            data = self._read_available()
            if data:
                self._parser.feed(data)
                while (ans := self._parser.next_answer()) is not None:
                    hdr, payload = ans
                    if hdr.mode == MODE_SINGLE and hdr.type == type_ and hdr.length == length:
                        return payload
                    log.debug("%s: ignoring answer %s while waiting for %s", self.label, hdr, what)
            elif time.monotonic() > deadline:
                raise DeviceTimeout(
                    f"{self.label}: no answer to {what} (A5 {cmd:02X}) within {self.config.answer_timeout_ms} ms; "
                    f"is it a G4 at {self.config.baud} baud, powered with 5 V?"
                )
            else:
                self._idle_wait()

    def _get_frequency_hz(self) -> float:
        return decode_frequency(self._request(0x0D, TYPE_INFO, 4, "get scan frequency"))

    def _set_frequency(self) -> None:
        """Step the set scan frequency with +1 / -1 / +0.1 / -0.1 Hz (0B / 0C / 09 / 0A) until
        get-frequency (0D) reports the configured value (§2)."""
        target = int(round(self.config.scan_frequency_hz * 10))  # 0.1 Hz units
        for _ in range(self.config.max_frequency_steps + 1):
            current = int(round(self._get_frequency_hz() * 10))
            diff = target - current
            if diff == 0:
                return
            if diff >= 10:
                cmd = 0x0B
            elif diff <= -10:
                cmd = 0x0C
            elif diff > 0:
                cmd = 0x09
            else:
                cmd = 0x0A
            self._request(cmd, TYPE_INFO, 4, "scan frequency step")
            self._counters["frequency_steps"] += 1
        raise DeviceError(
            f"{self.label}: scan frequency did not reach {target / 10:.1f} Hz after "
            f"{self.config.max_frequency_steps} steps (last reported {current / 10:.1f} Hz)"
        )

    def _wait_scan_header(self) -> bytes:
        """Wait for ``A5 5A 05 00 00 40 81`` (§2); return the bytes after it."""
        deadline = time.monotonic() + self.config.scan_start_timeout_ms / 1000.0
        while True:
            data = self._read_available()
            if data:
                self._parser.feed(data)
                while (ans := self._parser.next_answer()) is not None:
                    hdr, _ = ans
                    if hdr.mode == MODE_CONTINUOUS and hdr.type == TYPE_MEASUREMENT:
                        rest = self._parser.rest
                        self._parser.clear()
                        return rest
            elif time.monotonic() > deadline:
                raise DeviceTimeout(
                    f"{self.label}: no scan header (A5 5A 05 00 00 40 81) within "
                    f"{self.config.scan_start_timeout_ms} ms of start (A5 60)"
                )
            else:
                self._idle_wait()

    def _to_scans(self, revs: list[G4Revolution], t_now: float) -> list[LaserScan]:
        cfg = self.config
        periods = [
            1.0 / r.scan_frequency_hz if r.scan_frequency_hz > 0 else len(r.distances_mm) / cfg.sample_rate_hz
            for r in revs
        ]
        # Revolutions completed in one read end one after the other: the last ends now. (One
        # revolution, the usual case: the same two float operations without numpy's overhead.)
        if len(periods) == 1:
            t_ends = [(t_now - periods[0]) + periods[0]]
        else:
            t_ends = (t_now - float(np.sum(periods)) + np.cumsum(periods)).tolist()
        scans = []
        for rev, period, t1 in zip(revs, periods, t_ends):
            t_s = max(t1 - period, np.nextafter(self._last_t_s, np.inf))
            self._last_t_s = t_s
            scans.append(
                LaserScan(
                    t_s=t_s,
                    angle_min_rad=self._angle_min,
                    angle_increment_rad=self._angle_inc,
                    ranges_m=revolution_to_ranges(rev, cfg.angle_bins, cfg.range_min_m, cfg.range_max_m),
                    range_min_m=cfg.range_min_m,
                    range_max_m=cfg.range_max_m,
                    scan_time_s=period,
                    time_increment_s=0.0,
                )
            )
            self._points_per_scan = len(rev.distances_mm)
            self._revolutions_per_s = rev.scan_frequency_hz
        self._counters["scans"] += len(scans)
        return scans

    def _lose_port(self, exc: BaseException) -> None:
        now = self._clock()
        log.warning("%s: port lost (%s); reconnecting", self.label, exc)
        self._emit(now, "lidar.port_lost", str(exc))
        self._counters["port_lost"] += 1
        self._close_port()
        self._state = "lost"
        self._backoff.reset()
        self._next_attempt_s = now + self._backoff.next_delay_s()

    def _maybe_reconnect(self) -> None:
        now = self._clock()
        if now < self._next_attempt_s:
            return
        try:
            self._open()
            self._initialise()
        except (OSError, DeviceError) as exc:
            self._close_port()
            self._counters["reconnect_failures"] += 1
            delay_s = self._backoff.next_delay_s()
            self._next_attempt_s = now + delay_s
            log.info("%s: reconnect failed (%s); next try in %d ms", self.label, exc, delay_s * 1000)
            return
        self._state = "scanning"
        self._counters["reconnects"] += 1
        self._emit(self._clock(), "lidar.reconnected", f"after {self._counters['reconnect_failures']} failed tries")
        log.info("%s: reconnected", self.label)
