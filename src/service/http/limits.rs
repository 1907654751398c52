//! Request limits applied before a handler reads anything: a declared
//! Content-Length over the route's limit is refused with 413 at once, and an
//! upload arriving slower than the minimum rate is cut with 408.

use std::sync::Arc;
use std::sync::atomic::{AtomicBool, Ordering};
use std::time::{Duration, Instant};

use axum::body::Body;
use axum::extract::{Request, State};
use axum::http::{StatusCode, header};
use axum::middleware::Next;
use axum::response::{IntoResponse, Response};
use futures_util::StreamExt;

use crate::service::error::Problem;

/// The window over which an upload's rate is averaged.
pub const RATE_WINDOW: Duration = Duration::from_secs(10);

/// 413 for a declared body over `limit` bytes, before any of it is read.
pub async fn refuse_declared_oversize(
    State(limit): State<u64>,
    req: Request,
    next: Next,
) -> Response {
    let declared = req
        .headers()
        .get(header::CONTENT_LENGTH)
        .and_then(|v| v.to_str().ok())
        .and_then(|v| v.trim().parse::<u64>().ok());
    if let Some(n) = declared
        && n > limit
    {
        return Problem::new(
            StatusCode::PAYLOAD_TOO_LARGE,
            format!(
                "the request body declares {n} bytes; the limit of this route is {limit} bytes"
            ),
        )
        .into_response();
    }
    next.run(req).await
}

/// Wraps the body of an upload so that it fails when fewer than
/// `min_per_second` x [`RATE_WINDOW`] bytes arrive in a window; `slow` is
/// set when it does. Only time spent waiting for the client counts (not the
/// server's own work between parts).
fn rate_limited(body: Body, min_per_second: u64, slow: Arc<AtomicBool>) -> Body {
    let need = min_per_second.saturating_mul(RATE_WINDOW.as_secs());
    let stream = body.into_data_stream();
    let chunks = futures_util::stream::unfold(
        (stream, Duration::ZERO, 0u64, false),
        move |(mut stream, mut waited, mut got, done)| {
            let slow = slow.clone();
            async move {
                if done {
                    return None;
                }
                loop {
                    let started = Instant::now();
                    let next =
                        tokio::time::timeout(RATE_WINDOW.saturating_sub(waited), stream.next())
                            .await;
                    waited += started.elapsed();
                    match next {
                        Ok(Some(Ok(chunk))) => {
                            got = got.saturating_add(chunk.len() as u64);
                            if waited >= RATE_WINDOW {
                                if got < need {
                                    break;
                                }
                                (waited, got) = (Duration::ZERO, 0);
                            }
                            return Some((Ok(chunk), (stream, waited, got, false)));
                        }
                        Ok(Some(Err(e))) => {
                            return Some((
                                Err(std::io::Error::other(e.to_string())),
                                (stream, waited, got, true),
                            ));
                        }
                        Ok(None) => return None,
                        Err(_) if got < need => break,
                        Err(_) => (waited, got) = (Duration::ZERO, 0),
                    }
                }
                slow.store(true, Ordering::Relaxed);
                Some((
                    Err(std::io::Error::other(
                        "the upload is slower than the minimum rate",
                    )),
                    (stream, waited, got, true),
                ))
            }
        },
    );
    Body::from_stream(chunks)
}

/// Cuts uploads slower than `min_per_second` (0: no minimum) with 408,
/// keeping what the handler says was stored before the cut.
pub async fn minimum_upload_rate(
    State(min_per_second): State<u64>,
    req: Request,
    next: Next,
) -> Response {
    if min_per_second == 0 {
        return next.run(req).await;
    }
    let slow = Arc::new(AtomicBool::new(false));
    let req = req.map(|b| rate_limited(b, min_per_second, slow.clone()));
    let res = next.run(req).await;
    if !slow.load(Ordering::Relaxed) {
        return res;
    }
    let (_, body) = res.into_parts();
    let said = axum::body::to_bytes(body, 1 << 20)
        .await
        .ok()
        .and_then(|b| serde_json::from_slice::<serde_json::Value>(&b).ok())
        .and_then(|v| v["detail"].as_str().map(str::to_owned));
    let mut detail = format!(
        "the upload arrived slower than the minimum of {min_per_second} bytes/s over {} s and was cut",
        RATE_WINDOW.as_secs()
    );
    if let Some(d) = said {
        detail = format!("{detail} ({d})");
    }
    Problem::new(StatusCode::REQUEST_TIMEOUT, detail).into_response()
}

/// The longest request target (path and query) answered, bytes. Longer
/// ones get 414 here, as problem+json; hyper itself cuts at 64 KiB.
pub const MAX_URI_BYTES: usize = 16_384;

/// The path's bytes once percent-decoded (an invalid escape is kept as is).
fn percent_decoded(path: &str) -> Vec<u8> {
    let b = path.as_bytes();
    let mut out = Vec::with_capacity(b.len());
    let mut i = 0;
    while i < b.len() {
        let hex = |c: u8| (c as char).to_digit(16);
        if b[i] == b'%'
            && let (Some(h), Some(l)) = (
                b.get(i + 1).copied().and_then(hex),
                b.get(i + 2).copied().and_then(hex),
            )
        {
            out.push((h * 16 + l) as u8);
            i += 3;
            continue;
        }
        out.push(b[i]);
        i += 1;
    }
    out
}

/// Refuses, before routing, a request target over [`MAX_URI_BYTES`] (414)
/// and a path that is not UTF-8 once percent-decoded (400), as problem+json.
pub async fn check_request_target(req: Request, next: Next) -> Response {
    let target = req.uri().path_and_query().map_or(0, |pq| pq.as_str().len());
    if target > MAX_URI_BYTES {
        return Problem::new(
            StatusCode::URI_TOO_LONG,
            format!("the request target is {target} bytes; at most {MAX_URI_BYTES} are accepted"),
        )
        .into_response();
    }
    if std::str::from_utf8(&percent_decoded(req.uri().path())).is_err() {
        return Problem::bad_request("the path is not UTF-8 once percent-decoded").into_response();
    }
    next.run(req).await
}

#[cfg(test)]
mod target_tests {
    use super::percent_decoded;

    #[test]
    fn paths_are_percent_decoded_before_the_utf8_check() {
        assert_eq!(percent_decoded("/a%20b"), b"/a b");
        assert_eq!(percent_decoded("/%C3%A9"), "/é".as_bytes());
        assert!(std::str::from_utf8(&percent_decoded("/%FF%FE")).is_err());
        assert_eq!(percent_decoded("/%zz%4"), b"/%zz%4");
    }
}
