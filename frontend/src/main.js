// PoleWatch dashboard: fleet overview (with each machine's last diagnosis), machine page (pole maps
// with 3-sigma ellipses, f and zeta vs speed and time per run, runs and their diagnoses, bound model,
// waterfall, 1X orbit), run page (measured vs model: run.js), alarms with acknowledge/shelve, live over SSE.
import Plotly from "plotly.js-cartesian-dist-min";
import { api, auth, ApiError } from "./api.js";
import { ellipseTrace, ellipsePoints, axesEllipse } from "./ellipse.js";
import { $, el, fmtTime, fmtNum, setStatus, statusBadge } from "./util.js";
import { renderRun } from "./run.js";
import { renderRuns, renderModel, renderMachineOrbit, fleetDiagnoses, lastDiagnosisCell } from "./diagnosis.js";

const ACKABLE = new Set(["unack", "rtn_unack", "latched"]);
const ACTIVE = new Set(["unack", "ack", "rtn_unack", "latched"]);
const CHANNEL_COLOURS = { x: "#1f77b4", y: "#d62728", xy: "#2ca02c" };
const RUN_COLOURS = ["#1f77b4", "#ff7f0e", "#2ca02c", "#d62728", "#9467bd", "#8c564b", "#e377c2", "#17becf"];
const ELLIPSE_LIMIT = 60; // newest poles that get an ellipse drawn (all get a point)
const PLOT_CFG = { displaylogo: false, responsive: true };

const state = { me: null, view: null, machineId: null, runId: null, stream: null, streamGen: 0, streamTimer: null, lastEventId: null,
  refreshTimer: null, liveTimer: null };


// ---------------------------------------------------------------------------------- login
async function login(token) {
  auth.set(token);
  try {
    state.me = await api("/dashboard/me");
  } catch (e) {
    auth.clear();
    state.me = null;
    throw e;
  }
  $("#who").textContent = `${state.me.name} (${state.me.role})`;
  document.body.dataset.role = state.me.role;
  $("#logout").hidden = false;
  $("#login-view").hidden = true;
  $("#events-view").hidden = false;
  openStream();
}

function showLogin(msg) {
  closeStream();
  $("#login-view").hidden = false;
  $("#fleet-view").hidden = true;
  $("#machine-view").hidden = true;
  $("#run-view").hidden = true;
  $("#events-view").hidden = true;
  $("#who").textContent = "";
  $("#logout").hidden = true;
  $("#login-error").textContent = msg || "";
}

// --------------------------------------------------------------------------------- stream
// The stream URL carries a single-use ticket bought with the token (never the token itself: URLs end
// up in logs). EventSource's own reconnect would reuse a spent ticket, so on any error the stream is
// closed and reopened here with a fresh ticket, resuming after the last event id received.
const STREAM_RETRY_MS = 2000;

async function openStream() {
  closeStream();
  const gen = ++state.streamGen;
  let ticket;
  try {
    ticket = (await api("/stream/tickets", { method: "POST" })).ticket;
  } catch (err) {
    if (err instanceof ApiError && err.status === 401) {
      auth.clear(); state.me = null;
      return showLogin("the token is no longer accepted: log in again");
    }
    state.streamTimer = setTimeout(() => { if (gen === state.streamGen) openStream(); }, STREAM_RETRY_MS);
    return;
  }
  if (gen !== state.streamGen) return; // closed or reopened meanwhile
  const q = new URLSearchParams({ ticket });
  if (state.lastEventId) q.set("last_event_id", state.lastEventId);
  const es = new EventSource(`/api/v1/stream/alarms?${q}`);
  state.stream = es;
  const onEvent = (ev) => {
    if (ev.lastEventId) state.lastEventId = ev.lastEventId;
    let data = null;
    try { data = JSON.parse(ev.data); } catch (_) { return; }
    toast(data);
    logEvent(data);
    refreshCurrent();
  };
  for (const name of ["message", "alarm", "alarm_event"]) es.addEventListener(name, onEvent);
  es.addEventListener("revoked", () => {
    closeStream(); auth.clear(); state.me = null;
    showLogin("the token was revoked or has expired: log in again");
  });
  es.onopen = () => { $("#live").className = "live on"; $("#live").title = "live: alarm stream connected"; };
  es.onerror = () => {
    $("#live").className = "live off"; $("#live").title = "alarm stream reconnecting";
    if (state.stream !== es) return;
    es.close();
    state.stream = null;
    state.streamTimer = setTimeout(() => { if (gen === state.streamGen) openStream(); }, STREAM_RETRY_MS);
  };
}

function closeStream() {
  state.streamGen++;
  clearTimeout(state.streamTimer);
  if (state.stream) state.stream.close();
  state.stream = null;
}

// Events received on this page, newest first (the audit trail itself is /api/v1/alarms/events).
const EVENT_LOG_MAX = 50;
function logEvent(ev) {
  const tbody = $("#events tbody");
  tbody.prepend(el("tr", { class: `event-row ${ev.level || ""}`, dataset: { eventId: ev.id, alarmId: ev.alarm_id } },
    el("td", {}, fmtTime(ev.t)),
    el("td", {}, `${ev.site ?? ""}/${ev.machine ?? ""}`),
    el("td", {}, ev.event),
    el("td", {}, `${ev.from_state} → ${ev.to_state}`),
    el("td", {}, ev.user || ""),
    el("td", {}, ev.message || "")));
  while (tbody.children.length > EVENT_LOG_MAX) tbody.lastChild.remove();
  $("#events").classList.remove("empty");
}

function toast(ev) {
  const box = $("#toasts");
  const t = el("div", { class: `toast ${ev.level || ""}` },
    `${ev.site ?? ""}/${ev.machine ?? ""}: ${ev.message || `${ev.event} ${ev.from_state} → ${ev.to_state}`}`);
  box.prepend(t);
  setTimeout(() => t.remove(), 8000);
}

// ---------------------------------------------------------------------------------- views
async function route() {
  if (!state.me) {
    if (!auth.token) return showLogin();
    try { await login(auth.token); } catch (e) { return showLogin(e instanceof ApiError && e.status === 401 ? "token refused" : String(e)); }
  }
  const m = location.hash.match(/^#\/machine\/(\d+)/);
  const r = location.hash.match(/^#\/run\/(\d+)/);
  clearInterval(state.refreshTimer);
  clearInterval(state.liveTimer);
  for (const v of ["#fleet-view", "#machine-view", "#run-view"]) $(v).hidden = true;
  if (r) {
    state.view = "run";
    state.runId = Number(r[1]);
    $("#run-view").hidden = false;
    await renderRun(state.runId);
    return; // a finished run does not change: no periodic refresh
  } else if (m) {
    state.view = "machine";
    state.machineId = Number(m[1]);
    $("#machine-view").hidden = false;
    await renderMachine(true);
    // the waterfall follows the window frames (about one per second per point)
    state.liveTimer = setInterval(() => api(`/dashboard/machines/${state.machineId}/live`).then(drawLive).catch(() => {}), 2000);
  } else {
    state.view = "fleet";
    $("#fleet-view").hidden = false;
    await renderFleet();
  }
  // The stream is the fast path; this poll only catches what has no alarm event (new poles).
  state.refreshTimer = setInterval(() => refreshCurrent(true), 10000);
}

async function refreshCurrent(withPlots = false) {
  try {
    if (state.view === "fleet") await renderFleet();
    else if (state.view === "machine") await renderMachine(withPlots);
  } catch (e) {
    if (e instanceof ApiError && e.status === 401) {
      auth.clear();
      state.me = null;
      showLogin("the token is no longer accepted: log in again");
    } else setStatus(String(e), "error");
  }
}

async function renderFleet() {
  const [states, alarms, diags] = await Promise.all([api("/state"), api("/alarms/active"), fleetDiagnoses()]);
  const tbody = $("#fleet tbody");
  tbody.replaceChildren(...states.items.map((s) =>
    el("tr", { class: "machine-row", dataset: { machineId: s.machine_id, status: s.status } },
      el("td", {}, el("a", { href: `#/machine/${s.machine_id}` }, `${s.site} / ${s.machine}`)),
      el("td", {}, s.type || ""),
      el("td", {}, statusBadge(s.status)),
      el("td", { class: "num" }, s.active_alarms),
      el("td", { class: "num" }, s.unacknowledged_alarms),
      el("td", {}, s.worst_alarm ? `${s.worst_alarm.rule_name ?? s.worst_alarm.rule} (${s.worst_alarm.level ?? s.worst_alarm.state})` : ""),
      el("td", {}, s.modes.filter((md) => !md.harmonic).slice(0, 3)
        .map((md) => `${md.channel}:${fmtNum(md.f_hz, 2)} Hz ζ ${fmtNum(md.zeta, 3)}`).join("  ")),
      lastDiagnosisCell(diags.get(s.machine_id)),
      el("td", {}, s.present === null ? "–" : s.present ? "online" : "offline"),
      el("td", {}, fmtTime(s.last_update)))));
  $("#fleet-empty").hidden = states.items.length > 0;
  renderAlarms($("#fleet-alarms"), alarms.items);
  setStatus(`${states.items.length} machines, ${alarms.items.length} active alarms`);
}

function renderAlarms(table, items) {
  const canAck = state.me && state.me.can_ack;
  const rows = items.map((a) => {
    const actions = el("td", { class: "actions" });
    if (canAck && ACKABLE.has(a.state)) {
      actions.append(el("button", { class: "ack-btn", dataset: { alarmId: a.id }, onclick: () => ackAlarm(a.id) }, "Acknowledge"));
    }
    if (canAck && ACTIVE.has(a.state)) {
      const sel = el("select", { class: "shelve-for", "aria-label": "shelve duration" },
        el("option", { value: 3600 }, "1 h"), el("option", { value: 8 * 3600 }, "8 h"), el("option", { value: 86400 }, "24 h"));
      actions.append(sel, el("button", { class: "shelve-btn", dataset: { alarmId: a.id }, onclick: () => shelveAlarm(a.id, Number(sel.value)) }, "Shelve"));
    }
    return el("tr", { class: `alarm-row ${a.level || ""} ${a.state}`, dataset: { alarmId: a.id, state: a.state } },
      el("td", {}, fmtTime(a.active_since || a.updated_at)),
      el("td", {}, el("a", { href: `#/machine/${a.machine_id}` }, `${a.site}/${a.machine}`)),
      el("td", {}, `${a.point} ${a.channel}`),
      el("td", { class: "rule" }, a.rule_name ?? a.rule ?? `rule ${a.rule_id}`),
      el("td", {}, a.level ? statusBadge(a.level) : ""),
      el("td", { class: "state" }, a.state),
      el("td", { class: "num" }, fmtNum(a.value, 3)),
      el("td", {}, a.class_name || ""),
      el("td", {}, a.acked_by ? `${a.acked_by} ${fmtTime(a.acked_at)}` : a.shelved_until ? `shelved to ${fmtTime(a.shelved_until)}` : ""),
      actions);
  });
  table.querySelector("tbody").replaceChildren(...rows);
  table.classList.toggle("empty", rows.length === 0);
}

async function ackAlarm(id) {
  try {
    await api(`/alarms/${id}/ack`, { method: "POST", body: { comment: "acknowledged on the dashboard" } });
    setStatus(`alarm ${id} acknowledged`);
  } catch (e) { setStatus(`acknowledge failed: ${e.message}`, "error"); }
  await refreshCurrent();
}

async function shelveAlarm(id, seconds) {
  try {
    await api(`/alarms/${id}/shelve`, { method: "POST", body: { duration_s: seconds, comment: "shelved on the dashboard" } });
    setStatus(`alarm ${id} shelved for ${seconds / 3600} h`);
  } catch (e) { setStatus(`shelve failed: ${e.message}`, "error"); }
  await refreshCurrent();
}

// ------------------------------------------------------------------------------- machine
async function renderMachine(withPlots) {
  const id = state.machineId;
  const [ms, alarms] = await Promise.all([api(`/machines/${id}/state`), api(`/alarms/active?machine_id=${id}`)]);
  $("#machine-title").replaceChildren(`${ms.site} / ${ms.machine} `, statusBadge(ms.status));
  $("#machine-summary").textContent =
    `${ms.points.map((p) => `${p.point}: ${fmtNum(p.speed_rpm, 0)} rpm, ${p.state}${p.ok ? "" : " (" + p.quality.join(", ") + ")"}`).join("; ")}` +
    ` — last update ${fmtTime(ms.last_update)}`;
  renderAlarms($("#machine-alarms"), alarms.items.filter((a) => a.machine_id === id));
  await renderRuns(id);
  if (!withPlots) return;
  const [pm, live] = await Promise.all([api(`/dashboard/machines/${id}/polemap`), api(`/dashboard/machines/${id}/live`),
    renderModel(id, state.me), renderMachineOrbit(id)]);
  drawPoleMaps(pm);
  drawTrajectories(pm);
  drawLive(live);
  setStatus(`${pm.poles.length} poles, ${pm.runs.length} runs, ${pm.classes.length} reference classes`);
}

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

function drawPoleMaps(pm) {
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

function drawTrajectories(pm) {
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

function drawLive(live) {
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

// ---------------------------------------------------------------------------------- start
window.addEventListener("hashchange", () => route().catch((e) => setStatus(String(e), "error")));
document.addEventListener("DOMContentLoaded", () => {
  $("#login-form").addEventListener("submit", async (ev) => {
    ev.preventDefault();
    try {
      await login($("#token").value.trim());
      await route();
    } catch (e) {
      showLogin(e instanceof ApiError && e.status === 401 ? "token refused" : String(e));
    }
  });
  $("#logout").addEventListener("click", () => { auth.clear(); state.me = null; showLogin(); });
  route().catch((e) => setStatus(String(e), "error"));
});
// for tests and for people poking at the console
window.polewatch = { state, ellipsePoints };
