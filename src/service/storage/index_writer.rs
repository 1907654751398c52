//! The instance index's inserts, committed in groups. An instance is
//! reported stored only once its row is committed, and on SQLite
//! (`synchronous = FULL`) every commit syncs the log: one commit per
//! instance made the index, not the disk, the limit of an upload, and
//! concurrent writers waited for SQLite's lock by sleeping. Here writers
//! queue in order; the one that gets the lock commits every row waiting by
//! then in one transaction, so a group costs one sync and each row is as
//! durable as if it had been committed alone.

use std::sync::atomic::{AtomicU64, Ordering};
use std::sync::{Arc, Mutex, MutexGuard, PoisonError};

use serde_json::{Map, Value};
use sqlx::AnyPool;
use tokio::sync::oneshot;

use dicom_dictionary_std::tags;

use crate::imaging::InstanceMeta;
use crate::service::dicom_json;
use crate::service::storage::store::{Backend, StoreError};

/// One instance's row, as [`insert_row`] writes it.
pub struct Row {
    pub meta: InstanceMeta,
    pub header: Option<Map<String, Value>>,
    pub sha256: String,
    pub len: u64,
    pub now_ms: i64,
}

type Waiter = oneshot::Sender<Result<bool, StoreError>>;

#[derive(Clone)]
pub struct IndexWriter {
    inner: Arc<Inner>,
}

struct Inner {
    pool: AnyPool,
    backend: Backend,
    waiting: Mutex<Vec<(Row, Waiter)>>,
    /// Held by whoever writes the index; rows queue while it is.
    writing: tokio::sync::Mutex<()>,
    /// Transactions committed (for the tests: groups, not rows).
    groups: AtomicU64,
}

impl IndexWriter {
    pub fn new(pool: AnyPool, backend: Backend) -> Self {
        Self {
            inner: Arc::new(Inner {
                pool,
                backend,
                waiting: Mutex::new(Vec::new()),
                writing: tokio::sync::Mutex::new(()),
                groups: AtomicU64::new(0),
            }),
        }
    }

    /// Indexes the row: true when inserted, false when its SOP Instance UID
    /// was indexed already (by another request meanwhile).
    pub async fn insert(&self, row: Row) -> Result<bool, StoreError> {
        let (done, mut answer) = oneshot::channel();
        self.waiting().push((row, done));
        let _writing = self.inner.writing.lock().await;
        // A group committed while this one waited may have held the row.
        match answer.try_recv() {
            Ok(result) => return result,
            Err(oneshot::error::TryRecvError::Closed) => return Err(lost()),
            Err(oneshot::error::TryRecvError::Empty) => {}
        }
        let group = std::mem::take(&mut *self.waiting());
        self.commit(group).await;
        answer.await.unwrap_or_else(|_| Err(lost()))
    }

    /// The lock the group commits hold, for the archive's other write
    /// transactions: they then queue with the inserts instead of waiting
    /// for SQLite's lock by sleeping.
    pub async fn exclusive(&self) -> tokio::sync::MutexGuard<'_, ()> {
        self.inner.writing.lock().await
    }

    fn waiting(&self) -> MutexGuard<'_, Vec<(Row, Waiter)>> {
        self.inner
            .waiting
            .lock()
            .unwrap_or_else(PoisonError::into_inner)
    }

    async fn commit(&self, mut group: Vec<(Row, Waiter)>) {
        // Servers sharing a PostgreSQL database take row locks in one order
        // (instances by UID, then studies), so two groups cannot deadlock.
        group.sort_by(|a, b| a.0.meta.sop_instance_uid.cmp(&b.0.meta.sop_instance_uid));
        let (rows, waiters): (Vec<Row>, Vec<Waiter>) = group.into_iter().unzip();
        match self.insert_all(&rows).await {
            Ok(inserted) => {
                for (waiter, inserted) in waiters.into_iter().zip(inserted) {
                    let _ = waiter.send(Ok(inserted));
                }
            }
            // A row that cannot be written fails its group's transaction
            // (as may a deadlock with another server's other writes): each
            // row then goes alone, a few times, with its own answer.
            Err(_) => {
                for (row, waiter) in rows.iter().zip(waiters) {
                    let _ = waiter.send(self.insert_alone(row).await);
                }
            }
        }
    }

    async fn insert_alone(&self, row: &Row) -> Result<bool, StoreError> {
        let mut tries = 0;
        loop {
            match self.insert_all(std::slice::from_ref(row)).await {
                Ok(v) => return Ok(v.first().copied().unwrap_or(false)),
                Err(e) if tries >= 3 => return Err(e),
                Err(_) => tries += 1,
            }
        }
    }

    async fn insert_all(&self, rows: &[Row]) -> Result<Vec<bool>, StoreError> {
        let inner = &self.inner;
        let mut tx = inner.pool.begin_with(inner.backend.begin_write()).await?;
        let mut inserted = Vec::with_capacity(rows.len());
        let mut studies = std::collections::BTreeMap::new();
        for r in rows {
            let n = insert_row(
                &mut tx,
                &r.meta,
                r.header.as_ref(),
                &r.sha256,
                r.len,
                r.now_ms,
            )
            .await?;
            if n == 1 {
                studies.insert(r.meta.study_uid.as_str(), r.now_ms);
            }
            inserted.push(n == 1);
        }
        for (study_uid, now_ms) in studies {
            touch_study(&mut tx, study_uid, now_ms).await?;
        }
        tx.commit().await?;
        inner.groups.fetch_add(1, Ordering::Relaxed);
        Ok(inserted)
    }
}

fn lost() -> StoreError {
    StoreError::Db(sqlx::Error::WorkerCrashed)
}

/// The index row of an instance; 0 when the UID (or the file) is already there.
pub(crate) async fn insert_row(
    tx: &mut sqlx::Transaction<'_, sqlx::Any>,
    meta: &InstanceMeta,
    header: Option<&Map<String, Value>>,
    sha: &str,
    len: u64,
    now: i64,
) -> Result<u64, StoreError> {
    let first = meta.image.as_ref().and_then(|i| i.frames.first());
    let text = |t| header.and_then(|h| dicom_json::first_text(h, t));
    let int = |t| header.and_then(|h| dicom_json::first_int(h, t));
    Ok(sqlx::query(
        "INSERT INTO instances (sop_instance_uid, study_uid, series_uid, patient_id, sop_class_uid, \
         transfer_syntax, modality, frames, phase_percent, trigger_time_ms, slice_position_mm, \
         sha256, size_bytes, meta, received_ms, patient_name, patient_birth_date, patient_sex, \
         study_date, study_time, accession_number, study_id, study_description, \
         referring_physician_name, series_number, series_description, instance_number, \
         temporal_positions, cardiac_images, header) \
         VALUES ($1, $2, $3, $4, $5, $6, $7, $8, $9, $10, $11, $12, $13, $14, $15, $16, $17, $18, $19, $20, $21, $22, $23, $24, $25, $26, $27, $28, $29, $30) \
         ON CONFLICT DO NOTHING",
    )
    .bind(&meta.sop_instance_uid)
    .bind(&meta.study_uid)
    .bind(&meta.series_uid)
    .bind(&meta.patient_id)
    .bind(&meta.sop_class_uid)
    .bind(&meta.transfer_syntax)
    .bind(&meta.modality)
    .bind(meta.image.as_ref().map_or(0, |i| i.frames.len() as i64))
    .bind(first.and_then(|f| f.cardiac_phase_percent))
    .bind(first.and_then(|f| f.trigger_time_ms))
    .bind(first.and_then(|f| f.position_mm).map(|p| p[2]))
    .bind(sha)
    .bind(len as i64)
    .bind(serde_json::to_string(meta)?)
    .bind(now)
    .bind(text(tags::PATIENT_NAME))
    .bind(text(tags::PATIENT_BIRTH_DATE))
    .bind(text(tags::PATIENT_SEX))
    .bind(text(tags::STUDY_DATE))
    .bind(text(tags::STUDY_TIME))
    .bind(text(tags::ACCESSION_NUMBER))
    .bind(text(tags::STUDY_ID))
    .bind(text(tags::STUDY_DESCRIPTION))
    .bind(text(tags::REFERRING_PHYSICIAN_NAME))
    .bind(meta.series_number)
    .bind(&meta.series_description)
    .bind(meta.instance_number)
    .bind(int(tags::NUMBER_OF_TEMPORAL_POSITIONS))
    .bind(int(tags::CARDIAC_NUMBER_OF_IMAGES))
    .bind(header.map(|h| Value::Object(h.clone()).to_string()))
    .execute(&mut **tx)
    .await?
    .rows_affected())
}

/// Records that a study changed now (for "analyse once stable").
pub(crate) async fn touch_study(
    tx: &mut sqlx::Transaction<'_, sqlx::Any>,
    study_uid: &str,
    now: i64,
) -> Result<(), StoreError> {
    sqlx::query(
        "INSERT INTO studies (study_uid, created_ms, updated_ms) VALUES ($1, $2, $3) \
         ON CONFLICT (study_uid) DO UPDATE SET updated_ms = excluded.updated_ms",
    )
    .bind(study_uid)
    .bind(now)
    .bind(now)
    .execute(&mut **tx)
    .await?;
    Ok(())
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::service::storage::store::Store;

    fn row(uid: &str) -> Row {
        Row {
            meta: InstanceMeta {
                sop_instance_uid: uid.to_owned(),
                sop_class_uid: "1.2.840.10008.5.1.4.1.1.2".into(),
                study_uid: "1.2.3".into(),
                series_uid: "1.2.3.4".into(),
                patient_id: None,
                transfer_syntax: "1.2.840.10008.1.2.1".into(),
                modality: Some("CT".into()),
                series_number: None,
                instance_number: None,
                series_description: None,
                frame_of_reference_uid: None,
                image_type: Vec::new(),
                heart_rate_bpm: None,
                rr_interval_ms: None,
                temporal_window_ms: None,
                image: None,
            },
            header: None,
            sha256: format!("{:0>64}", uid.replace('.', "")),
            len: 1,
            now_ms: 1,
        }
    }

    #[tokio::test(flavor = "multi_thread", worker_threads = 2)]
    async fn concurrent_inserts_commit_in_groups_each_row_once() {
        let dir = std::env::temp_dir().join(format!("ctaflow-index-{}", uuid::Uuid::now_v7()));
        let store = Store::open(&dir).await.unwrap();
        let index = IndexWriter::new(store.pool().clone(), store.backend());
        let tasks: Vec<_> = (0..64)
            .map(|i| {
                let index = index.clone();
                tokio::spawn(async move { index.insert(row(&format!("1.2.3.4.{}", i % 48))).await })
            })
            .collect();
        let mut inserted = 0;
        for t in tasks {
            inserted += usize::from(t.await.unwrap().unwrap());
        }
        // 48 distinct UIDs among 64 rows: each inserted exactly once.
        assert_eq!(inserted, 48);
        let rows: i64 = sqlx::query_scalar("SELECT COUNT(*) FROM instances")
            .fetch_one(store.pool())
            .await
            .unwrap();
        assert_eq!(rows, 48);
        let groups = index.inner.groups.load(Ordering::Relaxed);
        assert!(groups < 64, "{groups} transactions for 64 rows");
        assert!(!index.insert(row("1.2.3.4.0")).await.unwrap());
        let _ = std::fs::remove_dir_all(&dir);
    }
}
