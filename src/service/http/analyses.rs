//! /v1/analyses: queue an area-table analysis, read it, list, cancel, CSV.

use std::sync::Arc;

use axum::Json;
use axum::body::Bytes;
use axum::extract::rejection::{BytesRejection, QueryRejection};
use axum::extract::{Path, Query, State};
use axum::http::{HeaderMap, HeaderValue, StatusCode, header};
use axum::response::{IntoResponse, Response};
use serde::{Deserialize, Serialize};

use crate::engine::{AnalysisOptions, AreaTable, InputError, Reconstruction};
use crate::report::csv::curves_csv;
use crate::service::error::{ApiResult, MAX_DETAIL_CHARS, MAX_FIELD_CHARS, Problem, clip};
use crate::service::http::result_cache::{Cached, preferred};
use crate::service::http::views::AnalysisView;
use crate::service::jobs::admission::{Queued, queue};
use crate::service::jobs::{AreaTableInput, KIND_AREA_TABLE};
use crate::service::state::AppState;
use crate::service::storage::store::{AnalysisRow, CancelOutcome, DeleteOutcome, JobStatus};

/// The body as bytes, with the body-limit rejection as a 413 problem.
pub fn body_bytes(body: Result<Bytes, BytesRejection>, limit: usize) -> ApiResult<Bytes> {
    body.map_err(|e| {
        if e.status() == StatusCode::PAYLOAD_TOO_LARGE {
            Problem::new(
                StatusCode::PAYLOAD_TOO_LARGE,
                format!("the request body exceeds the limit of {limit} bytes"),
            )
        } else {
            Problem::bad_request(format!("cannot read the request body: {e}"))
        }
    })
}

/// Parses JSON, telling malformed JSON (400) from a well-formed document of
/// the wrong shape (422, with the path of the value at fault).
pub fn parse_json<T: serde::de::DeserializeOwned>(bytes: &[u8]) -> ApiResult<T> {
    let de = &mut serde_json::Deserializer::from_slice(bytes);
    serde_path_to_error::deserialize(de).map_err(|e| {
        // Both may quote a key or value of the client's, of any length.
        let path = clip(&e.path().to_string(), MAX_FIELD_CHARS).into_owned();
        let inner = e.into_inner();
        match inner.classify() {
            serde_json::error::Category::Data => {
                let message = clip(&inner.to_string(), MAX_DETAIL_CHARS / 2).into_owned();
                let p = Problem::new(
                    StatusCode::UNPROCESSABLE_ENTITY,
                    format!("{path}: {message}"),
                );
                if path == "." { p } else { p.with_field(path) }
            }
            _ => Problem::bad_request(format!("malformed JSON: {inner}")),
        }
    })
}

fn prefix_table_field(e: InputError) -> Problem {
    let field = if e.field.starts_with("options") {
        e.field
    } else {
        format!("areas.{}", e.field)
    };
    Problem::invalid(&InputError::new(field, e.message))
}

#[derive(Debug, Default, Deserialize)]
pub struct CreateQuery {
    /// Required with a CSV body.
    pub heart_rate_bpm: Option<f64>,
    /// Analysis options as JSON, with a CSV body.
    pub options: Option<String>,
    /// Queue a new analysis even when the same one is queued or running.
    #[serde(default)]
    pub allow_duplicate: bool,
}

fn content_type(headers: &HeaderMap) -> String {
    headers
        .get(header::CONTENT_TYPE)
        .and_then(|v| v.to_str().ok())
        .map(|v| {
            v.split(';')
                .next()
                .unwrap_or("")
                .trim()
                .to_ascii_lowercase()
        })
        .unwrap_or_default()
}

/// Query options beside a JSON body: merged under the body's own (a field
/// in both takes the body's value), so that none is silently dropped.
fn with_query_options(bytes: &[u8], query: &str) -> ApiResult<AreaTableInput> {
    let in_query = |p: Problem| {
        let mut p = p;
        p.field = Some(
            p.field
                .map_or("options".to_owned(), |f| format!("options.{f}")),
        );
        p
    };
    let serde_json::Value::Object(mut merged) =
        parse_json::<serde_json::Value>(query.as_bytes()).map_err(in_query)?
    else {
        return Err(
            Problem::bad_request("the query parameter 'options' must be a JSON object")
                .with_field("options"),
        );
    };
    let mut body = parse_json::<serde_json::Value>(bytes)?;
    match body.get("options") {
        Some(serde_json::Value::Object(own)) => merged.extend(own.clone()),
        // Not an object: left as it is, for the parser to name the fault.
        Some(_) => return parse_json::<AreaTableInput>(bytes),
        None => {}
    }
    if let serde_json::Value::Object(map) = &mut body {
        map.insert("options".to_owned(), serde_json::Value::Object(merged));
    }
    let text = serde_json::to_vec(&body).map_err(|_| Problem::internal())?;
    parse_json::<AreaTableInput>(&text)
}

/// The request, validated by the engine's own rules and its work budget
/// before it is queued. `ct` is the media type, lower-cased, without
/// parameters.
pub fn accept_input(
    ct: &str,
    query: CreateQuery,
    bytes: &[u8],
    budget_seconds: f64,
) -> ApiResult<AreaTableInput> {
    let input = parse_input(ct, query, bytes)?;
    crate::engine::budget::check(&input.areas, &input.options, budget_seconds)
        .map_err(prefix_table_field)?;
    Ok(input)
}

fn parse_input(ct: &str, query: CreateQuery, bytes: &[u8]) -> ApiResult<AreaTableInput> {
    if let Some(hr) = query.heart_rate_bpm
        && !(20.0..=250.0).contains(&hr)
    {
        return Err(Problem::bad_request(format!(
            "heart_rate_bpm: {} bpm is outside the physiological range 20-250",
            crate::engine::error::num(hr)
        ))
        .with_field("heart_rate_bpm"));
    }
    let input = match ct {
        "application/json" | "" => match query.options {
            None => parse_json::<AreaTableInput>(bytes)?,
            Some(q) => with_query_options(bytes, &q)?,
        },
        "text/csv" => {
            let hr = query.heart_rate_bpm.ok_or_else(|| {
                Problem::new(
                    StatusCode::UNPROCESSABLE_ENTITY,
                    "a CSV area table needs the heart rate: add ?heart_rate_bpm=",
                )
                .with_field("heart_rate_bpm")
            })?;
            let text = std::str::from_utf8(bytes)
                .map_err(|_| Problem::bad_request("the CSV body is not UTF-8"))?;
            let areas = AreaTable::from_csv(text, hr).map_err(prefix_table_field)?;
            let options = match query.options {
                Some(o) => parse_json::<AnalysisOptions>(o.as_bytes()).map_err(|mut p| {
                    p.field = Some(
                        p.field
                            .map_or("options".to_owned(), |f| format!("options.{f}")),
                    );
                    p
                })?,
                None => AnalysisOptions::default(),
            };
            AreaTableInput { areas, options }
        }
        other => {
            return Err(Problem::new(
                StatusCode::UNSUPPORTED_MEDIA_TYPE,
                format!(
                    "content type '{other}' is not accepted: send application/json or text/csv"
                ),
            ));
        }
    };
    crate::engine::validate(&input.areas, &input.options).map_err(prefix_table_field)?;
    Ok(input)
}

pub async fn create(
    State(state): State<AppState>,
    headers: HeaderMap,
    query: Result<Query<CreateQuery>, QueryRejection>,
    body: Result<Bytes, BytesRejection>,
) -> ApiResult<Response> {
    let Query(query) = query.map_err(|e| Problem::bad_request(e.body_text()))?;
    let allow_duplicate = query.allow_duplicate;
    let bytes = body_bytes(body, state.max_body_bytes)?;
    let input = accept_input(
        &content_type(&headers),
        query,
        &bytes,
        state.job_budget_seconds,
    )?;
    let stored = serde_json::to_string(&input).map_err(|_| Problem::internal())?;
    let queued = queue(&state, KIND_AREA_TABLE, &stored, allow_duplicate).await?;
    Ok(queued.into_response())
}

impl IntoResponse for Queued {
    /// 202 and the new analysis, or 200 and the one already there; its URL
    /// in Location either way.
    fn into_response(self) -> Response {
        let location = format!("/v1/analyses/{}", self.row.id);
        let status = if self.existing {
            StatusCode::OK
        } else {
            StatusCode::ACCEPTED
        };
        (
            status,
            [(header::LOCATION, location)],
            Json(AnalysisView::from_row(self.row, false)),
        )
            .into_response()
    }
}

fn etag(updated_ms: i64, status: &str) -> String {
    format!("\"{updated_ms}-{status}\"")
}

/// One analysis, with an ETag: a poller that sends If-None-Match gets 304
/// without the result being read or sent again. A finished analysis is
/// answered from the response cache, its version asked of the store at
/// most once a second (see `result_cache`).
pub async fn get(
    State(state): State<AppState>,
    Path(id): Path<String>,
    headers: HeaderMap,
) -> ApiResult<Response> {
    // Read before the store is asked, so a change meanwhile is not missed.
    let changes = state.store.changes().count();
    if let Some(cached) = state.results.current(&id, changes) {
        return Ok(send_cached(&cached, &headers).await);
    }
    let not_found = || Problem::not_found(format!("no analysis with id '{id}'"));
    let (updated, status) = state.store.version(&id).await?.ok_or_else(not_found)?;
    let tag = etag(updated, &status);
    if none_match(&headers, &tag) {
        return Ok(not_modified(tag));
    }
    if let Some(cached) = state.results.get(&id, &tag, changes) {
        return Ok(send_cached(&cached, &headers).await);
    }
    let row = state.store.get(&id).await?.ok_or_else(not_found)?;
    let deliveries = crate::service::delivery::outbox::list(&state.store, &id).await?;
    let mut view = AnalysisView::from_row(row, true);
    view.deliveries = Some(deliveries);
    let body = Bytes::from(view.to_json());
    let finished = status
        .parse::<JobStatus>()
        .is_ok_and(JobStatus::is_terminal);
    if !finished {
        return Ok(json_response(tag, body, None));
    }
    let cached = state.results.put(&id, &tag, changes, body);
    Ok(send_cached(&cached, &headers).await)
}

/// Whether If-None-Match names `tag` (or is `*`).
fn none_match(headers: &HeaderMap, tag: &str) -> bool {
    headers
        .get(header::IF_NONE_MATCH)
        .and_then(|v| v.to_str().ok())
        .is_some_and(|v| v.split(',').any(|t| t.trim() == tag || t.trim() == "*"))
}

fn not_modified(tag: String) -> Response {
    (StatusCode::NOT_MODIFIED, [(header::ETAG, tag)]).into_response()
}

/// A cached response: 304 to a matching If-None-Match, else the body,
/// compressed once per version in the coding the client prefers (the
/// compression layer leaves a response that has its Content-Encoding alone).
async fn send_cached(cached: &Arc<Cached>, headers: &HeaderMap) -> Response {
    let tag = cached.tag.clone();
    if none_match(headers, &tag) {
        return not_modified(tag);
    }
    let coding = headers
        .get(header::ACCEPT_ENCODING)
        .and_then(|v| v.to_str().ok())
        .and_then(preferred);
    if let Some(coding) = coding
        && cached.identity.len() > 1024
    {
        let body = cached.encoded(coding).await;
        if !body.is_empty() {
            return json_response(tag, body, Some(coding.as_str()));
        }
    }
    json_response(tag, cached.identity.clone(), None)
}

fn json_response(tag: String, body: Bytes, encoding: Option<&'static str>) -> Response {
    let mut res = (
        [
            (header::ETAG, tag),
            (header::CONTENT_TYPE, "application/json".to_owned()),
        ],
        body,
    )
        .into_response();
    if let Some(e) = encoding {
        let h = res.headers_mut();
        h.insert(header::CONTENT_ENCODING, HeaderValue::from_static(e));
        h.insert(header::VARY, HeaderValue::from_static("accept-encoding"));
    }
    res
}

#[derive(Debug, Deserialize)]
pub struct ListQuery {
    pub status: Option<String>,
    pub limit: Option<i64>,
    pub cursor: Option<String>,
}

#[derive(Debug, Serialize)]
pub struct ListView {
    pub items: Vec<AnalysisView>,
    /// Pass as `cursor` for the next (older) page; null on the last page.
    pub next_cursor: Option<String>,
}

pub async fn list(
    State(state): State<AppState>,
    query: Result<Query<ListQuery>, QueryRejection>,
) -> ApiResult<Json<ListView>> {
    let Query(q) = query.map_err(|e| Problem::bad_request(e.body_text()))?;
    let status = q
        .status
        .as_deref()
        .map(str::parse::<JobStatus>)
        .transpose()
        .map_err(|e| Problem::bad_request(e).with_field("status"))?;
    let limit = q.limit.unwrap_or(50);
    if !(1..=500).contains(&limit) {
        return Err(
            Problem::bad_request(format!("limit must be 1-500, got {limit}")).with_field("limit"),
        );
    }
    // A cursor is an analysis id this server gave; anything else would
    // silently page from somewhere.
    if let Some(c) = q.cursor.as_deref()
        && uuid::Uuid::try_parse(c).is_err()
    {
        return Err(Problem::bad_request("cursor is not one this server gave").with_field("cursor"));
    }
    let rows = state.store.list(status, q.cursor.as_deref(), limit).await?;
    let next_cursor = (rows.len() as i64 == limit)
        .then(|| rows.last().map(|r| r.id.clone()))
        .flatten();
    Ok(Json(ListView {
        items: rows
            .into_iter()
            .map(|r| AnalysisView::from_row(r, false))
            .collect(),
        next_cursor,
    }))
}

pub async fn cancel(State(state): State<AppState>, Path(id): Path<String>) -> ApiResult<Response> {
    let outcome = state.store.cancel(&id).await?;
    let status = match outcome {
        CancelOutcome::NotFound => {
            return Err(Problem::not_found(format!("no analysis with id '{id}'")));
        }
        CancelOutcome::AlreadyFinished(s) => {
            return Err(Problem::new(
                StatusCode::CONFLICT,
                format!(
                    "analysis '{id}' is already {}; it cannot be canceled",
                    s.as_str()
                ),
            ));
        }
        CancelOutcome::Canceled => StatusCode::OK,
        CancelOutcome::Requested => StatusCode::ACCEPTED,
    };
    tracing::info!(job = %id, ?outcome, "cancel");
    let row = state
        .store
        .get(&id)
        .await?
        .ok_or_else(|| Problem::not_found(format!("no analysis with id '{id}'")))?;
    Ok((status, Json(AnalysisView::from_row(row, false))).into_response())
}

/// `DELETE /v1/analyses/{id}`: the analysis is gone (204), unless a
/// worker runs it (409: cancel it first).
pub async fn remove(State(state): State<AppState>, Path(id): Path<String>) -> ApiResult<Response> {
    match state.store.delete(&id).await? {
        DeleteOutcome::Deleted => {
            tracing::info!(job = %id, "analysis deleted");
            Ok(StatusCode::NO_CONTENT.into_response())
        }
        DeleteOutcome::Running => Err(Problem::new(
            StatusCode::CONFLICT,
            format!(
                "analysis '{id}' is running: cancel it first (POST /v1/analyses/{id}/cancel), then delete it once it has stopped"
            ),
        )),
        DeleteOutcome::NotFound => Err(Problem::not_found(format!("no analysis with id '{id}'"))),
    }
}

async fn row_of(state: &AppState, id: &str) -> ApiResult<AnalysisRow> {
    state
        .store
        .get(id)
        .await?
        .ok_or_else(|| Problem::not_found(format!("no analysis with id '{id}'")))
}

/// A succeeded analysis' result text, or 409 saying why there is none.
fn succeeded_result(mut row: AnalysisRow, id: &str) -> ApiResult<String> {
    if row.status != JobStatus::Succeeded.as_str() {
        return Err(Problem::new(
            StatusCode::CONFLICT,
            format!(
                "analysis '{id}' is {}: results exist once it has succeeded",
                row.status
            ),
        ));
    }
    row.result.take().ok_or_else(Problem::internal)
}

/// The stored result of a succeeded analysis, or 409 saying why there is none.
pub async fn result_of(state: &AppState, id: &str) -> ApiResult<Reconstruction> {
    parse_result(&succeeded_result(row_of(state, id).await?, id)?, id)
}

fn parse_result(text: &str, id: &str) -> ApiResult<Reconstruction> {
    serde_json::from_str(text).map_err(|e| {
        tracing::error!(job = %id, error = %e, "stored result unreadable");
        Problem::internal()
    })
}

pub async fn curves(State(state): State<AppState>, Path(id): Path<String>) -> ApiResult<Response> {
    let r = result_of(&state, &id).await?;
    let Some(text) = curves_csv(&r) else {
        return Err(Problem::new(
            StatusCode::CONFLICT,
            format!(
                "analysis '{id}' has no flow curves: {}",
                r.reason
                    .as_deref()
                    .unwrap_or("the reconstruction found no answer")
            ),
        ));
    };
    Ok((
        [
            (header::CONTENT_TYPE, "text/csv; charset=utf-8".to_owned()),
            (
                header::CONTENT_DISPOSITION,
                format!("attachment; filename=\"{id}-curves.csv\""),
            ),
        ],
        text,
    )
        .into_response())
}

/// GET /v1/analyses/{id}/plots/{name}.svg
pub async fn plot(
    State(state): State<AppState>,
    Path((id, file)): Path<(String, String)>,
) -> ApiResult<Response> {
    use crate::report::plots::{self, PlotError};
    let name = file
        .strip_suffix(".svg")
        .filter(|n| plots::PLOTS.contains(n))
        .ok_or_else(|| {
            Problem::not_found(format!(
                "no plot '{file}'; plots are {}",
                plots::PLOTS.map(|p| format!("{p}.svg")).join(", ")
            ))
        })?
        .to_owned();
    let row = row_of(&state, &id).await?;
    let study = row.kind == crate::service::jobs::study::KIND_STUDY;
    let text = succeeded_result(row, &id)?;
    let result = parse_result(&text, &id)?;
    let areas = match name.as_str() {
        // A study analysis measured its own table; it is in the result.
        "areas" if study => serde_json::from_str::<serde_json::Value>(&text)
            .ok()
            .and_then(|v| serde_json::from_value::<AreaTable>(v["areas"].clone()).ok()),
        "areas" => state
            .store
            .input(&id)
            .await?
            .and_then(|text| serde_json::from_str::<AreaTableInput>(&text).ok())
            .map(|i| i.areas),
        _ => None,
    };
    let svg = tokio::task::spawn_blocking(move || plots::render(&name, &result, areas.as_ref()))
        .await
        .map_err(|_| Problem::internal())?
        .map_err(|e| match e {
            PlotError::NoData(why) => {
                Problem::new(StatusCode::CONFLICT, format!("nothing to plot: {why}"))
            }
            PlotError::Unknown(n) => Problem::not_found(format!("no plot '{n}'")),
            PlotError::Draw(m) => {
                tracing::error!(job = %id, error = %m, "plot failed");
                Problem::internal()
            }
        })?;
    Ok(([(header::CONTENT_TYPE, "image/svg+xml")], svg).into_response())
}

/// A succeeded study analysis' result document and its input; 404 for an
/// area-table analysis, which has no images.
async fn study_result(
    state: &AppState,
    id: &str,
) -> ApiResult<(serde_json::Value, crate::service::jobs::study::StudyInput)> {
    let doc = study_document(state, id).await?;
    let input = state
        .store
        .input(id)
        .await?
        .and_then(|t| serde_json::from_str(&t).ok())
        .ok_or_else(Problem::internal)?;
    Ok((doc, input))
}

/// A succeeded study analysis' result document; 404 for an area-table
/// analysis.
async fn study_document(state: &AppState, id: &str) -> ApiResult<serde_json::Value> {
    let row = row_of(state, id).await?;
    if row.kind != crate::service::jobs::study::KIND_STUDY {
        return Err(Problem::not_found(format!(
            "analysis '{id}' was made from an area table; only study analyses have images"
        )));
    }
    serde_json::from_str(&succeeded_result(row, id)?).map_err(|_| Problem::internal())
}

/// A part of a succeeded analysis's result served as its own resource.
fn part_response(id: &str, body: serde_json::Value) -> ApiResult<Response> {
    let text = serde_json::to_vec(&body).map_err(|e| {
        tracing::error!(job = %id, error = %e, "a result part could not be written");
        Problem::internal()
    })?;
    Ok(([(header::CONTENT_TYPE, "application/json")], text).into_response())
}

/// GET /v1/analyses/{id}/flow-field: q(t, x) of a succeeded analysis, with
/// the times and positions it is given at.
pub async fn flow_field(
    State(state): State<AppState>,
    Path(id): Path<String>,
) -> ApiResult<Response> {
    let text = succeeded_result(row_of(&state, &id).await?, &id)?;
    let mut doc: serde_json::Value =
        serde_json::from_str(&text).map_err(|_| Problem::internal())?;
    let curves = doc["curves"].take();
    if curves.is_null() {
        let why = doc["reason"]
            .as_str()
            .unwrap_or("the reconstruction found no answer");
        return Err(Problem::new(
            StatusCode::CONFLICT,
            format!("analysis '{id}' has no flow field: {why}"),
        ));
    }
    part_response(
        &id,
        serde_json::json!({
            "t_s": curves["t_s"],
            "positions_cm": curves["positions_cm"],
            "flow_field_cm3_s": curves["flow_field_cm3_s"],
        }),
    )
}

/// GET /v1/analyses/{id}/contours: a succeeded study analysis's contour of
/// every segmented slice and phase.
pub async fn contours(
    State(state): State<AppState>,
    Path(id): Path<String>,
) -> ApiResult<Response> {
    let mut doc = study_document(&state, &id).await?;
    let contours = doc["segmentation"]["contours"].take();
    part_response(&id, serde_json::json!({ "contours": contours }))
}

#[derive(Debug, Deserialize)]
pub struct SliceQuery {
    /// Index of the phase (default 0).
    pub phase: Option<usize>,
    /// Index of the slice (default: the middle of the segmented ones).
    pub slice: Option<usize>,
}

/// GET /v1/analyses/{id}/slice.png: a study analysis' slice with its
/// segmented contour.
pub async fn slice(
    State(state): State<AppState>,
    Path(id): Path<String>,
    query: Result<Query<SliceQuery>, QueryRejection>,
) -> ApiResult<Response> {
    let Query(q) = query.map_err(|e| Problem::bad_request(e.body_text()))?;
    let (doc, input) = study_result(&state, &id).await?;
    let phase = q.phase.unwrap_or(0);
    let slices = doc["segmentation"]["contours"][phase]["slices"]
        .as_array()
        .ok_or_else(|| {
            Problem::not_found(format!("no phase {phase} in analysis '{id}'")).with_field("phase")
        })?;
    let entry = match q.slice {
        Some(k) => slices
            .iter()
            .find(|s| s["slice"].as_u64() == Some(k as u64))
            .ok_or_else(|| {
                Problem::not_found(format!("slice {k} was not segmented")).with_field("slice")
            })?,
        None => slices.get(slices.len() / 2).ok_or_else(Problem::internal)?,
    };
    let slice_index = entry["slice"].as_u64().unwrap_or(0) as usize;
    let contour: Vec<[f64; 2]> = entry["points_px"]
        .as_array()
        .map(|pts| {
            pts.iter()
                .filter_map(|p| Some([p[0].as_f64()?, p[1].as_f64()?]))
                .collect()
        })
        .unwrap_or_default();
    slice_png(&state, &input.study_uid, phase, Some(slice_index), contour).await
}

#[derive(Debug, Deserialize)]
pub struct StraightenedQuery {
    /// Index of the phase (default 0).
    pub phase: Option<usize>,
}

/// Half the width of the straightened view, and its pixel, mm.
const STRAIGHT_HALF_WIDTH_MM: f64 = 20.0;
const STRAIGHT_STEP_MM: f64 = 0.5;

/// GET /v1/analyses/{id}/straightened.png: the segment of one phase
/// straightened along its centerline, with the wall the areas imply
/// (radius sqrt(S / pi)) in red on both sides.
pub async fn straightened(
    State(state): State<AppState>,
    Path(id): Path<String>,
    query: Result<Query<StraightenedQuery>, QueryRejection>,
) -> ApiResult<Response> {
    let Query(q) = query.map_err(|e| Problem::bad_request(e.body_text()))?;
    let (doc, input) = study_result(&state, &id).await?;
    let phase = q.phase.unwrap_or(0);
    let areas: Vec<f64> = doc["areas"]["areas_cm2"][phase]
        .as_array()
        .ok_or_else(|| {
            Problem::not_found(format!("no phase {phase} in analysis '{id}'")).with_field("phase")
        })?
        .iter()
        .filter_map(serde_json::Value::as_f64)
        .collect();
    let positions: Vec<f64> = doc["areas"]["positions_cm"]
        .as_array()
        .map(|a| a.iter().filter_map(serde_json::Value::as_f64).collect())
        .unwrap_or_default();
    let centerline: Vec<[f64; 3]> = doc["segmentation"]["centerline_mm"]
        .as_array()
        .map(|pts| {
            pts.iter()
                .filter_map(|p| Some([p[0].as_f64()?, p[1].as_f64()?, p[2].as_f64()?]))
                .collect()
        })
        .unwrap_or_default();
    let instances = state.archive.study_instances(&input.study_uid).await?;
    let png =
        tokio::task::spawn_blocking(move || -> Result<Vec<u8>, Problem> {
            let (layout, files) = crate::pipeline::arrange(instances);
            let gone = |e: String| Problem::new(StatusCode::CONFLICT, e);
            let g = layout.geometry.clone().ok_or_else(|| {
                gone("the study's instances do not form a complete volume".into())
            })?;
            let hu = crate::imaging::volume::load_phase(&layout, phase, &|u| files.get(u).cloned())
                .map_err(|e| gone(e.to_string()))?;
            let slice_positions: Vec<[f64; 3]> = layout.phases[phase]
                .slices
                .iter()
                .map(|s| s.position_mm)
                .collect();
            let volume = crate::imaging::straighten::PhaseVolume {
                geometry: &g,
                slice_positions_mm: &slice_positions,
                hu: &hu,
            };
            let view = crate::imaging::straighten::straighten(
                &volume,
                &centerline,
                STRAIGHT_HALF_WIDTH_MM,
                STRAIGHT_STEP_MM,
            );
            let walls = wall_columns(&view, &positions, &areas);
            crate::report::slice::straightened_png(&view.hu, view.rows, view.columns, &walls)
                .map_err(|e| {
                    tracing::error!(error = %e, "straightened PNG");
                    Problem::internal()
                })
        })
        .await
        .map_err(|_| Problem::internal())??;
    Ok(([(header::CONTENT_TYPE, "image/png")], png).into_response())
}

/// The two columns of each row of `view` where the wall of the measured
/// area lies: the centre column ± sqrt(S / pi), S interpolated at the row's
/// distance along the segment (the table's positions are that distance).
fn wall_columns(
    view: &crate::imaging::straighten::Straightened,
    positions_cm: &[f64],
    areas_cm2: &[f64],
) -> Vec<[f64; 2]> {
    let centre = (view.columns / 2) as f64;
    view.arc_mm
        .iter()
        .map(|&s| {
            let x = s / 10.0;
            let k = positions_cm
                .windows(2)
                .position(|w| x <= w[1])
                .unwrap_or(positions_cm.len().saturating_sub(2));
            let area = match (positions_cm.get(k..k + 2), areas_cm2.get(k..k + 2)) {
                (Some(p), Some(a)) if p[1] > p[0] => {
                    let f = ((x - p[0]) / (p[1] - p[0])).clamp(0.0, 1.0);
                    a[0] + f * (a[1] - a[0])
                }
                _ => areas_cm2.first().copied().unwrap_or(0.0),
            };
            let r_px = 10.0 * (area.max(0.0) / std::f64::consts::PI).sqrt() / view.step_mm;
            [centre - r_px, centre + r_px]
        })
        .collect()
}

/// A stored study's slice (phase and slice indices of its layout; the
/// middle slice when `slice` is None) as a PNG, with `contour` (pixel row,
/// column) drawn on it when not empty. Indices beyond the layout are 404.
pub async fn slice_png(
    state: &AppState,
    study_uid: &str,
    phase: usize,
    slice: Option<usize>,
    contour: Vec<[f64; 2]>,
) -> ApiResult<Response> {
    let instances = state.archive.study_instances(study_uid).await?;
    let png = tokio::task::spawn_blocking(move || -> Result<Vec<u8>, Problem> {
        let (layout, files) = crate::pipeline::arrange(instances);
        let g = layout.geometry.clone().ok_or_else(|| {
            Problem::new(
                StatusCode::CONFLICT,
                "the study's instances do not form a complete volume",
            )
        })?;
        let slices = layout
            .phases
            .get(phase)
            .ok_or_else(|| {
                Problem::not_found(format!(
                    "no phase {phase}: the study has {}",
                    layout.phases.len()
                ))
                .with_field("phase")
            })?
            .slices
            .len();
        let slice = slice.unwrap_or(slices / 2);
        if slice >= slices {
            return Err(Problem::not_found(format!(
                "no slice {slice}: phase {phase} has {slices}"
            ))
            .with_field("slice"));
        }
        let hu =
            crate::imaging::volume::load_slice(&layout, phase, slice, &|u| files.get(u).cloned())
                .map_err(|e| Problem::new(StatusCode::CONFLICT, e.to_string()))?;
        crate::report::slice::slice_png(&hu, g.rows as usize, g.columns as usize, &contour).map_err(
            |e| {
                tracing::error!(error = %e, "slice PNG");
                Problem::internal()
            },
        )
    })
    .await
    .map_err(|_| Problem::internal())??;
    Ok(([(header::CONTENT_TYPE, "image/png")], png).into_response())
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn query_options_merge_under_a_json_body_options() {
        let table = AreaTable {
            heart_rate_bpm: 60.0,
            phases: (0..20).map(|i| f64::from(i) / 20.0).collect(),
            positions_cm: (0..=10).map(|j| f64::from(j) * 0.2).collect(),
            areas_cm2: (0..20)
                .map(|i| vec![4.0 + 0.1 * (f64::from(i) * 0.3).sin(); 11])
                .collect(),
            temporal_window_s: None,
            error_correlation_mm: None,
            area_error_sd_cm2: None,
        };
        let body = serde_json::json!({"areas": table, "options": {"harmonics": 4}}).to_string();
        let query = CreateQuery {
            options: Some(r#"{"harmonics": 8, "curve_points": 51}"#.to_owned()),
            ..Default::default()
        };
        let input = parse_input("application/json", query, body.as_bytes()).unwrap();
        assert_eq!(input.options.harmonics, Some(4));
        assert_eq!(input.options.curve_points, 51);
        let query = CreateQuery {
            options: Some(r#"{"harmonic": 8}"#.to_owned()),
            ..Default::default()
        };
        let e = parse_input("application/json", query, body.as_bytes()).unwrap_err();
        assert_eq!(e.status, 422);
    }
}
