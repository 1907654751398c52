//! What a job hands back: its summary row and result document, and how it
//! reports progress.

use crate::engine::Reconstruction;
use crate::service::storage::store::Summary;

/// Reports progress (0..1) and a stage name; returns false when the job
/// should stop (canceled, or its lease lost).
pub type Progress<'a> = &'a (dyn Fn(f64, &str) -> bool + Sync);

pub struct JobOutput {
    pub summary: Summary,
    pub result: String,
}

pub fn summary(r: &Reconstruction) -> Summary {
    Summary {
        result_status: serde_json::to_value(r.status)
            .ok()
            .and_then(|v| v.as_str().map(str::to_owned))
            .unwrap_or_default(),
        alpha_opt: r.alpha_opt,
        alpha_min: r.alpha_min,
        alpha_max: r.alpha_max,
        mse: r.mse,
        mean_flow: r.mean_flow,
        kotin: r.kotin,
        verdict: r
            .verdict
            .as_ref()
            .and_then(|v| serde_json::to_string(v).ok()),
    }
}
