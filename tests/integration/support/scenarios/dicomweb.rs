//! The DICOMweb scenarios on a store of choice: QIDO-RS searches, WADO-RS
//! retrieval and corrections. `dicomweb.rs` runs them on SQLite,
//! `cluster.rs` on PostgreSQL.

use crate::support::app::{App, Response, temp_dir};
use crate::support::dicomweb::{get, stow};
use crate::support::fixtures::{retag, two_studies};
use crate::support::openapi;
use ctaflow::phantom::writer::StudySpec;
use dicom_core::VR;
use dicom_dictionary_std::tags;
use serde_json::Value;

/// QIDO-RS on the store in `db` (PostgreSQL) or SQLite.
pub async fn qido_searches_on(db: Option<&str>) {
    let app = App::start_on(db, &temp_dir("qido"), &["--workers", "0"]);
    let (a, pa, b, pb) = two_studies("qido");
    let all: Vec<Vec<u8>> = pa
        .iter()
        .chain(&pb)
        .map(|p| std::fs::read(p).unwrap())
        .collect();
    let parts: Vec<(Option<&str>, &[u8])> = all
        .iter()
        .map(|f| (Some("application/dicom"), f.as_slice()))
        .collect();
    assert_eq!(stow(&app, "qido-b", &parts).await.status, 200);
    studies_level(&app, &a, &b).await;
    series_level(&app, &a, &b).await;
    instance_level(&app, &a, &b).await;
    assert!(
        !app.logs()
            .iter()
            .any(|l| l.contains("Doe^Jane") || l.contains("Roe^Richard") || l.contains("PID-A")),
        "patient data in the log"
    );
}

/// QIDO-RS at the study level: every required attribute, the matching
/// rules, paging, includefield, and what is refused.
async fn studies_level(app: &App, a: &StudySpec, b: &StudySpec) {
    let (ua, ub) = (a.study_uid(), b.study_uid());
    let studies = |q: &str| {
        let q = q.to_owned();
        async move {
            get(
                app,
                "/dicomweb/studies",
                &format!("/dicomweb/studies{q}"),
                None,
            )
            .await
        }
    };
    let st = "0020000D";
    // Every required study attribute, patient ones included.
    let r = studies("").await;
    assert_eq!(r.status, 200);
    assert_eq!(r.content_type(), "application/dicom+json");
    assert_eq!(
        uids(&r, st),
        vec![ub.clone(), ua.clone()],
        "newest study date first"
    );
    let sa = &r.json()[1];
    for tag in [
        "00080020", "00080030", "00080050", "00080056", "00080061", "00080090", "00081190",
        "00100010", "00100020", "00100030", "00100040", "0020000D", "00200010", "00201206",
        "00201208",
    ] {
        assert!(sa.get(tag).is_some(), "study attribute {tag} missing: {sa}");
    }
    assert_eq!(sa["00100010"]["Value"][0]["Alphabetic"], "Doe^Jane");
    assert_eq!(sa["00201206"]["Value"][0], 3);
    assert_eq!(sa["00201208"]["Value"][0], 6);
    assert_eq!(sa["00080061"]["Value"], serde_json::json!(["CT"]));
    assert_eq!(
        sa["00081190"]["Value"][0],
        format!("{}/dicomweb/studies/{ua}", app.base)
    );
    assert!(
        sa.get("00081030").is_some(),
        "StudyDescription is returned when present"
    );

    for (q, expect) in [
        ("?PatientID=PID-A", vec![ua.clone()]),
        ("?00100020=PID-B", vec![ub.clone()]),
        ("?PatientName=Doe*", vec![ua.clone()]),
        ("?PatientName=doe*", vec![]),
        ("?PatientName=jane&fuzzymatching=true", vec![ua.clone()]),
        ("?PatientName=R?e^Richard", vec![ub.clone()]),
        ("?StudyDate=20240101-20241231", vec![ua.clone()]),
        ("?StudyDate=20250101-", vec![ub.clone()]),
        ("?StudyDate=-20240115", vec![ua.clone()]),
        ("?StudyTime=0700-0900", vec![ub.clone()]),
        ("?AccessionNumber=ACC-2", vec![ub.clone()]),
        ("?ModalitiesInStudy=MR", vec![ub.clone()]),
        ("?ModalitiesInStudy=CT,MR", vec![ub.clone(), ua.clone()]),
        (
            &format!("?StudyInstanceUID={ua},{ub}"),
            vec![ub.clone(), ua.clone()],
        ),
        ("?PatientID=PID-A&AccessionNumber=ACC-2", vec![]),
        ("?limit=1&offset=1", vec![ua.clone()]),
        ("?PatientID=", vec![ub.clone(), ua.clone()]),
    ] {
        assert_eq!(uids(&studies(q).await, st), expect, "{q}");
    }
    let r = studies("?limit=1").await;
    assert!(r.headers["warning"].to_str().unwrap().contains("offset=1"));
    let r = studies(&format!(
        "?StudyInstanceUID={ua}&includefield=PatientAge,00081030"
    ))
    .await;
    assert_eq!(r.json()[0]["00081030"]["Value"][0], "CTA 4D");
    // Refused, never ignored.
    for (q, needle) in [
        ("?limit=0", "1 to 1000"),
        ("?limit=5000", "1 to 1000"),
        (
            "?PatientWeight=70",
            "PatientWeight (00101030) is not supported",
        ),
        ("?Modality=CT", "ModalitiesInStudy"),
        ("?StudyDate=yesterday", "YYYYMMDD"),
    ] {
        let r = studies(q).await;
        assert_eq!(r.status, 400, "{q}");
        assert!(r.detail().contains(needle), "{q}: {}", r.text);
    }
    let r = get(
        app,
        "/dicomweb/studies",
        "/dicomweb/studies",
        Some("application/dicom+xml"),
    )
    .await;
    assert_eq!(r.status, 406);
}

/// QIDO-RS at the series level, in a study and across studies.
async fn series_level(app: &App, a: &StudySpec, b: &StudySpec) {
    let ua = a.study_uid();
    // Series level, in a study and across studies.
    let r = get(
        app,
        "/dicomweb/studies/{study_uid}/series",
        &format!("/dicomweb/studies/{ua}/series"),
        None,
    )
    .await;
    assert_eq!(
        uids(&r, "0020000E"),
        (0..3).map(|p| a.series_uid(p)).collect::<Vec<_>>()
    );
    let s0 = &r.json()[0];
    for tag in [
        "00080060", "0008103E", "00081190", "0020000E", "00200011", "00201209",
    ] {
        assert!(
            s0.get(tag).is_some(),
            "series attribute {tag} missing: {s0}"
        );
    }
    assert_eq!(s0["00201209"]["Value"][0], 2);
    let series = |q: &str| {
        let q = q.to_owned();
        async move {
            get(
                app,
                "/dicomweb/series",
                &format!("/dicomweb/series{q}"),
                None,
            )
            .await
        }
    };
    assert_eq!(
        uids(&series("?Modality=MR").await, "0020000E"),
        vec![b.series_uid(0)]
    );
    assert_eq!(
        uids(&series("?SeriesNumber=2&PatientID=PID-A").await, "0020000E"),
        vec![a.series_uid(1)]
    );
    let r = series("?Modality=MR").await;
    assert_eq!(
        r.json()[0]["00100020"]["Value"][0],
        "PID-B",
        "study attributes across studies"
    );
    assert_eq!(series("?SOPInstanceUID=1.2").await.status, 400);
}

/// QIDO-RS at the instance level: in a series, in a study, anywhere.
async fn instance_level(app: &App, a: &StudySpec, b: &StudySpec) {
    let ua = a.study_uid();
    // Instance level: in a series, in a study, anywhere.
    let r = get(
        app,
        "/dicomweb/studies/{study_uid}/series/{series_uid}/instances",
        &format!(
            "/dicomweb/studies/{ua}/series/{}/instances",
            a.series_uid(2)
        ),
        None,
    )
    .await;
    assert_eq!(
        uids(&r, "00080018"),
        vec![a.instance_uid(2, 0), a.instance_uid(2, 1)]
    );
    let i0 = &r.json()[0];
    for tag in [
        "00080016", "00080018", "00080056", "00081190", "00200013", "00280010", "00280011",
        "00280100",
    ] {
        assert!(
            i0.get(tag).is_some(),
            "instance attribute {tag} missing: {i0}"
        );
    }
    assert_eq!(i0["00280010"]["Value"][0], 8);
    let r = get(
        app,
        "/dicomweb/studies/{study_uid}/instances",
        &format!("/dicomweb/studies/{ua}/instances?InstanceNumber=2&SeriesNumber=3"),
        None,
    )
    .await;
    assert_eq!(uids(&r, "00080018"), vec![a.instance_uid(2, 1)]);
    let r = get(
        app,
        "/dicomweb/instances",
        &format!(
            "/dicomweb/instances?SOPInstanceUID={}&includefield=all",
            b.instance_uid(0, 1)
        ),
        None,
    )
    .await;
    let one = &r.json()[0];
    assert_eq!(one["00100010"]["Value"][0]["Alphabetic"], "Roe^Richard");
    assert!(
        one.get("00200032").is_some(),
        "includefield=all: the whole header"
    );
    assert!(one.get("7FE00010").is_none(), "no bulk data");
    let r = get(
        app,
        "/dicomweb/instances",
        "/dicomweb/instances?SOPClassUID=1.2.840.10008.5.1.4.1.1.2&limit=3",
        None,
    )
    .await;
    assert_eq!(r.json().as_array().unwrap().len(), 3);
    let r = get(
        app,
        "/dicomweb/instances",
        "/dicomweb/instances?PatientID=nobody",
        None,
    )
    .await;
    assert_eq!(r.status, 204);
}

/// WADO-RS on the store in `db` (PostgreSQL) or SQLite.
pub async fn wado_retrieves_on(db: Option<&str>) {
    let args = ["--workers", "0", "--api-tokens", "wado-token"];
    let app = App::start_on(db, &temp_dir("wado"), &args);
    let (a, pa, _, _) = two_studies("wado");
    let files: Vec<Vec<u8>> = pa.iter().map(|p| std::fs::read(p).unwrap()).collect();
    let parts: Vec<(Option<&str>, &[u8])> = files
        .iter()
        .map(|f| (Some("application/dicom"), f.as_slice()))
        .collect();
    let r = stow(&app, "wado-b", &parts).await;
    assert_eq!(r.status, 200, "{}", r.text);
    let study_url = r.json()["00081190"]["Value"][0]
        .as_str()
        .unwrap()
        .to_owned();
    let study_path = study_url.strip_prefix(&app.base).unwrap().to_owned();
    let dicom = "multipart/related; type=\"application/dicom\"";

    // The study: every instance, byte for byte, as stored.
    let (status, h, body) = get_bytes(
        &app,
        "/dicomweb/studies/{study_uid}",
        &study_path,
        &format!("{dicom}; transfer-syntax=*"),
    )
    .await;
    assert_eq!(status, 200);
    let got = parts_of(&h, &body);
    assert_eq!(got.len(), files.len());
    let mut sent = files.clone();
    let mut received: Vec<Vec<u8>> = got.iter().map(|(_, b)| b.clone()).collect();
    sent.sort();
    received.sort();
    assert!(
        sent == received,
        "retrieved instances differ from those stored"
    );
    assert!(
        got[0].0.contains("transfer-syntax=1.2.840.10008.1.2.1"),
        "{}",
        got[0].0
    );
    // A series, an instance (no Accept: the default).
    let series_path = format!("{study_path}/series/{}", a.series_uid(1));
    let (status, h, body) = get_bytes(
        &app,
        "/dicomweb/studies/{study_uid}/series/{series_uid}",
        &series_path,
        "*/*",
    )
    .await;
    assert_eq!(status, 200);
    assert_eq!(parts_of(&h, &body).len(), 2);
    let inst_path = format!("{series_path}/instances/{}", a.instance_uid(1, 1));
    let (status, h, body) = get_bytes(
        &app,
        "/dicomweb/studies/{study_uid}/series/{series_uid}/instances/{sop_instance_uid}",
        &inst_path,
        dicom,
    )
    .await;
    assert_eq!(status, 200);
    let one = parts_of(&h, &body);
    assert_eq!(one.len(), 1);
    assert!(one[0].1 == files[3], "instance (phase 1, slice 1) differs");

    // What it cannot produce: 406 with the reason.
    for (accept, needle) in [
        (
            format!("{dicom}; transfer-syntax=1.2.840.10008.1.2.4.50"),
            "stored in (1.2.840.10008.1.2.1); transcoding to 1.2.840.10008.1.2.4.50 is not supported",
        ),
        ("application/zip".to_owned(), "not application/zip"),
        (
            "multipart/related; type=\"application/octet-stream\"".to_owned(),
            "not multipart/related; type=application/octet-stream",
        ),
    ] {
        let (status, _, body) =
            get_bytes(&app, "/dicomweb/studies/{study_uid}", &study_path, &accept).await;
        assert_eq!(status, 406, "{accept}");
        let text = String::from_utf8_lossy(&body);
        assert!(text.contains(needle), "{accept}: {text}");
    }
    let (status, _, _) = get_bytes(
        &app,
        "/dicomweb/studies/{study_uid}",
        "/dicomweb/studies/1.2.3",
        dicom,
    )
    .await;
    assert_eq!(status, 404);

    // Metadata: the headers as DICOM JSON, without pixel data.
    let r = get(
        &app,
        "/dicomweb/studies/{study_uid}/metadata",
        &format!("{study_path}/metadata"),
        None,
    )
    .await;
    assert_eq!(r.status, 200, "{}", r.text);
    let m = r.json();
    assert_eq!(m.as_array().unwrap().len(), 6);
    for i in m.as_array().unwrap() {
        assert!(i.get("7FE00010").is_none());
        assert_eq!(i["00280010"]["Value"][0], 8);
        assert_eq!(i["00100010"]["Value"][0]["Alphabetic"], "Doe^Jane");
    }
    let r = get(
        &app,
        "/dicomweb/studies/{study_uid}/series/{series_uid}/instances/{sop_instance_uid}/metadata",
        &format!("{inst_path}/metadata"),
        None,
    )
    .await;
    assert_eq!(r.json()[0]["00080018"]["Value"][0], a.instance_uid(1, 1));
    let r = get(
        &app,
        "/dicomweb/studies/{study_uid}/series/{series_uid}/metadata",
        &format!("{series_path}/metadata"),
        Some("application/dicom+xml"),
    )
    .await;
    assert_eq!(r.status, 406);

    // Two Authorization headers: refused, not "the first wins".
    let res = app
        .client
        .get(format!("{}/dicomweb/studies", app.base))
        .header("authorization", "Bearer wado-token")
        .header("authorization", "Bearer other")
        .send()
        .await
        .unwrap();
    let r = Response {
        status: res.status().as_u16(),
        headers: res.headers().clone(),
        text: res.text().await.unwrap(),
    };
    openapi::check_response("GET", "/dicomweb/studies", &r);
    assert_eq!(r.status, 400, "{}", r.text);
    assert!(r.detail().contains("more than one Authorization header"));
}

/// Corrections on the store in `db` (PostgreSQL) or SQLite.
pub async fn corrections_on(db: Option<&str>) {
    let data = temp_dir("corrections");
    let app = App::start_on(db, &data, &["--workers", "1", "--overwrite-instances"]);
    let (a, pa, _, _) = two_studies("corrections");
    let files: Vec<Vec<u8>> = pa.iter().map(|p| std::fs::read(p).unwrap()).collect();
    let parts: Vec<(Option<&str>, &[u8])> = files
        .iter()
        .map(|f| (Some("application/dicom"), f.as_slice()))
        .collect();
    assert_eq!(stow(&app, "c1", &parts).await.status, 200);
    let r = app
        .send(
            reqwest::Method::POST,
            "/v1/studies/{study_uid}/analyses",
            &[&a.study_uid()],
            "",
            None,
            None,
        )
        .await;
    assert_eq!(r.status, 202, "{}", r.text);
    let id = r.json()["id"].as_str().unwrap().to_owned();
    // Finished (the pattern is no aorta: failed), read, and so cached.
    let done = app.wait_done(&id, std::time::Duration::from_secs(60)).await;
    assert_eq!(done["stale"], Value::Null);
    let before = app.get("/v1/analyses/{id}", &[&id]).await;

    // The same SOP Instance UID with other bytes: a correction.
    retag(&pa[0], &[(tags::SERIES_DESCRIPTION, VR::LO, "corrected")]);
    let corrected = std::fs::read(&pa[0]).unwrap();
    assert_ne!(corrected, files[0]);
    let r = stow(&app, "c2", &[(Some("application/dicom"), &corrected)]).await;
    assert_eq!(r.status, 200, "{}", r.text);
    let inst = format!(
        "/dicomweb/studies/{}/series/{}/instances/{}",
        a.study_uid(),
        a.series_uid(0),
        a.instance_uid(0, 0)
    );
    let (status, h, body) = get_bytes(
        &app,
        "/dicomweb/studies/{study_uid}/series/{series_uid}/instances/{sop_instance_uid}",
        &inst,
        "*/*",
    )
    .await;
    assert_eq!(status, 200);
    assert!(
        parts_of(&h, &body)[0].1 == corrected,
        "the corrected instance is served"
    );
    // The mark changes the analysis's version: never the cached answer.
    let after = app.get("/v1/analyses/{id}", &[&id]).await;
    assert_ne!(after.headers["etag"], before.headers["etag"]);
    let stale = &after.json()["stale"];
    assert!(
        stale["reason"]
            .as_str()
            .unwrap()
            .contains(&a.instance_uid(0, 0)),
        "{stale}"
    );
    // The replaced file is kept under the data dir, not among the instances.
    let kept: Vec<Vec<u8>> = std::fs::read_dir(data.join("replaced"))
        .unwrap()
        .map(|e| std::fs::read(e.unwrap().path()).unwrap())
        .collect();
    assert!(
        kept.len() == 1 && kept[0] == files[0],
        "the replaced file is kept"
    );
    let s = app
        .get("/v1/studies/{study_uid}", &[&a.study_uid()])
        .await
        .json();
    assert_eq!(s["instances"], 6);
}

fn uids(r: &Response, tag: &str) -> Vec<String> {
    if r.status == 204 {
        return Vec::new();
    }
    r.json()
        .as_array()
        .unwrap()
        .iter()
        .map(|i| i[tag]["Value"][0].as_str().unwrap_or_default().to_owned())
        .collect()
}

/// The parts of a multipart/related response, split at its boundary.
pub fn parts_of(r: &reqwest::header::HeaderMap, body: &[u8]) -> Vec<(String, Vec<u8>)> {
    let ct = r["content-type"].to_str().unwrap();
    assert!(
        ct.starts_with("multipart/related; type=\"application/dicom\""),
        "{ct}"
    );
    let boundary = ct.split("boundary=").nth(1).unwrap().trim_matches('"');
    let delim = format!("\r\n--{boundary}");
    let mut text = b"\r\n".to_vec();
    text.extend_from_slice(body);
    let mut out = Vec::new();
    let find = |hay: &[u8], from: usize| {
        hay[from..]
            .windows(delim.len())
            .position(|w| w == delim.as_bytes())
            .map(|i| i + from)
    };
    let mut at = find(&text, 0).expect("first boundary");
    loop {
        let start = at + delim.len();
        if text[start..].starts_with(b"--") {
            return out;
        }
        let next = find(&text, start).expect("closing boundary");
        let part = &text[start + 2..next];
        let split = part.windows(4).position(|w| w == b"\r\n\r\n").unwrap();
        out.push((
            String::from_utf8_lossy(&part[..split]).into_owned(),
            part[split + 4..].to_vec(),
        ));
        at = next;
    }
}

async fn get_bytes(
    app: &App,
    template: &str,
    path: &str,
    accept: &str,
) -> (u16, reqwest::header::HeaderMap, Vec<u8>) {
    let mut req = app
        .client
        .get(format!("{}{path}", app.base))
        .header("accept", accept);
    if let Some(t) = &app.token {
        req = req.bearer_auth(t);
    }
    let res = req.send().await.unwrap();
    let status = res.status().as_u16();
    let headers = res.headers().clone();
    let body = res.bytes().await.unwrap().to_vec();
    if status >= 400 {
        let r = Response {
            status,
            headers: headers.clone(),
            text: String::from_utf8_lossy(&body).into_owned(),
        };
        openapi::check_response("GET", template, &r);
    }
    (status, headers, body)
}
