//! Surveys and probes of the windowed ground truth (windowed.rs): one
//! setting's draws, why bands miss, correlated errors. Each prints what it
//! finds; run one with the command in its doc comment.

use crate::support::robust::{DRAWS, HARMONIC, PHYSIOLOGICAL};
use crate::support::robust::{Outcome, judge, median, noisy};
use crate::support::windowed::{Case, correlated, windowed_table};
use ctaflow::engine::reconstruct;
use ctaflow::engine::window::WindowShape;
use ctaflow::phantom::tube::Phantom;
use std::f64::consts::TAU;

/// One setting's draws in detail.
///
/// Run: `cargo test --release --test integration surveys::windowed::windowed_probe -- --ignored --nocapture`.
/// Knobs (environment): PROBE="c inflow phases sigma width shape length"
/// (default "500 physiological 10 0.003 0.1 box 25"), PROBE_DRAWS (5).
#[test]
#[ignore = "survey: cargo test --release --test integration surveys::windowed::windowed_probe -- --ignored --nocapture"]
fn windowed_probe() {
    let case = probe_case("500 physiological 10 0.003 0.1 box 25");
    let p = case.phantom();
    let table = windowed_table(p, case.phases, case.width_s, case.shape);
    let draws = std::env::var("PROBE_DRAWS").map_or(5, |v| v.parse().unwrap_or(5));
    for s in 0..draws {
        let r = reconstruct(&noisy(&table, case.sigma, 2000 + s), &case.options()).unwrap();
        let rb = r.robust.as_ref().unwrap();
        println!(
            "draw {s}: speed bins {} c {:?} ci {:?} mle {:?} profile {:?} noise {:.4} birge {:.2} aliases {:?} harmonics {} gains {:?} identified {}",
            rb.diagnostics.wave_speed_harmonics,
            rb.wave_speed_cm_s,
            rb.wave_speed_ci90_cm_s,
            rb.diagnostics.wave_speed_mle_cm_s,
            rb.diagnostics.wave_speed_profile_ci90_cm_s,
            rb.noise_cm2,
            rb.diagnostics.birge_ratio,
            rb.diagnostics.aliased_harmonics,
            rb.diagnostics.harmonics,
            rb.diagnostics.window_gains,
            rb.identified
        );
        println!("  {:?}", judge(rb, p));
    }
    let r = reconstruct(&table, &case.options()).unwrap();
    let rb = r.robust.as_ref().unwrap();
    println!(
        "noise-free: c {:?} ci {:?} birge {:.2} aliases {:?} {:?}",
        rb.wave_speed_cm_s,
        rb.wave_speed_ci90_cm_s,
        rb.diagnostics.birge_ratio,
        rb.diagnostics.aliased_harmonics,
        judge(rb, p)
    );
}

/// Why a setting's bands miss. Per draw: identified, c held, the band
/// held, the share of samples outside it, the same for the truth cut to the
/// harmonics the fit resolves, and the band's estimate of the missing
/// flow's RMS beside the truth's.
///
/// Run: `cargo test --release --test integration surveys::windowed::band_probe -- --ignored --nocapture`.
/// Knobs (environment): PROBE as for `windowed_probe` (default "800
/// physiological 10 0.003 0.15 box 25").
#[test]
#[ignore = "survey: cargo test --release --test integration surveys::windowed::band_probe -- --ignored --nocapture"]
fn band_probe() {
    let case = probe_case("800 physiological 10 0.003 0.15 box 25");
    let p = case.phantom();
    // The tube's own spectra: the inlet flow's amplitude per harmonic and
    // the area's (spatial RMS over the table's positions), and their ratio.
    let (n, period) = (64, p.solution.period_s());
    let amp = |f: &dyn Fn(f64) -> f64, m: usize| {
        let (a, b) = (0..n).fold((0.0, 0.0), |(a, b), i| {
            let th = TAU * (m * i) as f64 / n as f64;
            let v = f(i as f64 * period / n as f64);
            (a + v * th.cos(), b + v * th.sin())
        });
        2.0 * a.hypot(b) / n as f64
    };
    for m in 1..=12 {
        let q = amp(&|t| p.solution.inlet_flow(t), m);
        let xs = &p.table.positions_cm;
        let s = (xs
            .iter()
            .map(|&x| amp(&|t| p.solution.area(t, x), m).powi(2))
            .sum::<f64>()
            / xs.len() as f64)
            .sqrt();
        println!(
            "harmonic {m}: flow {q:.2} cm³/s, area {s:.5} cm², ratio {:.0} cm/s",
            q / s
        );
    }
    let table = windowed_table(p, case.phases, case.width_s, case.shape);
    for s in 0..DRAWS {
        let r = reconstruct(&noisy(&table, case.sigma, 2000 + s), &case.options()).unwrap();
        let rb = r.robust.as_ref().unwrap();
        let o = judge(rb, p);
        let Some(curves) = rb.curves.as_ref() else {
            println!("draw {s}: withheld");
            continue;
        };
        let n = curves.t_s.len() - 1;
        let k = rb.diagnostics.harmonics;
        let full = crate::support::robust::pulsatile(
            &curves
                .t_s
                .iter()
                .map(|&t| p.solution.inlet_flow(t))
                .collect::<Vec<_>>(),
        );
        let cut = truth_up_to(p, k, &curves.t_s);
        let mean = curves.inlet_flow_cm3_s[..n].iter().sum::<f64>() / n as f64;
        let (q05, q95) = (
            curves.inlet_flow_q05_cm3_s.as_ref().unwrap(),
            curves.inlet_flow_q95_cm3_s.as_ref().unwrap(),
        );
        let outside = |q: &[f64]| {
            (0..n)
                .filter(|&i| q[i] + mean < q05[i] || q[i] + mean > q95[i])
                .count() as f64
                / n as f64
        };
        let rms = |v: &[f64]| (v[..n].iter().map(|x| x * x).sum::<f64>() / n as f64).sqrt();
        let missing: Vec<f64> = full.iter().zip(&cut).map(|(a, b)| a - b).collect();
        println!(
            "draw {s}: c {:.0} {:?} identified {} c held {} band held {} outside {:.0} % (cut truth {:.0} %) width {:.2} missing rms est {:.1} true {:.1} birge {:.1} tau {:.1} k {k}",
            rb.wave_speed_cm_s.unwrap_or(f64::NAN),
            rb.wave_speed_ci90_cm_s,
            o.identified,
            o.c_covered,
            o.band_covered,
            100.0 * outside(&full),
            100.0 * outside(&cut),
            o.band_width,
            rb.diagnostics.unresolved_flow_rms_cm3_s,
            rms(&missing),
            rb.diagnostics.birge_ratio,
            rb.diagnostics.noise_correlation_samples,
        );
    }
}

/// Correlated errors as long as a segmentation's (its wall smoother
/// shares an error over 2-3 cm) in many draws.
///
/// Run: `cargo test --release --test integration surveys::windowed::correlated_probe -- --ignored --nocapture`.
/// Knobs (environment): CORR="inflow phases sigma width draws" (default
/// "physiological 10 0.002 28 60").
#[test]
#[ignore = "survey: cargo test --release --test integration surveys::windowed::correlated_probe -- --ignored --nocapture"]
fn correlated_probe() {
    let spec = std::env::var("CORR").unwrap_or_else(|_| "physiological 10 0.002 28 60".into());
    let f: Vec<&str> = spec.split_whitespace().collect();
    let case = Case {
        c: 500.0,
        inflow: if f[0] == "harmonic" {
            HARMONIC
        } else {
            PHYSIOLOGICAL
        },
        phases: f[1].parse().unwrap(),
        sigma: f[2].parse().unwrap(),
        width_s: 0.12,
        shape: WindowShape::Hann,
        length_cm: 25.0,
    };
    let width: usize = f[3].parse().unwrap();
    let draws: u64 = f[4].parse().unwrap();
    let p = case.phantom();
    let table = windowed_table(p, case.phases, case.width_s, case.shape);
    let mut outs = Vec::new();
    let mut taus = Vec::new();
    for s in 0..draws {
        let t = correlated(&table, case.sigma, width, 5000 + s);
        let r = reconstruct(&t, &case.options()).unwrap();
        let rb = r.robust.as_ref().unwrap();
        let o = judge(rb, p);
        taus.push(rb.diagnostics.noise_correlation_samples);
        if o.identified && !o.c_covered {
            println!(
                "draw {s}: identified, c {:?} ci {:?} tau {:.1} birge {:.2}",
                rb.wave_speed_cm_s,
                rb.wave_speed_ci90_cm_s,
                rb.diagnostics.noise_correlation_samples,
                rb.diagnostics.birge_ratio
            );
        }
        outs.push(o);
    }
    let ident: Vec<&Outcome> = outs.iter().filter(|o| o.identified).collect();
    println!(
        "{spec}: {} of {draws} identified, c held by {}, band by {}; all draws: c held by {}, median |c error| {:.1} %, correlation seen {:.1}",
        ident.len(),
        ident.iter().filter(|o| o.c_covered).count(),
        ident.iter().filter(|o| o.band_covered).count(),
        outs.iter().filter(|o| o.c_covered).count(),
        100.0 * median(outs.iter().map(|o| o.c_error).collect()),
        median(taus)
    );
}

/// The setting `PROBE` names ("c inflow phases sigma width shape length"),
/// else `default`.
fn probe_case(default: &str) -> Case {
    let spec = std::env::var("PROBE").unwrap_or_else(|_| default.into());
    let f: Vec<&str> = spec.split_whitespace().collect();
    Case {
        c: f[0].parse().unwrap(),
        inflow: if f[1] == "harmonic" {
            HARMONIC
        } else {
            PHYSIOLOGICAL
        },
        phases: f[2].parse().unwrap(),
        sigma: f[3].parse().unwrap(),
        width_s: f[4].parse().unwrap(),
        shape: if f[5] == "box" {
            WindowShape::Box
        } else {
            WindowShape::Hann
        },
        length_cm: f[6].parse().unwrap(),
    }
}

/// The true inlet flow's harmonics 1..=k (pulsatile), at times `t_s`.
fn truth_up_to(p: &Phantom, k: usize, t_s: &[f64]) -> Vec<f64> {
    let n = 512;
    let period = p.solution.period_s();
    let q: Vec<f64> = (0..n)
        .map(|i| p.solution.inlet_flow(i as f64 * period / n as f64))
        .collect();
    let coeff: Vec<(f64, f64)> = (1..=k)
        .map(|m| {
            q.iter().enumerate().fold((0.0, 0.0), |(a, b), (i, v)| {
                let th = TAU * (m * i) as f64 / n as f64;
                (
                    a + 2.0 * v * th.cos() / n as f64,
                    b + 2.0 * v * th.sin() / n as f64,
                )
            })
        })
        .collect();
    t_s.iter()
        .map(|&t| {
            coeff.iter().enumerate().fold(0.0, |acc, (i, (a, b))| {
                let th = TAU * (i + 1) as f64 * t / period;
                acc + a * th.cos() + b * th.sin()
            })
        })
        .collect()
}
