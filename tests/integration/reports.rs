//! Results back to the PACS: a finished study analysis' Comprehensive SR
//! read by DCMTK's dsrdump and checked by dicom3tools' dciodvfy, its PDF
//! read by poppler, its Encapsulated PDF checked and unwrapped by DCMTK,
//! and the outbox delivering both objects to a real Orthanc by STOW-RS,
//! retrying a dead destination and surviving a kill mid-delivery.

use std::path::{Path, PathBuf};
use std::time::{Duration, Instant};

use serde_json::Value;

use crate::support::app::{App, temp_dir};
use crate::support::orthanc::Orthanc;
use crate::support::peers::{peer, tool};
use crate::support::scenarios;
use crate::support::studies::finished_study_analysis;

async fn bytes(app: &App, path: &str) -> (u16, String, Vec<u8>) {
    let r = app
        .client
        .get(format!("{}{path}", app.base))
        .send()
        .await
        .expect("request");
    let status = r.status().as_u16();
    let ct = r
        .headers()
        .get("content-type")
        .and_then(|v| v.to_str().ok())
        .unwrap_or("")
        .to_owned();
    (status, ct, r.bytes().await.unwrap().to_vec())
}

fn out_dir() -> PathBuf {
    let dir = Path::new(env!("CARGO_MANIFEST_DIR")).join("target/reports");
    std::fs::create_dir_all(&dir).unwrap();
    dir
}

/// The NUM items dsrdump prints: (concept meaning, value, unit code) with
/// the measurement group (tracking identifier) they are in.
fn dsr_nums(dump: &str) -> Vec<(String, String, f64, String)> {
    let mut group = String::new();
    let mut out = Vec::new();
    for line in dump.lines() {
        if line.contains("\"Tracking Identifier\")=") {
            group = line
                .rsplit("=\"")
                .next()
                .unwrap_or("")
                .trim_end_matches(['"', '>'])
                .to_owned();
        }
        if let Some(i) = line.find("NUM:(") {
            let rest = &line[i..];
            let meaning = rest.split('"').nth(1).unwrap_or("").to_owned();
            let value: f64 = rest
                .split(")=\"")
                .nth(1)
                .and_then(|v| v.split('"').next())
                .and_then(|v| v.trim().parse().ok())
                .unwrap_or(f64::NAN);
            let unit = rest
                .rsplit('(')
                .next()
                .and_then(|u| u.split(',').next())
                .unwrap_or("")
                .to_owned();
            out.push((group.clone(), meaning, value, unit));
        }
    }
    out
}

fn close(a: f64, b: f64) -> bool {
    (a - b).abs() <= 1e-6 * b.abs().max(1e-9)
}

fn max(values: &Value) -> f64 {
    values
        .as_array()
        .unwrap()
        .iter()
        .filter_map(Value::as_f64)
        .fold(f64::NEG_INFINITY, f64::max)
}

/// dciodvfy's findings: (errors, warnings).
fn dciodvfy(path: &Path) -> (Vec<String>, Vec<String>) {
    let out = tool("dciodvfy", &[path.to_str().unwrap()], "dicom3tools");
    let text = format!(
        "{}{}",
        String::from_utf8_lossy(&out.stdout),
        String::from_utf8_lossy(&out.stderr)
    );
    let errors = text
        .lines()
        .filter(|l| l.starts_with("Error"))
        .map(str::to_owned)
        .collect();
    let warnings = text
        .lines()
        .filter(|l| l.starts_with("Warning"))
        .map(str::to_owned)
        .collect();
    (errors, warnings)
}

fn pdftotext(path: &Path) -> String {
    pdftotext_pages(path, &[])
}

/// The text of the first page only.
fn first_page(path: &Path) -> String {
    pdftotext_pages(path, &["-f", "1", "-l", "1"])
}

fn pdftotext_pages(path: &Path, pages: &[&str]) -> String {
    let mut args = pages.to_vec();
    args.extend(["-layout", path.to_str().unwrap(), "-"]);
    let out = tool("pdftotext", &args, "poppler-utils");
    assert!(
        out.status.success(),
        "pdftotext: {}",
        String::from_utf8_lossy(&out.stderr)
    );
    String::from_utf8_lossy(&out.stdout).into_owned()
}

/// Checks the SR against the result: every number dsrdump reads back.
fn check_sr(path: &Path, result: &Value) {
    let out = tool("dsrdump", &["+Pc", "+Pl", path.to_str().unwrap()], "dcmtk");
    let dump = String::from_utf8_lossy(&out.stdout).into_owned();
    let errors = String::from_utf8_lossy(&out.stderr).into_owned();
    std::fs::write(out_dir().join("report.dsrdump.txt"), &dump).unwrap();
    assert!(out.status.success(), "dsrdump failed: {errors}\n{dump}");
    // DCMTK 3.6.7's VR checker skips UTF-8 text and says so; that notice
    // is the only one allowed.
    let complaints: Vec<&str> = errors
        .lines()
        .filter(|l| l.starts_with("E:") || l.starts_with("W:"))
        .filter(|l| {
            !l.contains("VR checker does not support this Specific Character Set: ISO_IR 192")
        })
        .collect();
    assert!(complaints.is_empty(), "dsrdump complained: {errors}");
    for needle in [
        "Comprehensive SR",
        "Imaging Measurement Report",
        "Image Library",
        "Measurement Group",
        "Block method (Riccati consistency)",
        "Robust method",
        "Value source",
        "Verdict",
        "Descending thoracic aorta",
    ] {
        assert!(
            dump.contains(needle),
            "dsrdump output lacks '{needle}':\n{dump}"
        );
    }
    let v = &result["verdict"];
    assert!(dump.contains(v["headline"].as_str().unwrap()), "{dump}");
    for r in v["reasons"].as_array().unwrap() {
        let m = r["message"].as_str().unwrap();
        assert!(dump.contains(m), "the SR lacks the reason '{m}'");
    }
    let nums = dsr_nums(&dump);
    let rb = &result["robust"];
    let period = result["period_s"].as_f64().unwrap();
    let mut expect = vec![
        (
            "Robust",
            "Pulse wave velocity",
            rb["wave_speed_cm_s"].as_f64().unwrap() / 100.0,
            "m/s",
        ),
        (
            "Robust",
            "Wall stiffness alpha",
            rb["alpha"].as_f64().unwrap(),
            "cm3/s2",
        ),
        (
            "Robust",
            "Mean flow",
            rb["mean_flow"].as_f64().unwrap(),
            "ml/s",
        ),
        (
            "Robust",
            "Stroke volume",
            rb["stroke_volume_ml"].as_f64().unwrap(),
            "ml",
        ),
        (
            "Robust",
            "Cardiac output",
            rb["cardiac_output_l_min"].as_f64().unwrap(),
            "l/min",
        ),
        (
            "Analysis",
            "Heart rate",
            result["heart_rate_bpm"].as_f64().unwrap(),
            "{H.B.}/min",
        ),
    ];
    if result["status"] == "ok" {
        let q = result["mean_flow"].as_f64().unwrap();
        expect.extend([
            (
                "Block",
                "Pulse wave velocity",
                result["wave_speed_cm_s"].as_f64().unwrap() / 100.0,
                "m/s",
            ),
            (
                "Block",
                "Wall stiffness alpha",
                result["alpha_opt"].as_f64().unwrap(),
                "cm3/s2",
            ),
            ("Block", "Mean flow", q, "ml/s"),
            ("Block", "Stroke volume", q * period, "ml"),
            ("Block", "Cardiac output", q * 0.06, "l/min"),
        ]);
    }
    // A peak flow only where the method gives its curves (they are withheld
    // when c or alpha is not identified).
    if rb["curves"].is_object() {
        expect.push((
            "Robust",
            "Peak flow",
            max(&rb["curves"]["inlet_flow_cm3_s"]),
            "ml/s",
        ));
    }
    if result["curves"].is_object() {
        expect.push((
            "Block",
            "Peak flow",
            max(&result["curves"]["inlet_flow_cm3_s"]),
            "ml/s",
        ));
    }
    for (group, meaning, value, unit) in &expect {
        let found = nums
            .iter()
            .find(|(g, m, _, _)| g.starts_with(group) && m == meaning)
            .unwrap_or_else(|| panic!("no NUM '{meaning}' in group '{group}': {nums:?}"));
        // DS keeps at most 16 characters: 1e-6 relative is well inside.
        assert!(
            close(found.2, *value),
            "{group} {meaning}: SR {} vs result {value}",
            found.2
        );
        assert_eq!(&found.3, unit, "{group} {meaning}");
    }
    // The robust mean flow is never a measurement.
    let robust_mean = dump
        .lines()
        .skip_while(|l| !(l.contains("Robust method") && l.contains("Tracking Identifier")))
        .skip_while(|l| !l.contains("\"Mean flow\""))
        .nth(1)
        .unwrap_or("");
    assert!(robust_mean.contains("From prior"), "{robust_mean}");
}

#[tokio::test]
async fn a_finished_study_analysis_reports_as_sr_and_pdf_read_by_dcmtk_poppler_and_orthanc() {
    let peers = [
        "Orthanc",
        "dsrdump",
        "dcm2pdf",
        "dcmdump",
        "dciodvfy",
        "pdfinfo",
        "pdftotext",
        "pdftoppm",
    ];
    if !peers.iter().all(|p| peer(p).is_some()) {
        return;
    }
    let orthanc = Orthanc::start(serde_json::json!({})).await;
    let dest = format!("pacs={}", orthanc.stow_url());
    let app = App::start(&["--workers", "1", "--report-destination", &dest]);
    let (id, study, a) = finished_study_analysis(&app).await;
    let result = &a["result"];
    let dir = out_dir();

    // Links to the report, and the delivery on the analysis.
    assert_eq!(
        a["links"]["report_pdf"],
        format!("/v1/analyses/{id}/report.pdf")
    );
    assert_eq!(
        a["links"]["report_dcm"],
        format!("/v1/analyses/{id}/report.dcm")
    );
    assert_eq!(a["deliveries"][0]["destination"], "pacs");

    let sr_path = sr_report(&app, &id, result, &dir).await;
    let verdict = pdf_report(&app, &id, result, &dir).await;
    encapsulated_pdf(&app, &id, &dir, verdict).await;
    delivered_to_orthanc(&app, &id, &orthanc, &study, &sr_path).await;
}

/// The SR: DCMTK reads it, dicom3tools finds no error.
/// Returns where it was saved.
async fn sr_report(app: &App, id: &str, result: &Value, dir: &Path) -> PathBuf {
    let (status, ct, sr) = bytes(app, &format!("/v1/analyses/{id}/report.dcm")).await;
    assert_eq!((status, ct.as_str()), (200, "application/dicom"));
    let sr_path = dir.join("report.dcm");
    std::fs::write(&sr_path, &sr).unwrap();
    check_sr(&sr_path, result);
    let (errors, warnings) = dciodvfy(&sr_path);
    eprintln!("dciodvfy SR warnings: {warnings:#?}");
    assert!(errors.is_empty(), "dciodvfy SR errors: {errors:#?}");
    // Served twice, the same object (same UIDs).
    let (_, _, again) = bytes(app, &format!("/v1/analyses/{id}/report.dcm")).await;
    assert_eq!(again, sr);
    sr_path
}

/// The PDF: poppler reads the verdict and the numbers.
/// Returns the verdict it states.
async fn pdf_report(app: &App, id: &str, result: &Value, dir: &Path) -> &'static str {
    let (status, ct, pdf) = bytes(app, &format!("/v1/analyses/{id}/report.pdf")).await;
    assert_eq!((status, ct.as_str()), (200, "application/pdf"));
    let pdf_path = dir.join("report.pdf");
    std::fs::write(&pdf_path, &pdf).unwrap();
    let info = tool("pdfinfo", &[pdf_path.to_str().unwrap()], "poppler-utils");
    assert!(
        info.status.success(),
        "pdfinfo: {}",
        String::from_utf8_lossy(&info.stderr)
    );
    let text = pdftotext(&pdf_path);
    let rb = &result["robust"];
    for needle in [
        "Aortic flow report".to_owned(),
        "Verdict:".to_owned(),
        "from prior".to_owned(),
        "Inlet flow".to_owned(),
        "Segment".to_owned(),
        format!("{:.2} m/s", rb["wave_speed_cm_s"].as_f64().unwrap() / 100.0),
        format!("{:.1} ml/s", rb["mean_flow"].as_f64().unwrap()),
        format!("{:.1} ml", rb["stroke_volume_ml"].as_f64().unwrap()),
        format!("{:.2} l/min", rb["cardiac_output_l_min"].as_f64().unwrap()),
        // The plot's own text, drawn from the SVG, or why there is none.
        if rb["curves"].is_object() || result["curves"].is_object() {
            "Cardiac cycle (% of R-R)".to_owned()
        } else {
            "No flow curve to plot".to_owned()
        },
    ] {
        assert!(
            text.contains(&needle),
            "the PDF text lacks '{needle}':\n{text}"
        );
    }
    // The report quotes the result's own verdict: its kind, headline and
    // reasons (pdftotext breaks lines where the PDF wraps them).
    let v = &result["verdict"];
    let verdict = match v["verdict"].as_str().unwrap() {
        "measured" => "Measured",
        "bounded_by_priors" => "Bounded by priors",
        _ => "Not measurable",
    };
    let flat = text.split_whitespace().collect::<Vec<_>>().join(" ");
    let words = |s: &str| s.split_whitespace().collect::<Vec<_>>().join(" ");
    assert!(
        flat.contains(&words(v["headline"].as_str().unwrap())),
        "{text}"
    );
    for r in v["reasons"].as_array().unwrap() {
        let m = words(r["message"].as_str().unwrap());
        assert!(flat.contains(&m), "the PDF lacks the reason '{m}':\n{text}");
    }
    assert!(text.contains(&format!("Verdict: {verdict}")), "{text}");
    // Page 1 names the patient and the study (the phantom's DICOM header:
    // no birth date, accession or referring physician recorded) and
    // carries the verdict and the plot.
    let page1 = first_page(&pdf_path);
    for needle in [
        "Patient: Phantom, Ctaflow",
        "ID: CTAFLOW-PHANTOM",
        "Born: -",
        "Study: 4D CTA aorta, synthetic tube",
        "Date: 2026-01-01",
        "Accession: -",
        "Referring physician: -",
        &format!("Verdict: {verdict}"),
        "Inlet flow",
    ] {
        assert!(page1.contains(needle), "page 1 lacks '{needle}':\n{page1}");
    }
    let png = tool(
        "pdftoppm",
        &[
            "-png",
            "-r",
            "80",
            pdf_path.to_str().unwrap(),
            dir.join("report").to_str().unwrap(),
        ],
        "poppler-utils",
    );
    assert!(png.status.success());
    verdict
}

/// The Encapsulated PDF: no dciodvfy error, and DCMTK unwraps the same PDF.
async fn encapsulated_pdf(app: &App, id: &str, dir: &Path, verdict: &str) {
    let (status, _, enc) = bytes(app, &format!("/v1/analyses/{id}/report-pdf.dcm")).await;
    assert_eq!(status, 200);
    let enc_path = dir.join("report-pdf.dcm");
    std::fs::write(&enc_path, &enc).unwrap();
    let (errors, warnings) = dciodvfy(&enc_path);
    eprintln!("dciodvfy Encapsulated PDF warnings: {warnings:#?}");
    assert!(
        errors.is_empty(),
        "dciodvfy Encapsulated PDF errors: {errors:#?}"
    );
    let unwrapped = dir.join("unwrapped.pdf");
    let out = tool(
        "dcm2pdf",
        &[enc_path.to_str().unwrap(), unwrapped.to_str().unwrap()],
        "dcmtk",
    );
    assert!(
        out.status.success(),
        "dcm2pdf: {}",
        String::from_utf8_lossy(&out.stderr)
    );
    assert!(pdftotext(&unwrapped).contains(&format!("Verdict: {verdict}")));
}

/// The outbox delivered both to Orthanc, into the source study.
async fn delivered_to_orthanc(app: &App, id: &str, orthanc: &Orthanc, study: &str, sr_path: &Path) {
    let start = Instant::now();
    let delivery = loop {
        let v = app.get("/v1/analyses/{id}/deliveries", &[id]).await.json();
        let d = v["items"][0].clone();
        if d["state"] == "delivered" || d["state"] == "failed" {
            break d;
        }
        assert!(
            start.elapsed() < Duration::from_secs(60),
            "delivery still {d}"
        );
        tokio::time::sleep(Duration::from_millis(200)).await;
    };
    assert_eq!(delivery["state"], "delivered", "{delivery}");
    assert_eq!(delivery["attempts"], 1);
    let series = orthanc.find("Series", study).await;
    let modalities: Vec<&str> = series
        .iter()
        .filter_map(|s| s["MainDicomTags"]["Modality"].as_str())
        .collect();
    assert!(
        modalities.contains(&"SR") && modalities.contains(&"DOC"),
        "Orthanc's series of the study: {modalities:?}"
    );
    let instances = orthanc.find("Instance", study).await;
    let uids: Vec<&str> = instances
        .iter()
        .filter_map(|i| i["MainDicomTags"]["SOPInstanceUID"].as_str())
        .collect();
    let sr_uid = dicom_uid(sr_path);
    assert!(
        uids.contains(&sr_uid.as_str()),
        "{uids:?} lacks the SR {sr_uid}"
    );
    assert_eq!(
        uids.len(),
        2,
        "only the two report objects were sent: {uids:?}"
    );
}

/// The SOP Instance UID of a Part 10 file, read by DCMTK.
fn dicom_uid(path: &Path) -> String {
    let out = tool(
        "dcmdump",
        &["+P", "0008,0018", path.to_str().unwrap()],
        "dcmtk",
    );
    let text = String::from_utf8_lossy(&out.stdout);
    text.split('[')
        .nth(1)
        .and_then(|s| s.split(']').next())
        .unwrap_or_default()
        .to_owned()
}

/// A 25 cm segment the robust method measures: page 1 has the verdict, the
/// measured figures with their intervals (the peak's pulsatile part told
/// apart from the prior mean), the prior's source and the flow plot; the
/// methods' numbers follow on page 2, the PWV's with its interval.
async fn a_measured_segment_fills_page_one(app: &App) {
    let table = ctaflow::phantom::tube::PhantomSpec {
        segment_length_cm: 25.0,
        temporal_window_s: 0.1,
        noise_cm2: 0.003,
        ..Default::default()
    }
    .build()
    .unwrap()
    .table;
    // The clinician's prior: a stroke volume from echo, with its date.
    let prior = serde_json::json!({
        "stroke_volume_ml": 80,
        "mean_flow_prior_source": "echo",
        "mean_flow_prior_date": "2026-11-30"
    });
    let body = serde_json::json!({"areas": table, "options": prior});
    let id = app.post_json(&body).await.json()["id"]
        .as_str()
        .unwrap()
        .to_owned();
    let a = app.wait_done(&id, Duration::from_secs(60)).await;
    let f = &a["result"]["verdict"]["figures"];
    assert_eq!(a["result"]["verdict"]["verdict"], "measured");
    let (status, _, pdf) = bytes(app, &format!("/v1/analyses/{id}/report.pdf")).await;
    assert_eq!(status, 200);
    let path = temp_dir("measured-pdf").join("report.pdf");
    std::fs::write(&path, pdf).unwrap();
    let page1 = first_page(&path);
    let pwv = &f["wave_speed_m_s"];
    let peak = &f["peak_flow_ml_s"];
    for needle in [
        "No patient: an analysis of an area table".to_owned(),
        "Verdict: Measured".to_owned(),
        "Measured figures".to_owned(),
        format!(
            "{:.1} m/s (90 %: {:.1} to {:.1})",
            pwv["value"].as_f64().unwrap(),
            pwv["ci90"][0].as_f64().unwrap(),
            pwv["ci90"][1].as_f64().unwrap()
        ),
        format!(
            "{:.0} ml/s (90 %: {:.0} to {:.0})",
            peak["value"].as_f64().unwrap(),
            peak["ci90"][0].as_f64().unwrap(),
            peak["ci90"][1].as_f64().unwrap()
        ),
        "(prior)".to_owned(),
        "pulsatile (measured)".to_owned(),
        "Backward flow".to_owned(),
        "prior: stroke volume 80 ml (cardiac output 4.80 l/min at 60 bpm)".to_owned(),
        "from echo (2026-11-30)".to_owned(),
        "Inlet flow".to_owned(),
        "Cardiac cycle (% of R-R)".to_owned(),
    ] {
        // Words as read, across the lines the PDF wraps.
        let flat = page1.split_whitespace().collect::<Vec<_>>().join(" ");
        assert!(flat.contains(&needle), "page 1 lacks '{needle}':\n{page1}");
    }
    let text = pdftotext(&path);
    let rest = &text[text.find('\u{c}').expect("a second page")..];
    assert!(
        rest.contains("Why this verdict") && rest.contains("Warnings"),
        "{rest}"
    );
    let ci = a["result"]["robust"]["wave_speed_ci90_cm_s"].clone();
    let pwv_row = format!(
        "(90 %: {:.2} to {:.2})",
        ci[0].as_f64().unwrap() / 100.0,
        ci[1].as_f64().unwrap() / 100.0
    );
    assert!(
        rest.contains(&pwv_row),
        "no '{pwv_row}' in the robust method's numbers:\n{rest}"
    );
    assert!(
        rest.contains("pulsatile part measured, mean from prior"),
        "{rest}"
    );
    let png = tool(
        "pdftoppm",
        &[
            "-png",
            "-r",
            "70",
            "-f",
            "1",
            "-l",
            "2",
            path.to_str().unwrap(),
            out_dir().join("measured-report").to_str().unwrap(),
        ],
        "poppler-utils",
    );
    assert!(png.status.success());
}

#[tokio::test]
async fn report_of_an_area_table_unknown_or_unfinished_analysis() {
    if peer("pdftotext").is_none() {
        return;
    }
    // A queued analysis (no workers) has no report yet: 409.
    let idle = App::start(&["--workers", "0"]);
    let table = serde_json::to_value(crate::support::fixtures::phantom_table(20)).unwrap();
    let res = idle.post_json(&serde_json::json!({"areas": table})).await;
    let queued = res.json()["id"].as_str().unwrap().to_owned();
    for route in [
        "/v1/analyses/{id}/report.pdf",
        "/v1/analyses/{id}/report.dcm",
        "/v1/analyses/{id}/report-pdf.dcm",
    ] {
        let r = idle.get(route, &[&queued]).await;
        assert_eq!(r.status, 409, "{route}: {}", r.text);
        assert!(r.text.contains("queued"), "{}", r.text);
        let r = idle.get(route, &["no-such-id"]).await;
        assert_eq!(r.status, 404, "{route}");
    }
    let r = idle
        .get("/v1/analyses/{id}/deliveries", &["no-such-id"])
        .await;
    assert_eq!(r.status, 404);

    // A finished area-table analysis: a PDF, but no DICOM report (no study).
    let app = App::start(&["--workers", "1"]);
    let res = app.post_json(&serde_json::json!({"areas": table})).await;
    let id = res.json()["id"].as_str().unwrap().to_owned();
    let a = app.wait_done(&id, Duration::from_secs(60)).await;
    assert_eq!(a["status"], "succeeded");
    assert!(a["links"].get("report_dcm").is_none());
    let (status, _, pdf) = bytes(&app, &format!("/v1/analyses/{id}/report.pdf")).await;
    assert_eq!(status, 200);
    let path = temp_dir("area-pdf").join("report.pdf");
    std::fs::write(&path, pdf).unwrap();
    let text = pdftotext(&path);
    assert!(
        text.contains("area table") && text.contains("Verdict:"),
        "{text}"
    );
    for route in [
        "/v1/analyses/{id}/report.dcm",
        "/v1/analyses/{id}/report-pdf.dcm",
    ] {
        let r = app.get(route, &[&id]).await;
        assert_eq!(r.status, 404, "{}", r.text);
        assert!(r.text.contains("area table"), "{}", r.text);
    }
    a_measured_segment_fills_page_one(&app).await;
    let d = app.get("/v1/analyses/{id}/deliveries", &[&id]).await.json();
    assert_eq!(d["items"], serde_json::json!([]));
}

#[tokio::test]
async fn deliveries_retry_a_dead_destination_and_survive_a_kill_mid_delivery() {
    scenarios::reports::deliveries_on(None).await;
}
