// Machine page plots: pole maps (z-plane and (f, zeta) with 3-sigma ellipses, reference classes and
// rule regions), f and zeta vs speed and time per run, and the live waterfall.
import Plotly from "plotly.js-cartesian-dist-min";
import { ellipseTrace, ellipsePoints, axesEllipse } from "./ellipse.js";
import { $, fmtTime, fmtNum } from "./util.js";

const CHANNEL_COLOURS = { x: "#1f77b4", y: "#d62728", xy: "#2ca02c" };
const RUN_COLOURS = ["#1f77b4", "#ff7f0e", "#2ca02c", "#d62728", "#9467bd", "#8c564b", "#e377c2", "#17becf"];
export const ELLIPSE_LIMIT = 60; // newest poles that get an ellipse drawn (all get a point)
const PLOT_CFG = { displaylogo: false, responsive: true };

// Transients: the store's runs when the edge names them (run_id), else contiguous stretches of
// one transient state (a new one when the state changes or after a gap of more than 2 min).
const GAP_NS = 120e9;
function assignTransients(pm) {
  if (pm.segments) return pm.segments;
  const runInfo = new Map(pm.runs.map((r) => [r.id, r]));
  const segs = new Map(), counts = {};
  let nSeg = 0;
  let prev = null, cur = null;
  for (const p of pm.poles) {
    let key, label, st = p.state;
    if (p.run_id !== null && p.run_id !== undefined) {
      const r = runInfo.get(p.run_id);
      key = `run:${p.run_id}`;
      st = r ? r.state : p.state;
      label = `run ${p.run_id} ${st}`;
    } else {
      if (!cur || prev.state !== p.state || p.t_ns - prev.t_ns > GAP_NS) {
        counts[p.state] = (counts[p.state] || 0) + 1;
        cur = { key: `seg:${++nSeg}`, label: `${p.state} ${counts[p.state]}` };
      }
      key = cur.key;
      label = cur.label;
    }
    if (!segs.has(key)) segs.set(key, { key, label, state: st, n: 0 });
    segs.get(key).n++;
    p._seg = key;
    prev = p;
  }
  pm.segments = [...segs.values()];
  return pm.segments;
}

// Poles of the first startup/coastdown form the reference cloud once a later one exists; the
// rest are coloured by channel.
function splitReference(pm) {
  const transients = assignTransients(pm).filter((s) => s.state === "startup" || s.state === "coastdown");
  const refKey = transients.length > 1 ? transients[0].key : null;
  const ref = [], cur = [];
  for (const p of pm.poles) (refKey !== null && p._seg === refKey ? ref : cur).push(p);
  return { ref, cur, refLabel: refKey ? transients[0].label : null };
}

function poleMapTraces(pm, plane) {
  const sigma = pm.sigma || 3;
  const mean = plane === "z" ? (p) => [p.re, p.im] : (p) => [p.f_hz, p.zeta];
  const cov = plane === "z" ? (p) => p.cov_z : (p) => p.cov_fz;
  const traces = [];
  if (plane === "z") {
    const t = Array.from({ length: 361 }, (_, i) => (i * Math.PI) / 180);
    traces.push({ x: t.map(Math.cos), y: t.map(Math.sin), mode: "lines", name: "unit circle", line: { color: "#000", width: 1 }, hoverinfo: "skip" });
  } else {
    for (const c of pm.classes) {
      const fi = c.features.indexOf("f_hz"), zi = c.features.indexOf("zeta");
      if (fi < 0 || zi < 0) continue;
      const e = ellipsePoints([c.mean[fi], c.mean[zi]], [[c.cov[fi][fi], c.cov[fi][zi]], [c.cov[zi][fi], c.cov[zi][zi]]], 3, 97);
      if (e) traces.push({ ...e, mode: "lines", fill: "toself", name: `class ${c.name} (3σ)`, meta: { kind: "class" },
        line: { dash: "dash", color: /health|ref/i.test(c.name) ? "#2ca02c" : "#9467bd" }, opacity: 0.35 });
    }
  }
  for (const r of pm.regions || []) {
    if ((r.plane || "fz") !== plane) continue;
    const e = r.shape === "ellipse" ? axesEllipse(r.center, r.axes, r.angle_rad)
      : { x: [...r.vertices.map((v) => v[0]), r.vertices[0][0]], y: [...r.vertices.map((v) => v[1]), r.vertices[0][1]] };
    traces.push({ ...e, mode: "lines", name: `rule ${r.name} (${r.sense})`, meta: { kind: "region" }, line: { dash: "dot", color: "#555" } });
  }
  const { ref, cur, refLabel } = splitReference(pm);
  if (ref.length) {
    traces.push({ x: ref.map((p) => mean(p)[0]), y: ref.map((p) => mean(p)[1]), mode: "markers", name: `reference cloud (${refLabel}, n=${ref.length})`,
      meta: { kind: "reference" }, marker: { color: "#aaa", size: 4 } });
  }
  const channels = [...new Set(cur.map((p) => p.channel))].sort();
  for (const ch of channels) {
    const ps = cur.filter((p) => p.channel === ch);
    const colour = CHANNEL_COLOURS[ch] || "#444";
    const ell = ellipseTrace(ps.slice(-ELLIPSE_LIMIT), mean, cov, sigma);
    traces.push({ ...ell, mode: "lines", name: `${ch}: ${sigma}σ ellipses`, meta: { kind: "ellipses", channel: ch, sigma, n: Math.min(ps.length, ELLIPSE_LIMIT) },
      line: { color: colour, width: 0.8 }, opacity: 0.6, hoverinfo: "skip", connectgaps: false });
    traces.push({ x: ps.map((p) => mean(p)[0]), y: ps.map((p) => mean(p)[1]), mode: "markers", name: `${ch} poles (n=${ps.length})`,
      meta: { kind: "poles", channel: ch, ids: ps.map((p) => p.id) }, marker: { color: colour, size: 5 },
      text: ps.map((p) => `${fmtTime(p.t)}<br>${fmtNum(p.speed_rpm, 0)} rpm, mode ${p.mode}<br>f ${fmtNum(p.f_hz, 2)} ± ${fmtNum(p.f_sd, 2)} Hz<br>ζ ${fmtNum(p.zeta, 4)} ± ${fmtNum(p.zeta_sd, 4)}`),
      hovertemplate: "%{text}<extra></extra>" });
  }
  return traces;
}

export function drawPoleMaps(pm) {
  const empty = pm.poles.length === 0;
  $("#polemap-note").textContent = empty ? "no poles stored for this machine yet"
    : `every pole with its own ${pm.sigma}σ ellipse from its covariance (98.9 % in 2-D); ellipses for the newest ${ELLIPSE_LIMIT} poles per channel`;
  const zt = poleMapTraces(pm, "z");
  const zpts = pm.poles.flatMap((p) => [[p.re, p.im]]);
  const zoom = (arr, i) => { const v = arr.map((q) => q[i]); const lo = Math.min(...v), hi = Math.max(...v); const pad = Math.max(0.05, 0.25 * (hi - lo)); return [lo - pad, hi + pad]; };
  Plotly.react("polemap-z", zt, {
    title: { text: "z-plane" }, margin: { t: 40, r: 10 }, legend: { orientation: "h", y: -0.2 },
    xaxis: { title: { text: "Re z" }, range: empty ? [-1.1, 1.1] : zoom(zpts, 0), zeroline: true },
    yaxis: { title: { text: "Im z" }, range: empty ? [-1.1, 1.1] : zoom(zpts, 1), scaleanchor: "x", scaleratio: 1 },
  }, PLOT_CFG);
  Plotly.react("polemap-fz", poleMapTraces(pm, "fz"), {
    title: { text: "(f, ζ) plane" }, margin: { t: 40, r: 10 }, legend: { orientation: "h", y: -0.2 },
    xaxis: { title: { text: "natural frequency f [Hz]" } }, yaxis: { title: { text: "damping ratio ζ [-]" } },
  }, PLOT_CFG);
}

export function drawTrajectories(pm) {
  const segs = assignTransients(pm);
  const label = new Map(segs.map((g) => [g.key, g.label]));
  const byRun = new Map();
  for (const p of pm.poles) {
    const key = `${p._seg}|${p.channel}`;
    if (!byRun.has(key)) byRun.set(key, []);
    byRun.get(key).push(p);
  }
  const runColour = new Map();
  const sp = [], tm = [];
  let i = 0;
  for (const [key, ps] of byRun) {
    const seg = ps[0]._seg, ch = ps[0].channel;
    const name = `${label.get(seg)} ${ch}`;
    if (!runColour.has(seg)) runColour.set(seg, RUN_COLOURS[i++ % RUN_COLOURS.length]);
    const colour = runColour.get(seg);
    const symbol = ch === "y" ? "triangle-up" : ch === "xy" ? "square" : "circle";
    const common = { mode: "markers", name, legendgroup: key, marker: { color: colour, size: 5, symbol } };
    const sd3 = (v) => v.map((s) => 3 * s);
    sp.push({ ...common, x: ps.map((p) => p.speed_rpm), y: ps.map((p) => p.f_hz), error_y: { array: sd3(ps.map((p) => p.f_sd)), thickness: 0.6, width: 0 } });
    sp.push({ ...common, showlegend: false, x: ps.map((p) => p.speed_rpm), y: ps.map((p) => p.zeta), yaxis: "y2", error_y: { array: sd3(ps.map((p) => p.zeta_sd)), thickness: 0.6, width: 0 } });
    tm.push({ ...common, x: ps.map((p) => p.t), y: ps.map((p) => p.f_hz) });
    tm.push({ ...common, showlegend: false, x: ps.map((p) => p.t), y: ps.map((p) => p.zeta), yaxis: "y2" });
  }
  const layout = (xt) => ({
    margin: { t: 30, r: 10 }, grid: { rows: 2, columns: 1, pattern: "coupled" },
    xaxis: { title: { text: xt } }, yaxis: { title: { text: "f [Hz]" }, domain: [0.55, 1] }, yaxis2: { title: { text: "ζ [-]" }, domain: [0, 0.45] },
    legend: { orientation: "h", y: -0.25 },
  });
  Plotly.react("traj-speed", sp, { ...layout("running speed [rpm]"), title: { text: "f and ζ vs speed (±3σ)" } }, PLOT_CFG);
  Plotly.react("traj-time", tm, { ...layout("time (UTC)"), title: { text: "f and ζ vs time" }, xaxis: { type: "date", title: { text: "time (UTC)" } } }, PLOT_CFG);
}

export function drawLive(live) {
  const note = $("#live-note");
  const pt = live.available ? live.points.find((p) => p.rows.length) : null;
  if (!pt) {
    note.textContent = live.available ? "waiting for window frames from this machine (live only: the store keeps poles, not samples)"
      : `live waterfall unavailable: ${live.reason}`;
    Plotly.purge("waterfall");
    $("#live-plots").hidden = true;
    return;
  }
  $("#live-plots").hidden = false;
  note.textContent = `point ${pt.point}: last ${pt.rows.length} windows, spectrum of x + j y (negative f: backward whirl)`;
  // One row per speed (newest wins), sorted by speed: spectrum vs speed.
  const rows = new Map();
  for (const r of pt.rows) rows.set(Math.round(r.speed_rpm / 10) * 10, r);
  const keys = [...rows.keys()].sort((a, b) => a - b);
  const top = Math.max(...keys, 1);
  const lines = [1, 2].flatMap((k) => [1, -1].map((sg) => ({ x: [0, (sg * k * top) / 60], y: [0, top], mode: "lines", name: `${k}X`, showlegend: sg > 0, line: { color: "#fff", dash: "dash", width: 1 } })));
  const z = keys.map((k) => rows.get(k).psd_db);
  const zmax = Math.max(...z.map((row) => Math.max(...row)));
  Plotly.react("waterfall", [{ type: "heatmap", x: pt.freqs_hz, y: keys, z, zmin: zmax - 80, zmax, colorscale: "Viridis", colorbar: { title: { text: "dB re 1 m²/Hz" } } }, ...lines], {
    title: { text: "waterfall: spectrum vs speed" }, margin: { t: 40 }, xaxis: { title: { text: "frequency [Hz]" }, range: [pt.freqs_hz[0], pt.freqs_hz[pt.freqs_hz.length - 1]] },
    yaxis: { title: { text: "running speed [rpm]" }, range: [keys[0], keys[keys.length - 1]] }, showlegend: false,
  }, PLOT_CFG);
  // the orbit is the 1X-filtered one of a stored window (diagnosis.js), not this frame's raw samples
}
