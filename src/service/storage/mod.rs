//! What the service keeps: the store (index, queue, results; SQLite or
//! PostgreSQL), the archive of DICOM instances and its index writer, the
//! transfers under way, and uploads (zip, form) spooled into the archive.

pub(crate) mod archive;
pub(crate) mod arrivals;
pub(crate) mod index_writer;
pub(crate) mod spool;
pub(crate) mod store;
pub(crate) mod summary;
pub(crate) mod upload;

pub use archive::Archive;
pub use store::{Backend, DeleteOutcome, JobStatus, Outcome, Store, Summary};
