//! The report tests' command-line peers: the DCMTK, dicom3tools and
//! poppler tools (Orthanc is in `orthanc`). `.ci/run` installs them; a
//! missing one fails the test (never a silent skip).

use std::process::{Command, Output};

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
