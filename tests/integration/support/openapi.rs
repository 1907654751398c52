//! openapi.yaml as the contract: the parsed document, and the check every
//! response the tests receive goes through (it validates against its schema).

use std::sync::OnceLock;

use serde_json::{Value, json};

use crate::support::app::Response;

pub fn spec() -> &'static Value {
    static SPEC: OnceLock<Value> = OnceLock::new();
    SPEC.get_or_init(|| {
        let text = std::fs::read_to_string(concat!(env!("CARGO_MANIFEST_DIR"), "/openapi.yaml"))
            .expect("openapi.yaml");
        serde_yaml_ng::from_str(&text).expect("openapi.yaml is valid YAML")
    })
}

/// The schema for a response, with the components beside it so `#/components/...` refs resolve.
fn response_schema(method: &str, template: &str, status: u16, media: &str) -> Option<Value> {
    let op = &spec()["paths"][template][method.to_ascii_lowercase()];
    assert!(op.is_object(), "openapi.yaml has no {method} {template}");
    let responses = &op["responses"];
    let resp = responses
        .get(status.to_string())
        .or_else(|| responses.get(format!("{}XX", status / 100)))
        .or_else(|| responses.get("default"))
        .unwrap_or_else(|| {
            panic!("openapi.yaml: {method} {template} does not document status {status}")
        });
    let resp = match resp.get("$ref").and_then(Value::as_str) {
        Some(r) => {
            let name = r.rsplit('/').next().unwrap();
            &spec()["components"]["responses"][name]
        }
        None => resp,
    };
    let content = resp.get("content")?;
    let entry = content.get(media).unwrap_or_else(|| {
        panic!("openapi.yaml: {method} {template} {status} has no content {media}: {content}")
    });
    let schema = entry.get("schema")?.clone();
    Some(json!({"allOf": [schema], "components": spec()["components"].clone()}))
}

pub fn check_response(method: &str, template: &str, r: &Response) {
    let media = r
        .content_type()
        .split(';')
        .next()
        .unwrap_or("")
        .trim()
        .to_owned();
    let Some(schema) = response_schema(method, template, r.status, &media) else {
        return;
    };
    if !(media.ends_with("json")) {
        return;
    }
    let instance = r.json();
    let validator = jsonschema::validator_for(&schema).expect("schema compiles");
    let errors: Vec<String> = validator
        .iter_errors(&instance)
        .take(5)
        .map(|e| format!("{} at {}", e, e.instance_path()))
        .collect();
    assert!(
        errors.is_empty(),
        "{method} {template} {} does not match openapi.yaml: {errors:#?}",
        r.status
    );
}

/// Checks `instance` against the named schema of openapi.yaml's components
/// (for documents the command line writes, as the API answers them).
pub fn check_schema(name: &str, instance: &Value) {
    let schema = json!({
        "allOf": [{"$ref": format!("#/components/schemas/{name}")}],
        "components": spec()["components"].clone()
    });
    let validator = jsonschema::validator_for(&schema).expect("schema compiles");
    let errors: Vec<String> = validator
        .iter_errors(instance)
        .take(5)
        .map(|e| format!("{} at {}", e, e.instance_path()))
        .collect();
    assert!(errors.is_empty(), "does not match {name}: {errors:#?}");
}
