//! What a stored study can give, before it is analysed: its protocol read
//! from the DICOM (the sampling from the tags, the noise and the contrast
//! from the images, see [`crate::imaging::noise`]) and the planner's answer
//! for it ([`crate::plan`]). The analysis quotes the same, for the segment
//! it measured.

use std::collections::BTreeMap;

use serde::Serialize;

use crate::engine::InputError;
use crate::engine::window::DEFAULT_WIDTH_S;
use crate::imaging::layout::Geometry;
use crate::imaging::noise::{self, LumenReading};
use crate::imaging::volume::{Locate, load_phase};
use crate::imaging::{InstanceMeta, StudyLayout, VolumeError};
use crate::plan::{self, Plan, PlanError, Protocol, WaveSpeeds};

/// The segment is at most the stack less this, cm: it starts 1 cm below
/// the top (below the arch) and the wall surface needs slices beyond it.
const ENDS_CM: f64 = 2.0;

/// A study's protocol as read, and the plan for it.
#[derive(Debug, Clone, Serialize)]
pub struct StudyPlan {
    /// Where each value of `plan.protocol` came from, in words.
    pub read_from: BTreeMap<&'static str, String>,
    /// Length the slices cover along their normal, cm.
    pub coverage_cm: f64,
    pub plan: Plan,
}

#[derive(Debug, thiserror::Error)]
pub enum StudyPlanError {
    #[error("the study is not a complete 4D series: {0}")]
    Incomplete(String),
    /// A value the planner needs that the study does not give.
    #[error("{0}")]
    Input(#[from] InputError),
    #[error(transparent)]
    Volume(#[from] VolumeError),
    #[error("{0}")]
    Plan(PlanError),
}

impl From<PlanError> for StudyPlanError {
    fn from(e: PlanError) -> Self {
        match e {
            PlanError::Input(i) => Self::Input(i),
            other => Self::Plan(other),
        }
    }
}

/// The protocol of a laid-out study: `length_cm` the segment's (None: as
/// much as the stack can hold), `heart_rate_bpm` an override of the
/// study's, `lumen` what the images say of the noise (None: they do not).
pub fn read_protocol(
    layout: &StudyLayout,
    instances: &[InstanceMeta],
    lumen: Option<&LumenReading>,
    length_cm: Option<f64>,
    heart_rate_bpm: Option<f64>,
) -> Result<(Protocol, BTreeMap<&'static str, String>, f64), StudyPlanError> {
    let g = complete(layout)?;
    let mut from = BTreeMap::new();
    let span_mm = match (g.slice_offsets_mm.first(), g.slice_offsets_mm.last()) {
        (Some(a), Some(b)) => (b - a).abs(),
        _ => 0.0,
    };
    let coverage_cm = span_mm / 10.0;
    let length_cm = match length_cm {
        Some(l) => {
            from.insert("length_cm", "the segment the analysis measured".into());
            l
        }
        None => {
            from.insert(
                "length_cm",
                format!(
                    "the slices cover {coverage_cm:.1} cm; the segment starts 1 cm below the arch and ends where the aorta can no longer be followed, so it is at most {ENDS_CM:.0} cm shorter"
                ),
            );
            (coverage_cm - ENDS_CM).clamp(2.0, 40.0)
        }
    };
    let heart_rate_bpm = heart_rate(layout, heart_rate_bpm, &mut from)?;
    let slice_spacing_mm = g.slice_spacing_mm.ok_or_else(|| {
        InputError::new(
            "slice_spacing_mm",
            "the study's slices have no regular spacing",
        )
    })?;
    from.insert(
        "slice_spacing_mm",
        "the median distance between neighbouring slices (Image Position (Patient))".into(),
    );
    let slice_thickness_mm = thickness(instances, slice_spacing_mm, &mut from);
    let [pr, pc] = g.pixel_spacing_mm;
    from.insert(
        "pixel_mm",
        if (pr - pc).abs() > 1e-6 {
            format!("Pixel Spacing (0028,0030) {pr} × {pc} mm, their mean")
        } else {
            "Pixel Spacing (0028,0030)".into()
        },
    );
    let temporal_window_s = window(layout, &mut from);
    let lumen = lumen.ok_or_else(|| {
        InputError::new(
            "noise_hu",
            "no round contrast-filled vessel 1.5-3.5 cm across is seen in the same place in two phases, so the images tell no noise",
        )
    })?;
    from.insert(
        "noise_hu",
        format!(
            "the spread of the difference between two phases inside {} round contrast-filled structures ({} pixels), over √2",
            lumen.structures, lumen.pixels
        ),
    );
    from.insert("lumen_hu", "the median value inside them".into());
    from.insert("phases", "the cardiac phases of the series".into());
    from.insert(
        "wave_speed_m_s",
        "the planner's default range (the study's is not known before it is analysed)".into(),
    );
    let protocol = Protocol {
        length_cm,
        phases: layout.phases.len(),
        temporal_window_s,
        slice_thickness_mm,
        slice_spacing_mm,
        pixel_mm: 0.5 * (pr + pc),
        noise_hu: lumen.noise_hu,
        heart_rate_bpm,
        wave_speed_m_s: WaveSpeeds::Range([4.0, 12.0]),
        lumen_hu: lumen.lumen_hu,
    };
    Ok((protocol, from, coverage_cm))
}

fn complete(layout: &StudyLayout) -> Result<&Geometry, StudyPlanError> {
    let why = || {
        layout
            .problems
            .iter()
            .filter(|p| p.blocking)
            .map(|p| p.detail.clone())
            .collect::<Vec<_>>()
            .join("; ")
    };
    match &layout.geometry {
        Some(g) if layout.is_complete() => Ok(g),
        _ => Err(StudyPlanError::Incomplete(why())),
    }
}

fn heart_rate(
    layout: &StudyLayout,
    given: Option<f64>,
    from: &mut BTreeMap<&'static str, String>,
) -> Result<f64, InputError> {
    if let Some(h) = given {
        from.insert("heart_rate_bpm", "the analysis request".into());
        return Ok(h);
    }
    let h = layout.heart_rate_bpm.ok_or_else(|| {
        InputError::new(
            "heart_rate_bpm",
            "the study records neither Heart Rate (0018,1088) nor Nominal Interval (0018,1062)",
        )
    })?;
    let tag = match layout.heart_rate_source {
        Some("nominal_interval") => "Nominal Interval (0018,1062)",
        _ => "Heart Rate (0018,1088)",
    };
    from.insert("heart_rate_bpm", tag.into());
    Ok(h)
}

/// Slice Thickness, the median over the frames; the spacing without it.
fn thickness(
    instances: &[InstanceMeta],
    spacing_mm: f64,
    from: &mut BTreeMap<&'static str, String>,
) -> f64 {
    let mut v: Vec<f64> = instances
        .iter()
        .filter_map(|m| m.image.as_ref())
        .flat_map(|i| i.frames.iter().filter_map(|f| f.slice_thickness_mm))
        .filter(|t| t.is_finite() && *t > 0.0)
        .collect();
    if v.is_empty() {
        from.insert(
            "slice_thickness_mm",
            "no Slice Thickness (0018,0050): taken as the slice spacing".into(),
        );
        return spacing_mm;
    }
    v.sort_by(f64::total_cmp);
    from.insert(
        "slice_thickness_mm",
        "Slice Thickness (0018,0050), the median over the images".into(),
    );
    v[v.len() / 2]
}

fn window(layout: &StudyLayout, from: &mut BTreeMap<&'static str, String>) -> f64 {
    match layout.temporal_window_s {
        Some(w) => {
            from.insert(
                "temporal_window_s",
                "Temporal Resolution (0020,0110), or Revolution Time × Reconstruction Angle / 360°"
                    .into(),
            );
            w
        }
        None => {
            from.insert(
                "temporal_window_s",
                format!(
                    "the study records no temporal window: the {DEFAULT_WIDTH_S} s the analysis assumes"
                ),
            );
            DEFAULT_WIDTH_S
        }
    }
}

/// Which phases the noise is read from: the first and the one half a
/// cycle on (the lumen's interior is the same in both).
pub fn noise_phases(phases: usize) -> [usize; 2] {
    [0, phases / 2]
}

/// Collects the sampled slices of a phase as it is loaded, so that the
/// noise is read without holding a second copy of any phase.
#[derive(Debug, Default)]
pub struct NoiseSlices {
    taken: [Vec<Vec<i16>>; 2],
}

impl NoiseSlices {
    /// Keeps the sampled slices of `phase` (slices × `plane` HU) when it is
    /// one of the two the noise is read from.
    pub fn offer(&mut self, phase: usize, phases: usize, hu: &[i16], plane: usize) {
        let Some(slot) = noise_phases(phases).iter().position(|&p| p == phase) else {
            return;
        };
        if phases < 2 || plane == 0 || !self.taken[slot].is_empty() {
            return;
        }
        let n = hu.len() / plane;
        self.taken[slot] = noise::sampled_slices(n)
            .into_iter()
            .map(|k| hu[k * plane..(k + 1) * plane].to_vec())
            .collect();
    }

    pub fn read(&self, g: &Geometry) -> Option<LumenReading> {
        let pairs: Vec<(&[i16], &[i16])> = self.taken[0]
            .iter()
            .zip(&self.taken[1])
            .map(|(a, b)| (a.as_slice(), b.as_slice()))
            .collect();
        noise::read_lumen(
            &pairs,
            g.rows as usize,
            g.columns as usize,
            g.pixel_spacing_mm,
        )
    }
}

/// [`plan_study`] of a study's instances (meta and file), as stored.
pub fn plan_instances(
    instances: Vec<(InstanceMeta, std::path::PathBuf)>,
) -> Result<StudyPlan, StudyPlanError> {
    let metas: Vec<InstanceMeta> = instances.iter().map(|(m, _)| m.clone()).collect();
    let (layout, files) = super::arrange(instances);
    let locate = |uid: &str| files.get(uid).cloned();
    plan_study(&layout, &metas, &locate)
}

/// The plan of a stored study, before it is analysed.
pub fn plan_study(
    layout: &StudyLayout,
    instances: &[InstanceMeta],
    locate: &Locate<'_>,
) -> Result<StudyPlan, StudyPlanError> {
    let g = complete(layout)?;
    let n = layout.phases.len();
    let mut slices = NoiseSlices::default();
    if n >= 2 {
        let plane = g.rows as usize * g.columns as usize;
        for p in noise_phases(n) {
            slices.offer(p, n, &load_phase(layout, p, locate)?, plane);
        }
    }
    let lumen = slices.read(g);
    let (protocol, read_from, coverage_cm) =
        read_protocol(layout, instances, lumen.as_ref(), None, None)?;
    Ok(StudyPlan {
        read_from,
        coverage_cm,
        plan: plan::plan(&protocol)?,
    })
}
