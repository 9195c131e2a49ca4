"""The ``pacavatar`` command.

    pacavatar demo [--duration S] [--seed N] [--profile NAME|FILE] [--scenario FILE] [--out DIR] [--model DIR]
    pacavatar profiles
    pacavatar devices probe --base create2:URL --lidar g4:URL --mat fsr16:URL --belt vib8:URL
    pacavatar slam LOG --out DIR
    pacavatar recover FILE.mcap.part [--out FILE.mcap] [--force]
    pacavatar experiment ...
    pacavatar watch [--profile NAME] [--port P]
    pacavatar robot ... / pacavatar operator ... / pacavatar demo --live
    pacavatar certs --out DIR [--host NAME ...] [--credentials]

Bad input (a malformed scenario or profile, an out-of-range parameter, an unknown profile name)
gives one line on stderr naming the field, exit code 2, and nothing half-written.
"""

from __future__ import annotations

import argparse
import logging
import shutil
import sys
import time
from pathlib import Path

from pacavatar.cliargs import ArgumentParser

__all__ = ["certs_main", "main"]

EXIT_BAD_INPUT = 2


def _bad(msg: str) -> int:
    print(f"pacavatar: error: {msg}", file=sys.stderr)
    return EXIT_BAD_INPUT


def _demo_parser(p: argparse.ArgumentParser) -> None:
    p.add_argument("--duration", type=float, default=None, metavar="S", help="simulated seconds (default 200)")
    p.add_argument("--seed", type=int, default=None, metavar="N", help="random seed (default 0)")
    p.add_argument(
        "--profile", default=None, metavar="NAME", help="patient profile name or TOML file (default healthy)"
    )
    p.add_argument("--scenario", default=None, metavar="FILE", help="scenario TOML file (default: the packaged course)")
    p.add_argument("--config", default=None, metavar="FILE", help="a TOML file overriding any config field")
    p.add_argument(
        "--devices",
        choices=("emulated", "sim"),
        default=None,
        help="real drivers over emulators (default) or direct simulation",
    )
    p.add_argument("--out", default=None, metavar="DIR", help="output folder (default: a new folder under ./runs/)")
    p.add_argument("--no-progress", action="store_true", help="no progress bar")
    from pacavatar.clinic.cli import add_db_arguments  # issue 12: --patient ID --db URL

    add_db_arguments(p)
    p.add_argument(
        "--model",
        default=None,
        metavar="DIR",
        help="the operator's model folder: loaded when present, saved at the end",
    )
    p.add_argument(
        "--assist",
        choices=("off", "slow", "stop"),
        default=None,
        help="obstacle assistance on the robot (default stop)",
    )


def _session_overrides(args: argparse.Namespace) -> dict:
    o: dict = {}
    for name, key in (
        ("duration", "duration_s"),
        ("seed", "seed"),
        ("profile", "profile"),
        ("scenario", "scenario"),
        ("devices", "devices"),
    ):
        v = getattr(args, name, None)
        if v is not None:
            o[key] = v
    out: dict = {"session": o} if o else {}
    if getattr(args, "assist", None) is not None:
        out["assist"] = {"level": args.assist}
    return out


def _prepare(args: argparse.Namespace):
    """Validate everything before anything is written; returns (config, errors-as-exit-code)."""
    from pacavatar.config import ConfigError, check_output_dir, load_config
    from pacavatar.world.patient import ProfileError, load_profile
    from pacavatar.world.scenario import ScenarioError, load_scenario

    try:
        cfg = load_config(args.config, _session_overrides(args))
        load_profile(cfg.session.profile)
        load_scenario(cfg.session.scenario or None)
        check_output_dir(args.out or "runs", "--out")
    except (ConfigError, ProfileError, ScenarioError) as exc:
        return None, _bad(str(exc))
    return cfg, 0


def cmd_demo(args: argparse.Namespace) -> int:
    from pacavatar import jit

    jit.start_early()  # a cold numba cache: the compile helpers start before the imports below
    cfg, rc = _prepare(args)
    if cfg is None:
        jit.stop_helper()
        return rc
    if args.model:  # an unusable model folder is bad input: one line, exit 2, nothing written
        from pacavatar.nodes.model_store import ModelError, load_model

        try:
            load_model(args.model)
        except ModelError as exc:
            jit.stop_helper()
            return _bad(str(exc))
    from pacavatar.config import to_toml
    from pacavatar.nodes.session import Session
    from pacavatar.record.report import write_report

    if getattr(args, "patient", None):  # issue 12: check the clinic database before running
        from pacavatar.clinic.cli import check_target

        if (err := check_target(args.db, args.patient)) is not None:
            jit.stop_helper()
            return _bad(err)
    s = cfg.session
    if args.out:
        out = Path(args.out)
    else:
        stamp = time.strftime("%Y%m%d-%H%M%S")
        out = Path("runs") / f"{stamp}-{Path(s.profile).stem}-seed{s.seed}"
    created = not out.exists()
    out.mkdir(parents=True, exist_ok=True)
    mcap = out / "session.mcap"
    report = out / "report.html"
    part = out / "session.mcap.part"  # the recorder writes here and renames it when it closes
    try:
        session = Session(cfg, mcap_path=mcap, model_dir=args.model)
        result = session.run(progress=not args.no_progress)
        (out / "config.toml").write_text(to_toml(cfg), encoding="utf-8")
        write_report(report, result)
    except BaseException:
        part.unlink(missing_ok=True)
        mcap.unlink(missing_ok=True)  # the recorder finished what it had: an interrupted session is not kept
        if created:
            shutil.rmtree(out, ignore_errors=True)
        raise
    sc = result.metrics.score
    print(f"recording: {mcap}")
    print(f"report:    {report}")
    if getattr(args, "patient", None):  # issue 12: the session into the clinic database
        from pacavatar.clinic.cli import record_result

        print(record_result(args.db, args.patient, result, report, source="demo", model_dir=args.model))
    if args.model:
        print(f"model:     {args.model}")
    if sc is not None:
        comp = (
            f"{sc.completion_time_s:.0f} s"
            if sc.completion_time_s
            else f"not completed ({sc.progress_pct:.0f} % of a lap)"
        )
        print(
            f"line: RMS {sc.rms_m * 100:.1f} cm, p95 {sc.p95_m * 100:.1f} cm, {sc.within_10cm_pct:.0f} % within 10 cm, "
            f"{sc.departures} departures, {sc.collisions} collisions, lap {comp}; "
            f"{result.real_time_factor:.1f}x real time"
        )
    return 0


def cmd_profiles(args: argparse.Namespace) -> int:
    from pacavatar.world.patient import load_profile, profile_names

    for name in profile_names():
        print(f"{name:18s} {load_profile(name).description}")
    return 0


def certs_main(argv: list[str] | None = None) -> int:
    """``pacavatar certs --out DIR [--host NAME ...] [--operator NAME ...]``: a CA, the robot's
    server identity and one client identity per operator (``security.make_certificates``)."""
    from pacavatar.security import SecurityError, make_certificates, write_credentials, write_private

    p = ArgumentParser(
        prog="pacavatar certs", description="Make the certificates of Zenoh mutual TLS (and a usrpwd dictionary)."
    )
    p.add_argument("--out", required=True, metavar="DIR")
    p.add_argument(
        "--host",
        action="append",
        default=[],
        metavar="NAME|IP",
        help="name or address the robot is reached at (repeat); default localhost, 127.0.0.1",
    )
    p.add_argument(
        "--operator",
        action="append",
        default=[],
        metavar="NAME",
        help="an authorised operator's identity (repeat; default: operator)",
    )
    p.add_argument("--days", type=int, default=365)
    p.add_argument("--avatar-id", default="avatar")
    p.add_argument("--credentials", action="store_true", help="also write credentials.txt and <identity>.password")
    p.add_argument(
        "--force", action="store_true", help="replace an existing CA (every certificate it signed stops working)"
    )
    args = p.parse_args(argv)
    from pacavatar.config import ConfigError
    from pacavatar.nodes.live_config import check_certs_args

    try:
        check_certs_args(args.out, args.days, args.avatar_id, args.host)
    except ConfigError as exc:
        return _bad(str(exc))
    hosts = tuple(args.host) or ("localhost", "127.0.0.1")
    operators = tuple(args.operator) or ("operator",)
    try:
        paths = make_certificates(
            args.out, hosts=hosts, valid_days=args.days, avatar_id=args.avatar_id, operators=operators, force=args.force
        )
        if args.credentials:
            users = write_credentials(Path(args.out) / "credentials.txt", names=("robot", *operators))
            for role, pw in users.items():
                write_private(Path(args.out) / f"{role}.password", (pw + "\n").encode())
    except (SecurityError, OSError) as exc:
        return _bad(str(exc))
    print(f"CA:       {paths.ca_cert} (keep {paths.ca_key} offline)")
    for role, (cert, key) in paths.certs.items():
        print(f"{role:9s} {cert} + {key}")
    if args.credentials:
        print(f"usrpwd:   {Path(args.out) / 'credentials.txt'} and <identity>.password")
    return 0


def _forward(module: str, argv: list[str]) -> int:
    import importlib

    return int(importlib.import_module(module).main(argv) or 0)


def _with_patient(cmd: str, argv: list[str]) -> int:
    """``watch``, ``operator`` and ``experiment`` with the clinic's hook: ``--patient ID --db URL``
    record their sessions (issue 12; the programs sit below the clinic or beside it and take a hook)."""
    from pacavatar.clinic.hooks import ExperimentRecording, PatientRecording

    if cmd == "watch":
        from pacavatar.nodes import watch

        return watch.main(argv, hook=PatientRecording("watch"))
    if cmd == "operator":
        from pacavatar.nodes import live

        return int(live.operator_main(argv, hook=PatientRecording("operator", needs_recording=True)) or 0)
    from pacavatar.experiment.cli import main as experiment_main

    return experiment_main(argv, hook=ExperimentRecording())


def main(argv: list[str] | None = None) -> int:
    argv = list(sys.argv[1:] if argv is None else argv)
    logging.basicConfig(level=logging.WARNING, format="%(levelname)s %(name)s: %(message)s")
    # Sub-commands owned by their own modules get the rest of the line as it is.
    if len(argv) >= 2 and argv[0] == "devices" and argv[1] == "probe":
        return _forward("pacavatar.devices.probe", argv[2:])
    if argv and argv[0] == "slam":
        return _forward("pacavatar.nodes.slam_cli", argv[1:])
    if argv and argv[0] in ("watch", "operator", "experiment"):  # with the clinic's --patient/--db (issue 12)
        return _with_patient(argv[0], argv[1:])
    if argv and argv[0] == "recover":
        return _forward("pacavatar.record.recover", argv[1:])
    if argv and argv[0] in ("patients", "clinic"):  # issue 12
        return _forward(f"pacavatar.clinic.{'cli' if argv[0] == 'patients' else 'web'}", argv[1:])
    if argv and argv[0] == "export":
        return _forward("pacavatar.record.ros2", argv[1:])
    if argv and argv[0] == "certs":
        return certs_main(argv[1:])
    if argv and argv[0] == "robot":
        from pacavatar.nodes import live

        return int(live.robot_main(argv[1:]) or 0)
    if argv and argv[0] == "demo" and "--live" in argv[1:]:
        from pacavatar.nodes import live

        return int(live.live_demo_main([a for a in argv[1:] if a != "--live"]) or 0)
    parser = ArgumentParser(prog="pacavatar", description="Robotic avatar tele-operated from a pressure mattress.")
    sub = parser.add_subparsers(dest="cmd", required=True)
    _demo_parser(sub.add_parser("demo", help="run a complete simulated session of the paper's experiment"))
    sub.add_parser("profiles", help="list the simulated patient profiles")
    dev = sub.add_parser("devices", help="real devices")
    dev.add_subparsers(dest="devcmd", required=True).add_parser("probe", help="probe named devices")
    sub.add_parser("slam", help="offline SLAM on a log: pacavatar slam LOG --out DIR")
    sub.add_parser("experiment", help="the sensitivity-control experiment over profiles and seeds")
    sub.add_parser("recover", help="finish a recording a crash left: pacavatar recover FILE.mcap.part")
    sub.add_parser("watch", help="watch a simulated session on the operator's display, paced to the wall clock")
    sub.add_parser("patients", help="patients and their sessions in the clinic database")
    sub.add_parser("clinic", help="the clinician's web view of the clinic database")
    sub.add_parser("export", help="export a recording: pacavatar export SESSION.mcap --ros2 DIR")
    sub.add_parser("robot", help="the robot program (live, over Zenoh)")
    sub.add_parser("operator", help="the operator program (live, over Zenoh)")
    sub.add_parser("certs", help="make TLS certificates for the robot and the operator")
    args = parser.parse_args(argv)
    if args.cmd == "demo":
        return cmd_demo(args)
    if args.cmd == "profiles":
        return cmd_profiles(args)
    parser.error(f"{args.cmd}: missing arguments")
    return EXIT_BAD_INPUT


if __name__ == "__main__":
    raise SystemExit(main())
