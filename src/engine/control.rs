//! What a runner of the engine holds to stop it: its [`Control`] (defined in
//! stop.rs) and a reconstruction under it. Re-exports only, so the
//! numeric modules can reach the stop machinery without reaching back here.

pub use super::reconstruct::reconstruct_within;
pub use super::stop::{Control, Stopped, checkpoint, run};
