// The map panel and the waypoint mode (ui/mapview.py): plain browser JavaScript, no build step.
//
// Polls GET /api/map (JSON: the robot's pose and path, the perceptual GNG, the attentional points,
// the planned path, the grid's metadata) at 4 Hz and fetches GET /api/map.png (the occupancy grid,
// one grey pixel per cell, north up) only when the grid's seq changes (every 2 s); draws them on
// the #map canvas in the SLAM map's frame, north up. The planned path is also drawn over the
// camera view (#camera-path) from the status' waypoint.path_image, normalised image points the
// server projected through the camera model. LEAN / WAYPOINT post /api/mode; in waypoint mode a
// click on the floor in the camera view posts /api/waypoint (the dwell on it comes from the gaze).
"use strict";

(function () {
  const $ = (id) => document.getElementById(id);
  const POLL_MS = 250;
  const canvas = $("map");
  const camCanvas = $("camera-path");
  const camera = $("camera");
  const view = $("view");
  if (!canvas || !camCanvas) return;
  const ctx = canvas.getContext("2d");
  const gridImg = new Image();
  let gridSeq = 0;
  let gridReady = false;
  let last = null;

  let token = (document.querySelector('meta[name="pacavatar-token"]') || {}).content || "";
  async function post(path, body) {
    const send = () => fetch(path, { method: "POST", headers: { "Content-Type": "application/json", "X-Pacavatar-Token": token }, body: JSON.stringify(body) });
    let r = await send();
    if (r.status === 403) { // the program restarted: a new token in a fresh copy of the page
      const doc = new DOMParser().parseFromString(await (await fetch("/", { cache: "no-store" })).text(), "text/html");
      const m = doc.querySelector('meta[name="pacavatar-token"]');
      if (m && m.content) token = m.content;
      r = await send();
    }
    return r;
  }

  // -- the map canvas: map metres -> canvas pixels, north up, the grid (or the path) fitted ------
  function frame(m) {
    const g = m.grid;
    let x0, y0, x1, y1;
    if (g) {
      x0 = g.origin_xy[0]; y0 = g.origin_xy[1];
      x1 = x0 + g.width * g.resolution_m; y1 = y0 + g.height * g.resolution_m;
    } else {
      const p = m.pose ? [[m.pose.x_m, m.pose.y_m]] : [[0, 0]];
      const pts = p.concat(m.path);
      x0 = Math.min(...pts.map((q) => q[0])) - 1; x1 = Math.max(...pts.map((q) => q[0])) + 1;
      y0 = Math.min(...pts.map((q) => q[1])) - 1; y1 = Math.max(...pts.map((q) => q[1])) + 1;
    }
    const s = Math.min(canvas.width / (x1 - x0), canvas.height / (y1 - y0));
    const ox = (canvas.width - s * (x1 - x0)) / 2, oy = (canvas.height - s * (y1 - y0)) / 2;
    return { s: s, x0: x0, y0: y0, x1: x1, y1: y1, ox: ox, oy: oy,
      X: (x) => ox + s * (x - x0), Y: (y) => canvas.height - oy - s * (y - y0) };
  }

  function polyline(f, pts, color, width) {
    if (pts.length < 2) return;
    ctx.strokeStyle = color; ctx.lineWidth = width;
    ctx.beginPath();
    ctx.moveTo(f.X(pts[0][0]), f.Y(pts[0][1]));
    for (const p of pts.slice(1)) ctx.lineTo(f.X(p[0]), f.Y(p[1]));
    ctx.stroke();
  }

  function dot(f, p, r, color) {
    ctx.fillStyle = color;
    ctx.beginPath();
    ctx.arc(f.X(p[0]), f.Y(p[1]), r, 0, 2 * Math.PI);
    ctx.fill();
  }

  function draw(m) {
    const f = frame(m);
    ctx.fillStyle = "#333";
    ctx.fillRect(0, 0, canvas.width, canvas.height);
    if (m.grid && gridReady) {
      ctx.imageSmoothingEnabled = false;
      ctx.drawImage(gridImg, f.X(f.x0), f.Y(f.y1), f.s * (f.x1 - f.x0), f.s * (f.y1 - f.y0));
    }
    const gng = m.gng && m.gng.frame_id === "map" ? m.gng : null; // a GNG of the true map is in another frame
    if (gng) {
      ctx.strokeStyle = "rgba(40,160,40,0.8)"; ctx.lineWidth = 1;
      ctx.beginPath();
      for (const [i, j] of gng.edges) {
        const a = gng.nodes[i], b = gng.nodes[j];
        if (!a || !b) continue;
        ctx.moveTo(f.X(a[0]), f.Y(a[1])); ctx.lineTo(f.X(b[0]), f.Y(b[1]));
      }
      ctx.stroke();
      for (const n of gng.nodes) dot(f, n, 2, "#2a2");
    }
    if (gng) for (const a of m.attention) dot(f, a, 3.5, "#f90");
    polyline(f, m.path, "#58f", 1.5);
    const w = m.waypoint;
    polyline(f, w.path, "#0cf", 3);
    if (w.goal && w.state === "following") dot(f, w.goal, 5, "#0cf");
    if (m.pose) {
      const x = f.X(m.pose.x_m), y = f.Y(m.pose.y_m), th = m.pose.theta_rad, r = Math.max(6, 0.17 * f.s);
      ctx.fillStyle = "#e33";
      ctx.beginPath();
      ctx.moveTo(x + r * 1.6 * Math.cos(th), y - r * 1.6 * Math.sin(th));
      ctx.lineTo(x + r * Math.cos(th + 2.4), y - r * Math.sin(th + 2.4));
      ctx.lineTo(x + r * Math.cos(th - 2.4), y - r * Math.sin(th - 2.4));
      ctx.closePath();
      ctx.fill();
    }
    canvas.dataset.seq = String(m.seq);
    canvas.dataset.nodes = String(gng ? gng.nodes.length : 0);
    canvas.dataset.pathPoints = String(m.path.length);
    canvas.dataset.plan = String(w.path.length);
  }

  function drawMode(w) {
    const mode = w.mode || "lean";
    $("nav-mode").textContent = mode === "waypoint" ? "WAYPOINT: look at the floor" : "LEAN";
    $("mode-lean").classList.toggle("on", mode === "lean");
    $("mode-waypoint").classList.toggle("on", mode === "waypoint");
    const words = { following: "driving to the target", reached: "target reached", cancelled: "cancelled", no_path: "no path" };
    const st = words[w.state] || "";
    $("nav-state").textContent = st + (w.detail ? ": " + w.detail : "");
    $("nav-state").dataset.state = w.state || "idle";
  }

  async function poll() {
    try {
      const r = await fetch("/api/map", { cache: "no-store" });
      if (r.ok) {
        const m = await r.json();
        last = m;
        if (m.grid && m.grid.seq !== gridSeq) {
          gridSeq = m.grid.seq;
          gridImg.onload = () => { gridReady = true; canvas.dataset.gridSeq = String(gridSeq); if (last) draw(last); };
          gridImg.src = "/api/map.png?seq=" + gridSeq;
        }
        draw(m);
        drawMode(m.waypoint);
      }
    } catch (e) {
      /* the server is away: app.js shows it; try again */
    }
    setTimeout(poll, POLL_MS);
  }
  poll();

  // -- the planned path over the camera view, from the status (the WebSocket app.js opened) ------
  function imageRect() {
    const box = camera.getBoundingClientRect();
    const iw = camera.naturalWidth, ih = camera.naturalHeight;
    if (!iw || !ih) return box;
    const s = Math.min(box.width / iw, box.height / ih);
    return { left: box.left + (box.width - iw * s) / 2, top: box.top + (box.height - ih * s) / 2, width: iw * s, height: ih * s };
  }
  function drawCameraPath(pts) {
    const v = view.getBoundingClientRect();
    if (camCanvas.width !== Math.round(v.width) || camCanvas.height !== Math.round(v.height)) {
      camCanvas.width = Math.round(v.width); camCanvas.height = Math.round(v.height);
    }
    const c = camCanvas.getContext("2d");
    c.clearRect(0, 0, camCanvas.width, camCanvas.height);
    camCanvas.dataset.points = String(pts.length);
    if (pts.length < 2) return;
    const r = imageRect();
    const X = (u) => r.left - v.left + u * r.width, Y = (q) => r.top - v.top + q * r.height;
    c.strokeStyle = "rgba(0,204,255,0.85)"; c.lineWidth = 6; c.lineCap = "round";
    c.beginPath();
    c.moveTo(X(pts[0][0]), Y(pts[0][1]));
    for (const p of pts.slice(1)) c.lineTo(X(p[0]), Y(p[1]));
    c.stroke();
    const g = pts[pts.length - 1];
    c.fillStyle = "rgba(0,204,255,0.85)";
    c.beginPath(); c.arc(X(g[0]), Y(g[1]), 12, 0, 2 * Math.PI); c.fill();
  }
  async function pollStatus() {
    try {
      const r = await fetch("/api/status", { cache: "no-store" });
      if (r.ok) {
        const s = await r.json();
        if (s.waypoint) drawCameraPath(s.waypoint.path_image || []);
      }
    } catch (e) {
      /* try again */
    }
    setTimeout(pollStatus, 100);
  }
  pollStatus();

  // -- requests -----------------------------------------------------------------------------------
  $("mode-lean").addEventListener("click", () => post("/api/mode", { mode: "lean" }).catch(() => {}));
  $("mode-waypoint").addEventListener("click", () => post("/api/mode", { mode: "waypoint" }).catch(() => {}));
  view.addEventListener("click", (ev) => {
    if (!last || last.waypoint.mode !== "waypoint") return;
    const r = imageRect();
    const u = (ev.clientX - r.left) / r.width, v = (ev.clientY - r.top) / r.height;
    if (u < 0 || u > 1 || v < 0 || v > 1) return;
    post("/api/waypoint", { u: u, v: v }).catch(() => {});
  });
})();
