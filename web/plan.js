// ctaflow dashboard: the protocol planner (POST /v1/plan) and what a stored
// study can give before it is analysed (GET /v1/studies/{uid}/plan). Uses
// the helpers of app.js (api, say, fieldError, svgEl, fmt, pct).
"use strict";

/** The form's fields: input id -> the protocol's JSON name. */
const PLAN_FIELDS = {
  "plan-length": "length_cm",
  "plan-phases": "phases",
  "plan-window": "temporal_window_s",
  "plan-thickness": "slice_thickness_mm",
  "plan-spacing": "slice_spacing_mm",
  "plan-pixel": "pixel_mm",
  "plan-noise": "noise_hu",
  "plan-heart-rate": "heart_rate_bpm",
  "plan-lumen": "lumen_hu",
};

function planErrorId(field) {
  if (field === "wave_speed_m_s") return "plan-wave-speed-error";
  const id = Object.keys(PLAN_FIELDS).find((k) => PLAN_FIELDS[k] === field);
  return id ? id + "-error" : null;
}

function clearPlanErrors() {
  for (const id of Object.keys(PLAN_FIELDS)) fieldError(id + "-error", "");
  fieldError("plan-wave-speed-error", "");
}

/** "5" or "4-12" (m/s) as the protocol's wave_speed_m_s; null when not a speed. */
function waveSpeeds(text) {
  const parts = text.split(/[-–]/).map((s) => s.trim()).filter((s) => s !== "");
  const v = parts.map(Number);
  if (v.length === 0 || v.length > 2 || v.some((x) => !Number.isFinite(x))) return null;
  return v.length === 1 ? v[0] : v;
}

/** The protocol the form describes, or null after marking what is wrong. */
function protocolOfForm() {
  clearPlanErrors();
  const p = {};
  let ok = true;
  for (const [id, name] of Object.entries(PLAN_FIELDS)) {
    const v = $(id).valueAsNumber;
    if (!Number.isFinite(v)) {
      fieldError(id + "-error", "Enter a number.");
      ok = false;
    } else {
      p[name] = name === "phases" ? Math.round(v) : v;
    }
  }
  const c = waveSpeeds($("plan-wave-speed").value);
  if (c === null) {
    fieldError("plan-wave-speed-error", "One speed (5) or a range (4-12), m/s.");
    ok = false;
  } else {
    p.wave_speed_m_s = c;
  }
  return ok ? p : null;
}

async function planProtocol(ev) {
  ev.preventDefault();
  const p = protocolOfForm();
  if (!p) { say("The protocol has a value to correct.", true); return; }
  say("Planning the protocol…");
  try {
    const res = await api("/v1/plan", { method: "POST", headers: { "Content-Type": "application/json" }, body: JSON.stringify(p) });
    showPlan(await res.json(), "the protocol entered");
    say("Planned.");
  } catch (e) {
    const id = planErrorId(e.field);
    if (id) fieldError(id, e.message);
    say("The plan failed: " + e.message, true);
  }
}

/** What a stored study can give (the study viewer's button). */
async function planReviewedStudy() {
  if (!review.uid) return;
  say("Reading the study's protocol…");
  try {
    const res = await api("/v1/studies/" + encodeURIComponent(review.uid) + "/plan");
    const sp = await res.json();
    fillPlanForm(sp.plan.protocol);
    showPlan(sp.plan, "this study (" + fmt(sp.coverage_cm, 1) + " cm of slices)", sp.read_from);
    $("plan-title").scrollIntoView({ block: "start" });
    say("The study's protocol was read and planned.");
  } catch (e) {
    say("The study could not be planned: " + e.message, true);
  }
}

function fillPlanForm(protocol) {
  clearPlanErrors();
  for (const [id, name] of Object.entries(PLAN_FIELDS)) {
    const v = protocol[name];
    $(id).value = name === "phases" ? String(v) : String(Math.round(v * 1000) / 1000);
  }
  const c = protocol.wave_speed_m_s;
  $("plan-wave-speed").value = Array.isArray(c) ? c[0] + "-" + c[1] : String(c);
}

function showPlan(plan, what, readFrom) {
  $("plan-answer").hidden = false;
  $("plan-summary").textContent = plan.summary;
  const dl = $("plan-figures");
  dl.replaceChildren();
  const add = (label, value, title) => {
    const dt = document.createElement("dt");
    dt.textContent = label;
    const dd = document.createElement("dd");
    dd.textContent = value;
    if (title) dd.title = title;
    const div = document.createElement("div");
    div.append(dt, dd);
    dl.append(div);
  };
  add("For", what);
  add("Expected SD of the wave speed", fmt(100 * plan.wave_speed_sd, 1) + " %");
  add("Expected SD of the pulsatile flow", fmt(100 * plan.pulsatile_flow_sd, 1) + " %");
  add("Chance of a measured result", pct(plan.probability_measured));
  add("Floor the phases cannot hold", fmt(100 * plan.floor, 1) + " % of the pulsatile flow");
  add("Shortest segment measured (90 %)", plan.shortest_segment_cm === null ? "none up to 40 cm" : fmt(plan.shortest_segment_cm, 0) + " cm");
  add("Fewest phases measured (90 %)", plan.fewest_phases === null ? "none up to 40" : String(plan.fewest_phases));
  if (plan.best_change) add("The change that helps most", plan.best_change.description);
  const from = $("plan-read-from");
  from.replaceChildren();
  from.hidden = !readFrom;
  for (const [k, v] of Object.entries(readFrom || {})) {
    const li = document.createElement("li");
    li.textContent = k + ": " + v;
    from.append(li);
  }
  $("plan-plot").replaceChildren(lengthPlot(plan));
}

/** Expected SD of the wave speed against segment length, the protocol's own marked. */
function lengthPlot(plan) {
  const W = 640, H = 300, L = 70, R = 20, T = 20, B = 60;
  const pts = plan.by_length;
  const svg = svgEl("svg", { viewBox: "0 0 " + W + " " + H, role: "img", id: "plan-length-plot", "aria-label": "Expected SD of the wave speed against segment length" });
  const ys = pts.map((p) => 100 * p.wave_speed_sd);
  const hi = Math.min(50, Math.max(5, ...ys) * 1.1);
  const px = (x) => L + (W - L - R) * x / 40;
  const py = (y) => H - B - (H - T - B) * Math.min(y, hi) / hi;
  svg.appendChild(svgEl("rect", { x: L, y: T, width: W - L - R, height: H - T - B, fill: "#fff", stroke: "#888" }));
  for (let x = 0; x <= 40; x += 5) {
    svg.appendChild(svgEl("line", { x1: px(x), x2: px(x), y1: H - B, y2: H - B + 6, stroke: "#333" }));
    svg.appendChild(svgEl("text", { x: px(x), y: H - B + 24, "text-anchor": "middle", "font-size": 16 }, String(x)));
  }
  const step = hi > 20 ? 10 : hi > 10 ? 5 : 2;
  for (let y = 0; y <= hi; y += step) {
    svg.appendChild(svgEl("line", { x1: L - 6, x2: W - R, y1: py(y), y2: py(y), stroke: "#ddd" }));
    svg.appendChild(svgEl("text", { x: L - 10, y: py(y) + 5, "text-anchor": "end", "font-size": 16 }, String(y)));
  }
  svg.appendChild(svgEl("text", { x: (L + W - R) / 2, y: H - 12, "text-anchor": "middle", "font-size": 18 }, "Segment length (cm)"));
  svg.appendChild(svgEl("text", { x: 22, y: (T + H - B) / 2, "text-anchor": "middle", "font-size": 18, transform: "rotate(-90 22 " + (T + H - B) / 2 + ")" }, "SD of the wave speed (%)"));
  const line = pts.map((p) => px(p.length_cm).toFixed(1) + "," + py(100 * p.wave_speed_sd).toFixed(1)).join(" ");
  svg.appendChild(svgEl("polyline", { points: line, fill: "none", stroke: "#005ab5", "stroke-width": 3 }));
  for (const p of pts) {
    const own = Math.abs(p.length_cm - plan.protocol.length_cm) < 0.5;
    const dot = svgEl("circle", {
      cx: px(p.length_cm), cy: py(100 * p.wave_speed_sd), r: own ? 7 : 4,
      fill: p.probability_measured >= 0.9 ? "#00823c" : "#dc3220",
      class: own ? "plan-own" : "plan-point",
    });
    dot.appendChild(svgEl("title", {}, fmt(p.length_cm, 0) + " cm: SD " + fmt(100 * p.wave_speed_sd, 1) + " %, measured " + pct(p.probability_measured)));
    svg.appendChild(dot);
  }
  return svg;
}

$("plan-form").addEventListener("submit", planProtocol);
$("sv-plan").addEventListener("click", planReviewedStudy);
