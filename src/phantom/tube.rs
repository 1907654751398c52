//! Phantom area tables with a known answer: the forward solver's periodic
//! state of a reflecting tube, sampled like a CT (phases, slice spacing),
//! optionally with white area noise. For tests, and for users who want to
//! try the method on a case whose alpha and Q(t) are known.

use rand::SeedableRng;
use rand_distr::{Distribution, Normal};
use serde::{Deserialize, Serialize};

use super::forward::{ForwardSolution, ForwardSpec, Inflow, solve};
use crate::engine::error::InputError;
use crate::engine::table::AreaTable;
use crate::engine::window::{self, WindowShape};

/// A published physiological inflow (upper thoracic aorta, Boileau et al.
/// 2015 benchmark, as distributed with openBF, Apache-2.0): time (s) and
/// flow (m³/s) over one cycle of 0.955 s, mean 103 ml/s.

#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum InflowShape {
    /// Mean plus three harmonics, a smooth textbook pulse.
    Harmonic,
    /// The published waveform, scaled to the requested mean flow and heart rate.
    Physiological,
}

#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(default, deny_unknown_fields)]
pub struct PhantomSpec {
    pub wave_speed_cm_s: f64,
    pub reflection: f64,
    pub heart_rate_bpm: f64,
    pub mean_area_cm2: f64,
    pub mean_flow_cm3_s: f64,
    pub inflow: InflowShape,
    pub phases: usize,
    pub spacing_cm: f64,
    pub segment_length_cm: f64,
    /// Standard deviation of white noise added to every area sample, cm².
    pub noise_cm2: f64,
    pub seed: u64,
    /// The scanner's temporal window each phase is seen through, seconds
    /// (full width at half maximum; 0: instantaneous samples).
    pub temporal_window_s: f64,
    pub window_shape: WindowShape,
}

impl Default for PhantomSpec {
    fn default() -> Self {
        Self {
            wave_speed_cm_s: 500.0,
            reflection: 0.5,
            heart_rate_bpm: 60.0,
            mean_area_cm2: 4.0,
            mean_flow_cm3_s: 80.0,
            inflow: InflowShape::Harmonic,
            phases: 20,
            spacing_cm: 0.1,
            segment_length_cm: 10.0,
            noise_cm2: 0.0,
            seed: 1,
            temporal_window_s: 0.0,
            window_shape: WindowShape::Box,
        }
    }
}

/// What the phantom's analysis should find.
#[derive(Debug, Clone, Serialize)]
pub struct PhantomTruth {
    pub alpha: f64,
    pub wave_speed_cm_s: f64,
    pub mean_flow_cm3_s: f64,
    pub t_s: Vec<f64>,
    pub inlet_flow_cm3_s: Vec<f64>,
}

/// The phantom: its table, the truth, and the solution for further sampling.
pub struct Phantom {
    pub table: AreaTable,
    pub truth: PhantomTruth,
    pub solution: ForwardSolution,
}

fn check(ok: bool, field: &str, message: String) -> Result<(), InputError> {
    if ok {
        Ok(())
    } else {
        Err(InputError::new(field, message))
    }
}

impl PhantomSpec {
    fn validate(&self) -> Result<(), InputError> {
        let pos = |v: f64| v.is_finite() && v > 0.0;
        check(
            pos(self.wave_speed_cm_s),
            "wave_speed_cm_s",
            format!("must be positive, got {}", self.wave_speed_cm_s),
        )?;
        check(
            (0.0..1.0).contains(&self.reflection),
            "reflection",
            format!("must lie in [0, 1), got {}", self.reflection),
        )?;
        check(
            (20.0..=250.0).contains(&self.heart_rate_bpm),
            "heart_rate_bpm",
            format!("must be 20-250 bpm, got {}", self.heart_rate_bpm),
        )?;
        check(
            pos(self.mean_area_cm2),
            "mean_area_cm2",
            format!("must be positive, got {}", self.mean_area_cm2),
        )?;
        check(
            self.mean_flow_cm3_s.is_finite(),
            "mean_flow_cm3_s",
            format!("must be finite, got {}", self.mean_flow_cm3_s),
        )?;
        check(
            (3..=1000).contains(&self.phases),
            "phases",
            format!("must be 3-1000, got {}", self.phases),
        )?;
        check(
            pos(self.spacing_cm),
            "spacing_cm",
            format!("must be positive, got {}", self.spacing_cm),
        )?;
        check(
            pos(self.segment_length_cm) && self.segment_length_cm / self.spacing_cm <= 10_000.0,
            "segment_length_cm",
            format!(
                "must be positive and at most 10000 slices long, got {} cm at {} cm spacing",
                self.segment_length_cm, self.spacing_cm
            ),
        )?;
        check(
            self.noise_cm2.is_finite() && self.noise_cm2 >= 0.0,
            "noise_cm2",
            format!("must be non-negative, got {}", self.noise_cm2),
        )?;
        window::check_width(
            "temporal_window_s",
            self.temporal_window_s,
            60.0 / self.heart_rate_bpm,
        )
    }

    /// Quadrature of the window over one phase, offsets in cycles.
    fn window_nodes(&self) -> Vec<(f64, f64)> {
        if self.temporal_window_s <= 0.0 {
            return vec![(0.0, 1.0)];
        }
        let fraction = self.temporal_window_s * self.heart_rate_bpm / 60.0;
        window::quadrature(self.window_shape, 24)
            .into_iter()
            .map(|(s, w)| (s * fraction, w))
            .collect()
    }

    fn inflow(&self) -> Inflow {
        let m = self.mean_flow_cm3_s;
        match self.inflow {
            // 0.75, 0.3, 0.1 of the mean: a forward pulse with a brief backflow-free diastole.
            InflowShape::Harmonic => Inflow::Harmonic {
                mean_cm3_s: m,
                cos_sin: vec![
                    (0.75 * m, 0.25 * m),
                    (0.1875 * m, -0.3125 * m),
                    (-0.1 * m, 0.0625 * m),
                ],
            },
            InflowShape::Physiological => {
                let (t_s, flow_cm3_s) =
                    crate::reference::physiological_inflow(self.heart_rate_bpm, m);
                Inflow::Samples { t_s, flow_cm3_s }
            }
        }
    }

    /// Solves the tube and samples it. The tube runs 50 % beyond the segment
    /// to its reflecting outlet.
    pub fn build(&self) -> Result<Phantom, InputError> {
        self.validate()?;
        let spec = ForwardSpec {
            alpha: ForwardSpec::wave_speed_alpha(self.wave_speed_cm_s, self.mean_area_cm2),
            heart_rate_bpm: self.heart_rate_bpm,
            inlet_mean_area_cm2: self.mean_area_cm2,
            tube_length_cm: 1.5 * self.segment_length_cm,
            reflection: self.reflection,
            inflow: self.inflow(),
            time_nodes: 64,
            dx_cm: 0.025_f64.min(self.spacing_cm / 2.0),
        };
        let solution = solve(&spec).map_err(|e| InputError::new("phantom", e.to_string()))?;
        let phases: Vec<f64> = (0..self.phases)
            .map(|i| i as f64 / self.phases as f64)
            .collect();
        let n = (self.segment_length_cm / self.spacing_cm).round() as usize;
        let positions_cm: Vec<f64> = (0..=n).map(|j| j as f64 * self.spacing_cm).collect();
        let mut areas_cm2 = solution
            .sample_areas_through(&phases, &positions_cm, &self.window_nodes())
            .map_err(|e| InputError::new("phantom", e.to_string()))?;
        if self.noise_cm2 > 0.0 {
            let mut rng = rand_chacha::ChaCha8Rng::seed_from_u64(self.seed);
            let normal = Normal::new(0.0, self.noise_cm2)
                .map_err(|e| InputError::new("noise_cm2", e.to_string()))?;
            for s in areas_cm2.iter_mut().flatten() {
                *s += normal.sample(&mut rng);
            }
        }
        let period = 60.0 / self.heart_rate_bpm;
        let t_s: Vec<f64> = (0..=100).map(|k| k as f64 * period / 100.0).collect();
        let inlet: Vec<f64> = t_s.iter().map(|&t| solution.inlet_flow(t)).collect();
        let truth = PhantomTruth {
            alpha: spec.alpha,
            wave_speed_cm_s: self.wave_speed_cm_s,
            mean_flow_cm3_s: inlet[..100].iter().sum::<f64>() / 100.0,
            t_s,
            inlet_flow_cm3_s: inlet,
        };
        let table = AreaTable {
            heart_rate_bpm: self.heart_rate_bpm,
            phases,
            positions_cm,
            areas_cm2,
            temporal_window_s: Some(self.temporal_window_s),
            error_correlation_mm: None,
            area_error_sd_cm2: None,
        };
        table.validate()?;
        Ok(Phantom {
            table,
            truth,
            solution,
        })
    }
}
