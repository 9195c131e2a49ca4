"""Building the devices a session runs on, by string ``type`` through explicit registries.

In a simulated session the world and the patient stand behind every device. Two ways:

* ``emulated`` (the default): the *real* drivers (Create 2, G4, FSR16, VIB8) talk their exact
  byte protocols to emulators driven by the simulated world, over in-memory ports on the
  simulated clock, so every simulated session also exercises the code that drives hardware.
* ``sim``: simulated devices that skip the bytes (faster; used to isolate a fault).

The camera has no byte protocol: it is the simulated camera in both.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Any

from pacavatar.clock import SimClock
from pacavatar.devices.belt.base import Belt
from pacavatar.devices.camera.base import Camera
from pacavatar.devices.lidar.base import Lidar
from pacavatar.devices.mobile_base.base import MobileBase
from pacavatar.devices.pressure_mat.base import PressureMat
from pacavatar.devices.transport import MemoryPort
from pacavatar.registry import Registry

__all__ = ["SimDevices", "build_devices", "BASES", "LIDARS", "MATS", "BELTS", "CAMERAS"]

BASES: Registry[MobileBase] = Registry("base")
LIDARS: Registry[Lidar] = Registry("lidar")
MATS: Registry[PressureMat] = Registry("mattress")
BELTS: Registry[Belt] = Registry("belt")
CAMERAS: Registry[Camera] = Registry("camera")


@dataclass
class SimDevices:
    base: MobileBase
    lidar: Lidar
    camera: Camera
    mat: PressureMat
    belt: Belt
    ports: dict[str, MemoryPort]
    belt_state: Any = None  # the belt's motors (emulator or sim belt): intensities(t_s)

    def stats(self) -> dict[str, Any]:
        out: dict[str, Any] = {}
        for name in ("base", "lidar", "camera", "mat", "belt"):
            dev = getattr(self, name)
            out[f"{name} ({type(dev).__name__})"] = dev.stats()
        for name, port in self.ports.items():
            out[f"{name} port bytes host→device / device→host"] = f"{port.bytes_to_device} / {port.bytes_from_device}"
        return out


# -- mobile base ---------------------------------------------------------------------------------
@BASES.register("sim")
def _base_sim(world, clock: SimClock, ports: dict, cfg) -> MobileBase:
    from pacavatar.devices.mobile_base.sim import SimMobileBase

    return SimMobileBase(world.body, clock.now)


@BASES.register("emulated")
def _base_emulated(world, clock: SimClock, ports: dict, cfg) -> MobileBase:
    from pacavatar.devices.mobile_base.create2 import Create2Base
    from pacavatar.devices.mobile_base.create2_emulator import Create2Emulator

    port = ports["base"] = MemoryPort(Create2Emulator(world.body), clock.now)
    return Create2Base(port, clock=clock.now)


# -- lidar ---------------------------------------------------------------------------------------
@LIDARS.register("sim")
def _lidar_sim(world, clock: SimClock, ports: dict, cfg) -> Lidar:
    from pacavatar.devices.lidar.sim import SimLidar, SimLidarConfig

    ls = world.scenario.lidar
    return SimLidar(world.lidar_body, clock.now, SimLidarConfig(scan_frequency_hz=ls.scan_frequency_hz, range_min_m=ls.range_min_m, range_max_m=ls.range_max_m))


@LIDARS.register("emulated")
def _lidar_emulated(world, clock: SimClock, ports: dict, cfg) -> Lidar:
    from pacavatar.devices.lidar.g4 import G4Config, G4Lidar
    from pacavatar.devices.lidar.g4_emulator import G4Emulator

    ls = world.scenario.lidar
    emu = G4Emulator(world.lidar_body, sample_rate_hz=int(ls.sample_rate_hz), scan_frequency_hz=ls.scan_frequency_hz, seed=cfg.session.seed)
    port = ports["lidar"] = MemoryPort(emu, clock.now)
    return G4Lidar(port, G4Config(scan_frequency_hz=ls.scan_frequency_hz, range_min_m=ls.range_min_m, range_max_m=ls.range_max_m), clock=clock.now)


# -- mattress ------------------------------------------------------------------------------------
@MATS.register("sim")
def _mat_sim(patient, clock: SimClock, ports: dict, cfg) -> PressureMat:
    from pacavatar.devices.pressure_mat.sim import SimPressureMat

    return SimPressureMat(patient, clock, rate_hz=int(cfg.session.mat_rate_hz))


@MATS.register("emulated")
def _mat_emulated(patient, clock: SimClock, ports: dict, cfg) -> PressureMat:
    from pacavatar.devices.pressure_mat.fsr16 import FSR16Config, FSR16Mat
    from pacavatar.devices.pressure_mat.fsr16_emulator import FSR16Emulator

    port = ports["mat"] = MemoryPort(FSR16Emulator(patient), clock.now)
    return FSR16Mat(port, FSR16Config(rate_hz=int(cfg.session.mat_rate_hz)), clock=clock)


# -- belt ----------------------------------------------------------------------------------------
@BELTS.register("sim")
def _belt_sim(clock: SimClock, ports: dict, cfg) -> tuple[Belt, Any]:
    from pacavatar.devices.belt.sim import SimBelt

    b = SimBelt(clock)
    return b, b


@BELTS.register("emulated")
def _belt_emulated(clock: SimClock, ports: dict, cfg) -> tuple[Belt, Any]:
    from pacavatar.devices.belt.vib8 import VIB8Belt
    from pacavatar.devices.belt.vib8_emulator import VIB8Emulator

    emu = VIB8Emulator()
    port = ports["belt"] = MemoryPort(emu, clock.now)
    return VIB8Belt(port, clock=clock), emu


# -- camera --------------------------------------------------------------------------------------
@CAMERAS.register("sim")
def _camera_sim(world, clock: SimClock, cfg) -> Camera:
    from pacavatar.devices.camera.sim import SimCamera, SimCameraConfig

    s = cfg.session
    return SimCamera(world.render_camera, clock, SimCameraConfig(rate_hz=s.camera_rate_hz, jpeg_quality=s.jpeg_quality))


def build_devices(cfg, world, patient, clock: SimClock) -> SimDevices:
    kind = cfg.session.devices
    ports: dict[str, MemoryPort] = {}
    belt, belt_state = BELTS.create(kind, clock, ports, cfg)
    return SimDevices(
        base=BASES.create(kind, world, clock, ports, cfg),
        lidar=LIDARS.create(kind, world, clock, ports, cfg),
        camera=CAMERAS.create("sim", world, clock, cfg),
        mat=MATS.create(kind, patient, clock, ports, cfg),
        belt=belt,
        ports=ports,
        belt_state=belt_state,
    )
