//! The HTTP service: storage, queue and API around the engine.

pub mod audit;
pub mod config;
pub mod delivery;
pub(crate) mod dicom_json;
pub mod dicomweb;
pub mod dimse;
pub(crate) mod error;
pub mod http;
pub mod jobs;
pub(crate) mod multipart;
pub(crate) mod state;
pub mod storage;
pub mod tls;

use std::sync::Arc;
use std::time::{Duration, Instant};

use anyhow::{Context, Result, bail};
use metrics_exporter_prometheus::{Matcher, PrometheusBuilder, PrometheusHandle};
use tokio::sync::{Notify, watch};

use config::{LogFormat, ServeConfig};
use state::AppState;
use storage::store::Store;

pub fn init_logging(format: LogFormat) {
    let filter = tracing_subscriber::EnvFilter::try_from_default_env()
        .unwrap_or_else(|_| tracing_subscriber::EnvFilter::new("info,sqlx=warn"));
    // Colour codes only on a terminal: in a journal or a file they are noise.
    let ansi = std::io::IsTerminal::is_terminal(&std::io::stderr());
    let builder = tracing_subscriber::fmt()
        .with_env_filter(filter)
        .with_ansi(ansi)
        .with_writer(std::io::stderr);
    let _ = match format {
        LogFormat::Text => builder.try_init(),
        LogFormat::Json => builder.json().flatten_event(true).try_init(),
    };
}

fn install_metrics() -> Option<PrometheusHandle> {
    let buckets = [
        0.001, 0.005, 0.01, 0.025, 0.05, 0.1, 0.25, 0.5, 1.0, 2.5, 5.0, 10.0, 30.0, 60.0, 300.0,
    ];
    PrometheusBuilder::new()
        .set_buckets_for_metric(Matcher::Suffix("_seconds".to_owned()), &buckets)
        .ok()?
        .install_recorder()
        .map_err(|e| tracing::warn!(error = %e, "metrics recorder not installed"))
        .ok()
}

/// Installs the SIGINT/SIGTERM handlers now and returns the future that
/// resolves on either. Installing them before "listening" is logged closes
/// the window in which a supervisor's SIGTERM would kill the process
/// outright instead of starting the graceful shutdown.
fn shutdown_signal() -> impl std::future::Future<Output = ()> {
    #[cfg(unix)]
    let term = tokio::signal::unix::signal(tokio::signal::unix::SignalKind::terminate())
        .map_err(|e| tracing::warn!(error = %e, "SIGTERM handler not installed"))
        .ok();
    async move {
        let ctrl_c = async {
            let _ = tokio::signal::ctrl_c().await;
        };
        #[cfg(unix)]
        let term = async move {
            match term {
                Some(mut s) => {
                    s.recv().await;
                }
                None => std::future::pending::<()>().await,
            }
        };
        #[cfg(not(unix))]
        let term = std::future::pending::<()>();
        tokio::select! {
            _ = ctrl_c => {}
            _ = term => {}
        }
    }
}

/// Binds the DIMSE listener (before the HTTP one, so that its address is
/// logged first).
async fn bind_dicom(
    config: &ServeConfig,
    addr: std::net::SocketAddr,
    archive: storage::archive::Archive,
    audit: audit::Audit,
    tls: Option<Arc<rustls::ServerConfig>>,
) -> Result<dimse::ScpListener> {
    let ae_title = dimse::check_ae_title(&config.ae_title)?;
    let allow = dimse::AllowList::resolve(&config.dicom_allow).await?;
    let scp = dimse::ScpConfig {
        ae_title: ae_title.clone(),
        allow: Arc::new(allow),
        max_associations: config.dicom_max_associations.max(1),
        max_pdu_bytes: config.dicom_max_pdu_bytes,
        max_object_bytes: config.dicom_max_object_bytes,
        idle_timeout: Duration::from_secs(config.dicom_idle_timeout_seconds.max(1)),
        association_timeout: Duration::from_secs(config.dicom_association_timeout_seconds.max(1)),
        tls,
    };
    let allowed = scp.allow.describe();
    let listener = dimse::ScpListener::bind(addr, scp, archive, audit)
        .await
        .with_context(|| format!("cannot listen for DICOM on {addr}"))?;
    let status = listener.status()?;
    let (bound, tls) = (status.addr, status.tls());
    tracing::info!(addr = %bound, ae_title, allowed, tls, "dicom listening");
    Ok(listener)
}

/// Keeps the shared store's "arriving" stamps of this server's transfers
/// renewed (and clears ended ones) until shutdown.
async fn renew_arrivals(
    archive: storage::archive::Archive,
    mut shutdown: watch::Receiver<Option<Instant>>,
) {
    loop {
        if let Err(e) = archive.renew_arrivals().await {
            tracing::warn!(error = %e, "cannot renew the arriving studies' stamps");
        }
        tokio::select! {
            _ = tokio::time::sleep(storage::archive::ARRIVING_RENEW) => {}
            _ = shutdown.changed() => return,
        }
    }
}

/// Runs the server until SIGTERM or Ctrl-C.
pub async fn serve(config: ServeConfig) -> Result<()> {
    init_logging(config.log_format);
    let trusted_proxies = http::forwarded::TrustedProxies::parse(&config.trusted_proxies)?;
    let mut auth = http_auth(&config).await?;
    if !auth.is_on() && !config.listen.ip().is_loopback() {
        bail!(
            "refusing to listen on {} without API tokens: patient data must not be served unauthenticated \
             beyond loopback; set CTAFLOW_API_TOKENS (or --api-tokens / --api-tokens-file, or --jwt-issuer), or listen on 127.0.0.1",
            config.listen
        );
    }
    let mut destinations = delivery::parse_all(
        &config.report_destination,
        config.report_destinations_file.as_deref(),
    )?;
    let dicom_tls = dicom_tls(&config)?;
    delivery::with_tls(&mut destinations, dicom_tls.client.as_ref())?;
    let (store, archive) = open_storage(&config, &destinations).await?;
    auth.index = Some(archive.clone());
    let dicom = match config.dicom_listen {
        Some(addr) => {
            let audit = auth.audit.clone();
            let tls = dicom_tls.server.clone();
            Some(bind_dicom(&config, addr, archive.clone(), audit, tls).await?)
        }
        None => None,
    };
    let notify = Arc::new(Notify::new());
    let state = AppState {
        dicom: dicom.as_ref().map(|l| l.status()).transpose()?,
        store: store.clone(),
        notify: notify.clone(),
        auth: auth.clone(),
        metrics: install_metrics(),
        max_body_bytes: config.max_body_bytes,
        max_attempts: config.max_attempts.max(1),
        archive,
        upload_limits: storage::upload::UploadLimits {
            max_upload_bytes: config.max_upload_bytes,
            max_zip_entries: config.max_zip_entries,
            max_stow_parts: config.max_stow_parts.max(1),
            max_zip_uncompressed_bytes: config.max_zip_uncompressed_bytes,
            max_zip_ratio: config.max_zip_ratio,
        },
        job_budget_seconds: config.job_budget_seconds,
        // About fifty finished study analyses, in every coding asked for.
        // A change made through another server shows within a second.
        results: Arc::new(http::result_cache::ResultCache::new(
            64 << 20,
            std::time::Duration::from_secs(1),
        )),
        public_url: config
            .public_url
            .as_deref()
            .map(dicomweb::check_public_url)
            .transpose()?,
        https: config.tls_cert.is_some(),
    };
    let http = http::HttpOptions {
        request_timeout: Duration::from_secs(config.request_timeout_seconds.max(1)),
        upload_timeout: Duration::from_secs(config.upload_timeout_seconds.max(1)),
        cors_origins: config.cors_origins.clone(),
        min_upload_bytes_per_second: config.min_upload_bytes_per_second,
        trusted_proxies,
    };
    let app = http::router(state.clone(), &http);
    let tls = match (&config.tls_cert, &config.tls_key) {
        (Some(cert), Some(key)) => Some(tls::Reloading::load(cert, key)?),
        _ => None,
    };
    let listener = tokio::net::TcpListener::bind(config.listen)
        .await
        .with_context(|| format!("cannot listen on {}", config.listen))?;
    let addr = listener.local_addr()?;
    let stop = shutdown_signal();
    let scheme = if tls.is_some() { "https" } else { "http" };
    tracing::info!(%addr, scheme, workers = config.workers(), data_dir = %config.data_dir.display(), auth = auth.is_on(), audit = auth.audit.is_on(), "listening");

    let (shutdown_tx, shutdown_rx) = watch::channel::<Option<Instant>>(None);
    let mut pool = start_background(
        &config,
        state,
        notify,
        dicom,
        destinations,
        shutdown_rx.clone(),
    );
    if let Some(tls) = &tls {
        pool.spawn(tls.clone().watch(shutdown_rx));
    }
    let grace = Duration::from_secs(config.shutdown_grace_seconds);
    let signal = async move {
        stop.await;
        tracing::info!(
            grace_seconds = grace.as_secs(),
            "shutting down: no new jobs or associations, running ones get the grace period"
        );
        let _ = shutdown_tx.send(Some(Instant::now() + grace));
    };
    let limits = http::listen::ConnectionLimits {
        max_connections: config.max_connections.max(1),
        max_connections_per_ip: config.max_connections_per_ip.max(1),
        header_read_timeout: Duration::from_secs(config.header_read_timeout_seconds.max(1)),
    };
    http::listen::serve(listener, app, limits, tls, signal).await;
    while pool.join_next().await.is_some() {}
    store.close().await;
    tracing::info!("stopped");
    Ok(())
}

/// The DICOM TLS configurations; a CA without a certificate on a DIMSE
/// listener would leave it plain while it looks secured: refused.
fn dicom_tls(config: &ServeConfig) -> Result<tls::DicomTls> {
    if config.dicom_listen.is_some()
        && config.dicom_tls_ca.is_some()
        && config.dicom_tls_cert.is_none()
    {
        bail!(
            "--dicom-tls-ca without --dicom-tls-cert and --dicom-tls-key would leave the DICOM \
             listener plain: give the listener's certificate and key too"
        );
    }
    Ok(tls::DicomTls::load(
        config.dicom_tls_cert.as_deref(),
        config.dicom_tls_key.as_deref(),
        config.dicom_tls_ca.as_deref(),
    )?)
}

/// The credentials accepted (static tokens, JWTs) and the audit trail.
async fn http_auth(config: &ServeConfig) -> Result<http::auth::Auth> {
    let file = config.tokens_file()?;
    let file_name = config
        .api_tokens_file
        .as_ref()
        .map(|p| p.display().to_string())
        .unwrap_or_default();
    let tokens = http::auth::Tokens::parse(
        &config.api_tokens,
        file.as_deref().map(|t| (file_name.as_str(), t)),
    )?;
    let jwt = match (&config.jwt_issuer, &config.jwt_audience, &config.jwt_jwks) {
        (Some(iss), Some(aud), Some(jwks)) => Some(Arc::new(
            http::auth::JwtVerifier::new(iss, aud, jwks).await?,
        )),
        _ => None,
    };
    let audit = match &config.audit_log {
        Some(target) => {
            std::fs::create_dir_all(&config.data_dir).with_context(|| {
                format!(
                    "cannot create the data directory {}",
                    config.data_dir.display()
                )
            })?;
            audit::Audit::open(target, &config.data_dir)?
        }
        None => audit::Audit::off(),
    };
    Ok(http::auth::Auth {
        tokens,
        jwt,
        audit,
        index: None,
    })
}

/// The store (migrated on open) and the instance archive beside it.
async fn open_storage(
    config: &ServeConfig,
    destinations: &[delivery::Destination],
) -> Result<(Store, storage::Archive)> {
    let store = Store::connect(&config.data_dir, config.database_url.as_deref())
        .await
        .with_context(|| match &config.database_url {
            None => format!("cannot open the store in {}", config.data_dir.display()),
            Some(_) => "cannot open the store in the PostgreSQL database of --database-url".into(),
        })?
        .with_deliveries(storage::store::DeliveryPlan {
            destinations: destinations.iter().map(|d| d.name().to_owned()).collect(),
            max_attempts: config.report_max_attempts.max(1),
        });
    let archive = storage::archive::Archive::open(&store, &config.data_dir)
        .with_context(|| {
            format!(
                "cannot open the instance archive in {}",
                config.data_dir.display()
            )
        })?
        .with_corrections(storage::archive::Corrections {
            overwrite: config.overwrite_instances,
            keep_replaced: config.replaced_instances == config::ReplacedInstances::Keep,
        });
    Ok((store, archive))
}

/// The tasks beside the HTTP listener: the queue's workers, the automatic
/// analysis, the DIMSE listener, the arrivals' renewal and the outbox. Each
/// stops when `shutdown` carries a deadline.
fn start_background(
    config: &ServeConfig,
    state: AppState,
    notify: Arc<Notify>,
    dicom: Option<dimse::ScpListener>,
    destinations: Vec<delivery::Destination>,
    shutdown: watch::Receiver<Option<Instant>>,
) -> tokio::task::JoinSet<()> {
    let mut pool = jobs::queue::start(
        state.store.clone(),
        notify,
        jobs::queue::QueueConfig {
            workers: config.workers(),
            archive: state.archive.clone(),
            lease: Duration::from_secs(config.lease_seconds.max(1)),
            job_timeout: Duration::from_secs(config.job_timeout_seconds.max(1)),
        },
        shutdown.clone(),
    );
    if config.auto_analyze_after_seconds > 0 {
        pool.spawn(jobs::auto::run(
            state.clone(),
            Duration::from_secs(config.auto_analyze_after_seconds),
            shutdown.clone(),
        ));
    }
    if let Some(listener) = dicom {
        pool.spawn(listener.run(shutdown.clone()));
    }
    pool.spawn(renew_arrivals(state.archive.clone(), shutdown.clone()));
    // The outbox runs even without destinations now: rows of a former
    // configuration are worked (and fail, naming the missing destination).
    pool.spawn(delivery::outbox::run(
        state.store.clone(),
        state.archive.clone(),
        destinations,
        delivery::outbox::OutboxConfig {
            timeout: Duration::from_secs(config.report_timeout_seconds.max(1)),
            retry_base: Duration::from_secs(config.report_retry_seconds.max(1)),
            max_backoff: Duration::from_secs(3600),
            poll: Duration::from_millis(500),
        },
        shutdown,
    ));
    pool
}
