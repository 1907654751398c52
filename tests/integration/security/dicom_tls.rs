//! DICOM TLS with a CA made by the openssl CLI: DCMTK's echoscu and
//! storescu with `+tls` against the listener (a client certificate of the
//! CA required), a report sent to DCMTK's `storescp +tls` through a
//! `tls://` destination, and the refusals: no client certificate, another
//! CA's, plain DICOM on the TLS port, TLS on the plain port, bad files.

use std::net::SocketAddr;
use std::path::Path;
use std::process::Command;
use std::time::Duration;

use crate::support::app::{App, temp_dir};
use crate::support::dicom::{assert_same_instances, files_under, instance_uid, stored};
use crate::support::fixtures::pattern_study;
use crate::support::peers::{peer, run, storescp_with};

use super::{audit_records, issue, p};

fn host_port(addr: SocketAddr) -> (String, String) {
    (addr.ip().to_string(), addr.port().to_string())
}

/// `echoscu` with these TLS options (none: plain DICOM).
fn echo(addr: SocketAddr, tls: &[&str]) -> crate::support::peers::Run {
    let (h, p) = host_port(addr);
    let mut args = tls.to_vec();
    args.extend(["-aet", "MODALITY", "-aec", "CTAFLOW", &h, &p]);
    run("echoscu", &args)
}

/// The SHA-256 of a certificate's DER, as openssl prints it, in lower-case hex.
fn fingerprint(cert: &Path) -> String {
    let r = run(
        "openssl",
        &["x509", "-noout", "-fingerprint", "-sha256", "-in", p(cert)],
    );
    assert!(r.ok, "{}", r.out);
    let hex = r.out.trim().rsplit('=').next().unwrap_or_default();
    hex.replace(':', "").to_ascii_lowercase()
}

/// Two CAs: `dir/ca.pem` signs `server` and `client`; `dir/other/ca.pem`
/// signs `stranger`.
fn certificates(dir: &Path) {
    issue(dir, "server");
    issue(dir, "client");
    let other = dir.join("other");
    std::fs::create_dir_all(&other).unwrap();
    issue(&other, "stranger");
}

fn tls_app(dir: &Path) -> App {
    let audit = dir.join("audit.log");
    App::start_in(
        &dir.join("data"),
        &[
            "--workers",
            "0",
            "--dicom-listen",
            "127.0.0.1:0",
            "--dicom-tls-cert",
            p(&dir.join("server.pem")),
            "--dicom-tls-key",
            p(&dir.join("server.key")),
            "--dicom-tls-ca",
            p(&dir.join("ca.pem")),
            "--audit-log",
            p(&audit),
        ],
    )
}

#[tokio::test]
async fn dcmtk_over_dicom_tls_needs_a_client_certificate_of_the_ca() {
    if peer("openssl").is_none() || peer("echoscu").is_none() || peer("storescu").is_none() {
        return;
    }
    let dir = temp_dir("dicom-tls");
    certificates(&dir);
    let app = tls_app(&dir);
    let addr = app.dicom.expect("the DICOM address is logged");
    let (key, cert, ca) = (
        dir.join("client.key"),
        dir.join("client.pem"),
        dir.join("ca.pem"),
    );
    let with_cert = ["+tls", p(&key), p(&cert), "+cf", p(&ca)];
    let ok = echo(addr, &with_cert);
    assert!(ok.ok, "{}", ok.out);

    let (_, files) = pattern_study("dicom-tls");
    let sent = &files[..3];
    let (h, port) = host_port(addr);
    let mut args: Vec<String> = with_cert.iter().map(|s| (*s).to_owned()).collect();
    args.extend(["-aet", "SCANNER", "-aec", "CTAFLOW", &h, &port].map(String::from));
    args.extend(sent.iter().map(|f| f.display().to_string()));
    let args: Vec<&str> = args.iter().map(String::as_str).collect();
    let r = run("storescu", &args);
    assert!(r.ok, "{}", r.out);
    assert_same_instances(sent, &stored(&dir.join("data")));

    // Refused: no client certificate, another CA's, plain DICOM.
    let anonymous = echo(addr, &["+tla", "+cf", p(&ca)]);
    assert!(!anonymous.ok, "a client without a certificate got in");
    let other = dir.join("other");
    let stranger = echo(
        addr,
        &[
            "+tls",
            p(&other.join("stranger.key")),
            p(&other.join("stranger.pem")),
            "+cf",
            p(&ca),
        ],
    );
    assert!(!stranger.ok, "another CA's certificate got in");
    assert!(!echo(addr, &[]).ok, "plain DICOM got in on the TLS port");

    let records = audit_records(&dir.join("audit.log"));
    let logins: Vec<_> = records
        .iter()
        .filter(|r| r["Request"] == "A-ASSOCIATE")
        .collect();
    let description = |r: &serde_json::Value| {
        r["EventOutcomeDescription"]
            .as_str()
            .unwrap_or_default()
            .to_owned()
    };
    let accepted = format!(
        "association accepted over TLS; client certificate SHA-256 {}",
        fingerprint(&cert)
    );
    assert_eq!(logins.len(), 5, "{logins:#?}");
    assert_eq!(description(logins[0]), accepted);
    assert_eq!(logins[0]["ActiveParticipant"]["UserID"], "MODALITY");
    assert_eq!(description(logins[1]), accepted);
    assert_eq!(logins[1]["ActiveParticipant"]["UserID"], "SCANNER");
    for refused in &logins[2..] {
        assert_eq!(refused["EventOutcomeIndicator"], 4);
        assert!(
            description(refused).starts_with("login-failure: TLS handshake"),
            "{refused}"
        );
    }
    assert!(
        description(logins[2]).contains("no certificates"),
        "{}",
        description(logins[2])
    );
    let stores: Vec<_> = records
        .iter()
        .filter(|r| r["Request"] == "C-STORE")
        .collect();
    assert_eq!(stores.len(), 3);
    assert!(
        stores
            .iter()
            .all(|r| r["EventOutcomeDescription"] == "DICOM 0000H"
                && r["ActiveParticipant"]["UserID"] == "SCANNER")
    );
    // The patient, as the salted digest of its ID: never the ID itself.
    let salt = std::fs::read(dir.join("data").join("audit-salt")).unwrap();
    for (record, file) in stores.iter().zip(sent) {
        let id = patient_id(file);
        let digest = {
            use sha2::Digest;
            let mut h = sha2::Sha256::new();
            h.update(&salt);
            h.update(id.as_bytes());
            format!("sha256:{}", hex::encode(&h.finalize()[..16]))
        };
        let objects = record["ParticipantObjectIdentification"]
            .as_array()
            .unwrap();
        let patient: Vec<_> = objects
            .iter()
            .filter(|o| o["ParticipantObjectIDTypeCode"] == "PatientNumber")
            .collect();
        assert_eq!(patient.len(), 1, "{record}");
        assert_eq!(patient[0]["ParticipantObjectID"], digest.as_str());
        assert!(
            !record.to_string().contains(&id),
            "the patient ID in clear: {record}"
        );
    }
}

fn patient_id(file: &Path) -> String {
    let obj = dicom_object::open_file(file).unwrap();
    let id = obj
        .element(dicom_dictionary_std::tags::PATIENT_ID)
        .unwrap()
        .to_str()
        .unwrap();
    let id = id.trim().to_owned();
    assert!(!id.is_empty());
    id
}

/// TLS on the plain listener is refused and said so; plain DICOM still works.
#[tokio::test]
async fn a_tls_caller_on_a_plain_listener_is_refused_and_plain_callers_served() {
    if peer("openssl").is_none() || peer("echoscu").is_none() {
        return;
    }
    let dir = temp_dir("dicom-plain");
    certificates(&dir);
    let app = App::start_in(
        &dir.join("data"),
        &["--workers", "0", "--dicom-listen", "127.0.0.1:0"],
    );
    let addr = app.dicom.unwrap();
    let (key, cert, ca) = (
        dir.join("client.key"),
        dir.join("client.pem"),
        dir.join("ca.pem"),
    );
    let tls = echo(addr, &["+tls", p(&key), p(&cert), "+cf", p(&ca)]);
    assert!(!tls.ok);
    let plain = echo(addr, &[]);
    assert!(plain.ok, "{}", plain.out);
    let deadline = std::time::Instant::now() + Duration::from_secs(5);
    while !app
        .logs()
        .iter()
        .any(|l| l.contains("a TLS handshake on the plain DICOM port"))
    {
        assert!(std::time::Instant::now() < deadline, "{:#?}", app.logs());
        std::thread::sleep(Duration::from_millis(20));
    }
}

/// A `tls://` destination: the report reaches DCMTK's `storescp +tls`,
/// which requires our certificate; a peer whose certificate another CA
/// signed is not sent to.
#[tokio::test]
async fn a_report_reaches_storescp_over_dicom_tls_and_another_cas_peer_is_refused() {
    if peer("openssl").is_none() || peer("storescp").is_none() {
        return;
    }
    let dir = temp_dir("dicom-tls-report");
    certificates(&dir);
    let out_dir = dir.join("received");
    std::fs::create_dir_all(&out_dir).unwrap();
    let scp = storescp_with(
        "PACS",
        &out_dir,
        &[
            "+tls",
            p(&dir.join("server.key")),
            p(&dir.join("server.pem")),
            "+cf",
            p(&dir.join("ca.pem")),
        ],
    );
    let tls = ctaflow::service::tls::DicomTls::load(
        Some(&dir.join("client.pem")),
        Some(&dir.join("client.key")),
        Some(&dir.join("ca.pem")),
    )
    .unwrap();
    let (_, files) = pattern_study("dicom-tls-report");
    let objects: Vec<Vec<u8>> = files[..2]
        .iter()
        .map(|f| std::fs::read(f).unwrap())
        .collect();
    let flag = format!("pacs=tls://PACS@127.0.0.1:{}", scp.port);
    let mut destinations =
        ctaflow::service::delivery::parse_all(std::slice::from_ref(&flag), None).unwrap();
    ctaflow::service::delivery::with_tls(&mut destinations, tls.client.as_ref()).unwrap();
    let sender = ctaflow::service::delivery::sender(&destinations[0], Duration::from_secs(20));
    sender
        .send("1.2.3", &objects)
        .await
        .expect("delivered over TLS");
    let received: std::collections::HashMap<String, std::path::PathBuf> = files_under(&out_dir)
        .into_iter()
        .map(|f| (instance_uid(&f), f))
        .collect();
    assert_eq!(received.len(), 2);
    assert_same_instances(&files[..2], &received);

    // A peer with another CA's certificate: not sent to.
    let other = dir.join("other");
    let stranger_dir = dir.join("stranger-received");
    std::fs::create_dir_all(&stranger_dir).unwrap();
    let stranger = storescp_with(
        "PACS",
        &stranger_dir,
        &[
            "+tls",
            p(&other.join("stranger.key")),
            p(&other.join("stranger.pem")),
            "-ic",
        ],
    );
    let flag = format!("stranger=tls://PACS@127.0.0.1:{}", stranger.port);
    let mut destinations =
        ctaflow::service::delivery::parse_all(std::slice::from_ref(&flag), None).unwrap();
    ctaflow::service::delivery::with_tls(&mut destinations, tls.client.as_ref()).unwrap();
    let sender = ctaflow::service::delivery::sender(&destinations[0], Duration::from_secs(10));
    let refused = sender
        .send("1.2.3", &objects)
        .await
        .unwrap_err()
        .to_string();
    assert!(refused.to_lowercase().contains("certificate"), "{refused}");
    assert!(files_under(&stranger_dir).is_empty());
}

/// Bad DICOM TLS files stop the start with a message naming them; so does
/// a `tls://` destination without a CA to check it.
#[test]
fn bad_dicom_tls_files_or_an_unchecked_tls_destination_stop_the_start() {
    if peer("openssl").is_none() {
        return;
    }
    let dir = temp_dir("dicom-tls-bad");
    certificates(&dir);
    let garbage = dir.join("garbage.pem");
    std::fs::write(
        &garbage,
        "-----BEGIN CERTIFICATE-----\nnot base64!\n-----END CERTIFICATE-----\n",
    )
    .unwrap();
    let (cert, key, client_key, ca) = (
        p(&dir.join("server.pem")).to_owned(),
        p(&dir.join("server.key")).to_owned(),
        p(&dir.join("client.key")).to_owned(),
        p(&dir.join("ca.pem")).to_owned(),
    );
    let listen = ["--dicom-listen", "127.0.0.1:0"];
    let cases: Vec<(Vec<&str>, &str)> = vec![
        (
            vec!["--dicom-tls-cert", &cert, "--dicom-tls-key", &client_key],
            "do not fit together",
        ),
        (
            vec!["--dicom-tls-cert", p(&garbage), "--dicom-tls-key", &key],
            "not PEM",
        ),
        (
            vec![
                "--dicom-tls-cert",
                &cert,
                "--dicom-tls-key",
                &key,
                "--dicom-tls-ca",
                p(&garbage),
            ],
            "the CA file",
        ),
        (
            vec!["--dicom-tls-ca", &ca],
            "would leave the DICOM listener plain",
        ),
        (
            vec!["--report-destination", "pacs=tls://PACS@127.0.0.1:2762"],
            "needs --dicom-tls-ca",
        ),
    ];
    for (args, message) in cases {
        let out = Command::new(env!("CARGO_BIN_EXE_ctaflow"))
            .args(["serve", "--listen", "127.0.0.1:0", "--data-dir"])
            .arg(dir.join("data"))
            .args(listen)
            .args(&args)
            .output()
            .unwrap();
        let err = String::from_utf8_lossy(&out.stderr);
        assert!(
            !out.status.success() && err.contains(message),
            "{args:?} {message}: {err}"
        );
    }
}
