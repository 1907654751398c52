//! The reports outbox: the `report_deliveries` rows that each succeeded
//! study analysis gets (one per destination, written with its success, see
//! `Store::finish`) and the sender that works them. A due row is claimed
//! with a lease (state `sending`); success makes it `delivered`; a failure
//! makes it `pending` again after an exponential backoff, or `failed` once
//! its attempts are spent. A row whose sender died (server killed mid
//! delivery) is taken back when its lease expires, so it is retried.

use std::time::Duration;

use serde::Serialize;
use sqlx::FromRow;

use crate::service::delivery::{self, DeliveryError, Destination, Sender};
use crate::service::jobs::queue::Shutdown;
use crate::service::storage::archive::Archive;
use crate::service::storage::store::rfc3339;
use crate::service::storage::store::{Store, StoreError, now_ms};

/// How the outbox works.
#[derive(Debug, Clone)]
pub struct OutboxConfig {
    /// Per request; the lease of a claimed row is this plus a margin.
    pub timeout: Duration,
    /// Backoff after the first failure; doubled each time, at most `max_backoff`.
    pub retry_base: Duration,
    pub max_backoff: Duration,
    /// How often due rows are looked for.
    pub poll: Duration,
}

impl OutboxConfig {
    fn lease(&self) -> Duration {
        self.timeout + Duration::from_secs(5)
    }

    /// The wait after the `attempt`-th failure (1-based).
    pub fn backoff(&self, attempt: i64) -> Duration {
        let exp = u32::try_from(attempt.saturating_sub(1).clamp(0, 30)).unwrap_or(30);
        self.retry_base
            .checked_mul(1u32 << exp)
            .unwrap_or(self.max_backoff)
            .min(self.max_backoff)
    }
}

/// One delivery as the API shows it.
#[derive(Debug, Clone, Serialize)]
pub struct DeliveryView {
    pub destination: String,
    /// `pending`, `sending`, `delivered` or `failed`.
    pub state: String,
    pub attempts: i64,
    pub max_attempts: i64,
    /// When the next attempt is due (pending only).
    pub next_attempt_at: Option<String>,
    pub last_error: Option<String>,
    pub delivered_at: Option<String>,
    pub created_at: String,
    pub updated_at: String,
}

#[derive(Debug, FromRow)]
struct Row {
    destination: String,
    state: String,
    attempts: i64,
    max_attempts: i64,
    next_attempt_ms: i64,
    last_error: Option<String>,
    delivered_ms: Option<i64>,
    created_ms: i64,
    updated_ms: i64,
}

/// The deliveries of an analysis, by destination name.
pub async fn list(store: &Store, analysis_id: &str) -> Result<Vec<DeliveryView>, StoreError> {
    let rows: Vec<Row> = sqlx::query_as(
        "SELECT destination, state, attempts, max_attempts, next_attempt_ms, last_error, delivered_ms, \
         created_ms, updated_ms FROM report_deliveries WHERE analysis_id = $1 ORDER BY destination",
    )
    .bind(analysis_id)
    .fetch_all(store.pool())
    .await?;
    Ok(rows
        .into_iter()
        .map(|r| DeliveryView {
            next_attempt_at: (r.state == "pending").then(|| rfc3339(r.next_attempt_ms)),
            delivered_at: r.delivered_ms.map(rfc3339),
            created_at: rfc3339(r.created_ms),
            updated_at: rfc3339(r.updated_ms),
            destination: r.destination,
            state: r.state,
            attempts: r.attempts,
            max_attempts: r.max_attempts,
            last_error: r.last_error,
        })
        .collect())
}

#[derive(Debug, FromRow)]
struct Claimed {
    id: String,
    analysis_id: String,
    destination: String,
    attempts: i64,
    max_attempts: i64,
}

/// Rows whose sender died: back to pending (the attempt counts), or failed
/// when it was the last.
async fn reap(store: &Store) -> Result<u64, StoreError> {
    let now = now_ms();
    let r = sqlx::query(
        "UPDATE report_deliveries SET \
         state = CASE WHEN attempts >= max_attempts THEN 'failed' ELSE 'pending' END, \
         last_error = 'the server stopped during the attempt', next_attempt_ms = $1, \
         lease_owner = NULL, lease_expires_ms = NULL, updated_ms = $2 \
         WHERE state = 'sending' AND lease_expires_ms < $3",
    )
    .bind(now)
    .bind(now)
    .bind(now)
    .execute(store.pool())
    .await?;
    if r.rows_affected() > 0 {
        store.changes().note();
    }
    Ok(r.rows_affected())
}

async fn claim(
    store: &Store,
    destination: &str,
    owner: &str,
    lease: Duration,
) -> Result<Option<Claimed>, StoreError> {
    let now = now_ms();
    let sql = format!(
        "UPDATE report_deliveries SET state = 'sending', attempts = attempts + 1, lease_owner = $1, \
         lease_expires_ms = $2, updated_ms = $3 \
         WHERE state = 'pending' AND id = (SELECT id FROM report_deliveries WHERE state = 'pending' AND destination = $4 \
         AND next_attempt_ms <= $5 ORDER BY next_attempt_ms, id LIMIT 1{}) \
         RETURNING id, analysis_id, destination, attempts, max_attempts",
        store.backend().skip_locked()
    );
    let claimed: Option<Claimed> = sqlx::query_as(sqlx::AssertSqlSafe(sql))
        .bind(owner)
        .bind(now + lease.as_millis() as i64)
        .bind(now)
        .bind(destination)
        .bind(now)
        .fetch_optional(store.pool())
        .await?;
    if claimed.is_some() {
        store.changes().note();
    }
    Ok(claimed)
}

/// Pending deliveries to destinations no longer configured cannot be
/// made: they fail, saying so.
async fn orphans(store: &Store, names: &[String]) -> Result<u64, StoreError> {
    let now = now_ms();
    let marks: Vec<String> = (2..names.len() + 2).map(|i| format!("${i}")).collect();
    // An empty list is no SQL in PostgreSQL: then every pending one.
    let kept = match marks.is_empty() {
        true => String::new(),
        false => format!(" AND destination NOT IN ({})", marks.join(", ")),
    };
    let sql = format!(
        "UPDATE report_deliveries SET state = 'failed', updated_ms = $1, \
         last_error = 'no destination named ' || destination || ' is configured' \
         WHERE state = 'pending'{kept}"
    );
    // Only placeholders are spliced in; the names are bound.
    let mut q = sqlx::query(sqlx::AssertSqlSafe(sql)).bind(now);
    for n in names {
        q = q.bind(n);
    }
    let failed = q.execute(store.pool()).await?.rows_affected();
    if failed > 0 {
        store.changes().note();
    }
    Ok(failed)
}

/// Runs an update of a leased delivery row and tells the dashboard's
/// pollers that something changed.
async fn end_lease<'q>(
    store: &Store,
    update: sqlx::query::Query<'q, sqlx::Any, sqlx::any::AnyArguments>,
) -> Result<(), StoreError> {
    update.execute(store.pool()).await?;
    store.changes().note();
    Ok(())
}

async fn delivered(store: &Store, id: &str, owner: &str) -> Result<(), StoreError> {
    let now = now_ms();
    let update = sqlx::query(
        "UPDATE report_deliveries SET state = 'delivered', delivered_ms = $1, updated_ms = $2, last_error = NULL, \
         lease_owner = NULL, lease_expires_ms = NULL WHERE id = $3 AND lease_owner = $4 AND state = 'sending'",
    )
    .bind(now)
    .bind(now)
    .bind(id)
    .bind(owner);
    end_lease(store, update).await
}

async fn failed(
    store: &Store,
    job: &Claimed,
    owner: &str,
    error: &str,
    retry_in: Duration,
) -> Result<(), StoreError> {
    let now = now_ms();
    let state = if job.attempts >= job.max_attempts {
        "failed"
    } else {
        "pending"
    };
    let update = sqlx::query(
        "UPDATE report_deliveries SET state = $1, last_error = $2, next_attempt_ms = $3, updated_ms = $4, \
         lease_owner = NULL, lease_expires_ms = NULL WHERE id = $5 AND lease_owner = $6 AND state = 'sending'",
    )
    .bind(state)
    .bind(error)
    .bind(now + retry_in.as_millis() as i64)
    .bind(now)
    .bind(&job.id)
    .bind(owner);
    end_lease(store, update).await
}

/// Gives a claimed row back without counting the attempt (shutdown).
async fn release(store: &Store, id: &str, owner: &str) -> Result<(), StoreError> {
    let update = sqlx::query(
        "UPDATE report_deliveries SET state = 'pending', attempts = CASE WHEN attempts > 0 THEN attempts - 1 ELSE 0 END, updated_ms = $1, \
         lease_owner = NULL, lease_expires_ms = NULL WHERE id = $2 AND lease_owner = $3 AND state = 'sending'",
    )
    .bind(now_ms())
    .bind(id)
    .bind(owner);
    end_lease(store, update).await
}

/// Works the outbox until shutdown: one sender per destination, so a slow
/// destination does not hold up the others.
pub async fn run(
    store: Store,
    archive: Archive,
    destinations: Vec<Destination>,
    config: OutboxConfig,
    shutdown: Shutdown,
) {
    let names: Vec<String> = destinations.iter().map(|d| d.name().to_owned()).collect();
    match orphans(&store, &names).await {
        Ok(n) if n > 0 => tracing::warn!(
            deliveries = n,
            "report deliveries to destinations no longer configured failed"
        ),
        Ok(_) => {}
        Err(e) => tracing::error!(error = %e, "outbox"),
    }
    let mut set = tokio::task::JoinSet::new();
    for d in destinations {
        set.spawn(work(
            store.clone(),
            archive.clone(),
            d,
            config.clone(),
            shutdown.clone(),
        ));
    }
    while set.join_next().await.is_some() {}
}

async fn work(
    store: Store,
    archive: Archive,
    destination: Destination,
    config: OutboxConfig,
    mut shutdown: Shutdown,
) {
    let owner = format!("outbox-{}", uuid::Uuid::now_v7().simple());
    let sender = delivery::sender(&destination, config.timeout);
    let name = destination.name().to_owned();
    loop {
        if shutdown.borrow().is_some() {
            return;
        }
        match reap(&store).await {
            Ok(n) if n > 0 => tracing::warn!(
                deliveries = n,
                "took back report deliveries whose sender stopped"
            ),
            Ok(_) => {}
            Err(e) => tracing::error!(error = %e, "outbox reaper"),
        }
        let job = match claim(&store, &name, &owner, config.lease()).await {
            Ok(j) => j,
            Err(e) => {
                tracing::error!(error = %e, "cannot claim a report delivery");
                None
            }
        };
        let Some(job) = job else {
            tokio::select! {
                _ = tokio::time::sleep(config.poll) => {}
                _ = shutdown.changed() => {}
            }
            continue;
        };
        let attempt = attempt(&store, &archive, sender.as_ref(), &job);
        tokio::select! {
            outcome = attempt => record(&store, &job, &owner, &config, outcome).await,
            _ = shutdown.changed() => {
                if let Err(e) = release(&store, &job.id, &owner).await {
                    tracing::error!(error = %e, "cannot give back a report delivery");
                }
                return;
            }
        }
    }
}

/// Why one attempt at a delivery failed; its text is what the delivery shows.
#[derive(Debug, thiserror::Error)]
enum AttemptError {
    #[error("the report cannot be made: {0}")]
    Report(String),
    #[error("{0}")]
    Send(#[from] DeliveryError),
}

/// Builds the report objects and sends them.
async fn attempt(
    store: &Store,
    archive: &Archive,
    sender: &dyn Sender,
    job: &Claimed,
) -> Result<(), AttemptError> {
    let (study_uid, objects) =
        crate::service::delivery::reports::objects(store, archive, &job.analysis_id)
            .await
            .map_err(|p| AttemptError::Report(p.detail))?;
    Ok(sender.send(&study_uid, &objects).await?)
}

async fn record(
    store: &Store,
    job: &Claimed,
    owner: &str,
    config: &OutboxConfig,
    outcome: Result<(), AttemptError>,
) {
    let written = match &outcome {
        Ok(()) => {
            tracing::info!(job = %job.analysis_id, destination = %job.destination, attempt = job.attempts, "report delivered");
            delivered(store, &job.id, owner).await
        }
        Err(e) => {
            tracing::warn!(job = %job.analysis_id, destination = %job.destination, attempt = job.attempts,
                error = %e, "report delivery failed");
            failed(
                store,
                job,
                owner,
                &e.to_string(),
                config.backoff(job.attempts),
            )
            .await
        }
    };
    if let Err(e) = written {
        tracing::error!(error = %e, "cannot record a report delivery");
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn backoff_doubles_up_to_its_cap() {
        let c = OutboxConfig {
            timeout: Duration::from_secs(1),
            retry_base: Duration::from_secs(10),
            max_backoff: Duration::from_secs(300),
            poll: Duration::from_secs(1),
        };
        let waits: Vec<u64> = (1..=7).map(|a| c.backoff(a).as_secs()).collect();
        assert_eq!(waits, [10, 20, 40, 80, 160, 300, 300]);
        assert_eq!(c.backoff(1000).as_secs(), 300);
    }
}
