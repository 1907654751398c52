//! The SQLite store: analyses (jobs and results) in one table, written with
//! portable SQL so that a PostgreSQL pool can replace it (see README).

use std::path::Path;
use std::str::FromStr;
use std::time::Duration;

use serde::{Deserialize, Serialize};
use sqlx::sqlite::{SqliteConnectOptions, SqliteJournalMode, SqlitePoolOptions, SqliteSynchronous};
use sqlx::{FromRow, SqlitePool};

#[derive(Debug, thiserror::Error)]
pub enum StoreError {
    #[error("database: {0}")]
    Db(#[from] sqlx::Error),
    #[error("migrations: {0}")]
    Migrate(#[from] sqlx::migrate::MigrateError),
    #[error("cannot create the data directory {path}: {source}")]
    DataDir {
        path: String,
        source: std::io::Error,
    },
    #[error("stored document is not valid JSON: {0}")]
    Json(#[from] serde_json::Error),
}

static MIGRATOR: sqlx::migrate::Migrator = sqlx::migrate!("./migrations");

/// Job status, as stored and as served.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum JobStatus {
    Queued,
    Running,
    Succeeded,
    Failed,
    Canceled,
}

impl JobStatus {
    pub fn as_str(self) -> &'static str {
        match self {
            Self::Queued => "queued",
            Self::Running => "running",
            Self::Succeeded => "succeeded",
            Self::Failed => "failed",
            Self::Canceled => "canceled",
        }
    }
    pub const ALL: [JobStatus; 5] = [
        Self::Queued,
        Self::Running,
        Self::Succeeded,
        Self::Failed,
        Self::Canceled,
    ];

    pub fn is_terminal(self) -> bool {
        matches!(self, Self::Succeeded | Self::Failed | Self::Canceled)
    }
}

impl FromStr for JobStatus {
    type Err = String;
    fn from_str(s: &str) -> Result<Self, Self::Err> {
        Self::ALL
            .into_iter()
            .find(|v| v.as_str() == s)
            .ok_or_else(|| {
                format!(
                    "unknown status '{s}' (expected queued, running, succeeded, failed or canceled)"
                )
            })
    }
}

/// One row of `analyses`.
#[derive(Debug, Clone, FromRow)]
pub struct AnalysisRow {
    pub id: String,
    pub kind: String,
    pub status: String,
    pub created_ms: i64,
    pub updated_ms: i64,
    pub started_ms: Option<i64>,
    pub finished_ms: Option<i64>,
    pub attempts: i64,
    pub max_attempts: i64,
    pub cancel_requested: i64,
    pub progress: f64,
    pub stage: Option<String>,
    pub error: Option<String>,
    pub result_status: Option<String>,
    pub alpha_opt: Option<f64>,
    pub alpha_min: Option<f64>,
    pub alpha_max: Option<f64>,
    pub mse: Option<f64>,
    pub mean_flow: Option<f64>,
    pub kotin: Option<i64>,
    pub result: Option<String>,
    /// Set when an instance of the analysed study was replaced afterwards.
    pub stale_ms: Option<i64>,
    pub stale_reason: Option<String>,
    pub verdict: Option<String>,
    /// The analysed study's UID (study analyses), from the stored input.
    pub study_uid: Option<String>,
}

/// A job taken by a worker.
#[derive(Debug, Clone, FromRow)]
pub struct Claimed {
    pub id: String,
    pub kind: String,
    pub input: String,
    pub attempts: i64,
}

/// How a job ended, as the worker reports it.
pub enum Outcome {
    Succeeded { summary: Summary, result: String },
    Failed { problem: String },
}

/// The queryable columns of a result.
#[derive(Debug, Clone, Default)]
pub struct Summary {
    pub result_status: String,
    pub alpha_opt: Option<f64>,
    pub alpha_min: Option<f64>,
    pub alpha_max: Option<f64>,
    pub mse: Option<f64>,
    pub mean_flow: Option<f64>,
    pub kotin: Option<bool>,
    /// The result's verdict as JSON.
    pub verdict: Option<String>,
}

/// What a cancel request did.
#[derive(Debug, PartialEq, Eq)]
pub enum CancelOutcome {
    Canceled,
    Requested,
    AlreadyFinished(JobStatus),
    NotFound,
}

#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum DeleteOutcome {
    Deleted,
    /// A worker holds it: it must be canceled and stop first.
    Running,
    NotFound,
}

/// SHA-256 of an analysis's kind and stored input, hex.
fn input_digest(kind: &str, input: &str) -> String {
    use sha2::Digest;
    let mut h = sha2::Sha256::new();
    h.update(kind.as_bytes());
    h.update([0u8]);
    h.update(input.as_bytes());
    h.finalize().iter().map(|b| format!("{b:02x}")).collect()
}

pub fn now_ms() -> i64 {
    let d = std::time::SystemTime::now()
        .duration_since(std::time::UNIX_EPOCH)
        .unwrap_or_default();
    i64::try_from(d.as_millis()).unwrap_or(i64::MAX)
}

/// The columns of [`AnalysisRow`], spliced into static SQL.
macro_rules! columns {
    () => {
        "id, kind, status, created_ms, updated_ms, started_ms, finished_ms, attempts, max_attempts, \
         cancel_requested, progress, stage, error, result_status, alpha_opt, alpha_min, alpha_max, mse, \
         mean_flow, kotin, result, stale_ms, stale_reason, verdict, \
         json_extract(input, '$.study_uid') AS study_uid"
    };
}

#[derive(Clone)]
pub struct Store {
    pool: SqlitePool,
    deliveries: std::sync::Arc<DeliveryPlan>,
}

/// The report deliveries a study analysis gets when it succeeds: one per
/// configured destination (by name), recorded with its success.
#[derive(Debug, Clone, Default)]
pub struct DeliveryPlan {
    pub destinations: Vec<String>,
    pub max_attempts: i64,
}

impl Store {
    /// Opens (creating if needed) `data_dir/ctaflow.db` in WAL mode and migrates it.
    pub async fn open(data_dir: &Path) -> Result<Self, StoreError> {
        std::fs::create_dir_all(data_dir).map_err(|source| StoreError::DataDir {
            path: data_dir.display().to_string(),
            source,
        })?;
        let options = SqliteConnectOptions::new()
            .filename(data_dir.join("ctaflow.db"))
            .create_if_missing(true)
            .journal_mode(SqliteJournalMode::Wal)
            // FULL: an accepted job survives power loss, not only a crash.
            .synchronous(SqliteSynchronous::Full)
            .busy_timeout(Duration::from_secs(10))
            .foreign_keys(true);
        let pool = SqlitePoolOptions::new()
            .max_connections(8)
            .connect_with(options)
            .await?;
        MIGRATOR.run(&pool).await?;
        Ok(Self {
            pool,
            deliveries: Default::default(),
        })
    }

    /// The deliveries each succeeded study analysis gets from now on.
    pub fn with_deliveries(mut self, plan: DeliveryPlan) -> Self {
        self.deliveries = std::sync::Arc::new(plan);
        self
    }

    /// Database reachable and every migration applied.
    pub async fn ready(&self) -> Result<(), StoreError> {
        let applied: i64 =
            sqlx::query_scalar("SELECT COUNT(*) FROM _sqlx_migrations WHERE success = 1")
                .fetch_one(&self.pool)
                .await?;
        let expected = MIGRATOR.iter().count() as i64;
        if applied < expected {
            return Err(StoreError::Db(sqlx::Error::Protocol(format!(
                "{applied} of {expected} migrations applied"
            ))));
        }
        Ok(())
    }

    pub async fn insert(
        &self,
        kind: &str,
        input: &str,
        max_attempts: i64,
    ) -> Result<AnalysisRow, StoreError> {
        let id = uuid::Uuid::now_v7().to_string();
        let now = now_ms();
        let sql = concat!(
            "INSERT INTO analyses (id, kind, status, input, created_ms, updated_ms, max_attempts, input_digest) ",
            "VALUES (?, ?, 'queued', ?, ?, ?, ?, ?) RETURNING ",
            columns!()
        );
        Ok(sqlx::query_as(sql)
            .bind(&id)
            .bind(kind)
            .bind(input)
            .bind(now)
            .bind(now)
            .bind(max_attempts)
            .bind(input_digest(kind, input))
            .fetch_one(&self.pool)
            .await?)
    }

    /// Queues an analysis unless one of the same kind and input is queued
    /// or running: then returns that one, and true. One statement, so two
    /// identical posts at once queue one job.
    pub async fn insert_unless_active(
        &self,
        kind: &str,
        input: &str,
        max_attempts: i64,
    ) -> Result<(AnalysisRow, bool), StoreError> {
        let id = uuid::Uuid::now_v7().to_string();
        let now = now_ms();
        let digest = input_digest(kind, input);
        let sql = concat!(
            "INSERT INTO analyses (id, kind, status, input, created_ms, updated_ms, max_attempts, input_digest) ",
            "SELECT ?, ?, 'queued', ?, ?, ?, ?, ? WHERE NOT EXISTS (SELECT 1 FROM analyses ",
            "WHERE input_digest = ? AND status IN ('queued', 'running')) RETURNING ",
            columns!()
        );
        let inserted: Option<AnalysisRow> = sqlx::query_as(sql)
            .bind(&id)
            .bind(kind)
            .bind(input)
            .bind(now)
            .bind(now)
            .bind(max_attempts)
            .bind(&digest)
            .bind(&digest)
            .fetch_optional(&self.pool)
            .await?;
        if let Some(row) = inserted {
            return Ok((row, false));
        }
        let sql = concat!(
            "SELECT ",
            columns!(),
            " FROM analyses WHERE input_digest = ? AND status IN ('queued', 'running') ",
            "ORDER BY created_ms LIMIT 1"
        );
        let active: Option<AnalysisRow> = sqlx::query_as(sql)
            .bind(&digest)
            .fetch_optional(&self.pool)
            .await?;
        match active {
            Some(row) => Ok((row, true)),
            // Finished between the two statements: queue a new one.
            None => Ok((self.insert(kind, input, max_attempts).await?, false)),
        }
    }

    /// The stored input document of an analysis.
    pub async fn input(&self, id: &str) -> Result<Option<String>, StoreError> {
        Ok(
            sqlx::query_scalar("SELECT input FROM analyses WHERE id = ?")
                .bind(id)
                .fetch_optional(&self.pool)
                .await?,
        )
    }

    /// (updated_ms, status) of an analysis, its updated_ms the latest
    /// change of the analysis or of its report deliveries: enough to answer
    /// a conditional GET.
    pub async fn version(&self, id: &str) -> Result<Option<(i64, String)>, StoreError> {
        Ok(sqlx::query_as(
            "SELECT MAX(a.updated_ms, COALESCE((SELECT MAX(d.updated_ms) FROM report_deliveries d \
             WHERE d.analysis_id = a.id), 0)), a.status FROM analyses a WHERE a.id = ?",
        )
        .bind(id)
        .fetch_optional(&self.pool)
        .await?)
    }

    pub async fn get(&self, id: &str) -> Result<Option<AnalysisRow>, StoreError> {
        let sql = concat!("SELECT ", columns!(), " FROM analyses WHERE id = ?");
        Ok(sqlx::query_as(sql)
            .bind(id)
            .fetch_optional(&self.pool)
            .await?)
    }

    /// Newest first; `before` is the cursor (an id from the previous page).
    pub async fn list(
        &self,
        status: Option<JobStatus>,
        before: Option<&str>,
        limit: i64,
    ) -> Result<Vec<AnalysisRow>, StoreError> {
        let sql = concat!(
            "SELECT ",
            columns!(),
            " FROM analyses WHERE (? IS NULL OR status = ?) AND (? IS NULL OR id < ?) ORDER BY id DESC LIMIT ?"
        );
        let status = status.map(JobStatus::as_str);
        Ok(sqlx::query_as(sql)
            .bind(status)
            .bind(status)
            .bind(before)
            .bind(before)
            .bind(limit)
            .fetch_all(&self.pool)
            .await?)
    }

    pub async fn counts_by_status(&self) -> Result<Vec<(String, i64)>, StoreError> {
        Ok(
            sqlx::query_as("SELECT status, COUNT(*) FROM analyses GROUP BY status")
                .fetch_all(&self.pool)
                .await?,
        )
    }

    pub async fn cancel(&self, id: &str) -> Result<CancelOutcome, StoreError> {
        let now = now_ms();
        let queued = sqlx::query(
            "UPDATE analyses SET status = 'canceled', finished_ms = ?, updated_ms = ? WHERE id = ? AND status = 'queued'",
        )
        .bind(now)
        .bind(now)
        .bind(id)
        .execute(&self.pool)
        .await?;
        if queued.rows_affected() == 1 {
            return Ok(CancelOutcome::Canceled);
        }
        let running = sqlx::query(
            "UPDATE analyses SET cancel_requested = 1, updated_ms = ? WHERE id = ? AND status = 'running'",
        )
        .bind(now)
        .bind(id)
        .execute(&self.pool)
        .await?;
        if running.rows_affected() == 1 {
            return Ok(CancelOutcome::Requested);
        }
        match self.get(id).await? {
            None => Ok(CancelOutcome::NotFound),
            Some(row) => Ok(CancelOutcome::AlreadyFinished(
                row.status.parse().unwrap_or(JobStatus::Failed),
            )),
        }
    }

    /// Removes an analysis that no worker holds, with its result and its
    /// report deliveries (by the foreign key's cascade). One statement, so
    /// a worker cannot claim it half way.
    pub async fn delete(&self, id: &str) -> Result<DeleteOutcome, StoreError> {
        let done = sqlx::query("DELETE FROM analyses WHERE id = ? AND status != 'running'")
            .bind(id)
            .execute(&self.pool)
            .await?;
        if done.rows_affected() == 1 {
            return Ok(DeleteOutcome::Deleted);
        }
        Ok(match self.get(id).await? {
            None => DeleteOutcome::NotFound,
            Some(_) => DeleteOutcome::Running,
        })
    }

    /// Takes the oldest queued job with a lease. One statement, so two
    /// workers never take the same job (SQLite serialises writers; on
    /// PostgreSQL the subquery takes `FOR UPDATE SKIP LOCKED`).
    pub async fn claim(&self, owner: &str, lease: Duration) -> Result<Option<Claimed>, StoreError> {
        let now = now_ms();
        let expires = now + lease.as_millis() as i64;
        Ok(sqlx::query_as(
            "UPDATE analyses SET status = 'running', lease_owner = ?, lease_expires_ms = ?, \
             attempts = attempts + 1, started_ms = COALESCE(started_ms, ?), updated_ms = ?, stage = 'starting' \
             WHERE id = (SELECT id FROM analyses WHERE status = 'queued' ORDER BY id LIMIT 1) \
             RETURNING id, kind, input, attempts",
        )
        .bind(owner)
        .bind(expires)
        .bind(now)
        .bind(now)
        .fetch_optional(&self.pool)
        .await?)
    }

    /// Extends the lease; false when the job is no longer this worker's.
    /// Returns whether a cancel was requested too.
    pub async fn heartbeat(
        &self,
        id: &str,
        owner: &str,
        lease: Duration,
    ) -> Result<Option<bool>, StoreError> {
        let now = now_ms();
        let row: Option<(i64,)> = sqlx::query_as(
            "UPDATE analyses SET lease_expires_ms = ?, updated_ms = ? \
             WHERE id = ? AND lease_owner = ? AND status = 'running' RETURNING cancel_requested",
        )
        .bind(now + lease.as_millis() as i64)
        .bind(now)
        .bind(id)
        .bind(owner)
        .fetch_optional(&self.pool)
        .await?;
        Ok(row.map(|(c,)| c != 0))
    }

    pub async fn progress(
        &self,
        id: &str,
        owner: &str,
        progress: f64,
        stage: &str,
    ) -> Result<(), StoreError> {
        sqlx::query(
            "UPDATE analyses SET progress = ?, stage = ?, updated_ms = ? WHERE id = ? AND lease_owner = ? AND status = 'running'",
        )
        .bind(progress)
        .bind(stage)
        .bind(now_ms())
        .bind(id)
        .bind(owner)
        .execute(&self.pool)
        .await?;
        Ok(())
    }

    /// Records how a job ended, only if this worker still holds it: a job
    /// whose lease was lost and retaken elsewhere is never finished twice.
    /// A requested cancel wins over the outcome. Returns the status recorded,
    /// None when the job was no longer this worker's.
    pub async fn finish(
        &self,
        id: &str,
        owner: &str,
        outcome: Outcome,
    ) -> Result<Option<JobStatus>, StoreError> {
        let now = now_ms();
        let mut tx = self.pool.begin().await?;
        let canceled = sqlx::query(
            "UPDATE analyses SET status = 'canceled', finished_ms = ?, updated_ms = ?, lease_owner = NULL, \
             lease_expires_ms = NULL WHERE id = ? AND lease_owner = ? AND status = 'running' AND cancel_requested = 1",
        )
        .bind(now)
        .bind(now)
        .bind(id)
        .bind(owner)
        .execute(&mut *tx)
        .await?;
        if canceled.rows_affected() == 1 {
            tx.commit().await?;
            return Ok(Some(JobStatus::Canceled));
        }
        let status = match &outcome {
            Outcome::Succeeded { .. } => JobStatus::Succeeded,
            Outcome::Failed { .. } => JobStatus::Failed,
        };
        let done = match outcome {
            Outcome::Succeeded { summary, result } => sqlx::query(
                "UPDATE analyses SET status = 'succeeded', progress = 1, stage = 'done', finished_ms = ?, \
                 updated_ms = ?, lease_owner = NULL, lease_expires_ms = NULL, result_status = ?, alpha_opt = ?, \
                 alpha_min = ?, alpha_max = ?, mse = ?, mean_flow = ?, kotin = ?, result = ?, verdict = ? \
                 WHERE id = ? AND lease_owner = ? AND status = 'running'",
            )
            .bind(now)
            .bind(now)
            .bind(summary.result_status)
            .bind(summary.alpha_opt)
            .bind(summary.alpha_min)
            .bind(summary.alpha_max)
            .bind(summary.mse)
            .bind(summary.mean_flow)
            .bind(summary.kotin.map(i64::from))
            .bind(result)
            .bind(summary.verdict)
            .bind(id)
            .bind(owner)
            .execute(&mut *tx)
            .await?,
            Outcome::Failed { problem } => sqlx::query(
                "UPDATE analyses SET status = 'failed', stage = 'failed', finished_ms = ?, updated_ms = ?, \
                 lease_owner = NULL, lease_expires_ms = NULL, error = ? \
                 WHERE id = ? AND lease_owner = ? AND status = 'running'",
            )
            .bind(now)
            .bind(now)
            .bind(problem)
            .bind(id)
            .bind(owner)
            .execute(&mut *tx)
            .await?,
        };
        let finished = done.rows_affected() == 1;
        if finished && status == JobStatus::Succeeded {
            self.plan_deliveries(&mut tx, id, now).await?;
        }
        tx.commit().await?;
        Ok(finished.then_some(status))
    }

    /// One pending delivery per configured destination for a study
    /// analysis, in the transaction that records its success.
    async fn plan_deliveries(
        &self,
        tx: &mut sqlx::Transaction<'_, sqlx::Sqlite>,
        id: &str,
        now: i64,
    ) -> Result<(), StoreError> {
        for destination in &self.deliveries.destinations {
            sqlx::query(
                "INSERT INTO report_deliveries (id, analysis_id, destination, state, max_attempts, \
                 next_attempt_ms, created_ms, updated_ms) \
                 SELECT ?, id, ?, 'pending', ?, ?, ?, ? FROM analyses WHERE id = ? AND kind = 'study' \
                 ON CONFLICT (analysis_id, destination) DO NOTHING",
            )
            .bind(uuid::Uuid::now_v7().to_string())
            .bind(destination)
            .bind(self.deliveries.max_attempts.max(1))
            .bind(now)
            .bind(now)
            .bind(now)
            .bind(id)
            .execute(&mut **tx)
            .await?;
        }
        Ok(())
    }

    /// Gives a job back to the queue (shutdown before it finished); the
    /// attempt it used is not counted against it. A job whose cancel was
    /// requested ends canceled instead: a restart never undoes a cancel.
    pub async fn release(&self, id: &str, owner: &str) -> Result<(), StoreError> {
        let now = now_ms();
        sqlx::query(
            "UPDATE analyses SET status = 'canceled', finished_ms = ?, updated_ms = ?, lease_owner = NULL, \
             lease_expires_ms = NULL WHERE id = ? AND lease_owner = ? AND status = 'running' AND cancel_requested = 1",
        )
        .bind(now)
        .bind(now)
        .bind(id)
        .bind(owner)
        .execute(&self.pool)
        .await?;
        sqlx::query(
            "UPDATE analyses SET status = 'queued', lease_owner = NULL, lease_expires_ms = NULL, \
             attempts = MAX(attempts - 1, 0), stage = NULL, progress = 0, updated_ms = ? \
             WHERE id = ? AND lease_owner = ? AND status = 'running'",
        )
        .bind(now)
        .bind(id)
        .bind(owner)
        .execute(&self.pool)
        .await?;
        Ok(())
    }

    /// Whether a cancel was requested for a job this worker holds (None:
    /// the job is no longer this worker's).
    pub async fn cancel_requested(
        &self,
        id: &str,
        owner: &str,
    ) -> Result<Option<bool>, StoreError> {
        let row: Option<(i64,)> = sqlx::query_as(
            "SELECT cancel_requested FROM analyses WHERE id = ? AND lease_owner = ? AND status = 'running'",
        )
        .bind(id)
        .bind(owner)
        .fetch_optional(&self.pool)
        .await?;
        Ok(row.map(|(c,)| c != 0))
    }

    /// Jobs whose worker died (lease expired): back to the queue, or failed
    /// once they have used every attempt. Returns (requeued, failed).
    pub async fn reap_expired(&self) -> Result<(u64, u64), StoreError> {
        let now = now_ms();
        let problem = serde_json::json!({
            "type": "about:blank",
            "title": "Analysis abandoned",
            "status": 500,
            "detail": "the worker running this analysis stopped before it finished, on every attempt",
        })
        .to_string();
        // A cancel requested before the worker died is honoured, not retried.
        sqlx::query(
            "UPDATE analyses SET status = 'canceled', finished_ms = ?, updated_ms = ?, lease_owner = NULL, \
             lease_expires_ms = NULL WHERE status = 'running' AND lease_expires_ms < ? AND cancel_requested = 1",
        )
        .bind(now)
        .bind(now)
        .bind(now)
        .execute(&self.pool)
        .await?;
        let failed = sqlx::query(
            "UPDATE analyses SET status = 'failed', stage = 'failed', finished_ms = ?, updated_ms = ?, \
             lease_owner = NULL, lease_expires_ms = NULL, error = ? \
             WHERE status = 'running' AND lease_expires_ms < ? AND attempts >= max_attempts",
        )
        .bind(now)
        .bind(now)
        .bind(problem)
        .bind(now)
        .execute(&self.pool)
        .await?;
        let requeued = sqlx::query(
            "UPDATE analyses SET status = 'queued', lease_owner = NULL, lease_expires_ms = NULL, stage = NULL, \
             progress = 0, updated_ms = ? WHERE status = 'running' AND lease_expires_ms < ?",
        )
        .bind(now)
        .bind(now)
        .execute(&self.pool)
        .await?;
        Ok((requeued.rows_affected(), failed.rows_affected()))
    }

    /// The pool, for the other tables' modules (instances).
    pub fn pool(&self) -> &SqlitePool {
        &self.pool
    }

    pub async fn close(&self) {
        self.pool.close().await;
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    async fn store() -> (Store, std::path::PathBuf) {
        let dir = std::env::temp_dir().join(format!("ctaflow-store-{}", uuid::Uuid::now_v7()));
        (Store::open(&dir).await.unwrap(), dir)
    }

    fn done() -> Outcome {
        Outcome::Succeeded {
            summary: Summary::default(),
            result: "{}".to_owned(),
        }
    }

    #[tokio::test]
    async fn a_running_job_that_is_canceled_ends_canceled() {
        let (s, dir) = store().await;
        let row = s.insert("area_table", "{}", 3).await.unwrap();
        let job = s
            .claim("w1", Duration::from_secs(30))
            .await
            .unwrap()
            .unwrap();
        assert_eq!(job.id, row.id);
        assert_eq!(s.cancel(&row.id).await.unwrap(), CancelOutcome::Requested);
        assert_eq!(
            s.heartbeat(&row.id, "w1", Duration::from_secs(30))
                .await
                .unwrap(),
            Some(true)
        );
        assert_eq!(
            s.finish(&row.id, "w1", done()).await.unwrap(),
            Some(JobStatus::Canceled)
        );
        assert_eq!(s.get(&row.id).await.unwrap().unwrap().status, "canceled");
        assert!(
            s.claim("w1", Duration::from_secs(30))
                .await
                .unwrap()
                .is_none()
        );
        let _ = std::fs::remove_dir_all(dir);
    }

    #[tokio::test]
    async fn an_expired_lease_is_retaken_and_the_old_worker_cannot_finish() {
        let (s, dir) = store().await;
        let row = s.insert("area_table", "{}", 2).await.unwrap();
        s.claim("dead", Duration::from_millis(1))
            .await
            .unwrap()
            .unwrap();
        tokio::time::sleep(Duration::from_millis(5)).await;
        assert_eq!(s.reap_expired().await.unwrap(), (1, 0));
        let again = s
            .claim("alive", Duration::from_secs(30))
            .await
            .unwrap()
            .unwrap();
        assert_eq!((again.id.as_str(), again.attempts), (row.id.as_str(), 2));
        // The dead worker's late result is refused; the live one's is kept.
        assert_eq!(s.finish(&row.id, "dead", done()).await.unwrap(), None);
        assert_eq!(
            s.heartbeat(&row.id, "dead", Duration::from_secs(1))
                .await
                .unwrap(),
            None
        );
        assert_eq!(
            s.finish(&row.id, "alive", done()).await.unwrap(),
            Some(JobStatus::Succeeded)
        );
        let _ = std::fs::remove_dir_all(dir);
    }

    #[tokio::test]
    async fn a_job_that_kills_every_worker_fails_after_max_attempts() {
        let (s, dir) = store().await;
        let row = s.insert("area_table", "{}", 2).await.unwrap();
        for attempt in 1..=2 {
            let job = s
                .claim("w", Duration::from_millis(1))
                .await
                .unwrap()
                .unwrap();
            assert_eq!(job.attempts, attempt);
            tokio::time::sleep(Duration::from_millis(5)).await;
            s.reap_expired().await.unwrap();
        }
        let row = s.get(&row.id).await.unwrap().unwrap();
        assert_eq!(row.status, "failed");
        assert!(row.error.unwrap().contains("stopped before it finished"));
        let _ = std::fs::remove_dir_all(dir);
    }

    #[tokio::test]
    async fn a_requested_cancel_survives_shutdown_and_a_dead_worker() {
        let (s, dir) = store().await;
        // Given back at shutdown: canceled, not queued again.
        let a = s.insert("area_table", "{}", 3).await.unwrap();
        s.claim("w", Duration::from_secs(30))
            .await
            .unwrap()
            .unwrap();
        assert_eq!(s.cancel(&a.id).await.unwrap(), CancelOutcome::Requested);
        assert_eq!(s.cancel_requested(&a.id, "w").await.unwrap(), Some(true));
        assert_eq!(s.cancel_requested(&a.id, "other").await.unwrap(), None);
        s.release(&a.id, "w").await.unwrap();
        assert_eq!(s.get(&a.id).await.unwrap().unwrap().status, "canceled");
        // Its worker died: the reaper cancels it, it does not re-queue it.
        let b = s.insert("area_table", "{}", 3).await.unwrap();
        s.claim("dead", Duration::from_millis(1))
            .await
            .unwrap()
            .unwrap();
        s.cancel(&b.id).await.unwrap();
        tokio::time::sleep(Duration::from_millis(5)).await;
        s.reap_expired().await.unwrap();
        assert_eq!(s.get(&b.id).await.unwrap().unwrap().status, "canceled");
        assert!(
            s.claim("w", Duration::from_secs(30))
                .await
                .unwrap()
                .is_none()
        );
        let _ = std::fs::remove_dir_all(dir);
    }

    #[tokio::test]
    async fn a_job_given_back_at_shutdown_keeps_its_attempts() {
        let (s, dir) = store().await;
        let row = s.insert("area_table", "{}", 3).await.unwrap();
        s.claim("w", Duration::from_secs(30))
            .await
            .unwrap()
            .unwrap();
        s.release(&row.id, "w").await.unwrap();
        let row = s.get(&row.id).await.unwrap().unwrap();
        assert_eq!((row.status.as_str(), row.attempts), ("queued", 0));
        let _ = std::fs::remove_dir_all(dir);
    }
}
