//! One integration-test binary: the CLI and the engine's accuracy against
//! ground truth from the forward solver.

mod cli;
mod engine;
mod phantom;
