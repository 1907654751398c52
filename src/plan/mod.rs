//! Before the scan: what precision a CT protocol will give. The planner
//! puts the protocol's sampling (segment, phases, temporal window) and the
//! errors its images will carry (noise, pixels, slices) on a model vessel
//! (see [`vessel`]), and evaluates the robust method's own precision on
//! that vessel's noise-free table (the variance of its wave-speed
//! estimate under the errors the table will state, times the efficiency
//! it was measured to have against that bound): the expected spread of
//! the wave speed and the pulsatile flow, the floor of what the phases
//! cannot hold, the chance of a "measured" verdict, and what to change.

pub mod vessel;

use serde::{Deserialize, Serialize};

use crate::engine::InputError;
use crate::engine::robust::precision;
use crate::engine::robust::{self, WaveModel};

/// The robust method's measured efficiency: the spread of its wave speed
/// over rendered studies of the anatomical phantom against the bound
/// (1.62, 1.24, 1.54, 1.98 and 1.34 on five protocols: the image path's
/// errors beyond the stated covariance, the segment's ends, misfit), the
/// median taken.
/// Measured by
/// `cargo test --release --test integration surveys::plan -- --ignored --nocapture`
/// (docs/validation.md, "The protocol planner").
pub const EFFICIENCY: f64 = 1.5;

/// The probability of "measured" a protocol should reach.
pub const TARGET_PROBABILITY: f64 = 0.9;

/// A scan protocol (the planner's input; JSON names as here).
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct Protocol {
    /// Segment of descending aorta covered, cm.
    pub length_cm: f64,
    /// Cardiac phases reconstructed over the R-R interval.
    pub phases: usize,
    /// The scanner's temporal window (full width at half maximum), s.
    pub temporal_window_s: f64,
    #[serde(default = "default_slice_mm")]
    pub slice_thickness_mm: f64,
    #[serde(default = "default_slice_mm")]
    pub slice_spacing_mm: f64,
    #[serde(default = "default_pixel_mm")]
    pub pixel_mm: f64,
    /// Image noise in the aorta, HU (standard deviation per pixel).
    pub noise_hu: f64,
    #[serde(default = "default_heart_rate")]
    pub heart_rate_bpm: f64,
    /// The wave speeds to plan for, m/s: one, or a range [low, high].
    #[serde(default = "default_wave_speeds")]
    pub wave_speed_m_s: WaveSpeeds,
    /// Contrast in the lumen, HU.
    #[serde(default = "default_lumen_hu")]
    pub lumen_hu: f64,
}

fn default_slice_mm() -> f64 {
    1.0
}
fn default_pixel_mm() -> f64 {
    0.7
}
fn default_heart_rate() -> f64 {
    60.0
}
fn default_lumen_hu() -> f64 {
    350.0
}
fn default_wave_speeds() -> WaveSpeeds {
    WaveSpeeds::Range([4.0, 12.0])
}

/// One wave speed, or a range of them (planned at five speeds across it).
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
#[serde(untagged)]
pub enum WaveSpeeds {
    One(f64),
    Range([f64; 2]),
}

impl WaveSpeeds {
    /// The speeds evaluated, m/s.
    pub fn speeds(&self) -> Vec<f64> {
        match *self {
            Self::One(c) => vec![c],
            Self::Range([a, b]) if (b - a).abs() < 1e-9 => vec![a],
            Self::Range([a, b]) => (0..5).map(|i| a + (b - a) * i as f64 / 4.0).collect(),
        }
    }
}

impl Protocol {
    /// Refuses values no scanner has, naming the field.
    pub fn validate(&self) -> Result<(), InputError> {
        let within = |field: &str, v: f64, lo: f64, hi: f64, unit: &str| {
            if v.is_finite() && v >= lo && v <= hi {
                Ok(())
            } else {
                Err(InputError::new(
                    field,
                    format!("{v} is outside {lo}-{hi} {unit}"),
                ))
            }
        };
        within("length_cm", self.length_cm, 2.0, 40.0, "cm")?;
        if !(6..=100).contains(&self.phases) {
            return Err(InputError::new(
                "phases",
                format!("{} is outside 6-100 phases", self.phases),
            ));
        }
        let period = 60.0 / self.heart_rate_bpm;
        within(
            "heart_rate_bpm",
            self.heart_rate_bpm,
            30.0,
            200.0,
            "beats per minute",
        )?;
        within("temporal_window_s", self.temporal_window_s, 0.0, 0.5, "s")?;
        crate::engine::window::check_width("temporal_window_s", self.temporal_window_s, period)?;
        within(
            "slice_thickness_mm",
            self.slice_thickness_mm,
            0.25,
            10.0,
            "mm",
        )?;
        within("slice_spacing_mm", self.slice_spacing_mm, 0.25, 10.0, "mm")?;
        within("pixel_mm", self.pixel_mm, 0.1, 3.0, "mm")?;
        within("noise_hu", self.noise_hu, 0.0, 500.0, "HU")?;
        within("lumen_hu", self.lumen_hu, 100.0, 1500.0, "HU")?;
        let speeds = match self.wave_speed_m_s {
            WaveSpeeds::One(c) => vec![c],
            WaveSpeeds::Range([a, b]) => {
                if a > b {
                    return Err(InputError::new(
                        "wave_speed_m_s",
                        format!("the range {a}-{b} m/s runs backwards"),
                    ));
                }
                vec![a, b]
            }
        };
        for c in speeds {
            within("wave_speed_m_s", c, 1.0, 50.0, "m/s")?;
        }
        Ok(())
    }

    /// The table's sampling and stated errors.
    fn sampling(&self) -> vessel::Sampling {
        let slice = vessel::slice_area_sd_cm2(self.noise_hu, self.lumen_hu, self.pixel_mm);
        let (sd, correlation) =
            vessel::table_errors(slice, self.slice_thickness_mm, self.slice_spacing_mm);
        vessel::Sampling {
            length_cm: self.length_cm,
            phases: self.phases,
            window_s: self.temporal_window_s,
            heart_rate_bpm: self.heart_rate_bpm,
            error_sd_cm2: sd.max(1e-9),
            error_correlation_mm: correlation,
        }
    }
}

/// What one wave speed would give.
#[derive(Debug, Clone, Copy, PartialEq, Serialize)]
pub struct AtWaveSpeed {
    pub wave_speed_m_s: f64,
    /// Expected standard deviation of the measured wave speed, over it.
    pub wave_speed_sd: f64,
    /// Expected standard deviation of the pulsatile inlet flow, over its
    /// RMS: the wave speed's share (the flow of a wave scales with it).
    pub pulsatile_flow_sd: f64,
    /// Probability that the analysis says "measured".
    pub probability_measured: f64,
}

/// What the protocol would give over another segment length, at the wave
/// speed it serves worst (the dashboard's SD-against-length plot).
#[derive(Debug, Clone, Copy, PartialEq, Serialize)]
pub struct AtLength {
    pub length_cm: f64,
    pub wave_speed_sd: f64,
    pub probability_measured: f64,
}

/// Segment lengths of [`Plan::by_length`], cm.
const CURVE_LENGTHS_CM: [f64; 8] = [5.0, 10.0, 15.0, 20.0, 25.0, 30.0, 35.0, 40.0];

/// The area errors the study's table will state.
#[derive(Debug, Clone, Copy, PartialEq, Serialize)]
pub struct PlannedErrors {
    /// One phase's area error on one slice, cm².
    pub slice_sd_cm2: f64,
    /// Per table position after the wall smoother, cm² (`area_error_sd_cm2`).
    pub area_error_sd_cm2: f64,
    /// `error_correlation_mm` of the table.
    pub error_correlation_mm: f64,
}

/// One change of the protocol and what it does.
#[derive(Debug, Clone, PartialEq, Serialize)]
pub struct Change {
    /// The protocol field changed.
    pub field: String,
    pub from: f64,
    pub to: f64,
    /// In words, e.g. "20 phases instead of 10".
    pub description: String,
    /// The worst wave speed's SD before and after.
    pub wave_speed_sd_before: f64,
    pub wave_speed_sd_after: f64,
    pub probability_measured_after: f64,
}

/// The planner's answer.
#[derive(Debug, Clone, PartialEq, Serialize)]
pub struct Plan {
    pub protocol: Protocol,
    /// The model vessel the figures are for.
    pub vessel: vessel::Vessel,
    pub errors: PlannedErrors,
    /// Harmonics the phases resolve and the window passes.
    pub resolved_harmonics: usize,
    /// F: the share of the pulsatile inflow (RMS) above them, which no
    /// analysis of this protocol can hold.
    pub floor: f64,
    pub at_wave_speed: Vec<AtWaveSpeed>,
    /// The same protocol over other segment lengths (5-40 cm and its own),
    /// at the wave speed it serves worst.
    pub by_length: Vec<AtLength>,
    /// The worst over the wave speeds planned for.
    pub wave_speed_sd: f64,
    pub pulsatile_flow_sd: f64,
    pub probability_measured: f64,
    /// The shortest segment (cm, whole) and the fewest phases at which the
    /// worst wave speed is measured with at least [`TARGET_PROBABILITY`],
    /// the rest of the protocol unchanged; None when none up to 40.
    pub shortest_segment_cm: Option<f64>,
    pub fewest_phases: Option<usize>,
    /// The single change that lowers the worst SD most (asked, as the
    /// shortest segment and the fewest phases, at the wave speed the
    /// protocol serves worst).
    pub best_change: Option<Change>,
    pub efficiency: f64,
    pub summary: String,
}

/// The precision at one wave speed (m/s); None when the model has no
/// direction in η (cannot happen for a pulsatile vessel).
fn at_speed(p: &Protocol, c_m_s: f64, efficiency: f64) -> Option<AtWaveSpeed> {
    let s = p.sampling();
    let table = vessel::table(100.0 * c_m_s, &s);
    let h = robust::harmonics(&table, vessel::window_of(&s)).ok()?;
    let options = crate::engine::AnalysisOptions::default();
    let model = WaveModel {
        omega: h.omega,
        u: options.prior_mean_flow().0 / vessel::VESSEL.mean_area_cm2,
    };
    let eta = 1.0 / (100.0 * c_m_s).powi(2);
    let got = precision::at(&h, model, eta, options.wave_speed_model_error, efficiency)?;
    Some(AtWaveSpeed {
        wave_speed_m_s: c_m_s,
        wave_speed_sd: got.wave_speed_sd,
        pulsatile_flow_sd: got.wave_speed_sd,
        probability_measured: got.probability_measured,
    })
}

/// The worst over the protocol's wave speeds: (SD, flow SD, probability).
fn worst(p: &Protocol) -> Option<(Vec<AtWaveSpeed>, f64, f64, f64)> {
    let all: Vec<AtWaveSpeed> = p
        .wave_speed_m_s
        .speeds()
        .into_iter()
        .map(|c| at_speed(p, c, EFFICIENCY))
        .collect::<Option<_>>()?;
    let sd = all.iter().map(|a| a.wave_speed_sd).fold(0.0, f64::max);
    let flow = all.iter().map(|a| a.pulsatile_flow_sd).fold(0.0, f64::max);
    let prob = all
        .iter()
        .map(|a| a.probability_measured)
        .fold(1.0, f64::min);
    Some((all, sd, flow, prob))
}

/// The worst probability of "measured" for a changed protocol.
fn probability_with(p: &Protocol, change: impl Fn(&mut Protocol)) -> f64 {
    let mut q = p.clone();
    change(&mut q);
    if q.validate().is_err() {
        return 0.0;
    }
    worst(&q).map_or(0.0, |w| w.3)
}

/// Why a plan could not be made.
#[derive(Debug, thiserror::Error)]
pub enum PlanError {
    #[error("{0}")]
    Input(#[from] InputError),
    #[error("the model vessel's table carries no wave-speed information for this protocol")]
    NoInformation,
}

/// Plans the protocol.
pub fn plan(p: &Protocol) -> Result<Plan, PlanError> {
    p.validate()?;
    let s = p.sampling();
    let window = vessel::window_of(&s);
    let resolved = window.highest_resolved((p.phases - 1) / 2);
    let (at_wave_speed, sd, flow_sd, prob) = worst(p).ok_or(PlanError::NoInformation)?;
    // The searches ask at the wave speed the protocol serves worst (the
    // least likely measured): a change that serves it serves the others.
    let mut hardest = p.clone();
    if let Some(a) = at_wave_speed.iter().min_by(|a, b| {
        a.probability_measured
            .total_cmp(&b.probability_measured)
            .then(b.wave_speed_sd.total_cmp(&a.wave_speed_sd))
    }) {
        hardest.wave_speed_m_s = WaveSpeeds::One(a.wave_speed_m_s);
    }
    let shortest = (2..=40)
        .map(f64::from)
        .find(|&l| probability_with(&hardest, |q| q.length_cm = l) >= TARGET_PROBABILITY);
    let fewest =
        (6..=40).find(|&n| probability_with(&hardest, |q| q.phases = n) >= TARGET_PROBABILITY);
    let best_change = best_change(&hardest, sd);
    let by_length = by_length(&hardest);
    let mut plan = Plan {
        protocol: p.clone(),
        vessel: vessel::VESSEL,
        errors: PlannedErrors {
            slice_sd_cm2: vessel::slice_area_sd_cm2(p.noise_hu, p.lumen_hu, p.pixel_mm),
            area_error_sd_cm2: s.error_sd_cm2,
            error_correlation_mm: s.error_correlation_mm,
        },
        resolved_harmonics: resolved,
        floor: vessel::floor_above(p.heart_rate_bpm, resolved),
        at_wave_speed,
        by_length,
        wave_speed_sd: sd,
        pulsatile_flow_sd: flow_sd,
        probability_measured: prob,
        shortest_segment_cm: shortest,
        fewest_phases: fewest,
        best_change,
        efficiency: EFFICIENCY,
        summary: String::new(),
    };
    plan.summary = summary(&plan);
    Ok(plan)
}

/// The protocol (at one wave speed) over the curve's lengths and its own.
fn by_length(p: &Protocol) -> Vec<AtLength> {
    let mut lengths = CURVE_LENGTHS_CM.to_vec();
    if !lengths.iter().any(|l| (l - p.length_cm).abs() < 0.5) {
        lengths.push(p.length_cm);
        lengths.sort_by(f64::total_cmp);
    }
    lengths
        .into_iter()
        .filter_map(|length_cm| {
            let mut q = p.clone();
            q.length_cm = length_cm;
            q.validate().ok()?;
            let (_, sd, _, prob) = worst(&q)?;
            Some(AtLength {
                length_cm,
                wave_speed_sd: sd,
                probability_measured: prob,
            })
        })
        .collect()
}

/// The candidate single changes: (field, new value, words).
fn candidates(p: &Protocol) -> Vec<(&'static str, f64, String)> {
    let mut out = Vec::new();
    let phases = (p.phases * 2).min(40);
    if phases > p.phases {
        out.push((
            "phases",
            phases as f64,
            format!("{phases} phases instead of {}", p.phases),
        ));
    }
    let length = (p.length_cm + 5.0).min(40.0);
    if length > p.length_cm {
        out.push((
            "length_cm",
            length,
            format!("a {length:.0} cm segment instead of {:.0} cm", p.length_cm),
        ));
    }
    let noise = (p.noise_hu * 0.7).round();
    if noise < p.noise_hu {
        out.push((
            "noise_hu",
            noise,
            format!("{noise:.0} HU of noise instead of {:.0} HU", p.noise_hu),
        ));
    }
    let window = (p.temporal_window_s * 0.67 * 1000.0).round() / 1000.0;
    if window >= 0.03 && window < p.temporal_window_s {
        out.push((
            "temporal_window_s",
            window,
            format!(
                "a {:.0} ms temporal window instead of {:.0} ms",
                1e3 * window,
                1e3 * p.temporal_window_s
            ),
        ));
    }
    let slice = (p.slice_spacing_mm.max(p.slice_thickness_mm) / 2.0).max(0.5);
    if slice < p.slice_spacing_mm.max(p.slice_thickness_mm) {
        out.push((
            "slice_mm",
            slice,
            format!("{slice} mm slices instead of {} mm", p.slice_thickness_mm),
        ));
    }
    out
}

fn apply(p: &mut Protocol, field: &str, v: f64) {
    match field {
        "phases" => p.phases = v as usize,
        "length_cm" => p.length_cm = v,
        "noise_hu" => p.noise_hu = v,
        "temporal_window_s" => p.temporal_window_s = v,
        "slice_mm" => (p.slice_thickness_mm, p.slice_spacing_mm) = (v, v),
        _ => {}
    }
}

fn field_value(p: &Protocol, field: &str) -> f64 {
    match field {
        "phases" => p.phases as f64,
        "length_cm" => p.length_cm,
        "noise_hu" => p.noise_hu,
        "temporal_window_s" => p.temporal_window_s,
        _ => p.slice_thickness_mm,
    }
}

fn best_change(p: &Protocol, sd: f64) -> Option<Change> {
    candidates(p)
        .into_iter()
        .filter_map(|(field, to, description)| {
            let mut q = p.clone();
            apply(&mut q, field, to);
            q.validate().ok()?;
            let (_, after, _, prob) = worst(&q)?;
            Some(Change {
                field: field.to_owned(),
                from: field_value(p, field),
                to,
                description,
                wave_speed_sd_before: sd,
                wave_speed_sd_after: after,
                probability_measured_after: prob,
            })
        })
        .filter(|c| c.wave_speed_sd_after < sd)
        .min_by(|a, b| a.wave_speed_sd_after.total_cmp(&b.wave_speed_sd_after))
}

/// The plan in words.
fn summary(plan: &Plan) -> String {
    let p = &plan.protocol;
    let pct = |v: f64| format!("{:.0} %", 100.0 * v);
    let speeds = match p.wave_speed_m_s {
        WaveSpeeds::One(c) => format!("{c} m/s"),
        WaveSpeeds::Range([a, b]) => format!("{a}-{b} m/s"),
    };
    let mut out = format!(
        "{:.0} cm, {} phases, {:.0} ms window, {:.0} HU: the wave speed ({speeds}) is expected to be read to {} (SD; worst over the range) and called measured with probability {}; the phases resolve {} harmonics, and {} of the pulsatile flow lies above them.",
        p.length_cm,
        p.phases,
        1e3 * p.temporal_window_s,
        p.noise_hu,
        pct(plan.wave_speed_sd),
        pct(plan.probability_measured),
        plan.resolved_harmonics,
        pct(plan.floor),
    );
    match (plan.shortest_segment_cm, plan.fewest_phases) {
        (Some(l), Some(n)) => out.push_str(&format!(
            " Measured (probability {}) from a {l:.0} cm segment, or with {n} phases.",
            pct(TARGET_PROBABILITY)
        )),
        (Some(l), None) => out.push_str(&format!(" Measured from a {l:.0} cm segment.")),
        (None, Some(n)) => out.push_str(&format!(" Measured with {n} phases.")),
        (None, None) => {
            out.push_str(" No segment up to 40 cm nor up to 40 phases alone makes it measured.")
        }
    }
    if let Some(c) = &plan.best_change {
        out.push_str(&format!(
            " The single change that helps most: {} (SD {} -> {}).",
            c.description,
            pct(c.wave_speed_sd_before),
            pct(c.wave_speed_sd_after)
        ));
    }
    out
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::engine::robust::covariance::AreaErrors;
    use crate::phantom::tube::{InflowShape, PhantomSpec};
    use rand::SeedableRng;
    use rand_distr::{Distribution, StandardNormal};

    fn protocol(length_cm: f64, phases: usize, window_s: f64, noise_hu: f64) -> Protocol {
        Protocol {
            length_cm,
            phases,
            temporal_window_s: window_s,
            slice_thickness_mm: 1.0,
            slice_spacing_mm: 1.0,
            pixel_mm: 0.7,
            noise_hu,
            heart_rate_bpm: 60.0,
            wave_speed_m_s: WaveSpeeds::One(5.0),
            lumen_hu: 350.0,
        }
    }

    /// The bound the planner scales against the estimator's own spread on
    /// the forward solver's tube (nonlinear, reflecting, the published
    /// inflow; not the planner's linear vessel), windowed as the protocol
    /// says, with area errors drawn from the covariance the planner says
    /// the table will state: over 40 draws the SD of ĉ is within a factor
    /// 1.3 of the bound. Where the harmonics agree (20 phases through
    /// 0.10 s) the share called identified is near the planned
    /// probability; at 10 phases through 0.15 s the steepening the window
    /// hides makes them disagree and the interval is widened for it
    /// (docs/validation.md, "Where the wave model falls short"), so fewer
    /// are identified than planned: printed, not asserted.
    #[test]
    fn the_bound_is_the_estimators_own_spread() {
        for p in [
            protocol(25.0, 20, 0.10, 10.0),
            protocol(25.0, 10, 0.15, 20.0),
        ] {
            let WaveSpeeds::One(c) = p.wave_speed_m_s else {
                unreachable!()
            };
            let planned = at_speed(&p, c, 1.0).unwrap();
            let s = p.sampling();
            let tube = PhantomSpec {
                wave_speed_cm_s: 500.0,
                inflow: InflowShape::Physiological,
                phases: p.phases,
                segment_length_cm: p.length_cm,
                temporal_window_s: p.temporal_window_s,
                ..Default::default()
            }
            .build()
            .unwrap();
            let mut table = tube.table.clone();
            let n = table.positions_cm.len();
            table.error_correlation_mm = Some(s.error_correlation_mm);
            table.area_error_sd_cm2 = Some(vec![s.error_sd_cm2; n]);
            let errors = AreaErrors::of_table(&table);
            let window = vessel::window_of(&s);
            let options = crate::engine::AnalysisOptions::default();
            let mut rng = rand_chacha::ChaCha8Rng::seed_from_u64(5);
            let mut gauss = || -> f64 { StandardNormal.sample(&mut rng) };
            let (draws, mut ratios, mut identified) = (40, Vec::new(), 0);
            let mut e = vec![0.0; n];
            for _ in 0..draws {
                let mut t = table.clone();
                for row in t.areas_cm2.iter_mut() {
                    errors.draw(&mut e, &mut gauss);
                    row.iter_mut()
                        .zip(&e)
                        .for_each(|(a, v)| *a += s.error_sd_cm2 * v);
                }
                let h = robust::harmonics(&t, window).unwrap();
                let mean_area = h.s0.iter().sum::<f64>() / n as f64;
                let model = WaveModel {
                    omega: h.omega,
                    u: options.prior_mean_flow().0 / mean_area,
                };
                let est = robust::speed::estimate(&h, model, mean_area, &options);
                ratios.push(est.c_cm_s.unwrap() / 500.0);
                identified += usize::from(est.identified);
            }
            let mean = ratios.iter().sum::<f64>() / draws as f64;
            let sd = (ratios.iter().map(|r| (r - mean).powi(2)).sum::<f64>() / (draws - 1) as f64)
                .sqrt();
            let share = identified as f64 / draws as f64;
            println!(
                "{} ph {} HU: planned SD {:.4} P {:.2}; drawn SD {sd:.4} (mean {mean:.4}), identified {share:.2}",
                p.phases, p.noise_hu, planned.wave_speed_sd, planned.probability_measured
            );
            let ratio = sd / planned.wave_speed_sd;
            assert!(
                (1.0 / 1.3..=1.3).contains(&ratio),
                "SD {sd} against {}",
                planned.wave_speed_sd
            );
            if p.phases == 20 {
                assert!(
                    (share - planned.probability_measured).abs() <= 0.15,
                    "{share}"
                );
            }
        }
    }

    /// Every field out of range is refused by its name.
    #[test]
    fn values_no_scanner_has_are_refused_by_name() {
        let good = protocol(25.0, 10, 0.15, 20.0);
        assert!(good.validate().is_ok());
        type Change = Box<dyn Fn(&mut Protocol)>;
        let cases: Vec<(&str, Change)> = vec![
            ("length_cm", Box::new(|p| p.length_cm = 0.5)),
            ("length_cm", Box::new(|p| p.length_cm = f64::NAN)),
            ("phases", Box::new(|p| p.phases = 3)),
            ("temporal_window_s", Box::new(|p| p.temporal_window_s = 0.6)),
            (
                "slice_thickness_mm",
                Box::new(|p| p.slice_thickness_mm = 0.0),
            ),
            ("slice_spacing_mm", Box::new(|p| p.slice_spacing_mm = -1.0)),
            ("pixel_mm", Box::new(|p| p.pixel_mm = 9.0)),
            ("noise_hu", Box::new(|p| p.noise_hu = -2.0)),
            ("heart_rate_bpm", Box::new(|p| p.heart_rate_bpm = 400.0)),
            (
                "wave_speed_m_s",
                Box::new(|p| p.wave_speed_m_s = WaveSpeeds::Range([12.0, 4.0])),
            ),
            (
                "wave_speed_m_s",
                Box::new(|p| p.wave_speed_m_s = WaveSpeeds::One(0.1)),
            ),
            ("lumen_hu", Box::new(|p| p.lumen_hu = 50.0)),
        ];
        for (field, change) in cases {
            let mut p = good.clone();
            change(&mut p);
            let e = p.validate().unwrap_err();
            assert_eq!(e.field, field, "{e:?}");
        }
    }

    /// What the images err by: linear in the noise, and overlapping slices
    /// carry less independent noise per position than contiguous ones.
    #[test]
    fn the_area_errors_follow_the_noise_and_the_slices() {
        let a = vessel::slice_area_sd_cm2(10.0, 350.0, 0.7);
        let b = vessel::slice_area_sd_cm2(20.0, 350.0, 0.7);
        assert!((b / a - 2.0).abs() < 1e-12);
        let (sd1, corr1) = vessel::table_errors(a, 1.0, 1.0);
        let (sd2, corr2) = vessel::table_errors(a, 2.0, 2.0);
        let (sd_overlap, _) = vessel::table_errors(a, 2.0, 1.0);
        assert!((sd1 - sd2).abs() < 1e-15 && (corr2 / corr1 - 2.0).abs() < 1e-12);
        assert!(sd_overlap > 1.4 * sd1);
        // The anatomical phantom's 20 HU, 1 mm table states 0.0040 cm²
        // (docs/validation.md): the model is calibrated to it.
        assert!((sd1 * 2.0 / 0.0040 - 1.0).abs() < 0.05, "{}", sd1 * 2.0);
    }

    /// P(measured) is 1 for exact data, 0 for none, and one half where
    /// η̂'s mean sits exactly at the width the verdict allows.
    #[test]
    fn the_probability_of_measured_follows_the_rule() {
        let eta = 4e-6;
        assert!((precision::probability_measured(eta, 0.0, 0.03) - 1.0).abs() < 1e-12);
        assert!(precision::probability_measured(eta, 10.0 * eta, 0.03) < 0.01);
        let r2 = robust::speed::IDENTIFIED_MAX_RATIO.powi(2);
        let t = (r2 - 1.0) / (r2 + 1.0);
        let m = 0.03;
        let room = (t * t - (2.0 * m * robust::speed::Z90).powi(2)).sqrt();
        let sd = eta * room / robust::speed::Z99;
        assert!((precision::probability_measured(eta, sd, m) - 0.5).abs() < 1e-9);
    }
}
