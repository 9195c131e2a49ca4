"""Configuration as data: frozen dataclasses with units in their field names.

``SystemConfig()`` with no arguments is the full one-machine simulation. A TOML file overrides any
field by section (``[drive] alpha_pwm = 80``); an unknown section or field, a wrong type or a bad
value is a ``ConfigError`` whose one-line message names the field. The effective config is written
into every recording (``to_dict`` / ``to_toml``).
"""

from __future__ import annotations

import math
import os
import tomllib
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

from pacavatar.act.assist import AssistConfig
from pacavatar.act.belt import BeltConfig
from pacavatar.act.drive import DriveConfig
from pacavatar.act.safety import SafetyConfig
from pacavatar.act.sensitivity import SensitivityConfig
from pacavatar.dataconf import ConfigError, from_dict, to_dict
from pacavatar.learn.platform import CognitionConfig
from pacavatar.perceive.line import LineDetectorConfig
from pacavatar.perceive.slam.slam import SlamConfig
from pacavatar.perceive.steady import SteadyHoldConfig

__all__ = [
    "ConfigError",
    "MAX_SESSION_S",
    "MAX_SEED",
    "SessionConfig",
    "SystemConfig",
    "check_output_dir",
    "check_output_path",
    "load_config",
    "from_dict",
    "to_dict",
    "to_toml",
]

MAX_SESSION_S = 3600.0  # a simulated session is at most an hour (the paper's sessions are 3 minutes)
MAX_SEED = 2**63 - 1  # seeds are written into config.toml, whose integers are 64-bit


@dataclass(frozen=True, slots=True)
class SessionConfig:
    duration_s: float = 200.0  # the two-round calibration (30 s), then a whole lap of the default course (~150 s)
    seed: int = 0
    # which session of the same person this is; 0 = the first. The seed draws who the person is
    # (parameters, mattress); session k > 0 draws new noise of the moment (world/seeds.py)
    repeat: int = 0
    profile: str = "healthy"
    scenario: str = ""  # a TOML file; empty = the packaged default course
    mat_rate_hz: float = 100.0
    control_rate_hz: float = 50.0
    camera_rate_hz: float = 15.0
    pose_rate_hz: float = 50.0
    devices: str = "emulated"  # "emulated": real drivers over byte-exact emulators; "sim": direct
    record_camera: bool = True
    # the lockstep session makes each camera frame on a worker thread (the second core) and hands it
    # out one frame period after its capture time (devices/camera/pipelined.py); False: inline, no latency
    camera_pipeline: bool = True
    # the threads the lockstep session computes on: 2 = the pipelined camera's worker makes the frames
    # meanwhile; 1 = each frame is made on the session's thread at the slot it is handed out (one core:
    # an experiment whose workers fill the CPUs). The same frames, the same results, either way
    threads: int = 2
    gaze: str = "sim"  # the eye tracker watching the display: "sim" (the simulated patient) or "none"
    run_slam: bool = True  # SLAM on the lidar stream, on the robot side
    run_cognition: bool = True  # the cognitive platform on the operator side
    cognition_map: str = "slam"  # the perceptual GNG learns the SLAM map ("slam") or the true map ("world")
    jpeg_quality: int = 80
    # The calibration the operator goes through before driving (seconds per phase).
    calib_empty_s: float = 1.0
    calib_neutral_s: float = 4.0
    calib_lean_s: float = 2.5
    calib_settle_fraction: float = 0.45  # the first part of each lean phase is movement, not reach
    # each lean (forward, back, left, right) is held this many times, in rounds of the four, each
    # round after the first preceded by neutral again (calib_neutral_s): the range of motion
    # averages the holds, so the slow postural sway of one hold weighs less
    calib_lean_holds: int = 2
    # "timed": each phase lasts its time above (the paper's script; a seed's recording stays the
    # same); "adaptive": a posture phase ends once held steady (SystemConfig.steady) or on "next",
    # at the latest after calib_timeout_s (the live operator's default)
    calib_script: str = "timed"
    calib_timeout_s: float = 20.0

    def __post_init__(self) -> None:
        if not 0 < self.duration_s <= MAX_SESSION_S:
            raise ConfigError(
                f"session.duration_s = {self.duration_s:g} must be > 0 and at most {MAX_SESSION_S:.0f} s (an hour)"
            )
        for name in ("mat_rate_hz", "control_rate_hz", "camera_rate_hz", "pose_rate_hz"):
            v = getattr(self, name)
            if not 0 < v <= 1000:
                raise ConfigError(f"session.{name} = {v} is out of range (0, 1000]")
        if not 10 <= self.mat_rate_hz <= 200:
            raise ConfigError(f"session.mat_rate_hz = {self.mat_rate_hz} is out of range 10..200 (FSR16 board)")
        if self.cognition_map not in ("slam", "world"):
            raise ConfigError(f"session.cognition_map = {self.cognition_map!r} must be 'slam' or 'world'")
        if self.cognition_map == "slam" and self.run_cognition and not self.run_slam:
            raise ConfigError("session.cognition_map = 'slam' needs session.run_slam = true")
        if self.gaze not in ("sim", "none"):
            raise ConfigError(f"session.gaze = {self.gaze!r} must be 'sim' or 'none'")
        if isinstance(self.threads, bool) or self.threads not in (1, 2):
            raise ConfigError(f"session.threads = {self.threads!r} must be 1 or 2")
        if self.devices not in ("emulated", "sim"):
            raise ConfigError(f"session.devices = {self.devices!r} must be 'emulated' or 'sim'")
        if not 1 <= self.jpeg_quality <= 100:
            raise ConfigError(f"session.jpeg_quality = {self.jpeg_quality} is out of range 1..100")
        if not 0 <= self.seed <= MAX_SEED:
            raise ConfigError(f"session.seed = {self.seed} must be in 0..2**63-1")
        if not 0 <= self.repeat <= MAX_SEED:
            raise ConfigError(f"session.repeat = {self.repeat} must be in 0..2**63-1 (0 = the person's first session)")
        for name in ("calib_empty_s", "calib_neutral_s", "calib_lean_s"):
            v = getattr(self, name)
            if not 0 < v <= 600:
                raise ConfigError(f"session.{name} = {v} is out of range (0, 600]")
        if isinstance(self.calib_lean_holds, bool) or self.calib_lean_holds not in range(1, 6):
            raise ConfigError(f"session.calib_lean_holds = {self.calib_lean_holds!r} must be an integer in 1..5")
        if not 0 <= self.calib_settle_fraction <= 0.95:
            raise ConfigError(f"session.calib_settle_fraction = {self.calib_settle_fraction} is out of range [0, 0.95]")
        if self.calib_script not in ("timed", "adaptive"):
            raise ConfigError(f"session.calib_script = {self.calib_script!r} must be 'timed' or 'adaptive'")
        if not (math.isfinite(self.calib_timeout_s) and 1.0 <= self.calib_timeout_s <= 600.0):
            raise ConfigError(f"session.calib_timeout_s = {self.calib_timeout_s} is out of range [1, 600]")

    @property
    def calibration_s(self) -> float:
        """From the start until driving: the timed calibration script (``CalibrationScript``)."""
        holds = self.calib_lean_holds
        return self.calib_empty_s + holds * (self.calib_neutral_s + 4 * self.calib_lean_s) + 1.0


@dataclass(frozen=True, slots=True)
class SystemConfig:
    session: SessionConfig = field(default_factory=SessionConfig)
    drive: DriveConfig = field(default_factory=DriveConfig)
    belt: BeltConfig = field(default_factory=BeltConfig)
    safety: SafetyConfig = field(default_factory=SafetyConfig)
    assist: AssistConfig = field(default_factory=AssistConfig)  # the robot's obstacle assistance
    line: LineDetectorConfig = field(default_factory=LineDetectorConfig)
    sensitivity: SensitivityConfig = field(default_factory=SensitivityConfig)
    cognition: CognitionConfig = field(default_factory=CognitionConfig)
    slam: SlamConfig = field(default_factory=SlamConfig)
    steady: SteadyHoldConfig = field(default_factory=SteadyHoldConfig)  # the adaptive calibration's holds


def to_toml(obj: Any) -> str:
    """A TOML text of a config (tables per nested dataclass) that ``load_config`` reads back."""
    d = to_dict(obj)
    lines: list[str] = []

    def val(v: Any) -> str:
        if isinstance(v, bool):
            return "true" if v else "false"
        if isinstance(v, str):
            return '"' + v.replace("\\", "\\\\").replace('"', '\\"') + '"'
        if isinstance(v, float):
            return repr(v) if math.isfinite(v) else ("inf" if v > 0 else "-inf") if not math.isnan(v) else "nan"
        if isinstance(v, list):
            return "[" + ", ".join(val(x) for x in v) + "]"
        return str(v)

    def table(prefix: str, tbl: dict) -> None:
        scalars = {k: v for k, v in tbl.items() if not isinstance(v, dict)}
        if prefix:
            lines.append(f"[{prefix}]")
        for k, v in scalars.items():
            # TOML has no null: an unset optional field is written as a comment and reads back unset
            lines.append(f"# {k} = (unset)" if v is None else f"{k} = {val(v)}")
        if prefix or scalars:
            lines.append("")
        for k, v in tbl.items():
            if isinstance(v, dict):
                table(f"{prefix}.{k}" if prefix else k, v)

    table("", d)
    return "\n".join(lines)


def read_toml_file(path: str | Path) -> dict[str, Any]:
    """A config file's TOML document; ``ConfigError`` in one line for a file that cannot be read,
    is not text or is not TOML."""
    p = Path(path)
    try:
        return tomllib.loads(p.read_text(encoding="utf-8"))
    except OSError as exc:
        raise ConfigError(f"{p}: cannot read config ({exc.strerror or exc})") from None
    except UnicodeDecodeError:
        raise ConfigError(f"{p}: not a text (TOML) file") from None
    except tomllib.TOMLDecodeError as exc:
        raise ConfigError(f"{p}: not valid TOML ({exc})") from None


def load_config(path: str | Path | None = None, overrides: dict | None = None) -> SystemConfig:
    """``SystemConfig`` from an optional TOML file, then ``overrides`` (nested dict) on top."""
    data: dict = {}
    if path is not None:
        data = read_toml_file(path)
    if overrides:
        for sect, vals in overrides.items():
            if not isinstance(data.setdefault(sect, {}), dict):
                raise ConfigError(f"{sect} must be a table, got {data[sect]!r}")
            data[sect].update(vals)
    return from_dict(SystemConfig, data)


def _writable_ancestor(p: Path, what: str) -> None:
    parent = p
    while not parent.exists() and parent != parent.parent:
        parent = parent.parent
    if not parent.is_dir():
        raise ConfigError(f"{what}: cannot write {p}: {parent} is not a folder")
    if not os.access(parent, os.W_OK | os.X_OK):
        raise ConfigError(f"{what}: cannot write {p}: {parent} is not writable")
    import tempfile

    try:  # the permission bits do not tell everything (root, read-only mounts, /proc): try it
        with tempfile.TemporaryFile(dir=parent):
            pass
    except OSError as exc:
        raise ConfigError(f"{what}: cannot write {p}: {parent}: {exc.strerror or exc}") from None


def check_output_path(path: str | Path, what: str) -> None:
    """A file a program will write: not a folder, its folder exists or can be made (``ConfigError``)."""
    if not path:
        return
    p = Path(path)
    if p.is_dir():
        raise ConfigError(f"{what}: {p} is a folder; give a file name")
    _writable_ancestor(p.parent, what)


def check_output_dir(path: str | Path, what: str) -> None:
    """A folder a program will write into: not a file, and it exists or can be made (``ConfigError``)."""
    p = Path(path)
    if p.exists() and not p.is_dir():
        raise ConfigError(f"{what}: {p} exists and is not a folder")
    _writable_ancestor(p, what)
