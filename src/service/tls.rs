//! TLS: the crypto provider every TLS use of the service shares, the
//! HTTPS listener's certificate, reloaded when its files change, and the
//! DICOM TLS configurations.

use std::path::{Path, PathBuf};
use std::sync::{Arc, RwLock};
use std::time::Duration;

use rustls::ServerConfig;
use rustls::crypto::CryptoProvider;
use rustls_pki_types::pem::PemObject;
use rustls_pki_types::{CertificateDer, PrivateKeyDer};

/// *ring*'s provider: pure Rust and assembly, so the build needs no cmake
/// or C toolchain beyond cc. rustls deprecates it for lacking post-quantum
/// key exchange (X25519MLKEM768); the classical groups it offers (X25519,
/// P-256, P-384) are what the hospital clients and DCMTK negotiate today.
#[allow(deprecated)]
pub fn provider() -> Arc<CryptoProvider> {
    Arc::new(rustls::crypto::ring::default_provider())
}

/// A certificate or key that cannot be served.
#[derive(Debug, thiserror::Error)]
pub enum TlsError {
    #[error("cannot read {what} {path}: {error}")]
    Read {
        what: &'static str,
        path: String,
        error: std::io::Error,
    },
    #[error("{what} {path} is not PEM of the kind expected: {error}")]
    Pem {
        what: &'static str,
        path: String,
        error: String,
    },
    #[error("the certificate file {0} holds no certificate")]
    NoCertificate(String),
    #[error("the certificate {cert} and the key {key} do not fit together: {error}")]
    Mismatch {
        cert: String,
        key: String,
        error: rustls::Error,
    },
    #[error("the CA certificates cannot check peers: {0}")]
    Verifier(String),
}

/// The certificate chain (leaf first) and the private key, from PEM files.
pub fn read_identity(
    cert: &Path,
    key: &Path,
) -> Result<(Vec<CertificateDer<'static>>, PrivateKeyDer<'static>), TlsError> {
    let read = |what, path: &Path| {
        std::fs::read(path).map_err(|error| TlsError::Read {
            what,
            path: path.display().to_string(),
            error,
        })
    };
    let pem_error = |what, path: &Path, error: rustls_pki_types::pem::Error| TlsError::Pem {
        what,
        path: path.display().to_string(),
        error: error.to_string(),
    };
    let cert_pem = read("the certificate file", cert)?;
    let chain = CertificateDer::pem_slice_iter(&cert_pem)
        .collect::<Result<Vec<_>, _>>()
        .map_err(|e| pem_error("the certificate file", cert, e))?;
    if chain.is_empty() {
        return Err(TlsError::NoCertificate(cert.display().to_string()));
    }
    let key_pem = read("the key file", key)?;
    let key_der =
        PrivateKeyDer::from_pem_slice(&key_pem).map_err(|e| pem_error("the key file", key, e))?;
    Ok((chain, key_der))
}

/// A server configuration: TLS 1.2 and 1.3, HTTP/1.1 by ALPN.
pub fn server_config(cert: &Path, key: &Path) -> Result<Arc<ServerConfig>, TlsError> {
    let (chain, key_der) = read_identity(cert, key)?;
    let mismatch = |error| TlsError::Mismatch {
        cert: cert.display().to_string(),
        key: key.display().to_string(),
        error,
    };
    let mut config = ServerConfig::builder_with_provider(provider())
        .with_protocol_versions(&[&rustls::version::TLS13, &rustls::version::TLS12])
        .map_err(mismatch)?
        .with_no_client_auth()
        .with_single_cert(chain, key_der)
        .map_err(mismatch)?;
    config.alpn_protocols = vec![b"http/1.1".to_vec()];
    Ok(Arc::new(config))
}

/// The HTTPS listener's configuration, replaced when the certificate or
/// key file changes (checked every [`RELOAD_POLL`]) or on SIGHUP. A file
/// that does not load leaves the running configuration in place, logged.
#[derive(Clone)]
pub struct Reloading {
    current: Arc<RwLock<Arc<ServerConfig>>>,
    cert: PathBuf,
    key: PathBuf,
}

/// How often the certificate and key files are looked at.
pub const RELOAD_POLL: Duration = Duration::from_secs(1);

/// What identifies a file's version: its modification time and length.
fn stamp(path: &Path) -> Option<(std::time::SystemTime, u64)> {
    let m = std::fs::metadata(path).ok()?;
    Some((m.modified().ok()?, m.len()))
}

impl Reloading {
    /// Loads the files once: a server that cannot serve them does not start.
    pub fn load(cert: &Path, key: &Path) -> Result<Self, TlsError> {
        Ok(Self {
            current: Arc::new(RwLock::new(server_config(cert, key)?)),
            cert: cert.to_owned(),
            key: key.to_owned(),
        })
    }

    pub fn current(&self) -> Arc<ServerConfig> {
        match self.current.read() {
            Ok(c) => c.clone(),
            Err(poisoned) => poisoned.into_inner().clone(),
        }
    }

    fn reload(&self, why: &str) {
        match server_config(&self.cert, &self.key) {
            Ok(config) => {
                match self.current.write() {
                    Ok(mut c) => *c = config,
                    Err(poisoned) => *poisoned.into_inner() = config,
                }
                tracing::info!(cert = %self.cert.display(), why, "TLS certificate reloaded");
            }
            Err(e) => {
                tracing::error!(error = %e, why, "TLS certificate not reloaded; the previous one is served");
            }
        }
    }

    /// Watches the files and SIGHUP until `stop` changes.
    pub async fn watch(self, mut stop: tokio::sync::watch::Receiver<Option<std::time::Instant>>) {
        #[cfg(unix)]
        let mut hup = tokio::signal::unix::signal(tokio::signal::unix::SignalKind::hangup())
            .map_err(|e| tracing::warn!(error = %e, "SIGHUP handler not installed"))
            .ok();
        let mut seen = (stamp(&self.cert), stamp(&self.key));
        loop {
            #[cfg(unix)]
            let hangup = async {
                match hup.as_mut() {
                    Some(s) => {
                        s.recv().await;
                    }
                    None => std::future::pending::<()>().await,
                }
            };
            #[cfg(not(unix))]
            let hangup = std::future::pending::<()>();
            tokio::select! {
                () = hangup => {
                    seen = (stamp(&self.cert), stamp(&self.key));
                    self.reload("SIGHUP");
                }
                () = tokio::time::sleep(RELOAD_POLL) => {
                    let now = (stamp(&self.cert), stamp(&self.key));
                    if now != seen {
                        seen = now;
                        self.reload("the certificate or key file changed");
                    }
                }
                _ = stop.changed() => return,
            }
        }
    }
}

/// DICOM TLS (PS3.15 B.1): the certificates of `--dicom-tls-cert`,
/// `--dicom-tls-key` and `--dicom-tls-ca`, for the DIMSE listener and for
/// `tls://` report destinations.
#[derive(Debug, Clone)]
pub struct DicomTls {
    /// The listener's configuration, when a certificate and key are given;
    /// with a CA, a client certificate it signed is required.
    pub server: Option<Arc<ServerConfig>>,
    /// The configuration for sending: peers are checked against the CA
    /// (None without one); our certificate is presented when given.
    pub client: Option<Arc<rustls::ClientConfig>>,
}

/// The CA certificates of a PEM file, as a root store.
pub fn read_roots(ca: &Path) -> Result<Arc<rustls::RootCertStore>, TlsError> {
    let what = "the CA file";
    let pem = std::fs::read(ca).map_err(|error| TlsError::Read {
        what,
        path: ca.display().to_string(),
        error,
    })?;
    let certs = CertificateDer::pem_slice_iter(&pem)
        .collect::<Result<Vec<_>, _>>()
        .map_err(|e| TlsError::Pem {
            what,
            path: ca.display().to_string(),
            error: e.to_string(),
        })?;
    if certs.is_empty() {
        return Err(TlsError::NoCertificate(ca.display().to_string()));
    }
    let mut roots = rustls::RootCertStore::empty();
    for cert in certs {
        roots.add(cert).map_err(|e| TlsError::Pem {
            what,
            path: ca.display().to_string(),
            error: e.to_string(),
        })?;
    }
    Ok(Arc::new(roots))
}

impl DicomTls {
    /// Loads the files once: a server that cannot use them does not start.
    pub fn load(
        cert: Option<&Path>,
        key: Option<&Path>,
        ca: Option<&Path>,
    ) -> Result<Self, TlsError> {
        let roots = ca.map(read_roots).transpose()?;
        let identity = match (cert, key) {
            (Some(c), Some(k)) => Some((c, k, read_identity(c, k)?)),
            _ => None,
        };
        let versions: &[&rustls::SupportedProtocolVersion] =
            &[&rustls::version::TLS13, &rustls::version::TLS12];
        let server = match &identity {
            None => None,
            Some((c, k, (chain, key_der))) => {
                let mismatch = |error| TlsError::Mismatch {
                    cert: c.display().to_string(),
                    key: k.display().to_string(),
                    error,
                };
                let builder = ServerConfig::builder_with_provider(provider())
                    .with_protocol_versions(versions)
                    .map_err(mismatch)?;
                let builder = match &roots {
                    Some(r) => builder.with_client_cert_verifier(
                        rustls::server::WebPkiClientVerifier::builder_with_provider(
                            r.clone(),
                            provider(),
                        )
                        .build()
                        .map_err(|e| TlsError::Verifier(e.to_string()))?,
                    ),
                    None => builder.with_no_client_auth(),
                };
                let config = builder
                    .with_single_cert(chain.clone(), key_der.clone_key())
                    .map_err(mismatch)?;
                Some(Arc::new(config))
            }
        };
        let client = match &roots {
            None => None,
            Some(r) => {
                let builder = rustls::ClientConfig::builder_with_provider(provider())
                    .with_protocol_versions(versions)
                    .map_err(|e| TlsError::Verifier(e.to_string()))?
                    .with_root_certificates(r.clone());
                let config = match &identity {
                    Some((c, k, (chain, key_der))) => builder
                        .with_client_auth_cert(chain.clone(), key_der.clone_key())
                        .map_err(|error| TlsError::Mismatch {
                            cert: c.display().to_string(),
                            key: k.display().to_string(),
                            error,
                        })?,
                    None => builder.with_no_client_auth(),
                };
                Some(Arc::new(config))
            }
        };
        Ok(Self { server, client })
    }
}
