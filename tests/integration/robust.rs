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

use ctaflow::engine::options::{MeanFlowSource, WaveSpeedPrior};
use ctaflow::engine::{AnalysisOptions, AreaTable, Method, Status, reconstruct};
use ctaflow::phantom::tube::{InflowShape, Phantom};

use crate::support::robust::{HARMONIC, PHYSIOLOGICAL};
use crate::support::robust::{clean, filtered};
use crate::support::robust::{judge, noisy, outcomes, robust_only, summarize};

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
    // A stroke volume is run as the cardiac output it gives at the heart
    // rate (80 ml at 60 bpm: 80 ml/s), and named as what was given.
    let given = AnalysisOptions {
        stroke_volume_ml: Some(80.0),
        ..robust_only()
    };
    let r = reconstruct(&table, &given).unwrap();
    let rb = r.robust.as_ref().unwrap();
    assert_eq!(rb.mean_flow_source, MeanFlowSource::StrokeVolume);
    assert!((rb.mean_flow - 80.0 * table.heart_rate_bpm / 60.0).abs() < 1e-9);
    assert_eq!(
        serde_json::to_value(rb.mean_flow_source).unwrap(),
        "stroke_volume"
    );
    let prior = r.verdict.as_ref().unwrap().figures.mean_flow_prior.clone();
    assert!(
        prior
            .as_deref()
            .unwrap_or("")
            .starts_with("stroke volume 80 ml"),
        "{prior:?}"
    );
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
