//! What a job does, by kind. Runs on a blocking thread: pure CPU work and
//! (for studies) file reads, never the async runtime.

use serde::{Deserialize, Serialize};

use crate::engine::control::{self, Control};
use crate::engine::{AnalysisOptions, AreaTable, Reconstruction};

use std::path::PathBuf;

use crate::imaging::InstanceMeta;

use super::error::Problem;
use super::store::Summary;
use super::study_job::{self, KIND_STUDY, StudyInput};

pub const KIND_AREA_TABLE: &str = "area_table";

/// The stored input of an area-table analysis.
#[derive(Debug, Clone, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct AreaTableInput {
    pub areas: AreaTable,
    #[serde(default)]
    pub options: AnalysisOptions,
}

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

/// The study a job of kind `study` is for.
pub fn study_of(kind: &str, input: &str) -> Option<String> {
    (kind == KIND_STUDY)
        .then(|| serde_json::from_str::<StudyInput>(input).ok())
        .flatten()
        .map(|i| i.study_uid)
}

/// Runs a job under `control`: its cancel flag and deadline stop the
/// engine's loops (and, through `progress`, the segmentation's).
pub fn execute(
    kind: &str,
    input: &str,
    instances: Option<Vec<(InstanceMeta, PathBuf)>>,
    progress: Progress,
    control: &Control,
) -> Result<JobOutput, Problem> {
    match kind {
        KIND_STUDY => {
            let input: StudyInput = serde_json::from_str(input).map_err(|e| {
                tracing::error!(error = %e, "stored input unreadable");
                Problem::internal()
            })?;
            control::run(control, || {
                study_job::execute(&input, instances.unwrap_or_default(), progress)
            })
            .map_err(|s| Problem::from(crate::engine::EngineError::from(s)))?
        }
        KIND_AREA_TABLE => {
            let input: AreaTableInput = serde_json::from_str(input).map_err(|e| {
                tracing::error!(error = %e, "stored input unreadable");
                Problem::internal()
            })?;
            progress(0.1, "flow");
            let r = control::reconstruct_within(&input.areas, &input.options, control)?;
            let result = serde_json::to_string(&r).map_err(|_| Problem::internal())?;
            Ok(JobOutput {
                summary: summary(&r),
                result,
            })
        }
        other => {
            tracing::error!(kind = other, "unknown analysis kind");
            Err(Problem::internal())
        }
    }
}
