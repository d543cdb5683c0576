// paddlebot lab dashboard: the session's state over server-sent events, the plots from GET /dashboard.
"use strict";
const params = new URLSearchParams(window.location.search);
// the session token: the server puts it in the page (a meta tag); beyond the loopback it is also in the URL
const token = document.querySelector('meta[name="paddlebot-token"]')?.content || params.get("token");
const q = (path) => token ? `${path}${path.includes("?") ? "&" : "?"}token=${encodeURIComponent(token)}` : path;
// One colour and one marker symbol per robot, the same in every plot, the key and the robots table: the ten
// of matplotlib's tab10 (in an order whose neighbours differ most), then their light tab20 partners; the
// symbols tell robots apart where colours are hard to (colour vision, print).
const COLORS = ["#1f77b4", "#d62728", "#2ca02c", "#9467bd", "#ff7f0e", "#8c564b", "#e377c2", "#7f7f7f", "#bcbd22", "#17becf",
  "#aec7e8", "#ff9896", "#98df8a", "#c5b0d5", "#ffbb78", "#c49c94", "#f7b6d2", "#c7c7c7", "#dbdb8d", "#9edae5"];
const SYMBOLS = [["circle", "\u25cf"], ["square", "\u25a0"], ["diamond", "\u25c6"], ["triangle-up", "\u25b2"],
  ["triangle-down", "\u25bc"], ["star", "\u2605"], ["cross", "\u271a"], ["pentagon", "\u2b1f"], ["hexagon", "\u2b22"],
  ["triangle-left", "\u25c0"]];
const color = (i) => COLORS[i % COLORS.length];
const symbol = (i) => SYMBOLS[i % SYMBOLS.length][0];
const glyph = (i) => SYMBOLS[i % SYMBOLS.length][1];
const hidden = new Set();  // robots the key has hidden from the plots (click a robot in the key)
const mm = (v) => v === null ? null : v * 1e3;
const um = (v) => v === null ? null : v * 1e6;
let lastDrawnVersion = -1, drawing = false, lastDraw = 0, updates = 0;
let lastData = null, slicePick = "play", playSlice = 0;  // the drive slice the speed-map plot shows
const seen = new Map();  // phase index -> the phase (with its coil rows) as this page saw it in play

function fmt(v, digits = 3) { return v === null || v === undefined ? "–" : Number(v).toPrecision(digits); }
// plain digits without trailing zeros: 7 mT, 3.5 mT, 50 %
function num(v, digits = 3) { return v === null || v === undefined ? "–" : String(+Number(v).toPrecision(digits)); }
const drive = (p) => `${num(p.frequency_Hz, 4)} Hz, ${num(p.amplitude_T * 1e3)} mT, duty ${num(p.duty * 100)} %`;

function showState(st) {
  const el = document.getElementById("status");
  el.textContent = st.status; el.dataset.status = st.status;
  document.getElementById("reason").textContent = st.reason || "";
  document.getElementById("tol").textContent = fmt(um(st.tolerance_m), 3);
  const cur = st.current_phase;
  const rows = [
    ["drive clock", `${fmt(st.time_s / 3600, 4)} h`],
    ["phase", cur ? `#${cur.index}: ${cur.axis}, ${drive(cur)}, ${cur.cycles} cycles` : "–"],
    ["phase ends at", cur ? `${fmt(cur.end_s / 3600, 4)} h` : "–"],
    ["coil", st.coils ? `${st.coils.axis}: ${fmt(st.coils.current_A, 3)} A, peak ${fmt(st.coils.peak_voltage_V, 3)} V` : "–"],
    ["phases commanded", st.phases_commanded], ["frames logged", st.frames], ["frames refused", st.rejected],
    ["plan left", st.plan_time_s === null ? "— (no plan yet)" : `${fmt(st.plan_time_s / 3600, 3)} h (first plan ${fmt(st.first_plan_time_s / 3600, 3)} h)`],
  ];
  document.getElementById("summary").innerHTML = rows.map(([k, v]) => `<tr><td>${k}</td><td>${v}</td></tr>`).join("");
  showKey(st.robots);
  const body = document.querySelector("#robots tbody");
  body.innerHTML = st.robots.map((r, i) => {
    const e = st.errors_m[r], sd = st.estimate_sd_m[r], t = st.true_errors_m ? st.true_errors_m[r] : null;
    const sdn = sd && sd[0] !== null ? Math.hypot(...sd) : null;
    const cls = e !== null && e <= st.tolerance_m ? "ok" : "far";
    return `<tr data-robot="${r}"><td><span class="mark" style="color:${color(i)}">${glyph(i)}</span> ${r}</td><td class="${cls} err">${fmt(um(e), 4)}</td><td>${fmt(um(sdn), 2)}</td><td class="true">${fmt(um(t), 4)}</td></tr>`;
  }).join("");
  if (cur) seen.set(cur.index, { ...cur, coils: st.coils });
  showPhases(cur);
  const over = ["converged", "aborted", "stopped", "ended", "error"].includes(st.status);
  document.getElementById("start").disabled = st.status !== "waiting";
  document.getElementById("pause").disabled = st.status !== "running";
  document.getElementById("resume").disabled = st.status !== "paused";
  document.getElementById("abort").disabled = over;
}

// The robot key above the plots: one entry per robot (its colour and symbol); a click hides or shows the
// robot in every plot, a double click shows it alone. The plots' own legends give only the line styles, so they stay small at ten robots.
function showKey(robots) {
  const key = document.getElementById("robot-key");
  if (key.dataset.robots === robots.join("\n")) return;
  key.dataset.robots = robots.join("\n");
  key.innerHTML = robots.map((r, i) => `<button type="button" class="robot" data-robot="${r}" aria-pressed="true" title="click: show or hide ${r}; double click: ${r} alone">` +
    `<span class="mark" style="color:${color(i)}">${glyph(i)}</span>${r}</button>`).join("");
  key.querySelectorAll("button.robot").forEach((b) => b.addEventListener("click", () => {
    const r = b.dataset.robot;
    if (hidden.has(r)) hidden.delete(r); else hidden.add(r);
    b.setAttribute("aria-pressed", String(!hidden.has(r)));
    if (lastData) draw(lastData);
  }));
  // a double click (its two clicks cancel out) shows the robot alone, or every robot if it already was
  key.querySelectorAll("button.robot").forEach((b) => b.addEventListener("dblclick", () => {
    const alone = robots.every((r) => (r === b.dataset.robot) !== hidden.has(r));
    hidden.clear();
    if (!alone) robots.forEach((r) => { if (r !== b.dataset.robot) hidden.add(r); });
    key.querySelectorAll("button.robot").forEach((x) => x.setAttribute("aria-pressed", String(!hidden.has(x.dataset.robot))));
    if (lastData) draw(lastData);
  }));
}

// The phases table: the phase in play, then the earlier ones this page saw, each with its drive and,
// with a [coils] section, the coil current and peak voltage the driver plays.
function showPhases(cur) {
  const rows = [...seen.values()].sort((a, b) => b.index - a.index).slice(0, 12);
  const coils = rows.some((p) => p.coils);
  const cols = ["#", "axis", "f (Hz)", "B (mT)", "duty (%)", "cycles"].concat(coils ? ["coil (A)", "peak (V)"] : []);
  document.querySelector("#phases thead").innerHTML = `<tr>${cols.map((c) => `<th>${c}</th>`).join("")}</tr>`;
  document.querySelector("#phases tbody").innerHTML = rows.length ? rows.map((p) => {
    const c = p.coils ? [fmt(p.coils.current_A, 3), fmt(p.coils.peak_voltage_V, 3)] : ["–", "–"];
    const cells = [p.index, p.axis, num(p.frequency_Hz, 4), num(p.amplitude_T * 1e3), num(p.duty * 100), p.cycles].concat(coils ? c : []);
    return `<tr data-index="${p.index}"${cur && cur.index === p.index ? ' class="now"' : ""}>${cells.map((v) => `<td>${v}</td>`).join("")}</tr>`;
  }).join("") : `<tr><td colspan="${cols.length}">no phase played yet</td></tr>`;
}

const GREY = "#888";
const axis = (text, more = {}) => ({ title: { text }, ...more });
// Legends sit above the plot, one entry per line style (grey; the robots are in the key above the panels),
// so that a narrow panel keeps most of its width for the plot however many robots there are. Above, not below: plotly.js would lay a legend
// below over the x-axis title; the plots' titles are the panels' headings (HTML) for the same reason.
const LEGEND = { orientation: "h", x: 0, xanchor: "left", y: 1.02, yanchor: "bottom", itemwidth: 30, tracegroupgap: 0, font: { size: 10 } };
const MARGIN = { l: 55, r: 10, t: 10, b: 40 };
const key = (name, style) => ({ x: [null], y: [null], name, legendgroup: `key ${name}`, hoverinfo: "skip", ...style });

function circle(x, y, r, color, xref = "x", yref = "y") {
  return { type: "circle", xref, yref, x0: x - r, x1: x + r, y0: y - r, y1: y + r, line: { color, width: 1, dash: "dot" } };
}

function view(d, a, b, names) {
  const traces = [], shapes = [];
  const tol = mm(d.state.tolerance_m);
  d.state.robots.forEach((r, i) => {
    if (hidden.has(r)) return;
    const c = color(i), sym = symbol(i);
    const tr = d.tracked.position_m[i];
    traces.push({ x: tr.map((p) => mm(p[a])), y: tr.map((p) => mm(p[b])), mode: "markers", marker: { size: 3, color: c, opacity: 0.35 }, name: `${r} tracked`, legendgroup: r, showlegend: false });
    const es = d.points.estimate_m[i];
    traces.push({ x: es.map((p) => mm(p[a])), y: es.map((p) => mm(p[b])), mode: "lines+markers", line: { color: c, width: 2 }, marker: { size: 5, symbol: sym }, name: r, legendgroup: r, showlegend: false });
    if (d.plan_ahead_m.length) {
      const pa = d.plan_ahead_m[i];
      traces.push({ x: pa.map((p) => mm(p[a])), y: pa.map((p) => mm(p[b])), mode: "lines", line: { color: c, dash: "dash", width: 1.5 }, name: `${r} plan ahead`, legendgroup: r, showlegend: false });
    }
    const t = d.state.targets_m[r];
    traces.push({ x: [mm(t[a])], y: [mm(t[b])], mode: "markers", marker: { symbol: "x", size: 10, color: c }, name: `${r} target`, legendgroup: r, showlegend: false });
    shapes.push(circle(mm(t[a]), mm(t[b]), tol, c));
  });
  traces.push(key("tracked", { mode: "markers", marker: { size: 4, color: GREY, opacity: 0.5 } }),
    key("estimated", { mode: "lines+markers", line: { color: GREY, width: 2 }, marker: { size: 4 } }),
    key("plan ahead", { mode: "lines", line: { color: GREY, dash: "dash", width: 1.5 } }),
    key("target", { mode: "markers", marker: { symbol: "x", size: 9, color: GREY } }));
  return { traces, layout: {
    xaxis: axis(`${names[0]} (mm)`), yaxis: axis(`${names[1]} (mm)`, { scaleanchor: "x" }), shapes,
    margin: MARGIN, legend: LEGEND, uirevision: names.join("") } };
}

// Each robot's offset from its own target in um, x-y and x-z side by side: the tolerance is one circle
// at the origin, and the axes follow the robots in from 10 tolerances down to 3.
function near(d) {
  const tol = um(d.state.tolerance_m), traces = [];
  const offset = (p, t, k) => (p[k] === null ? null : um(p[k] - t[k]));
  let far = 0;
  d.state.robots.forEach((r, i) => {
    if (hidden.has(r)) return;
    const c = color(i), sym = symbol(i), t = d.state.targets_m[r];
    const tr = d.tracked.position_m[i], es = d.points.estimate_m[i], last = es.length ? [es[es.length - 1]] : [];
    for (const p of last) for (const k of [0, 1, 2]) if (p[k] !== null) far = Math.max(far, Math.abs(um(p[k] - t[k])));
    [["x", "y", 1], ["x2", "y2", 2]].forEach(([xa, ya, b], s) => {
      const of = (ps) => ({ x: ps.map((p) => offset(p, t, 0)), y: ps.map((p) => offset(p, t, b)), xaxis: xa, yaxis: ya, legendgroup: r });
      traces.push({ ...of(tr), mode: "markers", marker: { size: 3, color: c, opacity: 0.35 }, name: `${r} tracked`, showlegend: false },
        { ...of(es), mode: "lines+markers", line: { color: c, width: 2 }, marker: { size: 5, symbol: sym }, name: r, showlegend: false },
        { ...of(last), mode: "markers", marker: { size: 10, color: c, symbol: sym, line: { color: "#222", width: 1 } }, name: `${r} now`, showlegend: false });
    });
  });
  traces.push(key("tracked", { mode: "markers", marker: { size: 4, color: GREY, opacity: 0.5 } }),
    key("estimated", { mode: "lines+markers", line: { color: GREY, width: 2 }, marker: { size: 4 } }),
    key("latest estimate", { mode: "markers", marker: { size: 9, color: GREY, line: { color: "#222", width: 1 } } }),
    key("tolerance", { mode: "lines", line: { color: "#555", dash: "dot", width: 1 } }));
  const span = Math.min(Math.max(1.15 * far, 3 * tol), 10 * tol), range = [-span, span], constrain = "domain";
  document.getElementById("near-title").textContent = `Near the targets: each robot's offset Δ from its target, ±${+span.toPrecision(2)} µm (tolerance circles)`;
  return { traces, layout: {
    xaxis: axis("Δx (µm)", { domain: [0, 0.45], range, constrain }), yaxis: axis("Δy (µm)", { range, scaleanchor: "x", constrain }),
    xaxis2: axis("Δx (µm)", { domain: [0.55, 1], range, constrain, anchor: "y2" }), yaxis2: axis("Δz (µm)", { range, scaleanchor: "x2", constrain, anchor: "x2" }),
    shapes: [circle(0, 0, tol, "#555"), circle(0, 0, tol, "#555", "x2", "y2")], margin: MARGIN, legend: LEGEND, uirevision: "n" } };
}

function draw(d) {
  const xy = view(d, 0, 1, ["x", "y"]), xz = view(d, 0, 2, ["x", "z"]), nt = near(d);
  Plotly.react("xy", xy.traces, xy.layout, { responsive: true });
  Plotly.react("xz", xz.traces, xz.layout, { responsive: true });
  Plotly.react("near", nt.traces, nt.layout, { responsive: true });
  const tol = um(d.state.tolerance_m);
  const hours = d.points.time_s.map((t) => t / 3600);
  const et = d.state.robots.map((r, i) => ({ x: hours, y: d.points.error_m[i].map(um), mode: "lines+markers",
    marker: { size: 4, symbol: symbol(i) }, line: { color: color(i) }, name: r, showlegend: false })).filter((t) => !hidden.has(t.name));
  et.push({ x: [0, Math.max(...hours, 1e-3)], y: [tol, tol], mode: "lines", line: { color: "#555", dash: "dot" }, name: "tolerance" });
  Plotly.react("errors", et, { xaxis: axis("drive clock (h)"),
    yaxis: axis("distance from target (µm)", { type: "log" }), margin: MARGIN, legend: LEGEND, showlegend: true, uirevision: "e" }, { responsive: true });
  drawMaps(d);
  updates += 1;
  document.body.dataset.updates = String(updates);
  document.body.dataset.drawnVersion = String(d.state.version);
  document.body.dataset.drawnStatus = d.state.status;
}

// The speed maps over the drive: one slice (amplitude, duty) of the request's grid at a time, over
// frequency (a frequency-only request is one slice).
const same = (a, b) => Math.abs(a - b) <= 1e-9 * Math.max(Math.abs(a), Math.abs(b));

// The request's drive grid in words: "8 frequencies, 0.5-20 Hz × 2 amplitudes (7, 14 mT) × 2 duties (30, 50 %)";
// one amplitude or duty: "8 frequencies, 0.5-20 Hz at 7 mT and 50 % duty"
function gridText(m) {
  const f = m.frequency_Hz, uniq = (k) => [...new Set(m.slices.map((s) => s[k]))];
  const dims = [[uniq("amplitude_T"), 1e3, "mT", "amplitudes", ""], [uniq("duty"), 100, "%", "duties", " duty"]];
  const many = dims.filter(([vs]) => vs.length > 1).map(([vs, x, unit, what]) => ` × ${vs.length} ${what} (${vs.map((v) => num(v * x)).join(", ")} ${unit})`);
  const one = dims.filter(([vs]) => vs.length === 1).map(([vs, x, unit, , what]) => `${num(vs[0] * x)} ${unit}${what}`);
  return `The request's drive: ${f.length} frequencies, ${num(Math.min(...f))}-${num(Math.max(...f))} Hz${many.join("")}` +
    (one.length ? ` at ${one.join(" and ")}` : "") + ".";
}

function pickSlice(m, cur) {
  if (cur) {
    const k = m.slices.findIndex((s) => same(s.amplitude_T, cur.amplitude_T) && same(s.duty, cur.duty));
    if (k >= 0) playSlice = k;
  }
  const sel = document.getElementById("slice");
  const runs = m.slices.map((_, k) => m.measured.reduce((n, ms) => n + ms.filter((o) => o[3] === k).length, 0));
  const texts = ["the slice in play"].concat(m.slices.map((s, k) => `${s.label}${k === playSlice ? " (in play)" : ""}: ${runs[k]} measured`));
  if (sel.options.length !== texts.length) {
    sel.innerHTML = texts.map((t, k) => `<option value="${k ? k - 1 : "play"}">${t}</option>`).join("");
    sel.value = slicePick;
  } else texts.forEach((t, k) => { if (sel.options[k].textContent !== t) sel.options[k].textContent = t; });
  document.getElementById("slice-pick").hidden = m.slices.length < 2;
  document.getElementById("grid").textContent = gridText(m);
  const k = slicePick === "play" ? playSlice : Number(slicePick);
  return k < m.slices.length ? k : 0;
}

function drawMaps(d) {
  const m = d.maps, f = m.frequency_Hz, mt = [];
  const s = pickSlice(m, d.state.current_phase), label = m.slices[s].label;
  const at = (rows) => (rows && rows[s]) || [];
  const plus = (a, b, k) => (a === null || b === null ? null : um(a + k * b));
  d.state.robots.forEach((r, i) => {
    if (hidden.has(r)) return;
    const c = color(i);
    mt.push({ x: f, y: at(m.nominal_m_s[i]).map(um), mode: "lines", line: { color: c, dash: "dash", width: 1 }, name: `${r} nominal`, legendgroup: r, showlegend: false });
    const L = m.learned[i];
    if (L) {
      const mean = at(L.mean), sd = at(L.sd), ok = f.map((_, k) => k).filter((k) => mean[k] !== null && sd[k] !== null);
      const band = ok.map((k) => plus(mean[k], sd[k], 2)).concat([...ok].reverse().map((k) => plus(mean[k], sd[k], -2)));
      mt.push({ x: ok.map((k) => f[k]).concat([...ok].reverse().map((k) => f[k])), y: band, mode: "lines", fill: "toself", fillcolor: c + "22", line: { width: 0 }, name: `${r} learned ±2 sd`, legendgroup: r, showlegend: false, hoverinfo: "skip" });
      mt.push({ x: f, y: mean.map(um), mode: "lines", line: { color: c, width: 2 }, name: `${r} learned`, legendgroup: r, showlegend: false });
      const ms = (m.measured[i] || []).filter((o) => o[3] === s);
      mt.push({ x: ms.map((o) => o[0]), y: ms.map((o) => um(o[1])), error_y: { type: "data", array: ms.map((o) => 2 * um(o[2])), visible: true, color: c, thickness: 1 },
        mode: "markers", marker: { color: c, size: 7, symbol: `${symbol(i)}-open` }, name: `${r} measured (±2 sd)`, legendgroup: r, showlegend: false });
    }
  });
  mt.push(key("nominal", { mode: "lines", line: { color: GREY, dash: "dash", width: 1 } }),
    key("learned", { mode: "lines", line: { color: GREY, width: 2 } }),
    key("learned ±2 sd", { mode: "lines", fill: "toself", fillcolor: "#88888844", line: { width: 0 } }),
    key("measured (±2 sd)", { mode: "markers", marker: { color: GREY, size: 7, symbol: "circle-open" } }));
  document.getElementById("maps-title").textContent = `Speed maps${label ? ` at ${label} duty` : ""}: learned (±2 sd band) beside nominal`;
  Plotly.react("maps", mt, {
    xaxis: axis("frequency (Hz)", { type: "log" }), yaxis: axis("mean speed (µm/s)"), margin: MARGIN,
    legend: LEGEND, uirevision: `m${s}` }, { responsive: true });
  document.getElementById("maps").dataset.slice = String(s);
}

async function refresh(st) {
  if (drawing || (st.version === lastDrawnVersion)) return;
  const now = Date.now();
  const over = ["converged", "aborted", "stopped", "ended", "error"].includes(st.status);
  if (!over && now - lastDraw < 1000) { setTimeout(() => refresh(st), 1000 - (now - lastDraw)); return; }
  drawing = true;
  try {
    const r = await fetch(q("dashboard"));
    if (r.ok) { const d = await r.json(); lastData = d; lastDrawnVersion = d.state.version; lastDraw = Date.now(); showState(d.state); draw(d); }
  } finally { drawing = false; }
}

async function act(action) {
  const r = await fetch(`control/${action}`, { method: "POST", body: "{}",
    headers: { "Content-Type": "application/json", Authorization: `Bearer ${token}` } });
  const body = await r.json();
  document.getElementById("message").textContent = r.ok ? "" : body.error;
  if (r.ok) showState(body);
}

document.getElementById("slice").addEventListener("change", (ev) => { slicePick = ev.target.value; if (lastData) drawMaps(lastData); });
for (const a of ["start", "pause", "resume", "abort"]) document.getElementById(a).addEventListener("click", () => act(a));
const source = new EventSource(q("events"));
source.onmessage = (ev) => { const st = JSON.parse(ev.data); showState(st); refresh(st); };
source.onerror = () => { document.getElementById("status").textContent = "reconnecting"; };
