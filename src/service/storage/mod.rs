//! What the service keeps: the store (index, queue, results; SQLite or
//! PostgreSQL), the archive of DICOM instances and its index writer, the
//! transfers under way, and uploads (zip, form) spooled into the archive.

pub mod archive;
pub mod arrivals;
pub mod index_writer;
pub mod spool;
pub mod store;
pub mod summary;
pub mod upload;
