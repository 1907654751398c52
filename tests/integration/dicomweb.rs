//! DICOMweb against the real server: STOW-RS framing (long boundaries,
//! untyped parts, errors that say what is wrong), QIDO-RS at the three
//! levels, WADO-RS retrieve (byte for byte) and metadata, 406s, and the
//! small rules (one Authorization header, limit range).

use dicom_core::VR;
use dicom_dictionary_std::tags;
use serde_json::Value;

use ctaflow::phantom::writer::StudySpec;

use crate::support::app::{App, temp_dir};
use crate::support::dicomweb::{related, request, stow};
use crate::support::fixtures::write_pattern;
use crate::support::fixtures::{retag, two_studies};
use crate::support::scenarios;

fn failed_items(v: &Value) -> Vec<Value> {
    v["00081198"]["Value"]
        .as_array()
        .cloned()
        .unwrap_or_default()
}

#[tokio::test]
async fn stow_takes_long_boundaries_and_untyped_dicom_and_names_what_is_wrong() {
    let app = App::start(&["--workers", "0"]);
    let (spec, paths, _, _) = two_studies("stow-framing");
    let files: Vec<Vec<u8>> = paths.iter().map(|p| std::fs::read(p).unwrap()).collect();
    // Orthanc's 73-character boundary, and one of 200.
    for (len, i) in [(73usize, 0usize), (200, 1)] {
        let boundary: String = "OrthancBoundary-"
            .chars()
            .chain(std::iter::repeat('x'))
            .take(len)
            .collect();
        let r = stow(&app, &boundary, &[(Some("application/dicom"), &files[i])]).await;
        assert_eq!(r.status, 200, "boundary of {len}: {}", r.text);
    }
    let r = stow(
        &app,
        &"y".repeat(300),
        &[(Some("application/dicom"), &files[0])],
    )
    .await;
    assert_eq!(r.status, 400);
    assert!(r.detail().contains("300 characters"), "{}", r.text);

    // DICOM declared as octet-stream, or without a type: stored; a
    // non-DICOM octet-stream part and a JPEG part: refused, saying why.
    let r = stow(
        &app,
        "b1",
        &[
            (Some("application/octet-stream"), &files[2]),
            (None, &files[3]),
            (Some("application/octet-stream"), b"plain text, not DICOM"),
            (Some("image/jpeg"), b"\xff\xd8\xff"),
        ],
    )
    .await;
    assert_eq!(r.status, 202, "{}", r.text);
    let v = r.json();
    assert_eq!(v["00081199"]["Value"].as_array().unwrap().len(), 2);
    let failed = failed_items(&v);
    assert_eq!(failed.len(), 2);
    let reason = |i: usize| {
        failed[i]["00091001"]["Value"][0]
            .as_str()
            .unwrap()
            .to_owned()
    };
    assert_eq!(failed[0]["00081197"]["Value"][0], 0xC000);
    assert!(
        reason(0).contains("part 3 (declared application/octet-stream) is not a DICOM file"),
        "{}",
        reason(0)
    );
    assert!(reason(1).contains("part 4 is image/jpeg"), "{}", reason(1));
    assert_eq!(failed[0]["00090010"]["Value"][0], "CTAFLOW");
    let warning = r.headers["warning"].to_str().unwrap();
    assert!(warning.starts_with("299 ctaflow \"part 3"), "{warning}");
    // Retrieve URLs: the study's, and each instance's.
    let study_url = v["00081190"]["Value"][0].as_str().unwrap();
    assert_eq!(
        study_url,
        format!("{}/dicomweb/studies/{}", app.base, spec.study_uid())
    );
    let url = v["00081199"]["Value"][0]["00081190"]["Value"][0]
        .as_str()
        .unwrap();
    assert!(
        url.starts_with(&format!(
            "{study_url}/series/{}/instances/",
            spec.series_uid(1)
        )),
        "{url}"
    );

    // Broken framing: each error says what and where.
    let ct = "multipart/related; type=\"application/dicom\"; boundary=mine";
    let cases: Vec<(Vec<u8>, &str)> = vec![
        (
            related("other", &[(None, &files[0])]),
            "first line is '--other'",
        ),
        (
            {
                let mut b = related("mine", &[(None, &files[0])]);
                b.truncate(b.len() - 200);
                b
            },
            "ended inside part 1",
        ),
        (
            b"--mine\r\nContent-Type application/dicom\r\n\r\nx\r\n--mine--".to_vec(),
            "part 1: the header line",
        ),
        (Vec::new(), "the body is empty"),
    ];
    for (body, needle) in cases {
        let r = request(
            &app,
            reqwest::Method::POST,
            "/dicomweb/studies",
            "/dicomweb/studies",
            &[("content-type", ct)],
            Some(body),
        )
        .await;
        assert_eq!(r.status, 400, "{needle}: {}", r.text);
        let d = r.json()["detail"].as_str().unwrap().to_owned();
        assert!(d.contains(needle), "{needle}: {d}");
    }
    let r = request(
        &app,
        reqwest::Method::POST,
        "/dicomweb/studies",
        "/dicomweb/studies",
        &[(
            "content-type",
            "multipart/related; type=\"application/dicom\"",
        )],
        Some(Vec::new()),
    )
    .await;
    assert_eq!(r.status, 400);
    assert!(r.detail().contains("without a boundary parameter"));
    // A STOW-RS response in XML cannot be produced.
    let r = request(
        &app,
        reqwest::Method::POST,
        "/dicomweb/studies",
        "/dicomweb/studies",
        &[("content-type", ct), ("accept", "application/dicom+xml")],
        Some(related("mine", &[(None, &files[0])])),
    )
    .await;
    assert_eq!(r.status, 406);
}

#[tokio::test]
async fn qido_searches_studies_series_and_instances_with_match_keys() {
    scenarios::dicomweb::qido_searches_on(None).await;
}

#[tokio::test]
async fn wado_retrieves_stored_bytes_and_metadata_and_refuses_what_it_cannot_produce() {
    scenarios::dicomweb::wado_retrieves_on(None).await;
}

#[tokio::test]
async fn a_study_is_complete_only_when_the_counts_its_files_declare_are_met() {
    let app = App::start(&["--workers", "0", "--auto-analyze-after-seconds", "1"]);
    let spec = StudySpec::axial("declared", 8, 8, 3);
    let paths = write_pattern(&spec, &temp_dir("declared"));
    for p in &paths {
        retag(p, &[(tags::NUMBER_OF_TEMPORAL_POSITIONS, VR::IS, "10")]);
    }
    let files: Vec<Vec<u8>> = paths.iter().map(|p| std::fs::read(p).unwrap()).collect();
    let parts = |r: std::ops::Range<usize>| -> Vec<(Option<&str>, &[u8])> {
        files[r]
            .iter()
            .map(|f| (Some("application/dicom"), f.as_slice()))
            .collect()
    };
    // Five of the ten declared phases: a regular grid, but not complete.
    assert_eq!(stow(&app, "half", &parts(0..15)).await.status, 200);
    let s = app
        .get("/v1/studies/{study_uid}", &[&spec.study_uid()])
        .await
        .json();
    assert_eq!(s["complete"], false, "{s}");
    assert_eq!(
        s["completeness"],
        serde_json::json!({"state": "incomplete", "expected_instances": 30, "received": 15,
                           "source": "number_of_temporal_positions"})
    );
    let r = app
        .send(
            reqwest::Method::POST,
            "/v1/studies/{study_uid}/analyses",
            &[&spec.study_uid()],
            "",
            None,
            None,
        )
        .await;
    assert_eq!(r.status, 409);
    assert!(r.detail().contains("15 of 30 instances"), "{}", r.text);
    // Past the quiet period, the half study is not analysed.
    tokio::time::sleep(std::time::Duration::from_millis(2500)).await;
    let list = app.get("/v1/analyses", &[]).await.json();
    assert_eq!(list["items"].as_array().unwrap().len(), 0, "{list}");

    assert_eq!(stow(&app, "rest", &parts(15..30)).await.status, 200);
    let s = app
        .get("/v1/studies/{study_uid}", &[&spec.study_uid()])
        .await
        .json();
    assert_eq!(s["complete"], true, "{s}");
    assert_eq!(s["completeness"]["state"], "complete");
    // A study whose files declare nothing: analysed after the quiet period, with a warning.
    let (a, pa, _, _) = two_studies("undeclared");
    let fa: Vec<Vec<u8>> = pa.iter().map(|p| std::fs::read(p).unwrap()).collect();
    let pa: Vec<(Option<&str>, &[u8])> = fa
        .iter()
        .map(|f| (Some("application/dicom"), f.as_slice()))
        .collect();
    assert_eq!(stow(&app, "undeclared", &pa).await.status, 200);
    let s = app
        .get("/v1/studies/{study_uid}", &[&a.study_uid()])
        .await
        .json();
    assert_eq!(s["completeness"]["state"], "undeclared", "{s}");
    assert_eq!(s["complete"], true);
    let start = std::time::Instant::now();
    loop {
        let list = app.get("/v1/analyses", &[]).await.json();
        if list["items"].as_array().unwrap().len() == 2 {
            break;
        }
        assert!(
            start.elapsed().as_secs() < 20,
            "not analysed automatically: {list}"
        );
        tokio::time::sleep(std::time::Duration::from_millis(200)).await;
    }
    assert!(
        app.logs().iter().any(|l| l.contains("declare no count")),
        "no warning for the undeclared study"
    );
}

#[tokio::test]
async fn with_overwrite_a_corrected_instance_replaces_the_stored_one_and_stales_its_analyses() {
    scenarios::dicomweb::corrections_on(None).await;
}

/// Retrieve URLs come from `--public-url`, or from this listener's scheme
/// and the Host header: a client's X-Forwarded-Proto or -Host sets nothing.
#[tokio::test]
async fn retrieve_urls_come_from_the_public_url_not_from_forwarded_headers() {
    let (spec, files) = crate::support::fixtures::pattern_study("public-url");
    let file = std::fs::read(&files[0]).unwrap();
    let ct = "multipart/related; type=\"application/dicom\"; boundary=\"pu\"";
    let forged = [
        ("content-type", ct),
        ("x-forwarded-proto", "https"),
        ("x-forwarded-host", "evil.example"),
    ];
    let body = crate::support::dicomweb::related("pu", &[(Some("application/dicom"), &file)]);
    let study_url = |r: &crate::support::app::Response| {
        r.json()["00081190"]["Value"][0]
            .as_str()
            .unwrap()
            .to_owned()
    };
    let plain = App::start(&["--workers", "0"]);
    let r = crate::support::dicomweb::request(
        &plain,
        reqwest::Method::POST,
        "/dicomweb/studies",
        "/dicomweb/studies",
        &forged,
        Some(body.clone()),
    )
    .await;
    assert_eq!(r.status, 200, "{}", r.text);
    assert_eq!(
        study_url(&r),
        format!("{}/dicomweb/studies/{}", plain.base, spec.study_uid())
    );
    let public = App::start(&[
        "--workers",
        "0",
        "--public-url",
        "https://ctaflow.hospital.lan/",
    ]);
    let r = crate::support::dicomweb::request(
        &public,
        reqwest::Method::POST,
        "/dicomweb/studies",
        "/dicomweb/studies",
        &forged,
        Some(body),
    )
    .await;
    assert_eq!(r.status, 200, "{}", r.text);
    assert_eq!(
        study_url(&r),
        format!(
            "https://ctaflow.hospital.lan/dicomweb/studies/{}",
            spec.study_uid()
        )
    );
}
