//! DICOMweb (PS3.18): [`stow`] (STOW-RS), [`qido`] (QIDO-RS) and [`wado`]
//! (WADO-RS), their routes, and what they share: DICOM JSON responses, the
//! URLs of stored resources, and content negotiation.

pub(crate) mod qido;
pub(crate) mod stow;
pub(crate) mod wado;

pub use qido::{Level, Query, match_keywords};

use axum::http::{HeaderMap, HeaderValue, StatusCode, header};
use axum::response::{IntoResponse, Response};
use serde_json::{Value, json};

use axum::http::Method;
use axum::routing::get;

use crate::service::error::Problem;
use crate::service::http::Routes;
use crate::service::http::forwarded;
use crate::service::multipart::content_type_params;
use crate::service::state::AppState;

pub const DICOM_JSON: &str = "application/dicom+json";
/// Where the DICOMweb routes are mounted.
pub const ROOT: &str = "/dicomweb";

pub fn attr(vr: &str, value: Value) -> Value {
    json!({ "vr": vr, "Value": [value] })
}

pub fn dicom_json(status: StatusCode, body: &Value) -> Response {
    let mut res = (status, body.to_string()).into_response();
    res.headers_mut()
        .insert(header::CONTENT_TYPE, HeaderValue::from_static(DICOM_JSON));
    res
}

/// The base of Retrieve URLs (0008,1190): `--public-url` when set;
/// otherwise the request's Host header (checked to be a plain authority)
/// and the scheme of X-Forwarded-Proto, which only a trusted proxy's
/// request still carries here ([`forwarded::resolve`] removes it from
/// others' requests), or else this listener's. X-Forwarded-Host is never
/// taken: behind a proxy that changes the host, set `--public-url`.
pub fn base_url(state: &AppState, headers: &HeaderMap) -> String {
    if let Some(url) = &state.public_url {
        return url.clone();
    }
    let host = headers
        .get(header::HOST)
        .and_then(|v| v.to_str().ok())
        .filter(|h| {
            !h.is_empty()
                && h.len() <= 255
                && h.chars()
                    .all(|c| c.is_ascii_alphanumeric() || "-._:[]".contains(c))
        })
        .unwrap_or("localhost");
    let scheme =
        forwarded::forwarded_proto(headers).unwrap_or(if state.https { "https" } else { "http" });
    format!("{scheme}://{host}")
}

/// A `--public-url` that cannot be the base of Retrieve URLs.
#[derive(Debug, thiserror::Error)]
#[error(
    "--public-url {0}: give an http or https URL with a host and no query, e.g. https://ctaflow.hospital.lan"
)]
pub struct PublicUrlError(String);

/// A `--public-url`: an absolute http(s) URL without query or fragment,
/// kept without its trailing slash.
pub fn check_public_url(url: &str) -> Result<String, PublicUrlError> {
    let fine = reqwest::Url::parse(url).is_ok_and(|u| {
        matches!(u.scheme(), "http" | "https")
            && u.host_str().is_some()
            && u.query().is_none()
            && u.fragment().is_none()
    });
    if fine {
        Ok(url.trim_end_matches('/').to_owned())
    } else {
        Err(PublicUrlError(url.to_owned()))
    }
}

#[cfg(test)]
mod public_url_tests {
    use super::check_public_url;

    #[test]
    fn a_public_url_is_an_http_base() {
        assert_eq!(
            check_public_url("https://ctaflow.lan/").unwrap(),
            "https://ctaflow.lan"
        );
        assert_eq!(
            check_public_url("http://10.0.0.5:8080/pacs").unwrap(),
            "http://10.0.0.5:8080/pacs"
        );
        for bad in ["ctaflow.lan", "ftp://x/", "https://x/?a=1", "https://x/#f"] {
            assert!(check_public_url(bad).is_err(), "{bad}");
        }
    }
}

pub fn study_url(base: &str, study: &str) -> String {
    format!("{base}{ROOT}/studies/{study}")
}

pub fn series_url(base: &str, study: &str, series: &str) -> String {
    format!("{}/series/{series}", study_url(base, study))
}

pub fn instance_url(base: &str, study: &str, series: &str, instance: &str) -> String {
    format!("{}/instances/{instance}", series_url(base, study, series))
}

/// One media range of an Accept header.
#[derive(Debug, Clone, PartialEq)]
pub struct MediaRange {
    /// Lower-cased type/subtype, e.g. `multipart/related`.
    pub essence: String,
    /// Parameters other than q, names lower-cased.
    pub params: Vec<(String, String)>,
    pub q: f32,
}

impl MediaRange {
    pub fn param(&self, name: &str) -> Option<&str> {
        self.params
            .iter()
            .find(|(k, _)| k == name)
            .map(|(_, v)| v.as_str())
    }
}

/// The media ranges of every Accept header, best first; empty without one.
/// Commas inside quoted parameters are kept.
pub fn accept(headers: &HeaderMap) -> Vec<MediaRange> {
    let mut out = Vec::new();
    for v in headers.get_all(header::ACCEPT) {
        let Ok(v) = v.to_str() else { continue };
        for range in split_outside_quotes(v, ',') {
            let essence = range
                .split(';')
                .next()
                .unwrap_or("")
                .trim()
                .to_ascii_lowercase();
            if essence.is_empty() {
                continue;
            }
            let mut q = 1.0;
            let mut params = Vec::new();
            for (k, v) in content_type_params(&range) {
                if k == "q" {
                    q = v.parse().unwrap_or(0.0);
                } else {
                    params.push((k, v));
                }
            }
            if q > 0.0 {
                out.push(MediaRange { essence, params, q });
            }
        }
    }
    out.sort_by(|a, b| b.q.total_cmp(&a.q));
    out
}

fn split_outside_quotes(s: &str, sep: char) -> Vec<String> {
    let mut out = Vec::new();
    let mut current = String::new();
    let mut quoted = false;
    for c in s.chars() {
        if c == '"' {
            quoted = !quoted;
        }
        if c == sep && !quoted {
            out.push(std::mem::take(&mut current));
        } else {
            current.push(c);
        }
    }
    out.push(current);
    out
}

/// 406 unless the client accepts application/dicom+json (the only
/// representation of QIDO-RS results, metadata and STOW-RS responses here).
pub fn require_dicom_json(headers: &HeaderMap) -> Result<(), Problem> {
    let ranges = accept(headers);
    if ranges.is_empty()
        || ranges.iter().any(|r| {
            matches!(
                r.essence.as_str(),
                DICOM_JSON | "application/json" | "application/*" | "*/*"
            )
        })
    {
        return Ok(());
    }
    let asked: Vec<&str> = ranges.iter().map(|r| r.essence.as_str()).collect();
    Err(Problem::new(
        StatusCode::NOT_ACCEPTABLE,
        format!(
            "this resource is served as application/dicom+json only, not {} (no DICOM XML)",
            asked.join(", ")
        ),
    ))
}

/// DICOMweb (PS3.18): STOW-RS, QIDO-RS and WADO-RS. Stores and retrievals
/// of whole studies are long transfers, so they live with the uploads.
pub fn routes() -> Routes {
    let study = "/dicomweb/studies/{study_uid}";
    let series = "/dicomweb/studies/{study_uid}/series/{series_uid}";
    let instance = "/dicomweb/studies/{study_uid}/series/{series_uid}/instances/{sop_instance_uid}";
    Routes::new()
        .add(
            "/dicomweb/studies",
            &[Method::GET, Method::POST],
            qido::search_at(Level::Study).post(stow::store),
        )
        .add(
            study,
            &[Method::GET, Method::POST],
            get(wado::instances).post(stow::store_in_study),
        )
        .add(
            &format!("{study}/metadata"),
            &[Method::GET],
            get(wado::metadata_of),
        )
        .add(
            &format!("{study}/series"),
            &[Method::GET],
            qido::search_at(Level::Series),
        )
        .add(
            &format!("{study}/instances"),
            &[Method::GET],
            qido::search_at(Level::Instance),
        )
        .add(series, &[Method::GET], get(wado::instances))
        .add(
            &format!("{series}/metadata"),
            &[Method::GET],
            get(wado::metadata_of),
        )
        .add(
            &format!("{series}/instances"),
            &[Method::GET],
            qido::search_at(Level::Instance),
        )
        .add(instance, &[Method::GET], get(wado::instances))
        .add(
            &format!("{instance}/metadata"),
            &[Method::GET],
            get(wado::metadata_of),
        )
        .add(
            "/dicomweb/series",
            &[Method::GET],
            qido::search_at(Level::Series),
        )
        .add(
            "/dicomweb/instances",
            &[Method::GET],
            qido::search_at(Level::Instance),
        )
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn accept_ranges_keep_quoted_commas_and_order_by_q() {
        let mut h = HeaderMap::new();
        h.append(
            header::ACCEPT,
            HeaderValue::from_static(
                "application/dicom+xml; q=0.5, multipart/related; type=\"application/dicom\"; transfer-syntax=*",
            ),
        );
        let r = accept(&h);
        assert_eq!(r.len(), 2);
        assert_eq!(r[0].essence, "multipart/related");
        assert_eq!(r[0].param("type"), Some("application/dicom"));
        assert_eq!(r[0].param("transfer-syntax"), Some("*"));
        assert_eq!(r[1].essence, "application/dicom+xml");
        assert!(require_dicom_json(&h).is_err());
        h.append(
            header::ACCEPT,
            HeaderValue::from_static("application/dicom+json"),
        );
        assert!(require_dicom_json(&h).is_ok());
    }
}
