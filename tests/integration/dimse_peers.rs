//! The DIMSE tests' DICOM peers, from Debian's packages (`.ci/run`
//! installs them): DCMTK's tools and Orthanc, started on free ports with
//! their files in a temporary directory. A peer missing on a developer's
//! machine skips its test with a message; missing in CI it fails the test.

use std::net::{TcpListener, TcpStream};
use std::path::{Path, PathBuf};
use std::process::{Child, Command, Stdio};
use std::time::{Duration, Instant};

/// Where `tool` is: on the PATH, or in /usr/sbin (Orthanc's place).
pub fn find(tool: &str) -> Option<PathBuf> {
    let path = std::env::var_os("PATH").unwrap_or_default();
    std::env::split_paths(&path)
        .chain([PathBuf::from("/usr/sbin")])
        .map(|d| d.join(tool))
        .find(|p| p.is_file())
}

/// Whether `tool` is installed; panics when it is not and CI is set.
pub fn have(tool: &str) -> bool {
    let found = find(tool).is_some();
    if !found {
        assert!(
            std::env::var_os("CI").is_none(),
            "{tool} is required in CI (.ci/run installs it)"
        );
        eprintln!("skipped: {tool} is not installed");
    }
    found
}

pub fn free_port() -> u16 {
    TcpListener::bind("127.0.0.1:0")
        .and_then(|l| l.local_addr())
        .map(|a| a.port())
        .expect("a free port")
}

/// The outcome of a tool run to completion.
pub struct Run {
    pub ok: bool,
    /// Standard output and error.
    pub out: String,
}

/// Runs `program` with a time limit, capturing its output.
pub fn run(program: &str, args: &[&str]) -> Run {
    let mut child = Command::new(program)
        .args(args)
        .stdout(Stdio::piped())
        .stderr(Stdio::piped())
        .spawn()
        .unwrap_or_else(|e| panic!("cannot start {program}: {e}"));
    let deadline = Instant::now() + Duration::from_secs(120);
    while child.try_wait().ok().flatten().is_none() {
        if Instant::now() > deadline {
            let _ = child.kill();
            panic!("{program} {args:?} did not finish in 120 s");
        }
        std::thread::sleep(Duration::from_millis(20));
    }
    let out = child.wait_with_output().expect("output");
    Run {
        ok: out.status.success(),
        out: format!(
            "{}{}",
            String::from_utf8_lossy(&out.stdout),
            String::from_utf8_lossy(&out.stderr)
        ),
    }
}

/// A peer process, killed when dropped.
pub struct Daemon {
    child: Child,
    pub port: u16,
}

impl Drop for Daemon {
    fn drop(&mut self) {
        let _ = self.child.kill();
        let _ = self.child.wait();
    }
}

fn wait_for_port(port: u16, child: &mut Child, what: &str) {
    let deadline = Instant::now() + Duration::from_secs(30);
    while TcpStream::connect(("127.0.0.1", port)).is_err() {
        if let Ok(Some(status)) = child.try_wait() {
            panic!("{what} exited early: {status}");
        }
        assert!(Instant::now() < deadline, "{what} did not open port {port}");
        std::thread::sleep(Duration::from_millis(50));
    }
}

/// DCMTK's `storescp` as AE `aet`, writing what it receives into `out_dir`.
pub fn storescp(aet: &str, out_dir: &Path) -> Daemon {
    let port = free_port();
    let mut child = Command::new("storescp")
        .args(["-aet", aet, "-od"])
        .arg(out_dir)
        .arg(port.to_string())
        .stdout(Stdio::null())
        .stderr(Stdio::null())
        .spawn()
        .expect("start storescp");
    wait_for_port(port, &mut child, "storescp");
    Daemon { child, port }
}

/// Orthanc with its own configuration and storage in `dir`.
pub struct Orthanc {
    /// Kept for its drop, which stops Orthanc.
    _daemon: Daemon,
    pub http: String,
    /// Orthanc's own DICOM port (for tests that send to it).
    #[allow(dead_code)]
    pub dicom_port: u16,
    pub client: reqwest::Client,
}

impl Orthanc {
    /// Starts Orthanc as AE `aet` knowing `modalities` (Orthanc's
    /// "DicomModalities" object).
    pub async fn start(dir: &Path, aet: &str, modalities: serde_json::Value) -> Orthanc {
        let http_port = free_port();
        let dicom_port = free_port();
        let storage: PathBuf = dir.join("storage");
        std::fs::create_dir_all(&storage).unwrap();
        let config = serde_json::json!({
            "Name": "ctaflow-test",
            "StorageDirectory": storage,
            "IndexDirectory": storage,
            "HttpPort": http_port,
            "DicomPort": dicom_port,
            "DicomAet": aet,
            "RemoteAccessAllowed": false,
            "AuthenticationEnabled": false,
            "DicomModalities": modalities,
            "Plugins": [],
            "HttpTimeout": 60,
            "DicomScuTimeout": 30,
        });
        let path = dir.join("orthanc.json");
        std::fs::write(&path, serde_json::to_vec_pretty(&config).unwrap()).unwrap();
        let log = std::fs::File::create(dir.join("orthanc.log")).unwrap();
        let mut child = Command::new(find("Orthanc").expect("Orthanc is installed"))
            .arg(&path)
            .stdout(Stdio::null())
            .stderr(log)
            .spawn()
            .expect("start Orthanc");
        wait_for_port(http_port, &mut child, "Orthanc");
        let orthanc = Orthanc {
            _daemon: Daemon {
                child,
                port: http_port,
            },
            http: format!("http://127.0.0.1:{http_port}"),
            dicom_port,
            client: reqwest::Client::new(),
        };
        let deadline = Instant::now() + Duration::from_secs(30);
        while orthanc.get("/system").await.is_none() {
            assert!(
                Instant::now() < deadline,
                "Orthanc's REST API did not answer"
            );
            tokio::time::sleep(Duration::from_millis(100)).await;
        }
        orthanc
    }

    pub async fn get(&self, path: &str) -> Option<serde_json::Value> {
        let r = self
            .client
            .get(format!("{}{path}", self.http))
            .send()
            .await
            .ok()?;
        if !r.status().is_success() {
            return None;
        }
        r.json().await.ok()
    }

    /// POSTs `body` and returns the JSON answer, panicking on an error status.
    pub async fn post(&self, path: &str, body: Vec<u8>) -> serde_json::Value {
        let r = self
            .client
            .post(format!("{}{path}", self.http))
            .body(body)
            .send()
            .await
            .unwrap_or_else(|e| panic!("POST {path}: {e}"));
        let status = r.status();
        let text = r.text().await.unwrap_or_default();
        assert!(status.is_success(), "POST {path}: {status} {text}");
        serde_json::from_str(&text).unwrap_or_else(|e| panic!("POST {path}: {e}: {text}"))
    }
}
