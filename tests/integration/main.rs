//! One integration-test binary: the CLI, the engine's accuracy against
//! ground truth from the forward solver, and the HTTP service.

// Some test functions are still longer than clippy.toml allows: they are
// being split; until then the limit is not applied to the tests.
#![allow(clippy::too_many_lines)]

mod appearance;
mod chaos;
mod cli;
mod clinical;
mod cluster;
mod dashboard;
mod dicomweb;
mod dicomweb_peers;
mod dimse;
mod engine;
mod errormodel;
mod fuzz;
mod hardening;
mod house;
mod imaging;
mod information;
mod openapi;
mod patients;
mod plan_page;
mod quickstart;
mod render;
mod reports;
mod robust;
mod schemathesis;
mod security;
mod segmentation;
mod service;
mod studies;
mod support;
mod surveys;
mod windowed;
