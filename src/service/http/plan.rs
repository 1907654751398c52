//! POST /v1/plan: the protocol planner (see [`crate::plan`]) over HTTP.
//! It holds no patient data, but it costs CPU, so it sits behind the token
//! like the API; it runs on the blocking pool (about 0.2 s).

use axum::Json;
use axum::body::Bytes;
use axum::extract::rejection::BytesRejection;
use axum::http::StatusCode;

use crate::plan::{self, Plan, PlanError, Protocol};
use crate::service::error::{ApiResult, Problem};
use crate::service::http::analyses::{body_bytes, parse_json};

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
