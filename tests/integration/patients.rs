//! A patient's analyses side by side, on three rendered 4D CTA studies of
//! one patient (the quick start's phantom: 25 cm of aorta, 20 phases
//! through a 0.1 s window, 10 HU; true wave speed 5 m/s, true mean flow
//! 80 ml/s), each with its own noise seed and Study Date: the patient API
//! and the dashboard's patient page give the trend of three points with
//! their intervals, in date order; the overlay of their inlet flows; the
//! mean flow's prior given in the study review form; and what a clinician
//! reads of one measured rendered study (the JSON's robust figures, every
//! plot drawn, the paper's section folded, the PDF's first page). The
//! screenshots are kept in target/e2e/.

use std::path::{Path, PathBuf};
use std::process::Command;
use std::time::Duration;

use dicom_core::{DataElement, PrimitiveValue, VR};
use dicom_dictionary_std::tags;
use serde_json::{Value, json};

use crate::support::app::{App, temp_dir};
use crate::support::browser::Driver;
use crate::support::dicom::files_under;
use crate::support::peers::peer;
use crate::support::studies::stow;

/// The phantom writer's Patient ID.
const PATIENT: &str = "CTAFLOW-PHANTOM";
/// (noise seed, Study Date): stored out of date order on purpose.
const STUDIES: [(u64, &str); 3] = [(2, "20250120"), (1, "20240115"), (3, "20260101")];
const TOKEN: &str = "patient-token";
/// The true mean flow, ml/s, given as each analysis' prior: the data
/// measure the rest.
const MEAN_FLOW: f64 = 80.0;

/// A study rendered as `ctaflow phantom` renders it, its Study Date set.
struct Rendered {
    study_uid: String,
    date: String,
    truth: Value,
}

/// Renders the phantom with `seed` through the CLI, sets the Study Date of
/// every file to `date` and sends the study by STOW-RS.
async fn render_and_send(app: &App, dir: &Path, seed: u64, date: &str) -> Rendered {
    let here = dir.join(format!("seed-{seed}"));
    std::fs::create_dir_all(&here).unwrap();
    let truth = here.join("truth.json");
    let study = here.join("study");
    let out = Command::new(env!("CARGO_BIN_EXE_ctaflow"))
        .args(["phantom", "--length-cm", "25", "--phases", "20"])
        .args(["--temporal-window-s", "0.1", "--noise-hu", "10"])
        .args(["--seed", &seed.to_string(), "--output"])
        .arg(here.join("table.json"))
        .arg("--truth")
        .arg(&truth)
        .arg("--dicom")
        .arg(&study)
        .output()
        .unwrap();
    assert!(
        out.status.success(),
        "{}",
        String::from_utf8_lossy(&out.stderr)
    );
    let files: Vec<PathBuf> = files_under(&study);
    let mut study_uid = String::new();
    for chunk in files.chunks(200) {
        let parts: Vec<Vec<u8>> = chunk.iter().map(|p| dated(p, date)).collect();
        let r = stow(app, &parts).await;
        assert_eq!(r.status, 200, "{}", r.text);
    }
    if let Some(f) = files.first() {
        let obj = dicom_object::open_file(f).unwrap();
        study_uid = obj
            .element(tags::STUDY_INSTANCE_UID)
            .unwrap()
            .to_str()
            .unwrap()
            .trim_end_matches('\0')
            .to_owned();
    }
    let truth: Value = serde_json::from_slice(&std::fs::read(&truth).unwrap()).unwrap();
    Rendered {
        study_uid,
        date: format!("{}-{}-{}", &date[..4], &date[4..6], &date[6..]),
        truth,
    }
}

/// The file's bytes with its Study Date set to `date`.
fn dated(path: &Path, date: &str) -> Vec<u8> {
    let mut obj = dicom_object::open_file(path).unwrap();
    obj.put(DataElement::new(
        tags::STUDY_DATE,
        VR::DA,
        PrimitiveValue::from(date),
    ));
    obj.write_to_file(path).unwrap();
    std::fs::read(path).unwrap()
}

async fn analyse(app: &App, uid: &str, body: Value) -> String {
    let r = app
        .send(
            reqwest::Method::POST,
            "/v1/studies/{study_uid}/analyses",
            &[uid],
            "",
            Some(("application/json", serde_json::to_vec(&body).unwrap())),
            Some(TOKEN),
        )
        .await;
    assert_eq!(r.status, 202, "{}", r.text);
    r.json()["id"].as_str().unwrap().to_owned()
}

#[tokio::test]
async fn a_patients_three_studies_give_a_trend_of_three_points_and_a_measured_one_reads_in_full() {
    let peers = ["chromium", "chromedriver", "pdftotext"];
    if !peers.iter().all(|p| peer(p).is_some()) {
        return;
    }
    let dir = temp_dir("patients");
    let app = App::start(&["--workers", "1", "--api-tokens", TOKEN]);
    let mut rendered = Vec::new();
    for (seed, date) in STUDIES {
        rendered.push(render_and_send(&app, &dir, seed, date).await);
    }
    // Oldest first, as the patient view orders them.
    rendered.sort_by(|a, b| a.date.cmp(&b.date));
    let co = json!({"options": {"cardiac_output_l_min": MEAN_FLOW * 0.06}});
    let mut ids = vec![
        analyse(&app, &rendered[0].study_uid, co.clone()).await,
        analyse(&app, &rendered[1].study_uid, co).await,
    ];
    let driver = Driver::start().await;
    driver.window_width(1280).await;
    sign_in(&driver, &app).await;
    ids.push(analyse_with_a_prior(&driver, &rendered[2].study_uid).await);
    let mut done = Vec::new();
    for id in &ids {
        let a = app.wait_done(id, Duration::from_secs(600)).await;
        assert_eq!(a["status"], "succeeded", "{}", a["error"]);
        done.push(a);
    }
    the_prior_given_in_the_form_is_stated(&done[2]);
    let view = the_patient_api_gives_the_trend(&app, &rendered, &ids, &done).await;
    the_patient_page_draws_the_trend(&driver, &app, &view).await;
    a_measured_rendered_study_reads_in_full(&driver, &app, &ids[0], &done[0], &dir).await;
}

async fn sign_in(driver: &Driver, app: &App) {
    driver.goto(&format!("{}/", app.base)).await;
    driver.type_into("#token", TOKEN).await;
    driver.click("#token-form button").await;
    driver
        .wait_for(
            "document.querySelectorAll('#studies a.patient-link').length === 3",
            "three studies, each with its Patient ID",
        )
        .await;
}

/// The study review form with a stroke volume from echo and its date;
/// returns the analysis it queued.
async fn analyse_with_a_prior(driver: &Driver, uid: &str) -> String {
    driver
        .click(&format!("#studies tr[data-uid='{uid}'] button.review"))
        .await;
    driver
        .wait_for(
            "!document.getElementById('study-viewer').hidden",
            "the study review",
        )
        .await;
    // Half a prior is refused beside its fields, before anything is sent.
    driver
        .script("document.getElementById('sv-prior-kind').value = 'stroke_volume_ml';")
        .await;
    driver.click("#sv-analyse").await;
    let refused = driver
        .wait_for(
            "document.getElementById('sv-prior-error').textContent",
            "the incomplete prior refused",
        )
        .await;
    assert!(
        refused.as_str().unwrap().contains("stroke volume"),
        "{refused}"
    );
    driver.type_into("#sv-prior-value", "80").await;
    driver.type_into("#sv-prior-source", "echo").await;
    driver
        .script("document.getElementById('sv-prior-date').value = '2025-12-15';")
        .await;
    driver.screenshot("dashboard-prior-form.png").await;
    driver.click("#sv-analyse").await;
    let id = driver
        .wait_for(
            "(location.hash.match(/^#\\/analyses\\/(.+)$/) || [])[1] || null",
            "the analysis queued from the form",
        )
        .await;
    id.as_str().unwrap().to_owned()
}

/// 80 ml at the study's 60 bpm is the true 80 ml/s, named as a stroke volume.
fn the_prior_given_in_the_form_is_stated(a: &Value) {
    let r = &a["result"];
    assert_eq!(r["options"]["stroke_volume_ml"], 80.0, "{}", r["options"]);
    assert_eq!(r["options"]["mean_flow_prior_source"], "echo");
    assert_eq!(r["options"]["mean_flow_prior_date"], "2025-12-15");
    assert_eq!(r["robust"]["mean_flow_source"], "stroke_volume");
    let mean = r["robust"]["mean_flow"].as_f64().unwrap();
    assert!((mean - MEAN_FLOW).abs() < 1e-6, "mean flow {mean}");
    let prior = r["verdict"]["figures"]["mean_flow_prior"].as_str().unwrap();
    assert!(
        prior.starts_with("stroke volume 80 ml") && prior.contains("from echo (2025-12-15)"),
        "{prior}"
    );
}

/// The true peak of the inlet flow and its swing (peak - minimum), ml/s.
fn true_peak(truth: &Value) -> (f64, f64) {
    let q: Vec<f64> = truth["inlet_flow_cm3_s"]
        .as_array()
        .unwrap()
        .iter()
        .map(|v| v.as_f64().unwrap())
        .collect();
    let peak = q.iter().copied().fold(f64::NEG_INFINITY, f64::max);
    let min = q.iter().copied().fold(f64::INFINITY, f64::min);
    (peak, peak - min)
}

/// Three studies oldest first, each with its analysis, the verdict's PWV
/// holding the true 5 m/s in its interval and the peak flow near the
/// true peak with its band; the same figures as the analysis itself.
async fn the_patient_api_gives_the_trend(
    app: &App,
    rendered: &[Rendered],
    ids: &[String],
    done: &[Value],
) -> Value {
    let r = app
        .get("/v1/patients/{patient_id}/analyses", &[PATIENT])
        .await;
    assert_eq!(r.status, 200, "{}", r.text);
    let v = r.json();
    assert_eq!(v["patient_id"], PATIENT);
    let studies = v["studies"].as_array().unwrap();
    assert_eq!(studies.len(), 3, "{v}");
    for (k, st) in studies.iter().enumerate() {
        assert_eq!(st["study_uid"], rendered[k].study_uid.as_str());
        assert_eq!(st["study_date"], rendered[k].date.as_str());
        let a = &st["analyses"][0];
        assert_eq!(st["analyses"].as_array().unwrap().len(), 1, "{st}");
        assert_eq!(a["id"], ids[k].as_str());
        assert_eq!(a["verdict"], "measured", "{a}");
        let figures = &done[k]["result"]["verdict"]["figures"];
        assert_eq!(a["wave_speed_m_s"], figures["wave_speed_m_s"]);
        assert_eq!(a["peak_flow_ml_s"], figures["peak_flow_ml_s"]);
        let pwv = &a["wave_speed_m_s"];
        let truth = rendered[k].truth["wave_speed_cm_s"].as_f64().unwrap() / 100.0;
        let (lo, hi) = (
            pwv["ci90"][0].as_f64().unwrap(),
            pwv["ci90"][1].as_f64().unwrap(),
        );
        assert!(lo <= truth && truth <= hi, "PWV {pwv} against {truth}");
        let peak = &a["peak_flow_ml_s"];
        let value = peak["value"].as_f64().unwrap();
        let (plo, phi) = (
            peak["ci90"][0].as_f64().unwrap(),
            peak["ci90"][1].as_f64().unwrap(),
        );
        let (true_peak, swing) = true_peak(&rendered[k].truth);
        println!(
            "{}: PWV {:.2} m/s ({lo:.2}-{hi:.2}), truth {truth:.2}; peak {value:.1} ml/s ({plo:.1}-{phi:.1}), truth {true_peak:.1}",
            rendered[k].date,
            pwv["value"].as_f64().unwrap()
        );
        assert!(plo <= value && value <= phi, "{peak}");
        assert!(
            (value - true_peak).abs() < 0.15 * swing,
            "peak {value} ml/s, true {true_peak} (swing {swing})"
        );
    }
    // The studies list links each study to its patient.
    let list = app.get("/v1/studies", &[]).await.json();
    for s in list["items"].as_array().unwrap() {
        assert_eq!(s["patient_id"], PATIENT, "{s}");
        assert_eq!(
            s["links"]["patient"],
            format!("/v1/patients/{PATIENT}/analyses")
        );
    }
    let unknown = app
        .get("/v1/patients/{patient_id}/analyses", &["NO-SUCH-PATIENT"])
        .await;
    assert_eq!(unknown.status, 404, "{}", unknown.text);
    assert_eq!(unknown.content_type(), "application/problem+json");
    assert!(
        unknown.detail().contains("NO-SUCH-PATIENT"),
        "{}",
        unknown.text
    );
    assert!(
        !app.logs().iter().any(|l| l.contains(PATIENT)),
        "a Patient ID in the log"
    );
    v
}

/// From the studies list by the Patient ID to the patient's page: three
/// points per trend, in date order, at the API's values with their
/// intervals as error bars; then the overlay of their inlet flows.
async fn the_patient_page_draws_the_trend(driver: &Driver, app: &App, view: &Value) {
    driver.goto(&format!("{}/", app.base)).await;
    driver
        .wait_for(
            "document.querySelectorAll('#studies a.patient-link').length === 3",
            "the studies with their Patient IDs",
        )
        .await;
    driver.click("#studies a.patient-link").await;
    let points = "(sel) => [...document.querySelectorAll(sel + ' circle.trend-point')].map(c => \
         [c.dataset.id, Number(c.dataset.value), Number(c.dataset.lo), Number(c.dataset.hi), \
          c.cx.baseVal.value, c.cy.baseVal.value])";
    let shown = driver
        .wait_for(
            &format!(
                "!document.getElementById('patient').hidden && \
                 document.querySelectorAll('#pwv-trend circle.trend-point').length === 3 && \
                 document.querySelectorAll('#peak-trend circle.trend-point').length === 3 && \
                 [({points})('#pwv-trend'), ({points})('#peak-trend'), \
                  [...document.querySelectorAll('#pwv-trend .trend-date')].map(t => t.textContent), \
                  document.querySelectorAll('#pwv-trend .trend-bar').length, \
                  document.querySelectorAll('#pwv-trend .trend-cap').length, location.hash]"
            ),
            "the patient's page with its trends",
        )
        .await;
    assert_eq!(shown[5], format!("#/patients/{PATIENT}"), "{shown}");
    let studies = view["studies"].as_array().unwrap();
    let dates: Vec<&Value> = studies.iter().map(|s| &s["study_date"]).collect();
    assert_eq!(
        shown[2].as_array().unwrap().iter().collect::<Vec<_>>(),
        dates
    );
    // Two bars and two caps per point: every interval is closed here.
    assert_eq!(shown[3], 6, "{shown}");
    assert_eq!(shown[4], 6, "{shown}");
    for (trend, key) in [(&shown[0], "wave_speed_m_s"), (&shown[1], "peak_flow_ml_s")] {
        let pts = trend.as_array().unwrap();
        for (k, p) in pts.iter().enumerate() {
            let a = &studies[k]["analyses"][0];
            assert_eq!(p[0], a["id"], "{trend}");
            let f = &a[key];
            for (i, want) in [&f["value"], &f["ci90"][0], &f["ci90"][1]]
                .iter()
                .enumerate()
            {
                let got = p[i + 1].as_f64().unwrap();
                assert!(
                    (got - want.as_f64().unwrap()).abs() < 1e-9,
                    "{key}: {p} vs {f}"
                );
            }
        }
        // Left to right by date; higher values drawn higher.
        for w in pts.windows(2) {
            assert!(w[0][4].as_f64() < w[1][4].as_f64(), "{trend}");
            let (v0, v1) = (w[0][1].as_f64().unwrap(), w[1][1].as_f64().unwrap());
            let (y0, y1) = (w[0][5].as_f64().unwrap(), w[1][5].as_f64().unwrap());
            assert_eq!(v0 < v1, y0 > y1, "{key}: {trend}");
        }
    }
    driver
        .script("document.getElementById('patient').scrollIntoView();")
        .await;
    driver
        .element_screenshot("#patient", "dashboard-patient.png")
        .await;
    driver.click("#patient-compare").await;
    let compared = driver
        .wait_for(
            "document.getElementById('compare-legend').children.length === 3 && \
             document.querySelectorAll('#compare-plot polyline').length",
            "the overlay of the patient's inlet flows",
        )
        .await;
    assert_eq!(compared, 3, "{compared}");
    driver
        .element_screenshot("#compare", "dashboard-patient-compare.png")
        .await;
}

/// A rendered study the robust method measures: the JSON's local flows
/// with bands, Reynolds and Womersley, peak, minimum and backward fraction
/// with bands; on the page every plot drawn and the paper's section and
/// the details folded; the PDF's first page with the patient, the study,
/// the verdict, the figures with their intervals and the flow plot.
async fn a_measured_rendered_study_reads_in_full(
    driver: &Driver,
    app: &App,
    id: &str,
    a: &Value,
    dir: &Path,
) {
    let r = &a["result"];
    assert_eq!(r["verdict"]["verdict"], "measured", "{}", r["verdict"]);
    the_json_has_the_measured_figures(r);
    driver.goto(&format!("{}/#/analyses/{id}", app.base)).await;
    let state = driver
        .wait_for(
            &format!(
                "document.getElementById('detail-title').textContent.includes('{}') && \
                 document.querySelectorAll('#detail .plots figure').length > 0 && \
                 [...document.querySelectorAll('#detail .plots figure')].every(f => f.querySelector('svg, .no-plot')) && \
                 [document.querySelectorAll('#detail .no-plot').length, \
                  document.querySelectorAll('#detail .plots svg').length, \
                  document.getElementById('paper-section').open, \
                  document.getElementById('details-section').open, \
                  document.getElementById('paper-why') ? document.getElementById('paper-why').textContent : null]",
                &id[..8]
            ),
            "the measured study's page with its plots",
        )
        .await;
    assert_eq!(state[0], 0, "a plot not drawn: {state}");
    assert_eq!(state[2], false, "the paper's section is open: {state}");
    assert_eq!(state[3], false, "the details are open: {state}");
    if r["curves"].is_null() {
        // Inlet flow, local flows, Reynolds/Womersley, areas, I(alpha).
        assert_eq!(state[1], 5, "{state}");
        let why = state[4].as_str().unwrap_or_default();
        assert!(
            why.contains("phase picture") && why.contains("P(t)"),
            "{state}"
        );
    } else {
        assert_eq!(state[1], 7, "{state}");
    }
    driver.screenshot("dashboard-rendered-measured.png").await;
    driver.click("#paper-section summary").await;
    driver
        .wait_for(
            "document.getElementById('paper-section').open",
            "the paper's section unfolded",
        )
        .await;
    driver
        .element_screenshot("#paper-section", "dashboard-rendered-paper.png")
        .await;
    the_first_page_is_what_a_clinician_files(app, id, r, dir).await;
}

fn the_json_has_the_measured_figures(r: &Value) {
    let local = r["robust"]["curves"]["local_flows"].as_array().unwrap();
    let fractions: Vec<f64> = local
        .iter()
        .map(|l| l["fraction"].as_f64().unwrap())
        .collect();
    assert_eq!(fractions, [0.1, 0.5, 0.9]);
    for l in local {
        let n = l["flow_cm3_s"].as_array().unwrap().len();
        assert!(n > 10);
        assert_eq!(l["flow_q05_cm3_s"].as_array().unwrap().len(), n);
        assert_eq!(l["flow_q95_cm3_s"].as_array().unwrap().len(), n);
    }
    let f = &r["robust_flow"];
    for extreme in ["peak", "minimum"] {
        let e = &f[extreme];
        let band = &e["band_cm3_s"];
        let v = e["flow_cm3_s"].as_f64().unwrap();
        assert!(
            band[0].as_f64().unwrap() <= v && v <= band[1].as_f64().unwrap(),
            "{extreme}: {e}"
        );
    }
    let b = f["backward_flow_fraction"].as_f64().unwrap();
    let band = &f["backward_flow_fraction_band"];
    assert!(band[0].as_f64().unwrap() <= b && b <= band[1].as_f64().unwrap());
    // Womersley 2 r sqrt(omega rho / eta) (r = sqrt(S / pi)) and mean
    // Reynolds 2 rho q / (eta sqrt(pi S)) at the inlet, from the phantom's
    // 4 cm², 60 bpm, 80 ml/s (the mean is the prior given) and the default
    // blood; S as segmented.
    let (rho, eta, s) = (1.06, 0.035, 4.0);
    let womersley =
        2.0 * (s / std::f64::consts::PI).sqrt() * (std::f64::consts::TAU * rho / eta).sqrt();
    let reynolds = 2.0 * rho * MEAN_FLOW / (eta * (std::f64::consts::PI * s).sqrt());
    let w0 = f["womersley"]["value"][0].as_f64().unwrap();
    let re0 = f["reynolds"]["mean"][0].as_f64().unwrap();
    assert!(
        (w0 / womersley - 1.0).abs() < 0.03,
        "Womersley {w0}, want {womersley}"
    );
    assert!(
        (re0 / reynolds - 1.0).abs() < 0.03,
        "Reynolds {re0}, want {reynolds}"
    );
    assert_eq!(f["womersley"]["value"].as_array().unwrap().len(), 4);
    assert_eq!(f["reynolds"]["mean"].as_array().unwrap().len(), 4);
}

async fn the_first_page_is_what_a_clinician_files(app: &App, id: &str, r: &Value, dir: &Path) {
    let res = reqwest::Client::new()
        .get(format!("{}/v1/analyses/{id}/report.pdf", app.base))
        .bearer_auth(TOKEN)
        .send()
        .await
        .unwrap();
    assert_eq!(res.status(), 200);
    let path = dir.join("rendered-report.pdf");
    std::fs::write(&path, res.bytes().await.unwrap()).unwrap();
    let out = Command::new("pdftotext")
        .args(["-f", "1", "-l", "1", "-layout"])
        .arg(&path)
        .arg("-")
        .output()
        .unwrap();
    assert!(out.status.success());
    let page1 = String::from_utf8_lossy(&out.stdout);
    let flat = page1.split_whitespace().collect::<Vec<_>>().join(" ");
    let f = &r["verdict"]["figures"];
    let (pwv, peak) = (&f["wave_speed_m_s"], &f["peak_flow_ml_s"]);
    let n = |v: &Value| v.as_f64().unwrap();
    for needle in [
        "Patient: Phantom, Ctaflow".to_owned(),
        format!("ID: {PATIENT}"),
        "Study: 4D CTA aorta, synthetic tube".to_owned(),
        "Date: 2024-01-15".to_owned(),
        "Verdict: Measured".to_owned(),
        format!(
            "{:.1} m/s (90 %: {:.1} to {:.1})",
            n(&pwv["value"]),
            n(&pwv["ci90"][0]),
            n(&pwv["ci90"][1])
        ),
        format!(
            "{:.0} ml/s (90 %: {:.0} to {:.0})",
            n(&peak["value"]),
            n(&peak["ci90"][0]),
            n(&peak["ci90"][1])
        ),
        "Backward flow".to_owned(),
        "Inlet flow".to_owned(),
        "Cardiac cycle (% of R-R)".to_owned(),
    ] {
        assert!(flat.contains(&needle), "page 1 lacks '{needle}':\n{page1}");
    }
}
