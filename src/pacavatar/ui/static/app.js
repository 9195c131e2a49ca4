// The operator's display: plain browser JavaScript, no build step, nothing fetched from elsewhere.
//
// One WebSocket (/ws) brings the status (JSON text, ~10 Hz), camera frames (binary JPEG, at the
// camera rate) and gaze points (JSON text). Gaze is normalised to the whole page, the display
// ((0,0) top-left, (1,1) bottom-right). When the server takes the pointer as the gaze
// (status.dwell.pointer_gaze: `pacavatar watch --gaze mouse`) the page sends the pointer position
// over the page at a steady ~50 Hz, as an eye tracker would, and never needs a click.
// The dwell targets (ARM, STOP, the clutch, NEXT, the mode, the floor in waypoint mode) are drawn
// from status.dwell.layout with their fill; the server decides activations (ui/dwell.py). A click
// on a target (the clinician) is a JSON POST to /api/target. ARM, STOP and TAKE OVER of the
// clinician panel are JSON POSTs to /api/arm, /api/stop and /api/takeover.
//
// The server (ui/webguard.py) refuses any request that does not come from this page: every POST
// carries the per-run token the page was served with (<meta name="pacavatar-token">) in the
// X-Pacavatar-Token header and Content-Type application/json; the WebSocket carries it as ?token=.
// When the operator program restarts, the token changes: a refused POST re-reads it from a fresh
// copy of the page and is sent once more (so STOP still goes through).
"use strict";

(function () {
  const $ = (id) => document.getElementById(id);
  const GAZE_PERIOD_MS = 20; // the pointer as gaze: ~50 Hz, steady like a tracker
  const N_BELT = 8;

  const els = {
    camera: $("camera"), noCamera: $("no-camera"), view: $("view"), gaze: $("gaze-marker"),
    instruction: $("instruction"), step: $("instruction-step"), big: $("instruction-big"),
    small: $("instruction-small"), bar: $("instruction-bar"), progress: $("instruction-progress"),
    banner: $("banner"), safety: $("safety"), reason: $("safety-reason"),
    cogDot: $("cog-dot"), cogDead: $("cog-dead"), belt: $("belt"),
    speed: $("speed"), turn: $("turn"), link: $("link"), rtt: $("rtt"), battery: $("battery"),
    base: $("base"), fps: $("fps"), events: $("events"), session: $("session"),
    arm: $("arm"), stop: $("stop"), result: $("request-result"), displayLink: $("display-link"),
    control: $("control"), takeover: $("takeover"), side: $("side"), targets: $("targets"),
    gazeLost: $("gaze-lost"), waypoint: $("waypoint-marker"), proposal: $("proposal-marker"),
  };

  // -- the per-run token --------------------------------------------------------------------------
  let token = (document.querySelector('meta[name="pacavatar-token"]') || {}).content || "";
  async function refreshToken() {
    try {
      const r = await fetch("/", { cache: "no-store" });
      const doc = new DOMParser().parseFromString(await r.text(), "text/html");
      const m = doc.querySelector('meta[name="pacavatar-token"]');
      if (m && m.content) token = m.content;
    } catch (e) {
      /* the server is away: the next try will tell */
    }
  }
  function postJson(path, body) {
    return fetch(path, { method: "POST", headers: { "Content-Type": "application/json", "X-Pacavatar-Token": token }, body: JSON.stringify(body) });
  }

  // -- the belt ring: 8 motors, motor 0 at the front, clockwise seen from above --------------------
  const SVG_NS = "http://www.w3.org/2000/svg";
  const motors = [];
  (function buildBelt() {
    const ring = document.createElementNS(SVG_NS, "circle");
    ring.setAttribute("r", "72");
    ring.setAttribute("class", "ring");
    els.belt.appendChild(ring);
    for (let k = 0; k < N_BELT; k++) {
      const a = (k * 2 * Math.PI) / N_BELT; // 0 = up (front), clockwise
      const c = document.createElementNS(SVG_NS, "circle");
      c.setAttribute("cx", (72 * Math.sin(a)).toFixed(1));
      c.setAttribute("cy", (-72 * Math.cos(a)).toFixed(1));
      c.setAttribute("r", "19");
      c.setAttribute("class", "motor");
      c.setAttribute("data-motor", String(k));
      c.style.fill = "#222";
      els.belt.appendChild(c);
      motors.push(c);
    }
    const t = document.createElementNS(SVG_NS, "text");
    t.setAttribute("x", "0");
    t.setAttribute("y", "6");
    t.setAttribute("class", "front");
    t.textContent = "FRONT ↑";
    els.belt.appendChild(t);
  })();

  // -- drawing the status ------------------------------------------------------------------------
  function fmt(v, digits, unit) {
    return v === null || v === undefined ? "–" : v.toFixed(digits) + (unit || "");
  }

  function setText(el, text, cls) {
    if (el.textContent !== text) el.textContent = text;
    if (cls !== undefined) el.className = cls;
  }

  function drawSafety(s) {
    let cls = "badge stopped";
    let word = "STOPPED";
    if (s.armed) {
      const caution = s.bump_latched || s.cliff || s.wheel_drop;
      cls = caution ? "badge caution" : "badge armed";
      word = "ARMED";
    }
    setText(els.safety, word, cls);
    let why = s.armed ? "" : s.reason;
    if (s.armed && s.wheel_drop) why = "wheel drop";
    else if (s.armed && s.bump_latched) why = "bump: return to neutral";
    else if (s.armed && s.cliff) why = "cliff: forward blocked";
    setText(els.reason, why);
  }

  function drawPhase(p) {
    if (!p || !p.show) {
      els.instruction.hidden = true;
      return;
    }
    els.instruction.hidden = false;
    setText(els.step, p.calibrating ? "Calibration " + p.step + " of " + p.steps : "");
    setText(els.big, p.instruction);
    setText(els.small, p.detail);
    if (p.progress === null || p.progress === undefined) {
      els.progress.hidden = true;
    } else {
      els.progress.hidden = false;
      els.bar.style.width = (100 * p.progress).toFixed(1) + "%";
    }
  }

  function drawCog(c) {
    if (!c) return;
    // mattress frame: x to the operator's right, y forward -> up on the screen
    els.cogDot.setAttribute("cx", (100 * c.lean_x).toFixed(1));
    els.cogDot.setAttribute("cy", (-100 * c.lean_y).toFixed(1));
    els.cogDot.setAttribute("class", c.valid ? "" : "invalid");
    const dz = 100 * c.dead_zone;
    els.cogDead.setAttribute("x", (-dz).toFixed(1));
    els.cogDead.setAttribute("y", (-dz).toFixed(1));
    els.cogDead.setAttribute("width", (2 * dz).toFixed(1));
    els.cogDead.setAttribute("height", (2 * dz).toFixed(1));
  }

  function drawBelt(b) {
    const vals = b ? b.intensities : [];
    for (let k = 0; k < N_BELT; k++) {
      const v = vals[k] || 0;
      const f = v / 255;
      // dark grey (off) to bright yellow (full), readable without colour too: radius grows
      motors[k].style.fill = v > 0 ? "rgb(" + Math.round(60 + 195 * f) + "," + Math.round(50 + 164 * f) + "," + Math.round(20 * (1 - f)) + ")" : "#222";
      motors[k].setAttribute("r", (14 + 9 * f).toFixed(1));
      motors[k].setAttribute("data-intensity", String(v));
    }
  }

  function drawLink(l) {
    const cls = l.state === "connected" || l.state === "local" ? "ok" : l.state === "lost" ? "bad" : "warnc";
    const word = { connected: "connected", local: "local (one process)", lost: "LOST", unknown: "unknown" }[l.state] || l.state;
    setText(els.link, word, cls);
    setText(els.rtt, l.rtt_ms === null ? "–" : l.rtt_ms.toFixed(0) + " ms");
  }

  function drawBase(b) {
    if (!b) {
      setText(els.battery, "–");
      setText(els.base, "–");
      return;
    }
    const pct = b.battery_pct;
    setText(els.battery, pct === null ? fmt(b.voltage_v, 1, " V") : pct.toFixed(0) + " %  " + b.voltage_v.toFixed(1) + " V", pct !== null && pct < 20 ? "bad" : "");
    const flags = [];
    if (b.bump[0] || b.bump[1]) flags.push("BUMP");
    if (b.cliffs.some((c) => c)) flags.push("CLIFF");
    if (b.wheel_drop[0] || b.wheel_drop[1]) flags.push("WHEEL DROP");
    setText(els.base, flags.length ? flags.join(" ") : b.mode, flags.length ? "bad" : "");
  }

  function drawEvents(evs) {
    const key = evs.map((e) => e.t_s + e.kind).join("|");
    if (els.events.dataset.key === key) return;
    els.events.dataset.key = key;
    els.events.textContent = "";
    for (const e of evs.slice(0, 6)) {
      const li = document.createElement("li");
      const t = document.createElement("span");
      t.className = "t";
      t.textContent = e.t_s.toFixed(1) + " s";
      li.appendChild(t);
      li.appendChild(document.createTextNode(e.kind + (e.detail ? ": " + e.detail : "")));
      if (/stop|bump|cliff|drop|collision|lost/.test(e.kind)) li.className = "bad";
      els.events.appendChild(li);
    }
  }

  function drawSession(info, s) {
    const rows = Object.assign({}, info, { "session time": s.t_s.toFixed(1) + " s" });
    if (s.errors.bad_requests) rows["bad requests"] = s.errors.bad_requests;
    const key = JSON.stringify(rows);
    if (els.session.dataset.key === key) return;
    els.session.dataset.key = key;
    els.session.textContent = "";
    for (const [k, v] of Object.entries(rows)) {
      const dt = document.createElement("dt");
      dt.textContent = k;
      const dd = document.createElement("dd");
      dd.textContent = typeof v === "number" && !Number.isInteger(v) ? v.toFixed(2) : String(v);
      els.session.append(dt, dd);
    }
  }

  function drawControl(c) {
    if (!c) {
      setText(els.control, "–", "");
      els.takeover.hidden = true;
      return;
    }
    if (c.mine) setText(els.control, "this display (" + c.me + ")", "ok");
    else if (c.holder) setText(els.control, c.holder, "warnc");
    else setText(els.control, "nobody", "");
    els.control.dataset.holder = c.holder || "";
    els.takeover.hidden = !!c.mine;
  }

  let lastStatus = null;
  function drawStatus(s) {
    lastStatus = s;
    drawSafety(s.safety);
    drawPhase(s.phase);
    drawCog(s.cog);
    drawBelt(s.belt);
    drawLink(s.link);
    drawControl(s.control);
    drawBase(s.base);
    drawEvents(s.events);
    drawSession(s.session, s);
    setText(els.speed, s.motion ? s.motion.v_mps.toFixed(2) + " m/s" : "–");
    setText(els.turn, s.motion ? ((s.motion.omega_radps * 180) / Math.PI).toFixed(0) + " °/s" : "–");
    setText(els.fps, s.camera && s.camera.fps ? s.camera.fps.toFixed(0) + " fps" : "–");
    if (s.ended) {
      els.banner.hidden = false;
      setText(els.banner, "Session ended");
    } else if (s.link.state === "lost") {
      els.banner.hidden = false;
      setText(els.banner, "Link to the robot lost");
    } else {
      els.banner.hidden = true;
    }
    if (s.gaze) drawGaze(s.gaze);
    else els.gaze.hidden = true;
    if (s.dwell) drawDwell(s.dwell);
  }

  // -- the camera image (it fills the camera view's rectangle of the layout) ----------------------
  let frameUrl = null;
  let framesShown = 0;
  function showFrame(blob) {
    const url = URL.createObjectURL(blob);
    els.camera.onload = () => {
      if (frameUrl) URL.revokeObjectURL(frameUrl);
      frameUrl = url;
      framesShown += 1;
      els.camera.dataset.frames = String(framesShown);
      els.noCamera.hidden = true;
    };
    els.camera.src = url;
  }

  function drawGaze(g) {
    if (!g.valid) {
      els.gaze.hidden = true;
      return;
    }
    // display coordinates: the whole page
    els.gaze.style.left = (g.x * window.innerWidth).toFixed(1) + "px";
    els.gaze.style.top = (g.y * window.innerHeight).toFixed(1) + "px";
    els.gaze.hidden = false;
  }

  // -- the WebSocket, reopened when it drops ------------------------------------------------------
  let ws = null;
  let retryMs = 500;
  function openSocket() {
    const proto = location.protocol === "https:" ? "wss:" : "ws:";
    ws = new WebSocket(proto + "//" + location.host + "/ws?token=" + encodeURIComponent(token));
    ws.binaryType = "blob";
    ws.onopen = () => {
      retryMs = 500;
      setText(els.displayLink, "display: live", "");
    };
    ws.onmessage = (ev) => {
      if (typeof ev.data !== "string") {
        showFrame(ev.data);
        return;
      }
      let msg;
      try {
        msg = JSON.parse(ev.data);
      } catch (e) {
        return;
      }
      if (msg.type === "status") drawStatus(msg);
      else if (msg.type === "gaze") drawGaze(msg);
    };
    ws.onclose = () => {
      setText(els.displayLink, "display: connection to the server lost, retrying…", "bad");
      setTimeout(() => refreshToken().then(openSocket), retryMs);
      retryMs = Math.min(5000, retryMs * 2);
    };
  }
  openSocket();

  // -- the pointer as gaze: its position over the whole page, ~50 Hz while it is on the page ------
  let pointer = null; // the latest position, display-normalised, or null when off the page
  let gazeSent = 0;
  function sendGaze() {
    if (!pointer || !pointerGaze) return;
    const msg = { type: "gaze", x: pointer.x, y: pointer.y };
    if (ws && ws.readyState === WebSocket.OPEN) {
      ws.send(JSON.stringify(msg));
    } else {
      postJson("/api/gaze", { x: pointer.x, y: pointer.y }).catch(() => {});
    }
    gazeSent += 1;
    document.body.dataset.gazeSent = String(gazeSent);
  }
  document.addEventListener("mousemove", (ev) => {
    const w = window.innerWidth, h = window.innerHeight;
    if (w <= 0 || h <= 0) return;
    const x = ev.clientX / w, y = ev.clientY / h;
    pointer = x < 0 || x > 1 || y < 0 || y > 1 ? null : { x: x, y: y };
  });
  document.documentElement.addEventListener("mouseleave", () => {
    pointer = null; // off the page: no samples, as a tracker that lost the eyes (the server sees gaze lost)
  });
  setInterval(sendGaze, GAZE_PERIOD_MS);

  // -- the dwell targets (ui/dwell.py): drawn from the layout, fill from the server ------------------
  let pointerGaze = false; // the server takes the pointer as the gaze
  const targetEls = {};
  let layoutKey = "";
  function pct(v) {
    return (100 * v).toFixed(3) + "%";
  }
  function place(el, r) {
    el.style.left = pct(r.x);
    el.style.top = pct(r.y);
    el.style.width = pct(r.w);
    el.style.height = pct(r.h);
  }
  function buildTargets(layout) {
    els.targets.textContent = "";
    for (const k of Object.keys(targetEls)) delete targetEls[k];
    for (const t of layout.targets) {
      const el = document.createElement("div");
      el.className = "target" + (t.point ? " point" : "");
      el.dataset.name = t.name;
      el.id = "target-" + t.name;
      const fill = document.createElement("div");
      fill.className = "fill";
      const big = document.createElement("div");
      big.className = "big";
      big.textContent = t.label;
      const small = document.createElement("div");
      small.className = "small";
      el.append(fill, big, small);
      place(el, t.rect);
      el.addEventListener("click", (ev) => {
        const body = { name: t.name };
        if (t.point) Object.assign(body, { x: ev.clientX / window.innerWidth, y: ev.clientY / window.innerHeight });
        post("/api/target", body, t.label || t.name);
      });
      els.targets.appendChild(el);
      targetEls[t.name] = { el: el, fill: fill, big: big, small: small, point: t.point };
    }
    // the camera view where the layout puts it; the status column to its right, above the targets
    const c = layout.camera;
    place(els.view, c);
    const right = c.x + c.w + 0.01;
    place(els.side, { x: right, y: c.y, w: Math.max(0.05, 0.99 - right), h: c.h });
    els.gazeLost.style.left = pct(c.x);
    els.gazeLost.style.width = pct(c.w);
  }
  const TEXTS = {
    clutch: (d) => (d.clutch === "drive" ? ["REST", "driving: look here to rest"] : ["DRIVE", "resting: leaning does nothing"]),
    mode: (d) => (d.mode === "lean" ? ["WAYPOINTS", "now: lean to drive"] : ["LEAN", "now: look at the floor to go there"]),
    next: () => ["NEXT", "ready: next step"],
    arm: () => ["ARM", "start driving"],
    stop: () => ["STOP", ""],
    go: (d) => {
      const p = d.selection && d.selection.proposal;
      return ["GO", p ? "to the marked spot (" + Math.ceil(p.left_s) + " s)" : ""];
    },
  };
  function drawDwell(d) {
    pointerGaze = !!d.pointer_gaze;
    const key = JSON.stringify(d.layout);
    if (key !== layoutKey) {
      layoutKey = key;
      buildTargets(d.layout);
    }
    for (const [name, t] of Object.entries(targetEls)) {
      const f = d.fill[name] || 0;
      t.fill.style.height = (100 * f).toFixed(1) + "%";
      t.el.dataset.fill = f.toFixed(3);
      const cls = "target" + (t.point ? " point" : "") + (d.enabled[name] ? "" : " disabled") + (d.locked === name ? " locked" : "");
      if (t.el.className !== cls) t.el.className = cls;
      const tx = TEXTS[name];
      if (tx) {
        const [big, small] = tx(d);
        setText(t.big, big);
        setText(t.small, small);
      }
    }
    document.body.dataset.clutch = d.clutch;
    document.body.dataset.mode = d.mode;
    els.gazeLost.hidden = !(d.operates && d.seen && d.gaze_lost);
    if (d.waypoint && d.mode === "waypoint") {
      els.waypoint.style.left = pct(d.waypoint.u);
      els.waypoint.style.top = pct(d.waypoint.v);
      els.waypoint.hidden = false;
    } else {
      els.waypoint.hidden = true;
    }
    // the floor's proposal (ui/proposal.py): a dashed ring until GO confirms it, or it expires
    const prop = d.selection && d.selection.proposal;
    if (prop && d.mode === "waypoint") {
      els.proposal.style.left = pct(prop.u);
      els.proposal.style.top = pct(prop.v);
      els.proposal.hidden = false;
    } else {
      els.proposal.hidden = true;
    }
  }

  // -- end of the dwell targets -------------------------------------------------------------------

  // -- the clinician's buttons --------------------------------------------------------------------
  async function post(path, body, label) {
    setText(els.result, label + "…", "");
    try {
      let r = await postJson(path, body);
      if (r.status === 403) {
        await refreshToken(); // the operator program restarted: a new token
        r = await postJson(path, body);
      }
      const j = await r.json();
      const t = new Date().toLocaleTimeString();
      setText(els.result, r.ok ? label + " sent " + t : label + " FAILED: " + (j.error || r.status), r.ok ? "ok" : "bad");
    } catch (e) {
      setText(els.result, label + " FAILED: no answer from the display server", "bad");
    }
  }
  els.arm.addEventListener("click", () => post("/api/arm", { source: "clinician button" }, "ARM"));
  els.stop.addEventListener("click", () => post("/api/stop", { reason: "STOP pressed on the display" }, "STOP"));
  els.takeover.addEventListener("click", () => post("/api/takeover", { source: "clinician button" }, "TAKE OVER"));
  document.addEventListener("keydown", (ev) => {
    if (ev.key === "Escape") post("/api/stop", { reason: "Esc pressed on the display" }, "STOP");
  });
  window.addEventListener("resize", () => {
    if (lastStatus && lastStatus.gaze) drawGaze(lastStatus.gaze);
  });
})();
