//! openapi.yaml as the contract: every served route is documented, and every
//! response the tests receive validates against its schema (the check is
//! `support::openapi::check_response`, run on every answer).

use serde_json::json;

use crate::support::openapi::spec;

#[test]
fn every_served_route_is_documented_and_nothing_else() {
    let served: std::collections::BTreeSet<(String, String)> =
        ctaflow::service::http::route_table()
            .into_iter()
            .map(|(m, p)| (m.to_ascii_lowercase(), p))
            .collect();
    let mut documented = std::collections::BTreeSet::new();
    for (path, item) in spec()["paths"].as_object().unwrap() {
        for method in ["get", "post", "put", "patch", "delete"] {
            if item.get(method).is_some() {
                documented.insert((method.to_owned(), path.clone()));
            }
        }
    }
    assert_eq!(served, documented, "router and openapi.yaml disagree");
    assert_eq!(spec()["openapi"].as_str().map(|v| &v[..3]), Some("3.1"));
}

/// The QIDO-RS match keys the schema lists are the server's, level by level,
/// and a value passes the schema's pattern exactly when the server takes it.
#[test]
fn qido_match_keys_and_values_agree_with_the_server() {
    use ctaflow::service::dicomweb::{Level, Query, match_keywords};
    let levels = [
        (Level::Study, "QidoStudyKeys"),
        (Level::Series, "QidoSeriesKeys"),
        (Level::Instance, "QidoInstanceKeys"),
    ];
    let values = [
        "",
        "1.2.840.10008",
        "1.2,3.4",
        "1.2\\3.4",
        "1.2.*",
        "1.2,,3",
        "1.x",
        "20240101",
        "20240101-",
        "-20241231",
        "20240101-20241231",
        "-",
        "2024-01-01",
        "2024010",
        "12",
        "1230",
        "123000",
        "123000.5",
        "123000.123456",
        "123000.1234567",
        "12.",
        "1230.5",
        "0800-1230",
        "-12",
        "12-",
        "+12",
        "-12345678901",
        "123456789012",
        "1e3",
        "CT",
        "CT,MR",
        "CT\\MR",
        "CT,,MR",
        ",",
        "Doe*",
        "ab?",
        "20240101\n",
    ];
    for (level, name) in levels {
        let keys = &spec()["components"]["schemas"][name];
        assert_eq!(keys["additionalProperties"], json!(false), "{name}");
        // serde_json's map is sorted by key.
        let listed: Vec<&str> = keys["properties"]
            .as_object()
            .expect("properties")
            .keys()
            .map(String::as_str)
            .collect();
        let mut served = match_keywords(level);
        served.sort_unstable();
        assert_eq!(listed, served, "{name}");
        let schema = json!({"allOf": [keys], "components": spec()["components"].clone()});
        let validator = jsonschema::validator_for(&schema).expect("schema compiles");
        for keyword in match_keywords(level) {
            for v in values {
                let by_schema = validator.is_valid(&json!({ keyword: v }));
                let query = format!("{keyword}={}", urlencoding(v));
                let by_server = Query::parse(Some(&query), level).is_ok();
                assert_eq!(by_schema, by_server, "{name}: {keyword}={v:?}");
            }
        }
    }
}

fn urlencoding(v: &str) -> String {
    v.bytes()
        .map(|b| match b {
            b'A'..=b'Z' | b'a'..=b'z' | b'0'..=b'9' | b'.' | b'-' | b'*' | b'_' => {
                (b as char).to_string()
            }
            _ => format!("%{b:02X}"),
        })
        .collect()
}

/// Each guarded operation states the role it needs (its `security` scope,
/// the server's own rule) and documents the 403 of a token without it;
/// the public ones need no token at all.
#[test]
fn every_operation_states_its_role() {
    let roles = ctaflow::service::http::route_roles();
    let paths = spec()["paths"].as_object().unwrap();
    for (method, path, role) in &roles {
        let op = &paths[path][method.to_ascii_lowercase()];
        assert_eq!(
            op["security"],
            json!([{ "bearerAuth": [role.scope()] }]),
            "{method} {path}: openapi.yaml's security scope"
        );
        assert!(
            op["responses"]["403"].is_object() && op["responses"]["401"].is_object(),
            "{method} {path}: no 401/403 documented"
        );
    }
    let guarded: std::collections::BTreeSet<(String, String)> = roles
        .iter()
        .map(|(m, p, _)| (m.to_ascii_lowercase(), p.clone()))
        .collect();
    for (method, path) in ctaflow::service::http::route_table() {
        let method = method.to_ascii_lowercase();
        if !guarded.contains(&(method.clone(), path.clone())) {
            assert_eq!(
                paths[&path][&method]["security"],
                json!([]),
                "{method} {path}"
            );
        }
    }
}
