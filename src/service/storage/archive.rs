//! Stored DICOM instances: files under `<data dir>/instances`, named by the
//! SHA-256 of their bytes (never by anything from the request), and their
//! index rows. An instance is only reported stored once its file is synced
//! and its row committed.

use std::path::{Path, PathBuf};

use serde::Serialize;
use serde_json::{Map, Value};
use sqlx::AnyPool;

use crate::imaging::instance::{identify, identify_bytes};
use crate::imaging::part10::dataset_offset;
use crate::imaging::{InstanceError, InstanceMeta, read_instance_bytes, read_instance_header};

use crate::service::dicom_json;
use crate::service::storage::index_writer::{IndexWriter, Row, insert_row, touch_study};
use crate::service::storage::spool::{Received, Spooled, write_spool};
use crate::service::storage::store::{Backend, Store, StoreError, now_ms};

/// What happened to one file of a request.
#[derive(Debug, Clone, Serialize, PartialEq)]
#[serde(rename_all = "snake_case")]
pub enum FileStatus {
    /// New, now stored.
    Stored,
    /// Already stored with the same bytes: accepted, no second copy.
    Duplicate,
    /// The SOP Instance UID is stored with different bytes: the stored one is kept.
    Conflict,
    /// The SOP Instance UID was stored with different bytes, and this
    /// correction took its place (`--overwrite-instances`).
    Replaced,
    /// Not stored; `reason` says why.
    Refused,
    /// Not a DICOM instance and not meant to be one (a directory, DICOMDIR).
    Skipped,
}

/// The per-file report of an upload.
#[derive(Debug, Clone, Serialize)]
pub struct FileReport {
    /// The name the file had in the zip or form (a label only, never a path we use).
    #[serde(skip_serializing_if = "Option::is_none")]
    pub name: Option<String>,
    pub status: FileStatus,
    #[serde(skip_serializing_if = "Option::is_none")]
    pub sop_instance_uid: Option<String>,
    #[serde(skip_serializing_if = "Option::is_none")]
    pub sop_class_uid: Option<String>,
    #[serde(skip_serializing_if = "Option::is_none")]
    pub study_uid: Option<String>,
    /// For the STOW-RS Retrieve URL of the instance.
    #[serde(skip)]
    pub series_uid: Option<String>,
    #[serde(skip_serializing_if = "Option::is_none")]
    pub reason: Option<String>,
    /// For the audit trail only (hashed there), never served or logged.
    #[serde(skip)]
    pub patient_id: Option<String>,
    /// The STOW-RS Failure Reason code for refused and conflicting files.
    #[serde(skip)]
    pub failure_code: Option<u16>,
}

impl FileReport {
    pub fn refused(name: Option<String>, reason: impl Into<String>, code: u16) -> Self {
        Self {
            name,
            status: FileStatus::Refused,
            sop_instance_uid: None,
            sop_class_uid: None,
            study_uid: None,
            series_uid: None,
            reason: Some(reason.into()),
            patient_id: None,
            failure_code: Some(code),
        }
    }

    pub fn skipped(name: Option<String>, reason: impl Into<String>) -> Self {
        Self {
            status: FileStatus::Skipped,
            failure_code: None,
            ..Self::refused(name, reason, 0)
        }
    }

    /// Stored or already there: the instance is in the archive.
    pub fn accepted(&self) -> bool {
        matches!(
            self.status,
            FileStatus::Stored | FileStatus::Duplicate | FileStatus::Replaced
        )
    }
}

/// One stored instance as WADO-RS serves it.
#[derive(Debug, Clone, sqlx::FromRow)]
pub struct StoredInstance {
    pub sop_instance_uid: String,
    pub series_uid: String,
    pub transfer_syntax: String,
    pub sha256: String,
    /// The header in the DICOM JSON model (None for rows indexed before it was kept).
    pub header: Option<String>,
}

#[derive(Debug, Clone, sqlx::FromRow)]
pub struct StudyRow {
    pub study_uid: String,
    pub created_ms: i64,
    pub updated_ms: i64,
    pub instances: i64,
    pub series: i64,
    pub size_bytes: i64,
    pub modalities: Option<String>,
    /// Study Description (0008,1030) and Study Date (0008,0020, YYYYMMDD)
    /// of its instances.
    pub description: Option<String>,
    pub study_date: Option<String>,
    /// Patient ID (0010,0020) of its instances: what groups a patient's
    /// studies (never logged).
    pub patient_id: Option<String>,
}

/// How often a server renews the stamps of the studies its transfers hold,
/// and how long a stamp lasts unrenewed.
pub const ARRIVING_RENEW: std::time::Duration = std::time::Duration::from_secs(2);
const ARRIVING_STAMP_MS: i64 = 10_000;

/// A study row with its instance counts, then `rest`.
fn study_select(backend: Backend, rest: &str) -> sqlx::AssertSqlSafe<String> {
    sqlx::AssertSqlSafe(format!(
        "SELECT s.study_uid, s.created_ms, s.updated_ms, \
         COUNT(i.sop_instance_uid) AS instances, COUNT(DISTINCT i.series_uid) AS series, \
         CAST(COALESCE(SUM(i.size_bytes), 0) AS BIGINT) AS size_bytes, {} AS modalities, \
         MAX(i.study_description) AS description, MAX(i.study_date) AS study_date, \
         MAX(i.patient_id) AS patient_id \
         FROM studies s JOIN instances i ON i.study_uid = s.study_uid{rest}",
        backend.concat_distinct("i.modality")
    ))
}

/// The corrections policy: what a stored SOP Instance UID sent again with
/// other bytes does.
#[derive(Debug, Clone, Copy, Default)]
pub struct Corrections {
    /// Replace the stored instance (else: a conflict, the stored one kept).
    pub overwrite: bool,
    /// Keep the replaced file under `<data dir>/replaced/` (else remove it).
    pub keep_replaced: bool,
}

/// A spooled file read as an instance, ready for [`Archive::commit`].
pub struct Checked {
    report: FileReport,
    meta: InstanceMeta,
    header: Option<Map<String, Value>>,
    received: Received,
}

impl Checked {
    pub fn sop_instance_uid(&self) -> &str {
        &self.meta.sop_instance_uid
    }
}

#[derive(Clone)]
pub struct Archive {
    pool: AnyPool,
    backend: Backend,
    index: IndexWriter,
    changes: crate::service::storage::store::Changes,
    root: PathBuf,
    tmp: PathBuf,
    replaced: PathBuf,
    corrections: Corrections,
    /// Studies whose instances a transfer under way is still bringing.
    arrivals: crate::service::storage::arrivals::Arrivals,
    /// This server's id in the store's "arriving" stamps.
    holder: std::sync::Arc<str>,
    /// Held open (and so locked) while the server runs.
    _tmp_lock: std::sync::Arc<std::fs::File>,
}

/// An exclusive, non-blocking advisory lock (released by the kernel when
/// the process ends, however it ends).
#[cfg(unix)]
fn try_lock(file: &std::fs::File) -> bool {
    use std::os::fd::AsRawFd;
    // SAFETY: flock on a descriptor we own; no memory is involved.
    unsafe { libc::flock(file.as_raw_fd(), libc::LOCK_EX | libc::LOCK_NB) == 0 }
}

#[cfg(not(unix))]
fn try_lock(_file: &std::fs::File) -> bool {
    true
}

/// Removes the temporary directories of servers that are gone and loose
/// upload files a day old; returns how many entries were removed.
fn remove_stale_tmp(tmp_root: &Path) -> usize {
    let stale = std::time::Duration::from_secs(24 * 3600);
    let mut removed = 0;
    let Ok(entries) = std::fs::read_dir(tmp_root) else {
        return 0;
    };
    for e in entries.flatten() {
        let path = e.path();
        let name = e.file_name().to_string_lossy().into_owned();
        let Ok(kind) = e.file_type() else { continue };
        if kind.is_dir() {
            // Only directories of our own naming, with their lock free.
            let ours = uuid::Uuid::try_parse(&name).is_ok();
            let free = std::fs::File::open(path.join(".lock")).is_ok_and(|f| try_lock(&f));
            if ours && free && std::fs::remove_dir_all(&path).is_ok() {
                removed += 1;
            }
        } else if kind.is_file() && (name.starts_with("upload-") || name.starts_with("zip-")) {
            let old = e
                .metadata()
                .and_then(|m| m.modified())
                .ok()
                .and_then(|t| t.elapsed().ok())
                .is_some_and(|age| age > stale);
            if old && std::fs::remove_file(&path).is_ok() {
                removed += 1;
            }
        }
    }
    removed
}

impl Archive {
    /// Creates `instances/` and this server's own temporary directory
    /// `tmp/<id>/` under the data dir, held by a lock on `tmp/<id>/.lock`
    /// for as long as the server runs. What a killed server left is removed
    /// here: directories under `tmp/` whose lock nobody holds (a second
    /// server on the same data dir holds its own), and loose files of the
    /// older layout once a day old. Nothing there was ever reported stored.
    pub fn open(store: &Store, data_dir: &Path) -> Result<Self, StoreError> {
        let root = data_dir.join("instances");
        let tmp_root = data_dir.join("tmp");
        let replaced = data_dir.join("replaced");
        let fail = |path: &Path| {
            let path = path.display().to_string();
            move |source| StoreError::DataDir { path, source }
        };
        for dir in [&root, &tmp_root, &replaced] {
            std::fs::create_dir_all(dir).map_err(fail(dir))?;
        }
        let removed = remove_stale_tmp(&tmp_root);
        if removed > 0 {
            tracing::info!(removed, "removed what interrupted uploads left");
        }
        let tmp = tmp_root.join(uuid::Uuid::now_v7().simple().to_string());
        std::fs::create_dir_all(&tmp).map_err(fail(&tmp))?;
        let lock = tmp.join(".lock");
        let file = std::fs::File::create(&lock).map_err(fail(&lock))?;
        if !try_lock(&file) {
            return Err(fail(&lock)(std::io::Error::other(
                "cannot lock this server's temporary directory",
            )));
        }
        Ok(Self {
            pool: store.pool().clone(),
            backend: store.backend(),
            index: IndexWriter::new(store.pool().clone(), store.backend()),
            changes: store.changes().clone(),
            root,
            tmp,
            _tmp_lock: std::sync::Arc::new(file),
            replaced,
            corrections: Corrections::default(),
            arrivals: Default::default(),
            holder: uuid::Uuid::now_v7().simple().to_string().into(),
        })
    }

    pub fn with_corrections(mut self, corrections: Corrections) -> Self {
        self.corrections = corrections;
        self
    }

    /// The index, for DICOMweb queries.
    pub fn pool(&self) -> &AnyPool {
        &self.pool
    }

    pub fn backend(&self) -> Backend {
        self.backend
    }

    /// The stored instances of a study, or of one series or one instance
    /// in it, in series then instance order, for WADO-RS.
    pub async fn stored_instances(
        &self,
        study_uid: &str,
        series_uid: Option<&str>,
        sop_instance_uid: Option<&str>,
    ) -> Result<Vec<StoredInstance>, StoreError> {
        let rows: Vec<StoredInstance> = sqlx::query_as(
            "SELECT sop_instance_uid, series_uid, transfer_syntax, sha256, header FROM instances \
             WHERE study_uid = $1 AND ($2 IS NULL OR series_uid = $3) AND ($4 IS NULL OR sop_instance_uid = $5) \
             ORDER BY series_number, series_uid, instance_number, sop_instance_uid",
        )
        .bind(study_uid)
        .bind(series_uid)
        .bind(series_uid)
        .bind(sop_instance_uid)
        .bind(sop_instance_uid)
        .fetch_all(&self.pool)
        .await?;
        Ok(rows)
    }

    /// A transfer (upload, STOW-RS request, DIMSE association): the
    /// studies it notes are not complete until it is dropped.
    pub fn transfer(&self) -> crate::service::storage::arrivals::Transfer {
        self.arrivals.transfer()
    }

    /// Whether a transfer under way on this server is bringing instances
    /// of the study.
    pub fn arriving(&self, study_uid: &str) -> bool {
        self.arrivals.arriving(study_uid)
    }

    /// Whether a transfer under way here, or on another server sharing the
    /// store (its unexpired stamp), is bringing instances of the study.
    /// This server's own stamp is not read: its transfers are known here
    /// the moment they end, before the stamp is cleared.
    pub async fn arriving_anywhere(&self, study_uid: &str) -> Result<bool, StoreError> {
        if self.arriving(study_uid) {
            return Ok(true);
        }
        let others: i64 = sqlx::query_scalar(
            "SELECT COUNT(*) FROM arrivals WHERE study_uid = $1 AND holder <> $2 AND until_ms > $3",
        )
        .bind(study_uid)
        .bind(&*self.holder)
        .bind(crate::service::storage::store::now_ms())
        .fetch_one(&self.pool)
        .await?;
        Ok(others > 0)
    }

    pub fn tmp_dir(&self) -> &Path {
        &self.tmp
    }

    pub fn path_for(&self, sha256: &str) -> PathBuf {
        self.root.join(&sha256[..2]).join(format!("{sha256}.dcm"))
    }

    /// Checks a spooled file and stores it, or says why not.
    pub async fn ingest(
        &self,
        name: Option<String>,
        spooled: Spooled,
        study_scope: Option<&str>,
        transfer: &crate::service::storage::arrivals::Transfer,
    ) -> FileReport {
        match self
            .check(name, Received::Spooled(spooled), study_scope)
            .await
        {
            Ok(checked) => self.commit(checked, transfer).await,
            Err(refused) => refused,
        }
    }

    /// The first half of [`Archive::ingest`]: the file read as an instance
    /// (of the study in scope, if any), or the report of its refusal.
    pub async fn check(
        &self,
        name: Option<String>,
        received: Received,
        study_scope: Option<&str>,
    ) -> Result<Checked, FileReport> {
        let parsed = tokio::task::spawn_blocking(move || {
            let read = match &received {
                Received::Memory(bytes) => read_instance_bytes(bytes),
                Received::Spooled(s) => read_instance_header(s.file.path()),
            };
            let read = read.map(|(m, h)| (m, Some(dicom_json::dataset(&h))));
            let ids = read.is_err().then(|| match &received {
                Received::Memory(bytes) => identify_bytes(bytes),
                Received::Spooled(s) => identify(s.file.path()),
            });
            (read, ids, received)
        })
        .await;
        let (meta, header, received) = match parsed {
            Ok((Ok((meta, header)), _, received)) => (meta, header, received),
            Ok((Err(e), ids, _)) => {
                let mut report = FileReport::refused(name, e.to_string(), e.failure_reason());
                if let Some((class, instance)) = ids {
                    report.sop_class_uid = class;
                    report.sop_instance_uid = instance;
                }
                return Err(report);
            }
            Err(_) => {
                let e = InstanceError::Io("the checking task failed".into());
                return Err(FileReport::refused(name, e.to_string(), e.failure_reason()));
            }
        };
        let mut report = FileReport {
            name,
            status: FileStatus::Stored,
            sop_instance_uid: Some(meta.sop_instance_uid.clone()),
            sop_class_uid: Some(meta.sop_class_uid.clone()),
            study_uid: Some(meta.study_uid.clone()),
            series_uid: Some(meta.series_uid.clone()),
            reason: None,
            patient_id: meta.patient_id.clone(),
            failure_code: None,
        };
        if let Some(study) = study_scope
            && study != meta.study_uid
        {
            report.status = FileStatus::Refused;
            report.reason = Some(format!(
                "the instance belongs to study {}, not to {study} named in the URL",
                meta.study_uid
            ));
            report.failure_code = Some(0xA900);
            return Err(report);
        }
        Ok(Checked {
            report,
            meta,
            header,
            received,
        })
    }

    /// The second half of [`Archive::ingest`]: a checked instance made
    /// durable and indexed (or found already held, or in conflict); an
    /// accepted one's study is noted as arriving with `transfer`.
    pub async fn commit(
        &self,
        checked: Checked,
        transfer: &crate::service::storage::arrivals::Transfer,
    ) -> FileReport {
        let report = self.make_durable(checked).await;
        if report.accepted() && transfer.note(report.study_uid.as_deref()) {
            // Stamped at once, so that no server sees it settled in between.
            if let Some(uid) = report.study_uid.as_deref()
                && let Err(e) = self.stamp_arriving(&[uid.to_owned()]).await
            {
                tracing::warn!(error = %e, "cannot stamp a study as arriving");
            }
        }
        report
    }

    /// Renews the stamps of the studies this server's transfers hold and
    /// clears those whose transfers ended: what servers sharing the store
    /// read as "arriving".
    pub async fn renew_arrivals(&self) -> Result<(), StoreError> {
        let (held, ended) = self.arrivals.take_changes();
        self.stamp_arriving(&held).await?;
        for uid in ended {
            // Only this server's own stamp: another's holds on.
            sqlx::query("DELETE FROM arrivals WHERE study_uid = $1 AND holder = $2")
                .bind(uid)
                .bind(&*self.holder)
                .execute(&self.pool)
                .await?;
        }
        // Stamps of servers that stopped, long expired.
        sqlx::query("DELETE FROM arrivals WHERE until_ms < $1")
            .bind(crate::service::storage::store::now_ms() - ARRIVING_STAMP_MS)
            .execute(&self.pool)
            .await?;
        Ok(())
    }

    async fn stamp_arriving(&self, uids: &[String]) -> Result<(), StoreError> {
        let until = crate::service::storage::store::now_ms() + ARRIVING_STAMP_MS;
        for uid in uids {
            sqlx::query(
                "INSERT INTO arrivals (study_uid, holder, until_ms) VALUES ($1, $2, $3) \
                 ON CONFLICT (study_uid, holder) DO UPDATE SET until_ms = excluded.until_ms",
            )
            .bind(uid)
            .bind(&*self.holder)
            .bind(until)
            .execute(&self.pool)
            .await?;
        }
        Ok(())
    }

    async fn make_durable(&self, checked: Checked) -> FileReport {
        let Checked {
            mut report,
            meta,
            header,
            received,
        } = checked;
        let stored = match self.spool(received).await {
            Ok(spooled) => self.store(&meta, header.as_ref(), spooled).await,
            Err(e) => Err(e),
        };
        match stored {
            Ok(status) => {
                if status == FileStatus::Conflict {
                    report.reason = Some(
                        "an instance with this SOP Instance UID is already stored with different content; the stored one is kept (see --overwrite-instances)".into(),
                    );
                    report.failure_code = Some(0x0111);
                }
                if status == FileStatus::Replaced {
                    report.reason = Some(
                        "replaced the stored instance of this SOP Instance UID, which had other content".into(),
                    );
                }
                report.status = status;
            }
            Err(e) => {
                tracing::error!(error = %e, "cannot store an instance");
                report.status = FileStatus::Refused;
                report.reason = Some("the server could not store the instance".into());
                report.failure_code = Some(0xA700);
            }
        }
        report
    }

    async fn existing_sha(&self, uid: &str) -> Result<Option<String>, StoreError> {
        Ok(
            sqlx::query_scalar("SELECT sha256 FROM instances WHERE sop_instance_uid = $1")
                .bind(uid)
                .fetch_optional(&self.pool)
                .await?,
        )
    }

    /// Duplicate when the stored file has the same bytes, or the same data
    /// set under another meta header (a DIMSE peer's copy of a file sent by
    /// STOW-RS, or one written by another receiver); conflict otherwise.
    async fn compare(&self, stored_sha: &str, new: &Path, new_sha: &str) -> FileStatus {
        if stored_sha == new_sha {
            return FileStatus::Duplicate;
        }
        let stored = self.path_for(stored_sha);
        let new = new.to_owned();
        match tokio::task::spawn_blocking(move || same_dataset(&stored, &new)).await {
            Ok(Ok(true)) => FileStatus::Duplicate,
            _ => FileStatus::Conflict,
        }
    }

    async fn store(
        &self,
        meta: &InstanceMeta,
        header: Option<&Map<String, Value>>,
        spooled: Spooled,
    ) -> Result<FileStatus, StoreError> {
        if let Some(sha) = self.existing_sha(&meta.sop_instance_uid).await? {
            let status = self
                .compare(&sha, spooled.file.path(), &spooled.sha256)
                .await;
            if matches!(status, FileStatus::Conflict) && self.corrections.overwrite {
                return self.replace(meta, header, spooled, &sha).await;
            }
            return Ok(status);
        }
        let sha = spooled.sha256.clone();
        let len = spooled.len;
        let dest = self.persist(spooled).await?;
        let row = Row {
            meta: meta.clone(),
            header: header.cloned(),
            sha256: sha.clone(),
            len,
            now_ms: now_ms(),
        };
        if self.index.insert(row).await? {
            return Ok(FileStatus::Stored);
        }
        // Another request stored this UID meanwhile (or the same bytes
        // under another UID, which the file name already holds).
        match self.existing_sha(&meta.sop_instance_uid).await? {
            Some(existing) => {
                let status = self.compare(&existing, &dest, &sha).await;
                if existing != sha {
                    let _ = tokio::fs::remove_file(&dest).await;
                }
                Ok(status)
            }
            None => Ok(FileStatus::Conflict),
        }
    }

    /// A part held in memory written to the spool (a spooled one as it is).
    async fn spool(&self, received: Received) -> Result<Spooled, StoreError> {
        let bytes = match received {
            Received::Spooled(s) => return Ok(s),
            Received::Memory(bytes) => bytes,
        };
        let tmp = self.tmp.clone();
        let io = |source| StoreError::DataDir {
            path: self.tmp.display().to_string(),
            source,
        };
        tokio::task::spawn_blocking(move || write_spool(&tmp, &bytes))
            .await
            .map_err(|e| io(std::io::Error::other(e.to_string())))?
            .map_err(io)
    }

    /// Syncs a spooled file and moves it to its place under `instances/`.
    async fn persist(&self, spooled: Spooled) -> Result<PathBuf, StoreError> {
        let dest = self.path_for(&spooled.sha256);
        let file = spooled.file;
        let dest2 = dest.clone();
        let io = |source| StoreError::DataDir {
            path: dest.display().to_string(),
            source,
        };
        tokio::task::spawn_blocking(move || -> std::io::Result<()> {
            if let Some(dir) = dest2.parent() {
                std::fs::create_dir_all(dir)?;
            }
            file.as_file().sync_all()?;
            file.persist(&dest2).map_err(|e| e.error)?;
            Ok(())
        })
        .await
        .map_err(|e| io(std::io::Error::other(e.to_string())))?
        .map_err(io)?;
        Ok(dest)
    }

    /// A correction (`--overwrite-instances`): the new file takes the
    /// instance's row, analyses of its study are marked stale, and the old
    /// file is kept under `replaced/` or removed.
    async fn replace(
        &self,
        meta: &InstanceMeta,
        header: Option<&Map<String, Value>>,
        spooled: Spooled,
        old_sha: &str,
    ) -> Result<FileStatus, StoreError> {
        let sha = spooled.sha256.clone();
        let len = spooled.len;
        let dest = self.persist(spooled).await?;
        let now = now_ms();
        let _writing = self.index.exclusive().await;
        let mut tx = self.pool.begin_with(self.backend.begin_write()).await?;
        let deleted =
            sqlx::query("DELETE FROM instances WHERE sop_instance_uid = $1 AND sha256 = $2")
                .bind(&meta.sop_instance_uid)
                .bind(old_sha)
                .execute(&mut *tx)
                .await?
                .rows_affected();
        if deleted != 1 || insert_row(&mut tx, meta, header, &sha, len, now).await? != 1 {
            // Changed by another request meanwhile: keep what is there.
            tx.rollback().await?;
            let _ = tokio::fs::remove_file(&dest).await;
            return Ok(FileStatus::Conflict);
        }
        touch_study(&mut tx, &meta.study_uid, now).await?;
        sqlx::query(
            // updated_ms too: the analysis's ETag changes with it.
            "UPDATE analyses SET stale_ms = $1, updated_ms = $1, stale_reason = $2 \
             WHERE kind = 'study' AND stale_ms IS NULL AND study_uid = $3",
        )
        .bind(now)
        .bind(format!(
            "instance {} of the study was replaced by a corrected one after this analysis was queued",
            meta.sop_instance_uid
        ))
        .bind(&meta.study_uid)
        .execute(&mut *tx)
        .await?;
        tx.commit().await?;
        self.changes.note();
        let old = self.path_for(old_sha);
        if self.corrections.keep_replaced {
            let kept = self.replaced.join(format!("{old_sha}.dcm"));
            if let Err(e) = tokio::fs::rename(&old, &kept).await {
                tracing::warn!(error = %e, "a replaced instance file could not be kept");
            }
        } else if let Err(e) = tokio::fs::remove_file(&old).await {
            tracing::warn!(error = %e, "a replaced instance file could not be removed");
        }
        tracing::info!("an instance was replaced by a corrected one");
        Ok(FileStatus::Replaced)
    }

    /// Every instance of a study, with the file each is in.
    pub async fn study_instances(
        &self,
        study_uid: &str,
    ) -> Result<Vec<(InstanceMeta, PathBuf)>, StoreError> {
        let rows: Vec<(String, String)> = sqlx::query_as(
            "SELECT meta, sha256 FROM instances WHERE study_uid = $1 ORDER BY series_uid, sop_instance_uid",
        )
        .bind(study_uid)
        .fetch_all(&self.pool)
        .await?;
        rows.into_iter()
            .map(|(meta, sha)| Ok((serde_json::from_str(&meta)?, self.path_for(&sha))))
            .collect()
    }

    /// The largest phase counts the study's files declare.
    pub async fn declared_counts(&self, study_uid: &str) -> Result<DeclaredCounts, StoreError> {
        Ok(sqlx::query_as(
            "SELECT MAX(temporal_positions) AS temporal_positions, MAX(cardiac_images) AS cardiac_images \
             FROM instances WHERE study_uid = $1",
        )
        .bind(study_uid)
        .fetch_one(&self.pool)
        .await?)
    }

    /// The Patient IDs of a study's instances (for the audit trail; a few
    /// at most, a study normally has one).
    pub async fn patients_of_study(&self, study_uid: &str) -> Result<Vec<String>, StoreError> {
        Ok(sqlx::query_scalar(
            "SELECT DISTINCT patient_id FROM instances \
             WHERE study_uid = $1 AND patient_id IS NOT NULL LIMIT 16",
        )
        .bind(study_uid)
        .fetch_all(&self.pool)
        .await?)
    }

    /// The Patient IDs of the study an analysis analysed (none for an
    /// analysis of an area table).
    pub async fn patients_of_analysis(&self, id: &str) -> Result<Vec<String>, StoreError> {
        Ok(sqlx::query_scalar(
            "SELECT DISTINCT i.patient_id FROM analyses a \
             JOIN instances i ON i.study_uid = a.study_uid \
             WHERE a.id = $1 AND i.patient_id IS NOT NULL LIMIT 16",
        )
        .bind(id)
        .fetch_all(&self.pool)
        .await?)
    }

    pub async fn study(&self, study_uid: &str) -> Result<Option<StudyRow>, StoreError> {
        Ok(sqlx::query_as(study_select(
            self.backend,
            " WHERE s.study_uid = $1 GROUP BY s.study_uid",
        ))
        .bind(study_uid)
        .fetch_optional(&self.pool)
        .await?)
    }

    /// The studies of one patient (by Patient ID), oldest Study Date
    /// first (those without one last, as stored), at most `limit`.
    pub async fn patient_studies(
        &self,
        patient_id: &str,
        limit: i64,
    ) -> Result<Vec<StudyRow>, StoreError> {
        Ok(sqlx::query_as(study_select(
            self.backend,
            " WHERE s.study_uid IN (SELECT study_uid FROM instances WHERE patient_id = $1) \
             GROUP BY s.study_uid ORDER BY (MAX(i.study_date) IS NULL) ASC, MAX(i.study_date) ASC, s.created_ms ASC, s.study_uid ASC LIMIT $2",
        ))
        .bind(patient_id)
        .bind(limit)
        .fetch_all(&self.pool)
        .await?)
    }

    /// Studies, most recently changed first; `before` is a cursor
    /// (updated_ms, study_uid) of the last row of the previous page.
    pub async fn studies(
        &self,
        limit: i64,
        before: Option<(i64, String)>,
    ) -> Result<Vec<StudyRow>, StoreError> {
        let (ms, uid) = before.unwrap_or((i64::MAX, String::new()));
        Ok(sqlx::query_as(study_select(
            self.backend,
            " WHERE s.updated_ms < $1 OR (s.updated_ms = $2 AND s.study_uid > $3) \
             GROUP BY s.study_uid ORDER BY s.updated_ms DESC, s.study_uid ASC LIMIT $4",
        ))
        .bind(ms)
        .bind(ms)
        .bind(uid)
        .bind(limit)
        .fetch_all(&self.pool)
        .await?)
    }

    /// Studies unchanged since `cutoff_ms` that were not looked at since
    /// their last change and that no transfer on any server holds:
    /// (study_uid, updated_ms).
    pub async fn stable_unchecked(&self, cutoff_ms: i64) -> Result<Vec<(String, i64)>, StoreError> {
        Ok(sqlx::query_as(
            "SELECT study_uid, updated_ms FROM studies WHERE updated_ms <= $1 \
             AND (auto_checked_ms IS NULL OR auto_checked_ms < updated_ms) \
             AND NOT EXISTS (SELECT 1 FROM arrivals a WHERE a.study_uid = studies.study_uid \
             AND a.until_ms > $2) ORDER BY updated_ms LIMIT 20",
        )
        .bind(cutoff_ms)
        .bind(crate::service::storage::store::now_ms())
        .fetch_all(&self.pool)
        .await?)
    }

    /// Takes the automatic check of a study at its `updated_ms`: true for
    /// the one caller (of every server sharing the database) that gets it.
    pub async fn claim_check(&self, study_uid: &str, updated_ms: i64) -> Result<bool, StoreError> {
        let done = sqlx::query(
            "UPDATE studies SET auto_checked_ms = $1 WHERE study_uid = $2 \
             AND (auto_checked_ms IS NULL OR auto_checked_ms < $3)",
        )
        .bind(updated_ms)
        .bind(study_uid)
        .bind(updated_ms)
        .execute(&self.pool)
        .await?;
        Ok(done.rows_affected() == 1)
    }

    /// Records the job a study's automatic check queued.
    pub async fn mark_analysed(&self, study_uid: &str, job: &str) -> Result<(), StoreError> {
        sqlx::query("UPDATE studies SET auto_analysis_id = $1 WHERE study_uid = $2")
            .bind(job)
            .bind(study_uid)
            .execute(&self.pool)
            .await?;
        Ok(())
    }

    /// Deletes a study's rows, then its files. Returns the number of instances.
    /// The transaction reads before it writes, so it takes the write lock
    /// first (IMMEDIATE): a deferred one would fail with SQLITE_BUSY, without
    /// waiting, whenever another write committed after its read.
    pub async fn delete_study(&self, study_uid: &str) -> Result<u64, StoreError> {
        let _writing = self.index.exclusive().await;
        let mut tx = self.pool.begin_with(self.backend.begin_write()).await?;
        let shas: Vec<String> =
            sqlx::query_scalar("SELECT sha256 FROM instances WHERE study_uid = $1")
                .bind(study_uid)
                .fetch_all(&mut *tx)
                .await?;
        sqlx::query("DELETE FROM instances WHERE study_uid = $1")
            .bind(study_uid)
            .execute(&mut *tx)
            .await?;
        sqlx::query("DELETE FROM studies WHERE study_uid = $1")
            .bind(study_uid)
            .execute(&mut *tx)
            .await?;
        tx.commit().await?;
        for sha in &shas {
            let _ = tokio::fs::remove_file(self.path_for(sha)).await;
        }
        Ok(shas.len() as u64)
    }
}

/// Whether two Part 10 files hold byte-identical data sets, read in chunks.
fn same_dataset(a: &Path, b: &Path) -> std::io::Result<bool> {
    use std::io::{BufReader, Read, Seek, SeekFrom};
    let open = |p: &Path| -> std::io::Result<Option<(BufReader<std::fs::File>, u64)>> {
        let mut f = std::fs::File::open(p)?;
        let len = f.metadata()?.len();
        let Some(off) = dataset_offset(BufReader::new(&mut f))? else {
            return Ok(None);
        };
        f.seek(SeekFrom::Start(off))?;
        Ok(Some((BufReader::new(f), len.saturating_sub(off))))
    };
    let (Some((mut ra, la)), Some((mut rb, lb))) = (open(a)?, open(b)?) else {
        return Ok(false);
    };
    if la != lb {
        return Ok(false);
    }
    let (mut ba, mut bb) = (vec![0u8; 64 * 1024], vec![0u8; 64 * 1024]);
    let mut left = la;
    while left > 0 {
        let n = left.min(ba.len() as u64) as usize;
        ra.read_exact(&mut ba[..n])?;
        rb.read_exact(&mut bb[..n])?;
        if ba[..n] != bb[..n] {
            return Ok(false);
        }
        left -= n as u64;
    }
    Ok(true)
}

/// The phase counts a study's files declare (the largest of each).
#[derive(Debug, Clone, Copy, Default, PartialEq, Eq, sqlx::FromRow)]
pub struct DeclaredCounts {
    pub temporal_positions: Option<i64>,
    pub cardiac_images: Option<i64>,
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn only_unlocked_temporary_directories_of_ours_are_removed() {
        let root = std::env::temp_dir().join(format!("ctaflow-tmp-{}", uuid::Uuid::now_v7()));
        let dir = |name: &str| {
            let d = root.join(name);
            std::fs::create_dir_all(&d).unwrap();
            std::fs::write(d.join("upload-abc"), b"partial").unwrap();
            std::fs::File::create(d.join(".lock")).unwrap();
            d
        };
        let dead = dir(&uuid::Uuid::now_v7().simple().to_string());
        let live = dir(&uuid::Uuid::now_v7().simple().to_string());
        let held = std::fs::File::open(live.join(".lock")).unwrap();
        assert!(try_lock(&held));
        let foreign = dir("not-ours");
        std::fs::write(root.join("upload-fresh"), b"x").unwrap();
        assert_eq!(remove_stale_tmp(&root), 1);
        assert!(!dead.exists());
        assert!(live.join("upload-abc").exists() && foreign.exists());
        assert!(root.join("upload-fresh").exists());
        drop(held);
        assert_eq!(remove_stale_tmp(&root), 1);
        assert!(!live.exists());
        let _ = std::fs::remove_dir_all(root);
    }
}
