//! `--trusted-proxies`: X-Forwarded-For and X-Forwarded-Proto count only
//! when the TCP peer is a trusted proxy; the audit trail's client address
//! and the Retrieve URLs' scheme follow them then, and only then.

use reqwest::Method;

use super::audit_records;
use crate::support::app::{App, Response, temp_dir};
use crate::support::dicomweb::{related, request};
use crate::support::fixtures::pattern_study;

/// A STOW-RS of `file` and a study list, both through a "proxy" that
/// says the client is 192.0.2.7 (after a forged 6.6.6.6) on HTTPS.
async fn through_a_proxy(app: &App, file: &[u8]) -> (Response, Response) {
    let ct = "multipart/related; type=\"application/dicom\"; boundary=\"tp\"";
    let forwarded = [
        ("x-forwarded-for", "6.6.6.6, 192.0.2.7"),
        ("x-forwarded-proto", "https"),
    ];
    let mut stow_headers = forwarded.to_vec();
    stow_headers.push(("content-type", ct));
    let body = related("tp", &[(Some("application/dicom"), file)]);
    let stow = request(
        app,
        Method::POST,
        "/dicomweb/studies",
        "/dicomweb/studies",
        &stow_headers,
        Some(body),
    )
    .await;
    let list = request(
        app,
        Method::GET,
        "/v1/studies",
        "/v1/studies",
        &forwarded,
        None,
    )
    .await;
    (stow, list)
}

fn study_url(r: &Response) -> String {
    r.json()["00081190"]["Value"][0]
        .as_str()
        .unwrap_or_default()
        .to_owned()
}

/// The client addresses of the records, in order.
fn clients(path: &std::path::Path) -> Vec<String> {
    audit_records(path)
        .iter()
        .map(|r| {
            r["ActiveParticipant"]["NetworkAccessPointID"]
                .as_str()
                .unwrap()
                .to_owned()
        })
        .collect()
}

#[tokio::test]
async fn forwarded_headers_count_only_from_trusted_proxies() {
    let (spec, files) = pattern_study("trusted-proxies");
    let file = std::fs::read(&files[0]).unwrap();
    let dir = temp_dir("trusted-proxies");

    // 127.0.0.1 trusted: the client is the rightmost untrusted hop, the
    // scheme the proxy's.
    let trusted_log = dir.join("trusted.log");
    let trusted = App::start_in(
        &dir.join("trusted"),
        &[
            "--workers",
            "0",
            "--trusted-proxies",
            "10.0.0.0/8,127.0.0.1/32",
            "--audit-log",
            trusted_log.to_str().unwrap(),
        ],
    );
    let port = trusted.base.rsplit(':').next().unwrap().to_owned();
    let (stow, list) = through_a_proxy(&trusted, &file).await;
    assert_eq!(stow.status, 200, "{}", stow.text);
    assert_eq!(list.status, 200, "{}", list.text);
    assert_eq!(
        study_url(&stow),
        format!(
            "https://127.0.0.1:{port}/dicomweb/studies/{}",
            spec.study_uid()
        )
    );
    assert_eq!(clients(&trusted_log), ["192.0.2.7", "192.0.2.7"]);

    // Not set: both headers ignored, as from any client.
    let plain_log = dir.join("plain.log");
    let plain = App::start_in(
        &dir.join("plain"),
        &["--workers", "0", "--audit-log", plain_log.to_str().unwrap()],
    );
    let (stow, list) = through_a_proxy(&plain, &file).await;
    assert_eq!(stow.status, 200, "{}", stow.text);
    assert_eq!(list.status, 200, "{}", list.text);
    assert_eq!(
        study_url(&stow),
        format!("{}/dicomweb/studies/{}", plain.base, spec.study_uid())
    );
    assert!(plain.base.starts_with("http://"));
    assert_eq!(clients(&plain_log), ["127.0.0.1", "127.0.0.1"]);

    // Trusting another network is not trusting 127.0.0.1.
    let other_log = dir.join("other.log");
    let other = App::start_in(
        &dir.join("other"),
        &[
            "--workers",
            "0",
            "--trusted-proxies",
            "10.0.0.0/8",
            "--audit-log",
            other_log.to_str().unwrap(),
        ],
    );
    let (stow, _) = through_a_proxy(&other, &file).await;
    assert!(study_url(&stow).starts_with("http://127.0.0.1:"));
    assert_eq!(clients(&other_log), ["127.0.0.1", "127.0.0.1"]);
}

#[test]
fn a_bad_trusted_proxy_is_a_clear_error_at_start() {
    let out = std::process::Command::new(env!("CARGO_BIN_EXE_ctaflow"))
        .args([
            "serve",
            "--trusted-proxies",
            "10.0.0.0/33",
            "--listen",
            "127.0.0.1:0",
        ])
        .env("CTAFLOW_DATA_DIR", temp_dir("bad-proxy"))
        .output()
        .unwrap();
    assert!(!out.status.success());
    let err = String::from_utf8_lossy(&out.stderr);
    assert!(err.contains("--trusted-proxies: '10.0.0.0/33'"), "{err}");
}
