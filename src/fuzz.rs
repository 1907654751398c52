//! The entry points of the coverage-guided fuzz targets (`tests/fuzz`, run
//! with cargo-fuzz) and of the replay of their corpora in the test suite.
//! Each takes arbitrary bytes through the same code a request takes and
//! returns what the server would answer: `Ok` with a short summary when the
//! input is accepted, `Err` with the message a client would read. A panic,
//! an unbounded allocation or a hang is the bug a fuzzer looks for.

use std::convert::Infallible;
use std::io::{Cursor, Write};
use std::path::PathBuf;

use axum::body::Bytes;

use crate::engine::AreaTable;
use crate::engine::options::AnalysisOptions;
use crate::imaging::instance::identify;
use crate::imaging::read_instance;
use crate::service::dicom_json;
use crate::service::dicomweb::qido::{Level, Query};
use crate::service::http::analyses::{CreateQuery, accept_input};
use crate::service::multipart::{Reader, boundary};
use crate::service::storage::upload::{Entry, RATIO_FREE_BYTES, extract};

/// What the server would make of one input.
pub type Outcome = Result<String, Refused>;

/// Why the server would refuse an input: the message a client would read.
#[derive(Clone, PartialEq, Eq, thiserror::Error)]
#[error("{0}")]
pub struct Refused(pub String);

impl From<String> for Refused {
    fn from(message: String) -> Self {
        Self(message)
    }
}

/// The message, as a corpus check reads it.
impl std::ops::Deref for Refused {
    type Target = str;

    fn deref(&self) -> &str {
        &self.0
    }
}

/// Shown as the message itself, as a failed check prints it.
impl std::fmt::Debug for Refused {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        std::fmt::Debug::fmt(&self.0, f)
    }
}

/// One fuzz target's entry point.
pub type Target = fn(&[u8]) -> Outcome;

/// The work budget of a job as the server's default sets it, seconds.
const BUDGET_SECONDS: f64 = 60.0;
/// Most bytes a fuzzed zip may expand to: far below the server's default,
/// so that one input stays within a fuzzer's memory and time per run.
const ZIP_BUDGET_BYTES: u64 = 64 << 20;
const ZIP_MAX_ENTRIES: usize = 1000;
const ZIP_MAX_RATIO: u64 = 200;
// An entry below the ratio check's threshold must fit the budget.
const _: () = assert!(RATIO_FREE_BYTES <= ZIP_BUDGET_BYTES);

/// A scratch directory of this process for the checks that read files.
fn scratch() -> Result<PathBuf, Refused> {
    let dir = std::env::temp_dir().join(format!("ctaflow-fuzz-{}", std::process::id()));
    std::fs::create_dir_all(&dir).map_err(|e| format!("scratch directory: {e}"))?;
    Ok(dir)
}

/// One file as a DICOM upload: the instance check every ingest path runs,
/// then the header read for the DICOM JSON model (or, for a refused file,
/// the UIDs the failure report names).
pub fn dicom_instance(data: &[u8]) -> Outcome {
    let mut file =
        tempfile::NamedTempFile::new_in(scratch()?).map_err(|e| format!("temporary file: {e}"))?;
    file.write_all(data)
        .and_then(|()| file.flush())
        .map_err(|e| format!("temporary file: {e}"))?;
    match read_instance(file.path()) {
        Ok(meta) => {
            let header = dicom_json::read_header(file.path()).map_err(|e| e.to_string())?;
            Ok(format!(
                "instance {} of study {} ({} header bytes)",
                meta.sop_instance_uid,
                meta.study_uid,
                header.len()
            ))
        }
        Err(e) => {
            let (class, instance) = identify(file.path());
            Err(Refused(format!(
                "{e} (class {class:?}, instance {instance:?})"
            )))
        }
    }
}

/// A STOW-RS body: the first line is the Content-Type's boundary, the
/// rest the body, fed to the reader in chunks whose size the first byte
/// of the body chooses (so that delimiters fall across chunk edges).
pub fn stow_multipart(data: &[u8]) -> Outcome {
    let (line, body) = split_at_newline(data);
    let content_type = format!(
        "multipart/related; type=\"application/dicom\"; boundary={}",
        String::from_utf8_lossy(line)
    );
    let b = boundary(&content_type).map_err(|e| e.to_string())?;
    let size = 1 + usize::from(body.first().copied().unwrap_or(0)) * 37;
    let chunks: Vec<Result<Bytes, Infallible>> = body
        .chunks(size)
        .map(|c| Ok(Bytes::copy_from_slice(c)))
        .collect();
    let runtime = tokio::runtime::Builder::new_current_thread()
        .build()
        .map_err(|e| e.to_string())?;
    runtime.block_on(async move {
        let mut reader = Reader::new(futures_util::stream::iter(chunks), &b, 1 << 30);
        let mut parts = Vec::new();
        while let Some(headers) = reader.next_part().await.map_err(|e| e.to_string())? {
            let mut len = 0usize;
            while let Some(chunk) = reader.read_chunk().await.map_err(|e| e.to_string())? {
                len += chunk.len();
            }
            parts.push(format!("{:?}: {len} bytes", headers.media_type()));
        }
        Ok(format!("{} parts: {}", parts.len(), parts.join(", ")))
    })
}

fn split_at_newline(data: &[u8]) -> (&[u8], &[u8]) {
    match data.iter().position(|&b| b == b'\n') {
        Some(i) => (&data[..i], &data[i + 1..]),
        None => (data, &[]),
    }
}

/// A zip upload: opened, and every entry expanded by the server's own
/// extraction with its name, ratio and size checks.
pub fn zip_archive(data: &[u8]) -> Outcome {
    let mut za = zip::ZipArchive::new(Cursor::new(data))
        .map_err(|e| format!("not a readable zip archive: {e}"))?;
    if za.len() > ZIP_MAX_ENTRIES {
        return Err(Refused(format!("the zip has {} entries", za.len())));
    }
    let dir = scratch()?;
    let mut remaining = ZIP_BUDGET_BYTES;
    let mut report = Vec::new();
    for i in 0..za.len() {
        match extract(&mut za, i, &dir, remaining, ZIP_MAX_RATIO) {
            Entry::File(name, spooled) => {
                remaining -= spooled.len;
                report.push(format!("{name}: {} bytes", spooled.len));
            }
            Entry::Skip(name, why) => report.push(format!("{name}: skipped, {why}")),
            Entry::Bad(name, why) => report.push(format!("{name}: refused, {why}")),
            Entry::OverBudget(name) => {
                report.push(format!("{name}: over the budget"));
                break;
            }
        }
    }
    Ok(report.join("; "))
}

/// `POST /v1/analyses` with a JSON body. Bytes before a NUL are the
/// `options` query parameter, the rest the body.
pub fn area_table_json(data: &[u8]) -> Outcome {
    let (options, body) = split_at_nul(data);
    let query = CreateQuery {
        options,
        ..Default::default()
    };
    summarise(accept_input(
        "application/json",
        query,
        body,
        BUDGET_SECONDS,
    ))
}

/// `POST /v1/analyses` with a CSV body; the first line is the heart rate
/// query parameter, the rest the table.
pub fn area_table_csv(data: &[u8]) -> Outcome {
    let (line, body) = split_at_newline(data);
    let heart_rate_bpm = std::str::from_utf8(line)
        .ok()
        .and_then(|s| s.trim().parse().ok());
    let query = CreateQuery {
        heart_rate_bpm,
        ..Default::default()
    };
    summarise(accept_input("text/csv", query, body, BUDGET_SECONDS))
}

/// The analysis options (as the `options` of a request) on a small valid
/// table: parsed, checked by every rule and costed against the budget.
pub fn options_json(data: &[u8]) -> Outcome {
    let options: AnalysisOptions = serde_json::from_slice(data).map_err(|e| e.to_string())?;
    let table = AreaTable {
        heart_rate_bpm: 72.0,
        phases: (0..10).map(|i| f64::from(i) / 10.0).collect(),
        positions_cm: (0..=20).map(|j| f64::from(j) * 0.5).collect(),
        areas_cm2: (0..10)
            .map(|i| vec![4.0 + 0.2 * (f64::from(i) * 0.6).sin(); 21])
            .collect(),
        temporal_window_s: None,
        error_correlation_mm: None,
        area_error_sd_cm2: None,
    };
    crate::engine::validate(&table, &options).map_err(|e| e.to_string())?;
    crate::engine::budget::check(&table, &options, BUDGET_SECONDS)
        .map(|e| format!("estimated {:.3} s", e.seconds()))
        .map_err(|e| Refused(e.to_string()))
}

/// A QIDO-RS query string at each of the three levels.
pub fn qido_query(data: &[u8]) -> Outcome {
    let raw = String::from_utf8_lossy(data);
    let mut out = Vec::new();
    for level in [Level::Study, Level::Series, Level::Instance] {
        match Query::parse(Some(&raw), level) {
            Ok(q) => out.push(format!("{level:?}: {q:?}")),
            Err(p) => out.push(format!("{level:?}: {} {}", p.status, p.detail)),
        }
    }
    Ok(out.join("; "))
}

fn split_at_nul(data: &[u8]) -> (Option<String>, &[u8]) {
    match data.iter().position(|&b| b == 0) {
        Some(i) => (
            Some(String::from_utf8_lossy(&data[..i]).into_owned()),
            &data[i + 1..],
        ),
        None => (None, data),
    }
}

fn summarise(
    result: Result<crate::service::jobs::AreaTableInput, crate::service::error::Problem>,
) -> Outcome {
    match result {
        Ok(input) => Ok(format!(
            "{} phases x {} positions",
            input.areas.phases.len(),
            input.areas.positions_cm.len()
        )),
        Err(p) => Err(Refused(format!("{} {}", p.status, p.detail))),
    }
}

/// The fuzz targets by name, as `tests/fuzz/fuzz_targets` and the corpus
/// folders name them.
pub const TARGETS: &[(&str, Target)] = &[
    ("dicom_instance", dicom_instance),
    ("stow_multipart", stow_multipart),
    ("zip_archive", zip_archive),
    ("area_table_json", area_table_json),
    ("area_table_csv", area_table_csv),
    ("options_json", options_json),
    ("qido_query", qido_query),
];
