"""Numba kernel of the G4 scan-packet framer (``g4_codec.G4PacketFramer``), one pass per buffer.

The numpy framer finds every candidate header at once and resolves their acceptance with about
twenty array operations per call; on the few hundred bytes a 10 ms driver read brings, their fixed
cost (microseconds each) is most of the decoding time. This kernel walks the buffer once, left to
right, exactly as §5's reference decoder with the checklist's change does: at ``AA 55`` check LSN
(1..80) and the FSA/LSA check bits, wait for 10 + 2 LSN bytes, verify the XOR; accept and jump
past the packet, or on any failure skip one byte. Same packets, same counters, same bytes kept
for the next call as the numpy version (tests/devices/lidar compare them on corrupted streams).
"""

from __future__ import annotations

import numpy as np
from numba import njit

__all__ = ["fixed_point_step", "frame_packets", "plan_layout", "sample_angles", "warm_start"]

_PH = 0x55AA
_MAX_LSN = 80
_HDR = 10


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
        if buf[i] != 0xAA or buf[i + 1] != 0x55:
            i += 1
            continue
        if i + _HDR > n:  # the header is not all here
            if final:
                rejected += 1
                i += 1
                continue
            consumed = i
            break
        lsn = int(buf[i + 3])
        fsa = np.uint16(buf[i + 4]) | (np.uint16(buf[i + 5]) << np.uint16(8))
        lsa = np.uint16(buf[i + 6]) | (np.uint16(buf[i + 7]) << np.uint16(8))
        if lsn < 1 or lsn > _MAX_LSN or (fsa & lsa & np.uint16(1)) == 0:
            rejected += 1
            i += 1
            continue
        end = i + _HDR + 2 * lsn
        if end > n:
            if final:
                rejected += 1
                i += 1
                continue
            consumed = i
            break
        ctlsn = np.uint16(buf[i + 2]) | (np.uint16(buf[i + 3]) << np.uint16(8))
        cs = np.uint16(buf[i + 8]) | (np.uint16(buf[i + 9]) << np.uint16(8))
        x = np.uint16(_PH) ^ ctlsn ^ fsa ^ lsa
        for k in range(lsn):
            b = i + _HDR + 2 * k
            x ^= np.uint16(buf[b]) | (np.uint16(buf[b + 1]) << np.uint16(8))
        if x != cs:
            dropped += 1
            i += 1
            continue
        pos[m] = i
        ct[m] = buf[i + 2]
        lsn_out[m] = buf[i + 3]
        fsa_out[m] = fsa
        lsa_out[m] = lsa
        m += 1
        for k in range(lsn):
            b = i + _HDR + 2 * k
            samples[ns] = np.uint16(buf[b]) | (np.uint16(buf[b + 1]) << np.uint16(8))
            ns += 1
        i = end
    if consumed < 0:  # no incomplete candidate: all done, but a last AA may start a header
        consumed = n - 1 if (i == n - 1 and buf[n - 1] == 0xAA) else n
    return m, pos, ct, lsn_out, fsa_out, lsa_out, samples, ns, consumed, dropped, rejected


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
        a_fsa = (fsa[j] >> 1) * (1.0 / 64.0)
        diff = (lsa[j] >> 1) * (1.0 / 64.0) - a_fsa
        if diff < 0:
            diff += 360.0
        n_j = np.int64(lsn[j])
        step = diff / max(n_j - 1, 1)
        base = a_fsa - step * offsets[j]
        for n in range(offsets[j], offsets[j + 1]):
            a = step * n
            a += base
            a += second_level_deg[samples[n]]
            if a >= 360.0:
                a -= 360.0
            if a < 0.0:
                a += 360.0
            if a >= 360.0:
                needs_mod = True
            angles[n] = a
            dist[n] = samples[n] * 0.25
    return angles, dist, needs_mod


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
