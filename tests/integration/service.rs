//! `ctaflow serve` end to end: the real binary over HTTP.

use std::time::Duration;

use reqwest::Method;
use serde_json::{Value, json};

use crate::support::app::{App, temp_dir};
use crate::support::fixtures::{engine_answer, request_body, small_table};
use crate::support::scenarios;

#[tokio::test]
async fn round_trip_list_cancel_and_csv() {
    scenarios::service::round_trip_on(None).await;
}

#[tokio::test]
async fn queued_jobs_cancel_and_no_answer_results_have_no_curves() {
    // No workers: jobs stay queued until canceled.
    let dir = temp_dir("cancel");
    let app = App::start_in(&dir, &["--workers", "0"]);
    let table = small_table();
    let id = app.post_json(&request_body(&table, json!({}))).await.json()["id"]
        .as_str()
        .unwrap()
        .to_owned();
    assert_eq!(
        app.get("/v1/analyses/{id}", &[&id]).await.json()["status"],
        "queued"
    );
    let r = app.cancel(&id).await;
    assert_eq!(r.status, 200, "{}", r.text);
    assert_eq!(r.json()["status"], "canceled");
    let r = app.cancel(&id).await;
    assert_eq!(r.status, 409);
    let csv = app.get("/v1/analyses/{id}/curves.csv", &[&id]).await;
    assert_eq!(csv.status, 409);
    drop(app);

    // A job whose reconstruction has no answer succeeds, says so, and has no curves.
    let app = App::start_in(&dir, &["--workers", "1"]);
    let body = request_body(
        &table,
        json!({"harmonics": 8, "mean_flow_min_cm3_s": 1000, "mean_flow_max_cm3_s": 2000, "method": "paper"}),
    );
    let id = app.post_json(&body).await.json()["id"]
        .as_str()
        .unwrap()
        .to_owned();
    let done = app.wait_done(&id, Duration::from_secs(30)).await;
    assert_eq!(done["status"], "succeeded");
    assert_eq!(done["result"]["status"], "no_feasible_alpha");
    assert!(done["result"]["alpha_opt"].is_null());
    let csv = app.get("/v1/analyses/{id}/curves.csv", &[&id]).await;
    assert_eq!(csv.status, 409);
    assert!(csv.detail().contains("no flow curves"));
    // The canceled job from before the restart is still there.
    let list = app
        .send(
            Method::GET,
            "/v1/analyses",
            &[],
            "?status=canceled",
            None,
            None,
        )
        .await
        .json();
    assert_eq!(list["items"].as_array().unwrap().len(), 1);
}

#[tokio::test]
async fn errors_are_problem_json_naming_the_fault() {
    let app = App::start(&["--workers", "1", "--max-body-bytes", "200000"]);
    let table = small_table();
    let send = |ct: &str, body: Vec<u8>, query: &str| {
        let q = query.to_owned();
        let ct = ct.to_owned();
        let app = &app;
        async move { app.post_body(&q, &ct, body).await }
    };
    let problem = |r: &crate::support::app::Response, status: u16| {
        assert_eq!(r.status, status, "{}", r.text);
        assert_eq!(r.content_type(), "application/problem+json");
        r.json()
    };
    let p = problem(
        &send("application/json", b"{\"areas\": ".to_vec(), "").await,
        400,
    );
    assert!(p["detail"].as_str().unwrap().contains("malformed JSON"));

    let mut bad = request_body(&table, json!({}));
    bad["areas"]["areas_cm2"][3][7] = json!(-2.0);
    let p = problem(
        &send("application/json", serde_json::to_vec(&bad).unwrap(), "").await,
        422,
    );
    assert_eq!(p["field"], "areas.areas_cm2[3][7]");

    let mut bad = request_body(&table, json!({}));
    bad["areas"]["areas_cm2"][2][1] = json!("wide");
    let p = problem(
        &send("application/json", serde_json::to_vec(&bad).unwrap(), "").await,
        422,
    );
    assert_eq!(p["field"], "areas.areas_cm2[2][1]");

    let bad = request_body(&table, json!({"harmonics": 12}));
    let p = problem(
        &send("application/json", serde_json::to_vec(&bad).unwrap(), "").await,
        422,
    );
    assert_eq!(p["field"], "areas.phases");

    let bad = request_body(&table, json!({"mean_flow_min_cm3_s": 200}));
    let p = problem(
        &send("application/json", serde_json::to_vec(&bad).unwrap(), "").await,
        422,
    );
    assert_eq!(p["field"], "options.mean_flow_min_cm3_s");

    let bad = request_body(&table, json!({"colour": "red"}));
    let p = problem(
        &send("application/json", serde_json::to_vec(&bad).unwrap(), "").await,
        422,
    );
    assert!(
        p["detail"]
            .as_str()
            .unwrap()
            .contains("unknown field `colour`"),
        "{p}"
    );

    // A declared body over the limit is refused before it is read, and the
    // connection closed: sent by hand, so that the refusal is read rather
    // than a client's broken pipe while it still writes the body.
    {
        use tokio::io::{AsyncReadExt, AsyncWriteExt};
        let host = app.base.trim_start_matches("http://").to_owned();
        let mut s = tokio::net::TcpStream::connect(&host).await.unwrap();
        let head = format!(
            "POST /v1/analyses HTTP/1.1\r\nHost: {host}\r\nContent-Type: application/json\r\nContent-Length: 300000\r\n\r\n"
        );
        s.write_all(head.as_bytes()).await.unwrap();
        let mut answer = Vec::new();
        let _ = tokio::time::timeout(Duration::from_secs(5), s.read_to_end(&mut answer)).await;
        let answer = String::from_utf8_lossy(&answer);
        assert!(answer.starts_with("HTTP/1.1 413"), "{answer}");
        assert!(answer.contains("200000"), "{answer}");
    }

    problem(&send("application/xml", b"<a/>".to_vec(), "").await, 415);

    // CSV bodies: heart rate required, then validated like JSON.
    let mut csv = String::from("phase,position_cm,area_cm2\n");
    for (i, p) in table.phases.iter().enumerate() {
        for (j, x) in table.positions_cm.iter().enumerate() {
            csv += &format!("{p},{x},{}\n", table.areas_cm2[i][j]);
        }
    }
    let p = problem(&send("text/csv", csv.clone().into_bytes(), "").await, 422);
    assert_eq!(p["field"], "heart_rate_bpm");
    // Out of range beside either body: refused before the body is read.
    let p = problem(
        &send("text/csv", csv.clone().into_bytes(), "?heart_rate_bpm=251").await,
        400,
    );
    assert_eq!(p["field"], "heart_rate_bpm");
    let r = send(
        "text/csv",
        csv.into_bytes(),
        "?heart_rate_bpm=60&options=%7B%22harmonics%22%3A8%7D",
    )
    .await;
    assert_eq!(r.status, 202, "{}", r.text);
    let done = app
        .wait_done(r.json()["id"].as_str().unwrap(), Duration::from_secs(30))
        .await;
    assert_eq!(done["status"], "succeeded");
    assert_eq!(done["result"]["options"]["harmonics"], 8);

    let p = problem(
        &app.get("/v1/analyses/{id}", &["01234567-no-such-id"]).await,
        404,
    );
    assert!(
        p["detail"]
            .as_str()
            .unwrap()
            .contains("01234567-no-such-id")
    );
    let p = problem(
        &app.send(Method::GET, "/v1/analyses", &[], "?status=done", None, None)
            .await,
        400,
    );
    assert_eq!(p["field"], "status");
    let unknown = app
        .client
        .get(format!("{}/v2/nothing", app.base))
        .send()
        .await
        .unwrap();
    assert_eq!(unknown.status(), 404);
    assert_eq!(
        unknown.headers()["content-type"],
        "application/problem+json"
    );
}

#[tokio::test]
async fn tokens_guard_every_route_but_health() {
    let app = App::start(&["--workers", "1", "--api-tokens", "s3cret-token,second"]);
    let r = app.send(Method::GET, "/healthz", &[], "", None, None).await;
    assert_eq!(r.status, 200);
    assert_eq!(
        app.send(Method::GET, "/readyz", &[], "", None, None)
            .await
            .status,
        200
    );
    for (template, params) in [
        ("/v1/analyses", vec![]),
        ("/metrics", vec![]),
        ("/v1/analyses/{id}", vec!["x"]),
    ] {
        let r = app
            .send(Method::GET, template, &params, "", None, None)
            .await;
        assert_eq!(r.status, 401, "{template}");
        assert_eq!(r.headers["www-authenticate"], "Bearer");
        let r = app
            .send(Method::GET, template, &params, "", None, Some("wrong"))
            .await;
        assert_eq!(r.status, 401, "{template}");
    }
    let ok = app
        .send(Method::GET, "/v1/analyses", &[], "", None, Some("second"))
        .await;
    assert_eq!(ok.status, 200);
    let metrics = app
        .send(Method::GET, "/metrics", &[], "", None, Some("s3cret-token"))
        .await;
    assert!(
        metrics.text.contains("ctaflow_analyses{status=\"queued\"}"),
        "{}",
        metrics.text
    );
    assert!(metrics.text.contains("ctaflow_http_requests_total"));
    tokio::time::sleep(Duration::from_millis(100)).await;
    assert!(
        app.logs()
            .iter()
            .all(|l| !l.contains("s3cret") && !l.contains("second")),
        "a token was logged"
    );
}

#[test]
fn refuses_to_listen_beyond_loopback_without_tokens() {
    let out = std::process::Command::new(env!("CARGO_BIN_EXE_ctaflow"))
        .args(["serve", "--listen", "0.0.0.0:0", "--data-dir"])
        .arg(temp_dir("refuse"))
        .env_remove("CTAFLOW_API_TOKENS")
        .output()
        .unwrap();
    assert!(!out.status.success());
    let err = String::from_utf8_lossy(&out.stderr);
    assert!(err.contains("refusing to listen on 0.0.0.0"), "{err}");
}

#[tokio::test]
async fn killed_server_loses_no_job_and_runs_none_twice() {
    let dir = temp_dir("restart");
    let mut first = App::start_in(&dir, &["--workers", "2", "--lease-seconds", "1"]);
    let table = small_table();
    let body = request_body(&table, json!({"harmonics": 8}));
    let mut ids = Vec::new();
    for _ in 0..60 {
        let r = first.post_json_again(&body).await;
        assert_eq!(r.status, 202);
        ids.push(r.json()["id"].as_str().unwrap().to_owned());
    }
    // Kill it while it works through the queue.
    loop {
        let list = first
            .send(
                Method::GET,
                "/v1/analyses",
                &[],
                "?status=running",
                None,
                None,
            )
            .await
            .json();
        if !list["items"].as_array().unwrap().is_empty() {
            break;
        }
        tokio::time::sleep(Duration::from_millis(2)).await;
    }
    first.kill();
    let logs_first = first.logs();

    let second = App::start_in(&dir, &["--workers", "2", "--lease-seconds", "1"]);
    let direct = engine_answer(&table, 8);
    let mut retried = 0;
    for id in &ids {
        let done = second.wait_done(id, Duration::from_secs(60)).await;
        assert_eq!(done["status"], "succeeded", "{done}");
        assert_eq!(
            done["result"]["alpha_opt"].as_f64(),
            direct.alpha_opt,
            "result intact"
        );
        if done["attempts"].as_i64().unwrap() > 1 {
            retried += 1;
        }
    }
    assert!(
        retried >= 1,
        "no job was running when the server was killed"
    );
    // Each job finished exactly once over both lives of the server. The log
    // line follows the commit, so a kill between the two loses the line of
    // a job the first server did finish: such a job was running there and
    // never ran in the second.
    let events = crate::support::app::count_by_job;
    let logs_second = second.logs();
    let (finished_first, finished_second) = (
        events(&logs_first, "job finished"),
        events(&logs_second, "job finished"),
    );
    let (running_first, running_second) = (
        events(&logs_first, "job running"),
        events(&logs_second, "job running"),
    );
    let mut unlogged = 0;
    for id in &ids {
        let finished = finished_first.get(id).unwrap_or(&0) + finished_second.get(id).unwrap_or(&0);
        if finished == 0 {
            unlogged += 1;
            assert!(
                running_first.contains_key(id) && !running_second.contains_key(id),
                "job {id} finished without a log line, yet was not the first server's last work"
            );
        } else {
            assert_eq!(finished, 1, "job {id} finished {finished} times");
        }
    }
    assert!(
        unlogged <= 2,
        "{unlogged} jobs lost their log line: more than the two workers"
    );
}

#[tokio::test]
async fn sigterm_drains_and_exits_cleanly() {
    let dir = temp_dir("sigterm");
    let mut app = App::start_in(&dir, &["--workers", "1", "--shutdown-grace-seconds", "5"]);
    let table = small_table();
    let body = request_body(&table, json!({}));
    let mut ids = Vec::new();
    for _ in 0..5 {
        ids.push(
            app.post_json(&body).await.json()["id"]
                .as_str()
                .unwrap()
                .to_owned(),
        );
    }
    let status = app.terminate();
    assert!(status.success(), "exit status {status:?}");
    // The log reader may still be draining the pipe after the exit.
    let mut stopped = false;
    for _ in 0..100 {
        stopped = app.logs().iter().any(|l| l.contains("\"stopped\""));
        if stopped {
            break;
        }
        tokio::time::sleep(Duration::from_millis(20)).await;
    }
    assert!(stopped, "no 'stopped' log line: {:?}", app.logs());
    // Whatever did not finish is queued again, not lost or stuck as running.
    let app = App::start_in(&dir, &["--workers", "1"]);
    for id in &ids {
        let done = app.wait_done(id, Duration::from_secs(30)).await;
        assert_eq!(done["status"], "succeeded");
    }
}

#[tokio::test]
async fn healthcheck_subcommand_reports_a_live_server() {
    let app = App::start(&["--workers", "0"]);
    let run = |url: String| {
        std::process::Command::new(env!("CARGO_BIN_EXE_ctaflow"))
            .args(["healthcheck", "--url", &url])
            .output()
            .unwrap()
    };
    assert!(run(format!("{}/healthz", app.base)).status.success());
    let missing = run(format!("{}/no-such-route", app.base));
    assert!(!missing.status.success());
    assert!(String::from_utf8_lossy(&missing.stderr).contains("404"));
}

/// A result (a study's is about 1 MB of JSON) goes gzip- or br-compressed
/// to a client that accepts it, and as it is to one that does not.
#[tokio::test]
async fn results_are_compressed_for_clients_that_accept_it() {
    use std::io::Read;
    let app = App::start(&["--workers", "1"]);
    let r = app
        .post_json(&request_body(&small_table(), json!({})))
        .await;
    let id = r.json()["id"].as_str().unwrap().to_owned();
    app.wait_done(&id, Duration::from_secs(30)).await;
    let url = format!("{}/v1/analyses/{id}", app.base);
    let client = reqwest::Client::new();
    let get = |encoding: Option<&'static str>| {
        let mut req = client.get(&url);
        if let Some(e) = encoding {
            req = req.header("accept-encoding", e);
        }
        async move {
            let res = req.send().await.unwrap();
            let enc = res
                .headers()
                .get("content-encoding")
                .map(|v| v.to_str().unwrap().to_owned());
            (enc, res.bytes().await.unwrap().to_vec())
        }
    };
    let (enc, plain) = get(None).await;
    assert_eq!(enc, None);
    let plain: Value = serde_json::from_slice(&plain).unwrap();
    let (enc, gz) = get(Some("gzip")).await;
    assert_eq!(enc.as_deref(), Some("gzip"));
    let mut text = Vec::new();
    flate2::read::GzDecoder::new(&gz[..])
        .read_to_end(&mut text)
        .unwrap();
    assert_eq!(serde_json::from_slice::<Value>(&text).unwrap(), plain);
    let (enc, br) = get(Some("br;q=1.0, gzip;q=0.5")).await;
    assert_eq!(enc.as_deref(), Some("br"));
    let mut text = Vec::new();
    brotli::Decompressor::new(&br[..], 4096)
        .read_to_end(&mut text)
        .unwrap();
    assert_eq!(serde_json::from_slice::<Value>(&text).unwrap(), plain);
    assert!(br.len() * 2 < text.len(), "{} of {}", br.len(), text.len());
    // The dashboard's script is text too; a tiny answer is not worth it.
    for (path, compressed) in [("/assets/app.js", true), ("/healthz", false)] {
        let res = client
            .get(format!("{}{path}", app.base))
            .header("accept-encoding", "gzip")
            .send()
            .await
            .unwrap();
        assert_eq!(res.status(), 200);
        assert_eq!(
            res.headers().contains_key("content-encoding"),
            compressed,
            "{path}"
        );
    }
}

/// Text logs carry no colour codes when standard error is not a terminal
/// (a journal, a file, a pipe).
#[test]
fn text_logs_to_a_pipe_have_no_colour_codes() {
    use std::io::BufRead;
    let mut child = std::process::Command::new(env!("CARGO_BIN_EXE_ctaflow"))
        .args(["serve", "--listen", "127.0.0.1:0", "--log-format", "text"])
        .arg("--data-dir")
        .arg(temp_dir("text-logs"))
        .env_remove("CTAFLOW_API_TOKENS")
        .stderr(std::process::Stdio::piped())
        .spawn()
        .unwrap();
    let stderr = child.stderr.take().unwrap();
    let mut lines = Vec::new();
    for line in std::io::BufReader::new(stderr)
        .lines()
        .map_while(Result::ok)
    {
        let done = line.contains("listening") && !line.contains("dicom");
        lines.push(line);
        if done || lines.len() > 50 {
            break;
        }
    }
    let _ = child.kill();
    let _ = child.wait();
    assert!(lines.iter().any(|l| l.contains("listening")), "{lines:?}");
    assert!(lines.iter().all(|l| !l.contains('\u{1b}')), "{lines:?}");
}

/// Posting the same analysis while it is queued or running returns that
/// one (200, its Location); a different one, `allow_duplicate=true` or the
/// same after the first has finished queue a new one (202).
#[tokio::test]
async fn the_same_analysis_posted_twice_is_queued_once() {
    scenarios::service::posted_twice_on(None).await;
}

/// POST /v1/plan answers what `ctaflow plan --json` prints for the same
/// protocol (JSON fields as the flags, snake_case), and refuses a value no
/// scanner has with 422 naming the field.
#[tokio::test]
async fn the_planner_answers_over_http_as_on_the_command_line() {
    let app = App::start(&["--workers", "1"]);
    let protocol = json!({
        "length_cm": 25, "phases": 10, "temporal_window_s": 0.15,
        "slice_thickness_mm": 1, "slice_spacing_mm": 1, "pixel_mm": 0.7,
        "noise_hu": 20, "heart_rate_bpm": 60, "wave_speed_m_s": 5
    });
    let body = serde_json::to_vec(&protocol).unwrap();
    let r = app
        .send(
            Method::POST,
            "/v1/plan",
            &[],
            "",
            Some(("application/json", body)),
            None,
        )
        .await;
    assert_eq!(r.status, 200, "{}", r.text);
    let cli = std::process::Command::new(env!("CARGO_BIN_EXE_ctaflow"))
        .args([
            "plan",
            "--length-cm",
            "25",
            "--phases",
            "10",
            "--temporal-window-s",
            "0.15",
            "--noise-hu",
            "20",
            "--wave-speed",
            "5",
            "--json",
        ])
        .output()
        .unwrap();
    assert!(cli.status.success());
    let printed: Value = serde_json::from_slice(&cli.stdout).unwrap();
    assert_eq!(r.json(), printed);
    let mut bad = protocol.clone();
    bad["phases"] = json!(2);
    let r = app
        .send(
            Method::POST,
            "/v1/plan",
            &[],
            "",
            Some(("application/json", serde_json::to_vec(&bad).unwrap())),
            None,
        )
        .await;
    assert_eq!(r.status, 422, "{}", r.text);
    assert_eq!(r.json()["field"], "phases");
}

/// What a stored study can give, before it is analysed: the protocol read
/// from its DICOM (phases, Slice Thickness retagged apart from the slices'
/// spacing, Pixel Spacing, the temporal window, the heart rate) and from
/// its images (the noise and the lumen the renderer put in), planned as
/// `POST /v1/plan` plans that protocol; the analysis quotes the plan for
/// the segment it measured. An unknown study is 404.
#[tokio::test]
async fn a_stored_studys_protocol_is_read_from_its_dicom_and_images_and_planned() {
    use crate::support::fixtures::retag;
    use crate::support::studies::stow;
    use ctaflow::phantom::render::{RenderSpec, Renderer};
    use ctaflow::phantom::tube::PhantomSpec;
    use dicom_core::VR;
    use dicom_dictionary_std::tags;

    let table = PhantomSpec {
        phases: 10,
        segment_length_cm: 8.0,
        heart_rate_bpm: 72.0,
        temporal_window_s: 0.15,
        ..PhantomSpec::default()
    }
    .build()
    .expect("phantom")
    .table;
    let spec = RenderSpec {
        noise_hu: 25.0,
        lumen_hu: 300.0,
        pixel_spacing_mm: 0.8,
        slice_spacing_mm: 1.5,
        ..RenderSpec::default()
    };
    let r = Renderer::new(&spec, &table).expect("renderer");
    let dir = temp_dir("study-plan");
    let paths = r.write_study(&dir).expect("write the study");
    for p in &paths {
        retag(p, &[(tags::SLICE_THICKNESS, VR::DS, "2.0")]);
    }
    let files: Vec<Vec<u8>> = paths.iter().map(|p| std::fs::read(p).unwrap()).collect();
    let app = App::start(&["--workers", "1"]);
    for chunk in files.chunks(200) {
        let res = stow(&app, chunk).await;
        assert_eq!(res.status, 200, "{}", res.text);
    }
    let uid = r.study().study_uid();
    let res = app.get("/v1/studies/{study_uid}/plan", &[&uid]).await;
    assert_eq!(res.status, 200, "{}", res.text);
    let sp = res.json();
    let p = &sp["plan"]["protocol"];
    let num = |v: &Value| v.as_f64().unwrap_or(f64::NAN);
    assert_eq!(p["phases"], 10, "{p}");
    assert!((num(&p["temporal_window_s"]) - 0.15).abs() < 1e-9, "{p}");
    assert!((num(&p["heart_rate_bpm"]) - 72.0).abs() < 0.01, "{p}");
    assert!((num(&p["slice_thickness_mm"]) - 2.0).abs() < 1e-9, "{p}");
    assert!((num(&p["slice_spacing_mm"]) - 1.5).abs() < 1e-6, "{p}");
    assert!((num(&p["pixel_mm"]) - 0.8).abs() < 1e-9, "{p}");
    assert!((num(&p["noise_hu"]) / 25.0 - 1.0).abs() < 0.1, "{p}");
    assert!((num(&p["lumen_hu"]) - 300.0).abs() < 5.0, "{p}");
    let coverage = num(&sp["coverage_cm"]);
    let span = 0.15 * (r.slices() as f64 - 1.0);
    assert!((coverage - span).abs() < 1e-6, "{coverage} {span}");
    assert!(
        (num(&p["length_cm"]) - (coverage - 2.0)).abs() < 1e-9,
        "{p}"
    );
    for key in [
        "length_cm",
        "phases",
        "temporal_window_s",
        "slice_thickness_mm",
        "slice_spacing_mm",
        "pixel_mm",
        "noise_hu",
        "lumen_hu",
        "heart_rate_bpm",
        "wave_speed_m_s",
    ] {
        assert!(
            sp["read_from"][key].is_string(),
            "{key}: {}",
            sp["read_from"]
        );
    }
    // The same protocol posted gives the same plan.
    let posted = app
        .send(
            Method::POST,
            "/v1/plan",
            &[],
            "",
            Some(("application/json", serde_json::to_vec(p).unwrap())),
            None,
        )
        .await;
    assert_eq!(posted.status, 200, "{}", posted.text);
    assert_eq!(posted.json(), sp["plan"]);
    let missing = app.get("/v1/studies/{study_uid}/plan", &["1.2.3.4"]).await;
    assert_eq!(missing.status, 404, "{}", missing.text);

    // The analysis quotes the plan for the segment it measured.
    let body = json!({"seed_mm": r.seed_mm(), "segment": {"length_cm": 6.0}});
    let res = app
        .send(
            Method::POST,
            "/v1/studies/{study_uid}/analyses",
            &[&uid],
            "",
            Some(("application/json", serde_json::to_vec(&body).unwrap())),
            None,
        )
        .await;
    assert_eq!(res.status, 202, "{}", res.text);
    let id = res.json()["id"].as_str().unwrap().to_owned();
    let a = app.wait_done(&id, Duration::from_secs(240)).await;
    assert_eq!(a["status"], "succeeded", "{}", a["error"]);
    let result = &a["result"];
    let quoted = &result["plan"]["plan"]["protocol"];
    let measured = num(&result["segmentation"]["extent"]["length_cm"]);
    assert!(
        (num(&quoted["length_cm"]) - measured).abs() < 1e-9,
        "{quoted} {measured}"
    );
    assert_eq!(
        result["plan"]["read_from"]["length_cm"],
        "the segment the analysis measured"
    );
    assert!(
        (num(&quoted["noise_hu"]) / 25.0 - 1.0).abs() < 0.1,
        "{quoted}"
    );
}
