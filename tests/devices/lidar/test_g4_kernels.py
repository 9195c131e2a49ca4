"""The compiled G4 framer against a plain transcription of §5's byte-by-byte decoder (with the
checklist's skip-one-byte change), and the compiled angles against the §4 formulas."""

from __future__ import annotations

import math

import numpy as np
import pytest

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
