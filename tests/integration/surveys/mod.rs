//! Surveys, probes and calibrations: `#[ignore]`d tests that print what
//! they find for a researcher to read (tables of settings, error budgets,
//! calibrations), not regressions. Nothing in CI runs them. Each one's doc
//! comment gives the command that runs it and its knobs (environment
//! variables), e.g.
//!
//! ```text
//! cargo test --release --test integration surveys::robust::robust_survey -- --ignored --nocapture
//! ```
//!
//! `cargo test --release --test integration surveys:: -- --ignored --list`
//! lists them. Their ground truth is shared with the tests in `support/`.
//! Ignored tests that are regressions too slow for CI stay in their test
//! file (`chaos::kills_at_random_moments_lose_and_duplicate_nothing`).

mod appearance;
mod errormodel;
mod information;
mod plan;
mod robust;
mod windowed;
