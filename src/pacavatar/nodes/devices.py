"""Building devices from ``kind:URL`` specs, through explicit registries.

One registry per device kind; every entry is a factory ``(ctx, arg) -> device`` where ``ctx`` is a
:class:`DeviceContext` (the clock, the configuration, and the simulated world or patient that
stand behind a simulated device) and ``arg`` the part of the spec after the colon
(``"create2:/dev/ttyUSB0"`` -> ``arg = "/dev/ttyUSB0"``). The kinds:

* ``emulated``: the *real* drivers (Create 2, G4, FSR16, VIB8) talk their exact byte protocols to
  emulators driven by the simulated world, over in-memory ports on the session's clock, so every
  simulated session also exercises the code that drives hardware;
* ``sim``: simulated devices that skip the bytes (faster; used to isolate a fault);
* ``create2``, ``g4``, ``opencv``, ``fsr16``, ``vib8``: the real drivers on a device path or any
  pyserial URL (a camera index for OpenCV); ``create2`` through the base guardian process when
  ``DeviceContext.guardian`` (the live robot's default);
* ``none`` (belt only): a belt nobody wears, a sink that keeps the operator node's interface.

The camera has no byte protocol: it is the simulated camera in simulation.

The eye tracker watching the display (``GAZES``, the lockstep session's and the live operator's
``gaze`` spec, checked by :func:`check_gaze_spec`): ``sim`` (the simulated patient's eyes, which
follow the line on the display: needs ``DeviceContext.person``), ``mouse`` (the pointer on the
display page, fed by the display hub's ``on_gaze``), ``websocket:ws://HOST:PORT`` (a Tobii Stream
Engine bridge), ``tobii`` or ``tobii:ADDRESS`` (the Tobii Pro SDK; ADDRESS such as
``tet-tcp://10.0.0.2`` picks one tracker, none the first found); ``none`` builds no source.
"""

from __future__ import annotations

from dataclasses import dataclass, field
from typing import Any

from pacavatar.clock import SimClock
from pacavatar.config import ConfigError, SystemConfig
from pacavatar.devices.belt.base import Belt
from pacavatar.devices.camera.base import Camera
from pacavatar.devices.gaze.base import GazeSource
from pacavatar.devices.lidar.base import Lidar
from pacavatar.devices.mobile_base.base import MobileBase
from pacavatar.devices.pressure_mat.base import PressureMat
from pacavatar.devices.transport import MemoryPort
from pacavatar.registry import Registry, UnknownTypeError

__all__ = [
    "BASES",
    "BELTS",
    "CAMERAS",
    "GAZES",
    "GAZE_KINDS",
    "LIDARS",
    "MATS",
    "DeviceContext",
    "check_gaze_spec",
    "create",
    "create_gaze",
    "parse_spec",
]

BASES: Registry[MobileBase] = Registry("base")
LIDARS: Registry[Lidar] = Registry("lidar")
MATS: Registry[PressureMat] = Registry("mattress")
BELTS: Registry[Belt] = Registry("belt")
CAMERAS: Registry[Camera] = Registry("camera")
GAZES: Registry[GazeSource] = Registry("gaze")

GAZE_KINDS = ("sim", "mouse", "websocket", "tobii", "none")

NEEDS_ARG = ("create2", "g4", "opencv", "fsr16", "vib8")


@dataclass
class DeviceContext:
    """What a device factory may need: the clock, the config, the world or patient behind it."""

    clock: SimClock
    config: SystemConfig
    world: Any = None  # world.World: behind the simulated base, lidar and camera
    patient: Any = None  # world.patient.Patient: behind the simulated mattress
    ports: dict[str, MemoryPort] = field(default_factory=dict)  # the in-memory ports, by device
    belt_state: Any = None  # the belt's motors (emulator or sim belt): intensities(t_s)
    guardian: bool = False  # a real create2 base is driven through the guardian process (issue 10)
    person: Any = None  # assembly.PersonAtDisplay: whose eyes the simulated eye tracker follows

    def need(self, what: str) -> Any:
        v = {"world": self.world, "person": self.person}.get(what, self.patient)
        if v is None:
            raise ConfigError(f"a simulated device needs the simulated {what}")
        return v


def parse_spec(spec: str) -> tuple[str, str]:
    """``"create2:/dev/ttyUSB0"`` -> ``("create2", "/dev/ttyUSB0")``; ``"sim"`` -> ``("sim", "")``."""
    kind, _, arg = spec.partition(":")
    return kind, arg


def _noise_seed(ctx: DeviceContext) -> int:
    """The seed of an emulated device's noise: the session's seed, new for a repeated session."""
    from pacavatar.world.seeds import noise_seed

    sc = ctx.config.session
    return noise_seed(sc.seed, sc.repeat)


def create(registry: Registry[Any], spec: str, ctx: DeviceContext, what: str) -> Any:
    """The device a spec names; a bad spec is a ``ConfigError`` naming ``what``."""
    kind, arg = parse_spec(spec)
    if kind in NEEDS_ARG and not arg:
        raise ConfigError(f"{what} = {spec!r}: {kind} needs a port, e.g. {kind}:/dev/ttyUSB0")
    try:
        return registry.create(kind, ctx, arg)
    except UnknownTypeError as exc:
        raise ConfigError(f"{what} = {spec!r}: {exc}") from None


# -- mobile base ---------------------------------------------------------------------------------
@BASES.register("sim")
def _base_sim(ctx: DeviceContext, arg: str) -> MobileBase:
    from pacavatar.devices.mobile_base.sim import SimMobileBase

    return SimMobileBase(ctx.need("world").body, ctx.clock.now)


@BASES.register("emulated")
def _base_emulated(ctx: DeviceContext, arg: str) -> MobileBase:
    from pacavatar.devices.mobile_base.create2 import Create2Base
    from pacavatar.devices.mobile_base.create2_emulator import Create2Emulator

    port = ctx.ports["base"] = MemoryPort(Create2Emulator(ctx.need("world").body), ctx.clock.now)
    return Create2Base(port, clock=ctx.clock.now)


@BASES.register("create2")
def _base_create2(ctx: DeviceContext, arg: str) -> MobileBase:
    """The real Create 2; with ``ctx.guardian`` a guardian process owns its port and stops the
    wheels on its own when the robot program stalls or dies (``devices/mobile_base/guarded.py``)."""
    if ctx.guardian:
        from pacavatar.devices.mobile_base.guarded import GuardedBase

        return GuardedBase(arg, clock=ctx.clock.now)
    from pacavatar.devices.mobile_base.create2 import Create2Base

    return Create2Base(arg, clock=ctx.clock.now)


# -- lidar ---------------------------------------------------------------------------------------
@LIDARS.register("sim")
def _lidar_sim(ctx: DeviceContext, arg: str) -> Lidar:
    from pacavatar.devices.lidar.sim import SimLidar, SimLidarConfig

    world = ctx.need("world")
    ls = world.scenario.lidar
    cfg = SimLidarConfig(scan_frequency_hz=ls.scan_frequency_hz, range_min_m=ls.range_min_m, range_max_m=ls.range_max_m)
    return SimLidar(world.lidar_body, ctx.clock.now, cfg)


@LIDARS.register("emulated")
def _lidar_emulated(ctx: DeviceContext, arg: str) -> Lidar:
    from pacavatar.devices.lidar.g4 import G4Config, G4Lidar
    from pacavatar.devices.lidar.g4_emulator import G4Emulator

    world = ctx.need("world")
    ls = world.scenario.lidar
    emu = G4Emulator(
        world.lidar_body,
        sample_rate_hz=int(ls.sample_rate_hz),
        scan_frequency_hz=ls.scan_frequency_hz,
        seed=_noise_seed(ctx),
    )
    port = ctx.ports["lidar"] = MemoryPort(emu, ctx.clock.now)
    cfg = G4Config(scan_frequency_hz=ls.scan_frequency_hz, range_min_m=ls.range_min_m, range_max_m=ls.range_max_m)
    return G4Lidar(port, cfg, clock=ctx.clock.now)


@LIDARS.register("g4")
def _lidar_g4(ctx: DeviceContext, arg: str) -> Lidar:
    from pacavatar.devices.lidar.g4 import G4Lidar

    return G4Lidar(arg, clock=ctx.clock.now)


# -- camera --------------------------------------------------------------------------------------
@CAMERAS.register("sim")
def _camera_sim(ctx: DeviceContext, arg: str) -> Camera:
    from pacavatar.devices.camera.sim import SimCamera, SimCameraConfig

    s = ctx.config.session
    world = ctx.need("world")
    return SimCamera(
        world.render_camera,
        ctx.clock,
        SimCameraConfig(rate_hz=s.camera_rate_hz, jpeg_quality=s.jpeg_quality),
        prepare=world.prepare_camera,
    )


@CAMERAS.register("opencv")
def _camera_opencv(ctx: DeviceContext, arg: str) -> Camera:
    from pacavatar.devices.camera.opencv import OpenCVCamera, OpenCVCameraConfig

    s = ctx.config.session
    dev: int | str = int(arg) if arg.isdigit() else arg
    return OpenCVCamera(
        OpenCVCameraConfig(device=dev, fps=s.camera_rate_hz, jpeg_quality=s.jpeg_quality), clock=ctx.clock
    )


# -- mattress ------------------------------------------------------------------------------------
@MATS.register("sim")
def _mat_sim(ctx: DeviceContext, arg: str) -> PressureMat:
    from pacavatar.devices.pressure_mat.sim import SimPressureMat

    return SimPressureMat(ctx.need("patient"), ctx.clock, rate_hz=int(ctx.config.session.mat_rate_hz))


@MATS.register("emulated")
def _mat_emulated(ctx: DeviceContext, arg: str) -> PressureMat:
    from pacavatar.devices.pressure_mat.fsr16 import FSR16Config, FSR16Mat
    from pacavatar.devices.pressure_mat.fsr16_emulator import FSR16Emulator

    port = ctx.ports["mat"] = MemoryPort(FSR16Emulator(ctx.need("patient")), ctx.clock.now)
    return FSR16Mat(port, FSR16Config(rate_hz=int(ctx.config.session.mat_rate_hz)), clock=ctx.clock)


@MATS.register("fsr16")
def _mat_fsr16(ctx: DeviceContext, arg: str) -> PressureMat:
    from pacavatar.devices.pressure_mat.fsr16 import FSR16Config, FSR16Mat

    return FSR16Mat(arg, FSR16Config(rate_hz=int(ctx.config.session.mat_rate_hz)), clock=ctx.clock)


# -- belt ----------------------------------------------------------------------------------------
@BELTS.register("sim")
def _belt_sim(ctx: DeviceContext, arg: str) -> Belt:
    from pacavatar.devices.belt.sim import SimBelt

    b = SimBelt(ctx.clock)
    ctx.belt_state = b
    return b


@BELTS.register("none")
def _belt_none(ctx: DeviceContext, arg: str) -> Belt:
    from pacavatar.devices.belt.sim import SimBelt

    return SimBelt(ctx.clock)  # a belt nobody wears: a sink with the belt's interface


@BELTS.register("emulated")
def _belt_emulated(ctx: DeviceContext, arg: str) -> Belt:
    from pacavatar.devices.belt.vib8 import VIB8Belt
    from pacavatar.devices.belt.vib8_emulator import VIB8Emulator

    emu = VIB8Emulator()
    ctx.ports["belt"] = port = MemoryPort(emu, ctx.clock.now)
    ctx.belt_state = emu
    return VIB8Belt(port, clock=ctx.clock)


@BELTS.register("vib8")
def _belt_vib8(ctx: DeviceContext, arg: str) -> Belt:
    from pacavatar.devices.belt.vib8 import VIB8Belt

    return VIB8Belt(arg, clock=ctx.clock)


# -- eye tracker ---------------------------------------------------------------------------------
def check_gaze_spec(spec: str, what: str) -> tuple[str, str]:
    """``"websocket:ws://127.0.0.1:8887"`` -> ``("websocket", "ws://127.0.0.1:8887")``; a spec
    that names no known kind or lacks what its kind needs is a ``ConfigError`` naming ``what``."""
    kind, arg = parse_spec(spec)
    if kind not in GAZE_KINDS:
        raise ConfigError(
            f"{what} = {spec!r}: expected one of sim, mouse, websocket:ws://HOST:PORT, tobii[:ADDRESS], none"
        )
    if kind == "websocket" and not (arg.startswith(("ws://", "wss://")) and len(arg.split("://", 1)[1]) > 0):
        raise ConfigError(
            f"{what} = {spec!r}: websocket needs a ws:// or wss:// URL, e.g. websocket:ws://localhost:8887"
        )
    if kind in ("sim", "mouse", "none") and arg:
        raise ConfigError(f"{what} = {spec!r}: {kind} takes no argument")
    return kind, arg


def create_gaze(spec: str, ctx: DeviceContext, what: str = "gaze") -> GazeSource | None:
    """The gaze source a spec names (None for ``none``); ``ConfigError`` naming ``what``."""
    kind, arg = check_gaze_spec(spec, what)
    if kind == "none":
        return None
    try:
        return GAZES.create(kind, ctx, arg)
    except ConfigError as exc:
        raise ConfigError(f"{what} = {spec!r}: {exc}") from None


@GAZES.register("sim")
def _gaze_sim(ctx: DeviceContext, arg: str) -> GazeSource:
    from pacavatar.devices.gaze.sim import SimGaze

    if ctx.person is None:
        raise ConfigError("the simulated eyes need the simulated patient (mat sim or emulated)")
    return SimGaze(ctx.person.gaze_target, ctx.clock, seed=_noise_seed(ctx))


@GAZES.register("mouse")
def _gaze_mouse(ctx: DeviceContext, arg: str) -> GazeSource:
    from pacavatar.devices.gaze.mouse import MouseGaze

    return MouseGaze(ctx.clock)


@GAZES.register("websocket")
def _gaze_websocket(ctx: DeviceContext, arg: str) -> GazeSource:
    from pacavatar.devices.gaze.websocket import WebSocketGaze, WebSocketGazeConfig

    return WebSocketGaze(WebSocketGazeConfig(url=arg), clock=ctx.clock)


@GAZES.register("tobii")
def _gaze_tobii(ctx: DeviceContext, arg: str) -> GazeSource:
    from pacavatar.devices.gaze.tobii import TobiiProGaze, TobiiProGazeConfig

    return TobiiProGaze(TobiiProGazeConfig(address=arg), clock=ctx.clock)
