//! One integration-test binary: the CLI, the engine's accuracy against
//! ground truth from the forward solver, and the HTTP service.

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
mod quickstart;
mod render;
mod report_peers;
mod reports;
mod robust;
mod schemathesis;
mod segmentation;
mod service;
mod studies;
mod windowed;
