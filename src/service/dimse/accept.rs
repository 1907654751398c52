//! The acceptor's side of an association (PS3.8 9.3): reading the
//! A-ASSOCIATE-RQ, checking the caller, negotiating the presentation
//! contexts, and the PDUs that follow. It is done here, over `dicom-ul`'s
//! PDU reader and writer, rather than by `dicom-ul`'s server association so
//! that it runs on any stream (TCP or TLS) under one deadline, and refuses
//! what that one lets through (repeated presentation context IDs).

use std::collections::BTreeSet;
use std::net::IpAddr;
use std::sync::Arc;
use std::time::Duration;

use bytes::BytesMut;
use dicom_ul::Pdu;
use dicom_ul::association::Error as UlError;
use dicom_ul::pdu::{
    AbortRQServiceProviderReason, AbortRQSource, AssociationAC, AssociationRJ, AssociationRJResult,
    AssociationRJServiceProviderASCEReason, AssociationRJServiceUserReason, AssociationRJSource,
    AssociationRQ, MAXIMUM_PDU_SIZE, PDU_HEADER_SIZE, PresentationContextNegotiated,
    PresentationContextResult, PresentationContextResultReason, UserVariableItem,
};
use tokio::io::{AsyncRead, AsyncWrite, AsyncWriteExt};
use tokio::time::Instant;

use crate::service::dimse::access::AllowList;

/// The DICOM application context (PS3.7 A.2.1).
const APPLICATION_CONTEXT: &str = "1.2.840.10008.3.1.1.1";
/// Implicit VR little endian: the transfer syntax named in a refused context.
const IMPLICIT_VR_LE: &str = "1.2.840.10008.1.2";

/// A stream an association runs on: TCP, or TLS over TCP.
pub(crate) trait Wire: AsyncRead + AsyncWrite + Unpin + Send {}
impl<T: AsyncRead + AsyncWrite + Unpin + Send> Wire for T {}

/// What an association must satisfy to be accepted.
#[derive(Debug, Clone)]
pub(crate) struct Policy {
    pub ae_title: String,
    pub allow: Arc<AllowList>,
    pub abstract_syntaxes: BTreeSet<String>,
    /// The caller's order of preference decides among these.
    pub transfer_syntaxes: BTreeSet<String>,
    /// Largest PDU we accept (and announce).
    pub max_pdu_bytes: u32,
}

/// An A-ASSOCIATE-RQ refused: what to answer and what to record.
#[derive(Debug, Clone)]
pub(crate) struct Refusal {
    pub calling_ae: String,
    pub why: &'static str,
    rj: AssociationRJ,
}

/// The negotiated association, before it is answered.
#[derive(Debug, Clone)]
pub(crate) struct Accepted {
    ac: AssociationAC,
    pub calling_ae: String,
    pub contexts: Vec<PresentationContextNegotiated>,
    pub peer_max_pdu: u32,
}

fn trim(uid: &str) -> &str {
    uid.trim_end_matches(['\0', ' '])
}

fn refusal(calling_ae: &str, why: &'static str, source: AssociationRJSource) -> Refusal {
    Refusal {
        calling_ae: calling_ae.to_owned(),
        why,
        rj: AssociationRJ {
            result: AssociationRJResult::Permanent,
            source,
        },
    }
}

/// Decides on an A-ASSOCIATE-RQ from `ip`.
pub(crate) fn negotiate(
    policy: &Policy,
    rq: AssociationRQ,
    ip: IpAddr,
) -> Result<Accepted, Refusal> {
    let calling = rq.calling_ae_title.trim().to_owned();
    let called = rq.called_ae_title.trim();
    let user = AssociationRJSource::ServiceUser;
    if rq.protocol_version & 1 == 0 {
        return Err(refusal(
            &calling,
            "protocol version not supported",
            AssociationRJSource::ServiceProviderASCE(
                AssociationRJServiceProviderASCEReason::ProtocolVersionNotSupported,
            ),
        ));
    }
    if trim(&rq.application_context_name) != APPLICATION_CONTEXT {
        return Err(refusal(
            &calling,
            "application context name not supported",
            user(AssociationRJServiceUserReason::ApplicationContextNameNotSupported),
        ));
    }
    if called != policy.ae_title {
        return Err(refusal(
            &calling,
            "called AE title not recognised",
            user(AssociationRJServiceUserReason::CalledAETitleNotRecognized),
        ));
    }
    if !policy.allow.allows(&calling, ip) {
        return Err(refusal(
            &calling,
            "calling AE title and host not allowed",
            user(AssociationRJServiceUserReason::CallingAETitleNotRecognized),
        ));
    }
    let mut ids = BTreeSet::new();
    if !rq.presentation_contexts.iter().all(|pc| ids.insert(pc.id)) {
        return Err(refusal(
            &calling,
            "presentation context IDs repeated",
            user(AssociationRJServiceUserReason::NoReasonGiven),
        ));
    }
    if rq.presentation_contexts.iter().any(|pc| pc.id % 2 == 0) {
        return Err(refusal(
            &calling,
            "presentation context ID not odd",
            user(AssociationRJServiceUserReason::NoReasonGiven),
        ));
    }
    let contexts: Vec<PresentationContextNegotiated> = rq
        .presentation_contexts
        .into_iter()
        .map(|pc| context(policy, pc))
        .collect();
    let peer_max_pdu = rq
        .user_variables
        .iter()
        .find_map(|v| match v {
            UserVariableItem::MaxLength(0) => Some(MAXIMUM_PDU_SIZE),
            UserVariableItem::MaxLength(n) => Some((*n).min(MAXIMUM_PDU_SIZE)),
            _ => None,
        })
        .unwrap_or(dicom_ul::pdu::DEFAULT_MAX_PDU);
    let ac = AssociationAC {
        protocol_version: 1,
        calling_ae_title: rq.calling_ae_title,
        called_ae_title: rq.called_ae_title,
        application_context_name: rq.application_context_name,
        presentation_contexts: contexts
            .iter()
            .map(|pc| PresentationContextResult {
                id: pc.id,
                reason: pc.reason.clone(),
                transfer_syntax: pc.transfer_syntax.clone(),
            })
            .collect(),
        user_variables: vec![
            UserVariableItem::MaxLength(policy.max_pdu_bytes),
            UserVariableItem::ImplementationClassUID(dicom_ul::IMPLEMENTATION_CLASS_UID.into()),
            UserVariableItem::ImplementationVersionName(
                dicom_ul::IMPLEMENTATION_VERSION_NAME.into(),
            ),
        ],
    };
    Ok(Accepted {
        ac,
        calling_ae: calling,
        contexts,
        peer_max_pdu,
    })
}

/// One proposed context: accepted in the first of the caller's transfer
/// syntaxes we take, or refused saying why.
fn context(
    policy: &Policy,
    pc: dicom_ul::pdu::PresentationContextProposed,
) -> PresentationContextNegotiated {
    let abstract_syntax = trim(&pc.abstract_syntax).to_owned();
    if !policy.abstract_syntaxes.contains(&abstract_syntax) {
        return PresentationContextNegotiated {
            id: pc.id,
            reason: PresentationContextResultReason::AbstractSyntaxNotSupported,
            transfer_syntax: IMPLICIT_VR_LE.into(),
            abstract_syntax,
        };
    }
    match pc
        .transfer_syntaxes
        .iter()
        .map(|ts| trim(ts))
        .find(|ts| policy.transfer_syntaxes.contains(*ts))
    {
        Some(ts) => PresentationContextNegotiated {
            id: pc.id,
            reason: PresentationContextResultReason::Acceptance,
            transfer_syntax: ts.to_owned(),
            abstract_syntax,
        },
        None => PresentationContextNegotiated {
            id: pc.id,
            reason: PresentationContextResultReason::TransferSyntaxesNotSupported,
            transfer_syntax: IMPLICIT_VR_LE.into(),
            abstract_syntax,
        },
    }
}

/// Why an association was not established.
#[derive(Debug, thiserror::Error)]
pub(crate) enum EstablishError {
    #[error("association refused: {}", .0.why)]
    Refused(Refusal),
    #[error("no A-ASSOCIATE-RQ before the deadline")]
    Deadline,
    #[error("a TLS handshake on the plain DICOM port")]
    TlsOnPlainPort,
    #[error("the first PDU is not an A-ASSOCIATE-RQ")]
    NotARequest,
    #[error("{0}")]
    Link(#[from] LinkError),
}

/// A failure on an established link.
#[derive(Debug, thiserror::Error)]
pub(crate) enum LinkError {
    #[error("no PDU within the idle timeout")]
    Timeout,
    #[error("connection closed by the peer")]
    Closed,
    #[error("unreadable PDU: {0}")]
    Pdu(UlError),
    #[error("cannot encode the PDU: {0}")]
    Encode(String),
    #[error("a P-DATA PDU of {0} bytes exceeds the peer's maximum")]
    TooLong(usize),
    #[error("cannot send: {0}")]
    Io(std::io::Error),
}

/// An association on its stream.
pub(crate) struct Link<S> {
    socket: S,
    read: BytesMut,
    max_pdu: u32,
    peer_max_pdu: u32,
    idle: Duration,
    pub calling_ae: String,
    pub contexts: Vec<PresentationContextNegotiated>,
}

/// Reads one PDU of at most `max_pdu` bytes.
async fn read_pdu<S: Wire>(
    socket: &mut S,
    buf: &mut BytesMut,
    max_pdu: u32,
) -> Result<Pdu, LinkError> {
    dicom_ul::association::read_pdu_from_wire_async(socket, buf, max_pdu, true)
        .await
        .map_err(|e| match e {
            UlError::ConnectionClosed { .. } => LinkError::Closed,
            other => LinkError::Pdu(other),
        })
}

async fn write<S: Wire>(socket: &mut S, pdu: &Pdu) -> Result<(), LinkError> {
    let mut out = Vec::new();
    dicom_ul::write_pdu(&mut out, pdu).map_err(|e| LinkError::Encode(e.to_string()))?;
    socket.write_all(&out).await.map_err(LinkError::Io)?;
    socket.flush().await.map_err(LinkError::Io)
}

/// Reads the A-ASSOCIATE-RQ by `deadline` and answers it: A-ASSOCIATE-AC
/// (the link is returned) or A-ASSOCIATE-RJ (the refusal is).
pub(crate) async fn establish<S: Wire>(
    mut socket: S,
    policy: &Policy,
    ip: IpAddr,
    deadline: Instant,
    idle: Duration,
) -> Result<Link<S>, EstablishError> {
    let mut read = BytesMut::with_capacity(16 * 1024);
    let first = tokio::time::timeout_at(
        deadline,
        read_pdu(&mut socket, &mut read, policy.max_pdu_bytes),
    )
    .await;
    let rq = match first {
        Err(_) => return Err(EstablishError::Deadline),
        Ok(Ok(Pdu::AssociationRQ(rq))) => rq,
        Ok(Ok(_)) => {
            let _ = tokio::time::timeout_at(deadline, write(&mut socket, &abort_pdu())).await;
            return Err(EstablishError::NotARequest);
        }
        // A TLS record starts 0x16 0x03: a TLS client on the plain port.
        Ok(Err(_)) if read.starts_with(&[0x16, 0x03]) => {
            return Err(EstablishError::TlsOnPlainPort);
        }
        Ok(Err(e)) => return Err(e.into()),
    };
    match negotiate(policy, rq, ip) {
        Ok(accepted) => {
            tokio::time::timeout_at(
                deadline,
                write(&mut socket, &Pdu::AssociationAC(accepted.ac)),
            )
            .await
            .map_err(|_| EstablishError::Deadline)??;
            Ok(Link {
                socket,
                read,
                max_pdu: policy.max_pdu_bytes,
                peer_max_pdu: accepted.peer_max_pdu,
                idle,
                calling_ae: accepted.calling_ae,
                contexts: accepted.contexts,
            })
        }
        Err(refusal) => {
            let rj = Pdu::AssociationRJ(refusal.rj.clone());
            let _ = tokio::time::timeout_at(deadline, write(&mut socket, &rj)).await;
            Err(EstablishError::Refused(refusal))
        }
    }
}

/// Reads a caller's A-ASSOCIATE-RQ by `deadline` and answers A-ASSOCIATE-RJ,
/// transient, local limit exceeded (PS3.8 9.3.4). Says whether it was a
/// request.
pub(crate) async fn refuse_busy<S: Wire>(mut socket: S, max_pdu: u32, deadline: Instant) -> bool {
    let mut buf = BytesMut::with_capacity(4096);
    let read = tokio::time::timeout_at(deadline, read_pdu(&mut socket, &mut buf, max_pdu)).await;
    if !matches!(read, Ok(Ok(Pdu::AssociationRQ(_)))) {
        return false;
    }
    let rj = Pdu::AssociationRJ(AssociationRJ {
        result: AssociationRJResult::Transient,
        source: AssociationRJSource::ServiceProviderPresentation(
            dicom_ul::pdu::AssociationRJServiceProviderPresentationReason::LocalLimitExceeded,
        ),
    });
    let _ = tokio::time::timeout_at(deadline, write(&mut socket, &rj)).await;
    true
}

fn abort_pdu() -> Pdu {
    Pdu::AbortRQ {
        source: AbortRQSource::ServiceProvider(AbortRQServiceProviderReason::ReasonNotSpecified),
    }
}

impl<S: Wire> Link<S> {
    /// The next PDU, within the idle timeout.
    pub async fn receive(&mut self) -> Result<Pdu, LinkError> {
        tokio::time::timeout(
            self.idle,
            read_pdu(&mut self.socket, &mut self.read, self.max_pdu),
        )
        .await
        .map_err(|_| LinkError::Timeout)?
    }

    /// Sends a PDU, within the idle timeout; a P-DATA PDU at most the
    /// peer's maximum length.
    pub async fn send(&mut self, pdu: &Pdu) -> Result<(), LinkError> {
        let mut out = Vec::new();
        dicom_ul::write_pdu(&mut out, pdu).map_err(|e| LinkError::Encode(e.to_string()))?;
        if matches!(pdu, Pdu::PData { .. })
            && out.len() > (self.peer_max_pdu + PDU_HEADER_SIZE) as usize
        {
            return Err(LinkError::TooLong(out.len()));
        }
        tokio::time::timeout(self.idle, async {
            self.socket.write_all(&out).await?;
            self.socket.flush().await
        })
        .await
        .map_err(|_| LinkError::Timeout)?
        .map_err(LinkError::Io)
    }

    /// A-ABORT from the service provider.
    pub async fn abort(&mut self) {
        let _ = self.send(&abort_pdu()).await;
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use dicom_ul::pdu::PresentationContextProposed;

    fn policy() -> Policy {
        Policy {
            ae_title: "CTAFLOW".into(),
            allow: Arc::new(AllowList::loopback()),
            abstract_syntaxes: ["1.2.840.10008.1.1".to_owned()].into(),
            transfer_syntaxes: [
                "1.2.840.10008.1.2".to_owned(),
                "1.2.840.10008.1.2.1".to_owned(),
            ]
            .into(),
            max_pdu_bytes: 65_536,
        }
    }

    fn rq(ids: &[u8]) -> AssociationRQ {
        AssociationRQ {
            protocol_version: 1,
            calling_ae_title: "ECHOER".into(),
            called_ae_title: "CTAFLOW".into(),
            application_context_name: APPLICATION_CONTEXT.into(),
            presentation_contexts: ids
                .iter()
                .map(|&id| PresentationContextProposed {
                    id,
                    abstract_syntax: "1.2.840.10008.1.1\0".into(),
                    transfer_syntaxes: vec![
                        "1.2.840.10008.1.2.4.50".into(),
                        "1.2.840.10008.1.2.1".into(),
                    ],
                })
                .collect(),
            user_variables: vec![UserVariableItem::MaxLength(16_384)],
        }
    }

    const LO: IpAddr = IpAddr::V4(std::net::Ipv4Addr::LOCALHOST);

    #[test]
    fn a_request_is_accepted_in_the_callers_first_syntax_we_take() {
        let a = negotiate(&policy(), rq(&[1, 3]), LO).unwrap();
        assert_eq!(a.calling_ae, "ECHOER");
        assert_eq!(a.peer_max_pdu, 16_384);
        assert_eq!(a.contexts.len(), 2);
        assert!(
            a.contexts
                .iter()
                .all(|c| c.reason == PresentationContextResultReason::Acceptance
                    && c.transfer_syntax == "1.2.840.10008.1.2.1")
        );
        let mut other = rq(&[1]);
        other.presentation_contexts[0].abstract_syntax = "1.2.3".into();
        let a = negotiate(&policy(), other, LO).unwrap();
        assert_eq!(
            a.contexts[0].reason,
            PresentationContextResultReason::AbstractSyntaxNotSupported
        );
    }

    #[test]
    fn repeated_or_even_context_ids_and_wrong_titles_are_refused() {
        let why = |r: AssociationRQ, ip| negotiate(&policy(), r, ip).unwrap_err().why;
        assert_eq!(why(rq(&[1, 3, 1]), LO), "presentation context IDs repeated");
        assert_eq!(why(rq(&[1, 2]), LO), "presentation context ID not odd");
        let mut wrong = rq(&[1]);
        wrong.called_ae_title = "OTHER".into();
        assert_eq!(why(wrong, LO), "called AE title not recognised");
        let far: IpAddr = "192.0.2.1".parse().unwrap();
        assert_eq!(why(rq(&[1]), far), "calling AE title and host not allowed");
        let mut v = rq(&[1]);
        v.application_context_name = "1.2.3".into();
        assert_eq!(why(v, LO), "application context name not supported");
        assert!(!AllowList::loopback().allows_host(far));
        assert!(AllowList::loopback().allows_host(LO));
    }

    #[tokio::test]
    async fn a_silent_caller_is_dropped_at_the_deadline() {
        let (_client, server) = tokio::io::duplex(1024);
        let started = std::time::Instant::now();
        let deadline = Instant::now() + Duration::from_millis(200);
        let r = establish(server, &policy(), LO, deadline, Duration::from_secs(60)).await;
        assert!(matches!(r, Err(EstablishError::Deadline)));
        assert!(started.elapsed() < Duration::from_secs(2));
    }

    #[tokio::test]
    async fn an_accepted_request_is_answered_and_the_link_carries_pdus() {
        let (mut client, server) = tokio::io::duplex(1 << 16);
        let mut out = Vec::new();
        dicom_ul::write_pdu(&mut out, &Pdu::AssociationRQ(rq(&[1]))).unwrap();
        client.write_all(&out).await.unwrap();
        let deadline = Instant::now() + Duration::from_secs(5);
        let mut link = establish(server, &policy(), LO, deadline, Duration::from_secs(5))
            .await
            .unwrap();
        let mut buf = BytesMut::new();
        let ac = read_pdu(&mut client, &mut buf, 1 << 20).await.unwrap();
        assert!(matches!(ac, Pdu::AssociationAC(_)));
        write(&mut client, &Pdu::ReleaseRQ).await.unwrap();
        assert!(matches!(link.receive().await.unwrap(), Pdu::ReleaseRQ));
        drop(client);
        assert!(matches!(link.receive().await, Err(LinkError::Closed)));
    }
}
