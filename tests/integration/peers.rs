//! Real peers for the tests: a Python venv under target/peers with pinned
//! packages (dicomweb-client), and where the peer programs are (Orthanc
//! itself is in `orthanc`). `.ci/run` installs the Debian packages;
//! with CI=true a missing peer fails the test instead of skipping it.

use std::path::{Path, PathBuf};
use std::process::Command;
use std::sync::Mutex;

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

/// Where `program` is: on the PATH, or in /usr/sbin (Orthanc's place).
pub fn find(program: &str) -> Option<PathBuf> {
    let path = std::env::var_os("PATH").unwrap_or_default();
    std::env::split_paths(&path)
        .chain([PathBuf::from("/usr/sbin")])
        .map(|d| d.join(program))
        .find(|p| p.is_file())
}

/// Whether a peer program is there; outside CI a missing one skips the
/// test with a note, in CI it fails.
pub fn have(program: &str) -> bool {
    let found = find(program).is_some();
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
