//! The dashboard in a real headless Chromium (through chromedriver's W3C
//! WebDriver API) against the real server: enter the token, upload an area
//! table, watch the job succeed, see the figures and the plots render. The
//! screenshot is kept in target/e2e/dashboard.png.

use std::process::{Child, Command, Stdio};
use std::time::{Duration, Instant};

use serde_json::{Value, json};

use crate::app::{App, temp_dir};
use crate::phantom;

struct Driver {
    child: Child,
    base: String,
    session: String,
    http: reqwest::Client,
}

impl Drop for Driver {
    fn drop(&mut self) {
        // Ending the session closes the browser; killing chromedriver alone
        // would leave Chromium running after the tests. Plain blocking HTTP:
        // drop runs outside the runtime's reach, panicking tests included.
        let addr = self.base.trim_start_matches("http://").to_owned();
        if let Ok(mut stream) = std::net::TcpStream::connect(&addr) {
            use std::io::{Read, Write};
            let _ = stream.set_read_timeout(Some(Duration::from_secs(10)));
            let request = format!(
                "DELETE /session/{} HTTP/1.1\r\nHost: {addr}\r\nContent-Length: 0\r\nConnection: close\r\n\r\n",
                self.session
            );
            if stream.write_all(request.as_bytes()).is_ok() {
                let _ = stream.read_to_end(&mut Vec::new());
            }
        }
        let _ = self.child.kill();
        let _ = self.child.wait();
    }
}

fn free_port() -> u16 {
    std::net::TcpListener::bind("127.0.0.1:0")
        .unwrap()
        .local_addr()
        .unwrap()
        .port()
}

fn find_binary(names: &[&str]) -> Option<String> {
    names
        .iter()
        .find(|n| std::path::Path::new(n).exists())
        .map(|n| n.to_string())
}

impl Driver {
    async fn start() -> Option<Driver> {
        let driver = find_binary(&["/usr/bin/chromedriver", "/usr/lib/chromium/chromedriver"])?;
        let chrome = find_binary(&["/usr/bin/chromium", "/usr/bin/chromium-browser"])?;
        let port = free_port();
        let child = Command::new(driver)
            .arg(format!("--port={port}"))
            .stdout(Stdio::null())
            .stderr(Stdio::null())
            .spawn()
            .ok()?;
        let base = format!("http://127.0.0.1:{port}");
        let http = reqwest::Client::new();
        let start = Instant::now();
        while http.get(format!("{base}/status")).send().await.is_err() {
            assert!(
                start.elapsed() < Duration::from_secs(20),
                "chromedriver did not start"
            );
            tokio::time::sleep(Duration::from_millis(100)).await;
        }
        let profile = temp_dir("chromium-profile");
        let caps = json!({"capabilities": {"alwaysMatch": {
            "browserName": "chrome",
            "goog:chromeOptions": {
                "binary": chrome,
                "args": ["--headless=new", "--no-sandbox", "--disable-gpu", "--disable-dev-shm-usage",
                         "--disable-quic", "--no-first-run", "--disable-background-networking",
                         "--disable-component-update", "--disable-sync", "--window-size=1280,1800",
                         format!("--user-data-dir={}", profile.display())]
            }
        }}});
        let res: Value = http
            .post(format!("{base}/session"))
            .json(&caps)
            .send()
            .await
            .ok()?
            .json()
            .await
            .ok()?;
        let session = res["value"]["sessionId"]
            .as_str()
            .unwrap_or_else(|| panic!("no WebDriver session: {res}"))
            .to_owned();
        Some(Driver {
            child,
            base,
            session,
            http,
        })
    }

    async fn call(&self, method: reqwest::Method, path: &str, body: Value) -> Value {
        let url = format!("{}/session/{}{path}", self.base, self.session);
        let mut req = self.http.request(method, url);
        if !body.is_null() {
            req = req.json(&body);
        }
        let res: Value = req.send().await.unwrap().json().await.unwrap();
        res["value"].clone()
    }

    async fn goto(&self, url: &str) {
        self.call(reqwest::Method::POST, "/url", json!({"url": url}))
            .await;
    }

    async fn find(&self, css: &str) -> String {
        let v = self
            .call(
                reqwest::Method::POST,
                "/element",
                json!({"using": "css selector", "value": css}),
            )
            .await;
        v.as_object()
            .and_then(|o| o.values().next())
            .and_then(Value::as_str)
            .unwrap_or_else(|| panic!("no element {css}: {v}"))
            .to_owned()
    }

    async fn type_into(&self, css: &str, text: &str) {
        let e = self.find(css).await;
        self.call(
            reqwest::Method::POST,
            &format!("/element/{e}/value"),
            json!({"text": text}),
        )
        .await;
    }

    async fn click(&self, css: &str) {
        let e = self.find(css).await;
        self.call(
            reqwest::Method::POST,
            &format!("/element/{e}/click"),
            json!({}),
        )
        .await;
    }

    async fn script(&self, js: &str) -> Value {
        self.call(
            reqwest::Method::POST,
            "/execute/sync",
            json!({"script": js, "args": []}),
        )
        .await
    }

    /// Polls `js` (an expression) until it is truthy.
    async fn wait_for(&self, js: &str, what: &str) -> Value {
        let start = Instant::now();
        loop {
            let v = self.script(&format!("return {js};")).await;
            if v.as_bool() == Some(true)
                || (!v.is_null() && v.as_bool().is_none() && v != json!(""))
            {
                return v;
            }
            assert!(
                start.elapsed() < Duration::from_secs(90),
                "timed out waiting for {what}: last {v}"
            );
            tokio::time::sleep(Duration::from_millis(100)).await;
        }
    }
}

#[tokio::test]
async fn dashboard_uploads_a_table_and_shows_figures_and_plots() {
    let Some(driver) = Driver::start().await else {
        // CI installs chromium and chromium-driver; elsewhere say loudly what is missing.
        assert!(
            std::env::var("CI").is_err(),
            "CI must have chromium and chromium-driver installed"
        );
        eprintln!(
            "SKIPPED: chromium or chromedriver not installed (apt-get install chromium chromium-driver)"
        );
        return;
    };
    let app = App::start(&["--workers", "1", "--api-tokens", "dash-token"]);
    let dir = temp_dir("dashboard");
    let table = dir.join("table.json");
    std::fs::write(
        &table,
        serde_json::to_vec(&phantom::table(500.0, 20)).unwrap(),
    )
    .unwrap();

    driver.goto(&format!("{}/", app.base)).await;
    driver
        .wait_for(
            "document.querySelector('label[for=token]').textContent === 'API token'",
            "the token field",
        )
        .await;
    driver.type_into("#token", "dash-token").await;
    driver.click("#token-form button").await;
    driver
        .type_into("#table-file", table.to_str().unwrap())
        .await;
    driver.type_into("#options", r#"{"harmonics": 8}"#).await;
    driver.click("#upload").await;

    driver
        .wait_for("[...document.querySelectorAll('#analyses td')].some(td => td.textContent === 'succeeded')", "a succeeded analysis in the list")
        .await;
    driver
        .wait_for("document.getElementById('alpha-opt') && document.getElementById('alpha-opt').textContent.length > 1", "alpha_opt in the detail view")
        .await;
    let alpha: String = driver
        .script("return document.getElementById('alpha-opt').textContent;")
        .await
        .as_str()
        .unwrap()
        .to_owned();
    let alpha: f64 = alpha.parse().unwrap();
    assert!(
        (alpha / phantom::alpha(500.0) - 1.0).abs() < 0.01,
        "dashboard shows alpha_opt {alpha}"
    );
    let stroke = driver
        .script("return document.getElementById('stroke-volume').textContent;")
        .await;
    let stroke: f64 = stroke.as_str().unwrap().parse().unwrap();
    assert!(
        (stroke - 80.0).abs() < 1.0,
        "stroke volume {stroke} ml (mean flow x R-R = 80 ml)"
    );
    // Every plot loaded as an image with a real size.
    let plots = driver
        .wait_for(
            "(() => { const imgs = [...document.querySelectorAll('#plots img')]; \
             return imgs.length === 7 && imgs.every(i => i.complete && i.naturalWidth > 0) ? imgs.length : null; })()",
            "seven rendered plots",
        )
        .await;
    assert_eq!(plots, json!(7));
    let robust = driver
        .script("return document.getElementById('robust-wave-speed').textContent;")
        .await;
    assert!(
        robust.as_str().unwrap().contains('('),
        "robust wave speed with its interval: {robust}"
    );
    // The verdict leads the detail view; the list shows it apart from the
    // job's status, coloured by the verdict alone.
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

    // A study: a zip of the phantom's DICOM files, uploaded and analysed
    // from the page; the slice with its contour is shown.
    let study_dir = dir.join("study");
    let renderer = ctaflow::imaging::render::Renderer::new(
        &ctaflow::imaging::render::RenderSpec::default(),
        &crate::segmentation::phantom_table(10),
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
        .type_into("#study-file", zip_path.to_str().unwrap())
        .await;
    driver.click("#study-upload").await;
    driver
        .wait_for(
            "document.getElementById('study-report').textContent.includes('complete with 10 phases')",
            "the upload report",
        )
        .await;
    driver
        .wait_for(
            "document.querySelector('#studies button.analyse') !== null",
            "the study in the list",
        )
        .await;
    driver.click("#studies button.analyse").await;
    driver
        .wait_for(
            "document.getElementById('detail-title').textContent.endsWith('succeeded') && document.getElementById('seed') !== null",
            "the study analysis' detail",
        )
        .await;
    let seed = driver
        .script("return document.getElementById('seed').parentElement.textContent;")
        .await;
    assert!(seed.as_str().unwrap().contains("automatic"), "{seed}");
    driver
        .wait_for(
            "(() => { const i = document.getElementById('slice-img'); return i.complete && i.naturalWidth === 128; })()",
            "the slice with its contour",
        )
        .await;

    let shot = driver
        .call(reqwest::Method::GET, "/screenshot", json!(null))
        .await;
    let png = base64_decode(shot.as_str().unwrap());
    assert_eq!(&png[1..4], b"PNG");
    let out = std::path::Path::new(env!("CARGO_MANIFEST_DIR")).join("target/e2e");
    std::fs::create_dir_all(&out).unwrap();
    std::fs::write(out.join("dashboard.png"), png).unwrap();
}

/// Standard base64 (the screenshot), without a dependency for one call.
fn base64_decode(s: &str) -> Vec<u8> {
    let val = |c: u8| match c {
        b'A'..=b'Z' => c - b'A',
        b'a'..=b'z' => c - b'a' + 26,
        b'0'..=b'9' => c - b'0' + 52,
        b'+' => 62,
        _ => 63,
    };
    let bytes: Vec<u8> = s
        .bytes()
        .filter(|c| *c != b'=' && !c.is_ascii_whitespace())
        .collect();
    let mut out = Vec::with_capacity(bytes.len() * 3 / 4);
    for chunk in bytes.chunks(4) {
        let v: Vec<u32> = chunk.iter().map(|&c| u32::from(val(c))).collect();
        let n = v
            .iter()
            .enumerate()
            .fold(0u32, |acc, (i, x)| acc | (x << (18 - 6 * i)));
        out.push((n >> 16) as u8);
        if v.len() > 2 {
            out.push((n >> 8) as u8);
        }
        if v.len() > 3 {
            out.push(n as u8);
        }
    }
    out
}
