//! /v1/analyses/{id}/report.pdf, report.dcm (the Comprehensive SR),
//! report-pdf.dcm (the Encapsulated PDF) and deliveries (the outbox rows).

use axum::Json;
use axum::extract::{Path, State};
use axum::http::header;
use axum::response::{IntoResponse, Response};
use serde::Serialize;

use crate::service::delivery::outbox::{self, DeliveryView};
use crate::service::delivery::reports;
use crate::service::error::{ApiResult, Problem};
use crate::service::state::AppState;

fn attachment(content_type: &'static str, name: String, bytes: Vec<u8>) -> Response {
    (
        [
            (header::CONTENT_TYPE, content_type.to_owned()),
            (
                header::CONTENT_DISPOSITION,
                format!("attachment; filename=\"{name}\""),
            ),
        ],
        bytes,
    )
        .into_response()
}

/// GET /v1/analyses/{id}/report.pdf: any succeeded analysis (a study
/// analysis' PDF also names its study's description and date).
pub async fn pdf(State(state): State<AppState>, Path(id): Path<String>) -> ApiResult<Response> {
    let f = reports::finished(&state.store, &id).await?;
    let source = match f.study_uid {
        Some(_) => Some(reports::source_study(&state.archive, &f).await?),
        None => None,
    };
    let bytes = reports::pdf(&f, source.as_ref()).await?;
    Ok(attachment(
        "application/pdf",
        format!("{id}-report.pdf"),
        bytes,
    ))
}

/// GET /v1/analyses/{id}/report.dcm: the Comprehensive SR.
pub async fn sr(State(state): State<AppState>, Path(id): Path<String>) -> ApiResult<Response> {
    let f = reports::finished(&state.store, &id).await?;
    let source = reports::source_study(&state.archive, &f).await?;
    let bytes = reports::sr_object(&f, &source).await?;
    Ok(attachment(
        "application/dicom",
        format!("{id}-report.dcm"),
        bytes,
    ))
}

/// GET /v1/analyses/{id}/report-pdf.dcm: the PDF as Encapsulated PDF.
pub async fn pdf_dcm(State(state): State<AppState>, Path(id): Path<String>) -> ApiResult<Response> {
    let f = reports::finished(&state.store, &id).await?;
    let source = reports::source_study(&state.archive, &f).await?;
    let pdf = reports::pdf(&f, Some(&source)).await?;
    let bytes = reports::pdf_object(&f, &source, pdf).await?;
    Ok(attachment(
        "application/dicom",
        format!("{id}-report-pdf.dcm"),
        bytes,
    ))
}

#[derive(Debug, Serialize)]
pub struct DeliveriesView {
    pub items: Vec<DeliveryView>,
}

/// GET /v1/analyses/{id}/deliveries
pub async fn deliveries(
    State(state): State<AppState>,
    Path(id): Path<String>,
) -> ApiResult<Json<DeliveriesView>> {
    if state.store.version(&id).await?.is_none() {
        return Err(Problem::not_found(format!("no analysis with id '{id}'")));
    }
    Ok(Json(DeliveriesView {
        items: outbox::list(&state.store, &id).await?,
    }))
}
