//! The report outbox on a store of choice: deliveries retried to a dead
//! destination and taken back after a kill mid-delivery. `reports.rs` runs
//! it on SQLite, `cluster.rs` on PostgreSQL.

use crate::support::app::free_port;
use crate::support::app::{App, temp_dir};
use crate::support::orthanc::Orthanc;
use crate::support::peers::peer;
use crate::support::studies::finished_study_analysis;
use serde_json::Value;
use std::time::{Duration, Instant};

/// The outbox on the store in `db` (PostgreSQL) or SQLite.
pub async fn deliveries_on(db: Option<&str>) {
    if peer("Orthanc").is_none() {
        return;
    }
    let dead = format!("dead=http://127.0.0.1:{}/dicom-web/studies", free_port());
    let (hole, hole_port) = black_hole();
    let stuck = format!("pacs=http://127.0.0.1:{hole_port}/dicom-web/studies");
    let common = [
        "--workers",
        "1",
        "--report-retry-seconds",
        "1",
        "--report-max-attempts",
        "3",
        "--report-timeout-seconds",
        "3",
    ];
    let data = temp_dir("outbox");
    let mut args: Vec<&str> = common.to_vec();
    args.extend([
        "--report-destination",
        &dead,
        "--report-destination",
        &stuck,
    ]);
    let mut app = App::start_on(db, &data, &args);
    let (id, study, _) = finished_study_analysis(&app).await;

    // The delivery to the black hole is in flight: kill the server now.
    let start = Instant::now();
    loop {
        let items = deliveries(&app, &id).await;
        if of(&items, "pacs")["state"] == "sending" {
            break;
        }
        assert!(
            start.elapsed() < Duration::from_secs(20),
            "never sending: {items:?}"
        );
        tokio::time::sleep(Duration::from_millis(20)).await;
    }
    app.kill();
    drop(hole);

    // Restarted with the same destination name now pointing at Orthanc:
    // the interrupted delivery is taken back and delivered.
    let orthanc = Orthanc::start(serde_json::json!({})).await;
    let pacs = format!("pacs={}", orthanc.stow_url());
    let mut args: Vec<&str> = common.to_vec();
    args.extend(["--report-destination", &dead, "--report-destination", &pacs]);
    let app = App::start_on(db, &data, &args);
    let start = Instant::now();
    let items = loop {
        let items = deliveries(&app, &id).await;
        let done = |n| {
            matches!(
                of(&items, n)["state"].as_str(),
                Some("delivered" | "failed")
            )
        };
        if done("pacs") && done("dead") {
            break items;
        }
        // While it retries, the dead destination says why.
        let d = of(&items, "dead");
        if d["attempts"].as_i64().unwrap_or(0) >= 1 && d["state"] == "pending" {
            let e = d["last_error"].as_str().unwrap_or("");
            assert!(e.contains("failed") || e.contains("stopped"), "{d}");
            assert!(d["next_attempt_at"].is_string(), "{d}");
        }
        assert!(start.elapsed() < Duration::from_secs(60), "{items:?}");
        tokio::time::sleep(Duration::from_millis(100)).await;
    };
    let pacs = of(&items, "pacs");
    assert_eq!(pacs["state"], "delivered", "{pacs}");
    assert!(pacs["attempts"].as_i64().unwrap() >= 2, "{pacs}");
    assert!(pacs["delivered_at"].is_string());
    let dead = of(&items, "dead");
    assert_eq!(dead["state"], "failed", "{dead}");
    assert_eq!(dead["attempts"], 3, "{dead}");
    assert!(
        dead["last_error"].as_str().unwrap().contains("127.0.0.1"),
        "{dead}"
    );
    // The analysis shows both deliveries too.
    let a = app.get("/v1/analyses/{id}", &[&id]).await.json();
    assert_eq!(a["deliveries"].as_array().unwrap().len(), 2);
    let series = orthanc.find("Series", &study).await;
    assert_eq!(series.len(), 2, "SR and PDF series in Orthanc: {series:?}");
}

async fn deliveries(app: &App, id: &str) -> Vec<Value> {
    app.get("/v1/analyses/{id}/deliveries", &[id]).await.json()["items"]
        .as_array()
        .unwrap()
        .clone()
}

fn of<'a>(items: &'a [Value], name: &str) -> &'a Value {
    items
        .iter()
        .find(|d| d["destination"] == name)
        .unwrap_or_else(|| panic!("no delivery to {name}: {items:?}"))
}

/// A destination that accepts connections and never answers: a delivery
/// to it stays `sending` until its request times out.
fn black_hole() -> (std::net::TcpListener, u16) {
    let l = std::net::TcpListener::bind("127.0.0.1:0").unwrap();
    let port = l.local_addr().unwrap().port();
    (l, port)
}
