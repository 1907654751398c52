//! The robust estimator's ground truth on the tube phantom, shared by
//! robust.rs, windowed.rs, the anatomy tests and the surveys: seeded noise
//! on a cached clean table, medians and relative errors, an estimate judged
//! against the phantom's truth (`judge`), and the cached outcomes of a
//! setting's draws.

use crate::support::phantom::phantom_with;
use ctaflow::engine::result::Robust;
use ctaflow::engine::verdict::VerdictKind;
use ctaflow::engine::{AnalysisOptions, AreaTable, Method, reconstruct};
use ctaflow::phantom::tube::{InflowShape, Phantom};
use rand::SeedableRng;
use rand_chacha::ChaCha8Rng;
use rand_distr::{Distribution, Normal};
use std::collections::HashMap;
use std::sync::{Arc, Mutex, OnceLock};

/// One analysis against the truth (flow figures NaN, band not held, where
/// the curves are withheld).
#[derive(Debug, Clone, Copy)]
pub struct Outcome {
    pub c_error: f64,
    /// Relative L2 error of Q - mean Q at the inlet, and the worst of the local flows.
    pub flow_error: f64,
    pub local_error: f64,
    pub c_covered: bool,
    pub band_covered: bool,
    pub identified: bool,
    /// Mean half-width of the band over the RMS of the true pulsatile flow.
    pub band_width: f64,
    pub birge: f64,
    /// The result's verdict and whether it calls the segment too short
    /// (set where the whole result is at hand).
    pub verdict: Option<VerdictKind>,
    pub too_short: bool,
}

pub fn judge(rb: &Robust, p: &Phantom) -> Outcome {
    let c_true = p.truth.wave_speed_cm_s;
    let c = rb.wave_speed_cm_s.expect("a wave speed");
    let [lo, hi] = rb.wave_speed_ci90_cm_s;
    let c_covered = lo.is_none_or(|lo| lo <= c_true) && hi.is_none_or(|hi| c_true <= hi);
    let Some(curves) = rb.curves.as_ref() else {
        assert!(rb.curves_withheld.is_some(), "no curves and no reason");
        return Outcome {
            c_error: (c / c_true - 1.0).abs(),
            flow_error: f64::NAN,
            local_error: f64::NAN,
            c_covered,
            band_covered: false,
            identified: rb.identified,
            band_width: f64::NAN,
            birge: rb.diagnostics.birge_ratio,
            verdict: None,
            too_short: false,
        };
    };
    let n = curves.t_s.len() - 1;
    let truth: Vec<f64> = curves
        .t_s
        .iter()
        .map(|&t| p.solution.inlet_flow(t))
        .collect();
    let qt = pulsatile(&truth);
    let mean = curves.inlet_flow_cm3_s[..n].iter().sum::<f64>() / n as f64;
    let (q05, q95) = (
        curves.inlet_flow_q05_cm3_s.as_ref().expect("band"),
        curves.inlet_flow_q95_cm3_s.as_ref().expect("band"),
    );
    let local_error = curves
        .local_flows
        .iter()
        .map(|lf| {
            let truth: Vec<f64> = curves
                .t_s
                .iter()
                .map(|&t| p.solution.flow(t, lf.position_cm))
                .collect();
            rel_l2(&pulsatile(&lf.flow_cm3_s), &pulsatile(&truth))
        })
        .fold(0.0, f64::max);
    Outcome {
        c_error: (c / c_true - 1.0).abs(),
        flow_error: rel_l2(&pulsatile(&curves.inlet_flow_cm3_s), &qt),
        local_error,
        c_covered,
        band_covered: held(&qt, mean, q05, q95),
        identified: rb.identified,
        birge: rb.diagnostics.birge_ratio,
        band_width: (0..n).map(|k| 0.5 * (q95[k] - q05[k])).sum::<f64>()
            / n as f64
            / (qt.iter().map(|v| v * v).sum::<f64>() / n as f64).sqrt(),
        verdict: None,
        too_short: false,
    }
}

/// The median, a NaN (no curve) counting as worse than any number.
pub fn median(v: Vec<f64>) -> f64 {
    let mut v: Vec<f64> = v
        .into_iter()
        .map(|x| if x.is_nan() { f64::INFINITY } else { x })
        .collect();
    v.sort_by(f64::total_cmp);
    let n = v.len();
    if n % 2 == 1 {
        v[n / 2]
    } else {
        0.5 * (v[n / 2 - 1] + v[n / 2])
    }
}

pub fn noisy(table: &AreaTable, sigma: f64, seed: u64) -> AreaTable {
    let mut t = table.clone();
    if sigma > 0.0 {
        let mut rng = ChaCha8Rng::seed_from_u64(seed);
        let normal = Normal::new(0.0, sigma).expect("sigma");
        t.areas_cm2
            .iter_mut()
            .flatten()
            .for_each(|s| *s += normal.sample(&mut rng));
    }
    t
}

/// The curve minus its mean over one cycle (the last sample repeats t = 0).
pub fn pulsatile(q: &[f64]) -> Vec<f64> {
    let n = q.len() - 1;
    let mean = q[..n].iter().sum::<f64>() / n as f64;
    q[..n].iter().map(|v| v - mean).collect()
}

pub fn rel_l2(q: &[f64], truth: &[f64]) -> f64 {
    let e: f64 = q.iter().zip(truth).map(|(a, b)| (a - b).powi(2)).sum();
    let n: f64 = truth.iter().map(|b| b * b).sum();
    (e / n).sqrt()
}

/// Whether `truth` (pulsatile) stays inside the band (recentred on the
/// estimate's mean: the band is of the pulsatile part) at all but 10 % of
/// the samples.
pub fn held(truth: &[f64], mean: f64, q05: &[f64], q95: &[f64]) -> bool {
    let outside = (0..truth.len())
        .filter(|&k| truth[k] + mean < q05[k] || truth[k] + mean > q95[k])
        .count();
    outside as f64 <= 0.1 * truth.len() as f64
}

/// `DRAWS` noisy analyses of a setting (seeds 1000, 1001, ...), computed
/// once per test binary.
pub fn outcomes(c: f64, inflow: InflowShape, phases: usize, sigma: f64) -> Arc<Vec<Outcome>> {
    type Cell = Arc<OnceLock<Arc<Vec<Outcome>>>>;
    static CACHE: OnceLock<Mutex<HashMap<Setting, Cell>>> = OnceLock::new();
    let cell = CACHE
        .get_or_init(Default::default)
        .lock()
        .unwrap()
        .entry(setting(c, inflow, phases, sigma))
        .or_default()
        .clone();
    cell.get_or_init(|| {
        let (table, p) = clean(c, inflow, phases);
        let options = robust_only();
        Arc::new(
            (0..DRAWS)
                .map(|s| {
                    let r = reconstruct(&noisy(&table, sigma, 1000 + s), &options).unwrap();
                    judge(r.robust.as_ref().unwrap(), p)
                })
                .collect(),
        )
    })
    .clone()
}

pub fn summarize(label: &str, outs: &[Outcome]) -> Summary {
    let s = Summary {
        c_error: median(outs.iter().map(|o| o.c_error).collect()),
        flow_error: median(outs.iter().map(|o| o.flow_error).collect()),
    };
    let n = outs.len() as f64;
    let share = |f: &dyn Fn(&Outcome) -> bool| outs.iter().filter(|o| f(o)).count() as f64 / n;
    println!(
        "{label}: median |c error| {:.1} %, median flow error {:.1} %, band half-width {:.0} % of the flow's RMS, c covered {:.0} %, band holds {:.0} %, identified {:.0} %",
        100.0 * s.c_error,
        100.0 * s.flow_error,
        100.0 * median(outs.iter().map(|o| o.band_width).collect()),
        100.0 * share(&|o| o.c_covered),
        100.0 * share(&|o| o.band_covered),
        100.0 * share(&|o| o.identified),
    );
    s
}

pub fn robust_only() -> AnalysisOptions {
    AnalysisOptions {
        method: Method::Robust,
        ..Default::default()
    }
}

pub fn setting(c: f64, inflow: InflowShape, phases: usize, sigma: f64) -> Setting {
    (c.to_bits(), inflow, phases, sigma.to_bits())
}

/// The forward solution for (c, inflow), sampled at `phases` phases.
pub fn clean(c: f64, inflow: InflowShape, phases: usize) -> (AreaTable, &'static Phantom) {
    let p = phantom_with(c, 20, inflow);
    let mut table = p.table.clone();
    if phases != 20 {
        table.phases = (0..phases).map(|i| i as f64 / phases as f64).collect();
        table.areas_cm2 = p
            .solution
            .sample_areas(&table.phases, &table.positions_cm)
            .expect("sampling");
    }
    (table, p)
}

/// The tube's 64-phase solution with harmonic k scaled by `gain(k)`,
/// resampled at `phases` instantaneous phases.
pub fn filtered(
    c: f64,
    inflow: InflowShape,
    phases: usize,
    gain: impl Fn(usize) -> f64,
) -> (AreaTable, &'static Phantom) {
    let (fine, p) = clean(c, inflow, 64);
    let mut table = fine.clone();
    table.phases = (0..phases).map(|i| i as f64 / phases as f64).collect();
    table.areas_cm2 = synthesize(&spectrum(&fine), &table.phases, gain);
    (table, p)
}

pub const HARMONIC: InflowShape = InflowShape::Harmonic;

pub const PHYSIOLOGICAL: InflowShape = InflowShape::Physiological;

pub const DRAWS: u64 = 20;

pub struct Summary {
    pub c_error: f64,
    pub flow_error: f64,
}

/// The areas at `phases` of a spectrum with harmonic k scaled by `gain(k)`.
pub fn synthesize(
    coefs: &[Vec<(f64, f64)>],
    phases: &[f64],
    gain: impl Fn(usize) -> f64,
) -> Vec<Vec<f64>> {
    let tau = std::f64::consts::TAU;
    let positions = coefs.first().map_or(0, Vec::len);
    phases
        .iter()
        .map(|&t| {
            (0..positions)
                .map(|j| {
                    coefs
                        .iter()
                        .enumerate()
                        .map(|(k, ab)| {
                            let th = tau * k as f64 * t;
                            gain(k) * (ab[j].0 * th.cos() + ab[j].1 * th.sin())
                        })
                        .sum()
                })
                .collect()
        })
        .collect()
}

/// Cosine and sine coefficients `[k][j]` of harmonics 0..=N/2 of a table
/// with N equally spaced phases (the DFT, Nyquist bin included).
pub fn spectrum(table: &AreaTable) -> Vec<Vec<(f64, f64)>> {
    let n = table.phases.len();
    let tau = std::f64::consts::TAU;
    (0..=n / 2)
        .map(|k| {
            let w = if k == 0 || 2 * k == n { 1.0 } else { 2.0 } / n as f64;
            (0..table.positions_cm.len())
                .map(|j| {
                    let (mut a, mut b) = (0.0, 0.0);
                    for (row, &t) in table.areas_cm2.iter().zip(&table.phases) {
                        let th = tau * k as f64 * t;
                        a += row[j] * th.cos();
                        b += row[j] * th.sin();
                    }
                    (w * a, w * b)
                })
                .collect()
        })
        .collect()
}

/// A test setting: wave speed, inflow, phases, noise.
pub type Setting = (u64, InflowShape, usize, u64);
