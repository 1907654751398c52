//! The DIMSE tests' DICOM peers, from Debian's packages (`.ci/run`
//! installs them): DCMTK's tools, started on free ports with their files
//! in a temporary directory (Orthanc is in `orthanc`). A peer missing on a
//! developer's machine skips its test with a message; missing in CI it
//! fails the test.

use std::net::TcpStream;
use std::path::Path;
use std::process::{Child, Command, Stdio};
use std::time::{Duration, Instant};

use crate::app::free_port;

pub use crate::peers::have;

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
