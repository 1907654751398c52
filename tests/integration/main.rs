//! One integration-test binary: the CLI, the engine's accuracy against
//! ground truth from the forward solver, and the HTTP service.

// Some test functions are still longer than clippy.toml allows: they are
// being split; until then the limit is not applied to the tests.
#![allow(clippy::too_many_lines)]

mod app;
mod appearance;
mod chaos;
mod cli;
mod cluster;
mod dashboard;
mod dicomweb;
mod dicomweb_peers;
mod dimse;
mod dimse_peers;
mod engine;
mod errormodel;
mod fuzz;
mod hardening;
mod imaging;
mod information;
mod openapi;
mod orthanc;
mod peers;
mod phantom;
mod render;
mod report_peers;
mod reports;
mod robust;
mod schemathesis;
mod segmentation;
mod service;
mod studies;
mod windowed;
