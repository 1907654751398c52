//! The tests' real peers, and the one policy for a missing one.
//!
//! The peers are independently written programs the service must agree
//! with: Orthanc with its DICOMweb plugin, DCMTK's tools, dicom3tools,
//! poppler, PostgreSQL, headless Chromium with chromedriver, and a Python
//! venv under target/peers with pinned packages (dicomweb-client,
//! schemathesis). `.ci/run` installs the Debian packages.
//!
//! A test names every peer it needs at its start, through [`peer`]: in CI
//! (the environment variable `CI` set, to anything but "", "0" or "false")
//! a missing peer fails the test with a message naming it and how to
//! install it; elsewhere the test prints that it skips and returns.
//!
//! Here too: running a tool to completion ([`run`], [`tool`]) and DCMTK's
//! `storescp` as a daemon ([`storescp`]).

use std::net::TcpStream;
use std::path::{Path, PathBuf};
use std::process::{Child, Command, Output, Stdio};
use std::sync::Mutex;
use std::time::{Duration, Instant};

use crate::support::app::free_port;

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
    "PyJWT==2.15.1",
    "cryptography==50.0.2",
    "cffi==2.1.1",
    "pycparser==3.12",
];

/// Orthanc's DICOMweb plugin, where Debian's `orthanc-dicomweb` puts it.
pub const DICOMWEB_PLUGIN: &str = "/usr/share/orthanc/plugins/libOrthancDicomWeb.so";

/// Whether the tests run in CI: `CI` set to anything but "", "0" or
/// "false" (CI services set `CI=true`; some set another value).
pub fn in_ci() -> bool {
    std::env::var("CI")
        .is_ok_and(|v| !matches!(v.trim().to_ascii_lowercase().as_str(), "" | "0" | "false"))
}

/// The one policy for a missing peer: where peer `name` is, or, when it is
/// missing, a failure in CI (naming the peer and how to install it) and
/// elsewhere a note that the test skips it (then `None`, and the test
/// returns). `name` is a program (`echoscu`, `dciodvfy`, `pdftotext`,
/// `chromium`, `chromedriver`, `python3`, `Orthanc`, which also needs its
/// DICOMweb plugin) or `postgresql` (the directory of `initdb` and `pg_ctl`).
pub fn peer(name: &str) -> Option<PathBuf> {
    if let Some(found) = locate(name) {
        return Some(found);
    }
    let install = install_hint(name);
    assert!(
        !in_ci(),
        "peer {name} is missing: {install} (.ci/run installs it)"
    );
    eprintln!("skipped: peer {name} is missing ({install})");
    None
}

/// How to install a peer, for the message of a missing one.
fn install_hint(name: &str) -> &'static str {
    match name {
        "echoscu" | "storescu" | "storescp" | "dsrdump" | "dcm2pdf" | "dcmdump" => {
            "apt-get install dcmtk"
        }
        "dciodvfy" => "apt-get install dicom3tools",
        "pdfinfo" | "pdftotext" | "pdftoppm" => "apt-get install poppler-utils",
        "Orthanc" => "apt-get install orthanc orthanc-dicomweb",
        "postgresql" => "apt-get install postgresql (its initdb and pg_ctl)",
        "chromium" => "apt-get install chromium",
        "chromedriver" => "apt-get install chromium-driver",
        "python3" => "apt-get install python3 python3-venv",
        "curl" => "apt-get install curl",
        "openssl" => "apt-get install openssl",
        "zip" => "apt-get install zip",
        _ => "see .ci/run",
    }
}

/// Where a peer is, without the policy (for the launchers, once the test
/// has asked [`peer`]).
pub fn locate(name: &str) -> Option<PathBuf> {
    match name {
        "Orthanc" => find("Orthanc").filter(|_| Path::new(DICOMWEB_PLUGIN).exists()),
        "postgresql" => pg_bin(),
        "chromium" => first_file(&["/usr/bin/chromium", "/usr/bin/chromium-browser"]),
        "chromedriver" => first_file(&["/usr/bin/chromedriver", "/usr/lib/chromium/chromedriver"]),
        program => find(program),
    }
}

fn first_file(paths: &[&str]) -> Option<PathBuf> {
    paths.iter().map(PathBuf::from).find(|p| p.is_file())
}

/// Where `program` is: on the PATH, or in /usr/sbin (Orthanc's place).
pub fn find(program: &str) -> Option<PathBuf> {
    let path = std::env::var_os("PATH").unwrap_or_default();
    std::env::split_paths(&path)
        .chain([PathBuf::from("/usr/sbin")])
        .map(|d| d.join(program))
        .find(|p| p.is_file())
}

/// The directory of `initdb` and `pg_ctl`: Debian keeps them under
/// /usr/lib/postgresql/<major>/bin, off the PATH. The newest major wins;
/// then the PATH.
fn pg_bin() -> Option<PathBuf> {
    let mut found: Vec<(u32, PathBuf)> = std::fs::read_dir("/usr/lib/postgresql")
        .into_iter()
        .flatten()
        .flatten()
        .filter_map(|e| {
            let major = e.file_name().to_str()?.parse().ok()?;
            let bin = e.path().join("bin");
            bin.join("initdb").exists().then_some((major, bin))
        })
        .collect();
    found.sort();
    if let Some((_, bin)) = found.pop() {
        return Some(bin);
    }
    std::env::var_os("PATH")
        .map(|p| std::env::split_paths(&p).collect::<Vec<_>>())
        .unwrap_or_default()
        .into_iter()
        .find(|d| d.join("initdb").exists() && d.join("pg_ctl").exists())
}

/// The venv's python, created and filled on first use.
pub fn python() -> Option<PathBuf> {
    static LOCK: Mutex<()> = Mutex::new(());
    let _guard = LOCK.lock().unwrap_or_else(|e| e.into_inner());
    peer("python3")?;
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

/// Runs a peer tool to completion (the test has asked `peer` for it first);
/// panics naming the package when it cannot be started.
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

impl Daemon {
    /// `child`, once it listens on `port` (killed when dropped).
    pub fn wait_for(mut child: Child, port: u16, what: &str) -> Daemon {
        wait_for_port(port, &mut child, what);
        Daemon { child, port }
    }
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
    storescp_with(aet, out_dir, &[])
}

/// [`storescp`] with more options (e.g. `+tls KEY CERT +cf CA`).
pub fn storescp_with(aet: &str, out_dir: &Path, extra: &[&str]) -> Daemon {
    let port = free_port();
    let mut child = Command::new("storescp")
        .args(extra)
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
