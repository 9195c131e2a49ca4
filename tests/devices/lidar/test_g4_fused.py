"""The fused G4 decoder (``_g4_kernels.decode_revolutions``) and the compiled binning against the
decoder and binning of 3c207df (kept here verbatim as the reference): the same revolutions bit
for bit, in the same reads, and the same counters after every read, on the emulator's stream and
on corrupted streams (byte flips, truncations, 0x55AA inside samples, inserted garbage, dropped
packets, reads cut anywhere), lazy and eager, with small revolution limits and resets."""

from __future__ import annotations

import re

import numpy as np
import pytest

from pacavatar.devices.lidar import g4_codec as c
from pacavatar.devices.lidar.g4_emulator import G4Emulator, StaticRoomBody

_ZERO_CANDIDATE = re.compile(
    b"\\xaa\\x55[" + b"".join(re.escape(bytes([c])) for c in range(1, 256, 2)) + b"][\\x01-\\x50]", re.DOTALL
)


class OldDecoder:
    """The decoder of 3c207df, verbatim but for this docstring: G4PacketFramer batches split in Python."""

    def __init__(
        self,
        max_revolution_samples: int = 18_000,
        lazy: bool = True,
        lazy_fraction: float = 0.9,
        lazy_max_bytes: int = 65_536,
    ) -> None:
        self.framer = c.G4PacketFramer()
        self.max_revolution_samples = max_revolution_samples
        self.lazy = lazy
        self.lazy_fraction = lazy_fraction
        self.lazy_max_bytes = lazy_max_bytes
        self._held = bytearray()
        self.bytes_fed = 0
        self._last_end_byte = -1
        self._rev_bytes = 0
        self._open = False
        self._angles: list[np.ndarray] = []
        self._dist: list[np.ndarray] = []
        self._n_open = 0
        self._packets_open = 0
        self.revolutions = 0
        self.revolutions_dropped = 0
        self.partial_revolutions = 0
        self.samples_ok = 0

    def stats(self) -> dict[str, int]:
        s = self.framer.stats()
        s.update(
            revolutions=self.revolutions,
            revolutions_dropped=self.revolutions_dropped,
            partial_revolutions=self.partial_revolutions,
            samples_ok=self.samples_ok,
        )
        return s

    def reset(self) -> None:
        """Forget buffered bytes and the open revolution (after a reconnect); counters stay."""
        self.framer.reset()
        self._held.clear()
        self._last_end_byte = -1
        self._rev_bytes = 0
        self._clear_open(False)

    def _clear_open(self, still_open: bool) -> None:
        self._open = still_open
        self._angles, self._dist = [], []
        self._n_open = 0
        self._packets_open = 0

    def flush(self) -> list[c.G4Revolution]:
        """Frame the bytes held by the lazy mode now."""
        data = bytes(self._held)
        self._held.clear()
        return self._decode(data)

    def feed(self, data: bytes) -> list[c.G4Revolution]:
        """Decode ``data``; return the revolutions it completed, oldest first."""
        self.bytes_fed += len(data)
        if self.lazy and self._rev_bytes:
            self._held += data
            if len(self._held) < self.lazy_max_bytes:
                since_end = self.bytes_fed - self._last_end_byte
                if since_end < self.lazy_fraction * self._rev_bytes:
                    return []
                if not self._zero_packet_possible():
                    return []
            data = bytes(self._held)
            self._held.clear()
        return self._decode(data)

    def _zero_packet_possible(self) -> bool:
        """Whether the bytes not yet framed (the framer's pending bytes, then the held ones) hold
        a complete candidate zero packet: ``AA 55``, CT with bit 0 set, LSN 1..80 and all its
        10 + 2 LSN bytes. Only a zero packet completes a revolution, so until one can be there
        framing would return nothing (the lazy mode's revolutions come out at the same read)."""
        pending = self.framer.pending
        buf = pending + self._held if pending else self._held
        n = len(buf)
        return any(m.start() + c.PACKET_HEADER_LEN + 2 * buf[m.start() + 3] <= n for m in _ZERO_CANDIDATE.finditer(buf))

    def _decode(self, data: bytes) -> list[c.G4Revolution]:
        batch = self.framer.feed(data)
        if len(batch) == 0:
            return []
        angles, dist = c.packet_angles(batch)
        self.samples_ok += len(dist)
        zero = np.flatnonzero(batch.ct & 1)
        out: list[c.G4Revolution] = []
        start_pkt = 0
        for z in zero.tolist():
            self._append(angles, dist, batch, start_pkt, z)
            if self._open:
                freq = float(batch.ct[z] >> 1) / 10.0  # §4: SF = (CT >> 1) / 10
                out.append(
                    c.G4Revolution(
                        angles_deg=np.concatenate(self._angles) if self._angles else np.zeros(0),
                        distances_mm=np.concatenate(self._dist) if self._dist else np.zeros(0),
                        scan_frequency_hz=freq,
                        n_packets=self._packets_open,
                        end_byte=int(batch.pos[z]) + c.PACKET_HEADER_LEN + 2 * int(batch.lsn[z]),
                    )
                )
                self.revolutions += 1
                end_byte = out[-1].end_byte
                if self._last_end_byte >= 0:
                    self._rev_bytes = end_byte - self._last_end_byte
                self._last_end_byte = end_byte
            elif self._n_open:
                self.partial_revolutions += 1
            self._clear_open(True)  # the zero packet starts the next revolution
            start_pkt = z
        self._append(angles, dist, batch, start_pkt, len(batch))
        return out

    def _append(self, angles: np.ndarray, dist: np.ndarray, batch: c.PacketBatch, p0: int, p1: int) -> None:
        if p1 <= p0:
            return
        s0, s1 = int(batch.offsets[p0]), int(batch.offsets[p1])
        self._angles.append(angles[s0:s1])
        self._dist.append(dist[s0:s1])
        self._n_open += s1 - s0
        self._packets_open += p1 - p0
        if self._n_open > self.max_revolution_samples:
            if self._open:
                self.revolutions_dropped += 1
            self._clear_open(False)


def old_ranges(rev: c.G4Revolution, n_bins: int, range_min_m: float, range_max_m: float) -> np.ndarray:
    """The numpy binning of 3c207df."""
    bins = np.rint((180.0 - rev.angles_deg) * (n_bins / 360.0)).astype(np.int64) % n_bins
    d_m = rev.distances_mm * 0.001
    key = np.where(d_m > range_max_m, c.KEY_POS_INF, d_m)
    key[d_m < range_min_m] = -1.0
    key[rev.distances_mm == 0] = c.KEY_NAN
    return c._bin_keys(bins, key, n_bins)


# ------------------------------------------------------------------ streams and the comparison
class _FalseHeaderRoom:
    """A noisy room whose arcs at 5.4825 m make samples 0x55AA (wire ``AA 55``: false headers)."""

    def __init__(self, seed: int) -> None:
        self.room = StaticRoomBody(7.0, 6.0, 2.2, 2.5, heading_rad=0.4, noise_std_m=0.004, seed=seed)

    def measure(self, t_s, angles_rad):
        a = np.asarray(angles_rad)
        r = self.room.measure(t_s, a)
        for lo, hi in ((0.5, 0.56), (2.0, 2.06), (-1.2, -1.14)):
            r = np.where((a >= lo) & (a < hi), 0x55AA / 4000.0, r)
        return r


def emulator_stream(seed: int, seconds: float, drop_every: int = 0, freq_hz: float = 7.0) -> bytes:
    em = G4Emulator(_FalseHeaderRoom(seed), seed=seed, scan_frequency_hz=freq_hz)
    em.faults.drop_packet_every = drop_every
    em.receive(c.command(0x60), 0.0)
    stream = b"".join(em.poll(i * 0.01) for i in range(int(seconds * 100) + 1))
    return stream[len(c.SCAN_START_HEADER) :]


def cut(stream: bytes, rng: np.random.Generator, sizes: list[int]) -> list[bytes]:
    lens = rng.choice(sizes, size=len(stream) // min(sizes) + 2)
    ends = np.cumsum(lens)
    ends = [0, *ends[ends < len(stream)].tolist(), len(stream)]
    return [stream[a:b] for a, b in zip(ends[:-1], ends[1:])]


def corrupt(stream: bytes, rng: np.random.Generator) -> bytes:
    """Byte flips, 0x55AA words and garbage inserted, and stretches cut out (truncations)."""
    b = bytearray(stream)
    for k in rng.integers(0, len(b), len(b) // 700):
        b[k] ^= 1 << int(rng.integers(0, 8))
    for k in sorted(rng.integers(0, len(b), len(b) // 1500).tolist(), reverse=True):
        what = int(rng.integers(0, 4))
        if what == 0:
            b[k:k] = b"\xaa\x55"
        elif what == 1:
            b[k:k] = bytes(rng.integers(0, 256, int(rng.integers(1, 40)), dtype=np.uint8))
        elif what == 2:
            del b[k : k + int(rng.integers(1, 300))]
        else:
            b[k:k] = bytes.fromhex("AA5501500100010000")  # a false zero-packet header
    return bytes(b)


def same_revolution(new: c.G4Revolution, old: c.G4Revolution) -> None:
    assert new.angles_deg.dtype == old.angles_deg.dtype == np.float64
    assert new.angles_deg.tobytes() == old.angles_deg.tobytes()  # bit for bit, -0.0 and all
    assert new.distances_mm.tobytes() == old.distances_mm.tobytes()
    assert (new.scan_frequency_hz, new.n_packets, new.end_byte) == (old.scan_frequency_hz, old.n_packets, old.end_byte)
    for n_bins, rmin, rmax in ((720, 0.28, 16.0), (360, 0.5, 4.0)):
        a, b = c.revolution_to_ranges(new, n_bins, rmin, rmax), old_ranges(old, n_bins, rmin, rmax)
        assert a.dtype == b.dtype == np.float32 and a.tobytes() == b.tobytes()


def run_both(reads: list[bytes], reset_at: frozenset[int] = frozenset(), **kw) -> int:
    """Feed both decoders the same reads; compare every read's output and counters. Returns
    the number of revolutions."""
    new, old = c.G4ScanDecoder(**kw), OldDecoder(**kw)
    n = 0
    for i, chunk in enumerate(reads):
        if i in reset_at:
            new.reset()
            old.reset()
        got, want = new.feed(chunk), old.feed(chunk)
        assert len(got) == len(want), i
        for a, b in zip(got, want):
            same_revolution(a, b)
        assert new.stats() == old.stats(), i
        n += len(got)
    got, want = new.flush(), old.flush()
    assert len(got) == len(want)
    for a, b in zip(got, want):
        same_revolution(a, b)
    assert new.stats() == old.stats()
    return n + len(got)


# ------------------------------------------------------------------ tests
@pytest.mark.parametrize("lazy", [True, False])
def test_emulator_stream_in_10ms_reads_is_decoded_as_before(lazy):
    stream = emulator_stream(1, 4.0)
    reads = cut(stream, np.random.default_rng(1), list(range(150, 311)))
    assert run_both(reads, lazy=lazy) >= 25


@pytest.mark.parametrize("seed", [0, 1, 2, 3])
def test_corrupted_streams_cut_anywhere_are_decoded_as_before(seed):
    rng = np.random.default_rng(seed)
    stream = corrupt(
        emulator_stream(seed, 2.5, drop_every=(0, 37, 5, 0)[seed], freq_hz=(7.0, 12.0, 5.0, 9.3)[seed]), rng
    )
    reads = cut(stream, rng, [1, 2, 3, 7, 11, 60, 230, 340, 2000])
    resets = frozenset(rng.integers(0, len(reads), 2).tolist()) if seed == 3 else frozenset()
    for lazy in (True, False):
        assert run_both(reads, resets, lazy=lazy) >= 5


@pytest.mark.parametrize("limit", [100, 700, 1300])
def test_revolution_limit_drops_as_before(limit):
    """Small ``max_revolution_samples``: revolutions dropped segment by segment as before (the
    check runs after each batch segment, so it depends on the reads: cut them anywhere)."""
    rng = np.random.default_rng(limit)
    stream = emulator_stream(4, 1.5, drop_every=9)
    reads = cut(stream, rng, [5, 120, 400, 3000])
    for lazy in (True, False):
        run_both(reads, max_revolution_samples=limit, lazy=lazy)
    dec = c.G4ScanDecoder(max_revolution_samples=limit, lazy=False)
    for chunk in reads:
        dec.feed(chunk)
    assert dec.revolutions_dropped > 0 or limit > 1286  # 7 Hz at 9 kHz: 1286 samples a turn


def test_random_bytes_and_crafted_packets_are_decoded_as_before():
    """Angles past 360 deg after the wrap (crafted FSA/LSA: np.mod over the batch), zero packets
    with any CT, and plain noise."""
    rng = np.random.default_rng(7)
    m = 400
    lsn = rng.integers(1, 81, m)
    ct = np.where(rng.random(m) < 0.08, rng.integers(0, 128, m) * 2 + 1, 0)
    fsa = c.encode_angle(rng.choice([0.0, 0.01, 359.9, 359.99, 180.0, 270.3], m))
    lsa = c.encode_angle(rng.choice([0.0, 359.98, 359.99, 90.0, 0.02], m))
    samples = rng.choice([0, 1, 4, 620, 621, 0x55AA, 0xFFFF, 40000], int(lsn.sum())).astype(np.uint16)
    stream = c.encode_packets(ct, fsa, lsa, samples, lsn)
    assert np.mod(c.packet_angles(c.G4PacketFramer().feed(stream))[0], 360.0).max() < 360.0
    noisy = corrupt(stream, rng) + bytes(rng.integers(0, 256, 3000, dtype=np.uint8))
    for data in (stream, noisy):
        for lazy in (True, False):
            assert run_both(cut(data, rng, [1, 13, 250, 4000]), lazy=lazy) >= 10


def test_lazy_mode_frames_a_few_times_per_revolution():
    """The lazy gate still holds bytes: far fewer compiled calls (framings and zero-packet
    checks) than reads; eager mode frames every read."""
    stream = emulator_stream(2, 3.0)
    reads = cut(stream, np.random.default_rng(2), list(range(150, 311)))
    calls = {}
    for lazy in (True, False):
        dec = c.G4ScanDecoder(lazy=lazy)
        decode, n = dec._decode, []
        dec._decode = lambda data, gate, decode=decode, n=n: n.append(1) or decode(data, gate)  # type: ignore[method-assign]
        revs = sum(len(dec.feed(chunk)) for chunk in reads)
        calls[lazy] = len(n)
    assert revs >= 18
    assert calls[False] == len(reads) and calls[True] < len(reads) / 3


def test_buffers_grow_for_a_big_read_and_keep_the_pending_bytes():
    stream = emulator_stream(5, 3.0)
    k = 1001  # a packet cut in two: the first part waits in the carry buffer
    reads = [stream[:k], stream[k:]]  # the second read needs bigger buffers
    assert run_both(reads, lazy=False) >= 18
    dec = c.G4ScanDecoder(lazy=False)
    dec.feed(stream[:k])
    assert 0 < dec.pending_bytes < 170


def test_bytearray_and_memoryview_reads_use_the_one_compiled_specialisation():
    from pacavatar.devices.lidar._g4_kernels import decode_revolutions

    stream = emulator_stream(6, 1.0)
    want = c.G4ScanDecoder(lazy=False).feed(stream)
    for data in (bytearray(stream), memoryview(stream)):
        got = c.G4ScanDecoder(lazy=False).feed(data)  # type: ignore[arg-type]
        assert len(got) == len(want) >= 6
        for a, b in zip(got, want):
            same_revolution(a, b)
    assert len(decode_revolutions.signatures) == 1  # read-only uint8 only: no second compilation
