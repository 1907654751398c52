//! The audit trail: answered requests survive a kill -9, and DIMSE
//! associations (DCMTK's echoscu and storescu) and C-STOREs are recorded.

use reqwest::Method;

use super::audit_records;
use crate::support::app::{App, temp_dir};
use crate::support::dicom::instance_uid;
use crate::support::fixtures::pattern_study;
use crate::support::peers::{peer, run};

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
