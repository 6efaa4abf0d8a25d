// Machine page parts of issue #16: its runs with their diagnoses, its bound model (engineers change
// it; the control is disabled for everyone else and the API refuses them with 403), the 1X orbit of a
// chosen stored window; and the fleet's last diagnosis per machine.
import { api, ApiError } from "./api.js";
import { $, el, fmtTime, fmtNum, fmtValue, causeBadge, statusBadge, setStatus } from "./util.js";
import { drawOrbit } from "./run.js";

const RIGS = ["seed-a", "seed-b", "rk4"]; // the shipped rigs (schemas/models.py SHIPPED_RIGS)

export async function renderRuns(machineId) {
  const table = $("#machine-runs");
  let page;
  try { page = await api(`/machines/${machineId}/runs?limit=200`); } catch (e) {
    table.querySelector("tbody").replaceChildren(el("tr", {}, el("td", { colspan: 8, class: "hint" }, `runs unavailable: ${e.message}`)));
    return;
  }
  const items = page.items || [];
  table.querySelector("tbody").replaceChildren(...items.map((r) => {
    const d = r.diagnosis || { status: "none" };
    return el("tr", { class: "run-row", dataset: { runId: r.id, status: d.status, cause: d.cause || "" } },
      el("td", {}, el("a", { href: `#/run/${r.id}` }, `run ${r.id}`), " ", el("span", { class: "hint" }, r.run_key)),
      el("td", {}, statusBadge(r.state)),
      el("td", {}, fmtTime(r.t_start)),
      el("td", { class: "num" }, `${fmtNum(r.rpm_min, 0)} – ${fmtNum(r.rpm_max, 0)}`),
      el("td", {}, r.closed ? "closed" : "open"),
      el("td", { class: "diag-status" }, d.status),
      el("td", { class: "diag-cause" }, d.cause ? causeBadge(d.cause) : ""),
      el("td", { class: "num" }, fmtNum(d.gain, 2)));
  }));
  table.classList.toggle("empty", items.length === 0);
}

// ----------------------------------------------------------------------------------- model
export async function renderModel(machineId, me) {
  const cur = $("#model-current");
  let model = null;
  try { model = await api(`/machines/${machineId}/model`); } catch (e) {
    if (!(e instanceof ApiError && e.status === 404)) throw e;
  }
  if (model) {
    cur.dataset.rig = model.rig;
    cur.dataset.version = model.version;
    cur.replaceChildren(`rig `, el("strong", { id: "model-rig-name" }, model.rig), ` version ${model.version}`,
      ` — by ${model.created_by || "?"} ${fmtTime(model.created_at)}`, model.comment ? ` (“${model.comment}”)` : "",
      el("br"), `baseline calibration ${model.calibration_status || ""}: `,
      model.calibration ? fmtValue(model.calibration) : `from ${fmtValue(model.baseline_runs)} healthy run(s)`,
      model.calibration_runs && model.calibration_runs.length ? ` (from runs ${model.calibration_runs.join(", ")})` : "");
  } else {
    cur.dataset.rig = "";
    cur.replaceChildren(el("span", { class: "hint" }, "no model bound to this machine"));
  }
  const engineer = !!(me && me.can_engineer);
  const form = $("#model-form");
  for (const c of form.querySelectorAll("select, textarea, input, button")) c.disabled = !engineer;
  $("#model-hint").textContent = engineer ? "binding a new model starts a new version; later runs are diagnosed against it"
    : `only an engineer may change the model (you are ${me ? me.role : "not logged in"})`;
  const rig = $("#model-rig");
  if (!rig.options.length) rig.replaceChildren(...RIGS.map((r) => el("option", { value: r }, r)), el("option", { value: "toml" }, "rig TOML…"));
  // the page refreshes every few seconds: start the form from the bound model only once per machine
  // (and after a change), never under an engineer who is filling it in
  if (form.dataset.machine !== String(machineId)) {
    form.dataset.machine = String(machineId);
    rig.value = model && RIGS.includes(model.rig) ? model.rig : RIGS[0];
    $("#model-comment").value = "";
  }
  $("#model-toml").hidden = rig.value !== "toml";
  rig.onchange = () => { $("#model-toml").hidden = rig.value !== "toml"; };
  form.onsubmit = async (ev) => {
    ev.preventDefault();
    const body = { comment: $("#model-comment").value || "bound on the dashboard" };
    if (rig.value === "toml") body.rig_toml = $("#model-toml").value; else body.rig = rig.value;
    try {
      const out = await api(`/machines/${machineId}/model`, { method: "PUT", body });
      setStatus(`model of machine ${machineId}: rig ${out.rig} version ${out.version}`);
      $("#model-error").textContent = "";
      delete form.dataset.machine;
    } catch (e) {
      $("#model-error").textContent = `model not changed: ${e.message}`;
      setStatus(`model change refused: ${e.message}`, "error");
    }
    await renderModel(machineId, me);
  };
}

// ----------------------------------------------------------------------------------- orbit
export async function renderMachineOrbit(machineId) {
  const sel = $("#machine-orbit-window");
  const { windows } = await api(`/dashboard/machines/${machineId}/windows?limit=50`);
  if (!windows.length) { sel.replaceChildren(); $("#machine-orbit-note").textContent = "no stored windows yet"; return; }
  const keep = Number(sel.value);
  sel.replaceChildren(...windows.map((w) => el("option", { value: w.id }, `${w.point} ${fmtTime(w.t)} ${fmtNum(w.speed_rpm, 0)} rpm ${w.state}`)));
  if (windows.some((w) => w.id === keep)) sel.value = String(keep);
  sel.onchange = () => drawOrbit("orbit", "#machine-orbit-note", Number(sel.value));
  await drawOrbit("orbit", "#machine-orbit-note", Number(sel.value));
}

// ------------------------------------------------------------------------------------ fleet
// {machine_id: last diagnosis or null} from the fleet query (MachineDiagnosisList); an empty map
// when the query fails, so the fleet table still shows.
export async function fleetDiagnoses() {
  try {
    const out = await api("/fleet/diagnoses");
    return new Map((out.items || []).map((d) => [d.machine_id, d.last]));
  } catch (e) {
    return new Map();
  }
}

export function lastDiagnosisCell(d) {
  if (!d || !d.cause) return el("td", { class: "last-diagnosis hint", dataset: { cause: "" } }, "none yet");
  return el("td", { class: "last-diagnosis", dataset: { cause: d.cause, runId: d.run_id ?? "" }, title: d.summary || "" },
    causeBadge(d.cause), ` gain ${fmtNum(d.gain, 2)} `,
    d.run_id ? el("a", { href: `#/run/${d.run_id}` }, `run ${d.run_id}`) : "", ` ${fmtTime(d.created_at)}`);
}
