//! The audit trail: answered requests survive a kill -9, and DIMSE
//! associations (DCMTK's echoscu and storescu) and C-STOREs are recorded.

use reqwest::Method;

use super::audit_records;
use crate::support::app::{App, temp_dir};
use crate::support::dicom::instance_uid;
use crate::support::fixtures::{pattern_study, read, two_studies};
use crate::support::peers::{peer, run};
use crate::support::studies::stow;

#[tokio::test]
async fn a_kill_9_loses_no_answered_record() {
    let dir = temp_dir("audit-kill");
    let audit = dir.join("audit.log");
    let mut app = App::start(&["--audit-log", audit.to_str().unwrap()]);
    // 64 at once and 20 in a row; every answered one must be on record.
    let mut answered = 0;
    let reads = (0..64).map(|_| app.send(Method::GET, "/v1/analyses", &[], "", None, None));
    for r in futures_util::future::join_all(reads).await {
        assert_eq!(r.status, 200);
        answered += 1;
    }
    for _ in 0..20 {
        let r = app
            .send(Method::GET, "/v1/studies", &[], "", None, None)
            .await;
        assert_eq!(r.status, 200);
        answered += 1;
    }
    app.kill(); // SIGKILL: no shutdown path runs
    let records = audit_records(&audit);
    assert_eq!(records.len(), answered);
    assert!(records.iter().all(|r| r["EventID"] == "Query"
        && r["ActiveParticipant"]["UserID"] == "anonymous"
        && r["EventOutcomeDescription"] == "HTTP 200"));
}

#[tokio::test]
async fn associations_and_c_stores_are_recorded() {
    if peer("echoscu").is_none() || peer("storescu").is_none() {
        return;
    }
    let dir = temp_dir("audit-dimse");
    let audit = dir.join("audit.log");
    let app = App::start_in(
        &dir.join("data"),
        &[
            "--workers",
            "0",
            "--dicom-listen",
            "127.0.0.1:0",
            "--audit-log",
            audit.to_str().unwrap(),
        ],
    );
    let addr = app.dicom.unwrap();
    let (h, p) = (addr.ip().to_string(), addr.port().to_string());
    assert!(run("echoscu", &["-aet", "MODALITY1", "-aec", "CTAFLOW", &h, &p]).ok);
    assert!(!run("echoscu", &["-aet", "MODALITY1", "-aec", "WRONGAE", &h, &p]).ok);
    let (_, files) = pattern_study("audit-dimse");
    let mut args = vec![
        "-aet".to_owned(),
        "SCANNER7".into(),
        "-aec".into(),
        "CTAFLOW".into(),
        h,
        p,
    ];
    args.extend(files.iter().take(3).map(|f| f.display().to_string()));
    let args: Vec<&str> = args.iter().map(String::as_str).collect();
    let r = run("storescu", &args);
    assert!(r.ok, "{}", r.out);

    let records = audit_records(&audit);
    let logins: Vec<_> = records
        .iter()
        .filter(|r| r["Request"] == "A-ASSOCIATE")
        .collect();
    assert_eq!(logins.len(), 3, "{logins:#?}");
    assert_eq!(logins[0]["ActiveParticipant"]["UserID"], "MODALITY1");
    assert_eq!(
        logins[0]["ActiveParticipant"]["AlternativeUserID"],
        "AETITLES=MODALITY1"
    );
    assert_eq!(logins[0]["EventOutcomeIndicator"], 0);
    assert_eq!(logins[1]["EventOutcomeIndicator"], 4);
    assert!(
        logins[1]["EventOutcomeDescription"]
            .as_str()
            .unwrap()
            .contains("called AE title")
    );
    let stores: Vec<_> = records
        .iter()
        .filter(|r| r["Request"] == "C-STORE")
        .collect();
    assert_eq!(stores.len(), 3);
    let sent: Vec<String> = files.iter().take(3).map(|f| instance_uid(f)).collect();
    for (record, uid) in stores.iter().zip(&sent) {
        assert_eq!(record["EventID"], "DICOMInstancesTransferred");
        assert_eq!(record["EventOutcomeDescription"], "DICOM 0000H");
        assert_eq!(record["ActiveParticipant"]["UserID"], "SCANNER7");
        let objects = record["ParticipantObjectIdentification"]
            .as_array()
            .unwrap();
        assert!(
            objects
                .iter()
                .any(|o| o["ParticipantObjectIDTypeCode"] == "StudyInstanceUID")
        );
        assert!(
            objects
                .iter()
                .any(|o| o["ParticipantObjectID"] == uid.as_str())
        );
    }
}

/// The Study Instance UID of a file.
fn study_of(path: &std::path::Path) -> String {
    let obj = dicom_object::open_file(path).unwrap();
    let uid = obj
        .element(dicom_dictionary_std::tags::STUDY_INSTANCE_UID)
        .unwrap()
        .to_str()
        .unwrap();
    uid.trim_end_matches('\0').trim().to_owned()
}

/// The digest a patient must have: SHA-256 of the salt then the ID, 16 bytes.
fn digest(salt: &[u8], patient_id: &str) -> String {
    use sha2::{Digest, Sha256};
    let mut h = Sha256::new();
    h.update(salt);
    h.update(patient_id.as_bytes());
    format!("sha256:{}", hex::encode(&h.finalize()[..16]))
}

/// The last record of `request`.
fn last<'a>(records: &'a [serde_json::Value], request: &str) -> &'a serde_json::Value {
    records
        .iter()
        .rev()
        .find(|r| r["Request"] == request)
        .unwrap_or_else(|| panic!("no record of {request}: {records:#?}"))
}

/// The patient digests a record names.
fn patients_in(record: &serde_json::Value) -> Vec<String> {
    record["ParticipantObjectIdentification"]
        .as_array()
        .map(|objects| {
            objects
                .iter()
                .filter(|o| o["ParticipantObjectIDTypeCode"] == "PatientNumber")
                .map(|o| {
                    assert_eq!(o["ParticipantObjectTypeCode"], 1);
                    assert_eq!(o["ParticipantObjectTypeCodeRole"], 1);
                    o["ParticipantObjectID"].as_str().unwrap().to_owned()
                })
                .collect()
        })
        .unwrap_or_default()
}

#[tokio::test]
async fn http_records_name_the_patient_as_the_salted_digest() {
    let dir = temp_dir("audit-patients");
    let data = dir.join("data");
    let audit = dir.join("audit.log");
    let app = App::start_in(
        &data,
        &["--workers", "0", "--audit-log", audit.to_str().unwrap()],
    );
    let (_, pa, _, pb) = two_studies("audit-patients");
    let study_a = study_of(&pa[0]);
    // STOW-RS of study A (PID-A); POST /v1/studies of one file of B (PID-B).
    assert_eq!(stow(&app, &read(&pa)).await.status, 200);
    let r = app
        .send(
            Method::POST,
            "/v1/studies",
            &[],
            "",
            Some(("application/dicom", std::fs::read(&pb[0]).unwrap())),
            None,
        )
        .await;
    assert_eq!(r.status, 200, "{}", r.text);
    assert_eq!(
        app.get("/v1/studies/{study_uid}", &[&study_a]).await.status,
        200
    );
    let png = app
        .get("/v1/studies/{study_uid}/slice.png", &[&study_a])
        .await;
    assert_eq!(png.status, 200, "{}", png.text);
    let r = app
        .send(
            Method::POST,
            "/v1/studies/{study_uid}/analyses",
            &[&study_a],
            "",
            None,
            None,
        )
        .await;
    assert_eq!(r.status, 202, "{}", r.text);
    let id = r.json()["id"].as_str().unwrap().to_owned();
    assert_eq!(app.get("/v1/analyses/{id}", &[&id]).await.status, 200);
    let missing = app.get("/v1/studies/{study_uid}", &["1.2.3.4"]).await;
    assert_eq!(missing.status, 404);

    let salt = std::fs::read(data.join("audit-salt")).unwrap();
    assert_eq!(salt.len(), 32);
    let (a, b) = (digest(&salt, "PID-A"), digest(&salt, "PID-B"));
    let records = audit_records(&audit);
    assert_eq!(
        patients_in(last(&records, "POST /dicomweb/studies")),
        [a.as_str()]
    );
    assert_eq!(
        patients_in(last(&records, "POST /v1/studies")),
        [b.as_str()]
    );
    let reads: Vec<_> = records
        .iter()
        .filter(|r| r["Request"] == "GET /v1/studies/{study_uid}")
        .collect();
    assert_eq!(reads.len(), 2);
    assert_eq!(patients_in(reads[0]), [a.as_str()]);
    // The study nobody stored: no patient, and still a record.
    assert_eq!(patients_in(reads[1]), Vec::<String>::new());
    assert_eq!(reads[1]["EventOutcomeDescription"], "HTTP 404");
    for request in [
        "GET /v1/studies/{study_uid}/slice.png",
        "POST /v1/studies/{study_uid}/analyses",
        "GET /v1/analyses/{id}",
    ] {
        assert_eq!(
            patients_in(last(&records, request)),
            [a.as_str()],
            "{request}"
        );
    }
    let text = std::fs::read_to_string(&audit).unwrap();
    assert!(!text.contains("PID-A") && !text.contains("PID-B"), "{text}");
    assert!(!text.contains("Doe^Jane") && !text.contains("Roe^Richard"));
}
