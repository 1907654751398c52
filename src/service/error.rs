//! RFC 9457 problem details: every error the API returns.

use axum::http::{HeaderValue, StatusCode, header};
use axum::response::{IntoResponse, Response};
use serde::Serialize;

use crate::engine::control::Stopped;
use crate::engine::{EngineError, InputError};

use crate::service::storage::store::StoreError;

#[derive(Debug, Clone, Serialize)]
pub struct Problem {
    #[serde(rename = "type")]
    pub kind: &'static str,
    pub title: &'static str,
    pub status: u16,
    pub detail: String,
    /// The field at fault, for validation errors.
    #[serde(skip_serializing_if = "Option::is_none")]
    pub field: Option<String>,
}

/// The longest detail a problem carries, in characters: a detail quotes
/// what the client sent (an unknown key, a value), which may be megabytes.
pub const MAX_DETAIL_CHARS: usize = 4096;
/// The longest field path a problem names, in characters.
pub const MAX_FIELD_CHARS: usize = 256;

/// `text` cut to at most `max` characters (on a character boundary), saying
/// how much was cut.
pub fn clip(text: &str, max: usize) -> std::borrow::Cow<'_, str> {
    match text.char_indices().nth(max) {
        None => std::borrow::Cow::Borrowed(text),
        Some((end, _)) => std::borrow::Cow::Owned(format!(
            "{}... ({} more bytes)",
            &text[..end],
            text.len() - end
        )),
    }
}

fn clipped(text: String, max: usize) -> String {
    match clip(&text, max) {
        std::borrow::Cow::Borrowed(_) => text,
        std::borrow::Cow::Owned(cut) => cut,
    }
}

impl Problem {
    pub fn new(status: StatusCode, detail: impl Into<String>) -> Self {
        Self {
            kind: "about:blank",
            title: status.canonical_reason().unwrap_or("Error"),
            status: status.as_u16(),
            detail: clipped(detail.into(), MAX_DETAIL_CHARS),
            field: None,
        }
    }

    pub fn bad_request(detail: impl Into<String>) -> Self {
        Self::new(StatusCode::BAD_REQUEST, detail)
    }

    pub fn not_found(detail: impl Into<String>) -> Self {
        Self::new(StatusCode::NOT_FOUND, detail)
    }

    pub fn invalid(e: &InputError) -> Self {
        Self::new(StatusCode::UNPROCESSABLE_ENTITY, e.to_string()).with_field(e.field.clone())
    }

    pub fn with_field(mut self, field: impl Into<String>) -> Self {
        self.field = Some(clipped(field.into(), MAX_FIELD_CHARS));
        self
    }

    pub fn internal() -> Self {
        Self::new(
            StatusCode::INTERNAL_SERVER_ERROR,
            "internal error; see the server log",
        )
    }

    pub fn status_code(&self) -> StatusCode {
        StatusCode::from_u16(self.status).unwrap_or(StatusCode::INTERNAL_SERVER_ERROR)
    }
}

impl IntoResponse for Problem {
    fn into_response(self) -> Response {
        let status = self.status_code();
        let body = serde_json::to_vec(&self).unwrap_or_default();
        let mut res = (status, body).into_response();
        res.headers_mut().insert(
            header::CONTENT_TYPE,
            HeaderValue::from_static("application/problem+json"),
        );
        if status == StatusCode::UNAUTHORIZED {
            res.headers_mut()
                .insert(header::WWW_AUTHENTICATE, HeaderValue::from_static("Bearer"));
        }
        res
    }
}

impl From<StoreError> for Problem {
    fn from(e: StoreError) -> Self {
        tracing::error!(error = %e, "store error");
        Self::new(
            StatusCode::SERVICE_UNAVAILABLE,
            "the database is not available",
        )
    }
}

impl From<EngineError> for Problem {
    fn from(e: EngineError) -> Self {
        match e {
            EngineError::Input(i) => Self::invalid(&i),
            EngineError::Numerical(m) => Self::new(StatusCode::UNPROCESSABLE_ENTITY, m),
            EngineError::Stopped(Stopped::Canceled) => Self::new(StatusCode::CONFLICT, "canceled"),
            EngineError::Stopped(Stopped::TimeLimit) => Self::new(
                StatusCode::UNPROCESSABLE_ENTITY,
                "the analysis was stopped at this server's time limit per job",
            ),
        }
    }
}

pub type ApiResult<T> = Result<T, Problem>;

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn details_and_fields_quote_at_most_a_bounded_prefix() {
        let key = "é".repeat(100_000);
        let p = Problem::new(
            StatusCode::UNPROCESSABLE_ENTITY,
            format!("unknown field `{key}`"),
        )
        .with_field(key.clone());
        assert!(
            p.detail.chars().count() < MAX_DETAIL_CHARS + 40,
            "{}",
            p.detail.len()
        );
        assert!(p.detail.starts_with("unknown field `éé"));
        assert!(p.detail.ends_with("more bytes)"));
        assert!(p.field.unwrap().chars().count() < MAX_FIELD_CHARS + 40);
        assert_eq!(clip("short", 10), "short");
    }
}
