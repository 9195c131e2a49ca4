"""A byte-exact YDLIDAR G4 emulator (the Emulator protocol of ``devices/transport.py``).

It answers every §2 command of ``shared/protocols/g4.md`` with the exact bytes and, after
``A5 60``, streams §4 scan packets at the sample rate, timed by the clock the transport passes in
(``MemoryPort``: the session clock; ``PtyEmulator``: ``time.monotonic()``):

* sample ``k`` of a scan is taken at ``t_start + k / sample_rate_hz`` at the raw (first-level)
  clockwise angle ``360 * frac(k * f / sample_rate_hz)``; revolution ``r`` starts with the first
  sample past 0 deg, which is sent alone as the zero packet (CT bit 0 = 1, CT bits 7:1 = the scan
  frequency in 0.1 Hz); the rest of the revolution goes in packets of up to 80 samples whose sizes
  are mixed (mostly 80, some shorter) from a seeded generator;
* a packet is sent once its last sample has been taken;
* ranges come from the ``LidarBody``. The driver will add the §4 second-level correction
  ``c(D)`` to the raw angle ``a`` of each sample, so the emulator measures the body at the bearing
  ``b`` that solves ``b = a + c(D(b))`` by fixed-point iteration, warm-started from the solution
  at the same raw angle one revolution earlier; it contracts because ``|dc/dD| * |dD/db|`` is
  well below 1 except near corners of very near walls. It stops when no sample moves more than
  1 mm along its arc, or after ``fixed_point_iterations`` body queries (default 2: in a still
  room samples converge over a few revolutions, corners of walls within 0.5 m last, with errors
  up to ~1 cm meanwhile; range noise of the body itself limits it anyway). After the driver's
  correction each sample therefore lands on the bearing it was measured at;
* distances of ``nan``, below ``min_range_m`` or above ``max_range_m`` are sent as 0 (invalid).

Packet generation is vectorised: each ``poll`` builds all due packets with a few numpy calls and
one ``body.measure`` per group of at most ``max_samples_per_measure`` samples and iteration; the
fixed-point arithmetic between body queries is one compiled pass per iteration
(``_g4_kernels.fixed_point_step``, the numpy version's operations element by element).

``StaticRoomBody`` is a ``LidarBody`` for a fixed rectangular room (tests and demos).
"""

from __future__ import annotations

import bisect
import logging
import math
from dataclasses import dataclass, field

import numpy as np

from pacavatar.devices.lidar._g4_kernels import fixed_point_step, plan_layout, warm_start
from pacavatar.devices.lidar.body import LidarBody
from pacavatar.devices.lidar.g4_codec import (
    FREQ_STEP_CMDS,
    RANGING_CODES_HZ,
    SCAN_START_HEADER,
    SECOND_LEVEL_TABLE_DEG,
    TYPE_INFO,
    DeviceInfo,
    Health,
    encode_answer,
    encode_device_info,
    encode_frequency,
    encode_health,
)

__all__ = ["G4Emulator", "G4Faults", "StaticRoomBody"]

log = logging.getLogger(__name__)

_WARM_SLOTS_PER_DEG = 10
_FIXED_POINT_TOL_MM = 1.0  # fixed-point tolerance: 1 mm of arc at the sample's range
_FIXED_POINT_TOL_MM4_DEG = _FIXED_POINT_TOL_MM * 4.0 * 180.0 / math.pi  # the same in (deg x 4 mm)
_CW_DEG_TO_CCW_RAD = -math.pi / 180.0  # the G4's clockwise degrees -> the body's counter-clockwise radians
_MIN_FREQ_CENTIHZ = 500  # §1: 5-12 Hz
_MAX_FREQ_CENTIHZ = 1200


@dataclass
class G4Faults:
    """Fault hooks for tests (mutable on purpose: flip them while a driver runs).

    * ``silent``: the device answers nothing and ignores commands (wrong baud, no power).
    * ``unanswered``: command codes that get no answer (and have no effect).
    * ``health_status`` / ``health_error_code``: what A5 91 / A5 92 report (0 ok, 1 warn, 2 error).
    * ``frequency_stuck``: the scan-frequency step commands answer but do not change it.
    * ``drop_packet_every``: while scanning, drop every n-th packet (0 = never).
    """

    silent: bool = False
    unanswered: frozenset[int] = field(default_factory=frozenset)
    health_status: int = 0
    health_error_code: int = 0
    frequency_stuck: bool = False
    drop_packet_every: int = 0


DEFAULT_DEVICE_INFO = DeviceInfo(model=5, firmware_major=1, firmware_minor=2, hardware=1, serial="2026121300000042")


class G4Emulator:
    """A YDLIDAR G4 in software: ``receive(data, t_s)`` / ``poll(t_s)`` (transport.Emulator).

    ``sample_rate_hz`` is the ranging frequency (9 kHz default; D0 cycles 4 / 8 / 9 kHz);
    ``scan_frequency_hz`` the initial set scan frequency (5-12 Hz, 0.01 Hz resolution).
    ``commands`` logs every command code received; ``commands_while_scanning`` those other than
    stop that arrived while scanning (the Manual p.12 forbids them; the emulator ignores them).
    """

    def __init__(
        self,
        body: LidarBody,
        sample_rate_hz: int = 9000,
        scan_frequency_hz: float = 7.0,
        *,
        seed: int = 0,
        device_info: DeviceInfo = DEFAULT_DEVICE_INFO,
        min_range_m: float = 0.1,
        max_range_m: float = 16.0,
        fixed_point_iterations: int = 2,
        max_samples_per_measure: int = 256,
    ) -> None:
        freq_centi = int(round(scan_frequency_hz * 100))
        if not _MIN_FREQ_CENTIHZ <= freq_centi <= _MAX_FREQ_CENTIHZ:
            raise ValueError(f"G4 scan frequency must be 5-12 Hz, got {scan_frequency_hz}")
        self.body = body
        self.sample_rate_hz = int(sample_rate_hz)
        codes = {hz: code for code, hz in RANGING_CODES_HZ.items()}
        self.ranging_code = codes.get(self.sample_rate_hz, 2)
        self.freq_centihz = freq_centi
        self.device_info = device_info
        self.min_range_m = min_range_m
        self.max_range_m = max_range_m
        self.fixed_point_iterations = fixed_point_iterations
        self.max_samples_per_measure = max_samples_per_measure
        self.faults = G4Faults()
        self.low_power = True  # §2: G4 defaults to low power on
        self.constant_frequency = True  # §1: on by default
        self.scanning = False
        self.commands: list[int] = []
        self.commands_while_scanning: list[int] = []
        self.packets_sent = 0
        self.samples_sent = 0
        self.revolutions_started = 0
        self._rng = np.random.default_rng(seed)
        self._warm_corr = np.zeros(360 * _WARM_SLOTS_PER_DEG)
        self._inbuf = bytearray()
        self._out = bytearray()
        self._scan_t0 = 0.0
        self._scan_fc = freq_centi  # frequency (0.01 Hz) of the running scan
        self._scan_fs = self.sample_rate_hz
        self._reset_schedule()

    # ---------------------------------------------------------------- Emulator protocol
    def receive(self, data: bytes, t_s: float) -> None:
        """Bytes from the host: §2 commands ``A5 <cmd>``; anything else is ignored."""
        buf = self._inbuf
        buf += data
        while True:
            i = buf.find(b"\xa5")
            if i < 0:
                buf.clear()
                return
            if i + 1 >= len(buf):
                del buf[:i]
                return
            cmd = buf[i + 1]
            del buf[: i + 2]
            self._command(cmd, t_s)

    def poll(self, t_s: float) -> bytes:
        """Everything the device has sent by ``t_s``: pending answers, then due scan packets."""
        if not self._out:  # the usual case while scanning: no answer pending
            return self._scan_bytes(t_s) if self.scanning else b""
        out = bytes(self._out)
        self._out.clear()
        if self.scanning:
            out += self._scan_bytes(t_s)
        return out

    # ---------------------------------------------------------------- commands (§2)
    def _command(self, cmd: int, t_s: float) -> None:
        if self.faults.silent:
            return
        self.commands.append(cmd)
        if self.scanning and cmd not in (0x65, 0x00):
            self.commands_while_scanning.append(cmd)
            log.debug("G4 emulator: command %02X while scanning ignored (Manual p.12)", cmd)
            return
        if cmd in self.faults.unanswered:
            return
        out = self._out
        if cmd in (0x60, 0x61):  # start scan (SDK force-scan alike)
            out += SCAN_START_HEADER
            self._start_scan(t_s)
        elif cmd in (0x65, 0x00):  # stop / SDK force-stop: no answer
            self.scanning = False
        elif cmd == 0x90:
            out += encode_device_info(self.device_info)
        elif cmd in (0x91, 0x92):
            out += encode_health(Health(self.faults.health_status, self.faults.health_error_code))
        elif cmd in (0x01, 0x02):
            self.low_power = cmd == 0x01
            out += encode_answer(TYPE_INFO, bytes((int(self.low_power),)))
        elif cmd == 0x05:
            out += encode_answer(TYPE_INFO, bytes((int(self.low_power),)))
        elif cmd in FREQ_STEP_CMDS:
            if not self.faults.frequency_stuck:
                f = self.freq_centihz + FREQ_STEP_CMDS[cmd]
                self.freq_centihz = min(max(f, _MIN_FREQ_CENTIHZ), _MAX_FREQ_CENTIHZ)
            out += encode_frequency(self.freq_centihz)
        elif cmd == 0x0D:
            out += encode_frequency(self.freq_centihz)
        elif cmd in (0x0E, 0x0F):
            self.constant_frequency = cmd == 0x0E
            out += encode_answer(TYPE_INFO, bytes((int(self.constant_frequency),)))
        elif cmd == 0xD0:  # cycles 4 -> 8 -> 9 -> 4 kHz
            self.ranging_code = (self.ranging_code + 1) % 3
            self.sample_rate_hz = RANGING_CODES_HZ[self.ranging_code]
            out += encode_answer(TYPE_INFO, bytes((self.ranging_code,)))
        elif cmd == 0xD1:
            out += encode_answer(TYPE_INFO, bytes((self.ranging_code,)))
        elif cmd in (0x40, 0x80):  # soft restart / reset: no answer
            self.scanning = False
        else:
            log.debug("G4 emulator: unknown command %02X ignored", cmd)

    # ---------------------------------------------------------------- scanning (§4)
    def _reset_schedule(self) -> None:
        self._revs: list[_Revolution] = []  # revolutions with packets still to send
        self._next_rev = 0
        self._packet_index = 0

    def _start_scan(self, t_s: float) -> None:
        self.scanning = True
        self._scan_t0 = t_s
        self._scan_fc = self.freq_centihz
        self._scan_fs = self.sample_rate_hz
        self._reset_schedule()

    def _rev_start(self, r: int) -> int:
        """First sample index of revolution r: ceil(r * fs / f), exactly, in integers."""
        return -((-r * self._scan_fs * 100) // self._scan_fc)

    def _plan_revolution(self) -> _Revolution:
        """Packet layout of the next revolution: everything but the samples and checksums."""
        r = self._next_rev
        self._next_rev += 1
        self.revolutions_started += 1
        k0, k1 = self._rev_start(r), self._rev_start(r + 1)
        rest = k1 - k0 - 1
        # Mixed packet sizes: mostly full (80), some shorter, like a real G4 (the draws in this
        # order: uniforms, then the short sizes). Raw clockwise angle of each packet's first /
        # last sample in 1/64 deg, floored so it stays below 360 deg; the samples between are at
        # the first-level interpolation (§4). One compiled pass lays it all out.
        n_draw = rest // 8 + 2
        u = self._rng.random(n_draw)
        short = self._rng.integers(8, 80, n_draw)
        words = np.empty(rest + 1 + 5 * (n_draw + 1), "<u2")  # enough for any layout: cut below
        offs, raw_deg, word0, sample_word, head_xor = plan_layout(
            u, short, rest, k0, self._scan_fc, self._scan_fs, words
        )
        words = words[: int(offs[-1]) + 5 * len(word0)]
        return _Revolution(
            k0=k0,
            ends=k0 + offs[1:],
            offs=offs,
            raw_deg=raw_deg,
            words=words,
            word0=word0,
            sample_word=sample_word,
            head_xor=head_xor,
        )

    def _scan_bytes(self, t_s: float) -> bytes:
        if t_s < self._scan_t0:
            return b""
        k_due = int(math.floor((t_s - self._scan_t0) * self._scan_fs + 1e-9)) + 1  # samples taken by t_s
        if self._revs:  # most polls (e.g. the second of a driver's in_waiting + read): no packet complete yet
            rev = self._revs[0]
            if k_due < rev.ends_list[rev.sent]:
                return b""
        out = []
        while True:
            if not self._revs:
                self._revs.append(self._plan_revolution())
            rev = self._revs[0]
            if k_due < rev.ends_list[rev.sent]:  # the next packet is not complete yet
                break
            p1 = bisect.bisect_right(rev.ends_list, k_due)
            if p1 > rev.sent:
                out.append(self._emit(rev, rev.sent, p1))
                rev.sent = p1
            if rev.sent < len(rev.ends):
                break
            self._revs.pop(0)
        return b"".join(out)

    def _emit(self, rev: _Revolution, p0: int, p1: int) -> bytes:
        """Measure the samples of packets p0..p1-1 of ``rev``, fill them in and checksum (§4)."""
        s0, s1 = int(rev.offs[p0]), int(rev.offs[p1])
        samples = self._measure(rev.raw_deg[s0:s1], rev.k0 + s0, rev.k0 + s1)  # triangulation: S = 4 D
        rev.words[rev.sample_word[s0:s1]] = samples
        s_xor = np.bitwise_xor.reduceat(samples, rev.offs[p0:p1] - s0)
        rev.words[rev.word0[p0:p1] + 4] = rev.head_xor[p0:p1] ^ s_xor  # CS
        n_pk = p1 - p0
        self.samples_sent += s1 - s0
        first = self._packet_index
        self._packet_index += n_pk
        every = self.faults.drop_packet_every
        w_end = int(rev.word0[p1]) if p1 < len(rev.word0) else len(rev.words)
        if every <= 0:
            self.packets_sent += n_pk
            return rev.words[int(rev.word0[p0]) : w_end].tobytes()
        parts = []
        bounds = np.append(rev.word0[p0:p1], w_end)
        for j in range(n_pk):
            if (first + j + 1) % every:
                parts.append(rev.words[int(bounds[j]) : int(bounds[j + 1])].tobytes())
                self.packets_sent += 1
        return b"".join(parts)

    def _measure(self, raw_deg: np.ndarray, k0: int, k1: int) -> np.ndarray:
        """Sample words S (= 4 D mm, 0 = invalid) such that raw angle + c(D) is the bearing the
        body was measured at.

        Fixed point b = a + c(D(b)) (§4 second level c), with c taken from the same table the
        decoder uses, on the quantised D, so the driver recomputes exactly the bearing used here
        (to the iteration tolerance). Warm-started from the correction found at the same raw
        angle one revolution earlier, so a still scene converges in one body query per group.
        """
        g = self.max_samples_per_measure
        lo_mm4, hi_mm4 = self.min_range_m * 4000.0, self.max_range_m * 4000.0
        warm = self._warm_corr
        iterations = max(self.fixed_point_iterations, 1)
        parts = []
        for s in range(0, len(raw_deg), g):
            a = raw_deg[s : s + g]
            n = len(a)
            t = self._scan_t0 + (k0 + s + 0.5 * (n - 1)) / self._scan_fs  # group mid-time
            slot = np.empty(n, np.int64)  # a in [0, 360)
            bearing = np.empty(n)
            rad = np.empty(n)
            warm_start(a, warm, _WARM_SLOTS_PER_DEG, _CW_DEG_TO_CCW_RAD, slot, bearing, rad)
            for it in range(iterations):
                r = np.ascontiguousarray(self.body.measure(t, rad), np.float64)
                words = np.empty(n, np.uint16)
                new = np.empty(n)
                rad = np.empty(n)
                # b = a + c(D(b)); an invalid sample (sent as 0, so never corrected by the driver)
                # keeps its bearing and does not hold up convergence. Converged when no sample
                # moves more than the tolerance along its arc (range noise makes c(D) jitter by
                # ~21.8 sigma / D mm of arc, below it beyond ~0.2 m); then (or after the last
                # iteration) the corrections are kept as the next revolution's warm start.
                err = fixed_point_step(
                    a, r, bearing, lo_mm4, hi_mm4, SECOND_LEVEL_TABLE_DEG, _CW_DEG_TO_CCW_RAD,
                    slot, warm, _FIXED_POINT_TOL_MM4_DEG, it == iterations - 1, words, new, rad,
                )  # fmt: skip
                bearing = new
                if err < _FIXED_POINT_TOL_MM4_DEG:
                    break
            parts.append(words)
        return parts[0] if len(parts) == 1 else np.concatenate(parts)


@dataclass(eq=False)
class _Revolution:
    """One planned revolution: packet layout, raw angles and the word buffer being filled."""

    k0: int  # first sample index
    ends: np.ndarray  # (m,) sample index past each packet
    offs: np.ndarray  # (m + 1,) sample offsets of the packets within the revolution
    raw_deg: np.ndarray  # (n,) first-level angles
    words: np.ndarray  # (n + 5 m,) '<u2' wire words
    word0: np.ndarray  # (m,) word index of each packet's PH
    sample_word: np.ndarray  # (n,) word index of each sample
    head_xor: np.ndarray  # (m,) PH ^ CT|LSN ^ FSA ^ LSA
    sent: int = 0  # packets sent so far
    ends_list: list = field(default_factory=list)  # ends as Python ints, for bisect

    def __post_init__(self) -> None:
        self.ends_list = self.ends.tolist()


class StaticRoomBody:
    """A ``LidarBody``: the scanner at ``(x_m, y_m)`` with heading ``heading_rad`` inside the
    axis-aligned rectangle ``[0, width_m] x [0, depth_m]``. Optional Gaussian range noise."""

    def __init__(
        self,
        width_m: float = 5.0,
        depth_m: float = 4.0,
        x_m: float = 2.0,
        y_m: float = 1.5,
        heading_rad: float = 0.0,
        noise_std_m: float = 0.0,
        seed: int = 0,
    ) -> None:
        if not (0 < x_m < width_m and 0 < y_m < depth_m):
            raise ValueError("the scanner must be inside the room")
        self.width_m, self.depth_m = width_m, depth_m
        self.x_m, self.y_m, self.heading_rad = x_m, y_m, heading_rad
        self.noise_std_m = noise_std_m
        self._rng = np.random.default_rng(seed)
        self.calls = 0

    def measure(self, t_s: float, angles_rad: np.ndarray) -> np.ndarray:
        """Distance (m) to the first wall along each bearing (CCW from the scanner's forward)."""
        self.calls += 1
        phi = self.heading_rad + np.asarray(angles_rad, np.float64)
        dx, dy = np.cos(phi), np.sin(phi)
        with np.errstate(divide="ignore"):
            tx = np.where(dx > 0, (self.width_m - self.x_m) / dx, np.where(dx < 0, -self.x_m / dx, np.inf))
            ty = np.where(dy > 0, (self.depth_m - self.y_m) / dy, np.where(dy < 0, -self.y_m / dy, np.inf))
        r = np.minimum(tx, ty)
        if self.noise_std_m > 0:
            r = r + self._rng.normal(0.0, self.noise_std_m, r.shape)
        return r
