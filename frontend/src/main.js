// PoleWatch dashboard: fleet overview (with each machine's last diagnosis), machine page (pole maps
// with 3-sigma ellipses, f and zeta vs speed and time per run, runs and their diagnoses, bound model,
// waterfall, 1X orbit), run page (measured vs model: run.js), alarms with acknowledge/shelve, live over SSE.
import { api, auth, ApiError } from "./api.js";
import { ellipsePoints } from "./ellipse.js";
import { drawPoleMaps, drawTrajectories, drawLive } from "./machine_plots.js";
import { $, el, fmtTime, fmtNum, setStatus, statusBadge } from "./util.js";
import { renderRun } from "./run.js";
import { renderRuns, renderModel, renderMachineOrbit, fleetDiagnoses, lastDiagnosisCell } from "./diagnosis.js";

const ACKABLE = new Set(["unack", "rtn_unack", "latched"]);
const ACTIVE = new Set(["unack", "ack", "rtn_unack", "latched"]);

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
