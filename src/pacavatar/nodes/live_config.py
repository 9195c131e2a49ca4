"""Settings of the live runners (``pacavatar robot`` / ``pacavatar operator``), as frozen dataclasses.

A TOML file gives the same settings as the command line, in tables named after the program::

    [link]                       # shared by both programs
    avatar_id = "avatar-1"
    connect = "tls/robot.example.org:7447"
    tls_dir = "/etc/pacavatar/certs"

    [robot]
    base = "create2:/dev/ttyUSB0"
    lidar = "g4:/dev/ttyUSB1"

    [operator]
    mat = "fsr16:/dev/ttyACM0"
    arm_on_start = true

    [operator.session]           # the shared sections, as in a session's config (config.py)
    profile = "essential_tremor"
    calib_neutral_s = 5.0

Both programs embed the sections they share with the lockstep session (``SessionConfig``, and
``drive``/``belt_cfg``/``cognition``/``safety``) instead of redeclaring their fields; the fields
here are what only a live program has. ``session.duration_s`` is not used live: a program runs
for ``duration_s`` (0: until stopped). Precedence: defaults < TOML file < command-line options.
Defaults run both programs on one machine with simulated devices (``sim`` here means the real
drivers over their emulators in memory, the session's ``emulated``).

Bad values are ``ConfigError``s naming the field, found before anything starts: the dataclasses
check what needs no file system (endpoints, avatar id, ports, durations, rates; the embedded
sections check their own fields, the seed and the session's rates among them); ``check_files``
checks what does (the scenario, the patient profile, a saved calibration, where the recording and
the summary go), so a program that starts has left nothing half-written.
"""

from __future__ import annotations

import json
import math
import re
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

from pacavatar.act.assist import AssistConfig
from pacavatar.act.belt import BeltConfig
from pacavatar.act.drive import DriveConfig
from pacavatar.act.safety import SafetyConfig
from pacavatar.act.sensitivity import SensitivityConfig
from pacavatar.bus.zenoh_bus import ZenohBusConfig
from pacavatar.config import (
    ConfigError,
    SessionConfig,
    SystemConfig,
    check_output_dir,
    check_output_path,
    from_dict,
    read_toml_file,
)
from pacavatar.learn.platform import CognitionConfig
from pacavatar.perceive.line import LineDetectorConfig
from pacavatar.perceive.slam.slam import SlamConfig
from pacavatar.perceive.steady import SteadyHoldConfig

__all__ = [
    "MAX_LIVE_DURATION_S",
    "LinkConfig",
    "OperatorLiveConfig",
    "RobotLiveConfig",
    "check_certs_args",
    "check_files",
    "check_live_demo_args",
    "device_spec",
    "load_live_config",
    "parse_device",
    "parse_endpoint",
    "parse_host_port",
    "read_calibration",
    "read_mattress_zero",
    "startup_error",
    "write_mattress_zero",
]

MAX_CERT_DAYS = 3650  # certificates valid ten years at most (`pacavatar certs --days`)
MAX_LIVE_DURATION_S = 7 * 86400.0  # --duration of a live program: a week at most (0 = until stopped)
# Zenoh link protocols an endpoint may name (https://zenoh.io/docs/manual/configuration/)
ENDPOINT_PROTOCOLS = ("tcp", "udp", "tls", "quic", "ws", "unixsock-stream", "serial")
_AVATAR_ID = re.compile(r"[A-Za-z0-9][A-Za-z0-9_.-]{0,63}")
_HOST = re.compile(r"[A-Za-z0-9_.-]+|\[[0-9A-Fa-f:.]+\]")


def _port(text: str, what: str, spec: str, lowest: int = 0) -> int:
    if not text.isdigit() or not lowest <= int(text) <= 65535:
        raise ConfigError(f"{what} = {spec!r}: the port must be a number in {lowest}..65535")
    return int(text)


def parse_endpoint(spec: str, what: str, listen: bool = False) -> tuple[str, str, int]:
    """``"tcp/127.0.0.1:7447"`` -> ``("tcp", "127.0.0.1", 7447)``; ``ConfigError`` naming ``what``.

    Zenoh's own ``?metadata`` / ``#config`` suffixes are allowed and not checked. A listen port
    may be 0 (any free port); a connect port may not.
    """
    proto, sep, rest = spec.partition("/")
    if not sep or proto not in ENDPOINT_PROTOCOLS:
        protocols = ", ".join(ENDPOINT_PROTOCOLS)
        raise ConfigError(f"{what} = {spec!r}: expected PROTOCOL/HOST:PORT with PROTOCOL one of {protocols}")
    addr = re.split(r"[?#]", rest, maxsplit=1)[0]
    if proto in ("unixsock-stream", "serial"):
        if not addr:
            raise ConfigError(f"{what} = {spec!r}: {proto} needs a path")
        return proto, addr, 0
    host, colon, port = addr.rpartition(":")
    if not colon or not _HOST.fullmatch(host):
        raise ConfigError(f"{what} = {spec!r}: expected {proto}/HOST:PORT")
    return proto, host, _port(port, what, spec, lowest=0 if listen else 1)


def parse_host_port(spec: str, what: str, default_host: str = "127.0.0.1") -> tuple[str, int]:
    """``"127.0.0.1:8780"`` (or ``":8780"``) -> ``("127.0.0.1", 8780)``; port 0 = any free port."""
    host, colon, port = spec.rpartition(":")
    if not colon or (host and not _HOST.fullmatch(host)):
        raise ConfigError(f"{what} = {spec!r}: expected HOST:PORT, e.g. 127.0.0.1:8080")
    return host.strip("[]") or default_host, _port(port, what, spec)


def _check_range(value: float, what: str, lo: float, hi: float, lo_open: bool = True) -> None:
    ok = math.isfinite(value) and (lo < value if lo_open else lo <= value) and value <= hi
    if not ok:
        raise ConfigError(f"{what} = {value} is out of range {'(' if lo_open else '['}{lo:g}, {hi:g}]")


def _check_program(section: str, cfg: Any) -> None:
    """The fields both programs have and the session has not (the session checks its own)."""
    if not (math.isfinite(cfg.duration_s) and 0 <= cfg.duration_s <= MAX_LIVE_DURATION_S):
        raise ConfigError(
            f"{section}.duration_s = {cfg.duration_s} must be 0 (run until stopped) "
            f"or up to {MAX_LIVE_DURATION_S:.0f} s (a week)"
        )
    if not 0 <= cfg.foxglove_port <= 65535:
        raise ConfigError(f"{section}.foxglove_port = {cfg.foxglove_port} must be in 0..65535 (0 = off)")
    _check_range(cfg.device_retry_ms, f"{section}.device_retry_ms", 0.0, 600_000.0)


def read_calibration(path: str) -> tuple[Any, Any]:
    """A calibration saved by the operator program: ``(MatCalibration, OperatorCalibration)``."""
    from pacavatar.msgs import OperatorCalibration
    from pacavatar.perceive.pressure import MatCalibration

    try:
        d = json.loads(Path(path).read_text(encoding="utf-8"))
        mat_fields: dict[str, Any] = {k: tuple(v) if isinstance(v, list) else v for k, v in d["mat"].items()}
        mat = MatCalibration(**mat_fields)
        op = OperatorCalibration(**d["operator"])
    except OSError as exc:
        raise ConfigError(f"operator.calibration_file: cannot read {path} ({exc.strerror or exc})") from None
    except UnicodeDecodeError:
        raise ConfigError(f"operator.calibration_file: {path} is not a text (JSON) file") from None
    except (KeyError, TypeError, ValueError, AttributeError) as exc:
        why = f"{type(exc).__name__}: {exc}"
        raise ConfigError(f"operator.calibration_file: {path} is not a saved calibration ({why})") from None
    return mat, op


MATTRESS_ZERO_KIND = "pacavatar.mattress_zero"
MATTRESS_ZERO_VERSION = 1


def write_mattress_zero(path: str | Path, mat: Any) -> None:
    """Save a mattress's empty zero (``MatCalibration``) as JSON, atomically (a temporary file
    renamed over the old one: a crash leaves the old file or the new one, never half of one)."""
    from pacavatar.security import write_private

    d = {
        "kind": MATTRESS_ZERO_KIND,
        "version": MATTRESS_ZERO_VERSION,
        "channels": len(mat.offsets),
        "offsets": [float(v) for v in mat.offsets],
        "gains": [float(v) for v in mat.gains],
        "curve": mat.curve,
        "presence_threshold": float(mat.presence_threshold),
    }
    write_private(path, (json.dumps(d, indent=1) + "\n").encode())


def read_mattress_zero(path: str | Path) -> Any:
    """A mattress zero saved by ``write_mattress_zero`` -> ``MatCalibration``; ``ConfigError`` naming
    ``operator.mattress_zero`` for a file that cannot be read or is not one for this mattress."""
    from pacavatar.msgs import N_FSR
    from pacavatar.perceive.pressure import ADC_MAX, MatCalibration

    what = f"operator.mattress_zero: {path}"
    try:
        d = json.loads(Path(path).read_text(encoding="utf-8"))
    except OSError as exc:
        raise ConfigError(f"{what}: cannot read it ({exc.strerror or exc})") from None
    except UnicodeDecodeError:
        raise ConfigError(f"{what} is not a text (JSON) file") from None
    except ValueError as exc:
        raise ConfigError(f"{what} is not JSON ({exc}); --mattress-zero-redo measures it again") from None

    def bad(why: str) -> ConfigError:
        return ConfigError(f"{what} is not a usable mattress zero ({why}); --mattress-zero-redo measures it again")

    if not isinstance(d, dict) or d.get("kind") != MATTRESS_ZERO_KIND:
        raise bad(f'no "kind": "{MATTRESS_ZERO_KIND}"')
    if d.get("version") != MATTRESS_ZERO_VERSION:
        raise bad(f"version {d.get('version')!r}, this program reads version {MATTRESS_ZERO_VERSION}")
    if d.get("channels") != N_FSR:
        raise bad(f"saved for {d.get('channels')!r} channels, this mattress has {N_FSR}")

    def numbers(name: str, lo: float, hi: float) -> tuple[float, ...]:
        v = d.get(name)
        if not (
            isinstance(v, list)
            and len(v) == N_FSR
            and all(isinstance(x, (int, float)) and not isinstance(x, bool) and lo <= x <= hi for x in v)
        ):
            raise bad(f"{name} must be {N_FSR} numbers in {lo:g}..{hi:g}")
        return tuple(float(x) for x in v)

    offsets = numbers("offsets", 0.0, float(ADC_MAX))
    gains = numbers("gains", 1e-6, 1e6)
    curve, presence = d.get("curve"), d.get("presence_threshold")
    if curve not in ("divider", "linear"):
        raise bad(f"curve {curve!r} must be 'divider' or 'linear'")
    if isinstance(presence, bool) or not isinstance(presence, (int, float)) or not 0 < presence < 1e9:
        raise bad(f"presence_threshold {presence!r} must be a positive number")
    return MatCalibration(offsets=offsets, gains=gains, curve=curve, presence_threshold=float(presence))


def check_files(cfg: Any) -> None:
    """What a live program reads or writes, checked before it starts (``ConfigError``)."""
    from pacavatar.world.patient import ProfileError, load_profile
    from pacavatar.world.scenario import ScenarioError, load_scenario

    section = "robot" if isinstance(cfg, RobotLiveConfig) else "operator"
    try:
        load_scenario(cfg.session.scenario or None)
        if isinstance(cfg, OperatorLiveConfig):
            load_profile(cfg.session.profile)
    except (ScenarioError, ProfileError) as exc:
        raise ConfigError(f"{section}: {exc}") from None
    if isinstance(cfg, OperatorLiveConfig):
        if cfg.calibration_file:
            read_calibration(cfg.calibration_file)
        check_output_path(cfg.save_calibration, "operator.save_calibration")
        if cfg.model_dir:
            check_output_dir(cfg.model_dir, "operator.model_dir")
        elif cfg.model_calibration:
            raise ConfigError("operator.model_calibration needs operator.model_dir (--model DIR)")
        if cfg.mattress_zero and Path(cfg.mattress_zero).is_file() and not cfg.mattress_zero_redo:
            read_mattress_zero(cfg.mattress_zero)
        elif cfg.mattress_zero:
            check_output_path(cfg.mattress_zero, "operator.mattress_zero")
        elif cfg.mattress_zero_redo:
            raise ConfigError("operator.mattress_zero_redo needs operator.mattress_zero (--mattress-zero FILE)")
        if cfg.speech == "on":
            from pacavatar.ui.speech import SpeechUnavailable, make_speaker

            try:
                make_speaker("on").close()
            except SpeechUnavailable as exc:
                raise ConfigError(f"operator.speech = 'on': {exc}") from None
    check_output_path(cfg.record_path, f"{section}.record_path")
    check_output_path(cfg.summary_path, f"{section}.summary_path")


def parse_device(spec: str, kinds: tuple[str, ...], what: str) -> tuple[str, str]:
    """``"create2:/dev/ttyUSB0"`` -> ``("create2", "/dev/ttyUSB0")``; ``"sim"`` -> ``("sim", "")``."""
    kind, _, arg = spec.partition(":")
    if kind not in kinds:
        expected = ", ".join(k + (":..." if k not in ("sim", "none") else "") for k in kinds)
        raise ConfigError(f"{what} = {spec!r}: expected one of {expected}")
    if kind not in ("sim", "none") and not arg:
        raise ConfigError(f"{what} = {spec!r}: {kind} needs a port, e.g. {kind}:/dev/ttyUSB0")
    return kind, arg


@dataclass(frozen=True, slots=True)
class LinkConfig:
    """The Zenoh link and its authentication (``docs/deployment.md``)."""

    avatar_id: str = "avatar"
    listen: str = ""  # comma-separated Zenoh endpoints, e.g. "tcp/0.0.0.0:7447"
    connect: str = ""  # e.g. "tcp/robot.local:7447"
    multicast_scouting: bool = False
    lease_ms: int = 1000
    tls_dir: str = ""  # a folder made by `pacavatar certs`: ca.pem, <role>.pem, <role>.key
    user: str = ""  # Zenoh usrpwd: this program's user name ...
    password_file: str = ""  # ... and a file holding its password (first line)
    credentials_file: str = ""  # "user:password" lines this program accepts from its peers
    insecure: bool = False  # allow a non-loopback link without authentication (warns every minute)
    identity: str = ""  # this program's identity: <identity>.pem/.key in tls_dir ("" = the role)
    peers: str = ""  # comma-separated identities allowed to publish to it ("" = the other role)

    def __post_init__(self) -> None:
        if not _AVATAR_ID.fullmatch(self.avatar_id):
            raise ConfigError(
                f"link.avatar_id = {self.avatar_id!r}: 1-64 letters, digits, '_', '-' or '.', "
                "starting with a letter or digit"
            )
        for e in _endpoints(self.listen):
            parse_endpoint(e, "link.listen", listen=True)
        for e in _endpoints(self.connect):
            parse_endpoint(e, "link.connect")
        if not 100 <= self.lease_ms <= 600_000:
            raise ConfigError(f"link.lease_ms = {self.lease_ms} is out of range 100..600000")

    def bus_config(self, role: str) -> ZenohBusConfig:
        for name in ("password_file", "credentials_file"):
            f = getattr(self, name)
            if f and not Path(f).is_file():
                raise ConfigError(f"link.{name}: {f} is not a file")
        password = ""
        if self.password_file:
            try:
                password = Path(self.password_file).read_text(encoding="utf-8").splitlines()[0].strip()
            except (OSError, IndexError, UnicodeDecodeError) as exc:
                raise ConfigError(
                    f"link.password_file: cannot read a password from {self.password_file}: {exc}"
                ) from None
        tls: dict[str, Any] = {}
        me = self.identity or role
        if self.tls_dir:
            d = Path(self.tls_dir)
            for name in ("ca.pem", f"{me}.pem", f"{me}.key"):
                if not (d / name).is_file():
                    raise ConfigError(f"link.tls_dir: {d / name} is missing (make it with `pacavatar certs`)")
            tls = dict(
                tls_root_ca_path=str(d / "ca.pem"),
                tls_cert_path=str(d / f"{me}.pem"),
                tls_key_path=str(d / f"{me}.key"),
                tls_mutual=True,
            )
        acl, _warnings = self.security(role, bool(password))  # security.py: refuses a link left open
        return ZenohBusConfig(
            avatar_id=self.avatar_id,
            listen=_endpoints(self.listen),
            connect=_endpoints(self.connect),
            multicast_scouting=self.multicast_scouting,
            lease_ms=self.lease_ms,
            user=self.user,
            password=password,
            credentials_path=self.credentials_file,
            access_control=acl,
            **tls,
        )

    def security(self, role: str, has_password: bool) -> tuple[str, list[str]]:
        """The access control JSON and warnings of this link (``security.secure_link``)."""
        from pacavatar.security import secure_link

        return secure_link(
            role,
            self.avatar_id,
            _endpoints(self.listen),
            _endpoints(self.connect),
            tls=bool(self.tls_dir),
            user=self.user,
            has_password=has_password,
            has_credentials=bool(self.credentials_file),
            insecure=self.insecure,
            multicast_scouting=self.multicast_scouting,
            peers=_endpoints(self.peers),
        )


def _endpoints(s: str) -> tuple[str, ...]:
    return tuple(e.strip() for e in s.split(",") if e.strip())


SIM_KIND = {"base": "emulated", "lidar": "emulated", "camera": "sim", "mat": "emulated", "belt": "emulated"}
"""What ``sim`` names on a live program: the real driver over its emulator (camera: simulated)."""


def device_spec(spec: str, what: str) -> str:
    """A live program's device spec as the assembly's registries name it (``sim`` -> ``emulated``)."""
    kind, _, arg = spec.partition(":")
    return SIM_KIND[what] if kind == "sim" else spec


def _robot_session() -> SessionConfig:
    return SessionConfig(run_slam=False, run_cognition=False)


def _operator_session() -> SessionConfig:
    return SessionConfig(calib_script="adaptive")  # a patient alone: phases end on a steady hold or "next"


@dataclass(frozen=True, slots=True)
class RobotLiveConfig:
    """``pacavatar robot``: the robot's mini PC."""

    link: LinkConfig = field(default_factory=LinkConfig)
    base: str = "sim"  # create2:URL | sim
    lidar: str = "sim"  # g4:URL | sim | none
    camera: str = "sim"  # opencv:N | sim | none
    status_rate_hz: float = 10.0
    lidar_read_rate_hz: float = 50.0
    guardian: bool = True  # a create2 base is driven through the guardian process (issue 10)
    device_retry_ms: float = 1000.0  # a device that failed to connect is tried again this often
    record_path: str = ""  # MCAP of everything this program publishes and receives
    summary_path: str = ""  # a JSON summary written at exit
    foxglove_port: int = 0  # > 0: a Foxglove live WebSocket server on this port
    duration_s: float = 0.0  # 0: run until stopped
    # The shared sections: seed, scenario, run_slam, camera_rate_hz, jpeg_quality, control_rate_hz
    # (the safety tick when no command arrives) are the session's fields.
    session: SessionConfig = field(default_factory=_robot_session)
    safety: SafetyConfig = field(default_factory=SafetyConfig)
    slam: SlamConfig = field(default_factory=SlamConfig)
    assist: AssistConfig = field(default_factory=AssistConfig)

    def __post_init__(self) -> None:
        parse_device(self.base, ("create2", "sim"), "robot.base")
        parse_device(self.lidar, ("g4", "sim", "none"), "robot.lidar")
        parse_device(self.camera, ("opencv", "sim", "none"), "robot.camera")
        if not 1.0 <= self.session.control_rate_hz <= 500.0:
            raise ConfigError(f"robot.session.control_rate_hz = {self.session.control_rate_hz} is out of range 1..500")
        _check_program("robot", self)
        for name in ("status_rate_hz", "lidar_read_rate_hz"):
            _check_range(getattr(self, name), f"robot.{name}", 0.0, 1000.0)

    def system_config(self) -> SystemConfig:
        return SystemConfig(session=self.session, safety=self.safety, slam=self.slam, assist=self.assist)


@dataclass(frozen=True, slots=True)
class OperatorLiveConfig:
    """``pacavatar operator``: the operator's PC."""

    link: LinkConfig = field(default_factory=LinkConfig)
    mat: str = "sim"  # fsr16:URL | sim (the simulated patient on an emulated FSR16)
    belt: str = "none"  # vib8:URL | sim | none
    gaze: str = "none"  # sim (the patient's eyes; mat sim) | mouse (display) | websocket:URL | tobii[:ADDRESS] | none
    arm_on_start: bool = False  # arm once the link is up and the calibration is done
    calibration_file: str = ""  # skip the calibration: load one saved with save_calibration
    save_calibration: str = ""  # write the calibration here when it is done
    model_dir: str = ""  # the operator's model folder (nodes/model_store.py): loaded at start, saved at the end
    model_calibration: bool = False  # with model_dir: skip the calibration and use the model's saved one
    mattress_zero: str = ""  # the empty mattress's zero: loaded (no empty phase) if there, else measured and saved
    mattress_zero_redo: bool = False  # measure the zero again (empty phase) and overwrite mattress_zero
    speech: str = "auto"  # speak the calibration prompts with espeak-ng: on | off | auto (if installed)
    ping_rate_hz: float = 10.0  # round-trip / clock-offset probes
    sensitivity: bool = True  # sensitivity control (off: plain equation (1))
    poll_interval_ms: float = 0.5  # how often the serial devices are read
    mat_stale_ms: float = 100.0  # no mattress frame this long while driving: stop and disarm
    device_retry_ms: float = 1000.0  # a device that failed to connect is tried again this often
    http: str = "127.0.0.1:8780"  # the one HTTP server: status, arm/disarm and the display; "" = off
    display: str = ""  # HOST:PORT of that server instead of ``http`` (the display's address); "" = use http
    http_token_file: str = ""  # where the POSTs' per-run token is written (0600); "" = the runtime folder
    operator_name: str = ""  # the name the robot shows for this operator's control lease ("" = identity@host)
    record_path: str = ""
    summary_path: str = ""
    foxglove_port: int = 0
    duration_s: float = 0.0
    # The shared sections: seed, profile, scenario, the calibration's phases, mat_rate_hz,
    # control_rate_hz (commands also follow every mattress frame at once), run_cognition.
    session: SessionConfig = field(default_factory=_operator_session)  # calib_script adaptive
    drive: DriveConfig = field(default_factory=DriveConfig)
    belt_cfg: BeltConfig = field(default_factory=BeltConfig)
    sensitivity_cfg: SensitivityConfig = field(default_factory=SensitivityConfig)
    cognition: CognitionConfig = field(default_factory=CognitionConfig)
    line: LineDetectorConfig = field(default_factory=LineDetectorConfig)
    steady: SteadyHoldConfig = field(default_factory=SteadyHoldConfig)  # the adaptive calibration's holds

    def __post_init__(self) -> None:
        from pacavatar.nodes.devices import check_gaze_spec

        parse_device(self.mat, ("fsr16", "sim"), "operator.mat")
        parse_device(self.belt, ("vib8", "sim", "none"), "operator.belt")
        gaze_kind, _ = check_gaze_spec(self.gaze, "operator.gaze")
        if gaze_kind == "sim" and self.mat != "sim":
            raise ConfigError("operator.gaze = 'sim' needs operator.mat = 'sim' (the simulated patient's eyes)")
        if gaze_kind == "mouse" and not self.display:
            raise ConfigError(
                "operator.gaze = 'mouse' needs operator.display (--display HOST:PORT): its page's pointer is the gaze"
            )
        if self.speech not in ("on", "off", "auto"):
            raise ConfigError(f"operator.speech = {self.speech!r} must be on, off or auto")
        if self.session.run_cognition and self.session.cognition_map != "slam":
            raise ConfigError(
                "operator.session.cognition_map must be 'slam' live: the world's true map is not on the operator's PC"
            )
        _check_program("operator", self)
        if self.http:
            parse_host_port(self.http, "operator.http")
        if self.display:
            parse_host_port(self.display, "operator.display")
        _check_range(self.ping_rate_hz, "operator.ping_rate_hz", 0.0, 1000.0)
        _check_range(self.poll_interval_ms, "operator.poll_interval_ms", 0.0, 1000.0)
        _check_range(self.mat_stale_ms, "operator.mat_stale_ms", 0.0, 60_000.0)

    def system_config(self) -> SystemConfig:
        return SystemConfig(
            session=self.session,
            drive=self.drive,
            belt=self.belt_cfg,
            sensitivity=self.sensitivity_cfg,
            cognition=self.cognition,
            line=self.line,
            steady=self.steady,
        )


def load_live_config(cls: type, path: str | Path | None, overrides: dict[str, Any], section: str) -> Any:
    """``cls`` from defaults, then the TOML file's ``[link]`` and ``[<section>]``, then ``overrides``."""
    data: dict[str, Any] = {}
    if path:
        p = Path(path)
        doc = read_toml_file(p)
        for name in (section, "link"):
            if not isinstance(doc.get(name, {}), dict):
                raise ConfigError(f"{p}: [{name}] must be a table")
        data = dict(doc.get(section, {}))
        if "link" in doc:
            data["link"] = {**doc["link"], **data.get("link", {})}
    for key, v in overrides.items():  # "link.connect" sets the field connect of the table link
        if v is None:
            continue
        *tables, name = key.split(".")
        d = data
        for t in tables:
            d[t] = d = dict(d.get(t, {}))
        d[name] = v
    return from_dict(cls, data, where=section)


def check_certs_args(out: str, days: int, avatar_id: str, hosts: list[str]) -> None:
    """``pacavatar certs`` arguments (``ConfigError``): the folder, the validity, the names."""
    check_output_dir(out, "certs --out")
    if not 1 <= days <= MAX_CERT_DAYS:
        raise ConfigError(f"certs --days = {days} is out of range 1..{MAX_CERT_DAYS} (ten years)")
    LinkConfig(avatar_id=avatar_id)  # the same rule as the programs' --avatar-id
    for h in hosts:
        if not _HOST.fullmatch(h) and not re.fullmatch(r"[0-9A-Fa-f:.]+", h):
            raise ConfigError(f"certs --host = {h!r} is not a host name or an address")


def check_live_demo_args(duration_s: float, seed: int, profile: str, foxglove_port: int, out: str) -> None:
    """``pacavatar demo --live`` arguments (``ConfigError``), before any process starts.

    The demo is a session: its duration, seed and profile are the session's fields, checked there."""
    session = SessionConfig(duration_s=duration_s, seed=seed, profile=profile)
    check_files(OperatorLiveConfig(session=session, foxglove_port=foxglove_port))
    check_output_dir(out, "--out")


def startup_error(exc: BaseException, started: bool) -> str | None:
    """The one line for an exception that stopped a live program while starting, or None (re-raise).

    Bad input is caught before ``run()``; what is left is the environment: a port in use, a
    Zenoh session that cannot open, a file that cannot be written.
    """
    if isinstance(exc, ConfigError):
        return str(exc)
    if started:
        return None
    if isinstance(exc, OSError):
        where = f" ({exc.filename})" if exc.filename else ""
        return f"cannot start: {exc.strerror or exc}{where}"
    if type(exc).__module__.startswith("zenoh") or type(exc).__name__ == "ZError":
        return f"cannot open the Zenoh session: {str(exc).split(' at /')[0]}"
    if isinstance(exc, (RuntimeError, TimeoutError)):
        return f"cannot start: {exc}"
    return None
