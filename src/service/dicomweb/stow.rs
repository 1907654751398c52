//! STOW-RS (PS3.18 section 10.5): a multipart/related body of DICOM
//! instances, read part by part from the stream ([`multipart::Reader`]),
//! each part spooled to disk and stored through the archive. The response
//! is the Store Instances Response Module in DICOM JSON, with Retrieve URLs.

use std::sync::Arc;

use axum::body::Body;
use axum::extract::{Path, State};
use axum::http::{HeaderMap, HeaderValue, StatusCode};
use axum::response::Response;
use futures_util::StreamExt;
use serde_json::{Map, Value, json};
use tokio::sync::Semaphore;

use crate::service::error::{ApiResult, Problem};
use crate::service::multipart::{self, PartHeaders, Reader};
use crate::service::state::AppState;
use crate::service::storage::archive::{Archive, Checked, FileReport, FileStatus};
use crate::service::storage::arrivals::Transfer;
use crate::service::storage::upload::{self, UploadError};

use crate::service::dicomweb::{
    attr, base_url, dicom_json, instance_url, require_dicom_json, study_url,
};
use crate::service::http::studies::{log_upload, media_type, upload_failed};

/// Parts made durable concurrently with the reading of the next.
const IN_FLIGHT: usize = 16;

/// The private block that carries a refusal's reason in a Failed SOP
/// Sequence item: (0009,0010) names the creator, (0009,1001) LT the text.
const REASON_CREATOR_KEY: &str = "00090010";
const REASON_CREATOR: &str = "CTAFLOW";
const REASON_KEY: &str = "00091001";

/// The Store Instances Response Module (PS3.18 table 10.5.3-2).
fn stow_response(files: &[FileReport], base: &str) -> Value {
    let mut referenced = Vec::new();
    let mut failed = Vec::new();
    let mut studies: Vec<&str> = Vec::new();
    for f in files {
        let mut item = Map::new();
        if let Some(c) = &f.sop_class_uid {
            item.insert("00081150".into(), attr("UI", json!(c)));
        }
        if let Some(i) = &f.sop_instance_uid {
            item.insert("00081155".into(), attr("UI", json!(i)));
        }
        if f.accepted() {
            if let (Some(st), Some(se), Some(i)) =
                (&f.study_uid, &f.series_uid, &f.sop_instance_uid)
            {
                item.insert(
                    "00081190".into(),
                    attr("UR", json!(instance_url(base, st, se, i))),
                );
                if !studies.contains(&st.as_str()) {
                    studies.push(st);
                }
            }
            referenced.push(Value::Object(item));
        } else if let Some(code) = f.failure_code {
            item.insert("00081197".into(), attr("US", json!(code)));
            if let Some(reason) = &f.reason {
                item.insert(REASON_CREATOR_KEY.into(), attr("LO", json!(REASON_CREATOR)));
                item.insert(REASON_KEY.into(), attr("LT", json!(reason)));
            }
            failed.push(Value::Object(item));
        }
    }
    let mut body = Map::new();
    // The study's Retrieve URL when the instances stored belong to one study.
    if let [one] = studies.as_slice() {
        body.insert("00081190".into(), attr("UR", json!(study_url(base, one))));
    }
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

/// Checks the request's framing: multipart/related of application/dicom.
fn boundary_of(headers: &HeaderMap) -> ApiResult<String> {
    let (main, full) = media_type(headers);
    if main != "multipart/related" {
        return Err(Problem::new(
            StatusCode::UNSUPPORTED_MEDIA_TYPE,
            format!("STOW-RS takes multipart/related; type=\"application/dicom\", not '{main}'"),
        ));
    }
    if let Some(t) = multipart::content_type_param(&full, "type")
        && !t.eq_ignore_ascii_case("application/dicom")
    {
        return Err(Problem::new(
            StatusCode::UNSUPPORTED_MEDIA_TYPE,
            format!(
                "only type=\"application/dicom\" parts are accepted, not '{t}' (no metadata + bulk data)"
            ),
        ));
    }
    multipart::boundary(&full).map_err(|e| Problem::bad_request(e.to_string()))
}

async fn stow(
    State(state): State<AppState>,
    study: Option<String>,
    headers: HeaderMap,
    body: Body,
) -> ApiResult<Response> {
    require_dicom_json(&headers)?;
    let boundary = boundary_of(&headers)?;
    let limits = state.upload_limits;
    let mut reader = Reader::new(body.into_data_stream(), &boundary, limits.max_upload_bytes);
    let mut pending = Pending::new(&state.archive);
    let outcome: Result<(), UploadError> = async {
        let mut budget = limits.max_upload_bytes;
        while let Some(part) = reader.next_part().await? {
            if part.index > limits.max_stow_parts {
                return Err(UploadError::TooManyParts(limits.max_stow_parts));
            }
            if !matches!(
                part.media_type().as_deref(),
                Some("application/dicom") | Some("application/octet-stream") | None
            ) {
                pending.done(FileReport::refused(
                    None,
                    format!(
                        "part {} is {}: only application/dicom parts (or application/octet-stream or untyped parts holding a DICOM Part 10 file) are stored",
                        part.index,
                        part.media_type().unwrap_or_default()
                    ),
                    0xC000,
                ));
                continue;
            }
            let chunks = reader.part_body().map(|c| c.map_err(UploadError::from));
            let chunks = std::pin::pin!(chunks);
            let received = upload::receive_chunks(
                chunks,
                state.archive.tmp_dir(),
                &mut budget,
                limits.max_upload_bytes,
                upload::MEMORY_PART_MAX,
            )
            .await?;
            match state.archive.check(None, received, study.as_deref()).await {
                Ok(checked) => pending.commit(&state.archive, checked, part).await?,
                Err(refused) => pending.done(explain_untyped(&part, refused)),
            }
        }
        Ok(())
    }
    .await;
    // Every part read is stored (or refused) before the answer, whatever
    // stopped the reading.
    if matches!(outcome, Err(UploadError::TooManyParts(_))) {
        // The rest is dropped unread (bounded in bytes and time), so that
        // the client is still reading when the 413 comes.
        let _ = tokio::time::timeout(DRAIN_TIME, reader.drain(DRAIN_BYTES)).await;
    }
    let (files, more_refused) = pending.finish().await;
    log_upload(&files);
    if let Err(e) = outcome {
        return Err(upload_failed(&files, e));
    }
    if files.is_empty() && more_refused == 0 {
        return Err(Problem::bad_request(
            "the multipart/related body holds no parts (only a closing boundary)",
        ));
    }
    let accepted = files.iter().filter(|f| f.accepted()).count();
    let status = if accepted == files.len() && more_refused == 0 {
        StatusCode::OK
    } else if accepted > 0 {
        StatusCode::ACCEPTED
    } else {
        StatusCode::CONFLICT
    };
    log_refusals(&files, more_refused);
    let mut res = dicom_json(status, &stow_response(&files, &base_url(&state, &headers)));
    res.extensions_mut()
        .insert(crate::service::http::auth::StoredPatients::of(&files));
    // PS3.18 8.4.4: a Warning header for responses with failures.
    if let Some(first) = files
        .iter()
        .find(|f| !f.accepted())
        .and_then(|f| f.reason.as_deref())
    {
        let mut text: String = first
            .chars()
            .filter(|c| c.is_ascii() && !c.is_ascii_control() && *c != '"' && *c != '\\')
            .take(200)
            .collect();
        if more_refused > 0 {
            text.push_str(&format!("; {more_refused} more parts refused, not listed"));
        }
        if let Ok(v) = HeaderValue::from_str(&format!("299 ctaflow \"{text}\"")) {
            res.headers_mut().insert("warning", v);
        }
    }
    Ok(res)
}

/// What is read and dropped of a body refused for its parts' number.
const DRAIN_BYTES: u64 = 64 << 20;
const DRAIN_TIME: std::time::Duration = std::time::Duration::from_secs(10);

/// Refusals kept with their reasons; beyond these, only counted.
const KEPT_REFUSALS: usize = 100;
/// Refusals whose reasons are logged; then one line counts them all.
const LOGGED_REFUSALS: usize = 3;

/// The first few refusals' reasons and one line with their number.
fn log_refusals(files: &[FileReport], more: usize) {
    let refused: Vec<&FileReport> = files
        .iter()
        .filter(|f| f.status == FileStatus::Refused)
        .collect();
    for f in refused.iter().take(LOGGED_REFUSALS) {
        tracing::info!(
            reason = f.reason.as_deref().unwrap_or(""),
            "instance refused"
        );
    }
    if refused.len() + more > LOGGED_REFUSALS {
        tracing::info!(
            refused = refused.len() + more,
            logged = LOGGED_REFUSALS,
            "instances refused in one request"
        );
    }
}

/// The parts of one request, in order: their reports, or the tasks that
/// make them durable while the next parts arrive (the sync of one file to
/// disk overlaps the reading of the others). A part whose SOP Instance UID
/// an earlier part of the request has is committed after the earlier ones,
/// so that, as one at a time, the first in the request wins.
struct Pending {
    parts: Vec<Part>,
    uids: std::collections::HashSet<String>,
    in_flight: Arc<Semaphore>,
    /// The request's studies are arriving until every part is settled.
    transfer: Arc<Transfer>,
    /// Refusals beyond [`KEPT_REFUSALS`]: a body of many empty parts
    /// costs a counter, not a report each.
    refusals: usize,
    more_refused: usize,
}

enum Part {
    Done(FileReport),
    Committing(tokio::task::JoinHandle<FileReport>),
}

impl Pending {
    fn new(archive: &Archive) -> Self {
        Self {
            parts: Vec::new(),
            uids: Default::default(),
            in_flight: Arc::new(Semaphore::new(IN_FLIGHT)),
            transfer: Arc::new(archive.transfer()),
            refusals: 0,
            more_refused: 0,
        }
    }

    fn done(&mut self, report: FileReport) {
        if report.status == FileStatus::Refused {
            self.refusals += 1;
            if self.refusals > KEPT_REFUSALS {
                self.more_refused += 1;
                return;
            }
        }
        self.parts.push(Part::Done(report));
    }

    async fn commit(
        &mut self,
        archive: &Archive,
        checked: Checked,
        part: PartHeaders,
    ) -> Result<(), UploadError> {
        if !self.uids.insert(checked.sop_instance_uid().to_owned()) {
            self.settle().await;
        }
        let permit = self
            .in_flight
            .clone()
            .acquire_owned()
            .await
            .map_err(|_| UploadError::Body("the upload was stopped".into()))?;
        let archive = archive.clone();
        let transfer = self.transfer.clone();
        self.parts.push(Part::Committing(tokio::spawn(async move {
            let report = archive.commit(checked, &transfer).await;
            drop(permit);
            explain_untyped(&part, report)
        })));
        Ok(())
    }

    /// Waits for every commit so far.
    async fn settle(&mut self) {
        for p in &mut self.parts {
            if let Part::Committing(task) = p {
                *p = Part::Done(task.await.unwrap_or_else(|_| lost()));
            }
        }
    }

    /// Every part's report, and the number of refusals not kept.
    async fn finish(mut self) -> (Vec<FileReport>, usize) {
        self.settle().await;
        let reports = self
            .parts
            .into_iter()
            .map(|p| match p {
                Part::Done(r) => r,
                Part::Committing(_) => lost(),
            })
            .collect();
        (reports, self.more_refused)
    }
}

fn lost() -> FileReport {
    FileReport::refused(None, "the server could not store the instance", 0xA700)
}

/// A part without the application/dicom type that turned out not to be
/// DICOM says so.
fn explain_untyped(part: &PartHeaders, mut report: FileReport) -> FileReport {
    let declared = match part.media_type() {
        Some(m) if m == "application/dicom" => return report,
        Some(m) => format!("declared {m}"),
        None => "without a Content-Type".to_owned(),
    };
    if report.status == FileStatus::Refused
        && let Some(r) = &report.reason
        && r.starts_with("not a DICOM file")
    {
        report.reason = Some(format!("part {} ({declared}) is {r}", part.index));
    }
    report
}
