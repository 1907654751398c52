//! The audit trail: one JSON line per access to patient data or change,
//! per refused token and per DICOM association, with the field names of
//! the DICOM audit message (PS3.15 Annex A.5, after IHE ATNA). No pixel
//! data and no patient names go in; patient IDs only as salted digests.
//!
//! Durability: a record is written and `fdatasync`ed before the request it
//! records is answered. One writer thread takes every record waiting and
//! syncs them together (group commit), so parallel requests share a sync.

use std::io::Write;
use std::path::Path;
use std::sync::Arc;
use std::sync::mpsc;

use serde::Serialize;
use sha2::{Digest, Sha256};
use tokio::sync::oneshot;

#[derive(Debug, thiserror::Error)]
pub enum AuditError {
    #[error("cannot open the audit log {path}: {error}")]
    Open { path: String, error: std::io::Error },
    #[error("cannot make the audit salt {path}: {error}")]
    Salt { path: String, error: std::io::Error },
    #[error("the audit log cannot be written")]
    Write,
}

/// What happened (EventID of PS3.15 A.5.3, without spaces).
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize)]
pub enum EventId {
    DataImport,
    #[serde(rename = "DICOMInstancesAccessed")]
    DicomInstancesAccessed,
    #[serde(rename = "DICOMInstancesTransferred")]
    DicomInstancesTransferred,
    #[serde(rename = "DICOMStudyDeleted")]
    DicomStudyDeleted,
    Export,
    Query,
    UserAuthentication,
}

/// EventActionCode: Create, Read, Update, Delete, Execute.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize)]
pub enum Action {
    C,
    R,
    U,
    D,
    E,
}

/// EventOutcomeIndicator: 0 success, 4 minor failure (refused, not
/// found), 8 serious failure (the server's own error).
pub fn outcome_of_http(status: u16) -> u8 {
    match status {
        0..400 => 0,
        400..500 => 4,
        _ => 8,
    }
}

#[derive(Debug, Clone, Serialize)]
#[serde(rename_all = "PascalCase")]
pub struct Participant {
    /// The token's `sub`, a static token's label, or the calling AE title.
    #[serde(rename = "UserID")]
    pub user_id: String,
    /// `preferred_username`, or `AETITLES=<calling AE>` for DIMSE.
    #[serde(rename = "AlternativeUserID", skip_serializing_if = "Option::is_none")]
    pub alternative_user_id: Option<String>,
    pub user_is_requestor: bool,
    /// The client's IP address.
    #[serde(rename = "NetworkAccessPointID")]
    pub network_access_point_id: String,
    /// 2: an IP address.
    pub network_access_point_type_code: u8,
}

impl Participant {
    pub fn new(user_id: String, alternative: Option<String>, addr: std::net::IpAddr) -> Self {
        Self {
            user_id,
            alternative_user_id: alternative,
            user_is_requestor: true,
            network_access_point_id: addr.to_string(),
            network_access_point_type_code: 2,
        }
    }
}

/// ParticipantObjectIdentification: what was touched.
#[derive(Debug, Clone, Serialize)]
#[serde(rename_all = "PascalCase")]
pub struct Object {
    /// 1 person, 2 system object.
    pub participant_object_type_code: u8,
    /// 1 patient, 3 report, 4 resource (an analysis).
    pub participant_object_type_code_role: u8,
    /// StudyInstanceUID, SeriesInstanceUID, SOPInstanceUID, PatientNumber, AnalysisID.
    #[serde(rename = "ParticipantObjectIDTypeCode")]
    pub id_type: &'static str,
    #[serde(rename = "ParticipantObjectID")]
    pub id: String,
}

impl Object {
    pub fn study(uid: &str) -> Self {
        Self::system("StudyInstanceUID", 3, uid)
    }
    pub fn series(uid: &str) -> Self {
        Self::system("SeriesInstanceUID", 3, uid)
    }
    pub fn instance(uid: &str) -> Self {
        Self::system("SOPInstanceUID", 3, uid)
    }
    pub fn analysis(id: &str) -> Self {
        Self::system("AnalysisID", 4, id)
    }
    fn system(id_type: &'static str, role: u8, id: &str) -> Self {
        Self {
            participant_object_type_code: 2,
            participant_object_type_code_role: role,
            id_type,
            // A UID is at most 64 characters; an id of ours 36.
            id: id.chars().take(64).collect(),
        }
    }
}

#[derive(Debug, Clone, Serialize)]
#[serde(rename_all = "PascalCase")]
pub struct Record {
    pub event_date_time: String,
    #[serde(rename = "EventID")]
    pub event_id: EventId,
    pub event_action_code: Action,
    pub event_outcome_indicator: u8,
    /// `HTTP 200`, `DICOM 0000H`, or why a caller was refused.
    pub event_outcome_description: String,
    pub active_participant: Participant,
    #[serde(skip_serializing_if = "Vec::is_empty")]
    pub participant_object_identification: Vec<Object>,
    /// The operation: `GET /v1/studies/{study_uid}` (the route, never a
    /// query string: QIDO-RS queries carry patient names), or `C-STORE`.
    pub request: String,
}

impl Record {
    pub fn new(
        event_id: EventId,
        action: Action,
        participant: Participant,
        request: String,
    ) -> Self {
        Self {
            event_date_time: now(),
            event_id,
            event_action_code: action,
            event_outcome_indicator: 0,
            event_outcome_description: String::new(),
            active_participant: participant,
            participant_object_identification: Vec::new(),
            request,
        }
    }

    pub fn outcome(mut self, indicator: u8, description: impl Into<String>) -> Self {
        self.event_outcome_indicator = indicator;
        self.event_outcome_description = description.into();
        self
    }
}

fn now() -> String {
    time::OffsetDateTime::now_utc()
        .format(&time::format_description::well_known::Rfc3339)
        .unwrap_or_default()
}

struct Job {
    line: Vec<u8>,
    done: oneshot::Sender<bool>,
}

/// The trail, or nothing when `--audit-log` is not set.
#[derive(Clone, Default)]
pub struct Audit {
    inner: Option<Arc<Inner>>,
}

struct Inner {
    tx: std::sync::Mutex<mpsc::Sender<Job>>,
    salt: [u8; 32],
}

enum Sink {
    File(std::fs::File),
    Stderr,
}

impl Sink {
    fn write_all(&mut self, bytes: &[u8]) -> std::io::Result<()> {
        match self {
            Sink::File(f) => {
                f.write_all(bytes)?;
                f.sync_data()
            }
            Sink::Stderr => {
                let mut e = std::io::stderr().lock();
                e.write_all(bytes)?;
                e.flush()
            }
        }
    }
}

impl Audit {
    pub fn off() -> Self {
        Self::default()
    }

    pub fn is_on(&self) -> bool {
        self.inner.is_some()
    }

    /// Opens `target` (a file, appended to, or `-` for stderr); the salt of
    /// the patient ID digests lives in `salt_dir` (made once, kept, so a
    /// patient's digest stays the same across restarts).
    pub fn open(target: &str, salt_dir: &Path) -> Result<Self, AuditError> {
        let sink = if target == "-" {
            Sink::Stderr
        } else {
            let file = std::fs::OpenOptions::new()
                .create(true)
                .append(true)
                .open(target)
                .map_err(|error| AuditError::Open {
                    path: target.to_owned(),
                    error,
                })?;
            Sink::File(file)
        };
        let salt = salt(&salt_dir.join("audit-salt"))?;
        let (tx, rx) = mpsc::channel::<Job>();
        std::thread::Builder::new()
            .name("audit".into())
            .spawn(move || writer(sink, &rx))
            .map_err(|error| AuditError::Open {
                path: target.to_owned(),
                error,
            })?;
        Ok(Self {
            inner: Some(Arc::new(Inner {
                tx: std::sync::Mutex::new(tx),
                salt,
            })),
        })
    }

    /// The patient object of a Patient ID: a salted SHA-256, never the ID.
    pub fn patient(&self, patient_id: &str) -> Option<Object> {
        let inner = self.inner.as_ref()?;
        let mut h = Sha256::new();
        h.update(inner.salt);
        h.update(patient_id.as_bytes());
        Some(Object {
            participant_object_type_code: 1,
            participant_object_type_code_role: 1,
            id_type: "PatientNumber",
            id: format!("sha256:{}", hex::encode(&h.finalize()[..16])),
        })
    }

    /// Writes `record` and returns once it is on disk; `Err` when it cannot
    /// be (the caller then refuses to answer as if all were well).
    pub async fn record(&self, record: &Record) -> Result<(), AuditError> {
        let Some(inner) = &self.inner else {
            return Ok(());
        };
        let mut line = serde_json::to_vec(record).map_err(|_| AuditError::Write)?;
        line.push(b'\n');
        let (done, wait) = oneshot::channel();
        inner
            .tx
            .lock()
            .map_err(|_| AuditError::Write)?
            .send(Job { line, done })
            .map_err(|_| AuditError::Write)?;
        match wait.await {
            Ok(true) => Ok(()),
            _ => Err(AuditError::Write),
        }
    }
}

/// The salt, made with 32 random bytes on first use (mode 0600).
fn salt(path: &Path) -> Result<[u8; 32], AuditError> {
    let err = |error| AuditError::Salt {
        path: path.display().to_string(),
        error,
    };
    if let Ok(bytes) = std::fs::read(path)
        && let Ok(salt) = <[u8; 32]>::try_from(bytes.as_slice())
    {
        return Ok(salt);
    }
    let salt: [u8; 32] = rand::random();
    let mut options = std::fs::OpenOptions::new();
    options.write(true).create(true).truncate(true);
    #[cfg(unix)]
    std::os::unix::fs::OpenOptionsExt::mode(&mut options, 0o600);
    let mut f = options.open(path).map_err(err)?;
    f.write_all(&salt).map_err(err)?;
    f.sync_all().map_err(err)?;
    Ok(salt)
}

/// Group commit: every record waiting is written, then one sync, then
/// each waiting request is told.
fn writer(mut sink: Sink, rx: &mpsc::Receiver<Job>) {
    while let Ok(first) = rx.recv() {
        let mut jobs = vec![first];
        while jobs.len() < 1024
            && let Ok(more) = rx.try_recv()
        {
            jobs.push(more);
        }
        let bytes: Vec<u8> = jobs.iter().flat_map(|j| j.line.iter().copied()).collect();
        let ok = match sink.write_all(&bytes) {
            Ok(()) => true,
            Err(e) => {
                tracing::error!(error = %e, "the audit log cannot be written");
                false
            }
        };
        for j in jobs {
            let _ = j.done.send(ok);
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[tokio::test]
    async fn records_are_json_lines_with_atna_names_and_hashed_patients() {
        let dir = tempfile::tempdir().unwrap();
        let path = dir.path().join("audit.log");
        let audit = Audit::open(path.to_str().unwrap(), dir.path()).unwrap();
        let who = Participant::new("alice".into(), None, "10.1.2.3".parse().unwrap());
        let mut r = Record::new(
            EventId::Query,
            Action::E,
            who,
            "GET /dicomweb/studies".into(),
        )
        .outcome(0, "HTTP 200");
        r.participant_object_identification
            .push(audit.patient("PAT-0042").unwrap());
        r.participant_object_identification
            .push(Object::study("1.2.3"));
        audit.record(&r).await.unwrap();
        audit.record(&r).await.unwrap();
        let text = std::fs::read_to_string(&path).unwrap();
        assert_eq!(text.lines().count(), 2);
        let v: serde_json::Value = serde_json::from_str(text.lines().next().unwrap()).unwrap();
        assert_eq!(v["EventID"], "Query");
        assert_eq!(v["EventActionCode"], "E");
        assert_eq!(v["ActiveParticipant"]["UserID"], "alice");
        assert_eq!(v["ActiveParticipant"]["NetworkAccessPointID"], "10.1.2.3");
        let objects = v["ParticipantObjectIdentification"].as_array().unwrap();
        assert_eq!(objects[0]["ParticipantObjectIDTypeCode"], "PatientNumber");
        assert!(!text.contains("PAT-0042"));
        // The same patient, the same digest, after a restart.
        let again = Audit::open(path.to_str().unwrap(), dir.path()).unwrap();
        assert_eq!(
            again.patient("PAT-0042").unwrap().id,
            objects[0]["ParticipantObjectID"].as_str().unwrap()
        );
    }
}
