//! The worker pool that drains the durable queue in SQLite. Each job is
//! claimed with a lease that a heartbeat extends; a job whose worker died is
//! taken up again when its lease expires (the reaper), up to max_attempts.

use std::sync::Arc;
use std::sync::atomic::{AtomicBool, Ordering};
use std::time::{Duration, Instant};

use tokio::sync::{Notify, watch};
use tokio::task::JoinSet;

use crate::engine::control::{Control, Stopped};
use crate::service::error::Problem;
use crate::service::jobs;
use crate::service::jobs::cpu::CpuPool;
use crate::service::storage::archive::Archive;
use crate::service::storage::store::{Claimed, Outcome, Store};

/// The problem of a job stopped at its time limit.
fn timed_out(limit: Duration) -> Problem {
    Problem::new(
        axum::http::StatusCode::UNPROCESSABLE_ENTITY,
        format!(
            "the analysis was stopped at the time limit of {} s per job (--job-timeout-seconds)",
            limit.as_secs()
        ),
    )
}

#[derive(Clone)]
pub struct QueueConfig {
    pub workers: usize,
    /// Where study jobs find their instances.
    pub archive: Archive,
    pub lease: Duration,
    /// The time limit of one job (--job-timeout-seconds).
    pub job_timeout: Duration,
}

/// How often a running job's row is read for a requested cancel.
const CANCEL_POLL: Duration = Duration::from_millis(250);

/// Shutdown state: None while running, the deadline for running jobs once
/// shutdown has begun.
pub type Shutdown = watch::Receiver<Option<Instant>>;

/// Starts the workers and the reaper; they stop when `shutdown` says so.
pub fn start(
    store: Store,
    notify: Arc<Notify>,
    config: QueueConfig,
    shutdown: Shutdown,
) -> JoinSet<()> {
    let mut set = JoinSet::new();
    let instance = uuid::Uuid::now_v7().simple().to_string();
    let pool = CpuPool::new(config.workers);
    for n in 0..config.workers {
        let owner = format!("{instance}-{n}");
        set.spawn(worker(
            store.clone(),
            pool.clone(),
            notify.clone(),
            config.clone(),
            shutdown.clone(),
            owner,
        ));
    }
    set.spawn(reaper(store, notify, config.lease, shutdown));
    set
}

async fn reaper(store: Store, notify: Arc<Notify>, lease: Duration, mut shutdown: Shutdown) {
    let period = (lease / 3).max(Duration::from_millis(200));
    loop {
        match store.reap_expired().await {
            Ok((requeued, failed)) if requeued + failed > 0 => {
                tracing::warn!(requeued, failed, "took back jobs whose worker stopped");
                notify.notify_waiters();
            }
            Ok(_) => {}
            Err(e) => tracing::error!(error = %e, "reaper"),
        }
        tokio::select! {
            _ = tokio::time::sleep(period) => {}
            _ = shutdown.changed() => return,
        }
    }
}

async fn worker(
    store: Store,
    pool: CpuPool,
    notify: Arc<Notify>,
    config: QueueConfig,
    mut shutdown: Shutdown,
    owner: String,
) {
    loop {
        if shutdown.borrow().is_some() {
            return;
        }
        let claimed = match store.claim(&owner, config.lease).await {
            Ok(c) => c,
            Err(e) => {
                tracing::error!(error = %e, "cannot claim a job");
                None
            }
        };
        match claimed {
            Some(job) => run(&store, &pool, &config, &mut shutdown, &owner, job).await,
            None => {
                // Poll too, so jobs queued by another server are seen.
                tokio::select! {
                    _ = notify.notified() => {}
                    _ = tokio::time::sleep(Duration::from_secs(1)) => {}
                    _ = shutdown.changed() => {}
                }
            }
        }
    }
}

async fn run(
    store: &Store,
    pool: &CpuPool,
    config: &QueueConfig,
    shutdown: &mut Shutdown,
    owner: &str,
    job: Claimed,
) {
    let started = Instant::now();
    tracing::info!(job = %job.id, kind = %job.kind, attempt = job.attempts, "job running");
    let stop = Arc::new(AtomicBool::new(false));
    let (progress_tx, mut progress_rx) = tokio::sync::mpsc::unbounded_channel::<(f64, String)>();

    // A study job's instances are looked up here, where the database is.
    let instances = match jobs::study_of(&job.kind, &job.input) {
        Some(uid) => match config.archive.study_instances(&uid).await {
            Ok(list) => Some(list),
            Err(e) => {
                tracing::error!(job = %job.id, error = %e, "cannot list the study's instances");
                Some(Vec::new())
            }
        },
        None => None,
    };
    let control = Control {
        cancel: Some(stop.clone()),
        deadline: Some(Instant::now() + config.job_timeout),
    };
    let cpu = {
        let (kind, input, control) = (job.kind.clone(), job.input.clone(), control.clone());
        pool.run(move || {
            let progress = |p: f64, stage: &str| {
                let _ = progress_tx.send((p, stage.to_owned()));
                control.stopped().is_none()
            };
            jobs::execute(&kind, &input, instances, &progress, &control)
        })
    };
    tokio::pin!(cpu);
    let mut beat = tokio::time::interval((config.lease / 3).max(Duration::from_millis(100)));
    beat.tick().await;
    let mut cancel_poll = tokio::time::interval(CANCEL_POLL);
    cancel_poll.set_missed_tick_behavior(tokio::time::MissedTickBehavior::Delay);
    let output = loop {
        let deadline = *shutdown.borrow();
        let grace_over = async move {
            match deadline {
                Some(d) => tokio::time::sleep_until(d.into()).await,
                None => std::future::pending().await,
            }
        };
        tokio::select! {
            out = &mut cpu => break Some(out),
            Some((p, stage)) = progress_rx.recv() => {
                if let Err(e) = store.progress(&job.id, owner, p, &stage).await {
                    tracing::warn!(job = %job.id, error = %e, "cannot record progress");
                }
            }
            _ = beat.tick() => match store.heartbeat(&job.id, owner, config.lease).await {
                Ok(Some(cancel)) => if cancel { stop.store(true, Ordering::Relaxed) },
                Ok(None) => {
                    tracing::warn!(job = %job.id, "lost the lease; the result will be dropped");
                    stop.store(true, Ordering::Relaxed);
                }
                Err(e) => tracing::warn!(job = %job.id, error = %e, "heartbeat failed"),
            },
            _ = cancel_poll.tick() => match store.cancel_requested(&job.id, owner).await {
                Ok(Some(false)) => {}
                // Canceled, or no longer ours: stop computing either way.
                Ok(_) => stop.store(true, Ordering::Relaxed),
                Err(e) => tracing::warn!(job = %job.id, error = %e, "cannot read the cancel flag"),
            },
            _ = shutdown.changed() => {}
            _ = grace_over => break None,
        }
    };
    let Some(out) = output else {
        // Shutdown grace is over: give the job back; its thread's result is dropped.
        stop.store(true, Ordering::Relaxed);
        if let Err(e) = store.release(&job.id, owner).await {
            tracing::error!(job = %job.id, error = %e, "cannot re-queue the job");
        }
        tracing::warn!(job = %job.id, "job re-queued at shutdown");
        return;
    };
    let outcome = match out {
        Ok(Ok(o)) => Outcome::Succeeded {
            summary: o.summary,
            result: o.result,
        },
        Ok(Err(problem)) => {
            let problem = if control.stopped() == Some(Stopped::TimeLimit) {
                timed_out(config.job_timeout)
            } else {
                problem
            };
            Outcome::Failed {
                problem: serde_json::to_string(&problem).unwrap_or_default(),
            }
        }
        Err(_) => {
            tracing::error!(job = %job.id, "job panicked");
            Outcome::Failed {
                problem: serde_json::to_string(&Problem::internal()).unwrap_or_default(),
            }
        }
    };
    match store.finish(&job.id, owner, outcome).await {
        Ok(Some(status)) => {
            let label = status.as_str();
            let secs = started.elapsed().as_secs_f64();
            metrics::histogram!("ctaflow_job_duration_seconds", "kind" => job.kind.clone(), "outcome" => label)
                .record(secs);
            tracing::info!(job = %job.id, outcome = label, seconds = secs, "job finished");
        }
        Ok(None) => tracing::warn!(job = %job.id, "job was taken over elsewhere; result dropped"),
        Err(e) => tracing::error!(job = %job.id, error = %e, "cannot record the job's end"),
    }
}
