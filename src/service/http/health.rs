//! Liveness, readiness and Prometheus metrics.

use axum::Json;
use axum::extract::State;
use axum::http::{StatusCode, header};
use axum::response::{IntoResponse, Response};
use serde_json::json;

use crate::service::error::{ApiResult, Problem};
use crate::service::state::AppState;
use crate::service::storage::store::JobStatus;

pub async fn healthz() -> Json<serde_json::Value> {
    Json(json!({"status": "ok"}))
}

pub async fn readyz(State(state): State<AppState>) -> ApiResult<Json<serde_json::Value>> {
    let store = state.store.ready().await.map_err(|e| {
        tracing::warn!(error = %e, "not ready");
        Problem::new(
            StatusCode::SERVICE_UNAVAILABLE,
            "the database is not reachable or not migrated",
        )
    })?;
    let mut body = json!({
        "status": "ready",
        "database": {"backend": store.backend, "migration": store.migration},
    });
    if let Some(d) = &state.dicom {
        body["dicom"] = json!({
            "listen": d.addr.to_string(),
            "ae_title": d.ae_title(),
            "active_associations": d.active_associations(),
        });
    }
    Ok(Json(body))
}

pub async fn metrics(State(state): State<AppState>) -> ApiResult<Response> {
    let counts = state.store.counts_by_status().await?;
    for s in JobStatus::ALL {
        let n = counts
            .iter()
            .find(|(k, _)| k == s.as_str())
            .map_or(0, |(_, n)| *n);
        metrics::gauge!("ctaflow_analyses", "status" => s.as_str()).set(n as f64);
    }
    let text = state
        .metrics
        .as_ref()
        .map(|h| h.render())
        .unwrap_or_default();
    Ok(([(header::CONTENT_TYPE, "text/plain; version=0.0.4")], text).into_response())
}
