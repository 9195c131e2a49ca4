"""``pacavatar demo --live``: the robot and operator programs as two processes on loopback Zenoh,
one merged recording (``record/merge.py``) and one report (``record/live_report.py``)."""

from __future__ import annotations

import argparse
import json
import signal
import socket
import subprocess
import sys
import time
from pathlib import Path
from typing import Any

from pacavatar.cliargs import ArgumentParser
from pacavatar.config import ConfigError
from pacavatar.nodes.live.link import bad_input
from pacavatar.nodes.live_config import check_live_demo_args
from pacavatar.record.live_report import write_live_report
from pacavatar.record.merge import merge_recordings
from pacavatar.record.recover import finish_unfinished

__all__ = ["live_demo_main", "run_live_demo"]


def _free_port() -> int:
    with socket.socket() as sk:
        sk.bind(("127.0.0.1", 0))
        return int(sk.getsockname()[1])


def run_live_demo(
    out: Path,
    duration_s: float = 40.0,
    seed: int = 0,
    profile: str = "healthy",
    foxglove_port: int = 0,
    extra_robot: tuple[str, ...] = (),
    extra_operator: tuple[str, ...] = (),
) -> dict[str, Any]:
    """Run ``pacavatar robot`` (with SLAM) and ``pacavatar operator`` (sim devices, the cognitive
    platform on the robot's map) on loopback for ``duration_s``.

    Writes ``robot.mcap``, ``operator.mcap``, their JSON summaries and logs, the merged
    ``live.mcap`` (topics under ``/robot/...`` and ``/operator/...``, the operator's times moved
    onto the robot's clock by the measured offset) and ``report.html`` into ``out``.
    """
    out.mkdir(parents=True, exist_ok=True)
    port = _free_port()
    exe = [sys.executable, "-m", "pacavatar.nodes.live"]
    common = ["--seed", str(seed), "-v"]
    robot_cmd = exe + [
        "robot",
        "--listen",
        f"tcp/127.0.0.1:{port}",
        "--slam",
        "--record",
        str(out / "robot.mcap"),
        "--summary",
        str(out / "robot.json"),
    ]
    robot_cmd += [*common, *extra_robot]
    if foxglove_port:
        robot_cmd += ["--foxglove", str(foxglove_port)]
    op_cmd = exe + [
        "operator",
        "--connect",
        f"tcp/127.0.0.1:{port}",
        "--arm-on-start",
        "--profile",
        profile,
        "--duration",
        str(duration_s),
    ]
    op_cmd += [
        "--http",
        "127.0.0.1:0",
        "--http-token-file",
        str(out / "operator-http.token"),
        "--record",
        str(out / "operator.mcap"),
        "--summary",
        str(out / "operator.json"),
        *common,
        *extra_operator,
    ]
    procs: list[subprocess.Popen[bytes]] = []
    ok = False
    try:
        with open(out / "robot.log", "wb") as rl, open(out / "operator.log", "wb") as ol:
            procs.append(subprocess.Popen(robot_cmd, stdout=rl, stderr=subprocess.STDOUT))
            procs.append(subprocess.Popen(op_cmd, stdout=ol, stderr=subprocess.STDOUT))
            rc_op = procs[1].wait(timeout=duration_s + 60)
            procs[0].send_signal(signal.SIGTERM)
            rc_robot = _wait_or_dump(procs[0], 15.0)
        ok = rc_op == 0 and rc_robot == 0
    finally:
        for p in procs:
            if p.poll() is None:
                p.kill()
                p.wait(timeout=5)
    summaries = {}
    for role in ("robot", "operator"):
        finish_unfinished(out / f"{role}.mcap")  # a program that had to be killed keeps its recording
        f = out / f"{role}.json"
        summaries[role] = json.loads(f.read_text()) if f.is_file() else {}
    offset = float(summaries["operator"].get("clock_offset_s") or 0.0)
    merged = out / "live.mcap"
    counts = merge_recordings(merged, [("robot", out / "robot.mcap", 0.0), ("operator", out / "operator.mcap", offset)])
    report = write_live_report(
        out / "report.html", summaries, counts, out / "robot.mcap", out / "operator.mcap", offset
    )
    return {
        "ok": ok and bool(summaries["robot"]) and bool(summaries["operator"]),
        "mcap": merged,
        "report": report,
        "summaries": summaries,
        "counts": counts,
    }


def _wait_or_dump(proc: subprocess.Popen[bytes], timeout_s: float) -> int:
    """``proc.wait(timeout_s)``; a program that has not ended by then is asked for every thread's
    stack (SIGUSR1: ``faulthandler``, into its log) before the timeout is raised."""
    try:
        return proc.wait(timeout=timeout_s)
    except subprocess.TimeoutExpired:
        if hasattr(signal, "SIGUSR1"):
            proc.send_signal(signal.SIGUSR1)
            time.sleep(1.0)
        raise


def live_demo_main(argv: list[str] | None = None) -> int:
    """``pacavatar demo --live``: both programs as processes on loopback, one merged report."""
    p = ArgumentParser(
        prog="pacavatar demo --live", description="Robot and operator programs as two processes over loopback Zenoh."
    )
    p.add_argument("--live", action="store_true", help=argparse.SUPPRESS)
    p.add_argument(
        "--duration",
        type=float,
        default=40.0,
        metavar="S",
        help="seconds of the operator's session (calibration included)",
    )
    p.add_argument("--out", default=None, metavar="DIR")
    p.add_argument("--seed", type=int, default=0)
    p.add_argument("--profile", default="healthy")
    p.add_argument("--foxglove", type=int, default=0, metavar="PORT", help="Foxglove live server of the robot program")
    p.add_argument("--no-progress", action="store_true")
    args = p.parse_args(argv)
    try:
        check_live_demo_args(args.duration, args.seed, args.profile, args.foxglove, args.out or "runs")
    except ConfigError as exc:
        return bad_input(str(exc))
    out = Path(args.out) if args.out else Path("runs") / (time.strftime("%Y%m%d-%H%M%S") + "-live")
    res = run_live_demo(
        out, duration_s=args.duration, seed=args.seed, profile=args.profile, foxglove_port=args.foxglove
    )
    print(f"recording: {res['mcap']}")
    print(f"report:    {res['report']}")
    return 0 if res["ok"] else 1
