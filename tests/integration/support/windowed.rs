//! Ground truth as a scanner sees it, shared by windowed.rs, information.rs,
//! the anatomy tests and the surveys: the long tube phantom, its table
//! averaged over a temporal window, the harmonics a setting resolves, the
//! settings (`Case`) with their cached outcomes and statistics.

use crate::support::robust::noisy;
use crate::support::robust::{DRAWS, HARMONIC, PHYSIOLOGICAL};
use crate::support::robust::{Outcome, judge};
use ctaflow::engine::robust::speed::{IDENTIFIED_MAX_RATIO, Z90, Z99};
use ctaflow::engine::verdict::ReasonCode;
use ctaflow::engine::window::{self, WindowShape};
use ctaflow::engine::{AnalysisOptions, AreaTable, Method, reconstruct};
use ctaflow::phantom::tube::{InflowShape, Phantom, PhantomSpec};
use std::collections::HashMap;
use std::f64::consts::TAU;
use std::sync::{Arc, Mutex, OnceLock};

/// One ground-truth setting.
#[derive(Debug, Clone, Copy)]
pub struct Case {
    pub c: f64,
    pub inflow: InflowShape,
    pub phases: usize,
    pub sigma: f64,
    pub width_s: f64,
    pub shape: WindowShape,
    pub length_cm: f64,
}

impl Case {
    pub fn key(&self) -> Key {
        (
            self.c.to_bits(),
            self.inflow,
            self.phases,
            self.sigma.to_bits(),
            self.width_s.to_bits(),
            self.shape,
            self.length_cm.to_bits(),
        )
    }

    /// The setting in words, as the surveys print it.
    pub fn describe(&self) -> String {
        format!(
            "{} cm, {} phases, σ {} cm², window {} s {:?}, c {} cm/s, {:?}",
            self.length_cm, self.phases, self.sigma, self.width_s, self.shape, self.c, self.inflow
        )
    }

    pub fn phantom(&self) -> &'static Phantom {
        long_phantom(self.c, self.inflow, self.length_cm)
    }

    pub fn floor(&self) -> f64 {
        let p = self.phantom();
        truncation_floor(
            p,
            resolved(self.phases, self.width_s, p.solution.period_s(), self.shape),
        )
    }

    pub fn options(&self) -> AnalysisOptions {
        AnalysisOptions {
            method: Method::Robust,
            temporal_window_s: Some(self.width_s),
            ..Default::default()
        }
    }
}

/// Every setting of the tests above.
pub fn all_cases() -> Vec<Case> {
    let mut cases = long_cases(10, 0.003);
    cases.extend(long_cases(20, 0.005));
    cases.extend(long_cases(20, 0.01));
    cases.extend(short_cases());
    cases
}

/// Whether an efficient estimator whose c has standard deviation `c_sd`
/// (relative) calls it identified: its 99 % interval, with the model error
/// `m` added as the estimator adds it, at most `IDENTIFIED_MAX_RATIO` wide.
pub fn identifiable(c_sd: f64, m: f64) -> bool {
    // Half-width of the 99 % interval in η over η.
    let h = (Z99 * 2.0 * c_sd).hypot(Z90 * 2.0 * m);
    h < 1.0 && ((1.0 + h) / (1.0 - h)).sqrt() <= IDENTIFIED_MAX_RATIO
}

/// The true inlet flow at 512 equally spaced times of the cycle.
pub fn inlet_flow_samples(p: &Phantom) -> Vec<f64> {
    let n = 512;
    let period = p.solution.period_s();
    (0..n)
        .map(|i| p.solution.inlet_flow(i as f64 * period / n as f64))
        .collect()
}

/// The noise-free tube of wave speed `c` (cm/s), inflow and segment length
/// (1 mm slices), solved once per test binary.
pub fn long_phantom(c: f64, inflow: InflowShape, length_cm: f64) -> &'static Phantom {
    type Key = (u64, InflowShape, u64);
    static CACHE: OnceLock<Mutex<HashMap<Key, &'static OnceLock<Phantom>>>> = OnceLock::new();
    let cell: &'static OnceLock<Phantom> = CACHE
        .get_or_init(Default::default)
        .lock()
        .unwrap()
        .entry((c.to_bits(), inflow, length_cm.to_bits()))
        .or_insert_with(|| Box::leak(Box::new(OnceLock::new())));
    cell.get_or_init(|| {
        PhantomSpec {
            wave_speed_cm_s: c,
            inflow,
            segment_length_cm: length_cm,
            mean_flow_cm3_s: 80.0,
            ..Default::default()
        }
        .build()
        .expect("phantom")
    })
}

/// The highest harmonic that `phases` phases resolve and that a window of
/// `width_s` and `shape` leaves at >= 0.3 of its amplitude.
pub fn resolved(phases: usize, width_s: f64, period_s: f64, shape: WindowShape) -> usize {
    (1..=(phases - 1) / 2)
        .take_while(|&m| window::transfer(m as f64 * width_s / period_s, shape.taper()) >= 0.3)
        .last()
        .unwrap_or(0)
}

/// `phases` equally spaced phases, each the tube averaged over a window of
/// `width_s` (full width at half maximum) and `shape`.
pub fn windowed_table(p: &Phantom, phases: usize, width_s: f64, shape: WindowShape) -> AreaTable {
    let period = p.solution.period_s();
    let nodes: Vec<(f64, f64)> = window::quadrature(shape, 24)
        .into_iter()
        .map(|(s, w)| (s * width_s / period, w))
        .collect();
    let phase_list: Vec<f64> = (0..phases).map(|i| i as f64 / phases as f64).collect();
    let areas_cm2 = p
        .solution
        .sample_areas_through(&phase_list, &p.table.positions_cm, &nodes)
        .expect("sampling");
    AreaTable {
        heart_rate_bpm: p.table.heart_rate_bpm,
        phases: phase_list,
        positions_cm: p.table.positions_cm.clone(),
        areas_cm2,
        temporal_window_s: None,
        error_correlation_mm: None,
        area_error_sd_cm2: None,
    }
}

pub type Key = (u64, InflowShape, usize, u64, u64, WindowShape, u64);

/// F: the relative L2 of the true pulsatile inlet flow above harmonic `h`
/// (from a 512-sample DFT of the prescribed inflow).
pub fn truncation_floor(p: &Phantom, h: usize) -> f64 {
    let q = inlet_flow_samples(p);
    let n = q.len();
    let power = |m: usize| {
        let (mut a, mut b) = (0.0, 0.0);
        for (i, v) in q.iter().enumerate() {
            let th = TAU * (m * i) as f64 / n as f64;
            a += v * th.cos();
            b += v * th.sin();
        }
        (a * a + b * b) / (n * n) as f64
    };
    let all: f64 = (1..n / 2).map(power).sum();
    let above: f64 = (h + 1..n / 2).map(power).sum();
    (above / all).sqrt()
}

/// The 25 cm settings at one phase count and noise: windows 0.10 and 0.15 s
/// at 60 bpm, both shapes, both inflows, c = 5 and 8 m/s.
pub fn long_cases(phases: usize, sigma: f64) -> Vec<Case> {
    let mut out = Vec::new();
    for width_s in [0.10, 0.15] {
        for shape in SHAPES {
            for inflow in [HARMONIC, PHYSIOLOGICAL] {
                for c in [500.0, 800.0] {
                    out.push(Case {
                        c,
                        inflow,
                        phases,
                        sigma,
                        width_s,
                        shape,
                        length_cm: 25.0,
                    });
                }
            }
        }
    }
    out
}

pub fn short_cases() -> Vec<Case> {
    let mut out = Vec::new();
    for shape in SHAPES {
        for inflow in [HARMONIC, PHYSIOLOGICAL] {
            for c in [500.0, 800.0] {
                out.push(Case {
                    c,
                    inflow,
                    phases: 10,
                    sigma: 0.003,
                    width_s: 0.15,
                    shape,
                    length_cm: 10.0,
                });
            }
        }
    }
    out
}

/// `table` plus noise of SD `sigma` correlated along the segment: white
/// noise averaged over `width` neighbouring positions, rescaled.
pub fn correlated(table: &AreaTable, sigma: f64, width: usize, seed: u64) -> AreaTable {
    let white = noisy(table, 1.0, seed);
    let mut t = table.clone();
    let scale = sigma / (width as f64).sqrt().recip() / width as f64;
    for (row, (w, truth)) in t
        .areas_cm2
        .iter_mut()
        .zip(white.areas_cm2.iter().zip(&table.areas_cm2))
    {
        let e: Vec<f64> = w.iter().zip(truth).map(|(a, b)| a - b).collect();
        for (j, v) in row.iter_mut().enumerate() {
            let lo = j.saturating_sub(width / 2);
            let hi = (lo + width).min(e.len());
            let lo = hi.saturating_sub(width);
            *v += scale * e[lo..hi].iter().sum::<f64>();
        }
    }
    t
}

pub const SHAPES: [WindowShape; 2] = [WindowShape::Box, WindowShape::Hann];

/// `DRAWS` noisy analyses of a case (seeds 2000, 2001, ...), once per binary.
pub fn outcomes(case: Case) -> Arc<Vec<Outcome>> {
    type Cell = Arc<OnceLock<Arc<Vec<Outcome>>>>;
    static CACHE: OnceLock<Mutex<HashMap<Key, Cell>>> = OnceLock::new();
    let cell = CACHE
        .get_or_init(Default::default)
        .lock()
        .unwrap()
        .entry(case.key())
        .or_default()
        .clone();
    cell.get_or_init(|| {
        let p = case.phantom();
        let table = windowed_table(p, case.phases, case.width_s, case.shape);
        let options = case.options();
        Arc::new(
            (0..DRAWS)
                .map(|s| {
                    let r = reconstruct(&noisy(&table, case.sigma, 2000 + s), &options).unwrap();
                    let mut o = judge(r.robust.as_ref().unwrap(), p);
                    let v = r.verdict.as_ref().expect("a verdict");
                    o.verdict = Some(v.verdict);
                    o.too_short = v
                        .reasons
                        .iter()
                        .any(|x| x.code == ReasonCode::SegmentTooShort);
                    o
                })
                .collect(),
        )
    })
    .clone()
}
