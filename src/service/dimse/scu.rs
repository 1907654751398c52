//! A C-STORE SCU: sends stored Part 10 files to a peer AE in one
//! association, each in the transfer syntax it is stored in (no
//! transcoding), its data set streamed from disk.
//!
//! ```no_run
//! # async fn demo() -> Result<(), ctaflow::service::dimse::DimseError> {
//! use ctaflow::service::dimse::{Peer, send};
//! let peer = Peer::new("pacs.example", 104, "PACS");
//! let outcomes = send(&peer, &["report.dcm".into()]).await?;
//! assert!(outcomes.iter().all(|o| o.stored()));
//! # Ok(()) }
//! ```

use std::collections::BTreeSet;
use std::io::{BufReader, Read};
use std::path::{Path, PathBuf};
use std::sync::Arc;
use std::time::Duration;

use dicom_object::meta::FileMetaTable;
use dicom_ul::Pdu;
use dicom_ul::association::client::ClientAssociationOptions;
use dicom_ul::association::{AsyncClientAssociation, Error as UlError};
use dicom_ul::pdu::{PDataValue, PDataValueType, PresentationContextResultReason};
use tokio::io::{AsyncRead, AsyncReadExt, AsyncSeekExt, AsyncWrite};

use crate::imaging::part10::dataset_offset;
use crate::service::dimse::access::check_ae_title;
use crate::service::dimse::command::{self, C_STORE_RSP};

/// A DIMSE peer to send to.
#[derive(Debug, Clone)]
pub struct Peer {
    pub host: String,
    pub port: u16,
    /// The peer's AE title.
    pub called_ae_title: String,
    /// Ours (default `CTAFLOW`).
    pub calling_ae_title: String,
    /// For connecting and for each read or write on the association.
    pub timeout: Duration,
    /// The largest PDU we accept from the peer.
    pub max_pdu_bytes: u32,
    /// DICOM TLS: the peer's certificate is checked by this configuration
    /// (its roots), which also holds the certificate we present.
    pub tls: Option<Arc<rustls::ClientConfig>>,
}

impl Peer {
    pub fn new(host: impl Into<String>, port: u16, called_ae_title: impl Into<String>) -> Self {
        Self {
            host: host.into(),
            port,
            called_ae_title: called_ae_title.into(),
            calling_ae_title: "CTAFLOW".into(),
            timeout: Duration::from_secs(30),
            max_pdu_bytes: 65_536,
            tls: None,
        }
    }

    fn label(&self) -> String {
        let scheme = if self.tls.is_some() { "tls://" } else { "" };
        format!(
            "{scheme}{}@{}:{}",
            self.called_ae_title, self.host, self.port
        )
    }
}

/// What became of one file.
#[derive(Debug, Clone, PartialEq)]
pub struct StoreOutcome {
    pub path: PathBuf,
    pub sop_instance_uid: Option<String>,
    /// The peer's C-STORE status; None when the file was not sent.
    pub status: Option<u16>,
    /// The peer's Error Comment, if any.
    pub error_comment: Option<String>,
    /// Why the file was not sent (unreadable, no accepted presentation context).
    pub not_sent: Option<String>,
}

impl StoreOutcome {
    /// Success (0000) or a warning (Bxxx, 0107, 0116): the peer has it.
    pub fn stored(&self) -> bool {
        matches!(self.status, Some(s) if s == 0 || s & 0xF000 == 0xB000 || s == 0x0107 || s == 0x0116)
    }
}

/// Failures of the association itself; a file the peer refuses is an
/// outcome, not an error.
#[derive(Debug, thiserror::Error)]
pub enum DimseError {
    #[error("invalid peer: {0}")]
    Peer(String),
    #[error("cannot associate with {peer}: {message}")]
    Associate { peer: String, message: String },
    #[error("the association with {peer} failed: {message}")]
    Association { peer: String, message: String },
}

/// What a file holds, read from its meta header.
struct FileInfo {
    sop_class_uid: String,
    sop_instance_uid: String,
    transfer_syntax: String,
    dataset_offset: u64,
}

/// Why a file is not sent.
#[derive(Debug, thiserror::Error)]
enum FileError {
    #[error("cannot open: {0}")]
    Open(std::io::Error),
    #[error("cannot read: {0}")]
    Read(std::io::Error),
    #[error("not a DICOM Part 10 file")]
    NotPart10,
    #[error("unreadable meta header: {0}")]
    Meta(String),
    #[error("the inspecting task failed")]
    Task,
}

fn inspect(path: &Path) -> Result<FileInfo, FileError> {
    let f = std::fs::File::open(path).map_err(FileError::Open)?;
    let offset = dataset_offset(BufReader::new(&f))
        .map_err(FileError::Read)?
        .ok_or(FileError::NotPart10)?;
    let mut r = BufReader::new(std::fs::File::open(path).map_err(FileError::Open)?);
    let mut preamble = [0u8; 128];
    r.read_exact(&mut preamble).map_err(FileError::Read)?;
    let meta = FileMetaTable::from_reader(r).map_err(|e| FileError::Meta(e.to_string()))?;
    Ok(FileInfo {
        sop_class_uid: meta.media_storage_sop_class_uid().to_owned(),
        sop_instance_uid: meta.media_storage_sop_instance_uid().to_owned(),
        transfer_syntax: meta.transfer_syntax().to_owned(),
        dataset_offset: offset,
    })
}

/// Sends `files` to `peer` in one association and returns one outcome per
/// file, in order. Errs only when no association could be made or it broke
/// down; files already answered by then are not reported (send them again:
/// a store is idempotent for a conforming peer).
pub async fn send(peer: &Peer, files: &[PathBuf]) -> Result<Vec<StoreOutcome>, DimseError> {
    let calling =
        check_ae_title(&peer.calling_ae_title).map_err(|e| DimseError::Peer(e.to_string()))?;
    let called =
        check_ae_title(&peer.called_ae_title).map_err(|e| DimseError::Peer(e.to_string()))?;
    let mut outcomes = Vec::with_capacity(files.len());
    let mut infos = Vec::with_capacity(files.len());
    for path in files {
        let p = path.clone();
        let info = tokio::task::spawn_blocking(move || inspect(&p))
            .await
            .unwrap_or(Err(FileError::Task));
        outcomes.push(StoreOutcome {
            path: path.clone(),
            sop_instance_uid: info.as_ref().ok().map(|i| i.sop_instance_uid.clone()),
            status: None,
            error_comment: None,
            not_sent: info.as_ref().err().map(ToString::to_string),
        });
        infos.push(info.ok());
    }
    let pairs: BTreeSet<(String, String)> = infos
        .iter()
        .flatten()
        .map(|i| (i.sop_class_uid.clone(), i.transfer_syntax.clone()))
        .collect();
    if pairs.is_empty() {
        return Ok(outcomes);
    }
    if pairs.len() > 127 {
        return Err(DimseError::Peer(format!(
            "{} SOP class and transfer syntax pairs; one association carries at most 127",
            pairs.len()
        )));
    }
    let mut options = ClientAssociationOptions::new()
        .calling_ae_title(calling)
        .called_ae_title(called)
        .max_pdu_length(peer.max_pdu_bytes)
        .connection_timeout(peer.timeout)
        .read_timeout(peer.timeout)
        .write_timeout(peer.timeout);
    for (class, ts) in &pairs {
        options = options.with_presentation_context(class.clone(), vec![ts.clone()]);
    }
    let label = peer.label();
    let associate = |e: UlError| DimseError::Associate {
        peer: label.clone(),
        message: describe(&e),
    };
    // The TLS handshake has no limit of its own in dicom-ul: the whole
    // establishment gets the peer's timeout.
    let late = || DimseError::Associate {
        peer: label.clone(),
        message: format!("no association within {} s", peer.timeout.as_secs()),
    };
    let address = (peer.host.as_str(), peer.port);
    match &peer.tls {
        None => {
            let association = tokio::time::timeout(peer.timeout, options.establish_async(address))
                .await
                .map_err(|_| late())?
                .map_err(associate)?;
            exchange(association, &label, outcomes, &infos, files.len()).await
        }
        Some(tls) => {
            let options = options.tls_config(tls.clone()).server_name(&peer.host);
            let association =
                tokio::time::timeout(peer.timeout, options.establish_tls_async(address))
                    .await
                    .map_err(|_| late())?
                    .map_err(associate)?;
            exchange(association, &label, outcomes, &infos, files.len()).await
        }
    }
}

/// Sends each file on the established association, then releases it.
async fn exchange<S: AsyncRead + AsyncWrite + Unpin + Send>(
    mut association: AsyncClientAssociation<S>,
    label: &str,
    mut outcomes: Vec<StoreOutcome>,
    infos: &[Option<FileInfo>],
    files: usize,
) -> Result<Vec<StoreOutcome>, DimseError> {
    let broke = |e: ExchangeError| DimseError::Association {
        peer: label.to_owned(),
        message: e.to_string(),
    };
    let mut message_id: u16 = 0;
    for (outcome, info) in outcomes.iter_mut().zip(infos) {
        let Some(info) = info else { continue };
        let context = association.presentation_contexts().iter().find(|pc| {
            pc.reason == PresentationContextResultReason::Acceptance
                && pc.abstract_syntax.trim_end_matches('\0') == info.sop_class_uid
                && pc.transfer_syntax.trim_end_matches('\0') == info.transfer_syntax
        });
        let Some(context_id) = context.map(|pc| pc.id) else {
            outcome.not_sent = Some(format!(
                "the peer accepts no presentation context for {} in {}",
                info.sop_class_uid, info.transfer_syntax
            ));
            continue;
        };
        message_id = message_id.wrapping_add(1).max(1);
        let response = store_one(
            &mut association,
            context_id,
            message_id,
            &outcome.path,
            info,
        )
        .await
        .map_err(broke)?;
        outcome.status = Some(response.status);
        outcome.error_comment = response.error_comment;
    }
    if let Err(e) = association.release().await {
        tracing::debug!(error = %e, "the peer did not confirm the release");
    }
    let sent = outcomes.iter().filter(|o| o.status.is_some()).count();
    let stored = outcomes.iter().filter(|o| o.stored()).count();
    tracing::info!(peer = %label, files, sent, stored, "C-STORE to peer done");
    Ok(outcomes)
}

fn describe(e: &UlError) -> String {
    match e {
        UlError::Rejected { association_rj, .. } => format!(
            "association rejected ({:?}: {})",
            association_rj.result, association_rj.source
        ),
        other => {
            // dicom-ul's connection and handshake errors say what failed
            // in their sources (a certificate not trusted, refused, ...).
            let mut text = other.to_string();
            let mut source = std::error::Error::source(other);
            while let Some(e) = source {
                text.push_str(": ");
                text.push_str(&e.to_string());
                source = e.source();
            }
            text
        }
    }
}

/// Why a C-STORE exchange broke down.
#[derive(Debug, thiserror::Error)]
enum ExchangeError {
    #[error("cannot send the {0}: {1}")]
    Send(&'static str, UlError),
    #[error("cannot {0} {1}: {2}")]
    File(&'static str, PathBuf, std::io::Error),
    #[error("{0}")]
    Command(#[from] command::CommandError),
    #[error("the peer sent a data set instead of a response")]
    DataSetForResponse,
    #[error("the peer's response is too large")]
    ResponseTooLarge,
    #[error("the peer answered command {0:#06x}, not C-STORE-RSP")]
    OtherCommand(u16),
    #[error("the peer answered another message")]
    OtherMessage,
    #[error("aborted by the peer ({0})")]
    Aborted(String),
    #[error("unexpected PDU: {0}")]
    UnexpectedPdu(String),
    #[error("no response: {0}")]
    NoResponse(UlError),
}

async fn store_one<S: AsyncRead + AsyncWrite + Unpin + Send>(
    association: &mut AsyncClientAssociation<S>,
    context_id: u8,
    message_id: u16,
    path: &Path,
    info: &FileInfo,
) -> Result<command::Response, ExchangeError> {
    let cmd = command::store_request(message_id, &info.sop_class_uid, &info.sop_instance_uid);
    association
        .send(&Pdu::PData {
            data: vec![PDataValue {
                presentation_context_id: context_id,
                value_type: PDataValueType::Command,
                is_last: true,
                data: cmd,
            }],
        })
        .await
        .map_err(|e| ExchangeError::Send("C-STORE request", e))?;
    send_data_set(association, context_id, path, info).await?;
    receive_response(association, message_id).await
}

/// Streams the data set as P-DATA PDUs of at most the peer's maximum
/// length (not through `dicom-ul`'s P-DATA writer, whose drop blocks the
/// runtime thread).
async fn send_data_set<S: AsyncRead + AsyncWrite + Unpin + Send>(
    association: &mut AsyncClientAssociation<S>,
    context_id: u8,
    path: &Path,
    info: &FileInfo,
) -> Result<(), ExchangeError> {
    let io = |what| move |e| ExchangeError::File(what, path.to_owned(), e);
    let mut file = tokio::fs::File::open(path).await.map_err(io("open"))?;
    let len = file.metadata().await.map_err(io("read"))?.len();
    file.seek(std::io::SeekFrom::Start(info.dataset_offset))
        .await
        .map_err(io("read"))?;
    // A PDV carries 6 bytes of header inside the PDU's length.
    let chunk =
        (association.acceptor_max_pdu_length().saturating_sub(6) as usize).clamp(1024, 1 << 20);
    let mut left = len.saturating_sub(info.dataset_offset);
    loop {
        let n = left.min(chunk as u64) as usize;
        let mut data = vec![0u8; n];
        file.read_exact(&mut data).await.map_err(io("read"))?;
        left -= n as u64;
        let pdu = Pdu::PData {
            data: vec![PDataValue {
                presentation_context_id: context_id,
                value_type: PDataValueType::Data,
                is_last: left == 0,
                data,
            }],
        };
        association
            .send(&pdu)
            .await
            .map_err(|e| ExchangeError::Send("data set", e))?;
        if left == 0 {
            return Ok(());
        }
    }
}

async fn receive_response<S: AsyncRead + AsyncWrite + Unpin + Send>(
    association: &mut AsyncClientAssociation<S>,
    message_id: u16,
) -> Result<command::Response, ExchangeError> {
    let mut buf = Vec::new();
    loop {
        match association.receive().await {
            Ok(Pdu::PData { data }) => {
                for pdv in data {
                    if pdv.value_type != PDataValueType::Command {
                        return Err(ExchangeError::DataSetForResponse);
                    }
                    if buf.len() + pdv.data.len() > command::MAX_COMMAND_BYTES {
                        return Err(ExchangeError::ResponseTooLarge);
                    }
                    buf.extend_from_slice(&pdv.data);
                    if pdv.is_last {
                        let r = command::parse_response(&buf)?;
                        if r.command_field != C_STORE_RSP {
                            return Err(ExchangeError::OtherCommand(r.command_field));
                        }
                        if r.message_id_being_responded_to
                            .is_some_and(|m| m != message_id)
                        {
                            return Err(ExchangeError::OtherMessage);
                        }
                        return Ok(r);
                    }
                }
            }
            Ok(Pdu::AbortRQ { source }) => {
                return Err(ExchangeError::Aborted(format!("{source:?}")));
            }
            Ok(other) => {
                return Err(ExchangeError::UnexpectedPdu(
                    other.short_description().to_string(),
                ));
            }
            Err(e) => return Err(ExchangeError::NoResponse(e)),
        }
    }
}
