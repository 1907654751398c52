//! The README's quick start, run as written: its one `sh` block, in an
//! empty directory, with `ctaflow` on PATH and the service on a free port.
//! It must end in a measured result and stop the server it started.

use std::io::Read;
use std::path::Path;
use std::process::{Command, Stdio};
use std::time::{Duration, Instant};

use crate::support::app::free_port;
use crate::support::peers::peer;

/// The first ```sh block under the heading `## Quick start`.
fn quick_start(readme: &str) -> Option<String> {
    let after = readme.split("\n## Quick start\n").nth(1)?;
    let section = after.split("\n## ").next()?;
    let body = section.split("```sh\n").nth(1)?;
    Some(body.split("\n```").next()?.to_owned())
}

#[test]
fn the_readme_quick_start_ends_in_a_measured_result() {
    for tool in ["curl", "zip"] {
        if peer(tool).is_none() {
            return;
        }
    }
    let root = Path::new(env!("CARGO_MANIFEST_DIR"));
    let readme = std::fs::read_to_string(root.join("README.md")).expect("README.md");
    let block = quick_start(&readme).expect("README.md has a ```sh block under ## Quick start");
    assert!(
        block.contains("127.0.0.1:8080"),
        "the quick start talks to the service on its default address"
    );
    let port = free_port();
    let address = format!("127.0.0.1:{port}");
    let script = block.replace("127.0.0.1:8080", &address);
    let dir = tempfile::tempdir().expect("a temporary directory");
    let bin = Path::new(env!("CARGO_BIN_EXE_ctaflow"))
        .parent()
        .expect("the binary's folder");
    let path = format!(
        "{}:{}",
        bin.display(),
        std::env::var("PATH").unwrap_or_default()
    );
    let mut child = std::os::unix::process::CommandExt::process_group(
        Command::new("bash")
            .args(["-euo", "pipefail", "-c", &script])
            .current_dir(dir.path())
            .env("PATH", path)
            .env("CTAFLOW_LISTEN", &address)
            .stdout(Stdio::piped())
            .stderr(Stdio::piped()),
        0,
    )
    .spawn()
    .expect("bash starts");
    // Read both pipes while the script runs, so a full pipe cannot stall it.
    let drain = |pipe: Option<Box<dyn std::io::Read + Send>>| {
        std::thread::spawn(move || {
            let mut text = String::new();
            if let Some(mut p) = pipe {
                let _ = p.read_to_string(&mut text);
            }
            text
        })
    };
    let stdout = drain(child.stdout.take().map(|p| Box::new(p) as _));
    let stderr = drain(child.stderr.take().map(|p| Box::new(p) as _));
    let started = Instant::now();
    let limit = Duration::from_secs(600);
    let status = loop {
        if let Some(s) = child.try_wait().expect("the quick start's status") {
            break Some(s);
        }
        if started.elapsed() > limit {
            let _ = Command::new("kill")
                .args(["-9", "--", &format!("-{}", child.id())])
                .status();
            break None;
        }
        std::thread::sleep(Duration::from_millis(200));
    };
    let (stdout, stderr) = (
        stdout.join().unwrap_or_default(),
        stderr.join().unwrap_or_default(),
    );
    let log = std::fs::read_to_string(dir.path().join("serve.log")).unwrap_or_default();
    let said = format!(
        "stdout:\n{}\nstderr:\n{}\nserve.log (tail):\n{}",
        stdout,
        stderr,
        log.lines().rev().take(20).collect::<Vec<_>>().join("\n")
    );
    let status = status.unwrap_or_else(|| panic!("the quick start took over {limit:?}\n{said}"));
    eprintln!(
        "quick start: {:.0} s, {status}\n{said}",
        started.elapsed().as_secs_f64()
    );
    assert!(status.success(), "the quick start failed\n{said}");
    assert!(
        stdout.contains("Flow measured"),
        "the quick start prints the measured headline\n{said}"
    );
    assert!(
        std::net::TcpStream::connect(&address).is_err(),
        "the quick start leaves its server running on {address}"
    );
}

#[test]
fn the_quick_start_block_is_found_where_the_readme_puts_it() {
    let text =
        "# x\n\n## Quick start\nprose\n```sh\necho one\necho two\n```\n## Next\n```sh\nno\n```\n";
    assert_eq!(quick_start(text).as_deref(), Some("echo one\necho two"));
    assert_eq!(quick_start("# x\n## Other\n```sh\nno\n```\n"), None);
}
