// ctaflow dashboard: plain JavaScript over the v1 API. The page holds no
// data; every call sends the token kept in sessionStorage.
"use strict";

const TOKEN_KEY = "ctaflow.token";
const PLOT_TITLES = {
  local_flows: "Local flow rate at 10/50/90 % of the segment",
  phase_picture: "Phase picture: Q(t) and the nullclines",
  sensitivity: "Sensitivity coefficient P(t)",
  reynolds_womersley: "Reynolds and Womersley numbers",
  consistency: "I(alpha) over the feasible set",
  areas: "Cross-sectional area S(t, x)",
  robust_flow: "Inlet flow: robust estimate with its band, and the paper's",
};
let selected = null;
let selectedVersion = null;
const blobUrls = [];

const $ = (id) => document.getElementById(id);

function token() { return sessionStorage.getItem(TOKEN_KEY) || ""; }

function say(text, error) {
  const s = $("status");
  s.textContent = text;
  s.classList.toggle("error", !!error);
}

async function api(path, init) {
  const headers = Object.assign({}, (init && init.headers) || {});
  if (token()) headers["Authorization"] = "Bearer " + token();
  const res = await fetch(path, Object.assign({}, init, { headers }));
  if (!res.ok) {
    let detail = res.status + " " + res.statusText;
    try { const p = await res.json(); detail = p.detail || detail; if (p.field) detail += " (" + p.field + ")"; } catch (_) {}
    const err = new Error(detail);
    err.status = res.status;
    throw err;
  }
  return res;
}

function fmt(v, digits) {
  if (v === null || v === undefined || Number.isNaN(v)) return "—";
  if (Math.abs(v) >= 1e4 || (Math.abs(v) < 1e-2 && v !== 0)) return v.toExponential(digits || 3);
  return v.toFixed(digits === undefined ? 2 : digits);
}

function cell(row, text, cls) {
  const td = document.createElement("td");
  td.textContent = text;
  if (cls) td.className = cls;
  row.appendChild(td);
  return td;
}

async function refreshList() {
  try {
    const list = await (await api("/v1/analyses?limit=50")).json();
    const body = $("analyses").querySelector("tbody");
    body.replaceChildren();
    for (const a of list.items) {
      const tr = document.createElement("tr");
      tr.dataset.id = a.id;
      if (a.id === selected) tr.classList.add("selected");
      const td = document.createElement("td");
      const b = document.createElement("button");
      b.className = "link";
      b.textContent = a.id.slice(0, 8) + "…" + a.id.slice(-4);
      b.setAttribute("aria-label", "Show analysis " + a.id);
      b.addEventListener("click", () => select(a.id));
      td.appendChild(b);
      tr.appendChild(td);
      cell(tr, a.kind === "study" ? "study" : "area table");
      cell(tr, a.status, "job-" + a.status);
      const v = a.summary && a.summary.verdict;
      cell(tr, v ? VERDICT_LABEL[v.verdict] : "–", v ? "vd-" + v.verdict : "");
      cell(tr, new Date(a.created_at).toLocaleString());
      const f = v ? v.figures : {};
      cell(tr, headlineFigure(f.wave_speed_m_s, 1));
      cell(tr, headlineFigure(f.stroke_volume_ml, 0));
      cell(tr, headlineFigure(f.cardiac_output_l_min, 1));
      if (v) tr.title = v.headline;
      body.appendChild(tr);
    }
    if (selected) {
      const item = list.items.find((a) => a.id === selected);
      if (item && item.updated_at !== selectedVersion) await showDetail(selected);
    }
  } catch (e) {
    say(e.status === 401 ? "Enter a valid API token to see analyses." : "Cannot list analyses: " + e.message, true);
  }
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

const VERDICT_LABEL = {
  measured: "measured",
  bounded_by_priors: "set by priors",
  not_measurable: "not measurable",
};

/** A verdict figure with its basis: "5.1 (measured)", "62 (prior)". */
function headlineFigure(f, digits) {
  if (!f) return "–";
  return fmt(f.value, digits) + " (" + f.basis + ")";
}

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

async function select(id) {
  selected = id;
  selectedVersion = null;
  await showDetail(id);
  $("detail-title").focus();
  refreshList();
}

async function showDetail(id) {
  const a = await (await api("/v1/analyses/" + id)).json();
  selectedVersion = a.updated_at;
  $("detail").hidden = false;
  $("detail-title").textContent = "Analysis " + a.id + " — " + a.status;
  const dl = $("figures");
  dl.replaceChildren();
  const w = $("warnings");
  w.replaceChildren();
  $("plots").replaceChildren();
  blobUrls.splice(0).forEach((u) => URL.revokeObjectURL(u));
  const r = a.result;
  showVerdict(r && r.verdict);
  const verdict = $("identified");
  if (!r) {
    verdict.className = "verdict";
    verdict.textContent = a.status === "failed" && a.error ? "Failed: " + a.error.detail : "Progress: " + Math.round(100 * a.progress) + " % (" + (a.stage || a.status) + ")";
    return;
  }
  figure(dl, "alpha_opt (cm³/s²)", fmt(r.alpha_opt, 4), "alpha-opt");
  figure(dl, "alpha range (cm³/s²)", fmt(r.alpha_min, 3) + " – " + fmt(r.alpha_max, 3));
  figure(dl, "MSE (cm³/s)", fmt(r.mse, 3), "mse");
  figure(dl, "Mean flow (cm³/s)", fmt(r.mean_flow, 1), "mean-flow");
  const sv = r.mean_flow === null ? null : r.mean_flow * r.period_s;
  figure(dl, "Stroke volume (ml)", fmt(sv, 1), "stroke-volume");
  figure(dl, "Pulse-wave velocity (m/s)", fmt(r.wave_speed_cm_s === null ? null : r.wave_speed_cm_s / 100, 2));
  figure(dl, "Kotin", r.kotin === null ? "—" : r.kotin ? "+" : "−", "kotin");
  figure(dl, "Result", r.status);
  const windowSource = { options: "from the options", dicom: "from the study's DICOM", table: "from the area table", default: "assumed (default)" };
  figure(dl, "Temporal window (ms)", fmt(1000 * r.temporal_window_s, 0) + " — " + (windowSource[r.temporal_window_source] || r.temporal_window_source), "temporal-window");
  const seg = r.segmentation;
  $("segmentation").hidden = !seg;
  if (seg) {
    const sdl = $("segmentation-figures");
    sdl.replaceChildren();
    const p = seg.seed.position_mm.map((v) => v.toFixed(1)).join(", ");
    figure(sdl, "Seed (" + seg.seed.source + "), mm", p, "seed");
    figure(sdl, "Segment length (cm)", fmt(r.areas.positions_cm[r.areas.positions_cm.length - 1], 1));
    figure(sdl, "Contours (not converged, leaks)", seg.quality.contours + " (" + seg.quality.not_converged + ", " + seg.quality.leaks + ")");
    figure(sdl, "Centerline tilt (°)", fmt(seg.quality.tilt_deg, 1));
    if (a.links.slice_png) {
      api(a.links.slice_png).then((res) => res.blob()).then((b) => {
        const u = URL.createObjectURL(b);
        blobUrls.push(u);
        $("slice-img").src = u;
      }).catch((e) => { $("slice-img").alt = "Slice not available: " + e.message; });
    }
  }
  const ok = r.diagnostics && r.diagnostics.identified;
  verdict.className = "verdict " + (ok ? "yes" : "no");
  verdict.textContent = ok
    ? "alpha is identified by the data."
    : "alpha is NOT identified by the data: the numbers are bounded by the priors, not measured.";
  const rdl = $("robust-figures");
  rdl.replaceChildren();
  const rv = $("robust-identified");
  const rb = r.robust;
  if (rb) {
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
      : "The wave speed is NOT identified by the data (see warnings).";
  } else {
    rv.className = "verdict";
    rv.textContent = "Not run (options.method = \"paper\").";
  }
  for (const text of r.warnings.concat(rb ? rb.warnings.map((w) => "robust: " + w) : [])) {
    const li = document.createElement("li");
    li.textContent = text;
    w.appendChild(li);
  }
  if (!w.children.length) { const li = document.createElement("li"); li.textContent = "none"; w.appendChild(li); }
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
  reportLink.onclick = async (ev) => {
    if (reportLink.dataset.ready === a.id) return;
    ev.preventDefault();
    try {
      const pdf = await (await api(a.links.report_pdf)).blob();
      const pu = URL.createObjectURL(pdf);
      blobUrls.push(pu);
      reportLink.href = pu;
      reportLink.download = a.id + "-report.pdf";
      reportLink.dataset.ready = a.id;
      reportLink.click();
    } catch (e) {
      reportLink.textContent = "Report (PDF) not available: " + e.message;
    }
  };
  reportLink.textContent = "Download report (PDF)";
  for (const [name, url] of Object.entries(a.links.plots || {})) {
    const fig = document.createElement("figure");
    const img = document.createElement("img");
    img.alt = PLOT_TITLES[name] || name;
    img.dataset.plot = name;
    const cap = document.createElement("figcaption");
    cap.textContent = PLOT_TITLES[name] || name;
    fig.append(img, cap);
    $("plots").appendChild(fig);
    api(url).then((res) => res.blob()).then((b) => {
      const u = URL.createObjectURL(b);
      blobUrls.push(u);
      img.src = u;
    }).catch((e) => { cap.textContent += " — not available: " + e.message; img.remove(); });
  }
}

async function refreshStudies() {
  try {
    const list = await (await api("/v1/studies?limit=50")).json();
    const body = $("studies").querySelector("tbody");
    body.replaceChildren();
    for (const s of list.items) {
      const tr = document.createElement("tr");
      const short = s.study_uid.length > 16 ? s.study_uid.slice(0, 8) + "…" + s.study_uid.slice(-6) : s.study_uid;
      const uid = cell(tr, short);
      uid.title = s.study_uid;
      cell(tr, String(s.instances));
      cell(tr, String(s.series));
      cell(tr, new Date(s.updated_at).toLocaleString());
      const td = document.createElement("td");
      const b = document.createElement("button");
      b.textContent = "Analyse";
      b.className = "analyse";
      b.setAttribute("aria-label", "Analyse study " + s.study_uid);
      b.addEventListener("click", () => analyseStudy(s.study_uid));
      td.appendChild(b);
      tr.appendChild(td);
      body.appendChild(tr);
    }
  } catch (e) {
    if (e.status !== 401) say("Cannot list studies: " + e.message, true);
  }
}

async function analyseStudy(uid) {
  try {
    const a = await (await api("/v1/studies/" + encodeURIComponent(uid) + "/analyses", { method: "POST" })).json();
    say("Queued study analysis " + a.id + ".");
    await select(a.id);
  } catch (e) {
    say("Cannot analyse the study: " + e.message, true);
  }
}

async function uploadStudy(ev) {
  ev.preventDefault();
  const files = [...$("study-file").files];
  if (!files.length) { say("Choose a zip or DICOM files first.", true); return; }
  let init;
  if (files.length === 1 && files[0].name.toLowerCase().endsWith(".zip")) {
    init = { method: "POST", headers: { "Content-Type": "application/zip" }, body: files[0] };
  } else {
    const form = new FormData();
    for (const f of files) form.append("file", f, f.name);
    init = { method: "POST", body: form };
  }
  $("study-report").textContent = "Uploading…";
  try {
    const res = await fetch("/v1/studies", Object.assign(init, { headers: Object.assign({}, init.headers || {}, token() ? { Authorization: "Bearer " + token() } : {}) }));
    const v = await res.json();
    if (!res.ok && !v.files) throw new Error(v.detail || res.statusText);
    const refused = (v.files || []).filter((f) => f.status === "refused").slice(0, 5).map((f) => (f.name || "file") + ": " + f.reason);
    $("study-report").textContent = "Stored " + v.stored + ", already held " + v.duplicates + ", refused " + v.refused +
      (v.studies && v.studies[0] ? "; study " + (v.studies[0].complete ? "complete" : "incomplete") + " with " + v.studies[0].phases.length + " phases" : "") +
      (refused.length ? ". " + refused.join("; ") : "");
    refreshStudies();
  } catch (e) {
    $("study-report").textContent = "Upload refused: " + e.message;
  }
}

async function upload(ev) {
  ev.preventDefault();
  const file = $("table-file").files[0];
  if (!file) { say("Choose an area table file first.", true); return; }
  const text = await file.text();
  const optionsText = $("options").value.trim();
  let init;
  let query = "";
  try {
    const options = optionsText ? JSON.parse(optionsText) : {};
    if (text.trim().startsWith("{")) {
      const areas = JSON.parse(text);
      init = { method: "POST", headers: { "Content-Type": "application/json" }, body: JSON.stringify({ areas, options }) };
    } else {
      const hr = $("heart-rate").value;
      query = "?heart_rate_bpm=" + encodeURIComponent(hr) + (optionsText ? "&options=" + encodeURIComponent(optionsText) : "");
      init = { method: "POST", headers: { "Content-Type": "text/csv" }, body: text };
    }
  } catch (e) {
    say("The file or the options are not valid JSON: " + e.message, true);
    return;
  }
  try {
    const a = await (await api("/v1/analyses" + query, init)).json();
    say("Queued analysis " + a.id + ".");
    await select(a.id);
  } catch (e) {
    say("Refused: " + e.message, true);
  }
}

$("token-form").addEventListener("submit", (ev) => {
  ev.preventDefault();
  sessionStorage.setItem(TOKEN_KEY, $("token").value.trim());
  say("Token set for this browser tab.");
  refreshList();
  refreshStudies();
});
$("upload-form").addEventListener("submit", upload);
$("study-form").addEventListener("submit", uploadStudy);
$("token").value = token();
refreshList();
refreshStudies();
setInterval(refreshList, 2000);
setInterval(refreshStudies, 5000);
