//! Where reports go: the configured destinations and how each protocol
//! sends a set of DICOM objects. STOW-RS is here (`stow`); a DIMSE peer
//! (C-STORE) is a [`Destination::Dimse`] whose sender comes from the DIMSE
//! module's SCU.

pub(crate) mod dimse;
pub(crate) mod outbox;
pub(crate) mod reports;
pub(crate) mod stow;

use std::future::Future;
use std::path::Path;
use std::pin::Pin;

use serde::Deserialize;

#[derive(Debug, thiserror::Error)]
pub enum ConfigError {
    #[error("report destination '{0}': {1}")]
    Invalid(String, String),
    #[error("cannot read the report destinations file {0}: {1}")]
    File(String, String),
    #[error("two report destinations are named '{0}'")]
    Duplicate(String),
}

/// One configured destination. Its name identifies its deliveries across
/// restarts and configuration changes.
#[derive(Debug, Clone)]
pub enum Destination {
    /// A DICOMweb STOW-RS endpoint (e.g. `http://pacs/dicom-web/studies`),
    /// with headers sent on every request (e.g. Authorization).
    StowRs {
        name: String,
        url: reqwest::Url,
        headers: Vec<(String, String)>,
    },
    /// A DIMSE storage SCP; `tls://AET@host:port` speaks DICOM TLS.
    Dimse {
        name: String,
        ae_title: String,
        host: String,
        port: u16,
        tls: DimseTls,
    },
}

/// Whether a DIMSE destination speaks TLS, and with what configuration.
#[derive(Debug, Clone)]
pub enum DimseTls {
    Plain,
    /// `tls://`: the configuration is given by [`with_tls`] (the peer's
    /// certificate checked against `--dicom-tls-ca`).
    Tls(Option<std::sync::Arc<rustls::ClientConfig>>),
}

/// Gives the `tls://` destinations the DICOM TLS client configuration;
/// without one (no `--dicom-tls-ca`), a `tls://` destination is an error.
pub fn with_tls(
    destinations: &mut [Destination],
    client: Option<&std::sync::Arc<rustls::ClientConfig>>,
) -> Result<(), ConfigError> {
    for d in destinations {
        if let Destination::Dimse {
            name,
            tls: DimseTls::Tls(config),
            ..
        } = d
        {
            let Some(client) = client else {
                return Err(ConfigError::Invalid(
                    name.clone(),
                    "a tls:// destination needs --dicom-tls-ca to check the peer's certificate"
                        .into(),
                ));
            };
            *config = Some(client.clone());
        }
    }
    Ok(())
}

impl Destination {
    pub fn name(&self) -> &str {
        match self {
            Self::StowRs { name, .. } | Self::Dimse { name, .. } => name,
        }
    }
}

/// Why a delivery attempt failed (retried until the attempts run out).
#[derive(Debug, thiserror::Error)]
pub enum DeliveryError {
    #[error("{0}")]
    Transport(String),
    #[error("the destination answered {status}: {detail}")]
    Refused { status: u16, detail: String },
}

pub type SendFuture<'a> = Pin<Box<dyn Future<Output = Result<(), DeliveryError>> + Send + 'a>>;

/// Sends DICOM objects (Part 10 bytes) of one study to one destination.
pub trait Sender: Send + Sync {
    fn send<'a>(&'a self, study_uid: &'a str, objects: &'a [Vec<u8>]) -> SendFuture<'a>;
}

/// The sender for a destination.
pub fn sender(dest: &Destination, timeout: std::time::Duration) -> Box<dyn Sender> {
    match dest {
        Destination::StowRs { url, headers, .. } => {
            Box::new(stow::StowSender::new(url.clone(), headers.clone(), timeout))
        }
        Destination::Dimse {
            ae_title,
            host,
            port,
            tls,
            ..
        } => Box::new(dimse::DimseSender::new(ae_title, host, *port, tls, timeout)),
    }
}

/// `AET@host:port`, or `tls://AET@host:port`.
fn parse_dimse(name: &str, spec: &str) -> Result<Destination, ConfigError> {
    let bad = |why: &str| ConfigError::Invalid(name.to_owned(), why.to_owned());
    let (spec, tls) = match spec.strip_prefix("tls://") {
        Some(rest) => (rest, DimseTls::Tls(None)),
        None => (spec, DimseTls::Plain),
    };
    let (aet, addr) = spec
        .split_once('@')
        .ok_or_else(|| bad("a DIMSE peer is AET@host:port"))?;
    let (host, port) = addr
        .rsplit_once(':')
        .ok_or_else(|| bad("a DIMSE peer is AET@host:port"))?;
    let port: u16 = port
        .parse()
        .map_err(|_| bad("the port must be a number 1-65535"))?;
    let aet = aet.trim();
    if aet.is_empty()
        || aet.len() > 16
        || !aet.bytes().all(|b| (0x20..0x7f).contains(&b) && b != b'\\')
    {
        return Err(bad("the AE title must be 1-16 printable ASCII characters"));
    }
    if host.is_empty() || port == 0 {
        return Err(bad("a DIMSE peer is AET@host:port"));
    }
    Ok(Destination::Dimse {
        name: name.to_owned(),
        ae_title: aet.to_owned(),
        host: host.to_owned(),
        port,
        tls,
    })
}

fn parse_url(
    name: &str,
    url: &str,
    headers: Vec<(String, String)>,
) -> Result<Destination, ConfigError> {
    let bad = |why: String| ConfigError::Invalid(name.to_owned(), why);
    let url = reqwest::Url::parse(url).map_err(|e| bad(format!("not a URL: {e}")))?;
    if url.scheme() != "http" {
        return Err(bad(format!(
            "scheme '{}' is not supported: STOW-RS destinations are http:// (put a TLS proxy in front for https)",
            url.scheme()
        )));
    }
    for (k, v) in &headers {
        reqwest::header::HeaderName::from_bytes(k.as_bytes())
            .map_err(|_| bad(format!("'{k}' is not a valid header name")))?;
        reqwest::header::HeaderValue::from_str(v)
            .map_err(|_| bad(format!("the value of header '{k}' is not valid")))?;
    }
    Ok(Destination::StowRs {
        name: name.to_owned(),
        url,
        headers,
    })
}

/// A `--report-destination` value: `[NAME=]URL` (STOW-RS) or
/// `[NAME=][tls://]AET@host:port` (DIMSE); the name defaults to the value itself.
pub fn parse_flag(value: &str) -> Result<Destination, ConfigError> {
    let value = value.trim();
    let (name, spec) = match value.split_once('=') {
        Some((n, s)) if !n.contains(':') && !n.contains('/') && !n.contains('@') => {
            (n.trim(), s.trim())
        }
        _ => (value, value),
    };
    if name.is_empty() {
        return Err(ConfigError::Invalid(value.to_owned(), "empty name".into()));
    }
    if spec.contains("://") && !spec.starts_with("tls://") {
        parse_url(name, spec, Vec::new())
    } else {
        parse_dimse(name, spec)
    }
}

/// One entry of the destinations file.
#[derive(Debug, Deserialize)]
#[serde(deny_unknown_fields)]
struct FileEntry {
    name: String,
    #[serde(default)]
    stow_rs: Option<String>,
    #[serde(default)]
    headers: std::collections::BTreeMap<String, String>,
    #[serde(default)]
    dimse: Option<String>,
}

/// The destinations file: a JSON array of
/// `{"name", "stow_rs": URL, "headers": {..}}` or `{"name", "dimse": "AET@host:port"}`.
pub fn parse_file(path: &Path) -> Result<Vec<Destination>, ConfigError> {
    let file_err = |e: String| ConfigError::File(path.display().to_string(), e);
    let text = std::fs::read_to_string(path).map_err(|e| file_err(e.to_string()))?;
    let entries: Vec<FileEntry> =
        serde_json::from_str(&text).map_err(|e| file_err(e.to_string()))?;
    entries
        .into_iter()
        .map(|e| match (e.stow_rs, e.dimse) {
            (Some(url), None) => parse_url(&e.name, &url, e.headers.into_iter().collect()),
            (None, Some(peer)) if e.headers.is_empty() => parse_dimse(&e.name, &peer),
            _ => Err(ConfigError::Invalid(
                e.name,
                "give either stow_rs (with optional headers) or dimse".into(),
            )),
        })
        .collect()
}

/// Every configured destination: the flags', then the file's; names unique.
pub fn parse_all(flags: &[String], file: Option<&Path>) -> Result<Vec<Destination>, ConfigError> {
    let mut all: Vec<Destination> = flags
        .iter()
        .map(|f| parse_flag(f))
        .collect::<Result<_, _>>()?;
    if let Some(path) = file {
        all.extend(parse_file(path)?);
    }
    let mut seen = std::collections::BTreeSet::new();
    for d in &all {
        if !seen.insert(d.name().to_owned()) {
            return Err(ConfigError::Duplicate(d.name().to_owned()));
        }
    }
    Ok(all)
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn flags_name_stow_rs_and_dimse_destinations() {
        let d = parse_flag("pacs=http://127.0.0.1:8042/dicom-web/studies").unwrap();
        assert_eq!(d.name(), "pacs");
        assert!(matches!(d, Destination::StowRs { ref url, .. } if url.port() == Some(8042)));
        let d = parse_flag("http://h/dicom-web/studies").unwrap();
        assert_eq!(d.name(), "http://h/dicom-web/studies");
        let d = parse_flag("ORTHANC@10.0.0.5:4242").unwrap();
        assert!(
            matches!(d, Destination::Dimse { ref ae_title, port: 4242, tls: DimseTls::Plain, .. } if ae_title == "ORTHANC")
        );
        let mut all = vec![parse_flag("pacs=tls://PACS@pacs.example:2762").unwrap()];
        assert!(
            matches!(&all[0], Destination::Dimse { ae_title, host, port: 2762, tls: DimseTls::Tls(None), .. } if ae_title == "PACS" && host == "pacs.example")
        );
        let refused = with_tls(&mut all, None).unwrap_err().to_string();
        assert!(refused.contains("--dicom-tls-ca"), "{refused}");
        for bad in [
            "",
            "x=",
            "pacs=ftp://h/x",
            "A@h",
            "A@h:0",
            "@h:104",
            "TOO-LONG-AE-TITLE-X@h:104",
            "tls://A@h",
            "tls://@h:104",
        ] {
            assert!(parse_flag(bad).is_err(), "{bad}");
        }
    }

    #[test]
    fn the_file_gives_headers_and_names_must_be_unique() {
        let dir = tempfile::tempdir().unwrap();
        let path = dir.path().join("d.json");
        std::fs::write(
            &path,
            r#"[{"name": "pacs", "stow_rs": "http://h/dicom-web/studies", "headers": {"Authorization": "Basic eDp5"}}]"#,
        )
        .unwrap();
        let all = parse_all(&[], Some(&path)).unwrap();
        assert!(
            matches!(&all[0], Destination::StowRs { headers, .. } if headers == &[("Authorization".to_owned(), "Basic eDp5".to_owned())])
        );
        let dup = parse_all(&["pacs=http://other/x".to_owned()], Some(&path));
        assert!(matches!(dup, Err(ConfigError::Duplicate(n)) if n == "pacs"));
        std::fs::write(
            &path,
            r#"[{"name": "p", "stow_rs": "http://h/", "dimse": "A@h:1"}]"#,
        )
        .unwrap();
        assert!(parse_all(&[], Some(&path)).is_err());
        assert!(parse_all(&["A@h:104".to_owned()], None).is_ok());
    }
}
