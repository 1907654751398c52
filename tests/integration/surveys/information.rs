//! Surveys and probes of the Cramér–Rao bound (information.rs): the bound of
//! every windowed setting, the folded harmonics modelled. Each prints what it
//! finds; run one with the command in its doc comment.

use crate::support::information::{C64, FOLDING_GAIN, Setting, bound, harmonics, least_eta};
use crate::support::windowed::{Case, windowed_table};
use ctaflow::engine::window::WindowShape;
use ctaflow::phantom::tube::InflowShape;
use nalgebra::DMatrix;

/// Prints the bound of every windowed setting beside what the estimator
/// reached there.
///
/// Run: `cargo test --release --test integration surveys::information::bounds_of_the_windowed_settings -- --ignored --nocapture`.
#[test]
#[ignore = "survey: cargo test --release --test integration surveys::information::bounds_of_the_windowed_settings -- --ignored --nocapture"]
fn bounds_of_the_windowed_settings() {
    for case in crate::support::windowed::all_cases() {
        let b = bound(&case);
        println!(
            "{}: H {}, bound c sd {:.1} %, flow sd {:.1} %; folding modelled {:.1} %, {:.1} %; noise-free c {:.1} ({:+.1} %)",
            case.describe(),
            b.harmonics,
            100.0 * b.c_sd,
            100.0 * b.flow_sd,
            100.0 * b.c_sd_folded,
            100.0 * b.flow_sd_folded,
            b.c_noise_free,
            100.0 * (b.c_noise_free / case.c - 1.0)
        );
    }
}

/// What modelling the folded harmonics under a size prior gives on the
/// noisy windowed tables: MAP c errors with and without the folding.
///
/// Run: `cargo test --release --test integration surveys::information::folding_probe -- --ignored --nocapture`.
/// Knobs (environment): PRIOR (scales the oracle prior's size, 1).
#[test]
#[ignore = "survey: cargo test --release --test integration surveys::information::folding_probe -- --ignored --nocapture"]
fn folding_probe() {
    let scale: f64 = std::env::var("PRIOR")
        .ok()
        .and_then(|v| v.parse().ok())
        .unwrap_or(1.0);
    for width_s in [0.10, 0.15] {
        for shape in [WindowShape::Box, WindowShape::Hann] {
            for c in [500.0, 800.0] {
                let case = Case {
                    c,
                    inflow: InflowShape::Physiological,
                    phases: 10,
                    sigma: 0.003,
                    width_s,
                    shape,
                    length_cm: 25.0,
                };
                let s = Setting::with_folding(&case, FOLDING_GAIN);
                let plain = Setting::new(&case);
                let table = windowed_table(case.phantom(), case.phases, width_s, shape);
                let v = case.sigma * case.sigma / case.phases as f64;
                let (mut with, mut without): (Vec<f64>, Vec<f64>) = (Vec::new(), Vec::new());
                for seed in 0..20 {
                    let t = crate::support::robust::noisy(&table, case.sigma, 2000 + seed);
                    let data = harmonics(&t, s.bins);
                    let e = map_eta(&s, &data, v, scale);
                    with.push(((s.eta0 / e).sqrt() - 1.0).abs());
                    let e0 = plain.best_eta(&data);
                    without.push(((s.eta0 / e0).sqrt() - 1.0).abs());
                }
                let clean = harmonics(&table, s.bins);
                let e_clean = map_eta(&s, &clean, v, scale);
                let dense = windowed_table(case.phantom(), 64, width_s, shape);
                let dense_h = harmonics(&dense, s.bins);
                let e_dense = plain.best_eta(&dense_h);
                println!(
                    "{c} {width_s} {shape:?}: noise-free modelled {:+.1} %, 64 phases plain {:+.1} %; folded pairs {}, median |c error| modelled {:.1} %, ignored {:.1} %",
                    100.0 * ((s.eta0 / e_clean).sqrt() - 1.0),
                    100.0 * ((s.eta0 / e_dense).sqrt() - 1.0),
                    s.pairs.len() - s.bins,
                    100.0 * crate::support::robust::median(with),
                    100.0 * crate::support::robust::median(without)
                );
            }
        }
    }
}

/// The MAP η of noisy bins `data` with the folded pairs of `s` as unknowns
/// under their prior (a ridge), scanned on a grid and refined by a parabola.
fn map_eta(s: &Setting, data: &[Vec<C64>], sigma2_bin: f64, prior_scale: f64) -> f64 {
    let objective = |eta: f64| -> f64 {
        let mut total = 0.0;
        for k in 1..=s.bins {
            let mut cols: Vec<Vec<C64>> = Vec::new();
            let mut ridge: Vec<f64> = Vec::new();
            for (pair, prior) in s.pairs.iter().zip(&s.prior) {
                if pair.bin != k {
                    continue;
                }
                let b = s.basis(pair.harmonic, eta);
                let vals: Vec<[C64; 2]> = s.x.iter().map(|&x| b.at(x)).collect();
                for part in 0..2 {
                    cols.push(
                        vals.iter()
                            .map(|v| if pair.conj { v[part].conj() } else { v[part] })
                            .collect(),
                    );
                    ridge.push(match prior {
                        Some(p) => sigma2_bin / (2.0 * p[part] * prior_scale * prior_scale),
                        None => 0.0,
                    });
                }
            }
            let n = cols.len();
            let a = DMatrix::from_fn(n, n, |i, j| {
                cols[i]
                    .iter()
                    .zip(&cols[j])
                    .map(|(u, v)| u.conj() * v)
                    .sum::<C64>()
                    + if i == j {
                        C64::new(ridge[i], 0.0)
                    } else {
                        C64::new(0.0, 0.0)
                    }
            });
            let rhs = nalgebra::DVector::from_fn(n, |i, _| {
                cols[i]
                    .iter()
                    .zip(&data[k - 1])
                    .map(|(u, d)| u.conj() * d)
                    .sum::<C64>()
            });
            let Some(c) = a.lu().solve(&rhs) else {
                return f64::INFINITY;
            };
            let mut r = 0.0;
            for (j, d) in data[k - 1].iter().enumerate() {
                let fit: C64 = (0..n).map(|i| c[i] * cols[i][j]).sum();
                r += (d - fit).norm_sqr();
            }
            for i in 0..n {
                r += ridge[i] * c[i].norm_sqr();
            }
            total += r;
        }
        total
    };
    least_eta(s.eta0, objective)
}
