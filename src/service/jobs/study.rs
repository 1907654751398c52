//! A study job on the queue: the pipeline over the study's stored
//! instances, its errors as problems.

use std::path::PathBuf;

use serde::{Deserialize, Serialize};

use crate::imaging::InstanceMeta;
use crate::imaging::measure::MeasureError;
use crate::pipeline::{PipelineError, StudyRequest, analyze_study};

use crate::service::error::Problem;
use crate::service::jobs::output::{JobOutput, Progress, summary};

pub const KIND_STUDY: &str = "study";

/// What is queued: the request and the study it is for.
#[derive(Debug, Clone, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct StudyInput {
    pub study_uid: String,
    #[serde(flatten)]
    pub request: StudyRequest,
}

impl From<PipelineError> for Problem {
    fn from(e: PipelineError) -> Self {
        use axum::http::StatusCode;
        match e {
            PipelineError::Engine(e) => e.into(),
            PipelineError::Measure(MeasureError::Canceled) => {
                Problem::new(StatusCode::CONFLICT, "canceled")
            }
            PipelineError::Empty(m) => Problem::not_found(m),
            other => Problem::new(StatusCode::UNPROCESSABLE_ENTITY, other.to_string()),
        }
    }
}

/// Runs a study analysis over its instances (meta and file).
pub fn execute(
    input: &StudyInput,
    instances: Vec<(InstanceMeta, PathBuf)>,
    progress: Progress,
) -> Result<JobOutput, Problem> {
    let out = analyze_study(&input.request, instances, progress)?;
    Ok(JobOutput {
        summary: summary(&out.reconstruction),
        result: out.document.to_string(),
    })
}
