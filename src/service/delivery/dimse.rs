//! Reports to a DIMSE storage SCP by C-STORE, through the DIMSE module's
//! SCU: the objects are written to a temporary directory (the SCU streams
//! files) and sent on one association, over DICOM TLS for `tls://`.

use std::time::Duration;

use crate::service::delivery::{DeliveryError, DimseTls, SendFuture, Sender};
use crate::service::dimse::{self, Peer};

pub struct DimseSender {
    peer: Peer,
    /// A `tls://` destination without a TLS configuration: never sent to
    /// in the clear.
    unconfigured: bool,
}

impl DimseSender {
    pub fn new(ae_title: &str, host: &str, port: u16, tls: &DimseTls, timeout: Duration) -> Self {
        let mut peer = Peer::new(host, port, ae_title);
        peer.timeout = timeout;
        peer.tls = match tls {
            DimseTls::Plain => None,
            DimseTls::Tls(config) => config.clone(),
        };
        let unconfigured = matches!(tls, DimseTls::Tls(None));
        Self { peer, unconfigured }
    }
}

/// C-STORE success (0000) or a warning (Bxxx: stored, coerced or with
/// elements discarded).
fn stored(status: u16) -> bool {
    status == 0 || status >> 12 == 0xB
}

impl Sender for DimseSender {
    fn send<'a>(&'a self, _study_uid: &'a str, objects: &'a [Vec<u8>]) -> SendFuture<'a> {
        Box::pin(async move {
            if self.unconfigured {
                return Err(DeliveryError::Transport(
                    "a tls:// destination needs --dicom-tls-ca".into(),
                ));
            }
            let io = |e: std::io::Error| DeliveryError::Transport(format!("temporary file: {e}"));
            let dir = tempfile::tempdir().map_err(io)?;
            let mut paths = Vec::with_capacity(objects.len());
            for (i, object) in objects.iter().enumerate() {
                let path = dir.path().join(format!("{i}.dcm"));
                tokio::fs::write(&path, object).await.map_err(io)?;
                paths.push(path);
            }
            let outcomes = dimse::send(&self.peer, &paths)
                .await
                .map_err(|e| DeliveryError::Transport(e.to_string()))?;
            let refused: Vec<String> = outcomes
                .iter()
                .filter(|o| !o.status.is_some_and(stored))
                .map(|o| match (o.status, &o.not_sent) {
                    (_, Some(why)) => format!("not sent: {why}"),
                    (Some(s), _) => format!(
                        "status {s:04X}{}",
                        o.error_comment
                            .as_deref()
                            .map_or(String::new(), |c| format!(" ({c})"))
                    ),
                    (None, None) => "no response".to_owned(),
                })
                .collect();
            match refused.first() {
                None => Ok(()),
                Some(_) => Err(DeliveryError::Refused {
                    status: outcomes
                        .iter()
                        .filter_map(|o| o.status)
                        .find(|&s| !stored(s))
                        .unwrap_or(0),
                    detail: refused.join("; "),
                }),
            }
        })
    }
}
