//! DICOMweb (PS3.18): STOW-RS store and a minimal QIDO-RS study search, for
//! PACS tooling. Responses are application/dicom+json.

use axum::body::Body;
use axum::extract::rejection::QueryRejection;
use axum::extract::{Path, Query, State};
use axum::http::{HeaderMap, HeaderValue, StatusCode, header};
use axum::response::{IntoResponse, Response};
use serde::Deserialize;
use serde_json::{Map, Value, json};

use crate::service::archive::{FileReport, FileStatus};
use crate::service::error::{ApiResult, Problem};
use crate::service::state::AppState;
use crate::service::upload::{self, UploadError};

use super::studies::{log_upload, media_type, upload_failed};

const DICOM_JSON: &str = "application/dicom+json";

fn attr(vr: &str, value: Value) -> Value {
    json!({ "vr": vr, "Value": [value] })
}

fn dicom_json(status: StatusCode, body: Value) -> Response {
    let mut res = (status, body.to_string()).into_response();
    res.headers_mut()
        .insert(header::CONTENT_TYPE, HeaderValue::from_static(DICOM_JSON));
    res
}

/// The Store Instances Response Module (PS3.18 table 10.5.3-2).
fn stow_response(files: &[FileReport]) -> Value {
    let mut referenced = Vec::new();
    let mut failed = Vec::new();
    for f in files {
        let mut item = Map::new();
        if let Some(c) = &f.sop_class_uid {
            item.insert("00081150".into(), attr("UI", json!(c)));
        }
        if let Some(i) = &f.sop_instance_uid {
            item.insert("00081155".into(), attr("UI", json!(i)));
        }
        if f.accepted() {
            referenced.push(Value::Object(item));
        } else if let Some(code) = f.failure_code {
            item.insert("00081197".into(), attr("US", json!(code)));
            failed.push(Value::Object(item));
        }
    }
    let mut body = Map::new();
    if !referenced.is_empty() {
        body.insert(
            "00081199".into(),
            json!({ "vr": "SQ", "Value": referenced }),
        );
    }
    if !failed.is_empty() {
        body.insert("00081198".into(), json!({ "vr": "SQ", "Value": failed }));
    }
    Value::Object(body)
}

pub async fn store(state: State<AppState>, headers: HeaderMap, body: Body) -> ApiResult<Response> {
    stow(state, None, headers, body).await
}

pub async fn store_in_study(
    state: State<AppState>,
    Path(study): Path<String>,
    headers: HeaderMap,
    body: Body,
) -> ApiResult<Response> {
    stow(state, Some(study), headers, body).await
}

async fn stow(
    State(state): State<AppState>,
    study: Option<String>,
    headers: HeaderMap,
    body: Body,
) -> ApiResult<Response> {
    let (main, full) = media_type(&headers);
    if main != "multipart/related" {
        return Err(Problem::new(
            StatusCode::UNSUPPORTED_MEDIA_TYPE,
            format!("STOW-RS takes multipart/related; type=\"application/dicom\", not '{main}'"),
        ));
    }
    if let Some(t) = upload::parameter(&full, "type")
        && t != "application/dicom"
    {
        return Err(Problem::new(
            StatusCode::UNSUPPORTED_MEDIA_TYPE,
            format!(
                "only type=\"application/dicom\" parts are accepted, not '{t}' (no metadata + bulk data)"
            ),
        ));
    }
    let boundary = upload::boundary(&full)
        .ok_or_else(|| Problem::bad_request("multipart/related without a boundary parameter"))?;
    let limits = state.upload_limits;
    let mut budget = limits.max_upload_bytes;
    let mut files: Vec<FileReport> = Vec::new();
    let mut mp = multer::Multipart::new(body.into_data_stream(), boundary);
    let outcome: Result<(), UploadError> = async {
        while let Some(part) = mp
            .next_field()
            .await
            .map_err(|e| UploadError::Body(format!("malformed multipart body: {e}")))?
        {
            let ct = part
                .content_type()
                .map(|m| m.essence_str().to_ascii_lowercase());
            if ct.as_deref().is_some_and(|c| c != "application/dicom") {
                files.push(FileReport::refused(
                    None,
                    format!(
                        "a part of type {} (only application/dicom is stored)",
                        ct.unwrap_or_default()
                    ),
                    0xC000,
                ));
                continue;
            }
            let spooled = upload::spool(
                part,
                state.archive.tmp_dir(),
                &mut budget,
                limits.max_upload_bytes,
            )
            .await?;
            files.push(state.archive.ingest(None, spooled, study.as_deref()).await);
        }
        Ok(())
    }
    .await;
    log_upload(&files);
    if let Err(e) = outcome {
        return Err(upload_failed(&files, e));
    }
    if files.is_empty() {
        return Err(Problem::bad_request("the request holds no DICOM parts"));
    }
    let accepted = files.iter().filter(|f| f.accepted()).count();
    let status = if accepted == files.len() {
        StatusCode::OK
    } else if accepted > 0 {
        StatusCode::ACCEPTED
    } else {
        StatusCode::CONFLICT
    };
    for f in files.iter().filter(|f| f.status == FileStatus::Refused) {
        tracing::info!(
            reason = f.reason.as_deref().unwrap_or(""),
            "instance refused"
        );
    }
    Ok(dicom_json(status, stow_response(&files)))
}

#[derive(Debug, Deserialize)]
pub struct QidoQuery {
    #[serde(rename = "StudyInstanceUID")]
    pub study_instance_uid: Option<String>,
    pub limit: Option<i64>,
    pub offset: Option<i64>,
}

/// `GET /dicomweb/studies`: the studies held, with their counts (QIDO-RS
/// study level; matching on StudyInstanceUID only).
pub async fn search(
    State(state): State<AppState>,
    query: Result<Query<QidoQuery>, QueryRejection>,
) -> ApiResult<Response> {
    let Query(q) = query.map_err(|e| Problem::bad_request(e.body_text()))?;
    let limit = q.limit.unwrap_or(100);
    if !(1..=1000).contains(&limit) {
        return Err(
            Problem::bad_request(format!("limit must be 1-1000, got {limit}")).with_field("limit"),
        );
    }
    let offset = q.offset.unwrap_or(0);
    if !(0..=1_000_000).contains(&offset) {
        return Err(
            Problem::bad_request(format!("offset must be 0-1000000, got {offset}"))
                .with_field("offset"),
        );
    }
    let rows = match &q.study_instance_uid {
        Some(uid) => state.archive.study(uid).await?.into_iter().collect(),
        None => state.archive.studies(limit + offset, None).await?,
    };
    let items: Vec<Value> = rows
        .iter()
        .skip(offset as usize)
        .take(limit as usize)
        .map(|r| {
            let mods: Vec<Value> = r
                .modalities
                .as_deref()
                .unwrap_or("")
                .split(',')
                .filter(|m| !m.is_empty())
                .map(|m| json!(m))
                .collect();
            json!({
                "0020000D": attr("UI", json!(r.study_uid)),
                "00080061": { "vr": "CS", "Value": mods },
                "00201206": attr("IS", json!(r.series)),
                "00201208": attr("IS", json!(r.instances)),
            })
        })
        .collect();
    if items.is_empty() {
        return Ok(StatusCode::NO_CONTENT.into_response());
    }
    Ok(dicom_json(StatusCode::OK, Value::Array(items)))
}
