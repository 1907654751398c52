//! The whole pipeline on a study: stored instances -> layout -> segmentation
//! and areas (imaging) -> flow (engine), and the result document that joins
//! them. Shared by `ctaflow analyze --study` and the service's study jobs;
//! no HTTP, no SQL.

pub mod protocol;

use std::collections::HashMap;
use std::path::PathBuf;

use serde::{Deserialize, Serialize};
use serde_json::Value;

use crate::engine::window::WindowSource;
use crate::engine::{self, AnalysisOptions, EngineError, InputError, Reconstruction};
use crate::imaging::layout::Geometry;
use crate::imaging::measure::{MeasureError, Measurement, SegmentRequest, StudyGrid, measure};
use crate::imaging::volume::load_phase;
use crate::imaging::{InstanceMeta, StudyLayout};
use protocol::NoiseSlices;

#[derive(Debug, thiserror::Error)]
pub enum PipelineError {
    #[error("no instances: {0}")]
    Empty(String),
    #[error("the study is not a complete 4D series: {0}")]
    Incomplete(String),
    #[error(transparent)]
    Measure(#[from] MeasureError),
    #[error(transparent)]
    Engine(#[from] EngineError),
}

/// What a study analysis returns: the engine's result plus `areas` and
/// `segmentation`, as one JSON document; and the reconstruction itself.
pub struct StudyResult {
    pub reconstruction: Reconstruction,
    pub document: Value,
}

/// Contour points kept per slice in the result (of the snake's 96).
const CONTOUR_POINTS: usize = 32;

#[derive(Debug, Clone, Default, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct SegmentSpec {
    /// Patient coordinates (mm) of the segment's start; by default 1 cm
    /// below where the aorta followed upwards stops (the arch).
    pub start_mm: Option<[f64; 3]>,
    /// By default as far as the aorta can be followed (at most 40 cm).
    pub length_cm: Option<f64>,
}

/// The body of `POST /v1/studies/{study_uid}/analyses` (all optional).
#[derive(Debug, Clone, Default, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct StudyRequest {
    /// A point inside the descending aorta (patient coordinates, mm).
    pub seed_mm: Option<[f64; 3]>,
    pub segment: Option<SegmentSpec>,
    /// Overrides the heart rate recorded in the study.
    pub heart_rate_bpm: Option<f64>,
    #[serde(default)]
    pub options: AnalysisOptions,
}

impl StudyRequest {
    pub fn validate(&self) -> Result<(), crate::engine::InputError> {
        self.options.validate()?;
        let finite = |p: &[f64; 3]| p.iter().all(|v| v.is_finite());
        if self.seed_mm.as_ref().is_some_and(|p| !finite(p)) {
            return Err(InputError::new(
                "seed_mm",
                "must be three finite numbers (mm)",
            ));
        }
        if let Some(s) = &self.segment {
            if s.start_mm.as_ref().is_some_and(|p| !finite(p)) {
                return Err(InputError::new(
                    "segment.start_mm",
                    "must be three finite numbers (mm)",
                ));
            }
            if let Some(l) = s.length_cm
                && !(l.is_finite() && (1.0..=40.0).contains(&l))
            {
                return Err(InputError::new(
                    "segment.length_cm",
                    format!("must be 1-40 cm, got {l}"),
                ));
            }
        }
        if let Some(h) = self.heart_rate_bpm
            && !(h.is_finite() && (20.0..=250.0).contains(&h))
        {
            return Err(InputError::new(
                "heart_rate_bpm",
                format!("must be 20-250, got {h}"),
            ));
        }
        Ok(())
    }

    pub fn segment_request(&self) -> SegmentRequest {
        let seg = self.segment.clone().unwrap_or_default();
        SegmentRequest {
            seed_mm: self.seed_mm,
            start_mm: seg.start_mm,
            length_cm: seg.length_cm,
            harmonics: self.options.harmonics,
        }
    }
}

/// A study's layout, and the file of each SOP Instance UID.
pub fn arrange(instances: Vec<(InstanceMeta, PathBuf)>) -> (StudyLayout, HashMap<String, PathBuf>) {
    let files = instances
        .iter()
        .map(|(m, p)| (m.sop_instance_uid.clone(), p.clone()))
        .collect();
    let metas: Vec<InstanceMeta> = instances.into_iter().map(|(m, _)| m).collect();
    (StudyLayout::from_instances(&metas), files)
}

/// Runs the pipeline over a study's instances (meta and file).
/// `progress(fraction, stage)` returns false to stop.
pub fn analyze_study(
    request: &StudyRequest,
    instances: Vec<(InstanceMeta, PathBuf)>,
    progress: &dyn Fn(f64, &str) -> bool,
) -> Result<StudyResult, PipelineError> {
    if instances.is_empty() {
        return Err(PipelineError::Empty(
            "the study has no stored instances".into(),
        ));
    }
    let metas: Vec<InstanceMeta> = instances.iter().map(|(m, _)| m.clone()).collect();
    let (layout, files) = arrange(instances);
    if !layout.is_complete() {
        let why: Vec<String> = layout
            .problems
            .iter()
            .filter(|p| p.blocking)
            .map(|p| p.detail.clone())
            .collect();
        return Err(PipelineError::Incomplete(why.join("; ")));
    }
    let geometry = layout
        .geometry
        .clone()
        .ok_or_else(|| PipelineError::Incomplete("no geometry".into()))?;
    let positions: Vec<[f64; 3]> = layout.phases[0]
        .slices
        .iter()
        .map(|s| s.position_mm)
        .collect();
    let phases: Vec<f64> = layout.phases.iter().map(|p| p.percent).collect();
    let grid = StudyGrid {
        geometry: &geometry,
        slice_positions_mm: &positions,
        phases_percent: &phases,
        heart_rate_bpm: request.heart_rate_bpm.or(layout.heart_rate_bpm),
    };
    let locate = |uid: &str| files.get(uid).cloned();
    let mut noise = NoiseSlices::default();
    let plane = geometry.rows as usize * geometry.columns as usize;
    let mut load = |k: usize| {
        let hu = load_phase(&layout, k, &locate)?;
        noise.offer(k, phases.len(), &hu, plane);
        Ok(hu)
    };
    let stage = |p: f64, s: &str| progress(0.9 * p, s);
    let m = measure(&grid, &request.segment_request(), &mut load, &stage)?;
    if !progress(0.9, "flow") {
        return Err(MeasureError::Canceled.into());
    }
    let mut areas = m.areas.clone();
    areas.temporal_window_s = layout.temporal_window_s;
    let mut r = engine::reconstruct::reconstruct_in(&areas, &request.options, WindowSource::Dicom)?;
    r.warnings
        .extend(m.warnings.iter().map(|w| format!("segmentation: {w}")));
    let mut document =
        serde_json::to_value(&r).map_err(|e| EngineError::Numerical(e.to_string()))?;
    if let Value::Object(map) = &mut document {
        map.insert(
            "areas".into(),
            serde_json::to_value(&areas).map_err(|e| EngineError::Numerical(e.to_string()))?,
        );
        map.insert("segmentation".into(), segmentation_json(&m, &geometry));
        let quoted = quoted_plan(&layout, &metas, &noise, &m, request);
        map.insert("plan".into(), quoted);
    }
    Ok(StudyResult {
        reconstruction: r,
        document,
    })
}

/// The plan for the segment measured (what the protocol could give, to
/// read beside what it gave), or why there is none.
fn quoted_plan(
    layout: &StudyLayout,
    metas: &[InstanceMeta],
    noise: &NoiseSlices,
    m: &Measurement,
    request: &StudyRequest,
) -> Value {
    let planned = layout
        .geometry
        .as_ref()
        .ok_or_else(|| protocol::StudyPlanError::Incomplete("no geometry".into()))
        .and_then(|g| {
            let lumen = noise.read(g);
            let length = m.extent.length_cm.clamp(2.0, 40.0);
            protocol::read_protocol(
                layout,
                metas,
                lumen.as_ref(),
                Some(length),
                request.heart_rate_bpm,
            )
        })
        .and_then(|(p, read_from, coverage_cm)| {
            Ok(protocol::StudyPlan {
                read_from,
                coverage_cm,
                plan: crate::plan::plan(&p)?,
            })
        });
    match planned {
        Ok(p) => serde_json::to_value(p).unwrap_or(Value::Null),
        Err(e) => serde_json::json!({ "unavailable": e.to_string() }),
    }
}

/// The segmentation part of a study result: seed, quality, centerline and
/// the contours (thinned, rounded) for viewers.
fn segmentation_json(m: &Measurement, g: &Geometry) -> Value {
    let round = |v: f64| (v * 100.0).round() / 100.0;
    let contours: Vec<Value> = m
        .contours
        .iter()
        .map(|pc| {
            let slices: Vec<Value> = pc
                .slices
                .iter()
                .map(|c| {
                    let step = (c.points_px.len() / CONTOUR_POINTS).max(1);
                    let pts: Vec<[f64; 2]> = c
                        .points_px
                        .iter()
                        .step_by(step)
                        .map(|p| [round(p[0]), round(p[1])])
                        .collect();
                    serde_json::json!({
                        "slice": c.slice,
                        "area_mm2": round(c.area_mm2),
                        "converged": c.converged,
                        "points_px": pts,
                    })
                })
                .collect();
            serde_json::json!({"phase_percent": pc.phase_percent, "slices": slices})
        })
        .collect();
    serde_json::json!({
        "seed": m.seed,
        "extent": m.extent,
        "quality": m.quality,
        "centerline_mm": m.centerline_mm.iter().map(|p| p.map(round)).collect::<Vec<_>>(),
        "warnings": m.warnings,
        "contours": contours,
        // What a slice viewer needs for a scale bar and orientation labels.
        "image": {
            "rows": g.rows,
            "columns": g.columns,
            "pixel_spacing_mm": g.pixel_spacing_mm,
            "orientation": g.orientation,
        },
    })
}
