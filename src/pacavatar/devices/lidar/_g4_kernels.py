"""Numba kernels of the G4 host side (framer, fused decoder, binning) and of its emulator.

The numpy framer finds every candidate header at once and resolves their acceptance with about
twenty array operations per call; on the few hundred bytes a 10 ms driver read brings, their fixed
cost (microseconds each) is most of the decoding time. This kernel walks the buffer once, left to
right, exactly as §5's reference decoder with the checklist's change does: at ``AA 55`` check LSN
(1..80) and the FSA/LSA check bits, wait for 10 + 2 LSN bytes, verify the XOR; accept and jump
past the packet, or on any failure skip one byte. Same packets, same counters, same bytes kept
for the next call as the numpy version (tests/devices/lidar compare them on corrupted streams).

``decode_revolutions`` is what ``G4ScanDecoder`` runs: the same framing fused with the angles of
``sample_angles`` and the split into revolutions, its state in arrays, so a driver's read costs
one compiled call and no Python object per packet; ``bin_revolution`` is ``revolution_to_ranges``.
Both keep the numpy versions' arithmetic (tests/devices/lidar/test_g4_fused.py: bit for bit).
"""

from __future__ import annotations

import numpy as np
from numba import njit

__all__ = [
    "KEY_EMPTY",
    "KEY_NAN",
    "KEY_POS_INF",
    "bin_revolution",
    "decode_revolutions",
    "fixed_point_step",
    "frame_packets",
    "plan_layout",
    "sample_angles",
    "warm_start",
]

_PH = 0x55AA
_MAX_LSN = 80
_HDR = 10


_SKIP = 0  # not AA 55 here
_REJECT = 1  # LSN or a check bit wrong (or, at the end of the stream, incomplete)
_WAIT = 2  # incomplete: wait for more bytes
_BAD_CS = 3  # checksum failure
_ACCEPT = 4


@njit(nogil=True, inline="always")
def _word(buf, k):  # pragma: no cover - compiled
    return np.uint16(buf[k]) | (np.uint16(buf[k + 1]) << np.uint16(8))


@njit(nogil=True, inline="always")
def _check(buf, i, n, final):  # pragma: no cover - compiled
    """What the byte-by-byte decoder does at ``buf[i]`` (one of ``_SKIP`` .. ``_ACCEPT``)."""
    if buf[i] != 0xAA or buf[i + 1] != 0x55:
        return _SKIP
    if i + _HDR > n:  # the header is not all here
        return _REJECT if final else _WAIT
    lsn = int(buf[i + 3])
    if lsn < 1 or lsn > _MAX_LSN or (_word(buf, i + 4) & _word(buf, i + 6) & np.uint16(1)) == 0:
        return _REJECT
    if i + _HDR + 2 * lsn > n:
        return _REJECT if final else _WAIT
    x = np.uint16(_PH) ^ _word(buf, i + 2) ^ _word(buf, i + 4) ^ _word(buf, i + 6)
    for k in range(lsn):
        x ^= _word(buf, i + _HDR + 2 * k)
    return _ACCEPT if x == _word(buf, i + 8) else _BAD_CS


@njit(nogil=True, inline="always")
def _consumed_at_end(buf, i, n):  # pragma: no cover - compiled
    """Bytes done with when the pass ran off the end: all, but a last AA may start a header."""
    return n - 1 if (i == n - 1 and buf[n - 1] == 0xAA) else n


@njit(cache=True, nogil=True)
def frame_packets(buf, final):  # pragma: no cover - compiled; tested through G4PacketFramer
    """Frame ``buf`` (uint8). Returns ``(n_packets, pos, ct, lsn, fsa, lsa, samples, n_samples,
    consumed, dropped, rejected)``: the first ``n_packets`` entries of the per-packet arrays and
    the first ``n_samples`` of ``samples`` are filled; ``consumed`` bytes are done with (the rest
    is an incomplete packet or header to keep); ``dropped`` checksum failures and ``rejected``
    header failures were examined. ``final``: nothing more will come, so incomplete candidates
    are rejected (counted in ``rejected``) and framing goes on behind them."""
    n = buf.shape[0]
    cap = n // (_HDR + 2) + 1
    pos = np.empty(cap, np.int64)
    ct = np.empty(cap, np.uint8)
    lsn_out = np.empty(cap, np.uint8)
    fsa_out = np.empty(cap, np.uint16)
    lsa_out = np.empty(cap, np.uint16)
    samples = np.empty(n // 2 + 1, np.uint16)
    m = 0
    ns = 0
    dropped = 0
    rejected = 0
    consumed = -1
    i = 0
    while i + 1 < n:
        c = _check(buf, i, n, final)
        if c == _ACCEPT:
            lsn = int(buf[i + 3])
            pos[m] = i
            ct[m] = buf[i + 2]
            lsn_out[m] = buf[i + 3]
            fsa_out[m] = _word(buf, i + 4)
            lsa_out[m] = _word(buf, i + 6)
            m += 1
            for k in range(lsn):
                samples[ns] = _word(buf, i + _HDR + 2 * k)
                ns += 1
            i += _HDR + 2 * lsn
            continue
        if c == _WAIT:
            consumed = i
            break
        if c == _REJECT:
            rejected += 1
        elif c == _BAD_CS:
            dropped += 1
        i += 1
    if consumed < 0:  # no incomplete candidate: all done
        consumed = _consumed_at_end(buf, i, n)
    return m, pos, ct, lsn_out, fsa_out, lsa_out, samples, ns, consumed, dropped, rejected


@njit(nogil=True, inline="always")
def _first_level(fsa, lsa, n_samples):  # pragma: no cover - compiled
    """§4 first level of one packet: ``(A_FSA, step)`` with A_i = A_FSA + step * i."""
    a_fsa = (fsa >> 1) * (1.0 / 64.0)
    diff = (lsa >> 1) * (1.0 / 64.0) - a_fsa
    if diff < 0:
        diff += 360.0
    return a_fsa, diff / max(np.int64(n_samples) - 1, 1)


@njit(nogil=True, inline="always")
def _sample_angle(step, base, n, correction_deg):  # pragma: no cover - compiled
    """``step * n + base`` + the second-level correction, wrapped once into [0, 360)."""
    a = step * n
    a += base
    a += correction_deg
    if a >= 360.0:
        a -= 360.0
    if a < 0.0:
        a += 360.0
    return a


@njit(cache=True, nogil=True)
def sample_angles(fsa, lsa, lsn, offsets, samples, second_level_deg):  # pragma: no cover - compiled
    """§4 angles of every sample of framed packets, with the arithmetic of ``packet_angles``'s
    numpy version operation for operation (so the same float64 bits): first level
    ``A_FSA + step * i``, written as ``step * n + (A_FSA - step * offset)`` with ``n`` the sample's
    index in the batch; the second level from the table; one wrap into [0, 360). Returns
    ``(angles_deg, distance_mm, needs_mod)``: ``needs_mod`` when an angle is still >= 360 (crafted
    packets only; the caller applies ``np.mod``)."""
    m = lsn.shape[0]
    angles = np.empty(samples.shape[0])
    dist = np.empty(samples.shape[0])
    needs_mod = False
    for j in range(m):
        a_fsa, step = _first_level(fsa[j], lsa[j], lsn[j])
        base = a_fsa - step * offsets[j]
        for n in range(offsets[j], offsets[j + 1]):
            a = _sample_angle(step, base, n, second_level_deg[samples[n]])
            if a >= 360.0:
                needs_mod = True
            angles[n] = a
            dist[n] = samples[n] * 0.25
    return angles, dist, needs_mod


# ---- the decoder's state (int64 slots of ``G4ScanDecoder._st``) and the fused kernel
ST_PENDING = 0  # bytes kept in ``carry`` for the next call (an incomplete packet or header)
ST_BASE = 1  # stream offset (bytes framed so far) of carry[0]
ST_PACKETS_OK = 2
ST_PACKETS_DROPPED = 3
ST_HEADERS_REJECTED = 4
ST_BYTES_SKIPPED = 5
ST_BYTES_IN = 6
ST_OPEN = 7  # 1 when a zero packet opened the revolution being collected
ST_N_OPEN = 8  # samples of the open revolution
ST_PACKETS_OPEN = 9
ST_REVOLUTIONS = 10
ST_REVOLUTIONS_DROPPED = 11
ST_PARTIAL_REVOLUTIONS = 12
ST_SAMPLES_OK = 13
ST_LAST_END_BYTE = 14
ST_REV_BYTES = 15
ST_MAX_REV_SAMPLES = 16
ST_SIZE = 17
NEED_SPACE = -2
"""``decode_revolutions``: a buffer is too small for this call (nothing was changed)."""
NO_ZERO_PACKET = -1
"""``decode_revolutions`` with ``gate``: no complete zero-packet candidate (nothing was changed)."""


@njit(nogil=True, inline="always")
def _zero_candidate(buf, n):  # pragma: no cover - compiled
    """A complete candidate zero packet in ``buf[:n]``: ``AA 55``, CT bit 0, LSN 1..80, all bytes."""
    for i in range(n - 3):
        if buf[i] == 0xAA and buf[i + 1] == 0x55 and buf[i + 2] & 1:
            lsn = int(buf[i + 3])
            if 1 <= lsn <= _MAX_LSN and i + _HDR + 2 * lsn <= n:
                return True
    return False


@njit(nogil=True, inline="always")
def _append_open(st, opn, scratch, s0, s1, n_packets):  # pragma: no cover - compiled
    """Samples ``s0:s1`` of this call join the open revolution; past the limit it is dropped."""
    n_open = st[ST_N_OPEN]
    new = n_open + (s1 - s0)
    st[ST_PACKETS_OPEN] += n_packets
    if new > st[ST_MAX_REV_SAMPLES]:
        if st[ST_OPEN]:
            st[ST_REVOLUTIONS_DROPPED] += 1
        st[ST_OPEN] = 0
        st[ST_N_OPEN] = 0
        st[ST_PACKETS_OPEN] = 0
        return
    for k in range(s1 - s0):
        opn[0, n_open + k] = scratch[0, s0 + k]
        opn[1, n_open + k] = scratch[1, s0 + k]
    st[ST_N_OPEN] = new


@njit(cache=True, nogil=True)
def decode_revolutions(data, gate, carry, st, scratch, pk, opn, out, revs, second_level_deg):  # pragma: no cover
    """``G4ScanDecoder``'s framing of one batch, fused: the bytes kept from the last call
    (``carry[:st[ST_PENDING]]``) then ``data`` are framed as ``frame_packets`` does (not final),
    the angles computed as ``sample_angles`` (and ``np.mod`` over the batch when one needs it, as
    ``packet_angles``), and the packets split into revolutions at the zero packets as the Python
    decoder did, segment by segment (the ``max_revolution_samples`` check after each segment),
    all state in ``st`` and the open revolution in ``opn`` (2, max) = angles, distances.

    Completed revolutions go to ``out`` (2, .) and ``revs`` (., 5) = (first column in ``out``,
    samples, CT of the closing zero packet, packets, end byte). Returns their number, or
    ``NEED_SPACE`` (a buffer is too small: grow and call again) or, with ``gate``, ``NO_ZERO_PACKET``
    when no complete zero-packet candidate is in the bytes (then nothing is framed)."""
    n_data = data.shape[0]
    pend = st[ST_PENDING]
    n = pend + n_data
    max_rev = st[ST_MAX_REV_SAMPLES]
    cap_pk = n // (_HDR + 2) + 1
    if (
        carry.shape[0] < n
        or scratch.shape[1] < n // 2 + 1
        or pk.shape[1] < cap_pk
        or revs.shape[0] < cap_pk
        or opn.shape[1] < max_rev
        or out.shape[1] < max_rev + n // 2 + 1
    ):
        return NEED_SPACE
    for k in range(n_data):
        carry[pend + k] = data[k]
    if gate and not _zero_candidate(carry, n):
        return NO_ZERO_PACKET
    st[ST_BYTES_IN] += n_data
    if n < 2:
        st[ST_PENDING] = n
        return 0
    base = st[ST_BASE]
    m = 0
    ns = 0
    dropped = 0
    rejected = 0
    consumed = -1
    needs_mod = False
    i = 0
    while i + 1 < n:
        c = _check(carry, i, n, False)
        if c == _ACCEPT:
            lsn = int(carry[i + 3])
            pk[0, m] = i + base
            pk[1, m] = carry[i + 2]
            pk[2, m] = lsn
            pk[3, m] = ns
            a_fsa, step = _first_level(_word(carry, i + 4), _word(carry, i + 6), lsn)
            b = a_fsa - step * ns
            for k in range(lsn):
                s = _word(carry, i + _HDR + 2 * k)
                a = _sample_angle(step, b, ns + k, second_level_deg[s])
                if a >= 360.0:
                    needs_mod = True
                scratch[0, ns + k] = a
                scratch[1, ns + k] = s * 0.25
            ns += lsn
            m += 1
            i += _HDR + 2 * lsn
            continue
        if c == _WAIT:
            consumed = i
            break
        if c == _REJECT:
            rejected += 1
        elif c == _BAD_CS:
            dropped += 1
        i += 1
    if consumed < 0:
        consumed = _consumed_at_end(carry, i, n)
    st[ST_PACKETS_DROPPED] += dropped
    st[ST_HEADERS_REJECTED] += rejected
    st[ST_PACKETS_OK] += m
    st[ST_BYTES_SKIPPED] += consumed - (_HDR * m + 2 * ns)
    st[ST_BASE] = base + consumed
    for k in range(n - consumed):  # keep the rest at the front (forward copy: no overlap issue)
        carry[k] = carry[consumed + k]
    st[ST_PENDING] = n - consumed
    if m == 0:
        return 0
    if needs_mod:  # only for crafted packets (diff near 360 deg)
        for k in range(ns):
            scratch[0, k] = scratch[0, k] % 360.0  # Python's float %: np.mod's fmod-based rule
    st[ST_SAMPLES_OK] += ns
    n_rev = 0
    w = 0
    start = 0
    for j in range(m):
        if not pk[1, j] & 1:
            continue
        if j > start:
            _append_open(st, opn, scratch, pk[3, start], pk[3, j], j - start)
        if st[ST_OPEN]:
            n_open = st[ST_N_OPEN]
            for k in range(n_open):
                out[0, w + k] = opn[0, k]
                out[1, w + k] = opn[1, k]
            end_byte = pk[0, j] + _HDR + 2 * pk[2, j]
            revs[n_rev, 0] = w
            revs[n_rev, 1] = n_open
            revs[n_rev, 2] = pk[1, j]
            revs[n_rev, 3] = st[ST_PACKETS_OPEN]
            revs[n_rev, 4] = end_byte
            w += n_open
            n_rev += 1
            st[ST_REVOLUTIONS] += 1
            if st[ST_LAST_END_BYTE] >= 0:
                st[ST_REV_BYTES] = end_byte - st[ST_LAST_END_BYTE]
            st[ST_LAST_END_BYTE] = end_byte
        elif st[ST_N_OPEN]:
            st[ST_PARTIAL_REVOLUTIONS] += 1
        st[ST_OPEN] = 1  # the zero packet starts the next revolution
        st[ST_N_OPEN] = 0
        st[ST_PACKETS_OPEN] = 0
        start = j
    if m > start:
        _append_open(st, opn, scratch, pk[3, start], ns, m - start)
    return n_rev


KEY_POS_INF = 1e30
KEY_NAN = 2e30
KEY_EMPTY = 3e30
"""Bin keys of ``g4_codec``'s nearest-return rule: -1 = -inf < finite < +inf < nan < empty."""


@njit(cache=True, nogil=True)
def bin_revolution(angles_deg, distances_mm, n_bins, bins_per_deg, range_min_m, range_max_m):  # pragma: no cover
    """``g4_codec.revolution_to_ranges`` in one pass, its numpy arithmetic element by element:
    bin ``rint((180 - A) * bins_per_deg) mod n_bins``; key ``D * 0.001`` m, ``KEY_POS_INF``
    beyond ``range_max_m``, -1 below ``range_min_m``, ``KEY_NAN`` for D = 0; the smallest key per
    bin, as float32 with the keys turned into nan / +inf / -inf (an empty bin is nan)."""
    keys = np.full(n_bins, KEY_EMPTY)
    for k in range(angles_deg.shape[0]):
        b = np.int64(np.rint((180.0 - angles_deg[k]) * bins_per_deg)) % n_bins
        d = distances_mm[k]
        key = d * 0.001
        if key > range_max_m:
            key = KEY_POS_INF
        if d * 0.001 < range_min_m:
            key = -1.0
        if d == 0:
            key = KEY_NAN
        if key < keys[b]:
            keys[b] = key
    ranges = np.empty(n_bins, np.float32)
    for b in range(n_bins):
        key = keys[b]
        if key >= KEY_NAN:
            ranges[b] = np.nan
        elif key == KEY_POS_INF:
            ranges[b] = np.inf
        elif key == -1.0:
            ranges[b] = -np.inf
        else:
            ranges[b] = np.float32(key)
    return ranges


@njit(cache=True, nogil=True)
def warm_start(a, warm_corr, slots_per_deg, to_rad, slot, bearing, rad):  # pragma: no cover - compiled
    """The emulator's first guess for raw angles ``a`` (deg, [0, 360)): ``slot`` = the warm-start
    slot of each angle, ``bearing`` = ``a`` + the correction found there one revolution earlier,
    ``rad`` = ``bearing * to_rad`` (what the body is asked). The arithmetic of the numpy version
    (``(a * slots).astype(int64)``, ``a + warm[slot]``, ``bearing * to_rad``), element by element."""
    for k in range(a.shape[0]):
        s = np.int64(a[k] * slots_per_deg)
        slot[k] = s
        b = a[k] + warm_corr[s]
        bearing[k] = b
        rad[k] = b * to_rad


@njit(cache=True, nogil=True)
def fixed_point_step(
    a, r, bearing, lo_mm4, hi_mm4, second_level_deg, to_rad, slot, warm_corr, tol, last, words, new, rad
):  # pragma: no cover - compiled; tested through G4Emulator
    """One iteration of the emulator's fixed point ``b = a + c(D(b))`` on the ranges ``r`` (m)
    measured at ``bearing``: ``words`` = the sample words (``rint(4000 r)`` within
    ``[lo_mm4, hi_mm4]``, else 0), ``new`` = ``a`` + the correction of each valid word (an invalid
    sample keeps its bearing), ``rad`` = ``new * to_rad``. Returns the largest
    ``|new - bearing| * word`` (deg x 4 mm); when it is below ``tol`` or ``last``, the corrections
    ``new - a`` go into ``warm_corr[slot]`` (later entries win, as numpy's fancy assignment)."""
    err = 0.0
    for k in range(a.shape[0]):
        x = r[k] * 4000.0
        w = np.uint16(np.rint(x)) if (x >= lo_mm4 and x <= hi_mm4) else np.uint16(0)
        words[k] = w
        b = a[k] + second_level_deg[w] if w > 0 else bearing[k]
        e = abs(b - bearing[k]) * np.float64(w)
        if e > err:
            err = e
        new[k] = b
        rad[k] = b * to_rad
    if last or err < tol:
        for k in range(a.shape[0]):
            warm_corr[slot[k]] = new[k] - a[k]
    return err


@njit(cache=True, nogil=True)
def plan_layout(u, short, rest, k0, freq_centihz, sample_rate_hz, words):  # pragma: no cover - compiled
    """The wire layout of one emulated revolution, the arithmetic of the numpy version element
    by element. Packet sizes: 80 samples where the uniform ``u`` < 0.7, else ``short``, cut so they
    sum to ``rest``, after a one-sample zero packet; the revolution starts at sample index ``k0``.
    Fills the four header words (PH, CT|LSN, FSA, LSA) of each packet in ``words`` (uint16, at
    least ``rest + 1 + 5 (len(u) + 1)``) and returns ``(offs, raw_deg, word0, sample_word,
    head_xor)``: sample offsets of the packets, the first-level raw angle (deg) of each sample,
    the word index of each packet's PH and of each sample, and PH ^ CT|LSN ^ FSA ^ LSA."""
    n_draw = u.shape[0]
    lens = np.empty(n_draw + 1, np.int64)
    lens[0] = 1  # the zero packet
    m = 1
    cum = 0
    for i in range(n_draw):
        size = _MAX_LSN if u[i] < 0.7 else int(short[i])
        if cum + size >= rest:  # the last packet: cut to what is left
            size = rest - cum
            if size > 0:
                lens[m] = size
                m += 1
            break
        cum += size
        if size > 0:
            lens[m] = size
            m += 1
    offs = np.zeros(m + 1, np.int64)
    for j in range(m):
        offs[j + 1] = offs[j] + lens[j]
    n = offs[m]
    period = sample_rate_hz * 100
    raw_deg = np.empty(n)
    word0 = np.empty(m, np.int64)
    sample_word = np.empty(n, np.int64)
    head_xor = np.empty(m, np.uint16)
    for j in range(m):
        k_first = k0 + offs[j]
        k_last = k_first + lens[j] - 1
        q_fsa = ((k_first * freq_centihz) % period) * (360 * 64) // period
        q_lsa = ((k_last * freq_centihz) % period) * (360 * 64) // period
        step = (q_lsa - q_fsa) / 64.0 / max(lens[j] - 1, 1)
        a_fsa = q_fsa / 64.0
        for i in range(lens[j]):
            s = offs[j] + i
            raw_deg[s] = a_fsa + step * i
            sample_word[s] = s + 5 * (j + 1)
        ct = (((freq_centihz // 10) << 1) | 1) if j == 0 else 0  # zero packet: CT bits 7:1 = f in 0.1 Hz
        ctlsn = np.uint16(ct | (lens[j] << 8))
        fsa = np.uint16((q_fsa << 1) | 1)
        lsa = np.uint16((q_lsa << 1) | 1)
        w = offs[j] + 5 * j
        word0[j] = w
        words[w] = 0x55AA
        words[w + 1] = ctlsn
        words[w + 2] = fsa
        words[w + 3] = lsa
        head_xor[j] = np.uint16(0x55AA) ^ ctlsn ^ fsa ^ lsa
    return offs, raw_deg, word0, sample_word, head_xor
