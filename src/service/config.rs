//! `ctaflow serve` settings: every flag has an environment twin.

use std::net::SocketAddr;
use std::path::PathBuf;

use clap::{Args, ValueEnum};

#[derive(Debug, Clone, Copy, PartialEq, Eq, ValueEnum)]
pub enum LogFormat {
    Text,
    Json,
}

#[derive(Debug, Clone, Copy, PartialEq, Eq, ValueEnum)]
pub enum ReplacedInstances {
    Keep,
    Remove,
}

#[derive(Debug, Clone, Args)]
pub struct ServeConfig {
    /// Address to listen on; port 0 picks a free port (the bound address is logged).
    #[arg(long, env = "CTAFLOW_LISTEN", default_value = "127.0.0.1:8080")]
    pub listen: SocketAddr,
    /// A PEM file of the HTTPS certificate chain (leaf first); with
    /// --tls-key, --listen serves HTTPS only (TLS 1.2 and 1.3). A changed
    /// file is picked up within a second, or at once on SIGHUP.
    #[arg(long, env = "CTAFLOW_TLS_CERT", requires = "tls_key")]
    pub tls_cert: Option<PathBuf>,
    /// The PEM file of the certificate's private key (PKCS#8, PKCS#1 or SEC1).
    #[arg(long, env = "CTAFLOW_TLS_KEY", requires = "tls_cert")]
    pub tls_key: Option<PathBuf>,
    /// Where clients reach the service, e.g. https://ctaflow.hospital.lan
    /// behind a proxy: the base of the Retrieve URLs in DICOMweb answers.
    /// Without it, the request's Host header and this listener's scheme
    /// (forwarded headers are not taken from clients).
    #[arg(long, env = "CTAFLOW_PUBLIC_URL")]
    pub public_url: Option<String>,
    /// Proxies (addresses or CIDR blocks, comma-separated) whose
    /// X-Forwarded-For and X-Forwarded-Proto are believed: the audit
    /// trail's client address and the Retrieve URLs' scheme follow them.
    /// From any other peer those headers are ignored.
    #[arg(long, env = "CTAFLOW_TRUSTED_PROXIES", value_delimiter = ',')]
    pub trusted_proxies: Vec<String>,
    /// Where the stored studies (and the SQLite database, the default
    /// store) live; servers sharing one PostgreSQL share this directory.
    #[arg(long, env = "CTAFLOW_DATA_DIR", default_value = "./data")]
    pub data_dir: PathBuf,
    /// A `postgres://` URL: the index, the queue and the results in that
    /// PostgreSQL database, which several servers may share (with one
    /// data directory). Default: SQLite under the data directory.
    #[arg(long, env = "CTAFLOW_DATABASE_URL", hide_env_values = true)]
    pub database_url: Option<String>,
    /// Analysis workers; default: the number of cores. 0 serves the API
    /// only (another server's workers drain the shared queue).
    #[arg(long, env = "CTAFLOW_WORKERS")]
    pub workers: Option<usize>,
    /// Comma-separated bearer tokens. Without any, the server listens on loopback only.
    #[arg(
        long,
        env = "CTAFLOW_API_TOKENS",
        value_delimiter = ',',
        hide_env_values = true
    )]
    pub api_tokens: Vec<String>,
    /// A file with one bearer token per line (# comments allowed), each
    /// optionally followed by its roles: `TOKEN read,write`. A line
    /// without roles holds all three (read, write, admin).
    #[arg(long, env = "CTAFLOW_API_TOKENS_FILE")]
    pub api_tokens_file: Option<PathBuf>,
    /// The OpenID Connect issuer whose bearer JWTs are accepted (their
    /// `iss`); with --jwt-audience and --jwt-jwks.
    #[arg(long, env = "CTAFLOW_JWT_ISSUER", requires_all = ["jwt_audience", "jwt_jwks"])]
    pub jwt_issuer: Option<String>,
    /// The audience a JWT must name in `aud` (this service's client id).
    #[arg(long, env = "CTAFLOW_JWT_AUDIENCE", requires = "jwt_issuer")]
    pub jwt_audience: Option<String>,
    /// The issuer's JSON Web Key Set: a file, or an https URL (plain http
    /// from loopback only), re-read when a token names an unknown key.
    #[arg(long, env = "CTAFLOW_JWT_JWKS", requires = "jwt_issuer")]
    pub jwt_jwks: Option<String>,
    /// The audit trail: a file (JSON lines, appended, synced before each
    /// answer) or `-` for stderr. Off when not set.
    #[arg(long, env = "CTAFLOW_AUDIT_LOG")]
    pub audit_log: Option<String>,
    /// Largest accepted JSON or CSV request body, bytes.
    #[arg(long, env = "CTAFLOW_MAX_BODY_BYTES", default_value_t = 16 * 1024 * 1024)]
    pub max_body_bytes: usize,
    #[arg(long, env = "CTAFLOW_LOG_FORMAT", value_enum, default_value_t = LogFormat::Text)]
    pub log_format: LogFormat,
    /// Largest accepted upload (a zip, a form, a STOW-RS request), bytes.
    #[arg(long, env = "CTAFLOW_MAX_UPLOAD_BYTES", default_value_t = 8 << 30)]
    pub max_upload_bytes: u64,
    /// Most entries a zip may have.
    #[arg(long, env = "CTAFLOW_MAX_ZIP_ENTRIES", default_value_t = 100_000)]
    pub max_zip_entries: usize,
    /// Most parts one STOW-RS request may have; more get 413.
    #[arg(long, env = "CTAFLOW_MAX_STOW_PARTS", default_value_t = 100_000)]
    pub max_stow_parts: usize,
    /// Most bytes a zip's entries may expand to (zip bombs stop here).
    #[arg(long, env = "CTAFLOW_MAX_ZIP_UNCOMPRESSED_BYTES", default_value_t = 16 << 30)]
    pub max_zip_uncompressed_bytes: u64,
    /// Most a zip entry larger than 1 MiB may expand over its compressed
    /// size; a more compressed entry is refused as a zip bomb.
    #[arg(long, env = "CTAFLOW_MAX_ZIP_RATIO", default_value_t = 200)]
    pub max_zip_ratio: u64,
    /// Seconds an upload may take before it is answered 408.
    #[arg(long, env = "CTAFLOW_UPLOAD_TIMEOUT_SECONDS", default_value_t = 3600)]
    pub upload_timeout_seconds: u64,
    /// Analyse a study automatically once no instance has arrived for this
    /// many seconds (0: only on request).
    #[arg(long, env = "CTAFLOW_AUTO_ANALYZE_AFTER_SECONDS", default_value_t = 0)]
    pub auto_analyze_after_seconds: u64,
    /// A corrected instance (a stored SOP Instance UID with other bytes)
    /// replaces the stored one, and analyses of its study are marked stale;
    /// off: it is refused as a conflict (STOW-RS Failure Reason 0111).
    #[arg(long, env = "CTAFLOW_OVERWRITE_INSTANCES", default_value_t = false)]
    pub overwrite_instances: bool,
    /// What becomes of a replaced instance's file: `keep` moves it under
    /// `<data dir>/replaced/`, `remove` deletes it.
    #[arg(long, env = "CTAFLOW_REPLACED_INSTANCES", value_enum, default_value_t = ReplacedInstances::Keep)]
    pub replaced_instances: ReplacedInstances,
    /// Seconds a request may take before it is answered 408.
    #[arg(long, env = "CTAFLOW_REQUEST_TIMEOUT_SECONDS", default_value_t = 30)]
    pub request_timeout_seconds: u64,
    /// Origins allowed by CORS (comma-separated); none: CORS off.
    #[arg(long, env = "CTAFLOW_CORS_ORIGINS", value_delimiter = ',')]
    pub cors_origins: Vec<String>,
    /// Seconds a worker's claim on a job lasts without a heartbeat; a job
    /// whose worker died is taken up again after this.
    #[arg(long, env = "CTAFLOW_LEASE_SECONDS", default_value_t = 30)]
    pub lease_seconds: u64,
    /// Attempts before a job whose worker keeps dying is failed.
    #[arg(long, env = "CTAFLOW_MAX_ATTEMPTS", default_value_t = 3)]
    pub max_attempts: i64,
    /// Open connections at most; more are answered 503 and closed at once.
    #[arg(long, env = "CTAFLOW_MAX_CONNECTIONS", default_value_t = 1024)]
    pub max_connections: usize,
    /// Open connections from one client address at most.
    #[arg(long, env = "CTAFLOW_MAX_CONNECTIONS_PER_IP", default_value_t = 256)]
    pub max_connections_per_ip: usize,
    /// Seconds a connection has to deliver a complete request header, from
    /// its opening or its previous response (also the keep-alive idle time).
    #[arg(
        long,
        env = "CTAFLOW_HEADER_READ_TIMEOUT_SECONDS",
        default_value_t = 10
    )]
    pub header_read_timeout_seconds: u64,
    /// Slowest accepted upload, bytes per second averaged over 10 s
    /// windows; a slower one is cut with 408 (0: no minimum).
    #[arg(
        long,
        env = "CTAFLOW_MIN_UPLOAD_BYTES_PER_SECOND",
        default_value_t = 1024
    )]
    pub min_upload_bytes_per_second: u64,
    /// Estimated seconds of computation a queued analysis may need; requests
    /// estimated above it are refused with 422 before they are queued.
    #[arg(long, env = "CTAFLOW_JOB_BUDGET_SECONDS", default_value_t = 60.0)]
    pub job_budget_seconds: f64,
    /// Seconds a job may run; then it is stopped and fails saying so.
    #[arg(long, env = "CTAFLOW_JOB_TIMEOUT_SECONDS", default_value_t = 600)]
    pub job_timeout_seconds: u64,
    /// Seconds running jobs get to finish on SIGTERM before they are re-queued.
    #[arg(long, env = "CTAFLOW_SHUTDOWN_GRACE_SECONDS", default_value_t = 30)]
    pub shutdown_grace_seconds: u64,
    /// Address of the DICOM (DIMSE) C-ECHO / C-STORE listener, e.g.
    /// 0.0.0.0:11112; off when not set. Port 0 picks a free port (logged).
    #[arg(long, env = "CTAFLOW_DICOM_LISTEN")]
    pub dicom_listen: Option<SocketAddr>,
    /// Our AE title: associations calling another one are refused.
    #[arg(long, env = "CTAFLOW_AE_TITLE", default_value = "CTAFLOW")]
    pub ae_title: String,
    /// Calling AE titles and hosts allowed to associate, as AE_TITLE@host
    /// (comma-separated); when not set, loopback callers only.
    #[arg(long, env = "CTAFLOW_DICOM_ALLOW", value_delimiter = ',')]
    pub dicom_allow: Vec<String>,
    /// A PEM file of the DICOM TLS certificate chain (leaf first); with
    /// --dicom-tls-key, the DIMSE listener speaks TLS only (TLS 1.2 and
    /// 1.3), and the certificate is presented to `tls://` destinations.
    #[arg(long, env = "CTAFLOW_DICOM_TLS_CERT", requires = "dicom_tls_key")]
    pub dicom_tls_cert: Option<PathBuf>,
    /// The PEM file of the DICOM TLS certificate's private key.
    #[arg(long, env = "CTAFLOW_DICOM_TLS_KEY", requires = "dicom_tls_cert")]
    pub dicom_tls_key: Option<PathBuf>,
    /// A PEM file of the CA certificates DICOM TLS peers are checked
    /// against: callers of the listener must present a certificate one of
    /// them signed, and `tls://` destinations' certificates must chain to one.
    #[arg(long, env = "CTAFLOW_DICOM_TLS_CA")]
    pub dicom_tls_ca: Option<PathBuf>,
    /// Associations served at once; more are refused (local limit exceeded).
    #[arg(long, env = "CTAFLOW_DICOM_MAX_ASSOCIATIONS", default_value_t = 16)]
    pub dicom_max_associations: usize,
    /// Largest PDU accepted from a DICOM peer, bytes (4096 to 16 MiB).
    #[arg(long, env = "CTAFLOW_DICOM_MAX_PDU_BYTES", default_value_t = 262_144,
          value_parser = clap::value_parser!(u32).range(4096..=16 * 1024 * 1024))]
    pub dicom_max_pdu_bytes: u32,
    /// Largest object one C-STORE may carry, bytes.
    #[arg(long, env = "CTAFLOW_DICOM_MAX_OBJECT_BYTES", default_value_t = 2 << 30)]
    pub dicom_max_object_bytes: u64,
    /// Seconds a DICOM association may stay silent before it is aborted.
    #[arg(long, env = "CTAFLOW_DICOM_IDLE_TIMEOUT_SECONDS", default_value_t = 60)]
    pub dicom_idle_timeout_seconds: u64,
    /// Seconds a DICOM association may last at most.
    #[arg(
        long,
        env = "CTAFLOW_DICOM_ASSOCIATION_TIMEOUT_SECONDS",
        default_value_t = 3600
    )]
    pub dicom_association_timeout_seconds: u64,
    /// Where each finished study analysis' reports (SR and Encapsulated
    /// PDF) are sent: `[NAME=]URL` of a STOW-RS studies endpoint (http), or
    /// `[NAME=]AET@host:port` of a DIMSE peer (`tls://AET@host:port` over
    /// DICOM TLS, checked against --dicom-tls-ca). Repeatable.
    #[arg(long, env = "CTAFLOW_REPORT_DESTINATIONS", value_delimiter = ',')]
    pub report_destination: Vec<String>,
    /// A JSON file of destinations with headers, e.g.
    /// `[{"name": "pacs", "stow_rs": "http://pacs/dicom-web/studies", "headers": {"Authorization": "Basic ..."}}]`.
    #[arg(long, env = "CTAFLOW_REPORT_DESTINATIONS_FILE")]
    pub report_destinations_file: Option<PathBuf>,
    /// Attempts per report delivery before it is marked failed.
    #[arg(long, env = "CTAFLOW_REPORT_MAX_ATTEMPTS", default_value_t = 10)]
    pub report_max_attempts: i64,
    /// Seconds before the first retry of a failed delivery; doubled after
    /// each failure, at most an hour.
    #[arg(long, env = "CTAFLOW_REPORT_RETRY_SECONDS", default_value_t = 30)]
    pub report_retry_seconds: u64,
    /// Seconds one delivery request may take.
    #[arg(long, env = "CTAFLOW_REPORT_TIMEOUT_SECONDS", default_value_t = 60)]
    pub report_timeout_seconds: u64,
}

impl ServeConfig {
    pub fn workers(&self) -> usize {
        self.workers
            .unwrap_or_else(|| std::thread::available_parallelism().map_or(1, |n| n.get()))
    }

    /// The token file's text, when one is configured.
    pub fn tokens_file(&self) -> anyhow::Result<Option<String>> {
        let Some(path) = &self.api_tokens_file else {
            return Ok(None);
        };
        std::fs::read_to_string(path)
            .map(Some)
            .map_err(|e| anyhow::anyhow!("cannot read the token file {}: {e}", path.display()))
    }
}
