"""YDLIDAR G4 decode benchmark: pacavatar's codec side by side with PyLidar3 on the same bytes.

    bench/setup_peers_g4.sh            # once: PyLidar3 into bench/.venvs/pylidar3
    .venv/bin/python bench/bench_g4.py [--seconds 20] [--seed 1]

The stream is recorded from ``G4Emulator`` (seeded): the scan header, then ``--seconds`` of scan
packets at 9 kHz / 7 Hz, with a zero packet per revolution, mixed packet sizes and, on purpose,
three short arcs of wall at 5.4825 m so their samples are 0x55AA (wire bytes ``AA 55``, false
headers inside packets).
Each decoder gets the bytes in reads that split packets:

* pacavatar: ``G4PacketFramer`` (framing only) and ``G4ScanDecoder`` + CCW binning
  (``revolution_to_ranges``, what ``G4Lidar.read`` does), in 6000-byte reads and in the reads a
  10 ms driver loop sees (about 230 bytes), lazy (the driver's default) and eager;
* PyLidar3 (``YdLidarG4.StartScanning``, its own generator): driven in its own venv on a fake
  serial object that serves the same bytes; its ``sleep`` is replaced by a no-op so only parsing
  is timed; it reads 6000-byte chunks itself. Its "packets" are those that reached its
  ``_Calculate`` (checksum passed, CT == 0; it skips zero packets by design).

Throughput is samples decoded per CPU second (best of ``--repeat``), and "x 9 kHz" divides by
the sensor's sample rate. The last line times the lockstep path (emulator encode + driver decode
over ``MemoryPort``, 10 ms reads) per simulated second.
"""

from __future__ import annotations

import argparse
import json
import os
import subprocess
import sys
import tempfile
import time
from pathlib import Path

import numpy as np

from pacavatar.clock import SimClock
from pacavatar.devices.lidar.g4 import G4Config, G4Lidar
from pacavatar.devices.lidar.g4_codec import SCAN_START_HEADER, G4PacketFramer, G4ScanDecoder, revolution_to_ranges
from pacavatar.devices.lidar.g4_emulator import G4Emulator, StaticRoomBody
from pacavatar.devices.transport import MemoryPort

HERE = Path(__file__).resolve().parent
PEER_PYTHON = HERE / ".venvs" / "pylidar3" / "bin" / "python"
SENSOR_RATE_HZ = 9000
FALSE_HEADER_RANGE_M = 0x55AA / 4 / 1000  # 5.4825 m -> sample word 0x55AA


class _BenchBody:
    """A 7 x 6 m room with noise, and three 2-degree arcs of wall curved around the scanner at
    5.4825 m, so every sample there is 0x55AA (a false ``AA 55`` header inside a packet)."""

    ARCS_RAD = ((0.5, 0.535), (2.0, 2.035), (-1.2, -1.165))

    def __init__(self, seed: int) -> None:
        self.room = StaticRoomBody(7.0, 6.0, 2.2, 2.5, heading_rad=0.4, noise_std_m=0.004, seed=seed)

    def measure(self, t_s: float, angles_rad: np.ndarray) -> np.ndarray:
        r = self.room.measure(t_s, angles_rad)
        a = np.asarray(angles_rad)
        for lo, hi in self.ARCS_RAD:
            r = np.where((a >= lo) & (a < hi), FALSE_HEADER_RANGE_M, r)
        return r


def record_stream(seconds: float, seed: int) -> tuple[bytes, G4Emulator]:
    """Header + ``seconds`` of scan, polled every 10 ms (as the lockstep session does)."""
    em = G4Emulator(_BenchBody(seed), seed=seed)
    em.receive(b"\xa5\x60", 0.0)
    parts = [em.poll(0.0)]
    for i in range(1, int(round(seconds * 100)) + 1):
        parts.append(em.poll(i * 0.01))
    return b"".join(parts), em


def chunks_10ms(stream: bytes, seed: int) -> list[bytes]:
    """Reads of a 10 ms driver loop at 230400 baud: ~230 bytes, jittered."""
    rng = np.random.default_rng(seed)
    sizes = rng.integers(150, 311, len(stream) // 150 + 2)
    cuts = np.cumsum(sizes)
    cuts = cuts[cuts < len(stream)]
    return [stream[a:b] for a, b in zip([0, *cuts.tolist()], [*cuts.tolist(), len(stream)])]


def chunks_fixed(stream: bytes, size: int) -> list[bytes]:
    return [stream[i : i + size] for i in range(0, len(stream), size)]


def best_cpu(fn, repeat: int):
    best, out = float("inf"), None
    for _ in range(repeat):
        t0 = time.process_time()
        out = fn()
        best = min(best, time.process_time() - t0)
    return best, out


def run_framer(chunks: list[bytes]):
    f = G4PacketFramer()
    samples = 0
    for c in chunks:
        samples += len(f.feed(c).samples)
    return samples, f.packets_ok


def run_decoder(chunks: list[bytes], lazy: bool):
    dec = G4ScanDecoder(lazy=lazy)
    for c in chunks:
        for rev in dec.feed(c):
            revolution_to_ranges(rev, 720, 0.28, 16.0)
    for rev in dec.flush():
        revolution_to_ranges(rev, 720, 0.28, 16.0)
    return dec.samples_ok, dec.stats()["packets_ok"]


PEER_CODE = r"""
import json, sys, time
from importlib.metadata import version
import PyLidar3

stream = open(sys.argv[1], "rb").read()
repeat = int(sys.argv[2])

class FakeSerial:
    # Serves the recorded bytes; raises EOFError at the end so the endless generator stops.
    def __init__(self, data):
        self.data, self.pos = data, 0
    def read(self, n=1):
        if self.pos >= len(self.data):
            raise EOFError
        out = self.data[self.pos:self.pos + n]
        self.pos += n
        return out
    def write(self, b):
        return len(b)
    def reset_input_buffer(self):
        pass

PyLidar3.sleep = lambda s: None  # StartScanning sleeps 0.5 s after A5 60; time parsing only
counts = {"packets": 0, "samples": 0}
_calc = PyLidar3.YdLidarX4._Calculate
def counting(d):
    r = _calc(d)
    counts["packets"] += 1
    counts["samples"] += len(r)
    return r
PyLidar3.YdLidarX4._Calculate = staticmethod(counting)

best = float("inf")
for _ in range(repeat):
    counts.update(packets=0, samples=0)
    lidar = PyLidar3.YdLidarG4("fake", chunk_size=6000)
    lidar._s = FakeSerial(stream)
    lidar._is_connected = True
    revs = 0
    t0 = time.process_time()
    try:
        for _scan in lidar.StartScanning():
            revs += 1
    except EOFError:
        pass
    best = min(best, time.process_time() - t0)
print(json.dumps({"version": version("PyLidar3"), "cpu_s": best, "yields": revs, **counts}))
"""


def run_peer(stream: bytes, repeat: int) -> dict | None:
    if not PEER_PYTHON.exists():
        return None
    with tempfile.NamedTemporaryFile(suffix=".g4", delete=False) as fh:
        fh.write(stream)
        path = fh.name
    try:
        res = subprocess.run(
            [str(PEER_PYTHON), "-c", PEER_CODE, path, str(repeat)],
            capture_output=True,
            text=True,
            timeout=600,
            check=True,
        )
    finally:
        os.unlink(path)
    return json.loads(res.stdout.strip().splitlines()[-1])


class _TimedBody:
    """Counts the CPU time spent inside the body's ray casting (not ours to optimise here)."""

    def __init__(self, body) -> None:
        self.body, self.cpu_s, self.calls = body, 0.0, 0

    def measure(self, t_s: float, angles_rad: np.ndarray) -> np.ndarray:
        t0 = time.process_time()
        r = self.body.measure(t_s, angles_rad)
        self.cpu_s += time.process_time() - t0
        self.calls += 1
        return r


def lockstep_cost(seconds: float, seed: int) -> tuple[float, float, int, int]:
    """CPU seconds for ``seconds`` of simulated time: emulator + G4Lidar over MemoryPort.
    Returns (total CPU s, of which in the body, scans, body queries)."""
    clock = SimClock()
    body = _TimedBody(_BenchBody(seed))
    em = G4Emulator(body, seed=seed)
    lidar = G4Lidar(MemoryPort(em, clock.now), G4Config(stop_settle_ms=1), clock=clock.now)
    lidar.connect()
    body.cpu_s, body.calls = 0.0, 0
    scans = 0
    n = int(round(seconds * 100))
    t0 = time.process_time()
    for _ in range(n):
        clock.advance(0.01)
        scans += len(lidar.read())
    cpu = time.process_time() - t0
    lidar.disconnect()
    return cpu, body.cpu_s, scans, body.calls


def main(argv: list[str] | None = None) -> None:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--seconds", type=float, default=20.0, help="seconds of scan data (default 20)")
    ap.add_argument("--seed", type=int, default=1)
    ap.add_argument("--repeat", type=int, default=3)
    args = ap.parse_args(argv)

    stream, em = record_stream(args.seconds, args.seed)
    body = stream[len(SCAN_START_HEADER) :]
    ref = G4PacketFramer().feed(body, final=True)
    n_zero = int(np.count_nonzero(ref.ct & 1))
    n_55aa = int(np.count_nonzero(ref.samples == 0x55AA))
    assert len(ref) == em.packets_sent, "reference framing of the recorded stream lost packets"
    total_pk, total_samples = em.packets_sent, em.samples_sent
    ten_ms = chunks_10ms(stream, args.seed)
    c6000 = chunks_fixed(stream, 6000)

    rows = []

    def ours(name: str, reads: str, fn):
        cpu, (samples, packets) = best_cpu(fn, args.repeat)
        rows.append((name, reads, samples / cpu, packets, total_pk))

    ours("pacavatar G4PacketFramer (framing only)", "6000 B", lambda: run_framer(c6000))
    ours("pacavatar G4PacketFramer (framing only)", "10 ms (~230 B)", lambda: run_framer(ten_ms))
    ours("pacavatar G4ScanDecoder + CCW bins", "6000 B", lambda: run_decoder(c6000, lazy=False))
    ours("pacavatar G4ScanDecoder + CCW bins, lazy", "10 ms (~230 B)", lambda: run_decoder(ten_ms, lazy=True))
    ours("pacavatar G4ScanDecoder + CCW bins, eager", "10 ms (~230 B)", lambda: run_decoder(ten_ms, lazy=False))
    peer = run_peer(stream, args.repeat)
    if peer is not None:
        rows.append(
            (
                f"PyLidar3 {peer['version']} YdLidarG4.StartScanning",
                "6000 B",
                peer["samples"] / peer["cpu_s"],
                peer["packets"],
                total_pk,
            )
        )

    print(
        f"G4 decode: {args.seconds:g} s of G4Emulator stream, seed {args.seed}: {len(stream):,} bytes, "
        f"{total_pk:,} packets ({n_zero} zero packets), {total_samples:,} samples, "
        f"{n_55aa:,} samples equal to 0x55AA; sensor rate {SENSOR_RATE_HZ} samples/s"
    )
    print(f"CPU: best of {args.repeat}, time.process_time()\n")
    head = f"{'decoder':<50} {'reads':<16} {'samples/s':>12} {'x 9 kHz':>9} {'packets recovered':>20}"
    print(head)
    print("-" * len(head))
    for name, reads, sps, pk, tot in rows:
        print(f"{name:<50} {reads:<16} {sps:>12,.0f} {sps / SENSOR_RATE_HZ:>9,.0f} {f'{pk:,} / {tot:,}':>20}")
    if peer is None:
        print(f"\nPyLidar3 not installed ({PEER_PYTHON} missing): run bench/setup_peers_g4.sh")
    else:
        non_zero = total_pk - n_zero
        print(
            f"\nPyLidar3 decodes only CT == 0 packets ({non_zero:,} here) and splits reads on AA 55, so a "
            f"0x55AA sample or a read boundary costs the packet."
        )
        peer_sps = rows[-1][2]
        lazy_sps = next(sps for name, reads, sps, _, _ in rows if name.endswith("lazy") and reads.startswith("10 ms"))
        print(f"pacavatar's lazy 10 ms row / PyLidar3 (6000 B reads), same run: {lazy_sps / peer_sps:.1f}x")
    sim_s = min(args.seconds, 20.0)
    cpu, body_cpu, scans, calls = lockstep_cost(sim_s, args.seed)
    ours = cpu - body_cpu
    print(
        f"\nLockstep path (G4Emulator encode + G4Lidar decode over MemoryPort, 10 ms reads, {sim_s:g} s, "
        f"{scans} scans): {cpu / sim_s * 1000:.1f} ms CPU per simulated second, of which "
        f"{body_cpu / sim_s * 1000:.1f} ms in the body's measure() ({calls / (sim_s * 100):.2f} queries per read)\n"
        f"  -> a 180 s session: {cpu / sim_s * 180:.2f} s in all, {ours / sim_s * 180:.2f} s in emulator + driver"
    )


if __name__ == "__main__":
    sys.exit(main())
