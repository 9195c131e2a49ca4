"""G4 emulator: exact answers to every §2 command, scan stream timing and layout, the room body."""

from __future__ import annotations

import math

import numpy as np
import pytest

from pacavatar.devices.lidar import g4_codec as c
from pacavatar.devices.lidar.g4_emulator import G4Emulator, StaticRoomBody


def ask(em: G4Emulator, cmd: int, t_s: float = 0.0) -> bytes:
    em.receive(c.command(cmd), t_s)
    return em.poll(t_s)


@pytest.fixture
def em() -> G4Emulator:
    return G4Emulator(StaticRoomBody(), scan_frequency_hz=7.0)


def test_device_info_and_health_answers(em):
    raw = ask(em, 0x90)
    assert raw[:7] == bytes.fromhex("A55A1400000004") and len(raw) == 27
    info = c.decode_device_info(raw[7:])
    assert info.model == 5
    for cmd in (0x91, 0x92):
        assert ask(em, cmd) == bytes.fromhex("A55A0300000006") + b"\x00\x00\x00"
    em.faults.health_status, em.faults.health_error_code = 2, 0x0102
    assert ask(em, 0x92)[7:] == bytes((2, 0x02, 0x01))


def test_frequency_commands_step_and_clamp(em):
    def freq(raw: bytes) -> float:
        assert raw[:7] == bytes.fromhex("A55A0400000004")
        return c.decode_frequency(raw[7:])

    assert freq(ask(em, 0x0D)) == 7.0
    assert freq(ask(em, 0x0B)) == 8.0
    assert freq(ask(em, 0x09)) == 8.1
    assert freq(ask(em, 0x0A)) == 8.0
    assert freq(ask(em, 0x0C)) == 7.0
    for _ in range(10):
        ask(em, 0x0C)
    assert freq(ask(em, 0x0D)) == 5.0  # §1: 5-12 Hz
    for _ in range(10):
        ask(em, 0x0B)
    assert freq(ask(em, 0x0D)) == 12.0


def test_single_value_answers(em):
    assert ask(em, 0x01) == bytes.fromhex("A55A010000000401")
    assert ask(em, 0x02) == bytes.fromhex("A55A010000000400")
    assert ask(em, 0x05) == bytes.fromhex("A55A010000000400")
    assert ask(em, 0x0F) == bytes.fromhex("A55A010000000400")
    assert ask(em, 0x0E) == bytes.fromhex("A55A010000000401")
    assert ask(em, 0xD1) == bytes.fromhex("A55A010000000402")  # 9 kHz
    assert ask(em, 0xD0) == bytes.fromhex("A55A010000000400")  # cycles to 4 kHz
    assert em.sample_rate_hz == 4000
    for cmd in (0x65, 0x00, 0x40, 0x80):
        assert ask(em, cmd) == b""


def test_start_scan_header_then_packets_at_the_sample_rate():
    em2 = G4Emulator(StaticRoomBody(), sample_rate_hz=9000, scan_frequency_hz=10.0)
    em2.receive(c.command(0x60), 10.0)
    first = em2.poll(10.0)
    assert first.startswith(c.SCAN_START_HEADER)
    dec = c.G4ScanDecoder(lazy=False)
    revs = dec.feed(first[7:])
    for i in range(1, 101):
        revs += dec.feed(em2.poll(10.0 + i * 0.01))
    # 1 s at 9 kHz: samples 0..9000 are taken by t0 + 1 s; sample 9000 is the zero packet that
    # closes the 10th revolution of exactly 900 samples.
    assert dec.samples_ok == em2.samples_sent == 9001
    assert len(revs) == 10
    assert [len(r.distances_mm) for r in revs] == [900] * 10
    assert all(r.scan_frequency_hz == 10.0 for r in revs)
    assert dec.stats()["packets_dropped"] == 0 and dec.stats()["bytes_skipped"] == 0


def test_packet_layout_is_a_zero_packet_then_mixed_sizes_up_to_80(em):
    em.receive(c.command(0x60), 0.0)
    framer = c.G4PacketFramer()
    batch = framer.feed(em.poll(0.0)[7:] + em.poll(0.5))
    zero = np.flatnonzero(batch.ct & 1)
    assert len(zero) == 4  # revolutions start at 0, 1/7, 2/7, 3/7 s
    assert np.all(batch.lsn[zero] == 1)
    assert np.all(batch.ct[zero] == (70 << 1) | 1)  # CT bits 7:1 = 7.0 Hz in 0.1 Hz
    sizes = batch.lsn[batch.ct == 0]
    assert sizes.max() == 80 and len(set(sizes.tolist())) > 3
    # Zero packets sit at the start of a revolution: raw angle just past 0 deg.
    assert np.all((batch.fsa[zero] >> 1) / 64 < 360 * 7 / 9000 + 1e-9)


def test_commands_while_scanning_are_ignored_and_logged(em):
    em.receive(c.command(0x60), 0.0)
    em.poll(0.0)
    em.receive(c.command(0x90), 0.01)
    assert em.commands_while_scanning == [0x90]
    assert c.ANSWER_SYNC not in em.poll(0.01)
    em.receive(c.command(0x65), 0.02)
    assert not em.scanning and em.poll(0.5) == b""


def test_silent_and_unanswered_faults(em):
    em.faults.unanswered = frozenset({0x90})
    assert ask(em, 0x90) == b""
    assert ask(em, 0x0D) != b""
    em.faults.silent = True
    assert ask(em, 0x0D) == b""


def test_drop_packet_fault(em):
    em.faults.drop_packet_every = 3
    em.receive(c.command(0x60), 0.0)
    framer = c.G4PacketFramer()
    framer.feed(em.poll(0.0)[7:] + em.poll(1.0))
    assert framer.packets_ok == em.packets_sent
    assert framer.packets_dropped == 0 and framer.bytes_skipped == 0


@pytest.mark.parametrize(("iterations", "rev_index", "atol_mm"), [(8, 0, 0.5), (2, 5, 1.0)])
def test_samples_land_on_the_bodys_bearing_after_second_level_correction(iterations, rev_index, atol_mm):
    # A cold start needs the full fixed point; the default (at most 2 body queries per group)
    # converges over a few revolutions through the warm start (corners of near walls are slowest).
    body = StaticRoomBody(1.2, 0.9, 0.45, 0.4, heading_rad=0.2)  # near walls: corrections up to ~7 deg
    em = G4Emulator(body, fixed_point_iterations=iterations)
    em.receive(c.command(0x60), 0.0)
    dec = c.G4ScanDecoder(lazy=False)
    revs = dec.feed(em.poll(0.0)[7:])
    for i in range(1, 100):
        revs += dec.feed(em.poll(i * 0.01))
    rev = revs[rev_index]
    truth_mm = body.measure(0.0, -np.radians(rev.angles_deg)) * 1000.0
    np.testing.assert_allclose(rev.distances_mm, truth_mm, atol=atol_mm)  # 0.25 mm quantum + fixed point
    # Without the inversion the error would be several centimetres at these corrections.
    raw = (rev.angles_deg - c.second_level_correction_deg(rev.distances_mm)) % 360
    assert np.max(np.abs(body.measure(0.0, -np.radians(raw)) * 1000.0 - rev.distances_mm)) > 20.0


def test_static_room_body_geometry():
    body = StaticRoomBody(width_m=5.0, depth_m=4.0, x_m=2.0, y_m=1.5, heading_rad=0.0)
    r = body.measure(0.0, np.array([0.0, math.pi / 2, math.pi, -math.pi / 2, math.atan2(2.5, 3.0)]))
    np.testing.assert_allclose(r, [3.0, 2.5, 2.0, 1.5, math.hypot(3.0, 2.5)])
    turned = StaticRoomBody(5.0, 4.0, 2.0, 1.5, heading_rad=math.pi / 2)
    assert turned.measure(0.0, np.array([0.0]))[0] == pytest.approx(2.5)
    with pytest.raises(ValueError):
        StaticRoomBody(5.0, 4.0, 6.0, 1.0)


def test_emulator_rejects_frequency_outside_5_12():
    with pytest.raises(ValueError):
        G4Emulator(StaticRoomBody(), scan_frequency_hz=13.0)
