//! Real peers for the tests: a Python venv under target/peers with pinned
//! packages (dicomweb-client), and Orthanc with its DICOMweb plugin on free
//! ports in a temporary directory. `.ci/run` installs the Debian packages;
//! with CI=true a missing peer fails the test instead of skipping it.

use std::net::TcpListener;
use std::path::{Path, PathBuf};
use std::process::{Child, Command, Stdio};
use std::sync::Mutex;
use std::time::{Duration, Instant};

use serde_json::{Value, json};

use crate::app::temp_dir;

/// Pinned, with every dependency, so a run installs what was tested.
const PYTHON_PACKAGES: &[&str] = &[
    "dicomweb-client==0.61.2",
    "pydicom==3.0.2",
    "requests==2.34.2",
    "urllib3==2.8.1",
    "certifi==2026.10.19.post1",
    "charset-normalizer==3.5.3",
    "idna==3.22",
    "numpy==2.4.6",
    "schemathesis==4.32.5",
    "pillow==13.0.0",
    "retrying==1.4.2",
];

pub fn in_ci() -> bool {
    std::env::var("CI").is_ok_and(|v| v == "true")
}

/// Whether a peer program is there; outside CI a missing one skips the
/// test with a note, in CI it fails.
pub fn have(program: &str) -> bool {
    let found = Command::new("sh")
        .args(["-c", &format!("command -v {program}")])
        .stdout(Stdio::null())
        .status()
        .is_ok_and(|s| s.success());
    assert!(
        found || !in_ci(),
        "{program} is not installed (.ci/run installs it)"
    );
    if !found {
        eprintln!("skipped: {program} is not installed");
    }
    found
}

/// The venv's python, created and filled on first use.
pub fn python() -> Option<PathBuf> {
    static LOCK: Mutex<()> = Mutex::new(());
    let _guard = LOCK.lock().unwrap_or_else(|e| e.into_inner());
    if !have("python3") {
        return None;
    }
    let dir = Path::new(env!("CARGO_MANIFEST_DIR")).join("target/peers/venv");
    let python = dir.join("bin/python");
    let marker = dir.join("installed.txt");
    let wanted = PYTHON_PACKAGES.join("\n");
    if std::fs::read_to_string(&marker).ok().as_deref() == Some(wanted.as_str()) {
        return Some(python);
    }
    let _ = std::fs::remove_dir_all(&dir);
    let ok = Command::new("python3")
        .args(["-m", "venv"])
        .arg(&dir)
        .status()
        .is_ok_and(|s| s.success());
    assert!(ok, "python3 -m venv failed (Debian: python3-venv)");
    let out = Command::new(dir.join("bin/pip"))
        .args(["install", "-q", "--disable-pip-version-check", "--no-input"])
        .args(PYTHON_PACKAGES)
        .output()
        .expect("pip");
    assert!(
        out.status.success(),
        "pip install failed: {}",
        String::from_utf8_lossy(&out.stderr)
    );
    std::fs::write(&marker, wanted).unwrap();
    Some(python)
}

pub fn free_port() -> u16 {
    TcpListener::bind("127.0.0.1:0")
        .and_then(|l| l.local_addr())
        .map(|a| a.port())
        .expect("a free port")
}

const DICOMWEB_PLUGIN: &str = "/usr/share/orthanc/plugins/libOrthancDicomWeb.so";

/// An Orthanc of its own: HTTP and DICOM on free loopback ports, storage
/// and configuration in a temporary directory, killed on drop.
pub struct Orthanc {
    child: Child,
    pub base: String,
    pub dir: PathBuf,
    pub client: reqwest::Client,
}

impl Orthanc {
    /// Starts Orthanc with `dicomweb_servers` (name -> its DicomWeb.Servers
    /// entry) configured; None when Orthanc is not installed (outside CI).
    pub async fn start(dicomweb_servers: Value) -> Option<Orthanc> {
        if !have("Orthanc") {
            return None;
        }
        assert!(
            Path::new(DICOMWEB_PLUGIN).exists() || !in_ci(),
            "the Orthanc DICOMweb plugin is not installed (Debian: orthanc-dicomweb)"
        );
        let dir = temp_dir("orthanc");
        let http = free_port();
        let config = json!({
            "Name": "ctaflow-test",
            "StorageDirectory": dir.join("storage"),
            "IndexDirectory": dir.join("index"),
            "HttpPort": http,
            "DicomServerEnabled": false,
            "DicomPort": free_port(),
            "RemoteAccessAllowed": false,
            "AuthenticationEnabled": false,
            "HttpTimeout": 60,
            "ConcurrentJobs": 1,
            "Plugins": [DICOMWEB_PLUGIN],
            "DicomWeb": {
                "Enable": true,
                "Root": "/dicom-web/",
                "Servers": dicomweb_servers,
            },
        });
        let config_path = dir.join("orthanc.json");
        std::fs::write(&config_path, serde_json::to_vec_pretty(&config).unwrap()).unwrap();
        let log = std::fs::File::create(dir.join("orthanc.log")).unwrap();
        let child = Command::new("Orthanc")
            .arg(&config_path)
            .current_dir(&dir)
            .stdout(log.try_clone().unwrap())
            .stderr(log)
            .spawn()
            .expect("spawn Orthanc");
        let o = Orthanc {
            child,
            base: format!("http://127.0.0.1:{http}"),
            dir,
            client: reqwest::Client::new(),
        };
        let start = Instant::now();
        loop {
            if let Ok(r) = o.client.get(format!("{}/system", o.base)).send().await
                && r.status().is_success()
            {
                return Some(o);
            }
            assert!(
                start.elapsed() < Duration::from_secs(30),
                "Orthanc did not start: {}",
                o.log()
            );
            tokio::time::sleep(Duration::from_millis(100)).await;
        }
    }

    pub fn log(&self) -> String {
        std::fs::read_to_string(self.dir.join("orthanc.log")).unwrap_or_default()
    }

    /// A JSON call to Orthanc's REST API; panics with Orthanc's answer and
    /// log unless it succeeds.
    pub async fn call(&self, method: reqwest::Method, path: &str, body: Option<Vec<u8>>) -> Value {
        let mut req = self
            .client
            .request(method, format!("{}{path}", self.base))
            .timeout(Duration::from_secs(120));
        if let Some(b) = body {
            req = req.body(b);
        }
        let res = req.send().await.expect("Orthanc request");
        let status = res.status();
        let text = res.text().await.unwrap_or_default();
        assert!(
            status.is_success(),
            "Orthanc {path}: {status} {text}\n{}",
            self.log()
        );
        serde_json::from_str(&text).unwrap_or(Value::Null)
    }
}

impl Drop for Orthanc {
    fn drop(&mut self) {
        let _ = self.child.kill();
        let _ = self.child.wait();
    }
}
