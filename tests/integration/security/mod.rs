//! Roles, JWTs from an independent signer (PyJWT), and the audit trail.

mod audit;
mod headers;
mod https;
mod jwt;
mod roles;

use std::path::Path;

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
