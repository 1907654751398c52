//! POST /v1/plan: the protocol planner (see [`crate::plan`]) over HTTP.
//! It holds no patient data, but it costs CPU, so it sits behind the token
//! like the API; it runs on the blocking pool (about 0.2 s).

use axum::Json;
use axum::body::Bytes;
use axum::extract::rejection::BytesRejection;
use axum::extract::{Path, State};
use axum::http::StatusCode;

use crate::pipeline::protocol::{StudyPlan, StudyPlanError, plan_instances};
use crate::plan::{self, Plan, PlanError, Protocol};
use crate::service::error::{ApiResult, Problem};
use crate::service::http::analyses::{body_bytes, parse_json};
use crate::service::state::AppState;

/// The largest protocol document accepted, bytes.
const LIMIT: usize = 16 * 1024;

pub async fn create(body: Result<Bytes, BytesRejection>) -> ApiResult<Json<Plan>> {
    let bytes = body_bytes(body, LIMIT)?;
    if bytes.len() > LIMIT {
        return Err(Problem::new(
            StatusCode::PAYLOAD_TOO_LARGE,
            format!("the request body exceeds the limit of {LIMIT} bytes"),
        ));
    }
    let protocol: Protocol = parse_json(&bytes)?;
    let planned = tokio::task::spawn_blocking(move || plan::plan(&protocol))
        .await
        .map_err(|_| Problem::internal())?;
    match planned {
        Ok(p) => Ok(Json(p)),
        Err(PlanError::Input(e)) => Err(Problem::invalid(&e)),
        Err(e @ PlanError::NoInformation) => Err(Problem::new(
            StatusCode::UNPROCESSABLE_ENTITY,
            e.to_string(),
        )),
    }
}

/// GET /v1/studies/{study_uid}/plan: what a stored study can give, before
/// it is analysed (its protocol read from the DICOM and the images, and
/// the plan for it). It decodes two phases, on the blocking pool.
pub async fn study(
    State(state): State<AppState>,
    Path(uid): Path<String>,
) -> ApiResult<Json<StudyPlan>> {
    let instances = state.archive.study_instances(&uid).await?;
    if instances.is_empty() {
        return Err(Problem::not_found(format!("no study with UID '{uid}'")));
    }
    let planned = tokio::task::spawn_blocking(move || plan_instances(instances))
        .await
        .map_err(|_| Problem::internal())?;
    planned.map(Json).map_err(|e| match e {
        StudyPlanError::Incomplete(_) => Problem::new(StatusCode::CONFLICT, e.to_string()),
        StudyPlanError::Input(i) => Problem::invalid(&i),
        StudyPlanError::Plan(_) => Problem::new(StatusCode::UNPROCESSABLE_ENTITY, e.to_string()),
        StudyPlanError::Volume(v) => {
            tracing::warn!(error = %v, "a study's phases could not be decoded for its plan");
            Problem::new(StatusCode::UNPROCESSABLE_ENTITY, v.to_string())
        }
    })
}
