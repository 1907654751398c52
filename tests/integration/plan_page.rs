//! The dashboard's "Plan a protocol" in a real headless Chromium against the
//! real server: a protocol entered gives the server's own plan in words and
//! the SD-against-length plot; a value no scanner has is said beside its
//! field; "What can this study give?" fills the form from a stored study.
//! Screenshots: target/e2e/dashboard-plan.png, dashboard-plan-study.png.

use reqwest::Method;
use serde_json::{Value, json};

use ctaflow::phantom::render::{RenderSpec, Renderer};
use ctaflow::phantom::tube::PhantomSpec;

use crate::support::app::{App, temp_dir};
use crate::support::browser::Driver;
use crate::support::peers::peer;
use crate::support::studies::stow;

#[tokio::test]
async fn the_dashboard_plans_a_protocol_and_a_stored_study() {
    if peer("chromium").is_none() || peer("chromedriver").is_none() {
        return;
    }
    let driver = Driver::start().await;
    let app = App::start(&["--workers", "1", "--api-tokens", "plan-token"]);
    driver.goto(&format!("{}/", app.base)).await;
    driver.type_into("#token", "plan-token").await;
    driver.click("#token-form button").await;

    // The protocol at 5 m/s: the page's answer is the server's.
    driver
        .script("document.getElementById('plan-wave-speed').value = '5';")
        .await;
    driver.click("#plan-submit").await;
    driver
        .wait_for(
            "!document.getElementById('plan-answer').hidden && document.getElementById('plan-summary').textContent.length > 0",
            "the plan's answer",
        )
        .await;
    let protocol = json!({
        "length_cm": 25, "phases": 10, "temporal_window_s": 0.15,
        "slice_thickness_mm": 1, "slice_spacing_mm": 1, "pixel_mm": 0.7,
        "noise_hu": 20, "heart_rate_bpm": 60, "wave_speed_m_s": 5, "lumen_hu": 350
    });
    let plan = post_plan(&app, &protocol).await;
    assert_eq!(
        driver.text("plan-summary").await,
        plan["summary"].as_str().unwrap()
    );
    let dots = driver
        .script(
            "const s = document.getElementById('plan-length-plot'); \
             return [s.querySelectorAll('circle').length, s.querySelectorAll('circle.plan-own').length, \
                     s.querySelector('circle.plan-own title').textContent];",
        )
        .await;
    let points = plan["by_length"].as_array().unwrap().len();
    assert_eq!(dots[0], json!(points), "{dots}");
    assert_eq!(dots[1], json!(1), "{dots}");
    let sd = 100.0 * plan["wave_speed_sd"].as_f64().unwrap();
    assert!(
        dots[2]
            .as_str()
            .unwrap()
            .starts_with(&format!("25 cm: SD {sd:.1} %")),
        "{dots} against {sd}"
    );
    driver
        .element_screenshot("#plan-answer", "dashboard-plan.png")
        .await;

    // A value no scanner has: said beside its field.
    driver
        .script("document.getElementById('plan-phases').value = '2';")
        .await;
    driver.click("#plan-submit").await;
    driver
        .wait_for(
            "document.getElementById('plan-phases-error').textContent.includes('phases')",
            "the refusal beside the phases",
        )
        .await;

    // A stored study: its protocol fills the form, and where each value came from is listed.
    let uid = store_a_study(&app).await;
    driver
        .wait_for(
            "document.querySelector('#studies button.review') !== null",
            "the study listed",
        )
        .await;
    driver.click("#studies button.review").await;
    driver
        .wait_for(
            "!document.getElementById('study-viewer').hidden",
            "the study viewer",
        )
        .await;
    driver.click("#sv-plan").await;
    driver
        .wait_for(
            "!document.getElementById('plan-read-from').hidden && document.getElementById('plan-phases').value === '10'",
            "the study's protocol in the form",
        )
        .await;
    let stored = app
        .get("/v1/studies/{study_uid}/plan", &[&uid])
        .await
        .json();
    assert_eq!(
        driver.text("plan-summary").await,
        stored["plan"]["summary"].as_str().unwrap()
    );
    let listed = driver
        .script("return document.getElementById('plan-read-from').children.length;")
        .await;
    assert_eq!(
        listed,
        json!(stored["read_from"].as_object().unwrap().len())
    );
    driver.screenshot("dashboard-plan-study.png").await;
}

async fn post_plan(app: &App, protocol: &Value) -> Value {
    let r = app
        .send(
            Method::POST,
            "/v1/plan",
            &[],
            "",
            Some(("application/json", serde_json::to_vec(protocol).unwrap())),
            app.token.as_deref(),
        )
        .await;
    assert_eq!(r.status, 200, "{}", r.text);
    r.json()
}

/// A small rendered study of 10 phases, stored; its UID.
async fn store_a_study(app: &App) -> String {
    let table = PhantomSpec {
        phases: 10,
        segment_length_cm: 6.0,
        temporal_window_s: 0.1,
        ..PhantomSpec::default()
    }
    .build()
    .expect("phantom")
    .table;
    let r = Renderer::new(&RenderSpec::default(), &table).expect("renderer");
    let dir = temp_dir("plan-page");
    let files: Vec<Vec<u8>> = r
        .write_study(&dir)
        .expect("write the study")
        .iter()
        .map(|p| std::fs::read(p).unwrap())
        .collect();
    for chunk in files.chunks(200) {
        let res = stow(app, chunk).await;
        assert_eq!(res.status, 200, "{}", res.text);
    }
    r.study().study_uid()
}
