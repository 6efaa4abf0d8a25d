// Small DOM and formatting helpers shared by the views.
export const $ = (sel, root = document) => root.querySelector(sel);

export const el = (tag, attrs = {}, ...kids) => {
  const e = document.createElement(tag);
  for (const [k, v] of Object.entries(attrs)) {
    if (k === "class") e.className = v;
    else if (k === "dataset") Object.assign(e.dataset, v);
    else if (k.startsWith("on")) e.addEventListener(k.slice(2), v);
    else if (v !== undefined && v !== null && v !== false) e.setAttribute(k, v === true ? "" : v);
  }
  for (const k of kids.flat()) if (k !== null && k !== undefined) e.append(k instanceof Node ? k : String(k));
  return e;
};

export const fmtTime = (t) => (t ? new Date(t).toISOString().replace("T", " ").slice(0, 19) + "Z" : "–");
export const fmtNum = (v, d = 3) => (v === null || v === undefined || !Number.isFinite(v) ? "–" : Number(v).toFixed(d));

export function setStatus(text, kind = "info") {
  const s = $("#status");
  s.textContent = text;
  s.className = `status ${kind}`;
}

export function statusBadge(s) {
  return el("span", { class: `badge ${s}` }, String(s).replace("_", " "));
}

// Diagnosis causes: `none` is good news, `unexplained` means the model does not fit, anything else
// names a fault.
export function causeBadge(cause) {
  if (!cause) return el("span", { class: "badge no_data" }, "–");
  const kind = cause === "none" ? "ok" : cause === "unexplained" ? "not_ok" : "alert";
  return el("span", { class: `badge cause ${kind}`, dataset: { cause } }, cause.replaceAll("_", " "));
}

// A value of a calibration or a candidate's parameters, compactly (numbers to 4 significant digits).
export function fmtValue(v) {
  if (v === null || v === undefined) return "–";
  if (typeof v === "number") return Number.isInteger(v) ? String(v) : Math.abs(v) >= 1e4 || (v !== 0 && Math.abs(v) < 1e-3) ? v.toExponential(3) : v.toPrecision(4);
  if (typeof v === "boolean" || typeof v === "string") return String(v);
  if (Array.isArray(v)) return `[${v.map(fmtValue).join(", ")}]`;
  if (typeof v === "object" && "re" in v && "im" in v && Object.keys(v).length === 2) return `${fmtValue(v.re)} ${v.im < 0 ? "−" : "+"} ${fmtValue(Math.abs(v.im))}j`;
  return Object.entries(v).map(([k, x]) => (x !== null && typeof x === "object" && !Array.isArray(x) ? `${k} (${fmtValue(x)})` : `${k} ${fmtValue(x)}`)).join(", ");
}

// null for NaN/missing so Plotly leaves a gap.
export const num = (v) => (v === null || v === undefined || !Number.isFinite(Number(v)) ? null : Number(v));
export const um = (v) => (num(v) === null ? null : Number(v) * 1e6);
