//! Chaos: the server is killed with SIGKILL at random moments while it
//! runs analyses and takes instances by STOW-RS and by DIMSE C-STORE
//! (DCMTK's storescu), and restarted on the same data directory each time.
//! Afterwards every accepted analysis has finished exactly once, every
//! confirmed instance is stored once with its data set intact, nothing is
//! left queued or running, and no temporary upload outlives its server.
//!
//! Long (100 kills by default, `CHAOS_KILLS` to change): run with
//! `cargo test --release --test integration chaos -- --ignored --nocapture`.

use std::collections::HashSet;
use std::path::PathBuf;
use std::process::Command;
use std::sync::{Arc, Mutex};
use std::time::{Duration, Instant};

use serde_json::{Value, json};

use ctaflow::phantom::StudySpec;

use crate::support::app::count_by_job;
use crate::support::app::{App, temp_dir};
use crate::support::dicom::{assert_same_instances, files_under, instance_uid, stored};
use crate::support::fixtures::write_pattern;
use crate::support::peers::peer;
use crate::support::phantom;

/// What the servers confirmed, over all their lives.
#[derive(Default)]
struct Accepted {
    jobs: Vec<String>,
    /// Files whose instances a 200 STOW-RS response or a successful
    /// C-STORE response confirmed.
    files: Vec<PathBuf>,
}

fn small_table_body() -> Value {
    let mut t = phantom::table(500.0, 20);
    t.positions_cm.truncate(31);
    for row in &mut t.areas_cm2 {
        row.truncate(31);
    }
    json!({"areas": t, "options": {"harmonics": 6}})
}

/// A small study of its own for one upload: 3 phases x 2 slices of 8x8.
fn study(seed: &str) -> Vec<PathBuf> {
    let mut spec = StudySpec::axial(seed, 8, 8, 2);
    spec.phases_percent = vec![0.0, 40.0, 80.0];
    write_pattern(&spec, &temp_dir(seed))
}

fn related(boundary: &str, files: &[PathBuf]) -> Vec<u8> {
    let mut body = Vec::new();
    for f in files {
        body.extend_from_slice(
            format!("--{boundary}\r\nContent-Type: application/dicom\r\n\r\n").as_bytes(),
        );
        body.extend_from_slice(&std::fs::read(f).expect("study file"));
        body.extend_from_slice(b"\r\n");
    }
    body.extend_from_slice(format!("--{boundary}--\r\n").as_bytes());
    body
}

/// Posts analyses until the server dies; records each 202.
async fn post_analyses(base: String, accepted: Arc<Mutex<Accepted>>) {
    let client = reqwest::Client::new();
    let body = small_table_body();
    loop {
        let Ok(r) = client
            .post(format!("{base}/v1/analyses?allow_duplicate=true"))
            .json(&body)
            .timeout(Duration::from_secs(5))
            .send()
            .await
        else {
            return;
        };
        // Paced: the queue must drain in the last life, not grow without end.
        tokio::time::sleep(Duration::from_millis(100)).await;
        if r.status() != 202 {
            continue;
        }
        let Ok(v) = r.json::<Value>().await else {
            return;
        };
        if let Some(id) = v["id"].as_str() {
            accepted.lock().unwrap().jobs.push(id.to_owned());
        }
    }
}

/// STOW-RS uploads of fresh studies until the server dies; records the
/// files of each 200.
async fn stow_studies(base: String, tag: String, accepted: Arc<Mutex<Accepted>>) {
    let client = reqwest::Client::new();
    for n in 0.. {
        let files = study(&format!("{tag}-stow-{n}"));
        let boundary = "chaos-boundary";
        let Ok(r) = client
            .post(format!("{base}/dicomweb/studies"))
            .header(
                "content-type",
                format!("multipart/related; type=\"application/dicom\"; boundary={boundary}"),
            )
            .header("accept", "application/dicom+json")
            .body(related(boundary, &files))
            .timeout(Duration::from_secs(10))
            .send()
            .await
        else {
            return;
        };
        if r.status() == 200 {
            accepted.lock().unwrap().files.extend(files);
        }
    }
}

/// storescu of fresh studies until the server dies; records the files of
/// a run whose every C-STORE response was Success.
fn store_scu(addr: std::net::SocketAddr, tag: String, accepted: Arc<Mutex<Accepted>>) {
    for n in 0.. {
        let files = study(&format!("{tag}-dimse-{n}"));
        let out = Command::new("storescu")
            .args(["-v", "-aet", "CHAOS", "-aec", "CTAFLOW"])
            .arg(addr.ip().to_string())
            .arg(addr.port().to_string())
            .args(&files)
            .output();
        let Ok(out) = out else { return };
        let text = String::from_utf8_lossy(&out.stdout).into_owned()
            + &String::from_utf8_lossy(&out.stderr);
        let successes = text.matches("Received Store Response (Success)").count();
        if out.status.success() && successes == files.len() {
            accepted.lock().unwrap().files.extend(files);
        } else {
            return;
        }
    }
}

const ARGS: &[&str] = &[
    "--workers",
    "2",
    "--lease-seconds",
    "1",
    "--max-attempts",
    "1000",
    "--dicom-listen",
    "127.0.0.1:0",
];

/// A regression, ignored only because it is too slow for CI (100 server
/// lives, minutes): every accepted analysis and instance survives SIGKILL
/// at random moments once, exactly. Run it after changing the queue, the
/// store or the archive: `cargo test --release --test integration
/// chaos::kills_at_random -- --ignored --nocapture` (CHAOS_KILLS, 100; with
/// DCMTK's storescu the lives also store by C-STORE).
#[tokio::test(flavor = "multi_thread", worker_threads = 4)]
#[ignore = "a regression too slow for CI (100 kills): cargo test --release --test integration chaos::kills_at_random -- --ignored"]
async fn kills_at_random_moments_lose_and_duplicate_nothing() {
    let kills: usize = std::env::var("CHAOS_KILLS")
        .ok()
        .and_then(|v| v.parse().ok())
        .unwrap_or(100);
    // DCMTK is optional here: without it the lives post by HTTP only.
    let dimse = peer("storescu").is_some();
    let dir = temp_dir("chaos");
    let accepted = Arc::new(Mutex::new(Accepted::default()));
    let mut logs = Vec::new();
    let mut rng = 0x5eed_u64;
    let started = Instant::now();
    for life in 0..kills {
        let mut app = App::start_in(&dir, ARGS);
        let tag = format!("chaos-{life}");
        let mut tasks = vec![
            tokio::spawn(post_analyses(app.base.clone(), accepted.clone())),
            tokio::spawn(stow_studies(
                app.base.clone(),
                tag.clone(),
                accepted.clone(),
            )),
        ];
        if dimse && let Some(addr) = app.dicom {
            let acc = accepted.clone();
            let tag = tag.clone();
            tasks.push(tokio::task::spawn_blocking(move || {
                store_scu(addr, tag, acc)
            }));
        }
        // A random moment 50 ms to 1.5 s into this life.
        rng ^= rng << 13;
        rng ^= rng >> 7;
        rng ^= rng << 17;
        tokio::time::sleep(Duration::from_millis(50 + rng % 1450)).await;
        app.kill();
        logs.extend(app.logs());
        for t in tasks {
            let _ = t.await;
        }
    }

    // The last life: everything accepted must finish.
    let app = App::start_in(&dir, ARGS);
    let accepted = std::mem::take(&mut *accepted.lock().unwrap());
    for id in &accepted.jobs {
        let done = app.wait_done(id, Duration::from_secs(300)).await;
        assert_eq!(done["status"], "succeeded", "{done}");
    }
    let list = app.get("/v1/analyses", &[]).await.json();
    assert!(list["items"].is_array(), "{list}");
    for status in ["queued", "running"] {
        let r = app
            .send(
                reqwest::Method::GET,
                "/v1/analyses",
                &[],
                &format!("?status={status}"),
                None,
                None,
            )
            .await
            .json();
        assert_eq!(r["items"], json!([]), "stuck {status}: {r}");
    }
    logs.extend(app.logs());

    // Each accepted job finished once. The log line follows the commit, so
    // a kill between the two leaves a finished job without its line: then
    // it was running when a server died and never ran again.
    let finished = count_by_job(&logs, "job finished");
    let unique: HashSet<&String> = accepted.jobs.iter().collect();
    assert_eq!(unique.len(), accepted.jobs.len(), "an id was given twice");
    let mut unlogged = 0;
    for id in &accepted.jobs {
        match finished.get(id).copied().unwrap_or(0) {
            0 => unlogged += 1,
            1 => {}
            n => panic!("job {id} finished {n} times"),
        }
    }
    assert!(
        unlogged <= 2 * kills,
        "{unlogged} finished jobs without a log line: more than the workers killed"
    );

    // Each confirmed instance is stored once, with its data set.
    drop(app);
    let held = stored(&dir);
    let files = files_under(&dir.join("instances"));
    assert_eq!(held.len(), files.len(), "an instance is stored twice");
    assert_same_instances(&accepted.files, &held);
    let confirmed: HashSet<String> = accepted.files.iter().map(|f| instance_uid(f)).collect();

    // Nothing temporary outlives its server (the last one removed the
    // others' directories when it started; its own went with it).
    let restarted = App::start_in(&dir, ARGS);
    let tmp: Vec<_> = std::fs::read_dir(dir.join("tmp"))
        .map(|d| d.flatten().map(|e| e.path()).collect())
        .unwrap_or_default();
    assert!(tmp.len() <= 1, "temporary entries left: {tmp:?}");
    drop(restarted);
    let by_dimse = accepted
        .files
        .iter()
        .filter(|f| f.to_string_lossy().contains("-dimse-"))
        .count();
    eprintln!(
        "chaos: {kills} kills in {:.0} s; {} analyses accepted, each finished once ({unlogged} \
         without their log line); {} instances confirmed ({by_dimse} files by DIMSE, storescu {}), \
         {} held, none twice",
        started.elapsed().as_secs_f64(),
        accepted.jobs.len(),
        confirmed.len(),
        if dimse { "present" } else { "absent" },
        held.len(),
    );
}
