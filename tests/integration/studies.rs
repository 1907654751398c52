//! DICOM ingestion end to end: STOW-RS, zip and form uploads to the real
//! server, then the stored files assembled and compared voxel for voxel with
//! what was written.

use std::io::Write;
use std::path::{Path, PathBuf};

use reqwest::Method;
use serde_json::Value;

use ctaflow::imaging::{StudyLayout, Volume4D};
use ctaflow::phantom::writer::StudySpec;
use ctaflow::service::storage::Archive;
use ctaflow::service::storage::Store;

use crate::support::app::{App, Response, temp_dir};
use crate::support::fixtures::read;
use crate::support::fixtures::{pattern, pattern_study};
use crate::support::studies::{
    BOUNDARY, assert_arriving_once_all_are_stored, related_body, stow, stow_to,
    wait_for_automatic_analysis,
};

fn zip_of(entries: &[(&str, Vec<u8>)], deflate: bool) -> Vec<u8> {
    let mut w = zip::ZipWriter::new(std::io::Cursor::new(Vec::new()));
    let method = if deflate {
        zip::CompressionMethod::Deflated
    } else {
        zip::CompressionMethod::Stored
    };
    let options = zip::write::SimpleFileOptions::default().compression_method(method);
    for (name, bytes) in entries {
        if name.ends_with('/') {
            w.add_directory(*name, options).unwrap();
        } else {
            w.start_file(*name, options).unwrap();
            w.write_all(bytes).unwrap();
        }
    }
    w.finish().unwrap().into_inner()
}

async fn post_study(app: &App, ct: &str, body: Vec<u8>) -> Response {
    app.send(
        Method::POST,
        "/v1/studies",
        &[],
        "",
        Some((ct, body)),
        app.token.as_deref(),
    )
    .await
}

/// Opens the stopped server's data dir and assembles the study from the
/// files it stored.
async fn assemble_stored(data_dir: &Path, study_uid: &str) -> Volume4D {
    let store = Store::open(data_dir).await.unwrap();
    let archive = Archive::open(&store, data_dir).unwrap();
    let instances = archive.study_instances(study_uid).await.unwrap();
    for (_, path) in &instances {
        assert!(
            path.starts_with(data_dir.join("instances")),
            "{}",
            path.display()
        );
    }
    let metas: Vec<_> = instances.iter().map(|(m, _)| m.clone()).collect();
    let files: std::collections::HashMap<String, PathBuf> = instances
        .into_iter()
        .map(|(m, p)| (m.sop_instance_uid, p))
        .collect();
    let layout = StudyLayout::from_instances(&metas);
    let vol = Volume4D::load(&layout, &|uid| files.get(uid).cloned()).unwrap();
    store.close().await;
    vol
}

fn assert_pattern(spec: &StudySpec, vol: &Volume4D) {
    assert_eq!(vol.phases_percent, spec.phases_percent);
    assert_eq!(vol.slices, spec.slices);
    for s in 0..spec.slices {
        for (a, b) in vol.slice_positions_mm[s]
            .iter()
            .zip(spec.slice_position_mm(s))
        {
            assert!((a - b).abs() < 1e-5);
        }
    }
    for p in 0..vol.phases_percent.len() {
        for s in 0..vol.slices {
            for r in 0..vol.rows {
                for c in 0..vol.columns {
                    assert_eq!(vol.voxel(p, s, r, c), pattern(p, s, r, c));
                }
            }
        }
    }
}

fn failed_reasons(v: &Value) -> Vec<u64> {
    v["00081198"]["Value"]
        .as_array()
        .map(|a| {
            a.iter()
                .map(|i| i["00081197"]["Value"][0].as_u64().unwrap())
                .collect()
        })
        .unwrap_or_default()
}

/// A small pattern study and its files' bytes.
fn study_files(seed: &str) -> (StudySpec, Vec<Vec<u8>>) {
    let (spec, paths) = pattern_study(seed);
    (spec, read(&paths))
}

fn referenced(v: &Value) -> usize {
    v["00081199"]["Value"].as_array().map_or(0, Vec::len)
}

#[tokio::test]
async fn stow_rs_over_two_requests_stores_indexes_and_assembles_voxel_for_voxel() {
    let data = temp_dir("stow");
    let mut app = App::start_in(&data, &["--workers", "0"]);
    let (spec, files) = study_files("stow");
    let (a, b) = files.split_at(23);
    let r = stow(&app, a).await;
    assert_eq!(r.status, 200, "{}", r.text);
    assert_eq!(r.content_type(), "application/dicom+json");
    assert_eq!(referenced(&r.json()), 23);
    // The study is incomplete after the first request, and says why.
    let s = app
        .get("/v1/studies/{study_uid}", &[&spec.study_uid()])
        .await;
    assert_eq!(s.status, 200);
    assert_eq!(s.json()["complete"], false);
    let r = stow_to(
        &app,
        "/dicomweb/studies/{study_uid}",
        &[&spec.study_uid()],
        b,
    )
    .await;
    assert_eq!(r.status, 200, "{}", r.text);

    let s = app
        .get("/v1/studies/{study_uid}", &[&spec.study_uid()])
        .await
        .json();
    assert_eq!(s["complete"], true, "{s}");
    assert_eq!(s["instances"], 50);
    assert_eq!(s["series"], 10);
    assert_eq!(s["phase_source"], "nominal_percentage");
    assert_eq!(s["phases"].as_array().unwrap().len(), 10);
    assert_eq!(s["phases"][3]["percent"], 30.0);
    assert_eq!(s["slices_per_phase"], 5);
    assert_eq!(s["pixel_spacing_mm"], serde_json::json!([0.8, 0.6]));
    assert!((s["slice_spacing_mm"].as_f64().unwrap() - 1.25).abs() < 1e-5);
    assert_eq!(s["heart_rate_bpm"], 60.0);
    assert_eq!(s["problems"], serde_json::json!([]));
    assert!(
        !s.to_string().contains("Phantom"),
        "no patient data in the summary"
    );

    // Analysed (no workers here, so it stays queued): the same request
    // again returns that one; a different one or, asked for, the same one
    // again are new analyses.
    let uid = spec.study_uid();
    let analyze = |query: &'static str, body: &'static [u8]| {
        let (app, uid) = (&app, uid.clone());
        async move {
            app.send(
                Method::POST,
                "/v1/studies/{study_uid}/analyses",
                &[&uid],
                query,
                Some(("application/json", body.to_vec())),
                None,
            )
            .await
        }
    };
    let first = analyze("", b"").await;
    assert_eq!(first.status, 202, "{}", first.text);
    let id = first.json()["id"].as_str().unwrap().to_owned();
    let again = analyze("", b"{}").await;
    assert_eq!(again.status, 200, "{}", again.text);
    assert_eq!(again.json()["id"], id.as_str());
    assert_eq!(again.headers["location"], format!("/v1/analyses/{id}"));
    let other = analyze("", br#"{"segment": {"length_cm": 8}}"#).await;
    assert_eq!(other.status, 202, "{}", other.text);
    assert_ne!(other.json()["id"], id.as_str());
    let forced = analyze("?allow_duplicate=true", b"").await;
    assert_eq!(forced.status, 202, "{}", forced.text);
    assert_ne!(forced.json()["id"], id.as_str());

    let list = app.get("/v1/studies", &[]).await.json();
    assert_eq!(list["items"][0]["study_uid"], spec.study_uid());
    let q = app.get("/dicomweb/studies", &[]).await;
    assert_eq!(q.status, 200);
    assert_eq!(q.json()[0]["0020000D"]["Value"][0], spec.study_uid());
    assert_eq!(q.json()[0]["00201208"]["Value"][0], 50);
    let none = app
        .send(
            Method::GET,
            "/dicomweb/studies",
            &[],
            "?StudyInstanceUID=1.2.3",
            None,
            None,
        )
        .await;
    assert_eq!(none.status, 204);
    assert!(
        !app.logs()
            .iter()
            .any(|l| l.contains("Phantom") || l.contains("CTAFLOW-PHANTOM")),
        "patient data in the log"
    );
    app.terminate();
    let vol = assemble_stored(&data, &spec.study_uid()).await;
    assert_pattern(&spec, &vol);
}

#[tokio::test]
async fn zip_and_form_uploads_report_every_file_and_keep_the_good_ones() {
    let data = temp_dir("zip");
    let mut app = App::start_in(&data, &[]);
    let (spec, files) = study_files("zip");
    zip_upload(&app, &files).await;
    incomplete_study_analyses(&app, &spec.study_uid()).await;
    form_upload(&app, &files).await;
    unusable_uploads(&app).await;
    app.terminate();
    let vol = assemble_stored(&data, &spec.study_uid()).await;
    assert_pattern(&spec, &vol);
    // Files are named by content hash, under the data dir only.
    assert!(!data.join("etc").exists());
}

/// A zip of 41 instances, one named to climb out of the data dir, beside
/// a folder, a DICOMDIR, a text file and a cut instance: a report for
/// every entry.
async fn zip_upload(app: &App, files: &[Vec<u8>]) {
    let good = &files[0];
    // The name of a zip entry must never become a path on disk.
    let mut entries: Vec<(String, Vec<u8>)> = vec![
        ("study/".into(), Vec::new()),
        ("study/DICOMDIR".into(), b"index".to_vec()),
        ("study/notes.txt".into(), b"not an image".to_vec()),
        ("study/cut.dcm".into(), good[..good.len() - 500].to_vec()),
        ("../../etc/evil.dcm".into(), files[1].clone()),
    ];
    for (i, f) in files.iter().enumerate().skip(2).take(40) {
        entries.push((format!("study/IM{i:04}"), f.clone()));
    }
    let refs: Vec<(&str, Vec<u8>)> = entries
        .iter()
        .map(|(n, b)| (n.as_str(), b.clone()))
        .collect();
    let r = post_study(app, "application/zip", zip_of(&refs, true)).await;
    assert_eq!(r.status, 200, "{}", r.text);
    let v = r.json();
    assert_eq!(v["stored"], 41, "{v}");
    assert_eq!(v["refused"], 2);
    assert_eq!(v["skipped"], 2);
    let by_name = |n: &str| {
        v["files"]
            .as_array()
            .unwrap()
            .iter()
            .find(|f| f["name"] == n)
            .cloned()
            .unwrap_or_else(|| panic!("no report for {n}"))
    };
    assert!(
        by_name("study/notes.txt")["reason"]
            .as_str()
            .unwrap()
            .contains("not a DICOM file")
    );
    assert!(
        by_name("study/cut.dcm")["reason"]
            .as_str()
            .unwrap()
            .contains("truncated")
    );
    assert_eq!(by_name("study/DICOMDIR")["status"], "skipped");
    assert_eq!(by_name("../../etc/evil.dcm")["status"], "stored");
    assert_eq!(v["studies"][0]["complete"], false);
}

/// An incomplete study cannot be analysed yet; bad requests are named.
async fn incomplete_study_analyses(app: &App, uid: &str) {
    let analyze = |body: Option<(&'static str, Vec<u8>)>, study: String| async move {
        app.send(
            Method::POST,
            "/v1/studies/{study_uid}/analyses",
            &[&study],
            "",
            body,
            app.token.as_deref(),
        )
        .await
    };
    let r = analyze(None, uid.to_owned()).await;
    assert_eq!(r.status, 409, "{}", r.text);
    assert!(r.detail().contains("not a complete"));
    let r = analyze(None, "1.2.3.4.5".into()).await;
    assert_eq!(r.status, 404);
    let r = analyze(
        Some(("application/json", br#"{"seed_mm": [1, 2]}"#.to_vec())),
        uid.to_owned(),
    )
    .await;
    assert_eq!(r.status, 422, "{}", r.text);
    assert_eq!(r.json()["field"], "seed_mm");
    let r = analyze(
        Some((
            "application/json",
            br#"{"segment": {"length_cm": 0.1}}"#.to_vec(),
        )),
        uid.to_owned(),
    )
    .await;
    assert_eq!(r.status, 422);
    assert_eq!(r.json()["field"], "segment.length_cm");
    let r = analyze(
        Some(("application/json", br#"{"sede_mm": [1, 2, 3]}"#.to_vec())),
        uid.to_owned(),
    )
    .await;
    assert_eq!(r.status, 422);
    let r = analyze(Some(("text/plain", b"x".to_vec())), uid.to_owned()).await;
    assert_eq!(r.status, 415);
}

/// The rest as multipart/form-data: the remaining files, one inside a zip.
async fn form_upload(app: &App, files: &[Vec<u8>]) {
    let mut form = Vec::new();
    let b = "form-boundary-91";
    // A part: (disposition after form-data;, content type or none, bytes).
    let mut add = |disposition: &str, ct: Option<&str>, bytes: &[u8]| {
        write!(
            form,
            "--{b}\r\nContent-Disposition: form-data; {disposition}\r\n"
        )
        .unwrap();
        if let Some(ct) = ct {
            write!(form, "Content-Type: {ct}\r\n").unwrap();
        }
        form.extend_from_slice(b"\r\n");
        form.extend_from_slice(bytes);
        form.extend_from_slice(b"\r\n");
    };
    let file = |name: &str| format!("name=\"file\"; filename=\"{name}\"");
    add(&file("first.dcm"), Some("application/dicom"), &files[0]);
    for (i, f) in files.iter().enumerate().skip(42).take(6) {
        add(
            &file(&format!("f{i}.dcm")),
            Some("application/octet-stream"),
            f,
        );
    }
    // A DICOM part without a file name counts; a text field does not.
    add("name=\"instance\"", Some("application/dicom"), &files[48]);
    add("name=\"comment\"", None, b"hello");
    add(
        &file("last.zip"),
        Some("application/zip"),
        &zip_of(&[("IM", files[49].clone())], false),
    );
    // Already stored: a duplicate, accepted.
    add(&file("again.dcm"), Some("application/dicom"), &files[5]);
    write!(form, "--{b}--\r\n").unwrap();
    let r = post_study(app, &format!("multipart/form-data; boundary={b}"), form).await;
    assert_eq!(r.status, 200, "{}", r.text);
    let v = r.json();
    assert_eq!(
        (
            v["stored"].as_u64(),
            v["duplicates"].as_u64(),
            v["skipped"].as_u64()
        ),
        (Some(9), Some(1), Some(1)),
        "{v}"
    );
    assert_eq!(v["studies"][0]["complete"], true, "{v}");
}

/// Nothing usable at all: 422 with the report.
async fn unusable_uploads(app: &App) {
    let r = post_study(
        app,
        "application/zip",
        zip_of(&[("a.txt", b"hello".to_vec())], true),
    )
    .await;
    assert_eq!(r.status, 422);
    assert_eq!(r.json()["refused"], 1);
    let r = post_study(app, "application/zip", b"PK not really a zip".to_vec()).await;
    assert_eq!(r.status, 422);
    assert!(r.detail().contains("zip"));
    let r = post_study(app, "text/plain", b"x".to_vec()).await;
    assert_eq!(r.status, 415);
}

/// Every instance of a regular grid stored while the upload is still under
/// way: the grid looks whole, but more may follow, so the study is
/// `arriving`, not complete, an analysis of it is refused, and the quiet
/// period does not start an automatic one, until the request ends.
#[tokio::test]
async fn a_study_is_not_complete_while_its_upload_is_still_under_way() {
    let data = temp_dir("arriving");
    let app = App::start_in(
        &data,
        &["--workers", "0", "--auto-analyze-after-seconds", "1"],
    );
    let (spec, files) = study_files("arriving");
    let uid = spec.study_uid();
    let b = "arriving-boundary-3";
    let (tx, upload) = streamed(
        &app,
        "/v1/studies",
        &format!("multipart/form-data; boundary={b}"),
    );
    for (i, f) in files.iter().enumerate() {
        let mut part = format!(
            "--{b}\r\nContent-Disposition: form-data; name=\"file\"; filename=\"f{i}.dcm\"\r\n\
             Content-Type: application/dicom\r\n\r\n"
        )
        .into_bytes();
        part.extend_from_slice(f);
        part.extend_from_slice(b"\r\n");
        tx.send(Ok(part)).await.unwrap();
    }
    // A part's end is only known from the next boundary: send its start.
    tx.send(Ok(format!("--{b}").into_bytes())).await.unwrap();
    assert_arriving_once_all_are_stored(&app, &uid, files.len()).await;

    // Quiet for twice the period while the request stays open: not analysed.
    tokio::time::sleep(std::time::Duration::from_millis(2500)).await;
    let list = app.get("/v1/analyses", &[]).await.json();
    assert_eq!(list["items"].as_array().unwrap().len(), 0, "{list}");

    // The request ends: the same instances now make a complete study.
    tx.send(Ok(b"--\r\n".to_vec())).await.unwrap();
    drop(tx);
    let res = upload.await.unwrap().unwrap();
    assert_eq!(res.status(), 200);
    let v: Value = res.json().await.unwrap();
    assert_eq!(v["stored"], files.len(), "{v}");
    assert_eq!(
        (&v["studies"][0]["arriving"], &v["studies"][0]["complete"]),
        (&Value::Bool(false), &Value::Bool(true)),
        "{v}"
    );
    let view = app.get("/v1/studies/{study_uid}", &[&uid]).await.json();
    assert_eq!(
        (&view["arriving"], &view["complete"]),
        (&Value::Bool(false), &Value::Bool(true))
    );
    // Already quiet: the next sweep analyses it.
    wait_for_automatic_analysis(&app, &uid).await;
}

type Chunks = tokio::sync::mpsc::Sender<Result<Vec<u8>, std::io::Error>>;

/// A POST to `path` whose body is what the returned sender sends, until it
/// is dropped; the request's answer from the handle.
fn streamed(
    app: &App,
    path: &str,
    content_type: &str,
) -> (
    Chunks,
    tokio::task::JoinHandle<reqwest::Result<reqwest::Response>>,
) {
    let (tx, rx) = tokio::sync::mpsc::channel::<Result<Vec<u8>, std::io::Error>>(4);
    let body = futures_util::stream::unfold(rx, |mut rx| async move {
        rx.recv().await.map(|chunk| (chunk, rx))
    });
    let request = reqwest::Client::new()
        .post(format!("{}{path}", app.base))
        .bearer_auth(app.token.clone().unwrap_or_default())
        .header("content-type", content_type)
        .body(reqwest::Body::wrap_stream(body))
        .send();
    (tx, tokio::spawn(request))
}

/// The same through STOW-RS: a request that has sent every instance but not
/// its closing boundary keeps the study arriving; its end completes it.
#[tokio::test]
async fn a_study_is_arriving_while_its_stow_rs_request_is_open() {
    let app = App::start_in(&temp_dir("stow-arriving"), &["--workers", "0"]);
    let (spec, files) = study_files("stow-arriving");
    let uid = spec.study_uid();
    let (tx, request) = streamed(
        &app,
        "/dicomweb/studies",
        &format!("multipart/related; type=\"application/dicom\"; boundary={BOUNDARY}"),
    );
    for f in &files {
        let mut part =
            format!("--{BOUNDARY}\r\nContent-Type: application/dicom\r\n\r\n").into_bytes();
        part.extend_from_slice(f);
        part.extend_from_slice(b"\r\n");
        tx.send(Ok(part)).await.unwrap();
    }
    tx.send(Ok(format!("--{BOUNDARY}").into_bytes()))
        .await
        .unwrap();
    assert_arriving_once_all_are_stored(&app, &uid, files.len()).await;

    tx.send(Ok(b"--\r\n".to_vec())).await.unwrap();
    drop(tx);
    let res = request.await.unwrap().unwrap();
    assert_eq!(res.status(), 200);
    let view = app.get("/v1/studies/{study_uid}", &[&uid]).await.json();
    assert_eq!(
        (&view["arriving"], &view["complete"]),
        (&Value::Bool(false), &Value::Bool(true)),
        "{view}"
    );
}

#[tokio::test]
async fn a_request_mixing_good_and_bad_instances_stores_the_good_and_says_why_for_the_rest() {
    let data = temp_dir("mixed");
    let mut app = App::start_in(&data, &["--workers", "0"]);
    let (spec, files) = study_files("mixed");
    let real = |n: &str| {
        std::fs::read(
            Path::new(env!("CARGO_MANIFEST_DIR"))
                .join("tests/data/dicom")
                .join(n),
        )
        .unwrap()
    };
    let parts = vec![
        files[0].clone(),
        b"definitely not DICOM".to_vec(),
        files[1][..files[1].len() / 2].to_vec(),
        real("MR_small_jpeg_ls_lossless.dcm"),
        real("no_meta_group_length.dcm"),
        files[2].clone(),
        real("CT_small.dcm"),
    ];
    let r = stow(&app, &parts).await;
    assert_eq!(r.status, 202, "{}", r.text);
    let v = r.json();
    assert_eq!(referenced(&v), 3);
    let mut reasons = failed_reasons(&v);
    reasons.sort_unstable();
    assert_eq!(reasons, vec![0xC000, 0xC000, 0xC000, 0xC122]);
    // The JPEG-LS instance is named in its failure item.
    assert!(v["00081198"]["Value"].as_array().unwrap().iter().any(|i| {
        i["00081155"]["Value"][0]
            .as_str()
            .is_some_and(|u| !u.is_empty())
    }));

    // Idempotent: the same instance again is accepted, not duplicated.
    let r = stow(&app, &[files[0].clone()]).await;
    assert_eq!(r.status, 200);
    // Same UID, different content: a conflict, and the stored one is kept.
    let mut altered = files[0].clone();
    let n = altered.len();
    altered[n - 10] ^= 0x55;
    let r = stow(&app, &[altered]).await;
    assert_eq!(r.status, 409, "{}", r.text);
    assert_eq!(failed_reasons(&r.json()), vec![0x0111]);
    // In one request, parts are made durable concurrently, yet the first
    // of a SOP Instance UID wins as if they were stored one at a time: a
    // new instance, the same bytes again, then other content under its UID.
    let mut other = files[3].clone();
    let n = other.len();
    other[n - 10] ^= 0x55;
    let r = stow(&app, &[files[3].clone(), files[3].clone(), other.clone()]).await;
    assert_eq!(r.status, 202, "{}", r.text);
    let v = r.json();
    assert_eq!(referenced(&v), 2, "stored, then held already: {v}");
    assert_eq!(failed_reasons(&v), vec![0x0111]);
    // And what is held is the first's bytes.
    let url = v["00081199"]["Value"][0]["00081190"]["Value"][0]
        .as_str()
        .unwrap()
        .to_owned();
    let held = app.client.get(&url).send().await.unwrap();
    assert_eq!(held.status(), 200, "{url}");
    let held = held.bytes().await.unwrap();
    let has = |tail: &[u8]| held.windows(tail.len()).any(|w| w == tail);
    assert!(has(&files[3][n - 32..]) && !has(&other[n - 32..]));
    // Instances of another study under a study URL are refused.
    let r = stow_to(
        &app,
        "/dicomweb/studies/{study_uid}",
        &["1.2.3.4"],
        &[files[3].clone()],
    )
    .await;
    assert_eq!(r.status, 409);
    assert_eq!(failed_reasons(&r.json()), vec![0xA900]);
    // Wrong framing.
    let framings = [
        ("application/dicom", files[0].clone()),
        (
            "multipart/related; type=\"application/dicom+xml\"; boundary=x",
            b"--x--".to_vec(),
        ),
    ];
    for (content_type, body) in framings {
        let r = app
            .send(
                Method::POST,
                "/dicomweb/studies",
                &[],
                "",
                Some((content_type, body)),
                None,
            )
            .await;
        assert_eq!(r.status, 415, "{content_type}");
    }
    app.terminate();

    let store = Store::open(&data).await.unwrap();
    let archive = Archive::open(&store, &data).unwrap();
    let stored = archive.study_instances(&spec.study_uid()).await.unwrap();
    assert_eq!(stored.len(), 3);
    let kept = stored
        .iter()
        .find(|(m, _)| m.sop_instance_uid == spec.instance_uid(0, 0))
        .unwrap();
    assert_eq!(
        std::fs::read(&kept.1).unwrap(),
        files[0],
        "the first stored copy is kept"
    );
    store.close().await;
}

#[tokio::test]
async fn limits_stop_zip_bombs_and_oversized_uploads_without_losing_what_was_stored() {
    let data = temp_dir("limits");
    let app = App::start_in(
        &data,
        &[
            "--workers",
            "0",
            "--max-zip-uncompressed-bytes",
            "200000",
            "--max-zip-entries",
            "20",
            "--max-upload-bytes",
            "150000",
            "--max-zip-ratio",
            "100000",
            "--api-tokens",
            "secret-token",
        ],
    );
    let (spec, files) = study_files("limits");
    // A bomb: 50 MB of zeros compresses to ~50 kB.
    let bomb = vec![0u8; 50 << 20];
    let zip = zip_of(
        &[
            ("a.dcm", files[0].clone()),
            ("bomb.dcm", bomb),
            ("b.dcm", files[1].clone()),
        ],
        true,
    );
    assert!(zip.len() < 150_000);
    let r = post_study(&app, "application/zip", zip).await;
    assert_eq!(r.status, 200, "{}", r.text);
    let v = r.json();
    assert_eq!(v["stored"], 1);
    let bomb_report = &v["files"][1];
    assert_eq!(bomb_report["status"], "refused");
    assert!(
        bomb_report["reason"]
            .as_str()
            .unwrap()
            .contains("limit of 200000 bytes")
    );

    let many: Vec<(String, Vec<u8>)> = (0..25).map(|i| (format!("f{i}"), vec![1u8])).collect();
    let refs: Vec<(&str, Vec<u8>)> = many.iter().map(|(n, b)| (n.as_str(), b.clone())).collect();
    let r = post_study(&app, "application/zip", zip_of(&refs, false)).await;
    assert_eq!(r.status, 422);
    assert!(r.detail().contains("25 entries"));

    // Over the body limit, declared: refused before anything is read.
    let mut parts = files[2..10].to_vec();
    parts.push(vec![0u8; 200_000]);
    let r = stow(&app, &parts).await;
    assert_eq!(r.status, 413, "{}", r.text);
    assert!(r.detail().contains("declares"));
    // Streamed without a length: the instances before the limit are stored.
    let ct = format!("multipart/related; type=\"application/dicom\"; boundary={BOUNDARY}");
    let body = related_body(&parts);
    let chunks: Vec<Result<Vec<u8>, std::io::Error>> =
        body.chunks(8192).map(|c| Ok(c.to_vec())).collect();
    // Its own client: the server closes a connection whose body it did not
    // read to the end, and the shared client's pool would try to reuse it.
    let res = reqwest::Client::new()
        .post(format!("{}/dicomweb/studies", app.base))
        .bearer_auth("secret-token")
        .header("content-type", ct)
        .body(reqwest::Body::wrap_stream(futures_util::stream::iter(
            chunks,
        )))
        .send()
        .await
        .unwrap();
    assert_eq!(res.status(), 413);
    let detail = res.json::<Value>().await.unwrap()["detail"].clone();
    assert!(detail.as_str().unwrap().contains("were stored"), "{detail}");
    let s = app
        .get("/v1/studies/{study_uid}", &[&spec.study_uid()])
        .await
        .json();
    assert!(s["instances"].as_i64().unwrap() > 2, "{s}");

    // A token is needed for every study route.
    for (m, path) in [
        (Method::POST, "/dicomweb/studies"),
        (Method::GET, "/v1/studies"),
        (Method::GET, "/dicomweb/studies"),
    ] {
        let r = app.send(m, path, &[], "", None, None).await;
        assert_eq!(r.status, 401, "{path}");
    }
    // Delete removes rows and files.
    let r = app
        .send(
            Method::DELETE,
            "/v1/studies/{study_uid}",
            &[&spec.study_uid()],
            "",
            None,
            app.token.as_deref(),
        )
        .await;
    assert_eq!(r.status, 204);
    let r = app
        .get("/v1/studies/{study_uid}", &[&spec.study_uid()])
        .await;
    assert_eq!(r.status, 404);
    let left: usize = walk(&data.join("instances"));
    assert_eq!(left, 0, "files left after delete");
}

fn walk(dir: &Path) -> usize {
    std::fs::read_dir(dir)
        .map(|rd| {
            rd.flatten()
                .map(|e| {
                    if e.path().is_dir() {
                        walk(&e.path())
                    } else {
                        1
                    }
                })
                .sum()
        })
        .unwrap_or(0)
}

/// From a posted study to flow curves with no human step: the phantom's
/// DICOM files go in by STOW-RS, the server analyses the study once it is
/// stable, with a seed it finds itself.
#[tokio::test]
async fn a_phantom_study_posted_by_stow_rs_is_analysed_automatically_end_to_end() {
    use ctaflow::phantom::render::{RenderSpec, Renderer};
    let table = crate::support::fixtures::phantom_table(10);
    let r = Renderer::new(&RenderSpec::default(), &table).unwrap();
    let dir = temp_dir("e2e-files");
    let files = read(&r.write_study(&dir).unwrap());
    let app = App::start_in(
        &temp_dir("e2e"),
        &["--workers", "1", "--auto-analyze-after-seconds", "1"],
    );
    for chunk in files.chunks(300) {
        let res = stow(&app, chunk).await;
        assert_eq!(res.status, 200, "{}", res.text);
    }
    let study = r.study().study_uid();
    let s = app.get("/v1/studies/{study_uid}", &[&study]).await.json();
    assert_eq!(s["complete"], true, "{s}");
    assert_eq!(s["phases"].as_array().unwrap().len(), 10);

    // The automatic analysis appears on the queue and finishes.
    let start = std::time::Instant::now();
    let id = loop {
        let list = app.get("/v1/analyses", &[]).await.json();
        if let Some(a) = list["items"]
            .as_array()
            .unwrap()
            .iter()
            .find(|a| a["kind"] == "study")
        {
            break a["id"].as_str().unwrap().to_owned();
        }
        assert!(start.elapsed().as_secs() < 30, "no automatic analysis");
        tokio::time::sleep(std::time::Duration::from_millis(100)).await;
    };
    // Progress is reported by stage while it runs.
    let mut stages = std::collections::BTreeSet::new();
    let a = loop {
        let v = app.get("/v1/analyses/{id}", &[&id]).await.json();
        if let Some(s) = v["stage"].as_str() {
            stages.insert(s.split(' ').take(2).collect::<Vec<_>>().join(" "));
        }
        if v["status"] != "queued" && v["status"] != "running" {
            break v;
        }
        assert!(
            start.elapsed().as_secs() < 150,
            "analysis still {}",
            v["status"]
        );
        tokio::time::sleep(std::time::Duration::from_millis(20)).await;
    };
    assert_eq!(a["status"], "succeeded", "{}", a["error"]);
    assert!(
        stages.contains("segmenting phase"),
        "stages seen: {stages:?}"
    );
    let res = &a["result"];
    assert_eq!(res["segmentation"]["seed"]["source"], "automatic");

    // Its area table matches the phantom's S(t, x).
    let areas = &res["areas"];
    let centerline = res["segmentation"]["centerline_mm"].as_array().unwrap();
    // The default segment: all of the tube, from 1 cm below the stack's
    // top to its end (the 10 cm table and 1 cm of margin, less the 2 mm
    // the wall smoother keeps clear of the last slice).
    let extent = &res["segmentation"]["extent"];
    assert_eq!(extent["start_reason"], "stack_top", "{extent}");
    assert_eq!(extent["end_reason"], "stack_end", "{extent}");
    assert_eq!(
        areas["positions_cm"].as_array().unwrap().len(),
        109,
        "{extent}"
    );
    let mut errs = Vec::new();
    for (j, c) in centerline.iter().enumerate() {
        let x = r.centerline_x_cm(c[2].as_f64().unwrap());
        for p in 0..10 {
            let m = areas["areas_cm2"][p][j].as_f64().unwrap();
            errs.push(m / r.area_cm2(p, x) - 1.0);
        }
    }
    let n = errs.len() as f64;
    let bias = errs.iter().sum::<f64>() / n;
    let mae = errs.iter().map(|e| e.abs()).sum::<f64>() / n;
    let max = errs.iter().fold(0.0f64, |a, e| a.max(e.abs()));
    eprintln!("end to end: area bias {bias:.4}, mean |err| {mae:.4}, max {max:.4}");
    assert!(bias.abs() < 0.01 && mae < 0.01 && max < 0.04);

    // Complete and honest: every part of the result is there, and it says
    // that the data do not identify alpha at this noise.
    for key in [
        "alpha_opt",
        "mean_flow",
        "curves",
        "reynolds",
        "womersley",
        "diagnostics",
        "robust",
    ] {
        assert!(res.get(key).is_some(), "no {key}");
    }
    let identified = res["diagnostics"]["identified"].as_bool().unwrap();
    let warnings: Vec<&str> = res["warnings"]
        .as_array()
        .unwrap()
        .iter()
        .filter_map(|w| w.as_str())
        .collect();
    if !identified {
        assert!(
            warnings
                .iter()
                .any(|w| w.contains("not measured") || w.contains("bound")),
            "{warnings:?}"
        );
    }
    assert!(res["robust"]["mean_flow_source"].is_string());

    // Plots and the slice with its contour.
    assert_eq!(
        a["links"]["slice_png"],
        format!("/v1/analyses/{id}/slice.png")
    );
    let png = app.get("/v1/analyses/{id}/slice.png", &[&id]).await;
    assert_eq!(png.status, 200);
    assert_eq!(png.content_type(), "image/png");
    let svg = app
        .get("/v1/analyses/{id}/plots/{name}.svg", &[&id, "areas"])
        .await;
    assert_eq!(svg.status, 200, "{}", svg.text);
    assert_straightened_view_holds_the_lumen(&app, &id, &a).await;
    let truth: Vec<f64> = table.areas_cm2.iter().flatten().copied().collect();
    let truth_cm2 = truth.iter().sum::<f64>() / truth.len() as f64;
    assert_contours_are_linked_and_hold_the_areas(&app, &id, &a, truth_cm2).await;
    // Analysed once only, although the sweep runs again.
    tokio::time::sleep(std::time::Duration::from_millis(1500)).await;
    let list = app.get("/v1/analyses", &[]).await.json();
    let studies = list["items"]
        .as_array()
        .unwrap()
        .iter()
        .filter(|a| a["kind"] == "study")
        .count();
    assert_eq!(studies, 1);
}

/// The straightened view of a phase: at every row, the red wall the
/// measured area implies stands at the rendered lumen's edge (350 HU on
/// 40 HU tissue: windowed grey 175 inside, 76 outside).
async fn assert_straightened_view_holds_the_lumen(app: &App, id: &str, a: &serde_json::Value) {
    assert_eq!(
        a["links"]["straightened_png"],
        format!("/v1/analyses/{id}/straightened.png")
    );
    let mut req = reqwest::Client::new().get(format!(
        "{}/v1/analyses/{id}/straightened.png?phase=3",
        app.base
    ));
    if let Some(t) = &app.token {
        req = req.bearer_auth(t);
    }
    let res = req.send().await.unwrap();
    assert_eq!(res.status(), 200);
    let bytes = res.bytes().await.unwrap();
    let mut dec = png::Decoder::new(std::io::Cursor::new(bytes.to_vec()))
        .read_info()
        .unwrap();
    let mut buf = vec![0; dec.output_buffer_size().unwrap()];
    let info = dec.next_frame(&mut buf).unwrap();
    let (w, h) = (info.width as usize, info.height as usize);
    // 20 mm each side at 0.5 mm; a row every 0.5 mm of the segment.
    assert_eq!(w, 81);
    assert!(h > 100, "{h} rows");
    let px = |r: usize, c: usize| &buf[(r * w + c) * 3..(r * w + c) * 3 + 3];
    let red = |p: &[u8]| p[0] > 200 && p[1] < 100;
    let grey = |r: usize, c: usize| f64::from(px(r, c)[1]);
    for r in 4..h - 4 {
        let walls: Vec<usize> = (0..w).filter(|&c| red(px(r, c))).collect();
        assert!(
            walls.len() >= 2 && walls[0] < 40 && walls[walls.len() - 1] > 40,
            "row {r}: wall columns {walls:?}"
        );
        let (left, right) = (walls[0], walls[walls.len() - 1]);
        let inside =
            (left + 3..=right - 3).map(|c| grey(r, c)).sum::<f64>() / (right - left - 5) as f64;
        let outside = [
            left - 6,
            left - 5,
            left - 4,
            right + 4,
            right + 5,
            right + 6,
        ]
        .iter()
        .map(|&c| grey(r, c))
        .sum::<f64>()
            / 6.0;
        assert!(
            inside > 150.0 && outside < 110.0,
            "row {r}: inside {inside}, outside {outside}"
        );
    }
}

/// The contours are served at `links.contours`, not in `result`: one entry
/// per phase, one per segmented slice, each polygon enclosing the area it
/// states (the polygon keeps 32 of the contour's points, so it is a little
/// smaller), and its areas those of the phantom's lumen.
async fn assert_contours_are_linked_and_hold_the_areas(
    app: &App,
    id: &str,
    a: &Value,
    truth_cm2: f64,
) {
    let res = &a["result"];
    assert!(
        res["segmentation"].get("contours").is_none(),
        "the contours are linked, not inlined"
    );
    assert_eq!(
        a["links"]["contours"],
        format!("/v1/analyses/{id}/contours")
    );
    let r = app.get("/v1/analyses/{id}/contours", &[id]).await;
    assert_eq!(r.status, 200, "{}", r.text);
    let phases = r.json()["contours"].as_array().unwrap().clone();
    assert_eq!(phases.len(), 10);
    let spacing = res["segmentation"]["image"]["pixel_spacing_mm"][0]
        .as_f64()
        .unwrap();
    let mut count = 0;
    let mut sum_mm2 = 0.0;
    for phase in &phases {
        for slice in phase["slices"].as_array().unwrap() {
            let pts: Vec<[f64; 2]> = serde_json::from_value(slice["points_px"].clone()).unwrap();
            let twice: f64 = (0..pts.len())
                .map(|i| {
                    let (p, q) = (pts[i], pts[(i + 1) % pts.len()]);
                    p[0] * q[1] - q[0] * p[1]
                })
                .sum();
            let polygon_mm2 = twice.abs() / 2.0 * spacing * spacing;
            let stated = slice["area_mm2"].as_f64().unwrap();
            assert!(
                (polygon_mm2 / stated - 0.99).abs() < 0.02,
                "polygon {polygon_mm2} mm² against {stated}"
            );
            sum_mm2 += stated;
            count += 1;
        }
    }
    assert_eq!(
        count,
        res["segmentation"]["quality"]["contours"].as_i64().unwrap()
    );
    let mean_cm2 = sum_mm2 / count as f64 / 100.0;
    assert!(
        (mean_cm2 / truth_cm2 - 1.0).abs() < 0.02,
        "mean contour area {mean_cm2} cm² against the table's {truth_cm2}"
    );
}
