"""Pressure frame -> calibrated load -> centre of gravity, with the operator's calibration.

The chain, for each FSR16 frame (raw 12-bit counts, ``boards.md`` layout):

1. **Zero offset and gain per channel**: ``load_k = gain_k * force(counts_k - offset_k)``.
   ``offset_k`` is the empty-mattress reading; ``gain_k`` equalises sensors that respond
   differently to the same force.
2. **Force curve**: an FSR in a voltage divider reads ``c = 4095 * F / (F + F_half)``, so
   ``F = F_half * c / (4095 - c)`` linearises it (``curve="divider"``; ``"linear"`` skips it).
3. **Centre of gravity** (the centre of pressure, which is what a seat sensor can see):
   ``c = sum_k load_k * p_k / sum_k load_k`` with ``p_k`` the sensor positions; x to the
   operator's right, y forward, metres, origin at the mattress centre.
4. **The operator's calibration**: neutral posture ``(x0, y0)``, range of motion per direction
   (right, left, forward, back) and a dead zone give the normalised lean ``(nx, ny)`` in -1..1
   that equation (1) is applied to. Normalising by the operator's *own* range is what makes a
   patient with a reduced or asymmetric range of motion reach full speed.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field

import numpy as np

from pacavatar.msgs import (
    N_FSR,
    CenterOfGravity,
    OperatorCalibration,
    PressureFrame,
)  # OperatorCalibration: re-exported

__all__ = [
    "MatGeometry",
    "MatCalibration",
    "OperatorCalibration",
    "CogEstimator",
    "CalibrationRecorder",
    "sensor_positions",
    "counts_to_force",
    "apply_dead_zone",
]

ADC_MAX = 4095
_add_reduce = np.add.reduce  # what ndarray.sum() calls, without its Python-level wrapper
_subtract = np.subtract
_divide = np.divide
_add = np.add
_minimum = np.minimum
_U16 = np.dtype(np.uint16)
_SHAPE = (N_FSR,)


@dataclass(frozen=True, slots=True)
class MatGeometry:
    """Sensor layout: a ``rows x cols`` grid, ``pitch_m`` apart, centred on the origin."""

    rows: int = 4
    cols: int = 4
    pitch_x_m: float = 0.15
    pitch_y_m: float = 0.15


def sensor_positions(geom: MatGeometry = MatGeometry()) -> np.ndarray:
    """(16, 2) positions (x right, y forward) of channel k at row k//cols, column k%cols.

    Row 0 is nearest the display (the operator's front, +y); column 0 on the operator's left (-x).
    """
    k = np.arange(geom.rows * geom.cols)
    row, col = k // geom.cols, k % geom.cols
    x = (col - (geom.cols - 1) / 2.0) * geom.pitch_x_m
    y = ((geom.rows - 1) / 2.0 - row) * geom.pitch_y_m
    return np.asarray(np.stack([x, y], axis=1))


def counts_to_force(c: np.ndarray, curve: str, f_half: float = 1.0) -> np.ndarray:
    """Linearise FSR counts: the inverse of ``c = 4095 F / (F + F_half)`` (or identity)."""
    c = np.clip(np.asarray(c, dtype=np.float64), 0.0, ADC_MAX - 1.0)
    if curve == "linear":
        return c
    if curve == "divider":
        return np.asarray(f_half * c / (ADC_MAX - c))
    raise ValueError(f"unknown force curve {curve!r} (use 'divider' or 'linear')")


@dataclass(frozen=True, slots=True)
class MatCalibration:
    """Per-channel zero offset (counts) and gain, and the force curve."""

    offsets: tuple[float, ...] = (0.0,) * N_FSR
    gains: tuple[float, ...] = (1.0,) * N_FSR
    curve: str = "divider"
    presence_threshold: float = 0.5  # total load (force units) below which nobody is seated

    @staticmethod
    def from_empty(frames: np.ndarray, curve: str = "divider", margin_counts: float = 3.0) -> MatCalibration:
        """Zero offsets from frames of the empty mattress: the mean plus a small noise margin."""
        frames = np.asarray(frames, dtype=np.float64)
        off = frames.mean(axis=0) + margin_counts
        return MatCalibration(offsets=tuple(float(v) for v in off), curve=curve)


def apply_dead_zone(n: float, dz: float) -> float:
    """A continuous dead zone: 0 inside ``|n| <= dz``, then linear up to 1 at ``|n| = 1``."""
    a = abs(n)
    if a <= dz:
        return 0.0
    return math.copysign((a - dz) / (1.0 - dz), n)


class CogEstimator:
    """Turns PressureFrames into CenterOfGravity messages (pure; no I/O)."""

    def __init__(
        self,
        mat: MatCalibration = MatCalibration(),
        operator: OperatorCalibration = OperatorCalibration(),
        geom: MatGeometry = MatGeometry(),
    ) -> None:
        self.geom = geom
        self._pos = sensor_positions(geom)
        self.set_mat_calibration(mat)
        self.operator = operator

    @property
    def operator(self) -> OperatorCalibration:
        """The operator's calibration (frozen: its fields are read once, when it is set)."""
        return self._operator

    @operator.setter
    def operator(self, operator: OperatorCalibration) -> None:
        self._operator = operator
        self._op_k = (
            operator.neutral_x_m,
            operator.neutral_y_m,
            operator.range_right_m,
            operator.range_left_m,
            operator.range_forward_m,
            operator.range_back_m,
            operator.dead_zone,
        )

    def set_mat_calibration(self, mat: MatCalibration) -> None:
        self.mat = mat
        self._off = np.asarray(mat.offsets, dtype=np.float64)
        self._gain = np.asarray(mat.gains, dtype=np.float64)
        self._unit_gain = bool(np.all(self._gain == 1.0))
        self._divider = mat.curve == "divider"
        self._table: np.ndarray | None = None
        self._table_top: int | None = None
        if mat.curve in ("divider", "linear") and self._off.shape == (N_FSR,) and np.all(np.isfinite(self._off)):
            self._build_table()

    def _build_table(self) -> None:
        """The load of every count each channel can report, worked out once by :meth:`_formula_loads`
        (the same operations on the same floats: a count is exactly its float). A count at or above
        ``top`` loads channel k with the saturated value, ``gain_k * force(4094)``, as ``top`` does:
        ``top - offset_k >= 4095`` for every k, so the clip to 4094 decides. (16 x ~4,500 floats
        for offsets of a few hundred counts; uint16 counts above 65535 do not exist.)"""
        top = ADC_MAX + 1 + max(0, math.ceil(float(self._off.max())))
        n = min(top + 1, 1 << 16)  # entries 0..top, or one per uint16
        every = np.broadcast_to(np.arange(n, dtype=np.float64)[:, None], (n, N_FSR))
        table = np.ascontiguousarray(self._formula_loads(every).T)  # (16, n): channel k's row
        self._table = table.reshape(-1)
        self._table_base = np.arange(N_FSR, dtype=np.intp) * n
        self._table_top = top if top < n else None  # None: every uint16 count has its own entry

    def _formula_loads(self, counts: np.ndarray) -> np.ndarray:
        c: np.ndarray = _subtract(counts, self._off)  # the counts go to float64 inside the subtraction (an exact cast)
        np.maximum(c, 0.0, out=c)
        if self._divider:
            np.minimum(c, ADC_MAX - 1.0, out=c)
            _divide(c, ADC_MAX - c, out=c)
        else:
            c = counts_to_force(c, self.mat.curve)  # linear, or an unknown curve's ValueError
        return c if self._unit_gain else self._gain * c

    def loads(self, counts: np.ndarray) -> np.ndarray:
        """Calibrated load per channel (force units, >= 0).

        ``gain * counts_to_force(max(counts - offset, 0))`` with fewer numpy calls (this runs for
        every frame, 100 times a second): the clip to 0..4094 as two in-place bounds, and the
        multiplications by a unit ``f_half`` or gain (exact) left out, so the same bits. The
        FSR16's (16,) uint16 counts are looked up in the table :meth:`_build_table` made of that
        same formula (one index instead of four ufuncs; tests/perceive/test_pressure_fast.py)."""
        table = self._table
        if table is not None and type(counts) is np.ndarray and counts.dtype == _U16 and counts.shape == _SHAPE:
            top = self._table_top
            load: np.ndarray = table[_add(counts if top is None else _minimum(counts, top), self._table_base)]
            return load
        return self._formula_loads(counts)

    def raw_cog(self, counts: np.ndarray) -> tuple[float, float, float]:
        """(x_m, y_m, total_load) before the operator's calibration; x, y are nan when empty."""
        load = self.loads(counts)
        total = float(load.sum())
        if total < self.mat.presence_threshold:
            return float("nan"), float("nan"), total
        xy = load @ self._pos / total
        return float(xy[0]), float(xy[1]), total

    def estimate(self, frame: PressureFrame) -> CenterOfGravity:
        """The frame's centre of gravity, normalised by the operator's calibration.

        ``raw_cog``, ``OperatorCalibration.normalise`` and ``apply_dead_zone`` in one function
        (this runs for every frame, 100 times a second): the same operations on the same floats in
        the same order, so the same bits (tests/perceive/test_pressure_fast.py checks it against
        the three), with fewer calls, the sum's ufunc reduce without ``ndarray.sum``'s wrapper,
        and the division by the total on the two Python floats the product gives."""
        load = self.loads(frame.counts)
        total = float(_add_reduce(load))
        if total >= self.mat.presence_threshold:
            mx, my = (load @ self._pos).tolist()
            x = mx / total
            if math.isfinite(x):
                y = my / total
                x0, y0, r_right, r_left, r_fwd, r_back, dz = self._op_k
                dx = x - x0
                dy = y - y0
                nx = dx / (r_right if dx >= 0 else r_left)
                ny = dy / (r_fwd if dy >= 0 else r_back)
                # min(1.0, max(-1.0, n)) as the builtins decide it (nan -> -1.0), without their calls
                nx = nx if nx > -1.0 else -1.0
                nx = nx if nx < 1.0 else 1.0
                ny = ny if ny > -1.0 else -1.0
                ny = ny if ny < 1.0 else 1.0
                a = abs(nx)
                nx = 0.0 if a <= dz else math.copysign((a - dz) / (1.0 - dz), nx)
                a = abs(ny)
                ny = 0.0 if a <= dz else math.copysign((a - dz) / (1.0 - dz), ny)
                return CenterOfGravity(t_s=frame.t_s, x_m=x, y_m=y, total_load=total, nx=nx, ny=ny, valid=True)
        return CenterOfGravity(t_s=frame.t_s, x_m=0.0, y_m=0.0, total_load=total, valid=False)


@dataclass
class CalibrationRecorder:
    """The per-user calibration step, fed raw centres of gravity phase by phase.

    Phases: ``empty`` (nobody seated: zero offsets), ``neutral`` (sit relaxed: neutral posture and
    sway, which sets the dead zone), then ``forward``, ``back``, ``left``, ``right`` (lean as far as
    comfortable: range of motion per direction, taken as a high percentile of the excursion so a
    single jerk does not set it). ``finish()`` returns the calibrations.
    """

    dead_zone_sway_factor: float = 3.0
    dead_zone_min: float = 0.04
    dead_zone_max: float = 0.25
    range_percentile: float = 90.0
    min_range_m: float = 0.01
    _empty: list[np.ndarray] = field(default_factory=list)
    _phase_xy: dict[str, list[tuple[float, float]]] = field(default_factory=dict)

    def add_empty(self, counts: np.ndarray) -> None:
        self._empty.append(np.asarray(counts, dtype=np.float64))

    def add(self, phase: str, x_m: float, y_m: float) -> None:
        if phase not in ("neutral", "forward", "back", "left", "right"):
            raise ValueError(f"unknown calibration phase {phase!r}")
        if np.isfinite(x_m) and np.isfinite(y_m):
            self._phase_xy.setdefault(phase, []).append((x_m, y_m))

    def mat_calibration(self, curve: str = "divider") -> MatCalibration:
        if not self._empty:
            return MatCalibration(curve=curve)
        return MatCalibration.from_empty(np.stack(self._empty), curve=curve)

    def finish(self) -> OperatorCalibration:
        missing = [p for p in ("neutral", "forward", "back", "left", "right") if len(self._phase_xy.get(p, [])) < 5]
        if missing:
            raise ValueError(f"calibration incomplete: too few valid samples in phase(s) {', '.join(missing)}")
        neutral = np.asarray(self._phase_xy["neutral"])
        x0, y0 = np.median(neutral, axis=0)
        pct = self.range_percentile

        def reach(phase: str, axis: int, sign: float) -> float:
            xy = np.asarray(self._phase_xy[phase])
            d = sign * (xy[:, axis] - (x0 if axis == 0 else y0))
            return max(self.min_range_m, float(np.percentile(d, pct)))

        r_right = reach("right", 0, +1.0)
        r_left = reach("left", 0, -1.0)
        r_fwd = reach("forward", 1, +1.0)
        r_back = reach("back", 1, -1.0)
        # Dead zone: sway while sitting still, in units of the smallest range, times a factor.
        sway = float(np.sqrt(np.mean(np.sum((neutral - (x0, y0)) ** 2, axis=1))))
        dz = self.dead_zone_sway_factor * sway / min(r_right, r_left, r_fwd, r_back)
        dz = min(self.dead_zone_max, max(self.dead_zone_min, dz))
        return OperatorCalibration(
            neutral_x_m=float(x0),
            neutral_y_m=float(y0),
            range_right_m=r_right,
            range_left_m=r_left,
            range_forward_m=r_fwd,
            range_back_m=r_back,
            dead_zone=dz,
        )
