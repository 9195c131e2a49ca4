"""The faster FSR16/VIB8 board path gives what the one of 3c207df gave, byte for byte and counter for counter.

The old code is copied here as the reference (COBS encoder, frame builder, the emulator's sample
loop, MemoryPort's pumping, BoardLink.read_frames and FSR16Mat.read with its time unwrapping), and
both pipelines run side by side on the same pressure source, fault schedule and corruption.
"""

from __future__ import annotations

import binascii

import numpy as np
import pytest

from _fakes import RampSource
from pacavatar.clock import SimClock
from pacavatar.devices import boards_codec as bc
from pacavatar.devices.boards_codec import BOARD_TIME_MOD, SEQ_MOD, FrameType, Sample
from pacavatar.devices.boards_link import BoardLink
from pacavatar.devices.pressure_mat.fsr16 import DRIFT_FOLLOW_PPM, FSR16Config, FSR16Mat
from pacavatar.devices.pressure_mat.fsr16_emulator import FSR16Emulator, sample_payload
from pacavatar.devices.transport import MemoryPort
from pacavatar.msgs import PressureFrame

# --- the reference: the code as it was ------------------------------------------------------------


def old_cobs_encode(data: bytes) -> bytes:
    out = bytearray()
    runs = bytes(data).split(b"\x00")
    last = len(runs) - 1
    for i, run in enumerate(runs):
        while len(run) >= 254:
            out.append(0xFF)
            out += run[:254]
            run = run[254:]
            if not run and i == last:
                return bytes(out)
        out.append(len(run) + 1)
        out += run
    return bytes(out)


def old_encode_raw(frame_type: int, seq: int, payload: bytes = b"") -> bytes:
    body = bytes((frame_type & 0xFF, seq & 0xFF)) + payload
    body += binascii.crc_hqx(body, 0xFFFF).to_bytes(2, "little")
    return old_cobs_encode(body) + b"\x00"


class OldFSR16Emulator(FSR16Emulator):
    def send_sample_wire(self, wire_of_seq) -> None:
        seq = self._seq
        self._seq = (seq + 1) & 0xFF
        faults = self.faults
        if faults.mute:
            return
        if faults.skip_samples > 0:
            faults.skip_samples -= 1
            return
        wire = wire_of_seq(seq)
        if faults.corrupt_frames > 0:
            faults.corrupt_frames -= 1
            damaged = bytearray(wire)
            damaged[len(damaged) // 2] ^= 0x04
            wire = bytes(damaged)
        self._out += wire

    def advance(self, t_s: float) -> None:
        if not self.streaming:
            return
        t_us = round(t_s * 1e6)
        counts_at = self.source.counts
        while self._next_us <= t_us:
            sample_us = self._next_us
            payload = sample_payload((self.board_time0_us + sample_us) % BOARD_TIME_MOD, counts_at(sample_us * 1e-6))
            self.send_sample_wire(lambda seq, payload=payload: old_encode_raw(int(FrameType.SAMPLE), seq, payload))
            self.samples_sent += 1
            self._next_us = sample_us + self._period_us


class OldMemoryPort:
    def __init__(self, emulator, clock, tamper=None) -> None:
        self.emulator, self.clock, self.tamper = emulator, clock, tamper
        self.timeout = 0.0
        self.is_open = True
        self._buf = bytearray()
        self.bytes_to_device = 0
        self.bytes_from_device = 0

    def _pump(self) -> None:
        if not self.is_open:
            raise OSError("MemoryPort is closed")
        out = self.emulator.poll(self.clock())
        if out:
            if self.tamper is not None:
                out = self.tamper(out)
            self.bytes_from_device += len(out)
            self._buf += out

    def write(self, data: bytes) -> int:
        if not self.is_open:
            raise OSError("MemoryPort is closed")
        data = bytes(data)
        self.bytes_to_device += len(data)
        self.emulator.receive(data, self.clock())
        return len(data)

    def read(self, size: int = 1) -> bytes:
        self._pump()
        n = min(size, len(self._buf))
        out = bytes(self._buf[:n])
        del self._buf[:n]
        return out

    def read_all(self) -> bytes:
        self._pump()
        out = bytes(self._buf)
        self._buf.clear()
        return out

    @property
    def in_waiting(self) -> int:
        self._pump()
        return len(self._buf)

    def reset_input_buffer(self) -> None:
        self._pump()
        self._buf.clear()

    def close(self) -> None:
        self.is_open = False


OldMemoryPort.__name__ = "MemoryPort"  # the drivers name the port by its type in events


class OldBoardLink(BoardLink):
    def read_frames(self):
        out, self.backlog = self.backlog, []
        port = self.port
        if port is None:
            return out
        n = port.in_waiting
        if n:
            data = port.read(n)
            if data:
                out += self.decoder.feed(data)
        return out


class OldFSR16Mat(FSR16Mat):
    def __init__(self, port, config=FSR16Config(), clock=None) -> None:
        super().__init__(port, config, clock)
        self._link.__class__ = OldBoardLink

    def read(self) -> list[PressureFrame]:
        from pacavatar.devices.boards_link import LinkState

        conn = self._conn
        if conn.state == LinkState.CLOSED:
            return []
        now = self.clock.now()
        if conn.state == LinkState.LOST:
            if conn.due(now) and conn.try_reconnect(now, self._send_handshake):
                self._rebase(now)
            return []
        try:
            frames = self._link.read_frames()
        except OSError as exc:
            conn.lose(now, f"read failed: {exc}")
            return []
        if frames:
            conn.received(now)
        samples: list[Sample] = []
        for f in frames:
            if type(f) is Sample:
                samples.append(f)
            else:
                self._control_frame(f, now)
        out = self._to_pressure_frames(samples, now) if samples else []
        if conn.handshake_overdue(now):
            conn.lose(now, "no answer to the reconnect handshake")
        elif conn.up and conn.silent_ms(now) > self.config.silence_timeout_ms:
            conn.lose(now, f"no data for {self.config.silence_timeout_ms} ms")
        return out

    def _to_pressure_frames(self, samples: list[Sample], now: float) -> list[PressureFrame]:
        unwrapped: list[int] = []
        seqs: list[int] = []
        for s in samples:
            if self._raw_board_us is None:
                self._board_us = max(self._board_us + 1, self._board_epoch_us) if self._samples else s.board_time_us
                self._seq += 1
            else:
                self._board_us += (s.board_time_us - self._raw_board_us) % BOARD_TIME_MOD
                self._seq += (s.seq - self._raw_seq) % SEQ_MOD  # type: ignore[operator]
            self._raw_board_us = s.board_time_us
            self._raw_seq = s.seq
            unwrapped.append(self._board_us)
            seqs.append(self._seq)
        last_board_s = unwrapped[-1] * 1e-6
        candidate = now - last_board_s
        if self._offset_s is None or candidate < self._offset_s:
            self._offset_s = candidate
        out: list[PressureFrame] = []
        offset = self._offset_s
        last_t = self._last_t_s
        for s, b_us, seq in zip(samples, unwrapped, seqs):
            t_s = b_us * 1e-6 + offset
            if t_s < last_t:
                t_s = last_t
            last_t = t_s
            out.append(PressureFrame(t_s=t_s, seq=seq, counts=s.counts, board_time_us=b_us))
        if len(samples) and self._samples:
            span_s = (unwrapped[-1] - unwrapped[0]) * 1e-6 + 1.0 / self.config.rate_hz
            self._offset_s = offset + span_s * DRIFT_FOLLOW_PPM * 1e-6
        self._last_t_s = last_t
        self._samples += len(samples)
        return out


# --- codec ------------------------------------------------------------------------------------------


def _random_bytes(rng: np.random.Generator, n: int) -> bytes:
    zero_share = rng.choice([0.0, 0.01, 0.1, 0.5, 1.0])
    b = rng.integers(1, 256, n, dtype=np.uint8)
    b[rng.random(n) < zero_share] = 0
    return b.tobytes()


def test_cobs_encode_gives_the_old_bytes_for_every_length():
    rng = np.random.default_rng(1)
    for n in list(range(0, 600)) + [253, 254, 255, 507, 508, 509] * 20:
        data = _random_bytes(rng, n)
        assert bc.cobs_encode(data) == old_cobs_encode(data), n
        assert bc.cobs_encode(bytearray(data)) == old_cobs_encode(data)
        assert bc.cobs_decode(bc.cobs_encode(data)) == data
    for n in (252, 253, 254, 255, 508):  # runs that end on or near a 0xFF block
        for tail in (b"", b"\x00", b"\x00\x01"):
            data = b"\x07" * n + tail
            assert bc.cobs_encode(data) == old_cobs_encode(data)


def test_encode_raw_gives_the_old_bytes():
    rng = np.random.default_rng(2)
    for _ in range(3000):
        t, seq = int(rng.integers(0, 300)), int(rng.integers(-5, 300))
        payload = _random_bytes(rng, int(rng.integers(0, 260)))
        assert bc.encode_raw(t, seq, payload) == old_encode_raw(t, seq, payload)


# --- the emulator, the port, the link and the driver, side by side ---------------------------------


def _rig(old: bool, config: FSR16Config, seed: int):
    clock = SimClock()
    emu = (OldFSR16Emulator if old else FSR16Emulator)(RampSource(), board_time0_us=2**32 - 3_000_000)
    rng = np.random.default_rng(seed)

    def tamper(data: bytes) -> bytes:  # a flipped bit or a burst of garbage in some chunks
        b = bytearray(data)
        r = rng.random()
        if r < 0.04:
            b[rng.integers(len(b))] ^= 1 << int(rng.integers(8))
        elif r < 0.06:
            b[rng.integers(len(b)) :] += bytes(rng.integers(0, 256, int(rng.integers(1, 300)), dtype=np.uint8))
        return bytes(b)

    port = (OldMemoryPort if old else MemoryPort)(emu, clock.now, tamper=tamper)
    mat = (OldFSR16Mat if old else FSR16Mat)(port, config, clock=clock)
    return clock, emu, port, mat


def _snapshot(frames: list[PressureFrame]) -> list[tuple]:
    return [(repr(f.t_s), f.seq, f.board_time_us, f.counts.tobytes(), f.counts.flags.writeable) for f in frames]


@pytest.mark.parametrize("seed", [0, 1, 2])
def test_fsr16_path_gives_the_old_frames_events_and_counters_under_faults(seed):
    config = FSR16Config(silence_timeout_ms=120, reconnect_backoff_ms=40, reconnect_backoff_max_ms=200)
    rigs = [_rig(old, config, seed) for old in (True, False)]
    for _, _, _, mat in rigs:
        mat.connect()
    plan = np.random.default_rng(100 + seed)
    n_frames = 0
    for tick in range(3000):
        dt_us = int(plan.choice([1_000, 5_000, 10_000, 10_000, 10_000, 20_000, 47_000]))
        fault = plan.random()
        skip = int(plan.integers(1, 4))
        noise = bytes(plan.integers(0, 256, int(plan.integers(1, 80)), dtype=np.uint8))
        got = []
        for clock, emu, port, mat in rigs:
            if fault < 0.03:
                emu.faults.corrupt_frames += skip
            elif fault < 0.05:
                emu.faults.skip_samples += skip
            elif fault < 0.06:
                emu.inject(noise)
            elif fault < 0.065:
                emu.faults.mute = True  # silence: lost, then the reconnect handshake times out...
            elif fault < 0.08:
                emu.faults.mute = False
            elif fault < 0.083:
                port.is_open = not port.is_open  # the cable
            elif fault < 0.085:
                emu.reboot()
            clock.set_us(clock.now_us + dt_us)
            frames = mat.read()
            got.append((_snapshot(frames), [(e.kind, repr(e.t_s), e.detail) for e in mat.events()], mat.stats()))
        assert got[0] == got[1], tick
        n_frames += len(got[0][0])
    old, new = rigs[0], rigs[1]
    assert old[1].samples_sent == new[1].samples_sent and old[2].bytes_from_device == new[2].bytes_from_device
    st = new[3].stats()
    assert n_frames > 1000 and st["dropped"] > 50 and st["lost"] > 50 and st["reconnects"] > 3  # all of it ran


def test_memory_port_reads_give_the_old_bytes():
    class Chunky:  # an emulator that sends random chunks, some while nothing is polled
        def __init__(self, seed: int) -> None:
            self.rng = np.random.default_rng(seed)
            self.got = b""

        def receive(self, data: bytes, t_s: float) -> None:
            self.got += data

        def poll(self, t_s: float) -> bytes:
            n = int(self.rng.choice([0, 0, 1, 7, 40, 300, 70000]))
            out = bytes(self.rng.integers(0, 256, n, dtype=np.uint8))
            return bytearray(out) if self.rng.random() < 0.1 else out  # a bytes-like chunk now and then

    t = [0.0]
    old, new = OldMemoryPort(Chunky(3), lambda: t[0]), MemoryPort(Chunky(3), lambda: t[0])
    plan = np.random.default_rng(4)
    for _ in range(3000):
        t[0] += 0.001
        op = plan.integers(0, 4)
        size = int(plan.choice([0, 1, 5, 6, 7, 8, 39, 40, 41, 64, 299, 300, 301, 4096, 65536]))
        for port, out in ((old, []), (new, [])):
            if op == 0:
                out.append(port.read(size))
            elif op == 1:
                out.append(port.read_all())
            elif op == 2:
                out.append(port.in_waiting)
            else:
                out.append(port.write(b"\x01\x02"))
            if port is old:
                want = out
            else:
                assert out == want and type(out[0]) is type(want[0])
        assert old.bytes_from_device == new.bytes_from_device and old.bytes_to_device == new.bytes_to_device
    new.close()
    with pytest.raises(OSError, match="closed"):
        new.read_all()


def test_set_vibration_payload_gives_the_old_bytes():
    def old_payload(f: bc.SetVibration) -> bytes:
        return bytes(int(v) & 0xFF for v in f.intensities) + (f.ttl_ms & 0xFFFF).to_bytes(2, "little")

    rng = np.random.default_rng(5)
    for _ in range(500):
        levels = rng.integers(-300, 600, 8)
        for intensities in (
            tuple(int(v) for v in np.clip(levels, 0, 255)),
            tuple(int(v) for v in levels),  # out of 0..255: masked as before
            tuple(float(v) + 0.7 for v in levels),
            tuple(np.clip(levels, 0, 255).astype(np.uint8)),
            tuple(bool(v % 2) for v in levels),
            np.clip(levels, 0, 255).astype(np.uint8),
            levels.astype(np.int64),  # an array: its values, not its raw bytes
            [int(v) for v in np.clip(levels, 0, 255)],
            bytes(np.clip(levels, 0, 255).astype(np.uint8)),
        ):
            f = bc.SetVibration(1, intensities, int(rng.integers(0, 70000)))  # type: ignore[arg-type]
            assert f.payload() == old_payload(f)
    with pytest.raises(ValueError):
        bc.SetVibration(1, ("a",) * 8).payload()
