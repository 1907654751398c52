//! ctaflow: pulsatile aortic blood flow from ECG-gated (4D) CT angiography.
//!
//! - [`engine`]: the numerical core (area table -> flow), pure: no I/O, no async.
//! - [`imaging`]: DICOM instances -> index, phases, 4D volume (HU).
//! - [`phantom`]: ground-truth phantoms for checking imaging against a known answer.
//! - [`pipeline`]: a study through imaging and the engine, for the CLI and the service.
//! - [`plan`]: before the scan, the precision a CT protocol will give.
//! - [`reference`]: reference data carried (the published inflow waveform).
//! - [`report`]: CSV (and plots) from a reconstruction.
//! - [`service`]: the HTTP service: SQLite store, durable job queue, API.
//! - [`cli`]: reading and writing the command line's files.
//! - [`fuzz`]: the fuzz targets' entry points (arbitrary bytes through the request paths).

pub mod cli;
pub mod engine;
pub mod fuzz;
pub mod imaging;
pub mod phantom;
pub mod pipeline;
pub mod plan;
pub mod reference;
pub mod report;
pub mod service;
