//! schemathesis (the real one, from PyPI) against openapi.yaml on a started
//! server: every check, bounded examples. A request the schema calls valid
//! must be accepted, one it calls invalid refused, and every answer must
//! match its documented schema. tests/schemathesis/ holds its configuration
//! (the answers no schema can predict, with their reasons) and the
//! multipart/related serializer for STOW-RS.

use std::path::Path;
use std::process::Command;

use crate::support::app::App;
use crate::support::peers::python;

const TOKEN: &str = "schemathesis-token";

#[test]
fn schemathesis_finds_the_schema_and_the_server_in_agreement() {
    let Some(python) = python() else { return };
    let st = python.with_file_name("st");
    let app = App::start(&["--workers", "1", "--api-tokens", TOKEN]);
    let root = Path::new(env!("CARGO_MANIFEST_DIR"));
    let out = Command::new(&st)
        .current_dir(root)
        .env("SCHEMATHESIS_HOOKS", "tests/schemathesis/hooks.py")
        .args([
            "--config-file",
            "tests/schemathesis/schemathesis.toml",
            "run",
        ])
        .arg("openapi.yaml")
        .args(["--url", &app.base])
        .args(["--header", &format!("Authorization: Bearer {TOKEN}")])
        // Every check is on by default; `--checks all` would also override
        // the per-operation settings of the configuration file.
        .args(["--max-examples", "20"])
        .args(["--request-timeout", "30", "--generation-deterministic"])
        .args(["--suppress-health-check", "all", "--no-color"])
        .output()
        .expect("run st");
    let stdout = String::from_utf8_lossy(&out.stdout);
    assert!(
        out.status.success(),
        "schemathesis found disagreements:\n{stdout}\n{}",
        String::from_utf8_lossy(&out.stderr)
    );
    // "N generated, N passed, K skipped": every generated case passed.
    let counts = stdout
        .lines()
        .find(|l| l.contains(" generated, "))
        .unwrap_or_default();
    let number = |word: &str| {
        counts
            .split(',')
            .find(|p| p.trim().ends_with(word))
            .and_then(|p| p.trim().split(' ').next()?.parse::<u64>().ok())
    };
    let (generated, passed) = (number("generated"), number("passed"));
    assert!(
        generated.is_some_and(|g| g > 500) && generated == passed,
        "not every case passed: {counts}\n{stdout}"
    );
}
