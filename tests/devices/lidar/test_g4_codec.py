"""G4 codec: §2/§3 bytes, §4 doc vectors, framing robustness (Hypothesis), angles, binning."""

from __future__ import annotations

import math

import numpy as np
import pytest
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

from pacavatar.devices.lidar import g4_codec as c
from pacavatar.devices.lidar.g4_codec import encode_packets

# ---- strategies and builders (all Hypothesis strategies of the G4 tests live here)
Packet = tuple[int, int, int, tuple[int, ...]]  # (ct, fsa word, lsa word, samples)

angle_words = st.integers(0, 360 * 64 - 1).map(lambda q: (q << 1) | 1)
sample_words = st.one_of(st.just(0x55AA), st.just(0xAA55), st.just(0), st.integers(0, 0xFFFF))
packets = st.tuples(
    st.sampled_from([0x00, 0x00, 0x8D, 0x8F, 0x19]),
    angle_words,
    angle_words,
    st.lists(sample_words, min_size=1, max_size=80).map(tuple),
)
packet_lists = st.lists(packets, min_size=1, max_size=8)


def encode_one(p: Packet) -> bytes:
    ct, fsa, lsa, samples = p
    return encode_packets(
        np.array([ct]), np.array([fsa]), np.array([lsa]), np.array(samples, np.uint16), np.array([len(samples)])
    )


def is_subsequence(small: list, big: list) -> bool:
    it = iter(big)
    return all(any(x == y for y in it) for x in small)


SETTINGS = settings(max_examples=100, deadline=None, suppress_health_check=[HealthCheck.too_slow])

DOC_ZERO_PACKET = bytes.fromhex("AA55 0101 53AE 53AE AB54 0000")


def frame_all(
    data: bytes, chunks: list[int] | None = None, final: bool = True
) -> tuple[list[Packet], c.G4PacketFramer]:
    f = c.G4PacketFramer()
    out: list[Packet] = []
    pieces = [data] if chunks is None else [data[a:b] for a, b in zip([0, *chunks], [*chunks, len(data)])]
    for i, piece in enumerate(pieces):
        batch = f.feed(piece, final=final and i == len(pieces) - 1)
        out += [batch.packet(j) for j in range(len(batch))]
    return out, f


def frame_with_spans(stream: bytes, cuts: list[int]) -> tuple[list[tuple[int, int, Packet]], c.G4PacketFramer]:
    """Frame ``stream`` cut at ``cuts``; return (start, end, packet) of every accepted packet."""
    f = c.G4PacketFramer()
    got: list[tuple[int, int, Packet]] = []
    for a, b in zip([0, *cuts], [*cuts, len(stream)]):
        batch = f.feed(stream[a:b], final=b == len(stream))
        got += [
            (int(batch.pos[j]), int(batch.pos[j]) + 10 + 2 * int(batch.lsn[j]), batch.packet(j))
            for j in range(len(batch))
        ]
    return got, f


def assert_intact_recovered(got, spans: list[tuple[int, int]], pk: list[Packet], intact: set[int]) -> None:
    """Every intact packet comes out at its own offset, unless a false header whose XOR checksum
    happens to match (the only way to lose one) swallowed it: a packet that is not one of ours
    must then cover it."""
    by_start = {s0: p for s0, _, p in got}
    foreign = [(s0, s1) for s0, s1, _ in got if (s0, s1) not in spans]
    for j in sorted(intact):
        s0, s1 = spans[j]
        if s0 in by_start:
            assert by_start[s0] == pk[j]
        else:
            assert any(a < s1 and s0 < b for a, b in foreign), (s0, pk[j])


# ------------------------------------------------------------------ §2 / §3
def test_commands_are_a5_then_code():
    assert c.command("start_scan") == b"\xa5\x60"
    assert c.command("stop") == b"\xa5\x65"
    assert c.command(0x90) == b"\xa5\x90"
    assert c.command("get_freq") == b"\xa5\x0d"
    with pytest.raises(ValueError):
        c.command(0x100)


def test_answer_headers_are_the_documented_bytes():
    assert bytes.fromhex("A55A0500004081") == c.SCAN_START_HEADER
    info = c.DeviceInfo(model=5, firmware_major=1, firmware_minor=3, hardware=2, serial="0123456789012345")
    raw = c.encode_device_info(info)
    assert raw[:7] == bytes.fromhex("A55A1400000004")
    assert raw[7:11] == bytes((5, 1, 3, 2))
    assert c.decode_device_info(raw[7:]) == info
    assert c.decode_device_info(raw[7:]).firmware == "1.3"
    raw = c.encode_health(c.Health(2, 0x1234))
    assert raw == bytes.fromhex("A55A0300000006") + bytes((2, 0x34, 0x12))
    assert c.decode_health(raw[7:]) == c.Health(2, 0x1234)
    raw = c.encode_frequency(700)
    assert raw == bytes.fromhex("A55A0400000004") + (700).to_bytes(4, "little")
    assert c.decode_frequency(raw[7:]) == 7.0
    assert c.encode_answer(c.TYPE_INFO, b"\x01") == bytes.fromhex("A55A010000000401")


def test_header_length_and_mode_bits():
    raw = c.encode_header(0x12345, 1, 0x81)
    word = int.from_bytes(raw[2:6], "little")
    assert word & 0x3FFFFFFF == 0x12345 and word >> 30 == 1
    p = c.AnswerParser()
    p.feed(raw)
    hdr, payload = p.next_answer()
    assert hdr == c.AnswerHeader(0x12345, 1, 0x81) and payload == b""


def test_answer_parser_skips_noise_and_waits_for_split_answers():
    stream = (
        b"\x00\xa5\xaa\x55"
        + c.encode_frequency(1030)
        + b"\xa5\x5a\xff\xff\x00\x00\x04"
        + c.encode_health(c.Health(0, 0))
    )
    for cut in range(len(stream) + 1):
        p = c.AnswerParser()
        got = []
        for piece in (stream[:cut], stream[cut:]):
            p.feed(piece)
            while (a := p.next_answer()) is not None:
                got.append(a)
        assert [(h.type, pl) for h, pl in got] == [(0x04, (1030).to_bytes(4, "little")), (0x06, b"\x00\x00\x00")]


def test_answer_parser_leaves_scan_bytes_after_the_scan_header():
    p = c.AnswerParser()
    p.feed(c.SCAN_START_HEADER + DOC_ZERO_PACKET)
    hdr, _ = p.next_answer()
    assert hdr.mode == 1 and hdr.type == 0x81
    assert p.rest == DOC_ZERO_PACKET


# ------------------------------------------------------------------ §4 doc vectors
def test_doc_zero_packet():
    out, f = frame_all(DOC_ZERO_PACKET)
    assert out == [(0x01, 0xAE53, 0xAE53, (0,))]
    assert f.stats()["packets_ok"] == 1 and f.stats()["bytes_skipped"] == 0
    batch = c.G4PacketFramer().feed(DOC_ZERO_PACKET)
    angles, dist = c.packet_angles(batch)
    assert angles[0] == pytest.approx(348.64, abs=0.005)
    assert dist[0] == 0.0
    # CS 0x54AB is what the encoder computes for the same fields.
    assert c.encode_packets([1], [0xAE53], [0xAE53], np.array([0], np.uint16), [1]) == DOC_ZERO_PACKET


def test_doc_angle_and_distance_vectors():
    assert pytest.approx(223.78, abs=0.005) == (0x6FE5 >> 1) / 64
    assert pytest.approx(243.47, abs=0.005) == (0x79BD >> 1) / 64
    assert int(c.encode_angle(223.78)) == 0x6FE5
    data = encode_one((0, 0x6FE5, 0x79BD, (0x6FE5, 0, 0)))  # sample E5 6F
    batch = c.G4PacketFramer().feed(data)
    angles, dist = c.packet_angles(batch)
    assert dist[0] == 7161.25
    # First level: A_i = A_FSA + diff * i / (LSN - 1); the two invalid samples are uncorrected.
    assert angles[1] == pytest.approx((223.78125 + 243.46875) / 2)
    assert angles[2] == pytest.approx(243.46875)
    assert angles[0] == pytest.approx(223.78125 + math.degrees(math.atan(21.8 * (155.3 - 7161.25) / (155.3 * 7161.25))))


@pytest.mark.parametrize(
    ("d_mm", "expected_deg", "tol"),
    [(120.0, 2.4, 0.05), (155.3, 0.0, 1e-12), (1000.0, -6.76, 0.005), (8000.0, -7.84, 0.005), (1e9, -7.99, 0.005)],
)
def test_second_level_correction_values(d_mm, expected_deg, tol):
    assert float(c.second_level_correction_deg(d_mm)) == pytest.approx(expected_deg, abs=tol)


def test_second_level_correction_is_zero_for_invalid_and_wraps():
    assert float(c.second_level_correction_deg(0.0)) == 0.0
    # 2 deg raw at 1 m: 2 - 6.76 wraps to 355.24.
    batch = c.G4PacketFramer().feed(encode_one((0, int(c.encode_angle(2.0)), int(c.encode_angle(2.0)), (4000,))))
    angles, _ = c.packet_angles(batch)
    assert angles[0] == pytest.approx(360 + 2.0 - 6.762, abs=0.002)
    assert 0.0 <= angles[0] < 360.0


def test_first_level_wraps_across_zero():
    # FSA 350 deg, LSA 10 deg: diff = -340 + 360 = 20 deg, samples every 10 deg.
    batch = c.G4PacketFramer().feed(encode_one((0, int(c.encode_angle(350.0)), int(c.encode_angle(10.0)), (0, 0, 0))))
    angles, _ = c.packet_angles(batch)
    np.testing.assert_allclose(angles, [350.0, 0.0, 10.0], atol=1e-9)


# ------------------------------------------------------------------ framing rules
def test_rejects_lsn_over_80_and_zero_check_bits_even_with_a_good_checksum():
    samples = np.arange(81, dtype=np.uint16) + 1
    fsa = lsa = 0x0001
    # LSN 81: a well-formed checksum, but §5 rejects LSN > 80.
    ctlsn = 81 << 8
    cs = 0x55AA ^ ctlsn ^ fsa ^ lsa ^ int(np.bitwise_xor.reduce(samples))
    too_long = b"\xaa\x55" + ctlsn.to_bytes(2, "little") + fsa.to_bytes(2, "little") + lsa.to_bytes(2, "little")
    too_long += cs.to_bytes(2, "little") + samples.astype("<u2").tobytes()
    out, f = frame_all(too_long)
    assert out == [] and f.headers_rejected == 1
    # Check bit C of FSA = 0 with a matching checksum: rejected.
    bad_bit = encode_one((0, 0x0002 | 1, 0x0003, (5,)))
    bad_bit = (
        bad_bit[:4]
        + (0x0002).to_bytes(2, "little")
        + bad_bit[6:8]
        + (int.from_bytes(bad_bit[8:10], "little") ^ 1).to_bytes(2, "little")
        + bad_bit[10:]
    )
    out, f = frame_all(bad_bit)
    assert out == [] and f.headers_rejected == 1 and f.packets_dropped == 0


def test_false_header_costs_one_byte_not_the_packet_behind_it():
    real = [(0, 0x0101, 0x0201, tuple(range(1000, 1040))), (0, 0x0301, 0x0401, (7, 8, 9))]
    # A false header claiming 80 samples (170 bytes) right before a real packet.
    false_header = bytes.fromhex("AA55 0050 0100 0100 0000")
    tail = [(0, 0x0501, 0x0601, tuple(range(80)))] * 3
    stream = false_header + b"".join(encode_one(p) for p in real + tail)
    out, f = frame_all(stream)
    assert out == real + tail
    assert f.packets_dropped == 1
    assert f.bytes_skipped == len(false_header)


def test_samples_equal_to_aa55_do_not_split_packets():
    p = (0, 0x0101, 0x0801, (0x55AA, 0x55AA, 0xAA55, 0x0A55, 0x55AA))
    stream = encode_one(p) * 3
    out, f = frame_all(stream)
    assert out == [p] * 3
    assert f.packets_dropped == 0 and f.headers_rejected == 0 and f.bytes_skipped == 0


def test_packets_split_at_every_byte_offset():
    pk = [
        (0x8D, 0x0001, 0x0001, (0x55AA,)),
        (0, 0x0011, 0x0201, (0xAA55, 0x55AA, 3)),
        (0, 0x0301, 0x0401, tuple(range(80))),
    ]
    stream = b"".join(encode_one(p) for p in pk)
    for cut in range(len(stream) + 1):
        out, _ = frame_all(stream, [cut], final=False)
        assert out == pk, cut
    out, _ = frame_all(stream, list(range(1, len(stream))), final=False)  # one byte at a time
    assert out == pk


def test_incomplete_packet_waits_then_completes():
    data = encode_one((0, 0x0101, 0x0201, (1, 2, 3)))
    f = c.G4PacketFramer()
    assert len(f.feed(data[:-1])) == 0
    assert f.pending_bytes == len(data) - 1
    assert len(f.feed(data[-1:])) == 1
    assert f.pending_bytes == 0


# ------------------------------------------------------------------ Hypothesis robustness
@SETTINGS
@given(st.binary(max_size=600), st.lists(st.integers(0, 600), max_size=6))
def test_random_bytes_never_raise_and_bytes_are_accounted_for(data, cuts):
    cuts = sorted(min(x, len(data)) for x in cuts)
    out, f = frame_all(data, cuts)
    s = f.stats()
    assert s["bytes_in"] == len(data)
    assert s["bytes_skipped"] + sum(10 + 2 * len(p[3]) for p in out) == len(data)
    assert s["packets_ok"] == len(out)


@SETTINGS
@given(packet_lists, st.integers(0, 2000))
def test_truncated_stream_recovers_every_packet_before_the_cut(pk, cut_at):
    raws = [encode_one(p) for p in pk]
    stream = b"".join(raws)
    cut = min(cut_at, len(stream))
    out, _ = frame_all(stream[:cut])
    ends = np.cumsum([len(r) for r in raws])
    whole = [p for p, e in zip(pk, ends) if e <= cut]
    assert out[: len(whole)] == whole


@SETTINGS
@given(packet_lists, st.lists(st.integers(0, 10**6), min_size=1, max_size=4), st.lists(st.integers(1, 200), max_size=6))
def test_bit_flips_keep_every_intact_packet(pk, flips, chunk_lens):
    raws = [encode_one(p) for p in pk]
    stream = bytearray(b"".join(raws))
    starts = np.cumsum([0] + [len(r) for r in raws])
    spans = list(zip(starts[:-1].tolist(), starts[1:].tolist()))
    hit = set()
    for x in flips:
        bit = x % (8 * len(stream))
        stream[bit // 8] ^= 1 << (bit % 8)
        hit.add(int(np.searchsorted(starts, bit // 8, side="right")) - 1)
    cuts = [int(x) for x in np.cumsum(chunk_lens) if x < len(stream)]
    got, f = frame_with_spans(bytes(stream), cuts)
    assert_intact_recovered(got, spans, pk, set(range(len(pk))) - hit)
    s = f.stats()
    assert s["bytes_skipped"] + sum(e - s0 for s0, e, _ in got) == len(stream)
    if hit:  # a damaged packet shows up in a counter (or, XOR blind spot, as a changed packet)
        assert s["packets_dropped"] + s["headers_rejected"] + s["bytes_skipped"] > 0 or len(got) == len(pk)


@SETTINGS
@given(
    packet_lists,
    st.lists(
        st.one_of(
            st.binary(max_size=40), st.just(b"\xaa\x55"), st.just(b"\xaa"), st.just(bytes.fromhex("AA5500500100010000"))
        ),
        min_size=1,
        max_size=9,
    ),
    st.lists(st.integers(1, 400), max_size=8),
)
def test_inserted_garbage_loses_no_packet(pk, garbage, chunk_lens):
    stream = b""
    spans = []
    for j, p in enumerate(pk):
        stream += garbage[j % len(garbage)]
        raw = encode_one(p)
        spans.append((len(stream), len(stream) + len(raw)))
        stream += raw
    stream += garbage[-1]
    cuts = [int(x) for x in np.cumsum(chunk_lens) if x < len(stream)]
    got, f = frame_with_spans(stream, cuts)
    assert_intact_recovered(got, spans, pk, set(range(len(pk))))
    assert f.stats()["bytes_skipped"] + sum(e - s for s, e, _ in got) == len(stream)


def test_checksum_collision_is_the_only_way_to_lose_a_packet():
    # Found by Hypothesis: a false header claiming 80 samples over periodic data whose XOR
    # matches. The framer accepts it (as the SDK would); it is counted as a packet, not hidden.
    pk = [(0, 1, 1, (0x55AA,))] * 7 + [(0, 1, 1, (0x55AA, 0x55AA))]
    g = bytes.fromhex("AA5500500100010000")
    stream = b"".join(g + encode_one(p) for p in pk) + g
    f = c.G4PacketFramer()
    batch = f.feed(stream, final=True)
    assert len(batch) == 1 and batch.lsn[0] == 80 and batch.pos[0] == 0


@SETTINGS
@given(packet_lists, st.lists(st.integers(1, 300), max_size=10))
def test_any_chunking_gives_the_same_packets(pk, chunk_lens):
    stream = b"".join(encode_one(p) for p in pk)
    cuts = [int(x) for x in np.cumsum(chunk_lens) if x < len(stream)]
    out, f = frame_all(stream, cuts, final=False)
    assert out == pk
    assert f.packets_dropped == 0 and f.bytes_skipped == 0


# ------------------------------------------------------------------ revolutions
def _rev_stream() -> tuple[bytes, list[int]]:
    zero = lambda ct: (ct, 0x0001, 0x0001, (4000,))  # noqa: E731
    body = [(0, 0x0101, 0x4001, tuple(range(1, 41))), (0, 0x4101, 0x8001, tuple(range(1, 81)))]
    seq = [body[0], zero(0x8D), *body, zero(0x8F), body[1], zero(0x91), body[0]]
    return b"".join(encode_one(p) for p in seq), [1 + 40 + 80, 1 + 80]


@pytest.mark.parametrize("lazy", [False, True])
def test_revolutions_split_at_the_zero_packet(lazy):
    stream, sizes = _rev_stream()
    dec = c.G4ScanDecoder(lazy=lazy)
    revs = []
    for i in range(0, len(stream), 25):
        revs += dec.feed(stream[i : i + 25])
    revs += dec.flush()
    assert [len(r.distances_mm) for r in revs] == sizes
    assert [r.scan_frequency_hz for r in revs] == [7.1, 7.2]  # from the closing zero packet: (CT >> 1) / 10
    assert [r.n_packets for r in revs] == [3, 2]
    assert revs[0].distances_mm[0] == 1000.0  # the zero packet's own sample opens the revolution
    s = dec.stats()
    assert s["revolutions"] == 2 and s["partial_revolutions"] == 1


def test_revolution_without_zero_packet_is_dropped_after_the_limit():
    dec = c.G4ScanDecoder(max_revolution_samples=100, lazy=False)
    zero = encode_one((0x8D, 0x0001, 0x0001, (4000,)))
    dec.feed(zero)
    dec.feed(encode_one((0, 0x0101, 0x4001, tuple(range(1, 81)))) * 2)
    assert dec.feed(zero) == []
    assert dec.stats()["revolutions_dropped"] == 1


# ------------------------------------------------------------------ grid and REP 117
def test_clockwise_angles_become_counter_clockwise_bins():
    n = 720
    amin, inc = c.scan_grid(n)
    assert amin == -math.pi and inc == pytest.approx(2 * math.pi / n)
    rev = c.G4Revolution(np.array([90.0, 0.0]), np.array([1000.0, 2000.0]), 7.0, 1)
    r = c.revolution_to_ranges(rev, n, 0.28, 16.0)
    assert r.dtype == np.float32
    # 90 deg clockwise = -pi/2 counter-clockwise = bin n/4; 0 deg = bin n/2.
    assert r[n // 4] == 1.0 and r[n // 2] == 2.0
    assert np.isnan(r[3 * n // 4])  # empty bin


def test_rep117_invalid_values_and_nearest_return_wins():
    n = 8
    rev = c.G4Revolution(
        angles_deg=np.array([0.0, 0.1, 90.0, 90.1, 180.0, 180.1, 270.0, 45.0]),
        distances_mm=np.array([3000.0, 2000.0, 0.0, 20000.0, 0.0, 0.0, 100.0, 20000.0]),
        scan_frequency_hz=7.0,
        n_packets=1,
    )
    r = c.revolution_to_ranges(rev, n, 0.28, 16.0)
    # bin at CW 0: two finite -> the nearest; CW 90: invalid and beyond-range -> +inf;
    # CW 180: only invalid -> nan; CW 270: 0.1 m < range_min -> -inf; CW 45: beyond -> +inf.
    cw = {0.0: 4, 90.0: 2, 180.0: 0, 270.0: 6, 45.0: 3}
    assert r[cw[0.0]] == 2.0
    assert r[cw[90.0]] == np.inf
    assert np.isnan(r[cw[180.0]])
    assert r[cw[270.0]] == -np.inf
    assert r[cw[45.0]] == np.inf
    assert np.isnan(r[1]) and np.isnan(r[5]) and np.isnan(r[7])  # no sample


def test_minus_inf_beats_finite_in_one_bin():
    r = c.bin_ranges(np.array([0.0, 0.001]), np.array([1.5, -np.inf]), 16)
    assert r[8] == -np.inf


def test_lazy_decoding_completes_revolutions_in_the_same_read_as_eager():
    from pacavatar.devices.lidar.g4_emulator import G4Emulator, StaticRoomBody

    for freq in (5.0, 7.0, 12.0):
        em = G4Emulator(StaticRoomBody(), scan_frequency_hz=freq, seed=4)
        em.receive(c.command(0x60), 0.0)
        reads = [em.poll(i * 0.01) for i in range(300)]
        reads[0] = reads[0][len(c.SCAN_START_HEADER) :]
        when = {}
        for lazy in (False, True):
            dec = c.G4ScanDecoder(lazy=lazy)
            when[lazy] = [i for i, chunk in enumerate(reads) for _ in dec.feed(chunk)]
        assert len(when[True]) >= 10
        assert when[True] == when[False], freq


class _FalseHeaderRoom:
    """A room whose arcs at 5.4825 m make samples 0x55AA (wire ``AA 55``, false headers)."""

    def __init__(self) -> None:
        from pacavatar.devices.lidar.g4_emulator import StaticRoomBody

        self.room = StaticRoomBody(7.0, 6.0, 2.2, 2.5, noise_std_m=0.004, seed=3)

    def measure(self, t_s, angles_rad):
        a = np.asarray(angles_rad)
        r = self.room.measure(t_s, a)
        for lo, hi in ((0.5, 0.6), (2.0, 2.1), (-1.2, -1.1)):
            r = np.where((a >= lo) & (a < hi), 0x55AA / 4000.0, r)
        return r


@pytest.mark.parametrize("seed", [0, 1, 2])
def test_lazy_zero_packet_gate_gives_the_eager_revolutions_in_the_same_reads(seed):
    """Reads of random sizes (1 byte .. 2 packets), false AA 55 headers inside packets and dropped
    packets: the lazy decoder (which frames only when a complete zero-packet candidate is there)
    returns the same revolutions in the same reads as the eager one: the same samples and bins
    (the first-level angle interpolation runs over a whole batch, so angles agree to rounding)."""
    from pacavatar.devices.lidar.g4_emulator import G4Emulator

    em = G4Emulator(_FalseHeaderRoom(), seed=seed)
    em.faults.drop_packet_every = 37 if seed == 2 else 0
    em.receive(c.command(0x60), 0.0)
    stream = b"".join(em.poll(i * 0.01) for i in range(400))[len(c.SCAN_START_HEADER) :]
    false_headers = stream.count(b"\xaa\x55") - em.packets_sent
    assert false_headers > 100  # the 0x55AA samples are there
    rng = np.random.default_rng(seed)
    sizes = rng.choice([1, 2, 3, 7, 60, 230, 340], size=len(stream))
    cuts = np.cumsum(sizes)
    cuts = [0, *cuts[cuts < len(stream)].tolist(), len(stream)]
    reads = [stream[a:b] for a, b in zip(cuts[:-1], cuts[1:])]
    out, framings = {}, {}
    for lazy in (False, True):
        dec = c.G4ScanDecoder(lazy=lazy)
        framings[lazy] = []

        def counted(data, gate, feed=dec._decode, n=framings[lazy]):
            revs = feed(data, gate)
            if revs is not None:  # framed (None: the zero-packet check held the bytes)
                n.append(1)
            return revs

        dec._decode = counted
        out[lazy] = [(i, r) for i, chunk in enumerate(reads) for r in dec.feed(chunk)]
    assert len(out[True]) >= 20
    assert len(framings[True]) < len(framings[False]) / 5  # a few framings per revolution
    assert [i for i, _ in out[True]] == [i for i, _ in out[False]]
    for (_, a), (_, b) in zip(out[True], out[False]):
        assert a.end_byte == b.end_byte and a.n_packets == b.n_packets and a.scan_frequency_hz == b.scan_frequency_hz
        np.testing.assert_allclose(a.angles_deg, b.angles_deg, rtol=0, atol=1e-9)
        np.testing.assert_array_equal(a.distances_mm, b.distances_mm)
        np.testing.assert_array_equal(
            c.revolution_to_ranges(a, 720, 0.28, 16.0), c.revolution_to_ranges(b, 720, 0.28, 16.0)
        )
