// ctaflow dashboard: plain JavaScript over the v1 API. The page holds no
// data of its own; every call sends the token kept in sessionStorage.
"use strict";

const TOKEN_KEY = "ctaflow.token";
const PLOT_TITLES = {
  robust_flow: "Inlet flow with its 5–95 % band",
  local_flows: "Local flow rate at 10/50/90 % of the segment",
  phase_picture: "Phase picture: Q(t) and the nullclines",
  sensitivity: "Sensitivity coefficient P(t) = dQ/dalpha",
  reynolds_womersley: "Reynolds and Womersley numbers",
  consistency: "I(alpha) over the feasible set",
  areas: "Cross-sectional area S(t, x)",
};
/** Plots only the paper's block method gives: in its own, folded section. */
const PAPER_PLOTS = ["phase_picture", "sensitivity", "consistency"];
const VERDICT_LABEL = {
  measured: "measured",
  bounded_by_priors: "set by priors",
  not_measurable: "not measurable",
};
const FINAL = ["succeeded", "failed", "canceled"];

let selected = null;
let latestAnalyses = [];
let selectedVersion = null;
const blobUrls = [];
const studyViews = new Map(); // uid -> { updated_at, view }
const compare = new Set();
const compareResults = new Map(); // id -> { updated_at, analysis }

const $ = (id) => document.getElementById(id);

function token() { return sessionStorage.getItem(TOKEN_KEY) || ""; }

/** The status line: it always says what the latest action did. */
function say(text, error) {
  const s = $("status");
  s.textContent = text;
  s.classList.toggle("error", !!error);
}

/** An error beside the control that caused it (empty text clears it). */
function fieldError(id, text) {
  const p = $(id);
  if (!p) return;
  p.textContent = text || "";
  const control = document.querySelector("[aria-describedby~='" + id + "']");
  if (control) control.setAttribute("aria-invalid", text ? "true" : "false");
}

function authHeaders() {
  return token() ? { Authorization: "Bearer " + token() } : {};
}

class ApiError extends Error {
  constructor(status, detail, field) {
    super(detail);
    this.status = status;
    this.field = field || null;
  }
}

async function problemOf(res) {
  let detail = res.status + " " + res.statusText;
  let field = null;
  try { const p = await res.json(); detail = p.detail || detail; field = p.field || null; } catch (_) { /* not JSON */ }
  return new ApiError(res.status, detail, field);
}

async function api(path, init) {
  const headers = Object.assign({}, (init && init.headers) || {}, authHeaders());
  const res = await fetch(path, Object.assign({}, init, { headers }));
  if (!res.ok) {
    const err = await problemOf(res);
    if (res.status === 401) tokenProblem();
    throw err;
  }
  return res;
}

/** A missing token and a refused one are different mistakes: say which. */
function tokenProblem() {
  fieldError("token-error", token()
    ? "The server refused this token: check it, or ask for a new one."
    : "This server needs an API token: enter it here.");
}

/**
 * Sends a body with XMLHttpRequest so that the upload's progress can be
 * shown; resolves to { status, body } with the parsed JSON (or null).
 */
function sendWithProgress(method, url, headers, body, onProgress) {
  return new Promise((resolve, reject) => {
    const xhr = new XMLHttpRequest();
    xhr.open(method, url);
    for (const [k, v] of Object.entries(Object.assign({}, headers, authHeaders()))) xhr.setRequestHeader(k, v);
    xhr.upload.onprogress = (ev) => { if (ev.lengthComputable) onProgress(ev.loaded / ev.total); };
    xhr.onload = () => {
      let parsed = null;
      try { parsed = JSON.parse(xhr.responseText); } catch (_) { /* not JSON */ }
      resolve({ status: xhr.status, body: parsed });
    };
    xhr.onerror = () => reject(new Error("the connection failed"));
    xhr.send(body);
  });
}

/** One number format everywhere: fixed decimals, or a power of ten for the very large and small. */
function fmt(v, digits) {
  if (v === null || v === undefined || Number.isNaN(v)) return "—";
  const d = digits === undefined ? 2 : digits;
  const a = Math.abs(v);
  if (a !== 0 && (a >= 1e5 || a < 1e-3)) {
    const e = Math.floor(Math.log10(a));
    const m = v / Math.pow(10, e);
    return m.toFixed(Math.max(d, 2)) + " × 10" + superscript(e);
  }
  return v.toFixed(d);
}

function superscript(n) {
  const map = { "-": "⁻", 0: "⁰", 1: "¹", 2: "²", 3: "³", 4: "⁴", 5: "⁵", 6: "⁶", 7: "⁷", 8: "⁸", 9: "⁹" };
  return String(n).split("").map((c) => map[c]).join("");
}

function pct(p) { return Math.round(100 * p) + " %"; }

const WHEN = new Intl.DateTimeFormat(undefined, { dateStyle: "short", timeStyle: "short" });
function when(iso) { return WHEN.format(new Date(iso)); }

function cell(row, text, cls) {
  const td = document.createElement("td");
  td.textContent = text;
  if (cls) td.className = cls;
  row.appendChild(td);
  return td;
}

function shortId(id) { return id.slice(0, 8) + "…" + id.slice(-4); }

/** What a person recognises a study by: description and date, else its UID. */
function studyLabel(uid) {
  const v = studyViews.get(uid);
  const s = v && v.view;
  const short = uid.length > 16 ? uid.slice(0, 8) + "…" + uid.slice(-6) : uid;
  if (!s) return "Study " + short;
  const parts = [s.description || "Study " + short];
  if (s.study_date) parts.push(s.study_date);
  return parts.join(", ");
}

/** The job's state with what it is doing: "running: segmenting phase 3/10, 42 %". */
function jobText(a) {
  if (a.status === "running") return "running: " + (a.stage || "starting") + ", " + pct(a.progress);
  if (a.status === "queued") return "queued";
  if (a.status === "succeeded") return "done";
  return a.status;
}

/** A verdict figure with its basis: "5.1 (measured)", "62 (prior)". */
function headlineFigure(f, digits) {
  if (!f) return "—";
  return fmt(f.value, digits) + " (" + f.basis + ")";
}

// ---------------------------------------------------------------- routing

function analysisFromHash() {
  const m = location.hash.match(/^#\/analyses\/([0-9a-fA-F-]{8,})$/);
  return m ? m[1] : null;
}

function patientFromHash() {
  const m = location.hash.match(/^#\/patients\/(.+)$/);
  if (!m) return null;
  try { return decodeURIComponent(m[1]); } catch (_) { return null; }
}

function patientHash(pid) { return "#/patients/" + encodeURIComponent(pid); }

/** Opens what the address names: an analysis, a patient, or neither. */
function route() {
  const id = analysisFromHash();
  const pid = patientFromHash();
  if (id) { $("patient").hidden = true; openAnalysis(id); return; }
  selected = null;
  $("detail").hidden = true;
  if (pid) openPatient(pid);
  else $("patient").hidden = true;
}

function select(id) {
  const target = "#/analyses/" + id;
  if (location.hash === target) openAnalysis(id);
  else location.hash = target; // hashchange opens it
}

async function openAnalysis(id) {
  selected = id;
  selectedVersion = null;
  try {
    await showDetail(id);
    $("detail-title").focus();
  } catch (e) {
    $("detail").hidden = true;
    say(e.status === 404 ? "No analysis " + id + " here (deleted?)." : "Cannot show analysis " + id + ": " + e.message, true);
  }
  refreshList();
}

window.addEventListener("hashchange", route);

// ---------------------------------------------------------------- lists

async function refreshList() {
  try {
    const list = await (await api("/v1/analyses?limit=50")).json();
    latestAnalyses = list.items;
    fieldError("token-error", "");
    reconcile($("analyses").querySelector("tbody"), list.items.map((a) => [a.id, analysisKey(a), () => analysisRow(a)]));
    if (selected) {
      const item = list.items.find((a) => a.id === selected);
      if (item && item.updated_at !== selectedVersion) await showDetail(selected);
    }
  } catch (e) {
    if (e.status !== 401) say("Cannot list analyses: " + e.message, true);
  }
}

/**
 * Brings a table body to `rows` ([key, signature, make]) keeping the rows
 * whose signature is unchanged: a refresh then leaves focus, a checkbox
 * being clicked and the reader's place alone.
 */
function reconcile(body, rows) {
  const old = new Map([...body.children].map((tr) => [tr.dataset.key, tr]));
  const keep = new Set();
  rows.forEach(([key, signature, make], i) => {
    let tr = old.get(key);
    if (!tr || tr.dataset.signature !== signature) {
      const fresh = make();
      fresh.dataset.key = key;
      fresh.dataset.signature = signature;
      if (tr) tr.replaceWith(fresh);
      tr = fresh;
    }
    keep.add(tr);
    const here = body.children[i];
    if (here !== tr) body.insertBefore(tr, here || null);
  });
  for (const tr of [...body.children]) if (!keep.has(tr)) tr.remove();
}

function analysisKey(a) {
  return [a.updated_at, a.status, a.progress, a.stage, a.id === selected, compare.has(a.id),
    a.study_uid ? studyLabel(a.study_uid) : ""].join("|");
}

function analysisRow(a) {
  const tr = document.createElement("tr");
  tr.dataset.id = a.id;
  if (a.id === selected) tr.classList.add("selected");
  const pick = document.createElement("td");
  const box = document.createElement("input");
  box.type = "checkbox";
  box.className = "compare-box";
  box.checked = compare.has(a.id);
  box.disabled = a.status !== "succeeded";
  box.setAttribute("aria-label", "Compare the inlet flow of analysis " + a.id);
  box.addEventListener("change", () => { if (box.checked) compare.add(a.id); else compare.delete(a.id); drawCompare(); });
  pick.appendChild(box);
  tr.appendChild(pick);
  const td = document.createElement("td");
  const link = document.createElement("a");
  link.href = "#/analyses/" + a.id;
  link.textContent = shortId(a.id);
  link.setAttribute("aria-label", "Show analysis " + a.id);
  td.appendChild(link);
  tr.appendChild(td);
  cell(tr, a.study_uid ? studyLabel(a.study_uid) : "area table", "wrap");
  const job = cell(tr, jobText(a), "job-" + a.status);
  if (a.status === "running") {
    const bar = document.createElement("progress");
    bar.max = 1;
    bar.value = a.progress;
    bar.setAttribute("aria-label", "progress of analysis " + a.id);
    job.appendChild(bar);
  }
  const v = a.summary && a.summary.verdict;
  cell(tr, v ? VERDICT_LABEL[v.verdict] : "—", v ? "vd-" + v.verdict : "");
  cell(tr, when(a.created_at));
  const f = v ? v.figures : {};
  cell(tr, headlineFigure(f.wave_speed_m_s, 1));
  cell(tr, headlineFigure(f.stroke_volume_ml, 0));
  cell(tr, headlineFigure(f.cardiac_output_l_min, 1));
  if (v) tr.title = v.headline;
  return tr;
}

async function studyView(s) {
  const cached = studyViews.get(s.study_uid);
  if (cached && cached.updated_at === s.updated_at) return cached.view;
  const view = await (await api(s.links.self)).json();
  // While instances arrive the view changes without a new updated_at.
  if (!view.arriving) studyViews.set(s.study_uid, { updated_at: s.updated_at, view });
  return view;
}

/** Why a study cannot be analysed yet, in a line; "" when it can. */
function notReady(v) {
  if (v.complete && v.phases.length >= 3) return "";
  if (v.complete) return "only " + v.phases.length + " cardiac phase(s)";
  if (v.arriving) return "instances are still arriving";
  const blocking = v.problems.filter((p) => p.blocking).map((p) => p.detail);
  const c = v.completeness;
  if (c && c.expected_instances) blocking.push(c.received + " of " + c.expected_instances + " instances received");
  return blocking.length ? blocking.join("; ") : "incomplete";
}

let studiesGeneration = 0;

async function refreshStudies() {
  const generation = ++studiesGeneration;
  try {
    const list = await (await api("/v1/studies?limit=50")).json();
    const rows = [];
    for (const s of list.items) {
      const v = await studyView(s);
      const last = latestAnalyses.find((a) => a.study_uid === s.study_uid);
      const signature = [s.updated_at, v.arriving, v.complete, last ? last.id + last.status : ""].join("|");
      rows.push([s.study_uid, signature, () => studyRow(s, v, last)]);
    }
    // A refresh begun earlier but answered later would show an older state.
    if (generation !== studiesGeneration) return;
    reconcile($("studies").querySelector("tbody"), rows);
  } catch (e) {
    if (e.status !== 401) say("Cannot list studies: " + e.message, true);
  }
}

function studyRow(s, v, last) {
  const tr = document.createElement("tr");
  tr.dataset.uid = s.study_uid;
  const label = cell(tr, studyLabel(s.study_uid), "wrap");
  label.title = s.study_uid;
  cell(tr, s.study_date || "—");
  cell(tr, String(s.series));
  cell(tr, String(v.phases.length));
  cell(tr, v.heart_rate_bpm === null ? "—" : fmt(v.heart_rate_bpm, 0));
  const why = notReady(v);
  const state = cell(tr, why ? "not ready: " + why : "complete, " + v.slices_per_phase + " slices per phase", why ? "wrap not-ready" : "wrap");
  state.id = "study-state-" + s.study_uid.replace(/[^0-9A-Za-z]/g, "-");
  const who = document.createElement("td");
  if (s.patient_id) {
    const p = document.createElement("a");
    p.href = patientHash(s.patient_id);
    p.className = "patient-link";
    p.textContent = s.patient_id;
    p.setAttribute("aria-label", "The studies and analyses of patient " + s.patient_id);
    who.appendChild(p);
  } else {
    who.textContent = "—";
  }
  tr.appendChild(who);
  const td = document.createElement("td");
  const b = document.createElement("button");
  b.textContent = "Analyse";
  b.className = "analyse";
  b.type = "button";
  b.disabled = !!why;
  b.setAttribute("aria-label", "Analyse study " + studyLabel(s.study_uid));
  b.setAttribute("aria-describedby", state.id);
  if (why) b.title = "Not yet: " + why;
  b.addEventListener("click", () => analyseStudy(s.study_uid));
  const r = document.createElement("button");
  r.textContent = "Review";
  r.className = "review";
  r.type = "button";
  r.disabled = !v.rows || !v.slice_positions_mm.length;
  r.setAttribute("aria-label", "Review study " + studyLabel(s.study_uid) + " and place the seed");
  r.addEventListener("click", () => openStudyViewer(s.study_uid));
  td.append(b, " ", r);
  if (last) {
    const link = document.createElement("a");
    link.href = "#/analyses/" + last.id;
    link.className = "latest";
    link.textContent = "latest: " + jobText(last);
    link.setAttribute("aria-label", "The study's latest analysis, " + last.id);
    td.append(" ", link);
  }
  tr.appendChild(td);
  return tr;
}

async function analyseStudy(uid) {
  say("Queueing an analysis of " + studyLabel(uid) + "…");
  try {
    const res = await api("/v1/studies/" + encodeURIComponent(uid) + "/analyses", { method: "POST" });
    const a = await res.json();
    say(res.status === 200
      ? "This study is already being analysed: analysis " + shortId(a.id) + " is " + a.status + "."
      : "Queued study analysis " + shortId(a.id) + ".");
    select(a.id);
  } catch (e) {
    say("Cannot analyse the study: " + e.message, true);
  }
}

// ---------------------------------------------------------------- uploads

async function uploadStudy(ev) {
  ev.preventDefault();
  fieldError("study-file-error", "");
  const files = [...$("study-file").files];
  if (!files.length) { fieldError("study-file-error", "Choose a zip or DICOM files first."); return; }
  let headers = {};
  let body;
  if (files.length === 1 && files[0].name.toLowerCase().endsWith(".zip")) {
    headers = { "Content-Type": "application/zip" };
    body = files[0];
  } else {
    body = new FormData();
    for (const f of files) body.append("file", f, f.name);
  }
  const bar = $("study-progress");
  const text = $("study-progress-text");
  bar.hidden = false;
  const show = (p) => { bar.value = Math.round(100 * p); text.textContent = "Uploading: " + pct(p); say("Uploading the study: " + pct(p)); };
  show(0);
  try {
    const res = await sendWithProgress("POST", "/v1/studies", headers, body, show);
    const v = res.body || {};
    if (res.status === 401) { tokenProblem(); throw new Error("the token was refused"); }
    if ((res.status < 200 || res.status >= 300) && !v.files) throw new Error(v.detail || "status " + res.status);
    show(1);
    text.textContent = "Uploaded: 100 %";
    const refused = (v.files || []).filter((f) => f.status === "refused").slice(0, 5).map((f) => (f.name || "file") + ": " + f.reason);
    const st = v.studies && v.studies[0];
    $("study-report").textContent = "Stored " + v.stored + ", already held " + v.duplicates + ", refused " + v.refused +
      (st ? "; study " + (st.complete ? "complete" : "incomplete") + " with " + st.phases.length + " phases" : "") +
      (refused.length ? ". " + refused.join("; ") : "");
    say("Study uploaded: " + v.stored + " instance(s) stored.");
    refreshStudies();
  } catch (e) {
    fieldError("study-file-error", "Upload refused: " + e.message);
    say("The study upload was refused.", true);
  }
}

/** Puts a refusal beside the control its `field` names. */
function showRefusal(e) {
  const f = e.field || "";
  const target = f === "heart_rate_bpm" || f.endsWith(".heart_rate_bpm") ? "heart-rate-error"
    : f.startsWith("options") ? "options-error" : "table-file-error";
  fieldError(target, e.message + (f ? " (" + f + ")" : ""));
}

async function upload(ev) {
  ev.preventDefault();
  for (const id of ["table-file-error", "heart-rate-error", "options-error"]) fieldError(id, "");
  const file = $("table-file").files[0];
  if (!file) { fieldError("table-file-error", "Choose an area table file first."); return; }
  const text = await file.text();
  const optionsText = $("options").value.trim();
  let options = {};
  try { options = optionsText ? JSON.parse(optionsText) : {}; } catch (e) {
    fieldError("options-error", "Not valid JSON: " + e.message);
    return;
  }
  let headers;
  let body;
  let query = "";
  if (text.trim().startsWith("{")) {
    let areas;
    try { areas = JSON.parse(text); } catch (e) { fieldError("table-file-error", "The file is not valid JSON: " + e.message); return; }
    headers = { "Content-Type": "application/json" };
    body = JSON.stringify({ areas, options });
  } else {
    const hr = $("heart-rate").value.trim();
    if (!hr) { fieldError("heart-rate-error", "A CSV table needs the heart rate (bpm)."); return; }
    query = "?heart_rate_bpm=" + encodeURIComponent(hr) + (optionsText ? "&options=" + encodeURIComponent(optionsText) : "");
    headers = { "Content-Type": "text/csv" };
    body = text;
  }
  const bar = $("upload-progress");
  bar.hidden = false;
  const show = (p) => { bar.value = Math.round(100 * p); say("Sending the table: " + pct(p)); };
  try {
    const res = await sendWithProgress("POST", "/v1/analyses" + query, headers, body, show);
    const a = res.body || {};
    if (res.status === 401) { tokenProblem(); throw new ApiError(401, "the token was refused"); }
    if (res.status !== 200 && res.status !== 202) throw new ApiError(res.status, a.detail || "status " + res.status, a.field);
    show(1);
    say(res.status === 200
      ? "The same analysis is already " + a.status + ": showing it."
      : "Queued analysis " + shortId(a.id) + ".");
    select(a.id);
  } catch (e) {
    showRefusal(e);
    say("The table was refused: see the message beside the field.", true);
  }
}

// ---------------------------------------------------------------- detail

function figure(dl, label, value, id) {
  const div = document.createElement("div");
  const dt = document.createElement("dt");
  dt.textContent = label;
  const dd = document.createElement("dd");
  dd.textContent = value;
  if (id) dd.id = id;
  div.append(dt, dd);
  dl.appendChild(div);
}

/** The verdict's headline and reasons at the top of the detail view. */
function showVerdict(v) {
  const box = $("verdict");
  const list = $("verdict-reasons");
  list.replaceChildren();
  box.hidden = !v;
  if (!v) return;
  const tone = { measured: "yes", bounded_by_priors: "prior", not_measurable: "no" };
  box.className = "verdict " + tone[v.verdict];
  box.textContent = v.headline;
  for (const x of v.reasons) {
    const li = document.createElement("li");
    li.textContent = x.message;
    li.dataset.code = x.code;
    list.appendChild(li);
  }
}

function showActions(a) {
  $("permalink").href = "#/analyses/" + a.id;
  const study = $("study-link");
  study.hidden = !a.study_uid;
  if (a.study_uid) {
    study.textContent = "Study: " + studyLabel(a.study_uid);
    study.onclick = () => {
      const row = document.querySelector("#studies tr[data-uid='" + CSS.escape(a.study_uid) + "']");
      if (row) { row.scrollIntoView({ block: "center" }); row.classList.add("selected"); setTimeout(() => row.classList.remove("selected"), 2000); }
    };
  }
  const cancel = $("cancel");
  cancel.hidden = FINAL.includes(a.status);
  cancel.onclick = async () => {
    try { await api("/v1/analyses/" + a.id + "/cancel", { method: "POST" }); say("Cancel requested for analysis " + shortId(a.id) + "."); refreshList(); } catch (e) { say("Cannot cancel: " + e.message, true); }
  };
  const del = $("delete");
  del.hidden = !FINAL.includes(a.status);
  del.onclick = async () => {
    if (!window.confirm("Delete analysis " + a.id + " and its result?")) return;
    try {
      await api("/v1/analyses/" + a.id, { method: "DELETE" });
      compare.delete(a.id);
      say("Deleted analysis " + shortId(a.id) + ".");
      selected = null;
      $("detail").hidden = true;
      history.replaceState(null, "", location.pathname);
      refreshList();
    } catch (e) { say("Cannot delete: " + e.message, true); }
  };
}

/** "(90 %: a–b)" of a verdict figure's interval, scaled. */
function interval(f, scale, digits) {
  if (!f || !f.ci90) return "";
  const end = (v) => (v === null ? "open" : fmt(v * scale, digits));
  return " (90 %: " + end(f.ci90[0]) + " to " + end(f.ci90[1]) + ")";
}

const BASIS_LABEL = { measured: "measured", prior: "prior", measured_on_prior: "pulsatile part measured, mean from the prior" };

/** The figures a clinician reads first: the verdict's, each with its
 *  interval and where it comes from (measured, or the prior and its source). */
function measuredFigures(r) {
  const dl = $("measured-figures");
  dl.replaceChildren();
  const v = r.verdict;
  const f = (v && v.figures) || {};
  const flow = r.robust_flow;
  const tag = (x) => (x ? " — " + BASIS_LABEL[x.basis] : "");
  const cycle = (t) => fmt(100 * t / r.period_s, 0) + " % of R-R";
  if (f.wave_speed_m_s) {
    figure(dl, "Pulse-wave velocity (m/s)", fmt(f.wave_speed_m_s.value, 1) + interval(f.wave_speed_m_s, 1, 1) + tag(f.wave_speed_m_s), "measured-pwv");
  }
  const extreme = (label, x, e, id) => {
    if (!x) return;
    let text = fmt(x.value, 0) + interval(x, 1, 0);
    if (e) text += " at " + cycle(e.t_s) + "; mean " + fmt(flow.mean_flow_cm3_s, 0) + " (prior) " + (e.pulsatile_cm3_s < 0 ? "− " : "+ ") + fmt(Math.abs(e.pulsatile_cm3_s), 0) + " pulsatile (measured)";
    figure(dl, label, text, id);
  };
  extreme("Peak flow (ml/s)", f.peak_flow_ml_s, flow && flow.peak, "measured-peak");
  extreme("Minimum flow (ml/s)", f.minimum_flow_ml_s, flow && flow.minimum, "measured-minimum");
  if (f.backward_flow_fraction) {
    figure(dl, "Backward flow (% of forward volume)", fmt(100 * f.backward_flow_fraction.value, 1) + interval(f.backward_flow_fraction, 100, 1) + tag(f.backward_flow_fraction), "measured-backward");
  }
  const source = f.mean_flow_prior ? " — prior: " + f.mean_flow_prior : " — prior";
  if (f.stroke_volume_ml) figure(dl, "Stroke volume (ml)", fmt(f.stroke_volume_ml.value, 1) + source, "measured-stroke-volume");
  if (f.cardiac_output_l_min) figure(dl, "Cardiac output (l/min)", fmt(f.cardiac_output_l_min.value, 2) + source, "measured-cardiac-output");
  if (!dl.children.length) figure(dl, "Nothing measured", (v && v.headline) || "no verdict");
}

function kotinText(k) {
  if (k === null || k === undefined) return "not evaluated (no answer)";
  return k ? "holds (−A·C > 0 for all t)" : "does not hold";
}

function paperFigures(r) {
  const dl = $("figures");
  dl.replaceChildren();
  figure(dl, "alpha_opt (cm³/s²)", fmt(r.alpha_opt, 3), "alpha-opt");
  figure(dl, "alpha range (cm³/s²)", fmt(r.alpha_min, 3) + " – " + fmt(r.alpha_max, 3));
  figure(dl, "Block mismatch, RMS (cm³/s)", fmt(r.mse, 3), "mse");
  figure(dl, "Mean flow (cm³/s)", fmt(r.mean_flow, 1), "mean-flow");
  const sv = r.mean_flow === null ? null : r.mean_flow * r.period_s;
  figure(dl, "Stroke volume (ml)", fmt(sv, 1), "stroke-volume");
  figure(dl, "Pulse-wave velocity (m/s)", fmt(r.wave_speed_cm_s === null ? null : r.wave_speed_cm_s / 100, 2));
  figure(dl, "Kotin's condition", kotinText(r.kotin), "kotin");
  figure(dl, "Result", r.status.replace(/_/g, " "));
  const d = r.diagnostics || {};
  if (d.harmonics) figure(dl, "Harmonics of the fit", d.harmonics + (d.harmonics_source === "data" ? " (chosen from the data)" : " (from the options)"), "harmonics");
  const windowSource = { options: "from the options", dicom: "from the study's DICOM", table: "from the area table", default: "assumed (default)" };
  figure(dl, "Temporal window (ms)", fmt(1000 * r.temporal_window_s, 0) + " — " + (windowSource[r.temporal_window_source] || r.temporal_window_source), "temporal-window");
  const verdict = $("identified");
  const ok = d.identified;
  verdict.className = "verdict " + (ok ? "yes" : "no");
  verdict.textContent = ok
    ? "alpha is identified by the data."
    : "alpha is NOT identified by the data: these numbers are bounded by the priors, not measured.";
  // Numbers that mean nothing are greyed, with the reason above them;
  // the section is folded unless the method identifies alpha.
  dl.classList.toggle("unidentified", !ok);
  $("paper-section").open = !!ok && r.status === "ok";
  $("paper-state").textContent = r.status === "not_run" ? "(not run)" : ok ? "(identifies alpha)" : "(does not identify alpha here)";
}

function robustFigures(r) {
  const rdl = $("robust-figures");
  rdl.replaceChildren();
  const rv = $("robust-identified");
  const rb = r.robust;
  if (!rb) {
    rv.className = "verdict";
    rv.textContent = "Not run (options.method = \"paper\").";
    return;
  }
  const ci = (pair, scale) => "(" + fmt(pair[0] === null ? null : pair[0] / scale, 2) + " – " + fmt(pair[1] === null ? null : pair[1] / scale, 2) + ")";
  figure(rdl, "Pulse-wave velocity (m/s), 90 % interval", fmt(rb.wave_speed_cm_s === null ? null : rb.wave_speed_cm_s / 100, 2) + " " + ci(rb.wave_speed_ci90_cm_s, 100), "robust-wave-speed");
  figure(rdl, "alpha (cm³/s²), 90 % interval", fmt(rb.alpha, 3) + " " + ci(rb.alpha_ci90, 1));
  figure(rdl, "Area noise (cm²)", fmt(rb.noise_cm2, 4));
  figure(rdl, "Mean flow (cm³/s), a prior", fmt(rb.mean_flow, 1) + " (" + rb.mean_flow_source.replace(/_/g, " ") + ")");
  figure(rdl, "Stroke volume (ml), from the prior", fmt(rb.stroke_volume_ml, 1));
  figure(rdl, "Cardiac output (l/min), the prior", fmt(rb.cardiac_output_l_min, 2));
  rv.className = "verdict " + (rb.identified ? "yes" : "no");
  rv.textContent = rb.identified
    ? "The wave speed is identified by the data; the pulsatile flow has its 5–95 % band. The mean flow is a prior."
    : "The wave speed is NOT identified by the data: " + (rb.curves_withheld || "see the warnings") + ".";
  rdl.classList.toggle("unidentified", !rb.identified);
}

function showWarnings(r) {
  const w = $("warnings");
  w.replaceChildren();
  const rb = r.robust;
  for (const text of r.warnings.concat(rb ? rb.warnings.map((x) => "robust: " + x) : [])) {
    const li = document.createElement("li");
    li.textContent = text;
    w.appendChild(li);
  }
  const count = w.children.length;
  $("warning-count").textContent = "(" + (count ? count + " warning" + (count > 1 ? "s" : "") : "no warnings") + ")";
  if (!count) { const li = document.createElement("li"); li.textContent = "none"; w.appendChild(li); }
}

async function showDownloads(a, r) {
  const json = new Blob([JSON.stringify(a, null, 2)], { type: "application/json" });
  const ju = URL.createObjectURL(json);
  blobUrls.push(ju);
  $("download-json").href = ju;
  $("download-json").download = a.id + ".json";
  const csvLink = $("download-csv");
  const hasCurves = !!(r.curves || (r.robust && r.robust.curves));
  csvLink.hidden = !hasCurves;
  if (hasCurves) {
    const csv = await (await api(a.links.curves_csv)).blob();
    const cu = URL.createObjectURL(csv);
    blobUrls.push(cu);
    csvLink.href = cu;
    csvLink.download = a.id + "-curves.csv";
  }
  // The PDF report is made on request: fetched with the token when clicked.
  const reportLink = $("download-report");
  reportLink.hidden = !a.links.report_pdf;
  reportLink.dataset.ready = "";
  reportLink.textContent = "Download report (PDF)";
  reportLink.onclick = async (ev) => {
    if (reportLink.dataset.ready === a.id) return;
    ev.preventDefault();
    say("Making the PDF report…");
    try {
      const pdf = await (await api(a.links.report_pdf)).blob();
      const pu = URL.createObjectURL(pdf);
      blobUrls.push(pu);
      reportLink.href = pu;
      reportLink.download = a.id + "-report.pdf";
      reportLink.dataset.ready = a.id;
      say("PDF report ready.");
      reportLink.click();
    } catch (e) {
      reportLink.textContent = "Report (PDF) not available: " + e.message;
    }
  };
}

/** Each plot inline (its text is then measurable), a button to enlarge it,
 *  or one line saying why it cannot be drawn. */
function showPlots(a, r) {
  const boxes = { inlet: $("inlet-plot"), main: $("plots"), paper: $("paper-plots") };
  Object.values(boxes).forEach((b) => b.replaceChildren());
  // The phase picture and P(t) are drawn from the paper's flow curves at
  // alpha_opt: without them the section says why instead of drawing nothing.
  const paperOnly = ["phase_picture", "sensitivity"];
  const skip = r && !r.curves ? paperOnly : [];
  if (skip.length) {
    const why = document.createElement("p");
    why.className = "paper-why";
    why.id = "paper-why";
    const because = r.status === "not_run" ? "the paper's method was not run (options.method)"
      : "the paper's method gives no flow curves here: " + (r.curves_withheld || r.reason || "it does not identify alpha");
    why.textContent = "The phase picture (Q(t) with the nullclines) and the sensitivity P(t) = dQ/dalpha exist only for the paper's flow curves at alpha_opt; " +
      because.replace(/\.$/, "") + ". The measured flow is drawn above, from the robust method.";
    boxes.paper.appendChild(why);
  }
  const order = Object.keys(PLOT_TITLES);
  const rank = (n) => (order.indexOf(n) + order.length + 1) % (order.length + 1);
  const plots = Object.entries(a.links.plots || {}).sort((x, y) => rank(x[0]) - rank(y[0]));
  for (const [name, url] of plots) {
    if (skip.includes(name)) continue;
    const box = name === "robust_flow" ? boxes.inlet : PAPER_PLOTS.includes(name) ? boxes.paper : boxes.main;
    const title = PLOT_TITLES[name] || name;
    const fig = document.createElement("figure");
    fig.dataset.plot = name;
    const button = document.createElement("button");
    button.type = "button";
    button.className = "plot-button";
    button.setAttribute("aria-label", "Enlarge: " + title);
    const cap = document.createElement("figcaption");
    cap.textContent = title;
    fig.append(button, cap);
    box.appendChild(fig);
    api(url).then((res) => res.text()).then((svg) => {
      button.innerHTML = svg;
      const el = button.querySelector("svg");
      if (el) { el.setAttribute("role", "img"); el.setAttribute("aria-label", title); }
      button.onclick = () => enlarge(title, svg);
    }).catch((e) => {
      const p = document.createElement("p");
      p.className = "no-plot";
      p.textContent = "Not drawn: " + e.message.replace(/^nothing to plot: /, "") + ".";
      button.replaceWith(p);
    });
  }
}

function enlarge(title, svg) {
  $("plot-dialog-title").textContent = title;
  $("plot-dialog-body").innerHTML = svg;
  $("plot-dialog").showModal();
}

async function showDetail(id) {
  const a = await (await api("/v1/analyses/" + id)).json();
  selectedVersion = a.updated_at;
  $("detail").hidden = false;
  $("detail-title").textContent = "Analysis " + shortId(a.id) + " — " + jobText(a);
  showActions(a);
  blobUrls.splice(0).forEach((u) => URL.revokeObjectURL(u));
  ["plots", "inlet-plot", "paper-plots", "measured-figures"].forEach((id) => $(id).replaceChildren());
  const r = a.result;
  showVerdict(r && r.verdict);
  if (!r) {
    $("figures").replaceChildren();
    $("robust-figures").replaceChildren();
    $("robust-identified").textContent = "";
    $("warnings").replaceChildren();
    $("segmentation").hidden = true;
    const v = $("identified");
    v.className = "verdict";
    v.textContent = a.status === "failed" && a.error ? "Failed: " + a.error.detail : "Progress: " + pct(a.progress) + " (" + (a.stage || a.status) + ")";
    return;
  }
  measuredFigures(r);
  paperFigures(r);
  robustFigures(r);
  showSegmentation(a, r);
  showWarnings(r);
  showPlots(a, r);
  await showDownloads(a, r);
}

// ---------------------------------------------------------------- slices

/** The patient direction a vector points to, as a film label. */
function direction(v) {
  const names = [["R", "L"], ["A", "P"], ["I", "S"]];
  let best = 0;
  for (let i = 1; i < 3; i++) if (Math.abs(v[i]) > Math.abs(v[best])) best = i;
  return names[best][v[best] > 0 ? 1 : 0];
}

function opposite(l) { return { R: "L", L: "R", A: "P", P: "A", I: "S", S: "I" }[l]; }

/**
 * A slice viewer: phase and slice sliders over an image, with a scale bar
 * and the patient directions. `prefix` names its elements ("" or "sv-");
 * `source` gives, per phase, its label and its slices ({ index, label,
 * caption }), the image geometry and a slice's URL.
 */
class Viewer {
  constructor(prefix, ids) {
    this.id = (name) => $(prefix + (ids[name] || name));
    this.source = null;
    this.request = 0;
    this.id("phase-range").addEventListener("input", () => { this.setSliceRange(false); this.load(); });
    this.id("slice-range").addEventListener("input", () => this.load());
    this.img = this.id("img");
    new ResizeObserver(() => this.overlay()).observe(this.img);
  }

  show(source, keep) {
    this.source = source;
    const phase = this.id("phase-range");
    phase.max = String(source.phases.length - 1);
    if (!keep) phase.value = "0";
    this.setSliceRange(!keep);
    this.load();
  }

  phase() { return Number(this.id("phase-range").value); }

  entry() { return this.source.phases[this.phase()].slices[Number(this.id("slice-range").value)]; }

  setSliceRange(middle) {
    const list = this.source.phases[this.phase()].slices;
    const range = this.id("slice-range");
    range.max = String(Math.max(0, list.length - 1));
    if (middle || Number(range.value) > list.length - 1) range.value = String(Math.floor(list.length / 2));
  }

  load() {
    if (!this.source) return;
    const p = this.phase();
    const phase = this.source.phases[p];
    const k = Number(this.id("slice-range").value);
    const entry = phase.slices[k];
    this.id("phase-value").textContent = phase.label + " (" + (p + 1) + " of " + this.source.phases.length + ")";
    this.id("slice-value").textContent = entry ? entry.label + " (" + (k + 1) + " of " + phase.slices.length + ")" : "—";
    if (!entry) return;
    const request = ++this.request;
    api(this.source.url(p, entry.index)).then((res) => res.blob()).then((b) => {
      if (request !== this.request) return;
      const u = URL.createObjectURL(b);
      blobUrls.push(u);
      this.img.onload = () => this.overlay();
      this.img.src = u;
      this.id("caption").textContent = entry.caption;
      if (this.source.loaded) this.source.loaded(p, entry);
    }).catch((e) => { this.id("caption").textContent = "Slice not available: " + e.message; });
  }

  /** The scale bar and the orientation labels over the slice as shown. */
  overlay() {
    const im = this.source && this.source.image;
    if (!im || !this.img.naturalWidth) return;
    const o = im.orientation;
    const rowDir = [o[0], o[1], o[2]];
    const colDir = [o[3], o[4], o[5]];
    this.id("orient-right").textContent = direction(rowDir);
    this.id("orient-left").textContent = opposite(direction(rowDir));
    this.id("orient-bottom").textContent = direction(colDir);
    this.id("orient-top").textContent = opposite(direction(colDir));
    const mmPerPx = im.pixel_spacing_mm[1] * im.columns / this.img.clientWidth;
    const mm = [5, 10, 20, 50].find((m) => m / mmPerPx >= 60) || 50;
    this.id("scale-bar").style.width = (mm / mmPerPx).toFixed(1) + "px";
    this.id("scale-label").textContent = mm + " mm";
    if (this.source.placed) this.source.placed();
  }
}

const analysisViewer = new Viewer("", { img: "slice-img", caption: "slice-caption" });
const studyViewer = new Viewer("sv-", {});

function showSegmentation(a, r) {
  const seg = r.segmentation;
  $("segmentation").hidden = !seg;
  if (!seg) return;
  const sdl = $("segmentation-figures");
  sdl.replaceChildren();
  const p = seg.seed.position_mm.map((v) => v.toFixed(1)).join(", ");
  figure(sdl, "Seed (" + seg.seed.source + "), mm", p, "seed");
  figure(sdl, "Segment length (cm)", fmt(r.areas.positions_cm[r.areas.positions_cm.length - 1], 1));
  // Results stored before the extent was reported lack it.
  if (seg.extent) figure(sdl, "Segment extent", seg.extent.detail, "extent");
  figure(sdl, "Contours (not converged, leaks)", seg.quality.contours + " (" + seg.quality.not_converged + ", " + seg.quality.leaks + ")");
  figure(sdl, "Centerline tilt (°)", fmt(seg.quality.tilt_deg, 1));
  if (!a.links.slice_png || !a.links.contours) return;
  // The contours are a resource of their own (most of a study's result).
  api(a.links.contours).then((res) => res.json())
    .then((c) => showContours(a, seg, c.contours))
    .catch((e) => { $("slice-caption").textContent = "Contours not available: " + e.message; });
}

function showContours(a, seg, contours) {
  const keep = analysisViewer.source && analysisViewer.source.analysis === a.id;
  let straightPhase = null;
  const straight = (p) => {
    if (!a.links.straightened_png || p === straightPhase) return;
    straightPhase = p;
    api(a.links.straightened_png + "?phase=" + p).then((res) => res.blob()).then((b) => {
      const u = URL.createObjectURL(b);
      blobUrls.push(u);
      $("straight-img").src = u;
      $("straight-caption").textContent = "Phase " + fmt(contours[p].phase_percent, 0) +
        " %: the segment straightened along its centerline (top: its start), 40 mm across; the wall the measured area implies in red";
    }).catch((e) => { $("straight-caption").textContent = "Straightened view not available: " + e.message; });
  };
  analysisViewer.show({
    analysis: a.id,
    image: seg.image,
    loaded: (p) => straight(p),
    url: (p, slice) => a.links.slice_png + "?phase=" + p + "&slice=" + slice,
    phases: contours.map((c) => ({
      label: fmt(c.phase_percent, 0) + " % of R-R",
      slices: c.slices.map((e) => ({
        index: e.slice,
        label: String(e.slice),
        caption: "Phase " + fmt(c.phase_percent, 0) + " %, slice " + e.slice + ": lumen contour in red, area " +
          fmt(e.area_mm2 / 100, 2) + " cm²" + (e.converged ? "" : " (contour not converged)"),
      })),
    })),
  }, keep);
}

// The study viewer: review a study and place the seed before analysing it.
const review = { uid: null, view: null, seed: null, pixel: null };

async function openStudyViewer(uid) {
  let v;
  try { v = await (await api("/v1/studies/" + encodeURIComponent(uid))).json(); } catch (e) { say("Cannot open the study: " + e.message, true); return; }
  review.uid = uid;
  review.view = v;
  clearSeed();
  $("study-viewer").hidden = false;
  $("sv-title").textContent = "Review " + studyLabel(uid);
  studyViewer.show({
    image: { orientation: v.orientation, pixel_spacing_mm: v.pixel_spacing_mm, rows: v.rows, columns: v.columns },
    url: (p, k) => "/v1/studies/" + encodeURIComponent(uid) + "/slice.png?phase=" + p + "&slice=" + k,
    phases: v.phases.map((ph) => ({
      label: fmt(ph.percent, 0) + " % of R-R",
      slices: Array.from({ length: ph.slices }, (_, k) => ({
        index: k,
        label: String(k),
        caption: "Phase " + fmt(ph.percent, 0) + " %, slice " + k + " at " + v.slice_positions_mm[k].map((x) => x.toFixed(1)).join(", ") + " mm",
      })),
    })),
    placed: placeMarker,
    loaded: placeMarker,
  });
  $("sv-title").focus();
  say("Reviewing " + studyLabel(uid) + ": select the aorta to place the seed.");
}

/** Patient coordinates (mm) of a point of slice k given in pixels (row, column). */
function patientPoint(v, k, row, col) {
  const o = v.orientation;
  const ps = v.pixel_spacing_mm;
  const p0 = v.slice_positions_mm[k];
  return [0, 1, 2].map((i) => p0[i] + col * ps[1] * o[i] + row * ps[0] * o[3 + i]);
}

function pickSeed(ev) {
  const v = review.view;
  if (!v) return;
  const img = $("sv-img");
  const box = img.getBoundingClientRect();
  // Pixel centres sit at whole indices: the first pixel's centre is Image Position.
  const col = (ev.clientX - box.left) / box.width * v.columns - 0.5;
  const row = (ev.clientY - box.top) / box.height * v.rows - 0.5;
  const k = studyViewer.entry().index;
  review.seed = patientPoint(v, k, row, col);
  review.pixel = { slice: k, row, col };
  $("sv-seed").textContent = review.seed.map((x) => x.toFixed(1)).join(", ") + " (slice " + k + ")";
  fieldError("sv-seed-error", "");
  placeMarker();
  say("Seed placed at " + $("sv-seed").textContent + " mm.");
}

function placeMarker() {
  const m = $("sv-marker");
  const p = review.pixel;
  const v = review.view;
  const entry = studyViewer.source && studyViewer.entry();
  m.hidden = !(p && v && entry && entry.index === p.slice);
  if (m.hidden) return;
  const img = $("sv-img");
  m.style.left = ((p.col + 0.5) / v.columns * img.clientWidth) + "px";
  m.style.top = ((p.row + 0.5) / v.rows * img.clientHeight) + "px";
}

function clearSeed() {
  review.seed = null;
  review.pixel = null;
  $("sv-seed").textContent = "found automatically";
  $("sv-marker").hidden = true;
}

async function analyseReviewed() {
  fieldError("sv-length-error", "");
  fieldError("sv-seed-error", "");
  const raw = $("sv-length").value.trim();
  const body = raw === "" ? {} : { segment: { length_cm: Number(raw) } };
  if (review.seed) body.seed_mm = review.seed;
  fieldError("sv-prior-error", "");
  const prior = priorOptions();
  if (prior === null) return;
  if (Object.keys(prior).length) body.options = prior;
  try {
    const res = await api("/v1/studies/" + encodeURIComponent(review.uid) + "/analyses", {
      method: "POST", headers: { "Content-Type": "application/json" }, body: JSON.stringify(body),
    });
    const a = await res.json();
    say(res.status === 200 ? "The same analysis is already " + a.status + ": showing it." : "Queued study analysis " + shortId(a.id) + ".");
    select(a.id);
  } catch (e) {
    const f = e.field || "";
    const at = f.startsWith("seed") ? "sv-seed-error" : f.startsWith("options") ? "sv-prior-error" : "sv-length-error";
    fieldError(at, e.message + (f ? " (" + f + ")" : ""));
    say("The study analysis was refused: see the message beside the field.", true);
  }
}

/** The mean flow's prior from the study viewer's fields, as analysis
 *  options ({} for none); null (with the error shown) when it is incomplete. */
function priorOptions() {
  const kind = $("sv-prior-kind").value;
  const raw = $("sv-prior-value").value.trim();
  const source = $("sv-prior-source").value.trim();
  const date = $("sv-prior-date").value;
  if (!kind) {
    if (raw || source || date) { fieldError("sv-prior-error", "Say whether the value is a cardiac output or a stroke volume."); return null; }
    return {};
  }
  if (!raw) { fieldError("sv-prior-error", "Give the " + (kind === "stroke_volume_ml" ? "stroke volume (ml)" : "cardiac output (l/min)") + "."); return null; }
  const o = { [kind]: Number(raw) };
  if (source) o.mean_flow_prior_source = source;
  if (date) o.mean_flow_prior_date = date;
  return o;
}

$("sv-img").addEventListener("click", pickSeed);
$("sv-analyse").addEventListener("click", analyseReviewed);
$("sv-clear").addEventListener("click", () => { clearSeed(); say("Seed cleared: it will be found automatically."); });

// ---------------------------------------------------------------- patient

/** The patient page: the studies and analyses of one Patient ID, the
 *  trends over the study dates and the overlay of chosen inlet flows. */
let patientView = null;

async function openPatient(pid) {
  let v;
  try {
    v = await (await api("/v1/patients/" + encodeURIComponent(pid) + "/analyses")).json();
  } catch (e) {
    $("patient").hidden = true;
    say(e.status === 404 ? "No study of patient " + pid + " here." : "Cannot show patient " + pid + ": " + e.message, true);
    return;
  }
  patientView = v;
  $("patient").hidden = false;
  $("patient-title").textContent = "Patient " + v.patient_id + ": " + v.studies.length + " stud" + (v.studies.length === 1 ? "y" : "ies");
  patientTable(v);
  const points = trendPoints(v);
  $("pwv-trend").replaceChildren(trendSvg(points.pwv, "Pulse-wave velocity (m/s)", 1));
  $("peak-trend").replaceChildren(trendSvg(points.peak, "Peak inlet flow (ml/s)", 0));
  $("trend-note").textContent = points.note;
  $("patient-compare").onclick = () => {
    compare.clear();
    for (const p of points.pwv) compare.add(p.id);
    drawCompare();
    refreshList();
  };
  $("patient-title").focus();
  say("Patient " + v.patient_id + ": " + points.pwv.length + " point(s) in the trend.");
}

/** "5.0 (4.6 to 5.4)" of a verdict figure, or "—". */
function withInterval(f, digits) {
  if (!f) return "—";
  return fmt(f.value, digits) + interval(f, 1, digits).replace(" (90 %: ", " (");
}

function patientTable(v) {
  const body = $("patient-analyses").querySelector("tbody");
  body.replaceChildren();
  for (const st of v.studies) {
    const list = st.analyses.length ? st.analyses : [null];
    for (const a of list) {
      const tr = document.createElement("tr");
      const pick = document.createElement("td");
      if (a) {
        const box = document.createElement("input");
        box.type = "checkbox";
        box.className = "patient-compare-box";
        box.dataset.id = a.id;
        box.checked = compare.has(a.id);
        box.disabled = a.status !== "succeeded";
        box.setAttribute("aria-label", "Overlay the inlet flow of analysis " + a.id);
        box.addEventListener("change", () => { if (box.checked) compare.add(a.id); else compare.delete(a.id); drawCompare(); refreshList(); });
        pick.appendChild(box);
      }
      tr.appendChild(pick);
      cell(tr, st.study_date || "—");
      cell(tr, st.description || st.study_uid, "wrap");
      const td = document.createElement("td");
      if (a) {
        const link = document.createElement("a");
        link.href = "#/analyses/" + a.id;
        link.textContent = shortId(a.id);
        td.appendChild(link);
      } else td.textContent = "not analysed";
      tr.appendChild(td);
      cell(tr, a && a.verdict ? VERDICT_LABEL[a.verdict] : a ? jobText(a) : "—", a && a.verdict ? "vd-" + a.verdict : "");
      cell(tr, a ? withInterval(a.wave_speed_m_s, 1) : "—");
      cell(tr, a ? withInterval(a.peak_flow_ml_s, 0) : "—");
      if (a && a.headline) tr.title = a.headline;
      body.appendChild(tr);
    }
  }
}

/** One point per dated study: its latest succeeded analysis with a figure. */
function trendPoints(v) {
  const pwv = [];
  const peak = [];
  const left = [];
  for (const st of v.studies) {
    const done = st.analyses.filter((a) => a.status === "succeeded" && a.wave_speed_m_s);
    const a = done[done.length - 1];
    if (!a) { left.push((st.study_date || st.study_uid) + " (no finished analysis with a pulse-wave velocity)"); continue; }
    if (!st.study_date) { left.push((st.description || st.study_uid) + " (no study date)"); continue; }
    const at = Date.parse(st.study_date + "T00:00:00Z");
    const point = (f) => ({ id: a.id, at, date: st.study_date, value: f.value,
      lo: f.ci90 ? f.ci90[0] : null, hi: f.ci90 ? f.ci90[1] : null, measured: a.verdict === "measured", open: !!f.ci90 });
    pwv.push(point(a.wave_speed_m_s));
    if (a.peak_flow_ml_s) peak.push(point(a.peak_flow_ml_s));
  }
  return { pwv, peak, note: left.length ? "Not in the trends: " + left.join("; ") + "." : "" };
}

/** A trend over study dates: each point with its interval as an error bar
 *  (an open end runs to the plot's edge, dashed). */
function trendSvg(points, yLabel, digits) {
  const W = 800, H = 400, L = 90, R = 30, T = 20, B = 70;
  const svg = svgEl("svg", { viewBox: "0 0 " + W + " " + H, role: "img", "aria-label": yLabel + " over the study dates" });
  svg.appendChild(svgEl("rect", { x: L, y: T, width: W - L - R, height: H - T - B, fill: "#fff", stroke: "#888" }));
  if (!points.length) {
    svg.appendChild(svgEl("text", { x: W / 2, y: H / 2, "text-anchor": "middle", "font-size": 18 }, "No finished analysis with this figure yet"));
    return svg;
  }
  const ends = points.flatMap((p) => [p.value, p.lo, p.hi]).filter((x) => x !== null);
  let lo = Math.min(...ends), hi = Math.max(...ends);
  const pad = 0.1 * (hi - lo || Math.abs(hi) || 1);
  lo -= pad; hi += pad;
  const day = 86400000;
  let t0 = Math.min(...points.map((p) => p.at)), t1 = Math.max(...points.map((p) => p.at));
  const tpad = Math.max(0.08 * (t1 - t0), 15 * day);
  t0 -= tpad; t1 += tpad;
  const px = (t) => L + (W - L - R) * (t - t0) / (t1 - t0);
  const py = (y) => H - B - (H - T - B) * (y - lo) / (hi - lo);
  for (const y of ticks(lo, hi, 6)) {
    svg.appendChild(svgEl("line", { x1: L - 6, x2: W - R, y1: py(y), y2: py(y), stroke: "#ddd" }));
    svg.appendChild(svgEl("text", { x: L - 10, y: py(y) + 5, "text-anchor": "end", "font-size": 16 }, String(y)));
  }
  for (const p of points) {
    svg.appendChild(svgEl("text", { x: px(p.at), y: H - B + 24, "text-anchor": "middle", "font-size": 16, class: "trend-date" }, p.date));
  }
  svg.appendChild(svgEl("text", { x: (L + W - R) / 2, y: H - 14, "text-anchor": "middle", "font-size": 18 }, "Study date"));
  svg.appendChild(svgEl("text", { x: 22, y: (T + H - B) / 2, "text-anchor": "middle", "font-size": 18, transform: "rotate(-90 22 " + (T + H - B) / 2 + ")" }, yLabel));
  const line = points.map((p) => px(p.at).toFixed(1) + "," + py(p.value).toFixed(1)).join(" ");
  svg.appendChild(svgEl("polyline", { points: line, fill: "none", stroke: "#888", "stroke-width": 1.5 }));
  for (const p of points) trendPoint(svg, p, px, py, lo, hi, digits);
  return svg;
}

function trendPoint(svg, p, px, py, lo, hi, digits) {
  const x = px(p.at);
  const colour = p.measured ? "#1d6b2f" : "#8a5a00";
  const bar = (from, to, open) => svg.appendChild(svgEl("line", { x1: x, x2: x, y1: py(from), y2: py(to), stroke: colour, "stroke-width": 2.5,
    class: "trend-bar", "stroke-dasharray": open ? "6 4" : "none" }));
  if (p.open) {
    bar(p.value, p.lo === null ? lo : p.lo, p.lo === null);
    bar(p.value, p.hi === null ? hi : p.hi, p.hi === null);
    for (const end of [p.lo, p.hi]) if (end !== null) svg.appendChild(svgEl("line", { x1: x - 10, x2: x + 10, y1: py(end), y2: py(end), stroke: colour, "stroke-width": 2.5, class: "trend-cap" }));
  }
  const dot = svgEl("circle", { cx: x, cy: py(p.value), r: 7, fill: p.measured ? colour : "#fff", stroke: colour, "stroke-width": 2.5, class: "trend-point",
    "data-id": p.id, "data-value": p.value, "data-lo": p.lo === null ? "" : p.lo, "data-hi": p.hi === null ? "" : p.hi });
  dot.appendChild(svgEl("title", {}, p.date + ": " + fmt(p.value, digits) + (p.open ? " (90 %: " + (p.lo === null ? "open" : fmt(p.lo, digits)) + " to " + (p.hi === null ? "open" : fmt(p.hi, digits)) + ")" : "")));
  svg.appendChild(dot);
}

// ---------------------------------------------------------------- compare

const SVG_NS = "http://www.w3.org/2000/svg";
const COMPARE_COLORS = ["#005ab5", "#dc3220", "#00823c", "#a05a00", "#6a3d9a", "#333333"];

function svgEl(name, attrs, text) {
  const e = document.createElementNS(SVG_NS, name);
  for (const [k, v] of Object.entries(attrs)) e.setAttribute(k, v);
  if (text !== undefined) e.textContent = text;
  return e;
}

/** The curve an analysis is compared by: the robust inlet flow when it has one, else the paper's. */
function inletCurve(r) {
  const c = r.robust && r.robust.curves ? r.robust.curves : r.curves;
  if (!c) return null;
  return { method: c === r.curves ? "paper's method" : "robust", x: c.t_s.map((t) => 100 * t / r.period_s), y: c.inlet_flow_cm3_s };
}

let compareGeneration = 0;

async function drawCompare() {
  const generation = ++compareGeneration;
  const section = $("compare");
  section.hidden = compare.size === 0;
  if (!compare.size) return;
  const series = [];
  const items = [];
  for (const id of [...compare]) {
    let a;
    try { a = await (await api("/v1/analyses/" + id)).json(); } catch (e) { compare.delete(id); continue; }
    const r = a.result;
    const curve = r && inletCurve(r);
    const color = COMPARE_COLORS[items.length % COMPARE_COLORS.length];
    const li = document.createElement("li");
    const swatch = document.createElement("span");
    swatch.className = "swatch";
    swatch.style.background = curve ? color : "transparent";
    const v = r && r.verdict;
    const why = (r && r.robust && r.robust.curves_withheld) || (r && r.curves_withheld) || "none";
    li.append(swatch, document.createTextNode(shortId(id) + (a.study_uid ? " (" + studyLabel(a.study_uid) + ")" : "") + ": " +
      (curve ? curve.method + ", " + (v ? VERDICT_LABEL[v.verdict] : "") : "no flow curve (" + why + ")")));
    items.push(li);
    if (curve) series.push({ curve, color });
  }
  // A later change redraws; only the latest draw is shown.
  if (generation !== compareGeneration) return;
  $("compare-legend").replaceChildren(...items);
  $("compare-plot").replaceChildren(compareSvg(series));
  say("Comparing the inlet flow of " + items.length + " analys" + (items.length === 1 ? "is" : "es") + ".");
}

function ticks(lo, hi, n) {
  const step = Math.pow(10, Math.floor(Math.log10((hi - lo) / n)));
  const s = [1, 2, 5, 10].map((m) => m * step).find((m) => (hi - lo) / m <= n) || step * 10;
  const out = [];
  for (let v = Math.ceil(lo / s) * s; v <= hi + 1e-9; v += s) out.push(Number(v.toFixed(10)));
  return out;
}

function compareSvg(series) {
  const W = 800, H = 420, L = 90, R = 20, T = 20, B = 60;
  const svg = svgEl("svg", { viewBox: "0 0 " + W + " " + H, role: "img", "aria-label": "Inlet flow rate of the compared analyses over the cardiac cycle" });
  const ys = series.flatMap((s) => s.curve.y);
  let lo = Math.min(0, ...ys);
  let hi = Math.max(1, ...ys);
  const pad = 0.05 * (hi - lo);
  lo -= pad; hi += pad;
  const px = (x) => L + (W - L - R) * x / 100;
  const py = (y) => H - B - (H - T - B) * (y - lo) / (hi - lo);
  svg.appendChild(svgEl("rect", { x: L, y: T, width: W - L - R, height: H - T - B, fill: "#fff", stroke: "#888" }));
  for (const x of ticks(0, 100, 10)) {
    svg.appendChild(svgEl("line", { x1: px(x), x2: px(x), y1: H - B, y2: H - B + 6, stroke: "#333" }));
    svg.appendChild(svgEl("text", { x: px(x), y: H - B + 24, "text-anchor": "middle", "font-size": 16 }, String(x)));
  }
  for (const y of ticks(lo, hi, 8)) {
    svg.appendChild(svgEl("line", { x1: L - 6, x2: W - R, y1: py(y), y2: py(y), stroke: "#ddd" }));
    svg.appendChild(svgEl("text", { x: L - 10, y: py(y) + 5, "text-anchor": "end", "font-size": 16 }, String(y)));
  }
  svg.appendChild(svgEl("text", { x: (L + W - R) / 2, y: H - 12, "text-anchor": "middle", "font-size": 18 }, "Cardiac cycle (% of R-R)"));
  svg.appendChild(svgEl("text", { x: 22, y: (T + H - B) / 2, "text-anchor": "middle", "font-size": 18, transform: "rotate(-90 22 " + (T + H - B) / 2 + ")" }, "Inlet flow rate (cm³/s)"));
  for (const s of series) {
    const pts = s.curve.x.map((x, i) => px(x).toFixed(1) + "," + py(s.curve.y[i]).toFixed(1)).join(" ");
    svg.appendChild(svgEl("polyline", { points: pts, fill: "none", stroke: s.color, "stroke-width": 3 }));
  }
  return svg;
}

// ---------------------------------------------------------------- start

$("token-form").addEventListener("submit", (ev) => {
  ev.preventDefault();
  sessionStorage.setItem(TOKEN_KEY, $("token").value.trim());
  fieldError("token-error", "");
  say("Token set for this browser tab.");
  refreshList();
  refreshStudies();
});
$("upload-form").addEventListener("submit", upload);
$("study-form").addEventListener("submit", uploadStudy);
$("token").value = token();
refreshStudies().then(refreshList).then(route);
setInterval(refreshList, 2000);
setInterval(refreshStudies, 5000);
