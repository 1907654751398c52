//! /v1/studies: upload a study (zip or multipart/form-data), list, summarise
//! and delete studies. Summaries are patient-free.

use axum::Json;
use axum::body::Body;
use axum::extract::rejection::QueryRejection;
use axum::extract::{Path, Query, State};
use axum::http::{HeaderMap, StatusCode, header};
use axum::response::{IntoResponse, Response};
use serde::{Deserialize, Serialize};

use crate::imaging::StudyLayout;
use crate::imaging::layout::{LayoutProblem, PhaseSource, UnusedInstance};
use axum::body::Bytes;
use axum::extract::rejection::BytesRejection;

use crate::engine::InputError;
use crate::pipeline::StudyRequest;
use crate::service::archive::{Archive, FileReport, FileStatus, StudyRow};
use crate::service::arrivals::Transfer;
use crate::service::error::{ApiResult, Problem};
use crate::service::routes::analyses::{Queued, queue};
use crate::service::routes::analyses::{body_bytes, parse_json};
use crate::service::state::AppState;
use crate::service::study_job::{KIND_STUDY, StudyInput};
use crate::service::upload::{self, UploadError, UploadLimits};
use crate::service::views::rfc3339;

impl From<UploadError> for Problem {
    fn from(e: UploadError) -> Self {
        match e {
            UploadError::TooLarge(_) => Problem::new(StatusCode::PAYLOAD_TOO_LARGE, e.to_string()),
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

#[derive(Debug, Serialize)]
pub struct PhaseView {
    pub percent: f64,
    pub slices: usize,
}

/// A stored study as listed: counts, no patient data.
#[derive(Debug, Serialize)]
pub struct StudyRecord {
    pub study_uid: String,
    pub created_at: String,
    pub updated_at: String,
    pub instances: i64,
    pub series: i64,
    pub size_bytes: i64,
    pub modalities: Vec<String>,
    /// What a person recognises the study by: its Study Description and
    /// Study Date (YYYY-MM-DD), when the instances give them.
    pub description: Option<String>,
    pub study_date: Option<String>,
    pub links: StudyLinks,
}

impl StudyRecord {
    pub fn from_row(row: &StudyRow) -> Self {
        Self {
            study_uid: row.study_uid.clone(),
            created_at: rfc3339(row.created_ms),
            updated_at: rfc3339(row.updated_ms),
            instances: row.instances,
            series: row.series,
            size_bytes: row.size_bytes,
            modalities: row
                .modalities
                .as_deref()
                .map(|m| m.split(',').map(str::to_owned).collect())
                .unwrap_or_default(),
            description: row
                .description
                .as_deref()
                .map(str::trim)
                .filter(|d| !d.is_empty())
                .map(str::to_owned),
            study_date: row.study_date.as_deref().and_then(iso_date),
            links: StudyLinks {
                self_: format!("/v1/studies/{}", row.study_uid),
            },
        }
    }
}

/// A DICOM date (YYYYMMDD) as YYYY-MM-DD; None unless it is one.
fn iso_date(da: &str) -> Option<String> {
    let d = da.trim();
    (d.len() == 8 && d.bytes().all(|b| b.is_ascii_digit()))
        .then(|| format!("{}-{}-{}", &d[..4], &d[4..6], &d[6..]))
}

/// What `GET /v1/studies/{study_uid}` serves: no patient data.
#[derive(Debug, Serialize)]
pub struct StudyView {
    #[serde(flatten)]
    pub record: StudyRecord,
    /// True when the study forms a regular phase x slice grid, the counts
    /// its files declare are met and no transfer is still bringing it.
    pub complete: bool,
    pub completeness: Completeness,
    /// An upload, STOW-RS request or DIMSE association under way on this
    /// server is still bringing instances of the study.
    pub arriving: bool,
    pub phase_source: Option<PhaseSource>,
    pub phases: Vec<PhaseView>,
    pub slices_per_phase: usize,
    pub rows: Option<u32>,
    pub columns: Option<u32>,
    pub pixel_spacing_mm: Option<[f64; 2]>,
    /// Image Orientation (Patient): a row's direction, then a column's.
    pub orientation: Option<[f64; 6]>,
    /// Image Position (Patient) of each slice of the first phase, mm, in
    /// the order `slice.png` numbers them: with the orientation and the
    /// spacing, a pixel's patient coordinates (to place a seed).
    pub slice_positions_mm: Vec<[f64; 3]>,
    pub slice_spacing_mm: Option<f64>,
    /// First and last slice position along the slice normal, mm.
    pub z_range_mm: Option<[f64; 2]>,
    pub heart_rate_bpm: Option<f64>,
    pub heart_rate_source: Option<&'static str>,
    pub problems: Vec<LayoutProblem>,
    /// Instances stored but not part of the volume (reports, scouts, colour images).
    pub unused_instances: Vec<UnusedInstance>,
}

/// Whether every instance the files announce has arrived.
#[derive(Debug, Clone, Serialize, PartialEq)]
pub struct Completeness {
    /// `complete`: the declared counts are met; `incomplete`: not (yet);
    /// `undeclared`: the files declare no count, so only the phase x slice
    /// grid and the quiet period before an automatic analysis tell.
    pub state: CompletenessState,
    /// Declared phases x the most slices any phase has.
    pub expected_instances: Option<usize>,
    /// Instances of the volume (phases x slices) received.
    pub received: usize,
    /// The attribute that declared the number of phases.
    pub source: Option<CountSource>,
}

#[derive(Debug, Clone, Copy, Serialize, PartialEq, Eq)]
#[serde(rename_all = "snake_case")]
pub enum CompletenessState {
    Complete,
    Incomplete,
    Undeclared,
}

#[derive(Debug, Clone, Copy, Serialize, PartialEq, Eq)]
#[serde(rename_all = "snake_case")]
pub enum CountSource {
    /// Number of Temporal Positions (0020,0105).
    NumberOfTemporalPositions,
    /// Cardiac Number of Images (0018,1090).
    CardiacNumberOfImages,
}

impl Completeness {
    /// From the layout and the largest counts the study's files declare.
    pub fn judge(layout: &StudyLayout, declared: DeclaredCounts) -> Self {
        let received: usize = layout.phases.iter().map(|p| p.slices.len()).sum();
        let slices = layout
            .phases
            .iter()
            .map(|p| p.slices.len())
            .max()
            .unwrap_or(0);
        let (phases, source) = match declared {
            DeclaredCounts {
                temporal_positions: Some(n),
                ..
            } if n > 0 => (
                Some(n as usize),
                Some(CountSource::NumberOfTemporalPositions),
            ),
            DeclaredCounts {
                cardiac_images: Some(n),
                ..
            } if n > 0 => (Some(n as usize), Some(CountSource::CardiacNumberOfImages)),
            _ => (None, None),
        };
        let expected = phases.map(|p| p * slices);
        let state = match (phases, expected) {
            (Some(p), Some(e)) if layout.phases.len() >= p && received >= e => {
                CompletenessState::Complete
            }
            (Some(_), _) => CompletenessState::Incomplete,
            _ => CompletenessState::Undeclared,
        };
        Self {
            state,
            expected_instances: expected,
            received,
            source,
        }
    }

    /// Why a study is not complete by its declared counts, if it is not.
    pub fn shortfall(&self, phases: usize) -> Option<String> {
        if self.state != CompletenessState::Incomplete {
            return None;
        }
        let what = match self.source {
            Some(CountSource::CardiacNumberOfImages) => "Cardiac Number of Images (0018,1090)",
            _ => "Number of Temporal Positions (0020,0105)",
        };
        Some(format!(
            "{} of {} instances received ({phases} phases present; the files declare {what})",
            self.received,
            self.expected_instances.unwrap_or(0)
        ))
    }
}

#[derive(Debug, Clone, Copy, Default, PartialEq, Eq, sqlx::FromRow)]
pub struct DeclaredCounts {
    pub temporal_positions: Option<i64>,
    pub cardiac_images: Option<i64>,
}

#[derive(Debug, Serialize)]
pub struct StudyLinks {
    #[serde(rename = "self")]
    pub self_: String,
}

pub fn study_view(
    row: &StudyRow,
    layout: &StudyLayout,
    declared: DeclaredCounts,
    arriving: bool,
) -> StudyView {
    let g = layout.geometry.as_ref();
    let completeness = Completeness::judge(layout, declared);
    StudyView {
        record: StudyRecord::from_row(row),
        complete: layout.is_complete()
            && completeness.state != CompletenessState::Incomplete
            && !arriving,
        completeness,
        arriving,
        phase_source: layout.phase_source,
        phases: layout
            .phases
            .iter()
            .map(|p| PhaseView {
                percent: p.percent,
                slices: p.slices.len(),
            })
            .collect(),
        slices_per_phase: layout.slices_per_phase(),
        rows: g.map(|g| g.rows),
        columns: g.map(|g| g.columns),
        pixel_spacing_mm: g.map(|g| g.pixel_spacing_mm),
        orientation: g.map(|g| g.orientation),
        slice_positions_mm: layout
            .phases
            .first()
            .map(|p| p.slices.iter().map(|s| s.position_mm).collect())
            .unwrap_or_default(),
        slice_spacing_mm: g.and_then(|g| g.slice_spacing_mm),
        z_range_mm: g
            .and_then(|g| Some([*g.slice_offsets_mm.first()?, *g.slice_offsets_mm.last()?])),
        heart_rate_bpm: layout.heart_rate_bpm,
        heart_rate_source: layout.heart_rate_source,
        problems: layout.problems.clone(),
        unused_instances: layout.unused.clone(),
    }
}

/// The summary of one stored study, or None when it has no instances.
pub async fn summarise(archive: &Archive, study_uid: &str) -> ApiResult<Option<StudyView>> {
    let Some(row) = archive.study(study_uid).await? else {
        return Ok(None);
    };
    let metas: Vec<_> = archive
        .study_instances(study_uid)
        .await?
        .into_iter()
        .map(|(m, _)| m)
        .collect();
    let declared = archive.declared_counts(study_uid).await?;
    let layout = tokio::task::spawn_blocking(move || StudyLayout::from_instances(&metas))
        .await
        .map_err(|_| Problem::internal())?;
    let arriving = archive.arriving_anywhere(study_uid).await?;
    Ok(Some(study_view(&row, &layout, declared, arriving)))
}

#[derive(Debug, Serialize)]
pub struct UploadView {
    pub stored: usize,
    pub duplicates: usize,
    pub conflicts: usize,
    pub refused: usize,
    pub skipped: usize,
    /// The studies the accepted instances belong to.
    pub studies: Vec<StudyView>,
    pub files: Vec<FileReport>,
}

pub async fn upload_view(archive: &Archive, files: Vec<FileReport>) -> ApiResult<UploadView> {
    let count = |s: FileStatus| files.iter().filter(|f| f.status == s).count();
    let mut uids: Vec<&str> = files
        .iter()
        .filter(|f| f.accepted())
        .filter_map(|f| f.study_uid.as_deref())
        .collect();
    uids.sort_unstable();
    uids.dedup();
    let mut studies = Vec::new();
    for uid in uids {
        if let Some(v) = summarise(archive, uid).await? {
            studies.push(v);
        }
    }
    Ok(UploadView {
        stored: count(FileStatus::Stored) + count(FileStatus::Replaced),
        duplicates: count(FileStatus::Duplicate),
        conflicts: count(FileStatus::Conflict),
        refused: count(FileStatus::Refused),
        skipped: count(FileStatus::Skipped),
        studies,
        files,
    })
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
    let view = upload_view(archive, files).await?;
    let status = if view.stored + view.duplicates > 0 {
        StatusCode::OK
    } else {
        StatusCode::UNPROCESSABLE_ENTITY
    };
    Ok((status, Json(view)).into_response())
}

/// The whole request body into one temporary file.
async fn spool_body(
    body: Body,
    archive: &Archive,
    budget: &mut u64,
    limits: &UploadLimits,
) -> Result<crate::service::archive::Spooled, UploadError> {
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
    super::analyses::slice_png(&state, &uid, q.phase.unwrap_or(0), q.slice, Vec::new()).await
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
