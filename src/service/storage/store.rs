//! The store: analyses (jobs and results) in one table, in SQLite under the
//! data directory (the default) or in PostgreSQL (`--database-url`), with
//! one set of queries written in the SQL both speak; [`Backend`] spells
//! the little they say differently.

use std::path::Path;
use std::str::FromStr;
use std::time::Duration;

use serde::{Deserialize, Serialize};
use sqlx::any::{AnyConnectOptions, AnyPoolOptions};
use sqlx::sqlite::SqliteConnectOptions;
use sqlx::{AnyPool, ConnectOptions, Executor, FromRow};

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
    #[error("--database-url: {0}")]
    Url(String),
}

static SQLITE_MIGRATOR: sqlx::migrate::Migrator = sqlx::migrate!("./migrations/sqlite");
static POSTGRES_MIGRATOR: sqlx::migrate::Migrator = sqlx::migrate!("./migrations/postgres");

/// Where the index, the queue and the results are kept.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize)]
#[serde(rename_all = "snake_case")]
pub enum Backend {
    /// `<data dir>/ctaflow.db`, one server.
    Sqlite,
    /// A PostgreSQL database that several servers share.
    Postgres,
}

impl Backend {
    pub fn as_str(self) -> &'static str {
        match self {
            Self::Sqlite => "sqlite",
            Self::Postgres => "postgres",
        }
    }

    fn migrator(self) -> &'static sqlx::migrate::Migrator {
        match self {
            Self::Sqlite => &SQLITE_MIGRATOR,
            Self::Postgres => &POSTGRES_MIGRATOR,
        }
    }

    /// Locks the row a claim's subquery picks and passes over rows other
    /// servers hold (PostgreSQL); SQLite serialises writers instead.
    pub fn skip_locked(self) -> &'static str {
        match self {
            Self::Sqlite => "",
            Self::Postgres => " FOR UPDATE SKIP LOCKED",
        }
    }

    /// The distinct values of `col` in a group, joined by commas.
    pub fn concat_distinct(self, col: &str) -> String {
        match self {
            Self::Sqlite => format!("GROUP_CONCAT(DISTINCT {col})"),
            Self::Postgres => format!("STRING_AGG(DISTINCT {col}, ',')"),
        }
    }

    /// Case-insensitive LIKE (SQLite's LIKE is, for ASCII).
    pub fn ilike(self) -> &'static str {
        match self {
            Self::Sqlite => "LIKE",
            Self::Postgres => "ILIKE",
        }
    }

    /// The statement that opens a transaction which reads, then writes:
    /// SQLite must take its write lock first, or fail busy at the write.
    pub fn begin_write(self) -> &'static str {
        match self {
            Self::Sqlite => "BEGIN IMMEDIATE",
            Self::Postgres => "BEGIN",
        }
    }
}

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

/// What a patient's view lists of an analysis: no result.
#[derive(Debug, Clone, FromRow)]
pub struct StudyAnalysisRow {
    pub id: String,
    pub status: String,
    pub created_ms: i64,
    pub finished_ms: Option<i64>,
    /// The verdict's JSON, once finished.
    pub verdict: Option<String>,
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

/// Milliseconds since the epoch as an RFC 3339 time (UTC).
pub fn rfc3339(ms: i64) -> String {
    let nanos = i128::from(ms) * 1_000_000;
    time::OffsetDateTime::from_unix_timestamp_nanos(nanos)
        .ok()
        .and_then(|t| {
            t.format(&time::format_description::well_known::Rfc3339)
                .ok()
        })
        .unwrap_or_default()
}

/// The columns of [`AnalysisRow`], spliced into static SQL.
macro_rules! columns {
    () => {
        "id, kind, status, created_ms, updated_ms, started_ms, finished_ms, attempts, max_attempts, \
         cancel_requested, progress, stage, error, result_status, alpha_opt, alpha_min, alpha_max, mse, \
         mean_flow, kotin, result, stale_ms, stale_reason, verdict, study_uid"
    };
}

#[derive(Clone)]
pub struct Store {
    pool: AnyPool,
    backend: Backend,
    deliveries: std::sync::Arc<DeliveryPlan>,
    changes: Changes,
}

/// Counts the writes made through this server that change a finished
/// analysis's representation (its deliveries, a stale mark, a deletion):
/// cached responses are confirmed again after any of them.
#[derive(Debug, Clone, Default)]
pub struct Changes(std::sync::Arc<std::sync::atomic::AtomicU64>);

impl Changes {
    pub fn note(&self) {
        self.0.fetch_add(1, std::sync::atomic::Ordering::AcqRel);
    }

    pub fn count(&self) -> u64 {
        self.0.load(std::sync::atomic::Ordering::Acquire)
    }
}

/// What `/readyz` says of the store a server sees.
#[derive(Debug, Clone, Copy, Serialize)]
pub struct Readiness {
    pub backend: Backend,
    /// The version of the latest migration applied.
    pub migration: i64,
}

fn sqlite_options(data_dir: &Path) -> Result<AnyConnectOptions, StoreError> {
    std::fs::create_dir_all(data_dir).map_err(|source| StoreError::DataDir {
        path: data_dir.display().to_string(),
        source,
    })?;
    let url = SqliteConnectOptions::new()
        .filename(data_dir.join("ctaflow.db"))
        .create_if_missing(true)
        .to_url_lossy();
    Ok(AnyConnectOptions::from_str(url.as_str())?)
}

fn postgres_options(url: &str) -> Result<AnyConnectOptions, StoreError> {
    if !(url.starts_with("postgres://") || url.starts_with("postgresql://")) {
        return Err(StoreError::Url(
            "only postgres:// URLs are understood (SQLite is the default, under --data-dir)".into(),
        ));
    }
    AnyConnectOptions::from_str(url)
        .map_err(|e| StoreError::Url(format!("not a usable PostgreSQL URL: {e}")))
}

/// The analysed study of a study analysis's input document.
fn study_of(kind: &str, input: &str) -> Option<String> {
    if kind != "study" {
        return None;
    }
    let v: serde_json::Value = serde_json::from_str(input).ok()?;
    v.get("study_uid")?.as_str().map(str::to_owned)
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
        Self::connect(data_dir, None).await
    }

    /// The SQLite store under `data_dir`, or the PostgreSQL database at
    /// `database_url` (`postgres://…`), migrated. Several servers may
    /// share one PostgreSQL database: its migrations take a lock.
    pub async fn connect(data_dir: &Path, database_url: Option<&str>) -> Result<Self, StoreError> {
        sqlx::any::install_default_drivers();
        let (backend, options) = match database_url {
            None => (Backend::Sqlite, sqlite_options(data_dir)?),
            Some(url) => (Backend::Postgres, postgres_options(url)?),
        };
        let pool = AnyPoolOptions::new()
            .max_connections(8)
            .after_connect(move |conn, _| {
                Box::pin(async move {
                    if backend == Backend::Sqlite {
                        // WAL; FULL: an accepted job survives power loss,
                        // not only a crash.
                        conn.execute(
                            "PRAGMA journal_mode = WAL; PRAGMA synchronous = FULL; \
                             PRAGMA busy_timeout = 10000; PRAGMA foreign_keys = ON;",
                        )
                        .await?;
                    }
                    Ok(())
                })
            })
            .connect_with(options)
            .await?;
        backend.migrator().run(&pool).await?;
        Ok(Self {
            pool,
            backend,
            deliveries: Default::default(),
            changes: Changes::default(),
        })
    }

    /// This server's count of changes to finished analyses.
    pub fn changes(&self) -> &Changes {
        &self.changes
    }

    /// The deliveries each succeeded study analysis gets from now on.
    pub fn with_deliveries(mut self, plan: DeliveryPlan) -> Self {
        self.deliveries = std::sync::Arc::new(plan);
        self
    }

    pub fn backend(&self) -> Backend {
        self.backend
    }

    /// Database reachable and every migration applied: the backend and the
    /// latest migration applied, or why not ready.
    pub async fn ready(&self) -> Result<Readiness, StoreError> {
        let (applied, latest): (i64, Option<i64>) =
            sqlx::query_as("SELECT COUNT(*), MAX(version) FROM _sqlx_migrations WHERE success")
                .fetch_one(&self.pool)
                .await?;
        let expected = self.backend.migrator().iter().count() as i64;
        if applied < expected {
            return Err(StoreError::Db(sqlx::Error::Protocol(format!(
                "{applied} of {expected} migrations applied"
            ))));
        }
        Ok(Readiness {
            backend: self.backend,
            migration: latest.unwrap_or_default(),
        })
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
            "INSERT INTO analyses (id, kind, status, input, created_ms, updated_ms, max_attempts, input_digest, study_uid) ",
            "VALUES ($1, $2, 'queued', $3, $4, $5, $6, $7, $8) RETURNING ",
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
            .bind(study_of(kind, input))
            .fetch_one(&self.pool)
            .await?)
    }

    /// Queues an analysis unless one of the same kind and input is queued
    /// or running: then returns that one, and true. One statement, so two
    /// identical posts at once queue one job (on PostgreSQL, where two
    /// servers' statements can run side by side, a unique index on the
    /// active ones' `dedupe_key` turns the second into nothing inserted;
    /// [`Store::insert`], for `allow_duplicate`, leaves the key empty).
    pub async fn insert_unless_active(
        &self,
        kind: &str,
        input: &str,
        max_attempts: i64,
    ) -> Result<(AnalysisRow, bool), StoreError> {
        let digest = input_digest(kind, input);
        // An active one that finishes between the two statements leaves
        // nothing to return: try again, a few times.
        for _ in 0..3 {
            if let Some(row) = self
                .insert_if_none_active(kind, input, max_attempts, &digest)
                .await?
            {
                return Ok((row, false));
            }
            if let Some(row) = self.active_with_digest(&digest).await? {
                return Ok((row, true));
            }
        }
        Ok((self.insert(kind, input, max_attempts).await?, false))
    }

    async fn insert_if_none_active(
        &self,
        kind: &str,
        input: &str,
        max_attempts: i64,
        digest: &str,
    ) -> Result<Option<AnalysisRow>, StoreError> {
        let now = now_ms();
        let sql = concat!(
            "INSERT INTO analyses (id, kind, status, input, created_ms, updated_ms, max_attempts, input_digest, ",
            "dedupe_key, study_uid) SELECT $1, $2, 'queued', $3, $4, $5, $6, $7, $7, $8 WHERE NOT EXISTS (SELECT 1 FROM analyses ",
            "WHERE input_digest = $9 AND status IN ('queued', 'running')) ON CONFLICT DO NOTHING RETURNING ",
            columns!()
        );
        Ok(sqlx::query_as(sql)
            .bind(uuid::Uuid::now_v7().to_string())
            .bind(kind)
            .bind(input)
            .bind(now)
            .bind(now)
            .bind(max_attempts)
            .bind(digest)
            .bind(study_of(kind, input))
            .bind(digest)
            .fetch_optional(&self.pool)
            .await?)
    }

    async fn active_with_digest(&self, digest: &str) -> Result<Option<AnalysisRow>, StoreError> {
        let sql = concat!(
            "SELECT ",
            columns!(),
            " FROM analyses WHERE input_digest = $1 AND status IN ('queued', 'running') ",
            "ORDER BY created_ms LIMIT 1"
        );
        Ok(sqlx::query_as(sql)
            .bind(digest)
            .fetch_optional(&self.pool)
            .await?)
    }

    /// The stored input document of an analysis.
    pub async fn input(&self, id: &str) -> Result<Option<String>, StoreError> {
        Ok(
            sqlx::query_scalar("SELECT input FROM analyses WHERE id = $1")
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
            "SELECT CASE WHEN a.updated_ms > d.latest THEN a.updated_ms ELSE d.latest END, a.status \
             FROM analyses a, (SELECT COALESCE(MAX(updated_ms), 0) AS latest FROM report_deliveries \
             WHERE analysis_id = $1) d WHERE a.id = $2",
        )
        .bind(id)
        .bind(id)
        .fetch_optional(&self.pool)
        .await?)
    }

    pub async fn get(&self, id: &str) -> Result<Option<AnalysisRow>, StoreError> {
        let sql = concat!("SELECT ", columns!(), " FROM analyses WHERE id = $1");
        Ok(sqlx::query_as(sql)
            .bind(id)
            .fetch_optional(&self.pool)
            .await?)
    }

    /// The analyses of a study, oldest first, without their results.
    pub async fn of_study(&self, study_uid: &str) -> Result<Vec<StudyAnalysisRow>, StoreError> {
        Ok(sqlx::query_as(
            "SELECT id, status, created_ms, finished_ms, verdict FROM analyses \
             WHERE study_uid = $1 ORDER BY id ASC LIMIT 200",
        )
        .bind(study_uid)
        .fetch_all(&self.pool)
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
            " FROM analyses WHERE ($1 IS NULL OR status = $2) AND ($3 IS NULL OR id < $4) ORDER BY id DESC LIMIT $5"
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
            "UPDATE analyses SET status = 'canceled', finished_ms = $1, updated_ms = $2 WHERE id = $3 AND status = 'queued'",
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
            "UPDATE analyses SET cancel_requested = 1, updated_ms = $1 WHERE id = $2 AND status = 'running'",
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
        let done = sqlx::query("DELETE FROM analyses WHERE id = $1 AND status != 'running'")
            .bind(id)
            .execute(&self.pool)
            .await?;
        if done.rows_affected() == 1 {
            self.changes.note();
            return Ok(DeleteOutcome::Deleted);
        }
        Ok(match self.get(id).await? {
            None => DeleteOutcome::NotFound,
            Some(_) => DeleteOutcome::Running,
        })
    }

    /// Takes the oldest queued job with a lease. One statement, so two
    /// workers never take the same job (SQLite serialises writers; on
    /// PostgreSQL the subquery locks its row and skips those other
    /// servers' claims hold).
    pub async fn claim(&self, owner: &str, lease: Duration) -> Result<Option<Claimed>, StoreError> {
        let now = now_ms();
        let expires = now + lease.as_millis() as i64;
        let sql = format!(
            "UPDATE analyses SET status = 'running', lease_owner = $1, lease_expires_ms = $2, \
             attempts = attempts + 1, started_ms = COALESCE(started_ms, $3), updated_ms = $4, stage = 'starting' \
             WHERE status = 'queued' AND id = (SELECT id FROM analyses WHERE status = 'queued' ORDER BY id LIMIT 1{}) \
             RETURNING id, kind, input, attempts",
            self.backend.skip_locked()
        );
        Ok(sqlx::query_as(sqlx::AssertSqlSafe(sql))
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
            "UPDATE analyses SET lease_expires_ms = $1, updated_ms = $2 \
             WHERE id = $3 AND lease_owner = $4 AND status = 'running' RETURNING cancel_requested",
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
            "UPDATE analyses SET progress = $1, stage = $2, updated_ms = $3 WHERE id = $4 AND lease_owner = $5 AND status = 'running'",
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
            "UPDATE analyses SET status = 'canceled', finished_ms = $1, updated_ms = $2, lease_owner = NULL, \
             lease_expires_ms = NULL WHERE id = $3 AND lease_owner = $4 AND status = 'running' AND cancel_requested = 1",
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
                "UPDATE analyses SET status = 'succeeded', progress = 1, stage = 'done', finished_ms = $1, \
                 updated_ms = $2, lease_owner = NULL, lease_expires_ms = NULL, result_status = $3, alpha_opt = $4, \
                 alpha_min = $5, alpha_max = $6, mse = $7, mean_flow = $8, kotin = $9, result = $10, verdict = $11 \
                 WHERE id = $12 AND lease_owner = $13 AND status = 'running'",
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
                "UPDATE analyses SET status = 'failed', stage = 'failed', finished_ms = $1, updated_ms = $2, \
                 lease_owner = NULL, lease_expires_ms = NULL, error = $3 \
                 WHERE id = $4 AND lease_owner = $5 AND status = 'running'",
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
        tx: &mut sqlx::Transaction<'_, sqlx::Any>,
        id: &str,
        now: i64,
    ) -> Result<(), StoreError> {
        for destination in &self.deliveries.destinations {
            sqlx::query(
                "INSERT INTO report_deliveries (id, analysis_id, destination, state, max_attempts, \
                 next_attempt_ms, created_ms, updated_ms) \
                 SELECT $1, id, $2, 'pending', $3, $4, $5, $6 FROM analyses WHERE id = $7 AND kind = 'study' \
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
            "UPDATE analyses SET status = 'canceled', finished_ms = $1, updated_ms = $2, lease_owner = NULL, \
             lease_expires_ms = NULL WHERE id = $3 AND lease_owner = $4 AND status = 'running' AND cancel_requested = 1",
        )
        .bind(now)
        .bind(now)
        .bind(id)
        .bind(owner)
        .execute(&self.pool)
        .await?;
        sqlx::query(
            "UPDATE analyses SET status = 'queued', lease_owner = NULL, lease_expires_ms = NULL, \
             attempts = CASE WHEN attempts > 0 THEN attempts - 1 ELSE 0 END, stage = NULL, progress = 0, updated_ms = $1 \
             WHERE id = $2 AND lease_owner = $3 AND status = 'running'",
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
            "SELECT cancel_requested FROM analyses WHERE id = $1 AND lease_owner = $2 AND status = 'running'",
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
            "UPDATE analyses SET status = 'canceled', finished_ms = $1, updated_ms = $2, lease_owner = NULL, \
             lease_expires_ms = NULL WHERE status = 'running' AND lease_expires_ms < $3 AND cancel_requested = 1",
        )
        .bind(now)
        .bind(now)
        .bind(now)
        .execute(&self.pool)
        .await?;
        let failed = sqlx::query(
            "UPDATE analyses SET status = 'failed', stage = 'failed', finished_ms = $1, updated_ms = $2, \
             lease_owner = NULL, lease_expires_ms = NULL, error = $3 \
             WHERE status = 'running' AND lease_expires_ms < $4 AND attempts >= max_attempts",
        )
        .bind(now)
        .bind(now)
        .bind(problem)
        .bind(now)
        .execute(&self.pool)
        .await?;
        let requeued = sqlx::query(
            "UPDATE analyses SET status = 'queued', lease_owner = NULL, lease_expires_ms = NULL, stage = NULL, \
             progress = 0, updated_ms = $1 WHERE status = 'running' AND lease_expires_ms < $2",
        )
        .bind(now)
        .bind(now)
        .execute(&self.pool)
        .await?;
        Ok((requeued.rows_affected(), failed.rows_affected()))
    }

    /// The pool, for the other tables' modules (instances).
    pub fn pool(&self) -> &AnyPool {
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

    /// The job `worker` claims for `lease_ms`; there must be one.
    async fn claim(s: &Store, worker: &str, lease_ms: u64) -> Claimed {
        s.claim(worker, Duration::from_millis(lease_ms))
            .await
            .unwrap()
            .expect("a job to claim")
    }

    /// Whether `worker` finds nothing to claim.
    async fn nothing_to_claim(s: &Store, worker: &str) -> bool {
        s.claim(worker, Duration::from_secs(30))
            .await
            .unwrap()
            .is_none()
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
        let job = claim(&s, "w1", 30000).await;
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
        assert!(nothing_to_claim(&s, "w1").await);
        let _ = std::fs::remove_dir_all(dir);
    }

    #[tokio::test]
    async fn an_expired_lease_is_retaken_and_the_old_worker_cannot_finish() {
        let (s, dir) = store().await;
        let row = s.insert("area_table", "{}", 2).await.unwrap();
        claim(&s, "dead", 1).await;
        tokio::time::sleep(Duration::from_millis(5)).await;
        assert_eq!(s.reap_expired().await.unwrap(), (1, 0));
        let again = claim(&s, "alive", 30000).await;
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
            let job = claim(&s, "w", 1).await;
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
        claim(&s, "w", 30000).await;
        assert_eq!(s.cancel(&a.id).await.unwrap(), CancelOutcome::Requested);
        assert_eq!(s.cancel_requested(&a.id, "w").await.unwrap(), Some(true));
        assert_eq!(s.cancel_requested(&a.id, "other").await.unwrap(), None);
        s.release(&a.id, "w").await.unwrap();
        assert_eq!(s.get(&a.id).await.unwrap().unwrap().status, "canceled");
        // Its worker died: the reaper cancels it, it does not re-queue it.
        let b = s.insert("area_table", "{}", 3).await.unwrap();
        claim(&s, "dead", 1).await;
        s.cancel(&b.id).await.unwrap();
        tokio::time::sleep(Duration::from_millis(5)).await;
        s.reap_expired().await.unwrap();
        assert_eq!(s.get(&b.id).await.unwrap().unwrap().status, "canceled");
        assert!(nothing_to_claim(&s, "w").await);
        let _ = std::fs::remove_dir_all(dir);
    }

    #[tokio::test]
    async fn a_job_given_back_at_shutdown_keeps_its_attempts() {
        let (s, dir) = store().await;
        let row = s.insert("area_table", "{}", 3).await.unwrap();
        claim(&s, "w", 30000).await;
        s.release(&row.id, "w").await.unwrap();
        let row = s.get(&row.id).await.unwrap().unwrap();
        assert_eq!((row.status.as_str(), row.attempts), ("queued", 0));
        let _ = std::fs::remove_dir_all(dir);
    }
}
