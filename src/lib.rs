//! ctaflow: pulsatile aortic blood flow from ECG-gated (4D) CT angiography.
//!
//! - [`engine`]: the numerical core (area table -> flow), pure.
//! - [`cli`]: reading and writing the command line's files.

pub mod cli;
pub mod engine;
