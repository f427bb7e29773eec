// crane-gateway monitor: draws each snapshot of the stream (/ws, snapshot.schema.json).
// Hand-written SVG, no library: everything the page needs ships in the package.
"use strict";

const SVG = "http://www.w3.org/2000/svg";
const GAUGE = [-0.1, 0.5]; // the Wb gauges' scale, as in the terminal view
const JOINTS = [["slew", "slew"], ["inner", "inner arm"], ["outer", "outer arm"], ["telescope", "telescope"]];
const $ = (id) => document.getElementById(id);

function fmt(v, digits = 3, unit = "") {
  return v === null || v === undefined ? "-" : v.toFixed(digits) + unit;
}

function el(name, attrs = {}, text = null) {
  const node = document.createElementNS(SVG, name);
  for (const [k, v] of Object.entries(attrs)) node.setAttribute(k, v);
  if (text !== null) node.textContent = text;
  return node;
}

function html(name, attrs = {}, text = null) {
  const node = document.createElement(name);
  for (const [k, v] of Object.entries(attrs)) node.setAttribute(k, v);
  if (text !== null) node.textContent = text;
  return node;
}

function gauge(svg, value, wb) {
  svg.replaceChildren();
  const x = (v) => (400 * (Math.min(Math.max(v, GAUGE[0]), GAUGE[1]) - GAUGE[0])) / (GAUGE[1] - GAUGE[0]);
  svg.append(
    el("rect", { x: 0, y: 0, width: x(wb.stop), height: 16, fill: "#5a1f1c" }),
    el("rect", { x: x(wb.stop), y: 0, width: x(wb.warn) - x(wb.stop), height: 16, fill: "#5c4813" }),
    el("rect", { x: x(wb.warn), y: 0, width: 400 - x(wb.warn), height: 16, fill: "#1d4026" }),
  );
  if (value !== null) {
    const colour = value < wb.stop ? "#f85149" : value < wb.warn ? "#d29922" : "#3fb950";
    svg.append(el("rect", { x: 0, y: 5, width: x(value), height: 6, fill: colour }));
    svg.append(el("rect", { x: Math.max(0, x(value) - 2), y: 0, width: 3, height: 16, fill: colour }));
  }
}

function trend(svg, snap) {
  svg.replaceChildren();
  const W = 640, H = 220, L = 44, B = 18;
  const t = snap.wb_trend, wb = snap.wb;
  const now = snap.t_s ?? 0;
  const span = t.t_s.length ? Math.min(60, Math.max(1, now - t.t_s[0])) : 60;
  const values = [...t.fused, ...t.model, ...t.measured].filter((v) => v !== null);
  const lo = Math.min(wb.stop - 0.02, ...values), hi = Math.max(wb.warn + 0.02, ...values);
  const x = (s) => L + ((W - L - 4) * (span - (now - s))) / span;
  const y = (v) => 4 + ((H - B - 8) * (hi - v)) / (hi - lo);
  svg.append(
    el("rect", { x: L, y: y(wb.stop), width: W - L - 4, height: Math.max(0, y(lo) - y(wb.stop)), fill: "#3a1a19" }),
    el("rect", { x: L, y: y(wb.warn), width: W - L - 4, height: y(wb.stop) - y(wb.warn), fill: "#3b2f10" }),
    el("line", { x1: L, x2: W - 4, y1: y(wb.stop), y2: y(wb.stop), stroke: "#f85149", "stroke-dasharray": "4 3" }),
    el("line", { x1: L, x2: W - 4, y1: y(wb.warn), y2: y(wb.warn), stroke: "#d29922", "stroke-dasharray": "4 3" }),
    el("text", { x: L, y: H - 2, class: "axis-label" }, `-${span.toFixed(0)} s`),
    el("text", { x: W - 4, y: H - 2, "text-anchor": "end", class: "axis-label" }, "now"),
  );
  // y labels: the stop bound first, then the ends of the scale where they do not overlap it
  const placed = [];
  for (const [v, text, dy] of [[wb.stop, String(wb.stop), 4], [hi, hi.toFixed(2), 10], [lo, lo.toFixed(2), 0]]) {
    const at = y(v) + dy;
    if (placed.every((p) => Math.abs(p - at) >= 12)) {
      placed.push(at);
      svg.append(el("text", { x: L - 4, y: at, "text-anchor": "end", class: "axis-label" }, text));
    }
  }
  for (const [key, colour, width] of [["measured", "#3fb950", 1.2], ["model", "#58a6ff", 1.2], ["fused", "#ffffff", 2]]) {
    let d = "";
    let pen = "M";
    t[key].forEach((v, i) => {
      if (v === null) { pen = "M"; return; }
      d += `${pen}${x(t.t_s[i]).toFixed(1)},${y(v).toFixed(1)} `;
      pen = "L";
    });
    if (d) svg.append(el("path", { d, fill: "none", stroke: colour, "stroke-width": width, class: `series ${key}` }));
  }
}

function contour(svg, snap) {
  svg.replaceChildren();
  const supports = snap.supports_m;
  const pts = [...supports, ...snap.cog_trail_m, ...(snap.cog_m ? [snap.cog_m] : [])];
  const xs = pts.map((p) => p[0]), zs = pts.map((p) => p[1]);
  const m = 0.5;
  const x0 = Math.min(...xs) - m, x1 = Math.max(...xs) + m, z0 = Math.min(...zs) - m, z1 = Math.max(...zs) + m;
  const s = Math.min(400 / (x1 - x0), 400 / (z1 - z0));
  const cx = (x0 + x1) / 2, cz = (z0 + z1) / 2;
  const X = (x) => 200 + (x - cx) * s, Y = (z) => 200 - (z - cz) * s; // z up, as the TUI
  const axis = snap.governing_axis ? Number(snap.governing_axis.slice(1)) : 0;
  supports.forEach((p, i) => {
    const q = supports[(i + 1) % supports.length];
    const governing = axis === i + 1;
    svg.append(el("line", {
      x1: X(p[0]), y1: Y(p[1]), x2: X(q[0]), y2: Y(q[1]),
      stroke: governing ? "#f85149" : "#8b98a5", "stroke-width": governing ? 4 : 2,
      class: governing ? "edge governing" : "edge",
    }));
    const mx = (X(p[0]) + X(q[0])) / 2, my = (Y(p[1]) + Y(q[1])) / 2;
    const ox = (mx - 200) * 0.08, oy = (my - 200) * 0.08;
    svg.append(el("text", { x: mx + ox, y: my + oy + 4, "text-anchor": "middle", fill: governing ? "#f85149" : "#8b98a5" }, `k${i + 1}`));
    const lx = X(p[0]) + (X(p[0]) >= 200 ? 8 : -8), ly = Y(p[1]) + (Y(p[1]) >= 200 ? 16 : -8);
    svg.append(el("text", { x: lx, y: ly, "text-anchor": X(p[0]) >= 200 ? "start" : "end" }, `S${i + 1}`));
  });
  if (snap.cog_trail_m.length > 1) {
    const d = snap.cog_trail_m.map((p, i) => `${i ? "L" : "M"}${X(p[0]).toFixed(1)},${Y(p[1]).toFixed(1)}`).join(" ");
    svg.append(el("path", { d, fill: "none", stroke: "#39c5cf", "stroke-width": 1.5, class: "trail" }));
  }
  if (snap.cog_m) {
    svg.append(el("circle", { cx: X(snap.cog_m[0]), cy: Y(snap.cog_m[1]), r: 6, fill: "#f2cc60", class: "cog" }));
  }
  svg.append(el("text", { x: 6, y: 394, class: "axis-label" }, "x along the truck \u2192 rear, z \u2191"));
}

function reactions(snap) {
  const box = $("reactions");
  box.replaceChildren();
  const known = snap.reactions_kn.filter((r) => r !== null);
  const top = Math.max(60, 20 * Math.ceil(Math.max(0, ...known) / 20));
  const least = known.length ? Math.min(...known) : null;
  snap.reactions_kn.forEach((r, i) => {
    const row = html("div", { class: r !== null && r === least ? "bar least" : "bar" });
    const track = html("div", { class: "track" });
    const fill = html("div", { class: "fill" });
    fill.style.width = `${r === null ? 0 : Math.max(0, (100 * r) / top)}%`;
    track.append(fill);
    row.append(html("span", {}, `Ry${i + 1}`), html("span", { id: `ry${i + 1}` }, fmt(r, 1, " kN")), track);
    box.append(row);
  });
  $("min-reaction").textContent = fmt(snap.min_reaction_kn, 2, " kN");
}

function limits(snap) {
  const table = $("limits");
  table.replaceChildren();
  const head = html("tr");
  head.append(html("th", {}, ""), html("th", {}, "+"), html("th", {}, "-"));
  table.append(head);
  for (const [key, label] of JOINTS) {
    const row = html("tr");
    row.append(html("th", {}, label));
    for (const dir of ["pos", "neg"]) {
      const pct = snap.limits_pct ? snap.limits_pct[key][dir] : null;
      const colour = pct === 100 ? "#3fb950" : pct === 0 ? "#f85149" : "#d29922";
      const cell = html("td", { id: `limit-${key}-${dir}` });
      const track = html("span", { class: "track" });
      const fill = html("span", { class: "fill" });
      fill.style.width = `${pct ?? 0}%`;
      fill.style.background = colour;
      fill.style.display = "block";
      track.append(fill);
      cell.append(`${fmt(pct, 0, "%").padStart(5)} `, track);
      row.append(cell);
    }
    table.append(row);
  }
  const j = snap.joints;
  $("joints").textContent = `joints ${fmt(j.slew_deg, 1, "\u00b0")} ${fmt(j.inner_deg, 1, "\u00b0")} ` +
    `${fmt(j.outer_deg, 1, "\u00b0")} ${fmt(j.telescope_m, 2, " m")}`;
}

function events(snap) {
  const list = $("events");
  list.replaceChildren();
  for (const e of snap.events.slice(-16)) {
    const item = html("li", { class: e.kind });
    const what = e.kind === "mode" && e.previous ? `${e.previous} \u2192 ${e.name}` : e.name;
    const label = { stop_released: "released", fault_cleared: "cleared" }[e.kind] ?? e.kind;
    item.append(html("span", { class: "t" }, `${e.t_s.toFixed(2)} s`), html("span", { class: e.kind }, label.padEnd(9)), ` ${what}`);
    list.append(item);
  }
}

function sensors(snap) {
  const table = $("sensors");
  table.replaceChildren();
  for (const s of snap.sensors) {
    const row = html("tr");
    const age = s.age_s === null ? "never" : `${(1000 * s.age_s).toFixed(0)} ms`;
    row.append(
      html("td", {}, s.message),
      html("td", { class: s.status && s.status !== "OK" ? "warn" : "" }, s.status ?? ""),
      html("td", { class: s.stale ? "age bad" : "age" }, age),
      html("td", { class: s.invalid ? "bad" : "dim" }, s.invalid ? `${s.invalid} bad` : ""),
    );
    table.append(row);
  }
}

function render(snap) {
  const src = snap.source;
  $("source").textContent = `${src.kind} ${src.name}${src.speed && src.speed !== 1 ? ` \u00d7${src.speed}` : ""}`;
  $("clock").textContent = `t ${fmt(snap.t_s, 2, " s")} \u00b7 ${snap.frames.toLocaleString("en")} frames` +
    (snap.invalid_frames ? ` \u00b7 ${snap.invalid_frames} invalid` : "");
  $("playback").textContent = src.ended && src.until_s !== null ? `held at --until ${src.until_s} s` : src.ended ? "end of log" : src.paused ? "paused" : (src.broke ? `stopped: ${src.broke}` : "");
  for (const key of ["fused", "model", "measured"]) {
    $(`wb-${key}`).textContent = fmt(snap.wb[key]);
    gauge($(`gauge-${key}`), snap.wb[key], snap.wb);
  }
  $("gauge-note").textContent = `scale ${GAUGE[0]} .. ${GAUGE[1]}; stop bound ${snap.wb.stop}, warning band to ${snap.wb.warn}`;
  trend($("trend"), snap);
  contour($("contour"), snap);
  $("axis").textContent = `governing axis ${snap.governing_axis ?? "-"}`;
  $("cog").textContent = snap.cog_m ? `(${snap.cog_m[0].toFixed(2)}, ${snap.cog_m[1].toFixed(2)}) m` : "-";
  const mode = $("mode");
  mode.textContent = snap.mode ?? "-";
  mode.className = `mode ${snap.mode ?? ""}`;
  const stop = $("stop");
  stop.textContent = snap.stop ?? "none";
  stop.className = snap.stop ? "active" : "ok";
  $("last-stop").textContent = snap.last_stop && !snap.stop ? `(last ${snap.last_stop.reason} at ${snap.last_stop.t_s.toFixed(2)} s)` : "";
  const faults = $("faults");
  faults.textContent = snap.faults.length ? snap.faults.join(", ") : "none";
  faults.className = snap.faults.length ? "bad" : "ok";
  $("watchdog").textContent = snap.watchdog ?? "-";
  $("payload").textContent = fmt(snap.payload_kg, 0, " kg");
  $("wind").textContent = fmt(snap.wind_m_s, 1, " m/s");
  reactions(snap);
  limits(snap);
  events(snap);
  sensors(snap);
  document.body.dataset.snapshots = String(Number(document.body.dataset.snapshots) + 1);
  document.body.dataset.ended = String(src.ended);
  if (!src.ended) document.body.dataset.seenLive = "true";
  document.body.dataset.seq = String(snap.seq);
}

// Draw at most once a frame, always the newest state.
let pending = null;
function schedule(snap) {
  const first = pending === null;
  pending = snap;
  if (first) requestAnimationFrame(() => { const s = pending; pending = null; render(s); });
}

function connect() {
  const ws = new WebSocket(`${location.protocol === "https:" ? "wss" : "ws"}://${location.host}/ws`);
  ws.onopen = () => { $("link").textContent = "live"; $("link").className = "ok"; document.body.dataset.connected = "true"; };
  ws.onmessage = (msg) => schedule(JSON.parse(msg.data));
  ws.onclose = () => {
    $("link").textContent = "not connected"; $("link").className = "bad";
    document.body.dataset.connected = "false";
    setTimeout(connect, 1000);
  };
}
connect();
