//! Phantom area tables from the forward solver: known alpha and Q(t).

use std::collections::HashMap;
use std::sync::{Mutex, OnceLock};

use ctaflow::engine::AreaTable;
use ctaflow::phantom::forward::ForwardSolution;
use ctaflow::phantom::tube::{InflowShape, Phantom, PhantomSpec};

pub const MEAN_FLOW: f64 = 80.0;

pub fn spec(c_cm_s: f64, phases: usize) -> PhantomSpec {
    PhantomSpec {
        wave_speed_cm_s: c_cm_s,
        phases,
        mean_flow_cm3_s: MEAN_FLOW,
        ..Default::default()
    }
}

/// The phantom for a wave speed and phase count, built once per test binary.
pub fn phantom(c_cm_s: f64, phases: usize) -> &'static Phantom {
    phantom_with(c_cm_s, phases, InflowShape::Harmonic)
}

/// The noise-free phantom for a wave speed, phase count and inflow shape,
/// built once per test binary (the lock is held while building, so tests
/// running in parallel wait for one build instead of repeating it).
pub fn phantom_with(c_cm_s: f64, phases: usize, inflow: InflowShape) -> &'static Phantom {
    type Key = (u64, usize, InflowShape);
    static CACHE: OnceLock<Mutex<HashMap<Key, &'static OnceLock<Phantom>>>> = OnceLock::new();
    let cache = CACHE.get_or_init(Default::default);
    let key = (c_cm_s.to_bits(), phases, inflow);
    let cell: &'static OnceLock<Phantom> = cache
        .lock()
        .unwrap()
        .entry(key)
        .or_insert_with(|| Box::leak(Box::new(OnceLock::new())));
    cell.get_or_init(|| {
        PhantomSpec {
            inflow,
            ..spec(c_cm_s, phases)
        }
        .build()
        .expect("phantom")
    })
}

/// 10 cm at 1 mm, `phases` equally spaced phases.
pub fn table(c_cm_s: f64, phases: usize) -> AreaTable {
    phantom(c_cm_s, phases).table.clone()
}

pub fn solution(c_cm_s: f64) -> &'static ForwardSolution {
    &phantom(c_cm_s, 20).solution
}

pub fn alpha(c_cm_s: f64) -> f64 {
    phantom(c_cm_s, 20).truth.alpha
}

/// Relative L2 distance of `q` from `truth` over the samples.
pub fn rel_l2(q: &[f64], truth: &[f64]) -> f64 {
    let e: f64 = q.iter().zip(truth).map(|(a, b)| (a - b).powi(2)).sum();
    let n: f64 = truth.iter().map(|b| b * b).sum();
    (e / n).sqrt()
}

/// An analysis request that runs for seconds (2.7 s on an idle core of
/// the development machine): both methods, the densest alpha scan, the
/// longest curves and the most bootstrap draws on a 100-phase, 40 cm
/// table, within the server's budget. The former 64-phase job ran 1.2 s
/// there, too close to a 1 s time limit and to the dashboard's 2 s refresh.
pub fn slow_job() -> serde_json::Value {
    let t = PhantomSpec {
        phases: 100,
        segment_length_cm: 40.0,
        ..Default::default()
    }
    .build()
    .expect("phantom")
    .table;
    serde_json::json!({"areas": t, "options": {
        "method": "both",
        "harmonics": 3,
        "bootstrap_draws": 1000,
        "curve_points": 2001,
        "scan_points_per_decade": 100,
        "alpha_search_min": 1e2,
        "alpha_search_max": 1e14
    }})
}
