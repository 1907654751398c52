//! /v1/patients/{patient_id}/analyses: one patient's studies, oldest Study
//! Date first, each with its analyses and what a trend over the studies
//! reads off them (the verdict, the pulse-wave velocity with its 90 %
//! interval, the peak flow with its band). The Patient ID is the one
//! patient attribute served; names and birth dates stay in DICOMweb.

use axum::Json;
use axum::extract::rejection::PathRejection;
use axum::extract::{Path, State};
use serde::Serialize;
use serde_json::Value;

use crate::service::error::{ApiResult, Problem};
use crate::service::state::AppState;
use crate::service::storage::store::{StudyAnalysisRow, rfc3339};
use crate::service::storage::summary::{iso_date, patient_link};

/// The most studies one patient view lists.
const MAX_STUDIES: i64 = 500;

#[derive(Debug, Serialize)]
pub struct PatientView {
    pub patient_id: String,
    pub studies: Vec<PatientStudy>,
    pub links: PatientLinks,
}

#[derive(Debug, Serialize)]
pub struct PatientLinks {
    #[serde(rename = "self")]
    pub self_: String,
}

#[derive(Debug, Serialize)]
pub struct PatientStudy {
    pub study_uid: String,
    /// Study Date (0008,0020) as YYYY-MM-DD, when the instances give it.
    pub study_date: Option<String>,
    pub description: Option<String>,
    /// Oldest first.
    pub analyses: Vec<PatientAnalysis>,
    pub links: PatientStudyLinks,
}

#[derive(Debug, Serialize)]
pub struct PatientStudyLinks {
    #[serde(rename = "self")]
    pub self_: String,
}

/// An analysis as the trend reads it: the verdict's own words and figures.
#[derive(Debug, Serialize)]
pub struct PatientAnalysis {
    pub id: String,
    pub status: String,
    pub created_at: String,
    pub finished_at: Option<String>,
    /// `measured`, `bounded_by_priors` or `not_measurable`; null until finished.
    pub verdict: Option<String>,
    pub headline: Option<String>,
    /// The verdict's figures (value, `ci90`, basis): null where it has none.
    pub wave_speed_m_s: Option<Value>,
    pub peak_flow_ml_s: Option<Value>,
    pub links: PatientStudyLinks,
}

impl PatientAnalysis {
    fn from_row(row: StudyAnalysisRow) -> Self {
        let verdict: Value = row
            .verdict
            .as_deref()
            .and_then(|t| serde_json::from_str(t).ok())
            .unwrap_or(Value::Null);
        let text = |key: &str| verdict.get(key).and_then(Value::as_str).map(str::to_owned);
        let figure = |key: &str| {
            verdict
                .get("figures")
                .and_then(|f| f.get(key))
                .filter(|f| f.is_object())
                .cloned()
        };
        Self {
            links: PatientStudyLinks {
                self_: format!("/v1/analyses/{}", row.id),
            },
            verdict: text("verdict"),
            headline: text("headline"),
            wave_speed_m_s: figure("wave_speed_m_s"),
            peak_flow_ml_s: figure("peak_flow_ml_s"),
            created_at: rfc3339(row.created_ms),
            finished_at: row.finished_ms.map(rfc3339),
            status: row.status,
            id: row.id,
        }
    }
}

/// `GET /v1/patients/{patient_id}/analyses`; 404 when no stored instance
/// carries that Patient ID.
pub async fn analyses(
    State(state): State<AppState>,
    path: Result<Path<String>, PathRejection>,
) -> ApiResult<Json<PatientView>> {
    let Path(patient_id) = path.map_err(|e| {
        Problem::bad_request(format!("the Patient ID in the path: {}", e.body_text()))
            .with_field("patient_id")
    })?;
    // Only dots and spaces would be a path's dot segment or no ID at all.
    let blank = patient_id.chars().all(|c| c == '.' || c.is_whitespace());
    if blank || patient_id.chars().count() > 64 {
        return Err(Problem::bad_request(
            "a Patient ID is 1-64 characters (DICOM LO), not only dots and spaces",
        )
        .with_field("patient_id"));
    }
    let rows = state
        .archive
        .patient_studies(&patient_id, MAX_STUDIES)
        .await?;
    if rows.is_empty() {
        return Err(Problem::not_found(format!(
            "no study of a patient with Patient ID '{patient_id}'"
        )));
    }
    let mut studies = Vec::with_capacity(rows.len());
    for row in rows {
        let analyses = state.store.of_study(&row.study_uid).await?;
        studies.push(PatientStudy {
            study_date: row.study_date.as_deref().and_then(iso_date),
            description: row
                .description
                .as_deref()
                .map(str::trim)
                .filter(|d| !d.is_empty())
                .map(str::to_owned),
            analyses: analyses
                .into_iter()
                .map(PatientAnalysis::from_row)
                .collect(),
            links: PatientStudyLinks {
                self_: format!("/v1/studies/{}", row.study_uid),
            },
            study_uid: row.study_uid,
        });
    }
    Ok(Json(PatientView {
        links: PatientLinks {
            self_: patient_link(&patient_id),
        },
        patient_id,
        studies,
    }))
}
