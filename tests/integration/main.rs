//! One integration-test binary: the CLI, the engine's accuracy against
//! ground truth from the forward solver, and the HTTP service.

mod app;
mod cli;
mod dashboard;
mod engine;
mod imaging;
mod openapi;
mod peers;
mod phantom;
mod render;
mod reports;
mod robust;
mod segmentation;
mod service;
mod studies;
