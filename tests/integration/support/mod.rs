//! What the tests share; no test module imports another, they all import
//! from here.
//!
//! - `app`: the server under test (the real binary on a free port) and its
//!   HTTP client; every JSON answer is checked against openapi.yaml
//!   (`openapi`).
//! - `peers`: the real peers (DCMTK, dicom3tools, poppler, Chromium,
//!   Python packages) and the one policy for a missing one, `peer(name)`;
//!   `orthanc`, `postgres` and `browser` start Orthanc, PostgreSQL and a
//!   headless Chromium.
//! - `fixtures`: studies written as DICOM files, phantom tables, analysis
//!   requests; `dicom`: stored files compared with sent ones, C-STORE by
//!   hand; `dicomweb` and `studies`: DICOMweb requests, STOW-RS and the
//!   waits for a study's arrival.
//! - `scenarios`: API scenarios that run on SQLite from their own test
//!   files and on PostgreSQL from `cluster`.
//! - the ground truth of the numerical tests, shared by them and the
//!   surveys, named after the test file it came from: `phantom` (the tube),
//!   `robust`, `windowed`, `information` (the Cramér–Rao bound),
//!   `appearance` and `errormodel` (the rendered anatomy); `env` reads a
//!   survey's knob.

pub mod app;
pub mod appearance;
pub mod browser;
pub mod dicom;
pub mod dicomweb;
pub mod errormodel;
pub mod fixtures;
pub mod information;
pub mod openapi;
pub mod orthanc;
pub mod peers;
pub mod phantom;
pub mod postgres;
pub mod robust;
pub mod scenarios;
pub mod studies;
pub mod windowed;

/// A number from the environment, or `d`: the knobs of the surveys and of
/// a few slow tests (NOISE, SLICE, SEED, DRAWS, ...).
pub fn env(k: &str, d: f64) -> f64 {
    std::env::var(k)
        .ok()
        .and_then(|v| v.parse().ok())
        .unwrap_or(d)
}
