//! Streaming uploads: request bodies and multipart parts are written to
//! temporary files as they arrive (hashing on the way), or, for parts up to
//! [`MEMORY_PART_MAX`], held in memory until they are made durable; zips
//! are expanded one entry at a time under limits. Nothing holds a whole
//! upload in memory.

use std::fmt::Display;
use std::io::{Read, Write};
use std::path::{Path, PathBuf};

use axum::body::Bytes;
use futures_util::{Stream, StreamExt};
use sha2::{Digest, Sha256};
use tokio::io::AsyncWriteExt;

use crate::service::multipart::MultipartError;
use crate::service::storage::archive::{Archive, FileReport};
use crate::service::storage::arrivals::Transfer;
use crate::service::storage::spool::{Received, Spooled};

/// A body stream that hands out one chunk per poll and then yields to the
/// runtime: a reader that buffers whatever is ready (multer does) then
/// buffers one chunk, not everything a fast client has already sent.
pub struct Paced<S> {
    inner: S,
    yielded: bool,
}

impl<S> Paced<S> {
    pub fn new(inner: S) -> Self {
        Self {
            inner,
            yielded: false,
        }
    }
}

impl<S: Stream + Unpin> Stream for Paced<S> {
    type Item = S::Item;

    fn poll_next(
        mut self: std::pin::Pin<&mut Self>,
        cx: &mut std::task::Context<'_>,
    ) -> std::task::Poll<Option<S::Item>> {
        if self.yielded {
            self.yielded = false;
            cx.waker().wake_by_ref();
            return std::task::Poll::Pending;
        }
        let r = std::pin::Pin::new(&mut self.inner).poll_next(cx);
        self.yielded = r.is_ready();
        r
    }
}

#[derive(Debug, Clone, Copy)]
pub struct UploadLimits {
    /// Bytes of one request body.
    pub max_upload_bytes: u64,
    /// Entries in one zip.
    pub max_zip_entries: usize,
    /// Parts in one STOW-RS request.
    pub max_stow_parts: usize,
    /// Bytes all entries of one zip may expand to.
    pub max_zip_uncompressed_bytes: u64,
    /// Most an entry may expand over its compressed size (entries up to
    /// [`RATIO_FREE_BYTES`] excepted).
    pub max_zip_ratio: u64,
}

/// Entries this small may compress as well as they like.
pub const RATIO_FREE_BYTES: u64 = 1 << 20;

#[derive(Debug, thiserror::Error)]
pub enum UploadError {
    #[error("the upload exceeds the limit of {0} bytes")]
    TooLarge(u64),
    #[error(
        "the request has more than {0} parts, the limit per request (--max-stow-parts); send the rest in another"
    )]
    TooManyParts(usize),
    #[error("cannot read the request body: {0}")]
    Body(String),
    #[error("{0}")]
    Invalid(String),
    /// The framing of a multipart body is broken (the message says where).
    #[error("malformed multipart body: {0}")]
    Malformed(String),
    #[error("cannot write the upload to disk: {0}")]
    Io(#[from] std::io::Error),
}

/// Writes a stream of chunks to a new temporary file. `budget` is what is
/// left of the request's size limit and is reduced by what was written.
pub async fn spool<S, E>(
    stream: S,
    dir: &Path,
    budget: &mut u64,
    limit: u64,
) -> Result<Spooled, UploadError>
where
    S: Stream<Item = Result<Bytes, E>> + Unpin,
    E: Display,
{
    let classified = stream.map(|c| c.map_err(|e| classify_body_error(e.to_string(), limit)));
    spool_rest(&[], classified, dir, budget, limit).await
}

impl From<MultipartError> for UploadError {
    fn from(e: MultipartError) -> Self {
        match e {
            MultipartError::TooLarge(limit) => Self::TooLarge(limit),
            MultipartError::Body(m) => Self::Body(m),
            other => Self::Malformed(other.to_string()),
        }
    }
}

/// Parts up to this size are kept in memory until they are made durable:
/// the reading of the request then neither waits for a write nor hashes,
/// and the check reads the header from memory. A CT slice is 0.5 MB; at
/// most `IN_FLIGHT` parts of a request are held.
pub const MEMORY_PART_MAX: usize = 4 << 20;

/// Reads a part: into memory while it fits in `memory_max`, spooling it to
/// `dir` once it does not. `budget` is as for [`spool`].
pub async fn receive_chunks<S>(
    mut stream: S,
    dir: &Path,
    budget: &mut u64,
    limit: u64,
    memory_max: usize,
) -> Result<Received, UploadError>
where
    S: Stream<Item = Result<Bytes, UploadError>> + Unpin,
{
    let mut held = Vec::new();
    while let Some(chunk) = stream.next().await {
        let chunk = chunk?;
        charge(budget, &chunk, limit)?;
        if held.len() + chunk.len() > memory_max {
            held.extend_from_slice(&chunk);
            let spooled = spool_rest(&held, stream, dir, budget, limit).await?;
            return Ok(Received::Spooled(spooled));
        }
        held.extend_from_slice(&chunk);
    }
    Ok(Received::Memory(held))
}

/// Spools `head` (already counted against the budget), then the rest of
/// `stream`.
async fn spool_rest<S>(
    head: &[u8],
    mut stream: S,
    dir: &Path,
    budget: &mut u64,
    limit: u64,
) -> Result<Spooled, UploadError>
where
    S: Stream<Item = Result<Bytes, UploadError>> + Unpin,
{
    let file = tempfile::Builder::new()
        .prefix("upload-")
        .tempfile_in(dir)?;
    let mut out =
        tokio::io::BufWriter::with_capacity(1 << 20, tokio::fs::File::from_std(file.reopen()?));
    let mut hasher = Sha256::new();
    hasher.update(head);
    out.write_all(head).await?;
    let mut len = head.len() as u64;
    while let Some(chunk) = stream.next().await {
        let chunk = chunk?;
        let n = charge(budget, &chunk, limit)?;
        len += n;
        hasher.update(&chunk);
        out.write_all(&chunk).await?;
    }
    out.flush().await?;
    Ok(Spooled {
        file,
        len,
        sha256: hex::encode(hasher.finalize()),
    })
}

/// Takes a chunk's length from what is left of the request's limit.
fn charge(budget: &mut u64, chunk: &[u8], limit: u64) -> Result<u64, UploadError> {
    let n = chunk.len() as u64;
    if n > *budget {
        return Err(UploadError::TooLarge(limit));
    }
    *budget -= n;
    Ok(n)
}

fn classify_body_error(message: String, limit: u64) -> UploadError {
    if message.contains("size limit") || message.contains("exceeded") {
        UploadError::TooLarge(limit)
    } else {
        UploadError::Body(message)
    }
}

/// A file written while hashing it.
struct HashingFile {
    out: std::io::BufWriter<std::fs::File>,
    hasher: Sha256,
    len: u64,
}

impl Write for HashingFile {
    fn write(&mut self, buf: &[u8]) -> std::io::Result<usize> {
        let n = self.out.write(buf)?;
        self.hasher.update(&buf[..n]);
        self.len += n as u64;
        Ok(n)
    }
    fn flush(&mut self) -> std::io::Result<()> {
        self.out.flush()
    }
}

/// What became of one zip entry.
pub enum Entry {
    File(String, Spooled),
    Skip(String, &'static str),
    Bad(String, String),
    /// Expanding this entry would pass the zip's uncompressed-size limit.
    OverBudget(String),
}

/// Expands entry `i` of a zip into a temporary file, reading at most
/// `remaining + 1` bytes of it, whatever its header declares.
pub fn extract<R: std::io::Read + std::io::Seek>(
    za: &mut zip::ZipArchive<R>,
    i: usize,
    tmp: &Path,
    remaining: u64,
    max_ratio: u64,
) -> Entry {
    let mut f = match za.by_index(i) {
        Ok(f) => f,
        Err(e) => return Entry::Bad(format!("entry {i}"), format!("unreadable zip entry: {e}")),
    };
    let name: String = match f.name() {
        Ok(n) => n.chars().take(256).collect(),
        Err(_) => format!("entry {i}"),
    };
    let base = name.rsplit('/').next().unwrap_or("").to_owned();
    if f.is_dir() {
        return Entry::Skip(name, "a directory");
    }
    if name.starts_with("__MACOSX/") || base.starts_with("._") {
        return Entry::Skip(name, "a macOS resource fork");
    }
    if base.eq_ignore_ascii_case("DICOMDIR") {
        return Entry::Skip(name, "a DICOMDIR index (the instances themselves are read)");
    }
    if base.to_ascii_lowercase().ends_with(".zip") {
        return Entry::Skip(name, "a nested zip archive (not expanded)");
    }
    // What the entry may expand to by its ratio, checked on its declared
    // size first and then on what it really expands to.
    let ratio_cap = f
        .compressed_size()
        .saturating_mul(max_ratio)
        .max(RATIO_FREE_BYTES);
    let too_compressed = |size: u64| {
        format!(
            "the entry expands to more than {max_ratio} times its compressed size of {} bytes ({size} bytes or more); refused as a zip bomb",
            f.compressed_size()
        )
    };
    if f.size() > ratio_cap {
        return Entry::Bad(name, too_compressed(f.size()));
    }
    if f.size() > remaining {
        return Entry::OverBudget(name);
    }
    let compressed = f.compressed_size();
    let read_at_most = remaining.min(ratio_cap);
    let result = (|| -> std::io::Result<Spooled> {
        let file = tempfile::Builder::new().prefix("zip-").tempfile_in(tmp)?;
        let mut out = HashingFile {
            out: std::io::BufWriter::with_capacity(1 << 20, file.reopen()?),
            hasher: Sha256::new(),
            len: 0,
        };
        std::io::copy(&mut (&mut f).take(read_at_most.saturating_add(1)), &mut out)?;
        out.flush()?;
        Ok(Spooled {
            file,
            len: out.len,
            sha256: hex::encode(out.hasher.finalize()),
        })
    })();
    match result {
        Ok(s) if s.len > ratio_cap => Entry::Bad(
            name,
            format!(
                "the entry expands to more than {max_ratio} times its compressed size of {compressed} bytes; refused as a zip bomb"
            ),
        ),
        Ok(s) if s.len > remaining => Entry::OverBudget(name),
        Ok(s) => Entry::File(name, s),
        Err(e) => Entry::Bad(name, format!("corrupt zip entry: {e}")),
    }
}

/// Expands a spooled zip and ingests every entry, one at a time. Fails as a
/// whole only when the archive cannot be opened or has too many entries;
/// otherwise every entry gets a report, and entries stored before a limit
/// was hit stay stored.
pub async fn ingest_zip(
    archive: &Archive,
    zip: Spooled,
    limits: &UploadLimits,
    transfer: &Transfer,
    reports: &mut Vec<FileReport>,
) -> Result<(), UploadError> {
    let file = zip.file.reopen()?;
    let opened = tokio::task::spawn_blocking(move || zip::ZipArchive::new(file))
        .await
        .map_err(|e| UploadError::Invalid(e.to_string()))?;
    let mut za =
        opened.map_err(|e| UploadError::Invalid(format!("not a readable zip archive: {e}")))?;
    if za.len() > limits.max_zip_entries {
        return Err(UploadError::Invalid(format!(
            "the zip has {} entries; at most {} are accepted",
            za.len(),
            limits.max_zip_entries
        )));
    }
    let mut remaining = limits.max_zip_uncompressed_bytes;
    let n = za.len();
    let tmp: PathBuf = archive.tmp_dir().to_owned();
    for i in 0..n {
        let dir = tmp.clone();
        let budget = remaining;
        let ratio = limits.max_zip_ratio.max(1);
        let (back, entry) = tokio::task::spawn_blocking(move || {
            let e = extract(&mut za, i, &dir, budget, ratio);
            (za, e)
        })
        .await
        .map_err(|e| UploadError::Invalid(e.to_string()))?;
        za = back;
        match entry {
            Entry::File(name, spooled) => {
                remaining -= spooled.len;
                reports.push(archive.ingest(Some(name), spooled, None, transfer).await);
            }
            Entry::Skip(name, why) => reports.push(FileReport::skipped(Some(name), why)),
            Entry::Bad(name, why) => reports.push(FileReport::refused(Some(name), why, 0xC000)),
            Entry::OverBudget(name) => {
                reports.push(FileReport::refused(
                    Some(name),
                    format!(
                        "the zip expands beyond the limit of {} bytes; this entry and the {} after it were not read",
                        limits.max_zip_uncompressed_bytes,
                        n - i - 1
                    ),
                    0xA700,
                ));
                break;
            }
        }
    }
    Ok(())
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::service::storage::spool::write_spool;

    fn chunks(data: &[u8], size: usize) -> Vec<Result<Bytes, UploadError>> {
        data.chunks(size)
            .map(|c| Ok(Bytes::copy_from_slice(c)))
            .collect()
    }

    #[tokio::test]
    async fn a_small_part_stays_in_memory_and_a_large_one_is_spooled_whole() {
        let dir = tempfile::tempdir().unwrap();
        let data: Vec<u8> = (0..10_000u32).map(|i| (i * 7 % 251) as u8).collect();
        for (memory_max, spooled) in [(10_000, false), (9_999, true), (100, true)] {
            let mut budget = 1 << 20;
            let stream = futures_util::stream::iter(chunks(&data, 333));
            let got = receive_chunks(stream, dir.path(), &mut budget, 1 << 20, memory_max)
                .await
                .unwrap();
            assert_eq!(budget, (1 << 20) - 10_000, "the budget counts every byte");
            let s = match got {
                Received::Memory(bytes) => {
                    assert!(!spooled, "{memory_max}: held in memory");
                    assert_eq!(bytes, data);
                    write_spool(dir.path(), &bytes).unwrap()
                }
                Received::Spooled(s) => {
                    assert!(spooled, "{memory_max}: spooled");
                    s
                }
            };
            assert_eq!(std::fs::read(s.file.path()).unwrap(), data);
            assert_eq!(s.len, 10_000);
            assert_eq!(s.sha256, hex::encode(Sha256::digest(&data)));
        }
        // The budget is enforced on the way, in memory as on disk.
        let mut budget = 5_000;
        let stream = futures_util::stream::iter(chunks(&data, 333));
        let e = receive_chunks(stream, dir.path(), &mut budget, 5_000, 1 << 20).await;
        assert!(matches!(e, Err(UploadError::TooLarge(5_000))));
    }
}
