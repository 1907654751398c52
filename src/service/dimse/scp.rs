//! The C-ECHO and C-STORE SCP. Each association runs in its own task; a
//! C-STORE data set is written to a temporary file in the archive's `tmp/`
//! as its P-DATA arrives (so an association holds one PDU in memory, not an
//! object), then handed to [`Archive::ingest`] exactly as a STOW-RS part
//! is: same checks, same idempotency, same auto-analysis.

use std::net::SocketAddr;
use std::sync::Arc;
use std::sync::atomic::{AtomicUsize, Ordering};
use std::time::{Duration, Instant};

use dicom_object::FileMetaTableBuilder;
use dicom_ul::Pdu;
use dicom_ul::pdu::{PDataValue, PDataValueType, PresentationContextResultReason};
use sha2::{Digest, Sha256};
use tokio::io::AsyncWriteExt;
use tokio::net::{TcpListener, TcpStream};
use tokio::sync::{OwnedSemaphorePermit, Semaphore, watch};
use tokio::task::JoinSet;

use crate::imaging::instance::identity;
use crate::service::audit::{Action, Audit, EventId, Object, Participant, Record};
use crate::service::dimse::accept::{self, EstablishError, Link, LinkError, Policy, Wire};
use crate::service::dimse::access::AllowList;
use crate::service::dimse::command::{self, Request, status};
use crate::service::storage::archive::{Archive, FileReport, FileStatus};
use crate::service::storage::spool::Spooled;

/// How long a caller has, from its connection, to finish the TLS handshake
/// and send its A-ASSOCIATE-RQ: a silent caller holds a slot no longer.
pub const REQUEST_DEADLINE: Duration = Duration::from_secs(10);

/// Settings of the SCP (`--dicom-*` flags).
#[derive(Debug, Clone)]
pub struct ScpConfig {
    pub ae_title: String,
    pub allow: Arc<AllowList>,
    /// Associations served at once; more are refused (local limit exceeded).
    pub max_associations: usize,
    /// Largest PDU we accept (and announce).
    pub max_pdu_bytes: u32,
    /// Largest data set of one C-STORE.
    pub max_object_bytes: u64,
    /// Longest wait for the next PDU.
    pub idle_timeout: Duration,
    /// Longest an association may last.
    pub association_timeout: Duration,
    /// With it, the listener speaks DICOM TLS only (PS3.15 B.1).
    pub tls: Option<Arc<rustls::ServerConfig>>,
}

struct Shared {
    config: ScpConfig,
    audit: Audit,
    archive: Archive,
    policy: Policy,
    tls: Option<tokio_rustls::TlsAcceptor>,
    active: AtomicUsize,
}

/// A bound SCP, ready to [`run`](ScpListener::run).
pub struct ScpListener {
    listener: TcpListener,
    shared: Arc<Shared>,
}

/// A handle on a running SCP for readiness: associations now open.
#[derive(Clone)]
pub struct ScpStatus {
    shared: Arc<Shared>,
    pub addr: SocketAddr,
}

impl ScpStatus {
    pub fn ae_title(&self) -> &str {
        &self.shared.config.ae_title
    }
    pub fn active_associations(&self) -> usize {
        self.shared.active.load(Ordering::Relaxed)
    }
    pub fn tls(&self) -> bool {
        self.shared.tls.is_some()
    }
}

fn policy(config: &ScpConfig) -> Policy {
    let mut abstract_syntaxes: std::collections::BTreeSet<String> =
        crate::service::dimse::STORAGE_CLASSES
            .iter()
            .map(|c| (*c).to_owned())
            .collect();
    abstract_syntaxes.insert(dicom_dictionary_std::uids::VERIFICATION.to_owned());
    Policy {
        ae_title: config.ae_title.clone(),
        allow: config.allow.clone(),
        abstract_syntaxes,
        transfer_syntaxes: crate::service::dimse::transfer_syntaxes()
            .into_iter()
            .map(str::to_owned)
            .collect(),
        max_pdu_bytes: config.max_pdu_bytes,
    }
}

/// The slots: associations served, and callers being refused as busy.
struct Slots {
    serving: Arc<Semaphore>,
    refusing: Arc<Semaphore>,
    max: usize,
}

impl ScpListener {
    pub async fn bind(
        addr: SocketAddr,
        config: ScpConfig,
        archive: Archive,
        audit: Audit,
    ) -> std::io::Result<Self> {
        let listener = TcpListener::bind(addr).await?;
        let shared = Arc::new(Shared {
            policy: policy(&config),
            tls: config.tls.clone().map(tokio_rustls::TlsAcceptor::from),
            config,
            audit,
            archive,
            active: AtomicUsize::new(0),
        });
        Ok(Self { listener, shared })
    }

    pub fn status(&self) -> std::io::Result<ScpStatus> {
        Ok(ScpStatus {
            shared: self.shared.clone(),
            addr: self.listener.local_addr()?,
        })
    }

    /// Accepts associations until `shutdown` carries a deadline, then lets
    /// the open ones finish until it and aborts what is left.
    pub async fn run(self, mut shutdown: watch::Receiver<Option<Instant>>) {
        let max = self.shared.config.max_associations.max(1);
        // Refusing a caller takes a read of its request: bounded too.
        let slots = Slots {
            serving: Arc::new(Semaphore::new(max)),
            refusing: Arc::new(Semaphore::new(max)),
            max,
        };
        let mut tasks = JoinSet::new();
        loop {
            tokio::select! {
                accepted = self.listener.accept() => match accepted {
                    Ok((socket, peer)) => self.admit(socket, peer, &slots, &mut tasks),
                    Err(e) => {
                        // Out of file descriptors and the like: do not spin.
                        tracing::warn!(error = %e, "cannot accept a DICOM connection");
                        tokio::time::sleep(Duration::from_millis(100)).await;
                    }
                },
                Some(_) = tasks.join_next(), if !tasks.is_empty() => {}
                _ = shutdown.changed() => break,
            }
        }
        drop(self.listener);
        let deadline = shutdown.borrow().unwrap_or_else(Instant::now);
        if !tasks.is_empty() {
            tracing::info!(
                associations = tasks.len(),
                "DICOM listener closed; open associations get the grace period"
            );
        }
        let drained = tokio::time::timeout_at(deadline.into(), async {
            while tasks.join_next().await.is_some() {}
        })
        .await;
        if drained.is_err() {
            tracing::warn!(
                associations = tasks.len(),
                "associations still open at the end of the grace period are aborted"
            );
            tasks.shutdown().await;
        }
        tracing::info!("DICOM listener stopped");
    }

    /// A new connection: a host that may not call is closed before a slot
    /// is taken or a byte read; the others are served or refused as busy.
    fn admit(&self, socket: TcpStream, peer: SocketAddr, slots: &Slots, tasks: &mut JoinSet<()>) {
        let shared = self.shared.clone();
        let mode = if !shared.config.allow.allows_host(peer.ip()) {
            Mode::HostNotAllowed
        } else if let Ok(permit) = slots.serving.clone().try_acquire_owned() {
            Mode::Serve(permit)
        } else {
            Mode::Busy(slots.max)
        };
        // Refusals hold a permit of their own, so that a flood of them
        // neither takes the slots nor grows without bound.
        let refusal_permit = match mode {
            Mode::Serve(_) => None,
            _ => match slots.refusing.clone().try_acquire_owned() {
                Ok(p) => Some(p),
                Err(_) => {
                    tracing::warn!(host = %peer.ip(), "DICOM connection dropped: too many at once");
                    return;
                }
            },
        };
        tasks.spawn(async move {
            connection(socket, peer, shared, mode).await;
            drop(refusal_permit);
        });
    }
}

/// What is done with a connection.
enum Mode {
    Serve(OwnedSemaphorePermit),
    Busy(usize),
    HostNotAllowed,
}

/// Runs one connection: the TLS handshake (on a TLS listener) and the
/// request by [`REQUEST_DEADLINE`], then the association or its refusal.
async fn connection(socket: TcpStream, peer: SocketAddr, shared: Arc<Shared>, mode: Mode) {
    if matches!(mode, Mode::HostNotAllowed) {
        drop(socket);
        tracing::info!(host = %peer.ip(), "DICOM connection refused: host not allowed");
        let record = association_record("", peer, 4, "login-failure: host not allowed");
        let _ = shared.audit.record(&record).await;
        return;
    }
    let deadline = tokio::time::Instant::now() + REQUEST_DEADLINE;
    let Some(acceptor) = shared.tls.clone() else {
        return on_stream(socket, peer, &shared, mode, deadline, None).await;
    };
    match tokio::time::timeout_at(deadline, acceptor.accept(socket)).await {
        Ok(Ok(tls)) => {
            let client = tls
                .get_ref()
                .1
                .peer_certificates()
                .and_then(|c| c.first())
                .map(|c| hex::encode(Sha256::digest(c.as_ref())));
            on_stream(tls, peer, &shared, mode, deadline, Some(client)).await;
        }
        Ok(Err(e)) => {
            tracing::info!(host = %peer.ip(), error = %e, "DICOM TLS handshake failed");
            let record =
                association_record("", peer, 4, format!("login-failure: TLS handshake: {e}"));
            let _ = shared.audit.record(&record).await;
        }
        Err(_) => {
            tracing::info!(host = %peer.ip(), "DICOM TLS handshake not finished by the deadline");
        }
    }
}

/// The connection's stream is ready (TLS done): the association, or the
/// busy refusal. `tls` is None on a plain listener, else the client
/// certificate's SHA-256 (when it sent one).
async fn on_stream<S: Wire>(
    stream: S,
    peer: SocketAddr,
    shared: &Shared,
    mode: Mode,
    deadline: tokio::time::Instant,
    tls: Option<Option<String>>,
) {
    match mode {
        Mode::Serve(permit) => {
            serve(stream, peer, shared, deadline, tls).await;
            drop(permit);
        }
        Mode::Busy(max) => {
            if accept::refuse_busy(stream, shared.config.max_pdu_bytes, deadline).await {
                tracing::warn!(host = %peer.ip(), max_associations = max, "association refused: too many open associations");
            }
        }
        Mode::HostNotAllowed => {}
    }
}

/// What one association did, for its log line.
#[derive(Debug, Default)]
struct Counts {
    echoes: u32,
    stored: u32,
    duplicates: u32,
    failed: u32,
    bytes: u64,
}

/// How an accepted association is described in the audit trail.
fn accepted_description(tls: Option<&Option<String>>) -> String {
    match tls {
        None => "association accepted".to_owned(),
        Some(None) => "association accepted over TLS".to_owned(),
        Some(Some(sha)) => {
            format!("association accepted over TLS; client certificate SHA-256 {sha}")
        }
    }
}

async fn serve<S: Wire>(
    stream: S,
    peer: SocketAddr,
    shared: &Shared,
    deadline: tokio::time::Instant,
    tls: Option<Option<String>>,
) {
    let started = Instant::now();
    let idle = shared.config.idle_timeout;
    let link = match accept::establish(stream, &shared.policy, peer.ip(), deadline, idle).await {
        Ok(link) => link,
        Err(EstablishError::Refused(r)) => {
            tracing::info!(calling_ae = r.calling_ae, host = %peer.ip(), "association refused: {}", r.why);
            let why = format!("login-failure: {}", r.why);
            let _ = shared
                .audit
                .record(&association_record(&r.calling_ae, peer, 4, why))
                .await;
            return;
        }
        Err(e) => {
            tracing::info!(host = %peer.ip(), error = %e, "association not established");
            return;
        }
    };
    let calling_ae = link.calling_ae.clone();
    let contexts = link
        .contexts
        .iter()
        .filter(|pc| pc.reason == PresentationContextResultReason::Acceptance)
        .count();
    tracing::info!(calling_ae, host = %peer.ip(), accepted_contexts = contexts, tls = tls.is_some(), "association accepted");
    let record = association_record(&calling_ae, peer, 0, accepted_description(tls.as_ref()));
    if shared.audit.record(&record).await.is_err() {
        // An association that cannot be recorded is not served.
        let mut link = link;
        link.abort().await;
        return;
    }
    shared.active.fetch_add(1, Ordering::Relaxed);
    let mut counts = Counts::default();
    let mut session = Session {
        link,
        peer,
        shared,
        counts: &mut counts,
        command: Vec::new(),
        incoming: None,
        transfer: shared.archive.transfer(),
    };
    let outcome =
        tokio::time::timeout(shared.config.association_timeout, session.run(&calling_ae)).await;
    shared.active.fetch_sub(1, Ordering::Relaxed);
    let end = outcome.unwrap_or("aborted: the association time limit was reached");
    tracing::info!(
        calling_ae,
        host = %peer.ip(),
        echoes = counts.echoes,
        stored = counts.stored,
        duplicates = counts.duplicates,
        failed = counts.failed,
        bytes = counts.bytes,
        seconds = started.elapsed().as_secs_f64(),
        end,
        "association closed"
    );
}

/// Which request a data set answers.
#[derive(Debug, Clone)]
struct Ids {
    context_id: u8,
    message_id: u16,
    sop_class_uid: String,
    sop_instance_uid: String,
}

/// A C-STORE data set on its way to disk.
struct Incoming {
    ids: Ids,
    file: tempfile::NamedTempFile,
    out: tokio::fs::File,
    hasher: Sha256,
    len: u64,
    /// Data set bytes beyond the limit: the rest is read and dropped.
    over_limit: bool,
    /// Why the object will be refused whatever it holds.
    refusal: Option<(u16, String)>,
}

struct Session<'a, S> {
    link: Link<S>,
    peer: SocketAddr,
    shared: &'a Shared,
    counts: &'a mut Counts,
    command: Vec<u8>,
    incoming: Option<Incoming>,
    /// The association's studies are arriving until it ends.
    transfer: crate::service::storage::arrivals::Transfer,
}

/// A protocol error: the association is aborted with this reason.
struct Abort(&'static str, String);

impl<S: Wire> Session<'_, S> {
    /// Serves PDUs until release or abort; says how it ended.
    async fn run(&mut self, calling_ae: &str) -> &'static str {
        loop {
            let pdu = match self.link.receive().await {
                Ok(p) => p,
                Err(e) => {
                    let end = match e {
                        LinkError::Timeout => "aborted: idle timeout",
                        LinkError::Closed => "connection closed by the peer",
                        _ => "aborted: unreadable PDU",
                    };
                    if !matches!(e, LinkError::Closed) {
                        tracing::info!(calling_ae, error = %e, "DICOM PDU not received");
                        self.abort().await;
                    }
                    return end;
                }
            };
            match pdu {
                Pdu::PData { data } => {
                    for pdv in data {
                        if let Err(Abort(end, detail)) = self.on_pdv(pdv).await {
                            tracing::info!(calling_ae, detail, "association aborted");
                            self.abort().await;
                            return end;
                        }
                    }
                }
                Pdu::ReleaseRQ => {
                    let _ = self.link.send(&Pdu::ReleaseRP).await;
                    return "released";
                }
                Pdu::AbortRQ { .. } => return "aborted by the peer",
                _ => {
                    self.abort().await;
                    return "aborted: unexpected PDU";
                }
            }
        }
    }

    async fn abort(&mut self) {
        self.link.abort().await;
    }

    async fn on_pdv(&mut self, pdv: PDataValue) -> Result<(), Abort> {
        match pdv.value_type {
            PDataValueType::Command => {
                if self.incoming.is_some() {
                    return Err(Abort(
                        "aborted: protocol error",
                        "a command arrived inside a data set".into(),
                    ));
                }
                if self.command.len() + pdv.data.len() > command::MAX_COMMAND_BYTES {
                    return Err(Abort(
                        "aborted: protocol error",
                        "command set too large".into(),
                    ));
                }
                self.command.extend_from_slice(&pdv.data);
                if pdv.is_last {
                    let bytes = std::mem::take(&mut self.command);
                    let request = command::parse_request(&bytes)
                        .map_err(|e| Abort("aborted: protocol error", e.to_string()))?;
                    self.on_request(pdv.presentation_context_id, request)
                        .await?;
                }
                Ok(())
            }
            PDataValueType::Data => {
                let Some(inc) = self.incoming.as_mut() else {
                    return Err(Abort(
                        "aborted: protocol error",
                        "a data set arrived without a C-STORE request".into(),
                    ));
                };
                if inc.ids.context_id != pdv.presentation_context_id {
                    return Err(Abort(
                        "aborted: protocol error",
                        "a data set fragment on another presentation context".into(),
                    ));
                }
                self.counts.bytes += pdv.data.len() as u64;
                write_fragment(inc, &pdv.data, self.shared.config.max_object_bytes)
                    .await
                    .map_err(|e| Abort("aborted: local I/O error", e.to_string()))?;
                if pdv.is_last
                    && let Some(inc) = self.incoming.take()
                {
                    self.finish(inc).await?;
                }
                Ok(())
            }
        }
    }

    fn context(&self, id: u8) -> Option<&dicom_ul::pdu::PresentationContextNegotiated> {
        self.link
            .contexts
            .iter()
            .find(|pc| pc.id == id && pc.reason == PresentationContextResultReason::Acceptance)
    }

    async fn on_request(&mut self, context_id: u8, request: Request) -> Result<(), Abort> {
        let Some(pc) = self.context(context_id).cloned() else {
            return Err(Abort(
                "aborted: protocol error",
                format!("a request on presentation context {context_id}, which was not accepted"),
            ));
        };
        match request {
            Request::Echo { message_id } => {
                self.counts.echoes += 1;
                self.reply(context_id, command::echo_response(message_id))
                    .await
            }
            Request::Store {
                message_id,
                sop_class_uid,
                sop_instance_uid,
                has_data_set,
            } => {
                if !has_data_set {
                    self.counts.failed += 1;
                    let rsp = command::store_response(
                        message_id,
                        &sop_class_uid,
                        &sop_instance_uid,
                        status::CANNOT_UNDERSTAND,
                        Some("a C-STORE request without a data set"),
                    );
                    return self.reply(context_id, rsp).await;
                }
                let refusal =
                    (pc.abstract_syntax.trim_end_matches('\0') != sop_class_uid).then(|| {
                        (
                            status::DATA_SET_DOES_NOT_MATCH_SOP_CLASS,
                            format!(
                                "SOP Class {sop_class_uid} sent on a {} context",
                                pc.abstract_syntax
                            ),
                        )
                    });
                let ids = Ids {
                    context_id,
                    message_id,
                    sop_class_uid,
                    sop_instance_uid,
                };
                let inc = self
                    .start_incoming(ids, &pc.transfer_syntax, refusal)
                    .await
                    .map_err(|e| Abort("aborted: local I/O error", e.to_string()))?;
                self.incoming = Some(inc);
                Ok(())
            }
            Request::Other { command_field } => Err(Abort(
                "aborted: unsupported operation",
                format!("command field {command_field:#06x} is not served here"),
            )),
        }
    }

    async fn start_incoming(
        &self,
        ids: Ids,
        transfer_syntax: &str,
        refusal: Option<(u16, String)>,
    ) -> std::io::Result<Incoming> {
        let file = tempfile::Builder::new()
            .prefix("dimse-")
            .tempfile_in(self.shared.archive.tmp_dir())?;
        let out = tokio::fs::File::from_std(file.reopen()?);
        let header = part10_header(
            &ids.sop_class_uid,
            &ids.sop_instance_uid,
            transfer_syntax.trim_end_matches('\0'),
        )?;
        let mut inc = Incoming {
            ids,
            file,
            out,
            hasher: Sha256::new(),
            len: 0,
            over_limit: false,
            refusal,
        };
        inc.hasher.update(&header);
        inc.out.write_all(&header).await?;
        inc.len = header.len() as u64;
        Ok(inc)
    }

    async fn reply(&mut self, context_id: u8, data: Vec<u8>) -> Result<(), Abort> {
        let pdu = Pdu::PData {
            data: vec![PDataValue {
                presentation_context_id: context_id,
                value_type: PDataValueType::Command,
                is_last: true,
                data,
            }],
        };
        self.link
            .send(&pdu)
            .await
            .map_err(|e| Abort("aborted: cannot send a response", e.to_string()))
    }

    /// The whole data set is in: store it and answer.
    async fn finish(&mut self, inc: Incoming) -> Result<(), Abort> {
        let ids = inc.ids.clone();
        let mut patient = None;
        let (code, comment, study_uid) = match self.store(inc, &mut patient).await {
            Ok(report) => {
                let (code, comment) = outcome(&report);
                (code, comment, report.study_uid)
            }
            Err(refusal) => (refusal.0, Some(refusal.1), None),
        };
        match code {
            status::SUCCESS if comment.is_some() => self.counts.duplicates += 1,
            status::SUCCESS => self.counts.stored += 1,
            _ => {
                self.counts.failed += 1;
                tracing::info!(
                    status = format!("{code:04X}"),
                    reason = comment.as_deref().unwrap_or(""),
                    "C-STORE refused"
                );
            }
        }
        let record = self.store_record(&ids, code, study_uid.as_deref(), patient.as_deref());
        if self.shared.audit.record(&record).await.is_err() {
            return Err(Abort(
                "aborted: the audit trail cannot be written",
                String::new(),
            ));
        }
        let comment = comment.filter(|_| code != status::SUCCESS);
        let rsp = command::store_response(
            ids.message_id,
            &ids.sop_class_uid,
            &ids.sop_instance_uid,
            code,
            comment.as_deref(),
        );
        self.reply(ids.context_id, rsp).await
    }

    /// Stores the object; `patient` gets its Patient ID when it can be read.
    async fn store(
        &self,
        mut inc: Incoming,
        patient: &mut Option<String>,
    ) -> Result<FileReport, (u16, String)> {
        if let Some(r) = inc.refusal.take() {
            return Err(r);
        }
        if inc.over_limit {
            return Err((
                status::OUT_OF_RESOURCES,
                format!(
                    "the object exceeds the limit of {} bytes",
                    self.shared.config.max_object_bytes
                ),
            ));
        }
        let io = |e: std::io::Error| {
            tracing::error!(error = %e, "cannot write a received object");
            (
                status::OUT_OF_RESOURCES,
                "the server could not write the object".to_owned(),
            )
        };
        inc.out.flush().await.map_err(io)?;
        let path = inc.file.path().to_owned();
        let id = tokio::task::spawn_blocking(move || identity(&path))
            .await
            .unwrap_or_default();
        let (class, instance) = (id.sop_class_uid, id.sop_instance_uid);
        *patient = id.patient_id;
        if let Some(class) = class.filter(|c| *c != inc.ids.sop_class_uid) {
            return Err((
                status::DATA_SET_DOES_NOT_MATCH_SOP_CLASS,
                format!(
                    "the data set is a {class}, the command says {}",
                    inc.ids.sop_class_uid
                ),
            ));
        }
        if instance.is_some_and(|i| i != inc.ids.sop_instance_uid) {
            return Err((
                status::DATA_SET_DOES_NOT_MATCH_SOP_CLASS,
                "the data set's SOP Instance UID is not the command's".to_owned(),
            ));
        }
        drop(inc.out);
        let spooled = Spooled {
            file: inc.file,
            len: inc.len,
            sha256: hex::encode(inc.hasher.finalize()),
        };
        Ok(self
            .shared
            .archive
            .ingest(None, spooled, None, &self.transfer)
            .await)
    }
}

impl<S: Wire> Session<'_, S> {
    /// The audit record of a C-STORE: the patient (hashed), the study, the
    /// instance, the status.
    fn store_record(
        &self,
        ids: &Ids,
        code: u16,
        study_uid: Option<&str>,
        patient_id: Option<&str>,
    ) -> Record {
        let calling = self.link.calling_ae.clone();
        let peer = self.peer;
        let indicator = if code == status::SUCCESS { 0 } else { 4 };
        let mut r = Record::new(
            EventId::DicomInstancesTransferred,
            Action::C,
            dimse_participant(&calling, peer),
            "C-STORE".to_owned(),
        )
        .outcome(indicator, format!("DICOM {code:04X}H"));
        r.participant_object_identification
            .extend(patient_id.and_then(|p| self.shared.audit.patient(p)));
        r.participant_object_identification
            .extend(study_uid.map(Object::study));
        r.participant_object_identification
            .push(Object::instance(&ids.sop_instance_uid));
        r
    }
}

/// A DIMSE caller in the audit trail: the calling AE title as the user
/// (and as `AETITLES=` in AlternativeUserID, PS3.15 A.5.2.1), and its address.
fn dimse_participant(calling_ae: &str, peer: SocketAddr) -> Participant {
    Participant::new(
        calling_ae.to_owned(),
        Some(format!("AETITLES={calling_ae}")),
        peer.ip(),
    )
}

/// The audit record of an association accepted (0) or refused (4).
fn association_record(
    calling_ae: &str,
    peer: SocketAddr,
    indicator: u8,
    description: impl Into<String>,
) -> Record {
    Record::new(
        EventId::UserAuthentication,
        Action::E,
        dimse_participant(calling_ae, peer),
        "A-ASSOCIATE".to_owned(),
    )
    .outcome(indicator, description)
}

/// Appends a data set fragment, unless the object is already over the limit.
async fn write_fragment(inc: &mut Incoming, data: &[u8], max: u64) -> std::io::Result<()> {
    if inc.over_limit || inc.refusal.is_some() {
        return Ok(());
    }
    if inc.len + data.len() as u64 > max {
        inc.over_limit = true;
        // Give the space back now; the rest of the object is dropped.
        inc.out.set_len(0).await?;
        return Ok(());
    }
    inc.hasher.update(data);
    inc.out.write_all(data).await?;
    inc.len += data.len() as u64;
    Ok(())
}

/// The archive's outcome as a C-STORE status and comment. A duplicate is a
/// success (with a comment kept for the counts only).
fn outcome(report: &FileReport) -> (u16, Option<String>) {
    let reason = report.reason.clone();
    match report.status {
        FileStatus::Stored => (status::SUCCESS, None),
        FileStatus::Duplicate => (status::SUCCESS, Some("duplicate".into())),
        // A correction, accepted under --overwrite-instances.
        FileStatus::Replaced => (status::SUCCESS, Some("replaced".into())),
        // The archive's reason is longer than an Error Comment's 64 characters.
        FileStatus::Conflict => (
            status::CANNOT_UNDERSTAND,
            Some("SOP Instance UID already stored with other content; kept".into()),
        ),
        FileStatus::Refused | FileStatus::Skipped => {
            let code = match report.failure_code {
                Some(status::OUT_OF_RESOURCES) => status::OUT_OF_RESOURCES,
                Some(status::DATA_SET_DOES_NOT_MATCH_SOP_CLASS) => {
                    status::DATA_SET_DOES_NOT_MATCH_SOP_CLASS
                }
                Some(status::PROCESSING_FAILURE) => status::PROCESSING_FAILURE,
                _ => status::CANNOT_UNDERSTAND,
            };
            (code, reason)
        }
    }
}

/// Preamble, "DICM" and the file meta group of a received object. It is the
/// same for every copy of an instance received in one transfer syntax (no
/// sender AE title in it), so a re-send is recognised as a duplicate.
pub fn part10_header(
    sop_class_uid: &str,
    sop_instance_uid: &str,
    transfer_syntax: &str,
) -> std::io::Result<Vec<u8>> {
    let meta = FileMetaTableBuilder::new()
        .media_storage_sop_class_uid(sop_class_uid)
        .media_storage_sop_instance_uid(sop_instance_uid)
        .transfer_syntax(transfer_syntax)
        .build()
        .map_err(std::io::Error::other)?;
    let mut out = vec![0u8; 128];
    out.extend_from_slice(b"DICM");
    meta.write(&mut out).map_err(std::io::Error::other)?;
    Ok(out)
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn the_header_is_part10_and_ends_where_the_data_set_starts() {
        let h = part10_header("1.2.840.10008.5.1.4.1.1.2", "1.2.3", "1.2.840.10008.1.2").unwrap();
        assert_eq!(&h[128..132], b"DICM");
        let off = crate::imaging::part10::dataset_offset(&h[..]).unwrap();
        assert_eq!(off, Some(h.len() as u64));
        let meta = dicom_object::meta::FileMetaTable::from_reader(&h[128..]).unwrap();
        assert_eq!(meta.transfer_syntax(), "1.2.840.10008.1.2");
        assert_eq!(meta.media_storage_sop_instance_uid(), "1.2.3");
    }

    #[test]
    fn archive_outcomes_map_to_c_store_statuses() {
        let mut r = FileReport::refused(None, "x", 0xC122);
        assert_eq!(outcome(&r).0, status::CANNOT_UNDERSTAND);
        r.failure_code = Some(0xA700);
        assert_eq!(outcome(&r).0, status::OUT_OF_RESOURCES);
        r.failure_code = Some(0xA900);
        assert_eq!(outcome(&r).0, status::DATA_SET_DOES_NOT_MATCH_SOP_CLASS);
        r.status = FileStatus::Conflict;
        let (code, comment) = outcome(&r);
        assert_eq!(code, status::CANNOT_UNDERSTAND);
        assert!(comment.unwrap().len() <= 64);
        r.status = FileStatus::Duplicate;
        assert_eq!(outcome(&r).0, status::SUCCESS);
    }
}
