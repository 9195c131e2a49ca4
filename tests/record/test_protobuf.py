"""record/protobuf.py encodes a scan exactly as the Foxglove SDK's ``LaserScan(...).encode()`` does,
for ordinary values and for the ones the wire format treats apart (zeros and negative zero left
out, NaN and infinities kept, multi-byte varints and lengths, empty and large lists)."""

from __future__ import annotations

import math

import foxglove.messages as fm
import numpy as np
import pytest

from pacavatar.record import protobuf as pb

EDGE = [0.0, -0.0, 1.0, -2.5, 1e-300, 5e-324, 1e300, math.inf, -math.inf, math.nan, 0.1 + 0.2]


def _floats(rng: np.random.Generator, n: int) -> list[float]:
    """Edge values, then random ones (some exact zeros)."""
    out = list(EDGE)
    for _ in range(n):
        v = float(rng.normal(0.0, 10.0 ** rng.integers(-5, 6)))
        out.append(0.0 if rng.random() < 0.1 else v)
    return out


def _stamps(rng: np.random.Generator) -> list[tuple[int, int]]:
    fixed = [(0, 0), (0, 1), (1, 0), (127, 127), (128, 128), (16_383, 16_384), (2**32 - 1, 999_999_999)]
    return fixed + [(int(rng.integers(0, 2**31)), int(rng.integers(0, 10**9))) for _ in range(50)]


def test_timestamps_and_strings_equal_the_sdk() -> None:
    """Multi-byte varints and lengths, zeros left out (the timestamp inside a scan)."""
    rng = np.random.default_rng(1)
    for sec, nsec in _stamps(rng):
        for frame in ("lidar", "", "a" * 200):
            sdk = fm.LaserScan(timestamp=fm.Timestamp(sec=sec, nsec=nsec), frame_id=frame).encode()
            ours = pb.laser_scan(pb.timestamp(sec, nsec), pb.string(2, frame), 0.0, 0.0, np.zeros(0), np.zeros(0))
            assert ours == sdk, (sec, nsec, frame)


def test_angles_equal_the_sdk_for_every_kind_of_double() -> None:
    rng = np.random.default_rng(2)
    xs = _floats(rng, 60)
    for k, start in enumerate(xs):
        end = xs[(k * 7 + 3) % len(xs)]
        sdk = fm.LaserScan(timestamp=fm.Timestamp(sec=1, nsec=2), frame_id="lidar", start_angle=start, end_angle=end)
        ours = pb.laser_scan(pb.timestamp(1, 2), pb.string(2, "lidar"), start, end, np.zeros(0), np.zeros(0))
        assert ours == sdk.encode(), (start, end)


@pytest.mark.parametrize("n", [0, 1, 15, 16, 1000, 20_000])  # lengths of 1 to 3 varint bytes
def test_laser_scan_equals_the_sdk(n: int) -> None:
    rng = np.random.default_rng(n)
    ranges = rng.uniform(0.0, 16.0, n).astype(np.float32)
    if n:
        ranges[rng.random(n) < 0.2] = np.nan
        ranges[rng.random(n) < 0.1] = np.inf
        ranges[0] = 0.0
    for intensities in (None, rng.uniform(0, 255, n)):
        for start, end in ((-math.pi, math.pi), (0.0, 0.0), (-0.0, 1.5)):
            sdk = fm.LaserScan(
                timestamp=fm.Timestamp(sec=3, nsec=250_000_000),
                frame_id="lidar",
                start_angle=start,
                end_angle=end,
                ranges=np.asarray(ranges, dtype=np.float64).tolist(),
                intensities=[] if intensities is None else np.asarray(intensities, dtype=np.float64).tolist(),
            ).encode()
            ours = pb.laser_scan(
                pb.timestamp(3, 250_000_000),
                pb.string(2, "lidar"),
                start,
                end,
                ranges,
                np.zeros(0) if intensities is None else intensities,
            )
            assert ours == sdk


def test_a_negative_timestamp_is_refused_as_by_the_sdk() -> None:
    with pytest.raises(OverflowError):
        fm.Timestamp(sec=-1, nsec=0)
    with pytest.raises(ValueError, match="unsigned"):
        pb.timestamp(-1, 0)
