//! WADO-RS (PS3.18 section 10.4): a study, a series or an instance as
//! multipart/related; type="application/dicom" (the stored files streamed
//! as they are, never a study in memory), and their metadata as DICOM JSON
//! (bulk data left out: no Pixel Data). What cannot be produced is a 406.

use axum::body::{Body, Bytes};
use axum::extract::{Path, State};
use axum::http::{HeaderMap, HeaderValue, StatusCode, header};
use axum::response::{IntoResponse, Response};
use futures_util::{StreamExt, TryStreamExt, stream};
use tokio_util::io::ReaderStream;

use crate::service::dicom_json;
use crate::service::error::{ApiResult, Problem};
use crate::service::state::AppState;
use crate::service::storage::archive::{Archive, StoredInstance};

use crate::service::dicomweb::{DICOM_JSON, accept, base_url, instance_url, require_dicom_json};

/// Which resource a request names (the path's UIDs).
#[derive(serde::Deserialize)]
pub struct Target {
    #[serde(rename = "study_uid")]
    study: String,
    #[serde(rename = "series_uid")]
    series: Option<String>,
    #[serde(rename = "sop_instance_uid")]
    instance: Option<String>,
}

impl Target {
    fn describe(&self) -> String {
        match (&self.series, &self.instance) {
            (Some(se), Some(i)) => {
                format!("no instance {i} in series {se} of study {}", self.study)
            }
            (Some(se), None) => format!("no series {se} in study {}", self.study),
            _ => format!("no study {}", self.study),
        }
    }

    async fn instances(&self, archive: &Archive) -> ApiResult<Vec<StoredInstance>> {
        let found = archive
            .stored_instances(
                &self.study,
                self.series.as_deref(),
                self.instance.as_deref(),
            )
            .await?;
        if found.is_empty() {
            return Err(Problem::not_found(self.describe()));
        }
        Ok(found)
    }
}

/// `GET` of a study, series or instance (the path's UIDs say which).
pub async fn instances(
    State(state): State<AppState>,
    Path(target): Path<Target>,
    headers: HeaderMap,
) -> ApiResult<Response> {
    retrieve(&state, target, &headers).await
}

/// `GET` of the metadata of a study, series or instance.
pub async fn metadata_of(
    State(state): State<AppState>,
    Path(target): Path<Target>,
    headers: HeaderMap,
) -> ApiResult<Response> {
    metadata(&state, target, &headers).await
}

/// The transfer syntax asked for: None means "as stored" (`*` or no
/// parameter); Err is the 406.
fn negotiate(headers: &HeaderMap) -> ApiResult<Option<String>> {
    let ranges = accept(headers);
    if ranges.is_empty() {
        return Ok(None);
    }
    let mut refused = Vec::new();
    for r in &ranges {
        let ok_type = match r.essence.as_str() {
            "*/*" | "multipart/*" => true,
            "multipart/related" => r
                .param("type")
                .is_none_or(|t| t.eq_ignore_ascii_case("application/dicom")),
            _ => false,
        };
        if ok_type {
            return Ok(r
                .param("transfer-syntax")
                .filter(|ts| *ts != "*")
                .map(str::to_owned));
        }
        let t = r
            .param("type")
            .map(|t| format!("; type={t}"))
            .unwrap_or_default();
        refused.push(format!("{}{t}", r.essence));
    }
    Err(Problem::new(
        StatusCode::NOT_ACCEPTABLE,
        format!(
            "instances are served as multipart/related; type=\"application/dicom\" only, not {}",
            refused.join(", ")
        ),
    ))
}

async fn retrieve(state: &AppState, target: Target, headers: &HeaderMap) -> ApiResult<Response> {
    let wanted = negotiate(headers)?;
    let found = target.instances(&state.archive).await?;
    if let Some(ts) = &wanted {
        let mut stored: Vec<&str> = found
            .iter()
            .map(|i| i.transfer_syntax.as_str())
            .filter(|s| s != ts)
            .collect();
        stored.sort_unstable();
        stored.dedup();
        if !stored.is_empty() {
            return Err(Problem::new(
                StatusCode::NOT_ACCEPTABLE,
                format!(
                    "instances are served in the transfer syntax they were stored in ({}); transcoding to {ts} is not supported: ask for transfer-syntax=* or the stored one",
                    stored.join(", ")
                ),
            ));
        }
    }
    let boundary = format!("ctaflow-{}", uuid::Uuid::now_v7().simple());
    let base = base_url(state, headers);
    let study = target.study.clone();
    let archive = state.archive.clone();
    let close = Bytes::from(format!("--{boundary}--\r\n"));
    let b2 = boundary.clone();
    let parts = stream::iter(found).then(move |i| {
        let head = format!(
            "--{b2}\r\nContent-Type: application/dicom; transfer-syntax={}\r\nContent-Location: {}\r\n\r\n",
            i.transfer_syntax,
            instance_url(&base, &study, &i.series_uid, &i.sop_instance_uid)
        );
        let path = archive.path_for(&i.sha256);
        async move {
            let file = tokio::fs::File::open(&path).await.inspect_err(|e| {
                tracing::error!(error = %e, "a stored instance cannot be read");
            })?;
            let head = stream::once(async move { Ok(Bytes::from(head)) });
            let tail = stream::once(async { Ok(Bytes::from_static(b"\r\n")) });
            Ok::<_, std::io::Error>(head.chain(ReaderStream::with_capacity(file, 256 * 1024)).chain(tail))
        }
    });
    let body = parts
        .try_flatten()
        .chain(stream::once(async move { Ok(close) }));
    let mut res = Response::new(Body::from_stream(body));
    let ct = format!("multipart/related; type=\"application/dicom\"; boundary={boundary}");
    res.headers_mut().insert(
        header::CONTENT_TYPE,
        HeaderValue::from_str(&ct).map_err(|_| Problem::internal())?,
    );
    Ok(res)
}

async fn metadata(state: &AppState, target: Target, headers: &HeaderMap) -> ApiResult<Response> {
    require_dicom_json(headers)?;
    let found = target.instances(&state.archive).await?;
    let archive = state.archive.clone();
    let items = stream::iter(found.into_iter().enumerate()).then(move |(k, i)| {
        let path = archive.path_for(&i.sha256);
        async move {
            let json = match i.header {
                Some(h) => h,
                // Indexed before headers were kept: read the file's header.
                None => tokio::task::spawn_blocking(move || dicom_json::read_header(&path))
                    .await
                    .map_err(|e| std::io::Error::other(e.to_string()))?
                    .map(|m| serde_json::Value::Object(m).to_string())
                    .map_err(std::io::Error::other)?,
            };
            let sep = if k == 0 { "[" } else { "," };
            Ok::<_, std::io::Error>(Bytes::from(format!("{sep}{json}")))
        }
    });
    let body = items.chain(stream::once(async { Ok(Bytes::from_static(b"]")) }));
    let mut res = (StatusCode::OK, Body::from_stream(body)).into_response();
    res.headers_mut()
        .insert(header::CONTENT_TYPE, HeaderValue::from_static(DICOM_JSON));
    Ok(res)
}
