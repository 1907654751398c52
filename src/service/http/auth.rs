//! Bearer-token authentication. Tokens are compared as SHA-256 digests in
//! constant time, so neither their content nor their length leaks; they are
//! never logged.

use std::sync::Arc;

use axum::extract::{Request, State};
use axum::http::{StatusCode, header};
use axum::middleware::Next;
use axum::response::{IntoResponse, Response};
use sha2::{Digest, Sha256};
use subtle::ConstantTimeEq;

use crate::service::error::Problem;

#[derive(Clone, Default)]
pub struct Tokens(Arc<Vec<[u8; 32]>>);

fn digest(token: &str) -> [u8; 32] {
    Sha256::digest(token.as_bytes()).into()
}

impl Tokens {
    pub fn new(tokens: &[String]) -> Self {
        Self(Arc::new(tokens.iter().map(|t| digest(t)).collect()))
    }

    pub fn is_empty(&self) -> bool {
        self.0.is_empty()
    }

    /// True when `token` is one of ours; every stored token is compared.
    pub fn accepts(&self, token: &str) -> bool {
        let d = digest(token);
        self.0
            .iter()
            .fold(subtle::Choice::from(0u8), |acc, t| acc | t.ct_eq(&d))
            .into()
    }
}

/// The token of an `Authorization: Bearer <token>` value; the scheme is
/// case-insensitive (RFC 9110 section 11.1).
fn bearer(value: &str) -> Option<&str> {
    let (scheme, token) = value.split_once(' ')?;
    scheme.eq_ignore_ascii_case("bearer").then(|| token.trim())
}

/// Middleware for every protected route: 401 problem+json without a valid token.
pub async fn require_token(State(tokens): State<Tokens>, req: Request, next: Next) -> Response {
    if tokens.is_empty() {
        return next.run(req).await;
    }
    // Which of two credentials counts is for no intermediary to decide.
    if req.headers().get_all(header::AUTHORIZATION).iter().count() > 1 {
        return Problem::bad_request(
            "the request carries more than one Authorization header; send exactly one",
        )
        .with_field("Authorization")
        .into_response();
    }
    let presented = req
        .headers()
        .get(header::AUTHORIZATION)
        .and_then(|v| v.to_str().ok())
        .and_then(bearer);
    match presented {
        Some(t) if tokens.accepts(t) => next.run(req).await,
        Some(_) => {
            Problem::new(StatusCode::UNAUTHORIZED, "the bearer token is not valid").into_response()
        }
        None => Problem::new(
            StatusCode::UNAUTHORIZED,
            "this route needs an API token: send 'Authorization: Bearer <token>'",
        )
        .into_response(),
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn accepts_only_configured_tokens() {
        let t = Tokens::new(&["alpha-token".to_owned(), "beta".to_owned()]);
        assert!(t.accepts("alpha-token") && t.accepts("beta"));
        assert!(!t.accepts("alpha-toke") && !t.accepts("") && !t.accepts("beta "));
    }

    #[test]
    fn the_scheme_is_case_insensitive() {
        for v in ["Bearer abc", "bearer abc", "BEARER abc", "bEaReR  abc "] {
            assert_eq!(bearer(v), Some("abc"), "{v}");
        }
        assert_eq!(bearer("Basic abc"), None);
        assert_eq!(bearer("Bearerabc"), None);
    }
}
