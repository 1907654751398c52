//! The report tests' peers: Orthanc (Debian `orthanc` + `orthanc-dicomweb`)
//! on free loopback ports in a temporary directory, and the DCMTK,
//! dicom3tools and poppler command-line tools. `.ci/run` installs them; a
//! missing one fails the test (never a silent skip).

use std::path::{Path, PathBuf};
use std::process::{Child, Command, Output, Stdio};
use std::time::{Duration, Instant};

use serde_json::Value;

use crate::app::temp_dir;

/// A port free right now on 127.0.0.1.
pub fn free_port() -> u16 {
    std::net::TcpListener::bind("127.0.0.1:0")
        .and_then(|l| l.local_addr())
        .map(|a| a.port())
        .expect("a free port")
}

/// Runs a peer tool; panics naming the package when it is missing.
pub fn tool(program: &str, args: &[&str], package: &str) -> Output {
    Command::new(program)
        .args(args)
        .output()
        .unwrap_or_else(|e| {
            panic!(
                "cannot run {program} ({e}): install the Debian package {package} (.ci/run does)"
            )
        })
}

pub struct Orthanc {
    child: Child,
    pub http: String,
    pub client: reqwest::Client,
    pub dir: PathBuf,
}

const DICOMWEB_PLUGIN: &str = "/usr/share/orthanc/plugins/libOrthancDicomWeb.so";

impl Orthanc {
    /// Starts Orthanc with its DICOMweb plugin and waits until it answers.
    pub async fn start() -> Orthanc {
        assert!(
            Path::new(DICOMWEB_PLUGIN).exists(),
            "{DICOMWEB_PLUGIN} missing: install orthanc-dicomweb (.ci/run does)"
        );
        let dir = temp_dir("orthanc");
        let (http, dicom) = (free_port(), free_port());
        let config = serde_json::json!({
            "Name": "ctaflow-test",
            "StorageDirectory": dir.join("db"),
            "IndexDirectory": dir.join("db"),
            "HttpPort": http,
            "DicomPort": dicom,
            "RemoteAccessAllowed": false,
            "AuthenticationEnabled": false,
            "Plugins": [DICOMWEB_PLUGIN],
            "DicomWeb": {"Enable": true, "Root": "/dicom-web/"},
        });
        let path = dir.join("orthanc.json");
        std::fs::write(&path, serde_json::to_vec_pretty(&config).unwrap()).unwrap();
        let log = std::fs::File::create(dir.join("orthanc.log")).unwrap();
        let child = Command::new("Orthanc")
            .arg(&path)
            .stdout(Stdio::null())
            .stderr(log)
            .spawn()
            .unwrap_or_else(|e| {
                panic!("cannot start Orthanc ({e}): install orthanc (.ci/run does)")
            });
        let o = Orthanc {
            child,
            http: format!("http://127.0.0.1:{http}"),
            client: reqwest::Client::new(),
            dir,
        };
        let start = Instant::now();
        loop {
            if let Ok(r) = o.client.get(format!("{}/system", o.http)).send().await
                && r.status().is_success()
            {
                return o;
            }
            assert!(
                start.elapsed() < Duration::from_secs(30),
                "Orthanc did not start: {}",
                std::fs::read_to_string(o.dir.join("orthanc.log")).unwrap_or_default()
            );
            tokio::time::sleep(Duration::from_millis(100)).await;
        }
    }

    /// Its STOW-RS studies endpoint.
    pub fn stow_url(&self) -> String {
        format!("{}/dicom-web/studies", self.http)
    }

    /// `POST /tools/find` at `level` for one study, expanded.
    pub async fn find(&self, level: &str, study_uid: &str) -> Vec<Value> {
        let body = serde_json::json!({
            "Level": level,
            "Query": {"StudyInstanceUID": study_uid},
            "Expand": true,
        });
        let r = self
            .client
            .post(format!("{}/tools/find", self.http))
            .json(&body)
            .send()
            .await
            .expect("Orthanc /tools/find");
        assert!(
            r.status().is_success(),
            "Orthanc /tools/find: {}",
            r.status()
        );
        r.json::<Vec<Value>>().await.expect("Orthanc JSON")
    }
}

impl Drop for Orthanc {
    fn drop(&mut self) {
        let _ = self.child.kill();
        let _ = self.child.wait();
    }
}
