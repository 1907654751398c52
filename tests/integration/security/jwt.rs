//! Bearer JWTs signed by PyJWT with cryptography, against a JWKS file and a
//! JWKS URL served by a local HTTP server (Python's http.server).

use std::collections::HashMap;
use std::path::Path;
use std::process::{Command, Stdio};
use std::time::Duration;

use reqwest::Method;

use super::audit_records;
use crate::support::app::{App, free_port, temp_dir};
use crate::support::peers::{Daemon, python};

const ISSUER: &str = "https://idp.hospital.test/realms/ct";

/// Keys and tokens minted by PyJWT into `dir`.
fn mint(dir: &Path) -> Option<HashMap<String, String>> {
    let python = python()?;
    let script = Path::new(env!("CARGO_MANIFEST_DIR")).join("tests/integration/security/mint.py");
    let out = Command::new(python).arg(script).arg(dir).output().unwrap();
    assert!(
        out.status.success(),
        "mint.py: {}",
        String::from_utf8_lossy(&out.stderr)
    );
    let text = std::fs::read_to_string(dir.join("tokens.json")).unwrap();
    Some(serde_json::from_str(&text).unwrap())
}

fn jwt_args<'a>(jwks: &'a str, audit: &'a str) -> Vec<&'a str> {
    vec![
        "--jwt-issuer",
        ISSUER,
        "--jwt-audience",
        "ctaflow",
        "--jwt-jwks",
        jwks,
        "--audit-log",
        audit,
    ]
}

/// GET /v1/analyses (needs ctaflow.read) with `token`: status and detail.
async fn read_with(app: &App, token: &str) -> (u16, String) {
    let r = app
        .send(Method::GET, "/v1/analyses", &[], "", None, Some(token))
        .await;
    let detail = if r.status == 200 {
        String::new()
    } else {
        r.detail()
    };
    (r.status, detail)
}

#[tokio::test]
async fn jwts_from_a_jwks_file_are_checked_claim_by_claim() {
    let dir = temp_dir("jwt-file");
    let Some(tokens) = mint(&dir) else { return };
    let jwks = dir.join("jwks.json");
    let audit = dir.join("audit.log");
    let app = App::start(&jwt_args(jwks.to_str().unwrap(), audit.to_str().unwrap()));
    let cases = [
        ("rs256_read", 200, ""),
        ("eddsa_admin", 200, ""),
        ("expired_within_skew", 200, ""),
        ("es256_write", 403, "needs the role ctaflow.read"),
        ("no_roles", 403, "the token holds none"),
        ("expired", 401, "expired"),
        ("future_nbf", 401, "not valid yet"),
        ("wrong_issuer", 401, "another issuer"),
        ("wrong_audience", 401, "another audience"),
        ("no_exp", 401, "lacks the claim exp"),
        ("wrong_key", 401, "signature"),
        ("alg_none", 401, "algorithm"),
        ("hs256_public_key", 401, "algorithm"),
        ("rotated_kid", 401, "kid"),
    ];
    for (name, status, detail) in cases {
        let (got, text) = read_with(&app, &tokens[name]).await;
        assert_eq!(got, status, "{name}: {text}");
        assert!(text.contains(detail), "{name}: {text}");
    }
    // The writer's role is enough for a write.
    let r = app
        .send(
            Method::POST,
            "/v1/analyses/{id}/cancel",
            &[super::params_of("{id}")[0]],
            "",
            None,
            Some(&tokens["es256_write"]),
        )
        .await;
    assert_eq!(r.status, 404, "{}", r.text);
    // The provider rotates: its key set gains r2; the unknown kid re-reads it.
    std::fs::copy(dir.join("jwks-rotated.json"), &jwks).unwrap();
    tokio::time::sleep(Duration::from_millis(1100)).await;
    assert_eq!(read_with(&app, &tokens["rotated_kid"]).await.0, 200);

    let records = audit_records(&audit);
    let alice = records
        .iter()
        .find(|r| r["ActiveParticipant"]["UserID"] == "user-0001")
        .expect("a record of the JWT's subject");
    assert_eq!(alice["ActiveParticipant"]["AlternativeUserID"], "dr.house");
    assert_eq!(alice["EventID"], "Query");
    let failures = records
        .iter()
        .filter(|r| r["EventID"] == "UserAuthentication" && r["EventOutcomeIndicator"] == 4)
        .count();
    assert_eq!(failures, 9, "one login-failure per refused token");
    assert!(
        records
            .iter()
            .any(|r| r["ActiveParticipant"]["UserID"] == "user-0002")
    );
}

/// Python's http.server serving `dir` on loopback.
fn http_server(dir: &Path) -> Daemon {
    let port = free_port();
    let python = python().expect("the venv");
    let child = Command::new(python)
        .args(["-m", "http.server", "--bind", "127.0.0.1", "--directory"])
        .arg(dir)
        .arg(port.to_string())
        .stdout(Stdio::null())
        .stderr(Stdio::null())
        .spawn()
        .unwrap();
    Daemon::wait_for(child, port, "python http.server")
}

#[tokio::test]
async fn jwts_from_a_jwks_url_and_a_rotated_key() {
    let dir = temp_dir("jwt-url");
    let Some(tokens) = mint(&dir) else { return };
    let served = dir.join("www");
    std::fs::create_dir_all(&served).unwrap();
    std::fs::copy(dir.join("jwks.json"), served.join("jwks.json")).unwrap();
    let server = http_server(&served);
    let url = format!("http://127.0.0.1:{}/jwks.json", server.port);
    let audit = dir.join("audit.log");
    let app = App::start(&jwt_args(&url, audit.to_str().unwrap()));
    assert_eq!(read_with(&app, &tokens["rs256_read"]).await.0, 200);
    assert_eq!(read_with(&app, &tokens["es256_write"]).await.0, 403);
    assert_eq!(read_with(&app, &tokens["rotated_kid"]).await.0, 401);
    std::fs::copy(dir.join("jwks-rotated.json"), served.join("jwks.json")).unwrap();
    tokio::time::sleep(Duration::from_millis(1100)).await;
    assert_eq!(read_with(&app, &tokens["rotated_kid"]).await.0, 200);
    drop(server);
    // A key held still verifies while the provider is away.
    assert_eq!(read_with(&app, &tokens["rs256_read"]).await.0, 200);
}

#[test]
fn a_key_set_that_cannot_be_had_stops_the_start() {
    let dir = temp_dir("jwt-bad");
    let missing = dir.join("missing.json");
    let bad = dir.join("bad.json");
    std::fs::write(&bad, r#"{"keys":[{"kty":"oct","k":"c2VjcmV0"}]}"#).unwrap();
    let cases = [
        (
            missing.to_str().unwrap().to_owned(),
            "cannot read the JWKS file",
        ),
        (bad.to_str().unwrap().to_owned(), "no usable public key"),
        ("http://idp.example/jwks".to_owned(), "loopback only"),
    ];
    for (jwks, message) in cases {
        let out = Command::new(env!("CARGO_BIN_EXE_ctaflow"))
            .args(["serve", "--listen", "127.0.0.1:0", "--data-dir"])
            .arg(dir.join("data"))
            .args([
                "--jwt-issuer",
                ISSUER,
                "--jwt-audience",
                "ctaflow",
                "--jwt-jwks",
                &jwks,
            ])
            .output()
            .unwrap();
        let err = String::from_utf8_lossy(&out.stderr);
        assert!(
            !out.status.success() && err.contains(message),
            "{jwks}: {err}"
        );
    }
}
