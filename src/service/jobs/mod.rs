//! The analyses: the durable queue and its workers, what each kind of job
//! does, the CPU pool they run on, admission of a study to the queue, and
//! the automatic analysis of studies that stopped arriving.

pub(crate) mod admission;
pub(crate) mod auto;
pub(crate) mod cpu;
pub(crate) mod kind;
pub(crate) mod output;
pub(crate) mod queue;
pub(crate) mod study;

pub use kind::{AreaTableInput, KIND_AREA_TABLE, execute, study_of};
pub use output::{JobOutput, Progress, summary};
