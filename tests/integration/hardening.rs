//! The server against attackers and faulty clients (loopback only): limits
//! refused before work, cancel and time limits that stop running jobs,
//! writes under contention, stalled and slow connections, declared-length
//! bombs, early 413s, zip ratios.

use std::time::{Duration, Instant};

use reqwest::Method;
use serde_json::{Value, json};
use tokio::io::{AsyncReadExt, AsyncWriteExt};
use tokio::net::{TcpSocket, TcpStream};

use ctaflow::phantom::writer::StudySpec;

use crate::support::app::{App, Response, temp_dir};
use crate::support::fixtures::write_pattern;
use crate::support::phantom;

fn addr(app: &App) -> std::net::SocketAddr {
    app.base.trim_start_matches("http://").parse().unwrap()
}

/// The server's peak resident memory, kB (VmHWM).
fn peak_rss_kb(app: &App) -> u64 {
    let status = std::fs::read_to_string(format!("/proc/{}/status", app.pid())).unwrap();
    status
        .lines()
        .find_map(|l| l.strip_prefix("VmHWM:"))
        .and_then(|v| v.trim().trim_end_matches("kB").trim().parse().ok())
        .unwrap()
}

fn open_fds(app: &App) -> usize {
    std::fs::read_dir(format!("/proc/{}/fd", app.pid()))
        .unwrap()
        .count()
}

async fn post(app: &App, body: &Value) -> (Response, Duration) {
    let t = Instant::now();
    let r = app.post_json(body).await;
    (r, t.elapsed())
}

fn assert_refused(r: &Response, status: u16, field: &str) {
    assert_eq!(r.status, status, "{}", r.text);
    let v = r.json();
    assert_eq!(v["field"], field, "{v}");
    // Numbers in messages are short (no 309-digit 1e300).
    let digits = v["detail"]
        .as_str()
        .unwrap()
        .split(|c: char| !c.is_ascii_digit())
        .map(str::len)
        .max()
        .unwrap_or(0);
    assert!(digits < 20, "{v}");
}

/// Sends a raw request head (and nothing else) and returns the status line
/// of the answer and how long it took.
async fn head_only(app: &App, head: &str) -> (String, Duration) {
    let t = Instant::now();
    let mut s = TcpStream::connect(addr(app)).await.unwrap();
    s.write_all(head.as_bytes()).await.unwrap();
    let mut buf = vec![0u8; 4096];
    let n = tokio::time::timeout(Duration::from_secs(20), s.read(&mut buf))
        .await
        .expect("an answer")
        .unwrap();
    let text = String::from_utf8_lossy(&buf[..n]).into_owned();
    (text.lines().next().unwrap_or("").to_owned(), t.elapsed())
}

#[tokio::test]
async fn requests_over_a_limit_are_refused_before_any_work() {
    let app = App::start(&["--workers", "0"]);
    let table = phantom::table(500.0, 20);
    let quick = Duration::from_secs(3);

    let (r, t) = post(
        &app,
        &json!({"areas": table, "options": {"report_fractions": vec![0.5; 100_000]}}),
    )
    .await;
    assert_refused(&r, 422, "options.report_fractions");
    assert!(t < quick, "{t:?}");

    for scale in [1e300, 1e5] {
        let mut t = table.clone();
        t.positions_cm.iter_mut().for_each(|x| *x *= scale);
        let (r, took) = post(&app, &json!({"areas": t})).await;
        assert_refused(&r, 422, "areas.positions_cm[1]");
        assert!(took < quick);
    }

    // Every option at its maximum on an 80-phase table: bounded (about
    // 4 s), so it is queued.
    let big = phantom::table(500.0, 80);
    let options = json!({
        "harmonics": 32, "curve_points": 2001, "scan_points_per_decade": 100,
        "bootstrap_draws": 1000, "report_fractions": vec![0.5; 20],
    });
    let (r, took) = post(&app, &json!({"areas": big, "options": options})).await;
    assert_eq!(r.status, 202, "{}", r.text);
    assert!(took < quick);
    // A 100 cm segment of 2000 positions with 1000 draws of the robust
    // method (estimated 3.4 s, measured 1.5-2.9 s): over a budget of 2 s.
    let strict = App::start(&["--workers", "0", "--job-budget-seconds", "2"]);
    let long = ctaflow::engine::AreaTable {
        heart_rate_bpm: 60.0,
        phases: (0..50).map(|i| f64::from(i) / 50.0).collect(),
        positions_cm: (0..2000).map(|j| f64::from(j) * 0.05).collect(),
        areas_cm2: (0..50)
            .map(|i| vec![4.0 + 0.2 * (f64::from(i) * 0.4).sin(); 2000])
            .collect(),
        temporal_window_s: None,
        error_correlation_mm: None,
        area_error_sd_cm2: None,
    };
    let (r, took) = post(
        &strict,
        &json!({"areas": long, "options": {"method": "robust", "bootstrap_draws": 1000, "curve_points": 401}}),
    )
    .await;
    assert_refused(&r, 422, "options.bootstrap_draws");
    assert!(r.detail().contains("budget"), "{}", r.text);
    assert!(took < quick);

    // 2000 x 3600 cells under the body limit.
    let n_phase = 2000;
    let row = format!("[{}]", vec!["4"; 3600].join(","));
    let body = format!(
        "{{\"areas\": {{\"heart_rate_bpm\": 60, \"phases\": [{}], \"positions_cm\": [{}], \"areas_cm2\": [{}]}}}}",
        (0..n_phase)
            .map(|i| format!("{}", i as f64 / n_phase as f64))
            .collect::<Vec<_>>()
            .join(","),
        (0..3600)
            .map(|j| format!("{}", j as f64 * 0.01))
            .collect::<Vec<_>>()
            .join(","),
        vec![row; n_phase].join(",")
    );
    assert!(body.len() < 16 << 20);
    let t0 = Instant::now();
    let r = app
        .post_body("", "application/json", body.into_bytes())
        .await;
    assert_refused(&r, 422, "areas.phases");
    assert!(t0.elapsed() < Duration::from_secs(10));

    // Scattered CSV rows would ask for a 40,000 x 40,000 grid.
    let mut csv = String::from("phase,position_cm,area_cm2\n");
    for k in 0..40_000 {
        csv += &format!("{},{},4\n", k as f64 / 40_000.0, k as f64 * 0.001);
    }
    let t0 = Instant::now();
    let r = app
        .post_body("?heart_rate_bpm=60", "text/csv", csv.into_bytes())
        .await;
    assert_refused(&r, 422, "areas.csv");
    assert!(t0.elapsed() < quick);

    // Query options beside a JSON body are merged, not ignored.
    let r = app
        .post_body(
            "?options=%7B%22harmonic%22%3A8%7D",
            "application/json",
            serde_json::to_vec(&json!({"areas": table})).unwrap(),
        )
        .await;
    assert_eq!(r.status, 422, "{}", r.text);
    assert!(r.text.contains("harmonic"), "{}", r.text);
    let r = app
        .send(
            Method::GET,
            "/v1/analyses",
            &[],
            "?cursor=garbage",
            None,
            None,
        )
        .await;
    assert_refused(&r, 400, "cursor");
    for q in ["?limit=-1", "?offset=-1", "?limit=0"] {
        let r = app
            .send(Method::GET, "/dicomweb/studies", &[], q, None, None)
            .await;
        assert_eq!(r.status, 400, "{q}: {}", r.text);
    }

    // A declared body over the limit: 413 at once, before it is sent.
    let (line, took) = head_only(
        &app,
        "POST /v1/analyses HTTP/1.1\r\nhost: x\r\ncontent-type: application/json\r\ncontent-length: 4294967296\r\n\r\n",
    )
    .await;
    assert!(line.contains(" 413 "), "{line}");
    assert!(took < Duration::from_secs(2), "{took:?}");
    let (line, took) = head_only(
        &app,
        "POST /v1/studies HTTP/1.1\r\nhost: x\r\ncontent-type: application/zip\r\ncontent-length: 10737418240\r\n\r\n",
    )
    .await;
    assert!(line.contains(" 413 "), "{line}");
    assert!(took < Duration::from_secs(2), "{took:?}");
}

#[tokio::test]
async fn the_bearer_scheme_is_case_insensitive() {
    let app = App::start(&["--workers", "0", "--api-tokens", "tok-1"]);
    for scheme in ["Bearer", "bearer", "BEARER"] {
        let r = app
            .client
            .get(format!("{}/v1/analyses", app.base))
            .header("authorization", format!("{scheme} tok-1"))
            .send()
            .await
            .unwrap();
        assert_eq!(r.status(), 200, "{scheme}");
    }
}

async fn wait_status(app: &App, id: &str, want: &str, within: Duration) -> (Value, Duration) {
    let t = Instant::now();
    loop {
        let v = app.get("/v1/analyses/{id}", &[id]).await.json();
        if v["status"] == want {
            return (v, t.elapsed());
        }
        assert!(
            t.elapsed() < within,
            "{id} is {} after {within:?}: {v}",
            v["status"]
        );
        tokio::time::sleep(Duration::from_millis(20)).await;
    }
}

#[tokio::test]
async fn cancel_stops_a_running_job_within_a_second_and_the_time_limit_fails_one() {
    let app = App::start(&["--workers", "1"]);
    let r = app.post_json(&crate::support::phantom::slow_job()).await;
    assert_eq!(r.status, 202, "{}", r.text);
    let id = r.json()["id"].as_str().unwrap().to_owned();
    wait_status(&app, &id, "running", Duration::from_secs(10)).await;
    tokio::time::sleep(Duration::from_millis(100)).await;
    // A running analysis cannot be deleted, only canceled.
    let r = app.delete(&id).await;
    assert_eq!(r.status, 409, "{}", r.text);
    let r = app.cancel(&id).await;
    assert_eq!(r.status, 202, "{}", r.text);
    let (_, took) = wait_status(&app, &id, "canceled", Duration::from_secs(5)).await;
    assert!(took < Duration::from_secs(1), "cancel took {took:?}");
    // The worker is free again: a small job runs at once.
    let r = app
        .post_json(&json!({"areas": phantom::table(500.0, 20)}))
        .await;
    let id2 = r.json()["id"].as_str().unwrap().to_owned();
    wait_status(&app, &id2, "succeeded", Duration::from_secs(10)).await;

    let app = App::start(&["--workers", "1", "--job-timeout-seconds", "1"]);
    let id = app
        .post_json(&crate::support::phantom::slow_job())
        .await
        .json()["id"]
        .as_str()
        .unwrap()
        .to_owned();
    let (v, took) = wait_status(&app, &id, "failed", Duration::from_secs(10)).await;
    assert!(took < Duration::from_secs(3), "{took:?}");
    let detail = v["error"]["detail"].as_str().unwrap_or_default();
    assert!(detail.contains("time limit of 1 s"), "{v}");
}

fn stow_body(parts: &[Vec<u8>], boundary: &str, close: bool) -> Vec<u8> {
    let mut body = Vec::new();
    for p in parts {
        body.extend(format!("--{boundary}\r\nContent-Type: application/dicom\r\n\r\n").bytes());
        body.extend(p);
        body.extend(b"\r\n");
    }
    if close {
        body.extend(format!("--{boundary}--\r\n").bytes());
    }
    body
}

async fn stow(app: &App, parts: &[Vec<u8>], close: bool) -> Response {
    let b = "hardening-boundary-41";
    let ct = format!("multipart/related; type=\"application/dicom\"; boundary={b}");
    app.send(
        Method::POST,
        "/dicomweb/studies",
        &[],
        "",
        Some((&ct, stow_body(parts, b, close))),
        None,
    )
    .await
}

#[tokio::test]
async fn concurrent_deletes_and_writes_never_answer_5xx() {
    let app = std::sync::Arc::new(App::start(&["--workers", "1"]));
    let files = temp_dir("contention-files");
    let mut uids = Vec::new();
    for i in 0..12 {
        let spec = StudySpec::axial(&format!("contention-{i}"), 8, 8, 3);
        let parts: Vec<Vec<u8>> = write_pattern(&spec, &files.join(i.to_string()))
            .iter()
            .map(|p| std::fs::read(p).unwrap())
            .collect();
        let r = stow(&app, &parts, true).await;
        assert_eq!(r.status, 200, "{}", r.text);
        uids.push((spec.study_uid(), parts));
    }
    let small = json!({"areas": phantom::table(500.0, 10), "options": {"harmonics": 3}});
    let mut tasks = tokio::task::JoinSet::new();
    for (uid, parts) in uids {
        let a = app.clone();
        let body = small.clone();
        tasks.spawn(async move {
            let mut statuses = Vec::new();
            for _ in 0..3 {
                statuses.push(a.post_json(&body).await.status);
            }
            // Store again and delete again while the others write.
            for _ in 0..2 {
                statuses.push(stow(&a, &parts, true).await.status);
                let d = a
                    .send(
                        Method::DELETE,
                        "/v1/studies/{study_uid}",
                        &[&uid],
                        "",
                        None,
                        None,
                    )
                    .await;
                statuses.push(d.status);
            }
            statuses
        });
    }
    let mut all = Vec::new();
    while let Some(r) = tasks.join_next().await {
        all.extend(r.unwrap());
    }
    let server_errors = all.iter().filter(|s| **s >= 500).count();
    assert_eq!(server_errors, 0, "{all:?}");
    assert_eq!(all.iter().filter(|s| **s == 204).count(), 24, "{all:?}");
}

async fn stalled_from(ip: &str, server: std::net::SocketAddr) -> Option<TcpStream> {
    let socket = TcpSocket::new_v4().ok()?;
    socket.bind(format!("{ip}:0").parse().ok()?).ok()?;
    let mut s = socket.connect(server).await.ok()?;
    s.write_all(b"GET /healthz HTTP/1.1\r\nhost: x\r\nx-partial: ")
        .await
        .ok()?;
    Some(s)
}

#[tokio::test]
async fn stalled_connections_cannot_starve_the_others() {
    let app = App::start(&[
        "--workers",
        "0",
        "--max-connections",
        "200",
        "--max-connections-per-ip",
        "50",
        "--header-read-timeout-seconds",
        "2",
    ]);
    let server = addr(&app);
    let mut flood = Vec::new();
    for _ in 0..500 {
        if let Some(s) = stalled_from("127.0.0.2", server).await {
            flood.push(s);
        }
    }
    assert_eq!(flood.len(), 500, "the flood could not connect");
    // The connections over the per-address cap were answered 503 and closed.
    let mut refused = 0;
    for s in flood.iter_mut().skip(100) {
        let mut buf = [0u8; 256];
        if let Ok(Ok(n)) = tokio::time::timeout(Duration::from_millis(200), s.read(&mut buf)).await
            && String::from_utf8_lossy(&buf[..n]).starts_with("HTTP/1.1 503")
        {
            refused += 1;
        }
        if refused >= 20 {
            break;
        }
    }
    assert!(refused >= 20, "over-cap connections were not refused");
    assert!(open_fds(&app) < 200, "{} descriptors open", open_fds(&app));
    // Others are served while the flood stalls.
    for _ in 0..10 {
        let t = Instant::now();
        let r = app.get("/healthz", &[]).await;
        assert_eq!(r.status, 200);
        assert!(
            t.elapsed() < Duration::from_millis(500),
            "{:?}",
            t.elapsed()
        );
    }
    // The stalled ones are closed by the header-read timeout.
    tokio::time::sleep(Duration::from_millis(2500)).await;
    let mut buf = [0u8; 256];
    let first = &mut flood[0];
    let n = tokio::time::timeout(Duration::from_secs(2), first.read(&mut buf))
        .await
        .map(|r| r.unwrap_or(0));
    assert!(
        matches!(n, Ok(n) if n == 0 || String::from_utf8_lossy(&buf[..n]).contains("408")),
        "a stalled connection was kept: {n:?}"
    );
    drop(flood);
    assert!(stalled_from("127.0.0.2", server).await.is_some());
}

fn pixel_data_bomb() -> Vec<u8> {
    let mut f = std::fs::read(concat!(
        env!("CARGO_MANIFEST_DIR"),
        "/tests/data/dicom/CT_small.dcm"
    ))
    .unwrap();
    // (7FE0,0010) OW, explicit VR little endian: tag, VR, 2 reserved, length.
    let at = f
        .windows(8)
        .rposition(|w| w == [0xE0, 0x7F, 0x10, 0x00, b'O', b'W', 0, 0])
        .expect("pixel data element");
    f[at + 8..at + 12].copy_from_slice(&0xFFFF_FFF0u32.to_le_bytes());
    f
}

#[tokio::test]
async fn a_declared_length_bomb_is_refused_quickly_in_little_memory() {
    let app = std::sync::Arc::new(App::start(&["--workers", "0"]));
    let bomb = pixel_data_bomb();
    let before = peak_rss_kb(&app);
    let t = Instant::now();
    let mut tasks = tokio::task::JoinSet::new();
    for _ in 0..2 {
        let (a, b) = (app.clone(), bomb.clone());
        tasks.spawn(async move {
            a.send(
                Method::POST,
                "/v1/studies",
                &[],
                "",
                Some(("application/dicom", b)),
                None,
            )
            .await
        });
    }
    while let Some(r) = tasks.join_next().await {
        let r = r.unwrap();
        assert_eq!(r.status, 422, "{}", r.text);
        let reason = r.json()["files"][0]["reason"].as_str().unwrap().to_owned();
        assert!(reason.contains("declares 4294967280 bytes"), "{reason}");
    }
    let took = t.elapsed();
    let peak = peak_rss_kb(&app);
    println!("declared-length bomb x2: {took:?}, server VmHWM {before} -> {peak} kB");
    assert!(took < Duration::from_secs(2), "{took:?}");
    assert!(peak < 128 * 1024, "peak RSS {peak} kB");
}

#[tokio::test]
async fn slow_uploads_are_cut_and_over_compressed_zip_entries_refused() {
    let app = App::start(&["--workers", "0", "--min-upload-bytes-per-second", "100"]);
    // 1 byte a second: cut after the 10 s window, not after the upload timeout.
    let t = Instant::now();
    let mut s = TcpStream::connect(addr(&app)).await.unwrap();
    s.write_all(b"POST /v1/studies HTTP/1.1\r\nhost: x\r\ncontent-type: application/dicom\r\ncontent-length: 100000\r\n\r\n")
        .await
        .unwrap();
    let mut buf = vec![0u8; 4096];
    let answer = loop {
        tokio::select! {
            n = s.read(&mut buf) => break String::from_utf8_lossy(&buf[..n.unwrap_or(0)]).into_owned(),
            _ = tokio::time::sleep(Duration::from_secs(1)) => {
                if s.write_all(b"x").await.is_err() {
                    break String::new();
                }
            }
        }
        assert!(t.elapsed() < Duration::from_secs(20), "not cut");
    };
    assert!(answer.starts_with("HTTP/1.1 408"), "{answer}");
    assert!(answer.contains("minimum of 100 bytes/s"), "{answer}");
    assert!(t.elapsed() < Duration::from_secs(14), "{:?}", t.elapsed());

    // An entry expanding 1000 times is refused without being written out;
    // the entries beside it are stored.
    let good = std::fs::read(concat!(
        env!("CARGO_MANIFEST_DIR"),
        "/tests/data/dicom/CT_small.dcm"
    ))
    .unwrap();
    let mut w = zip::ZipWriter::new(std::io::Cursor::new(Vec::new()));
    let o = zip::write::SimpleFileOptions::default()
        .compression_method(zip::CompressionMethod::Deflated);
    use std::io::Write;
    w.start_file("zeros.dcm", o).unwrap();
    w.write_all(&vec![0u8; 50 << 20]).unwrap();
    w.start_file("ct.dcm", o).unwrap();
    w.write_all(&good).unwrap();
    let zip = w.finish().unwrap().into_inner();
    let r = app
        .send(
            Method::POST,
            "/v1/studies",
            &[],
            "",
            Some(("application/zip", zip)),
            None,
        )
        .await;
    assert_eq!(r.status, 200, "{}", r.text);
    let v = r.json();
    assert_eq!(v["stored"], 1, "{v}");
    assert!(
        v["files"][0]["reason"]
            .as_str()
            .unwrap()
            .contains("200 times"),
        "{v}"
    );
}

#[tokio::test]
async fn a_multipart_body_cut_before_its_final_boundary_names_what_was_stored() {
    let app = App::start(&["--workers", "0"]);
    let dir = concat!(env!("CARGO_MANIFEST_DIR"), "/tests/data/dicom");
    // The third part is cut by the missing boundary; the two before it are stored.
    let names = ["CT_small.dcm", "MR_small.dcm", "MR_small_RLE.dcm"];
    let parts: Vec<Vec<u8>> = names
        .iter()
        .map(|n| std::fs::read(format!("{dir}/{n}")).unwrap())
        .collect();
    let uids: Vec<String> = names[..2]
        .iter()
        .map(|n| {
            ctaflow::imaging::read_instance(std::path::Path::new(&format!("{dir}/{n}")))
                .unwrap()
                .sop_instance_uid
        })
        .collect();
    let r = stow(&app, &parts, false).await;
    assert_eq!(r.status, 400, "{}", r.text);
    let detail = r.json()["detail"].as_str().unwrap().to_owned();
    assert!(
        detail.contains("the 2 instances read before this were stored"),
        "{detail}"
    );
    for uid in &uids {
        assert!(detail.contains(uid.as_str()), "{detail}");
    }
}

/// The probe's body: 300,000 empty parts in 2.7 MB. Over the part cap it
/// gets 413 problem+json at once; under it, the refusals beyond the first
/// hundred are counted, not listed, and logged in one line.
#[tokio::test]
async fn stow_parts_are_capped_and_their_refusals_counted() {
    let app = App::start(&["--workers", "0", "--max-stow-parts", "1000"]);
    let ct = "multipart/related; type=\"application/dicom\"; boundary=B";
    let body = |n: usize| {
        let mut b = b"--B\r\n\r\n\r\n".repeat(n);
        b.extend(b"--B--\r\n");
        b
    };
    let t = Instant::now();
    let r = app
        .send(
            Method::POST,
            "/dicomweb/studies",
            &[],
            "",
            Some((ct, body(300_000))),
            None,
        )
        .await;
    let took = t.elapsed();
    assert_eq!(r.status, 413, "{}", r.text);
    assert_eq!(r.content_type(), "application/problem+json");
    assert!(r.detail().contains("more than 1000 parts"), "{}", r.text);
    assert!(r.text.len() < 2048, "{} bytes", r.text.len());

    let r = app
        .send(
            Method::POST,
            "/dicomweb/studies",
            &[],
            "",
            Some((ct, body(500))),
            None,
        )
        .await;
    assert_eq!(r.status, 409, "{}", r.text);
    let failed = r.json()["00081198"]["Value"].as_array().unwrap().len();
    assert_eq!(failed, 100);
    let warning = r.headers["warning"].to_str().unwrap().to_owned();
    assert!(warning.contains("400 more parts refused"), "{warning}");
    tokio::time::sleep(Duration::from_millis(300)).await;
    let logs = app.logs();
    let each = logs
        .iter()
        .filter(|l| l.contains("\"instance refused\""))
        .count();
    assert_eq!(each, 3);
    assert!(
        logs.iter().any(
            |l| l.contains("instances refused in one request") && l.contains("\"refused\":500")
        )
    );
    let rss = peak_rss_kb(&app);
    println!("300,000-part body refused in {took:?}; peak RSS {rss} kB");
    assert!(rss < 200_000, "peak RSS {rss} kB");
}

/// A 1 MB unknown key is quoted by a bounded prefix, not three times.
#[tokio::test]
async fn a_huge_unknown_key_is_echoed_as_a_bounded_prefix() {
    let app = App::start(&["--workers", "0"]);
    let key = "k".repeat(1 << 20);
    let body = format!("{{\"{key}\": 1}}");
    let r = app
        .send(
            Method::POST,
            "/v1/analyses",
            &[],
            "",
            Some(("application/json", body.into_bytes())),
            None,
        )
        .await;
    assert_eq!(r.status, 422, "{}", &r.text[..r.text.len().min(500)]);
    assert!(r.text.len() < 8192, "{} bytes", r.text.len());
    assert!(r.detail().contains("unknown field `kkkk"), "{}", r.detail());
    assert!(r.detail().contains("more bytes)"), "{}", r.detail());
}

/// A request target over 16 KiB gets 414 and a path that is not UTF-8 once
/// percent-decoded gets 400: both problem+json with their X-Request-Id.
#[tokio::test]
async fn long_or_non_utf8_paths_are_answered_as_problems() {
    let app = App::start(&["--workers", "0"]);
    let client = reqwest::Client::new();
    let long = format!("{}/v1/studies/{}", app.base, "1".repeat(17_000));
    let bad = format!("{}/v1/studies/%FF%FE", app.base);
    for (url, status, words) in [(long, 414, "at most 16384"), (bad, 400, "not UTF-8")] {
        let r = client.get(&url).send().await.unwrap();
        assert_eq!(r.status().as_u16(), status);
        assert!(r.headers().contains_key("x-request-id"));
        assert_eq!(r.headers()["content-type"], "application/problem+json");
        let v: Value = r.json().await.unwrap();
        assert_eq!(v["status"], status);
        assert!(v["detail"].as_str().unwrap().contains(words), "{v}");
    }
}
