//! Phantom area tables from the forward solver: known alpha and Q(t).

use std::collections::HashMap;
use std::sync::{Mutex, OnceLock};

use ctaflow::engine::AreaTable;
use ctaflow::engine::forward::{ForwardSolution, ForwardSpec, Inflow, solve};

pub const AREA_CM2: f64 = 4.0;
pub const MEAN_FLOW: f64 = 80.0;

pub fn spec(c_cm_s: f64) -> ForwardSpec {
    ForwardSpec {
        alpha: ForwardSpec::wave_speed_alpha(c_cm_s, AREA_CM2),
        heart_rate_bpm: 60.0,
        inlet_mean_area_cm2: AREA_CM2,
        tube_length_cm: 15.0,
        reflection: 0.5,
        inflow: Inflow::Harmonic {
            mean_cm3_s: MEAN_FLOW,
            cos_sin: vec![(60.0, 20.0), (15.0, -25.0), (-8.0, 5.0)],
        },
        time_nodes: 64,
        dx_cm: 0.025,
    }
}

/// The forward solution for a wave speed, solved once per test binary.
pub fn solution(c_cm_s: f64) -> &'static ForwardSolution {
    static CACHE: OnceLock<Mutex<HashMap<u64, &'static ForwardSolution>>> = OnceLock::new();
    let cache = CACHE.get_or_init(Default::default);
    let key = c_cm_s.to_bits();
    if let Some(s) = cache.lock().unwrap().get(&key) {
        return s;
    }
    let s: &'static ForwardSolution = Box::leak(Box::new(solve(&spec(c_cm_s)).expect("forward solve")));
    cache.lock().unwrap().insert(key, s);
    s
}

/// The phantom sampled at `phases` equally spaced phases and every 1 mm over 10 cm.
pub fn table(c_cm_s: f64, phases: usize) -> AreaTable {
    let sol = solution(c_cm_s);
    let phases: Vec<f64> = (0..phases).map(|i| i as f64 / phases as f64).collect();
    let positions_cm: Vec<f64> = (0..=100).map(|j| j as f64 * 0.1).collect();
    let areas_cm2 = sol.sample_areas(&phases, &positions_cm).expect("sampling");
    AreaTable {
        heart_rate_bpm: 60.0,
        phases,
        positions_cm,
        areas_cm2,
    }
}

/// Relative L2 distance of `q` from `truth` over the samples.
pub fn rel_l2(q: &[f64], truth: &[f64]) -> f64 {
    let e: f64 = q.iter().zip(truth).map(|(a, b)| (a - b).powi(2)).sum();
    let n: f64 = truth.iter().map(|b| b * b).sum();
    (e / n).sqrt()
}
