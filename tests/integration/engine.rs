//! The paper's block method against ground truth from the forward solver.

use ctaflow::engine::reconstruct::segment_flow;
use ctaflow::engine::result::Edge;
use ctaflow::engine::trig::HarmonicsSource;
use ctaflow::engine::{AnalysisOptions, Status, reconstruct};

use crate::support::phantom::{self, MEAN_FLOW, rel_l2};

fn strict() -> AnalysisOptions {
    AnalysisOptions {
        harmonics: Some(8),
        ..Default::default()
    }
}

#[test]
fn recovers_alpha_and_flow_from_noise_free_20_phase_phantoms() {
    recovers_noise_free_phantoms(&strict());
}

/// Without options.harmonics the data choose them: on noise-free tables
/// every harmonic the 20 phases resolve (9), and the answers are as good
/// as with 8 pinned (the former default of 3 gave 105.8 cm³/s for 80).
#[test]
fn harmonics_chosen_from_the_data_recover_the_noise_free_phantoms() {
    let r = reconstruct(&phantom::table(500.0, 20), &AnalysisOptions::default()).unwrap();
    // Harmonic 9 of this phantom is below a millionth of the first's
    // amplitude: nil, so 8 or 9 are both every harmonic the data hold.
    let d = &r.diagnostics;
    assert!((8..=9).contains(&d.harmonics), "{d:?}");
    assert_eq!(d.harmonics_source, HarmonicsSource::Data);
    assert_eq!(d.harmonic_snr.len(), 9);
    assert!(d.harmonic_snr[..8].iter().all(|&r| r > 1e6), "{d:?}");
    recovers_noise_free_phantoms(&AnalysisOptions::default());
    let r = reconstruct(&phantom::table(500.0, 20), &strict()).unwrap();
    assert_eq!(r.diagnostics.harmonics, 8);
    assert_eq!(r.diagnostics.harmonics_source, HarmonicsSource::Options);
}

fn recovers_noise_free_phantoms(options: &AnalysisOptions) {
    for c in [200.0, 500.0, 800.0] {
        let truth = phantom::alpha(c);
        let sol = phantom::solution(c);
        let r = reconstruct(&phantom::table(c, 20), options).unwrap();
        assert_eq!(r.status, Status::Ok, "c = {c}: {:?}", r.reason);
        let alpha = r.alpha_opt.unwrap();
        assert!(
            (alpha / truth - 1.0).abs() < 0.01,
            "c = {c}: alpha_opt {alpha} vs {truth}"
        );
        let curves = r.curves.as_ref().unwrap();
        let q_true: Vec<f64> = curves.t_s.iter().map(|&t| sol.inlet_flow(t)).collect();
        let err = rel_l2(&curves.inlet_flow_cm3_s, &q_true);
        assert!(err < 0.01, "c = {c}: inlet flow error {err}");
        for lf in &curves.local_flows {
            let q: Vec<f64> = curves
                .t_s
                .iter()
                .map(|&t| sol.flow(t, lf.position_cm))
                .collect();
            let err = rel_l2(&lf.flow_cm3_s, &q);
            assert!(
                err < 0.01,
                "c = {c}: local flow at {} cm: error {err}",
                lf.position_cm
            );
        }
        let mean = r.mean_flow.unwrap();
        assert!(
            (mean / MEAN_FLOW - 1.0).abs() < 0.005,
            "c = {c}: mean flow {mean}"
        );
        assert!(r.diagnostics.identified, "c = {c}: {:?}", r.warnings);
        assert_eq!(r.diagnostics.optimum_on_edge, None);
        // The true alpha is inside the reported feasible interval.
        assert!(r.alpha_min.unwrap() < truth && truth < r.alpha_max.unwrap());
        let wave_speed = r.wave_speed_cm_s.unwrap();
        assert!(
            (wave_speed / c - 1.0).abs() < 0.02,
            "c = {c}: wave speed {wave_speed}"
        );
    }
}

#[test]
fn ten_phase_phantoms_are_flagged_not_presented_as_measurements() {
    for c in [200.0, 500.0, 800.0] {
        let r = reconstruct(&phantom::table(c, 10), &AnalysisOptions::default()).unwrap();
        let d = &r.diagnostics;
        assert!(
            !d.identified,
            "c = {c}: a 10-phase result claims to be identified"
        );
        if r.status != Status::Ok {
            // No answer at all (c = 800 with the 4 harmonics the data
            // choose: no alpha meets the mean-flow bounds): said, not shown.
            assert!(r.reason.is_some() && r.curves.is_none(), "c = {c}: {r:?}");
            continue;
        }
        let flagged = d.optimum_on_edge.is_some() || d.max_velocity_ratio.is_some_and(|m| m > 0.5);
        assert!(flagged, "c = {c}: neither edge-bound nor near-sonic: {d:?}");
        assert!(
            r.warnings.iter().any(|w| w.contains("not identified")),
            "{:?}",
            r.warnings
        );
        if d.optimum_on_edge == Some(Edge::Low) {
            assert!(r.warnings.iter().any(|w| w.contains("lower edge")));
        }
    }
}

#[test]
fn an_upper_bound_never_reached_leaves_alpha_max_null() {
    let options = AnalysisOptions {
        mean_flow_max_cm3_s: 1e5,
        ..strict()
    };
    let r = reconstruct(&phantom::table(500.0, 20), &options).unwrap();
    assert_eq!(r.status, Status::Ok);
    assert!(r.alpha_min.is_some());
    assert_eq!(r.alpha_max, None, "qbar never reaches 1e5 cm³/s");
    let piece = r
        .feasible_set
        .iter()
        .find(|p| p.alpha_high > r.alpha_opt.unwrap())
        .unwrap();
    let bound = serde_json::to_value(piece.high_bound).unwrap();
    assert!(
        bound == "admissibility" || bound == "search_range",
        "{bound}"
    );
    // qbar is not monotone: it rises above 100 cm³/s and falls again.
    let q: Vec<f64> = r
        .scan
        .block_mean_flow_cm3_s
        .iter()
        .flatten()
        .copied()
        .collect();
    let peak = q.iter().cloned().fold(f64::MIN, f64::max);
    assert!(peak > 100.0 && *q.last().unwrap() < peak);
}

#[test]
fn no_feasible_and_no_admissible_alpha_are_said_not_invented() {
    let table = phantom::table(500.0, 20);
    let r = reconstruct(
        &table,
        &AnalysisOptions {
            mean_flow_min_cm3_s: 1000.0,
            mean_flow_max_cm3_s: 2000.0,
            ..strict()
        },
    )
    .unwrap();
    assert_eq!(r.status, Status::NoFeasibleAlpha);
    assert!(
        r.alpha_opt.is_none() && r.mse.is_none() && r.curves.is_none() && r.mean_flow.is_none()
    );
    assert!(
        r.reason.as_deref().unwrap().contains("[1000, 2000]"),
        "{:?}",
        r.reason
    );
    let json = serde_json::to_value(&r).unwrap();
    assert!(json["alpha_opt"].is_null() && json["alpha_min"].is_null());

    let r = reconstruct(
        &table,
        &AnalysisOptions {
            alpha_search_min: Some(3e6),
            alpha_search_max: Some(5e7),
            ..strict()
        },
    )
    .unwrap();
    assert_eq!(r.status, Status::NoAdmissibleSolution);
    assert!(r.alpha_opt.is_none() && r.curves.is_none());
    assert!(
        r.reason.as_deref().unwrap().contains("admissible"),
        "{:?}",
        r.reason
    );
}

/// d/dt of samples of a smooth periodic function (one period, no repeated end), spectrally.
fn spectral_derivative(f: &[f64], period: f64) -> Vec<f64> {
    let n = f.len();
    let w = 2.0 * std::f64::consts::PI / period;
    (0..n)
        .map(|j| {
            let t = j as f64 / n as f64;
            (1..n.div_ceil(2))
                .map(|k| {
                    let (mut a, mut b) = (0.0, 0.0);
                    for (m, v) in f.iter().enumerate() {
                        let ph = 2.0 * std::f64::consts::PI * (k * m) as f64 / n as f64;
                        a += v * ph.cos();
                        b += v * ph.sin();
                    }
                    let ph = 2.0 * std::f64::consts::PI * k as f64 * t;
                    2.0 / n as f64 * k as f64 * w * (b * ph.cos() - a * ph.sin())
                })
                .sum()
        })
        .collect()
}

#[test]
fn returned_flow_satisfies_the_riccati_equation_and_is_periodic() {
    let r = reconstruct(&phantom::table(500.0, 20), &strict()).unwrap();
    let c = r.curves.unwrap();
    let n = c.t_s.len();
    let q = &c.inlet_flow_cm3_s;
    assert!(
        (q[n - 1] - q[0]).abs() < 1e-7 * q[0].abs(),
        "Q(T) {} != Q(0) {}",
        q[n - 1],
        q[0]
    );
    let dq = spectral_derivative(&q[..n - 1], r.period_s);
    let scale = dq.iter().fold(0.0f64, |m, v| m.max(v.abs()));
    for k in 0..n - 1 {
        let rhs = c.riccati_a[k] * q[k] * q[k] + c.riccati_b[k] * q[k] + c.riccati_c[k];
        assert!(
            (dq[k] - rhs).abs() < 1e-5 * scale,
            "residual at t = {}: {} vs {rhs}",
            c.t_s[k],
            dq[k]
        );
    }
}

#[test]
fn sensitivity_matches_the_finite_difference_of_the_flow() {
    let table = phantom::table(500.0, 20);
    let options = strict();
    let r = reconstruct(&table, &options).unwrap();
    let alpha = r.alpha_opt.unwrap();
    let p = r
        .curves
        .as_ref()
        .unwrap()
        .sensitivity_s
        .clone()
        .expect("P is defined");
    let steps = Some(r.diagnostics.integration_steps);
    let h = 1e-4 * alpha;
    let plus = segment_flow(&table, &options, alpha + h, steps)
        .unwrap()
        .unwrap();
    let minus = segment_flow(&table, &options, alpha - h, steps)
        .unwrap()
        .unwrap();
    let fd: Vec<f64> = plus
        .iter()
        .zip(&minus)
        .map(|(a, b)| (a - b) / (2.0 * h))
        .collect();
    let err = rel_l2(&p, &fd);
    assert!(err < 1e-3, "P vs finite difference: relative error {err}");
    let scale = fd.iter().fold(0.0f64, |m, v| m.max(v.abs()));
    assert!(scale > 0.0);
}

#[test]
fn alpha_does_not_move_on_a_finer_integration_grid() {
    let table = phantom::table(800.0, 20);
    let coarse = reconstruct(&table, &strict()).unwrap();
    let fine = reconstruct(
        &table,
        &AnalysisOptions {
            curve_points: 1601,
            ..strict()
        },
    )
    .unwrap();
    assert!(fine.diagnostics.integration_steps >= 4 * coarse.diagnostics.integration_steps);
    let (a, b) = (coarse.alpha_opt.unwrap(), fine.alpha_opt.unwrap());
    assert!(
        (a / b - 1.0).abs() < 1e-6,
        "alpha {a} vs {b} on the finer grid"
    );
}

/// With noisy areas the whole segment's mean flow at alpha_opt can leave
/// the bounds its distal blocks meet; the result then says so.
#[test]
fn a_segment_mean_flow_outside_the_bounds_is_flagged() {
    let mut flagged = 0;
    for seed in 1..=3 {
        let table = ctaflow::phantom::tube::PhantomSpec {
            phases: 10,
            noise_cm2: 0.003,
            seed,
            ..Default::default()
        }
        .build()
        .unwrap()
        .table;
        let options = ctaflow::engine::AnalysisOptions {
            method: ctaflow::engine::Method::Paper,
            ..Default::default()
        };
        let r = ctaflow::engine::reconstruct(&table, &options).unwrap();
        let Some(q) = r.mean_flow else { continue };
        let outside = !(options.mean_flow_min_cm3_s..=options.mean_flow_max_cm3_s).contains(&q);
        let warned = r
            .warnings
            .iter()
            .any(|w| w.contains("whole segment's mean flow"));
        assert_eq!(
            outside, warned,
            "seed {seed}: mean flow {q}, warnings {:?}",
            r.warnings
        );
        flagged += usize::from(warned);
    }
    assert!(
        flagged >= 1,
        "no case left the bounds: the test checks nothing"
    );
}
