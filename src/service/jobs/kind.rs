//! What a job does, by kind. Runs on a blocking thread: pure CPU work and
//! (for studies) file reads, never the async runtime.

use serde::{Deserialize, Serialize};

use crate::engine::control::{self, Control};
use crate::engine::{AnalysisOptions, AreaTable};

use std::path::PathBuf;

use crate::imaging::InstanceMeta;

use crate::service::error::Problem;
use crate::service::jobs::output::{JobOutput, Progress, summary};
use crate::service::jobs::study::{self, KIND_STUDY, StudyInput};

pub const KIND_AREA_TABLE: &str = "area_table";

/// The stored input of an area-table analysis.
#[derive(Debug, Clone, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct AreaTableInput {
    pub areas: AreaTable,
    #[serde(default)]
    pub options: AnalysisOptions,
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
                study::execute(&input, instances.unwrap_or_default(), progress)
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
