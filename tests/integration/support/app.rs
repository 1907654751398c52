//! Starts the real binary on a free port with a temporary data dir, and
//! speaks HTTP to it. Every JSON response is checked against openapi.yaml.

use std::collections::HashMap;
use std::io::{BufRead, BufReader};
use std::path::{Path, PathBuf};
use std::process::{Child, Command, Stdio};
use std::sync::{Arc, Mutex};
use std::time::{Duration, Instant};

use serde_json::Value;

use crate::support::openapi;

pub struct App {
    child: Child,
    pub base: String,
    /// The DIMSE listener's address, with `--dicom-listen`.
    pub dicom: Option<std::net::SocketAddr>,
    pub token: Option<String>,
    pub client: reqwest::Client,
    logs: Arc<Mutex<Vec<String>>>,
}

/// A fresh directory under `$TMPDIR/ctaflow-it/<pid>/`. Servers outlive the
/// expressions that name their directories, so nothing is removed on drop;
/// instead the first call of a run removes the directories of earlier runs
/// whose process has ended (they held up to 80 MB each).
pub fn temp_dir(name: &str) -> PathBuf {
    static COUNTER: std::sync::atomic::AtomicUsize = std::sync::atomic::AtomicUsize::new(0);
    static SWEEP: std::sync::Once = std::sync::Once::new();
    let root = std::env::temp_dir().join("ctaflow-it");
    SWEEP.call_once(|| sweep_ended_runs(&root));
    let n = COUNTER.fetch_add(1, std::sync::atomic::Ordering::SeqCst);
    let dir = root
        .join(std::process::id().to_string())
        .join(format!("{name}-{n}"));
    let _ = std::fs::remove_dir_all(&dir);
    std::fs::create_dir_all(&dir).unwrap();
    dir
}

/// A loopback port free right now and not handed out before in this run:
/// the kernel may give the same ephemeral port to two binds in a row, and
/// a peer started on one port twice (HTTP and DICOM) does not start.
pub fn free_port() -> u16 {
    static GIVEN: Mutex<std::collections::BTreeSet<u16>> =
        Mutex::new(std::collections::BTreeSet::new());
    let mut given = GIVEN.lock().unwrap_or_else(|e| e.into_inner());
    loop {
        let port = std::net::TcpListener::bind("127.0.0.1:0")
            .and_then(|l| l.local_addr())
            .map(|a| a.port())
            .expect("a free port");
        if given.insert(port) {
            return port;
        }
    }
}

fn sweep_ended_runs(root: &Path) {
    let Ok(entries) = std::fs::read_dir(root) else {
        return;
    };
    for entry in entries.flatten() {
        let name = entry.file_name();
        let alive = name
            .to_str()
            .and_then(|pid| pid.parse::<u32>().ok())
            .is_some_and(|pid| Path::new("/proc").join(pid.to_string()).exists());
        if !alive {
            let _ = std::fs::remove_dir_all(entry.path());
        }
    }
}

pub struct Response {
    pub status: u16,
    pub headers: reqwest::header::HeaderMap,
    pub text: String,
}

impl Response {
    pub fn json(&self) -> Value {
        serde_json::from_str(&self.text).unwrap_or_else(|e| panic!("not JSON ({e}): {}", self.text))
    }
    /// The problem's `detail`.
    pub fn detail(&self) -> String {
        self.json()["detail"].as_str().unwrap().to_owned()
    }

    pub fn content_type(&self) -> String {
        self.headers
            .get("content-type")
            .and_then(|v| v.to_str().ok())
            .unwrap_or("")
            .to_owned()
    }
}

impl App {
    /// Starts `ctaflow serve` with `args` on `data_dir`; waits for its
    /// "listening" line and returns once it answers.
    pub fn start_in(data_dir: &Path, args: &[&str]) -> App {
        let mut child = Command::new(env!("CARGO_BIN_EXE_ctaflow"))
            .args([
                "serve",
                "--listen",
                "127.0.0.1:0",
                "--log-format",
                "json",
                "--data-dir",
            ])
            .arg(data_dir)
            .args(args)
            .env_remove("CTAFLOW_API_TOKENS")
            .stdout(Stdio::null())
            .stderr(Stdio::piped())
            .spawn()
            .expect("spawn ctaflow serve");
        let stderr = child.stderr.take().unwrap();
        let logs = Arc::new(Mutex::new(Vec::new()));
        let (tx, rx) = std::sync::mpsc::channel();
        let sink = logs.clone();
        std::thread::spawn(move || {
            for line in BufReader::new(stderr).lines().map_while(Result::ok) {
                if let Ok(v) = serde_json::from_str::<Value>(&line)
                    && v["message"] == "listening"
                {
                    let _ = tx.send(v["addr"].as_str().unwrap_or_default().to_owned());
                }
                sink.lock().unwrap().push(line);
            }
        });
        let addr = rx
            .recv_timeout(Duration::from_secs(30))
            .unwrap_or_else(|_| panic!("server did not start: {:?}", logs.lock().unwrap()));
        // Logged before "listening", so already collected.
        let dicom = logs.lock().unwrap().iter().find_map(|l| {
            let v: Value = serde_json::from_str(l).ok()?;
            (v["message"] == "dicom listening").then(|| v["addr"].as_str()?.parse().ok())?
        });
        let token = args
            .iter()
            .position(|a| *a == "--api-tokens")
            .map(|i| args[i + 1].split(',').next().unwrap().to_owned());
        App {
            child,
            base: format!("http://{addr}"),
            dicom,
            token,
            // Idle connections are dropped before the server's 10 s header
            // timeout closes them: a POST sent on a connection the server
            // is closing fails (IncompleteMessage) and is not retried.
            client: reqwest::Client::builder()
                .pool_idle_timeout(Duration::from_secs(5))
                .build()
                .expect("an HTTP client"),
            logs,
        }
    }

    pub fn start(args: &[&str]) -> App {
        Self::start_in(&temp_dir("app"), args)
    }

    /// [`App::start_in`] with its store in the PostgreSQL database `db`,
    /// or in SQLite under `data_dir` when None: the tests that run on both.
    pub fn start_on(db: Option<&str>, data_dir: &Path, args: &[&str]) -> App {
        let mut all = args.to_vec();
        if let Some(url) = db {
            all.extend(["--database-url", url]);
        }
        Self::start_in(data_dir, &all)
    }

    pub fn pid(&self) -> u32 {
        self.child.id()
    }

    pub fn logs(&self) -> Vec<String> {
        self.logs.lock().unwrap().clone()
    }

    pub fn kill(&mut self) {
        let _ = self.child.kill();
        let _ = self.child.wait();
    }

    /// Sends SIGTERM without waiting.
    pub fn signal_term(&self) {
        let pid = self.child.id().to_string();
        let _ = Command::new("kill").args(["-TERM", &pid]).status();
    }

    /// Waits for the process to exit.
    pub fn wait(&mut self) -> std::process::ExitStatus {
        self.child.wait().unwrap()
    }

    /// Sends SIGTERM and waits for a clean exit.
    pub fn terminate(&mut self) -> std::process::ExitStatus {
        let pid = self.child.id().to_string();
        let _ = Command::new("kill").args(["-TERM", &pid]).status();
        self.child.wait().unwrap()
    }

    /// A request to `template` with `{id}` filled from `params`; the response
    /// is checked against openapi.yaml for (method, template, status).
    pub async fn send(
        &self,
        method: reqwest::Method,
        template: &str,
        params: &[&str],
        query: &str,
        body: Option<(&str, Vec<u8>)>,
        token: Option<&str>,
    ) -> Response {
        let mut path = template.to_owned();
        for p in params {
            let start = path.find('{').unwrap();
            let end = path.find('}').unwrap();
            path.replace_range(start..=end, p);
        }
        let mut req = self
            .client
            .request(method.clone(), format!("{}{path}{query}", self.base));
        if let Some(t) = token {
            req = req.bearer_auth(t);
        }
        if let Some((ct, bytes)) = body {
            req = req.header("content-type", ct).body(bytes);
        }
        let res = req.send().await.expect("request");
        let status = res.status().as_u16();
        let headers = res.headers().clone();
        let text = res.text().await.unwrap();
        let response = Response {
            status,
            headers,
            text,
        };
        openapi::check_response(method.as_str(), template, &response);
        response
    }

    pub async fn get(&self, template: &str, params: &[&str]) -> Response {
        self.send(
            reqwest::Method::GET,
            template,
            params,
            "",
            None,
            self.token.as_deref(),
        )
        .await
    }

    /// Posts `bytes` of type `content_type` to `/v1/analyses` with `query`
    /// (`""` or `?…`).
    pub async fn post_body(&self, query: &str, content_type: &str, bytes: Vec<u8>) -> Response {
        self.send(
            reqwest::Method::POST,
            "/v1/analyses",
            &[],
            query,
            Some((content_type, bytes)),
            self.token.as_deref(),
        )
        .await
    }

    /// Posts an analysis with `allow_duplicate=true`: a new job even when
    /// the same one is queued or running.
    pub async fn post_json_again(&self, value: &Value) -> Response {
        let bytes = serde_json::to_vec(value).unwrap();
        self.post_body("?allow_duplicate=true", "application/json", bytes)
            .await
    }

    pub async fn post_json(&self, value: &Value) -> Response {
        let bytes = serde_json::to_vec(value).unwrap();
        self.post_body("", "application/json", bytes).await
    }

    /// Posts `/v1/analyses/{id}/cancel`.
    pub async fn cancel(&self, id: &str) -> Response {
        self.send(
            reqwest::Method::POST,
            "/v1/analyses/{id}/cancel",
            &[id],
            "",
            None,
            self.token.as_deref(),
        )
        .await
    }

    /// Deletes `/v1/analyses/{id}`.
    pub async fn delete(&self, id: &str) -> Response {
        self.send(
            reqwest::Method::DELETE,
            "/v1/analyses/{id}",
            &[id],
            "",
            None,
            self.token.as_deref(),
        )
        .await
    }

    /// Polls an analysis until it leaves queued/running.
    pub async fn wait_done(&self, id: &str, timeout: Duration) -> Value {
        let start = Instant::now();
        loop {
            let v = self.get("/v1/analyses/{id}", &[id]).await.json();
            let s = v["status"].as_str().unwrap_or_default();
            if s != "queued" && s != "running" {
                return v;
            }
            assert!(
                start.elapsed() < timeout,
                "analysis {id} still {s} after {timeout:?}"
            );
            tokio::time::sleep(Duration::from_millis(20)).await;
        }
    }
}

impl Drop for App {
    fn drop(&mut self) {
        self.kill();
    }
}

/// How many times each job logged `message`.
pub fn count_by_job(logs: &[String], message: &str) -> HashMap<String, usize> {
    let mut count: HashMap<String, usize> = HashMap::new();
    for line in logs {
        if let Ok(v) = serde_json::from_str::<Value>(line)
            && v["message"] == message
        {
            *count
                .entry(v["job"].as_str().unwrap_or_default().to_owned())
                .or_default() += 1;
        }
    }
    count
}
