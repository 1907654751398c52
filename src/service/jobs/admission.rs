//! Admission to the queue: an analysis is queued once (an identical one
//! queued or running is answered instead), and a study only when it is
//! complete enough to analyse.

use axum::http::StatusCode;

use crate::pipeline::StudyRequest;
use crate::service::error::{ApiResult, Problem};
use crate::service::jobs::study::{KIND_STUDY, StudyInput};
use crate::service::state::AppState;
use crate::service::storage::store::AnalysisRow;
use crate::service::storage::summary::summarise;

/// A queued analysis, or the identical one already queued or running.
pub struct Queued {
    pub row: AnalysisRow,
    pub existing: bool,
}

/// Queues `input` of `kind`; unless `allow_duplicate`, an identical
/// analysis already queued or running is returned instead.
pub async fn queue(
    state: &AppState,
    kind: &str,
    input: &str,
    allow_duplicate: bool,
) -> ApiResult<Queued> {
    let (row, existing) = if allow_duplicate {
        (
            state.store.insert(kind, input, state.max_attempts).await?,
            false,
        )
    } else {
        state
            .store
            .insert_unless_active(kind, input, state.max_attempts)
            .await?
    };
    if existing {
        tracing::info!(job = %row.id, kind, "identical analysis already queued or running");
    } else {
        state.notify.notify_one();
        tracing::info!(job = %row.id, kind, "job queued");
    }
    Ok(Queued { row, existing })
}

/// Checks that the study can be analysed and queues the job (or, unless
/// `allow_duplicate`, returns the identical one already queued or running).
pub async fn queue_study(
    state: &AppState,
    uid: &str,
    request: StudyRequest,
    allow_duplicate: bool,
) -> ApiResult<Queued> {
    let view = summarise(&state.archive, uid)
        .await?
        .ok_or_else(|| Problem::not_found(format!("no study with UID '{uid}'")))?;
    if !view.complete {
        let mut why: Vec<String> = view
            .problems
            .iter()
            .filter(|p| p.blocking)
            .map(|p| p.detail.clone())
            .collect();
        why.extend(view.completeness.shortfall(view.phases.len()));
        if view.arriving {
            why.push(
                "its instances are still arriving (an upload, STOW-RS request or DIMSE association is under way)"
                    .into(),
            );
        }
        return Err(Problem::new(
            StatusCode::CONFLICT,
            format!(
                "study {uid} is not a complete 4D series yet: {}",
                why.join("; ")
            ),
        ));
    }
    if view.phases.len() < 3 {
        return Err(Problem::new(
            StatusCode::CONFLICT,
            format!(
                "study {uid} has {} cardiac phase(s); a flow analysis needs several",
                view.phases.len()
            ),
        ));
    }
    if request.heart_rate_bpm.is_none() && view.heart_rate_bpm.is_none() {
        return Err(Problem::new(
            StatusCode::UNPROCESSABLE_ENTITY,
            "the study records no heart rate: give heart_rate_bpm",
        )
        .with_field("heart_rate_bpm"));
    }
    let input = StudyInput {
        study_uid: uid.to_owned(),
        request,
    };
    let stored = serde_json::to_string(&input).map_err(|_| Problem::internal())?;
    queue(state, KIND_STUDY, &stored, allow_duplicate).await
}
