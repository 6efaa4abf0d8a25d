// Run page: one startup or coastdown, measured vs model. Measured poles come from the pole history in
// the run's time range, measured 1X from the run's Bode series; the model (calibrated, and the
// named cause's extension) from the diagnosis body's `curves`. SI from the API, rpm/µm/deg/Hz here.
import Plotly from "plotly.js-cartesian-dist-min";
import { api, ApiError } from "./api.js";
import { $, el, fmtTime, fmtNum, fmtValue, causeBadge, statusBadge, setStatus, num, um } from "./util.js";

const PLOT_CFG = { displaylogo: false, responsive: true };
const C = { x: "#1f77b4", y: "#d62728", xy: "#2ca02c", model: "#000", candidate: "#e08a00", bands: "#7f7f7f" };
const SYMBOL = { x: "circle", y: "triangle-up", xy: "square" };

async function optional(path) {
  try { return await api(path); } catch (e) {
    if (e instanceof ApiError && (e.status === 404 || e.status === 422)) return { _missing: e.message };
    throw e;
  }
}

// All pages of the run's poles from the pole history (paged by cursor), harmonics left out.
async function runPoles(run) {
  const items = [];
  let cursor = null;
  for (let i = 0; i < 20; i++) {
    const q = new URLSearchParams({ start: run.t_start, end: run.t_end_query, limit: "1000" });
    if (cursor) q.set("cursor", cursor);
    const page = await api(`/machines/${run.machine_id}/poles?${q}`);
    items.push(...page.items);
    cursor = page.next_cursor;
    if (!cursor) break;
  }
  return items.filter((p) => !p.harmonic);
}

// The first mode of a window is its lowest-frequency free-vibration pole per point and channel: the
// store's `mode` is a tracking id (first track seen = 0), not the order of the mode.
export function splitFirstMode(poles) {
  const first = new Map();
  for (const p of poles) {
    const k = `${p.t_ns}|${p.point}|${p.channel}`;
    const q = first.get(k);
    if (!q || p.f_hz < q.f_hz) first.set(k, p);
  }
  const chosen = new Set(first.values());
  return { first: poles.filter((p) => chosen.has(p)), other: poles.filter((p) => !chosen.has(p)) };
}

// curves.<side>.<key>: one value per speed band, direction x under the plain key and y under the
// `_y` one (service/jobs/body.py); null when the side or the key is absent.
const CURVE_KEYS = { amp: ["amp_1x_m", "amp_1x_y_m"], phase: ["phase_1x_deg", "phase_1x_y_deg"], f: ["f1_hz", "f1_y_hz"], zeta: ["zeta1", "zeta1_y"] };
function curve(curves, side, quantity, ch = "x") {
  const c = curves && curves[side];
  const v = c ? c[CURVE_KEYS[quantity][ch === "y" ? 1 : 0]] : null;
  return Array.isArray(v) ? v : null;
}
const SIDES = (body) => [
  ["measured", "measured (diagnosis bands)", { color: C.bands, dash: "dot" }, "lines+markers"],
  ["model", "model (calibrated)", { color: C.model, width: 2 }, "lines"],
  ["candidate", `model + ${body ? body.cause : "candidate"}`, { color: C.candidate, dash: "dash", width: 2 }, "lines"]];
// direction y drawn thinner and lighter than x, same colour family
const yLine = (line) => ({ ...line, width: 1, dash: line.dash || "solid" });

export async function renderRun(runId) {
  delete $("#run-view").dataset.loaded;
  const run = await api(`/dashboard/runs/${runId}`);
  $("#run-title").replaceChildren(
    el("a", { href: `#/machine/${run.machine_id}` }, `${run.site} / ${run.machine}`), ` — run ${run.id} `, statusBadge(run.state));
  $("#run-summary").textContent = `${run.run_key}: ${fmtTime(run.t_start)} to ${fmtTime(run.t_end)}, ` +
    `${fmtNum(run.rpm_min, 0)} – ${fmtNum(run.rpm_max, 0)} rpm, ${run.windows.length} windows${run.closed ? "" : " (still open)"}`;
  const [diag, bodeX, bodeY, poles] = await Promise.all([
    optional(`/runs/${runId}/diagnosis`),
    optional(`/runs/${runId}/bode?channel=x&order=1`),
    optional(`/runs/${runId}/bode?channel=y&order=1`),
    runPoles(run),
  ]);
  const body = diag._missing ? null : diag;
  const curves = body ? body.curves : null;
  drawCause(body, diag._missing);
  drawPolesVsSpeed(poles, curves, body);
  const bodes = [bodeX, bodeY].filter((b) => !b._missing && b.points.length);
  drawBode(bodes, curves, body, bodeX._missing);
  drawReport(body);
  await setupOrbit(run, bodes[0]);
  $("#run-view").dataset.loaded = String(run.id); // everything above is drawn (tests wait on it)
  setStatus(`run ${run.id}: ${poles.length} poles, ${bodes.reduce((n, b) => n + b.points.length, 0)} 1X vectors, ` +
    (body ? `diagnosis ${body.cause}` : "no diagnosis yet"));
}

function drawCause(body, missing) {
  const box = $("#run-cause");
  if (!body) {
    box.replaceChildren(el("p", { class: "hint" }, `no diagnosis for this run yet (${missing})`));
    box.dataset.cause = "";
    return;
  }
  box.dataset.cause = body.cause;
  const basis = body.info && body.info.verdict_basis;
  box.replaceChildren(
    el("p", { class: "cause-line" }, "Cause: ", causeBadge(body.cause), " held-out gain ",
      el("strong", { id: "run-gain" }, fmtNum(body.gain, 2)), basis ? ` (verdict basis: ${basis})` : ""),
    el("p", { id: "run-explanation", class: "explanation" }, body.explanation || ""));
}

function drawPolesVsSpeed(all, curves, body) {
  const { first: poles, other } = splitFirstMode(all);
  const tr = [];
  if (other.length) {
    // hidden until asked for (click the legend): higher modes and spurious poles would set the axes
    const common = { mode: "markers", name: `other poles (n=${other.length})`, legendgroup: "other", visible: "legendonly", marker: { color: "#bbb", size: 4 } };
    tr.push({ ...common, x: other.map((p) => p.speed_rpm), y: other.map((p) => p.f_hz), meta: { kind: "other", quantity: "f" } });
    tr.push({ ...common, showlegend: false, x: other.map((p) => p.speed_rpm), y: other.map((p) => p.zeta), yaxis: "y2", meta: { kind: "other", quantity: "zeta" } });
  }
  for (const ch of [...new Set(poles.map((p) => p.channel))].sort()) {
    const ps = poles.filter((p) => p.channel === ch);
    const common = { mode: "markers", legendgroup: `m-${ch}`, marker: { color: C[ch] || "#444", size: 6, symbol: SYMBOL[ch] || "circle" } };
    const text = ps.map((p) => `${p.point} ${ch}, ${fmtNum(p.speed_rpm, 0)} rpm<br>f ${fmtNum(p.f_hz, 2)} ± ${fmtNum(p.f_sd, 2)} Hz, ζ ${fmtNum(p.zeta, 4)}`);
    tr.push({ ...common, name: `measured ${ch} (first-mode poles, ±3σ)`, meta: { kind: "measured", quantity: "f", channel: ch },
      x: ps.map((p) => p.speed_rpm), y: ps.map((p) => p.f_hz), error_y: { array: ps.map((p) => 3 * p.f_sd), thickness: 0.6, width: 0 },
      text, hovertemplate: "%{text}<extra></extra>" });
    tr.push({ ...common, showlegend: false, meta: { kind: "measured", quantity: "zeta", channel: ch }, yaxis: "y2",
      x: ps.map((p) => p.speed_rpm), y: ps.map((p) => p.zeta), error_y: { array: ps.map((p) => 3 * p.zeta_sd), thickness: 0.6, width: 0 } });
  }
  const rpm = curves ? curves.speed_rpm.map(num) : [];
  for (const [side, label, line0, mode] of SIDES(body)) {
    for (const ch of ["x", "y"]) {
      const line = ch === "x" ? line0 : yLine(line0), name = `${label} ${ch}`, kind = side === "measured" ? "bands" : side;
      const f = curve(curves, side, "f", ch), z = curve(curves, side, "zeta", ch);
      const common = { x: rpm, mode, legendgroup: `${side}-${ch}`, line, marker: { size: 4, color: line.color, symbol: SYMBOL[ch] } };
      if (f) tr.push({ ...common, y: f.map(num), name, meta: { kind, quantity: "f", channel: ch } });
      if (z) tr.push({ ...common, y: z.map(num), name, showlegend: !f, yaxis: "y2", meta: { kind, quantity: "zeta", channel: ch } });
    }
  }
  $("#run-poles-note").textContent = (poles.length ? `${poles.length} first-mode poles of the run from the pole history (lowest f per window and channel)` : "no poles stored in this run's time range") +
    (curves ? "; model lines from the diagnosis" : "; no model curves (no diagnosis yet)");
  Plotly.react("run-poles", tr, {
    title: { text: "first mode vs speed: measured vs model" }, margin: { t: 40, r: 10 }, grid: { rows: 2, columns: 1, pattern: "coupled" },
    xaxis: { title: { text: "running speed [rpm]" } }, yaxis: { title: { text: "natural frequency f [Hz]" }, domain: [0.55, 1] },
    yaxis2: { title: { text: "damping ratio ζ [-]" }, domain: [0, 0.45] }, legend: { orientation: "h", y: -0.2 },
  }, PLOT_CFG);
}

function drawBode(bodes, curves, body, missing) {
  const amp = [], polar = [];
  for (const b of bodes) {
    const pts = b.points, ch = b.channel;
    const meta = (q) => ({ kind: "measured", quantity: q, channel: ch, compensated: b.compensated });
    const common = { mode: "lines+markers", legendgroup: `m-${ch}`, line: { color: C[ch], width: 1 }, marker: { color: C[ch], size: 5, symbol: SYMBOL[ch] } };
    const rpm = pts.map((p) => p.speed_rpm);
    amp.push({ ...common, name: `measured ${b.point || ""} ${ch}`, meta: meta("amp"), x: rpm, y: pts.map((p) => um(p.amp_m)),
      error_y: { array: pts.map((p) => (num(p.amp_sd_m) === null ? 0 : 3e6 * p.amp_sd_m)), thickness: 0.6, width: 0 } });
    amp.push({ ...common, showlegend: false, meta: meta("phase"), x: rpm, y: unwrapDeg(pts.map((p) => p.phase_deg)), yaxis: "y2" });
    polar.push({ ...common, name: `measured ${ch}`, meta: meta("polar"), ...polarXY(pts.map((p) => p.amp_m), pts.map((p) => p.phase_deg)),
      text: rpm.map((r) => `${fmtNum(r, 0)} rpm`), hovertemplate: "%{text}<extra></extra>" });
  }
  const rpm = curves ? curves.speed_rpm.map(num) : [];
  for (const [side, label, line0] of SIDES(body).slice(1)) {
    for (const ch of ["x", "y"]) {
      const a = curve(curves, side, "amp", ch), ph = curve(curves, side, "phase", ch);
      if (!a) continue;
      const line = ch === "x" ? line0 : yLine(line0), name = `${label} ${ch}`, group = `${side}-${ch}`;
      amp.push({ x: rpm, y: a.map(um), mode: "lines", name, legendgroup: group, line, meta: { kind: side, quantity: "amp", channel: ch } });
      if (!ph) continue;
      amp.push({ x: rpm, y: unwrapDeg(ph), mode: "lines", showlegend: false, legendgroup: group, line, yaxis: "y2", meta: { kind: side, quantity: "phase", channel: ch } });
      polar.push({ ...polarXY(a, ph), mode: "lines", name, legendgroup: group, line, meta: { kind: side, quantity: "polar", channel: ch },
        text: rpm.map((r) => `${fmtNum(r, 0)} rpm`), hovertemplate: "%{text}<extra></extra>" });
    }
  }
  $("#run-bode-note").textContent = (bodes.length ? "measured 1X per window (±3σ)" : `no measured 1X vectors for this run (${missing})`) +
    (curves ? "; model per speed band from the diagnosis" : "; no model curves (no diagnosis yet)") +
    ". Phase: lag of the 1X peak after the keyphasor, unwrapped along speed.";
  Plotly.react("run-bode", amp, {
    title: { text: "Bode 1X: measured vs model" }, margin: { t: 40, r: 10 }, grid: { rows: 2, columns: 1, pattern: "coupled" },
    xaxis: { title: { text: "running speed [rpm]" } }, yaxis: { title: { text: "1X amplitude [µm]" }, domain: [0.55, 1], rangemode: "tozero" },
    yaxis2: { title: { text: "1X phase [deg]" }, domain: [0, 0.45] }, legend: { orientation: "h", y: -0.2 },
  }, PLOT_CFG);
  Plotly.react("run-polar", [...polarGrid(polar), ...polar], {
    title: { text: "polar 1X" }, margin: { t: 40, r: 10 }, legend: { orientation: "h", y: -0.2 },
    xaxis: { title: { text: "A cos φ [µm]" }, zeroline: true }, yaxis: { title: { text: "A sin φ [µm]" }, scaleanchor: "x", scaleratio: 1, zeroline: true },
  }, PLOT_CFG);
}

// Phase lag [deg] made continuous along speed (the API and the body give it in [0, 360): a lag
// growing through 360 would otherwise jump back to 0 mid-curve); gaps stay null. Each series is
// then shifted by whole turns so that its top-speed value lies in [0, 360): the noisy low-speed
// end must not decide the branch, or measured and model curves would sit turns apart.
export function unwrapDeg(values) {
  const out = [];
  let prev = null, offset = 0;
  for (const v of values.map(num)) {
    if (v === null) { out.push(null); continue; }
    if (prev !== null) offset -= 360 * Math.round((v + offset - prev) / 360);
    prev = v + offset;
    out.push(prev);
  }
  const last = [...out].reverse().find((v) => v !== null);
  const shift = last === undefined ? 0 : 360 * Math.floor(last / 360);
  return out.map((v) => (v === null ? null : v - shift));
}

// A polar plot of amplitude A and phase φ drawn on cartesian axes: (A cos φ, A sin φ) in µm, the
// same for measured and model so both use one convention.
function polarXY(amp_m, phase_deg) {
  const x = [], y = [];
  for (let i = 0; i < amp_m.length; i++) {
    const a = um(amp_m[i]), p = num(phase_deg[i]);
    const ok = a !== null && p !== null;
    x.push(ok ? a * Math.cos((p * Math.PI) / 180) : null);
    y.push(ok ? a * Math.sin((p * Math.PI) / 180) : null);
  }
  return { x, y };
}

// Amplitude circles under the polar traces (rings at round µm values).
function polarGrid(traces) {
  const r = Math.max(0, ...traces.flatMap((t) => t.x.map((v, i) => (v === null ? 0 : Math.hypot(v, t.y[i])))));
  if (!(r > 0)) return [];
  const step = 10 ** Math.floor(Math.log10(r));
  const rings = [];
  for (let k = step; k <= r * 1.05 + step; k += step) rings.push(k);
  const th = Array.from({ length: 73 }, (_, i) => (i * Math.PI) / 36);
  return rings.map((k, i) => ({ x: th.map((t) => k * Math.cos(t)), y: th.map((t) => k * Math.sin(t)), mode: "lines", hoverinfo: "skip",
    name: `${fmtValue(k)} µm rings`, showlegend: i === 0, legendgroup: "rings", line: { color: "#ccc", width: 1 }, meta: { kind: "grid" } }));
}

// ---------------------------------------------------------------------------------- report
function table(id, head, rows) {
  return el("table", { id, class: "report" }, el("thead", {}, el("tr", {}, head.map((h) => el("th", {}, h)))),
    el("tbody", {}, rows));
}

function drawReport(body) {
  const box = $("#run-report");
  if (!body) { box.replaceChildren(el("p", { class: "hint" }, "the report appears when the run has been diagnosed")); return; }
  const parts = [];
  const job = body.job || {};
  parts.push(el("p", { class: "hint" }, `model version ${job.model_version ?? "–"}, healthy reference run `,
    job.reference_run_id ? el("a", { href: `#/run/${job.reference_run_id}` }, String(job.reference_run_id)) : "none"));
  parts.push(el("h3", {}, "Baseline calibration"));
  parts.push(table("run-calibration", ["parameter", "value"],
    Object.entries(body.calibration || {}).map(([k, v]) => el("tr", {}, el("td", {}, k), el("td", {}, fmtValue(v))))));
  parts.push(el("h3", {}, "Candidate extensions (fitted on part of the bands, scored on the others)"));
  const cands = [...(body.candidates || [])].sort((a, b) => b.gain - a.gain);
  parts.push(table("run-candidates", ["cause", "parameters", "held-out error before", "after", "gain"],
    cands.map((c) => el("tr", { class: c.cause === body.cause ? "chosen" : "", dataset: { cause: c.cause } },
      el("td", {}, c.cause), el("td", {}, fmtValue(c.parameters)), el("td", { class: "num" }, fmtNum(c.heldout_error_before, 3)),
      el("td", { class: "num" }, fmtNum(c.heldout_error_after, 3)), el("td", { class: "num" }, fmtNum(c.gain, 3))))));
  const fit = body.info && body.info.fit;
  if (fit && fit.residuals && fit.residuals.length) {
    parts.push(el("h3", {}, `Largest held-out residuals of the ${fit.residuals_of || "calibrated"} model`));
    parts.push(el("p", { class: "hint" }, `noise yardstick ${fmtNum(fit.noise_yardstick_error, 2)}; none needs the calibrated model within ` +
      `${fmtNum(fit.explained_below, 2)}, a named cause its candidate within ${fmtNum(fit.candidate_explained_below, 2)}`));
    parts.push(table("run-fit-residuals", ["feature", "error", "worst speed [rpm]", "worst [σ]", "direction"],
      fit.residuals.map((r) => el("tr", {}, el("td", {}, r.feature), el("td", { class: "num" }, fmtNum(r.error, 2)),
        el("td", { class: "num" }, fmtNum(r.worst_speed_rpm, 0)), el("td", { class: "num" }, fmtNum(r.worst_sigma, 1)), el("td", {}, r.direction)))));
  }
  const fam = (body.residuals_nominal && body.residuals_nominal.families) || {};
  parts.push(el("h3", {}, `Residuals of the nominal model (error ${fmtNum(body.residuals_nominal && body.residuals_nominal.error, 2)})`));
  parts.push(table("run-residuals", ["family", "error", "worst direction", "worst speed [rpm]", "worst [σ]"],
    Object.entries(fam).map(([k, r]) => el("tr", { dataset: { family: k } }, el("td", {}, k), el("td", { class: "num" }, fmtNum(r.error, 2)),
      el("td", {}, r.worst_direction || ""), el("td", { class: "num" }, fmtNum(r.worst_speed_rpm, 0)), el("td", { class: "num" }, fmtNum(r.worst_sigma, 1))))));
  box.replaceChildren(...parts);
}

// ----------------------------------------------------------------------------------- orbit
// Default window: the one nearest the measured 1X amplitude peak (the resonance), else the middle.
function setupOrbit(run, bode) {
  const sel = $("#run-orbit-window");
  const ws = run.windows;
  if (!ws.length) { sel.replaceChildren(); $("#run-orbit-note").textContent = "no stored windows in this run"; Plotly.purge("run-orbit"); return; }
  let pick = ws[Math.floor(ws.length / 2)];
  if (bode && bode.points.length) {
    const peak = bode.points.reduce((a, b) => (num(b.amp_m) > num(a.amp_m) ? b : a));
    pick = ws.find((w) => w.id === peak.window_id) || ws.reduce((a, b) => (Math.abs(b.t_ns - peak.t_ns) < Math.abs(a.t_ns - peak.t_ns) ? b : a));
  }
  sel.replaceChildren(...ws.map((w) => el("option", { value: w.id, selected: w.id === pick.id },
    `${w.point} ${fmtTime(w.t)} ${fmtNum(w.speed_rpm, 0)} rpm`)));
  sel.onchange = () => drawOrbit("run-orbit", "#run-orbit-note", Number(sel.value));
  return drawOrbit("run-orbit", "#run-orbit-note", pick.id);
}

export async function drawOrbit(div, noteSel, windowId, order = 1) {
  const o = await optional(`/windows/${windowId}/orbit?order=${order}`);
  if (o._missing) {
    $(noteSel).textContent = `no ${order}X orbit for window ${windowId} (${o._missing})`;
    Plotly.purge(div);
    return;
  }
  const x = o.x_m.map(um), y = o.y_m.map(um);
  const k = o.key_index ?? 0;
  $(noteSel).textContent = `window ${o.window_id} at ${fmtNum(o.speed_rpm, 0)} rpm, ${fmtTime(o.t0_ns / 1e6)}: ${order}X-filtered over one turn; dot = keyphasor`;
  Plotly.react(div, [
    { x: [...x, x[0]], y: [...y, y[0]], mode: "lines", name: `${order}X orbit`, line: { color: C.x, width: 2 }, meta: { kind: "orbit", window_id: o.window_id, order } },
    { x: [x[k]], y: [y[k]], mode: "markers", name: "keyphasor", marker: { color: "#000", size: 9 }, meta: { kind: "key" } },
  ], {
    title: { text: `${order}X orbit at ${fmtNum(o.speed_rpm, 0)} rpm` }, margin: { t: 40, r: 10 }, showlegend: false,
    xaxis: { title: { text: "x [µm]" }, zeroline: true }, yaxis: { title: { text: "y [µm]" }, scaleanchor: "x", scaleratio: 1, zeroline: true },
  }, PLOT_CFG);
}
