//! Analysing studies automatically once no instance has arrived for a while
//! (`--auto-analyze-after-seconds`): what a PACS integration needs, since a
//! PACS sends a study and never says it is done.

use std::time::Duration;

use tokio::sync::watch;

use crate::pipeline::StudyRequest;
use crate::service::jobs::admission::queue_study;
use crate::service::state::AppState;
use crate::service::storage::archive::DeclaredCounts;
use crate::service::storage::store::now_ms;

/// Watches for stable studies until shutdown.
pub async fn run(
    state: AppState,
    stable: Duration,
    mut shutdown: watch::Receiver<Option<std::time::Instant>>,
) {
    let period = (stable / 4).clamp(Duration::from_millis(200), Duration::from_secs(10));
    loop {
        if let Err(e) = sweep(&state, stable).await {
            tracing::warn!(error = %e, "automatic analysis sweep failed");
        }
        tokio::select! {
            _ = tokio::time::sleep(period) => {}
            _ = shutdown.changed() => return,
        }
    }
}

async fn sweep(
    state: &AppState,
    stable: Duration,
) -> Result<(), crate::service::storage::store::StoreError> {
    let cutoff = now_ms() - stable.as_millis() as i64;
    for (uid, updated) in state.archive.stable_unchecked(cutoff).await? {
        // Quiet, but a transfer holding it is still open (an association
        // idle between sends): left for a sweep after it ends.
        if state.archive.arriving(&uid) {
            continue;
        }
        // Another server (or sweep) took it: it is analysed once.
        if !state.archive.claim_check(&uid, updated).await? {
            continue;
        }
        let job = match queue_study(state, &uid, StudyRequest::default(), true)
            .await
            .map(|q| q.row)
        {
            Ok(row) => {
                let declared = state.archive.declared_counts(&uid).await?;
                if declared == DeclaredCounts::default() {
                    tracing::warn!(
                        job = %row.id,
                        quiet_seconds = stable.as_secs(),
                        "study analysed automatically after the quiet period: its files declare no count \
                         (Number of Temporal Positions, Cardiac Number of Images) to tell it is complete"
                    );
                } else {
                    tracing::info!(job = %row.id, "study analysed automatically: the declared counts are met");
                }
                Some(row.id)
            }
            Err(p) => {
                tracing::info!(reason = %p.detail, "stable study not analysed automatically");
                None
            }
        };
        if let Some(job) = job {
            state.archive.mark_analysed(&uid, &job).await?;
        }
    }
    Ok(())
}
