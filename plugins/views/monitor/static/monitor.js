// The Kuatro monitor page: reads the server's snapshots from /events (Server-Sent Events) and
// draws them; controls calibration through the POST endpoints of SPEC.md §8. No framework, no
// build step, nothing from the internet. Text from the server goes in with textContent only.
"use strict";

const KEY_QUERY = document.querySelector('meta[name="kuatro-key-query"]').content;
const PALETTE = ["#4ea1ff", "#ff9f43", "#a78bfa", "#2ed3b7", "#f472b6", "#facc15", "#94a3b8", "#fb7185"];
const sensorColour = new Map();
let state = null;
let busy = false;

function colourOf(client) {
  if (!sensorColour.has(client)) sensorColour.set(client, PALETTE[sensorColour.size % PALETTE.length]);
  return sensorColour.get(client);
}

function el(tag, text, cls) {
  const e = document.createElement(tag);
  if (text !== undefined && text !== null) e.textContent = String(text);
  if (cls) e.className = cls;
  return e;
}

function cell(row, text, cls) { const td = el("td", text, cls); row.appendChild(td); return td; }
function fmt(x, digits, unit) { return x === null || x === undefined ? "–" : x.toFixed(digits) + (unit || ""); }
function mm(metres) { return metres === null || metres === undefined ? "–" : (metres * 1000).toFixed(1) + " mm"; }

// ------------------------------------------------------------------------------- tables

function renderHeadline(s) {
  const h = s.headline;
  const people = h.people === 1 ? "1 person tracked" : `${h.people} people tracked`;
  // Left to right as the audience sees them: the order people who appear together are numbered in.
  const order = s.left_to_right && s.left_to_right.length ? ` (left to right: ${s.left_to_right.join(" ")})` : "";
  const headline = document.getElementById("headline");
  headline.textContent = `${h.online}/${h.registered} sensors online · ${people}${order}`;
  headline.dataset.leftToRight = (s.left_to_right || []).join(" ");
}

function renderClients(s) {
  const body = document.querySelector("#clients tbody");
  body.replaceChildren();
  for (const c of s.clients) {
    const row = el("tr");
    row.dataset.client = c.id;
    row.dataset.state = c.state;
    const light = el("span", null, "light state-" + c.state);
    light.title = c.state;
    cell(row).appendChild(light);
    const name = cell(row, c.id);
    const swatch = el("i");
    swatch.style.cssText = `display:inline-block;width:.7em;height:.7em;margin-left:.4em;background:${colourOf(c.id)}`;
    name.appendChild(swatch);
    cell(row, c.type);
    cell(row, fmt(c.fps, 1), "num fps");
    cell(row, c.loss === null ? "–" : (c.loss * 100).toFixed(1) + " %", "num loss");
    cell(row, c.last_frame_age_s === null ? "never" : fmt(c.last_frame_age_s, 2, " s"), "num age");
    cell(row, c.reference ? "reference" : (c.method || (c.calibrated ? "file" : "none")), "method");
    // A simulated sensor's calibration is its scene's truth, not a measured 0 mm; after a
    // calibration from live data, the residual before it on the same data stands beside it.
    const rms = c.rms_note ? c.rms_note : mm(c.rms_m) + (c.rms_before_m != null ? ` (was ${mm(c.rms_before_m)} on the same data)` : "");
    cell(row, rms, "num rms");
    cell(row, c.frames, "num");
    body.appendChild(row);
  }
}

function renderViews(s) {
  const body = document.querySelector("#views tbody");
  body.replaceChildren();
  for (const v of s.views) {
    const row = el("tr");
    const inProcess = v.address === "in-process";
    cell(row, inProcess ? `${v.name} (in-process)` + (v.destination ? ` → ${v.destination}` : "") : v.address);
    cell(row, v.sent === null ? "–" : v.sent, "num");
    cell(row, v.dropped === null ? "–" : v.dropped, "num");
    body.appendChild(row);
  }
  if (!s.views.some(v => v.address !== "in-process")) {
    const row = el("tr");
    cell(row, "no network views registered", "dim").colSpan = 3;
    body.appendChild(row);
  }
  const names = s.plugins.map(p => p.name).join(", ");
  document.getElementById("plugins").textContent = names ? "in-process views: " + names : "";
}

function renderPiece(s) {
  const panel = document.getElementById("piece-panel");
  const p = s.piece;
  panel.hidden = !p;
  if (!p) return;
  document.getElementById("piece-title").textContent = p.title;
  const section = p.section ? `section ${p.section_index + 1}/${p.sections}: ${p.section}` : (p.ended ? "ended" : "not begun");
  document.getElementById("piece-section").textContent = section;
  document.getElementById("piece-time").textContent =
    `t = ${fmt(p.t, 1, " s")}  (in section ${fmt(p.section_t, 1, " s")}) · ${p.notes} notes`;
  const list = document.getElementById("triggers");
  list.replaceChildren();
  for (const t of p.triggers) {
    list.appendChild(el("li", `${fmt(t.t, 1, " s")}  ${t.gesture} → ${t.phrase}` + (t.user !== null ? ` (person ${t.user})` : "")));
  }
  if (!p.triggers.length) list.appendChild(el("li", "none yet", "dim"));
  const notes = p.last_notes.map(n => n.name || n.pitch).join(" ");
  document.getElementById("notes").textContent = notes ? "last notes: " + notes : "";
}

function renderCalibration(s) {
  const c = s.calibration;
  const info = document.getElementById("cal-info");
  const inMemory = Object.keys(c.sensors).length ? "none (in memory)" : "none (identity)";
  const parts = [`file: ${c.path || inMemory}`, `reference: ${c.reference || "–"}`,
                 c.stage ? "stage frame: yes" : "stage frame: no", `method: ${c.method}`];
  info.textContent = parts.join(" · ");
  const live = document.getElementById("live-recal");
  if (document.activeElement !== live && !busy) live.checked = c.live_recalibration;
  document.getElementById("calibrate-seconds").max = c.history_s;
  // A sensor that moved: live re-calibration proposes a refit (recalibrate: propose), to accept.
  const recals = document.getElementById("recalibrations");
  recals.replaceChildren();
  for (const [id, r] of Object.entries(c.recalibrations || {})) {
    const item = el("li", `sensor ${id} moved: a re-calibration is proposed, residual ` +
                          `${fmt(r.before_rms_m * 100, 1, " cm")} → ${fmt(r.after_rms_m * 100, 1, " cm")} `);
    const accept = el("button", "Accept");
    accept.dataset.sensor = id;
    accept.addEventListener("click", e => control(e.target, "api/recalibration/accept", {sensor: id}));
    item.appendChild(accept);
    recals.appendChild(item);
  }
  const status = document.getElementById("cal-status");
  const job = c.job;
  if (job && job.state === "running") status.textContent = `calibrating from the last ${job.seconds} s…`;
  else if (job && job.state === "failed") status.textContent = "calibration failed: " + job.error;
  else if (c.proposal) status.textContent = `new calibration from ${c.proposal.seconds} s (reference ${c.proposal.reference}): accept or discard`;
  else status.textContent = "";
  document.getElementById("calibrate").disabled = busy || (job && job.state === "running");
  const table = document.getElementById("proposal");
  const controls = document.getElementById("proposal-controls");
  table.hidden = controls.hidden = !c.proposal;
  const body = table.querySelector("tbody");
  body.replaceChildren();
  if (c.proposal) {
    for (const p of c.proposal.sensors) {
      const row = el("tr");
      row.dataset.sensor = p.id;
      cell(row, p.id);
      cell(row, p.reference ? "reference" : p.method);
      cell(row, mm(p.before_rms_m), "num before");
      const after = cell(row, mm(p.after_rms_m), "num after");
      if (p.before_rms_m !== null && p.after_rms_m !== null) after.className += p.after_rms_m <= p.before_rms_m ? " better" : " worse";
      cell(row, p.pairs === null ? "–" : p.pairs, "num");
      body.appendChild(row);
    }
  }
  const saved = document.getElementById("cal-saved");
  saved.textContent = c.saved ? `saved ${c.saved.path} at ${new Date(c.saved.t * 1000).toLocaleTimeString()}; in use` : "";
}

function renderLog(s) {
  const bad = Object.entries(s.bad);
  document.getElementById("bad").textContent = bad.length
    ? "bad input: " + bad.map(([k, v]) => `${k} ${v}`).join(", ") : "bad input: none";
  const list = document.getElementById("log");
  list.replaceChildren();
  for (const e of s.log.slice().reverse()) {
    list.appendChild(el("li", `${new Date(e.t * 1000).toLocaleTimeString()} ${e.name}: ${e.message}`, e.level));
  }
  if (!s.log.length) list.appendChild(el("li", "no warnings", "dim"));
}

// ------------------------------------------------------------------------------- drawing

// Each view maps two stage axes onto the canvas: top = (x, z), front = (x, y).
const VIEWS = {top: [0, 2], front: [0, 1]};

function bounds(s, axes) {
  const [a, b] = axes;
  let lo = [-3, axes[1] === 1 ? (s.stage.floor ? -0.2 : -1.5) : -3];
  let hi = [3, axes[1] === 1 ? (s.stage.floor ? 2.4 : 1.5) : 3];
  const grow = p => {
    if (!p || p[a] === null) return;
    lo = [Math.min(lo[0], p[a]), Math.min(lo[1], p[b])];
    hi = [Math.max(hi[0], p[a]), Math.max(hi[1], p[b])];
  };
  for (const c of s.clients) grow(c.origin);
  for (const sp of s.stage.speakers) grow(sp.position);
  for (const p of s.people) grow(p.position);
  return [lo, hi];
}

function projector(canvas, lo, hi) {
  const pad = 30;
  const scale = Math.min((canvas.width - 2 * pad) / (hi[0] - lo[0]), (canvas.height - 2 * pad) / (hi[1] - lo[1]));
  const cx = canvas.width / 2 - scale * (lo[0] + hi[0]) / 2;
  const cy = canvas.height / 2 + scale * (lo[1] + hi[1]) / 2;
  return {scale, at: (u, v) => [cx + u * scale, cy - v * scale]};
}

function drawSkeleton(ctx, P, joints, bones, axes, colour, width) {
  const [a, b] = axes;
  ctx.strokeStyle = colour;
  ctx.lineWidth = width;
  ctx.beginPath();
  for (const [i, j] of bones) {
    const p = joints[i], q = joints[j];
    if (!p || !q || p[0] === null || q[0] === null) continue;
    const [x1, y1] = P.at(p[a], p[b]);
    const [x2, y2] = P.at(q[a], q[b]);
    ctx.moveTo(x1, y1);
    ctx.lineTo(x2, y2);
  }
  ctx.stroke();
}

function drawView(name) {
  const canvas = document.getElementById(name);
  const ctx = canvas.getContext("2d");
  const s = state;
  const axes = VIEWS[name];
  ctx.clearRect(0, 0, canvas.width, canvas.height);
  const [lo, hi] = bounds(s, axes);
  const P = projector(canvas, lo, hi);
  // the floor: a 1 m grid on the top view, the floor line on the front view
  ctx.strokeStyle = "#222a33";
  ctx.lineWidth = 1;
  ctx.beginPath();
  if (name === "top") {
    for (let u = Math.ceil(lo[0] - 1); u <= hi[0] + 1; u++) { ctx.moveTo(...P.at(u, lo[1] - 1)); ctx.lineTo(...P.at(u, hi[1] + 1)); }
    for (let v = Math.ceil(lo[1] - 1); v <= hi[1] + 1; v++) { ctx.moveTo(...P.at(lo[0] - 1, v)); ctx.lineTo(...P.at(hi[0] + 1, v)); }
  } else {
    for (let v = Math.ceil(lo[1]); v <= hi[1]; v++) { ctx.moveTo(...P.at(lo[0] - 1, v)); ctx.lineTo(...P.at(hi[0] + 1, v)); }
  }
  ctx.stroke();
  if (name === "front" && s.stage.floor) {
    ctx.strokeStyle = "#56606d";
    ctx.lineWidth = 2;
    ctx.beginPath();
    ctx.moveTo(...P.at(lo[0] - 1, 0));
    ctx.lineTo(...P.at(hi[0] + 1, 0));
    ctx.stroke();
  }
  // zones
  ctx.strokeStyle = "#6b5b2e";
  ctx.fillStyle = "rgba(242,178,51,0.08)";
  ctx.lineWidth = 1;
  for (const z of s.stage.zones) {
    ctx.beginPath();
    if (z.kind === "cylinder") {
      if (name === "top") {
        const [x, y] = P.at(z.centre[0], z.centre[1]);
        ctx.arc(x, y, z.radius * P.scale, 0, 2 * Math.PI);
      } else {
        const [x1, y1] = P.at(z.centre[0] - z.radius, z.top);
        ctx.rect(x1, y1, 2 * z.radius * P.scale, (z.top - z.bottom) * P.scale);
      }
    } else {
      const [a, b] = axes;
      const [x1, y1] = P.at(z.low[a], z.high[b]);
      ctx.rect(x1, y1, (z.high[a] - z.low[a]) * P.scale, (z.high[b] - z.low[b]) * P.scale);
    }
    ctx.fill();
    ctx.stroke();
  }
  // sensors (their origins) and speakers
  ctx.font = "11px system-ui, sans-serif";
  for (const c of s.clients) {
    if (!c.origin) continue;
    const [x, y] = P.at(c.origin[axes[0]], c.origin[axes[1]]);
    ctx.fillStyle = colourOf(c.id);
    ctx.fillRect(x - 5, y - 5, 10, 10);
    ctx.fillText(c.id, x + 8, y + 4);
  }
  ctx.fillStyle = "#cbd5e1";
  for (const sp of s.stage.speakers) {
    const [x, y] = P.at(sp.position[axes[0]], sp.position[axes[1]]);
    ctx.beginPath();
    ctx.moveTo(x, y - 7); ctx.lineTo(x + 6, y + 5); ctx.lineTo(x - 6, y + 5); ctx.closePath();
    ctx.fill();
    ctx.fillText(sp.name, x + 8, y + 4);
  }
  // where a spatial view places the sound: people's and notes' sources, with object numbers
  for (const src of s.sound_sources || []) {
    const [x, y] = P.at(src.position[axes[0]], src.position[axes[1]]);
    ctx.strokeStyle = src.kind === "note" ? "#facc15" : "#2ed3b7";
    ctx.lineWidth = 1.5;
    ctx.beginPath();
    ctx.arc(x, y, 9, 0, 2 * Math.PI);
    ctx.stroke();
    ctx.fillStyle = ctx.strokeStyle;
    ctx.fillText(String(src.object), x + 11, y + 12);
  }
  // each sensor's view of each body, then the fused skeletons on top
  for (const v of s.skeletons.sensors) drawSkeleton(ctx, P, v.joints, s.bones, axes, colourOf(v.client) + "aa", 1.5);
  ctx.font = "bold 13px system-ui, sans-serif";
  for (const f of s.skeletons.fused) {
    drawSkeleton(ctx, P, f.joints, s.bones, axes, "#ffffff", 3);
    const head = f.joints[3] && f.joints[3][0] !== null ? f.joints[3] : f.joints.find(j => j && j[0] !== null);
    if (head) {
      const [x, y] = P.at(head[axes[0]], head[axes[1]]);
      ctx.fillStyle = "#ffffff";
      ctx.fillText(String(f.id), x + 8, y - 8);
    }
  }
}

function renderLegend(s) {
  const legend = document.getElementById("legend");
  legend.replaceChildren();
  for (const c of s.clients) {
    const span = el("span", c.id);
    const i = el("i");
    i.style.background = colourOf(c.id);
    span.prepend(i);
    legend.appendChild(span);
  }
  const fused = el("span", "fused (person id)");
  const i = el("i");
  i.style.background = "#fff";
  fused.prepend(i);
  legend.appendChild(fused);
}

// ------------------------------------------------------------------------------- the timeline

const SVG_NS = "http://www.w3.org/2000/svg";

function svg(tag, attrs, tip) {
  const e = document.createElementNS(SVG_NS, tag);
  for (const [k, v] of Object.entries(attrs || {})) e.setAttribute(k, String(v));
  if (tip) { const t = document.createElementNS(SVG_NS, "title"); t.textContent = tip; e.appendChild(t); }
  return e;
}

// Spans [start, length, name] of a list of {t, section} starts, the last one ending at `end`.
function spans(starts, end) {
  return starts.map((s, k) => [s.t, Math.max((k + 1 < starts.length ? starts[k + 1].t : end) - s.t, 0), s.section]);
}

// The performance against its plan (as `kuatro perform --timeline` draws it after the show):
// the planned and the played sections, the triggers, the parts' moves and the mappings' values
// of the last seconds, on one time axis from 0 to now (or to the planned end, if later).
function renderTimeline(s) {
  const panel = document.getElementById("timeline-panel");
  const tl = s.timeline;
  panel.hidden = !tl;
  if (!tl) return;
  const root = document.getElementById("timeline");
  const width = Math.max(root.clientWidth || 0, 400);
  const left = 90, right = 12, rowH = 22, moveH = 14, plotH = 70;
  const lastPlanned = tl.planned.length ? tl.planned[tl.planned.length - 1].t : 0;
  const end = Math.max(tl.t, tl.planned_end || 0, lastPlanned, 1);
  const x = t => left + (Math.min(Math.max(t, 0), end) / end) * (width - left - right);
  const colour = name => PALETTE[Math.max(tl.sections.indexOf(name), 0) % PALETTE.length];
  const names = Object.keys(tl.controls);
  let y = 18;
  const height = y + rowH * 3 + moveH * tl.parts.length + (names.length ? plotH + 10 : 0) + 8;
  root.setAttribute("height", height);
  root.setAttribute("viewBox", `0 0 ${width} ${height}`);
  const out = [];
  // The time axis: a tick every "nice" number of seconds.
  const step = [1, 2, 5, 10, 15, 30, 60, 120, 300, 600, 1800].find(v => end / v <= 12) || 3600;
  const axis = svg("g", {class: "axis"});
  for (let t = 0; t <= end + 1e-9; t += step) {
    axis.appendChild(svg("line", {x1: x(t), x2: x(t), y1: 12, y2: height - 4, class: "grid"}));
    if (x(t) > width - 40) continue;  // no label cut off at the right edge
    const label = svg("text", {x: x(t) + 2, y: 10});
    label.textContent = `${t} s`;
    axis.appendChild(label);
  }
  out.push(axis);
  const rowLabel = (text, at) => { const e = svg("text", {x: 4, y: at + 14}); e.textContent = text; out.push(e); };
  const bars = (starts, stop, cls, at, how) => {
    for (const [t, length, name] of spans(starts, stop)) {
      const g = svg("g", {class: cls, "data-section": name});
      const tip = `${name}: ${how} at ${t.toFixed(1)} s` + (length ? `, ${length.toFixed(1)} s` : "");
      g.appendChild(svg("rect", {x: x(t), y: at + 2, width: Math.max(x(t + length) - x(t), 2), height: rowH - 5,
        fill: cls === "planned-section" ? "none" : colour(name), stroke: colour(name), "fill-opacity": 0.75}, tip));
      const label = svg("text", {x: x(t) + 3, y: at + 15, class: "section-label"});
      label.textContent = name;
      g.appendChild(label);
      out.push(g);
    }
  };
  rowLabel("planned", y);
  bars(tl.planned, tl.planned_end != null ? Math.max(tl.planned_end, lastPlanned) : end, "planned-section", y, "planned");
  y += rowH;
  rowLabel("played", y);
  bars(tl.played, tl.end != null ? tl.end : tl.t, "played-section", y, "began");
  y += rowH;
  rowLabel("triggers", y);
  const gestures = [...new Set(tl.triggers.map(tr => tr.gesture))].sort();
  for (const tr of tl.triggers) {
    const who = tr.person === null ? "everyone" : `person ${tr.person}`;
    out.push(svg("line", {x1: x(tr.t), x2: x(tr.t), y1: y + 2, y2: y + rowH - 3, class: "trigger",
      stroke: PALETTE[gestures.indexOf(tr.gesture) % PALETTE.length], "data-gesture": tr.gesture},
      `${tr.t.toFixed(2)} s  ${tr.section}: ${tr.gesture} → ${tr.phrase} (${who})`));
  }
  y += rowH;
  tl.parts.forEach((moves, k) => {
    const e = svg("text", {x: 4, y: y + 11}); e.textContent = `dancer ${k}`; out.push(e);
    for (const m of moves) {
      if (m.at > end) continue;
      out.push(svg("rect", {x: x(m.at), y: y + 2, width: Math.max(x(m.at + m.length) - x(m.at), 2), height: moveH - 4,
        class: "move"}, `dancer ${k}: ${m.move} at ${m.at.toFixed(1)} s (${m.length.toFixed(1)} s)`));
    }
    y += moveH;
  });
  if (names.length) {
    y += 6;
    rowLabel("mappings", y + plotH / 2 - 14);
    out.push(svg("rect", {x: left, y, width: width - left - right, height: plotH, fill: "none", class: "grid"}));
    names.forEach((name, k) => {
      const points = tl.controls[name].map(([t, level]) => `${x(t).toFixed(1)},${(y + plotH - level * plotH).toFixed(1)}`);
      out.push(svg("polyline", {points: points.join(" "), class: "mapping", stroke: PALETTE[(k + 3) % PALETTE.length],
        "data-mapping": name}, `${name} (the last ${tl.window_s} s)`));
    });
  }
  out.push(svg("line", {x1: x(tl.t), x2: x(tl.t), y1: 12, y2: height - 4, class: "now"}, `now: ${tl.t.toFixed(1)} s`));
  root.replaceChildren(...out);
  const legend = document.getElementById("timeline-legend");
  legend.replaceChildren();
  gestures.forEach((g, k) => {
    const span = el("span", g);
    span.style.cssText = `margin-right:1em;border-left:3px solid ${PALETTE[k % PALETTE.length]};padding-left:.3em`;
    legend.appendChild(span);
  });
  names.forEach((name, k) => {
    const span = el("span", `${name} (last ${tl.window_s} s)`);
    span.style.cssText = `margin-right:1em;border-bottom:2px solid ${PALETTE[(k + 3) % PALETTE.length]}`;
    legend.appendChild(span);
  });
}

function render() {
  if (!state) return;
  for (const f of [renderHeadline, renderClients, renderViews, renderPiece, renderTimeline, renderCalibration, renderLog, renderLegend]) {
    try { f(state); } catch (e) { console.error(f.name, e); }
  }
  for (const name of Object.keys(VIEWS)) {
    try { drawView(name); } catch (e) { console.error("draw", name, e); }
  }
}

// ------------------------------------------------------------------------------- controls

async function post(path, body) {
  const response = await fetch(path + KEY_QUERY, {
    method: "POST", headers: {"Content-Type": "application/json"}, body: JSON.stringify(body || {}),
  });
  let answer = {};
  try { answer = await response.json(); } catch (e) { answer = {error: response.statusText}; }
  if (!response.ok) throw new Error(answer.error || response.statusText);
  return answer;
}

async function control(button, path, body) {
  busy = true;
  button.disabled = true;
  const status = document.getElementById("cal-status");
  try {
    await post(path, body);
  } catch (e) {
    status.textContent = e.message;
  } finally {
    busy = false;
    button.disabled = false;
  }
}

document.getElementById("calibrate").addEventListener("click", e => {
  const seconds = Number(document.getElementById("calibrate-seconds").value);
  document.getElementById("cal-status").textContent = `calibrating from the last ${seconds} s…`;
  control(e.target, "api/calibrate", {seconds});
});
document.getElementById("accept").addEventListener("click", e => control(e.target, "api/calibration/save", {}));
document.getElementById("discard").addEventListener("click", e => control(e.target, "api/calibration/discard", {}));
document.getElementById("live-recal").addEventListener("change", e => control(e.target, "api/recalibration", {enabled: e.target.checked}));

// ------------------------------------------------------------------------------- the stream

let pending = false;
function connect() {
  const light = document.getElementById("connection");
  const source = new EventSource("events" + KEY_QUERY);
  source.onopen = () => { light.className = "light state-receiving"; };
  source.onerror = () => { light.className = "light state-silent"; };
  source.onmessage = event => {
    state = JSON.parse(event.data);
    if (!pending) {  // draw at most once per animation frame, always the newest state
      pending = true;
      requestAnimationFrame(() => { pending = false; render(); });
    }
  };
}
connect();
