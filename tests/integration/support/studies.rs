//! A study sent to the server under test and its arrival watched: STOW-RS
//! of files' bytes, and the waits for a study to be arriving, complete and
//! analysed automatically; a rendered phantom study analysed to the end
//! (for the reports).

use std::io::Write;
use std::time::Duration;

use reqwest::Method;

use serde_json::Value;

use ctaflow::phantom::render::{RenderSpec, Renderer};
use ctaflow::phantom::tube::PhantomSpec;

use crate::support::app::{App, Response, temp_dir};

pub const BOUNDARY: &str = "ctaflow-test-boundary-7c1e";

pub fn related_body(parts: &[Vec<u8>]) -> Vec<u8> {
    let mut body = Vec::new();
    for p in parts {
        write!(
            body,
            "--{BOUNDARY}\r\nContent-Type: application/dicom\r\n\r\n"
        )
        .unwrap();
        body.extend_from_slice(p);
        body.extend_from_slice(b"\r\n");
    }
    write!(body, "--{BOUNDARY}--\r\n").unwrap();
    body
}

pub async fn stow(app: &App, parts: &[Vec<u8>]) -> Response {
    stow_to(app, "/dicomweb/studies", &[], parts).await
}

pub async fn stow_to(app: &App, template: &str, params: &[&str], parts: &[Vec<u8>]) -> Response {
    let ct = format!("multipart/related; type=\"application/dicom\"; boundary={BOUNDARY}");
    app.send(
        Method::POST,
        template,
        params,
        "",
        Some((&ct, related_body(parts))),
        app.token.as_deref(),
    )
    .await
}

/// Waits until all `n` instances of the study are stored, then checks it is
/// arriving, not complete, and that its analysis is refused naming why
/// (returned).
pub async fn assert_arriving_once_all_are_stored(app: &App, uid: &str, n: usize) -> String {
    let deadline = std::time::Instant::now() + std::time::Duration::from_secs(30);
    let view = loop {
        let r = app.get("/v1/studies/{study_uid}", &[uid]).await;
        if r.status == 200 && r.json()["instances"].as_u64() == Some(n as u64) {
            break r.json();
        }
        assert!(
            std::time::Instant::now() < deadline,
            "the instances were not stored: {}",
            r.text
        );
        tokio::time::sleep(std::time::Duration::from_millis(50)).await;
    };
    assert_eq!(view["arriving"], true, "{view}");
    assert_eq!(view["complete"], false, "{view}");
    assert_eq!(view["completeness"]["received"], n, "{view}");
    let r = app
        .send(
            Method::POST,
            "/v1/studies/{study_uid}/analyses",
            &[uid],
            "",
            None,
            app.token.as_deref(),
        )
        .await;
    assert_eq!(r.status, 409, "{}", r.text);
    let detail = r.json()["detail"].as_str().unwrap().to_owned();
    assert!(detail.contains("still arriving"), "{}", r.text);
    detail
}

/// Waits (up to `within`) until the study is no longer arriving, and checks
/// it is complete then.
pub async fn assert_complete_once_settled(app: &App, uid: &str, within: Duration) {
    let deadline = std::time::Instant::now() + within;
    loop {
        let view = app.get("/v1/studies/{study_uid}", &[uid]).await.json();
        if view["arriving"] == false {
            assert_eq!(view["complete"], true, "{view}");
            return;
        }
        assert!(std::time::Instant::now() < deadline, "{view}");
        tokio::time::sleep(Duration::from_millis(50)).await;
    }
}

/// Waits (up to 20 s) for the automatic analysis of the study: the first
/// analysis listed is of it.
pub async fn wait_for_automatic_analysis(app: &App, uid: &str) {
    let deadline = std::time::Instant::now() + Duration::from_secs(20);
    loop {
        let list = app.get("/v1/analyses", &[]).await.json();
        if let Some(a) = list["items"].as_array().and_then(|v| v.first()) {
            assert_eq!(a["study_uid"], uid, "{a}");
            return;
        }
        assert!(
            std::time::Instant::now() < deadline,
            "not analysed automatically: {list}"
        );
        tokio::time::sleep(Duration::from_millis(200)).await;
    }
}

/// A small rendered phantom study: 10 phases, a 4 cm segment.
pub fn phantom_study() -> (Renderer, Vec<Vec<u8>>) {
    let table = PhantomSpec {
        phases: 10,
        segment_length_cm: 4.0,
        ..PhantomSpec::default()
    }
    .build()
    .expect("phantom")
    .table;
    let spec = RenderSpec {
        margin_mm: 4.0,
        ..RenderSpec::default()
    };
    let r = Renderer::new(&spec, &table).expect("renderer");
    let dir = temp_dir("report-study");
    let files = r
        .write_study(&dir)
        .expect("write the study")
        .iter()
        .map(|p| std::fs::read(p).unwrap())
        .collect();
    (r, files)
}

/// Posts the phantom study and analyses it; returns (id, study_uid, analysis JSON).
pub async fn finished_study_analysis(app: &App) -> (String, String, Value) {
    let (r, files) = phantom_study();
    let ct = format!("multipart/related; type=\"application/dicom\"; boundary={BOUNDARY}");
    for chunk in files.chunks(200) {
        let res = app
            .send(
                reqwest::Method::POST,
                "/dicomweb/studies",
                &[],
                "",
                Some((&ct, related_body(chunk))),
                None,
            )
            .await;
        assert_eq!(res.status, 200, "{}", res.text);
    }
    let study = r.study().study_uid();
    let body = serde_json::json!({"seed_mm": r.seed_mm(), "segment": {"length_cm": 3.5}});
    let res = app
        .send(
            reqwest::Method::POST,
            "/v1/studies/{study_uid}/analyses",
            &[&study],
            "",
            Some(("application/json", serde_json::to_vec(&body).unwrap())),
            None,
        )
        .await;
    assert_eq!(res.status, 202, "{}", res.text);
    let id = res.json()["id"].as_str().unwrap().to_owned();
    let a = app.wait_done(&id, Duration::from_secs(180)).await;
    assert_eq!(a["status"], "succeeded", "{}", a["error"]);
    (id, study, a)
}
