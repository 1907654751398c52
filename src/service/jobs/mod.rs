//! The analyses: the durable queue and its workers, what each kind of job
//! does, the CPU pool they run on, admission of a study to the queue, and
//! the automatic analysis of studies that stopped arriving.

pub mod admission;
pub mod auto;
pub mod cpu;
pub mod kind;
pub mod output;
pub mod queue;
pub mod study;

pub use kind::{AreaTableInput, KIND_AREA_TABLE, execute, study_of};
pub use output::{JobOutput, Progress, summary};
