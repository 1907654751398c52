//! The role matrix: every guarded route with a token of each role, from
//! the token file; every request leaves its audit record.

use reqwest::Method;

use super::{audit_records, params_of};
use crate::support::app::{App, temp_dir};

const TOKENS: &str = "# role matrix\n\
    all-roles-token-0001\n\
    reader-token-0001 read\n\
    writer-token-0001 write\n\
    admin-token-0001 ctaflow.admin\n";

#[tokio::test]
async fn each_route_needs_its_role_and_leaves_an_audit_record() {
    let dir = temp_dir("roles");
    let tokens = dir.join("tokens.txt");
    std::fs::write(&tokens, TOKENS).unwrap();
    let audit = dir.join("audit.log");
    let app = App::start(&[
        "--api-tokens-file",
        tokens.to_str().unwrap(),
        "--audit-log",
        audit.to_str().unwrap(),
    ]);
    let holders = [
        ("reader-token-0001", "ctaflow.read"),
        ("writer-token-0001", "ctaflow.write"),
        ("admin-token-0001", "ctaflow.admin"),
        ("all-roles-token-0001", "*"),
    ];
    let routes = ctaflow::service::http::route_roles();
    let mut expected_records = 0;
    for (method, path, role) in &routes {
        let method = Method::from_bytes(method.as_bytes()).unwrap();
        for (token, held) in holders {
            let params = params_of(path);
            let r = app
                .send(method.clone(), path, &params, "", None, Some(token))
                .await;
            let allowed = held == "*" || held == role.scope();
            if allowed {
                assert!(
                    ![401, 403].contains(&r.status),
                    "{method} {path} with {held}: {} {}",
                    r.status,
                    r.text
                );
            } else {
                assert_eq!(r.status, 403, "{method} {path} with {held}: {}", r.text);
                assert_eq!(r.content_type(), "application/problem+json");
                assert!(
                    r.detail()
                        .contains(&format!("needs the role {}", role.scope())),
                    "{}",
                    r.detail()
                );
            }
            if path != "/metrics" {
                expected_records += 1;
            }
        }
    }
    // A refused token and a missing one are recorded too, on any route.
    let r = app
        .send(Method::GET, "/metrics", &[], "", None, Some("not-a-token"))
        .await;
    assert_eq!(r.status, 401);
    let r = app
        .send(Method::GET, "/v1/studies", &[], "", None, None)
        .await;
    assert_eq!(r.status, 401);
    expected_records += 2;

    // Every answer was recorded before it was sent.
    let records = audit_records(&audit);
    assert_eq!(records.len(), expected_records);
    let text = std::fs::read_to_string(&audit).unwrap();
    for (token, _) in holders {
        assert!(!text.contains(token), "a token in the audit trail");
    }
    let forbidden: Vec<_> = records
        .iter()
        .filter(|r| r["EventOutcomeDescription"] == "HTTP 403")
        .collect();
    assert!(!forbidden.is_empty());
    assert!(forbidden.iter().all(|r| r["EventOutcomeIndicator"] == 4));
    let delete = records
        .iter()
        .find(|r| {
            r["Request"] == "DELETE /v1/studies/{study_uid}"
                && r["EventOutcomeDescription"] == "HTTP 404"
        })
        .expect("the admin's DELETE of a study");
    assert_eq!(delete["EventID"], "DICOMStudyDeleted");
    assert_eq!(delete["EventActionCode"], "D");
    assert_eq!(
        delete["ActiveParticipant"]["NetworkAccessPointID"],
        "127.0.0.1"
    );
    assert!(
        delete["ActiveParticipant"]["UserID"]
            .as_str()
            .unwrap()
            .starts_with("token:")
    );
    assert_eq!(
        delete["ParticipantObjectIdentification"][0]["ParticipantObjectID"],
        "1.2.826.0.1.3680043.10.999"
    );
    // A patient's view names the patient by a salted digest, never by the ID.
    let patient = records
        .iter()
        .find(|r| r["Request"] == "GET /v1/patients/{patient_id}/analyses")
        .expect("the patient view's record");
    let object = &patient["ParticipantObjectIdentification"][0];
    assert_eq!(object["ParticipantObjectIDTypeCode"], "PatientNumber");
    assert!(
        object["ParticipantObjectID"]
            .as_str()
            .unwrap()
            .starts_with("sha256:"),
        "{patient}"
    );
    assert!(
        !text.contains("PID-NOT-STORED-7"),
        "a Patient ID in the trail"
    );
    assert!(
        !app.logs().iter().any(|l| l.contains("PID-NOT-STORED-7")),
        "a Patient ID in the log"
    );
    let refused: Vec<_> = records
        .iter()
        .filter(|r| r["EventID"] == "UserAuthentication")
        .collect();
    assert_eq!(refused.len(), 2);
    assert_eq!(refused[0]["Request"], "GET /metrics");
    assert!(
        refused[0]["EventOutcomeDescription"]
            .as_str()
            .unwrap()
            .starts_with("login-failure")
    );
}

#[test]
fn a_token_file_with_an_unknown_role_stops_the_start() {
    let dir = temp_dir("roles-bad");
    let tokens = dir.join("tokens.txt");
    std::fs::write(&tokens, "good-token\nsecret-token-77 read,delete\n").unwrap();
    let out = std::process::Command::new(env!("CARGO_BIN_EXE_ctaflow"))
        .args(["serve", "--listen", "127.0.0.1:0", "--data-dir"])
        .arg(dir.join("data"))
        .arg("--api-tokens-file")
        .arg(&tokens)
        .output()
        .unwrap();
    assert!(!out.status.success());
    let err = String::from_utf8_lossy(&out.stderr);
    assert!(
        err.contains("line 2") && err.contains("\"delete\""),
        "{err}"
    );
    assert!(!err.contains("secret-token-77"), "{err}");
}
