//! The dashboard: static HTML, CSS and JavaScript embedded in the binary.
//! They hold no data, so they are served without a token; every data call
//! the page makes sends one.

use axum::http::header;
use axum::response::IntoResponse;

const INDEX: &str = include_str!("../../../web/index.html");
const STYLE: &str = include_str!("../../../web/style.css");
const APP: &str = include_str!("../../../web/app.js");
const PLAN: &str = include_str!("../../../web/plan.js");

/// No caching surprises across upgrades, and no framing by other sites.
fn page(content_type: &'static str, body: &'static str) -> impl IntoResponse {
    (
        [
            (header::CONTENT_TYPE, content_type),
            (header::CACHE_CONTROL, "no-cache"),
            (header::X_FRAME_OPTIONS, "DENY"),
            (header::X_CONTENT_TYPE_OPTIONS, "nosniff"),
            (
                header::CONTENT_SECURITY_POLICY,
                "default-src 'self'; img-src 'self' blob:; style-src 'self'; script-src 'self'; \
                 frame-ancestors 'none'; base-uri 'none'; form-action 'self'",
            ),
        ],
        body,
    )
}

pub async fn index() -> impl IntoResponse {
    page("text/html; charset=utf-8", INDEX)
}

pub async fn style() -> impl IntoResponse {
    page("text/css; charset=utf-8", STYLE)
}

pub async fn app() -> impl IntoResponse {
    page("text/javascript; charset=utf-8", APP)
}

pub async fn plan() -> impl IntoResponse {
    page("text/javascript; charset=utf-8", PLAN)
}
