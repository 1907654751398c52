//! The numerical engine: pure functions from an area table to the flow. No
//! I/O, no async; it knows nothing of HTTP, SQL or DICOM.

pub mod budget;
pub mod control;
pub mod error;
mod field;
pub mod flow_figures;
mod optimize;
pub mod options;
mod periodic;
pub mod reconstruct;
pub mod result;
pub mod robust;
mod search;
pub(crate) mod spline;
mod stop;
pub mod table;
pub mod trig;
pub mod verdict;
pub mod window;

pub use error::{EngineError, InputError};
pub use options::{AnalysisOptions, Method};
pub use reconstruct::{reconstruct, validate};
pub use result::{Reconstruction, Status};
pub use table::AreaTable;
