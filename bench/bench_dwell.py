"""False activations of the display's dwell targets during natural viewing while driving.

    .venv/bin/python bench/bench_dwell.py [--minutes 10] [--seeds 6]

The goal (issue 11): at most 1 false activation per 10 minutes of simulated natural viewing.

**The viewer.** ``SimGaze`` (fixations with log-normal durations, main-sequence saccades, drift,
tracker noise, blinks; 90 Hz) over the whole display of ``ui/hub.py``'s default layout, driving:
the patient looks mostly at the line ahead in the camera view (a point that wanders slowly), with
``SimGaze``'s own random exploration of the display (10 % of saccades), glances at the status
column (8 % of saccades: speed, safety, the belt) and, the hard case, *reading* a target: 2 % of
saccades go to a random target's label and stay for 1-3 fixations (where is STOP?). None of it is
meant to activate anything: every activation is a false one. The same gaze traces (one per seed)
go to every configuration, side by side in one run.

**The configurations** (peers: the usual alternatives to lock-on + dwell):

* ``pacavatar``: lock-on 250 ms, dwell 1,000 ms, STOP 700 ms, refractory 1,000 ms (OptiKey's
  practice for the lock-on, the default dwell of the issue); ``STOP 500/600/800``: the same with
  another STOP dwell (how short STOP can be);
* ``no lock-on``: the same dwell times, no lock-on (plain dwell);
* ``short 450``: lock-on 250 ms, every dwell 450 ms (OptiKey's quick end);
* ``plain 450``: no lock-on, every dwell 450 ms;
* ``long 1500``: lock-on 250 ms, every dwell 1,500 ms.

Columns: false activations per 10 minutes, all buttons and STOP alone (a false STOP is harmless
but annoying; a false ARM or clutch is not), in lean mode; then the floor (a point target) in
waypoint mode: how often natural viewing of the floor dwells on it; the time a deliberate
activation takes; the machine's CPU per sample.

**The floor** (second table, waypoint mode, the same traces): every waypoint natural viewing sets
is one the patient did not mean, and it moves the robot. Goal: at most 1 *confirmed* (robot-moving)
unintended waypoint per 10 minutes. Rows (``ui/proposal.py``, the hub's own selection object):

* ``single dwell``: the old floor, a floor dwell is the waypoint (lock-on 250 ms + dwell 1,000 ms,
  the gaze within ``point_radius`` 0.03 of its lock-on point);
* ``strict I-DT``: the same with a 4 times stricter dispersion (``point_radius`` 0.0075, about
  0.4 deg on a 24-inch display at 60 cm: an I-DT fixation test at the strict end of the 0.5-1 deg
  thresholds in use): does a stricter fixation test tell intent from looking?
* ``propose+GO``: the new design: a floor dwell proposes, a dwell on GO (NEXT's slot in the
  button row) confirms within 6 s; any other target clears the proposal.

Columns: proposals (floor dwells) and confirmed waypoints per 10 min, the worst seed's confirmed,
and the deliberate waypoint (closed loop, ``SimGaze`` with the same fixations, saccades, drift,
noise and blinks looking at a floor point, then at GO as soon as the marker appears; per seed):
how many seeds got it within 20 s, the median time from the first look to the robot being
sent, and of it the median from the (last) proposal to GO's confirmation.
"""

from __future__ import annotations

import argparse
import math
import time
from dataclasses import dataclass

import numpy as np

from pacavatar.clock import SimClock
from pacavatar.devices.gaze.sim import SimGaze
from pacavatar.ui.dwell import DwellConfig, DwellMachine
from pacavatar.ui.hub import default_layout
from pacavatar.ui.proposal import CONFIRM, FLOOR, ProposalConfig, WaypointSelection

RATE_HZ = 90.0


@dataclass(frozen=True)
class Peer:
    name: str
    config: DwellConfig


PEERS = (
    Peer("pacavatar", DwellConfig()),
    Peer("STOP 500", DwellConfig(stop_dwell_ms=500.0)),
    Peer("STOP 600", DwellConfig(stop_dwell_ms=600.0)),
    Peer("STOP 800", DwellConfig(stop_dwell_ms=800.0)),
    Peer("no lock-on", DwellConfig(lock_on_ms=0.0)),
    Peer("short 450", DwellConfig(dwell_ms=450.0, stop_dwell_ms=450.0)),
    Peer("plain 450", DwellConfig(lock_on_ms=0.0, dwell_ms=450.0, stop_dwell_ms=450.0)),
    Peer("long 1500", DwellConfig(dwell_ms=1500.0, stop_dwell_ms=1500.0)),
)


class Viewer:
    """Where the driving patient wants to look next (the ``SimGaze`` target, per saccade)."""

    def __init__(self, seed: int, p_panel: float = 0.08, p_read: float = 0.02) -> None:
        self.rng = np.random.default_rng(1000 + seed)
        lay = default_layout()
        self.cam = lay.camera
        self.buttons = [t for t in lay.targets if not t.point and t.name != CONFIRM]  # (GO: NEXT's slot)
        self.p_panel, self.p_read = p_panel, p_read
        self._reading: tuple[float, float] | None = None
        self._left = 0

    def __call__(self, t_s: float) -> tuple[float, float]:
        if self._left > 0:  # reading a target's label: the next fixation stays on it
            self._left -= 1
            assert self._reading is not None
            return self._reading
        u = self.rng.random()
        if u < self.p_read:
            b = self.buttons[int(self.rng.integers(len(self.buttons)))].rect
            self._reading = (b.x + b.w * self.rng.uniform(0.3, 0.7), b.y + b.h * self.rng.uniform(0.35, 0.65))
            self._left = int(self.rng.integers(0, 3))  # 1-3 fixations in all
            return self._reading
        if u < self.p_read + self.p_panel:  # the status column, right of the camera view
            x0 = self.cam.x + self.cam.w + 0.02
            return float(self.rng.uniform(x0, 0.97)), float(self.rng.uniform(0.05, 0.75))
        # the line ahead in the camera view, wandering slowly as the robot turns
        cu = 0.5 + 0.15 * math.sin(t_s / 7.0) + 0.05 * math.sin(t_s / 2.3)
        cv = 0.62 + 0.06 * math.sin(t_s / 3.1)
        return self.cam.x + cu * self.cam.w, self.cam.y + cv * self.cam.h


def gaze_trace(seed: int, minutes: float) -> np.ndarray:
    """(n, 4) samples t, x, y, valid of a driving patient's natural viewing."""
    clock = SimClock()
    gaze = SimGaze(Viewer(seed), clock, seed=seed)
    gaze.connect()
    n = int(minutes * 60 * RATE_HZ)
    clock.set_us(int(round(n / RATE_HZ * 1e6)))
    out = np.array([(g.t_s, g.x, g.y, g.valid) for g in gaze.read()], dtype=np.float64)
    gaze.disconnect()
    return out


def run(trace: np.ndarray, cfg: DwellConfig, waypoint_mode: bool) -> tuple[dict[str, int], float, int]:
    """Feed one trace: (activations by target, CPU s, lost episodes)."""
    lay = default_layout()
    m = DwellMachine(lay.targets, cfg)
    m.set_enabled("next", False)  # driving: the calibration is over
    m.set_enabled("arm", True)
    m.set_enabled("floor", waypoint_mode)
    m.set_enabled(CONFIRM, False)  # nothing proposed (the floor's own rows: run_floor)
    counts: dict[str, int] = {}
    rows = trace.tolist()
    c0 = time.process_time()
    for t, x, y, valid in rows:
        for a in m.step(t, x, y, bool(valid)):
            counts[a.name] = counts.get(a.name, 0) + 1
    return counts, time.process_time() - c0, m.lost_episodes


@dataclass(frozen=True)
class FloorPeer:
    name: str
    dwell: DwellConfig
    proposal: ProposalConfig


FLOOR_PEERS = (
    FloorPeer("single dwell", DwellConfig(), ProposalConfig(two_step=False)),
    FloorPeer("strict I-DT", DwellConfig(point_radius=0.0075), ProposalConfig(two_step=False)),
    FloorPeer("propose+GO", DwellConfig(), ProposalConfig()),
)


def _floor_machine(peer: FloorPeer) -> tuple[DwellMachine, WaypointSelection]:
    lay = default_layout()
    m = DwellMachine(lay.targets, peer.dwell)
    m.set_enabled("next", False)  # driving: the calibration is over, the robot armed
    m.set_enabled("arm", False)
    m.set_enabled(FLOOR, True)
    return m, WaypointSelection(lay.camera, peer.proposal)


def _feed(m: DwellMachine, sel: WaypointSelection, t: float, x: float, y: float, valid: bool) -> list[str]:
    """One sample through the machine and the selection as the hub runs them: the events
    (``proposed``, ``sent``)."""
    m.set_enabled(CONFIRM, sel.confirm_live(t))
    out = []
    for a in m.step(t, x, y, valid):
        before = sel.proposed
        if sel.activate(a.name, a.t_s, a.x, a.y) is not None:
            out.append("sent")
        if sel.proposed > before:
            out.append("proposed")
    return out


def run_floor(trace: np.ndarray, peer: FloorPeer) -> tuple[int, int]:
    """Natural viewing in waypoint mode: (floor dwells, waypoints sent)."""
    m, sel = _floor_machine(peer)
    dwells = 0
    for t, x, y, valid in trace.tolist():
        for e in _feed(m, sel, t, x, y, bool(valid)):
            dwells += 1 if e == "proposed" or not peer.proposal.two_step else 0
    return dwells, sel.confirmed


def deliberate_floor(seed: int, peer: FloorPeer, uv: tuple[float, float] = (0.4, 0.8)) -> tuple[float, float] | None:
    """A deliberate waypoint, closed loop: look at the floor point ``uv`` (camera image), then at
    GO once the marker is there. (seconds until the robot is sent, of them since the last
    proposal), or None (not in 20 s)."""
    lay = default_layout()
    cam = lay.camera
    go = next(t.rect for t in lay.targets if t.name == CONFIRM)
    floor_pt = (cam.x + uv[0] * cam.w, cam.y + uv[1] * cam.h)
    goal = [floor_pt]
    clock = SimClock()
    gaze = SimGaze(lambda _t: goal[0], clock, seed=5000 + seed)
    gaze.connect()
    m, sel = _floor_machine(peer)
    t_prop = 0.0
    try:
        for k in range(1, 401):
            clock.set_us(k * 50_000)
            for g in gaze.read():
                ev = _feed(m, sel, g.t_s, g.x, g.y, g.valid)
                if "sent" in ev:
                    return g.t_s, (g.t_s - t_prop) if peer.proposal.two_step else 0.0
                if "proposed" in ev:
                    t_prop = g.t_s
                goal[0] = (go.x + go.w / 2, go.y + go.h / 2) if sel.pending(g.t_s) is not None else floor_pt
    finally:
        gaze.disconnect()
    return None


def floor_table(traces: list[np.ndarray], minutes: float) -> None:
    total_min = minutes * len(traces)
    print("\nthe floor in waypoint mode (same traces); goal: <= 1 confirmed unintended waypoint per 10 min")
    hdr = (
        f"{'floor':<12} {'radius':>6} {'two-step':>8} {'proposals/10min':>15} {'confirmed/10min':>15} "
        f"{'worst seed':>10} {'deliberate ok':>13} {'deliberate median':>17} {'of it GO':>8}"
    )
    print(hdr)
    print("-" * len(hdr))
    for peer in FLOOR_PEERS:
        res = [run_floor(t, peer) for t in traces]
        dwells = sum(d for d, _ in res)
        sent = sum(s for _, s in res)
        worst = max(s for _, s in res) * 10.0 / minutes
        times = [deliberate_floor(k, peer) for k in range(len(traces))]
        ok = [t for t in times if t is not None]
        med = f"{float(np.median([a for a, _ in ok])):.2f} s" if ok else "-"
        go = f"{float(np.median([b for _, b in ok])):.2f} s" if ok else "-"
        print(
            f"{peer.name:<12} {peer.dwell.point_radius:>6.4f} {'yes' if peer.proposal.two_step else 'no':>8} "
            f"{dwells * 10.0 / total_min:>15.2f} {sent * 10.0 / total_min:>15.2f} {worst:>10.1f} "
            f"{len(ok):>6}/{len(times):<6} {med:>17} {go:>8}"
        )


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("--minutes", type=float, default=10.0, help="simulated minutes per seed (default 10)")
    ap.add_argument("--seeds", type=int, default=6, help="seeds (default 6)")
    args = ap.parse_args()
    traces = [gaze_trace(s, args.minutes) for s in range(args.seeds)]
    total_min = args.minutes * args.seeds
    n_samples = sum(len(t) for t in traces)
    print(
        f"natural viewing while driving: {args.seeds} seeds x {args.minutes:g} min = {total_min:g} min, "
        f"{n_samples} gaze samples at {RATE_HZ:g} Hz"
    )
    hdr = (
        f"{'config':<11} {'lock-on':>7} {'dwell':>6} {'STOP':>5} {'false/10min':>11} {'STOP/10min':>10} "
        f"{'worst seed':>10} {'floor/10min':>11} {'deliberate':>10} {'us/sample':>9}"
    )
    print(hdr)
    print("-" * len(hdr))
    for peer in PEERS:
        cfg = peer.config
        lean = [run(t, cfg, waypoint_mode=False) for t in traces]
        way = [run(t, cfg, waypoint_mode=True) for t in traces]
        buttons = [sum(v for k, v in c.items() if k != "floor") for c, _, _ in lean]
        stops = sum(c.get("stop", 0) for c, _, _ in lean)
        floors = sum(c.get("floor", 0) for c, _, _ in way)
        cpu = sum(s for _, s, _ in lean)
        per10 = 10.0 / total_min
        worst = max(buttons) * 10.0 / args.minutes
        print(
            f"{peer.name:<11} {cfg.lock_on_ms:>5.0f}ms {cfg.dwell_ms:>4.0f}ms {cfg.stop_dwell_ms:>3.0f}ms "
            f"{sum(buttons) * per10:>11.2f} {stops * per10:>10.2f} {worst:>10.1f} {floors * per10:>11.1f} "
            f"{cfg.lock_on_ms + cfg.dwell_ms:>8.0f}ms {1e6 * cpu / n_samples:>9.2f}"
        )
    lost = sum(run(t, PEERS[0].config, False)[2] for t in traces)
    print(
        f"gaze lost (> 150 ms without a valid sample: blinks) {lost * 10.0 / total_min:.1f} times per 10 min; "
        f"goal: <= 1 false activation per 10 min (all buttons, lean mode)"
    )
    floor_table(traces, args.minutes)


if __name__ == "__main__":
    main()
