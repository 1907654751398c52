//! The report of a finished analysis, assembled from its stored row and
//! (for a study analysis) the source study in the archive: the PDF, the
//! Comprehensive SR and the Encapsulated PDF. Shared by the routes and the
//! outbox; the same analysis always gives the same objects (same UIDs).

use std::collections::BTreeMap;

use axum::http::StatusCode;
use dicom_dictionary_std::tags;
use serde_json::Value;

use crate::engine::Reconstruction;
use crate::report::dicom::{SeriesRef, SourceStudy};
use crate::report::findings::Findings;
use crate::report::{encapsulated, pdf, plots, sr};

use crate::service::error::{ApiResult, Problem};
use crate::service::jobs::study::{KIND_STUDY, StudyInput};
use crate::service::storage::archive::Archive;
use crate::service::storage::store::rfc3339;
use crate::service::storage::store::{JobStatus, Store};

/// A succeeded analysis, read for its report.
pub struct Finished {
    pub id: String,
    pub kind: String,
    pub finished_ms: i64,
    pub result: Reconstruction,
    pub document: Value,
    /// The study it was made from (study analyses).
    pub study_uid: Option<String>,
}

fn internal(id: &str, what: &str, e: impl std::fmt::Display) -> Problem {
    tracing::error!(job = %id, error = %e, "{what}");
    Problem::internal()
}

/// The analysis, if it has succeeded: 404 unknown, 409 not (yet) succeeded.
pub async fn finished(store: &Store, id: &str) -> ApiResult<Finished> {
    let row = store
        .get(id)
        .await?
        .ok_or_else(|| Problem::not_found(format!("no analysis with id '{id}'")))?;
    if row.status != JobStatus::Succeeded.as_str() {
        return Err(Problem::new(
            StatusCode::CONFLICT,
            format!(
                "analysis '{id}' is {}: a report exists once it has succeeded",
                row.status
            ),
        ));
    }
    let text = row.result.ok_or_else(Problem::internal)?;
    let document: Value =
        serde_json::from_str(&text).map_err(|e| internal(id, "stored result unreadable", e))?;
    let result: Reconstruction = serde_json::from_value(document.clone())
        .map_err(|e| internal(id, "stored result unreadable", e))?;
    let study_uid = if row.kind == KIND_STUDY {
        let input = store.input(id).await?.ok_or_else(Problem::internal)?;
        let input: StudyInput =
            serde_json::from_str(&input).map_err(|e| internal(id, "stored input unreadable", e))?;
        Some(input.study_uid)
    } else {
        None
    };
    Ok(Finished {
        id: row.id,
        kind: row.kind,
        finished_ms: row.finished_ms.unwrap_or(row.updated_ms),
        result,
        document,
        study_uid,
    })
}

/// The source study of a study analysis: its image instances by series,
/// and the patient and study attributes of one of them.
pub async fn source_study(archive: &Archive, f: &Finished) -> ApiResult<SourceStudy> {
    let Some(uid) = f.study_uid.clone() else {
        return Err(Problem::not_found(format!(
            "analysis '{}' was made from an area table: it has no source study, so no DICOM report \
             (its PDF report is at /v1/analyses/{}/report.pdf)",
            f.id, f.id
        )));
    };
    let instances = archive.study_instances(&uid).await?;
    let mut series: BTreeMap<String, Vec<(String, String)>> = BTreeMap::new();
    let mut header_of = None;
    for (meta, path) in instances.into_iter().filter(|(m, _)| m.image.is_some()) {
        header_of.get_or_insert(path);
        series
            .entry(meta.series_uid)
            .or_default()
            .push((meta.sop_class_uid, meta.sop_instance_uid));
    }
    let Some(path) = header_of else {
        return Err(Problem::new(
            StatusCode::CONFLICT,
            format!(
                "the source study {uid} of analysis '{}' is no longer stored: its DICOM report needs \
                 the study's patient and study attributes",
                f.id
            ),
        ));
    };
    let series = series
        .into_iter()
        .map(|(series_uid, instances)| SeriesRef {
            series_uid,
            instances,
        })
        .collect();
    let id = f.id.clone();
    tokio::task::spawn_blocking(move || SourceStudy::read(&uid, &path, series))
        .await
        .map_err(|e| internal(&id, "reading the source header", e))?
        .map_err(|e| internal(&id, "reading the source header", e))
}

fn attr(source: Option<&SourceStudy>, tag: dicom_core::Tag) -> Option<String> {
    let e = source?.attributes.get(tag)?;
    e.to_str().ok().map(|s| s.trim().to_owned())
}

/// The PDF report; `source` for a study analysis (its description and date).
pub async fn pdf(f: &Finished, source: Option<&SourceStudy>) -> ApiResult<Vec<u8>> {
    let findings = Findings::from_result(&f.result, &f.document);
    let result = f.result.clone();
    let id = f.id.clone();
    let finished = rfc3339(f.finished_ms);
    let source_kind = if f.kind == KIND_STUDY {
        "study"
    } else {
        "area table"
    };
    let description = attr(source, tags::STUDY_DESCRIPTION);
    let date = attr(source, tags::STUDY_DATE).map(|d| pdf::date(&d));
    let identity = source.map(|_| pdf::Identity {
        patient_name: attr(source, tags::PATIENT_NAME).filter(|v| !v.is_empty()),
        patient_id: attr(source, tags::PATIENT_ID).filter(|v| !v.is_empty()),
        birth_date: attr(source, tags::PATIENT_BIRTH_DATE).filter(|v| !v.is_empty()),
        accession_number: attr(source, tags::ACCESSION_NUMBER).filter(|v| !v.is_empty()),
        referring_physician: attr(source, tags::REFERRING_PHYSICIAN_NAME).filter(|v| !v.is_empty()),
    });
    tokio::task::spawn_blocking(move || {
        // No plot when the robust method has no curve: the PDF says why.
        let svg = plots::render("robust_flow", &result, None).ok();
        pdf::render(
            &findings,
            svg.as_deref(),
            &pdf::Context {
                identity: identity.as_ref(),
                analysis_id: &id,
                finished: finished.replace('T', " ").trim_end_matches('Z'),
                source: source_kind,
                study_description: description.as_deref(),
                study_date: date.as_deref(),
            },
        )
        .map_err(|e| internal(&id, "PDF report", e))
    })
    .await
    .map_err(|e| internal(&f.id, "PDF report", e))?
}

/// The Comprehensive SR (Part 10 bytes).
pub async fn sr_object(f: &Finished, source: &SourceStudy) -> ApiResult<Vec<u8>> {
    let findings = Findings::from_result(&f.result, &f.document);
    let (id, ms, source) = (f.id.clone(), f.finished_ms, source.clone());
    tokio::task::spawn_blocking(move || {
        sr::encode(&id, ms, &findings, &source).map_err(|e| internal(&id, "SR", e))
    })
    .await
    .map_err(|e| internal(&f.id, "SR", e))?
}

/// The Encapsulated PDF (Part 10 bytes) of `pdf`.
pub async fn pdf_object(f: &Finished, source: &SourceStudy, pdf: Vec<u8>) -> ApiResult<Vec<u8>> {
    let (id, ms, source) = (f.id.clone(), f.finished_ms, source.clone());
    tokio::task::spawn_blocking(move || {
        encapsulated::encode(&id, ms, &pdf, &source)
            .map_err(|e| internal(&id, "Encapsulated PDF", e))
    })
    .await
    .map_err(|e| internal(&f.id, "Encapsulated PDF", e))?
}

/// What the outbox sends for an analysis: the SR and the Encapsulated PDF,
/// and the study they belong to.
pub async fn objects(
    store: &Store,
    archive: &Archive,
    id: &str,
) -> ApiResult<(String, Vec<Vec<u8>>)> {
    let f = finished(store, id).await?;
    let source = source_study(archive, &f).await?;
    let sr = sr_object(&f, &source).await?;
    let pdf = pdf(&f, Some(&source)).await?;
    let encapsulated = pdf_object(&f, &source, pdf).await?;
    Ok((source.study_uid.clone(), vec![sr, encapsulated]))
}
