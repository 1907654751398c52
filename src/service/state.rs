//! Shared state of the HTTP handlers.

use std::sync::Arc;

use metrics_exporter_prometheus::PrometheusHandle;
use tokio::sync::Notify;

use crate::service::dimse::scp::ScpStatus;
use crate::service::http::auth::Auth;
use crate::service::http::result_cache::ResultCache;
use crate::service::storage::archive::Archive;
use crate::service::storage::store::Store;
use crate::service::storage::upload::UploadLimits;

#[derive(Clone)]
pub struct AppState {
    pub store: Store,
    /// Wakes idle workers when a job is queued.
    pub notify: Arc<Notify>,
    /// Credentials, roles and the audit trail.
    pub auth: Auth,
    pub metrics: Option<PrometheusHandle>,
    pub max_body_bytes: usize,
    pub max_attempts: i64,
    /// Stored DICOM instances.
    pub archive: Archive,
    pub upload_limits: UploadLimits,
    /// Estimated seconds of work a job may take (--job-budget-seconds).
    pub job_budget_seconds: f64,
    /// The DIMSE listener, when `--dicom-listen` is set.
    pub dicom: Option<ScpStatus>,
    /// Finished analyses' responses, ready to send.
    pub results: Arc<ResultCache>,
    /// Where clients reach the service (`--public-url`), for the Retrieve
    /// URLs of DICOMweb answers; None: the request's Host header.
    pub public_url: Option<String>,
    /// Whether `--listen` serves HTTPS (the scheme of Retrieve URLs
    /// without `--public-url`).
    pub https: bool,
}
