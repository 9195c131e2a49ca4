"""The operator's model folder: what a returning session keeps learning on top of.

One folder per operator and environment (``pacavatar demo --model DIR``)::

    manifest.json       format name and version, package version, sessions, sha256 + size of each file
    platform.json/.npz  the cognitive platform: both GNGs, the SNN (state and weights), the
                        neuron <-> node maps, buffered samples (``CognitivePlatform.state_dict``)
    calibration.json    the operator's last calibration (mattress offsets/gains, neutral, ranges, dead zone)
    map.npz             the SLAM map (``perceive/slam/mapfile.SavedMap``), in whose frame the
                        perceptual GNG's nodes lie
    cognition.json      the cognition node's own state, when it has one (``state_dict()``)

Files are JSON and numpy ``.npz`` read with ``allow_pickle=False``: nothing in a folder can run code.
The platform keeps the ``CognitionConfig`` it was learnt with (its GNG buffers are laid out by it):
a session's ``[cognition]`` settings shape new models only. ``FORMAT_VERSION`` goes up whenever a
part's saved state changes in a way an older reader would misread.

* ``load_model(dir)`` returns None for an absent or empty folder; anything else that is not a
  complete folder this version can read (no or bad manifest, a missing, truncated or altered file,
  a newer format) raises ``ModelError`` with a one-line message, before anything is built: never
  a half-loaded model.
* ``save_model(dir, model)`` is atomic: everything goes into a sibling temp folder, each file and
  the folder are fsync'ed, then the old folder is renamed aside, the new one renamed into place,
  the parent fsync'ed and the old one removed. A save killed at any point leaves either the old
  model or the new one: if it dies between the two renames, ``load_model`` finds the complete
  previous folder (``.NAME.previous``) and reads it. A save never replaces a non-empty folder
  that is not a model folder. One process saves a given folder at a time.
* ``apply_model`` puts a loaded model into the running parts (cognition node, robot's SLAM,
  operator node); ``collect_model`` takes it back at the end. Any runner (the lockstep session,
  the live programs) calls these two.

Calibration: a returning operator still goes through the calibration by default (the paper's
protocol calibrates each session; the mattress may lie differently, its zero offsets drift, and
the operator's posture varies from day to day). The action GNG lives in the *normalised* lean
space, which the fresh calibration keeps comparable from one day to the next, so nothing learnt is
lost by recalibrating. The saved calibration is kept (and replaced by the new one at each save);
``apply_model(..., use_saved_calibration=True)`` skips the calibration with it, for runners that
want that (the live operator program's ``--calibration`` does the same from a file).
"""

from __future__ import annotations

import dataclasses
import hashlib
import io
import json
import logging
import os
import shutil
import time
from collections.abc import Callable
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np

import pacavatar
from pacavatar.learn.platform import CognitionConfig, CognitivePlatform
from pacavatar.perceive.pressure import MatCalibration, OperatorCalibration
from pacavatar.perceive.slam.mapfile import SavedMap

__all__ = ["OperatorModel", "ModelError", "load_model", "save_model", "apply_model", "collect_model", "FORMAT_VERSION"]

log = logging.getLogger(__name__)

FORMAT = "pacavatar-operator-model"
FORMAT_VERSION = 1
MANIFEST = "manifest.json"


class ModelError(Exception):
    """A model folder that cannot be used (corrupted, truncated, altered, incompatible); the
    message is one line."""

    def __init__(self, message: str) -> None:
        super().__init__(" ".join(str(message).split()))


@dataclass
class OperatorModel:
    """What one operator's sessions in one environment have learnt (any part may be None)."""

    platform: CognitivePlatform | None = None
    mat_calibration: MatCalibration | None = None
    operator_calibration: OperatorCalibration | None = None
    slam_map: SavedMap | None = None
    cognition_state: dict | None = None  # the cognition node's own state_dict(), JSON-able
    sessions: int = 0  # sessions that have contributed
    info: dict = field(default_factory=dict)  # the manifest as read (load_model) — for people


# --- reading ------------------------------------------------------------------------------------
def _previous(path: Path) -> Path:
    return path.parent / f".{path.name}.previous"


def _is_empty_dir(path: Path) -> bool:
    return path.is_dir() and not any(path.iterdir())


def load_model(path: str | Path) -> OperatorModel | None:
    """The model in folder ``path``; None when the folder is absent or empty. ``ModelError``
    (one line) for anything else that is not a complete, intact model of a readable version."""
    path = Path(path)
    if not path.exists() or _is_empty_dir(path):
        prev = _previous(path)
        if prev.is_dir() and (prev / MANIFEST).is_file():  # a save died between its two renames
            log.warning("model %s: reading the previous complete save %s", path, prev)
            return _read(prev, shown=path)
        return None
    if not path.is_dir():
        raise ModelError(f"model folder {path} is not a folder")
    return _read(path, shown=path)


def _read(path: Path, shown: Path) -> OperatorModel:
    where = str(shown)
    mpath = path / MANIFEST
    if not mpath.is_file():
        raise ModelError(
            f"{where}: not a model folder (no {MANIFEST}; a save cut short leaves none, "
            "so this folder is something else)"
        )
    try:
        manifest = json.loads(mpath.read_text(encoding="utf-8"))
        if not isinstance(manifest, dict):
            raise ValueError("not a JSON object")
    except (ValueError, UnicodeDecodeError) as exc:
        raise ModelError(f"{where}: {MANIFEST} is not valid JSON ({exc})") from None
    if manifest.get("format") != FORMAT:
        raise ModelError(f"{where}: {MANIFEST} is not a {FORMAT} manifest")
    version = manifest.get("format_version")
    if not isinstance(version, int) or isinstance(version, bool):
        raise ModelError(f"{where}: {MANIFEST} has no integer format_version")
    if version > FORMAT_VERSION:
        raise ModelError(
            f"{where}: written by a newer pacavatar "
            f"({manifest.get('pacavatar_version', '?')}, model format {version}); "
            f"this pacavatar {pacavatar.__version__} reads model format {FORMAT_VERSION}"
        )
    if version < 1:
        raise ModelError(f"{where}: unknown model format version {version}")
    files = manifest.get("files")
    if not isinstance(files, dict):
        raise ModelError(f"{where}: {MANIFEST} lists no files")
    data: dict[str, bytes] = {}
    for name, meta in files.items():
        if not isinstance(name, str) or "/" in name or "\\" in name or name.startswith("."):
            raise ModelError(f"{where}: {MANIFEST} names a bad file {name!r}")
        f = path / name
        if not f.is_file():
            raise ModelError(f"{where}: {name} is missing")
        raw = f.read_bytes()
        if not isinstance(meta, dict) or len(raw) != meta.get("bytes"):
            said = meta.get("bytes") if isinstance(meta, dict) else "?"
            raise ModelError(f"{where}: {name} has {len(raw)} bytes, the manifest says {said} (truncated?)")
        if hashlib.sha256(raw).hexdigest() != meta.get("sha256"):
            raise ModelError(f"{where}: {name} does not match its checksum (altered or corrupted)")
        data[name] = raw
    try:
        return _build(data, manifest)
    except ModelError:
        raise
    except Exception as exc:  # noqa: BLE001 - any failure to build is a bad folder, said in one line
        raise ModelError(f"{where}: cannot read the model ({type(exc).__name__}: {exc})") from None


def _npz(raw: bytes) -> dict[str, np.ndarray]:
    with np.load(io.BytesIO(raw), allow_pickle=False) as z:
        return {k: z[k] for k in z.files}


def _build(data: dict[str, bytes], manifest: dict) -> OperatorModel:
    from pacavatar.config import from_dict

    model = OperatorModel(sessions=int(manifest.get("sessions", 0)), info=manifest)
    if "platform.json" in data or "platform.npz" in data:
        meta = json.loads(data["platform.json"])
        config = from_dict(CognitionConfig, meta["config"], "platform.config")
        model.platform = CognitivePlatform.from_state(meta, _npz(data["platform.npz"]), config)
    if "calibration.json" in data:
        cal = json.loads(data["calibration.json"])
        if cal.get("mat") is not None:
            m = cal["mat"]
            model.mat_calibration = MatCalibration(
                offsets=tuple(float(v) for v in m["offsets"]),
                gains=tuple(float(v) for v in m["gains"]),
                curve=str(m["curve"]),
                presence_threshold=float(m["presence_threshold"]),
            )
            if len(model.mat_calibration.offsets) != len(MatCalibration().offsets) or len(
                model.mat_calibration.gains
            ) != len(MatCalibration().gains):
                raise ValueError("mattress calibration has the wrong number of channels")
        if cal.get("operator") is not None:
            model.operator_calibration = OperatorCalibration(**{k: float(v) for k, v in cal["operator"].items()})
    if "map.npz" in data:
        model.slam_map = SavedMap.from_arrays(_npz(data["map.npz"]))
    if "cognition.json" in data:
        model.cognition_state = json.loads(data["cognition.json"])
    return model


# --- writing ------------------------------------------------------------------------------------
def _npz_bytes(arrays: dict[str, np.ndarray]) -> bytes:
    buf = io.BytesIO()
    np.savez(buf, **arrays)  # type: ignore[arg-type]  # numpy stubs: allow_pickle in **kwds
    return buf.getvalue()


def _json_bytes(obj: Any) -> bytes:
    return json.dumps(obj, indent=1, sort_keys=True, allow_nan=False).encode("utf-8")


def _serialise(model: OperatorModel) -> dict[str, bytes]:
    out: dict[str, bytes] = {}
    if model.platform is not None:
        meta, arrays = model.platform.state_dict()
        out["platform.json"] = _json_bytes(meta)
        out["platform.npz"] = _npz_bytes(arrays)
    if model.mat_calibration is not None or model.operator_calibration is not None:
        cal = {
            "mat": None if model.mat_calibration is None else dataclasses.asdict(model.mat_calibration),
            "operator": None if model.operator_calibration is None else dataclasses.asdict(model.operator_calibration),
        }
        if cal["mat"] is not None:
            cal["mat"]["offsets"] = list(cal["mat"]["offsets"])
            cal["mat"]["gains"] = list(cal["mat"]["gains"])
        out["calibration.json"] = _json_bytes(cal)
    if model.slam_map is not None:
        out["map.npz"] = _npz_bytes(model.slam_map.to_arrays())
    if model.cognition_state is not None:
        out["cognition.json"] = _json_bytes(model.cognition_state)
    return out


def _write_file(path: Path, raw: bytes) -> None:
    with open(path, "wb") as f:
        f.write(raw)
        f.flush()
        os.fsync(f.fileno())


def _fsync_dir(path: Path) -> None:
    fd = os.open(path, os.O_RDONLY)
    try:
        os.fsync(fd)
    finally:
        os.close(fd)


def save_model(path: str | Path, model: OperatorModel) -> None:
    """Write ``model`` to folder ``path`` atomically (module docstring); ``ModelError`` if
    ``path`` is something other than a model folder (it is left as it is)."""
    path = Path(path)
    if path.exists() and not path.is_dir():
        raise ModelError(f"model folder {path} is not a folder")
    if path.is_dir() and not _is_empty_dir(path) and not (path / MANIFEST).is_file():
        raise ModelError(f"{path}: not a model folder (no {MANIFEST}); not replacing it")
    files = _serialise(model)  # everything serialised before the disk is touched
    manifest = {
        "format": FORMAT,
        "format_version": FORMAT_VERSION,
        "pacavatar_version": pacavatar.__version__,
        "saved_utc": time.strftime("%Y-%m-%dT%H:%M:%SZ", time.gmtime()),
        "sessions": int(model.sessions),
        "files": {
            name: {"sha256": hashlib.sha256(raw).hexdigest(), "bytes": len(raw)} for name, raw in sorted(files.items())
        },
    }
    parent = path.parent
    parent.mkdir(parents=True, exist_ok=True)
    for stale in parent.glob(f".{path.name}.saving-*"):  # left by a save that was killed
        shutil.rmtree(stale, ignore_errors=True)
    tmp = parent / f".{path.name}.saving-{os.getpid()}"
    tmp.mkdir()
    try:
        for name, raw in files.items():
            _write_file(tmp / name, raw)
        _write_file(tmp / MANIFEST, _json_bytes(manifest))  # last: a folder with a manifest is complete
        _fsync_dir(tmp)
        prev = _previous(path)
        if path.exists():  # (with no folder at path, prev may be the only complete model: keep it)
            if prev.exists():
                shutil.rmtree(prev)  # left by a save that died after its second rename
            os.rename(path, prev)
        os.rename(tmp, path)
        _fsync_dir(parent)
    except BaseException:
        shutil.rmtree(tmp, ignore_errors=True)
        raise
    shutil.rmtree(_previous(path), ignore_errors=True)


# --- the running parts ----------------------------------------------------------------------------
def apply_model(
    model: OperatorModel,
    *,
    cognition: Any = None,
    robot: Any = None,
    operator: Any = None,
    on_event: Callable[[Any], None] | None = None,
    use_saved_calibration: bool = False,
    reloc: Any = None,
) -> list[str]:
    """Put a loaded model into the running parts; returns what was applied, for people.

    * ``cognition`` (a ``CognitionNode`` or anything with a ``platform``): build it on the saved
      platform (``CognitionNode(..., platform=model.platform)``, so everything the node derives from
      its platform at construction uses it); a node built on another platform gets the saved one
      put in. Its ``load_state_dict(model.cognition_state)`` runs if it has one.
    * ``robot`` (a ``RobotNode`` with a ``slam``): its SLAM becomes a ``RelocalisingSlam`` on the
      saved map, which localises the robot from the first scans (``on_event`` hears how it went).
    * ``operator`` (an ``OperatorNode``): with ``use_saved_calibration`` the saved calibration is
      loaded and the calibration can be skipped (see the module docstring for why it is not the
      default).
    """
    done = []
    if cognition is not None and model.platform is not None and hasattr(cognition, "platform"):
        if cognition.platform is not model.platform:
            log.warning("the cognition node was built on another platform; putting the saved one in")
            cognition.platform = model.platform
        p = model.platform
        done.append(f"cognitive platform ({p.perceptual.n_nodes} place nodes, {p.action.n_nodes} lean nodes)")
        if model.cognition_state is not None and hasattr(cognition, "load_state_dict"):
            cognition.load_state_dict(model.cognition_state)
    if robot is not None and model.slam_map is not None and getattr(robot, "slam", None) is not None:
        from pacavatar.perceive.slam.relocalise import RelocalisingSlam

        robot.slam = RelocalisingSlam(model.slam_map, robot.slam.config, reloc, on_event=on_event)
        h, w = model.slam_map.shape
        res = model.slam_map.resolution_m
        done.append(f"SLAM map ({w * res:.1f} m x {h * res:.1f} m) to relocalise in")
    if operator is not None and use_saved_calibration and model.operator_calibration is not None:
        operator.load_calibration(model.mat_calibration or MatCalibration(), model.operator_calibration)
        done.append("saved calibration")
    return done


def collect_model(
    *,
    cognition: Any = None,
    robot: Any = None,
    operator: Any = None,
    previous: OperatorModel | None = None,
    slam_map: SavedMap | None = None,
) -> OperatorModel:
    """The model to save after a session: the parts' current state, falling back to ``previous``
    for what this session did not have (no cognition, no SLAM, no finished calibration).
    ``slam_map``: the robot's map as a runner without the robot node has it (the live operator:
    from the bus, ``nodes/live/relocalise.RobotMap``), in place of ``robot``'s SLAM's."""
    prev = previous or OperatorModel()
    model = OperatorModel(
        platform=prev.platform,
        mat_calibration=prev.mat_calibration,
        operator_calibration=prev.operator_calibration,
        slam_map=prev.slam_map,
        cognition_state=prev.cognition_state,
        sessions=prev.sessions + 1,
    )
    if cognition is not None and getattr(cognition, "platform", None) is not None:
        model.platform = cognition.platform
        if hasattr(cognition, "state_dict"):
            model.cognition_state = cognition.state_dict()
    slam = getattr(robot, "slam", None) if robot is not None else None
    saved_map = slam.saved_map() if slam is not None and hasattr(slam, "saved_map") else None
    if slam_map is not None:
        saved_map = slam_map
    if saved_map is not None:
        model.slam_map = saved_map
    if operator is not None and getattr(operator, "calibration", None) is not None:
        model.operator_calibration = operator.calibration
        model.mat_calibration = operator.cog.mat
    return model
