"""The session report: one self-contained HTML file (figures inlined as PNG, no network).

For the team running the session: how well the line was traced (lateral deviation statistics,
departures, completion, collisions), the trajectory over the room, the operator's centre of
gravity and its spectrum (tremor shows as a peak), the belt's intensities, the wheel commands,
the calibration, the events, and — when the cognitive platform and SLAM ran — their figures.
"""

from __future__ import annotations

import base64
import contextlib
import gc
import html
import io
import logging
import math
import os
from collections.abc import Callable, Iterator, Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np

__all__ = ["Figure", "GazeAnalysis", "fixed_layout", "html_page", "png", "rows_table", "write_html", "write_report"]

Figure = Callable[[Any], None]  # draws into a matplotlib Figure

log = logging.getLogger(__name__)


def fixed_layout(fig: Any) -> None:
    """Margins in inches instead of a layout engine. The tight layout measured every text of a
    figure with a full extra draw (half the report's CPU time); these margins fit the report's
    figures: room on the left for a two-line y label, on the right for a colour bar's or twin
    axis' label, at the top for a title (and a suptitle)."""
    w_in, h_in = fig.get_size_inches()
    right_in = 0.25
    for ax in fig.axes:
        if getattr(ax, "_colorbar", None) is not None or ax.yaxis.get_label_position() == "right":
            right_in = 0.8
    top_in = 0.75 if getattr(fig, "_suptitle", None) is not None else 0.4
    fig.subplots_adjust(
        left=0.9 / w_in, right=1.0 - right_in / w_in, bottom=0.6 / h_in, top=1.0 - top_in / h_in, wspace=0.3
    )


def png(fig: Any) -> str:
    """A matplotlib figure as base64 PNG (for ``<img src="data:image/png;base64,...">``); closes it.
    A figure without a layout engine gets ``fixed_layout``."""
    buf = io.BytesIO()
    if fig.get_layout_engine() is None:
        fixed_layout(fig)
    # zlib level 3 instead of PIL's 6: a third of the encoding time for ~10 % larger images
    fig.savefig(buf, format="png", dpi=90, pil_kwargs={"compress_level": 3})
    import matplotlib.pyplot as plt

    plt.close(fig)
    return base64.b64encode(buf.getvalue()).decode()


_png = png

_STYLE = """body{font-family:system-ui,sans-serif;max-width:1100px;margin:2em auto;color:#222}
table{border-collapse:collapse}td,th{border:1px solid #ccc;padding:3px 8px;font-size:14px;text-align:left}
img{max-width:100%}h1{margin-bottom:0}.sub{color:#666;margin-top:4px}"""


def html_page(title: str, body: str) -> str:
    """The one page every report is: a self-contained HTML document (no network)."""
    return f"""<!doctype html>
<html lang="en"><head><meta charset="utf-8"><title>{html.escape(title)}</title>
<style>{_STYLE}</style></head><body>
{body}
</body></html>"""


def rows_table(rows: list[tuple[str, Any]]) -> str:
    """``<table>`` of (name, value) rows; values are HTML (escape them before)."""
    return "<table>" + "".join(f"<tr><th>{html.escape(k)}</th><td>{v}</td></tr>" for k, v in rows) + "</table>"


def figures_html(figs: list[tuple[str, str]]) -> str:
    return "".join(
        f'<h2>{html.escape(title)}</h2><img alt="{html.escape(title)}" src="data:image/png;base64,{b64}">'
        for title, b64 in figs
    )


def write_html(path: str | Path, doc: str) -> Path:
    """Write a report atomically (a reader never sees half a file)."""
    out = Path(path)
    tmp = out.with_suffix(".tmp")
    tmp.write_text(doc, encoding="utf-8")
    tmp.replace(out)
    return out


def _room(ax, scenario) -> None:
    from matplotlib.patches import Circle, Polygon

    w = np.asarray(scenario.walls)
    ax.add_patch(Polygon(w, closed=True, fill=False, lw=2, ec="#444"))
    for ob in scenario.obstacles:
        if hasattr(ob, "radius_m"):
            ax.add_patch(Circle((ob.x_m, ob.y_m), ob.radius_m, fc="#bbb", ec="#666"))
        else:
            ax.add_patch(Polygon(np.asarray(ob.points), closed=True, fc="#bbb", ec="#666"))
    for sp in getattr(scenario, "spots", ()):
        ax.add_patch(Circle((sp.x_m, sp.y_m), sp.radius_m, fc="#222", alpha=0.5))
        ax.annotate(sp.kind, (sp.x_m, sp.y_m), fontsize=7, ha="center", va="bottom")
    pts = np.asarray(scenario.line.points)
    ax.plot(
        np.r_[pts[:, 0], pts[0, 0]], np.r_[pts[:, 1], pts[0, 1]], color="#e02020", lw=3, alpha=0.6, label="red line"
    )
    ax.set_aspect("equal")
    ax.set_xlabel("x [m]")
    ax.set_ylabel("y [m]")


def _fmt(v: Any, unit: str = "", scale: float = 1.0, nd: int = 1) -> str:
    if v is None or (isinstance(v, float) and not math.isfinite(v)):
        return "—"
    return f"{v * scale:.{nd}f}{unit}"


@dataclass(frozen=True)
class GazeAnalysis:
    """What the report shows of the gaze while driving; computed by whoever holds the analysis
    (``SessionResult.gaze_analysis()``, ``nodes/``), so this module imports no ``perceive/``."""

    fixations: list[Any]  # msgs.Fixation
    attentional_points: list[Any]  # perceive.gaze.AttentionalPoint: .x, .y, .weight_s
    dwell: np.ndarray  # (12, 16) dwell heat map over the display


def _gaze(result: Any) -> GazeAnalysis | None:
    fn = getattr(result, "gaze_analysis", None)
    return fn() if callable(fn) else None


def _fixations(result: Any) -> list[Any]:
    g = _gaze(result)
    return g.fixations if g is not None else []


def _assist_rows(result: Any) -> list[tuple[str, str]]:
    """The robot's obstacle assistance: its level, the minimum clearance, its slow-downs and stops."""
    m = result.metrics
    level = getattr(m, "assist_level", None)
    if level is None:
        return []
    mc = m.min_clearance_m
    clear = f"{mc * 100:.1f} cm" if math.isfinite(mc) else "— (no obstacle within the horizon)"
    return [
        ("obstacle assistance", html.escape(str(level))),
        ("minimum clearance in the direction of travel", clear),
        ("assisted slow-downs / stops", f"{m.assist_slow_downs} / {m.assist_stops}"),
    ]


def _gaze_rows(result: Any) -> list[tuple[str, str]]:
    m = result.metrics
    if not m.gaze:
        return []
    fx = _fixations(result)
    valid = np.mean([g.valid for g in m.gaze]) * 100
    if not fx:
        return [("gaze", f"{len(m.gaze)} samples, {valid:.0f} % valid, no fixations")]
    dur = np.array([f.end_s - f.start_s for f in fx]) * 1000
    return [
        (
            "gaze fixations (I-VT) while driving",
            f"{len(fx)}, median {np.median(dur):.0f} ms; {valid:.0f} % of samples valid",
        )
    ]


def _gaze_figures(result: Any, plt) -> list[tuple[str, str]]:
    m = result.metrics
    g = _gaze(result)
    if g is None or not g.fixations:
        return []
    fig, ax = plt.subplots(figsize=(7, 5.2))
    frame = m.last_frame
    if frame is not None and getattr(frame, "jpeg", None):
        import simplejpeg

        ax.imshow(simplejpeg.decode_jpeg(frame.jpeg, colorspace="RGB"), extent=(0, 1, 1, 0))
    heat = g.dwell
    ax.imshow(heat, extent=(0, 1, 1, 0), cmap="hot", alpha=0.45, interpolation="bilinear")
    pts = g.attentional_points
    if pts:
        xs = [p.x for p in pts]
        ys = [p.y for p in pts]
        ws = np.array([p.weight_s for p in pts], dtype=float)
        ax.scatter(xs, ys, s=20 + 400 * ws / ws.max(), facecolors="none", edgecolors="cyan", lw=0.8)
    ax.set_xlim(0, 1)
    ax.set_ylim(1, 0)
    ax.set_aspect(0.75)
    ax.set_title("Where the operator looked on the display while driving (I-VT fixations, dwell)")
    return [("Gaze on the display", _png(fig))]


def _slam_error(result: Any) -> tuple[Any, dict[str, float], dict[str, float]]:
    from pacavatar.record.metrics import to_world, trajectory_error

    m = result.metrics
    P = m.pose_array()
    start = tuple(m.scenario.start_xy_theta)
    truth = P[:, :4] if len(P) else np.zeros((0, 4))
    slam = to_world(np.asarray(m.slam_pose, dtype=float).reshape(-1, 4), start)
    odom = to_world(np.asarray(m.odom, dtype=float).reshape(-1, 4), start)
    return slam, trajectory_error(slam, truth), trajectory_error(odom, truth)


def _slam_rows(result: Any) -> list[tuple[str, str]]:
    m = result.metrics
    if not m.slam_pose:
        return []
    _, es, eo = _slam_error(result)
    return [
        ("SLAM trajectory error (RMS / max)", f"{es['rms_m'] * 100:.1f} / {es['max_m'] * 100:.1f} cm"),
        ("wheel-odometry error (RMS / max)", f"{eo['rms_m'] * 100:.1f} / {eo['max_m'] * 100:.1f} cm"),
    ]


def _grid_extent(grid: Any, start: tuple[float, float, float]) -> tuple[np.ndarray, Any]:
    """The SLAM grid as an RGB image in the world frame (rotated by the start pose)."""
    from matplotlib.transforms import Affine2D

    d = np.asarray(grid.data)
    img = np.full(d.shape + (3,), 0.75)
    img[(d >= 0) & (d <= 25)] = 1.0
    img[d >= 65] = 0.1
    h, w = d.shape
    ox, oy = grid.origin_xy
    res = grid.resolution_m
    tr = Affine2D().scale(res).translate(ox, oy).rotate(start[2]).translate(start[0], start[1])
    return img, tr


def _slam_figures(result: Any, plt) -> list[tuple[str, str]]:
    m = result.metrics
    if m.slam_map is None:
        return []
    start = tuple(m.scenario.start_xy_theta)
    slam, es, eo = _slam_error(result)
    P = m.pose_array()
    fig, axs = plt.subplots(1, 2, figsize=(12, 5.2))
    img, tr = _grid_extent(m.slam_map.grid, start)
    h, w = img.shape[:2]
    axs[0].imshow(img, origin="lower", extent=(0, w, 0, h), transform=tr + axs[0].transData, interpolation="nearest")
    axs[0].plot(slam[:, 1], slam[:, 2], "b-", lw=1, label=f"SLAM (RMS error {es['rms_m'] * 100:.1f} cm)")
    od = np.asarray(m.odom, dtype=float).reshape(-1, 4)
    if len(od):
        from pacavatar.record.metrics import to_world

        ow = to_world(od, start)
        axs[0].plot(ow[:, 1], ow[:, 2], color="orange", lw=0.8, label=f"wheel odometry ({eo['rms_m'] * 100:.1f} cm)")
    if len(P):
        axs[0].plot(P[:, 1], P[:, 2], "g--", lw=0.8, label="ground truth")
    axs[0].set_title("SLAM map (in the world frame) and trajectories")
    axs[0].legend(fontsize=7, loc="upper right")
    axs[0].set_aspect("equal")
    wall = np.asarray(m.scenario.walls)
    axs[0].set_xlim(wall[:, 0].min() - 0.5, wall[:, 0].max() + 0.5)
    axs[0].set_ylim(wall[:, 1].min() - 0.5, wall[:, 1].max() + 0.5)
    true_map = getattr(result, "true_map", None)
    if true_map is not None:
        g, origin, res = true_map
        gh, gw = np.asarray(g).shape
        axs[1].imshow(
            np.asarray(g) > 50,
            origin="lower",
            cmap="gray_r",
            extent=(origin[0], origin[0] + gw * res, origin[1], origin[1] + gh * res),
        )
        axs[1].set_title("The world's true map")
        axs[1].set_aspect("equal")
    return [("SLAM", _png(fig))]


def _edges(ax, nodes: np.ndarray, edges: np.ndarray) -> None:
    """A graph's edges as one LineCollection (one artist, not one per edge)."""
    from matplotlib.collections import LineCollection

    e = np.asarray(edges, dtype=np.int64).reshape(-1, 2)
    if len(e) and len(nodes):
        segments = np.stack([nodes[e[:, 0]], nodes[e[:, 1]]], axis=1)  # (n, 2, 2)
        # matplotlib documents an (n, points, 2) array for segments; its stub names only Sequence
        ax.add_collection(LineCollection(segments, colors="#2a2", linewidths=0.7))  # type: ignore[arg-type]


def _cognition_rows(result: Any) -> list[tuple[str, str]]:
    """The coding regime of the spiking network and the prediction scores (``learn/``)."""
    cog = result.cognition
    if cog is None or not hasattr(cog, "platform"):
        return []
    dt = 1.0 / result.config.session.control_rate_hz
    a = cog.platform.activity(dt)
    rows: list[tuple[str, str]] = []
    if a["steps"]:
        for pop in ("perceptual", "action"):
            code = "place" if pop == "perceptual" else "lean"
            rows.append((
                f"{pop} neurons while driving",
                (f"{a[pop + '_active_fraction'] * 100:.2f} % active per step, {a[pop + '_rate_hz']:.2f} Hz mean rate, "
                 f"{a[pop + '_coded_share'] * 100:.0f} % of spikes from the {code}-coded neurons"),
            ))  # fmt: skip
    sc = cog.prediction_scores()
    if sc["n_scored"]:
        rows.append((
            "lean prediction RMSE (1-s mean lean ahead)",
            (f"association {sc['prediction_rmse']:.3f} · constant {sc['constant_rmse']:.3f} · "
             f"k-NN {sc['knn_rmse']:.3f} ({sc['n_scored']} held-out instants)"),
        ))  # fmt: skip
    tau = cog.reaction.reaction_s
    rows.append(("operator response time (calibration)", _fmt(tau, " s", 1.0, 2)))
    rows.append(("attentional points (gaze fixations on the floor)", str(cog.n_attentional_points)))
    return rows


def _perceptual_gng_figures(result: Any, plt: Any) -> list[tuple[str, str]]:
    """The perceptual GNG on the map at several moments (Fig. 10)."""
    cog = result.cognition
    if cog is None or not getattr(cog, "snapshots", None):
        return []
    out: list[tuple[str, str]] = []
    snaps = cog.snapshots
    m = result.metrics
    start = tuple(m.scenario.start_xy_theta)
    from pacavatar.record.metrics import to_world

    # Fig. 10: the perceptual GNG on the map, with the robot, at several moments.
    fig, axs = plt.subplots(1, len(snaps), figsize=(4.2 * len(snaps), 4.2), squeeze=False)
    for ax, (t, snap, place, smap) in zip(axs[0], snaps):
        nodes = snap["perceptual_nodes"]
        if cog.map_source == "slam":
            if smap is not None:  # the map as it was at that moment: it grows with exploration
                img, tr = _grid_extent(smap.grid, start)
                hh, ww = img.shape[:2]
                ax.imshow(
                    img,
                    origin="lower",
                    extent=(0, ww, 0, hh),
                    transform=tr + ax.transData,
                    interpolation="nearest",
                    alpha=0.6,
                )
            nodes = (
                to_world(np.c_[np.zeros(len(nodes)), nodes, np.zeros(len(nodes))], start)[:, 1:3]
                if len(nodes)
                else nodes
            )
            place = None if place is None else to_world(np.array([[0.0, place[0], place[1], 0.0]]), start)[0, 1:3]
        else:
            _room(ax, m.scenario)
        _edges(ax, nodes, snap["perceptual_edges"])
        if len(nodes):
            ax.plot(nodes[:, 0], nodes[:, 1], "o", color="#2a2", ms=3)
        if place is not None:
            ax.plot(place[0], place[1], "o", color="#22f", ms=9)
        ax.set_title(f"t = {t:.0f} s: {len(nodes)} nodes", fontsize=9)
        ax.set_aspect("equal")
        wall = np.asarray(m.scenario.walls)
        ax.set_xlim(wall[:, 0].min() - 0.3, wall[:, 0].max() + 0.3)
        ax.set_ylim(wall[:, 1].min() - 0.3, wall[:, 1].max() + 0.3)
    fig.suptitle("Perceptual system: GNG over the map's free space (Fig. 10)")
    out.append(("Perceptual GNG (Fig. 10)", _png(fig)))
    return out


def _action_gng_figures(result: Any, plt: Any) -> list[tuple[str, str]]:
    """The action GNG in centre-of-gravity space (Fig. 11)."""
    cog = result.cognition
    if cog is None or not getattr(cog, "snapshots", None):
        return []
    out: list[tuple[str, str]] = []
    snaps = cog.snapshots
    m = result.metrics
    # Fig. 11: the action GNG in centre-of-gravity space.
    C = m.cog_array()
    fig, axs = plt.subplots(1, len(snaps), figsize=(3.6 * len(snaps), 3.6), squeeze=False)
    for ax, (t, snap, _place, _map) in zip(axs[0], snaps):
        sel = (C[:, 0] <= t) & (C[:, 0] >= (m.drive_t0 or 0)) & (C[:, 5] > 0) if len(C) else np.zeros(0, bool)
        if sel.any():
            ax.plot(C[sel, 3], C[sel, 4], ",", color="#999", alpha=0.4)
        nodes = snap["action_nodes"]
        _edges(ax, nodes, snap["action_edges"])
        if len(nodes):
            ax.plot(nodes[:, 0], nodes[:, 1], "o", color="#2a2", ms=3)
        ax.set_xlim(-1.05, 1.05)
        ax.set_ylim(-1.05, 1.05)
        ax.set_aspect("equal")
        ax.set_xlabel("lean right (nx)")
        ax.set_ylabel("lean forward (ny)")
        ax.set_title(f"t = {t:.0f} s: {len(nodes)} nodes", fontsize=9)
    fig.suptitle("Action system: GNG over the operator's centre of gravity (Fig. 11)")
    out.append(("Action GNG (Fig. 11)", _png(fig)))
    return out


def _network_figures(result: Any, plt: Any) -> list[tuple[str, str]]:
    """The spike raster and the association weights, at the end."""
    cog = result.cognition
    if cog is None or not getattr(cog, "snapshots", None):
        return []
    out: list[tuple[str, str]] = []
    snaps = cog.snapshots
    # The spike raster and the association weights, at the end.
    t_end, snap, _, _ = snaps[-1]
    rt, rid = snap["raster_t_s"], snap["raster_neuron_id"]
    ids = snap["neuron_ids"]
    groups = snap["neuron_groups"]
    fig, axs = plt.subplots(1, 2, figsize=(12, 4.2), gridspec_kw={"width_ratios": [1.6, 1]})
    if len(rt):
        order = {int(n): i for i, n in enumerate(ids[np.argsort(groups, kind="stable")])}
        sel = rt >= max(rt.min(), t_end - 20.0)
        y = np.array([order.get(int(n), -1) for n in rid[sel]])
        g = {int(n): int(gr) for n, gr in zip(ids, groups)}
        col = ["#2a2" if g.get(int(n), 0) == 0 else "#c33" for n in rid[sel]]
        axs[0].scatter(rt[sel], y, s=2, c=col)
        axs[0].set_xlabel("time [s]")
        axs[0].set_ylabel("neuron (perceptual green, action red)")
    axs[0].set_title("Spike raster, last 20 s")
    W = np.asarray(snap["weights"])
    pn, an = snap["perceptual_neurons"], snap["action_neurons"]
    idx = {int(n): i for i, n in enumerate(ids)}
    if len(pn) and len(an) and W.size:
        pi = [idx[int(n)] for n in pn if int(n) in idx]
        ai = [idx[int(n)] for n in an if int(n) in idx]
        block = W[np.ix_(pi, ai)]
        im = axs[1].imshow(block, aspect="auto", cmap="viridis", interpolation="nearest")
        fig.colorbar(im, ax=axs[1])
        axs[1].set_xlabel("action node")
        axs[1].set_ylabel("perceptual node")
    axs[1].set_title("Association weights perceptual → action")
    out.append(("Spiking network and association", _png(fig)))
    return out


def _learning_figures(result: Any, plt: Any) -> list[tuple[str, str]]:
    """Prediction confidence and network size over time."""
    cog = result.cognition
    if cog is None or not getattr(cog, "snapshots", None):
        return []
    out: list[tuple[str, str]] = []
    # Prediction confidence and network size over time.
    T = np.asarray(cog.trace, dtype=float).reshape(-1, 6)
    if len(T):
        fig, ax = plt.subplots(figsize=(9, 2.6))
        ax.plot(T[:, 0], T[:, 3], label="prediction confidence")
        ax2 = ax.twinx()
        ax2.plot(T[:, 0], T[:, 4], "g--", lw=0.8, label="perceptual nodes")
        ax2.plot(T[:, 0], T[:, 5], "r--", lw=0.8, label="action nodes")
        ax.set_xlabel("time [s]")
        ax.set_ylabel("confidence")
        ax2.set_ylabel("nodes")
        ax.legend(loc="upper left", fontsize=7)
        ax2.legend(loc="lower right", fontsize=7)
        ax.set_title("What the platform has learned over the session")
        out.append(("Learning over time", _png(fig)))
    return out


def _trajectory_figures(result: Any, plt: Any) -> list[tuple[str, str]]:
    """1. Trajectory over the room and the line."""
    m = result.metrics
    P = m.pose_array()
    t0 = m.drive_t0 if m.drive_t0 is not None else 0.0
    out: list[tuple[str, str]] = []
    fig, ax = plt.subplots(figsize=(7, 6))
    _room(ax, m.scenario)
    if len(P):
        drive = P[:, 0] >= t0
        sca = ax.scatter(P[drive, 1], P[drive, 2], c=P[drive, 0], s=2, cmap="viridis", label="robot (ground truth)")
        fig.colorbar(sca, ax=ax, label="time [s]")
        ax.plot(P[0, 1], P[0, 2], "bo", ms=8, label="start")
    for ev in m.events:
        if ev.kind == "world.collision" and "x_m" in ev.data:
            ax.plot(ev.data["x_m"], ev.data["y_m"], "kx", ms=9)
    ax.legend(loc="upper right", fontsize=8)
    ax.set_title("Trajectory over the line")
    out.append(("Trajectory", _png(fig)))
    return out


def _deviation_figures(result: Any, plt: Any) -> list[tuple[str, str]]:
    """2. Lateral deviation over time."""
    m = result.metrics
    P = m.pose_array()
    t0 = m.drive_t0 if m.drive_t0 is not None else 0.0
    out: list[tuple[str, str]] = []
    if len(P):
        fig, ax = plt.subplots(figsize=(9, 3))
        drive = P[:, 0] >= t0
        ax.plot(P[drive, 0], P[drive, 4] * 100, lw=0.8)
        for y in (-10, -5, 5, 10):
            ax.axhline(y, color="#e02020" if abs(y) == 10 else "#f0a0a0", lw=0.6, ls="--")
        ax.set_xlabel("time [s]")
        ax.set_ylabel("lateral deviation [cm]\n(left of travel +)")
        ax.set_title("Lateral deviation from the line")
        out.append(("Lateral deviation", _png(fig)))
    return out


def _cog_figures(result: Any, plt: Any) -> list[tuple[str, str]]:
    """3. Centre of gravity trace and 2-D, and its spectrum."""
    m = result.metrics
    C = m.cog_array()
    t0 = m.drive_t0 if m.drive_t0 is not None else 0.0
    out: list[tuple[str, str]] = []
    if len(C):
        valid = C[:, 5] > 0
        fig, axs = plt.subplots(1, 2, figsize=(11, 3.6), gridspec_kw={"width_ratios": [2.2, 1]})
        axs[0].plot(C[valid, 0], C[valid, 1] * 100, lw=0.5, label="x (right +)")
        axs[0].plot(C[valid, 0], C[valid, 2] * 100, lw=0.5, label="y (forward +)")
        axs[0].axvline(t0, color="k", ls=":", lw=0.8)
        axs[0].set_xlabel("time [s]")
        axs[0].set_ylabel("centre of gravity [cm]")
        axs[0].legend(fontsize=8)
        axs[0].set_title("Centre of gravity (calibration, then driving)")
        axs[1].plot(C[valid, 1] * 100, C[valid, 2] * 100, lw=0.3)
        axs[1].set_aspect("equal")
        axs[1].set_xlabel("x [cm]")
        axs[1].set_ylabel("y [cm]")
        out.append(("Centre of gravity", _png(fig)))
        fig, ax = plt.subplots(figsize=(9, 3))
        drawn = 0
        for axis, name in ((0, "x"), (1, "y")):
            f, p = m.cog_spectrum(axis, result.config.session.mat_rate_hz)
            if len(f):
                ax.semilogy(f, p, lw=0.9, label=name)
                drawn += 1
        ax.set_xlim(0, 15)
        ax.set_xlabel("frequency [Hz]")
        ax.set_ylabel("PSD [m²/Hz]")
        if drawn:
            ax.legend(fontsize=8)
        else:  # a session that ended during the calibration has no driving to analyse
            ax.text(0.5, 0.5, "no driving recorded", transform=ax.transAxes, ha="center", va="center")
        ax.set_title("Spectrum of the centre of gravity while driving")
        out.append(("CoG spectrum", _png(fig)))
    return out


def _belt_figures(result: Any, plt: Any) -> list[tuple[str, str]]:
    """4. Belt intensities."""
    m = result.metrics
    out: list[tuple[str, str]] = []
    if m.belt:
        T = np.array([b[0] for b in m.belt])
        I = np.stack([b[1] for b in m.belt]).astype(float)
        fig, ax = plt.subplots(figsize=(9, 2.8))
        ax.imshow(
            I.T,
            aspect="auto",
            origin="lower",
            extent=(T[0], T[-1], -0.5, 7.5),
            cmap="magma",
            vmin=0,
            vmax=255,
            interpolation="nearest",
        )
        ax.set_yticks(range(8), ["0 front", "1 FR", "2 right", "3 BR", "4 back", "5 BL", "6 left", "7 FL"], fontsize=7)
        ax.set_xlabel("time [s]")
        ax.set_title("Belt intensities (0-255)")
        out.append(("Belt", _png(fig)))
    return out


def _wheel_figures(result: Any, plt: Any) -> list[tuple[str, str]]:
    """5. Wheel commands: asked vs sent through the safety layer."""
    m = result.metrics
    out: list[tuple[str, str]] = []
    if m.cmd_sent:
        S = np.asarray(m.cmd_sent, dtype=float)
        fig, ax = plt.subplots(figsize=(9, 2.8))
        if m.cmd:
            Q = np.asarray(m.cmd, dtype=float)
            ax.plot(Q[:, 0], Q[:, 1], lw=0.4, alpha=0.5, label="asked R")
            ax.plot(Q[:, 0], Q[:, 2], lw=0.4, alpha=0.5, label="asked L")
        ax.plot(S[:, 0], S[:, 1], lw=0.7, label="sent R")
        ax.plot(S[:, 0], S[:, 2], lw=0.7, label="sent L")
        ax.set_xlabel("time [s]")
        ax.set_ylabel("Drive PWM")
        ax.legend(fontsize=7, ncol=4)
        ax.set_title("Wheel commands (equation (1)) and what the safety layer let through")
        out.append(("Wheel commands", _png(fig)))
    return out


def _sensitivity_figures(result: Any, plt: Any) -> list[tuple[str, str]]:
    """6. Sensitivity over time (gain and dead zone)."""
    m = result.metrics
    out: list[tuple[str, str]] = []
    if m.sensitivity:
        S = np.asarray(m.sensitivity, dtype=float)
        fig, ax = plt.subplots(figsize=(9, 2.6))
        ax.plot(S[:, 0], S[:, 1], lw=0.7, label="gain")
        ax.plot(S[:, 0], S[:, 2], lw=0.7, label="dead zone")
        ax.plot(S[:, 0], S[:, 3], lw=0.7, label="smoothing")
        ax.set_xlabel("time [s]")
        ax.legend(fontsize=8)
        ax.set_title("Interface sensitivity over time")
        out.append(("Sensitivity", _png(fig)))
    return out


FigureJob = Callable[[Any, Any], list[tuple[str, str]]]
"""``job(result, plt) -> [(title, base64 PNG), ...]``: one section of the report's figures."""

_FORK_JOBS: tuple[Sequence[FigureJob], Any] | None = None  # (jobs, result) handed to a forked worker


def _draw_in_child(indices: list[int]) -> list[list[tuple[str, str]]]:
    assert _FORK_JOBS is not None
    jobs, result = _FORK_JOBS
    import matplotlib.pyplot as plt

    return [jobs[i](result, plt) for i in indices]


def _child_main(send: Any, indices: list[int]) -> None:
    """The forked worker: draw, send the figures (or the error) and leave at once. The signal
    handlers the parent installed (a program's clean shutdown on SIGTERM) are put back to the
    defaults, so the parent can always end it; ``os._exit`` skips the parent's atexit hooks and
    the threads it did not inherit."""
    import signal

    signal.signal(signal.SIGTERM, signal.SIG_DFL)
    signal.signal(signal.SIGINT, signal.SIG_IGN)  # Ctrl-C is the parent's to handle
    code = 0
    try:
        send.send(("ok", _draw_in_child(indices)))
    except BaseException as exc:  # noqa: BLE001 - whatever it is, the parent draws this share
        code = 1
        try:
            send.send(("error", repr(exc)))
        except BaseException:  # noqa: BLE001 - the pipe is gone: the exit code says it
            pass
    finally:
        os._exit(code)


def _can_fork() -> bool:
    """A forked worker is useful only with a second core, and safe only when every other thread
    of this process is a daemon thread (a progress bar's monitor, a camera's frame thread: idle
    helpers, none of them holding a lock the worker takes; a thread the program waits for might)."""
    import multiprocessing
    import os
    import threading

    cores = len(os.sched_getaffinity(0)) if hasattr(os, "sched_getaffinity") else (os.cpu_count() or 1)
    others = [t for t in threading.enumerate() if t is not threading.current_thread()]
    return cores > 1 and all(t.daemon for t in others) and "fork" in multiprocessing.get_all_start_methods()


def draw_figures(
    result: Any, jobs: Sequence[FigureJob], plt: Any, parallel: bool = True, child_from: int | None = None
) -> list[tuple[str, str]]:
    """Run the figure ``jobs`` in order and return their figures in order. With ``parallel`` (and
    a second core, see ``_can_fork``) one forked worker draws ``jobs[child_from:]`` (default: the
    second half) while this process draws the rest; if the worker fails, this process draws its
    share too. The figures are the same either way."""
    global _FORK_JOBS
    split = len(jobs) // 2 if child_from is None else child_from
    theirs: list[list[tuple[str, str]]] | None = None
    if parallel and 0 < split < len(jobs) and _can_fork():
        import multiprocessing

        _FORK_JOBS = (jobs, result)
        ctx = multiprocessing.get_context("fork")
        recv, send = ctx.Pipe(duplex=False)
        child = ctx.Process(target=_child_main, args=(send, list(range(split, len(jobs)))), daemon=True)
        try:
            child.start()
            send.close()
            mine = [job(result, plt) for job in jobs[:split]]
            try:
                if not recv.poll(600):
                    raise TimeoutError("no figures within 600 s")
                kind, payload = recv.recv()
                if kind != "ok":
                    raise RuntimeError(payload)
                theirs = payload
            except Exception as exc:  # noqa: BLE001 - any failure of the worker: draw its share here
                log.warning("report: the figure worker failed (%s); drawing its figures here", exc)
        finally:
            _FORK_JOBS = None
            recv.close()
            child.join(5.0)
            if child.is_alive():  # never left waiting on it
                child.kill()
                child.join()
    else:
        mine, split = [], 0
    if theirs is None:
        theirs = [job(result, plt) for job in jobs[split:]]
    return [f for group in mine + theirs for f in group]


SESSION_FIGURES: tuple[FigureJob, ...] = (
    _trajectory_figures,
    _deviation_figures,
    _cog_figures,
    _belt_figures,
    _wheel_figures,
    _sensitivity_figures,
    # the worker's share by default (about half the drawing time; this process also builds the tables)
    _gaze_figures,
    _slam_figures,
    _perceptual_gng_figures,
    _action_gng_figures,
    _network_figures,
    _learning_figures,
)
CHILD_FROM = 6


FAST_RC: dict[Any, Any] = {"axes.titley": 1.0}
"""Matplotlib settings of the report's figures that change no pixel. ``axes.titley`` None (the
default) moves each title above top tick labels or a y offset text, measuring every tick label of
the axes and its siblings at each draw (a fifth of the drawing time); the report's axes have
neither, so the title stays at 1.0 either way and the PNG bytes are the same."""


@contextlib.contextmanager
def _frozen_heap() -> Iterator[None]:
    """The session's objects (hundreds of thousands of messages and samples) out of the garbage
    collector's sight while the figures are drawn: its full collections then scan only the
    figures' objects (they cost a tenth of the report's CPU), and a forked worker does not touch,
    and so copy, the parent's pages (``gc.freeze``, which Python documents for this)."""
    gc.freeze()
    try:
        yield
    finally:
        gc.unfreeze()


def write_report(
    path: str | Path, result: Any, extra_sections: list[tuple[str, str]] | None = None, parallel: bool = True
) -> Path:
    """Write the HTML report of a ``SessionResult``; returns the path. ``parallel``: draw half of
    the figures in a forked worker (``draw_figures``)."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    m = result.metrics
    sc = m.scenario
    cfg = result.config
    score = m.score
    with matplotlib.rc_context(FAST_RC), _frozen_heap():
        figs = draw_figures(result, SESSION_FIGURES, plt, parallel=parallel, child_from=CHILD_FROM)

    rows = []
    if score is not None:
        rows = [
            ("mean |deviation|", _fmt(score.mean_abs_m, " cm", 100)),
            ("RMS deviation", _fmt(score.rms_m, " cm", 100)),
            ("p95 deviation", _fmt(score.p95_m, " cm", 100)),
            ("max deviation", _fmt(score.max_m, " cm", 100)),
            ("time within 5 cm", _fmt(score.within_5cm_pct, " %")),
            ("time within 10 cm", _fmt(score.within_10cm_pct, " %")),
            ("line departures (> 10 cm)", str(score.departures)),
            (
                "lap completion time",
                _fmt(score.completion_time_s, " s") if score.completion_time_s else "not completed",
            ),
            ("progress along the course", _fmt(score.progress_pct, " % of a lap")),
            ("collisions", str(score.collisions)),
            ("distance driven", _fmt(score.distance_m, " m", 1, 2)),
        ]
    # issue 12: the tested tremor (record/tremor.py), not the band's largest bin
    from pacavatar.record.tremor import session_tremor_line

    rows.append(("tremor (3-12 Hz peak above the movement spectrum)", session_tremor_line(m, cfg.session.mat_rate_hz)))
    rows += _assist_rows(result)
    rows += _gaze_rows(result)
    rows += _slam_rows(result)
    rows += _cognition_rows(result)
    rows.append(
        (
            "real-time factor",
            f"{result.real_time_factor:.1f}× ({result.wall_s:.1f} s wall for {result.sim_s:.0f} s simulated)",
        )
    )
    ev_rows = "".join(
        f"<tr><td>{e.t_s:.2f}</td><td>{html.escape(e.kind)}</td><td>{html.escape(e.source)}</td><td>{html.escape(e.detail)}</td></tr>"
        for e in m.events
        if e.kind not in ("session.end",)
    )[:200_000]
    dev_rows = "".join(
        f"<tr><td>{html.escape(k)}</td><td>{html.escape(str(v))}</td></tr>" for k, v in result.devices.items()
    )
    sections = figures_html(figs)
    for title, body in extra_sections or []:
        sections += f"<h2>{html.escape(title)}</h2>{body}"
    s = cfg.session
    rec = html.escape(str(result.mcap_path.name) if result.mcap_path else "none")
    body = f"""<h1>Line-tracing session</h1>
<p class="sub">scenario <b>{html.escape(sc.name)}</b> · profile <b>{html.escape(s.profile)}</b> · seed {s.seed} ·
{s.duration_s:.0f} s simulated · devices: {html.escape(s.devices)} · recording: {rec}</p>
<h2>Score</h2>{rows_table(rows)}
{sections}
<h2>Devices</h2><table>{dev_rows}</table>
<h2>Events</h2><table><tr><th>t [s]</th><th>kind</th><th>source</th><th>detail</th></tr>{ev_rows}</table>"""
    return write_html(path, html_page(f"pacavatar session — {s.profile} seed {s.seed}", body))
