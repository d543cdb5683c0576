// paddlebot lab dashboard: the session's state over server-sent events, the plots from GET /dashboard.
"use strict";
const params = new URLSearchParams(window.location.search);
// the session token: the server puts it in the page (a meta tag); beyond the loopback it is also in the URL
const token = document.querySelector('meta[name="paddlebot-token"]')?.content || params.get("token");
const q = (path) => token ? `${path}${path.includes("?") ? "&" : "?"}token=${encodeURIComponent(token)}` : path;
const COLORS = ["#1f77b4", "#d62728", "#2ca02c", "#9467bd", "#ff7f0e", "#8c564b", "#e377c2", "#7f7f7f", "#bcbd22", "#17becf"];
const mm = (v) => v === null ? null : v * 1e3;
const um = (v) => v === null ? null : v * 1e6;
let lastDrawnVersion = -1, drawing = false, lastDraw = 0, updates = 0;

function fmt(v, digits = 3) { return v === null || v === undefined ? "–" : Number(v).toPrecision(digits); }

function showState(st) {
  const el = document.getElementById("status");
  el.textContent = st.status; el.dataset.status = st.status;
  document.getElementById("reason").textContent = st.reason || "";
  document.getElementById("tol").textContent = fmt(um(st.tolerance_m), 3);
  const cur = st.current_phase;
  const rows = [
    ["drive clock", `${fmt(st.time_s / 3600, 4)} h`],
    ["phase", cur ? `#${cur.index}: ${cur.axis}, ${fmt(cur.frequency_Hz, 4)} Hz, ${cur.cycles} cycles, ${fmt(cur.amplitude_T * 1e3, 3)} mT, duty ${fmt(cur.duty, 2)}` : "–"],
    ["phase ends at", cur ? `${fmt(cur.end_s / 3600, 4)} h` : "–"],
    ["coil", st.coils ? `${st.coils.axis}: ${fmt(st.coils.current_A, 3)} A, peak ${fmt(st.coils.peak_voltage_V, 3)} V` : "–"],
    ["phases commanded", st.phases_commanded], ["frames logged", st.frames], ["frames refused", st.rejected],
    ["plan left", st.plan_time_s === null ? "— (no plan yet)" : `${fmt(st.plan_time_s / 3600, 3)} h (first plan ${fmt(st.first_plan_time_s / 3600, 3)} h)`],
  ];
  document.getElementById("summary").innerHTML = rows.map(([k, v]) => `<tr><td>${k}</td><td>${v}</td></tr>`).join("");
  const body = document.querySelector("#robots tbody");
  body.innerHTML = st.robots.map((r) => {
    const e = st.errors_m[r], sd = st.estimate_sd_m[r], t = st.true_errors_m ? st.true_errors_m[r] : null;
    const sdn = sd && sd[0] !== null ? Math.hypot(...sd) : null;
    const cls = e !== null && e <= st.tolerance_m ? "ok" : "far";
    return `<tr data-robot="${r}"><td>${r}</td><td class="${cls} err">${fmt(um(e), 4)}</td><td>${fmt(um(sdn), 2)}</td><td class="true">${fmt(um(t), 4)}</td></tr>`;
  }).join("");
  const over = ["converged", "aborted", "stopped", "ended", "error"].includes(st.status);
  document.getElementById("start").disabled = st.status !== "waiting";
  document.getElementById("pause").disabled = st.status !== "running";
  document.getElementById("resume").disabled = st.status !== "paused";
  document.getElementById("abort").disabled = over;
}

const GREY = "#888";
const axis = (text, more = {}) => ({ title: { text }, ...more });
// Legends sit above the plot, one entry per robot (its colour) and one per line style (grey), so that a
// narrow panel keeps most of its width for the plot. Above, not below: plotly.js would lay a legend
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
    const c = COLORS[i % COLORS.length];
    const tr = d.tracked.position_m[i];
    traces.push({ x: tr.map((p) => mm(p[a])), y: tr.map((p) => mm(p[b])), mode: "markers", marker: { size: 3, color: c, opacity: 0.35 }, name: `${r} tracked`, legendgroup: r, showlegend: false });
    const es = d.points.estimate_m[i];
    traces.push({ x: es.map((p) => mm(p[a])), y: es.map((p) => mm(p[b])), mode: "lines+markers", line: { color: c, width: 2 }, marker: { size: 4 }, name: r, legendgroup: r });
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
    const c = COLORS[i % COLORS.length], t = d.state.targets_m[r];
    const tr = d.tracked.position_m[i], es = d.points.estimate_m[i], last = es.length ? [es[es.length - 1]] : [];
    for (const p of last) for (const k of [0, 1, 2]) if (p[k] !== null) far = Math.max(far, Math.abs(um(p[k] - t[k])));
    [["x", "y", 1], ["x2", "y2", 2]].forEach(([xa, ya, b], s) => {
      const of = (ps) => ({ x: ps.map((p) => offset(p, t, 0)), y: ps.map((p) => offset(p, t, b)), xaxis: xa, yaxis: ya, legendgroup: r });
      traces.push({ ...of(tr), mode: "markers", marker: { size: 3, color: c, opacity: 0.35 }, name: `${r} tracked`, showlegend: false },
        { ...of(es), mode: "lines+markers", line: { color: c, width: 2 }, marker: { size: 4 }, name: r, showlegend: s === 0 },
        { ...of(last), mode: "markers", marker: { size: 10, color: c, line: { color: "#222", width: 1 } }, name: `${r} now`, showlegend: false });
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
  const et = d.state.robots.map((r, i) => ({ x: hours, y: d.points.error_m[i].map(um), mode: "lines+markers", marker: { size: 3 }, line: { color: COLORS[i % COLORS.length] }, name: r }));
  et.push({ x: [0, Math.max(...hours, 1e-3)], y: [tol, tol], mode: "lines", line: { color: "#555", dash: "dot" }, name: "tolerance" });
  Plotly.react("errors", et, { xaxis: axis("drive clock (h)"),
    yaxis: axis("distance from target (µm)", { type: "log" }), margin: MARGIN, legend: LEGEND, uirevision: "e" }, { responsive: true });
  const f = d.maps.frequency_Hz, mt = [];
  d.state.robots.forEach((r, i) => {
    const c = COLORS[i % COLORS.length];
    mt.push(key(r, { mode: "lines", line: { color: c, width: 3 }, legendgroup: r }));
    mt.push({ x: f, y: d.maps.nominal_m_s[i].map(um), mode: "lines", line: { color: c, dash: "dash", width: 1 }, name: `${r} nominal`, legendgroup: r, showlegend: false });
    const L = d.maps.learned[i];
    if (L) {
      const hi = L.mean.map((m, k) => um(m + 2 * L.sd[k])), lo = L.mean.map((m, k) => um(m - 2 * L.sd[k]));
      mt.push({ x: f.concat([...f].reverse()), y: hi.concat([...lo].reverse()), mode: "lines", fill: "toself", fillcolor: c + "22", line: { width: 0 }, name: `${r} learned ±2 sd`, legendgroup: r, showlegend: false, hoverinfo: "skip" });
      mt.push({ x: f, y: L.mean.map(um), mode: "lines", line: { color: c, width: 2 }, name: `${r} learned`, legendgroup: r, showlegend: false });
      const ms = d.maps.measured[i] || [];
      mt.push({ x: ms.map((o) => o[0]), y: ms.map((o) => um(o[1])), error_y: { type: "data", array: ms.map((o) => 2 * um(o[2])), visible: true, color: c, thickness: 1 },
        mode: "markers", marker: { color: c, size: 7, symbol: "circle-open" }, name: `${r} measured (±2 sd)`, legendgroup: r, showlegend: false });
    }
  });
  mt.push(key("nominal", { mode: "lines", line: { color: GREY, dash: "dash", width: 1 } }),
    key("learned", { mode: "lines", line: { color: GREY, width: 2 } }),
    key("learned ±2 sd", { mode: "lines", fill: "toself", fillcolor: GREY + "44", line: { width: 0 } }),
    key("measured (±2 sd)", { mode: "markers", marker: { color: GREY, size: 7, symbol: "circle-open" } }));
  Plotly.react("maps", mt, {
    xaxis: axis("frequency (Hz)", { type: "log" }), yaxis: axis("mean speed (µm/s)"), margin: MARGIN,
    legend: LEGEND, uirevision: "m" }, { responsive: true });
  updates += 1;
  document.body.dataset.updates = String(updates);
  document.body.dataset.drawnVersion = String(d.state.version);
  document.body.dataset.drawnStatus = d.state.status;
}

async function refresh(st) {
  if (drawing || (st.version === lastDrawnVersion)) return;
  const now = Date.now();
  const over = ["converged", "aborted", "stopped", "ended", "error"].includes(st.status);
  if (!over && now - lastDraw < 1000) { setTimeout(() => refresh(st), 1000 - (now - lastDraw)); return; }
  drawing = true;
  try {
    const r = await fetch(q("dashboard"));
    if (r.ok) { const d = await r.json(); lastDrawnVersion = d.state.version; lastDraw = Date.now(); showState(d.state); draw(d); }
  } finally { drawing = false; }
}

async function act(action) {
  const r = await fetch(`control/${action}`, { method: "POST", body: "{}",
    headers: { "Content-Type": "application/json", Authorization: `Bearer ${token}` } });
  const body = await r.json();
  document.getElementById("message").textContent = r.ok ? "" : body.error;
  if (r.ok) showState(body);
}

for (const a of ["start", "pause", "resume", "abort"]) document.getElementById(a).addEventListener("click", () => act(a));
const source = new EventSource(q("events"));
source.onmessage = (ev) => { const st = JSON.parse(ev.data); showState(st); refresh(st); };
source.onerror = () => { document.getElementById("status").textContent = "reconnecting"; };
