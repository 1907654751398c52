//! The analysis API's scenarios on a store of choice: a table posted and
//! its result read back, the same table posted twice. `service.rs` runs
//! them on SQLite, `cluster.rs` on PostgreSQL.

use crate::support::app::{App, temp_dir};
use crate::support::fixtures::{engine_answer, request_body, small_table};
use crate::support::phantom;
use ctaflow::engine::Reconstruction;
use reqwest::Method;
use serde_json::{Value, json};
use std::time::Duration;

/// Analyses posted, listed, canceled and read back, on the store in `db`
/// (PostgreSQL) or SQLite.
pub async fn round_trip_on(db: Option<&str>) {
    let app = App::start_on(
        db,
        &crate::support::app::temp_dir("round-trip"),
        &["--workers", "2"],
    );
    let table = phantom::table(500.0, 20);
    let body = request_body(&table, json!({"harmonics": 8}));
    let r = app.post_json(&body).await;
    assert_eq!(r.status, 202, "{}", r.text);
    let id = r.json()["id"].as_str().unwrap().to_owned();
    let location = r
        .headers
        .get("location")
        .unwrap()
        .to_str()
        .unwrap()
        .to_owned();
    assert_eq!(location, format!("/v1/analyses/{id}"));
    let done = app.wait_done(&id, Duration::from_secs(30)).await;
    assert_eq!(done["status"], "succeeded", "{done}");
    assert_eq!(done["progress"], 1.0);
    // Exactly what the CLI's engine gives for the same input.
    let direct = engine_answer(&table, 8);
    assert_eq!(done["result"]["alpha_opt"].as_f64(), direct.alpha_opt);
    assert_eq!(done["summary"]["alpha_opt"].as_f64(), direct.alpha_opt);
    assert_eq!(done["summary"]["mean_flow"].as_f64(), direct.mean_flow);
    let truth = phantom::alpha(500.0);
    assert!((direct.alpha_opt.unwrap() / truth - 1.0).abs() < 0.01);

    conditional_get(&app, &id).await;
    flow_field_is_its_own(&app, &id, &done, &direct).await;
    plots_are_svg(&app, &id, &done).await;
    curves_csv(&app, &id, &direct).await;
    listing(&app, &id, &body).await;
    finished_job_is_deleted(&app, &id).await;
}

/// Conditional GET: unchanged -> 304 without a body.
async fn conditional_get(app: &App, id: &str) {
    let full = app.get("/v1/analyses/{id}", &[id]).await;
    let tag = full.headers["etag"].to_str().unwrap().to_owned();
    let again = app
        .client
        .get(format!("{}/v1/analyses/{id}", app.base))
        .header("if-none-match", &tag)
        .send()
        .await
        .unwrap();
    assert_eq!(again.status(), 304);
    assert!(again.text().await.unwrap().is_empty());
}

/// The flow field is a resource of its own, not in `result`: exactly
/// the engine's.
async fn flow_field_is_its_own(app: &App, id: &str, done: &Value, direct: &Reconstruction) {
    let curves = direct.curves.as_ref().unwrap();
    assert!(done["result"]["curves"]["t_s"].is_array());
    assert!(
        done["result"]["curves"].get("flow_field_cm3_s").is_none(),
        "the flow field is linked, not inlined"
    );
    assert_eq!(
        done["links"]["flow_field"],
        format!("/v1/analyses/{id}/flow-field")
    );
    let field = app.get("/v1/analyses/{id}/flow-field", &[id]).await;
    assert_eq!(field.status, 200, "{}", field.text);
    let field = field.json();
    let q: Vec<Vec<f64>> = serde_json::from_value(field["flow_field_cm3_s"].clone()).unwrap();
    assert_eq!(q, curves.flow_field_cm3_s);
    let t: Vec<f64> = serde_json::from_value(field["t_s"].clone()).unwrap();
    assert_eq!(t, curves.t_s);
    let x: Vec<f64> = serde_json::from_value(field["positions_cm"].clone()).unwrap();
    assert_eq!(x, curves.positions_cm);
    assert!(
        done["links"].get("contours").is_none(),
        "no images, no contours"
    );
    let none = app.get("/v1/analyses/{id}/contours", &[id]).await;
    assert_eq!(none.status, 404, "{}", none.text);
}

/// Every listed plot is an SVG.
async fn plots_are_svg(app: &App, id: &str, done: &Value) {
    let plots = done["links"]["plots"].as_object().unwrap().clone();
    assert_eq!(plots.len(), ctaflow::report::plots::PLOTS.len());
    for (name, url) in &plots {
        let r = app
            .get("/v1/analyses/{id}/plots/{name}.svg", &[id, name])
            .await;
        assert_eq!(r.status, 200, "{name}: {}", r.text);
        assert_eq!(r.content_type(), "image/svg+xml");
        assert!(r.text.starts_with("<svg"), "{name}");
        assert_eq!(
            url.as_str().unwrap(),
            format!("/v1/analyses/{id}/plots/{name}.svg")
        );
    }
    let r = app
        .get("/v1/analyses/{id}/plots/{name}.svg", &[id, "pie_chart"])
        .await;
    assert_eq!(r.status, 404);
}

/// CSV: a header and one row per time sample.
async fn curves_csv(app: &App, id: &str, direct: &Reconstruction) {
    let csv = app.get("/v1/analyses/{id}/curves.csv", &[id]).await;
    assert_eq!(csv.status, 200);
    assert!(csv.content_type().starts_with("text/csv"));
    let lines: Vec<&str> = csv.text.lines().collect();
    assert!(
        lines[0].starts_with("t_s,inlet_flow_cm3_s,flow_cm3_s_at_1cm"),
        "{}",
        lines[0]
    );
    assert_eq!(lines.len(), 1 + direct.curves.as_ref().unwrap().t_s.len());
    let first: Vec<f64> = lines[1]
        .split(',')
        .take(2)
        .map(|v| v.parse().unwrap())
        .collect();
    assert_eq!(
        first[1],
        direct.curves.as_ref().unwrap().inlet_flow_cm3_s[0]
    );
}

/// Listing: newest first, filter, pagination.
async fn listing(app: &App, id: &str, body: &Value) {
    let mut ids = vec![id.to_owned()];
    for _ in 0..2 {
        ids.push(
            app.post_json_again(body).await.json()["id"]
                .as_str()
                .unwrap()
                .to_owned(),
        );
    }
    for i in &ids {
        app.wait_done(i, Duration::from_secs(30)).await;
    }
    let page1 = app
        .send(
            Method::GET,
            "/v1/analyses",
            &[],
            "?limit=2&status=succeeded",
            None,
            None,
        )
        .await
        .json();
    let got: Vec<&str> = page1["items"]
        .as_array()
        .unwrap()
        .iter()
        .map(|v| v["id"].as_str().unwrap())
        .collect();
    assert_eq!(got, vec![ids[2].as_str(), ids[1].as_str()]);
    let cursor = page1["next_cursor"].as_str().unwrap();
    let page2 = app
        .send(
            Method::GET,
            "/v1/analyses",
            &[],
            &format!("?limit=2&cursor={cursor}"),
            None,
            None,
        )
        .await
        .json();
    assert_eq!(page2["items"][0]["id"], ids[0].as_str());
    assert!(page2["next_cursor"].is_null());
    let queued = app
        .send(
            Method::GET,
            "/v1/analyses",
            &[],
            "?status=queued",
            None,
            None,
        )
        .await
        .json();
    assert!(queued["items"].as_array().unwrap().is_empty());
}

/// A finished job cannot be canceled; it can be deleted, and then it is gone.
async fn finished_job_is_deleted(app: &App, id: &str) {
    let r = app.cancel(id).await;
    assert_eq!(r.status, 409);
    let r = app.delete(id).await;
    assert_eq!(r.status, 204, "{}", r.text);
    assert_eq!(app.get("/v1/analyses/{id}", &[id]).await.status, 404);
    let r = app.delete(id).await;
    assert_eq!(r.status, 404);
}

/// Duplicate posts, on the store in `db` (PostgreSQL) or SQLite.
pub async fn posted_twice_on(db: Option<&str>) {
    let data = temp_dir("duplicates");
    let mut app = App::start_on(db, &data, &["--workers", "0"]);
    let body = request_body(&small_table(), json!({"harmonics": 4}));
    let first = app.post_json(&body).await;
    assert_eq!(first.status, 202, "{}", first.text);
    let id = first.json()["id"].as_str().unwrap().to_owned();
    let again = app.post_json(&body).await;
    assert_eq!(again.status, 200, "{}", again.text);
    assert_eq!(again.json()["id"], id.as_str());
    assert_eq!(again.json()["status"], "queued");
    assert_eq!(again.headers["location"], format!("/v1/analyses/{id}"));
    let other = app
        .post_json(&request_body(&small_table(), json!({"harmonics": 5})))
        .await;
    assert_eq!(other.status, 202);
    let forced = app.post_json_again(&body).await;
    assert_eq!(forced.status, 202, "{}", forced.text);
    assert_ne!(forced.json()["id"], id.as_str());
    // Eight identical posts at once: still the one job.
    let posts: Vec<_> = (0..8).map(|_| app.post_json(&body)).collect();
    for r in futures_util::future::join_all(posts).await {
        assert_eq!((r.status, r.json()["id"].clone()), (200, json!(id)));
    }
    // Once the first has finished, the same request is a new analysis.
    app.terminate();
    let app = App::start_on(db, &data, &["--workers", "1"]);
    app.wait_done(&id, Duration::from_secs(60)).await;
    app.wait_done(
        forced.json()["id"].as_str().unwrap(),
        Duration::from_secs(60),
    )
    .await;
    let later = app.post_json(&body).await;
    assert_eq!(later.status, 202, "{}", later.text);
    assert_ne!(later.json()["id"], id.as_str());
}
