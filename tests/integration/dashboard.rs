//! The dashboard in a real headless Chromium (through chromedriver's W3C
//! WebDriver API) against the real server: enter the token, upload an area
//! table, watch the job succeed, see the figures and the plots render. The
//! screenshot is kept in target/e2e/dashboard.png.

use std::path::Path;
use std::time::{Duration, Instant};

use serde_json::{Value, json};

use ctaflow::phantom::render::Renderer;

use crate::support::app::{App, temp_dir};
use crate::support::browser::Driver;
use crate::support::peers::peer;
use crate::support::phantom;

/// Parses a number as the dashboard shows it: "1.23", "4.99 × 10⁵".
fn shown_number(s: &str) -> f64 {
    let Some((m, e)) = s.split_once(" × 10") else {
        return s
            .trim()
            .parse()
            .unwrap_or_else(|_| panic!("not a number: {s}"));
    };
    let digits: String = e
        .chars()
        .map(|c| match c {
            '⁻' => '-',
            c => "⁰¹²³⁴⁵⁶⁷⁸⁹"
                .chars()
                .position(|d| d == c)
                .map_or(c, |d| char::from(b'0' + d as u8)),
        })
        .collect();
    m.trim().parse::<f64>().unwrap() * 10f64.powi(digits.parse().unwrap())
}

/// The smallest text of the detail view's plots as displayed, in CSS px.
const SMALLEST_PLOT_TEXT: &str = "(() => { const svgs = [...document.querySelectorAll('#detail .plots svg')]; \
     if (svgs.length < 7) return null; let min = 1e9; for (const s of svgs) { \
     const k = s.getBoundingClientRect().width / s.viewBox.baseVal.width; \
     for (const t of s.querySelectorAll('text')) min = Math.min(min, parseFloat(t.getAttribute('font-size')) * k); } \
     return min; })()";

/// Posts a slow job, sees it running with its stage and progress in the
/// list, cancels it from its detail view and sees it canceled in the list.
/// The job runs for seconds only (the engine is fast, the list refreshes
/// every 2 s), so an attempt the job outran is made again, up to 5 times.
async fn cancel_a_running_job(driver: &Driver, app: &App) {
    let mut outran = Vec::new();
    for _ in 0..5 {
        let slow = app.post_json(&crate::support::phantom::slow_job()).await;
        assert_eq!(slow.status, 202, "{}", slow.text);
        let id = slow.json()["id"].as_str().unwrap().to_owned();
        let status =
            || async { app.get("/v1/analyses/{id}", &[&id]).await.json()["status"].clone() };
        let row = format!(
            "(() => {{ const r = document.querySelector(\"#analyses tr[data-id='{id}']\"); \
             return r ? [r.children[3].textContent, !!r.querySelector('progress')] : null; }})()"
        );
        let start = Instant::now();
        let running = loop {
            let shown = driver.script(&format!("return {row};")).await;
            if shown[1] == json!(true) {
                break Some(shown[0].clone());
            }
            let now = status().await;
            if now == "succeeded" {
                break None;
            }
            assert!(
                start.elapsed() < Duration::from_secs(90),
                "no running job with progress in the list after 90 s: the row shows {shown}, the job is {now}"
            );
            tokio::time::sleep(Duration::from_millis(100)).await;
        };
        let Some(running) = running else {
            outran.push("the list");
            continue;
        };
        assert!(
            running.as_str().unwrap().starts_with("running: "),
            "{running}"
        );
        driver.goto(&format!("{}/#/analyses/{id}", app.base)).await;
        let start = Instant::now();
        loop {
            let shown = driver
                .script("return !document.getElementById('cancel').hidden;")
                .await;
            if shown == json!(true) || status().await == "succeeded" {
                break;
            }
            assert!(
                start.elapsed() < Duration::from_secs(90),
                "no cancel button for a running job"
            );
            tokio::time::sleep(Duration::from_millis(100)).await;
        }
        if status().await == "succeeded" {
            outran.push("the cancel button");
            continue;
        }
        driver.click("#cancel").await;
        let start = Instant::now();
        let end = loop {
            let now = status().await;
            if now == "canceled" || now == "succeeded" {
                break now;
            }
            assert!(
                start.elapsed() < Duration::from_secs(30),
                "the job is {now} 30 s after cancel"
            );
            tokio::time::sleep(Duration::from_millis(50)).await;
        };
        if end == "succeeded" {
            outran.push("the click");
            continue;
        }
        driver
            .wait_for(
                &format!(
                    "(() => {{ const r = document.querySelector(\"#analyses tr[data-id='{id}']\"); \
                     return r && r.children[3].textContent === 'canceled'; }})()"
                ),
                "the job canceled",
            )
            .await;
        return;
    }
    panic!("the slow job finished before it was canceled, every time (before {outran:?})");
}

#[tokio::test]
async fn dashboard_uploads_a_table_and_shows_figures_and_plots() {
    if peer("chromium").is_none() || peer("chromedriver").is_none() {
        return;
    }
    let driver = Driver::start().await;
    let app = App::start(&["--workers", "1", "--api-tokens", "dash-token"]);
    let dir = temp_dir("dashboard");
    let table = dir.join("table.json");
    std::fs::write(
        &table,
        serde_json::to_vec(&phantom::table(500.0, 20)).unwrap(),
    )
    .unwrap();
    let csv = dir.join("table.csv");
    std::fs::write(&csv, "phase,position_cm,area_cm2\n0,0,4\n").unwrap();

    // One browser session through the steps, in order: each step starts
    // where the one before left the dashboard.
    sign_in(&driver, &app).await;
    let table_id = upload_a_table(&driver, &app, &table, &csv).await;
    every_plot_reads_on_a_laptop_and_a_tablet(&driver).await;
    the_verdict_leads_and_colours_the_list(&driver).await;
    a_measured_segment_reads_in_a_clinicians_order(&driver, &app).await;
    cancel_a_running_job(&driver, &app).await;
    let renderer = upload_and_analyse_a_study(&driver, &dir).await;
    let study_id = browse_the_slices(&driver).await;
    reopen_by_url_and_compare(&driver, &app, &table_id, &study_id).await;
    analyse_from_a_placed_seed(&driver, &renderer).await;
    delete_an_analysis(&driver, &app, &table_id).await;
}

/// No token, then a wrong one: each said beside the token field.
async fn sign_in(driver: &Driver, app: &App) {
    driver.goto(&format!("{}/", app.base)).await;
    driver
        .wait_for(
            "document.getElementById('token-error').textContent.includes('needs an API token')",
            "the missing-token message",
        )
        .await;
    submit_token(
        driver,
        "wrong-token",
        "document.getElementById('token-error').textContent.includes('refused this token')",
        "the wrong-token message",
    )
    .await;
    driver
        .script("document.getElementById('token').value = '';")
        .await;
    submit_token(
        driver,
        "dash-token",
        "document.getElementById('token-error').textContent === ''",
        "the token accepted",
    )
    .await;
}

/// Types `token` into the sign-in form, submits it and waits for `check`.
async fn submit_token(driver: &Driver, token: &str, check: &str, what: &str) {
    driver.type_into("#token", token).await;
    driver.click("#token-form button").await;
    driver.wait_for(check, what).await;
}

/// Presses Upload and waits for `check`.
async fn upload_and_wait(driver: &Driver, check: &str, what: &str) {
    driver.click("#upload").await;
    driver.wait_for(check, what).await;
}

/// Presses Upload and waits for the error beside `field` that says `says`.
async fn upload_refused(driver: &Driver, field: &str, says: &str) {
    let check = format!("document.getElementById('{field}-error').textContent.includes('{says}')");
    let what = format!("the {field} error beside its field");
    upload_and_wait(driver, &check, &what).await;
}

/// A CSV without its heart rate, and an option the server refuses: the
/// errors stand beside the fields at fault.
/// Returns the analysis id.
async fn upload_a_table(driver: &Driver, app: &App, table: &Path, csv: &Path) -> String {
    driver.type_into("#table-file", csv.to_str().unwrap()).await;
    upload_refused(driver, "heart-rate", "heart rate").await;
    driver
        .type_into("#table-file", table.to_str().unwrap())
        .await;
    driver.type_into("#options", r#"{"harmonics": 99}"#).await;
    upload_refused(driver, "options", "options.harmonics").await;
    driver
        .script("document.getElementById('options').value = '';")
        .await;
    driver.type_into("#options", r#"{"harmonics": 8}"#).await;
    upload_and_wait(
        driver,
        "[...document.querySelectorAll('#analyses td')].some(td => td.textContent === 'done')",
        "a finished analysis in the list",
    )
    .await;
    driver
        .wait_for("document.getElementById('alpha-opt') && document.getElementById('alpha-opt').textContent.length > 1", "alpha_opt in the detail view")
        .await;
    let alpha = shown_number(&driver.text("alpha-opt").await);
    assert!(
        (alpha / phantom::alpha(500.0) - 1.0).abs() < 0.01,
        "dashboard shows alpha_opt {alpha}"
    );
    let stroke = shown_number(&driver.text("stroke-volume").await);
    assert!(
        (stroke - 80.0).abs() < 1.0,
        "stroke volume {stroke} ml (mean flow x R-R = 80 ml)"
    );
    let table_id = driver
        .script("return location.hash.split('/').pop();")
        .await
        .as_str()
        .unwrap()
        .to_owned();
    // Kotin's condition in words, never a bare sign (null is "not evaluated").
    let kotin = app.get("/v1/analyses/{id}", &[&table_id]).await.json()["result"]["kotin"].clone();
    let want = match kotin.as_bool() {
        Some(true) => "holds (−A·C > 0 for all t)",
        Some(false) => "does not hold",
        None => "not evaluated (no answer)",
    };
    assert_eq!(driver.text("kotin").await, want);
    table_id
}

/// Every plot inline, its smallest text at least 12 px as displayed on
/// a laptop and on a tablet.
async fn every_plot_reads_on_a_laptop_and_a_tablet(driver: &Driver) {
    let laptop = driver
        .wait_for(SMALLEST_PLOT_TEXT, "seven inline plots")
        .await;
    assert!(
        laptop.as_f64().unwrap() >= 12.0,
        "smallest plot text {laptop} px at 1280 px"
    );
    driver.window_width(768).await;
    let tablet = driver
        .wait_for(SMALLEST_PLOT_TEXT, "the plots at tablet width")
        .await;
    let geometry = driver
        .script(
            "return [window.innerWidth, document.querySelector('#plots svg').getBoundingClientRect().width, \
             document.getElementById('detail').getBoundingClientRect().width];",
        )
        .await;
    assert!(
        tablet.as_f64().unwrap() >= 12.0,
        "smallest plot text {tablet} px at 768 px: {geometry}"
    );
    driver.screenshot("dashboard-tablet.png").await;
    driver.window_width(1280).await;
    // Selecting a plot enlarges it.
    driver.click("#plots .plot-button").await;
    let sizes = driver
        .wait_for(
            "document.getElementById('plot-dialog').open && \
             [document.querySelector('#plot-dialog-body svg').getBoundingClientRect().width, \
              document.querySelector('#plots svg').getBoundingClientRect().width]",
            "the enlarged plot",
        )
        .await;
    assert!(
        sizes[0].as_f64().unwrap() > 1.3 * sizes[1].as_f64().unwrap(),
        "enlarged {sizes}"
    );
    driver.screenshot("dashboard-plot.png").await;
    driver.click("#plot-dialog-close").await;
    driver
        .wait_for(
            "!document.getElementById('plot-dialog').open",
            "the dialog closed",
        )
        .await;
    let robust = driver.text("robust-wave-speed").await;
    assert!(
        robust.contains('('),
        "robust wave speed with its interval: {robust}"
    );
}

/// The verdict leads the detail view; the list shows it apart from the
/// job's status, coloured by the verdict alone.
async fn the_verdict_leads_and_colours_the_list(driver: &Driver) {
    let shown = driver
        .script(
            "return [document.getElementById('verdict').textContent, \
             [...document.querySelectorAll('#analyses td')].filter(td => td.className.startsWith('vd-')) \
             .map(td => td.className + ':' + td.textContent)];",
        )
        .await;
    let headline = shown[0].as_str().unwrap();
    assert!(headline.starts_with("Flow "), "verdict headline: {shown}");
    let cells = shown[1].as_array().unwrap();
    assert!(!cells.is_empty(), "no verdict in the list: {shown}");
    for c in cells {
        let c = c.as_str().unwrap();
        let ok = matches!(
            c,
            "vd-measured:measured"
                | "vd-bounded_by_priors:set by priors"
                | "vd-not_measurable:not measurable"
        );
        assert!(ok, "verdict cell {c}");
    }
    let csv = driver
        .script("return document.getElementById('download-csv').href;")
        .await;
    assert!(csv.as_str().unwrap().starts_with("blob:"));
}

/// The sections of the detail view from the top, by where they are drawn.
const SECTION_ORDER: &str = "['verdict', 'measured-figures', 'inlet-plot', 'plots', 'paper-section', 'details-section'] \
     .map((id) => [id, document.getElementById(id).getBoundingClientRect().top])";

/// A 25 cm segment the robust method measures (the windowed tube with
/// area noise): the verdict, the measured figures with their intervals and
/// what is prior, the inlet flow with its band, the other plots, all drawn,
/// then the paper's method folded (it does not identify alpha here) and
/// the details folded.
async fn a_measured_segment_reads_in_a_clinicians_order(driver: &Driver, app: &App) {
    let table = ctaflow::phantom::tube::PhantomSpec {
        segment_length_cm: 25.0,
        temporal_window_s: 0.1,
        noise_cm2: 0.003,
        ..Default::default()
    }
    .build()
    .unwrap()
    .table;
    let body = json!({"areas": table, "options": {"cardiac_output_l_min": 4.8}});
    let id = app.post_json(&body).await.json()["id"]
        .as_str()
        .unwrap()
        .to_owned();
    let done = app.wait_done(&id, Duration::from_secs(60)).await;
    assert_eq!(
        done["result"]["verdict"]["verdict"], "measured",
        "{}",
        done["result"]["verdict"]
    );
    // The title shows the id's first 8 and last 4 characters; ids made in
    // the same second share the first 8.
    let tail = &id[id.len() - 4..];
    let and = format!(
        " && document.getElementById('detail-title').textContent.includes('{tail}') \
         && document.querySelectorAll('#inlet-plot svg, #plots svg').length === 4"
    );
    open_analysis(
        driver,
        app,
        &id,
        &and,
        "the measured analysis with its plots",
    )
    .await;
    let order = driver.script(&format!("return {SECTION_ORDER};")).await;
    let tops: Vec<f64> = order
        .as_array()
        .unwrap()
        .iter()
        .map(|p| p[1].as_f64().unwrap())
        .collect();
    assert!(
        tops.windows(2).all(|w| w[0] < w[1]),
        "sections out of order: {order}"
    );
    let state = driver
        .script(
            "return [document.getElementById('paper-section').open, \
             document.getElementById('details-section').open, \
             document.querySelectorAll('#inlet-plot .no-plot, #plots .no-plot').length, \
             document.getElementById('paper-state').textContent];",
        )
        .await;
    assert_eq!(state[0], false, "the paper's section is open: {state}");
    assert_eq!(state[1], false, "the details are open: {state}");
    assert_eq!(state[2], 0, "a plot of the page is not drawn: {state}");
    let pwv = driver.text("measured-pwv").await;
    assert!(pwv.contains("(90 %: ") && pwv.contains("measured"), "{pwv}");
    let peak = driver.text("measured-peak").await;
    assert!(
        peak.contains("(90 %: ")
            && peak.contains("(prior)")
            && peak.contains("pulsatile (measured)"),
        "{peak}"
    );
    assert!(driver.text("measured-backward").await.contains("(90 %: "));
    let stroke = driver.text("measured-stroke-volume").await;
    assert!(
        stroke.contains("prior: cardiac output 4.80 l/min"),
        "{stroke}"
    );
    driver.screenshot("dashboard-measured.png").await;
    // Unfolded on request: I(alpha) drawn, and in place of the phase
    // picture and P(t), which only the paper's flow curves give, why it
    // has none here; no "Not drawn" box.
    driver.click("#paper-section summary").await;
    let why = driver
        .wait_for(
            "document.getElementById('paper-section').open && \
             document.querySelectorAll('#paper-plots svg').length === 1 && \
             document.querySelectorAll('#paper-plots .no-plot').length === 0 && \
             document.getElementById('paper-why') && document.getElementById('paper-why').textContent",
            "the paper's section unfolded",
        )
        .await;
    assert!(
        why.as_str().unwrap().contains("gives no flow curves here"),
        "{why}"
    );
    driver
        .script("document.getElementById('paper-section').scrollIntoView();")
        .await;
    driver
        .element_screenshot("#paper-section", "dashboard-paper-section.png")
        .await;
}

/// A study: first one file of it (incomplete, so Analyse is disabled
/// and says why), then the zip of all, with the upload's percentage.
/// Returns the rendered phantom the study was written from.
async fn upload_and_analyse_a_study(driver: &Driver, dir: &Path) -> Renderer {
    let study_dir = dir.join("study");
    let renderer = ctaflow::phantom::render::Renderer::new(
        &ctaflow::phantom::render::RenderSpec::default(),
        &crate::support::fixtures::phantom_table(10),
    )
    .unwrap();
    let files = renderer.write_study(&study_dir).unwrap();
    let zip_path = dir.join("study.zip");
    {
        let mut z = zip::ZipWriter::new(std::fs::File::create(&zip_path).unwrap());
        let options = zip::write::SimpleFileOptions::default()
            .compression_method(zip::CompressionMethod::Stored);
        for f in &files {
            z.start_file(f.file_name().unwrap().to_string_lossy(), options)
                .unwrap();
            std::io::copy(&mut std::fs::File::open(f).unwrap(), &mut z).unwrap();
        }
        z.finish().unwrap();
    }
    driver
        .type_into("#study-file", files[0].to_str().unwrap())
        .await;
    driver.click("#study-upload").await;
    let disabled = driver
        .wait_for(
            "(() => { const b = document.querySelector('#studies button.analyse'); \
             return b && b.disabled ? b.title : null; })()",
            "Analyse disabled for the incomplete study",
        )
        .await;
    assert!(
        disabled.as_str().unwrap().starts_with("Not yet: "),
        "{disabled}"
    );
    driver
        .script(
            "window.progressSeen = []; new MutationObserver(() => \
             window.progressSeen.push(document.getElementById('study-progress').value)) \
             .observe(document.getElementById('study-progress'), {attributes: true}); \
             document.getElementById('study-file').value = '';",
        )
        .await;
    driver
        .type_into("#study-file", zip_path.to_str().unwrap())
        .await;
    driver.click("#study-upload").await;
    driver
        .wait_for(
            "document.getElementById('study-report').textContent.includes('complete with 10 phases')",
            "the upload report",
        )
        .await;
    let seen = driver.script("return window.progressSeen;").await;
    let seen: Vec<f64> = seen
        .as_array()
        .unwrap()
        .iter()
        .filter_map(Value::as_f64)
        .collect();
    assert_eq!(seen.last().copied(), Some(100.0), "{seen:?}");
    assert!(seen.windows(2).all(|w| w[0] <= w[1]), "{seen:?}");
    assert_eq!(driver.text("study-progress-text").await, "Uploaded: 100 %");
    // Labelled by what a person recognises, and now ready.
    let row = driver
        .wait_for(
            "(() => { const r = document.querySelector('#studies tbody tr'); \
             const b = r && r.querySelector('button.analyse'); \
             return b && !b.disabled ? [...r.children].map(c => c.textContent) : null; })()",
            "the complete study in the list",
        )
        .await;
    assert_eq!(row[0], "4D CTA aorta, synthetic tube, 2026-01-01", "{row}");
    assert_eq!(row[1], "2026-01-01", "{row}");
    assert_eq!(
        (row[2].as_str(), row[3].as_str(), row[4].as_str()),
        (Some("10"), Some("10"), Some("60")),
        "{row}"
    );
    driver.click("#studies button.analyse").await;
    driver
        .wait_for(
            "document.getElementById('detail-title').textContent.endsWith('done') && document.getElementById('seed') !== null",
            "the study analysis' detail",
        )
        .await;
    let seed = driver
        .script("return document.getElementById('seed').parentElement.textContent;")
        .await;
    assert!(seed.as_str().unwrap().contains("automatic"), "{seed}");
    assert_eq!(
        driver.text("study-link").await,
        "Study: 4D CTA aorta, synthetic tube, 2026-01-01"
    );
    // And back: the study's row links to its latest analysis.
    let here = driver.script("return location.hash;").await;
    driver
        .wait_for(
            &format!(
                "(() => {{ const l = document.querySelector('#studies a.latest'); return l && l.getAttribute('href') === {here}; }})()"
            ),
            "the study's link to its analysis",
        )
        .await;
    renderer
}

/// The slice browser: the contour on the slice, a scale bar and the
/// patient directions (axial: anterior up, the patient's left on the right).
/// Returns the study analysis' id.
async fn browse_the_slices(driver: &Driver) -> String {
    driver
        .wait_for(
            "(() => { const i = document.getElementById('slice-img'); return i.complete && i.naturalWidth === 128; })()",
            "the slice with its contour",
        )
        .await;
    let overlay = driver
        .wait_for(
            "document.getElementById('scale-label').textContent && \
             ['orient-top', 'orient-right', 'orient-bottom', 'orient-left', 'scale-label'] \
             .map(id => document.getElementById(id).textContent)",
            "the orientation labels and the scale bar",
        )
        .await;
    assert_eq!(
        overlay.as_array().unwrap()[..4],
        [json!("A"), json!("L"), json!("P"), json!("R")],
        "{overlay}"
    );
    assert!(overlay[4].as_str().unwrap().ends_with(" mm"), "{overlay}");
    // The scale bar is as long as its label says, at the slice's spacing.
    let bar = driver
        .script(
            "return [document.getElementById('scale-bar').getBoundingClientRect().width, \
             document.getElementById('slice-img').getBoundingClientRect().width];",
        )
        .await;
    let mm: f64 = overlay[4]
        .as_str()
        .unwrap()
        .trim_end_matches(" mm")
        .parse()
        .unwrap();
    let (bar_px, img_px) = (bar[0].as_f64().unwrap(), bar[1].as_f64().unwrap());
    let spacing = ctaflow::phantom::render::RenderSpec::default().pixel_spacing_mm;
    let want = mm / (spacing * 128.0) * img_px;
    assert!(
        (bar_px / want - 1.0).abs() < 0.02,
        "scale bar {bar_px} px, want {want}"
    );
    let before = driver
        .script("return [document.getElementById('slice-img').src, document.getElementById('phase-value').textContent];")
        .await;
    driver
        .script(
            "const r = document.getElementById('phase-range'); r.value = '5'; \
             r.dispatchEvent(new Event('input'));",
        )
        .await;
    let after = driver
        .wait_for(
            &format!(
                "(() => {{ const i = document.getElementById('slice-img'); \
                 return i.src !== {} && i.complete ? document.getElementById('phase-value').textContent : null; }})()",
                before[0]
            ),
            "another phase in the slice browser",
        )
        .await;
    driver
        .wait_for(
            "(() => { const i = document.getElementById('straight-img'); return i.complete && i.naturalWidth === 81 && \
             document.getElementById('straight-caption').textContent.startsWith('Phase 50 %'); })()",
            "the straightened view of that phase",
        )
        .await;
    assert!(
        after.as_str().unwrap().starts_with("50 % of R-R"),
        "{after} (was {})",
        before[1]
    );
    let status = driver.text("status").await;
    assert!(!status.starts_with("Cannot"), "the status line: {status}");
    driver.screenshot("dashboard.png").await;
    driver
        .element_screenshot("#segmentation", "dashboard-slices.png")
        .await;
    driver
        .script("return location.hash.split('/').pop();")
        .await
        .as_str()
        .unwrap()
        .to_owned()
}

/// Opens the analysis `id` by its URL and waits for its detail view's
/// title, and for `and` (a further condition, `" && …"`, or `""`).
async fn open_analysis(driver: &Driver, app: &App, id: &str, and: &str, what: &str) {
    driver.goto(&format!("{}/#/analyses/{id}", app.base)).await;
    let title = format!(
        "document.getElementById('detail-title').textContent.includes('{}')",
        &id[..8]
    );
    driver.wait_for(&format!("{title}{and}"), what).await;
}

/// The URL opens the analysis after a reload.
async fn reopen_by_url_and_compare(driver: &Driver, app: &App, table_id: &str, study_id: &str) {
    open_analysis(
        driver,
        app,
        table_id,
        "",
        "the analysis opened from its URL",
    )
    .await;

    // The inlet flows of two analyses, overlaid.
    for id in [&table_id, &study_id] {
        driver
            .click(&format!("#analyses tr[data-id='{id}'] .compare-box"))
            .await;
    }
    let compared = driver
        .wait_for(
            "document.getElementById('compare-legend').children.length === 2 && \
             [document.querySelectorAll('#compare-plot polyline').length, \
              [...document.getElementById('compare-legend').children].map(li => li.textContent)]",
            "the comparison",
        )
        .await;
    assert!(compared[0].as_u64().unwrap() >= 1, "{compared}");
    assert!(
        compared[1].to_string().contains(&table_id[..8]),
        "{compared}"
    );
    driver.screenshot("dashboard-compare.png").await;
    let status = driver.text("status").await;
    assert!(!status.starts_with("Cannot"), "the status line: {status}");
}

/// Review the study, place the seed on the aorta where the phantom has
/// it, and analyse 8 cm from there: the analysis starts at that seed.
async fn analyse_from_a_placed_seed(driver: &Driver, renderer: &Renderer) {
    let seed = renderer.seed_mm();
    driver.click("#studies button.review").await;
    driver
        .wait_for(
            "(() => { const i = document.getElementById('sv-img'); return !document.getElementById('study-viewer').hidden && i.complete && i.naturalWidth === 128; })()",
            "the study viewer",
        )
        .await;
    driver
        .script(&format!(
            "const v = review.view; const seed = {seed:?}; let best = 0; \
             v.slice_positions_mm.forEach((p, k) => {{ if (Math.abs(p[2] - seed[2]) < Math.abs(v.slice_positions_mm[best][2] - seed[2])) best = k; }}); \
             const r = document.getElementById('sv-slice-range'); r.value = String(best); r.dispatchEvent(new Event('input')); \
             window.seedSlice = best;"
        ))
        .await;
    driver
        .wait_for(
            "document.getElementById('sv-caption').textContent.startsWith('Phase 0 %, slice ' + window.seedSlice + ' ')",
            "the seed's slice",
        )
        .await;
    let placed = driver
        .script(&format!(
            "const v = review.view; const seed = {seed:?}; const k = window.seedSlice; \
             const o = v.orientation, ps = v.pixel_spacing_mm, p0 = v.slice_positions_mm[k]; \
             const d = [0, 1, 2].map(i => seed[i] - p0[i]); \
             const col = (d[0] * o[0] + d[1] * o[1] + d[2] * o[2]) / ps[1]; \
             const row = (d[0] * o[3] + d[1] * o[4] + d[2] * o[5]) / ps[0]; \
             const img = document.getElementById('sv-img'); const b = img.getBoundingClientRect(); \
             img.dispatchEvent(new MouseEvent('click', {{bubbles: true, clientX: b.left + (col + 0.5) / v.columns * b.width, clientY: b.top + (row + 0.5) / v.rows * b.height}})); \
             return [review.seed, !document.getElementById('sv-marker').hidden, document.getElementById('sv-seed').textContent];"
        ))
        .await;
    let picked: Vec<f64> = placed[0]
        .as_array()
        .unwrap()
        .iter()
        .map(|v| v.as_f64().unwrap())
        .collect();
    let slice_gap = (picked[2] - seed[2]).abs();
    assert!(
        (picked[0] - seed[0]).abs() < 0.5 && (picked[1] - seed[1]).abs() < 0.5 && slice_gap <= 0.5,
        "seed placed at {placed}, the phantom's is {seed:?}"
    );
    assert_eq!(placed[1], json!(true), "the seed marker: {placed}");
    driver.screenshot("dashboard-review.png").await;
    driver
        .script("document.getElementById('sv-length').value = '8';")
        .await;
    driver.click("#sv-analyse").await;
    let given = driver
        .wait_for(
            "document.getElementById('detail-title').textContent.endsWith('done') && \
             document.getElementById('seed') && document.getElementById('seed').parentElement.textContent.includes('given') \
             ? document.getElementById('seed').textContent : null",
            "the analysis from the placed seed",
        )
        .await;
    let used: Vec<f64> = given
        .as_str()
        .unwrap()
        .split(", ")
        .map(|v| v.parse().unwrap())
        .collect();
    for i in 0..3 {
        assert!(
            (used[i] - picked[i]).abs() < 0.06,
            "analysed from {given}, placed {picked:?}"
        );
    }
    // The segment's extent and why it ends: at the 8 cm asked for.
    let extent = driver
        .script("return document.getElementById('extent') && document.getElementById('extent').textContent;")
        .await;
    let extent = extent.as_str().unwrap_or_default().to_owned();
    assert!(
        extent.starts_with("8.0 cm of aorta") && extent.contains("to the length asked for"),
        "extent shown: {extent:?}"
    );
}

/// A finished analysis is deleted from its detail view.
async fn delete_an_analysis(driver: &Driver, app: &App, table_id: &str) {
    open_analysis(
        driver,
        app,
        table_id,
        " && !document.getElementById('delete').hidden",
        "the analysis to delete",
    )
    .await;
    driver.script("window.confirm = () => true;").await;
    driver.click("#delete").await;
    driver
        .wait_for(
            &format!("document.querySelector(\"#analyses tr[data-id='{table_id}']\") === null"),
            "the deleted analysis gone from the list",
        )
        .await;
    let gone = app.get("/v1/analyses/{id}", &[table_id]).await;
    assert_eq!(gone.status, 404);
}
