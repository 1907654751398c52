//! Beyond one machine: the store on PostgreSQL, and several servers on one
//! PostgreSQL database and one shared data directory. Each test starts its
//! own PostgreSQL cluster (`support::postgres`: `initdb` and `pg_ctl` in a
//! temporary directory, on a free port) and stops it after.

use std::collections::{HashMap, HashSet};
use std::path::{Path, PathBuf};
use std::sync::Arc;
use std::time::{Duration, Instant};

use serde_json::{Value, json};

use ctaflow::phantom::StudySpec;
use ctaflow::service::storage::{Backend, Outcome, Store, Summary};

use crate::support::app::count_by_job;
use crate::support::app::{App, temp_dir};
use crate::support::dicom::{assert_same_instances, files_under, stored};
use crate::support::fixtures::{pattern_study, write_pattern};
use crate::support::peers::peer;
use crate::support::postgres::Postgres;

fn done(verdict: &str) -> Outcome {
    Outcome::Succeeded {
        summary: Summary {
            result_status: "ok".into(),
            verdict: Some(json!({ "verdict": verdict }).to_string()),
            ..Summary::default()
        },
        result: "{}".into(),
    }
}

/// The queue's contract, the same on either backend: deduplicated posts,
/// claims by concurrent workers each taken once, leases, cancel, release,
/// reaping, delete, conditional versions.
async fn queue_contract(s: &Store) {
    let name = s.backend().as_str();
    // Twenty identical posts at once queue one job.
    let posts: Vec<_> = (0..20)
        .map(|_| {
            let s = s.clone();
            tokio::spawn(async move {
                s.insert_unless_active("area_table", r#"{"same":true}"#, 3)
                    .await
                    .unwrap()
            })
        })
        .collect();
    let mut ids = HashSet::new();
    let mut fresh = 0;
    for p in posts {
        let (row, existing) = p.await.unwrap();
        ids.insert(row.id);
        fresh += usize::from(!existing);
    }
    assert_eq!(
        (ids.len(), fresh),
        (1, 1),
        "{name}: identical posts queued {ids:?}"
    );

    // Forty jobs, eight workers claiming at once: each job taken once.
    for i in 0..40 {
        s.insert("area_table", &format!(r#"{{"n":{i}}}"#), 3)
            .await
            .unwrap();
    }
    let workers: Vec<_> = (0..8)
        .map(|w| {
            let s = s.clone();
            tokio::spawn(async move {
                let owner = format!("worker-{w}");
                let mut mine = Vec::new();
                while let Some(job) = s.claim(&owner, Duration::from_secs(30)).await.unwrap() {
                    assert_eq!(
                        s.finish(&job.id, &owner, done("measured"))
                            .await
                            .unwrap()
                            .map(|st| st.as_str()),
                        Some("succeeded")
                    );
                    mine.push(job.id);
                }
                mine
            })
        })
        .collect();
    let mut taken = Vec::new();
    for w in workers {
        taken.extend(w.await.unwrap());
    }
    let unique: HashSet<&String> = taken.iter().collect();
    assert_eq!(
        (taken.len(), unique.len()),
        (41, 41),
        "{name}: a job was claimed twice or lost"
    );
    let counts: HashMap<String, i64> = s.counts_by_status().await.unwrap().into_iter().collect();
    assert_eq!(counts.get("succeeded"), Some(&41), "{name}: {counts:?}");

    // A lost lease: the job goes back, the old worker cannot finish it.
    let row = s.insert("area_table", "{}", 2).await.unwrap();
    let job = s
        .claim("old", Duration::from_millis(1))
        .await
        .unwrap()
        .unwrap();
    assert_eq!(job.id, row.id);
    tokio::time::sleep(Duration::from_millis(20)).await;
    assert_eq!(s.reap_expired().await.unwrap(), (1, 0), "{name}");
    assert_eq!(
        s.heartbeat(&row.id, "old", Duration::from_secs(5))
            .await
            .unwrap(),
        None
    );
    let again = s
        .claim("new", Duration::from_secs(30))
        .await
        .unwrap()
        .unwrap();
    assert_eq!((again.id.as_str(), again.attempts), (row.id.as_str(), 2));
    assert_eq!(
        s.finish(&row.id, "old", done("measured")).await.unwrap(),
        None,
        "{name}"
    );
    // A cancel requested while it runs wins over the outcome.
    assert_eq!(
        s.heartbeat(&row.id, "new", Duration::from_secs(5))
            .await
            .unwrap(),
        Some(false)
    );
    s.cancel(&row.id).await.unwrap();
    assert_eq!(
        s.cancel_requested(&row.id, "new").await.unwrap(),
        Some(true)
    );
    let end = s.finish(&row.id, "new", done("measured")).await.unwrap();
    assert_eq!(end.map(|st| st.as_str()), Some("canceled"), "{name}");

    // Given back at shutdown: queued again, the attempt not counted.
    let row = s.insert("area_table", r#"{"back":1}"#, 3).await.unwrap();
    s.claim("w", Duration::from_secs(30))
        .await
        .unwrap()
        .unwrap();
    s.progress(&row.id, "w", 0.5, "segmenting").await.unwrap();
    s.release(&row.id, "w").await.unwrap();
    let back = s.get(&row.id).await.unwrap().unwrap();
    assert_eq!(
        (back.status.as_str(), back.attempts, back.progress),
        ("queued", 0, 0.0)
    );
    let (v, status) = s.version(&row.id).await.unwrap().unwrap();
    assert_eq!((v, status.as_str()), (back.updated_ms, "queued"), "{name}");

    // Newest first, paged by cursor, filtered by status.
    let page = s.list(None, None, 2).await.unwrap();
    assert_eq!(page[0].id, row.id, "{name}");
    let next = s.list(None, Some(&page[1].id), 1000).await.unwrap();
    assert_eq!(page.len() + next.len(), 43, "{name}");
    let queued = s
        .list(Some(ctaflow::service::storage::JobStatus::Queued), None, 10)
        .await
        .unwrap();
    assert_eq!(queued.len(), 1, "{name}");
    assert_eq!(
        s.delete(&row.id).await.unwrap(),
        ctaflow::service::storage::DeleteOutcome::Deleted
    );
    assert!(s.get(&row.id).await.unwrap().is_none());

    // A study analysis knows its study.
    let study = s
        .insert("study", r#"{"study_uid":"1.2.3.4","options":{}}"#, 3)
        .await
        .unwrap();
    assert_eq!(study.study_uid.as_deref(), Some("1.2.3.4"), "{name}");
    let ready = s.ready().await.unwrap();
    assert_eq!(ready.backend, s.backend());
    assert!(ready.migration >= 1, "{name}");
}

#[tokio::test(flavor = "multi_thread", worker_threads = 4)]
async fn the_queue_keeps_its_contract_on_sqlite_and_on_postgresql() {
    let sqlite = Store::open(&temp_dir("contract-sqlite")).await.unwrap();
    assert_eq!(sqlite.backend(), Backend::Sqlite);
    queue_contract(&sqlite).await;

    if peer("postgresql").is_none() {
        return;
    }
    let pg = Postgres::start("contract-pg");
    let store = Store::connect(&temp_dir("contract-pg-data"), Some(&pg.url))
        .await
        .unwrap();
    assert_eq!(store.backend(), Backend::Postgres);
    queue_contract(&store).await;
    // A second server migrating the same database finds it done.
    let second = Store::connect(&temp_dir("contract-pg-data"), Some(&pg.url))
        .await
        .unwrap();
    assert_eq!(
        second.ready().await.unwrap().migration,
        store.ready().await.unwrap().migration
    );

    let bad = Store::connect(&temp_dir("contract-bad"), Some("mysql://x@localhost/y")).await;
    let err = bad.err().map(|e| e.to_string()).unwrap_or_default();
    assert!(err.contains("postgres://"), "{err}");
}

/// A node of the cluster: `workers` analysis workers (0: API only), a
/// short lease so that a killed node's job is taken back within seconds,
/// and automatic analysis of studies quiet for a second.
fn node(dir: &Path, url: &str, workers: &str) -> App {
    App::start_in(
        dir,
        &[
            "--database-url",
            url,
            "--workers",
            workers,
            "--lease-seconds",
            "1",
            "--max-attempts",
            "1000",
            "--auto-analyze-after-seconds",
            "1",
        ],
    )
}

fn small_table_body(n: usize) -> Value {
    let mut t = crate::support::phantom::table(500.0, 12);
    t.positions_cm.truncate(21);
    for row in &mut t.areas_cm2 {
        row.truncate(21);
    }
    // Each its own input (the last area by a hair): none deduplicated.
    if let Some(last) = t.areas_cm2.last_mut().and_then(|r| r.last_mut()) {
        *last += n as f64 * 1e-9;
    }
    json!({"areas": t, "options": {"harmonics": 4}})
}

async fn stow(app: &App, files: &[PathBuf]) -> Value {
    let boundary = "cluster-boundary";
    let mut body = Vec::new();
    for f in files {
        body.extend_from_slice(
            format!("--{boundary}\r\nContent-Type: application/dicom\r\n\r\n").as_bytes(),
        );
        body.extend_from_slice(&std::fs::read(f).unwrap());
        body.extend_from_slice(b"\r\n");
    }
    body.extend_from_slice(format!("--{boundary}--\r\n").as_bytes());
    let r = app
        .client
        .post(format!("{}/dicomweb/studies", app.base))
        .header(
            "content-type",
            format!("multipart/related; type=\"application/dicom\"; boundary={boundary}"),
        )
        .header("accept", "application/dicom+json")
        .body(body)
        .send()
        .await
        .unwrap();
    assert_eq!(r.status(), 200);
    r.json().await.unwrap()
}

/// Three servers on one PostgreSQL and one data directory, one of them API
/// only: 200 analyses posted to all three and a study posted to two at
/// once; one server killed with SIGKILL while it computes, and restarted.
/// Every accepted job finishes exactly once, every instance is stored
/// once, the study is analysed automatically once, nothing is stuck.
#[tokio::test(flavor = "multi_thread", worker_threads = 4)]
async fn three_servers_on_one_postgresql_lose_and_duplicate_nothing() {
    if peer("postgresql").is_none() {
        return;
    }
    let pg = Postgres::start("cluster-pg");
    let dir = temp_dir("cluster");
    let mut a = node(&dir, &pg.url, "1");
    let b = node(&dir, &pg.url, "1");
    let c = node(&dir, &pg.url, "0");
    every_node_sees_the_latest_migration(&[&a, &b, &c]).await;

    let accepted = post_in_turn(&[&a, &b, &c]).await;

    // The same study posted to two servers at once: stored once.
    let spec = StudySpec::axial("cluster-study", 8, 8, 2);
    let files = write_pattern(&spec, &temp_dir("cluster-study"));
    let (ra, rb) = tokio::join!(stow(&a, &files), stow(&b, &files));
    let listed = |v: &Value| v["00081199"]["Value"].as_array().map_or(0, |x| x.len());
    assert_eq!(listed(&ra), files.len(), "{ra}");
    assert_eq!(listed(&rb), files.len(), "{rb}");

    // Kill the first server while it computes; restart it later.
    let start = Instant::now();
    while !a.logs().iter().any(|l| l.contains("job running")) {
        assert!(
            start.elapsed() < Duration::from_secs(30),
            "node a never ran a job"
        );
        tokio::time::sleep(Duration::from_millis(10)).await;
    }
    a.kill();
    let mut logs = a.logs();
    tokio::time::sleep(Duration::from_secs(2)).await;
    let a2 = node(&dir, &pg.url, "1");

    for id in &accepted {
        let done = c.wait_done(id, Duration::from_secs(600)).await;
        assert_eq!(done["status"], "succeeded", "{done}");
    }
    the_study_is_analysed_once(&c, &spec).await;
    nothing_stuck_and_each_instance_once(&pg, files.len()).await;

    for n in [&b, &c, &a2] {
        logs.extend(n.logs());
    }
    let finished = count_by_job(&logs, "job finished");
    let unlogged = accepted
        .iter()
        .filter(|id| !finished.contains_key(*id))
        .count();
    let twice: Vec<_> = finished.iter().filter(|(_, n)| **n > 1).collect();
    assert!(twice.is_empty(), "finished more than once: {twice:?}");
    // The log line follows the commit: a kill between the two leaves one
    // finished job without its line, no more (one worker was killed).
    assert!(unlogged <= 1, "{unlogged} finished jobs without a log line");
    let ran_on_c = count_by_job(&c.logs(), "job running");
    assert!(
        ran_on_c.is_empty(),
        "the API-only node ran jobs: {ran_on_c:?}"
    );
    let retaken = count_by_job(&logs, "job running")
        .values()
        .filter(|n| **n > 1)
        .count();

    let held = stored(&dir);
    assert_eq!(held.len(), files_under(&dir.join("instances")).len());
    assert_same_instances(&files, &held);
    a_change_on_one_server_shows_on_another_within_a_second(&b, &c, &accepted[0]).await;
    eprintln!(
        "cluster: {} analyses on 3 servers ({} ran twice after the kill), {} instances stored once, \
         study analysed once",
        accepted.len(),
        retaken,
        held.len()
    );
}

/// Every node sees the latest migration (the first migrated for all).
async fn every_node_sees_the_latest_migration(nodes: &[&App]) {
    let latest =
        std::fs::read_dir(Path::new(env!("CARGO_MANIFEST_DIR")).join("migrations/postgres"))
            .unwrap()
            .count();
    for n in nodes {
        let r = n.get("/readyz", &[]).await.json();
        assert_eq!(
            r["database"],
            json!({"backend": "postgres", "migration": latest}),
            "{r}"
        );
    }
}

/// 200 analyses, posted to the three in turn, 8 at a time.
/// Returns their ids.
async fn post_in_turn(nodes: &[&App; 3]) -> Vec<String> {
    let bases = Arc::new([
        nodes[0].base.clone(),
        nodes[1].base.clone(),
        nodes[2].base.clone(),
    ]);
    let client = reqwest::Client::new();
    let mut accepted = Vec::new();
    for chunk in (0..200).collect::<Vec<_>>().chunks(8) {
        let posts: Vec<_> = chunk
            .iter()
            .map(|&n| {
                let (client, bases) = (client.clone(), bases.clone());
                tokio::spawn(async move {
                    let r = client
                        .post(format!("{}/v1/analyses", bases[n % 3]))
                        .json(&small_table_body(n))
                        .send()
                        .await
                        .unwrap();
                    assert_eq!(r.status(), 202);
                    r.json::<Value>().await.unwrap()["id"]
                        .as_str()
                        .unwrap()
                        .to_owned()
                })
            })
            .collect();
        for p in posts {
            accepted.push(p.await.unwrap());
        }
    }
    accepted
}

/// The study's automatic analysis: once, by whichever node swept first.
async fn the_study_is_analysed_once(c: &App, spec: &StudySpec) {
    let study_jobs = || async {
        let all = c
            .send(
                reqwest::Method::GET,
                "/v1/analyses",
                &[],
                "?limit=500",
                None,
                None,
            )
            .await
            .json();
        all["items"]
            .as_array()
            .unwrap()
            .iter()
            .filter(|i| i["study_uid"] == spec.study_uid())
            .map(|i| i["id"].as_str().unwrap().to_owned())
            .collect::<Vec<_>>()
    };
    let start = Instant::now();
    while study_jobs().await.is_empty() {
        assert!(
            start.elapsed() < Duration::from_secs(60),
            "the study was never analysed"
        );
        tokio::time::sleep(Duration::from_millis(200)).await;
    }
    // Every node has swept several times since.
    tokio::time::sleep(Duration::from_secs(3)).await;
    let jobs = study_jobs().await;
    assert_eq!(jobs.len(), 1, "the study was analysed {} times", jobs.len());
    c.wait_done(&jobs[0], Duration::from_secs(300)).await;
}

/// No analysis left queued or running, and every instance stored once.
async fn nothing_stuck_and_each_instance_once(pg: &Postgres, instances: usize) {
    let db = pg.pool().await;
    let stuck: i64 =
        sqlx::query_scalar("SELECT COUNT(*) FROM analyses WHERE status IN ('queued', 'running')")
            .fetch_one(&db)
            .await
            .unwrap();
    assert_eq!(stuck, 0);
    let rows: i64 = sqlx::query_scalar("SELECT COUNT(*) FROM instances")
        .fetch_one(&db)
        .await
        .unwrap();
    assert_eq!(rows as usize, instances);
}

/// `cached` serves finished analyses from memory: a deletion through
/// `other` shows on it within the second it confirms a version for.
async fn a_change_on_one_server_shows_on_another_within_a_second(
    cached: &App,
    other: &App,
    id: &str,
) {
    for _ in 0..3 {
        assert_eq!(cached.get("/v1/analyses/{id}", &[id]).await.status, 200);
    }
    let r = other
        .send(
            reqwest::Method::DELETE,
            "/v1/analyses/{id}",
            &[id],
            "",
            None,
            None,
        )
        .await;
    assert_eq!(r.status, 204, "{}", r.text);
    let start = std::time::Instant::now();
    while cached.get("/v1/analyses/{id}", &[id]).await.status == 200 {
        assert!(
            start.elapsed() < Duration::from_millis(1500),
            "a deletion on another server still unseen after {:?}",
            start.elapsed()
        );
        tokio::time::sleep(Duration::from_millis(50)).await;
    }
    assert_eq!(cached.get("/v1/analyses/{id}", &[id]).await.status, 404);
}

/// A server of the arrival tests: on `pg`, no workers, a 1 s quiet period,
/// and a DIMSE listener when `dicom`.
fn arrival_args(pg: &Postgres, dicom: bool) -> Vec<&str> {
    let mut v = vec![
        "--database-url",
        pg.url.as_str(),
        "--workers",
        "0",
        "--auto-analyze-after-seconds",
        "1",
    ];
    if dicom {
        v.extend(["--dicom-listen", "127.0.0.1:0"]);
    }
    v
}

/// A DIMSE association open on one server holds its study on every server
/// of the store: the other's view says arriving, refuses to analyse it and
/// its quiet-period sweep leaves it, though the association is idle for
/// twice that period; released, the study is complete on both within the
/// stamps' renewal and analysed automatically once.
#[tokio::test(flavor = "multi_thread", worker_threads = 4)]
async fn a_transfer_on_one_server_holds_its_study_on_the_others() {
    if peer("postgresql").is_none() {
        return;
    }
    let pg = Postgres::start("arriving-pg");
    let dir = temp_dir("arriving-cluster");
    let a = App::start_in(&dir, &arrival_args(&pg, true));
    let b = App::start_in(&dir, &arrival_args(&pg, false));
    let (spec, files) = pattern_study("arriving-cluster");
    let uid = spec.study_uid();
    let mut association = crate::support::dicom::store_association(a.dicom.unwrap(), &files[0]);
    for (i, f) in files.iter().enumerate() {
        assert_eq!(
            crate::support::dicom::store_on(&mut association, i as u16 + 1, f),
            0
        );
    }
    crate::support::studies::assert_arriving_once_all_are_stored(&b, &uid, files.len()).await;
    // Idle past the stamps' renewal and twice the quiet period.
    tokio::time::sleep(Duration::from_millis(4500)).await;
    let view = b.get("/v1/studies/{study_uid}", &[&uid]).await.json();
    assert_eq!(view["arriving"], true, "the stamp was not renewed: {view}");
    let list = b.get("/v1/analyses", &[]).await.json();
    assert_eq!(list["items"].as_array().unwrap().len(), 0, "{list}");

    association.release().expect("a released association");
    crate::support::studies::assert_complete_once_settled(&b, &uid, Duration::from_secs(5)).await;
    crate::support::studies::wait_for_automatic_analysis(&a, &uid).await;
    tokio::time::sleep(Duration::from_secs(2)).await;
    let list = b.get("/v1/analyses", &[]).await.json();
    assert_eq!(
        list["items"].as_array().unwrap().len(),
        1,
        "analysed once: {list}"
    );
}

/// Two servers receiving one study at once each hold it: when one's
/// association ends, the study stays arriving on both while the other's
/// lasts (from the moment it ends, sampled over 5 s, past two renewals),
/// nothing is analysed, and it is complete once both have ended.
#[tokio::test(flavor = "multi_thread", worker_threads = 4)]
async fn a_study_held_by_two_servers_waits_for_both() {
    if peer("postgresql").is_none() {
        return;
    }
    let pg = Postgres::start("holders-pg");
    let dir = temp_dir("holders-cluster");
    let a = App::start_in(&dir, &arrival_args(&pg, true));
    let b = App::start_in(&dir, &arrival_args(&pg, true));
    let (spec, files) = pattern_study("holders-cluster");
    let uid = spec.study_uid();
    let half = files.len() / 2;
    // B first, then A: A's stamp is the last written when A's ends.
    let mut on_b = crate::support::dicom::store_association(b.dicom.unwrap(), &files[half]);
    for (i, f) in files[half..].iter().enumerate() {
        assert_eq!(
            crate::support::dicom::store_on(&mut on_b, i as u16 + 1, f),
            0
        );
    }
    let mut on_a = crate::support::dicom::store_association(a.dicom.unwrap(), &files[0]);
    for (i, f) in files[..half].iter().enumerate() {
        assert_eq!(
            crate::support::dicom::store_on(&mut on_a, i as u16 + 1, f),
            0
        );
    }
    on_a.release().expect("a released association");
    for _ in 0..10 {
        for app in [&a, &b] {
            let view = app.get("/v1/studies/{study_uid}", &[&uid]).await.json();
            assert_eq!(
                view["arriving"], true,
                "B's transfer still holds it: {view}"
            );
        }
        tokio::time::sleep(Duration::from_millis(500)).await;
    }
    let list = a.get("/v1/analyses", &[]).await.json();
    assert_eq!(list["items"].as_array().unwrap().len(), 0, "{list}");
    on_b.release().expect("a released association");
    crate::support::studies::assert_complete_once_settled(&a, &uid, Duration::from_secs(5)).await;
}

/// The API tests that exercise the store most, on PostgreSQL: the same
/// tests as on SQLite, each on a database of its own.
#[tokio::test(flavor = "multi_thread", worker_threads = 4)]
async fn the_api_answers_the_same_on_postgresql() {
    if peer("postgresql").is_none() {
        return;
    }
    let pg = Postgres::start("api-pg");
    let (qido, wado, corrections, round_trip, twice, outbox) = (
        pg.database("qido").await,
        pg.database("wado").await,
        pg.database("corrections").await,
        pg.database("round_trip").await,
        pg.database("twice").await,
        pg.database("outbox").await,
    );
    tokio::join!(
        crate::support::scenarios::dicomweb::qido_searches_on(Some(&qido)),
        crate::support::scenarios::dicomweb::wado_retrieves_on(Some(&wado)),
        crate::support::scenarios::dicomweb::corrections_on(Some(&corrections)),
        crate::support::scenarios::service::round_trip_on(Some(&round_trip)),
        crate::support::scenarios::service::posted_twice_on(Some(&twice)),
        crate::support::scenarios::reports::deliveries_on(Some(&outbox)),
    );
}
