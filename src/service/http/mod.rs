//! HTTP: the listener, authentication, limits, problem documents, the views
//! and the router of the API and the dashboard (the DICOMweb routes come
//! from [`crate::service::dicomweb`]).

pub(crate) mod analyses;
pub(crate) mod auth;
pub(crate) mod forwarded;
pub(crate) mod health;
pub(crate) mod limits;
pub(crate) mod listen;
pub(crate) mod patients;
pub(crate) mod plan;
pub(crate) mod reports;
pub(crate) mod result_cache;
pub(crate) mod routes;
pub(crate) mod studies;
pub(crate) mod views;
pub(crate) mod web;

use std::time::{Duration, Instant};

use axum::Router;
use axum::extract::{MatchedPath, Request};
use axum::http::{HeaderValue, Method, StatusCode, header};
use axum::middleware::{self, Next};
use axum::response::{IntoResponse, Response};
use axum::routing::{get, post};
use tower_http::catch_panic::CatchPanicLayer;
use tower_http::compression::CompressionLayer;
use tower_http::compression::predicate::{Predicate, SizeAbove};
use tower_http::cors::{AllowOrigin, CorsLayer};
use tower_http::request_id::{MakeRequestUuid, PropagateRequestIdLayer, SetRequestIdLayer};
use tower_http::sensitive_headers::SetSensitiveRequestHeadersLayer;
use tower_http::timeout::TimeoutLayer;
use tower_http::trace::{DefaultOnResponse, TraceLayer};
use tracing::Level;

use crate::service::dicomweb;
use crate::service::error::Problem;
use crate::service::state::AppState;

pub use routes::Routes;

/// Routes anyone may call: they hold no data.
fn public() -> Routes {
    Routes::new()
        .add("/", &[Method::GET], get(web::index))
        .add("/assets/style.css", &[Method::GET], get(web::style))
        .add("/assets/app.js", &[Method::GET], get(web::app))
        .add("/assets/plan.js", &[Method::GET], get(web::plan))
        .add("/healthz", &[Method::GET], get(health::healthz))
        .add("/readyz", &[Method::GET], get(health::readyz))
}

/// Routes that need a token (and its role) when tokens are configured.
fn protected() -> Routes {
    Routes::new()
        .add("/metrics", &[Method::GET], get(health::metrics))
        .add("/v1/plan", &[Method::POST], post(plan::create))
        .add(
            "/v1/analyses",
            &[Method::GET, Method::POST],
            get(analyses::list).post(analyses::create),
        )
        .add(
            "/v1/analyses/{id}",
            &[Method::GET, Method::DELETE],
            get(analyses::get).delete(analyses::remove),
        )
        .add(
            "/v1/analyses/{id}/cancel",
            &[Method::POST],
            post(analyses::cancel),
        )
        .add(
            "/v1/analyses/{id}/curves.csv",
            &[Method::GET],
            get(analyses::curves),
        )
        .add(
            "/v1/analyses/{id}/slice.png",
            &[Method::GET],
            get(analyses::slice),
        )
        .add(
            "/v1/analyses/{id}/straightened.png",
            &[Method::GET],
            get(analyses::straightened),
        )
        .add(
            "/v1/analyses/{id}/report.pdf",
            &[Method::GET],
            get(reports::pdf),
        )
        .add(
            "/v1/analyses/{id}/report.dcm",
            &[Method::GET],
            get(reports::sr),
        )
        .add(
            "/v1/analyses/{id}/report-pdf.dcm",
            &[Method::GET],
            get(reports::pdf_dcm),
        )
        .add(
            "/v1/analyses/{id}/flow-field",
            &[Method::GET],
            get(analyses::flow_field),
        )
        .add(
            "/v1/analyses/{id}/contours",
            &[Method::GET],
            get(analyses::contours),
        )
        .add(
            "/v1/analyses/{id}/deliveries",
            &[Method::GET],
            get(reports::deliveries),
        )
        .add_as(
            "/v1/analyses/{id}/plots/{name}.svg",
            "/v1/analyses/{id}/plots/{file}",
            &[Method::GET],
            get(analyses::plot),
        )
}

/// Routes that take uploads: they stream their bodies (no body limit of the
/// JSON kind) and get the upload timeout. They need a token too.
fn uploads() -> Routes {
    Routes::new()
        .add(
            "/v1/studies",
            &[Method::GET, Method::POST],
            get(studies::list).post(studies::create),
        )
        .merge(dicomweb::routes())
}

fn study_routes() -> Routes {
    Routes::new()
        .add(
            "/v1/studies/{study_uid}",
            &[Method::GET, Method::DELETE],
            get(studies::get).delete(studies::delete),
        )
        .add(
            "/v1/studies/{study_uid}/analyses",
            &[Method::POST],
            post(studies::analyze),
        )
        .add(
            "/v1/studies/{study_uid}/plan",
            &[Method::GET],
            get(plan::study),
        )
        .add(
            "/v1/studies/{study_uid}/slice.png",
            &[Method::GET],
            get(studies::slice),
        )
        .add(
            "/v1/patients/{patient_id}/analyses",
            &[Method::GET],
            get(patients::analyses),
        )
}

/// Every (method, path) the router serves, in openapi.yaml's path syntax.
pub fn route_table() -> Vec<(String, String)> {
    public()
        .merge(protected())
        .merge(study_routes())
        .merge(uploads())
        .table
}

/// Every guarded (method, path) with the role it needs; the public routes
/// need none.
pub fn route_roles() -> Vec<(String, String, auth::Role)> {
    protected()
        .merge(study_routes())
        .merge(uploads())
        .table
        .into_iter()
        .map(|(m, p)| {
            let method = Method::from_bytes(m.as_bytes()).unwrap_or(Method::GET);
            let role = auth::Role::required(&method, &p);
            (m, p, role)
        })
        .collect()
}

pub struct HttpOptions {
    pub request_timeout: Duration,
    pub upload_timeout: Duration,
    pub cors_origins: Vec<String>,
    /// 0: no minimum.
    pub min_upload_bytes_per_second: u64,
    /// Whose forwarded headers count (`--trusted-proxies`).
    pub trusted_proxies: forwarded::TrustedProxies,
}

fn with_token(routes: Routes, state: &AppState) -> Router<AppState> {
    routes.router.route_layer(middleware::from_fn_with_state(
        state.auth.clone(),
        auth::guard,
    ))
}

pub fn router(state: AppState, http: &HttpOptions) -> Router {
    let api = public()
        .router
        .merge(with_token(protected().merge(study_routes()), &state))
        .layer(axum::extract::DefaultBodyLimit::max(state.max_body_bytes))
        .layer(TimeoutLayer::with_status_code(
            StatusCode::REQUEST_TIMEOUT,
            http.request_timeout,
        ))
        .layer(middleware::from_fn_with_state(
            state.max_body_bytes as u64,
            limits::refuse_declared_oversize,
        ))
        .layer(CompressionLayer::new().compress_when(SizeAbove::new(1024).and(compressible)));
    let uploads = with_token(uploads(), &state)
        .layer(middleware::from_fn_with_state(
            http.min_upload_bytes_per_second,
            limits::minimum_upload_rate,
        ))
        .layer(TimeoutLayer::with_status_code(
            StatusCode::REQUEST_TIMEOUT,
            http.upload_timeout,
        ))
        .layer(middleware::from_fn_with_state(
            state.upload_limits.max_upload_bytes,
            limits::refuse_declared_oversize,
        ));
    let mut app = api
        .merge(uploads)
        .fallback(not_found)
        .layer(middleware::from_fn_with_state(
            http.trusted_proxies.clone(),
            forwarded::resolve,
        ))
        .layer(middleware::from_fn(limits::check_request_target))
        .layer(middleware::from_fn(problem_for_bare_errors))
        .layer(middleware::map_response(no_sniffing))
        .layer(middleware::from_fn(http_metrics))
        .layer(
            TraceLayer::new_for_http()
                // The path only: a QIDO-RS query string carries patient IDs and names.
                .make_span_with(|req: &Request| {
                    tracing::info_span!(
                        "request",
                        method = %req.method(),
                        path = %logged_path(req.uri().path()),
                        version = ?req.version(),
                    )
                })
                .on_response(DefaultOnResponse::new().level(Level::INFO)),
        )
        .layer(PropagateRequestIdLayer::x_request_id())
        .layer(SetRequestIdLayer::x_request_id(MakeRequestUuid))
        .layer(SetSensitiveRequestHeadersLayer::new([
            header::AUTHORIZATION,
        ]))
        .layer(CatchPanicLayer::custom(|_| {
            Problem::internal().into_response()
        }))
        .with_state(state);
    if !http.cors_origins.is_empty() {
        let origins: Vec<HeaderValue> = http
            .cors_origins
            .iter()
            .filter_map(|o| HeaderValue::from_str(o).ok())
            .collect();
        app = app.layer(
            CorsLayer::new()
                .allow_origin(AllowOrigin::list(origins))
                .allow_methods([Method::GET, Method::POST, Method::DELETE])
                .allow_headers([header::AUTHORIZATION, header::CONTENT_TYPE]),
        );
    }
    app
}

/// Responses worth compressing for a client that accepts gzip or br: the
/// text ones (a study's result JSON is about 1 MB, its DICOM JSON metadata
/// more; the layer leaves out bodies under a kilobyte). DICOM and images are compressed already or
/// streamed large; they go as they are.
fn compressible(
    _status: StatusCode,
    _version: axum::http::Version,
    headers: &axum::http::HeaderMap,
    _extensions: &axum::http::Extensions,
) -> bool {
    const TYPES: [&str; 7] = [
        "application/json",
        "application/problem+json",
        "application/dicom+json",
        "text/",
        "image/svg+xml",
        "application/javascript",
        "application/yaml",
    ];
    headers
        .get(header::CONTENT_TYPE)
        .and_then(|v| v.to_str().ok())
        .is_some_and(|ct| TYPES.iter().any(|t| ct.starts_with(t)))
}

/// The path as logged: a patient's view names its Patient ID, which the
/// log never holds.
fn logged_path(path: &str) -> std::borrow::Cow<'_, str> {
    match path.strip_prefix("/v1/patients/") {
        Some(rest) => {
            let tail = rest.find('/').map_or("", |i| &rest[i..]);
            format!("/v1/patients/{{patient_id}}{tail}").into()
        }
        None => path.into(),
    }
}

async fn not_found(req: Request) -> Problem {
    Problem::not_found(format!("no route {} {}", req.method(), req.uri().path()))
}

/// Responses that carry an error status but no body of ours (a timeout, a
/// method not allowed) become problem+json too.
async fn problem_for_bare_errors(req: Request, next: Next) -> Response {
    let res = next.run(req).await;
    let status = res.status();
    // axum's extractors refuse in text/plain: the same words, as a problem.
    let plain = res
        .headers()
        .get(header::CONTENT_TYPE)
        .and_then(|v| v.to_str().ok())
        .is_some_and(|v| v.starts_with("text/plain"));
    if plain && (status.is_client_error() || status.is_server_error()) {
        let body = axum::body::to_bytes(res.into_body(), 4096)
            .await
            .unwrap_or_default();
        return Problem::new(status, String::from_utf8_lossy(&body).into_owned()).into_response();
    }
    if (status.is_client_error() || status.is_server_error())
        && !res.headers().contains_key(header::CONTENT_TYPE)
    {
        let detail = match status {
            StatusCode::METHOD_NOT_ALLOWED => "this route does not accept that method".to_owned(),
            StatusCode::REQUEST_TIMEOUT => "the request took too long".to_owned(),
            s => s.canonical_reason().unwrap_or("error").to_owned(),
        };
        let mut p = Problem::new(status, detail).into_response();
        if let Some(allow) = res.headers().get(header::ALLOW) {
            p.headers_mut().insert(header::ALLOW, allow.clone());
        }
        return p;
    }
    res
}

/// Every answer is to be taken as the type it declares: a browser must not
/// sniff a stored DICOM file or a problem document into HTML.
async fn no_sniffing(mut res: Response) -> Response {
    res.headers_mut()
        .entry(header::X_CONTENT_TYPE_OPTIONS)
        .or_insert(HeaderValue::from_static("nosniff"));
    res
}

/// Counts requests by route (the matched pattern, not the raw path) and status.
async fn http_metrics(req: Request, next: Next) -> Response {
    let route = req
        .extensions()
        .get::<MatchedPath>()
        .map_or_else(|| "unmatched".to_owned(), |m| m.as_str().to_owned());
    let method = req.method().as_str().to_owned();
    let start = Instant::now();
    let res = next.run(req).await;
    let status = res.status().as_u16().to_string();
    metrics::counter!("ctaflow_http_requests_total", "route" => route.clone(), "method" => method, "status" => status)
        .increment(1);
    metrics::histogram!("ctaflow_http_request_duration_seconds", "route" => route)
        .record(start.elapsed().as_secs_f64());
    res
}
