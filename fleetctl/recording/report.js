// report.html's animation: the run's data (JSON in #data) drawn on canvases. No libraries.
// Frame = one guidance period of mission time; East to the right, North up (as the paper's figures).
"use strict";
(function () {
  const t0 = performance.now();
  const D = JSON.parse(document.getElementById("data").textContent);
  const M = D.meta, B = D.boats, F = D.fleet, T = D.t.length, n = B.length;
  const $ = (id) => document.getElementById(id);
  const scene = $("scene"), ctx = scene.getContext("2d");
  const TRAIL_S = 30;
  const state = { frame: 0, playing: T > 1, speed: 2, last: null, trails: true, links: true, boat: 0 };

  // ------------------------------------------------------------------ world → screen
  let xmin = Infinity, xmax = -Infinity, ymin = Infinity, ymax = -Infinity; // x North, y East
  const grow = (x, y) => { if (x === null || y === null) return; xmin = Math.min(xmin, x); xmax = Math.max(xmax, x); ymin = Math.min(ymin, y); ymax = Math.max(ymax, y); };
  D.path.forEach((p) => grow(p[0], p[1]));
  B.forEach((b) => { for (let k = 0; k < T; k++) grow(b.x[k], b.y[k]); });
  if (!isFinite(xmin)) { xmin = -10; xmax = 10; ymin = -10; ymax = 10; }
  const pad = 2 * M.eta_m + 2;
  xmin -= pad; xmax += pad; ymin -= pad; ymax += pad;
  const W = scene.width, H = scene.height, MARGIN = 40;
  const scale = Math.min((W - 2 * MARGIN) / (ymax - ymin), (H - 2 * MARGIN) / (xmax - xmin));
  const cxs = W / 2 - scale * (ymin + ymax) / 2, cys = H / 2 + scale * (xmin + xmax) / 2;
  const sx = (y) => cxs + scale * y; // East → right
  const sy = (x) => cys - scale * x; // North → up

  function niceStep(span) {
    const raw = span / 8, p = Math.pow(10, Math.floor(Math.log10(raw)));
    return [1, 2, 5, 10].map((m) => m * p).find((s) => s >= raw);
  }

  function drawGrid() {
    const step = niceStep(Math.max(xmax - xmin, ymax - ymin));
    ctx.strokeStyle = "#eee"; ctx.fillStyle = "#888"; ctx.lineWidth = 1; ctx.font = "11px sans-serif";
    for (let y = Math.ceil(ymin / step) * step; y <= ymax; y += step) {
      ctx.beginPath(); ctx.moveTo(sx(y), 0); ctx.lineTo(sx(y), H); ctx.stroke(); ctx.fillText(y.toFixed(0), sx(y) + 2, H - 4);
    }
    for (let x = Math.ceil(xmin / step) * step; x <= xmax; x += step) {
      ctx.beginPath(); ctx.moveTo(0, sy(x)); ctx.lineTo(W, sy(x)); ctx.stroke(); ctx.fillText(x.toFixed(0), 2, sy(x) - 2);
    }
    ctx.fillText("y East [m] →", W - 90, H - 16); ctx.fillText("↑ x North [m]", 4, 14);
  }

  function drawArea() { // the operating area: keep_in light blue, keep_outs red (docs/operating-area.md)
    if (!D.area) return;
    const fill = (ring, colour) => {
      ctx.fillStyle = colour; ctx.beginPath();
      ring.forEach((p, i) => (i ? ctx.lineTo(sx(p[1]), sy(p[0])) : ctx.moveTo(sx(p[1]), sy(p[0]))));
      ctx.closePath(); ctx.fill();
    };
    if (D.area.keep_in.length) fill(D.area.keep_in, "#d8ecf7"); else { ctx.fillStyle = "#d8ecf7"; ctx.fillRect(0, 0, W, H); }
    D.area.keep_out.forEach((r) => fill(r, "#e8a0a0"));
  }

  function drawPath() {
    ctx.setLineDash([8, 5]); ctx.strokeStyle = "#000"; ctx.lineWidth = 1.5; ctx.beginPath();
    D.path.forEach((p, i) => (i ? ctx.lineTo(sx(p[1]), sy(p[0])) : ctx.moveTo(sx(p[1]), sy(p[0]))));
    ctx.stroke(); ctx.setLineDash([]);
  }

  function polyline(xs, ys, from, to) {
    ctx.beginPath(); let pen = false;
    for (let k = from; k <= to; k++) {
      if (xs[k] === null || ys[k] === null) { pen = false; continue; }
      if (pen) ctx.lineTo(sx(ys[k]), sy(xs[k])); else { ctx.moveTo(sx(ys[k]), sy(xs[k])); pen = true; }
    }
    ctx.stroke();
  }

  function drawTrails(f) {
    const from = Math.max(0, f - Math.round(TRAIL_S * M.rate_hz));
    ctx.lineWidth = 1.5; ctx.globalAlpha = 0.55;
    B.forEach((b) => { ctx.strokeStyle = b.colour; polyline(b.x, b.y, from, f); });
    ctx.globalAlpha = 1; ctx.setLineDash([2, 3]); ctx.strokeStyle = "#000"; ctx.lineWidth = 1.2;
    polyline(F.cx, F.cy, 0, f); ctx.setLineDash([]);
  }

  // links: frames[lf] has a character per directed pair (i heard j), i-major, j ≠ i
  function drawLinks(f) {
    const L = D.links, lf = Math.min(L.frames.length - 1, Math.floor(f / L.every));
    if (lf < 0) return;
    const s = L.frames[lf];
    ctx.lineWidth = 1.3;
    let p = 0;
    for (let i = 0; i < n; i++) {
      for (let j = 0; j < n; j++) {
        if (i === j) continue;
        const c = s.charCodeAt(p++);
        if (c === 46) continue; // '.'
        const xi = B[i].x[f], yi = B[i].y[f], xj = B[j].x[f], yj = B[j].y[f];
        if (xi === null || xj === null) continue;
        const q = (c - 48) / 9; // delivery share, 0..1
        ctx.strokeStyle = `rgba(${Math.round(220 * (1 - q))},${Math.round(170 * q + 30)},40,${0.25 + 0.45 * q})`;
        ctx.beginPath(); ctx.moveTo(sx(yi), sy(xi)); ctx.lineTo(sx((yi + yj) / 2), sy((xi + xj) / 2)); ctx.stroke(); // the half at the receiver
      }
    }
  }

  function drawBoats(f) {
    const r = Math.max(2, M.eta_m * scale), size = 9;
    B.forEach((b) => {
      const x = b.x[f], y = b.y[f], h = b.hd[f];
      if (x === null || y === null) return;
      const px = sx(y), py = sy(x);
      ctx.globalAlpha = 0.12; ctx.fillStyle = b.colour; ctx.beginPath(); ctx.arc(px, py, r, 0, 2 * Math.PI); ctx.fill();
      ctx.globalAlpha = 0.6; ctx.strokeStyle = b.colour; ctx.lineWidth = 1; ctx.stroke(); ctx.globalAlpha = 1;
      const a = ((h === null ? 0 : h) * Math.PI) / 180; // from North towards East; screen: up is −y
      ctx.save(); ctx.translate(px, py); ctx.rotate(a);
      ctx.beginPath(); ctx.moveTo(0, -1.7 * size); ctx.lineTo(0.65 * size, size); ctx.lineTo(0, 0.45 * size); ctx.lineTo(-0.65 * size, size); ctx.closePath();
      ctx.fillStyle = b.colour; ctx.fill(); ctx.restore();
      if (n <= 16) { ctx.fillStyle = "#333"; ctx.font = "11px sans-serif"; ctx.fillText(String(b.id), px + size + 2, py - size); }
    });
  }

  function drawMarks(f) {
    if (F.tx[f] !== null) {
      ctx.strokeStyle = "#d62728"; ctx.lineWidth = 2; ctx.beginPath(); ctx.arc(sx(F.ty[f]), sy(F.tx[f]), 7, 0, 2 * Math.PI); ctx.stroke();
      ctx.beginPath(); ctx.arc(sx(F.ty[f]), sy(F.tx[f]), 2, 0, 2 * Math.PI); ctx.fillStyle = "#d62728"; ctx.fill();
    }
    if (F.cx[f] !== null) { ctx.fillStyle = "#000"; ctx.beginPath(); ctx.arc(sx(F.cy[f]), sy(F.cx[f]), 4, 0, 2 * Math.PI); ctx.fill(); }
  }

  function drawScene(f) {
    ctx.clearRect(0, 0, W, H); ctx.fillStyle = "#fff"; ctx.fillRect(0, 0, W, H);
    drawArea(); drawGrid(); drawPath();
    if (state.trails) drawTrails(f);
    if (state.links) drawLinks(f);
    drawBoats(f); drawMarks(f);
    ctx.fillStyle = "#000"; ctx.font = "13px sans-serif";
    const lam = F.lam2[f] === null ? "—" : F.lam2[f].toFixed(2);
    ctx.fillText(`t = ${(D.t[f] || 0).toFixed(1)} s   λ2 = ${lam}`, W / 2 - 60, 20);
  }

  // ------------------------------------------------------------------ charts
  function unwrap(deg) {
    const out = new Array(deg.length); let off = 0, prev = null;
    for (let k = 0; k < deg.length; k++) {
      const v = deg[k]; if (v === null) { out[k] = null; continue; }
      if (prev !== null) { const d = v + off - prev; if (d > 180) off -= 360; else if (d < -180) off += 360; }
      out[k] = v + off; prev = out[k];
    }
    return out;
  }

  function chart(canvas, series, f, unit) {
    const c = canvas.getContext("2d"), w = canvas.width, h = canvas.height, L = 46, R = 8, TOP = 8, BOT = 18;
    c.clearRect(0, 0, w, h); c.fillStyle = "#fff"; c.fillRect(0, 0, w, h);
    let lo = Infinity, hi = -Infinity;
    series.forEach((s) => s.v.forEach((v) => { if (v !== null) { lo = Math.min(lo, v); hi = Math.max(hi, v); } }));
    if (!isFinite(lo)) { lo = 0; hi = 1; }
    if (hi - lo < 1e-6) { lo -= 0.5; hi += 0.5; }
    const tx = (k) => L + ((w - L - R) * k) / Math.max(1, T - 1), ty = (v) => TOP + ((h - TOP - BOT) * (hi - v)) / (hi - lo);
    c.strokeStyle = "#ddd"; c.fillStyle = "#666"; c.font = "10px sans-serif"; c.lineWidth = 1;
    for (let g = 0; g <= 4; g++) {
      const v = lo + ((hi - lo) * g) / 4; c.beginPath(); c.moveTo(L, ty(v)); c.lineTo(w - R, ty(v)); c.stroke();
      c.fillText(v.toFixed(Math.abs(hi - lo) < 5 ? 2 : 0), 2, ty(v) + 3);
    }
    c.fillText(unit, 2, h - 4); c.fillText(`${(D.t[T - 1] || 0).toFixed(0)} s`, w - 40, h - 4);
    series.forEach((s) => {
      c.strokeStyle = s.colour; c.lineWidth = 1.2; c.beginPath(); let pen = false;
      for (let k = 0; k < T; k++) {
        const v = s.v[k]; if (v === null) { pen = false; continue; }
        if (pen) c.lineTo(tx(k), ty(v)); else { c.moveTo(tx(k), ty(v)); pen = true; }
      }
      c.stroke();
    });
    c.strokeStyle = "#888"; c.setLineDash([3, 3]); c.beginPath(); c.moveTo(tx(f), TOP); c.lineTo(tx(f), h - BOT); c.stroke(); c.setLineDash([]);
  }

  let headingCache = {};
  function drawCharts(f) {
    const b = B[state.boat]; if (!b) return;
    if (!headingCache[state.boat]) headingCache[state.boat] = { a: unwrap(b.hd), r: unwrap(b.hdref) };
    const hc = headingCache[state.boat];
    chart($("speedChart"), [{ v: b.uref, colour: "#d62728" }, { v: b.u, colour: "#1f77b4" }], f, "u [m/s]");
    chart($("headingChart"), [{ v: hc.r, colour: "#d62728" }, { v: hc.a, colour: "#1f77b4" }], f, "ψ [deg]");
    chart($("fleetChart"), [{ v: F.lam2, colour: "#000" }, { v: F.nu, colour: "#1f77b4" }], f, "λ2, m");
  }

  // ------------------------------------------------------------------ page
  function render() {
    drawScene(state.frame); drawCharts(state.frame);
    $("slider").value = String(state.frame);
    $("clock").textContent = `t = ${(D.t[state.frame] || 0).toFixed(1)} s / ${(D.t[T - 1] || 0).toFixed(1)} s`;
    document.body.dataset.frame = String(state.frame);
  }

  function seekTime(ts) {
    let k = 0; while (k < T - 1 && D.t[k + 1] <= ts) k++;
    state.frame = k; render();
  }

  function tick(now) {
    if (state.playing && T > 1) {
      if (state.last !== null) {
        const adv = ((now - state.last) / 1000) * state.speed * M.rate_hz;
        state.acc = (state.acc || 0) + adv;
        const whole = Math.floor(state.acc);
        if (whole > 0) { state.acc -= whole; state.frame = Math.min(T - 1, state.frame + whole); render(); }
        if (state.frame >= T - 1) { state.playing = false; $("play").textContent = "play"; }
      }
      state.last = now;
    } else state.last = null;
    requestAnimationFrame(tick);
  }

  function setup() {
    const sub = [`${n} boats`, M.mode, M.seed !== null && M.seed !== undefined ? `seed ${M.seed}` : "", M.speedup ? `×${M.speedup}` : "",
      M.partial ? "PARTIAL (interrupted)" : "", M.complete ? "" : "recording cut short: shown up to its last chunk"].filter(Boolean);
    $("subtitle").textContent = sub.join(" · ");
    $("slider").max = String(Math.max(0, T - 1));
    $("slider").addEventListener("input", (e) => { state.frame = Number(e.target.value); render(); });
    $("play").addEventListener("click", () => {
      if (!state.playing && state.frame >= T - 1) state.frame = 0;
      state.playing = !state.playing; $("play").textContent = state.playing ? "pause" : "play";
    });
    $("play").textContent = state.playing ? "pause" : "play";
    $("speed").addEventListener("change", (e) => { state.speed = Number(e.target.value); });
    state.speed = Number($("speed").value);
    $("trails").addEventListener("change", (e) => { state.trails = e.target.checked; render(); });
    $("links").addEventListener("change", (e) => { state.links = e.target.checked; render(); });
    const sel = $("boat");
    B.forEach((b, i) => { const o = document.createElement("option"); o.value = String(i); o.textContent = String(b.id); sel.appendChild(o); });
    sel.addEventListener("change", (e) => { state.boat = Number(e.target.value); render(); });
    document.addEventListener("keydown", (e) => { if (e.key === " ") { e.preventDefault(); $("play").click(); } });
    const figs = $("figures");
    D.figures.forEach(([label, v, unit]) => {
      const tr = figs.insertRow(); tr.insertCell().textContent = label;
      tr.insertCell().textContent = (typeof v === "number" ? (Number.isInteger(v) ? String(v) : v.toFixed(3)) : String(v)) + (unit ? " " + unit : "");
    });
    D.failures.forEach((why) => { const p = document.createElement("p"); p.className = "fail"; p.textContent = "FAILED: " + why; $("failures").appendChild(p); });
    const ev = $("events");
    if (!D.events.length) ev.insertRow().insertCell().textContent = "no events";
    D.events.forEach((e) => {
      const tr = ev.insertRow();
      const warn = ["lost", "kill_vehicle", "kill_agent", "interrupted", "hold_not_confirmed", "killed"].includes(e.kind);
      tr.className = e.kind === "error" ? "error" : warn ? "warning" : "";
      tr.insertCell().textContent = e.t_s === null || e.t_s === undefined ? "—" : `${Number(e.t_s).toFixed(1)} s`;
      tr.insertCell().textContent = e.kind + (e.boat ? ` boat ${e.boat}` : "");
      tr.insertCell().textContent = e.detail || "";
      if (e.t_s !== null && e.t_s !== undefined) tr.addEventListener("click", () => seekTime(Number(e.t_s)));
    });
  }

  setup();
  render();
  // for tests and benchmarks: where the animation is, and when the first frame was drawn (ms after navigation start)
  window.__report = { get frame() { return state.frame; }, get playing() { return state.playing; }, frames: T, boats: n,
    scriptMs: performance.now() - t0, readyAt: performance.now() };
  requestAnimationFrame(tick);
})();
