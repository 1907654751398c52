//! Roles, JWTs from an independent signer (PyJWT), and the audit trail.

mod audit;
mod dicom_tls;
mod headers;
mod https;
mod jwt;
mod proxies;
mod roles;

use std::path::Path;

use crate::support::peers::run;

use serde_json::Value;

/// Fills a documented path's parameters with well-formed values of things
/// that do not exist (the role check comes before any lookup).
pub fn params_of(path: &str) -> Vec<&'static str> {
    path.split('{')
        .skip(1)
        .map(|rest| match rest.split('}').next().unwrap_or_default() {
            "id" => "0197a3c2-6d1e-7b8a-9f10-2c3d4e5f6a7b",
            "study_uid" => "1.2.826.0.1.3680043.10.999",
            "series_uid" => "1.2.826.0.1.3680043.10.999.1",
            "sop_instance_uid" => "1.2.826.0.1.3680043.10.999.1.1",
            "name" => "flow",
            "patient_id" => "PID-NOT-STORED-7",
            other => panic!("no test value for the path parameter {other}"),
        })
        .collect()
}

/// The audit trail's records, each line parsed (a line that is not JSON fails).
pub fn audit_records(path: &Path) -> Vec<Value> {
    std::fs::read_to_string(path)
        .unwrap_or_default()
        .lines()
        .map(|l| serde_json::from_str(l).unwrap_or_else(|e| panic!("audit line {l:?}: {e}")))
        .collect()
}

pub fn openssl(args: &[&str]) {
    let r = run("openssl", args);
    assert!(r.ok, "openssl {args:?}: {}", r.out);
}

/// A CA (`ca.pem`, made on the first call in `dir`), and a certificate
/// for localhost and 127.0.0.1 signed by it as `<name>.pem` / `<name>.key`
/// (a server's or a client's); returns the certificate's serial.
pub fn issue(dir: &Path, name: &str) -> String {
    let ca = dir.join("ca.pem");
    if !ca.exists() {
        openssl(&[
            "req",
            "-x509",
            "-newkey",
            "ec",
            "-pkeyopt",
            "ec_paramgen_curve:P-256",
            "-nodes",
            "-keyout",
            p(&dir.join("ca.key")),
            "-out",
            p(&ca),
            "-days",
            "2",
            "-subj",
            "/CN=ctaflow test CA",
        ]);
    }
    let key = dir.join(format!("{name}.key"));
    let csr = dir.join(format!("{name}.csr"));
    let ext = dir.join("san.ext");
    std::fs::write(&ext, "subjectAltName=DNS:localhost,IP:127.0.0.1\n").unwrap();
    openssl(&[
        "req",
        "-newkey",
        "ec",
        "-pkeyopt",
        "ec_paramgen_curve:P-256",
        "-nodes",
        "-keyout",
        p(&key),
        "-out",
        p(&csr),
        "-subj",
        "/CN=localhost",
    ]);
    openssl(&[
        "x509",
        "-req",
        "-in",
        p(&csr),
        "-CA",
        p(&ca),
        "-CAkey",
        p(&dir.join("ca.key")),
        "-CAcreateserial",
        "-out",
        p(&dir.join(format!("{name}.pem"))),
        "-days",
        "2",
        "-extfile",
        p(&ext),
    ]);
    let r = run(
        "openssl",
        &[
            "x509",
            "-noout",
            "-serial",
            "-in",
            p(&dir.join(format!("{name}.pem"))),
        ],
    );
    r.out
        .trim()
        .trim_start_matches("serial=")
        .to_ascii_uppercase()
}

pub fn p(path: &Path) -> &str {
    path.to_str().unwrap()
}
