"""The compiled G4 framer against a plain transcription of §5's byte-by-byte decoder (with the
checklist's skip-one-byte change), and the compiled angles against the §4 formulas."""

from __future__ import annotations

import math

import numpy as np
import pytest

from pacavatar.devices.lidar import _g4_kernels
from pacavatar.devices.lidar.g4_codec import (
    SECOND_LEVEL_TABLE_DEG,
    G4PacketFramer,
    encode_angle,
    encode_packets,
    packet_angles,
)


def _reference(stream: bytes) -> tuple[list[tuple[int, int, int, int, tuple[int, ...]]], int, int]:
    """§5, one byte at a time, the whole stream at once (final): (packets, dropped, rejected)."""
    out, dropped, rejected, i, n = [], 0, 0, 0, len(stream)
    word = lambda k: stream[k] | stream[k + 1] << 8  # noqa: E731
    while i + 1 < n:
        if stream[i] != 0xAA or stream[i + 1] != 0x55:
            i += 1
            continue
        if i + 10 > n:
            rejected += 1
            i += 1
            continue
        lsn, fsa, lsa = stream[i + 3], word(i + 4), word(i + 6)
        if not 1 <= lsn <= 80 or not fsa & lsa & 1 or i + 10 + 2 * lsn > n:
            rejected += 1
            i += 1
            continue
        s = [word(i + 10 + 2 * k) for k in range(lsn)]
        x = 0x55AA ^ word(i + 2) ^ fsa ^ lsa
        for v in s:
            x ^= v
        if x != word(i + 8):
            dropped += 1
            i += 1
            continue
        out.append((i, stream[i + 2], fsa, lsa, tuple(s)))
        i += 10 + 2 * lsn
    return out, dropped, rejected


def _stream(rng: np.random.Generator, m: int = 60) -> bytes:
    lsn = rng.integers(1, 81, m)
    ct = (rng.integers(0, 2, m) & (rng.random(m) < 0.1)).astype(np.uint8)
    fsa = encode_angle(rng.uniform(0, 360, m))
    lsa = encode_angle(rng.uniform(0, 360, m))
    samples = rng.integers(0, 1 << 16, int(lsn.sum())).astype(np.uint16)
    samples[rng.random(len(samples)) < 0.05] = 0x55AA  # false headers inside packets
    return encode_packets(ct, fsa, lsa, samples, lsn)


@pytest.mark.parametrize("seed", range(8))
def test_compiled_framer_gives_the_reference_packets_and_counts(seed: int) -> None:
    rng = np.random.default_rng(seed)
    s = bytearray(_stream(rng))
    for p in rng.integers(0, len(s), 25):  # corrupted bytes
        s[int(p)] = int(rng.integers(0, 256))
    for p in rng.integers(0, len(s) - 2, 10):  # stray headers
        s[int(p) : int(p) + 2] = b"\xaa\x55"
    stream = bytes(s)
    ref, dropped, rejected = _reference(stream)
    cuts = np.sort(rng.integers(0, len(stream), 300)).tolist()
    chunks = [stream[a:b] for a, b in zip([0, *cuts], [*cuts, len(stream)])]
    f = G4PacketFramer()
    got = []
    for k, c in enumerate(chunks):
        b = f.feed(c, final=k == len(chunks) - 1)
        got += [(int(b.pos[j]), *b.packet(j)) for j in range(len(b))]
    assert [(p, ct, fsa, lsa, s) for p, ct, fsa, lsa, s in got] == ref
    assert (f.packets_dropped, f.headers_rejected) == (dropped, rejected)
    assert f.bytes_skipped == len(stream) - sum(10 + 2 * len(p[4]) for p in ref)


def test_compiled_angles_follow_the_formulas() -> None:
    rng = np.random.default_rng(3)
    b = G4PacketFramer().feed(_stream(rng), final=True)
    angles, dist = packet_angles(b)
    for j in range(len(b)):
        ct, fsa, lsa, s = b.packet(j)
        a_fsa, a_lsa = (fsa >> 1) / 64.0, (lsa >> 1) / 64.0
        diff = a_lsa - a_fsa + (360.0 if a_lsa < a_fsa else 0.0)
        for i, v in enumerate(s):
            a = a_fsa + diff * i / max(len(s) - 1, 1) + SECOND_LEVEL_TABLE_DEG[v]
            n = int(b.offsets[j]) + i
            assert math.isclose(angles[n], a % 360.0, abs_tol=1e-9) or math.isclose(abs(angles[n] - a % 360.0), 360.0)
            assert dist[n] == v / 4.0
    assert angles.min() >= 0.0 and angles.max() < 360.0


# -- the emulator's kernels against the numpy versions they replaced (same bits) -----------------


def _numpy_layout(u, short, rest, k0, fc, fs):
    """The emulator's revolution layout as numpy computed it before plan_layout."""
    sizes = np.where(u < 0.7, 80, short)
    cum = np.cumsum(sizes)
    n_pk = int(np.searchsorted(cum, rest)) + 1
    sizes = sizes[:n_pk].copy()
    sizes[-1] -= int(cum[n_pk - 1]) - rest
    lens = np.concatenate(([1], sizes[sizes > 0])).astype(np.int64)
    m = len(lens)
    offs = np.zeros(m + 1, np.int64)
    np.cumsum(lens, out=offs[1:])
    period = fs * 100
    k_first = k0 + offs[:-1]
    q_fsa = ((k_first * fc) % period) * (360 * 64) // period
    q_lsa = (((k_first + lens - 1) * fc) % period) * (360 * 64) // period
    step = (q_lsa - q_fsa) / 64.0 / np.maximum(lens - 1, 1)
    pkt = np.repeat(np.arange(m), lens)
    raw_deg = q_fsa[pkt] / 64.0 + step[pkt] * (np.arange(int(offs[-1])) - offs[:-1][pkt])
    ct = np.zeros(m, np.uint16)
    ct[0] = ((fc // 10) << 1) | 1
    ctlsn = ct | (lens.astype(np.uint16) << 8)
    fsa, lsa = ((q_fsa << 1) | 1).astype(np.uint16), ((q_lsa << 1) | 1).astype(np.uint16)
    word0 = offs[:-1] + 5 * np.arange(m)
    head = np.stack([np.full(m, 0x55AA, np.uint16), ctlsn, fsa, lsa], axis=1)
    return offs, raw_deg, word0, np.arange(int(offs[-1])) + 5 * (pkt + 1), np.uint16(0x55AA) ^ ctlsn ^ fsa ^ lsa, head


@pytest.mark.parametrize("seed", range(6))
def test_plan_layout_is_the_numpy_layout_bit_for_bit(seed: int) -> None:
    rng = np.random.default_rng(seed)
    fc, fs = int(rng.integers(500, 1201)), int(rng.choice([4000, 8000, 9000]))
    r = int(rng.integers(0, 100_000))
    k0, k1 = -((-r * fs * 100) // fc), -((-(r + 1) * fs * 100) // fc)
    rest = k1 - k0 - 1
    n_draw = rest // 8 + 2
    u, short = rng.random(n_draw), rng.integers(8, 80, n_draw)
    words = np.zeros(rest + 1 + 5 * (n_draw + 1), np.uint16)
    got = _g4_kernels.plan_layout(u, short, rest, k0, fc, fs, words)
    want = _numpy_layout(u, short, rest, k0, fc, fs)
    for g, w in zip(got, want[:5]):
        assert g.dtype == w.dtype and np.array_equal(g, w)
    assert got[1].tobytes() == want[1].tobytes()  # the float64 angles, bit for bit
    head = np.stack([words[got[2] + i] for i in range(4)], axis=1)
    assert np.array_equal(head, want[5]) and int(got[0][-1]) == rest + 1


def test_fixed_point_step_is_the_numpy_iteration_bit_for_bit() -> None:
    rng = np.random.default_rng(7)
    n = 256
    a = np.sort(rng.uniform(0.0, 360.0, n))
    bearing = a + rng.normal(0.0, 0.3, n)
    r = rng.uniform(0.05, 17.0, n)
    r[::17] = np.nan  # invalid samples keep their bearing
    lo, hi, to_rad, tol = 400.0, 64000.0, -math.pi / 180.0, 229.18
    slot = (a * 10).astype(np.int64)
    for last in (False, True):
        warm = np.zeros(3600)
        words, new, rad = np.empty(n, np.uint16), np.empty(n), np.empty(n)
        err = _g4_kernels.fixed_point_step(
            a, r, bearing, lo, hi, SECOND_LEVEL_TABLE_DEG, to_rad, slot, warm, tol, last, words, new, rad
        )
        r_mm4 = r * 4000.0
        w_np = np.rint(np.where((r_mm4 >= lo) & (r_mm4 <= hi), r_mm4, 0.0)).astype(np.uint16)
        new_np = np.where(w_np > 0, a + SECOND_LEVEL_TABLE_DEG.take(w_np), bearing)
        assert np.array_equal(words, w_np) and new.tobytes() == new_np.tobytes()
        assert rad.tobytes() == (new_np * to_rad).tobytes()
        assert err == (np.abs(new_np - bearing) * w_np).max() and err > tol
        warm_np = np.zeros(3600)
        if last:
            warm_np[slot] = new_np - a
        assert warm.tobytes() == warm_np.tobytes()
    bearing2 = np.empty(n)
    rad2 = np.empty(n)
    _g4_kernels.warm_start(a, warm, 10, to_rad, slot2 := np.empty(n, np.int64), bearing2, rad2)
    assert np.array_equal(slot2, slot) and bearing2.tobytes() == (a + warm[slot]).tobytes()
    assert rad2.tobytes() == (bearing2 * to_rad).tobytes()
