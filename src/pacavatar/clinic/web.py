"""``pacavatar clinic --db URL --port P``: the clinician's web view of the clinic database.

Pages (HTML, everything served from here: no CDN, plots are inline SVG drawn by matplotlib on
the server):

* ``GET /`` the patients: ID, name, sessions, last session;
* ``GET /patients/{id}`` a patient's sessions and the trend of every estimate (value and 95 % CI
  per session), each session linking to its report;
* ``GET /patients/{id}/summary`` a printable one-page summary (print CSS, A4);
* ``GET /sessions/{n}/report`` the session's HTML report (the file recorded with it);
* ``GET /api/patients/{id}/assess`` the same JSON as ``pacavatar patients assess ID --json``.

Read-only. It binds to 127.0.0.1 by default and refuses a non-loopback address without
``--insecure``; ``WebGuard`` (``ui/webguard.py``, the operator display's rules) checks the Host of
every request (so a DNS-rebinding page cannot read patient data) and the Origin and per-run token
of anything state-changing (there is nothing state-changing here, so every POST is refused).
"""

from __future__ import annotations

import argparse
import html
import io
import signal
import sys
import threading
from pathlib import Path
from typing import Any

from pacavatar.clinic import db
from pacavatar.clinic.assessment import ESTIMATE_KEYS, UNITS

__all__ = ["create_app", "main", "trend_svg"]

PLOT_KEYS = (*ESTIMATE_KEYS, "steering_consistency")
LABELS = {
    "tremor_hz": "Tremor frequency",
    "tremor_amplitude_m": "Tremor amplitude",
    "rom_forward_m": "Range forward",
    "rom_back_m": "Range back",
    "rom_left_m": "Range left",
    "rom_right_m": "Range right",
    "sway_rms_m": "Postural sway (RMS)",
    "reaction_time_s": "Reaction time",
    "steering_consistency": "Steering consistency",
}

CSS = """
body { font-family: system-ui, sans-serif; margin: 1.5rem; color: #111; }
h1 { font-size: 1.5rem; } h2 { font-size: 1.15rem; margin-top: 1.5rem; }
table { border-collapse: collapse; margin: .5rem 0; }
th, td { border-bottom: 1px solid #ccc; padding: .25rem .6rem; text-align: left; font-size: .9rem; }
td.num { text-align: right; font-variant-numeric: tabular-nums; }
nav a { margin-right: 1rem; }
.plots { display: grid; grid-template-columns: repeat(auto-fill, minmax(300px, 1fr)); gap: .5rem; }
.plot { border: 1px solid #ddd; padding: .25rem; } .plot svg { width: 100%; height: auto; }
.note { color: #555; font-size: .85rem; }
@media print {
  @page { size: A4; margin: 12mm; }
  body { margin: 0; font-size: 10pt; } nav, .noprint { display: none; }
  .plots { grid-template-columns: repeat(3, 1fr); gap: 2mm; } .plot { break-inside: avoid; border: none; }
  h1 { font-size: 14pt; } h2 { font-size: 11pt; margin-top: 3mm; } th, td { padding: 1px 4px; font-size: 8.5pt; }
}
"""


def _page(title: str, body: str, guard: Any = None) -> str:
    doc = (
        f'<!doctype html><html lang="en"><head><meta charset="utf-8"><title>{html.escape(title)}</title>'
        f'<meta name="viewport" content="width=device-width, initial-scale=1"><style>{CSS}</style></head>'
        f'<body><nav class="noprint"><a href="/">Patients</a></nav>{body}</body></html>'
    )
    return guard.inject(doc) if guard is not None else doc


def _fmt(v: Any, unit: str) -> str:
    if v is None:
        return "—"
    if unit == "m":
        return f"{v * 100:.2f} cm"
    if unit == "s":
        return f"{v * 1000:.0f} ms"
    if unit == "Hz":
        return f"{v:.2f} Hz"
    return f"{v:.2f}"


def _est_cell(e: dict[str, Any] | None) -> str:
    if not e:
        return "—"
    unit = e.get("unit", "")
    if e.get("value") is None:
        return html.escape(str(e.get("note") or "—"))
    lo, hi = (e.get("ci95") or [None, None])[:2]
    ci = f" [{_fmt(lo, unit)} – {_fmt(hi, unit)}]" if lo is not None and hi is not None else ""
    return html.escape(_fmt(e["value"], unit) + ci)


def trend_svg(key: str, sessions: list[Any], width_in: float = 3.6, height_in: float = 2.0) -> str:
    """The estimate over the sessions, with its 95 % CI as error bars; inline SVG."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    unit = UNITS[key]
    scale, ulabel = (100.0, "cm") if unit == "m" else (1000.0, "ms") if unit == "s" else (1.0, unit)
    xs, ys, lo, hi, none_x = [], [], [], [], []
    for i, r in enumerate(sessions, start=1):
        e = (r.estimates or {}).get(key) or {}
        v = e.get("value")
        if v is None:
            none_x.append(i)
            continue
        ci = e.get("ci95") or [None, None]
        xs.append(i)
        ys.append(v * scale)
        lo.append(v * scale - (ci[0] * scale if ci[0] is not None else v * scale))
        hi.append((ci[1] * scale if ci[1] is not None else v * scale) - v * scale)
    fig, ax = plt.subplots(figsize=(width_in, height_in), dpi=72)
    try:
        if xs:
            ax.errorbar(xs, ys, yerr=[lo, hi], fmt="o-", ms=3, lw=1, capsize=2, color="#1f5fa8")
        if none_x:
            ax.plot(
                none_x,
                [0] * len(none_x) if not ys else [min(ys)] * len(none_x),
                "x",
                color="#999",
                ms=4,
                label="none" if key.startswith("tremor") else "not estimated",
            )
            ax.legend(fontsize=7, loc="best", frameon=False)
        ax.set_title(f"{LABELS[key]} ({ulabel})", fontsize=9)
        ax.set_xlabel("session", fontsize=8)
        ax.tick_params(labelsize=7)
        ax.set_xlim(0.5, max(1, len(sessions)) + 0.5)
        ax.grid(alpha=0.3)
        fig.tight_layout()
        buf = io.StringIO()
        fig.savefig(buf, format="svg", metadata={"Date": None})
    finally:
        plt.close(fig)
    svg = buf.getvalue()
    return svg[svg.index("<svg") :]


def create_app(engine: Any, guard: Any = None) -> Any:
    from fastapi import FastAPI
    from fastapi.responses import FileResponse, HTMLResponse, JSONResponse
    from starlette.exceptions import HTTPException as StarletteHTTPException

    from pacavatar.clinic import store

    app = FastAPI(title="pacavatar clinic", docs_url=None, redoc_url=None, openapi_url=None)
    if guard is not None:
        guard.install(app)
    lock = threading.Lock()  # matplotlib's pyplot is not thread-safe
    cache: dict[tuple[str, int, int, str], str] = {}

    @app.exception_handler(StarletteHTTPException)
    async def _http_error(request: Any, exc: StarletteHTTPException) -> Any:
        if request.url.path.startswith("/api/"):
            return JSONResponse({"error": str(exc.detail), "status": exc.status_code}, status_code=exc.status_code)
        body = f"<h1>{exc.status_code}</h1><p>{html.escape(str(exc.detail))}</p>"
        return HTMLResponse(_page(str(exc.status_code), body, guard), status_code=exc.status_code)

    def _sessions(pid: str) -> list[Any]:
        try:
            return store.patient_sessions(engine, pid)
        except store.PatientError as exc:
            raise StarletteHTTPException(404, str(exc)) from None

    def _plots(pid: str, rows: list[Any], size: str) -> str:
        w, h = (3.6, 2.0) if size == "full" else (2.6, 1.5)
        out = []
        for k in PLOT_KEYS:
            ck = (pid, len(rows), rows[-1].id if rows else 0, f"{k}:{size}")
            with lock:
                if ck not in cache:
                    cache[ck] = trend_svg(k, rows, w, h)
                svg = cache[ck]
            out.append(f'<div class="plot" data-key="{k}">{svg}</div>')
        return '<div class="plots">' + "".join(out) + "</div>"

    @app.get("/", response_class=HTMLResponse)
    def index() -> str:
        rows = store.list_patients(engine)
        trs = "".join(
            f'<tr><td><a href="/patients/{html.escape(p.id)}">{html.escape(p.id)}</a></td>'
            f"<td>{html.escape(p.name)}</td>"
            f'<td class="num">{n}</td><td>{last.isoformat(timespec="minutes") if last else "—"}</td>'
            f'<td><a href="/patients/{html.escape(p.id)}/summary">summary</a></td></tr>'
            for p, n, last in rows
        )
        body = (
            "<h1>Patients</h1><table id=patients><thead><tr><th>ID</th><th>name</th><th>sessions</th>"
            "<th>last session</th>"
            f"<th></th></tr></thead><tbody>{trs}</tbody></table>"
            + ("" if rows else '<p class="note">No patients yet: <code>pacavatar patients add ID</code>.</p>')
        )
        return _page("Patients", body, guard)

    @app.get("/patients/{pid}", response_class=HTMLResponse)
    def patient(pid: str) -> str:
        rows = _sessions(pid)
        p = store.get_patient(engine, pid)
        head = "".join(f"<th>{html.escape(LABELS[k])}</th>" for k in PLOT_KEYS)
        trs = []
        for r in rows:
            est = r.estimates or {}
            rms = (r.metrics or {}).get("rms_m")
            rep = f'<a class="report" href="/sessions/{r.id}/report">report</a>' if r.report_path else "—"
            trs.append(
                f"<tr><td class=num>{r.id}</td><td>{r.started_at.isoformat(timespec='minutes')}</td>"
                f"<td>{html.escape(r.source)}</td><td>{html.escape(Path(r.profile).stem if r.profile else '')}</td>"
                f"<td class=num>{_fmt(rms, 'm')}</td><td>{rep}</td>"
                + "".join(f"<td>{_est_cell(est.get(k))}</td>" for k in PLOT_KEYS)
                + "</tr>"
            )
        body = (
            f"<h1>Patient {html.escape(p.id)}{(' — ' + html.escape(p.name)) if p.name else ''}</h1>"
            f'<p><a href="/patients/{html.escape(pid)}/summary">Printable summary</a> · {len(rows)} session(s)</p>'
            f"<h2>Trends</h2>{_plots(pid, rows, 'full') if rows else '<p class=note>No sessions yet.</p>'}"
            "<h2>Sessions</h2><table id=sessions><thead><tr><th>#</th><th>when</th><th>source</th><th>profile</th>"
            f"<th>line RMS</th><th>report</th>{head}</tr></thead><tbody>{''.join(trs)}</tbody></table>"
        )
        return _page(f"Patient {pid}", body, guard)

    @app.get("/patients/{pid}/summary", response_class=HTMLResponse)
    def summary(pid: str) -> str:
        rows = _sessions(pid)
        p = store.get_patient(engine, pid)
        a = store.assessment(engine, pid, last=10)
        latest = a["latest"]["estimates"]
        trend = (a["trend"] or {}).get("estimates", {})
        trs = []
        for k in PLOT_KEYS:
            t = trend.get(k) or {}
            tv = t.get("value")
            ts = "—" if tv is None else f"{_fmt(tv, UNITS[k])} per session"
            trs.append(f"<tr><td>{LABELS[k]}</td><td>{_est_cell(latest.get(k))}</td><td>{html.escape(ts)}</td></tr>")
        first = rows[0].started_at.date().isoformat() if rows else "—"
        last = rows[-1].started_at.date().isoformat() if rows else "—"
        body = (
            f"<h1>Patient {html.escape(p.id)}{(' — ' + html.escape(p.name)) if p.name else ''}: ability summary</h1>"
            f'<p class="note">{len(rows)} session(s), {first} to {last}; latest session {a["latest"]["session"]}. '
            "Values with 95 % confidence intervals; trend = least-squares change per session over the last 10.</p>"
            "<table id=summary><thead><tr><th>estimate</th><th>latest [95 % CI]</th><th>trend</th></tr></thead>"
            f"<tbody>{''.join(trs)}</tbody></table>"
            f"{_plots(pid, rows[-10:], 'small') if rows else ''}"
            '<p class="noprint"><button onclick="window.print()">Print</button></p>'
        )
        return _page(f"Summary {pid}", body, guard)

    @app.get("/sessions/{sid}/report")
    def report(sid: int) -> Any:
        r = store.get_session(engine, sid)
        if r is None:
            raise StarletteHTTPException(404, f"no session {sid}")
        path = Path(r.report_path) if r.report_path else None
        if path is None or not path.is_file():
            raise StarletteHTTPException(
                404, f"session {sid}: its report is not on this machine ({r.report_path or 'none recorded'})"
            )
        return FileResponse(path, media_type="text/html")

    @app.get("/api/patients/{pid}/assess")
    def api_assess(pid: str) -> Any:
        _sessions(pid)
        return JSONResponse(store.assessment(engine, pid))

    return app


def main(argv: list[str] | None = None) -> int:
    from pacavatar.clinic.cli import add_db_arguments
    from pacavatar.ui.webguard import WebGuard, is_loopback_host

    p = argparse.ArgumentParser(prog="pacavatar clinic", description="The clinician's web view of the clinic database.")
    add_db_arguments(p, patient=False)
    p.add_argument("--port", type=int, default=8090, metavar="P", help="port (default 8090; 0 picks a free one)")
    p.add_argument("--host", default="127.0.0.1", metavar="ADDR", help="address to bind (default 127.0.0.1)")
    p.add_argument(
        "--insecure", action="store_true", help="allow a non-loopback --host (patient data on the network, no TLS)"
    )
    args = p.parse_args(argv)
    if not 0 <= args.port < 65536:
        print(f"pacavatar: error: --port {args.port} is out of range 0..65535", file=sys.stderr)
        return 2
    if not is_loopback_host(args.host) and not args.insecure:
        print(
            f"pacavatar: error: --host {args.host} is not a loopback address; patient data would be served to the "
            "network without TLS (add --insecure to do it anyway)",
            file=sys.stderr,
        )
        return 2
    try:
        engine = db.open_db(args.db)
    except db.DbError as exc:
        print(f"pacavatar: error: {exc}", file=sys.stderr)
        return 2
    from pacavatar.ui.server import ServerThread

    guard = WebGuard()
    server = ServerThread(create_app(engine, guard), host=args.host, port=args.port)
    try:
        server.start()
    except OSError as exc:
        print(f"pacavatar: error: cannot listen on {args.host}:{args.port} ({exc.strerror or exc})", file=sys.stderr)
        return 2
    guard.bind(args.host, server.port)
    print(f"clinic: {server.url} (database {db.shown_url(args.db)}); Ctrl-C stops", flush=True)
    done = threading.Event()
    for sig in (signal.SIGINT, signal.SIGTERM):
        signal.signal(sig, lambda *_: done.set())
    try:
        while not done.wait(0.5):  # a timeout, so the signal handler gets to run
            pass
    finally:
        server.stop()
        engine.dispose()
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
