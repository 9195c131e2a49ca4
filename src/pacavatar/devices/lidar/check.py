"""A public conformance check for ``Lidar`` implementations (as Gymnasium's ``check_env``).

Run it on the simulated lidar and on the real driver against its emulator::

    clock = SimClock()
    check_lidar(SimLidar(body, clock.now), clock.advance)
    check_lidar(G4Lidar(MemoryPort(G4Emulator(body), clock.now), clock=clock.now), clock.advance)
    check_lidar(G4Lidar(pty.path), time.sleep, now=time.monotonic)   # emulator on a pty

``advance(dt_s)`` moves time forward (a simulated clock, or ``time.sleep`` for wall time).
It raises :class:`ConformanceError` with a sentence naming the first broken rule.
"""

from __future__ import annotations

import math
from collections.abc import Callable
from dataclasses import dataclass

import numpy as np

from pacavatar.devices._conformance import ConformanceError, check_stats
from pacavatar.devices._conformance import fail as _fail
from pacavatar.devices.lidar.base import Lidar
from pacavatar.msgs import LaserScan

__all__ = ["GAUGES", "ConformanceError", "LidarCheckReport", "check_lidar", "check_scan"]

GAUGES = frozenset({"revolutions_per_s", "points_per_scan"})
"""``stats()`` keys that are readings, not counters: they may go down."""


@dataclass(frozen=True, slots=True)
class LidarCheckReport:
    n_scans: int
    expected_rate_hz: float
    measured_rate_hz: float
    n_bins: int
    finite_fraction: float


def check_scan(scan: LaserScan, i: int = 0) -> None:
    """The field rules every ``LaserScan`` must satisfy (``msgs.LaserScan``, REP 117)."""
    where = f"scan {i}"
    if not isinstance(scan, LaserScan):
        _fail(f"{where}: read() must return LaserScan, got {type(scan).__name__}")
    r = scan.ranges_m
    if not isinstance(r, np.ndarray) or r.ndim != 1 or r.dtype != np.float32:
        _fail(
            f"{where}: ranges_m must be a 1-D float32 array, "
            f"got {getattr(r, 'dtype', type(r))} {getattr(r, 'shape', '')}"
        )
    if len(r) < 4:
        _fail(f"{where}: only {len(r)} ranges")
    if len(scan.angles_rad) != len(r):
        _fail(f"{where}: {len(scan.angles_rad)} angles for {len(r)} ranges")
    if not (math.isfinite(scan.angle_increment_rad) and scan.angle_increment_rad > 0):
        _fail(f"{where}: angle_increment_rad must be > 0 (counter-clockwise), got {scan.angle_increment_rad}")
    if not (math.isfinite(scan.angle_min_rad) and -2 * math.pi <= scan.angle_min_rad <= 2 * math.pi):
        _fail(f"{where}: angle_min_rad {scan.angle_min_rad} is not a bearing")
    if len(r) * scan.angle_increment_rad > 2 * math.pi + 1e-6:
        _fail(f"{where}: {len(r)} bins of {scan.angle_increment_rad} rad span more than one turn")
    if not (0 <= scan.range_min_m < scan.range_max_m and math.isfinite(scan.range_max_m)):
        _fail(f"{where}: range limits {scan.range_min_m}..{scan.range_max_m} m are not valid")
    if not (math.isfinite(scan.scan_time_s) and scan.scan_time_s > 0):
        _fail(f"{where}: scan_time_s must be > 0, got {scan.scan_time_s}")
    if not math.isfinite(scan.t_s):
        _fail(f"{where}: t_s must be finite")
    fin = r[np.isfinite(r)]
    if len(fin) and (fin.min() < scan.range_min_m - 1e-6 or fin.max() > scan.range_max_m + 1e-6):
        _fail(
            f"{where}: finite ranges {fin.min():.3f}..{fin.max():.3f} m outside "
            f"[{scan.range_min_m}, {scan.range_max_m}] (REP 117: use -inf / +inf / nan)"
        )


def check_lidar(
    lidar: Lidar,
    advance: Callable[[float], None],
    *,
    duration_s: float = 2.0,
    step_s: float = 0.01,
    expected_rate_hz: float | None = None,
    min_finite_fraction: float = 0.1,
    now: Callable[[], float] | None = None,
) -> LidarCheckReport:
    """Connect, read for ``duration_s`` (in steps of ``step_s``), check rate, fields, stats and
    disconnect. ``expected_rate_hz`` defaults to ``lidar.config.scan_frequency_hz``. ``now``
    (e.g. ``time.monotonic`` when ``advance`` is ``time.sleep``) measures the time that really
    passed; without it the check assumes ``advance`` moved time by exactly ``step_s``."""
    if expected_rate_hz is None:
        expected_rate_hz = float(getattr(getattr(lidar, "config", None), "scan_frequency_hz", 0.0))
        if expected_rate_hz <= 0:
            _fail("pass expected_rate_hz: the lidar has no config.scan_frequency_hz")
    lidar.connect()
    lidar.connect()  # connecting twice must be harmless
    stats0 = lidar.stats()
    t_begin = now() if now is not None else 0.0
    scans: list[LaserScan] = []
    n_steps = int(round(duration_s / step_s))
    for _ in range(n_steps):
        advance(step_s)
        got = lidar.read()
        if not isinstance(got, list):
            _fail(f"read() must return a list, got {type(got).__name__}")
        scans += got
    stats1 = lidar.stats()
    elapsed_s = now() - t_begin if now is not None else n_steps * step_s

    expected_n = elapsed_s * expected_rate_hz
    tol = max(2.0, 0.15 * expected_n)
    if abs(len(scans) - expected_n) > tol:
        _fail(f"{len(scans)} scans in {elapsed_s:.3f} s, expected about {expected_n:.1f} at {expected_rate_hz} Hz")
    for i, s in enumerate(scans):
        check_scan(s, i)
    t = np.array([s.t_s for s in scans])
    if len(t) > 1 and not np.all(np.diff(t) > 0):
        _fail(f"t_s must increase strictly from scan to scan, got {t.tolist()}")
    measured = 0.0
    if len(t) > 2:
        # Mean spacing of the stamps: robust to the jitter of when each read happened.
        measured = (len(t) - 1) / float(t[-1] - t[0])
        if abs(measured - expected_rate_hz) > 0.1 * expected_rate_hz:
            _fail(f"scan stamps are {measured:.2f} Hz apart on average, expected {expected_rate_hz} Hz")
    n_bins = len(scans[0].ranges_m) if scans else 0
    if scans and any(len(s.ranges_m) != n_bins for s in scans):
        _fail("the number of bins changed between scans")
    finite = float(np.mean([np.isfinite(s.ranges_m).mean() for s in scans])) if scans else 0.0
    if finite < min_finite_fraction:
        _fail(f"only {finite:.0%} of ranges are finite (expected >= {min_finite_fraction:.0%})")

    check_stats(stats0, stats1, GAUGES)
    if not any(stats1[k] > stats0.get(k, 0) for k in stats1 if k not in GAUGES):
        _fail(f"no stats() counter grew while {len(scans)} scans arrived: {stats1}")

    lidar.disconnect()
    lidar.disconnect()  # idempotent
    after = lidar.read()
    if not isinstance(after, list):
        _fail("read() after disconnect must return a list")
    return LidarCheckReport(
        n_scans=len(scans),
        expected_rate_hz=expected_rate_hz,
        measured_rate_hz=measured,
        n_bins=n_bins,
        finite_fraction=finite,
    )
