//! A received file before it is stored: in memory when small, else in a
//! temporary file in the data directory, with its digest.

use std::io::Write;
use std::path::Path;

use sha2::{Digest, Sha256};
use tempfile::NamedTempFile;

/// An upload written to a temporary file in the data dir, with its digest.
pub struct Spooled {
    pub file: NamedTempFile,
    pub len: u64,
    pub sha256: String,
}

/// A part of an upload: in memory when small, else spooled to disk.
pub enum Received {
    Memory(Vec<u8>),
    Spooled(Spooled),
}

/// A file held in memory written to a new temporary file in `dir`, with
/// its digest (blocking: run it off the runtime).
pub fn write_spool(dir: &Path, bytes: &[u8]) -> std::io::Result<Spooled> {
    let mut file = tempfile::Builder::new()
        .prefix("upload-")
        .tempfile_in(dir)?;
    file.write_all(bytes)?;
    Ok(Spooled {
        file,
        len: bytes.len() as u64,
        sha256: hex::encode(Sha256::digest(bytes)),
    })
}
