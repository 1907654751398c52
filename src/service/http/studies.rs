//! /v1/studies: upload a study (zip or multipart/form-data), list, summarise
//! and delete studies. Summaries are patient-free.

use axum::Json;
use axum::body::Body;
use axum::extract::rejection::QueryRejection;
use axum::extract::{Path, Query, State};
use axum::http::{HeaderMap, StatusCode, header};
use axum::response::{IntoResponse, Response};
use serde::{Deserialize, Serialize};

use axum::body::Bytes;
use axum::extract::rejection::BytesRejection;

use crate::engine::InputError;
use crate::pipeline::StudyRequest;
use crate::service::error::{ApiResult, Problem};
use crate::service::http::analyses::{body_bytes, parse_json};
use crate::service::jobs::admission::queue_study;
use crate::service::state::AppState;
use crate::service::storage::archive::{Archive, FileReport, FileStatus, StudyRow};
use crate::service::storage::arrivals::Transfer;
use crate::service::storage::summary::{StudyRecord, StudyView, summarise, upload_view};
use crate::service::storage::upload::{self, UploadError, UploadLimits};

impl From<UploadError> for Problem {
    fn from(e: UploadError) -> Self {
        match e {
            UploadError::TooLarge(_) | UploadError::TooManyParts(_) => {
                Problem::new(StatusCode::PAYLOAD_TOO_LARGE, e.to_string())
            }
            UploadError::Body(_) | UploadError::Malformed(_) => Problem::bad_request(e.to_string()),
            UploadError::Invalid(_) => {
                Problem::new(StatusCode::UNPROCESSABLE_ENTITY, e.to_string())
            }
            UploadError::Io(ref io) => {
                tracing::error!(error = %io, "cannot spool an upload");
                Problem::new(
                    StatusCode::INSUFFICIENT_STORAGE,
                    "the server cannot write the upload to disk",
                )
            }
        }
    }
}

pub fn media_type(headers: &HeaderMap) -> (String, String) {
    let full = headers
        .get(header::CONTENT_TYPE)
        .and_then(|v| v.to_str().ok())
        .unwrap_or("")
        .to_owned();
    let main = full
        .split(';')
        .next()
        .unwrap_or("")
        .trim()
        .to_ascii_lowercase();
    (main, full)
}

/// `POST /v1/studies`: a zip, or multipart/form-data with DICOM files and/or zips.
pub async fn create(
    State(state): State<AppState>,
    headers: HeaderMap,
    body: Body,
) -> ApiResult<Response> {
    let limits = state.upload_limits;
    let archive = &state.archive;
    let (main, full) = media_type(&headers);
    let mut budget = limits.max_upload_bytes;
    let mut files = Vec::new();
    let transfer = archive.transfer();
    let outcome: Result<(), UploadError> = match main.as_str() {
        "application/zip" | "application/x-zip-compressed" => {
            async {
                let zip = spool_body(body, archive, &mut budget, &limits).await?;
                upload::ingest_zip(archive, zip, &limits, &transfer, &mut files).await
            }
            .await
        }
        "multipart/form-data" => {
            let boundary = crate::service::multipart::boundary(&full)
                .map_err(|e| Problem::bad_request(e.to_string()))?;
            form_data(&state, body, boundary, &mut budget, &transfer, &mut files).await
        }
        "application/dicom" => {
            async {
                let one = spool_body(body, archive, &mut budget, &limits).await?;
                files.push(archive.ingest(None, one, None, &transfer).await);
                Ok(())
            }
            .await
        }
        other => {
            return Err(Problem::new(
                StatusCode::UNSUPPORTED_MEDIA_TYPE,
                format!(
                    "content type '{other}' is not accepted: send application/zip, multipart/form-data or application/dicom (DICOMweb STOW-RS is at /dicomweb/studies)"
                ),
            ));
        }
    };
    // The upload has ended: its studies are judged without it.
    drop(transfer);
    log_upload(&files);
    if let Err(e) = outcome {
        return Err(upload_failed(&files, e));
    }
    if files.is_empty() {
        return Err(Problem::bad_request("the upload holds no files").with_field("body"));
    }
    let patients = crate::service::http::auth::StoredPatients::of(&files);
    let view = upload_view(archive, files).await?;
    let status = if view.stored + view.duplicates > 0 {
        StatusCode::OK
    } else {
        StatusCode::UNPROCESSABLE_ENTITY
    };
    let mut res = (status, Json(view)).into_response();
    res.extensions_mut().insert(patients);
    Ok(res)
}

/// The whole request body into one temporary file.
async fn spool_body(
    body: Body,
    archive: &Archive,
    budget: &mut u64,
    limits: &UploadLimits,
) -> Result<crate::service::storage::spool::Spooled, UploadError> {
    upload::spool(
        body.into_data_stream(),
        archive.tmp_dir(),
        budget,
        limits.max_upload_bytes,
    )
    .await
}

async fn form_data(
    state: &AppState,
    body: Body,
    boundary: String,
    budget: &mut u64,
    transfer: &Transfer,
    files: &mut Vec<FileReport>,
) -> Result<(), UploadError> {
    let limits = state.upload_limits;
    let archive = &state.archive;
    let mut mp = multer::Multipart::new(upload::Paced::new(body.into_data_stream()), boundary);
    loop {
        let field = match mp.next_field().await {
            Ok(Some(f)) => f,
            Ok(None) => return Ok(()),
            Err(e) => return Err(UploadError::Body(format!("malformed multipart body: {e}"))),
        };
        let name = field
            .file_name()
            .or(field.name())
            .map(|n| n.chars().take(256).collect::<String>());
        let is_zip = field
            .content_type()
            .is_some_and(|m| m.essence_str() == "application/zip")
            || name
                .as_deref()
                .is_some_and(|n| n.to_ascii_lowercase().ends_with(".zip"));
        let is_dicom = field
            .content_type()
            .is_some_and(|m| m.essence_str() == "application/dicom");
        if field.file_name().is_none() && !is_zip && !is_dicom {
            // A plain form field, not a file.
            files.push(FileReport::skipped(name, "a form field without a file"));
            continue;
        }
        let spooled =
            upload::spool(field, archive.tmp_dir(), budget, limits.max_upload_bytes).await?;
        if is_zip {
            upload::ingest_zip(archive, spooled, &limits, transfer, files).await?;
        } else {
            files.push(archive.ingest(name, spooled, None, transfer).await);
        }
    }
}

/// An upload that stopped part way: the problem, saying what was kept.
pub fn upload_failed(files: &[FileReport], e: UploadError) -> Problem {
    const NAMED: usize = 50;
    let kept: Vec<&str> = files
        .iter()
        .filter(|f| f.accepted())
        .filter_map(|f| f.sop_instance_uid.as_deref())
        .collect();
    let mut p = Problem::from(e);
    if !kept.is_empty() {
        let more = kept.len().saturating_sub(NAMED);
        p.detail = format!(
            "{}; the {} instances read before this were stored (SOP Instance UIDs {}{})",
            p.detail,
            kept.len(),
            kept[..kept.len().min(NAMED)].join(", "),
            if more > 0 {
                format!(" and {more} more")
            } else {
                String::new()
            }
        );
    }
    p
}

/// One log line per upload: counts only, no names, no patient data.
pub fn log_upload(files: &[FileReport]) {
    let count = |s: FileStatus| files.iter().filter(|f| f.status == s).count();
    tracing::info!(
        stored = count(FileStatus::Stored),
        duplicates = count(FileStatus::Duplicate),
        conflicts = count(FileStatus::Conflict),
        refused = count(FileStatus::Refused),
        skipped = count(FileStatus::Skipped),
        "instances received"
    );
}

#[derive(Debug, Deserialize)]
pub struct ListQuery {
    pub limit: Option<i64>,
    pub cursor: Option<String>,
}

#[derive(Debug, Serialize)]
pub struct StudyList {
    pub items: Vec<StudyRecord>,
    pub next_cursor: Option<String>,
}

pub async fn list(
    State(state): State<AppState>,
    query: Result<Query<ListQuery>, QueryRejection>,
) -> ApiResult<Json<StudyList>> {
    let Query(q) = query.map_err(|e| Problem::bad_request(e.body_text()))?;
    let limit = q.limit.unwrap_or(50);
    if !(1..=500).contains(&limit) {
        return Err(Problem::bad_request("limit must be between 1 and 500").with_field("limit"));
    }
    let before = match q.cursor.as_deref() {
        None => None,
        Some(c) => {
            let bad =
                || Problem::bad_request("cursor is not one this server gave").with_field("cursor");
            let (ms, uid) = c.split_once('_').ok_or_else(bad)?;
            Some((ms.parse::<i64>().map_err(|_| bad())?, uid.to_owned()))
        }
    };
    let rows = state.archive.studies(limit + 1, before).await?;
    let more = rows.len() as i64 > limit;
    let rows: Vec<StudyRow> = rows.into_iter().take(limit as usize).collect();
    let next_cursor = more
        .then(|| {
            rows.last()
                .map(|r| format!("{}_{}", r.updated_ms, r.study_uid))
        })
        .flatten();
    let items = rows.iter().map(StudyRecord::from_row).collect();
    Ok(Json(StudyList { items, next_cursor }))
}

pub async fn get(
    State(state): State<AppState>,
    Path(uid): Path<String>,
) -> ApiResult<Json<StudyView>> {
    summarise(&state.archive, &uid)
        .await?
        .map(Json)
        .ok_or_else(|| Problem::not_found(format!("no study with UID '{uid}'")))
}

pub async fn delete(
    State(state): State<AppState>,
    Path(uid): Path<String>,
) -> ApiResult<StatusCode> {
    let n = state.archive.delete_study(&uid).await?;
    if n == 0 {
        return Err(Problem::not_found(format!("no study with UID '{uid}'")));
    }
    tracing::info!(instances = n, "study deleted");
    Ok(StatusCode::NO_CONTENT)
}

#[derive(Debug, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct StudySliceQuery {
    /// Index of the phase (default 0).
    pub phase: Option<usize>,
    /// Index of the slice in the phase (default: the middle one).
    pub slice: Option<usize>,
}

/// `GET /v1/studies/{study_uid}/slice.png`: one slice of a complete study,
/// to review it and place a seed before an analysis.
pub async fn slice(
    State(state): State<AppState>,
    Path(uid): Path<String>,
    query: Result<Query<StudySliceQuery>, QueryRejection>,
) -> ApiResult<Response> {
    let Query(q) = query.map_err(|e| Problem::bad_request(e.body_text()))?;
    if state.archive.study(&uid).await?.is_none() {
        return Err(Problem::not_found(format!("no study with UID '{uid}'")));
    }
    crate::service::http::analyses::slice_png(
        &state,
        &uid,
        q.phase.unwrap_or(0),
        q.slice,
        Vec::new(),
    )
    .await
}

#[derive(Debug, Default, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct AnalyzeQuery {
    /// Queue a new analysis even when the same one is queued or running.
    #[serde(default)]
    pub allow_duplicate: bool,
}

/// `POST /v1/studies/{study_uid}/analyses`: segment the study and analyse
/// the flow, on the job queue.
pub async fn analyze(
    State(state): State<AppState>,
    Path(uid): Path<String>,
    query: Result<Query<AnalyzeQuery>, QueryRejection>,
    headers: HeaderMap,
    body: Result<Bytes, BytesRejection>,
) -> ApiResult<Response> {
    let Query(query) = query.map_err(|e| Problem::bad_request(e.body_text()))?;
    let bytes = body_bytes(body, state.max_body_bytes)?;
    let request: StudyRequest = if bytes.iter().all(u8::is_ascii_whitespace) {
        StudyRequest::default()
    } else {
        let (main, _) = media_type(&headers);
        if !(main.is_empty() || main == "application/json") {
            return Err(Problem::new(
                StatusCode::UNSUPPORTED_MEDIA_TYPE,
                format!("content type '{main}' is not accepted: send application/json"),
            ));
        }
        parse_json(&bytes)?
    };
    request
        .validate()
        .map_err(|e: InputError| Problem::invalid(&e))?;
    Ok(queue_study(&state, &uid, request, query.allow_duplicate)
        .await?
        .into_response())
}
