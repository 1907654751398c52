//! The robust estimator (design.md section 6) against ground truth from the
//! forward solver: accuracy of c and of the pulsatile flow under white area
//! noise, the calibration of its intervals, and its flags. Every number is
//! checked against the phantom's truth (its alpha, its prescribed inflow and
//! its flow field), never against earlier output of the estimator.
//!
//! The noise is added here, with a seeded generator, to a cached clean
//! table, so each forward phantom is solved once per test binary; the
//! analyses of a setting are cached too, so that the accuracy and the
//! calibration tests share them.

use std::collections::HashMap;
use std::sync::{Arc, Mutex, OnceLock};

use ctaflow::engine::options::{MeanFlowSource, WaveSpeedPrior};
use ctaflow::engine::result::Robust;
use ctaflow::engine::verdict::VerdictKind;
use ctaflow::engine::{AnalysisOptions, AreaTable, Method, Status, reconstruct};
use ctaflow::phantom::tube::{InflowShape, Phantom};
use rand::SeedableRng;
use rand_chacha::ChaCha8Rng;
use rand_distr::{Distribution, Normal};

use crate::support::phantom::phantom_with;

const HARMONIC: InflowShape = InflowShape::Harmonic;
const PHYSIOLOGICAL: InflowShape = InflowShape::Physiological;
const DRAWS: u64 = 20;

/// The forward solution for (c, inflow), sampled at `phases` phases.
fn clean(c: f64, inflow: InflowShape, phases: usize) -> (AreaTable, &'static Phantom) {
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

fn robust_only() -> AnalysisOptions {
    AnalysisOptions {
        method: Method::Robust,
        ..Default::default()
    }
}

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

/// Whether `truth` (pulsatile) stays inside the band (recentred on the
/// estimate's mean: the band is of the pulsatile part) at all but 10 % of
/// the samples.
fn held(truth: &[f64], mean: f64, q05: &[f64], q95: &[f64]) -> bool {
    let outside = (0..truth.len())
        .filter(|&k| truth[k] + mean < q05[k] || truth[k] + mean > q95[k])
        .count();
    outside as f64 <= 0.1 * truth.len() as f64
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

/// A test setting: wave speed, inflow, phases, noise.
type Setting = (u64, InflowShape, usize, u64);

fn setting(c: f64, inflow: InflowShape, phases: usize, sigma: f64) -> Setting {
    (c.to_bits(), inflow, phases, sigma.to_bits())
}

/// `DRAWS` noisy analyses of a setting (seeds 1000, 1001, ...), computed
/// once per test binary.
fn outcomes(c: f64, inflow: InflowShape, phases: usize, sigma: f64) -> Arc<Vec<Outcome>> {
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

struct Summary {
    c_error: f64,
    flow_error: f64,
}

fn summarize(label: &str, outs: &[Outcome]) -> Summary {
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

/// The four phantoms of a noise setting: c = 2 and 5 m/s, both inflows.
fn phantoms() -> [(f64, InflowShape); 4] {
    [
        (200.0, HARMONIC),
        (500.0, HARMONIC),
        (200.0, PHYSIOLOGICAL),
        (500.0, PHYSIOLOGICAL),
    ]
}

#[test]
fn noise_free_harmonic_phantoms_are_recovered() {
    for phases in [20, 10] {
        for c in [200.0, 500.0] {
            let (table, p) = clean(c, HARMONIC, phases);
            let r = reconstruct(&table, &robust_only()).unwrap();
            assert_eq!(r.status, Status::NotRun);
            let rb = r.robust.as_ref().unwrap();
            let o = judge(rb, p);
            println!("noise-free, {phases} phases, c {c}: {o:?}");
            assert!(o.c_error < 0.02, "{phases} phases, c {c}: {o:?}");
            assert!(o.flow_error < 0.03, "{phases} phases, c {c}: {o:?}");
            assert!(o.local_error < 0.03, "{phases} phases, c {c}: {o:?}");
            assert!(o.c_covered && o.band_covered && o.identified, "{o:?}");
            // alpha is c² sqrt(mean S) of the same estimate.
            let alpha = rb.alpha.unwrap();
            let c_est = rb.wave_speed_cm_s.unwrap();
            let mean_s = table.areas_cm2.iter().flatten().sum::<f64>()
                / (table.phases.len() * table.positions_cm.len()) as f64;
            assert!((alpha / (c_est * c_est * mean_s.sqrt()) - 1.0).abs() < 1e-3);
            assert!((alpha / p.truth.alpha - 1.0).abs() < 0.04);
        }
    }
}

/// Instantaneous phases on 10 cm, the old ground truth: superseded by the
/// windowed settings of `windowed.rs` (a CT phase is a temporal window);
/// kept for researchers.
#[test]
#[ignore]
fn intervals_and_bands_are_calibrated() {
    let mut all = Vec::new();
    for (phases, sigma) in [(20, 0.01), (10, 0.005)] {
        for (c, inflow) in phantoms() {
            all.extend(outcomes(c, inflow, phases, sigma).iter().copied());
        }
    }
    assert!(all.len() >= 100);
    let n = all.len() as f64;
    let c_cov = all.iter().filter(|o| o.c_covered).count() as f64 / n;
    // Only an identified draw has curves (and a band) to hold.
    let ident: Vec<&Outcome> = all.iter().filter(|o| o.identified).collect();
    let band_cov =
        ident.iter().filter(|o| o.band_covered).count() as f64 / ident.len().max(1) as f64;
    println!(
        "{} draws: c interval holds the truth in {:.1} %; {} identified, their flow band holds it in {:.1} %",
        all.len(),
        100.0 * c_cov,
        ident.len(),
        100.0 * band_cov
    );
    assert!(!ident.is_empty());
    assert!(c_cov >= 0.85, "c coverage {c_cov}");
    assert!(band_cov >= 0.80, "band coverage {band_cov}");
    // An identified c is not a wrong one.
    assert!(
        all.iter().all(|o| !o.identified || o.c_error <= 0.2),
        "an identified wave speed more than 20 % off"
    );
}

#[test]
fn the_model_error_term_makes_low_noise_intervals_honest() {
    // Noise-free data: the statistical interval reflects only the model's
    // misfit. That misfit is smooth along the segment, so it reads as
    // errors shared by many neighbouring positions and widens the interval
    // (without that, a bias of a fraction of a percent fell outside it);
    // the model-error term covers the truth whatever the misfit's shape.
    let (table, p) = clean(800.0, HARMONIC, 10);
    let bare = AnalysisOptions {
        wave_speed_model_error: 0.0,
        ..robust_only()
    };
    let run = |o: &AnalysisOptions| {
        let r = reconstruct(&table, o).unwrap();
        let rb = r.robust.unwrap();
        (judge(&rb, p), rb.diagnostics.noise_correlation_samples)
    };
    let (o, tau) = run(&bare);
    println!("noise-free, no model error: {o:?}, correlated over {tau:.1} positions");
    assert!(tau > 5.0, "the misfit is correlated over {tau} positions");
    assert!(o.c_covered, "{o:?}");
    assert!(run(&robust_only()).0.c_covered);
    // A strongly nonlinear pulse (|u|/c up to 0.5 at 2 m/s): the harmonics
    // disagree about c, which widens the interval instead of hiding the bias.
    let (table, p) = clean(200.0, PHYSIOLOGICAL, 10);
    let r = reconstruct(&table, &robust_only()).unwrap();
    let rb = r.robust.as_ref().unwrap();
    let o = judge(rb, p);
    println!(
        "nonlinear: {o:?}, Birge ratio {}",
        rb.diagnostics.birge_ratio
    );
    assert!(rb.diagnostics.birge_ratio > 3.0);
    assert!(o.c_covered && !o.identified);
    assert!(rb.warnings.iter().any(|w| w.contains("harmonics disagree")));
}

#[test]
fn a_fast_wave_is_estimated_or_flagged() {
    let outs = outcomes(800.0, HARMONIC, 20, 0.01);
    summarize("20 phases, σ 0.01 cm², c 800 cm/s, Harmonic", &outs);
    for o in outs.iter() {
        assert!(o.c_error <= 0.2 || !o.identified, "{o:?}");
    }
    // Most draws cannot bound c from above: the result says so.
    let (table, _) = clean(800.0, HARMONIC, 20);
    let r = reconstruct(&noisy(&table, 0.01, 1000), &robust_only()).unwrap();
    let rb = r.robust.unwrap();
    if rb.wave_speed_ci90_cm_s[1].is_none() {
        assert!(!rb.identified);
        assert!(rb.warnings.iter().any(|w| w.contains("open above")));
        assert!(rb.warnings.iter().any(|w| w.contains("do not identify")));
    }
}

#[test]
fn a_prior_gives_a_posterior_median_inside_a_closed_interval() {
    let (table, p) = clean(800.0, HARMONIC, 20);
    let table = noisy(&table, 0.01, 1000);
    let options = AnalysisOptions {
        wave_speed_prior: Some(WaveSpeedPrior::default()),
        ..robust_only()
    };
    let rb = reconstruct(&table, &options).unwrap().robust.unwrap();
    assert!(rb.diagnostics.posterior);
    let c = rb.wave_speed_cm_s.unwrap();
    let [Some(lo), Some(hi)] = rb.wave_speed_ci90_cm_s else {
        panic!(
            "the posterior interval is closed: {:?}",
            rb.wave_speed_ci90_cm_s
        );
    };
    assert!(lo < c && c < hi);
    assert!(lo <= p.truth.wave_speed_cm_s && p.truth.wave_speed_cm_s <= hi);
    // The alpha interval is the same interval through alpha = c² sqrt(mean S).
    let [Some(alo), Some(ahi)] = rb.alpha_ci90 else {
        panic!("alpha interval")
    };
    let ratio = rb.alpha.unwrap() / (c * c);
    assert!((alo / (lo * lo * ratio) - 1.0).abs() < 1e-9);
    assert!((ahi / (hi * hi * ratio) - 1.0).abs() < 1e-9);
    // A narrower prior pulls the median towards its own.
    let tight = AnalysisOptions {
        wave_speed_prior: Some(WaveSpeedPrior {
            median_cm_s: 500.0,
            sigma_log: 0.05,
        }),
        ..robust_only()
    };
    let rt = reconstruct(&table, &tight).unwrap().robust.unwrap();
    assert!((rt.wave_speed_cm_s.unwrap() / 500.0 - 1.0).abs() < 0.15);
}

#[test]
fn the_mean_flow_is_the_prior_and_says_so() {
    let (table, _) = clean(500.0, HARMONIC, 20);
    let rb = reconstruct(&table, &robust_only()).unwrap().robust.unwrap();
    assert_eq!(rb.mean_flow_source, MeanFlowSource::PriorBoundsMidpoint);
    assert!((rb.mean_flow - 0.5 * (66.7 + 100.0)).abs() < 1e-12);
    assert!((rb.stroke_volume_ml - rb.mean_flow * 1.0).abs() < 1e-12);
    assert!((rb.cardiac_output_l_min - rb.mean_flow * 0.06).abs() < 1e-12);
    assert!(rb.warnings.iter().any(|w| w.contains("not measured")));
    let options = AnalysisOptions {
        cardiac_output_l_min: Some(4.8),
        ..robust_only()
    };
    let rb = reconstruct(&table, &options).unwrap().robust.unwrap();
    assert_eq!(rb.mean_flow_source, MeanFlowSource::CardiacOutput);
    assert!((rb.mean_flow - 80.0).abs() < 1e-9);
    assert!((rb.cardiac_output_l_min - 4.8).abs() < 1e-9);
    let curves = rb.curves.unwrap();
    let n = curves.t_s.len() - 1;
    let mean = curves.inlet_flow_cm3_s[..n].iter().sum::<f64>() / n as f64;
    assert!((mean - 80.0).abs() < 1e-6, "{mean}");
    let json = serde_json::to_value(
        reconstruct(&table, &options)
            .unwrap()
            .robust
            .unwrap()
            .mean_flow_source,
    )
    .unwrap();
    assert_eq!(json, "cardiac_output");
}

#[test]
fn methods_select_what_runs() {
    let (table, _) = clean(500.0, HARMONIC, 20);
    let paper = reconstruct(
        &table,
        &AnalysisOptions {
            method: Method::Paper,
            harmonics: Some(8),
            ..Default::default()
        },
    )
    .unwrap();
    assert!(paper.robust.is_none() && paper.alpha_opt.is_some());
    let both = reconstruct(
        &table,
        &AnalysisOptions {
            harmonics: Some(8),
            ..Default::default()
        },
    )
    .unwrap();
    assert_eq!(both.options.method, Method::Both);
    assert_eq!(both.alpha_opt, paper.alpha_opt);
    let rb = both.robust.as_ref().unwrap();
    let (pc, rc) = (both.curves.as_ref().unwrap(), rb.curves.as_ref().unwrap());
    assert_eq!(pc.t_s.len(), rc.t_s.len());
    for (a, b) in pc.t_s.iter().zip(&rc.t_s) {
        assert!(
            (a - b).abs() < 1e-12,
            "both methods report on the same times"
        );
    }
    assert_eq!(rc.local_flows.len(), 3);
    // Both estimate the same wave speed on clean data.
    let (cp, cr) = (both.wave_speed_cm_s.unwrap(), rb.wave_speed_cm_s.unwrap());
    assert!((cp / cr - 1.0).abs() < 0.02, "{cp} vs {cr}");
    let robust = reconstruct(&table, &robust_only()).unwrap();
    assert_eq!(robust.status, Status::NotRun);
    assert!(robust.alpha_opt.is_none() && robust.curves.is_none());
    assert!(robust.reason.as_deref().unwrap().contains("robust"));
    let json = serde_json::to_value(&robust).unwrap();
    assert_eq!(json["status"], "not_run");
    assert!(json["robust"]["wave_speed_ci90_cm_s"].is_array());
    // Only the robust method's needs are checked when only it runs: 5 phases
    // are too few for 3 harmonics of the paper's fit but enough for 2 here.
    let mut short = table.clone();
    short.phases = (0..5).map(|i| i as f64 / 5.0).collect();
    short.areas_cm2 = short.areas_cm2[..5].to_vec();
    assert!(reconstruct(&short, &robust_only()).is_ok());
    let three = AnalysisOptions {
        harmonics: Some(3),
        ..Default::default()
    };
    assert!(reconstruct(&short, &three).is_err());
    // And with both, a table only the paper's method can take keeps its
    // answer; the robust part says why it has none.
    let mut sparse = table.clone();
    let keep = [0, 33, 66, 100];
    sparse.positions_cm = keep.iter().map(|&j| table.positions_cm[j]).collect();
    sparse.areas_cm2 = table
        .areas_cm2
        .iter()
        .map(|row| keep.iter().map(|&j| row[j]).collect())
        .collect();
    assert!(reconstruct(&sparse, &robust_only()).is_err());
    let r = reconstruct(&sparse, &AnalysisOptions::default()).unwrap();
    let rb = r.robust.unwrap();
    assert!(rb.wave_speed_cm_s.is_none() && rb.curves.is_none());
    assert!(
        rb.warnings.iter().any(|w| w.contains("cannot run")),
        "{:?}",
        rb.warnings
    );
}

/// For researchers: the whole table of settings (`cargo test --release --test
/// integration robust_survey -- --ignored --nocapture`).
#[test]
#[ignore]
fn robust_survey() {
    for (phases, sigma) in [
        (20, 0.0),
        (10, 0.0),
        (20, 0.005),
        (20, 0.01),
        (10, 0.005),
        (10, 0.01),
    ] {
        for inflow in [HARMONIC, PHYSIOLOGICAL] {
            for c in [200.0, 500.0, 800.0] {
                let outs = outcomes(c, inflow, phases, sigma);
                summarize(
                    &format!("{phases} phases, σ {sigma} cm², c {c} cm/s, {inflow:?}"),
                    &outs,
                );
            }
        }
    }
}

/// Cosine and sine coefficients `[k][j]` of harmonics 0..=N/2 of a table
/// with N equally spaced phases (the DFT, Nyquist bin included).
fn spectrum(table: &AreaTable) -> Vec<Vec<(f64, f64)>> {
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

/// The areas at `phases` of a spectrum with harmonic k scaled by `gain(k)`.
fn synthesize(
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

/// The tube's 64-phase solution with harmonic k scaled by `gain(k)`,
/// resampled at `phases` instantaneous phases.
fn filtered(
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

/// The same tube without the harmonics above `k_max`.
fn band_limited(
    c: f64,
    inflow: InflowShape,
    phases: usize,
    k_max: usize,
) -> (AreaTable, &'static Phantom) {
    filtered(c, inflow, phases, |k| if k <= k_max { 1.0 } else { 0.0 })
}

/// What the physiological misses are: noise-free, the same tube sampled
/// without the harmonics above N/2 reaches the truncation floor of its
/// inflow (13.9 % of the pulsatile flow's L2 above harmonic 4, 5.2 % above
/// 9), while the instantaneous samples, whose higher harmonics fold into
/// the bins and are read as flow (N - m)/m times too steep, stay far above it.
#[test]
fn aliasing_not_noise_limits_the_physiological_flow() {
    for (phases, k_max, floor) in [(20, 9, 0.052), (10, 4, 0.139)] {
        let (table, p) = band_limited(500.0, PHYSIOLOGICAL, phases, k_max);
        let limited = judge(
            reconstruct(&table, &robust_only())
                .unwrap()
                .robust
                .as_ref()
                .unwrap(),
            p,
        );
        let (table, p) = clean(500.0, PHYSIOLOGICAL, phases);
        let sampled = judge(
            reconstruct(&table, &robust_only())
                .unwrap()
                .robust
                .as_ref()
                .unwrap(),
            p,
        );
        println!("{phases} phases: band-limited {limited:?}, sampled {sampled:?}");
        assert!(limited.c_error < 0.02, "{limited:?}");
        assert!(limited.flow_error < 1.1 * floor, "{limited:?}");
        // As sampled, the folded harmonics either make the harmonics
        // disagree so much that c is not identified (and no flow is given)
        // or read as flow far beyond the floor.
        assert!(
            (!sampled.identified && sampled.flow_error.is_nan() && sampled.birge > 10.0)
                || sampled.flow_error > 2.5 * limited.flow_error,
            "{sampled:?}"
        );
    }
}

/// The table a scanner reconstructs: each phase image averages the tube
/// over a temporal window of `window` (fraction of the cycle), which
/// scales harmonic k by sinc(π k window) before the phases sample it.
fn windowed(
    c: f64,
    inflow: InflowShape,
    phases: usize,
    window: f64,
) -> (AreaTable, &'static Phantom) {
    filtered(c, inflow, phases, |k| {
        sinc(std::f64::consts::PI * k as f64 * window)
    })
}

fn sinc(x: f64) -> f64 {
    if x.abs() < 1e-12 { 1.0 } else { x.sin() / x }
}

/// Undo a known window's attenuation of the bins a table resolves, where
/// the window leaves at least half of the bin (below that the division
/// would mostly amplify noise).
fn deconvolved(table: &AreaTable, window: f64) -> AreaTable {
    let mut out = table.clone();
    out.areas_cm2 = synthesize(&spectrum(table), &table.phases, |k| {
        let g = sinc(std::f64::consts::PI * k as f64 * window);
        if g >= 0.5 { 1.0 / g } else { 1.0 }
    });
    out
}

/// For researchers: the accuracy settings with each phase image averaged
/// over the scanner's temporal window (a box of 0.075-0.15 of the cycle,
/// 75-150 ms at 60 bpm), as the estimator reads it now and with the
/// window's attenuation undone first (`cargo test --release --test integration
/// windowed_survey -- --ignored --nocapture`).
#[test]
#[ignore]
fn windowed_survey() {
    for (phases, sigma) in [(20, 0.01), (10, 0.005)] {
        for window in [0.0, 0.075, 0.1, 0.15] {
            for deconvolve in [false, true] {
                if window == 0.0 && deconvolve {
                    continue;
                }
                let label = format!(
                    "{phases} phases, σ {sigma} cm², window {window}, deconvolved {deconvolve}"
                );
                let mut all = Vec::new();
                for (c, inflow) in phantoms() {
                    let (table, p) = windowed(c, inflow, phases, window);
                    let table = if deconvolve {
                        deconvolved(&table, window)
                    } else {
                        table
                    };
                    let outs: Vec<Outcome> = (0..DRAWS)
                        .map(|s| {
                            let r = reconstruct(&noisy(&table, sigma, 1000 + s), &robust_only())
                                .unwrap();
                            judge(r.robust.as_ref().unwrap(), p)
                        })
                        .collect();
                    summarize(&format!("{label}, c {c} cm/s, {inflow:?}"), &outs);
                    all.extend(outs);
                }
                summarize(&format!("{label}, pooled"), &all);
            }
        }
    }
}

/// Over 40 cm at low noise the linear two-wave model's misfit makes a fast
/// wave (c about 50 m/s) its deepest minimum; with the steepening removed
/// from each of its minima the true one fits better. Before, every one of
/// these draws came out at the grid's end, not identified; now 5 of 8 are
/// identified and right, and the others say they are not.
#[test]
fn a_long_tube_at_low_noise_is_not_taken_for_a_fast_wave() {
    let mut identified = 0;
    for seed in 1..=8 {
        let p = ctaflow::phantom::tube::PhantomSpec {
            phases: 20,
            segment_length_cm: 40.0,
            noise_cm2: 0.0003,
            seed,
            ..Default::default()
        }
        .build()
        .unwrap();
        let truth = p.truth.wave_speed_cm_s;
        let rb = reconstruct(&p.table, &robust_only())
            .unwrap()
            .robust
            .unwrap();
        let c = rb.wave_speed_cm_s.unwrap();
        println!(
            "seed {seed}: c {c:.1} cm/s {:?}, identified {}",
            rb.wave_speed_ci90_cm_s, rb.identified
        );
        if rb.identified {
            identified += 1;
            assert!((c / truth - 1.0).abs() < 0.02, "seed {seed}: c {c}");
            let [Some(lo), Some(hi)] = rb.wave_speed_ci90_cm_s else {
                panic!("an identified interval is closed");
            };
            assert!(lo <= truth && truth <= hi, "seed {seed}: [{lo}, {hi}]");
        }
    }
    assert!(identified >= 5, "{identified} of 8 identified");
}
