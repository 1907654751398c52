//! HTTPS with a CA made by the openssl CLI: curl and Python's ssl module
//! as clients, a certificate rotated without a restart, plain HTTP refused,
//! and bad certificates refused at start.

use std::path::{Path, PathBuf};
use std::process::Command;
use std::time::{Duration, Instant};

use crate::support::app::{App, temp_dir};
use crate::support::peers::{peer, python, run};

use super::{issue, p};

/// The serial of the certificate the server presents, as Python's ssl
/// module (checking it against the CA and the host name) sees it.
fn served_serial(python: &Path, ca: &Path, port: u16) -> String {
    let script = format!(
        "import socket,ssl\n\
         c=ssl.create_default_context(cafile={ca:?})\n\
         c.minimum_version=ssl.TLSVersion.TLSv1_2\n\
         s=c.wrap_socket(socket.create_connection(('127.0.0.1',{port})),server_hostname='localhost')\n\
         print(s.getpeercert()['serialNumber'], s.version())\n",
        ca = p(ca)
    );
    let out = Command::new(python).args(["-c", &script]).output().unwrap();
    assert!(
        out.status.success(),
        "{}",
        String::from_utf8_lossy(&out.stderr)
    );
    String::from_utf8_lossy(&out.stdout).trim().to_owned()
}

fn curl(args: &[&str]) -> (bool, String) {
    let r = run("curl", args);
    (r.ok, r.out)
}

#[test]
fn https_with_curl_and_python_and_a_rotated_certificate() {
    if peer("openssl").is_none() || peer("curl").is_none() {
        return;
    }
    let Some(python) = python() else { return };
    let dir = temp_dir("https");
    let first = issue(&dir, "server");
    let (cert, key) = (dir.join("server.pem"), dir.join("server.key"));
    let app = App::start(&[
        "--tls-cert",
        p(&cert),
        "--tls-key",
        p(&key),
        "--api-tokens",
        "tls-token-01",
    ]);
    let port: u16 = app.base.rsplit(':').next().unwrap().parse().unwrap();
    let url = format!("https://localhost:{port}/v1/analyses");
    let ca = dir.join("ca.pem");
    let (ok, out) = curl(&[
        "-sS",
        "--cacert",
        p(&ca),
        "--resolve",
        &format!("localhost:{port}:127.0.0.1"),
        "-H",
        "Authorization: Bearer tls-token-01",
        "-w",
        "\n%{http_code} %{ssl_verify_result}",
        &url,
    ]);
    assert!(ok && out.ends_with("\n200 0"), "{out}");
    // TLS 1.1 is refused; 1.2 and 1.3 are served.
    let (ok, out) = curl(&[
        "-sS",
        "--cacert",
        p(&ca),
        "--resolve",
        &format!("localhost:{port}:127.0.0.1"),
        "--tlsv1.1",
        "--tls-max",
        "1.1",
        &format!("https://localhost:{port}/healthz"),
    ]);
    assert!(!ok, "TLS 1.1 accepted: {out}");
    for v in ["1.2", "1.3"] {
        let (ok, out) = curl(&[
            "-sS",
            "--cacert",
            p(&ca),
            "--resolve",
            &format!("localhost:{port}:127.0.0.1"),
            &format!("--tlsv{v}"),
            "--tls-max",
            v,
            "-o",
            "/dev/null",
            "-w",
            "%{http_code}",
            &format!("https://localhost:{port}/healthz"),
        ]);
        assert!(ok && out == "200", "TLS {v}: {out}");
    }
    // Plain HTTP to the HTTPS port: a clear 400, not a hang or a reset.
    let (ok, out) = curl(&[
        "-sS",
        "-w",
        "\n%{http_code}",
        &format!("http://127.0.0.1:{port}/healthz"),
    ]);
    assert!(
        ok && out.contains("speaks HTTPS") && out.ends_with("\n400"),
        "{out}"
    );
    assert!(served_serial(&python, &ca, port).starts_with(&first));

    // Rotation: new files in place; the next connections get the new one.
    let second = issue(&dir, "next");
    std::fs::copy(dir.join("next.key"), &key).unwrap();
    std::fs::copy(dir.join("next.pem"), &cert).unwrap();
    let deadline = Instant::now() + Duration::from_secs(10);
    loop {
        let now = served_serial(&python, &ca, port);
        if now.starts_with(&second) {
            assert!(now.ends_with("TLSv1.3"), "{now}");
            break;
        }
        assert!(Instant::now() < deadline, "still {now}, not {second}");
        std::thread::sleep(Duration::from_millis(200));
    }
    // A broken file later keeps the good certificate served.
    std::fs::write(&cert, "not a certificate").unwrap();
    std::thread::sleep(Duration::from_millis(1500));
    assert!(served_serial(&python, &ca, port).starts_with(&second));
    assert!(
        app.logs()
            .iter()
            .any(|l| l.contains("TLS certificate not reloaded"))
    );
}

#[test]
fn a_bad_certificate_or_key_stops_the_start() {
    if peer("openssl").is_none() {
        return;
    }
    let dir = temp_dir("https-bad");
    issue(&dir, "a");
    issue(&dir, "b");
    let garbage = dir.join("garbage.pem");
    std::fs::write(
        &garbage,
        "-----BEGIN CERTIFICATE-----\nnot base64!\n-----END CERTIFICATE-----\n",
    )
    .unwrap();
    let empty = dir.join("empty.pem");
    std::fs::write(&empty, "").unwrap();
    let cases: [(PathBuf, PathBuf, &str); 4] = [
        (dir.join("a.pem"), dir.join("b.key"), "do not fit together"),
        (garbage, dir.join("a.key"), "not PEM"),
        (empty, dir.join("a.key"), "holds no certificate"),
        (
            dir.join("a.pem"),
            dir.join("missing.key"),
            "cannot read the key file",
        ),
    ];
    for (cert, key, message) in cases {
        let out = Command::new(env!("CARGO_BIN_EXE_ctaflow"))
            .args(["serve", "--listen", "127.0.0.1:0", "--data-dir"])
            .arg(dir.join("data"))
            .args(["--tls-cert", p(&cert), "--tls-key", p(&key)])
            .output()
            .unwrap();
        let err = String::from_utf8_lossy(&out.stderr);
        assert!(
            !out.status.success() && err.contains(message),
            "{message}: {err}"
        );
    }
}
