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
