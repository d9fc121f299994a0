// flotilla replay viewer: reads the JSON in #data, draws the top view, lanes, message sequence
// chart and surge plot. No network access, no external library.
"use strict";
(function () {
  const D = JSON.parse(document.getElementById("data").textContent);
  // Okabe–Ito, colour-blind safe.
  const PAL = ["#0072B2", "#D55E00", "#009E73", "#CC79A7", "#E69F00", "#56B4E9", "#000000", "#F0E442"];
  const col = (i) => PAL[i % PAL.length];
  const N = D.modules.length;
  const T = D.t;
  const hasPose = D.series.length > 0 && T.length > 0;
  const tEnd = D.t_end > 0 ? D.t_end : 1;
  let now = 0, playing = false, last = null;
  const $ = (id) => document.getElementById(id);
  $("note").textContent = D.note;
  document.body.dataset.kind = D.kind;
  document.body.dataset.modules = D.modules.map((m) => m.name).join(",");
  document.body.dataset.messages = String(D.messages.length);
  document.body.dataset.lost = String(D.messages.filter((m) => m.fate === "Lost").length);
  const stateList = [];

  // "nice" tick values (1, 2, 5 × 10^k) covering [lo, hi]
  function ticks(lo, hi, n) {
    const raw = Math.max((hi - lo) / Math.max(n, 1), 1e-9), p = Math.pow(10, Math.floor(Math.log10(raw)));
    const step = [1, 2, 5, 10].map((m) => m * p).find((st) => st >= raw);
    const out = []; for (let v = Math.ceil(lo / step) * step; v <= hi + 1e-9; v += step) out.push(Math.abs(v) < step * 1e-6 ? 0 : v);
    return out;
  }

  // ---- frame lookup
  function frameAt(t) {
    if (!hasPose) return 0;
    let lo = 0, hi = T.length - 1;
    while (lo < hi) { const mid = (lo + hi + 1) >> 1; if (T[mid] <= t) lo = mid; else hi = mid - 1; }
    return lo;
  }

  // ---- top view
  const top = $("top"), tg = top.getContext("2d");
  let bx0 = 0, bx1 = 1, by0 = 0, by1 = 1;
  if (hasPose) {
    bx0 = by0 = Infinity; bx1 = by1 = -Infinity;
    for (const s of D.series) for (const f of s.frames) {
      bx0 = Math.min(bx0, f[0], f[3]); bx1 = Math.max(bx1, f[0], f[3]);
      by0 = Math.min(by0, f[1], f[4]); by1 = Math.max(by1, f[1], f[4]);
    }
    const L = Math.max(...D.modules.map((m) => m.length_m), 0.5);
    bx0 -= L; bx1 += L; by0 -= L; by1 += L;
  }
  const W = top.width, H = top.height, pad = 30;
  const sc = Math.min((W - 2 * pad) / Math.max(bx1 - bx0, 1e-3), (H - 2 * pad) / Math.max(by1 - by0, 1e-3));
  const ox = pad + ((W - 2 * pad) - sc * (bx1 - bx0)) / 2, oy = pad + ((H - 2 * pad) - sc * (by1 - by0)) / 2;
  const px = (x) => ox + (x - bx0) * sc, py = (y) => oy + (y - by0) * sc;
  function hull(g, x, y, psi, L, B, fill, stroke, dash) {
    g.save(); g.translate(px(x), py(y)); g.rotate(psi); g.scale(sc, sc);
    g.beginPath();
    g.moveTo(L / 2, 0); g.lineTo(L / 4, B / 2); g.lineTo(-L / 2, B / 2); g.lineTo(-L / 2, -B / 2); g.lineTo(L / 4, -B / 2);
    g.closePath();
    g.setLineDash(dash ? [4 / sc, 3 / sc] : []);
    g.lineWidth = 1.5 / sc;
    if (fill) { g.fillStyle = fill; g.fill(); }
    g.strokeStyle = stroke; g.stroke();
    g.beginPath(); g.moveTo(0, 0); g.lineTo(L / 2, 0); g.stroke();
    g.restore();
  }
  function drawTop() {
    tg.fillStyle = "#f4f8fb"; tg.fillRect(0, 0, W, H);
    if (!hasPose) { top.style.display = "none"; return; }
    // grid, 1 m
    tg.strokeStyle = "#dde5ec"; tg.lineWidth = 1; tg.fillStyle = "#667";
    let step = sc > 40 ? 1 : sc > 8 ? 5 : sc > 1 ? 20 : 100;
    // at most ~200 grid lines whatever the extent (a huge basin must not hang the page)
    while (Math.max(bx1 - bx0, by1 - by0) / step > 200) step *= 10;
    for (let x = Math.ceil(bx0 / step) * step; x <= bx1; x += step) { tg.beginPath(); tg.moveTo(px(x), 0); tg.lineTo(px(x), H); tg.stroke(); tg.fillText(x.toFixed(0), px(x) + 2, H - 4); }
    for (let y = Math.ceil(by0 / step) * step; y <= by1; y += step) { tg.beginPath(); tg.moveTo(0, py(y)); tg.lineTo(W, py(y)); tg.stroke(); tg.fillText(y.toFixed(0), 2, py(y) - 2); }
    tg.fillText("x (m) →   y (m) ↓   (grid " + step + " m)", W - 170, 12);
    const k = frameAt(now);
    const k0 = frameAt(now - 60);
    D.series.forEach((s, i) => {
      const f = s.frames[Math.min(k, s.frames.length - 1)]; if (!f) return;
      const m = D.modules[i];
      // trail (last 60 s)
      tg.strokeStyle = col(i); tg.globalAlpha = 0.6; tg.lineWidth = 1.5; tg.beginPath();
      for (let j = k0; j <= k && j < s.frames.length; j++) { const g = s.frames[j]; if (j === k0) tg.moveTo(px(g[0]), py(g[1])); else tg.lineTo(px(g[0]), py(g[1])); }
      tg.stroke(); tg.globalAlpha = 1;
      // set point: dashed outline
      hull(tg, f[3], f[4], f[5], m.length_m, m.beam_m, null, col(i), true);
      tg.fillStyle = col(i); tg.beginPath(); tg.arc(px(f[3]), py(f[4]), 2.5, 0, 7); tg.fill();
      // hull to scale
      hull(tg, f[0], f[1], f[2], m.length_m, m.beam_m, col(i) + "55", col(i), false);
      if (m.length_m * sc > 14) { tg.fillStyle = "#111"; tg.fillText(m.name, px(f[0]) - 6, py(f[1]) - m.beam_m * sc / 2 - 5); }
    });
    // berths: the mover's offset in its station's frame, at the station's current pose
    for (const [mi, si, b] of D.berths) {
      const s = D.series[si]; if (!s) continue;
      const f = s.frames[Math.min(k, s.frames.length - 1)]; if (!f) continue;
      const c = Math.cos(f[2]), sn = Math.sin(f[2]);
      const x = f[0] + c * b[0] - sn * b[1], y = f[1] + sn * b[0] + c * b[1];
      tg.strokeStyle = col(mi); tg.setLineDash([2, 2]); tg.beginPath();
      tg.arc(px(x), py(y), 7, 0, 7); tg.stroke(); tg.setLineDash([]);
      tg.fillStyle = col(mi); tg.fillText("berth " + D.modules[mi].name, px(x) - 18, py(y) + 20);
    }
  }

  // ---- lanes
  const lanes = $("lanes"), lg = lanes.getContext("2d");
  const REF = D.refusals || [];
  document.body.dataset.refusals = String(REF.length);
  const rows = [];
  const MAX_LANE_MODULES = 24;
  let laneMods = 0;
  for (let i = 0; i < N && laneMods < MAX_LANE_MODULES; i++) {
    if ((D.manoeuvres[i] || []).length || (D.protocol[i] || []).length) laneMods++;
    if ((D.manoeuvres[i] || []).length || REF.some((f) => f.module === i)) rows.push([i, "manoeuvre", D.manoeuvres[i] || []]);
    if ((D.protocol[i] || []).length) rows.push([i, "protocol", D.protocol[i]]);
  }
  lanes.height = Math.max(60, 22 * rows.length + 26);
  const LX = 150, LW = lanes.width - LX - 10;
  const lx = (t) => LX + (t / tEnd) * LW;
  const stateColour = {};
  const SC = ["#cfe3f3", "#f6d5bf", "#c7eadb", "#efd2e3", "#f7e3b5", "#d5ecf9", "#dddddd", "#fbf5c0"];
  let nsc = 0;
  const sCol = (s) => (stateColour[s] ||= SC[nsc++ % SC.length]);
  function drawLanes() {
    lg.fillStyle = "#fff"; lg.fillRect(0, 0, lanes.width, lanes.height);
    lg.font = "11px system-ui, sans-serif";
    rows.forEach(([i, kind, spans], r) => {
      const y = 6 + r * 22;
      lg.fillStyle = col(i); lg.fillRect(4, y + 4, 10, 10);
      lg.fillStyle = "#222"; lg.fillText(D.modules[i].name + " " + kind, 18, y + 13);
      for (const s of spans) {
        const x0 = lx(s.t0), x1 = lx(s.t1);
        lg.fillStyle = sCol(s.state); lg.fillRect(x0, y, Math.max(1, x1 - x0), 18);
        lg.strokeStyle = "#333"; lg.beginPath(); lg.moveTo(x0, y); lg.lineTo(x0, y + 18); lg.stroke();
        if (x1 - x0 > 30) { lg.fillStyle = "#222"; lg.save(); lg.beginPath(); lg.rect(x0, y, x1 - x0, 18); lg.clip(); lg.fillText(s.state, x0 + 3, y + 13); lg.restore(); }
      }
      if (kind === "manoeuvre") {
        // a manoeuvre still running at its contract's max_s (ContractExceeded)
        for (const [m, t] of D.contracts_exceeded || []) {
          if (m !== i) continue;
          const x = lx(t);
          lg.fillStyle = "#e67e00"; lg.beginPath(); lg.moveTo(x - 5, y); lg.lineTo(x + 5, y); lg.lineTo(x, y + 8); lg.fill();
        }
      }
      // refused commands: a red mark on the manoeuvre lane
      if (kind === "manoeuvre") for (const f of REF) if (f.module === i) {
        const x = lx(f.t);
        lg.fillStyle = "#c00"; lg.beginPath(); lg.moveTo(x, y); lg.lineTo(x - 5, y + 9); lg.lineTo(x + 5, y + 9); lg.closePath(); lg.fill();
        lg.fillRect(x - 0.5, y, 1, 18);
      }
    });
    const ya = 6 + rows.length * 22 + 12;
    lg.fillStyle = "#555";
    for (const t of ticks(0, tEnd, D.kind === "check" ? Math.min(10, tEnd) : 6)) { lg.fillText((D.kind === "check" ? "#" : "") + t.toFixed(0) + (D.kind === "check" ? "" : " s"), lx(t) - 8, ya); }
    lg.strokeStyle = "#c00"; lg.lineWidth = 2; lg.beginPath(); lg.moveTo(lx(now), 0); lg.lineTo(lx(now), lanes.height - 14); lg.stroke(); lg.lineWidth = 1;
  }
  lanes.addEventListener("click", (e) => {
    const r = lanes.getBoundingClientRect();
    const x = (e.clientX - r.left) * lanes.width / r.width;
    if (x >= LX) seek(((x - LX) / LW) * tEnd);
  });
  // state list (readable, and what tests look for)
  const ul = document.createElement("ul"); ul.id = "states";
  if (N > MAX_LANE_MODULES) { const li = document.createElement("li"); li.textContent = "lanes and states of the first " + MAX_LANE_MODULES + " of " + N + " modules"; ul.appendChild(li); }
  for (let i = 0; i < Math.min(N, MAX_LANE_MODULES); i++) {
    const parts = [];
    if ((D.manoeuvres[i] || []).length) parts.push("manoeuvres: " + D.manoeuvres[i].map((s) => s.state).join(" → "));
    if ((D.protocol[i] || []).length) parts.push("protocol: " + D.protocol[i].map((s) => s.state).join(" → "));
    for (const [m, t, name] of D.contracts_exceeded || []) if (m === i) parts.push("contract exceeded: " + name + " at " + t + " s");
    const mine = REF.filter((f) => f.module === i);
    if (mine.length) parts.push("refused: " + mine.slice(0, 5).map((f) => f.manoeuvre + " at " + f.t.toFixed(1) + " s (" + f.why + ")").join(", ") + (mine.length > 5 ? ", … " + (mine.length - 5) + " more" : ""));
    const li = document.createElement("li");
    li.className = "module"; li.dataset.module = D.modules[i].name;
    li.textContent = D.modules[i].name + " — " + (parts.join("; ") || "no state change");
    ul.appendChild(li);
  }
  lanes.after(ul);

  // ---- message sequence chart (SVG)
  const NS = "http://www.w3.org/2000/svg";
  const svg = $("msc");
  const el = (tag, attrs, parent) => { const e = document.createElementNS(NS, tag); for (const k in attrs) e.setAttribute(k, attrs[k]); (parent || svg).appendChild(e); return e; };
  // event rows: every send, receipt and protocol state change, in time order
  const evs = [];
  D.messages.forEach((m) => { evs.push(m.t_send); if (m.t_recv !== null && m.t_recv !== undefined) evs.push(m.t_recv); });
  D.protocol.forEach((lane) => lane.forEach((s, j) => { if (j > 0) evs.push(s.t0); }));
  const uniq = [...new Set(evs)].sort((a, b) => a - b);
  const rowOf = new Map(uniq.map((t, j) => [t, j]));
  const cols = [];
  for (let i = 0; i < N; i++) if ((D.protocol[i] || []).length || D.messages.some((m) => m.from === i || m.to === i)) cols.push(i);
  const colOf = new Map(cols.map((m, j) => [m, j]));
  const NC = cols.length;
  const RH = 18, CW = Math.max(110, Math.min(200, 640 / Math.max(NC, 1))), X0 = 70, Y0 = 30;
  const cx = (i) => X0 + CW * colOf.get(i) + CW / 2;
  const ry = (t) => Y0 + RH * (rowOf.get(t) + 1);
  const hgt = Y0 + RH * (uniq.length + 2);
  svg.setAttribute("width", X0 + CW * NC + 20); svg.setAttribute("height", hgt);
  if (NC === 0) { $("mscwrap").style.display = "none"; }
  el("defs", {}).innerHTML = '<marker id="arr" viewBox="0 0 10 10" refX="10" refY="5" markerWidth="7" markerHeight="7" orient="auto-start-reverse"><path d="M0,0 L10,5 L0,10 z" fill="#333"/></marker>';
  cols.forEach((i) => {
    const m = D.modules[i];
    el("line", { x1: cx(i), y1: Y0, x2: cx(i), y2: hgt, stroke: col(i), "stroke-width": 1.5 });
    const t = el("text", { x: cx(i), y: 16, "text-anchor": "middle", fill: col(i), "font-weight": "bold" }); t.textContent = m.name;
  });
  uniq.forEach((t, j) => { if (j % 5 === 0) { const x = el("text", { x: 4, y: Y0 + RH * (j + 1) + 4, fill: "#777" }); x.textContent = D.kind === "check" ? "#" + Math.floor(t) : t.toFixed(2) + " s"; } });
  // state changes as boxes on the lifelines
  D.protocol.forEach((lane, i) => lane.forEach((s, j) => {
    if (j === 0) { const x = el("text", { x: cx(i), y: Y0 + 10, "text-anchor": "middle", fill: "#333" }); x.textContent = s.state; return; }
    const y = ry(s.t0);
    const g = el("g", { class: "state", "data-t": s.t0 }); g.style.cursor = "pointer";
    const w = 8 + 6.2 * s.state.length;
    el("rect", { x: cx(i) - w / 2, y: y - 9, width: w, height: 15, rx: 4, fill: sCol(s.state), stroke: "#555" }, g);
    const x = el("text", { x: cx(i), y: y + 2, "text-anchor": "middle" }, g); x.textContent = s.state;
    g.addEventListener("click", () => seek(s.t0));
  }));
  const tip = $("tip");
  D.messages.forEach((m) => {
    const g = el("g", { class: "msg", "data-name": m.name, "data-fate": m.fate });
    const y0 = ry(m.t_send), xa = cx(m.from), xb = cx(m.to);
    const colr = m.fate === "Lost" ? "#D55E00" : m.duplicate ? "#E69F00" : m.fate === "Ignored" ? "#888" : "#333";
    if (m.fate === "Lost" || m.t_recv === null || m.t_recv === undefined) {
      const xm = (xa + xb) / 2, ym = y0 + RH * 0.8;
      el("line", { x1: xa, y1: y0, x2: xm, y2: ym, stroke: colr, "stroke-width": 1.5, "stroke-dasharray": m.fate === "Lost" ? "" : "2 3" }, g);
      if (m.fate === "Lost") { const x = el("text", { x: xm - 5, y: ym + 5, fill: colr, "font-size": 16, "font-weight": "bold" }, g); x.textContent = "✕"; }
    } else {
      const y1 = ry(m.t_recv);
      el("line", { x1: xa, y1: y0, x2: xb, y2: y1, stroke: colr, "stroke-width": 1.5, "marker-end": "url(#arr)", "stroke-dasharray": m.fate === "Ignored" ? "5 3" : m.duplicate ? "1 2" : "" }, g);
      if (m.fate === "Ignored") el("circle", { cx: xb, cy: y1, r: 4, fill: "none", stroke: colr }, g);
    }
    const lab = el("text", { x: (xa + xb) / 2, y: y0 + (m.fate === "Lost" ? -2 : (ry(m.t_recv ?? m.t_send) - y0) / 2 - 3), "text-anchor": "middle", fill: colr }, g);
    lab.textContent = m.name + (m.duplicate ? " (dup)" : "");
    const info = m.name + "(" + m.payload + ")  " + D.modules[m.from].name + " → " + D.modules[m.to].name +
      "\nsent " + m.t_send.toFixed(2) + (D.kind === "check" ? "" : " s") + (m.t_recv !== null && m.t_recv !== undefined ? ", delivered " + m.t_recv.toFixed(2) : "") +
      "\n" + (m.fate === "Lost" ? "lost by the network" : m.fate === "Ignored" ? "ignored in " + m.state_after : m.fate === "InFlight" ? "never delivered" : "→ " + m.state_after) + (m.duplicate ? "\nduplicate copy" : "");
    el("title", {}, g).textContent = info;
    g.addEventListener("mousemove", (e) => { tip.style.display = "block"; tip.style.left = e.clientX + 12 + "px"; tip.style.top = e.clientY + 12 + "px"; tip.textContent = info; });
    g.addEventListener("mouseleave", () => { tip.style.display = "none"; });
    g.addEventListener("click", () => seek(m.t_send));
  });
  // state labels above the arrows that end on them
  svg.querySelectorAll("g.state").forEach((g) => svg.appendChild(g));
  const cursor = el("line", { x1: 0, x2: X0 + CW * NC + 20, y1: Y0, y2: Y0, stroke: "#c00", "stroke-width": 1, "stroke-dasharray": "4 3" });
  function drawMscCursor() {
    let j = 0; while (j < uniq.length && uniq[j] <= now) j++;
    const y = Y0 + RH * (j + 0.5);
    cursor.setAttribute("y1", y); cursor.setAttribute("y2", y);
    const wrap = $("mscwrap");
    if (y < wrap.scrollTop + 20 || y > wrap.scrollTop + wrap.clientHeight - 20) wrap.scrollTop = Math.max(0, y - wrap.clientHeight / 2);
  }

  // ---- the lower plot: position or heading with references (Fig 9 is surge); by default the
  // quantity the references move most (heading counted at one hull length per radian)
  const sp = $("surge"), sg = sp.getContext("2d");
  const Q = { x: [0, 3, "x (m): surge position", 1], y: [1, 4, "y (m): sway position", 1], yaw: [2, 5, "ψ (deg): heading", 180 / Math.PI] };
  const qsel = $("plotq");
  if (hasPose && qsel) {
    const L0 = Math.max(...D.modules.map((m) => m.length_m), 0.5);
    const span = (k) => { let lo = Infinity, hi = -Infinity; for (const s of D.series) for (const f of s.frames) { lo = Math.min(lo, f[k]); hi = Math.max(hi, f[k]); } return hi - lo; };
    const sx = span(3), sy = span(4), sw = span(5) * L0;
    qsel.value = sw > sx && sw > sy ? "yaw" : sy > sx ? "y" : "x";
    qsel.addEventListener("change", () => draw());
  }
  const quantity = () => Q[(qsel && qsel.value) || "x"] || Q.x;
  function tick(v) { const s = Math.abs(v) < 1e-9 ? 0 : v; return String(Math.round(s * 1000) / 1000); }
  function drawSurge() {
    const w = sp.width, h = sp.height, L = 48, R = 120, Tp = 20, B = 28;
    sg.fillStyle = "#fff"; sg.fillRect(0, 0, w, h);
    if (!hasPose) { sp.style.display = "none"; return; }
    const [qa, qb, qlabel, qs] = quantity();
    document.body.dataset.plot = qlabel;
    let lo = Infinity, hi = -Infinity;
    for (const s of D.series) for (const f of s.frames) { lo = Math.min(lo, f[qa] * qs, f[qb] * qs); hi = Math.max(hi, f[qa] * qs, f[qb] * qs); }
    const padv = Math.max((hi - lo) * 0.06, 0.05); lo -= padv; hi += padv;
    const X = (t) => L + (t / tEnd) * (w - L - R), Y = (v) => Tp + (1 - (v - lo) / (hi - lo)) * (h - Tp - B);
    sg.strokeStyle = "#999"; sg.strokeRect(L, Tp, w - L - R, h - Tp - B);
    sg.fillStyle = "#333"; sg.font = "11px system-ui, sans-serif";
    sg.strokeStyle = "#eee";
    for (const v of ticks(lo, hi, 6)) { sg.fillText(tick(v), 4, Y(v) + 4); sg.beginPath(); sg.moveTo(L, Y(v)); sg.lineTo(w - R, Y(v)); sg.stroke(); }
    for (const t of ticks(0, tEnd, 6)) { sg.fillText(t.toFixed(0), X(t) - 8, h - 14); }
    sg.fillText("time (s)", w / 2 - 40, h - 2);
    sg.fillText(qlabel, L + 4, Tp - 6);
    D.series.forEach((s, i) => {
      for (const [k, dash, lw] of [[qa, [], 2], [qb, [6, 4], 1.5]]) {
        sg.globalAlpha = k === qb ? 0.9 : 1;
        sg.strokeStyle = col(i); sg.setLineDash(dash); sg.lineWidth = lw; sg.beginPath();
        s.frames.forEach((f, j) => { const x = X(T[j]), y = Y(f[k] * qs); if (j === 0) sg.moveTo(x, y); else sg.lineTo(x, y); });
        sg.stroke();
      }
      const ly = Tp + 14 + i * 30;
      if (i > 5) { if (i === 6) { sg.fillStyle = "#222"; sg.fillText("+ " + (D.series.length - 6) + " more", w - R + 8, ly + 4); } return; }
      sg.setLineDash([]); sg.strokeStyle = col(i); sg.lineWidth = 2; sg.beginPath(); sg.moveTo(w - R + 8, ly); sg.lineTo(w - R + 30, ly); sg.stroke();
      sg.setLineDash([6, 4]); sg.lineWidth = 1.5; sg.beginPath(); sg.moveTo(w - R + 8, ly + 12); sg.lineTo(w - R + 30, ly + 12); sg.stroke();
      sg.setLineDash([]); sg.fillStyle = "#222"; sg.fillText(D.modules[i].name, w - R + 34, ly + 4); sg.fillText(D.modules[i].name + " ref", w - R + 34, ly + 16);
    });
    sg.setLineDash([]); sg.lineWidth = 1; sg.globalAlpha = 1;
    sg.strokeStyle = "#c00"; sg.beginPath(); sg.moveTo(X(now), Tp); sg.lineTo(X(now), h - B); sg.stroke();
  }

  // ---- controls
  const slider = $("slider"), clock = $("clock"), play = $("play");
  function draw() {
    drawTop(); drawLanes(); drawSurge(); drawMscCursor();
    slider.value = String(Math.round((now / tEnd) * 1000));
    clock.textContent = D.kind === "check" ? "step " + now.toFixed(1) + " / " + tEnd : "t = " + now.toFixed(1) + " s / " + tEnd.toFixed(0) + " s";
    document.body.dataset.t = now.toFixed(2);
  }
  function seek(t) { now = Math.max(0, Math.min(tEnd, t)); draw(); }
  slider.addEventListener("input", () => seek((Number(slider.value) / 1000) * tEnd));
  play.addEventListener("click", () => { playing = !playing; play.textContent = playing ? "❚❚ pause" : "▶ play"; last = null; if (playing) requestAnimationFrame(anim); });
  function anim(ts) {
    if (!playing) return;
    if (last !== null) {
      const sp = Number($("speed").value) * (D.kind === "check" ? 0.2 : 1);
      now += ((ts - last) / 1000) * sp;
      if (now >= tEnd) { now = tEnd; playing = false; play.textContent = "▶ play"; }
      draw();
    }
    last = ts;
    if (playing) requestAnimationFrame(anim);
  }
  const h = /[#&]t=([0-9.]+)/.exec(location.hash);
  seek(h ? Number(h[1]) : 0);
  // What the browser test reads: how much of the top view is drawn, and a fingerprint of it.
  if (hasPose) {
    const px0 = tg.getImageData(0, 0, W, H).data;
    let ink = 0, hash = 0;
    for (let j = 0; j < px0.length; j += 4) {
      if (px0[j] !== 244 || px0[j + 1] !== 248 || px0[j + 2] !== 251) ink++;
      hash = (hash * 31 + px0[j] + 7 * px0[j + 1] + 13 * px0[j + 2]) >>> 0;
    }
    document.body.dataset.topInk = String(ink);
    document.body.dataset.topHash = String(hash);
  }
  document.body.dataset.ready = "1";
})();
