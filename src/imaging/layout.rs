//! From a study's instances to its 4D layout: which frames make which
//! cardiac phase, in which order along the slice normal, and everything that
//! stops the study from being one regular phase x slice grid.

use std::collections::BTreeMap;

use serde::Serialize;

use super::instance::InstanceMeta;

/// How the cardiac phase of each frame was found (docs/method.md section 2).
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize)]
#[serde(rename_all = "snake_case")]
pub enum PhaseSource {
    /// Nominal Percentage of Cardiac Phase (0020,9241).
    NominalPercentage,
    /// Trigger Time (0018,1060) over the R-R interval.
    TriggerTime,
    /// A percentage in the Series Description (0008,103E).
    SeriesDescription,
    /// No phase information and one stack of slices: a static study.
    SinglePhase,
}

/// Tolerances, mm (positions) and unit vectors (orientation).
const POSITION_TOL_MM: f64 = 0.01;
const ORIENTATION_TOL: f64 = 1e-4;

/// One frame placed in the grid.
#[derive(Debug, Clone, PartialEq, Serialize)]
pub struct SliceRef {
    pub sop_instance_uid: String,
    /// 0-based frame number within the instance.
    pub frame: u32,
    pub position_mm: [f64; 3],
    pub rescale_slope: f64,
    pub rescale_intercept: f64,
}

#[derive(Debug, Clone, PartialEq, Serialize)]
pub struct PhaseLayout {
    /// Cardiac phase, percent of R-R in [0, 100).
    pub percent: f64,
    /// Sorted by position along the slice normal.
    pub slices: Vec<SliceRef>,
}

/// The grid shared by every phase.
#[derive(Debug, Clone, PartialEq, Serialize)]
pub struct Geometry {
    pub rows: u32,
    pub columns: u32,
    /// Between rows, between columns, mm.
    pub pixel_spacing_mm: [f64; 2],
    /// Row direction then column direction (patient coordinates).
    pub orientation: [f64; 6],
    /// Row x column: the direction slices are sorted along.
    pub normal: [f64; 3],
    /// Slice positions along the normal, mm (first phase; all agree when
    /// the layout is complete).
    pub slice_offsets_mm: Vec<f64>,
    /// Median distance between neighbouring slices, mm.
    pub slice_spacing_mm: Option<f64>,
    pub frame_of_reference_uid: Option<String>,
}

/// Something that keeps the study from being a regular 4D grid.
#[derive(Debug, Clone, PartialEq, Serialize)]
pub struct LayoutProblem {
    /// A stable code: `no_images`, `no_phase_order`, `orientation`, `grid`,
    /// `frame_of_reference`, `slice_positions`, `gap`, `duplicate_slice`,
    /// `uneven_spacing`, `no_heart_rate`.
    pub code: &'static str,
    pub detail: String,
    /// Blocking problems stop the volume from being assembled.
    pub blocking: bool,
}

#[derive(Debug, Clone, PartialEq, Serialize)]
pub struct UnusedInstance {
    pub sop_instance_uid: String,
    pub reason: String,
}

#[derive(Debug, Clone, PartialEq, Serialize)]
pub struct StudyLayout {
    pub phases: Vec<PhaseLayout>,
    pub phase_source: Option<PhaseSource>,
    pub geometry: Option<Geometry>,
    pub heart_rate_bpm: Option<f64>,
    /// `heart_rate` (0018,1088) or `nominal_interval` (0018,1062).
    pub heart_rate_source: Option<&'static str>,
    /// The scanner's temporal window, seconds: the median the instances
    /// record (see [`InstanceMeta::temporal_window_ms`]).
    pub temporal_window_s: Option<f64>,
    pub problems: Vec<LayoutProblem>,
    pub unused: Vec<UnusedInstance>,
}

impl StudyLayout {
    /// True when the volume can be assembled: at least one phase and no
    /// blocking problem.
    pub fn is_complete(&self) -> bool {
        !self.phases.is_empty()
            && self.geometry.is_some()
            && !self.problems.iter().any(|p| p.blocking)
    }

    pub fn slices_per_phase(&self) -> usize {
        self.phases.first().map_or(0, |p| p.slices.len())
    }

    /// Arranges the instances of one study.
    pub fn from_instances(instances: &[InstanceMeta]) -> Self {
        let mut problems = Vec::new();
        let mut unused = Vec::new();
        let candidates = candidates(instances, &mut unused);
        let (heart_rate_bpm, heart_rate_source) = heart_rate(instances);
        let mut layout = StudyLayout {
            phases: Vec::new(),
            phase_source: None,
            geometry: None,
            heart_rate_bpm,
            heart_rate_source,
            temporal_window_s: median(
                instances
                    .iter()
                    .filter_map(|m| m.temporal_window_ms)
                    .collect(),
            )
            .map(|ms| ms / 1e3),
            problems: Vec::new(),
            unused,
        };
        if candidates.is_empty() {
            layout.problems.push(LayoutProblem {
                code: "no_images",
                detail: "no image with position, orientation and pixel spacing".into(),
                blocking: true,
            });
            return layout;
        }
        let rr_ms = heart_rate_bpm.map(|h| 60_000.0 / h);
        let Some((source, percents)) = phase_order(&candidates, rr_ms, &mut problems) else {
            layout.problems = problems;
            return layout;
        };
        layout.phase_source = Some(source);

        let reference = &candidates[0];
        let orientation = reference.orientation;
        let normal = cross(
            [orientation[0], orientation[1], orientation[2]],
            [orientation[3], orientation[4], orientation[5]],
        );
        let mut by_phase: BTreeMap<i64, Vec<&Candidate>> = BTreeMap::new();
        for (c, &p) in candidates.iter().zip(&percents) {
            if let Some(problem) = mismatch(c, reference) {
                problems.push(problem);
                continue;
            }
            by_phase.entry(percent_key(p)).or_default().push(c);
        }

        for (key, mut members) in by_phase {
            let percent = key as f64 / 100.0;
            members.sort_by(|a, b| dot(a.position, normal).total_cmp(&dot(b.position, normal)));
            let slices = distinct_slices(percent, members, normal, &mut problems);
            layout.phases.push(PhaseLayout { percent, slices });
        }

        let offsets = common_offsets(&layout.phases, normal, &mut problems);
        if heart_rate_bpm.is_none() && layout.phases.len() > 1 {
            problems.push(LayoutProblem {
                code: "no_heart_rate",
                detail: "no Heart Rate (0018,1088) or Nominal Interval (0018,1062): give heart_rate_bpm with the analysis".into(),
                blocking: false,
            });
        }
        layout.geometry = Some(Geometry {
            rows: reference.rows,
            columns: reference.columns,
            pixel_spacing_mm: reference.spacing,
            orientation,
            normal,
            slice_spacing_mm: median_step(&offsets),
            slice_offsets_mm: offsets,
            frame_of_reference_uid: reference.meta.frame_of_reference_uid.clone(),
        });
        layout.problems = problems;
        layout
    }
}

/// A frame that has what a volume slice needs.
struct Candidate<'a> {
    meta: &'a InstanceMeta,
    frame: u32,
    position: [f64; 3],
    orientation: [f64; 6],
    spacing: [f64; 2],
    rows: u32,
    columns: u32,
    slope: f64,
    intercept: f64,
    percent: Option<f64>,
    trigger_ms: Option<f64>,
}

/// Why candidate `c` cannot stand in one volume with `reference`: another
/// orientation, grid or frame of reference.
fn mismatch(c: &Candidate, reference: &Candidate) -> Option<LayoutProblem> {
    if c.orientation
        .iter()
        .zip(&reference.orientation)
        .any(|(a, b)| (a - b).abs() > ORIENTATION_TOL)
    {
        return Some(LayoutProblem {
            code: "orientation",
            detail: format!(
                "instance {} frame {} is oriented differently from the rest",
                c.meta.sop_instance_uid, c.frame
            ),
            blocking: true,
        });
    }
    if (c.rows, c.columns) != (reference.rows, reference.columns)
        || c.spacing
            .iter()
            .zip(&reference.spacing)
            .any(|(a, b)| (a - b).abs() > 1e-4 * b.abs().max(1.0))
    {
        return Some(LayoutProblem {
            code: "grid",
            detail: format!(
                "instance {} has a {}x{} grid at {:?} mm, the study {}x{} at {:?} mm",
                c.meta.sop_instance_uid,
                c.rows,
                c.columns,
                c.spacing,
                reference.rows,
                reference.columns,
                reference.spacing
            ),
            blocking: true,
        });
    }
    if c.meta.frame_of_reference_uid != reference.meta.frame_of_reference_uid {
        return Some(LayoutProblem {
            code: "frame_of_reference",
            detail: format!(
                "instance {} is in a different frame of reference",
                c.meta.sop_instance_uid
            ),
            blocking: true,
        });
    }
    None
}

/// A phase's slices, sorted along the normal, the second of two at one
/// position left out (said in `problems`).
fn distinct_slices(
    percent: f64,
    members: Vec<&Candidate>,
    normal: [f64; 3],
    problems: &mut Vec<LayoutProblem>,
) -> Vec<SliceRef> {
    let mut slices: Vec<SliceRef> = Vec::with_capacity(members.len());
    let mut last: Option<f64> = None;
    for c in members {
        let d = dot(c.position, normal);
        if let Some(l) = last
            && (d - l).abs() < POSITION_TOL_MM
        {
            problems.push(LayoutProblem {
                code: "duplicate_slice",
                detail: format!(
                    "phase {percent}%: two slices at {d:.2} mm; instance {} frame {} is ignored",
                    c.meta.sop_instance_uid, c.frame
                ),
                blocking: false,
            });
            continue;
        }
        last = Some(d);
        slices.push(SliceRef {
            sop_instance_uid: c.meta.sop_instance_uid.clone(),
            frame: c.frame,
            position_mm: c.position,
            rescale_slope: c.slope,
            rescale_intercept: c.intercept,
        });
    }
    slices
}

/// The slices' offsets along the normal in the first phase, checked to be
/// evenly spaced and the same in every other phase.
fn common_offsets(
    phases: &[PhaseLayout],
    normal: [f64; 3],
    problems: &mut Vec<LayoutProblem>,
) -> Vec<f64> {
    let offsets: Vec<f64> = phases
        .first()
        .map(|p| {
            p.slices
                .iter()
                .map(|s| dot(s.position_mm, normal))
                .collect()
        })
        .unwrap_or_default();
    check_spacing(&offsets, problems);
    for p in phases.iter().skip(1) {
        let other: Vec<f64> = p
            .slices
            .iter()
            .map(|s| dot(s.position_mm, normal))
            .collect();
        let same = other.len() == offsets.len()
            && other
                .iter()
                .zip(&offsets)
                .all(|(a, b)| (a - b).abs() < POSITION_TOL_MM);
        if !same {
            problems.push(LayoutProblem {
                code: "slice_positions",
                detail: format!(
                    "phase {}% has {} slices from {:.2} to {:.2} mm; phase {}% has {} from {:.2} to {:.2} mm",
                    p.percent,
                    other.len(),
                    other.first().copied().unwrap_or(f64::NAN),
                    other.last().copied().unwrap_or(f64::NAN),
                    phases[0].percent,
                    offsets.len(),
                    offsets.first().copied().unwrap_or(f64::NAN),
                    offsets.last().copied().unwrap_or(f64::NAN),
                ),
                blocking: true,
            });
        }
    }
    offsets
}

fn candidates<'a>(
    instances: &'a [InstanceMeta],
    unused: &mut Vec<UnusedInstance>,
) -> Vec<Candidate<'a>> {
    let mut out = Vec::new();
    for m in instances {
        let mut skip = |reason: &str| {
            unused.push(UnusedInstance {
                sop_instance_uid: m.sop_instance_uid.clone(),
                reason: reason.to_owned(),
            })
        };
        let Some(img) = &m.image else {
            skip("no pixel data");
            continue;
        };
        if !matches!(m.modality.as_deref(), Some("CT" | "MR")) {
            skip("not a CT or MR image");
            continue;
        }
        if !matches!(img.bits_allocated, 8 | 16) {
            skip("pixels are not 8 or 16 bits");
            continue;
        }
        if img.samples_per_pixel != 1 {
            skip("not a greyscale image");
            continue;
        }
        if m.image_type
            .iter()
            .any(|t| t.eq_ignore_ascii_case("LOCALIZER"))
        {
            skip("a localizer (scout) image");
            continue;
        }
        let before = out.len();
        for (k, f) in img.frames.iter().enumerate() {
            let (Some(position), Some(orientation), Some(spacing)) =
                (f.position_mm, f.orientation, f.pixel_spacing_mm)
            else {
                continue;
            };
            out.push(Candidate {
                meta: m,
                frame: k as u32,
                position,
                orientation,
                spacing,
                rows: img.rows,
                columns: img.columns,
                slope: f.rescale_slope,
                intercept: f.rescale_intercept,
                percent: f.cardiac_phase_percent,
                trigger_ms: f.trigger_time_ms,
            });
        }
        if out.len() == before {
            skip("no image position, orientation and pixel spacing");
        }
    }
    out
}

/// The phase of every candidate (percent of R-R), by the first source that
/// covers all of them.
fn phase_order(
    candidates: &[Candidate],
    rr_ms: Option<f64>,
    problems: &mut Vec<LayoutProblem>,
) -> Option<(PhaseSource, Vec<f64>)> {
    let wrap = |p: f64| p.rem_euclid(100.0);
    if let Some(p) = candidates
        .iter()
        .map(|c| c.percent)
        .collect::<Option<Vec<f64>>>()
    {
        return Some((
            PhaseSource::NominalPercentage,
            p.into_iter().map(wrap).collect(),
        ));
    }
    if let Some(t) = candidates
        .iter()
        .map(|c| c.trigger_ms)
        .collect::<Option<Vec<f64>>>()
    {
        match rr_ms {
            Some(rr) => {
                return Some((
                    PhaseSource::TriggerTime,
                    t.into_iter().map(|t| wrap(100.0 * t / rr)).collect(),
                ));
            }
            None => problems.push(LayoutProblem {
                code: "no_heart_rate",
                detail: "Trigger Time is present but neither Heart Rate nor Nominal Interval, so it cannot be turned into a phase".into(),
                blocking: false,
            }),
        }
    }
    if let Some(p) = candidates
        .iter()
        .map(|c| c.meta.series_description.as_deref().and_then(percent_in))
        .collect::<Option<Vec<f64>>>()
    {
        return Some((
            PhaseSource::SeriesDescription,
            p.into_iter().map(wrap).collect(),
        ));
    }
    // No phase information: a single stack is a static study; more than one
    // frame at a position cannot be ordered.
    let mut d: Vec<f64> = candidates.iter().map(|c| c.position[2]).collect();
    d.sort_by(f64::total_cmp);
    let repeated = d.windows(2).any(|w| (w[1] - w[0]).abs() < POSITION_TOL_MM);
    let series: std::collections::BTreeSet<&str> = candidates
        .iter()
        .map(|c| c.meta.series_uid.as_str())
        .collect();
    if !repeated {
        return Some((PhaseSource::SinglePhase, vec![0.0; candidates.len()]));
    }
    problems.push(LayoutProblem {
        code: "no_phase_order",
        detail: format!(
            "{} series overlap in space but carry no Nominal Percentage of Cardiac Phase (0020,9241), no Trigger Time (0018,1060) with a heart rate, and no percentage in the Series Description",
            series.len()
        ),
        blocking: true,
    });
    None
}

/// A percentage written in a series description ("Cardiac 40% 0.75 B26f").
pub fn percent_in(description: &str) -> Option<f64> {
    let bytes = description.as_bytes();
    let pct = description.find('%')?;
    let mut end = pct;
    while end > 0 && bytes[end - 1] == b' ' {
        end -= 1;
    }
    let mut start = end;
    while start > 0 && (bytes[start - 1].is_ascii_digit() || bytes[start - 1] == b'.') {
        start -= 1;
    }
    let v: f64 = description[start..end].parse().ok()?;
    (0.0..=100.0).contains(&v).then_some(v)
}

/// Phases are grouped at 0.01 % resolution.
fn percent_key(p: f64) -> i64 {
    (p * 100.0).round() as i64
}

fn median(mut v: Vec<f64>) -> Option<f64> {
    v.sort_by(f64::total_cmp);
    (!v.is_empty()).then(|| v[v.len() / 2])
}

fn heart_rate(instances: &[InstanceMeta]) -> (Option<f64>, Option<&'static str>) {
    if let Some(h) = median(instances.iter().filter_map(|m| m.heart_rate_bpm).collect()) {
        return (Some(h), Some("heart_rate"));
    }
    if let Some(rr) = median(instances.iter().filter_map(|m| m.rr_interval_ms).collect()) {
        return (Some(60_000.0 / rr), Some("nominal_interval"));
    }
    (None, None)
}

fn check_spacing(offsets: &[f64], problems: &mut Vec<LayoutProblem>) {
    let Some(step) = median_step(offsets) else {
        return;
    };
    let mut uneven = 0;
    for w in offsets.windows(2) {
        let d = w[1] - w[0];
        if d > 1.5 * step {
            problems.push(LayoutProblem {
                code: "gap",
                detail: format!(
                    "no slice between {:.2} and {:.2} mm (spacing {step:.2} mm)",
                    w[0], w[1]
                ),
                blocking: true,
            });
        } else if (d - step).abs() > 0.05 * step {
            uneven += 1;
        }
    }
    if uneven > 0 {
        problems.push(LayoutProblem {
            code: "uneven_spacing",
            detail: format!("{uneven} slice steps differ from {step:.3} mm by more than 5 %"),
            blocking: false,
        });
    }
}

fn median_step(offsets: &[f64]) -> Option<f64> {
    let mut d: Vec<f64> = offsets.windows(2).map(|w| w[1] - w[0]).collect();
    if d.is_empty() {
        return None;
    }
    d.sort_by(f64::total_cmp);
    Some(d[d.len() / 2])
}

pub fn dot(a: [f64; 3], b: [f64; 3]) -> f64 {
    a[0] * b[0] + a[1] * b[1] + a[2] * b[2]
}

pub fn cross(a: [f64; 3], b: [f64; 3]) -> [f64; 3] {
    [
        a[1] * b[2] - a[2] * b[1],
        a[2] * b[0] - a[0] * b[2],
        a[0] * b[1] - a[1] * b[0],
    ]
}
