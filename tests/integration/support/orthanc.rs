//! Orthanc (Debian `orthanc` + `orthanc-dicomweb`) as a test peer: its own
//! configuration and storage in a temporary directory, HTTP and DICOM on
//! free loopback ports, killed on drop. One type for every test that
//! talks to it, so a fix to how it starts reaches them all. A test asks
//! `support::peers::peer("Orthanc")` (the binary and the plugin) before
//! starting one.

use std::path::{Path, PathBuf};
use std::process::{Child, Command, Stdio};
use std::time::{Duration, Instant};

use serde_json::{Value, json};

use crate::support::app::{free_port, temp_dir};
use crate::support::peers::{DICOMWEB_PLUGIN, locate};

/// Attempts before giving up: a port free when chosen can be taken by
/// another process before Orthanc binds it.
const ATTEMPTS: usize = 4;

pub struct Orthanc {
    child: Child,
    /// `http://127.0.0.1:<port>`.
    pub base: String,
    /// Orthanc's own DICOM port.
    #[allow(dead_code)]
    pub dicom_port: u16,
    pub dir: PathBuf,
    pub client: reqwest::Client,
}

impl Orthanc {
    /// Starts Orthanc with its DICOMweb plugin, `settings` laid over the
    /// defaults (objects one level deep, so `{"DicomWeb": {"Servers": …}}`
    /// keeps the plugin enabled), and waits until its REST API answers.
    pub async fn start(settings: Value) -> Orthanc {
        let binary = locate("Orthanc")
            .expect("Orthanc: the test asks support::peers::peer(\"Orthanc\") first");
        let mut logs = Vec::new();
        for _ in 0..ATTEMPTS {
            match Orthanc::attempt(&binary, &settings).await {
                Ok(o) => return o,
                Err(log) => logs.push(log),
            }
        }
        panic!(
            "Orthanc did not start in {ATTEMPTS} attempts:\n{}",
            logs.join("\n---\n")
        );
    }

    /// One start on fresh ports; Err(log) when Orthanc exits or does not
    /// answer within 30 s.
    async fn attempt(binary: &Path, settings: &Value) -> Result<Orthanc, String> {
        let dir = temp_dir("orthanc");
        let (http, dicom) = (free_port(), free_port());
        let mut config = json!({
            "Name": "ctaflow-test",
            "StorageDirectory": dir.join("storage"),
            "IndexDirectory": dir.join("index"),
            "HttpPort": http,
            "DicomPort": dicom,
            "RemoteAccessAllowed": false,
            "AuthenticationEnabled": false,
            "HttpTimeout": 60,
            "DicomScuTimeout": 30,
            "Plugins": [DICOMWEB_PLUGIN],
            "DicomWeb": {"Enable": true, "Root": "/dicom-web/"},
        });
        overlay(&mut config, settings);
        let path = dir.join("orthanc.json");
        std::fs::write(&path, serde_json::to_vec_pretty(&config).unwrap()).unwrap();
        let log = std::fs::File::create(dir.join("orthanc.log")).unwrap();
        let child = Command::new(binary)
            .arg(&path)
            .current_dir(&dir)
            .stdout(Stdio::null())
            .stderr(log)
            .spawn()
            .unwrap_or_else(|e| panic!("cannot start Orthanc ({e})"));
        let mut o = Orthanc {
            child,
            base: format!("http://127.0.0.1:{http}"),
            dicom_port: dicom,
            dir,
            client: reqwest::Client::new(),
        };
        let start = Instant::now();
        while start.elapsed() < Duration::from_secs(30) {
            if let Ok(r) = o.client.get(format!("{}/system", o.base)).send().await
                && r.status().is_success()
            {
                return Ok(o);
            }
            if let Ok(Some(status)) = o.child.try_wait() {
                return Err(format!("Orthanc exited ({status}):\n{}", o.log()));
            }
            tokio::time::sleep(Duration::from_millis(100)).await;
        }
        Err(format!("Orthanc did not answer in 30 s:\n{}", o.log()))
    }

    pub fn log(&self) -> String {
        std::fs::read_to_string(self.dir.join("orthanc.log")).unwrap_or_default()
    }

    /// A call to Orthanc's REST API, its JSON answer (Null when it is not
    /// JSON); panics with Orthanc's answer and log unless it succeeds.
    pub async fn call(&self, method: reqwest::Method, path: &str, body: Option<Vec<u8>>) -> Value {
        let mut req = self
            .client
            .request(method, format!("{}{path}", self.base))
            .timeout(Duration::from_secs(120));
        if let Some(b) = body {
            req = req.body(b);
        }
        let res = req
            .send()
            .await
            .unwrap_or_else(|e| panic!("Orthanc {path}: {e}"));
        let status = res.status();
        let text = res.text().await.unwrap_or_default();
        assert!(
            status.is_success(),
            "Orthanc {path}: {status} {text}\n{}",
            self.log()
        );
        serde_json::from_str(&text).unwrap_or(Value::Null)
    }

    /// POSTs `body` to its REST API.
    pub async fn post(&self, path: &str, body: Vec<u8>) -> Value {
        self.call(reqwest::Method::POST, path, Some(body)).await
    }

    /// Its STOW-RS studies endpoint.
    pub fn stow_url(&self) -> String {
        format!("{}/dicom-web/studies", self.base)
    }

    /// `POST /tools/find` at `level` for one study, expanded.
    pub async fn find(&self, level: &str, study_uid: &str) -> Vec<Value> {
        let body = json!({
            "Level": level,
            "Query": {"StudyInstanceUID": study_uid},
            "Expand": true,
        });
        let found = self
            .post("/tools/find", serde_json::to_vec(&body).unwrap())
            .await;
        serde_json::from_value(found).expect("Orthanc's /tools/find answers a list")
    }
}

/// Lays `over` onto `base`: keys replace, objects merge one level deep.
fn overlay(base: &mut Value, over: &Value) {
    let (Some(base), Some(over)) = (base.as_object_mut(), over.as_object()) else {
        return;
    };
    for (key, value) in over {
        match (base.get_mut(key), value) {
            (Some(Value::Object(inner)), Value::Object(more)) => {
                inner.extend(more.iter().map(|(k, v)| (k.clone(), v.clone())));
            }
            _ => {
                base.insert(key.clone(), value.clone());
            }
        }
    }
}

impl Drop for Orthanc {
    fn drop(&mut self) {
        let _ = self.child.kill();
        let _ = self.child.wait();
    }
}
