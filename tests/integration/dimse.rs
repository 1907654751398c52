//! DIMSE against real peers: DCMTK's echoscu, storescu and storescp, and
//! Orthanc pushing a study by C-STORE. What was stored is compared with
//! what was sent, data set byte for byte.

use std::collections::HashMap;
use std::net::SocketAddr;
use std::path::{Path, PathBuf};
use std::time::Duration;

use serde_json::json;

use ctaflow::phantom::writer::write_slice;
use ctaflow::service::dimse::{Peer, send};

use crate::support::app::{App, temp_dir};
use crate::support::dicom::{
    assert_same_instances, dataset_bytes, files_under, instance_uid, store_association, store_on,
    stored,
};
use crate::support::fixtures::{pattern_study, small_spec};
use crate::support::orthanc::Orthanc;
use crate::support::peers::{peer, run, storescp};

fn host_port(addr: SocketAddr) -> (String, String) {
    (addr.ip().to_string(), addr.port().to_string())
}

fn echo(addr: SocketAddr, calling: &str, called: &str) -> crate::support::peers::Run {
    let (h, p) = host_port(addr);
    run("echoscu", &["-aet", calling, "-aec", called, &h, &p])
}

/// `storescu -v`, or `-d` (which shows the responses' elements) with `debug`.
fn storescu(addr: SocketAddr, calling: &str, files: &[&Path]) -> crate::support::peers::Run {
    storescu_with(addr, calling, files, "-v")
}

fn storescu_with(
    addr: SocketAddr,
    calling: &str,
    files: &[&Path],
    verbosity: &str,
) -> crate::support::peers::Run {
    let (h, p) = host_port(addr);
    let mut args: Vec<String> = vec![verbosity.into(), "-aet".into(), calling.into()];
    args.extend(["-aec".into(), "CTAFLOW".into(), h, p]);
    args.extend(files.iter().map(|f| f.display().to_string()));
    let args: Vec<&str> = args.iter().map(String::as_str).collect();
    run("storescu", &args)
}

fn dicom_app(data: &Path, extra: &[&str]) -> App {
    let mut args = vec!["--workers", "0", "--dicom-listen", "127.0.0.1:0"];
    args.extend_from_slice(extra);
    App::start_in(data, &args)
}

/// The server's log lines with this message, once there are `n` of them
/// (the log is read by another thread; give it a moment).
fn logged(app: &App, message: &str, n: usize) -> Vec<serde_json::Value> {
    let deadline = std::time::Instant::now() + Duration::from_secs(5);
    loop {
        let lines: Vec<serde_json::Value> = app
            .logs()
            .iter()
            .filter_map(|l| serde_json::from_str::<serde_json::Value>(l).ok())
            .filter(|v| v["message"] == message)
            .collect();
        if lines.len() >= n || std::time::Instant::now() > deadline {
            return lines;
        }
        std::thread::sleep(Duration::from_millis(20));
    }
}

#[tokio::test]
async fn echoscu_is_answered_and_others_are_refused_with_the_reason() {
    if peer("echoscu").is_none() {
        return;
    }
    let app = dicom_app(&temp_dir("dimse-echo"), &[]);
    let addr = app.dicom.expect("the DICOM address is logged");
    let ok = echo(addr, "ECHOER", "CTAFLOW");
    assert!(ok.ok, "{}", ok.out);
    let wrong = echo(addr, "ECHOER", "SOMEONE");
    assert!(!wrong.ok);
    assert!(
        wrong.out.contains("Called AE Title Not Recognized"),
        "{}",
        wrong.out
    );
    let ready = app.get("/readyz", &[]).await.json();
    assert_eq!(ready["dicom"]["ae_title"], "CTAFLOW");
    assert_eq!(ready["dicom"]["listen"], addr.to_string());
    let closed = logged(&app, "association closed", 1);
    assert!(
        closed
            .iter()
            .any(|v| v["echoes"] == 1 && v["calling_ae"] == "ECHOER")
    );

    // With an allow list, only its AE title/host pairs get in.
    let app = dicom_app(
        &temp_dir("dimse-allow"),
        &[
            "--ae-title",
            "FLOWSCP",
            "--dicom-allow",
            "MODALITY@127.0.0.1,REMOTE@192.0.2.7",
        ],
    );
    let addr = app.dicom.unwrap();
    let ok = echo(addr, "MODALITY", "FLOWSCP");
    assert!(ok.ok, "{}", ok.out);
    for calling in ["ECHOER", "REMOTE"] {
        let r = echo(addr, calling, "FLOWSCP");
        assert!(!r.ok, "{calling} was let in");
        assert!(
            r.out.contains("Calling AE Title Not Recognized"),
            "{calling}: {}",
            r.out
        );
    }
    assert_eq!(
        logged(
            &app,
            "association refused: calling AE title and host not allowed",
            2
        )
        .len(),
        2
    );
    assert!(!echo(addr, "MODALITY", "CTAFLOW").ok);
}

#[tokio::test]
async fn storescu_stores_a_whole_study_and_resends_are_duplicates_or_conflicts() {
    if peer("storescu").is_none() {
        return;
    }
    let data = temp_dir("dimse-store");
    let app = dicom_app(&data, &[]);
    let addr = app.dicom.unwrap();
    let (spec, files) = pattern_study("dimse-store");
    let paths: Vec<&Path> = files.iter().map(PathBuf::as_path).collect();
    // One instance is already there, from STOW-RS with its own meta header.
    let mut body = b"--b7\r\nContent-Type: application/dicom\r\n\r\n".to_vec();
    body.extend(std::fs::read(&files[0]).unwrap());
    body.extend(b"\r\n--b7--\r\n");
    let ct = "multipart/related; type=\"application/dicom\"; boundary=b7";
    let r = app
        .send(
            reqwest::Method::POST,
            "/dicomweb/studies",
            &[],
            "",
            Some((ct, body)),
            None,
        )
        .await;
    assert_eq!(r.status, 200, "{}", r.text);
    let r = storescu(addr, "MODALITY", &paths);
    assert!(r.ok, "{}", r.out);
    assert!(
        !r.out.contains("Error") && !r.out.contains("Refused"),
        "{}",
        r.out
    );
    let s = app
        .get("/v1/studies/{study_uid}", &[&spec.study_uid()])
        .await
        .json();
    assert_eq!(s["instances"], 50, "{s}");
    assert_eq!(s["complete"], true, "{s}");
    let held = stored(&data);
    assert_eq!(held.len(), 50);
    assert_same_instances(&files, &held);
    let closed = logged(&app, "association closed", 1);
    assert_eq!(closed[0]["stored"], 49, "{closed:?}");
    assert_eq!(
        closed[0]["duplicates"], 1,
        "the STOW-RS copy is the same instance"
    );
    let uid0 = instance_uid(&files[0]);
    assert_eq!(
        std::fs::read(&held[&uid0]).unwrap(),
        std::fs::read(&files[0]).unwrap(),
        "the STOW-RS copy is kept as it came"
    );
    assert_eq!(closed[0]["calling_ae"], "MODALITY");

    // The same files again: success, nothing new.
    let r = storescu(addr, "MODALITY", &paths[..3]);
    assert!(r.ok, "{}", r.out);
    assert!(!r.out.contains("Failure"), "{}", r.out);
    assert_eq!(stored(&data).len(), 50);
    assert_eq!(logged(&app, "association closed", 2)[1]["duplicates"], 3);

    // Other content under a stored SOP Instance UID: refused, the stored one kept.
    let changed = temp_dir("dimse-store-conflict").join("changed.dcm");
    let hu = vec![7i16; (spec.rows * spec.columns) as usize];
    write_slice(&spec, 0, 0, &hu, &changed).unwrap();
    let r = storescu_with(addr, "MODALITY", &[&changed], "-d");
    assert!(r.out.contains("0xc000"), "{}", r.out);
    assert!(r.out.contains("already stored"), "{}", r.out);
    let held = stored(&data);
    assert_eq!(held.len(), 50);
    assert_same_instances(&files[..1], &held);
}

/// A file with a valid meta header for `uid` and `dataset` after it.
fn crafted(dir: &Path, name: &str, class: &str, uid: &str, dataset: &[u8]) -> PathBuf {
    let mut bytes =
        ctaflow::service::dimse::part10_header(class, uid, "1.2.840.10008.1.2.1").unwrap();
    bytes.extend_from_slice(dataset);
    let p = dir.join(name);
    std::fs::write(&p, bytes).unwrap();
    p
}

#[tokio::test]
async fn broken_data_sets_and_limits_fail_cleanly_and_the_server_stays_healthy() {
    if peer("echoscu").is_none() || peer("storescu").is_none() {
        return;
    }
    let data = temp_dir("dimse-bad");
    let app = dicom_app(&data, &["--dicom-max-object-bytes", "20000"]);
    let addr = app.dicom.unwrap();
    let (_, files) = pattern_study("dimse-bad");
    let dir = temp_dir("dimse-bad-crafted");
    let ct = "1.2.840.10008.5.1.4.1.1.2";
    let good_ds = dataset_bytes(&files[0]);
    let uid0 = instance_uid(&files[0]);
    let garbage = crafted(
        &dir,
        "garbage.dcm",
        ct,
        "1.2.3.4",
        b"this is not a data set, only text.",
    );
    let truncated = crafted(
        &dir,
        "truncated.dcm",
        ct,
        &uid0,
        &good_ds[..good_ds.len() - 100],
    );
    // A CT data set announced as MR.
    let mr = "1.2.840.10008.5.1.4.1.1.4";
    let mislabelled = crafted(&dir, "mislabelled.dcm", mr, &uid0, &good_ds);
    // Over the object limit (20000 bytes).
    let big_spec = {
        let mut s = small_spec("dimse-big");
        s.rows = 128;
        s.columns = 128;
        s
    };
    let big = temp_dir("dimse-bad-big").join("big.dcm");
    write_slice(&big_spec, 0, 0, &vec![0i16; 128 * 128], &big).unwrap();

    let mut peer = Peer::new("127.0.0.1", addr.port(), "CTAFLOW");
    peer.calling_ae_title = "TESTER".into();
    peer.timeout = Duration::from_secs(20);
    let sent = [garbage, truncated, mislabelled, big, files[0].clone()];
    let out = send(&peer, &sent).await.expect("one association");
    let statuses: Vec<Option<u16>> = out.iter().map(|o| o.status).collect();
    assert_eq!(
        statuses,
        [
            Some(0xC000),
            Some(0xC000),
            Some(0xA900),
            Some(0xA700),
            Some(0x0000)
        ],
        "{out:?}"
    );
    assert!(
        out[..4]
            .iter()
            .all(|o| o.error_comment.as_deref().is_some_and(|c| !c.is_empty())),
        "every failure says why: {out:?}"
    );
    assert!(
        out[3]
            .error_comment
            .as_deref()
            .unwrap_or("")
            .contains("20000"),
        "{out:?}"
    );
    let held = stored(&data);
    assert_eq!(held.len(), 1, "only the good file is stored");
    assert_same_instances(&files[..1], &held);
    // Nothing left behind in tmp/, and the server still answers.
    assert!(
        files_under(&data.join("tmp"))
            .iter()
            .all(|p| p.file_name().is_some_and(|n| n == ".lock")),
        "{:?}",
        files_under(&data.join("tmp"))
    );
    assert!(echo(addr, "ECHOER", "CTAFLOW").ok);
    assert_eq!(app.get("/healthz", &[]).await.status, 200);
    // storescu itself says what the server answered for an oversized object.
    let r = storescu(addr, "MODALITY", &[&sent[3]]);
    assert!(r.out.contains("Refused: OutOfResources"), "{}", r.out);
}

#[tokio::test]
async fn associations_over_the_limit_are_refused_as_local_limit_exceeded() {
    if peer("echoscu").is_none() {
        return;
    }
    let app = dicom_app(&temp_dir("dimse-busy"), &["--dicom-max-associations", "1"]);
    let addr = app.dicom.unwrap();
    // Hold one association open.
    let held = dicom_ul::ClientAssociationOptions::new()
        .calling_ae_title("HOLDER")
        .called_ae_title("CTAFLOW")
        .with_abstract_syntax("1.2.840.10008.1.1")
        .establish(addr)
        .expect("the first association");
    let r = echo(addr, "ECHOER", "CTAFLOW");
    assert!(!r.ok);
    assert!(r.out.contains("Local Limit Exceeded"), "{}", r.out);
    held.release().expect("release");
    // Once it is released, the next one gets in.
    let deadline = std::time::Instant::now() + Duration::from_secs(5);
    while !echo(addr, "ECHOER", "CTAFLOW").ok {
        assert!(
            std::time::Instant::now() < deadline,
            "the slot was not freed"
        );
        std::thread::sleep(Duration::from_millis(50));
    }
}

#[tokio::test]
async fn the_scu_sends_stored_files_to_storescp() {
    if peer("storescp").is_none() {
        return;
    }
    let out_dir = temp_dir("dimse-scu-out");
    let peer_scp = storescp("RECEIVER", &out_dir);
    let (_, files) = pattern_study("dimse-scu");
    let sent = &files[..4];
    let mut peer = Peer::new("127.0.0.1", peer_scp.port, "RECEIVER");
    peer.timeout = Duration::from_secs(20);
    let out = send(&peer, sent).await.expect("sent");
    assert_eq!(out.len(), 4);
    assert!(out.iter().all(|o| o.stored()), "{out:?}");
    let received: HashMap<String, PathBuf> = files_under(&out_dir)
        .into_iter()
        .map(|p| (instance_uid(&p), p))
        .collect();
    assert_eq!(received.len(), 4);
    assert_same_instances(sent, &received);

    // Nobody listening: an error, not a hang.
    let closed = crate::support::app::free_port();
    let mut nobody = Peer::new("127.0.0.1", closed, "NOBODY");
    nobody.timeout = Duration::from_secs(3);
    assert!(send(&nobody, sent).await.is_err());
}

/// A report destination `AET@host:port` delivers by C-STORE: the outbox's
/// DIMSE sender, against DCMTK's storescp.
#[tokio::test]
async fn a_dimse_report_destination_delivers_by_c_store() {
    if peer("storescp").is_none() {
        return;
    }
    let out_dir = temp_dir("dimse-report-out");
    let peer_scp = storescp("PACS", &out_dir);
    let (_, files) = pattern_study("dimse-report");
    let objects: Vec<Vec<u8>> = files[..2]
        .iter()
        .map(|p| std::fs::read(p).unwrap())
        .collect();
    let flag = format!("pacs=PACS@127.0.0.1:{}", peer_scp.port);
    let destinations =
        ctaflow::service::delivery::parse_all(std::slice::from_ref(&flag), None).unwrap();
    let sender = ctaflow::service::delivery::sender(&destinations[0], Duration::from_secs(20));
    sender.send("1.2.3", &objects).await.expect("delivered");
    let received: HashMap<String, PathBuf> = files_under(&out_dir)
        .into_iter()
        .map(|p| (instance_uid(&p), p))
        .collect();
    assert_eq!(received.len(), 2);
    assert_same_instances(&files[..2], &received);
    // A peer that is not there: a transport error the outbox retries.
    let flag = format!("gone=PACS@127.0.0.1:{}", crate::support::app::free_port());
    let gone = ctaflow::service::delivery::parse_all(std::slice::from_ref(&flag), None).unwrap();
    let sender = ctaflow::service::delivery::sender(&gone[0], Duration::from_secs(3));
    assert!(sender.send("1.2.3", &objects).await.is_err());
}

#[tokio::test]
async fn orthanc_pushes_a_study_by_c_store() {
    if peer("Orthanc").is_none() {
        return;
    }
    let data = temp_dir("dimse-orthanc");
    let app = dicom_app(&data, &["--dicom-allow", "ORTHANC@127.0.0.1"]);
    let addr = app.dicom.unwrap();
    let orthanc = Orthanc::start(json!({
        "DicomAet": "ORTHANC",
        "DicomModalities": {
            "ctaflow": { "AET": "CTAFLOW", "Host": "127.0.0.1", "Port": addr.port() }
        },
    }))
    .await;
    let (spec, files) = pattern_study("dimse-orthanc");
    let mut study = String::new();
    for f in &files {
        let r = orthanc.post("/instances", std::fs::read(f).unwrap()).await;
        study = r["ParentStudy"].as_str().unwrap().to_owned();
    }
    let echo = orthanc
        .post("/modalities/ctaflow/echo", b"{}".to_vec())
        .await;
    assert!(echo.is_object(), "{echo}");
    let body = json!({ "Resources": [study], "Synchronous": true });
    let r = orthanc
        .post(
            "/modalities/ctaflow/store",
            serde_json::to_vec(&body).unwrap(),
        )
        .await;
    assert_eq!(r["InstancesCount"], 50, "{r}");
    assert_eq!(r["FailedInstancesCount"], 0, "{r}");
    let s = app
        .get("/v1/studies/{study_uid}", &[&spec.study_uid()])
        .await
        .json();
    assert_eq!(s["instances"], 50, "{s}");
    let held = stored(&data);
    assert_eq!(held.len(), 50);
    assert_same_instances(&files, &held);
    let closed = logged(&app, "association closed", 1);
    assert!(
        closed
            .iter()
            .any(|v| v["calling_ae"] == "ORTHANC" && v["stored"] == 50),
        "{closed:?}"
    );
}

fn hold_association(addr: SocketAddr) -> dicom_ul::ClientAssociation<std::net::TcpStream> {
    dicom_ul::ClientAssociationOptions::new()
        .calling_ae_title("HOLDER")
        .called_ae_title("CTAFLOW")
        .with_abstract_syntax("1.2.840.10008.1.1")
        .establish(addr)
        .expect("an association")
}

#[tokio::test]
async fn sigterm_stops_accepting_and_open_associations_get_the_grace_period() {
    if peer("echoscu").is_none() {
        return;
    }
    // Released within the grace period: served to the end, then a prompt exit.
    let mut app = dicom_app(&temp_dir("dimse-term"), &["--shutdown-grace-seconds", "30"]);
    let addr = app.dicom.unwrap();
    let held = hold_association(addr);
    app.signal_term();
    let deadline = std::time::Instant::now() + Duration::from_secs(10);
    while echo(addr, "ECHOER", "CTAFLOW").ok {
        assert!(std::time::Instant::now() < deadline, "still accepting");
        std::thread::sleep(Duration::from_millis(50));
    }
    if let Err(e) = held.release() {
        panic!(
            "the open association was not served to its release: {e}\n{:#?}",
            app.logs()
        );
    }
    let start = std::time::Instant::now();
    assert!(app.terminate().success());
    assert!(
        start.elapsed() < Duration::from_secs(10),
        "{:?}",
        start.elapsed()
    );

    // Still open at the end of the grace period: aborted, clean exit.
    let mut app = dicom_app(
        &temp_dir("dimse-term-grace"),
        &["--shutdown-grace-seconds", "2"],
    );
    let _held = hold_association(app.dicom.unwrap());
    let start = std::time::Instant::now();
    app.signal_term();
    let status = app.wait();
    assert!(status.success(), "{status}: {:#?}", app.logs());
    let took = start.elapsed();
    assert!(
        took >= Duration::from_millis(1500) && took < Duration::from_secs(10),
        "{took:?}"
    );
    assert!(
        logged(
            &app,
            "associations still open at the end of the grace period are aborted",
            1
        )
        .len()
            == 1
    );
}

/// An association that has stored every instance of a study's grid but is
/// still open may bring more: the study is `arriving`, not complete, its
/// analysis is refused and the quiet period starts none; the release makes
/// the same instances a complete study, which the next sweep analyses.
#[tokio::test]
async fn a_study_is_arriving_while_its_association_is_open() {
    let data = temp_dir("dimse-arriving");
    let app = dicom_app(&data, &["--auto-analyze-after-seconds", "1"]);
    let (spec, files) = pattern_study("dimse-arriving");
    let uid = spec.study_uid();
    let mut association = store_association(app.dicom.unwrap(), &files[0]);
    for (i, f) in files.iter().enumerate() {
        assert_eq!(store_on(&mut association, i as u16 + 1, f), 0, "{i}");
    }
    let detail =
        crate::support::studies::assert_arriving_once_all_are_stored(&app, &uid, files.len()).await;
    assert!(detail.contains("DIMSE association"), "{detail}");
    // Idle between sends for twice the quiet period: not analysed.
    tokio::time::sleep(Duration::from_millis(2500)).await;
    let list = app.get("/v1/analyses", &[]).await.json();
    assert_eq!(list["items"].as_array().unwrap().len(), 0, "{list}");

    association.release().expect("a released association");
    crate::support::studies::assert_complete_once_settled(&app, &uid, Duration::from_secs(10))
        .await;
    crate::support::studies::wait_for_automatic_analysis(&app, &uid).await;
}

/// A silent TCP connection from `ip` (a loopback address) to the listener.
async fn silent_from(ip: &str, server: SocketAddr) -> tokio::net::TcpStream {
    let socket = tokio::net::TcpSocket::new_v4().unwrap();
    socket.bind(format!("{ip}:0").parse().unwrap()).unwrap();
    socket.connect(server).await.unwrap()
}

/// Whether the server closes `s` within `within` (reads end, nothing sent).
async fn closed_within(s: &mut tokio::net::TcpStream, within: Duration) -> bool {
    use tokio::io::AsyncReadExt;
    let mut buf = [0u8; 64];
    matches!(
        tokio::time::timeout(within, s.read(&mut buf)).await,
        Ok(Ok(0)) | Ok(Err(_))
    )
}

/// Silent connections cannot lock the modalities out: a host not on
/// --dicom-allow is closed before it takes a slot, and an allowed one that
/// sends no A-ASSOCIATE-RQ is closed at the request deadline (10 s).
#[tokio::test]
async fn silent_callers_take_no_slot_or_only_until_the_request_deadline() {
    if peer("echoscu").is_none() {
        return;
    }
    let app = dicom_app(
        &temp_dir("dimse-silent"),
        &[
            "--dicom-allow",
            "MODALITY@127.0.0.1",
            "--dicom-max-associations",
            "2",
        ],
    );
    let addr = app.dicom.unwrap();
    // 20 silent connections from a host that is not allowed (127.0.0.2).
    let mut strangers = Vec::new();
    for _ in 0..20 {
        strangers.push(silent_from("127.0.0.2", addr).await);
    }
    for s in &mut strangers {
        assert!(
            closed_within(s, Duration::from_secs(2)).await,
            "a host that is not allowed was kept"
        );
    }
    let ok = echo(addr, "MODALITY", "CTAFLOW");
    assert!(ok.ok, "the slots were taken: {}", ok.out);

    // Two silent connections from the allowed host take both slots ...
    let started = std::time::Instant::now();
    let mut held = vec![
        silent_from("127.0.0.1", addr).await,
        silent_from("127.0.0.1", addr).await,
    ];
    let busy = echo(addr, "MODALITY", "CTAFLOW");
    assert!(busy.out.contains("Local Limit Exceeded"), "{}", busy.out);
    // ... until the request deadline, not the 60 s idle timeout.
    for s in &mut held {
        assert!(closed_within(s, Duration::from_secs(15)).await);
    }
    let waited = started.elapsed();
    assert!(
        waited >= Duration::from_secs(9) && waited < Duration::from_secs(14),
        "{waited:?}"
    );
    let ok = echo(addr, "MODALITY", "CTAFLOW");
    assert!(ok.ok, "{}", ok.out);
    // Each was refused, or dropped when too many were being refused at once.
    let refused = logged(&app, "DICOM connection refused: host not allowed", 1).len();
    let dropped = logged(&app, "DICOM connection dropped: too many at once", 0).len();
    assert_eq!(refused + dropped, 20);
    assert!(refused >= 1);
}

/// PS3.8 9.3.2.2: presentation context IDs are unique odd integers. A
/// request that repeats one is refused (A-ASSOCIATE-RJ); the same request
/// with distinct IDs is accepted.
#[tokio::test]
async fn repeated_presentation_context_ids_are_refused() {
    use dicom_ul::pdu::{AssociationRQ, PresentationContextProposed, UserVariableItem};
    use std::io::{Read, Write};
    let app = dicom_app(&temp_dir("dimse-pcid"), &[]);
    let addr = app.dicom.unwrap();
    let answer = |ids: &[u8]| -> dicom_ul::Pdu {
        let rq = AssociationRQ {
            protocol_version: 1,
            calling_ae_title: "PROBE".into(),
            called_ae_title: "CTAFLOW".into(),
            application_context_name: "1.2.840.10008.3.1.1.1".into(),
            presentation_contexts: ids
                .iter()
                .map(|&id| PresentationContextProposed {
                    id,
                    abstract_syntax: "1.2.840.10008.1.1".into(),
                    transfer_syntaxes: vec!["1.2.840.10008.1.2".into()],
                })
                .collect(),
            user_variables: vec![UserVariableItem::MaxLength(16_384)],
        };
        let mut out = Vec::new();
        dicom_ul::write_pdu(&mut out, &dicom_ul::Pdu::AssociationRQ(rq)).unwrap();
        let mut s = std::net::TcpStream::connect(addr).unwrap();
        s.set_read_timeout(Some(Duration::from_secs(5))).unwrap();
        s.write_all(&out).unwrap();
        let mut buf = vec![0u8; 65_536];
        let mut n = 0;
        loop {
            if let Ok(Some(pdu)) =
                dicom_ul::read_pdu(&mut std::io::Cursor::new(&buf[..n]), 1 << 20, false)
            {
                return pdu;
            }
            let got = s.read(&mut buf[n..]).unwrap();
            assert!(got > 0, "closed without an answer");
            n += got;
        }
    };
    assert!(matches!(answer(&[1, 3]), dicom_ul::Pdu::AssociationAC(_)));
    assert!(matches!(
        answer(&[1, 3, 1]),
        dicom_ul::Pdu::AssociationRJ(_)
    ));
    assert_eq!(
        logged(
            &app,
            "association refused: presentation context IDs repeated",
            1
        )
        .len(),
        1
    );
}
