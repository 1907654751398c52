//! The JSON the API serves for an analysis, built from a stored row.

use serde::Serialize;
use serde_json::value::RawValue;

use crate::service::storage::store::{AnalysisRow, rfc3339};

#[derive(Debug, Serialize)]
pub struct SummaryView {
    pub result_status: Option<String>,
    pub alpha_opt: Option<f64>,
    pub alpha_min: Option<f64>,
    pub alpha_max: Option<f64>,
    pub mse: Option<f64>,
    pub mean_flow: Option<f64>,
    pub kotin: Option<bool>,
    /// The result's verdict (null for analyses stored before verdicts).
    pub verdict: Option<Box<RawValue>>,
}

#[derive(Debug, Serialize)]
pub struct Links {
    #[serde(rename = "self")]
    pub self_: String,
    pub curves_csv: String,
    /// Plot name -> URL of its SVG, once the analysis has succeeded.
    pub plots: std::collections::BTreeMap<String, String>,
    /// A study analysis' slice with its contour (PNG), once it has succeeded.
    #[serde(skip_serializing_if = "Option::is_none")]
    pub slice_png: Option<String>,
    /// A study analysis' segment straightened with its measured wall (PNG).
    #[serde(skip_serializing_if = "Option::is_none")]
    pub straightened_png: Option<String>,
    /// The PDF report, once succeeded.
    #[serde(skip_serializing_if = "Option::is_none")]
    pub report_pdf: Option<String>,
    /// Study analyses, once succeeded: the Comprehensive SR and the
    /// Encapsulated PDF (DICOM Part 10).
    #[serde(skip_serializing_if = "Option::is_none")]
    pub report_dcm: Option<String>,
    #[serde(skip_serializing_if = "Option::is_none")]
    pub report_pdf_dcm: Option<String>,
    /// The report deliveries to the configured destinations.
    pub deliveries: String,
    /// The analysed study, for study analyses.
    #[serde(skip_serializing_if = "Option::is_none")]
    pub study: Option<String>,
    /// The flow field q(t, x), once succeeded: served on its own, not in
    /// `result`.
    #[serde(skip_serializing_if = "Option::is_none")]
    pub flow_field: Option<String>,
    /// A study analysis' contours of every slice and phase, once
    /// succeeded: served on its own, not in `result`.
    #[serde(skip_serializing_if = "Option::is_none")]
    pub contours: Option<String>,
}

/// The result as the single-analysis GET serves it: without the fields
/// that are resources of their own (the flow field, the contours), which
/// make up most of a large result and which a poller does not need.
pub fn without_linked_fields(text: String) -> String {
    if !text.contains("\"flow_field_cm3_s\"") && !text.contains("\"points_px\"") {
        return text;
    }
    let Ok(mut doc) = serde_json::from_str::<serde_json::Value>(&text) else {
        return text;
    };
    let mut drop = |part: &str, field: &str| {
        if let Some(o) = doc.get_mut(part).and_then(serde_json::Value::as_object_mut) {
            o.remove(field);
        }
    };
    drop("curves", "flow_field_cm3_s");
    drop("segmentation", "contours");
    serde_json::to_string(&doc).unwrap_or(text)
}

/// An analysis whose study changed after it was queued.
#[derive(Debug, Serialize)]
pub struct StaleView {
    pub since: String,
    pub reason: String,
}

#[derive(Debug, Serialize)]
pub struct AnalysisView {
    pub id: String,
    pub kind: String,
    pub status: String,
    pub progress: f64,
    pub stage: Option<String>,
    pub attempts: i64,
    pub max_attempts: i64,
    pub cancel_requested: bool,
    pub created_at: String,
    pub updated_at: String,
    pub started_at: Option<String>,
    pub finished_at: Option<String>,
    pub error: Option<Box<RawValue>>,
    /// The analysed study (study analyses; null for area tables).
    pub study_uid: Option<String>,
    pub summary: Option<SummaryView>,
    /// Null unless an instance of the analysed study was replaced afterwards.
    pub stale: Option<StaleView>,
    /// The report deliveries (single-analysis GET only).
    #[serde(skip_serializing_if = "Option::is_none")]
    pub deliveries: Option<Vec<crate::service::delivery::outbox::DeliveryView>>,
    /// The engine's result, spliced in as stored (see [`AnalysisView::to_json`]).
    #[serde(skip)]
    pub result: Option<String>,
    pub links: Links,
}

impl AnalysisView {
    /// `with_result`: include the result (single-analysis GET), without
    /// the fields linked from `links` ([`without_linked_fields`]).
    pub fn from_row(row: AnalysisRow, with_result: bool) -> Self {
        let summary = row.result_status.clone().map(|result_status| SummaryView {
            result_status: Some(result_status),
            alpha_opt: row.alpha_opt,
            alpha_min: row.alpha_min,
            alpha_max: row.alpha_max,
            mse: row.mse,
            mean_flow: row.mean_flow,
            kotin: row.kotin.map(|k| k != 0),
            verdict: row
                .verdict
                .clone()
                .and_then(|t| RawValue::from_string(t).ok()),
        });
        let raw = |s: Option<String>| s.and_then(|t| RawValue::from_string(t).ok());
        let study_done =
            row.status == "succeeded" && row.kind == crate::service::jobs::study::KIND_STUDY;
        Self {
            links: Links {
                self_: format!("/v1/analyses/{}", row.id),
                curves_csv: format!("/v1/analyses/{}/curves.csv", row.id),
                plots: if row.status == "succeeded" {
                    crate::report::plots::PLOTS
                        .iter()
                        .map(|p| {
                            (
                                p.to_string(),
                                format!("/v1/analyses/{}/plots/{p}.svg", row.id),
                            )
                        })
                        .collect()
                } else {
                    Default::default()
                },
                slice_png: study_done.then(|| format!("/v1/analyses/{}/slice.png", row.id)),
                straightened_png: study_done
                    .then(|| format!("/v1/analyses/{}/straightened.png", row.id)),
                report_pdf: (row.status == "succeeded")
                    .then(|| format!("/v1/analyses/{}/report.pdf", row.id)),
                report_dcm: study_done.then(|| format!("/v1/analyses/{}/report.dcm", row.id)),
                report_pdf_dcm: study_done
                    .then(|| format!("/v1/analyses/{}/report-pdf.dcm", row.id)),
                deliveries: format!("/v1/analyses/{}/deliveries", row.id),
                study: row.study_uid.as_ref().map(|u| format!("/v1/studies/{u}")),
                flow_field: (row.status == "succeeded")
                    .then(|| format!("/v1/analyses/{}/flow-field", row.id)),
                contours: study_done.then(|| format!("/v1/analyses/{}/contours", row.id)),
            },
            deliveries: None,
            study_uid: row.study_uid.clone(),
            error: raw(row.error),
            stale: row.stale_ms.map(|ms| StaleView {
                since: rfc3339(ms),
                reason: row.stale_reason.clone().unwrap_or_default(),
            }),
            result: row
                .result
                .filter(|_| with_result)
                .map(without_linked_fields),
            summary,
            kind: row.kind,
            status: row.status,
            progress: row.progress,
            stage: row.stage,
            attempts: row.attempts,
            max_attempts: row.max_attempts,
            cancel_requested: row.cancel_requested != 0,
            created_at: rfc3339(row.created_ms),
            updated_at: rfc3339(row.updated_ms),
            started_at: row.started_ms.map(rfc3339),
            finished_at: row.finished_ms.map(rfc3339),
            id: row.id,
        }
    }

    /// The view as JSON with `result` spliced in verbatim: the stored result
    /// was written by the engine's own serializer, so it is valid JSON (a
    /// finished analysis's view is then cached, so its result is read once
    /// per version).
    pub fn to_json(&self) -> Vec<u8> {
        let mut out = serde_json::to_vec(self).unwrap_or_else(|_| b"{}".to_vec());
        if let Some(result) = &self.result
            && out.last() == Some(&b'}')
        {
            out.pop();
            out.extend_from_slice(b",\"result\":");
            out.extend_from_slice(result.as_bytes());
            out.push(b'}');
        }
        out
    }
}
